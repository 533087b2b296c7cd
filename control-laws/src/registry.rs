//! The table of laws: every law's [`LawSpec`] in one list, looked up by name.
//!
//! The only module that knows every law. The spec types it lists live in the
//! leaf module `spec`, so no law imports the registry (or another law).

use crate::spec::{ConfigError, LawSpec};
use crate::{Controller, LawContext};

/// Every law, in the order of the paper's Table 1 (then the additions).
pub static REGISTRY: &[LawSpec] = &[
    crate::pd::SPEC,
    crate::ct::EXACT_SPEC,
    crate::ct::NOMINAL_SPEC,
    crate::adaptive_direct::SPEC,
    crate::adaptive_indirect::SPEC,
    crate::nn_nonmodel::SPEC,
    crate::nn_feedforward::SPEC,
    crate::nn_feedback::SPEC,
    crate::nn_feedback_error::SPEC,
    crate::slotine_li::SPEC,
    crate::fault_injector::SPEC,
    crate::external::SPEC,
];

pub fn find(name: &str) -> Option<&'static LawSpec> {
    REGISTRY.iter().find(|s| s.name == name)
}

/// Builds law `name` from its parameter table (missing keys take defaults).
pub fn build(
    name: &str,
    params: &toml::Table,
    ctx: &LawContext,
) -> Result<Box<dyn Controller>, ConfigError> {
    let spec = find(name).ok_or_else(|| {
        let known: Vec<&str> = REGISTRY.iter().map(|s| s.name).collect();
        ConfigError::new(
            "controller",
            name,
            format!("unknown law; known: {}", known.join(", ")),
        )
    })?;
    (spec.build)(params, ctx)
}

/// Every law's parameters with their defaults, as the Markdown that
/// docs/controllers.md carries between its `law-parameters` markers (a test
/// compares the two). Rendered from the registry, so it shows exactly what
/// `armctl list` shows without a scenario override.
pub fn parameters_markdown() -> String {
    let cell = |s: &str| s.replace('|', "\\|");
    let mut out = String::new();
    for l in REGISTRY {
        out.push_str(&format!("#### `{}`\n\n{}.\n\n", l.name, cell(l.summary)));
        if l.param_docs.is_empty() {
            out.push_str("No parameters of its own (the shared `[gains]` only).\n\n");
            continue;
        }
        let d = (l.defaults)();
        out.push_str(&format!(
            "`[laws.{}]`:\n\n| key | default | meaning |\n|---|---|---|\n",
            l.name
        ));
        for (k, doc) in l.param_docs {
            let v = d.get(*k).map(|v| v.to_string()).unwrap_or_default();
            out.push_str(&format!("| `{k}` | `{}` | {} |\n", cell(&v), cell(doc)));
        }
        out.push('\n');
    }
    out
}

/// Every law as it describes itself, each parameter with its value:
/// `law_params(name)` (the scenario's `[laws.<name>]`) over the law's
/// defaults. What `list` answers.
pub fn describe(law_params: impl Fn(&str) -> toml::Table) -> Vec<vocab::LawDescription> {
    REGISTRY
        .iter()
        .map(|l| {
            let mut params = (l.defaults)();
            params.extend(law_params(l.name));
            vocab::LawDescription {
                name: l.name,
                summary: l.summary,
                params: l
                    .param_docs
                    .iter()
                    .map(|(key, doc)| vocab::ParamDescription {
                        key,
                        value: params.get(*key).map(|v| v.to_string()),
                        doc,
                    })
                    .collect(),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_description_lists_every_law_with_the_scenario_s_value_over_the_default() {
        let mut over = toml::Table::new();
        over.insert("lambda".into(), toml::Value::Float(9.5));
        let d = describe(|name| {
            if name == "slotine-li" {
                over.clone()
            } else {
                toml::Table::new()
            }
        });
        assert_eq!(d.len(), REGISTRY.len());
        for (l, spec) in d.iter().zip(REGISTRY) {
            assert_eq!(l.name, spec.name);
            let keys: Vec<&str> = l.params.iter().map(|p| p.key).collect();
            let docs: Vec<&str> = spec.param_docs.iter().map(|(k, _)| *k).collect();
            assert_eq!(keys, docs, "{}: in the documentation's order", l.name);
        }
        let sl = d.iter().find(|l| l.name == "slotine-li").unwrap();
        let lambda = sl.params.iter().find(|p| p.key == "lambda").unwrap();
        assert_eq!(lambda.value.as_deref(), Some("9.5"));
    }

    /// The defaults and the documented keys are the same set for every law:
    /// `armctl list` shows each parameter once, with its value.
    #[test]
    fn every_law_documents_exactly_the_keys_it_has_defaults_for() {
        for l in REGISTRY {
            let d = (l.defaults)();
            let mut documented: Vec<&str> = l.param_docs.iter().map(|(k, _)| *k).collect();
            let mut defaulted: Vec<&str> = d.keys().map(|k| k.as_str()).collect();
            documented.sort_unstable();
            defaulted.sort_unstable();
            assert_eq!(documented, defaulted, "{}", l.name);
            assert!(
                build(l.name, &d, &crate::testutil::ctx()).is_ok(),
                "{}: its own defaults do not build",
                l.name
            );
        }
    }

    const BEGIN: &str = "<!-- law-parameters: begin";
    const END: &str = "<!-- law-parameters: end -->";

    /// docs/controllers.md carries the parameter table of every law between
    /// two markers; it must be what the registry renders now. On a mismatch
    /// the message has the text to paste (or run with
    /// `BLESS_DOCS=1 cargo test -p control-laws docs_table` to write it).
    #[test]
    fn docs_table_of_law_parameters_is_the_registry_s() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/controllers.md");
        let doc = std::fs::read_to_string(&path).expect("docs/controllers.md");
        let b = doc
            .find(BEGIN)
            .expect("no begin marker in docs/controllers.md");
        let b = b + doc[b..].find('\n').expect("begin marker line") + 1;
        let e = doc.find(END).expect("no end marker in docs/controllers.md");
        let (have, want) = (&doc[b..e], parameters_markdown());
        if have != want {
            if std::env::var_os("BLESS_DOCS").is_some() {
                let new = format!("{}{}{}", &doc[..b], want, &doc[e..]);
                std::fs::write(&path, new).expect("write docs/controllers.md");
                return;
            }
            panic!(
                "the law-parameter table in {} differs from the registry; between the markers it should read:\n\n{want}",
                path.display()
            );
        }
    }
}
