//! The [`Model`]: what is fixed about the arm once it is built (from URDF, see
//! [`crate::urdf`]), plus the few values that may change at run time (payload,
//! armature, friction, gravity), each behind a validating setter.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::spatial::{Inertia, Motion, Se3};
use crate::MAX_JOINTS;

/// The joint types supported. A URDF `continuous` joint is a [`JointKind::Revolute`]
/// with infinite position limits (one angle, not Pinocchio's (cos, sin) pair).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    Revolute,
    Prismatic,
}

/// Limits of one joint, from the URDF `<limit>` (infinite where the URDF sets none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Position, rad or m.
    pub lower: f64,
    pub upper: f64,
    /// |q̇| bound, rad/s or m/s.
    pub velocity: f64,
    /// |τ| bound, N m or N.
    pub effort: f64,
}

impl Default for JointLimits {
    fn default() -> Self {
        Self {
            lower: f64::NEG_INFINITY,
            upper: f64::INFINITY,
            velocity: f64::INFINITY,
            effort: f64::INFINITY,
        }
    }
}

/// One moving joint and the body it moves (the joint's child link, with every
/// link fixed to it merged in).
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    pub name: String,
    /// The URDF child link whose frame is this body's frame.
    pub link: String,
    pub kind: JointKind,
    /// Unit axis in the joint (= body) frame.
    pub axis: Vector3<f64>,
    /// The joint frame at q = 0 in the parent body's frame (the base for joint 0).
    pub placement: Se3,
    pub limits: JointLimits,
}

/// A payload rigidly held by the tip link, in the tip link's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Payload {
    /// kg, ≥ 0.
    pub mass: f64,
    /// Centre of mass in the tip link's frame, m.
    pub com: Vector3<f64>,
    /// Rotational inertia about the centre of mass, in the tip link's axes, kg m².
    /// Zero for a point mass.
    pub inertia: Matrix3<f64>,
}

impl Payload {
    pub const NONE: Payload = Payload {
        mass: 0.0,
        com: Vector3::new(0.0, 0.0, 0.0),
        inertia: Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    };

    /// A point mass at `com`.
    pub fn point(mass: f64, com: Vector3<f64>) -> Payload {
        Payload {
            mass,
            com,
            inertia: Matrix3::zeros(),
        }
    }
}

/// Why an inertia is not one a rigid body can have (the rule of
/// docs/dynamics.md, "Which inertias are accepted").
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum InertiaError {
    #[error("a value is not finite")]
    NonFinite,
    #[error("negative mass {0} kg")]
    NegativeMass(f64),
    #[error("zero mass with a non-zero rotational inertia")]
    MasslessWithInertia,
    #[error("the inertia tensor is not symmetric (ixy, ixz, iyz read twice differ)")]
    NotSymmetric,
    #[error(
        "the rotational inertia is not positive definite: principal moments {0:?} kg m² \
         (only an exactly zero tensor, a point mass, may have zero moments)"
    )]
    NotPositiveDefinite([f64; 3]),
    #[error(
        "the principal moments {0:?} kg m² break the triangle inequality \
         (each must be at most the sum of the other two)"
    )]
    TriangleInequality([f64; 3]),
}

/// Relative slack of the triangle inequality, against the largest principal
/// moment: a thin disc sits exactly on the bound, and a URDF prints its
/// moments to a few digits.
pub const TRIANGLE_SLACK: f64 = 1e-9;

/// Checks mass and rotational inertia about the centre of mass (docs/dynamics.md):
/// - mass ≥ 0; a massless link must have a zero tensor (a pure frame);
/// - a zero tensor is a point mass, accepted (the paper's arm is point masses);
/// - any other tensor must be positive definite (smallest principal moment > 0)
///   and satisfy the triangle inequality λi ≤ λj + λk (with [`TRIANGLE_SLACK`]).
pub fn check_inertia(mass: f64, i_c: &Matrix3<f64>) -> Result<(), InertiaError> {
    if !mass.is_finite() || i_c.iter().any(|x| !x.is_finite()) {
        return Err(InertiaError::NonFinite);
    }
    if mass < 0.0 {
        return Err(InertiaError::NegativeMass(mass));
    }
    if *i_c != i_c.transpose() {
        return Err(InertiaError::NotSymmetric);
    }
    let zero = i_c.iter().all(|&x| x == 0.0);
    if zero {
        return Ok(());
    }
    if mass == 0.0 {
        return Err(InertiaError::MasslessWithInertia);
    }
    let mut l = SymmetricEigen::new(*i_c).eigenvalues;
    l.as_mut_slice().sort_by(|a, b| a.total_cmp(b));
    let l = [l[0], l[1], l[2]];
    if l[0] <= 0.0 {
        return Err(InertiaError::NotPositiveDefinite(l));
    }
    if l[2] > l[0] + l[1] + TRIANGLE_SLACK * l[2] {
        return Err(InertiaError::TriangleInequality(l));
    }
    Ok(())
}

/// A run-time setter refused its value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetError {
    #[error("{what}: {got} values given, the model has {want} joints")]
    WrongLength {
        what: &'static str,
        got: usize,
        want: usize,
    },
    #[error("{what} of joint {joint} = {value}: must be finite and >= 0")]
    Negative {
        what: &'static str,
        joint: String,
        value: f64,
    },
    #[error("payload: {0}")]
    Payload(InertiaError),
    #[error("payload centre of mass {0:?}: not finite")]
    PayloadCom([f64; 3]),
    #[error("gravity {0:?}: not finite")]
    Gravity([f64; 3]),
}

/// A serial arm: `nv` moving joints, joint `i`'s parent body is body `i − 1`
/// (body −1 is the fixed base). Built once; [`crate::Data`] holds every buffer
/// the algorithms write.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    pub(crate) name: String,
    /// The fixed link the chain starts from (its frame is the base frame).
    pub(crate) base_link: String,
    /// The link the payload is held by, and its frame in the last body's frame.
    pub(crate) tip_link: String,
    pub(crate) tip_placement: Se3,
    pub(crate) joints: Vec<Joint>,
    pub(crate) nv: usize,
    /// Per joint: motion subspace `S` in the body frame, `(axis, 0)` revolute,
    /// `(0, axis)` prismatic.
    pub(crate) s: [Motion; MAX_JOINTS],
    /// Per joint, the placement at q = 0 split for a cheap `R0 Rot(axis, q)`:
    /// `r0 − k0`, `k0 = R0 a aᵀ` and `R0 [a]×` (Rodrigues:
    /// `R0 Rot = cos q (R0 − k0) + k0 + sin q R0 [a]×`).
    pub(crate) rot_c: [Matrix3<f64>; MAX_JOINTS],
    pub(crate) rot_k: [Matrix3<f64>; MAX_JOINTS],
    pub(crate) rot_s: [Matrix3<f64>; MAX_JOINTS],
    pub(crate) kind: [JointKind; MAX_JOINTS],
    pub(crate) placement: [Se3; MAX_JOINTS],
    /// The bodies' inertias in their own frames, links fixed to them merged,
    /// the payload included on the last.
    pub(crate) inertia: [Inertia; MAX_JOINTS],
    /// The last body without the payload.
    pub(crate) tip_body_bare: Inertia,
    pub(crate) payload: Payload,
    /// `π_body = T π_tip` for the payload's parameters (see [`crate::payload_regressor`]).
    pub(crate) payload_t: nalgebra::SMatrix<f64, 10, 10>,
    /// Reflected rotor inertia n² J_m per joint (Pinocchio's `model.armature`).
    pub(crate) armature: [f64; MAX_JOINTS],
    /// `<dynamics damping>` (viscous, N m s/rad) and `friction` (Coulomb, N m).
    pub(crate) viscous: [f64; MAX_JOINTS],
    pub(crate) coulomb: [f64; MAX_JOINTS],
    /// Gravity in the base frame, m/s².
    pub(crate) gravity: Vector3<f64>,
}

/// Pinocchio's default gravity, in the base frame.
pub const DEFAULT_GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

impl Model {
    /// Number of moving joints (nq = nv: one number per joint).
    #[inline]
    pub fn nv(&self) -> usize {
        self.nv
    }

    /// The URDF `<robot name>`.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The fixed link the chain starts from; its frame is the base frame.
    pub fn base_link(&self) -> &str {
        &self.base_link
    }

    /// The link that holds the payload.
    pub fn tip_link(&self) -> &str {
        &self.tip_link
    }

    /// The tip link's frame in the last body's frame.
    pub fn tip_placement(&self) -> &Se3 {
        &self.tip_placement
    }

    /// The moving joints, base to tip (read-only: the algorithms' arrays are
    /// built from them once).
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    pub fn joint_names(&self) -> impl Iterator<Item = &str> {
        self.joints.iter().map(|j| j.name.as_str())
    }

    /// Body `i`'s inertia in its own frame (payload included on the last body).
    pub fn body_inertia(&self, i: usize) -> &Inertia {
        &self.inertia[i]
    }

    /// The index of the body the payload is attached to (the last one).
    pub fn tip_body(&self) -> usize {
        self.nv - 1
    }

    pub fn payload(&self) -> &Payload {
        &self.payload
    }

    pub fn armature(&self) -> &[f64] {
        &self.armature[..self.nv]
    }

    pub fn viscous(&self) -> &[f64] {
        &self.viscous[..self.nv]
    }

    pub fn coulomb(&self) -> &[f64] {
        &self.coulomb[..self.nv]
    }

    pub fn gravity(&self) -> Vector3<f64> {
        self.gravity
    }

    /// The standard parameters π (10 per body, Pinocchio's order, about each body
    /// frame's origin), then the viscous and the Coulomb coefficients per joint:
    /// `τ + friction = Y π + armature ⊙ q̈` (see [`crate::compute_joint_torque_regressor`]).
    pub fn parameters(&self) -> Vec<f64> {
        let n = self.nv;
        let mut p = Vec::with_capacity(12 * n);
        for b in &self.inertia[..n] {
            p.extend_from_slice(&b.to_dynamic_parameters());
        }
        p.extend_from_slice(self.viscous());
        p.extend_from_slice(self.coulomb());
        p
    }

    /// The payload held by the tip link. Allocation-free: safe to call between
    /// control ticks. Refused (model unchanged) if not physical.
    pub fn set_payload(&mut self, p: Payload) -> Result<(), SetError> {
        if p.com.iter().any(|x| !x.is_finite()) {
            return Err(SetError::PayloadCom([p.com.x, p.com.y, p.com.z]));
        }
        check_inertia(p.mass, &p.inertia).map_err(SetError::Payload)?;
        let in_tip = Inertia::from_com(p.mass, p.com, p.inertia);
        let in_body = self.tip_placement.act_inertia(&in_tip);
        self.inertia[self.nv - 1] = self.tip_body_bare.add(&in_body);
        self.payload = p;
        Ok(())
    }

    /// Reflected rotor inertia per joint (n² J_m; paper eq 41's J_i n_i²).
    pub fn set_armature(&mut self, a: &[f64]) -> Result<(), SetError> {
        self.set_per_joint("armature", a, |m| &mut m.armature)
    }

    /// Viscous and Coulomb friction coefficients per joint (eq 44).
    pub fn set_friction(&mut self, viscous: &[f64], coulomb: &[f64]) -> Result<(), SetError> {
        self.check_per_joint("viscous friction", viscous)?;
        self.check_per_joint("Coulomb friction", coulomb)?;
        self.set_per_joint("viscous friction", viscous, |m| &mut m.viscous)?;
        self.set_per_joint("Coulomb friction", coulomb, |m| &mut m.coulomb)
    }

    /// Gravity in the base frame (default (0, 0, −9.81) m/s²).
    pub fn set_gravity(&mut self, g: Vector3<f64>) -> Result<(), SetError> {
        if g.iter().any(|x| !x.is_finite()) {
            return Err(SetError::Gravity([g.x, g.y, g.z]));
        }
        self.gravity = g;
        Ok(())
    }

    fn check_per_joint(&self, what: &'static str, v: &[f64]) -> Result<(), SetError> {
        if v.len() != self.nv {
            return Err(SetError::WrongLength {
                what,
                got: v.len(),
                want: self.nv,
            });
        }
        for (j, &x) in self.joints.iter().zip(v) {
            if !(x.is_finite() && x >= 0.0) {
                return Err(SetError::Negative {
                    what,
                    joint: j.name.clone(),
                    value: x,
                });
            }
        }
        Ok(())
    }

    fn set_per_joint(
        &mut self,
        what: &'static str,
        v: &[f64],
        field: impl Fn(&mut Model) -> &mut [f64; MAX_JOINTS],
    ) -> Result<(), SetError> {
        self.check_per_joint(what, v)?;
        let n = self.nv;
        field(self)[..n].copy_from_slice(v);
        Ok(())
    }

    /// Joint `i`'s placement in its parent body at position `q` (Featherstone's
    /// `X_J X_T`, Pinocchio's `liMi`).
    #[inline(always)]
    pub(crate) fn joint_placement(&self, i: usize, q: f64) -> Se3 {
        match self.kind[i] {
            JointKind::Revolute => {
                let (s, c) = q.sin_cos();
                Se3 {
                    r: self.rot_c[i] * c + self.rot_k[i] + self.rot_s[i] * s,
                    p: self.placement[i].p,
                }
            }
            JointKind::Prismatic => {
                let pl = &self.placement[i];
                Se3 {
                    r: pl.r,
                    p: pl.p + pl.r * (self.s[i].v * q),
                }
            }
        }
    }

    /// Assembles a model from its parts (the URDF reader's last step; also the
    /// way to build one by hand in tests).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn assemble(
        name: String,
        base_link: String,
        tip_link: String,
        tip_placement: Se3,
        joints: Vec<Joint>,
        bodies: Vec<Inertia>,
        viscous: Vec<f64>,
        coulomb: Vec<f64>,
    ) -> Model {
        let n = joints.len();
        debug_assert!((1..=MAX_JOINTS).contains(&n) && bodies.len() == n);
        let mut m = Model {
            name,
            base_link,
            tip_link,
            tip_placement,
            joints,
            nv: n,
            s: [Motion::ZERO; MAX_JOINTS],
            rot_c: [Matrix3::zeros(); MAX_JOINTS],
            rot_k: [Matrix3::zeros(); MAX_JOINTS],
            rot_s: [Matrix3::zeros(); MAX_JOINTS],
            kind: [JointKind::Revolute; MAX_JOINTS],
            placement: [Se3::IDENTITY; MAX_JOINTS],
            inertia: [Inertia::ZERO; MAX_JOINTS],
            tip_body_bare: bodies[n - 1],
            payload: Payload::NONE,
            payload_t: crate::algorithms::payload_transform(&tip_placement),
            armature: [0.0; MAX_JOINTS],
            viscous: [0.0; MAX_JOINTS],
            coulomb: [0.0; MAX_JOINTS],
            gravity: DEFAULT_GRAVITY,
        };
        for (i, j) in m.joints.clone().iter().enumerate() {
            let a = j.axis;
            m.kind[i] = j.kind;
            m.placement[i] = j.placement;
            m.s[i] = match j.kind {
                JointKind::Revolute => Motion::new(a, Vector3::zeros()),
                JointKind::Prismatic => Motion::new(Vector3::zeros(), a),
            };
            let r0 = j.placement.r;
            let k0 = r0 * a * a.transpose();
            m.rot_c[i] = r0 - k0;
            m.rot_k[i] = k0;
            m.rot_s[i] = r0 * crate::spatial::skew(&a);
            m.inertia[i] = bodies[i];
            m.viscous[i] = viscous[i];
            m.coulomb[i] = coulomb[i];
        }
        m
    }
}
