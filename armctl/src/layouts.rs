//! `armctl layouts`: every bus message's memory layout (iceoryx2 type name,
//! size, alignment, each field's offset, size and Rust type), from
//! `ipc_types::layout`, for writing a client in another language and for
//! checking one against this build (python/tests/test_layout.py).

use std::process::ExitCode;

use ipc_types::layout::TypeLayout;
use serde_json::json;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// One JSON object (layout_version, types: [{rust_name, type_name, size,
    /// align, fields: [{name, offset, size, rust_type}]}]) for tools.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let all = ipc_types::layout::all();
    if a.json {
        println!("{}", to_json(&all));
    } else {
        print!("{}", to_text(&all));
    }
    Ok(ExitCode::SUCCESS)
}

fn to_json(all: &[TypeLayout]) -> serde_json::Value {
    let types: Vec<serde_json::Value> = all
        .iter()
        .map(|t| {
            json!({
                "rust_name": t.rust_name,
                "type_name": t.type_name,
                "size": t.size,
                "align": t.align,
                "fields": t.fields.iter().map(|f| json!({
                    "name": f.name,
                    "offset": f.offset,
                    "size": f.size,
                    "rust_type": f.rust_type,
                })).collect::<Vec<_>>(),
            })
        })
        .collect();
    json!({ "layout_version": ipc_types::LAYOUT_VERSION, "types": types })
}

fn to_text(all: &[TypeLayout]) -> String {
    use std::fmt::Write as _;
    let mut s = format!(
        "ipc-types layout v{}: {} message types (every struct is #[repr(C)]; \
         iceoryx2 matches a payload by type name, size and alignment)\n",
        ipc_types::LAYOUT_VERSION,
        all.len()
    );
    for t in all {
        let _ = writeln!(
            s,
            "\n{} ({}): {} bytes, align {}",
            t.type_name, t.rust_name, t.size, t.align
        );
        let w = t
            .fields
            .iter()
            .map(|f| f.name.len())
            .max()
            .unwrap_or(0)
            .max(5);
        let _ = writeln!(s, "  {:>6}  {:>6}  {:<w$}  type", "offset", "size", "field");
        for f in &t.fields {
            let _ = writeln!(
                s,
                "  {:>6}  {:>6}  {:<w$}  {}",
                f.offset, f.size, f.name, f.rust_type
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_and_text_name_every_type_and_field() {
        let all = ipc_types::layout::all();
        let j = to_json(&all);
        let types = j["types"].as_array().unwrap();
        assert_eq!(types.len(), all.len());
        let text = to_text(&all);
        for (t, jt) in all.iter().zip(types) {
            assert_eq!(jt["type_name"], t.type_name);
            assert_eq!(jt["fields"].as_array().unwrap().len(), t.fields.len());
            assert!(text.contains(&format!("{} ({})", t.type_name, t.rust_name)));
        }
    }
}
