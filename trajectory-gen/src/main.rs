//! trajectory-gen: publishes the setpoint of every tick, stamped with the tick
//! it is for, `trajectory_gen.lead_ticks` ahead of need, so that the controller
//! finds the setpoint for its tick when it wakes.
//!
//! - realtime: follows the clock, waking every `batch_ticks` periods to top up.
//! - lockstep: serves the tick the plant is at: it wakes on each joint state
//!   and tops up to state.seq + lead.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{anyhow, bail};
use clap::Parser;
use iceoryx2::prelude::PortFactory;
use ipc_types::*;
use rt_timing::{now_ns, shutdown, sleep_until};
use scenario::cli::{init_logging, CommonArgs, Mode};
use scenario::TrajectorySummary;
use tracing::{error, info};
use trajectory::{tick_time, Trajectory, TrajectorySpec};

#[derive(Debug, Parser)]
#[command(
    name = "trajectory-gen",
    version,
    about = "Publishes the desired trajectory q_d, qd_d, qdd_d ahead of need",
    long_about = "Publishes the desired trajectory q_d, qd_d, qdd_d ahead of need.\n\n\
        Default: the [trajectory] of the scenario (the paper's q1d = 0.4 sin(0.4 pi t), \
        q2d = -0.5 sin(0.5 pi t)). Override with exactly one of --traj-sine, --traj-file, --traj-csv, --traj-min-jerk, --traj-random."
)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// q1d = A1 sin(W1 t), q2d = A2 sin(W2 t): "A1,W1,A2,W2" in rad and rad/s.
    #[arg(long, value_name = "A1,W1,A2,W2", allow_hyphen_values = true)]
    traj_sine: Option<String>,
    /// A TOML file with one [trajectory] table (kind = "sines" | "min-jerk" | "csv").
    #[arg(long, value_name = "PATH")]
    traj_file: Option<PathBuf>,
    /// Play back a CSV file (t,q1,q2 or t,q1,q2,qd1,qd2,qdd1,qdd2).
    #[arg(long, value_name = "PATH")]
    traj_csv: Option<PathBuf>,
    /// Minimum-jerk move "Q1,Q2,T0,D": from rest at the initial q to (Q1,Q2), starting at T0, lasting D s.
    #[arg(long, value_name = "Q1,Q2,T0,D", allow_hyphen_values = true)]
    traj_min_jerk: Option<String>,
    /// A reproducible random sum of sines from SEED: 3 terms per joint,
    /// |q_d| <= 0.8 rad, omega <= 4 rad/s (`kind = "random-sines"` with the
    /// campaign's envelope).
    #[arg(long, value_name = "SEED")]
    traj_random: Option<u64>,
    /// Ticks of lead (overrides trajectory_gen.lead_ticks).
    #[arg(long)]
    lead_ticks: Option<u32>,
    /// Write the generator's run summary here (JSON).
    #[arg(long, value_name = "PATH")]
    summary_json: Option<PathBuf>,
    /// Test only (tests/faults_controller.rs): "FROM,EVERY,COUNT" makes the
    /// setpoints of COUNT ticks, FROM, FROM + EVERY, ..., carry a NaN q_d1,
    /// so that a fault reaches the controller on the stream it follows.
    /// May be repeated. Not for use in a run.
    #[arg(long, value_name = "FROM,EVERY,COUNT", hide = true, value_parser = parse_nan_ticks)]
    test_nan_setpoints: Vec<NanTicks>,
}

/// Ticks whose setpoint `--test-nan-setpoints` spoils.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct NanTicks {
    from: u64,
    every: u64,
    count: u64,
}

impl NanTicks {
    fn contains(&self, tick: u64) -> bool {
        tick >= self.from
            && (tick - self.from).is_multiple_of(self.every)
            && (tick - self.from) / self.every < self.count
    }
}

fn parse_nan_ticks(s: &str) -> Result<NanTicks, String> {
    let v: Vec<u64> = s
        .split(',')
        .map(|x| x.trim().parse::<u64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{s:?}: want FROM,EVERY,COUNT (three whole numbers)"))?;
    match v[..] {
        [from, every, count] if every > 0 => Ok(NanTicks { from, every, count }),
        _ => Err(format!("{s:?}: want FROM,EVERY,COUNT with EVERY > 0")),
    }
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct TrajFile {
    trajectory: TrajectorySpec,
}

fn main() -> ExitCode {
    shutdown::install();
    init_logging();
    let cli = Cli::parse();
    scenario::cli::finish(run(&cli), cli.summary_json.as_deref())
}

/// The trajectory from the command line, else from the scenario.
fn trajectory_spec(
    cli: &Cli,
    scenario: &TrajectorySpec,
    q0: [f64; 2],
) -> anyhow::Result<TrajectorySpec> {
    let given = [
        cli.traj_sine.is_some(),
        cli.traj_file.is_some(),
        cli.traj_csv.is_some(),
        cli.traj_min_jerk.is_some(),
        cli.traj_random.is_some(),
    ];
    if given.iter().filter(|x| **x).count() > 1 {
        bail!(
            "give at most one of --traj-sine, --traj-file, --traj-csv, --traj-min-jerk, --traj-random"
        );
    }
    if let Some(seed) = cli.traj_random {
        return Ok(TrajectorySpec::random(seed));
    }
    if let Some(s) = &cli.traj_sine {
        return Ok(TrajectorySpec::parse_sine_arg(s)?);
    }
    if let Some(p) = &cli.traj_file {
        let text =
            std::fs::read_to_string(p).map_err(|e| anyhow!("--traj-file {}: {e}", p.display()))?;
        let f: TrajFile =
            toml::from_str(&text).map_err(|e| anyhow!("--traj-file {}: {e}", p.display()))?;
        return Ok(f.trajectory);
    }
    if let Some(p) = &cli.traj_csv {
        return Ok(TrajectorySpec::Csv {
            path: p.display().to_string(),
        });
    }
    if let Some(s) = &cli.traj_min_jerk {
        let v: Vec<f64> = s
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| anyhow!("--traj-min-jerk {s:?}: want Q1,Q2,T0,D (4 numbers)"))?;
        if v.len() != 4 {
            bail!("--traj-min-jerk {s:?}: want Q1,Q2,T0,D (4 numbers)");
        }
        return Ok(TrajectorySpec::MinJerk {
            q_start: q0,
            q_end: [v[0], v[1]],
            t_start: v[2],
            duration: v[3],
        });
    }
    Ok(scenario.clone())
}

struct Gen {
    traj: Trajectory,
    dt: f64,
    publisher: Pub<Setpoint>,
    ev: Wake,
    next: u64,
    published: u64,
    /// `--test-nan-setpoints` (empty in a run).
    spoil: Vec<NanTicks>,
}

impl Gen {
    /// Publishes setpoints `next..=upto`.
    fn top_up(&mut self, upto: u64) {
        if self.next > upto {
            return;
        }
        while self.next <= upto {
            let t = tick_time(self.next, self.dt);
            let s = self.traj.sample(t);
            let mut q_d: [f64; 2] = s.q.into();
            if self.spoil.iter().any(|n| n.contains(self.next)) {
                q_d[0] = f64::NAN;
            }
            send(
                &self.publisher,
                Setpoint {
                    seq: self.next,
                    t,
                    q_d,
                    qd_d: s.qd.into(),
                    qdd_d: s.qdd.into(),
                    flags: 0,
                    _pad: 0,
                },
            );
            self.next += 1;
            self.published += 1;
        }
        let _ = self.ev.notifier.notify();
    }
}

/// Lockstep hybrid: how far ahead of the plant's state the setpoints go, in
/// ticks: the controller's setpoint buffer less a margin (its subscriber and
/// its ring hold `SETPOINT_BUFFER`; more would overwrite unread ones).
const FAR_LEAD: u64 = SETPOINT_BUFFER as u64 - 16;
/// Lockstep hybrid: the nap between two looks at the plant's state. At 3-5
/// µs per tick the controller uses 200-350 setpoints per nap (with the timer
/// slack), well inside [`FAR_LEAD`]. Every wake preempts the plant or the
/// controller, whichever CPU it lands on, and a context switch costs about
/// as much as 30 setpoints here (`perf sched`, docs/benchmarks.md): so few,
/// long top-ups.
const HYBRID_NAP_NS: u64 = 1_000_000;

/// Why serving a lockstep run ended early (the summary's `exit` is "error: "
/// and this text).
#[derive(Debug, thiserror::Error)]
enum ServeError {
    #[error("no controller subscribed to setpoints within --peer-timeout")]
    NoController,
    #[error("the controller left before the end of the run (setpoints published up to tick {published_up_to})")]
    ControllerLeft { published_up_to: u64 },
    #[error("the plant published no state within --peer-timeout")]
    PlantSilent,
}

fn run(cli: &Cli) -> anyhow::Result<TrajectorySummary> {
    cli.common.check()?;
    let mut cfg = cli.common.scenario()?;
    if let Some(l) = cli.lead_ticks {
        cfg.trajectory_gen.lead_ticks = l;
        cfg.validate().map_err(|e| anyhow!("--lead-ticks: {e}"))?;
    }
    let spec = trajectory_spec(cli, &cfg.trajectory, cfg.initial.q)?;
    let traj = spec.build()?;
    let ns = Namespace::new(&cli.common.namespace)?;
    let node = create_node("trajectory-gen")?;
    // One trajectory per namespace: a second one would be a second setpoint stream.
    let _claim = claim_single_instance(&node, &ns, ROLE_TRAJECTORY)?;
    let sp_svc = setpoint_service(&node, &ns)?;
    let publisher = publisher(&sp_svc, &ns.service(topic::SETPOINT))?;
    let ev = topic_event(&node, &ns, topic::SETPOINT, false)?;
    let lead = cfg.trajectory_gen.lead_ticks as u64;
    let mut g = Gen {
        traj,
        dt: cfg.dt(),
        publisher,
        ev,
        next: 0,
        published: 0,
        spoil: cli.test_nan_setpoints.clone(),
    };
    if !g.spoil.is_empty() {
        info!(
            "trajectory-gen: NaN setpoints at {:?} (--test-nan-setpoints, a test)",
            g.spoil
        );
    }
    let ticks = cli.common.ticks(&cfg);
    info!(
        "trajectory-gen: namespace {ns}, {} mode, lead {lead} ticks, {spec:?}",
        cli.common.mode.as_str()
    );
    cli.common.rt_options().try_apply()?;
    let mut summary = TrajectorySummary {
        mode: cli.common.mode.as_str().into(),
        ..Default::default()
    };
    let res = match cli.common.mode {
        Mode::Lockstep => {
            // Serve the tick the plant is at: wake on its joint states.
            let st_svc = state_service(&node, &ns)?;
            let st_sub = subscriber(&st_svc, &ns.service(topic::JOINT_STATE), 1)?;
            // Hybrid hand-over: the plant notifies its states only when the
            // controller has blocked, so this process cannot wait for them; it
            // naps instead and keeps the controller's whole setpoint buffer
            // filled, far ahead, so it is needed only every ~100 ticks.
            let hybrid = cli.common.waiter().is_hybrid();
            let st_ev = topic_event(&node, &ns, topic::JOINT_STATE, !hybrid)?;
            let (lead, nap) = if hybrid {
                (lead.max(FAR_LEAD), HYBRID_NAP_NS)
            } else {
                (lead, 100_000_000)
            };
            info!(
                "trajectory-gen: lockstep hand-over {}, lead {lead} ticks",
                if hybrid { "hybrid" } else { "event" }
            );
            // Wait for the controller to subscribe: setpoints sent before would be lost.
            let t0 = now_ns();
            let mut res = Ok(());
            while sp_svc.dynamic_config().number_of_subscribers() == 0 {
                if shutdown::requested() {
                    break;
                }
                if now_ns() - t0 > cli.common.peer_timeout_ns() {
                    res = Err(ServeError::NoController);
                    break;
                }
                st_ev.wait_until(now_ns() + 10_000_000);
                if hybrid {
                    sleep_until(now_ns() + 1_000_000);
                }
            }
            if res.is_ok() {
                g.top_up(lead);
                let mut last_seen = now_ns();
                loop {
                    if shutdown::requested() {
                        break;
                    }
                    if hybrid {
                        sleep_until(now_ns() + nap);
                    } else {
                        st_ev.wait_until(now_ns() + nap);
                    }
                    let mut newest = None;
                    while let Ok(Some(s)) = st_sub.receive() {
                        newest = Some(*s);
                    }
                    // The plant's end-of-run state can be gone before this
                    // process sees it (a sample leaves with its publisher).
                    // The controller leaves only after it saw that state, so
                    // its leaving also ends the run: completed if every
                    // setpoint of the run went out, an error otherwise.
                    if newest.is_none() && sp_svc.dynamic_config().number_of_subscribers() == 0 {
                        if ticks.is_some_and(|n| g.next >= n) {
                            info!("trajectory-gen: the controller has left after the last setpoint: run over");
                        } else {
                            res = Err(ServeError::ControllerLeft {
                                published_up_to: g.next,
                            });
                        }
                        break;
                    }
                    match newest {
                        Some(s) => {
                            last_seen = now_ns();
                            if s.flags & FLAG_END_OF_RUN != 0 {
                                break;
                            }
                            g.top_up(s.seq + lead);
                        }
                        None if now_ns() - last_seen > cli.common.peer_timeout_ns() => {
                            res = Err(ServeError::PlantSilent);
                            break;
                        }
                        None => {}
                    }
                }
            }
            res
        }
        Mode::Realtime => {
            let period = cfg.period_ns();
            let start = cli.common.start_ns();
            let batch = cfg.trajectory_gen.batch_ticks as u64;
            // Tick j's setpoint goes out by start + (j - lead)·period.
            let mut wake = start.saturating_sub(lead * period);
            loop {
                sleep_until(wake);
                if shutdown::requested() {
                    break;
                }
                let now_tick = now_ns().saturating_sub(start) / period;
                let upto = now_tick + lead;
                g.top_up(ticks.map_or(upto, |n| upto.min(n)));
                if ticks.is_some_and(|n| now_tick >= n) {
                    break;
                }
                wake += batch * period;
            }
            Ok(())
        }
    };
    summary.setpoints_published = g.published;
    summary.exit = match res {
        Ok(()) => scenario::Exit::of_signal(shutdown::signal_name()),
        Err(e) => {
            error!("{e}");
            scenario::Exit::Error(e.to_string())
        }
    };
    info!(
        "trajectory-gen: published {} setpoints ({})",
        g.published, summary.exit
    );
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_ticks_are_from_every_count_and_bad_specs_are_refused() {
        let n = parse_nan_ticks("100,10,3").unwrap();
        let hit: Vec<u64> = (0..200).filter(|k| n.contains(*k)).collect();
        assert_eq!(hit, [100, 110, 120]);
        for bad in ["1,0,3", "1,2", "a,1,1", "1,2,3,4", "-1,1,1"] {
            assert!(parse_nan_ticks(bad).is_err(), "{bad}");
        }
    }
}
