//! Desired trajectories q_d(t), q̇_d(t), q̈_d(t) for the two joints.
//!
//! Every trajectory is a pure function of time, sampled at the control ticks
//! t_k = k · dt ([`tick_time`]); the in-process runner and the trajectory-gen
//! process call the same code with the same t, which is what makes their runs
//! bit-identical.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

pub mod envelope;
pub mod rng;

/// Time of control tick `k` at period `dt`. One definition for every process.
#[inline]
pub fn tick_time(k: u64, dt: f64) -> f64 {
    k as f64 * dt
}

/// One sample of the desired motion.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Setpoint {
    pub q: Vector2<f64>,
    pub qd: Vector2<f64>,
    pub qdd: Vector2<f64>,
}

/// One term A sin(ω t + φ) of a joint's sum of sines.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SineTerm {
    /// Amplitude, rad.
    pub amplitude: f64,
    /// Angular frequency, rad/s.
    pub omega: f64,
    /// Phase, rad.
    #[serde(default)]
    pub phase: f64,
}

/// The trajectory, as written in the `[trajectory]` table of the configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TrajectorySpec {
    /// q_id(t) = offset_i + Σ A sin(ω t + φ) per joint.
    Sines {
        q1: Vec<SineTerm>,
        q2: Vec<SineTerm>,
        #[serde(default)]
        offset: [f64; 2],
    },
    /// Minimum-jerk point-to-point move from `q_start` to `q_end`, starting at
    /// `t_start` and lasting `duration` s; at rest before and after.
    MinJerk {
        q_start: [f64; 2],
        q_end: [f64; 2],
        t_start: f64,
        duration: f64,
    },
    /// A reproducible sum of sines: per joint `terms` terms
    /// A_i sin(ω_i t), drawn from `seed` (SplitMix64, [`rng`]) with
    /// Σ|A_i| = `amplitude_max` (so |q_d| ≤ `amplitude_max`), random signs,
    /// and ω_i uniform in [ω_max/10, `omega_max`]. Zero phases: q_d(0) = 0,
    /// like the paper's trajectory, so the arm starts on it.
    RandomSines {
        terms: u32,
        amplitude_max: f64,
        omega_max: f64,
        seed: u64,
    },
    /// Playback of a CSV file with columns `t,q1,q2` or
    /// `t,q1,q2,qd1,qd2,qdd1,qdd2` (header line required).
    Csv { path: String },
}

impl TrajectorySpec {
    /// The paper's trajectory: q1d = 0.4 sin(0.4π t), q2d = −0.5 sin(0.5π t).
    pub fn paper() -> Self {
        Self::sines(0.4, 0.4 * PI, -0.5, 0.5 * PI)
    }

    /// q1d = a1 sin(w1 t), q2d = a2 sin(w2 t) (the `--traj-sine A1,W1,A2,W2` form).
    pub fn sines(a1: f64, w1: f64, a2: f64, w2: f64) -> Self {
        Self::Sines {
            q1: vec![SineTerm {
                amplitude: a1,
                omega: w1,
                phase: 0.0,
            }],
            q2: vec![SineTerm {
                amplitude: a2,
                omega: w2,
                phase: 0.0,
            }],
            offset: [0.0, 0.0],
        }
    }

    /// The campaign's envelope (|q_d| ≤ 0.8 rad, ω ≤ 4 rad/s, 3 terms per
    /// joint) for `seed`: the `--traj-random SEED` form.
    pub fn random(seed: u64) -> Self {
        Self::RandomSines {
            terms: envelope::TERMS,
            amplitude_max: envelope::AMPLITUDE_MAX,
            omega_max: envelope::OMEGA_MAX,
            seed,
        }
    }

    /// The sum of sines a `random-sines` spec stands for (the same numbers
    /// in every process for the same seed).
    pub(crate) fn draw_sines(terms: u32, amplitude_max: f64, omega_max: f64, seed: u64) -> Self {
        let mut r = rng::SplitMix64::new(seed);
        let mut joint = || {
            let w: Vec<f64> = (0..terms).map(|_| r.range(0.2, 1.0)).collect();
            let total: f64 = w.iter().sum();
            w.iter()
                .map(|wi| {
                    let sign = if r.uniform() < 0.5 { -1.0 } else { 1.0 };
                    SineTerm {
                        amplitude: sign * amplitude_max * wi / total,
                        omega: r.range(0.1 * omega_max, omega_max),
                        phase: 0.0,
                    }
                })
                .collect::<Vec<_>>()
        };
        let q1 = joint();
        let q2 = joint();
        Self::Sines {
            q1,
            q2,
            offset: [0.0, 0.0],
        }
    }

    /// Parses `A1,W1,A2,W2` (rad, rad/s).
    pub fn parse_sine_arg(s: &str) -> Result<Self, TrajectoryError> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        if parts.len() != 4 {
            return Err(TrajectoryError(format!(
                "--traj-sine wants A1,W1,A2,W2 (4 numbers), got {s:?}"
            )));
        }
        let mut v = [0.0; 4];
        for (i, p) in parts.iter().enumerate() {
            v[i] = p
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    TrajectoryError(format!(
                        "--traj-sine: {p:?} (item {}) is not a finite number",
                        i + 1
                    ))
                })?;
        }
        Ok(Self::sines(v[0], v[1], v[2], v[3]))
    }

    /// Checks the values and loads any file, giving the sampler.
    pub fn build(&self) -> Result<Trajectory, TrajectoryError> {
        match self {
            Self::Sines { q1, q2, offset } => {
                for (j, terms) in [(1, q1), (2, q2)] {
                    if terms.len() > MAX_TERMS {
                        return Err(TrajectoryError(format!(
                            "trajectory.q{j}: {} sine terms, at most {MAX_TERMS}",
                            terms.len()
                        )));
                    }
                    for t in terms.iter() {
                        if !(t.amplitude.is_finite() && t.omega.is_finite() && t.phase.is_finite())
                        {
                            return Err(TrajectoryError(format!(
                                "trajectory.q{j}: non-finite term {t:?}"
                            )));
                        }
                    }
                }
                if !offset.iter().all(|x| x.is_finite()) {
                    return Err(TrajectoryError(format!(
                        "trajectory.offset: non-finite {offset:?}"
                    )));
                }
                let mut s = Sines {
                    n: [q1.len(), q2.len()],
                    terms: [[SineTerm {
                        amplitude: 0.0,
                        omega: 0.0,
                        phase: 0.0,
                    }; MAX_TERMS]; 2],
                    offset: *offset,
                };
                s.terms[0][..q1.len()].copy_from_slice(q1);
                s.terms[1][..q2.len()].copy_from_slice(q2);
                Ok(Trajectory::Sines(s))
            }
            Self::MinJerk {
                q_start,
                q_end,
                t_start,
                duration,
            } => {
                if !(duration.is_finite() && *duration > 0.0) {
                    return Err(TrajectoryError(format!(
                        "trajectory.duration = {duration}: must be > 0"
                    )));
                }
                if !(t_start.is_finite() && q_start.iter().chain(q_end).all(|x| x.is_finite())) {
                    return Err(TrajectoryError(
                        "trajectory: min-jerk values must be finite".into(),
                    ));
                }
                Ok(Trajectory::MinJerk {
                    q0: Vector2::from(*q_start),
                    q1: Vector2::from(*q_end),
                    t0: *t_start,
                    d: *duration,
                })
            }
            Self::RandomSines {
                terms,
                amplitude_max,
                omega_max,
                seed,
            } => {
                if !(1..=MAX_TERMS as u32).contains(terms) {
                    return Err(TrajectoryError(format!(
                        "trajectory.terms = {terms}: must be in [1, {MAX_TERMS}]"
                    )));
                }
                if !(amplitude_max.is_finite() && *amplitude_max > 0.0 && *amplitude_max <= PI) {
                    return Err(TrajectoryError(format!(
                        "trajectory.amplitude_max = {amplitude_max}: must be in (0, pi] rad"
                    )));
                }
                if !(omega_max.is_finite() && *omega_max > 0.0 && *omega_max <= 1000.0) {
                    return Err(TrajectoryError(format!(
                        "trajectory.omega_max = {omega_max}: must be in (0, 1000] rad/s"
                    )));
                }
                Self::draw_sines(*terms, *amplitude_max, *omega_max, *seed).build()
            }
            Self::Csv { path } => Ok(Trajectory::Table(Table::load(path)?)),
        }
    }
}

/// Most sine terms per joint (the sampler is fixed-size so it never allocates).
pub const MAX_TERMS: usize = 8;

#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryError(pub String);
impl core::fmt::Display for TrajectoryError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for TrajectoryError {}

#[derive(Debug, Clone, PartialEq)]
pub struct Sines {
    n: [usize; 2],
    terms: [[SineTerm; MAX_TERMS]; 2],
    offset: [f64; 2],
}

/// A sampled table with linear interpolation, held at its ends.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    t: Vec<f64>,
    s: Vec<Setpoint>,
}

impl Table {
    pub fn load(path: &str) -> Result<Self, TrajectoryError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| TrajectoryError(format!("trajectory csv {path:?}: {e}")))?;
        Self::parse(&text).map_err(|e| TrajectoryError(format!("trajectory csv {path:?}: {}", e.0)))
    }

    pub fn parse(text: &str) -> Result<Self, TrajectoryError> {
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let (_, header) = lines
            .next()
            .ok_or_else(|| TrajectoryError("empty file".into()))?;
        let cols: Vec<&str> = header.split(',').map(str::trim).collect();
        let with_derivatives = match cols.as_slice() {
            ["t", "q1", "q2"] => false,
            ["t", "q1", "q2", "qd1", "qd2", "qdd1", "qdd2"] => true,
            _ => {
                return Err(TrajectoryError(format!(
                    "header {header:?}: want t,q1,q2 or t,q1,q2,qd1,qd2,qdd1,qdd2"
                )))
            }
        };
        let (mut t, mut s) = (Vec::new(), Vec::new());
        for (i, line) in lines {
            let vals: Result<Vec<f64>, _> =
                line.split(',').map(|x| x.trim().parse::<f64>()).collect();
            let vals = vals
                .map_err(|_| TrajectoryError(format!("line {}: {line:?} is not numbers", i + 1)))?;
            if vals.len() != cols.len() || !vals.iter().all(|v| v.is_finite()) {
                return Err(TrajectoryError(format!(
                    "line {}: want {} finite numbers, got {line:?}",
                    i + 1,
                    cols.len()
                )));
            }
            if let Some(&last) = t.last() {
                if vals[0] <= last {
                    return Err(TrajectoryError(format!(
                        "line {}: t = {} does not increase",
                        i + 1,
                        vals[0]
                    )));
                }
            }
            t.push(vals[0]);
            let mut sp = Setpoint {
                q: Vector2::new(vals[1], vals[2]),
                ..Default::default()
            };
            if with_derivatives {
                sp.qd = Vector2::new(vals[3], vals[4]);
                sp.qdd = Vector2::new(vals[5], vals[6]);
            }
            s.push(sp);
        }
        if t.len() < 2 {
            return Err(TrajectoryError("need at least 2 samples".into()));
        }
        if !with_derivatives {
            differentiate(&t, &mut s);
        }
        Ok(Self { t, s })
    }

    fn sample(&self, t: f64) -> Setpoint {
        let n = self.t.len();
        if t <= self.t[0] {
            return Setpoint {
                q: self.s[0].q,
                ..Default::default()
            };
        }
        if t >= self.t[n - 1] {
            return Setpoint {
                q: self.s[n - 1].q,
                ..Default::default()
            };
        }
        let i = self.t.partition_point(|&x| x <= t) - 1;
        let a = (t - self.t[i]) / (self.t[i + 1] - self.t[i]);
        let (p, q) = (&self.s[i], &self.s[i + 1]);
        Setpoint {
            q: p.q.lerp(&q.q, a),
            qd: p.qd.lerp(&q.qd, a),
            qdd: p.qdd.lerp(&q.qdd, a),
        }
    }
}

/// Central differences for q̇ and q̈ of a position-only table (one-sided at the ends).
fn differentiate(t: &[f64], s: &mut [Setpoint]) {
    let n = t.len();
    let d = |a: usize, b: usize, f: &dyn Fn(&Setpoint) -> Vector2<f64>, s: &[Setpoint]| {
        (f(&s[b]) - f(&s[a])) / (t[b] - t[a])
    };
    let qd: Vec<Vector2<f64>> = (0..n)
        .map(|i| d(i.saturating_sub(1), (i + 1).min(n - 1), &|x| x.q, s))
        .collect();
    for (x, v) in s.iter_mut().zip(&qd) {
        x.qd = *v;
    }
    let qdd: Vec<Vector2<f64>> = (0..n)
        .map(|i| d(i.saturating_sub(1), (i + 1).min(n - 1), &|x| x.qd, s))
        .collect();
    for (x, a) in s.iter_mut().zip(&qdd) {
        x.qdd = *a;
    }
}

/// A ready-to-sample trajectory.
// Built once per run and sampled every tick: the inline table avoids a
// pointer chase on the hot path, and its size costs nothing here.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Trajectory {
    Sines(Sines),
    MinJerk {
        q0: Vector2<f64>,
        q1: Vector2<f64>,
        t0: f64,
        d: f64,
    },
    Table(Table),
}

impl Trajectory {
    /// q_d, q̇_d, q̈_d at time t, analytic where the trajectory is.
    #[inline]
    pub fn sample(&self, t: f64) -> Setpoint {
        match self {
            Self::Sines(s) => {
                let mut out = Setpoint::default();
                for j in 0..2 {
                    let (mut q, mut qd, mut qdd) = (s.offset[j], 0.0, 0.0);
                    for term in &s.terms[j][..s.n[j]] {
                        let ph = term.omega * t + term.phase;
                        let (sn, cs) = ph.sin_cos();
                        q += term.amplitude * sn;
                        qd += term.amplitude * term.omega * cs;
                        qdd -= term.amplitude * term.omega * term.omega * sn;
                    }
                    out.q[j] = q;
                    out.qd[j] = qd;
                    out.qdd[j] = qdd;
                }
                out
            }
            Self::MinJerk { q0, q1, t0, d } => {
                let tau = ((t - t0) / d).clamp(0.0, 1.0);
                let moving = t > *t0 && t < t0 + d;
                let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
                let sd = if moving {
                    30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / d
                } else {
                    0.0
                };
                let sdd = if moving {
                    60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (d * d)
                } else {
                    0.0
                };
                let dq = q1 - q0;
                Setpoint {
                    q: q0 + dq * s,
                    qd: dq * sd,
                    qdd: dq * sdd,
                }
            }
            Self::Table(tb) => tb.sample(t),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fd_check(tr: &Trajectory, t: f64) {
        let h = 1e-5;
        let (a, b, c) = (tr.sample(t - h), tr.sample(t), tr.sample(t + h));
        assert!(((c.q - a.q) / (2.0 * h) - b.qd).norm() < 1e-6, "qd at {t}");
        assert!(
            ((c.qd - a.qd) / (2.0 * h) - b.qdd).norm() < 1e-5,
            "qdd at {t}"
        );
    }

    #[test]
    fn paper_trajectory_matches_its_formula_and_derivatives() {
        let tr = TrajectorySpec::paper().build().unwrap();
        let s = tr.sample(0.7);
        assert!((s.q[0] - 0.4 * (0.4 * PI * 0.7).sin()).abs() < 1e-15);
        assert!((s.q[1] + 0.5 * (0.5 * PI * 0.7).sin()).abs() < 1e-15);
        let s0 = tr.sample(0.0);
        assert!((s0.qd[0] - 0.4 * 0.4 * PI).abs() < 1e-15);
        for t in [0.1, 1.3, 2.9, 4.4] {
            fd_check(&tr, t);
        }
    }

    #[test]
    fn min_jerk_starts_and_ends_at_rest_and_is_smooth() {
        let tr = TrajectorySpec::MinJerk {
            q_start: [0.0, 0.0],
            q_end: [0.5, -0.3],
            t_start: 0.5,
            duration: 2.0,
        }
        .build()
        .unwrap();
        assert_eq!(tr.sample(0.0).q, Vector2::zeros());
        assert!((tr.sample(3.0).q - Vector2::new(0.5, -0.3)).norm() < 1e-15);
        assert_eq!(tr.sample(3.0).qd, Vector2::zeros());
        for t in [0.7, 1.5, 2.2] {
            fd_check(&tr, t);
        }
    }

    #[test]
    fn random_sines_are_reproducible_inside_their_envelope_and_start_at_zero() {
        let a = TrajectorySpec::random(7).build().unwrap();
        let b = TrajectorySpec::random(7).build().unwrap();
        let c = TrajectorySpec::random(8).build().unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_eq!(a.sample(0.0).q, Vector2::zeros());
        let Trajectory::Sines(s) = &a else { panic!() };
        for j in 0..2 {
            let terms = &s.terms[j][..s.n[j]];
            assert_eq!(terms.len(), 3);
            let sum: f64 = terms.iter().map(|t| t.amplitude.abs()).sum();
            assert!((sum - 0.8).abs() < 1e-12, "{sum}");
            assert!(terms.iter().all(|t| t.omega > 0.0 && t.omega <= 4.0));
        }
        for t in [0.3, 2.1, 7.7] {
            assert!(a.sample(t).q.abs().max() <= 0.8 + 1e-12);
            fd_check(&a, t);
        }
        let e = TrajectorySpec::RandomSines {
            terms: 0,
            amplitude_max: 0.8,
            omega_max: 4.0,
            seed: 1,
        }
        .build()
        .unwrap_err();
        assert!(e.0.contains("trajectory.terms = 0"), "{e}");
        let e = TrajectorySpec::RandomSines {
            terms: 3,
            amplitude_max: f64::NAN,
            omega_max: 4.0,
            seed: 1,
        }
        .build()
        .unwrap_err();
        assert!(e.0.contains("trajectory.amplitude_max = NaN"), "{e}");
    }

    #[test]
    fn csv_position_only_is_differentiated() {
        let mut text = String::from("t,q1,q2\n");
        for i in 0..=2000 {
            let t = i as f64 * 1e-3;
            text.push_str(&format!("{t},{},{}\n", t.sin(), (2.0 * t).cos()));
        }
        let tr = Trajectory::Table(Table::parse(&text).unwrap());
        let s = tr.sample(1.0005);
        assert!((s.q[0] - 1.0005f64.sin()).abs() < 1e-6);
        assert!((s.qd[0] - 1.0005f64.cos()).abs() < 1e-3);
        assert!((s.qdd[1] + 4.0 * (2.0 * 1.0005f64).cos()).abs() < 1e-2);
    }

    #[test]
    fn bad_inputs_are_named() {
        assert!(TrajectorySpec::parse_sine_arg("1,2,3")
            .unwrap_err()
            .0
            .contains("4 numbers"));
        assert!(TrajectorySpec::parse_sine_arg("1,x,3,4")
            .unwrap_err()
            .0
            .contains("\"x\""));
        assert!(Table::parse("t,q1,q2\n0,0,0\n0,1,1\n")
            .unwrap_err()
            .0
            .contains("does not increase"));
        assert!(Table::parse("a,b\n").unwrap_err().0.contains("header"));
        let e = TrajectorySpec::MinJerk {
            q_start: [0.0; 2],
            q_end: [1.0; 2],
            t_start: 0.0,
            duration: 0.0,
        }
        .build();
        assert!(e.unwrap_err().0.contains("duration"));
    }
}
