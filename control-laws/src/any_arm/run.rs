//! An in-process lockstep run of any arm: the plant (`arm_sim::Plant`), the
//! default trajectory and one law, tick by tick as the daemon's loop does
//! (read the state, update, write the torque, step the plant), scored as the
//! paper scores (eq 45 per joint: I_j = (1/N) Σ_k e_j(k)², and the residual
//! mean square over the last part of the run).
//!
//! This is not the three processes: it is the maths of part 2 (plant, laws,
//! scores for n joints) before the messages carry n joints.

use arm_sim::{JointSines, Plant, PlantError};
use dynamics::MAX_JOINTS;
use serde::Serialize;

use super::{ArmContext, ArmInput, ArmLaw};

/// What to run.
pub struct ArmRunSpec {
    /// The robot's name as given to `--robot`, for the summary.
    pub robot: String,
    pub ctx: ArmContext,
    pub trajectory: JointSines,
    /// Initial state; the run starts there, not on the trajectory.
    pub q0: Vec<f64>,
    pub qd0: Vec<f64>,
    pub ticks: u64,
    pub substeps: u32,
    /// The residual is the mean square error from this tick on.
    pub residual_from: u64,
}

/// A run's summary: per-joint figures, the first `dof` entries meaningful.
#[derive(Debug, Clone, Serialize)]
pub struct ArmRunResult {
    pub robot: String,
    pub dof: usize,
    pub law: String,
    pub ticks: u64,
    pub dt: f64,
    /// I_j = (1/N) Σ e_j², eq 45 per joint, on the true error (the sensor
    /// is ideal in this run).
    pub i: Vec<f64>,
    pub residual: Vec<f64>,
    /// I_j that exact computed torque with this law's K_p, K_v gives from the
    /// same start: the closed form of ë + K_v ė + K_p e = 0, sampled at the
    /// ticks (`arm_sim::gains::sampled_error_integral`). ct-exact is within
    /// 2 % of it (tested); the other laws' distance from it is their cost.
    pub i_closed_form: Vec<f64>,
    pub max_abs_e: Vec<f64>,
    pub rms_tau: Vec<f64>,
    pub kp: Vec<f64>,
    pub kv: Vec<f64>,
    pub q_d0: Vec<f64>,
    pub q0: Vec<f64>,
    pub qd_d0: Vec<f64>,
    pub qd0: Vec<f64>,
    /// Ticks on which a joint's torque was clipped at its effort limit.
    pub saturated_ticks: u64,
    /// Ticks that ended with a joint outside its position or velocity limit.
    pub beyond_limit_ticks: u64,
    /// The law failed at this tick (the run stops there; no fallback here).
    pub law_error: Option<(u64, String)>,
    /// The plant could not step at this tick.
    pub plant_error: Option<(u64, String)>,
    /// True when nothing above went wrong: no law or plant error, no
    /// saturation, no limit left.
    pub clean: bool,
}

/// Runs `law` on the spec's arm.
pub fn run(spec: &ArmRunSpec, law: &mut dyn ArmLaw) -> Result<ArmRunResult, PlantError> {
    let ctx = &spec.ctx;
    let n = ctx.dof();
    let dt = ctx.dt;
    let mut plant = Plant::new(
        ctx.true_model.clone(),
        &spec.q0,
        &spec.qd0,
        dt,
        spec.substeps,
    )?;
    let sp0 = spec.trajectory.at(0.0);
    let (kp, kv) = law.gains();
    let mut r = ArmRunResult {
        robot: spec.robot.clone(),
        dof: n,
        law: law.name().to_string(),
        ticks: 0,
        dt,
        i: vec![0.0; n],
        residual: vec![0.0; n],
        i_closed_form: vec![0.0; n],
        max_abs_e: vec![0.0; n],
        rms_tau: vec![0.0; n],
        kp: kp.to_vec(),
        kv: kv.to_vec(),
        q_d0: sp0.q[..n].to_vec(),
        q0: spec.q0.clone(),
        qd_d0: sp0.qd[..n].to_vec(),
        qd0: spec.qd0.clone(),
        saturated_ticks: 0,
        beyond_limit_ticks: 0,
        law_error: None,
        plant_error: None,
        clean: false,
    };
    let mut sum_e2 = [0.0; MAX_JOINTS];
    let mut res_e2 = [0.0; MAX_JOINTS];
    let mut sum_tau2 = [0.0; MAX_JOINTS];
    let mut res_n = 0u64;
    let mut tau = [0.0; MAX_JOINTS];
    for k in 0..spec.ticks {
        // read
        let sp = spec.trajectory.at(k as f64 * dt);
        let st = *plant.state();
        let input = ArmInput {
            dof: n,
            q: st.q,
            qd: st.qd,
            q_d: sp.q,
            qd_d: sp.qd,
            qdd_d: sp.qdd,
        };
        if k == 0 {
            law.activate(&input);
        }
        // update
        if let Err(e) = law.update(&input, &mut tau[..n]) {
            r.law_error = Some((k, e.to_string()));
            break;
        }
        for j in 0..n {
            let e = input.e(j);
            sum_e2[j] += e * e;
            sum_tau2[j] += tau[j] * tau[j];
            r.max_abs_e[j] = r.max_abs_e[j].max(e.abs());
            if k >= spec.residual_from {
                res_e2[j] += e * e;
            }
        }
        if k >= spec.residual_from {
            res_n += 1;
        }
        r.ticks = k + 1;
        // write
        match plant.step(&tau[..n]) {
            Ok(rep) => {
                r.saturated_ticks += u64::from(rep.saturated != 0);
                r.beyond_limit_ticks +=
                    u64::from(rep.position_beyond != 0 || rep.velocity_beyond != 0);
            }
            Err(e) => {
                r.plant_error = Some((k, e.to_string()));
                break;
            }
        }
    }
    let ticks = r.ticks.max(1) as f64;
    for j in 0..n {
        r.i[j] = sum_e2[j] / ticks;
        r.rms_tau[j] = (sum_tau2[j] / ticks).sqrt();
        r.residual[j] = res_e2[j] / res_n.max(1) as f64;
        r.i_closed_form[j] = arm_sim::gains::sampled_error_integral(
            r.kp[j],
            r.kv[j],
            r.q_d0[j] - r.q0[j],
            r.qd_d0[j] - r.qd0[j],
            dt,
            u32::try_from(r.ticks).unwrap_or(u32::MAX),
        );
    }
    r.clean = r.law_error.is_none()
        && r.plant_error.is_none()
        && r.saturated_ticks == 0
        && r.beyond_limit_ticks == 0;
    Ok(r)
}
