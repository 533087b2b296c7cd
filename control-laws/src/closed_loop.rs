//! The in-process runner: the [`ControlCore`] driven by the integrator, in one
//! thread, without IPC. A lockstep run across the processes offers the core
//! the same states and setpoints and asks it for the same ticks, so the two
//! give bit-identical results (tested in `tests/core_identity.rs` for every
//! law).
//!
//! Also here: the closed form of the performance criterion of eqs 45-46 for
//! exact computed torque ([`closed_form_i`]).

use arm_model::{ArmModel, Plant, Theta};
use nalgebra::{Matrix2, Vector2};
use trajectory::{tick_time, Trajectory};

use crate::control_core::{
    Command, ControlCore, CoreConfig, CoreCounters, Event, LawBox, LawFault, MonotonicClock,
    SafeCause, SafetyCfg, SetpointSample, StateSample,
};
use crate::{Controller, LawContext, LawError};

pub use crate::control_core::{control_input, Metrics};

/// Everything an in-process run needs besides the law.
#[derive(Debug, Clone)]
pub struct RunSpec {
    pub plant_model: ArmModel,
    pub q0: Vector2<f64>,
    pub qd0: Vector2<f64>,
    pub dt: f64,
    pub substeps: u32,
    /// Control ticks to run (states 0..ticks are answered).
    pub ticks: u64,
    pub residual_from: u64,
    pub trajectory: Trajectory,
    /// Keep the time series (t, e, τ) for plots.
    pub record_series: bool,
}

/// A change of the simulated plant at a tick, for in-process runs
/// ([`run_guarded_with_plant_events`]): from state `tick` on (the step from
/// t_tick to t_tick+1 and every later one) the plant integrates with
/// `model`. State `tick` itself is the old plant's. A payload step at
/// t = 10 s at 1 kHz is `PlantEvent::payload(10_000, &true_model, 5.0)`.
/// The plant-sim process does the same from the scenario's `[[events]]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantEvent {
    pub tick: u64,
    pub model: ArmModel,
}

impl PlantEvent {
    /// `base` with its payload m_p replaced by `mp` (kg) from `tick` on.
    pub fn payload(tick: u64, base: &ArmModel, mp: f64) -> Self {
        let mut th = base.theta();
        th[0] = mp;
        Self {
            tick,
            model: base.with_theta(&th),
        }
    }
}

/// One row of a recorded time series.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeriesRow {
    pub t: f64,
    pub e: Vector2<f64>,
    pub tau: Vector2<f64>,
}

/// What happened in a run besides the figures, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum RunEvent {
    /// `law` failed and `fallback` took over at `tick`.
    Fallback {
        tick: u64,
        law: &'static str,
        fault: LawFault,
        fallback: &'static str,
    },
    /// `law` failed with no fallback: the core held from `tick`.
    NoFallback {
        tick: u64,
        law: &'static str,
        fault: LawFault,
    },
    SafeState {
        tick: u64,
        cause: SafeCause,
    },
    Swap {
        tick: u64,
        from: &'static str,
        to: &'static str,
    },
}

#[derive(Debug, Clone)]
pub struct RunResult {
    pub metrics: Metrics,
    /// θ̂ of the law that answered last, or, after a fallback to a law with
    /// none, the failed law's at its failure ([`ControlCore::theta_hat`]).
    pub theta_hat: Option<Theta>,
    pub series: Vec<SeriesRow>,
    /// The first failure of a law (tick, fault), if any.
    pub fault: Option<(u64, LawFault)>,
    /// The same, if the law returned an error ([`run`] stops at it).
    pub error: Option<(u64, LawError)>,
    /// The plant's integration failed (non-finite state) at this tick; the run
    /// stopped there.
    pub plant_failed: Option<u64>,
    pub events: Vec<RunEvent>,
    pub counters: CoreCounters,
    /// The safe state latched at the end, if any.
    pub latched: Option<SafeCause>,
    /// The law that answered last (after a fallback, the fallback).
    pub law: &'static str,
}

/// Runs `law` alone on the plant for `spec.ticks` ticks: the core with no
/// guard, no limit and no fallback ([`SafetyCfg::unguarded`]); the run stops
/// at the law's first failure. For the law unit tests and pretraining.
pub fn run(law: &mut dyn Controller, spec: &RunSpec) -> RunResult {
    let ctx = LawContext {
        true_model: spec.plant_model,
        nominal: spec.plant_model,
        kp: Vector2::zeros(),
        kv: Vector2::zeros(),
        dt: spec.dt,
    };
    let cfg = CoreConfig {
        safety: SafetyCfg::unguarded(),
        ctx,
        period_ns: (spec.dt * 1e9).round() as u64,
        residual_from: spec.residual_from,
        qdd: crate::control_core::QddSource::Measured,
    };
    drive(&cfg, Box::new(law), None, spec, Vec::new(), true, &[])
}

/// Runs `law` on the plant as the daemon does: the core with the scenario's
/// guard and limiter, `fallback` ready, and `commands` (scheduled swaps)
/// submitted in order, one whenever the core takes one. The run goes on after
/// a fault, as the daemon's does.
pub fn run_guarded<'l>(
    cfg: &CoreConfig,
    law: LawBox<'l>,
    fallback: Option<LawBox<'l>>,
    spec: &RunSpec,
    commands: Vec<Command<'l>>,
) -> RunResult {
    drive(cfg, law, fallback, spec, commands, false, &[])
}

/// [`run_guarded`] on a plant that changes during the run: `events` (in
/// tick order) replace the plant's model at their ticks (see [`PlantEvent`]).
pub fn run_guarded_with_plant_events<'l>(
    cfg: &CoreConfig,
    law: LawBox<'l>,
    fallback: Option<LawBox<'l>>,
    spec: &RunSpec,
    commands: Vec<Command<'l>>,
    events: &[PlantEvent],
) -> RunResult {
    drive(cfg, law, fallback, spec, commands, false, events)
}

fn drive<'l>(
    cfg: &CoreConfig,
    law: LawBox<'l>,
    fallback: Option<LawBox<'l>>,
    spec: &RunSpec,
    commands: Vec<Command<'l>>,
    stop_on_fault: bool,
    plant_events: &[PlantEvent],
) -> RunResult {
    let mut plant_events = plant_events.iter().peekable();
    let mut core = ControlCore::new(cfg, law, fallback, MonotonicClock);
    let mut plant = Plant::new(spec.plant_model, spec.q0, spec.qd0, spec.dt, spec.substeps);
    let mut series = Vec::with_capacity(if spec.record_series {
        spec.ticks as usize
    } else {
        0
    });
    let mut commands = commands.into_iter();
    let mut next_cmd = commands.next();
    let mut events = Vec::new();
    let mut fault = None;
    let mut plant_failed = None;
    for k in 0..spec.ticks {
        let t = tick_time(k, spec.dt);
        core.offer_setpoint(SetpointSample {
            tick: k,
            t,
            sp: spec.trajectory.sample(t),
        });
        core.offer_state(
            StateSample {
                seq: k,
                epoch: 0,
                t,
                stamp_ns: 0,
                state: plant.state,
            },
            false,
        );
        if core.accepts_command() {
            if let Some(c) = next_cmd.take() {
                if let Err(c) = core.submit(c) {
                    next_cmd = Some(c);
                } else {
                    next_cmd = commands.next();
                }
            }
        }
        let wake = rt_timing::now_ns();
        let Some(out) = core.tick(k, wake, wake) else {
            continue;
        };
        core.drain_events(|e| {
            let ev = match e {
                Event::Faulted {
                    tick,
                    law,
                    fault,
                    fallback,
                } => Some(RunEvent::Fallback {
                    tick,
                    law: law.name(),
                    fault,
                    fallback,
                }),
                Event::FaultNoFallback { tick, law, fault } => {
                    Some(RunEvent::NoFallback { tick, law, fault })
                }
                Event::SafeState { tick, cause } => Some(RunEvent::SafeState { tick, cause }),
                Event::SwapDone { tick, from, to, .. } => Some(RunEvent::Swap { tick, from, to }),
                _ => None,
            };
            if let Some(ev) = ev {
                events.push(ev);
            }
            Ok(())
        });
        if fault.is_none() {
            fault = events.iter().find_map(|e| match *e {
                RunEvent::Fallback { tick, fault, .. }
                | RunEvent::NoFallback { tick, fault, .. } => Some((tick, fault)),
                _ => None,
            });
        }
        if stop_on_fault && fault.is_some() {
            break;
        }
        if spec.record_series {
            series.push(SeriesRow {
                t: out.t,
                e: out.e,
                tau: out.tau,
            });
        }
        while let Some(ev) = plant_events.next_if(|e| e.tick <= k) {
            plant.model = ev.model;
        }
        if plant.step(&out.tau).is_err() {
            plant_failed = Some(k);
            break;
        }
    }
    let error = match fault {
        Some((k, LawFault::Failed(e))) => Some((k, e)),
        _ if plant_failed.is_some() => plant_failed.map(|k| (k, LawError::NonFinite)),
        _ => None,
    };
    RunResult {
        metrics: *core.metrics(),
        theta_hat: core.theta_hat(),
        series,
        fault,
        error,
        plant_failed,
        events,
        counters: core.counters(),
        latched: core.latched(),
        law: core.law().name(),
    }
}

/// Closed-form [I1, I2] over horizon T for the error dynamics ë + K_v ė + K_p e = 0
/// from e(0) = 0, ė(0) = ė0 (exact computed torque from rest on a trajectory with
/// q̇_d(0) = −ė0... i.e. ė0 = q̇_d(0) − q̇(0)).
///
/// With x = [e, ė], A = [[0, 1], [−K_p, −K_v]] and P solving AᵀP + PA = −diag(1, 0),
/// ∫₀ᵀ e² dt = x0ᵀ P x0 − x(T)ᵀ P x(T), x(T) = e^{AT} x0. P in closed form:
/// p12 = 1/(2K_p), p22 = 1/(2 K_p K_v), p11 = 1/(2K_v) + K_v/(2K_p).
pub fn closed_form_i(kp: Vector2<f64>, kv: Vector2<f64>, ed0: Vector2<f64>, t: f64) -> [f64; 2] {
    let mut out = [0.0; 2];
    for j in 0..2 {
        let (a, b) = (kp[j], kv[j]);
        let am = Matrix2::new(0.0, 1.0, -a, -b);
        let p = Matrix2::new(
            1.0 / (2.0 * b) + b / (2.0 * a),
            1.0 / (2.0 * a),
            1.0 / (2.0 * a),
            1.0 / (2.0 * a * b),
        );
        let x0 = Vector2::new(0.0, ed0[j]);
        let xt = (am * t).exp() * x0;
        out[j] = (x0.dot(&(p * x0)) - xt.dot(&(p * xt))) / t;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An estimating law that fails after 10 ticks.
    struct FailingEstimator(u64);
    impl Controller for FailingEstimator {
        fn name(&self) -> &'static str {
            "failing-estimator"
        }
        fn activate(&mut self, _: &crate::ControlInput) {}
        fn update(&mut self, _: &crate::ControlInput) -> Result<Vector2<f64>, LawError> {
            self.0 += 1;
            if self.0 > 10 {
                Err(LawError::Diverged)
            } else {
                Ok(Vector2::zeros())
            }
        }
        fn theta_hat(&self) -> Option<Theta> {
            Some(Theta::from([1.0, 2.0, 3.0, 4.0, 5.0]))
        }
    }

    /// A run whose estimating law fell back still reports the θ̂ it had, and
    /// the fallback with its tick.
    #[test]
    fn after_a_fallback_the_run_keeps_the_failed_law_s_theta_hat() {
        let c = crate::testutil::ctx();
        let cfg = CoreConfig {
            safety: SafetyCfg::default(),
            ctx: c,
            period_ns: 1_000_000,
            residual_from: 0,
            qdd: crate::control_core::QddSource::Measured,
        };
        let spec = RunSpec {
            plant_model: c.true_model,
            q0: Vector2::zeros(),
            qd0: Vector2::zeros(),
            dt: c.dt,
            substeps: 10,
            ticks: 100,
            residual_from: 0,
            trajectory: trajectory::TrajectorySpec::paper().build().unwrap(),
            record_series: false,
        };
        let fb = crate::build("pd", &toml::Table::new(), &c).unwrap();
        let r = run_guarded(&cfg, Box::new(FailingEstimator(0)), Some(fb), &spec, vec![]);
        assert_eq!(r.law, "pd");
        assert!(
            matches!(r.events[0], RunEvent::Fallback { tick: 10, .. }),
            "{:?}",
            r.events
        );
        assert_eq!(r.theta_hat, Some(Theta::from([1.0, 2.0, 3.0, 4.0, 5.0])));
    }

    /// The closed form against a fine numerical integration of the same ODE.
    #[test]
    fn closed_form_matches_numerical_integration_of_the_error_ode() {
        let (kp, kv, ed0) = (
            Vector2::new(50.0, 50.0),
            Vector2::new(6.0, 15.0),
            Vector2::new(0.5, -0.8),
        );
        let t = 2.0;
        let cf = closed_form_i(kp, kv, ed0, t);
        for j in 0..2 {
            let (mut e, mut ed, mut acc) = (0.0f64, ed0[j], 0.0);
            let h = 1e-5;
            for _ in 0..(t / h) as usize {
                acc += e * e * h;
                let edd = -kv[j] * ed - kp[j] * e;
                e += ed * h;
                ed += edd * h;
            }
            assert!(
                (acc / t / cf[j] - 1.0).abs() < 1e-3,
                "joint {j}: {} vs {}",
                acc / t,
                cf[j]
            );
        }
    }

    #[test]
    fn closed_form_for_the_paper_is_the_errata_figure() {
        // infinite-horizon value ė0²/(2 K_v K_p) / T, tails are e^-15 and below
        let ed0 = Vector2::new(
            0.4 * 0.4 * std::f64::consts::PI,
            -0.5 * 0.5 * std::f64::consts::PI,
        );
        let cf = closed_form_i(Vector2::new(50.0, 50.0), Vector2::new(6.0, 15.0), ed0, 5.0);
        assert!((cf[0] - ed0[0] * ed0[0] / 3000.0).abs() < 1e-9, "{cf:?}");
        assert!((cf[1] - ed0[1] * ed0[1] / 7500.0).abs() < 1e-9, "{cf:?}");
    }
}
