//! `bench-loan`: what iceoryx2 0.10's per-loan allocation costs a tick, and
//! whether a path within its API avoids it. Every pub-sub send (`loan_uninit`
//! then `send`, `loan`, `send_copy`) creates the sample's shared state with
//! `ArcThreadSafetyPolicy::new` (`Rc` for `ipc::Service`, `Arc` and a mutex
//! for `ipc_threadsafe::Service`), so each is timed here with the same
//! payload (a `TorqueCommand`, one subscriber attached with a buffer of 1 and
//! safe overflow, as the torque topic), its heap allocations counted, next to
//! a bare allocation of the same size and a blackboard entry update (a
//! latest-value store whose writer handle is reused: no per-update object).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use anyhow::Result;
use clap::Parser;
use iceoryx2::prelude::*;
use ipc_types::TorqueCommand;
use serde_json::json;

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards every call to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[derive(Parser, Debug)]
#[command(
    name = "bench-loan",
    about = "Cost of iceoryx2 0.10's per-loan allocation"
)]
struct Cli {
    /// Sends per variant and round.
    #[arg(long, default_value_t = 200_000)]
    n: u64,
    /// Rounds, interleaved across the variants (the median round is reported).
    #[arg(long, default_value_t = 7)]
    rounds: u32,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

fn cmd(k: u64) -> TorqueCommand {
    TorqueCommand {
        seq: k,
        tau: [k as f64, 1.0],
        ..Default::default()
    }
}

/// ns per call of `f` over `n` calls, and allocations per call.
fn time(n: u64, mut f: impl FnMut(u64)) -> (f64, f64) {
    let a0 = ALLOCS.load(Ordering::Relaxed);
    let t0 = Instant::now();
    for k in 0..n {
        f(k);
    }
    let ns = t0.elapsed().as_nanos() as f64 / n as f64;
    let a = (ALLOCS.load(Ordering::Relaxed) - a0) as f64 / n as f64;
    (ns, a)
}

/// A publisher and its one subscriber.
type Ports<S> = (
    iceoryx2::port::publisher::Publisher<S, TorqueCommand, ()>,
    iceoryx2::port::subscriber::Subscriber<S, TorqueCommand, ()>,
);

fn pubsub<S: iceoryx2::service::Service>(node: &Node<S>, name: &str) -> Result<Ports<S>> {
    let svc = node
        .service_builder(&name.try_into()?)
        .publish_subscribe::<TorqueCommand>()
        .subscriber_max_buffer_size(1)
        .history_size(1)
        .enable_safe_overflow(true)
        .open_or_create()?;
    let p = svc.publisher_builder().create()?;
    let s = svc.subscriber_builder().buffer_size(1).create()?;
    // connect the subscriber now, not inside the timed loop
    p.send_copy(cmd(0))?;
    while s.receive()?.is_some() {}
    Ok((p, s))
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let tag = format!("bench-loan-{}", std::process::id());
    let node = NodeBuilder::new().create::<ipc::Service>()?;
    let node_ts = NodeBuilder::new().create::<ipc_threadsafe::Service>()?;
    let node_local = NodeBuilder::new().create::<local::Service>()?;
    let (p, _s) = pubsub(&node, &format!("{tag}/ipc"))?;
    let (p_ts, _s_ts) = pubsub(&node_ts, &format!("{tag}/ts"))?;
    let (p_l, _s_l) = pubsub(&node_local, &format!("{tag}/local"))?;
    let bb = node
        .service_builder(&format!("{tag}/bb").as_str().try_into()?)
        .blackboard_creator::<u64>()
        .add::<TorqueCommand>(0, TorqueCommand::default())
        .create()?;
    let writer = bb.writer_builder().create()?;
    let entry = writer.entry::<TorqueCommand>(&0)?;
    let reader = bb.reader_builder().create()?;
    let _rentry = reader.entry::<TorqueCommand>(&0)?;

    let names = [
        "ipc loan_uninit+write+send",
        "ipc send_copy",
        "ipc_threadsafe send_copy",
        "local send_copy",
        "blackboard update_with_copy",
        "Box::new+drop (64 B)",
    ];
    let mut res: Vec<Vec<(f64, f64)>> = vec![Vec::new(); names.len()];
    for _ in 0..cli.rounds {
        res[0].push(time(cli.n, |k| {
            let s = p.loan_uninit().expect("loan");
            let _ = s.write_payload(cmd(k)).send();
        }));
        res[1].push(time(cli.n, |k| {
            let _ = p.send_copy(cmd(k));
        }));
        res[2].push(time(cli.n, |k| {
            let _ = p_ts.send_copy(cmd(k));
        }));
        res[3].push(time(cli.n, |k| {
            let _ = p_l.send_copy(cmd(k));
        }));
        res[4].push(time(cli.n, |k| entry.update_with_copy(cmd(k))));
        res[5].push(time(cli.n, |k| {
            let b = Box::new([k; 8]);
            std::hint::black_box(&b);
        }));
    }
    let med = |v: &[(f64, f64)]| {
        let mut ns: Vec<f64> = v.iter().map(|x| x.0).collect();
        ns.sort_by(|a, b| a.total_cmp(b));
        (ns[ns.len() / 2], ns[0], ns[ns.len() - 1], v[0].1)
    };
    let rows: Vec<_> = names
        .iter()
        .zip(&res)
        .map(|(n, v)| {
            let (m, lo, hi, a) = med(v);
            json!({"variant": n, "ns_median": m, "ns_min": lo, "ns_max": hi, "allocs_per_call": a})
        })
        .collect();
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    if cli.json {
        println!(
            "{}",
            json!({"n": cli.n, "rounds": cli.rounds, "load": load.trim(), "rows": rows})
        );
    } else {
        println!(
            "bench-loan: {} calls x {} rounds, TorqueCommand ({} B), 1 subscriber (buffer 1, safe overflow); load {}",
            cli.n,
            cli.rounds,
            core::mem::size_of::<TorqueCommand>(),
            load.trim()
        );
        println!(
            "{:<30} {:>10} {:>10} {:>10} {:>8}",
            "variant", "ns median", "min", "max", "allocs"
        );
        for r in &rows {
            println!(
                "{:<30} {:>10.1} {:>10.1} {:>10.1} {:>8.2}",
                r["variant"].as_str().unwrap_or(""),
                r["ns_median"].as_f64().unwrap_or(0.0),
                r["ns_min"].as_f64().unwrap_or(0.0),
                r["ns_max"].as_f64().unwrap_or(0.0),
                r["allocs_per_call"].as_f64().unwrap_or(0.0)
            );
        }
    }
    Ok(())
}
