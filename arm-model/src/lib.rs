//! Planar two-link arm with payload, motor inertias and friction: the model of the
//! paper's section 4 (eqs 1, 41-44).
//!
//! The same code serves the plant (with the *true* parameters) and the controllers
//! (with the *nominal* ones). Everything is fixed-size nalgebra, so nothing here
//! allocates; the controllers call it from the control loop's hot path.
//!
//! Conventions (see `docs/controllers.md`):
//! - q = 0 is the arm hanging straight down (eq 43 uses sin q1, sin(q1+q2)), the
//!   stable equilibrium.
//! - The links are modelled as point masses at the link ends, which is what eq 41
//!   encodes: m2 = m20 + m_p sits at the end of link 2.
//! - θ = [m_p, v1, v2, C1, C2] (section 2.2) are the uncertain parameters.

mod params;
mod plant;

pub use params::{ArmParams, ParamError, THETA_NAMES};
pub use plant::{rk4_step, Plant, PlantState};

use nalgebra::{Matrix2, SMatrix, SVector, Vector2};

/// Number of uncertain parameters in θ = [m_p, v1, v2, C1, C2].
pub const N_THETA: usize = 5;
/// The parameter vector θ of section 2.2.
pub type Theta = SVector<f64, N_THETA>;
/// The regressor R(q, q̇, q̈) of eq 8: 2 joints × 5 parameters.
pub type Regressor = SMatrix<f64, 2, N_THETA>;

/// `sign()` as eq 44 uses it, with sign(0) = 0 so that an arm at rest feels no
/// Coulomb torque (the model has no stiction).
#[inline]
pub fn sgn(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// The arm's rigid-body model for one parameter set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmModel {
    pub p: ArmParams,
}

impl ArmModel {
    pub fn new(p: ArmParams) -> Self {
        Self { p }
    }

    /// Mass of link 2 with its payload, m2 = m20 + m_p.
    #[inline]
    pub fn m2(&self) -> f64 {
        self.p.m20 + self.p.mp
    }

    /// Inertia matrix J(q), eq 41 (including the reflected motor inertias J_i n_i²).
    #[inline]
    pub fn inertia(&self, q: &Vector2<f64>) -> Matrix2<f64> {
        self.inertia_at(q[1].cos())
    }

    /// J(q) from c2 = cos q2 (its only dependence on q).
    #[inline]
    fn inertia_at(&self, c2: f64) -> Matrix2<f64> {
        let p = &self.p;
        let m2 = self.m2();
        let j11 = p.l1 * p.l1 * (p.m1 + m2)
            + m2 * p.l2 * p.l2
            + 2.0 * m2 * p.l1 * p.l2 * c2
            + p.jm1 * p.n1 * p.n1;
        let j12 = m2 * p.l2 * p.l2 + m2 * p.l1 * p.l2 * c2;
        let j22 = m2 * p.l2 * p.l2 + p.jm2 * p.n2 * p.n2;
        Matrix2::new(j11, j12, j12, j22)
    }

    /// Time derivative of J(q) along q̇: only the cos q2 terms move.
    #[inline]
    pub fn inertia_dot(&self, q: &Vector2<f64>, qd: &Vector2<f64>) -> Matrix2<f64> {
        let p = &self.p;
        let d = -self.m2() * p.l1 * p.l2 * q[1].sin() * qd[1];
        Matrix2::new(2.0 * d, d, d, 0.0)
    }

    /// h = m2 l1 l2 sin q2, the factor of every Coriolis/centrifugal term.
    #[inline]
    fn h(&self, q: &Vector2<f64>) -> f64 {
        self.h_at(q[1].sin())
    }

    #[inline]
    fn h_at(&self, s2: f64) -> f64 {
        self.m2() * self.p.l1 * self.p.l2 * s2
    }

    /// V q̇ from h (see [`Self::coriolis_torque`]).
    #[inline]
    fn coriolis_torque_at(h: f64, qd: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new(
            -h * (2.0 * qd[0] * qd[1] + qd[1] * qd[1]),
            h * qd[0] * qd[0],
        )
    }

    /// V(q, q̇) exactly as printed in eq 42. Its product V q̇ is the right
    /// Coriolis/centrifugal torque, but the matrix is not the Christoffel one, so
    /// J̇ − 2V is *not* skew-symmetric (see [`Self::coriolis_christoffel`]).
    #[inline]
    pub fn coriolis_paper(&self, q: &Vector2<f64>, qd: &Vector2<f64>) -> Matrix2<f64> {
        let h = self.h(q);
        Matrix2::new(0.0, -h * (2.0 * qd[0] + qd[1]), h * qd[0], 0.0)
    }

    /// The Christoffel factorisation C(q, q̇) = h [[−q̇2, −(q̇1+q̇2)], [q̇1, 0]]: same
    /// product C q̇ as eq 42, and J̇ − 2C is skew-symmetric, which passivity-based
    /// laws (Slotine–Li) rely on.
    #[inline]
    pub fn coriolis_christoffel(&self, q: &Vector2<f64>, qd: &Vector2<f64>) -> Matrix2<f64> {
        let h = self.h(q);
        Matrix2::new(-h * qd[1], -h * (qd[0] + qd[1]), h * qd[0], 0.0)
    }

    /// The Coriolis/centrifugal torque V(q, q̇) q̇ (eq 42 times q̇).
    #[inline]
    pub fn coriolis_torque(&self, q: &Vector2<f64>, qd: &Vector2<f64>) -> Vector2<f64> {
        Self::coriolis_torque_at(self.h(q), qd)
    }

    /// Gravity G(q), eq 43.
    #[inline]
    pub fn gravity(&self, q: &Vector2<f64>) -> Vector2<f64> {
        self.gravity_at(q[0].sin(), (q[0] + q[1]).sin())
    }

    /// G from s1 = sin q1 and s12 = sin(q1 + q2).
    #[inline]
    fn gravity_at(&self, s1: f64, s12: f64) -> Vector2<f64> {
        let p = &self.p;
        let m2 = self.m2();
        Vector2::new(
            (p.m1 + m2) * p.g * p.l1 * s1 + m2 * p.g * p.l2 * s12,
            m2 * p.g * p.l2 * s12,
        )
    }

    /// Viscous + Coulomb friction F(q̇), eq 44.
    #[inline]
    pub fn friction(&self, qd: &Vector2<f64>) -> Vector2<f64> {
        let p = &self.p;
        Vector2::new(
            p.v1 * qd[0] + p.c1 * sgn(qd[0]),
            p.v2 * qd[1] + p.c2 * sgn(qd[1]),
        )
    }

    /// H(q, q̇) = V q̇ + G + F (the paper's shorthand before eq 2).
    #[inline]
    pub fn h_vec(&self, q: &Vector2<f64>, qd: &Vector2<f64>) -> Vector2<f64> {
        self.coriolis_torque(q, qd) + self.gravity(q) + self.friction(qd)
    }

    /// Inverse dynamics T = J(q) q̈ + H(q, q̇), eqs 1-2.
    #[inline]
    pub fn inverse_dynamics(
        &self,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
        qdd: &Vector2<f64>,
    ) -> Vector2<f64> {
        self.inertia(q) * qdd + self.h_vec(q, qd)
    }

    /// Forward dynamics q̈ = J(q)⁻¹ (T − H(q, q̇)). J is symmetric positive definite
    /// for any physical parameter set (validated in [`ArmParams::validate`]), so the
    /// closed-form 2×2 solve cannot divide by zero; it returns `None` only if the
    /// inputs were already non-finite.
    #[inline]
    pub fn forward_dynamics(
        &self,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
        tau: &Vector2<f64>,
    ) -> Option<Vector2<f64>> {
        // The plant's hot loop (41 calls per period): the same terms as
        // inertia(), h_vec(), with sin q2 and cos q2 taken once (one
        // sincos). Same operations in the same order, so bit for bit the
        // result of the composition (tested against the reference below).
        let (s2, c2) = q[1].sin_cos();
        let hv = Self::coriolis_torque_at(self.h_at(s2), qd)
            + self.gravity_at(q[0].sin(), (q[0] + q[1]).sin())
            + self.friction(qd);
        solve2(&self.inertia_at(c2), &(tau - hv))
    }

    /// [`Self::forward_dynamics`] as the composition of the named terms (the
    /// reference the written-out version is tested against).
    #[inline]
    pub fn forward_dynamics_reference(
        &self,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
        tau: &Vector2<f64>,
    ) -> Option<Vector2<f64>> {
        solve2(&self.inertia(q), &(tau - self.h_vec(q, qd)))
    }

    /// Regressor R(q, q̇, q̈) of eq 8, linear in θ = [m_p, v1, v2, C1, C2]:
    /// inverse_dynamics(θ) = known_part + R θ, where the known part is the
    /// same arm with m_p = 0 and no friction.
    #[inline]
    pub fn regressor(&self, q: &Vector2<f64>, qd: &Vector2<f64>, qdd: &Vector2<f64>) -> Regressor {
        let mut r = Regressor::zeros();
        r.set_column(0, &self.payload_column(q, qd, qdd));
        r[(0, 1)] = qd[0];
        r[(1, 2)] = qd[1];
        r[(0, 3)] = sgn(qd[0]);
        r[(1, 4)] = sgn(qd[1]);
        r
    }

    /// ∂T/∂m2 applied to (q, q̇, q̈): the regressor column of the payload. The
    /// dynamics are linear in m2, so this does not depend on the current m_p.
    #[inline]
    pub fn payload_column(
        &self,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
        qdd: &Vector2<f64>,
    ) -> Vector2<f64> {
        let p = &self.p;
        let (l1, l2, g) = (p.l1, p.l2, p.g);
        let c2 = q[1].cos();
        let s2 = q[1].sin();
        let s1 = q[0].sin();
        let s12 = (q[0] + q[1]).sin();
        let a11 = l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * c2;
        let a12 = l2 * l2 + l1 * l2 * c2;
        let a22 = l2 * l2;
        let hs = l1 * l2 * s2;
        Vector2::new(
            a11 * qdd[0] + a12 * qdd[1] - hs * (2.0 * qd[0] * qd[1] + qd[1] * qd[1])
                + g * l1 * s1
                + g * l2 * s12,
            a12 * qdd[0] + a22 * qdd[1] + hs * qd[0] * qd[0] + g * l2 * s12,
        )
    }

    /// The θ-free part of the dynamics, J_C q̈ + V_C q̇ + G_C + F_C of eq 8
    /// (this arm with m_p = 0 and all friction zero).
    #[inline]
    pub fn known_part(
        &self,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
        qdd: &Vector2<f64>,
    ) -> Vector2<f64> {
        self.with_theta(&Theta::zeros())
            .inverse_dynamics(q, qd, qdd)
    }

    /// θ = [m_p, v1, v2, C1, C2] of this parameter set.
    pub fn theta(&self) -> Theta {
        self.p.theta()
    }

    /// The same arm with θ replaced (the structure J_C, V_C, ... stays).
    #[inline]
    pub fn with_theta(&self, theta: &Theta) -> ArmModel {
        ArmModel {
            p: self.p.with_theta(theta),
        }
    }

    /// Kinetic energy ½ q̇ᵀ J(q) q̇ (motor rotors included).
    pub fn kinetic_energy(&self, q: &Vector2<f64>, qd: &Vector2<f64>) -> f64 {
        0.5 * qd.dot(&(self.inertia(q) * qd))
    }

    /// Potential energy whose gradient is G(q) of eq 43 (zero when hanging down).
    pub fn potential_energy(&self, q: &Vector2<f64>) -> f64 {
        let p = &self.p;
        let m2 = self.m2();
        (p.m1 + m2) * p.g * p.l1 * (1.0 - q[0].cos())
            + m2 * p.g * p.l2 * (1.0 - (q[0] + q[1]).cos())
    }
}

/// Solves the 2×2 system A x = b in closed form (Cramer). `None` when A is
/// singular or anything is non-finite.
#[inline]
pub fn solve2(a: &Matrix2<f64>, b: &Vector2<f64>) -> Option<Vector2<f64>> {
    let det = a[(0, 0)] * a[(1, 1)] - a[(0, 1)] * a[(1, 0)];
    if !det.is_finite() || det.abs() < 1e-300 {
        return None;
    }
    let x = Vector2::new(
        (a[(1, 1)] * b[0] - a[(0, 1)] * b[1]) / det,
        (a[(0, 0)] * b[1] - a[(1, 0)] * b[0]) / det,
    );
    if x[0].is_finite() && x[1].is_finite() {
        Some(x)
    } else {
        None
    }
}

#[cfg(test)]
mod tests;
