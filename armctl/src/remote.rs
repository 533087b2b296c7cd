//! `armctl --remote ENDPOINT ...`: the same commands through a gateway over
//! zenoh, with the same output and exit codes (docs/remote.md). This path
//! creates no iceoryx2 node: everything goes through the zenoh session.

use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{anyhow, bail, Context as _};
use gateway::client::{Remote, RemoteError};
use gateway::wire::{self, Reply, Request};
use ipc_types::api;
use ipc_types::{ControlRequest, PlantRequestKind, RequestKind, REQUEST_RESUME};

use crate::client::{Answer, NoAnswer, Target};
use crate::{Cmd, PlantCmd};

/// `armctl --remote E telemetry`: the gateway's telemetry stream, one JSON
/// object per line.
#[derive(Debug, clap::Args)]
pub struct TelemetryArgs {
    /// Stop after this many samples (default: until Ctrl-C).
    #[arg(long)]
    count: Option<u64>,
    #[command(flatten)]
    target: Target,
}

fn no_answer(e: RemoteError) -> anyhow::Error {
    match e {
        RemoteError::NoAnswer(m) => NoAnswer(m).into(),
        other => anyhow!(other),
    }
}

fn check_timeout(t: &Target) -> anyhow::Result<Duration> {
    if !(t.timeout.is_finite() && t.timeout > 0.0) {
        return Err(NoAnswer(format!("--timeout {}: must be > 0", t.timeout)).into());
    }
    Ok(Duration::from_secs_f64(t.timeout))
}

struct Conn {
    remote: Remote,
}

impl Conn {
    fn open(endpoint: &str, auth: Option<&Path>, t: &Target) -> anyhow::Result<Self> {
        let timeout = check_timeout(t)?;
        let auth = match auth {
            Some(f) => Some(gateway::auth::ClientAuth::load(f).context("--remote-auth")?),
            None => None,
        };
        let remote =
            Remote::open(endpoint, auth.as_ref(), &t.namespace, timeout).map_err(no_answer)?;
        Ok(Self { remote })
    }

    fn ask(&self, req: Request) -> anyhow::Result<Answer> {
        match self.remote.request(req).map_err(no_answer)? {
            Reply::Answer { ok, tick, text } => Ok(Answer { ok, text, tick }),
            Reply::NoAnswer { reason } => Err(NoAnswer(reason).into()),
        }
    }

    fn control(&self, r: ControlRequest) -> anyhow::Result<Answer> {
        self.ask(Request::control(&r, ""))
    }
}

fn answer(c: &Conn, r: ControlRequest) -> anyhow::Result<ExitCode> {
    let a = c.control(r)?;
    crate::say(&a);
    Ok(crate::exit(a.ok))
}

/// Runs `cmd` through the gateway at `endpoint`.
pub fn run(endpoint: &str, auth: Option<&Path>, cmd: Cmd) -> anyhow::Result<ExitCode> {
    let code = match cmd {
        Cmd::Status { json, target } => {
            let c = Conn::open(endpoint, auth, &target)?;
            let a = c.control(ControlRequest::new(RequestKind::Status, "", ""))?;
            if !a.ok {
                crate::say(&a);
            } else if json {
                println!("{}", a.text);
            } else if let Some(s) = crate::parse_reply::<api::Status>(&a, "status") {
                print!("{}", crate::render::status(&s));
            }
            crate::exit(a.ok)
        }
        Cmd::List {
            namespace, json, ..
        } => {
            let target = Target {
                namespace: namespace.unwrap_or_else(|| "default".into()),
                timeout: 2.0,
            };
            let c = Conn::open(endpoint, auth, &target)?;
            let a = c.control(ControlRequest::new(RequestKind::List, "", ""))?;
            if !a.ok {
                crate::say(&a);
            } else if json {
                println!("{}", a.text);
            } else if let Some(l) = crate::parse_reply::<api::List>(&a, "list") {
                print!("{}", crate::render::list(&l));
            }
            crate::exit(a.ok)
        }
        Cmd::Swap {
            law,
            set,
            resume,
            blend_ticks,
            target,
        } => {
            let c = Conn::open(endpoint, auth, &target)?;
            let mut r = ControlRequest::new(RequestKind::Swap, &law, &set.join("\n"));
            if resume {
                r.flags |= REQUEST_RESUME;
            }
            r.blend_ticks = blend_ticks;
            answer(&c, r)?
        }
        Cmd::Set { set, target } => {
            let c = Conn::open(endpoint, auth, &target)?;
            answer(
                &c,
                ControlRequest::new(RequestKind::Set, "", &set.join("\n")),
            )?
        }
        Cmd::Reset { target } => {
            let c = Conn::open(endpoint, auth, &target)?;
            answer(&c, ControlRequest::new(RequestKind::Reset, "", ""))?
        }
        Cmd::Stats { json, target } => {
            let c = Conn::open(endpoint, auth, &target)?;
            let text = c.remote.stats().map_err(no_answer)?;
            let snap: api::StatsSnapshot = serde_json::from_str(&text)
                .with_context(|| format!("the gateway's stats do not parse: {text}"))?;
            if json {
                println!("{}", serde_json::to_string(&snap)?);
            } else {
                print!("{}", crate::render::stats(&snap));
            }
            ExitCode::SUCCESS
        }
        Cmd::Monitor { count, target } => monitor(endpoint, auth, count, &target)?,
        Cmd::Telemetry(a) => telemetry(endpoint, auth, &a)?,
        Cmd::Events(a) => events(endpoint, auth, &a)?,
        Cmd::Plant { cmd } => {
            let (target, kind, text) = match cmd {
                PlantCmd::Set { set, target } => {
                    let text = set.join(" ");
                    if let Err(e) = scenario::PlantChange::parse(&text) {
                        eprintln!("armctl plant set: {e}");
                        return Ok(ExitCode::from(crate::REJECTED));
                    }
                    (target, PlantRequestKind::Set, text)
                }
                PlantCmd::Get { target } => (target, PlantRequestKind::Get, String::new()),
            };
            let c = Conn::open(endpoint, auth, &target)?;
            let a = c.ask(Request::plant(kind, &text, ""))?;
            crate::say(&a);
            crate::exit(a.ok)
        }
        Cmd::SaveState { .. } | Cmd::LoadState { .. } => bail!(
            "save-state and load-state name a file on the controller host: run them there, \
             not with --remote"
        ),
        other => bail!(
            "--remote applies to status, list, swap, set, reset, stats, monitor, telemetry \
             and plant; not to {}",
            format!("{other:?}")
                .split([' ', '(', '{'])
                .next()
                .unwrap_or("this command")
                .to_lowercase()
        ),
    };
    Ok(code)
}

/// Like the local monitor, from the gateway's stats publications.
fn monitor(
    endpoint: &str,
    auth: Option<&Path>,
    count: Option<u64>,
    target: &Target,
) -> anyhow::Result<ExitCode> {
    rt_timing::shutdown::install();
    let c = Conn::open(endpoint, auth, target)?;
    let sub = c.remote.subscribe(wire::topic::STATS).map_err(no_answer)?;
    let wait = check_timeout(target)? + Duration::from_secs(1);
    let mut n = 0;
    while count.is_none_or(|c| n < c) && !rt_timing::shutdown::requested() {
        let Some(sample) = recv_until(&sub, wait) else {
            if rt_timing::shutdown::requested() {
                break;
            }
            return Err(NoAnswer(format!(
                "no stats from namespace {:?} through {endpoint} within {} s",
                target.namespace,
                wait.as_secs_f64()
            ))
            .into());
        };
        let snap: api::StatsSnapshot =
            serde_json::from_slice(&sample.payload().to_bytes()).context("the gateway's stats")?;
        print!("\x1b[H\x1b[2J{}", crate::render::stats(&snap));
        println!(
            "(armctl monitor, namespace {} via {endpoint}; Ctrl-C to quit)",
            target.namespace
        );
        n += 1;
    }
    c.remote.close();
    Ok(ExitCode::SUCCESS)
}

/// The next sample within `wait`, looking at Ctrl-C every 100 ms.
fn recv_until(
    sub: &gateway::zenoh::pubsub::Subscriber<
        gateway::zenoh::handlers::FifoChannelHandler<gateway::zenoh::sample::Sample>,
    >,
    wait: Duration,
) -> Option<gateway::zenoh::sample::Sample> {
    let deadline = std::time::Instant::now() + wait;
    while std::time::Instant::now() < deadline && !rt_timing::shutdown::requested() {
        let step = deadline
            .saturating_duration_since(std::time::Instant::now())
            .min(Duration::from_millis(100));
        if let Ok(Some(s)) = sub.recv_timeout(step) {
            return Some(s);
        }
    }
    None
}

fn telemetry(endpoint: &str, auth: Option<&Path>, a: &TelemetryArgs) -> anyhow::Result<ExitCode> {
    use std::io::Write as _;
    rt_timing::shutdown::install();
    let c = Conn::open(endpoint, auth, &a.target)?;
    let sub = c
        .remote
        .subscribe(wire::topic::TELEMETRY)
        .map_err(no_answer)?;
    let wait = check_timeout(&a.target)?;
    let mut out = std::io::stdout().lock();
    let mut n = 0;
    while a.count.is_none_or(|c| n < c) && !rt_timing::shutdown::requested() {
        let Some(s) = recv_until(&sub, wait) else {
            if rt_timing::shutdown::requested() {
                break;
            }
            return Err(NoAnswer(format!(
                "no telemetry from namespace {:?} through {endpoint} within {} s",
                a.target.namespace, a.target.timeout
            ))
            .into());
        };
        out.write_all(&s.payload().to_bytes())?;
        out.write_all(b"\n")?;
        n += 1;
    }
    out.flush()?;
    drop(out);
    c.remote.close();
    Ok(ExitCode::SUCCESS)
}

/// `armctl --remote E events`: the gateway's forward of the namespace's
/// control events. Silence is normal (nothing happens), so no timeout
/// applies to it: `--timeout` bounds only reaching the gateway.
fn events(
    endpoint: &str,
    auth: Option<&Path>,
    a: &crate::events::EventsArgs,
) -> anyhow::Result<ExitCode> {
    use std::io::Write as _;
    rt_timing::shutdown::install();
    let until = a.until()?;
    let c = Conn::open(endpoint, auth, &a.target)?;
    let sub = c.remote.subscribe(wire::topic::EVENTS).map_err(no_answer)?;
    eprintln!(
        "armctl events: namespace {:?} through {endpoint}, waiting for events (Ctrl-C stops)",
        a.target.namespace
    );
    let mut out = std::io::stdout().lock();
    let mut n = 0;
    while !a.done(n, until) {
        let step = until.map_or(Duration::from_secs(1), |u| {
            u.saturating_duration_since(std::time::Instant::now())
        });
        if let Some(s) = recv_until(&sub, step) {
            out.write_all(&s.payload().to_bytes())?;
            out.write_all(b"\n")?;
            out.flush()?;
            n += 1;
        }
    }
    drop(out);
    c.remote.close();
    Ok(ExitCode::SUCCESS)
}

/// Without --remote: telemetry is only forwarded by a gateway.
pub fn local_telemetry(_a: TelemetryArgs) -> anyhow::Result<ExitCode> {
    bail!(
        "armctl telemetry reads a gateway's stream: give --remote ENDPOINT (on the controller \
         host, `armctl record` keeps every tick)"
    )
}
