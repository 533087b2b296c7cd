//! `armctl model --urdf PATH --q …`: a URDF arm's dynamics at one state, for
//! people to check a model, and anyone to check ours against another library
//! (tests/oracle/pin_model.py prints Pinocchio's answer in the same JSON).
//! Friction is left out of everything printed, as in M, C and g.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context as _};
use dynamics::{
    aba, compute_generalized_gravity, compute_joint_torque_regressor, crba, from_urdf_file,
    nonlinear_effects, rnea, ChainSpec, Data, MatView, Model, Payload,
};
use nalgebra::Vector3;
use serde_json::{json, Value};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The URDF file (a serial chain of revolute/continuous/prismatic joints).
    #[arg(long, value_name = "PATH")]
    pub urdf: PathBuf,
    /// The fixed link the chain starts from (default: the URDF's root).
    #[arg(long, value_name = "LINK")]
    pub base: Option<String>,
    /// The link holding the payload (default: the last moving joint's child).
    #[arg(long, value_name = "LINK")]
    pub tip: Option<String>,
    /// A point-mass payload at the tip link's origin, kg.
    #[arg(
        long,
        value_name = "KG",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub payload: f64,
    /// Reflected rotor inertia n² J_m per joint, kg m² (default: zero).
    #[arg(
        long,
        value_name = "A,...",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    pub armature: Option<Vec<f64>>,
    /// Joint positions, rad or m (one per joint, comma-separated).
    #[arg(
        long,
        value_name = "Q,...",
        value_delimiter = ',',
        allow_hyphen_values = true,
        required = true
    )]
    pub q: Vec<f64>,
    /// Joint velocities (default: zero).
    #[arg(
        long,
        value_name = "QD,...",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    pub qd: Option<Vec<f64>>,
    /// Joint accelerations (default: zero).
    #[arg(
        long,
        value_name = "QDD,...",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    pub qdd: Option<Vec<f64>>,
    /// Machine-readable JSON (every float exact).
    #[arg(long)]
    pub json: bool,
}

/// `what` must have one finite value per joint.
fn per_joint(what: &str, v: Option<Vec<f64>>, model: &Model) -> anyhow::Result<Vec<f64>> {
    let n = model.nv();
    let v = v.unwrap_or_else(|| vec![0.0; n]);
    if v.len() != n {
        let names: Vec<&str> = model.joint_names().collect();
        bail!(
            "--{what} has {} values, the model has {n} joints ({})",
            v.len(),
            names.join(", ")
        );
    }
    if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        bail!(
            "--{what}: value {} ({}) = {x} is not finite",
            i + 1,
            model.joints()[i].name
        );
    }
    Ok(v)
}

fn rows(m: MatView<'_>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let spec = ChainSpec {
        base: a.base.clone(),
        tip: a.tip.clone(),
    };
    let mut model =
        from_urdf_file(&a.urdf, &spec).with_context(|| format!("--urdf {}", a.urdf.display()))?;
    model
        .set_payload(Payload::point(a.payload, Vector3::zeros()))
        .with_context(|| format!("--payload {}", a.payload))?;
    if let Some(arm) = &a.armature {
        model.set_armature(arm).context("--armature")?;
    }
    let q = per_joint("q", Some(a.q.clone()), &model)?;
    let qd = per_joint("qd", a.qd.clone(), &model)?;
    let qdd = per_joint("qdd", a.qdd.clone(), &model)?;
    let n = model.nv();
    let mut d = Data::new(&model);
    let m = rows(crba(&model, &mut d, &q)?);
    let g = compute_generalized_gravity(&model, &mut d, &q)?.to_vec();
    let nle = nonlinear_effects(&model, &mut d, &q, &qd)?.to_vec();
    let c_qd: Vec<f64> = nle.iter().zip(&g).map(|(a, b)| a - b).collect();
    let tau = rnea(&model, &mut d, &q, &qd, &qdd)?.to_vec();
    let qdd_aba = aba(&model, &mut d, &q, &qd, &tau)?.to_vec();
    let y = compute_joint_torque_regressor(&model, &mut d, &q, &qd, &qdd)?;
    let y = rows(y.columns(0, 10 * n));
    let pi = model.parameters()[..10 * n].to_vec();
    let doc = json!({
        "urdf": a.urdf.display().to_string(),
        "robot": model.name(),
        "base": model.base_link(),
        "tip": model.tip_link(),
        "dof": n,
        "joints": model.joint_names().collect::<Vec<_>>(),
        "payload_kg": a.payload,
        "armature": model.armature(),
        "gravity": model.gravity().as_slice(),
        "q": q, "qd": qd, "qdd": qdd,
        "M": m, "C_qd": c_qd, "g": g, "tau": tau, "qdd_aba": qdd_aba,
        "Y": y, "pi": pi,
    });
    if a.json {
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        print_text(&doc);
    }
    Ok(ExitCode::SUCCESS)
}

fn vec_line(v: &Value) -> String {
    v.as_array()
        .into_iter()
        .flatten()
        .map(|x| format!("{:>12.6}", x.as_f64().unwrap_or(f64::NAN)))
        .collect::<Vec<_>>()
        .join(" ")
}

fn print_text(d: &Value) {
    println!(
        "{} ({}): {} dof, base {}, tip {}, payload {} kg (friction left out)",
        d["robot"].as_str().unwrap_or(""),
        d["urdf"].as_str().unwrap_or(""),
        d["dof"],
        d["base"].as_str().unwrap_or(""),
        d["tip"].as_str().unwrap_or(""),
        d["payload_kg"]
    );
    let names: Vec<&str> = d["joints"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|x| x.as_str())
        .collect();
    println!("joints:  {}", names.join(" "));
    for (label, key) in [
        ("q", "q"),
        ("qd", "qd"),
        ("qdd", "qdd"),
        ("armature", "armature"),
        ("C qd", "C_qd"),
        ("g", "g"),
        ("tau = rnea(q, qd, qdd)", "tau"),
        ("qdd = aba(q, qd, tau)", "qdd_aba"),
    ] {
        println!("{label}:\n  {}", vec_line(&d[key]));
    }
    println!("M = crba(q):");
    for r in d["M"].as_array().into_iter().flatten() {
        println!("  {}", vec_line(r));
    }
    println!("Y(q, qd, qdd), 10 columns per body [m mcx mcy mcz Ixx Ixy Iyy Ixz Iyz Izz]:");
    for r in d["Y"].as_array().into_iter().flatten() {
        println!("  {}", vec_line(r));
    }
    println!("pi (tau = Y pi + armature qdd):");
    for (k, chunk) in d["pi"]
        .as_array()
        .into_iter()
        .flatten()
        .collect::<Vec<_>>()
        .chunks(10)
        .enumerate()
    {
        let line: Vec<String> = chunk
            .iter()
            .map(|x| format!("{:>12.6}", x.as_f64().unwrap_or(f64::NAN)))
            .collect();
        println!(
            "  {:<14} {}",
            names.get(k).copied().unwrap_or(""),
            line.join(" ")
        );
    }
}
