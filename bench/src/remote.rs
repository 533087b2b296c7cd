//! `bench-remote --row NAME`: the remote rows (docs/remote.md). Starts a
//! realtime system and a read-only `armctl gateway` on loopback TCP, measures
//! through a zenoh client session (no iceoryx2 on this side), stops both, and
//! prints ONE JSON row like every bench row:
//! - `remote-status-rtt`: a remote `status` query, client to gateway to the
//!   daemon's control service and back;
//! - `remote-telemetry-latency`: gateway hands a telemetry sample to zenoh
//!   (`sent_ns`) to the client receiving it (both on CLOCK_MONOTONIC here).
//!   Its note adds daemon wake → remote receive.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _};
use clap::Parser;
use gateway::client::Remote;
use gateway::wire::{self, Reply, Request};
use ipc_types::{ControlRequest, RequestKind};
use rt_timing::{now_ns, Histogram};

#[path = "row.rs"]
#[allow(dead_code)]
mod row;

#[derive(Parser)]
struct Cli {
    /// remote-status-rtt or remote-telemetry-latency
    #[arg(long)]
    row: String,
    /// Folder with controller-daemon, plant-sim, trajectory-gen and armctl.
    #[arg(long)]
    bin_dir: PathBuf,
    /// Samples to take.
    #[arg(long, default_value_t = 500)]
    n: u64,
}

fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

fn measure(cli: &Cli) -> anyhow::Result<row::Row> {
    use launcher::{BinDir, Mode, Pinning, Stdout, SystemBuilder};
    let ns = format!("bench-remote-{}", std::process::id());
    let out = std::env::temp_dir().join(&ns);
    let _sys = SystemBuilder::new(&ns)
        .bin_dir(BinDir::unchecked(&cli.bin_dir))
        .out_dir(&out)
        .stdout(Stdout::Null)
        .pinning(Pinning::Off)
        .mode(Mode::Realtime)
        .duration(0.0)
        .controller("pd")
        .spawn()
        .context("start the system")?;
    let ep = format!("tcp/127.0.0.1:{}", free_port()?);
    // Dies with us, and is stopped (SIGTERM, then SIGKILL) when dropped.
    let _gw = launcher::Child::spawn(
        launcher::ChildSpec::new_tool(cli.bin_dir.join("armctl"))
            .args(["gateway", "--namespace", &ns, "--listen", &ep])
            .stdout(launcher::Output::Null)
            .stderr(launcher::Output::Null),
    )
    .context("start armctl gateway")?;
    let t0 = Instant::now();
    let remote = loop {
        match Remote::open(&ep, None, &ns, Duration::from_secs(2)) {
            Ok(r) => break r,
            Err(e) if t0.elapsed() > Duration::from_secs(15) => bail!("no gateway: {e}"),
            Err(_) => std::thread::sleep(Duration::from_millis(100)),
        }
    };
    let status = || {
        remote.request(Request::control(
            &ControlRequest::new(RequestKind::Status, "", ""),
            "",
        ))
    };
    // the gateway attaches to the daemon within a second of its services
    loop {
        match status() {
            Ok(Reply::Answer { ok: true, .. }) => break,
            _ if t0.elapsed() > Duration::from_secs(20) => {
                bail!("the gateway does not answer status")
            }
            _ => std::thread::sleep(Duration::from_millis(100)),
        }
    }
    let mut h = Histogram::new();
    let mut missed = 0;
    let cpu0 = cpu_ns();
    let w0 = Instant::now();
    let note = match cli.row.as_str() {
        "remote-status-rtt" => {
            for _ in 0..cli.n {
                let t = now_ns();
                match status() {
                    Ok(Reply::Answer { ok: true, .. }) => h.record(now_ns() - t),
                    _ => missed += 1,
                }
            }
            "remote `status` over loopback TCP: zenoh client → read-only gateway → daemon control service (its supervisor woken by the request, `ipc_types::control_wake`) → back; JSON both ways".to_string()
        }
        "remote-telemetry-latency" => {
            let sub = remote.subscribe(wire::topic::TELEMETRY)?;
            let mut wake = Histogram::new();
            while h.count() < cli.n {
                match sub.recv_timeout(Duration::from_secs(2)) {
                    Ok(Some(s)) => {
                        let now = now_ns();
                        let t: wire::Telemetry = serde_json::from_slice(&s.payload().to_bytes())?;
                        h.record(now.saturating_sub(t.sent_ns));
                        wake.record(now.saturating_sub(t.wake_ns));
                    }
                    _ => bail!("no telemetry within 2 s"),
                }
            }
            let w = wake.summary();
            format!(
                "gateway put (sent_ns) → remote receive, loopback TCP, 100 Hz decimated JSON; daemon wake → remote receive p50 {} p99 {} ns (adds the gateway's poll period)",
                w.p50, w.p99
            )
        }
        other => bail!("--row {other}: remote-status-rtt or remote-telemetry-latency"),
    };
    let cpu = (cpu_ns() - cpu0) as f64 / w0.elapsed().as_nanos() as f64 * 100.0;
    remote.close();
    let _ = std::fs::remove_dir_all(&out);
    Ok(row::Row::from_histogram(&cli.row, &h, cpu, missed).with_note(note))
}

/// CPU time of this process, ns.
fn cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid out-pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match measure(&cli) {
        Ok(r) => {
            println!("{}", serde_json::to_string(&r).expect("a row serializes"));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("bench-remote: {e:#}");
            ExitCode::FAILURE
        }
    }
}
