//! `recorder --namespace NS --output run.mcap`: records every topic of the
//! namespace until SIGINT/SIGTERM (or, with `--until-idle`, until the
//! system's processes are gone), then finalises the file. The launcher
//! starts it before the three processes (`--record PATH`) and stops it last.

use std::path::PathBuf;

use clap::Parser;

#[derive(Parser, Debug)]
#[command(version, about = "Record every topic of a namespace into an MCAP file")]
struct Cli {
    #[arg(long)]
    namespace: String,
    /// The MCAP file to write.
    #[arg(long, value_name = "PATH")]
    output: PathBuf,
    /// The launcher's run description (JSON, `recorder::RunMeta`).
    #[arg(long, value_name = "PATH")]
    run_json: Option<PathBuf>,
    /// Created once every subscriber exists.
    #[arg(long, value_name = "PATH")]
    ready_file: Option<PathBuf>,
    /// End when the system's processes are gone.
    #[arg(long)]
    until_idle: bool,
}

fn main() -> anyhow::Result<()> {
    rt_timing::shutdown::install();
    let cli = Cli::parse();
    let run = match &cli.run_json {
        Some(p) => Some(serde_json::from_str(&std::fs::read_to_string(p)?)?),
        None => None,
    };
    let report = recorder::record(&recorder::Options {
        namespace: cli.namespace,
        output: cli.output,
        run,
        ready_file: cli.ready_file,
        until_idle: cli.until_idle,
    })?;
    eprintln!(
        "recorder: {} ({}): {} messages, {} lost{}",
        report.path,
        report.stop,
        report.received.values().sum::<u64>(),
        report.total_lost(),
        if report.joined_late {
            ", joined late"
        } else {
            ""
        }
    );
    Ok(())
}
