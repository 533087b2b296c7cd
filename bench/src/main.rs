//! `bench-floor`: the timing floors of this machine, one JSON row per run.
//!
//! Every subcommand prints exactly one line on stdout:
//! `{"name","n","p50_ns","p99_ns","p999_ns","max_ns","cpu_pct","missed"}` (+ `"note"`).
//! `scripts/bench.sh` runs them in order and assembles the table.

mod pingpong;
mod row;
mod sys;
mod system;
mod timer;
mod transports;

use anyhow::Context;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Args, Parser, Subcommand, ValueEnum};
use rt_timing::WaitMode;

use pingpong::{run_echo, run_pinger, PingConfig, PingResult};
use row::Row;
use sys::{pin_to_cpu, EchoChild};

#[derive(Parser)]
#[command(
    name = "bench-floor",
    about = "Timing floors: ping-pong over each transport, bare timer loops"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Args, Clone)]
struct PingArgs {
    /// Measured round trips.
    #[arg(long, default_value_t = 100_000)]
    n: u64,
    /// Round trips discarded before measuring.
    #[arg(long, default_value_t = 1000)]
    warmup: u64,
    /// Hard bound on the run; fewer than `n` round trips are reported if hit.
    #[arg(long, default_value_t = 60.0)]
    max_seconds: f64,
    /// Suffix for the row name (`<name>-<tag>`), for a floor measured twice in one run.
    #[arg(long)]
    tag: Option<String>,
    /// One round trip every this many µs, busy-waiting in between (0: back
    /// to back). At the system's rate (1000 = 1 kHz) the floor pays the same
    /// cold caches as the system's one message per period.
    #[arg(long, default_value_t = 0)]
    interval_us: u64,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum IoxMode {
    Spin,
    Event,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum SockKind {
    Udp,
    Uds,
}

#[derive(Subcommand)]
enum Cmd {
    /// Two threads, bounded(1) crossbeam channels, both spinning on try_recv.
    CrossbeamPingpong(PingArgs),
    /// Two processes over iceoryx2 latest-value JointState services.
    Iceoryx2Pingpong {
        #[arg(long, value_enum)]
        mode: IoxMode,
        #[command(flatten)]
        ping: PingArgs,
    },
    /// Two processes over UDP on 127.0.0.1, busy-polling non-blocking receive.
    UdpPingpong(PingArgs),
    /// Two processes over a Unix datagram socket, busy-polling non-blocking receive.
    UdsPingpong(PingArgs),
    /// An absolute-deadline loop that does nothing: wake lateness and skipped periods.
    BareTimer {
        #[arg(long)]
        rate_hz: u32,
        #[arg(long)]
        wait: WaitMode,
        #[arg(long)]
        seconds: f64,
        #[arg(long, default_value_t = 80)]
        hybrid_margin_us: u64,
        /// Wakes discarded before measuring, in seconds.
        #[arg(long, default_value_t = 0.2)]
        warmup_seconds: f64,
        #[arg(long)]
        tag: Option<String>,
    },
    /// A row of the real system (plant-sim, trajectory-gen, controller-daemon):
    /// e2e-<rate>-<mode>[-<law>], wake-lateness-<rate>-<mode>,
    /// lockstep-sim-seconds-per-second[-<law>].
    System {
        #[arg(long)]
        row: String,
        /// Realtime rows: seconds of the run; lockstep: simulated seconds per run.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Lockstep rows: runs whose median is reported.
        #[arg(long, default_value_t = 3)]
        repeats: u32,
        /// Where plant-sim, trajectory-gen, controller-daemon and armctl are
        /// (default: next to this binary).
        #[arg(long)]
        bin_dir: Option<std::path::PathBuf>,
        /// CPUs of plant and daemon, "PLANT,DAEMON", "-" = unpinned
        /// (default: spin e2e 0,1; sleep/hybrid e2e 0,0; others -,-).
        #[arg(long, allow_hyphen_values = true)]
        pin: Option<String>,
        #[arg(long, default_value_t = 80)]
        hybrid_margin_us: u64,
        /// Wall time allowed past the expected end before all three are killed.
        #[arg(long, default_value_t = 20.0)]
        grace_seconds: f64,
        /// Suffix for the row name (`<row>-<tag>`), for a row measured again in one run.
        #[arg(long)]
        tag: Option<String>,
        /// Lockstep rows: the hand-over of the three (auto, hybrid, event).
        #[arg(long)]
        handshake: Option<String>,
    },
    /// (internal) echo side of iceoryx2-pingpong.
    #[command(hide = true)]
    Iceoryx2Echo {
        #[arg(long, value_enum)]
        mode: IoxMode,
        #[arg(long)]
        run_tag: String,
        #[arg(long)]
        cpu: usize,
        #[arg(long)]
        max_seconds: f64,
        #[arg(long)]
        parent_pid: u32,
    },
    /// (internal) echo side of udp-pingpong / uds-pingpong.
    #[command(hide = true)]
    SocketEcho {
        #[arg(long, value_enum)]
        kind: SockKind,
        /// UDP: the pinger's 127.0.0.1:port; UDS: the run tag of the abstract names.
        #[arg(long)]
        peer: String,
        #[arg(long)]
        cpu: usize,
        #[arg(long)]
        max_seconds: f64,
        #[arg(long)]
        parent_pid: u32,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.cmd {
        Cmd::CrossbeamPingpong(a) => crossbeam_pingpong(&a),
        Cmd::Iceoryx2Pingpong { mode, ping } => iceoryx2_pingpong(mode, &ping),
        Cmd::UdpPingpong(a) => socket_pingpong(SockKind::Udp, &a),
        Cmd::UdsPingpong(a) => socket_pingpong(SockKind::Uds, &a),
        Cmd::BareTimer {
            rate_hz,
            wait,
            seconds,
            hybrid_margin_us,
            warmup_seconds,
            tag,
        } => {
            if rate_hz == 0 || seconds <= 0.0 || seconds > 600.0 {
                Err(anyhow::anyhow!(
                    "--rate-hz must be > 0 and --seconds in (0, 600]"
                ))
            } else {
                Ok(timer::run(&timer::TimerConfig {
                    rate_hz,
                    mode: wait,
                    seconds,
                    hybrid_margin_ns: hybrid_margin_us * 1000,
                    warmup_seconds,
                })
                .tagged(tag.as_deref()))
            }
        }
        Cmd::System {
            row,
            seconds,
            repeats,
            bin_dir,
            pin,
            hybrid_margin_us,
            grace_seconds,
            tag,
            handshake,
        } => {
            let pin = match pin.as_deref().map(system::parse_pin).transpose() {
                Ok(p) => p,
                Err(e) => {
                    eprintln!("bench-floor: {e}");
                    return ExitCode::FAILURE;
                }
            };
            let cfg = system::SysConfig {
                row,
                seconds,
                repeats,
                bin_dir: bin_dir.unwrap_or_else(system::default_bin_dir),
                pin,
                hybrid_margin_us,
                grace_seconds,
                tag,
                handshake,
            };
            return match system::run(&cfg) {
                Ok(line) => {
                    println!("{line}");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("bench-floor system {}: {e}", cfg.row);
                    ExitCode::FAILURE
                }
            };
        }
        Cmd::Iceoryx2Echo {
            mode,
            run_tag,
            cpu,
            max_seconds,
            parent_pid,
        } => {
            return echo_exit(iceoryx2_echo(mode, &run_tag, cpu, max_seconds, parent_pid));
        }
        Cmd::SocketEcho {
            kind,
            peer,
            cpu,
            max_seconds,
            parent_pid,
        } => {
            return echo_exit(socket_echo(kind, &peer, cpu, max_seconds, parent_pid));
        }
    };
    match result {
        Ok(row) => {
            println!("{}", row.to_json());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("bench-floor: {e}");
            ExitCode::FAILURE
        }
    }
}

fn echo_exit(r: anyhow::Result<()>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("bench-floor echo: {e}");
            ExitCode::FAILURE
        }
    }
}

fn check(a: &PingArgs) -> anyhow::Result<PingConfig> {
    if a.n == 0 || a.max_seconds <= 0.0 || a.max_seconds > 600.0 {
        return Err(anyhow::anyhow!(
            "--n must be > 0 and --max-seconds in (0, 600]"
        ));
    }
    Ok(PingConfig {
        warmup: a.warmup,
        n: a.n,
        max_seconds: a.max_seconds,
        interval_ns: a.interval_us * 1000,
    })
}

fn to_row(name: &str, r: PingResult, note: String, tag: Option<&str>) -> Row {
    let note = if r.stopped_early {
        format!("{note}; stopped at --max-seconds before n round trips")
    } else {
        note
    };
    Row::from_histogram(name, &r.hist, r.cpu_pct, r.missed)
        .with_note(note)
        .tagged(tag)
}

/// The echo child's own bound: the parent's plus a margin for startup.
fn child_bound(cfg: &PingConfig) -> String {
    format!("{}", cfg.max_seconds + 10.0)
}

// ------------------------------------------------------------------ rows

fn crossbeam_pingpong(a: &PingArgs) -> anyhow::Result<Row> {
    let cfg = check(a)?;
    let (ping_tx, ping_rx) = crossbeam_channel::bounded(1);
    let (pong_tx, pong_rx) = crossbeam_channel::bounded(1);
    let bound = cfg.max_seconds + 10.0;
    let echo = std::thread::Builder::new()
        .name("echo".into())
        .spawn(move || {
            pin_to_cpu(1);
            let mut link = transports::ChannelLink {
                tx: pong_tx,
                rx: ping_rx,
            };
            run_echo(&mut link, None, bound);
        })
        .context("spawn echo thread")?;
    pin_to_cpu(0);
    let mut link = transports::ChannelLink {
        tx: ping_tx,
        rx: pong_rx,
    };
    let r = run_pinger(&mut link, &cfg, None);
    drop(link); // disconnects: the echo thread ends even on an error path
    let _ = echo.join();
    Ok(to_row(
        "crossbeam-pingpong",
        r?,
        "threads pinned to CPU 0 and CPU 1, spinning try_recv".into(),
        a.tag.as_deref(),
    ))
}

fn iceoryx2_pingpong(mode: IoxMode, a: &PingArgs) -> anyhow::Result<Row> {
    let cfg = check(a)?;
    let tag = sys::unique_tag();
    let (ping_ns, pong_ns) = transports::iox_namespaces(&tag)?;
    let (my_cpu, child_cpu, name, mode_s, note) = match mode {
        IoxMode::Spin => (0, 1, "iceoryx2-pingpong-spin", "spin", "processes pinned to CPU 0 and CPU 1, both busy-poll receive()".to_string()),
        IoxMode::Event => (
            0,
            0,
            "iceoryx2-pingpong-event",
            "event",
            "both processes pinned to CPU 0: notify after each send, receiver blocks on Listener::timed_wait; \
             on different vCPUs each hop pays the ~35-40 us wake of a halted vCPU on this VM"
                .to_string(),
        ),
    };
    pin_to_cpu(my_cpu);
    let event = mode == IoxMode::Event;
    // create our side first so the child only opens existing services
    let mut link = transports::IoxLink::open("bench-floor-ping", &ping_ns, &pong_ns, event)?;
    let mut child = EchoChild::spawn(&[
        "iceoryx2-echo".into(),
        "--mode".into(),
        mode_s.into(),
        "--run-tag".into(),
        tag.clone(),
        "--cpu".into(),
        child_cpu.to_string(),
        "--max-seconds".into(),
        child_bound(&cfg),
    ])
    .context("spawn echo")?;
    let r = run_pinger(&mut link, &cfg, Some(&mut child))?;
    child.finish(Duration::from_secs(2));
    drop(link);
    let (name, note) = if a.interval_us > 0 {
        (
            format!("{name}-every-{}us", a.interval_us),
            format!(
                "{note}; one round trip every {} us, the pinger busy-waits in between",
                a.interval_us
            ),
        )
    } else {
        (name.to_string(), note)
    };
    Ok(to_row(&name, r, note, a.tag.as_deref()))
}

fn iceoryx2_echo(
    mode: IoxMode,
    tag: &str,
    cpu: usize,
    max_seconds: f64,
    parent_pid: u32,
) -> anyhow::Result<()> {
    sys::child_die_with_parent(parent_pid);
    pin_to_cpu(cpu);
    let (ping_ns, pong_ns) = transports::iox_namespaces(tag)?;
    let mut link = transports::IoxLink::open(
        "bench-floor-echo",
        &pong_ns,
        &ping_ns,
        mode == IoxMode::Event,
    )?;
    run_echo(&mut link, Some(parent_pid), max_seconds);
    Ok(())
}

fn socket_pingpong(kind: SockKind, a: &PingArgs) -> anyhow::Result<Row> {
    let cfg = check(a)?;
    pin_to_cpu(0);
    let (name, kind_s) = match kind {
        SockKind::Udp => ("udp-pingpong", "udp"),
        SockKind::Uds => ("uds-pingpong", "uds"),
    };
    enum Pending {
        Udp(transports::UdpPinger),
        Uds(transports::UdsPinger),
    }
    let (pending, peer) = match kind {
        SockKind::Udp => {
            let (p, addr) = transports::UdpPinger::bind()?;
            (Pending::Udp(p), addr)
        }
        SockKind::Uds => {
            let tag = sys::unique_tag();
            (Pending::Uds(transports::UdsPinger::bind(&tag)?), tag)
        }
    };
    let mut child = EchoChild::spawn(&[
        "socket-echo".into(),
        "--kind".into(),
        kind_s.into(),
        "--peer".into(),
        peer,
        "--cpu".into(),
        "1".into(),
        "--max-seconds".into(),
        child_bound(&cfg),
    ])
    .context("spawn echo")?;
    let mut link = match pending {
        Pending::Udp(p) => p.accept(),
        Pending::Uds(p) => p.accept(),
    }
    .context("waiting for the echo's hello")?;
    let r = run_pinger(&mut link, &cfg, Some(&mut child))?;
    child.finish(Duration::from_secs(2));
    let note = match kind {
        SockKind::Udp => "127.0.0.1, ephemeral ports; processes pinned to CPU 0 and CPU 1, busy-poll non-blocking recv",
        SockKind::Uds => "abstract-namespace datagram socket; processes pinned to CPU 0 and CPU 1, busy-poll non-blocking recv",
    };
    Ok(to_row(name, r, note.into(), a.tag.as_deref()))
}

fn socket_echo(
    kind: SockKind,
    peer: &str,
    cpu: usize,
    max_seconds: f64,
    parent_pid: u32,
) -> anyhow::Result<()> {
    sys::child_die_with_parent(parent_pid);
    pin_to_cpu(cpu);
    let mut link = match kind {
        SockKind::Udp => transports::udp_echo(peer),
        SockKind::Uds => transports::uds_echo(peer),
    }?;
    run_echo(&mut link, Some(parent_pid), max_seconds);
    Ok(())
}
