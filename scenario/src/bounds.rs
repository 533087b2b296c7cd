//! What the simulated world can be: the ranges of the true arm's changeable
//! parameters (m_p, m20, v_i, C_i) that the plant can simulate at the
//! configured rate and substeps, and that its drives can hold. One function
//! ([`WorldBounds::of`]) derives them from the scenario; every source of a
//! change is checked against it: `[plant]` and `[[events]]` at load,
//! `armctl plant set` and a raw client of the `plant_control` service in
//! plant-sim (the zenoh gateway only forwards to that service).
//!
//! The derivations (docs/controllers.md, "What the plant can simulate"):
//!
//! - **Viscous friction (RK4's stability).** With the inertia J(q) and the
//!   viscous matrix V = diag(v1 + b, v2 + b) (b the brake's damping, which the
//!   safe state adds), the velocity obeys J q̈ = −V q̇ + (terms without q̇ or
//!   slow in it), whose eigenvalues are those of −J⁻¹V: real and ≤ 0
//!   (J⁻¹V is similar to V^½ J⁻¹ V^½ ⪰ 0). Classical RK4 keeps a real mode
//!   hλ stable only for |hλ| < 2.7853 (R(z) = 1 + z + z²/2 + z³/6 + z⁴/24,
//!   |R(−x)| = 1 at the root of x³ − 4x² + 12x − 24 = 0), h = 1/(rate_hz ·
//!   substeps). J(q) = J0 + m2 J_m(q) with J0 = diag(m1 l1² + J1 n1², J2 n2²)
//!   (the arm without link 2's mass, armatures included) and J_m ⪰ 0 (a point
//!   mass at the tip), so J ⪰ J0, J⁻¹ ⪯ J0⁻¹ and λ_max(J⁻¹V) ≤ max_i
//!   (v_i + b)/J0_ii for every q and every payload. Hence the range
//!   **h (v_i + b) / J0_ii < 2.7853**; it is tight as m2 → 0 (test
//!   `the_viscous_bound_is_where_a_real_rk4_step_turns_unstable`).
//! - **Payload (holding against gravity).** The drives' limit per joint τ_i
//!   (the plant's own `[actuator].tau_max` where it is smaller, otherwise the
//!   controller's `[safety].tau_max`) must hold the arm at rest at the worst
//!   q: max_q G1 = g (m1 l1 + m2 (l1 + l2)) (q1 = q1 + q2 = π/2) and max_q G2
//!   = g m2 l2, so **m2 = m20 + m_p ≤ min((τ1/g − m1 l1)/(l1 + l2), τ2/(g l2))**.
//! - **Coulomb friction.** A drive must be able to move its joint against it:
//!   **C_i < τ_i**.
//!
//! And the runaway test of a step that did not fail outright
//! ([`WorldBounds::runaway`]): under a torque held constant over the step
//! (zero-order hold) the true arm can gain no more energy than the torque
//! put in, E(k+1) − E(k) ≤ τᵀ(q(k+1) − q(k)) (friction only dissipates).

use arm_model::{ArmModel, ArmParams, PlantState};
use nalgebra::Vector2;

use crate::ScenarioConfig;

/// |R(−x)| = 1 for classical RK4 on the negative real axis at this x: the
/// real root of x³ − 4x² + 12x − 24 = 0.
pub const RK4_REAL_AXIS_LIMIT: f64 = 2.785293563405282;

/// Where a joint's drive limit comes from.
pub const TAU_SOURCES: [[&str; 2]; 2] = [
    ["safety.tau_max[0]", "safety.tau_max[1]"],
    ["actuator.tau_max[0]", "actuator.tau_max[1]"],
];

/// The ranges of the true arm's changeable parameters for one scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldBounds {
    /// The RK4 substep, s: 1/(rate_hz · substeps).
    pub h: f64,
    pub rate_hz: f64,
    pub substeps: u32,
    /// J0_ii: the smallest inertia joint i can have (no mass on link 2),
    /// kg·m²: m1 l1² + J1 n1², J2 n2².
    pub inertia_floor: [f64; 2],
    /// `plant_sim.brake_damping`: the safe state adds it to v_i.
    pub brake_damping: f64,
    /// v_i + brake_damping must stay below this, N·m·s/rad.
    pub viscous_max: [f64; 2],
    /// The drives' limit per joint, N·m, and the key it comes from.
    pub drive_limit: [f64; 2],
    pub drive_source: [&'static str; 2],
    /// m2 = m20 + m_p at most this per joint (gravity held at the worst q), kg.
    pub m2_max_joint: [f64; 2],
    /// The arm's fixed data the messages name.
    m1: f64,
    l1: f64,
    l2: f64,
    g: f64,
    /// Energy no step may create beyond the torque's work, J (see
    /// [`WorldBounds::runaway`]).
    pub runaway_energy_j: f64,
}

/// Relative slack of the runaway test, of |E| + |work|.
pub const RUNAWAY_REL: f64 = 1e-2;

/// A changeable parameter outside the range the plant can simulate or hold.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key} = {}: {rule}", show(*.value))]
pub struct BoundError {
    /// The key at fault (`mp`, `m20`, `v1`, ...).
    pub key: &'static str,
    pub value: f64,
    /// The bound it breaks, in the key's unit.
    pub bound: f64,
    /// The bound and where it comes from, in words.
    pub rule: String,
}

/// A number for a message: plain in [1e-3, 1e5), otherwise with an exponent
/// (1e308 is not 309 digits).
pub fn show(x: f64) -> String {
    if x == 0.0 || !x.is_finite() || (1e-3..1e5).contains(&x.abs()) {
        let s = format!("{x:.4}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    } else {
        format!("{x:.4e}")
    }
}

impl WorldBounds {
    /// The bounds for `cfg`'s rate, substeps, drive limits, brake and fixed
    /// arm data (m1, l1, l2, g, J_i, n_i; none of them changeable).
    pub fn of(cfg: &ScenarioConfig) -> Self {
        let p = &cfg.plant;
        let substeps = cfg.timing.substeps.max(1);
        let h = 1.0 / (cfg.timing.rate_hz * substeps as f64);
        let inertia_floor = [
            p.m1 * p.l1 * p.l1 + p.jm1 * p.n1 * p.n1,
            p.jm2 * p.n2 * p.n2,
        ];
        let b = cfg.plant_sim.brake_damping;
        let viscous_max = inertia_floor.map(|j0| RK4_REAL_AXIS_LIMIT * j0 / h);
        let mut drive_limit = cfg.safety.tau_max;
        let mut drive_source = TAU_SOURCES[0];
        if let Some(a) = cfg.actuator.tau_max {
            for j in 0..2 {
                if a[j] < drive_limit[j] {
                    drive_limit[j] = a[j];
                    drive_source[j] = TAU_SOURCES[1][j];
                }
            }
        }
        let m2_max_joint = if p.g > 0.0 {
            [
                (drive_limit[0] / p.g - p.m1 * p.l1) / (p.l1 + p.l2),
                drive_limit[1] / (p.g * p.l2),
            ]
        } else {
            [f64::INFINITY; 2]
        };
        // Coulomb friction against a drive at its limit changes a joint's
        // speed by at most 2 τ_i dt / J0_ii in a period whatever its sign
        // does (the sgn(q̇) chatter of an explicit integrator at rest); the
        // energy that chatter can fake, ½ J0 Δq̇², ten times over.
        let dt = 1.0 / cfg.timing.rate_hz;
        let runaway_energy_j = 10.0
            * (0..2)
                .map(|j| {
                    let dqd = 2.0 * drive_limit[j] * dt / inertia_floor[j];
                    0.5 * inertia_floor[j] * dqd * dqd
                })
                .sum::<f64>();
        Self {
            h,
            rate_hz: cfg.timing.rate_hz,
            substeps,
            inertia_floor,
            brake_damping: b,
            viscous_max,
            drive_limit,
            drive_source,
            m2_max_joint,
            m1: p.m1,
            l1: p.l1,
            l2: p.l2,
            g: p.g,
            runaway_energy_j,
        }
    }

    /// The largest m2 = m20 + m_p the drives hold, kg, and the joint (0-based)
    /// that sets it.
    pub fn m2_max(&self) -> (f64, usize) {
        if self.m2_max_joint[1] < self.m2_max_joint[0] {
            (self.m2_max_joint[1], 1)
        } else {
            (self.m2_max_joint[0], 0)
        }
    }

    /// The largest viscous friction of joint `j` (without the brake), N·m·s/rad
    /// (exclusive).
    pub fn v_max(&self, j: usize) -> f64 {
        self.viscous_max[j] - self.brake_damping
    }

    /// Checks the arm `p` against every range, the keys in `first` before
    /// the others (a change names the key it changed).
    pub fn check(&self, p: &ArmParams, first: &[&str]) -> Result<(), BoundError> {
        let keys = crate::PLANT_CHANGE_KEYS;
        let named = keys.iter().filter(|k| first.contains(k));
        for k in named.chain(keys.iter().filter(|k| !first.contains(k))) {
            self.check_key(p, k)?;
        }
        Ok(())
    }

    fn check_key(&self, p: &ArmParams, key: &'static str) -> Result<(), BoundError> {
        match key {
            "mp" | "m20" => self.check_mass(p, key),
            "v1" => self.check_viscous(0, p.v1),
            "v2" => self.check_viscous(1, p.v2),
            "c1" => self.check_coulomb(0, p.c1),
            _ => self.check_coulomb(1, p.c2),
        }
    }

    fn check_mass(&self, p: &ArmParams, key: &'static str) -> Result<(), BoundError> {
        let (m2_max, j) = self.m2_max();
        let m2 = p.m20 + p.mp;
        if m2 <= m2_max {
            return Ok(());
        }
        let (value, other, other_key) = if key == "mp" {
            (p.mp, p.m20, "m20")
        } else {
            (p.m20, p.mp, "mp")
        };
        let torque = if j == 0 {
            format!(
                "g (m1 l1 + m2 (l1 + l2)) = {} N·m (g = {}, m1 = {}, l1 = {}, l2 = {})",
                show(self.g * (self.m1 * self.l1 + m2 * (self.l1 + self.l2))),
                show(self.g),
                show(self.m1),
                show(self.l1),
                show(self.l2)
            )
        } else {
            format!(
                "g m2 l2 = {} N·m (g = {}, l2 = {})",
                show(self.g * m2 * self.l2),
                show(self.g),
                show(self.l2)
            )
        };
        Err(BoundError {
            key,
            value,
            bound: m2_max - other,
            rule: format!(
                "above its bound {} kg: with {other_key} = {}, m2 = m20 + mp = {} kg is more than the \
                 {} kg the drives can hold against gravity; at the worst q joint {} needs {torque}, \
                 beyond its drive limit {} N·m ({}) (docs/controllers.md, \"What the plant can simulate\")",
                show(m2_max - other),
                show(other),
                show(m2),
                show(m2_max),
                j + 1,
                show(self.drive_limit[j]),
                self.drive_source[j]
            ),
        })
    }

    fn check_viscous(&self, j: usize, v: f64) -> Result<(), BoundError> {
        let key = ["v1", "v2"][j];
        let bound = self.v_max(j);
        if v < bound {
            return Ok(());
        }
        let sum = if self.brake_damping > 0.0 {
            format!("({key} + brake_damping {})", show(self.brake_damping))
        } else {
            key.to_string()
        };
        let j0 = if j == 0 {
            "m1 l1² + J1 n1²"
        } else {
            "J2 n2²"
        };
        Err(BoundError {
            key,
            value: v,
            bound,
            rule: format!(
                "must be below {} N·m·s/rad, RK4's stability limit h·{sum}/J0 < {:.4} with \
                 h = {} s ({} Hz × {} substeps) and J0 = {j0} = {} kg·m², the smallest inertia \
                 joint {} has (docs/controllers.md, \"What the plant can simulate\")",
                show(bound),
                RK4_REAL_AXIS_LIMIT,
                show(self.h),
                show(self.rate_hz),
                self.substeps,
                show(self.inertia_floor[j]),
                j + 1
            ),
        })
    }

    fn check_coulomb(&self, j: usize, c: f64) -> Result<(), BoundError> {
        let key = ["c1", "c2"][j];
        let bound = self.drive_limit[j];
        if c < bound {
            return Ok(());
        }
        Err(BoundError {
            key,
            value: c,
            bound,
            rule: format!(
                "must be below {} N·m, joint {}'s drive limit ({}): a drive at its limit could \
                 not move the joint against it (docs/controllers.md, \"What the plant can simulate\")",
                show(bound),
                j + 1,
                self.drive_source[j]
            ),
        })
    }

    /// The energy a step from `before` to `after` under the torque `tau`
    /// (held over it) created beyond the torque's work, J, if that is more
    /// than the integrator's and the Coulomb chatter's share can explain:
    /// the integration ran away. `None` for a step the true arm could take.
    pub fn runaway(
        &self,
        model: &ArmModel,
        before: &PlantState,
        after: &PlantState,
        tau: &Vector2<f64>,
    ) -> Option<f64> {
        let energy =
            |s: &PlantState| model.kinetic_energy(&s.q, &s.qd) + model.potential_energy(&s.q);
        let (e0, e1) = (energy(before), energy(after));
        let work = tau.dot(&(after.q - before.q));
        let excess = e1 - e0 - work;
        let slack = RUNAWAY_REL * (e0.abs() + work.abs()) + self.runaway_energy_j;
        // a non-finite energy is a runaway too (the caller checks the state)
        if excess > slack || !excess.is_finite() {
            Some(excess)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests;
