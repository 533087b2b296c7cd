//! `armctl sim --robot panda --controller ct-exact`: any arm, in-process.
//!
//! The plant (`arm_sim::Plant`: ABA, RK4 substeps, friction, the URDF's
//! effort limit), the default trajectory inside the arm's limits and one of
//! the laws built for n joints (`control_laws::any_arm`), tick by tick in
//! lockstep in this process, scored per joint (eq 45). This is issue 27's
//! maths before the three processes carry n joints: `scripts/launch.sh`
//! still runs the paper's arm only.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{anyhow, bail, Context as _};
use arm_sim::{JointSines, RobotChoice, SineSpec};
use control_laws::any_arm::run::{run as run_arm, ArmRunSpec};
use control_laws::any_arm::{build, ArmContext, ARM_LAWS};
use dynamics::Payload;
use nalgebra::Vector3;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// panda, ur5 (robots/NAME.toml), or a robot TOML or URDF path. The
    /// paper's arm runs through the processes: scripts/launch.sh.
    #[arg(long, value_name = "NAME|PATH")]
    pub robot: String,
    /// The law: pd (+ gravity), ct-exact or ct-nominal (the laws built for
    /// n joints so far).
    #[arg(long, value_name = "LAW", default_value = "ct-exact")]
    pub controller: String,
    /// Parameter of LAW (repeatable): kp=[..] and kv=[..] per joint, or
    /// bandwidth_hz (default 2) and zeta (default 1).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Seconds to run.
    #[arg(long, default_value_t = 5.0)]
    pub duration: f64,
    /// Control rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    pub rate_hz: f64,
    /// RK4 substeps per period.
    #[arg(long, default_value_t = 10)]
    pub substeps: u32,
    /// A point-mass payload at the tip link, kg, 5 cm along its z (the true
    /// arm's; the nominal model has none).
    #[arg(
        long,
        value_name = "KG",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub payload: f64,
    /// Start this far (rad) off the trajectory on every joint, alternating in
    /// sign, at rest.
    #[arg(
        long,
        value_name = "RAD",
        default_value_t = 0.05,
        allow_negative_numbers = true
    )]
    pub offset: f64,
    /// Where robots/ is (default: ./robots, else next to this binary's repo).
    #[arg(long, value_name = "DIR")]
    pub robots_dir: Option<PathBuf>,
    /// Write the summary as JSON here.
    #[arg(long, value_name = "PATH")]
    pub summary_json: Option<PathBuf>,
}

fn robots_dir(given: Option<&Path>) -> PathBuf {
    if let Some(d) = given {
        return d.to_path_buf();
    }
    let here = PathBuf::from("robots");
    if here.is_dir() {
        return here;
    }
    // target/release/armctl → the repository's robots/
    std::env::current_exe()
        .ok()
        .and_then(|e| e.parent()?.parent()?.parent().map(|r| r.join("robots")))
        .filter(|d| d.is_dir())
        .unwrap_or(here)
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    if !(a.duration > 0.0 && a.duration.is_finite()) {
        bail!("--duration {}: want seconds > 0", a.duration);
    }
    if !(a.rate_hz > 0.0 && a.rate_hz.is_finite()) {
        bail!("--rate-hz {}: want Hz > 0", a.rate_hz);
    }
    if !a.offset.is_finite() {
        bail!("--offset {}: want a finite angle", a.offset);
    }
    let choice = RobotChoice::parse(&a.robot, &robots_dir(a.robots_dir.as_deref()))?;
    if choice == RobotChoice::Paper {
        bail!("--robot paper: the paper's arm runs through the processes, scripts/launch.sh (its laws and Table 1 are the closed forms')");
    }
    let mut model = choice.model()?;
    model
        .set_payload(Payload::point(a.payload, Vector3::new(0.0, 0.0, 0.05)))
        .map_err(|e| anyhow!("--payload {}: {e}", a.payload))?;
    let n = model.nv();
    let dt = 1.0 / a.rate_hz;
    let trajectory = JointSines::within_limits(&model, &SineSpec::default());
    let sp0 = trajectory.at(0.0);
    let q0 = (0..n)
        .map(|j| sp0.q[j] + if j % 2 == 0 { a.offset } else { -a.offset })
        .collect();
    let ticks = (a.duration * a.rate_hz).round() as u64;
    let spec = ArmRunSpec {
        robot: a.robot.clone(),
        ctx: ArmContext::new(model, dt),
        trajectory,
        q0,
        qd0: vec![0.0; n],
        ticks,
        substeps: a.substeps,
        residual_from: ticks / 2,
    };
    let mut law =
        build(&a.controller, &crate::set_args::table(&a.set)?, &spec.ctx).map_err(|e| {
            anyhow!(
                "--controller {}: {e} (laws for n joints: {})",
                a.controller,
                ARM_LAWS.join(", ")
            )
        })?;
    let r = run_arm(&spec, law.as_mut()).context("the plant")?;
    println!(
        "armctl sim: {} ({} joints), {}, {} ticks at {} Hz, in-process lockstep, ideal sensor",
        r.robot, r.dof, r.law, r.ticks, a.rate_hz
    );
    println!("  joint        I (rad²)    I closed form  residual     max|e| (rad)  rms τ (N m)");
    let names: Vec<&str> = spec.ctx.true_model.joint_names().collect();
    for (j, name) in names.iter().enumerate().take(r.dof) {
        println!(
            "  {:<12} {:<11.4e} {:<14.4e} {:<12.4e} {:<13.4e} {:.3}",
            name, r.i[j], r.i_closed_form[j], r.residual[j], r.max_abs_e[j], r.rms_tau[j]
        );
    }
    let verdict = match (&r.law_error, &r.plant_error) {
        (Some((k, e)), _) => format!("law failed at tick {k}: {e}"),
        (_, Some((k, e))) => format!("plant failed at tick {k}: {e}"),
        _ if !r.clean => format!(
            "NOT CLEAN: {} ticks saturated at the effort limit, {} beyond a joint limit",
            r.saturated_ticks, r.beyond_limit_ticks
        ),
        _ => "clean: no saturation, no joint limit left, no failure".to_string(),
    };
    println!("  {verdict}");
    println!(
        "  I closed form: what exact computed torque gives with these gains from this start \
         (ë + K_v ė + K_p e = 0, sampled); K_p {:.4}, K_v {:.4} on joint 1",
        r.kp[0], r.kv[0]
    );
    if let Some(p) = &a.summary_json {
        let text = serde_json::to_string_pretty(&r)?;
        std::fs::write(p, text + "\n")
            .with_context(|| format!("--summary-json {}", p.display()))?;
        println!("  summary: {}", p.display());
    }
    Ok(if r.law_error.is_some() || r.plant_error.is_some() {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}
