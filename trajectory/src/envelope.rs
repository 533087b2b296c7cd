//! The issue-11 envelope of unseen trajectories for the law tests: seeded
//! sums of sines with |q_d| ≤ 0.8 rad and ω ≤ 4 rad/s, zero phase. (The
//! scenario's `kind = "random-sines"` draws another family inside the same
//! envelope; this one is what the in-process law checks use.)

use crate::rng::SplitMix64;
use crate::{SineTerm, TrajectorySpec};

pub const AMPLITUDE_MAX: f64 = 0.8;
pub const OMEGA_MAX: f64 = 4.0;
pub const TERMS: usize = 3;

/// A seeded sum of `TERMS` sines per joint inside the envelope: the sum of
/// the amplitudes of a joint is at most `AMPLITUDE_MAX` (so |q_d| ≤ 0.8 rad),
/// every ω in [0.3, `OMEGA_MAX`] rad/s, zero phase (q_d(0) = 0, the arm
/// starts on the trajectory at rest, as on the paper's), random signs.
pub fn random_sines(seed: u64) -> TrajectorySpec {
    let mut rng = SplitMix64::new(seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ 0x1234_5678);
    let mut joint = || {
        let total = AMPLITUDE_MAX * rng.range(0.6, 1.0);
        let w: Vec<f64> = (0..TERMS).map(|_| rng.range(0.2, 1.0)).collect();
        let sum: f64 = w.iter().sum();
        w.iter()
            .map(|wi| SineTerm {
                amplitude: total * wi / sum * if rng.next_u64() & 1 == 0 { 1.0 } else { -1.0 },
                omega: rng.range(0.3, OMEGA_MAX),
                phase: 0.0,
            })
            .collect::<Vec<_>>()
    };
    let q1 = joint();
    let q2 = joint();
    TrajectorySpec::Sines {
        q1,
        q2,
        offset: [0.0, 0.0],
    }
}
