//! The issue-11 envelope of unseen trajectories: seeded sums of sines with
//! |q_d| ≤ 0.8 rad and ω ≤ 4 rad/s. One family for everything that says
//! "random sines": the scenario's `kind = "random-sines"` with these values,
//! `--traj-random SEED`, the campaign's seeds, the law unit tests and
//! paper-table's in-process check all draw the same numbers for a seed.

use crate::TrajectorySpec;

pub const AMPLITUDE_MAX: f64 = 0.8;
pub const OMEGA_MAX: f64 = 4.0;
pub const TERMS: u32 = 3;

/// The sines `TrajectorySpec::random(seed)` stands for, drawn: per joint
/// `TERMS` terms A_i sin(ω_i t) with Σ|A_i| = `AMPLITUDE_MAX` (so
/// |q_d| ≤ 0.8 rad), ω_i ∈ [ω_max/10, ω_max], random signs, zero phase. So
/// q_d(0) = 0 but q̇_d(0) = Σ A_i ω_i ≠ 0: an arm at rest starts with a
/// velocity error, and every law's I1, I2 include that start-up transient.
pub fn random_sines(seed: u64) -> TrajectorySpec {
    TrajectorySpec::draw_sines(TERMS, AMPLITUDE_MAX, OMEGA_MAX, seed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_envelope_family_is_the_scenario_s_random_sines() {
        for seed in [1, 7, 20] {
            let a = random_sines(seed).build().unwrap();
            let b = TrajectorySpec::random(seed).build().unwrap();
            for k in 0..2000 {
                let t = k as f64 * 0.01;
                assert_eq!(a.sample(t), b.sample(t), "seed {seed}, t = {t}");
            }
        }
    }
}
