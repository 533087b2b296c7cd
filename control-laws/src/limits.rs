//! The torque limiter every command passes after the law, always: saturation
//! per joint, then a slew-rate limit per joint. Pure and allocation-free; the
//! daemon and the in-process runner apply the same one, so lockstep stays
//! bit-identical to the runner.

use nalgebra::Vector2;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueLimiter {
    /// |τ_i| ≤ tau_max_i, N·m.
    pub tau_max: Vector2<f64>,
    /// |τ_i(k) − τ_i(k−1)| ≤ slew_max_i · dt, N·m/s.
    pub slew_max: Vector2<f64>,
    pub dt: f64,
    prev: Option<Vector2<f64>>,
}

impl TorqueLimiter {
    pub fn new(tau_max: Vector2<f64>, slew_max: Vector2<f64>, dt: f64) -> Self {
        Self {
            tau_max,
            slew_max,
            dt,
            prev: None,
        }
    }

    /// Bounds `tau`; a non-finite entry becomes 0 before the bounds. Returns the
    /// limited torque and whether any limit was active.
    #[inline]
    pub fn apply(&mut self, tau: Vector2<f64>) -> (Vector2<f64>, bool) {
        let mut out = tau;
        let mut limited = false;
        for j in 0..2 {
            let mut v = if out[j].is_finite() { out[j] } else { 0.0 };
            let m = self.tau_max[j];
            if v > m || v < -m {
                v = v.clamp(-m, m);
                limited = true;
            }
            if let Some(p) = self.prev {
                let step = self.slew_max[j] * self.dt;
                if v > p[j] + step || v < p[j] - step {
                    v = v.clamp(p[j] - step, p[j] + step);
                    limited = true;
                }
            }
            out[j] = v;
        }
        self.prev = Some(out);
        (out, limited)
    }

    /// The last torque that left the limiter.
    pub fn last(&self) -> Option<Vector2<f64>> {
        self.prev
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_request_of_1e9_comes_out_bounded_by_saturation_and_slew() {
        let mut l = TorqueLimiter::new(Vector2::new(400.0, 150.0), Vector2::new(2e5, 1e5), 1e-3);
        assert_eq!(l.apply(Vector2::new(0.0, 0.0)).0, Vector2::zeros());
        let (t, lim) = l.apply(Vector2::new(1e9, -1e9));
        assert!(lim);
        assert_eq!(t, Vector2::new(200.0, -100.0)); // slew: 2e5 and 1e5 N·m/s over 1 ms
        let (t, _) = l.apply(Vector2::new(1e9, -1e9));
        assert_eq!(t, Vector2::new(400.0, -150.0)); // then saturation
        for _ in 0..10 {
            let (t, _) = l.apply(Vector2::new(1e9, f64::NAN));
            assert!(t[0] <= 400.0 && t[1].abs() <= 150.0 && t[1].is_finite());
        }
    }

    #[test]
    fn torques_inside_the_limits_pass_unchanged() {
        let mut l = TorqueLimiter::new(Vector2::new(400.0, 150.0), Vector2::new(2e5, 1e5), 1e-3);
        for k in 0..100 {
            let tau = Vector2::new((k as f64 * 0.1).sin() * 50.0, (k as f64 * 0.2).cos() * 20.0);
            assert_eq!(l.apply(tau), (tau, false));
        }
    }
}
