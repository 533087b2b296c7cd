//! `armctl record --namespace NS PATH`: attach the recorder to a running
//! system (or one about to start) until Ctrl-C or until its processes are
//! gone. Attached mid-run it says so: the first ticks are not in the file,
//! and each publisher set up the new connection on its next send (on the
//! control thread, for torque and telemetry).

use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The namespace of the system to record.
    #[arg(long, value_name = "NS")]
    pub namespace: String,
    /// The MCAP file to write.
    pub path: PathBuf,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    rt_timing::shutdown::install();
    let report = recorder::record(&recorder::Options {
        namespace: a.namespace.clone(),
        output: a.path.clone(),
        run: None,
        ready_file: None,
        until_idle: true,
    })?;
    if report.joined_late {
        eprintln!(
            "armctl record: joined late: {} was already running (first recorded tick {}); \
             the file starts there, and replay needs a recording made from tick 0 \
             (launch.sh --record)",
            a.namespace,
            report.first_tick.map_or("none".into(), |t| t.to_string())
        );
    }
    println!(
        "recorded {}: {} messages ({}), {} lost, ended by {}",
        report.path,
        report.received.values().sum::<u64>(),
        report
            .received
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", "),
        report.total_lost(),
        report.stop
    );
    Ok(ExitCode::SUCCESS)
}
