//! Shared by the oracle tests: fixture files, models built as the fixtures say,
//! and the one definition of "relative error".
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use dynamics::{
    aba, compute_coriolis_matrix, compute_generalized_gravity, compute_joint_torque_regressor,
    compute_kinetic_energy, compute_potential_energy, crba, from_urdf_file, nonlinear_effects,
    rnea, ChainSpec, Data, Model, Payload,
};
use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;

/// The tolerance the issue sets for agreement with Pinocchio.
pub const TOL: f64 = 1e-10;
/// Relative error is taken against the reference quantity's largest entry,
/// but never against less than this (so that an all-but-zero quantity is held
/// to an absolute 1e-13, not to noise).
pub const SCALE_FLOOR: f64 = 1e-3;

/// `max_k |ours_k − ref_k| / max(max_k |ref_k|, SCALE_FLOOR)`: one number per
/// quantity (vector or matrix) per state, the ∞-norm relative error.
pub fn rel_err(ours: &[f64], reference: &[f64]) -> f64 {
    rel_err_of(ours, reference, 0.0)
}

fn max_abs(x: &[f64]) -> f64 {
    x.iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

/// As [`rel_err`], against `max(max_k |ref_k|, terms, SCALE_FLOOR)`: `terms`
/// is the size of what the quantity is a sum of, for a quantity that can
/// cancel to rounding (C·q̇ at a pose where the Coriolis terms oppose each
/// other), so that it is held to the rounding of its terms, not of nothing.
pub fn rel_err_of(ours: &[f64], reference: &[f64], terms: f64) -> f64 {
    assert_eq!(ours.len(), reference.len(), "length differs");
    let scale = max_abs(reference).max(terms).max(SCALE_FLOOR);
    ours.iter()
        .zip(reference)
        .map(|(a, b)| (a - b).abs())
        .fold(
            0.0f64,
            |m, e| if e.is_nan() { f64::INFINITY } else { m.max(e) },
        )
        / scale
}

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

#[derive(Debug, Clone, Deserialize)]
pub struct PayloadJson {
    pub mass: f64,
    pub com: [f64; 3],
    pub inertia: [f64; 6],
}

#[derive(Debug, Clone, Deserialize)]
pub struct Fixture {
    pub pinocchio: String,
    pub urdf: String,
    pub tip: String,
    pub nv: usize,
    pub joints: Vec<String>,
    pub armature: Vec<f64>,
    pub payload: Option<PayloadJson>,
    pub gravity: [f64; 3],
    pub pi: Vec<f64>,
    pub states: Vec<State>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct State {
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    pub qdd: Vec<f64>,
    pub tau_in: Vec<f64>,
    #[serde(rename = "M")]
    pub m: Vec<f64>,
    pub tau: Vec<f64>,
    pub g: Vec<f64>,
    pub cqd: Vec<f64>,
    pub qdd_aba: Vec<f64>,
    #[serde(rename = "Y")]
    pub y: Vec<f64>,
    #[serde(rename = "C")]
    pub c: Vec<f64>,
    pub kinetic: f64,
    pub potential: f64,
}

pub fn load_fixture(arm: &str) -> Fixture {
    let path = root().join(format!("dynamics/tests/fixtures/{arm}.json"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

pub fn payload_of(p: &PayloadJson) -> Payload {
    let [xx, xy, xz, yy, yz, zz] = p.inertia;
    Payload {
        mass: p.mass,
        com: Vector3::from(p.com),
        inertia: Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz),
    }
}

/// Our model of a fixture's arm, configured as Pinocchio's was.
pub fn model_for(
    urdf: &str,
    tip: &str,
    armature: &[f64],
    payload: Option<&PayloadJson>,
    gravity: [f64; 3],
) -> Model {
    let spec = ChainSpec {
        base: None,
        tip: Some(tip.to_string()),
    };
    let mut m = from_urdf_file(root().join(urdf), &spec).expect("shipped URDF builds");
    m.set_armature(armature).unwrap();
    m.set_gravity(Vector3::from(gravity)).unwrap();
    if let Some(p) = payload {
        m.set_payload(payload_of(p)).unwrap();
    }
    m
}

/// Our answers for one state, in the fixture's layout (row-major matrices).
pub struct Ours {
    pub m: Vec<f64>,
    pub tau: Vec<f64>,
    pub g: Vec<f64>,
    pub cqd: Vec<f64>,
    pub qdd_aba: Vec<f64>,
    pub y: Vec<f64>,
    pub c: Vec<f64>,
    pub kinetic: f64,
    pub potential: f64,
}

fn row_major(v: dynamics::MatView<'_>) -> Vec<f64> {
    let mut out = Vec::with_capacity(v.nrows() * v.ncols());
    for i in 0..v.nrows() {
        for j in 0..v.ncols() {
            out.push(v[(i, j)]);
        }
    }
    out
}

pub fn ours(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    tau_in: &[f64],
) -> Ours {
    let n = model.nv();
    let m = row_major(crba(model, data, q).unwrap());
    let tau = rnea(model, data, q, qd, qdd).unwrap().to_vec();
    let g = compute_generalized_gravity(model, data, q)
        .unwrap()
        .to_vec();
    let nle = nonlinear_effects(model, data, q, qd).unwrap().to_vec();
    let cqd = nle.iter().zip(&g).map(|(a, b)| a - b).collect();
    let qdd_aba = aba(model, data, q, qd, tau_in).unwrap().to_vec();
    let y = compute_joint_torque_regressor(model, data, q, qd, qdd).unwrap();
    // Pinocchio's Y has the 10 n inertial columns only
    let y = row_major(y.columns(0, 10 * n));
    let c = row_major(compute_coriolis_matrix(model, data, q, qd).unwrap());
    let kinetic = compute_kinetic_energy(model, data, q, qd).unwrap();
    let potential = compute_potential_energy(model, data, q).unwrap();
    Ours {
        m,
        tau,
        g,
        cqd,
        qdd_aba,
        y,
        c,
        kinetic,
        potential,
    }
}

/// Compares every quantity of one state; returns the worst (name, error).
pub fn compare(o: &Ours, s: &State) -> Vec<(&'static str, f64)> {
    // the reference's own M, C and g size the terms of τ = M q̈ + C q̇ + g
    let cqd_terms = max_abs(&s.c) * max_abs(&s.qd);
    let tau_terms = max_abs(&s.m) * max_abs(&s.qdd) + cqd_terms + max_abs(&s.g);
    vec![
        ("M", rel_err(&o.m, &s.m)),
        ("tau", rel_err_of(&o.tau, &s.tau, tau_terms)),
        ("g", rel_err(&o.g, &s.g)),
        ("C*qd", rel_err_of(&o.cqd, &s.cqd, cqd_terms)),
        ("ABA", rel_err(&o.qdd_aba, &s.qdd_aba)),
        ("Y", rel_err(&o.y, &s.y)),
        ("C", rel_err(&o.c, &s.c)),
        ("kinetic", rel_err(&[o.kinetic], &[s.kinetic])),
        // Σ m g z cancels where the bodies sit either side of the base's
        // height; g(q) (N·m, like the energy) is the size of its terms there
        (
            "potential",
            rel_err_of(&[o.potential], &[s.potential], max_abs(&s.g)),
        ),
    ]
}
