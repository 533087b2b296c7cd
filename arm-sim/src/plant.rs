//! The simulated arm for any [`Model`]: forward dynamics by ABA, classical RK4
//! over `substeps` per control period with the torque held (zero-order hold),
//! friction and the URDF's effort limit at the joints.
//!
//! What the plant applies on a period with commanded torque τ:
//! - τ_sat,i = clamp(τ_i, −effort_i, effort_i) (the URDF `<limit effort>`;
//!   a drive cannot give more, so a law asking more is saturated here);
//! - q̈ = ABA(q, q̇, τ_sat − τ_f(q̇)) with τ_f the model's viscous and Coulomb
//!   friction (paper eq 44 per joint: v q̇ + C sgn q̇, sgn 0 = 0), the payload
//!   and armature in the model.
//!
//! Position and velocity limits are reported, not enforced: the URDF gives no
//! joint stop to simulate, and the controller's limit checks act on them.
//! Everything is preallocated in [`Plant::new`]; [`Plant::step`] allocates
//! nothing (tests/alloc_free.rs).

use dynamics::{aba, friction_torque, Data, DynamicsError, Model, Payload, SetError, MAX_JOINTS};

/// Joint state of the simulated arm, the first `dof` entries used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantState {
    pub dof: usize,
    pub q: [f64; MAX_JOINTS],
    pub qd: [f64; MAX_JOINTS],
    /// Acceleration at the end of the last period under the torque held over it.
    pub qdd: [f64; MAX_JOINTS],
}

impl PlantState {
    pub fn q(&self) -> &[f64] {
        &self.q[..self.dof]
    }
    pub fn qd(&self) -> &[f64] {
        &self.qd[..self.dof]
    }
    pub fn qdd(&self) -> &[f64] {
        &self.qdd[..self.dof]
    }
}

/// What one period did besides moving the arm: bit `i` is joint `i`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StepReport {
    /// The commanded torque was beyond the joint's effort limit and was clipped.
    pub saturated: u16,
    /// The joint ended the period outside its position limits.
    pub position_beyond: u16,
    /// The joint ended the period faster than its velocity limit.
    pub velocity_beyond: u16,
}

/// Why the plant could not be built or stepped. On a step error the state is
/// the last one that was finite.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    #[error("{what} has {got} values, the arm has {want} joints")]
    WrongLength {
        what: &'static str,
        got: usize,
        want: usize,
    },
    #[error("{what}[{joint}] = {value} is not finite")]
    NotFinite {
        what: &'static str,
        joint: usize,
        value: f64,
    },
    #[error("the period is {dt} s with {substeps} substeps: want dt > 0 and finite, substeps ≥ 1")]
    BadTiming { dt: f64, substeps: u32 },
    #[error("integration produced a non-finite state")]
    NonFiniteState,
    #[error("forward dynamics: {0}")]
    Dynamics(#[from] DynamicsError),
}

/// The simulated arm: true model, its workspace, state and schedule.
#[derive(Debug, Clone)]
pub struct Plant {
    model: Model,
    data: Data,
    state: PlantState,
    dt: f64,
    substeps: u32,
}

type Buf = [f64; MAX_JOINTS];

impl Plant {
    /// A plant at rest-or-moving state (q0, q̇0). `dt` is the control period
    /// (s), `substeps` the RK4 steps per period.
    pub fn new(
        model: Model,
        q0: &[f64],
        qd0: &[f64],
        dt: f64,
        substeps: u32,
    ) -> Result<Self, PlantError> {
        if !(dt > 0.0 && dt.is_finite()) || substeps == 0 {
            return Err(PlantError::BadTiming { dt, substeps });
        }
        let n = model.nv();
        let mut state = PlantState {
            dof: n,
            q: [0.0; MAX_JOINTS],
            qd: [0.0; MAX_JOINTS],
            qdd: [0.0; MAX_JOINTS],
        };
        for (what, src, dst) in [("q0", q0, &mut state.q), ("qd0", qd0, &mut state.qd)] {
            checked(what, src, n)?;
            dst[..n].copy_from_slice(src);
        }
        let data = Data::new(&model);
        let mut plant = Plant {
            model,
            data,
            state,
            dt,
            substeps,
        };
        let zero = [0.0; MAX_JOINTS];
        let (q, qd) = (plant.state.q, plant.state.qd);
        let mut qdd = [0.0; MAX_JOINTS];
        plant.accel(&q, &qd, &zero, &mut qdd)?;
        plant.state.qdd = qdd;
        Ok(plant)
    }

    pub fn model(&self) -> &Model {
        &self.model
    }
    pub fn state(&self) -> &PlantState {
        &self.state
    }
    pub fn dof(&self) -> usize {
        self.state.dof
    }
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// A new payload at the tip from the next period on (a world event).
    pub fn set_payload(&mut self, p: Payload) -> Result<(), SetError> {
        self.model.set_payload(p)
    }

    /// `tau` clipped at each joint's effort limit: what the drives give.
    pub fn saturate(&self, tau: &[f64], out: &mut [f64]) -> u16 {
        let mut mask = 0u16;
        for (i, j) in self.model.joints().iter().enumerate() {
            let e = j.limits.effort;
            out[i] = tau[i].clamp(-e, e);
            if out[i] != tau[i] {
                mask |= 1 << i;
            }
        }
        mask
    }

    /// One control period under `tau` held constant. On an error the state
    /// is left as it was.
    pub fn step(&mut self, tau: &[f64]) -> Result<StepReport, PlantError> {
        let n = self.state.dof;
        checked("tau", tau, n)?;
        let mut applied = [0.0; MAX_JOINTS];
        let saturated = self.saturate(tau, &mut applied[..n]);
        let h = self.dt / f64::from(self.substeps);
        let (mut q, mut qd) = (self.state.q, self.state.qd);
        for _ in 0..self.substeps {
            self.rk4(&mut q, &mut qd, &applied, h)?;
        }
        let mut qdd = [0.0; MAX_JOINTS];
        self.accel(&q, &qd, &applied, &mut qdd)?;
        if !(all_finite(&q[..n]) && all_finite(&qd[..n]) && all_finite(&qdd[..n])) {
            return Err(PlantError::NonFiniteState);
        }
        self.state.q = q;
        self.state.qd = qd;
        self.state.qdd = qdd;
        let mut report = StepReport {
            saturated,
            ..StepReport::default()
        };
        for (i, j) in self.model.joints().iter().enumerate() {
            if q[i] < j.limits.lower || q[i] > j.limits.upper {
                report.position_beyond |= 1 << i;
            }
            if qd[i].abs() > j.limits.velocity {
                report.velocity_beyond |= 1 << i;
            }
        }
        Ok(report)
    }

    /// q̈ = ABA(q, q̇, τ − τ_f(q̇)).
    fn accel(&mut self, q: &Buf, qd: &Buf, tau: &Buf, out: &mut Buf) -> Result<(), PlantError> {
        let n = self.state.dof;
        let mut net = [0.0; MAX_JOINTS];
        friction_torque(&self.model, &qd[..n], &mut net[..n])?;
        for i in 0..n {
            net[i] = tau[i] - net[i];
        }
        let qdd = aba(&self.model, &mut self.data, &q[..n], &qd[..n], &net[..n])?;
        out[..n].copy_from_slice(qdd);
        Ok(())
    }

    /// One classical RK4 step of length `h` of (q, q̇)' = (q̇, q̈).
    fn rk4(&mut self, q: &mut Buf, qd: &mut Buf, tau: &Buf, h: f64) -> Result<(), PlantError> {
        let n = self.state.dof;
        let (q0, v0) = (*q, *qd);
        let mut stage_q = q0;
        let mut stage_v = v0;
        let mut sum_q = [0.0; MAX_JOINTS];
        let mut sum_v = [0.0; MAX_JOINTS];
        let mut a = [0.0; MAX_JOINTS];
        // stage k: slope (stage_v, a) at (stage_q, stage_v); weights 1, 2, 2, 1
        for (k, w) in [(0, 1.0), (1, 2.0), (2, 2.0), (3, 1.0)] {
            self.accel(&stage_q, &stage_v, tau, &mut a)?;
            let step = if k < 2 { 0.5 * h } else { h };
            let (slope_q, slope_v) = (stage_v, a);
            for i in 0..n {
                sum_q[i] += w * slope_q[i];
                sum_v[i] += w * slope_v[i];
                if k < 3 {
                    stage_q[i] = q0[i] + slope_q[i] * step;
                    stage_v[i] = v0[i] + slope_v[i] * step;
                }
            }
        }
        for i in 0..n {
            q[i] = q0[i] + sum_q[i] * (h / 6.0);
            qd[i] = v0[i] + sum_v[i] * (h / 6.0);
        }
        Ok(())
    }
}

fn all_finite(x: &[f64]) -> bool {
    x.iter().all(|v| v.is_finite())
}

fn checked(what: &'static str, x: &[f64], n: usize) -> Result<(), PlantError> {
    if x.len() != n {
        return Err(PlantError::WrongLength {
            what,
            got: x.len(),
            want: n,
        });
    }
    match x.iter().position(|v| !v.is_finite()) {
        Some(joint) => Err(PlantError::NotFinite {
            what,
            joint,
            value: x[joint],
        }),
        None => Ok(()),
    }
}
