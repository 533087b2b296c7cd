//! Where the laws' q̈ comes from (issue 28). A robot's sensors do not measure
//! the joint acceleration; only the paper's ideal sensor (and a scenario
//! with an accelerometer-like sensor) hands the plant's q̈ over. Otherwise the
//! core estimates it, one way for every law, and whatever q̈ a state message
//! carries is not read.

use nalgebra::Vector2;

/// Default cut-off of the q̈ estimate's low-pass, Hz (`[controller]
/// qdd_cutoff_hz`): 200 Hz, a delay of 0.9 ms at 1 kHz
/// ([`QddEstimator::delay_s`]). The model-based networks train on q̈
/// (eq 30), and an LMS whose error signal lags its own effect is
/// destabilised by the lag: on the sensor-noise scenario nn-feedforward
/// tripped its guard on 3 of 3 seeds at 50 Hz (3.2 ms) and on 0 of 3 at
/// 200 Hz, and with no noise at all still once at 50 Hz; with an exact
/// accelerometer it never did (docs/controllers.md, "Where the laws'
/// acceleration comes from"). So the estimate is as prompt as the noise
/// allows, not as smooth.
pub const DEFAULT_QDD_CUTOFF_HZ: f64 = 200.0;

/// The source of the laws' q̈.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum QddSource {
    /// The state's q̈ as published: the ideal sensor (the paper's assumption,
    /// the default) or a scenario's accelerometer.
    Measured,
    /// [`QddEstimator`] at this cut-off (Hz); the published q̈ is ignored.
    Estimated { cutoff_hz: f64 },
}

/// q̈ from the measured q̇: the backward difference between consecutive
/// measurements, spaced by their numbers (a skipped measurement widens the
/// step, a bridged tick repeats the last estimate), through a first-order
/// low-pass at `cutoff_hz`, discretised exactly for the step
/// (α = 1 − exp(−2π f_c Δt)). Its delay for slow signals is in
/// [`delay_s`](Self::delay_s): 0.9 ms at 200 Hz, 3.2 ms at 50 Hz (1 kHz). A new stream (a plant restart)
/// starts it again from zero. No allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QddEstimator {
    omega_c: f64,
    dt: f64,
    /// α for a step of one measurement (the common case, no `exp` per tick).
    alpha1: f64,
    /// (seq, epoch, q̇) of the last measurement differenced.
    last: Option<(u64, u32, Vector2<f64>)>,
    y: Vector2<f64>,
}

impl QddEstimator {
    pub fn new(cutoff_hz: f64, dt: f64) -> Self {
        let omega_c = 2.0 * std::f64::consts::PI * cutoff_hz;
        Self {
            omega_c,
            dt,
            alpha1: 1.0 - (-omega_c * dt).exp(),
            last: None,
            y: Vector2::zeros(),
        }
    }

    /// The delay of the estimate for a slowly varying q̈, s: dt/2 for the
    /// backward difference, plus the discrete low-pass's group delay at low
    /// frequency, dt·(1 − α)/α (close to 1/(2π f_c) − dt/2 when f_c ≪ 1/dt).
    pub fn delay_s(&self) -> f64 {
        self.dt / 2.0 + self.dt * (1.0 - self.alpha1) / self.alpha1
    }

    /// The estimate after measurement `seq` of stream `epoch` with velocity `qd`.
    #[inline]
    pub fn update(&mut self, seq: u64, epoch: u32, qd: &Vector2<f64>) -> Vector2<f64> {
        match self.last {
            Some((s, e, prev)) if e == epoch && seq > s => {
                let n = seq - s;
                let h = n as f64 * self.dt;
                let alpha = if n == 1 {
                    self.alpha1
                } else {
                    1.0 - (-self.omega_c * h).exp()
                };
                let a = (qd - prev) / h;
                self.y += (a - self.y) * alpha;
            }
            // the same measurement again (a bridged tick): the same estimate
            Some((s, e, _)) if e == epoch && seq == s => return self.y,
            // the first measurement, or a new stream: nothing to difference yet
            _ => self.y = Vector2::zeros(),
        }
        self.last = Some((seq, epoch, *qd));
        self.y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// q̇ = sin(ω t): the estimate is ω cos(ω t) delayed by `delay_s` and
    /// scaled by the filter's gain 1/√(1 + (ω/ω_c)²), to within the
    /// discretisation.
    #[test]
    fn the_estimate_of_a_sine_is_its_derivative_delayed_by_the_stated_delay() {
        let dt = 1e-3;
        let mut est = QddEstimator::new(DEFAULT_QDD_CUTOFF_HZ, dt);
        let w = 2.0 * std::f64::consts::PI * 1.0; // 1 Hz, well below the cut-off
        let mut worst = 0.0f64;
        for k in 0..3000u64 {
            let t = k as f64 * dt;
            let qd = Vector2::new((w * t).sin(), 0.5 * (w * t).sin());
            let y = est.update(k, 7, &qd);
            if t > 0.5 {
                let expect = w * (w * (t - est.delay_s())).cos();
                worst = worst.max((y[0] - expect).abs() / w);
                assert!((y[1] - 0.5 * y[0]).abs() < 1e-12);
            }
        }
        // the filter's gain at 1 Hz is 1 − 1e-5 (200 Hz); a delay off by
        // 0.4 ms (1/(2π f_c) taken for the discrete filter's) gives 2.5e-3
        assert!(worst < 5e-4, "worst relative error {worst}");
    }

    #[test]
    fn a_skipped_measurement_widens_the_step_and_a_bridged_tick_repeats_the_estimate() {
        let dt = 1e-3;
        let mut a = QddEstimator::new(1e9, dt); // no filtering: the bare difference
        a.update(10, 1, &Vector2::new(0.0, 0.0));
        let y = a.update(11, 1, &Vector2::new(0.002, 0.0));
        assert!((y[0] - 2.0).abs() < 1e-9, "{y:?}");
        assert_eq!(a.update(11, 1, &Vector2::new(5.0, 5.0)), y, "bridged");
        // two measurements apart: the difference over 2 dt
        let y = a.update(13, 1, &Vector2::new(0.006, 0.0));
        assert!((y[0] - 2.0).abs() < 1e-9, "{y:?}");
        // a new stream starts from zero, whatever its numbers
        assert_eq!(a.update(3, 2, &Vector2::new(1.0, 1.0)), Vector2::zeros());
    }
}
