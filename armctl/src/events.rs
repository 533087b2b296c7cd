//! `armctl events`: the namespace's control events as they happen, one JSON
//! object per line — the same objects a recording's `/events` channel holds
//! (`recorder::json::event`), so a script reads a live stream, a remote one
//! (`--remote`, forwarded by `armctl gateway`) and a recording alike.
//!
//! `t` is null in a live stream: the daemon stamps its events with the tick
//! (and `stamp_ns`), and only a recording has the tick's time at hand.

use std::io::Write as _;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use iceoryx2::prelude::PortFactory as _;
use ipc_types::{topic, Namespace};

use crate::client::{NoAnswer, Target};

/// How often the local stream looks for new events: events are rare, a few
/// ms of delay is invisible, and the wait sleeps.
const POLL: Duration = Duration::from_millis(5);

#[derive(Debug, clap::Args)]
pub struct EventsArgs {
    /// Stop after this many events (default: until Ctrl-C, `--duration`, or
    /// the system stops).
    #[arg(long, value_name = "N")]
    pub count: Option<u64>,
    /// Stop after this many seconds.
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    #[command(flatten)]
    pub target: Target,
}

impl EventsArgs {
    /// When to stop waiting for more, if ever (`--duration`, checked).
    pub fn until(&self) -> anyhow::Result<Option<Instant>> {
        match self.duration {
            None => Ok(None),
            Some(s) if s.is_finite() && s > 0.0 => {
                Ok(Some(Instant::now() + Duration::from_secs_f64(s)))
            }
            Some(s) => anyhow::bail!("--duration {s}: must be a number of seconds > 0"),
        }
    }
    /// True once `n` events were printed, the time is up or Ctrl-C came.
    pub fn done(&self, n: u64, until: Option<Instant>) -> bool {
        self.count.is_some_and(|c| n >= c)
            || until.is_some_and(|u| Instant::now() >= u)
            || rt_timing::shutdown::requested()
    }
}

/// The local stream, read from the namespace's iceoryx2 `events` service.
pub fn local(a: EventsArgs) -> anyhow::Result<ExitCode> {
    rt_timing::shutdown::install();
    let until = a.until()?;
    let ns = Namespace::new(&a.target.namespace)?;
    // Only an existing system: opening the service would otherwise create it
    // and wait for a system that may never come.
    if !ipc_types::services_left(&ns).contains(&ns.service(topic::EVENTS)) {
        return Err(NoAnswer(format!(
            "no system runs in namespace {:?} (no {} service)",
            a.target.namespace,
            ns.service(topic::EVENTS)
        ))
        .into());
    }
    let node = ipc_types::create_node("armctl-events")?;
    let svc = ipc_types::events_service(&node, &ns)?;
    let sub = ipc_types::subscriber(&svc, &ns.service(topic::EVENTS), ipc_types::EVENTS_BUFFER)?;
    eprintln!(
        "armctl events: namespace {:?}, waiting for events (Ctrl-C stops)",
        a.target.namespace
    );
    let mut out = std::io::stdout().lock();
    let mut n = 0u64;
    let mut next_check = Instant::now();
    let mut stopped = false;
    while !a.done(n, until) {
        while let Some(e) = sub.receive().context("receive an event")? {
            out.write_all(&recorder::json::event(&e, f64::NAN))?;
            out.write_all(b"\n")?;
            n += 1;
            if a.done(n, until) {
                break;
            }
        }
        out.flush()?;
        if stopped {
            // the drain above took what was sent before the last publisher left
            eprintln!(
                "armctl events: the system of namespace {:?} stopped",
                a.target.namespace
            );
            break;
        }
        if Instant::now() >= next_check {
            next_check = Instant::now() + Duration::from_millis(200);
            stopped = svc.dynamic_config().number_of_publishers() == 0;
        }
        std::thread::sleep(POLL);
    }
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}
