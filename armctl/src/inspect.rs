//! `armctl inspect run.mcap`: channels, message counts, duration, gaps
//! (missing sequence numbers per topic), the swaps and safe states in
//! order, and I1, I2 recomputed from the recorded errors, next to the run's
//! summary when the file holds it.

use std::path::PathBuf;
use std::process::ExitCode;

use recorder::read::{inspect, Inspection, Recording};

#[derive(Debug, clap::Args)]
pub struct Args {
    pub path: PathBuf,
    /// Machine-readable JSON (every float exact).
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let rec = Recording::open(&a.path)?;
    let i = inspect(&rec)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&i)?);
        return Ok(ExitCode::SUCCESS);
    }
    print(&a.path, &rec, &i)?;
    // Recomputed and recorded figures must agree; say so loudly if not.
    Ok(match agreement(&i) {
        Some(false) => ExitCode::FAILURE,
        _ => ExitCode::SUCCESS,
    })
}

/// Whether I1, I2 recomputed from the telemetry equal the run's summary,
/// bit for bit (None: no summary in the file).
pub fn agreement(i: &Inspection) -> Option<bool> {
    let s = i.controller_summary.as_ref()?;
    let same = |k: &str, v: f64| s[k].as_f64().map(f64::to_bits) == Some(v.to_bits());
    Some(
        same("i1", i.i1)
            && same("i2", i.i2)
            && same("max_abs_e1", i.max_abs_e1)
            && same("max_abs_e2", i.max_abs_e2)
            && s["ticks"].as_u64() == Some(i.ticks),
    )
}

fn print(path: &std::path::Path, rec: &Recording, i: &Inspection) -> anyhow::Result<()> {
    let run = rec.run().unwrap_or_default();
    let g = |k: &str| run.get(k).cloned().unwrap_or_default();
    println!("{}", path.display());
    println!(
        "run: {} {} in namespace {}, {} Hz, duration {} s; version {}",
        g("controller"),
        g("mode"),
        g("namespace"),
        g("rate_hz"),
        g("duration_s"),
        g("version")
    );
    println!(
        "recorded: {:.3} s of log time, t = {} .. {} s, {} ticks{}",
        i.duration_s,
        i.t_first,
        i.t_last,
        i.ticks,
        if g("joined_late") == "true" {
            " (joined late)"
        } else {
            ""
        }
    );
    println!("channels:");
    for c in &i.channels {
        println!(
            "  {:<14} {:>8} messages  {} ({})",
            c.topic, c.messages, c.schema, c.encoding
        );
    }
    println!("gaps (missing sequence numbers):");
    for (t, gap) in &i.gaps {
        let ranges: Vec<String> = gap
            .ranges
            .iter()
            .map(|[a, b]| {
                if a == b {
                    a.to_string()
                } else {
                    format!("{a}-{b}")
                }
            })
            .collect();
        println!(
            "  {:<14} {:>8}{}",
            t,
            gap.missing,
            if ranges.is_empty() {
                String::new()
            } else {
                format!("  ({})", ranges.join(", "))
            }
        );
    }
    if let Some(l) = i.recorder.get("lost") {
        println!(
            "lost by the recorder: {} per topic {l} (skipped controller periods: {})",
            i.recorder.get("lost_total").cloned().unwrap_or_default(),
            i.recorder
                .get("skipped_periods")
                .cloned()
                .unwrap_or_default()
        );
    }
    println!("events ({}):", i.events.len());
    for e in &i.events {
        let s = |k: &str| e[k].as_str().unwrap_or("").to_string();
        let what = match e["kind"].as_str().unwrap_or("") {
            "swap" => format!(
                "swap {} -> {}, torque step {}",
                s("from"),
                s("to"),
                e["torque_step"]
            ),
            "safe_state_entered" => format!("safe state entered: {}", s("cause")),
            "safe_state_exited" => format!("safe state left: {}", s("cause")),
            "swap_requested" => format!(
                "swap requested: {} (running {}) {}",
                s("law"),
                s("other"),
                s("detail")
            ),
            "swap_refused" => format!("swap to {} refused: {}", s("law"), s("detail")),
            "param_changed" => format!(
                "{} parameter {}: {} -> {}",
                s("law"),
                s("param"),
                e["old"],
                e["new"]
            ),
            "law_fault" => format!(
                "law {} failed ({}); {} took over",
                s("law"),
                s("detail"),
                s("other")
            ),
            "reset" => format!("reset: {} {}", s("key"), s("detail")),
            "takeover" => format!("takeover of {}: {}", s("key"), s("detail")),
            "plant_change" => format!(
                "plant {}: {} -> {} ({})",
                s("param"),
                e["old"],
                e["new"],
                s("detail")
            ),
            k => k.to_string(),
        };
        println!(
            "  tick {:>7}  t {:>9.3} s  {what}",
            e["tick"],
            e["t"].as_f64().unwrap_or(0.0)
        );
    }
    // `{:e}` prints the shortest digits that read back as the same f64.
    println!(
        "recomputed from the recorded errors: I1 = {:e}  I2 = {:e}  max|e1| = {:e}  max|e2| = {:e}",
        i.i1, i.i2, i.max_abs_e1, i.max_abs_e2
    );
    if let Some(s) = &i.controller_summary {
        let f = |k: &str| s[k].as_f64().unwrap_or(f64::NAN);
        println!(
            "the run's summary:                  I1 = {:e}  I2 = {:e}  max|e1| = {:e}  max|e2| = {:e}  ({} ticks)",
            f("i1"),
            f("i2"),
            f("max_abs_e1"),
            f("max_abs_e2"),
            s["ticks"]
        );
        match agreement(i) {
            Some(true) => println!("equal, bit for bit"),
            _ => println!("DIFFERENT: the recording misses ticks or values (see gaps and lost)"),
        }
    }
    Ok(())
}
