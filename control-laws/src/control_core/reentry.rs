//! Bumpless re-entry onto the trajectory after a reset.

use nalgebra::Vector2;

use crate::ControlInput;

/// Length of the bumpless re-entry onto the trajectory after a reset, s.
pub const REENTRY_S: f64 = 2.0;

/// A re-entry in progress: from `tick`, the setpoint is offset from the
/// trajectory to the hold's reference (held position, at rest), faded out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reentry {
    pub tick: u64,
    pub d0: Vector2<f64>,
    pub v0: Vector2<f64>,
    pub a0: Vector2<f64>,
}

impl Reentry {
    /// Starts at the hold's reference: held position `target`, at rest.
    pub fn from_hold(tick: u64, target: Vector2<f64>, input: &ControlInput) -> Self {
        Self {
            tick,
            d0: target - input.q_d,
            v0: -input.qd_d,
            a0: -input.qdd_d,
        }
    }

    /// Offsets this tick's setpoint: δ(t) = p(t) (1 − s(τ)) with
    /// p(t) = δ0 + v0 t + a0 t²/2 and s the minimum-jerk blend over
    /// `REENTRY_S`. Since s, ṡ and s̈ are 0 at τ = 0, the offset setpoint starts
    /// at the hold's reference (held position, zero velocity and
    /// acceleration): no step in any term of the law at the reset. Returns
    /// false (and leaves `input` alone) once the re-entry is over.
    #[inline]
    pub fn apply(&self, tick: u64, dt: f64, input: &mut ControlInput) -> bool {
        let dur = REENTRY_S;
        let t = (tick.saturating_sub(self.tick)) as f64 * dt;
        let tau = t / dur;
        if tau >= 1.0 {
            return false;
        }
        let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
        let sd = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / dur;
        let sdd = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (dur * dur);
        let p = self.d0 + self.v0 * t + self.a0 * (t * t / 2.0);
        let pd = self.v0 + self.a0 * t;
        input.q_d += p * (1.0 - s);
        input.qd_d += pd * (1.0 - s) - p * sd;
        input.qdd_d += self.a0 * (1.0 - s) - pd * (2.0 * sd) - p * sdd;
        true
    }
}
