//! fault-inject: publishes malformed (or deliberately extreme) messages into a
//! namespace, for the fault-handling tests of the plant and the controller.
//!
//! It joins the namespace's real services (the same builders as the processes),
//! so what it sends is exactly what a broken peer would send. It paces itself on
//! absolute deadlines (sleeping, never spinning), stops at --duration or on
//! SIGINT/SIGTERM, and prints one line with what it sent.

use std::process::ExitCode;

use clap::{Parser, ValueEnum};
use ipc_types::*;
use rt_timing::{now_ns, shutdown, sleep_until};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Topic {
    /// TorqueCommand on arm/<ns>/torque (what the plant reads).
    Torque,
    /// JointState on arm/<ns>/joint_state (what the controller reads).
    JointState,
    /// Setpoint on arm/<ns>/setpoint (what the controller reads).
    Setpoint,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Fault {
    /// Well-formed messages (torque: τ = --value on both joints).
    Valid,
    /// First payload value NaN (torque τ1, state q1, setpoint q_d1).
    Nan,
    /// +Inf and -Inf in the payload.
    Inf,
    /// Every message carries the same seq (--start-seq).
    DuplicateSeq,
    /// seq decreases by one per message, from --start-seq.
    DecreasingSeq,
    /// seq counts up, but of every five messages the third repeats the
    /// previous seq and the fifth goes three back: 2 in 5 not newer.
    Reordered,
    /// stamp_ns one second in the future (torque, joint-state).
    FutureStamp,
    /// Torque only: state_seq 1000 ahead of the newest joint state.
    FutureStateSeq,
    /// Torque only: well-formed but huge, τ = --value (default 1e4 N·m).
    Huge,
}

#[derive(Debug, Parser)]
#[command(
    name = "fault-inject",
    about = "Publish malformed JointState / Setpoint / TorqueCommand messages into a namespace",
    long_about = "Publish malformed JointState / Setpoint / TorqueCommand messages into a \
namespace at a given rate for a given time, through the namespace's real iceoryx2 services \
(and wake the topic's event after each message, as a real peer does).\n\n\
Torque messages follow the plant: unless --no-follow, each answers the newest joint state \
(state_seq = its seq) and is stamped now, so only the chosen defect is wrong. seq counts \
up from --start-seq by one per message, except for duplicate-seq (constant) and \
decreasing-seq (down by one).\n\n\
Examples:\n  fault-inject --namespace t1 --topic torque --fault nan --rate-hz 1000 --duration 2\n  \
fault-inject --namespace t1 --topic torque --fault huge --value 5000 --duration 1\n  \
fault-inject --namespace t1 --topic joint-state --fault decreasing-seq --start-seq 100000\n  \
fault-inject --namespace t1 --topic setpoint --fault reordered --start-seq 500\n\n\
Exit status: 0 after sending (also on SIGINT/SIGTERM), 1 if the namespace's services \
cannot be joined or the options do not fit together. Prints one line: \
`fault-inject: sent N <topic> messages (<fault>) in S s`."
)]
struct Cli {
    /// Namespace to inject into (as the processes' --namespace).
    #[arg(long, value_name = "NS")]
    namespace: String,
    /// Which message to publish.
    #[arg(long, value_enum)]
    topic: Topic,
    /// What is wrong with each message.
    #[arg(long, value_enum)]
    fault: Fault,
    /// Messages per second.
    #[arg(long, default_value_t = 1000.0, value_name = "HZ")]
    rate_hz: f64,
    /// How long to publish, s (0 = until SIGINT/SIGTERM).
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    duration: f64,
    /// Wait this long before the first message, s.
    #[arg(long, default_value_t = 0.0, value_name = "S")]
    delay: f64,
    /// Payload value: torque τ (valid: 0, huge: 1e4 if not given), or joint
    /// position / setpoint q for valid joint-state / setpoint messages.
    #[arg(long, value_name = "X", allow_negative_numbers = true)]
    value: Option<f64>,
    /// First seq.
    #[arg(long, default_value_t = 1, value_name = "N")]
    start_seq: u64,
    /// Torque: do not follow the plant's joint states; state_seq = --state-seq.
    #[arg(long)]
    no_follow: bool,
    /// Torque with --no-follow: the state_seq every message carries.
    #[arg(long, default_value_t = 0, value_name = "N")]
    state_seq: u64,
    /// Joint-state: the epoch field (default: a fresh value, like a new plant).
    #[arg(long, value_name = "N")]
    epoch: Option<u32>,
}

fn main() -> ExitCode {
    shutdown::install();
    let cli = Cli::parse();
    match run(&cli) {
        Ok(line) => {
            println!("{line}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("fault-inject: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: &Cli) -> Result<String, String> {
    if !(cli.rate_hz.is_finite() && cli.rate_hz > 0.0 && cli.rate_hz <= 100_000.0) {
        return Err(format!("--rate-hz {}: must be in (0, 100000]", cli.rate_hz));
    }
    if !(cli.duration.is_finite() && cli.duration >= 0.0) {
        return Err(format!("--duration {}: must be >= 0", cli.duration));
    }
    match (cli.topic, cli.fault) {
        (Topic::Setpoint, Fault::FutureStamp) => {
            return Err("--fault future-stamp: setpoints carry no stamp".into())
        }
        (Topic::JointState | Topic::Setpoint, Fault::FutureStateSeq | Fault::Huge) => {
            return Err(format!("--fault {:?}: torque only", cli.fault))
        }
        _ => {}
    }
    let ns = Namespace::new(&cli.namespace).map_err(|e| e.to_string())?;
    let node = create_node("fault-inject").map_err(|e| e.to_string())?;
    let period = (1e9 / cli.rate_hz) as u64;
    let n_max = if cli.duration > 0.0 {
        (cli.duration * cli.rate_hz).round().max(1.0) as u64
    } else {
        u64::MAX
    };
    let t0 = now_ns() + (cli.delay * 1e9) as u64;
    let seq_of = |i: u64| match cli.fault {
        Fault::DuplicateSeq => cli.start_seq,
        Fault::DecreasingSeq => cli.start_seq.saturating_sub(i),
        Fault::Reordered if i % 5 == 2 => (cli.start_seq + i).saturating_sub(1),
        Fault::Reordered if i % 5 == 4 => (cli.start_seq + i).saturating_sub(3),
        _ => cli.start_seq + i,
    };
    let stamp = || match cli.fault {
        Fault::FutureStamp => now_ns() + 1_000_000_000,
        _ => now_ns(),
    };
    let value = |bad: f64, good: f64| match cli.fault {
        Fault::Nan => [f64::NAN, good],
        Fault::Inf => [f64::INFINITY, f64::NEG_INFINITY],
        _ => [bad, bad],
    };
    let mut sent = 0u64;
    let mut i = 0u64;
    let pace = |i: u64| -> bool {
        if i >= n_max {
            return false;
        }
        sleep_until(t0 + i * period);
        !shutdown::requested()
    };
    match cli.topic {
        Topic::Torque => {
            let svc = torque_service(&node, &ns).map_err(|e| e.to_string())?;
            let p = publisher(&svc, &ns.service(topic::TORQUE)).map_err(|e| e.to_string())?;
            let ev = topic_event(&node, &ns, topic::TORQUE, false).map_err(|e| e.to_string())?;
            let st_svc = state_service(&node, &ns).map_err(|e| e.to_string())?;
            let st = subscriber(&st_svc, &ns.service(topic::JOINT_STATE), 1)
                .map_err(|e| e.to_string())?;
            let tau = cli
                .value
                .unwrap_or(if cli.fault == Fault::Huge { 1e4 } else { 0.0 });
            let mut newest = cli.state_seq;
            while pace(i) {
                if !cli.no_follow {
                    while let Ok(Some(s)) = st.receive() {
                        newest = s.seq;
                    }
                }
                let msg = TorqueCommand {
                    seq: seq_of(i),
                    state_seq: if cli.fault == Fault::FutureStateSeq {
                        newest + 1000
                    } else {
                        newest
                    },
                    stamp_ns: stamp(),
                    tau: value(tau, tau),
                    controller: LawName::new("fault-inject"),
                    flags: 0,
                    _pad: 0,
                };
                sent += send(&p, msg) as u64;
                let _ = ev.notifier.notify();
                i += 1;
            }
        }
        Topic::JointState => {
            let svc = state_service(&node, &ns).map_err(|e| e.to_string())?;
            let p = publisher(&svc, &ns.service(topic::JOINT_STATE)).map_err(|e| e.to_string())?;
            let ev =
                topic_event(&node, &ns, topic::JOINT_STATE, false).map_err(|e| e.to_string())?;
            let epoch = cli.epoch.unwrap_or((now_ns() as u32) | 1);
            let q = cli.value.unwrap_or(0.0);
            while pace(i) {
                let seq = seq_of(i);
                let msg = JointState {
                    seq,
                    stamp_ns: stamp(),
                    t: seq as f64 * 1e-3,
                    q: value(q, q),
                    qd: [0.0; 2],
                    qdd: [0.0; 2],
                    flags: 0,
                    epoch,
                };
                sent += send(&p, msg) as u64;
                let _ = ev.notifier.notify();
                i += 1;
            }
        }
        Topic::Setpoint => {
            let svc = setpoint_service(&node, &ns).map_err(|e| e.to_string())?;
            let p = publisher(&svc, &ns.service(topic::SETPOINT)).map_err(|e| e.to_string())?;
            let ev = topic_event(&node, &ns, topic::SETPOINT, false).map_err(|e| e.to_string())?;
            let q = cli.value.unwrap_or(0.0);
            while pace(i) {
                let seq = seq_of(i);
                let msg = Setpoint {
                    seq,
                    t: seq as f64 * 1e-3,
                    q_d: value(q, q),
                    qd_d: [0.0; 2],
                    qdd_d: [0.0; 2],
                    flags: 0,
                    _pad: 0,
                };
                sent += send(&p, msg) as u64;
                let _ = ev.notifier.notify();
                i += 1;
            }
        }
    }
    let secs = (now_ns().saturating_sub(t0)) as f64 / 1e9;
    Ok(format!(
        "fault-inject: sent {sent} {:?} messages ({:?}) in {secs:.3} s",
        cli.topic, cli.fault
    ))
}
