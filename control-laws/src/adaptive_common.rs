//! Pieces the three adaptive laws share: parameter validation that names the
//! key, the divergence guard, and computed torque with an estimated θ̂.

use arm_model::{ArmModel, Theta};
use nalgebra::Vector2;

use crate::spec::ConfigError;
use crate::LawError;

/// Every entry finite and > 0.
pub(crate) fn check_positive<const N: usize>(
    law: &str,
    key: &str,
    v: &[f64; N],
) -> Result<(), ConfigError> {
    if v.iter().all(|x| x.is_finite() && *x > 0.0) {
        Ok(())
    } else {
        Err(ConfigError::new(
            format!("laws.{law}.{key}"),
            format!("{v:?}"),
            "every entry must be finite and > 0 (a positive definite diagonal)",
        ))
    }
}

/// One finite value > 0.
pub(crate) fn check_positive_scalar(law: &str, key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(
            format!("laws.{law}.{key}"),
            v,
            "must be finite and > 0",
        ))
    }
}

/// The raw update of θ̂ (before any projection) must be finite. The
/// projections map NaN to a bound and ±∞ to the box's edge, so a law that
/// projected first would hide a non-finite update from [`check_theta`] and
/// carry on from an arbitrary corner of Θ; this runs before them.
#[inline]
pub(crate) fn check_update_finite(theta: &Theta) -> Result<(), LawError> {
    if theta.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(LawError::Diverged)
    }
}

/// θ̂ must stay finite and inside |θ̂_i| ≤ bound; otherwise the law reports
/// divergence and the manager falls back.
#[inline]
pub(crate) fn check_theta(theta: &Theta, bound: f64) -> Result<(), LawError> {
    if theta.iter().all(|x| x.is_finite() && x.abs() <= bound) {
        Ok(())
    } else {
        Err(LawError::Diverged)
    }
}

/// The inertia of the model with θ̂, refused if it is not positive definite
/// (a negative payload estimate can make it so long before it is singular).
#[inline]
pub(crate) fn inertia_pd(
    model: &ArmModel,
    q: &Vector2<f64>,
) -> Result<nalgebra::Matrix2<f64>, LawError> {
    let j = model.inertia(q);
    let det = j[(0, 0)] * j[(1, 1)] - j[(0, 1)] * j[(1, 0)];
    if j[(0, 0)] > 0.0 && det > 0.0 && det.is_finite() {
        Ok(j)
    } else {
        Err(LawError::SingularInertia)
    }
}

/// 5×5, the size of Γ for θ = [m_p, v1, v2, C1, C2].
pub(crate) type Matrix5 = nalgebra::SMatrix<f64, 5, 5>;

/// The default upper corner of the parameter box Θ = {0 ≤ θ_i ≤ θ_max,i}
/// for [m_p, v1, v2, C1, C2]: a payload up to 10 kg (5× the canonical one),
/// friction up to 20 N·m·s/rad and 20 N·m (far beyond the canonical 4, 2,
/// 1.5, 0.8, and still below the torque limits).
pub(crate) const DEFAULT_THETA_MAX: [f64; 5] = [10.0, 20.0, 20.0, 20.0, 20.0];

/// The physically meaningful parameter set of the adaptive laws, a box
/// Θ = {θ : 0 ≤ θ_i ≤ θ_max,i}: a payload that is a mass (m_p ≥ 0, at most
/// m_p,max) and friction coefficients that dissipate (v_i, C_i ≥ 0).
///
/// **J(q, θ̂) is positive definite for every θ̂ in Θ, by construction**: the
/// dynamics are linear in m2 = m20 + m_p, so J(q, θ̂) = J(q, 0) + m̂_p J_m(q)
/// with J(q, 0) the known structure (positive definite: positive link
/// masses and rotor inertias) and J_m = ∂J/∂m2 the inertia of a point mass at
/// the tip, J_m = J_tipᵀ J_tip ⪰ 0 (det J_m = l1² l2² sin² q2 ≥ 0). Friction
/// does not enter J. So m̂_p ≥ 0 ⇒ J(q, θ̂) ⪰ J(q, 0) ≻ 0 (test
/// `inertia_is_positive_definite_on_the_whole_box`).
///
/// The projections keep θ̂ in Θ (docs/controllers.md, "Projection").
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ThetaBox {
    pub(crate) hi: Theta,
}

impl ThetaBox {
    /// `theta_max` of law `law`: every entry finite and > 0, and the nominal
    /// θ (where every estimate starts) inside the box.
    pub(crate) fn new(
        law: &str,
        theta_max: &[f64; 5],
        nominal: &Theta,
    ) -> Result<Self, ConfigError> {
        check_positive(law, "theta_max", theta_max)?;
        let b = Self {
            hi: Theta::from(*theta_max),
        };
        if !b.contains(nominal) {
            return Err(ConfigError::new(
                format!("laws.{law}.theta_max"),
                format!("{theta_max:?}"),
                format!(
                    "the nominal θ {:?} must lie in the box 0 ≤ θ ≤ theta_max (every estimate starts there)",
                    nominal.as_slice()
                ),
            ));
        }
        Ok(b)
    }

    #[inline]
    pub(crate) fn contains(&self, th: &Theta) -> bool {
        th.iter()
            .zip(self.hi.iter())
            .all(|(x, h)| *x >= 0.0 && x <= h)
    }

    /// The projection onto Θ in any metric with a diagonal weight, such as
    /// Ω⁻¹ or Γ⁻¹ of the gradient laws: entry by entry, clamp to [0, θ_max,i].
    /// Returns true if it moved θ̂ (the projection was active).
    #[inline]
    pub(crate) fn clip(&self, th: &mut Theta) -> bool {
        let mut active = false;
        for (x, h) in th.iter_mut().zip(self.hi.iter()) {
            let c = x.clamp(0.0, *h);
            if c != *x || x.is_nan() {
                active = true;
            }
            *x = if x.is_nan() { 0.0 } else { c };
        }
        active
    }

    /// The projection onto Θ in the metric of Γ⁻¹ (Γ symmetric positive
    /// definite): argmin over x in Θ of (x − z)ᵀ Γ⁻¹ (x − z). With the active
    /// set A (entries held at a bound b_A) the minimiser over the free entries
    /// is x = z + Γ_{:,A} Γ_AA⁻¹ (b_A − z_A) (the conditional mean of a
    /// Gaussian with covariance Γ), and A is right when x is inside the box
    /// and every multiplier μ = Γ_AA⁻¹ (b_A − z_A) pushes inward (μ_i ≥ 0 at a
    /// lower bound, ≤ 0 at an upper one). A few active-set rounds find it for
    /// 5 entries; a final clamp guards against round-off. No allocation.
    /// Returns (x, whether the projection was active).
    pub(crate) fn project_metric(&self, z: &Theta, gamma: &Matrix5) -> (Theta, bool) {
        if self.contains(z) {
            return (*z, false);
        }
        // at[i]: 0 free, -1 at the lower bound, +1 at the upper bound
        let mut at = [0i8; 5];
        let bound = |i: usize, s: i8| if s < 0 { 0.0 } else { self.hi[i] };
        for i in 0..5 {
            if z[i] < 0.0 || z[i].is_nan() {
                at[i] = -1;
            } else if z[i] > self.hi[i] {
                at[i] = 1;
            }
        }
        let mut x = *z;
        for _round in 0..12 {
            let idx: heapless_idx::Idx = heapless_idx::Idx::of(&at);
            let n = idx.len;
            // Γ_AA and (b_A − z_A)
            let mut gaa = Matrix5::identity();
            let mut r = Theta::zeros();
            for a in 0..n {
                for b in 0..n {
                    gaa[(a, b)] = gamma[(idx.i[a], idx.i[b])];
                }
                r[a] = bound(idx.i[a], at[idx.i[a]]) - z[idx.i[a]];
            }
            let mu = match gaa.cholesky() {
                Some(c) => c.solve(&r),
                None => break,
            };
            // drop constraints whose multiplier pulls outward
            let mut changed = false;
            for a in 0..n {
                let i = idx.i[a];
                if (at[i] < 0 && mu[a] < 0.0) || (at[i] > 0 && mu[a] > 0.0) {
                    at[i] = 0;
                    changed = true;
                }
            }
            if changed {
                continue;
            }
            x = *z;
            for a in 0..n {
                x += gamma.column(idx.i[a]) * mu[a];
            }
            for a in 0..n {
                x[idx.i[a]] = bound(idx.i[a], at[idx.i[a]]);
            }
            // add any newly violated entry
            for i in 0..5 {
                if at[i] == 0 && (x[i] < 0.0 || x[i] > self.hi[i]) {
                    at[i] = if x[i] < 0.0 { -1 } else { 1 };
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        self.clip(&mut x);
        (x, true)
    }
}

/// Fixed-size index list of the active entries (no allocation).
mod heapless_idx {
    pub(crate) struct Idx {
        pub(crate) i: [usize; 5],
        pub(crate) len: usize,
    }
    impl Idx {
        pub(crate) fn of(at: &[i8; 5]) -> Self {
            let mut s = Self { i: [0; 5], len: 0 };
            for (k, a) in at.iter().enumerate() {
                if *a != 0 {
                    s.i[s.len] = k;
                    s.len += 1;
                }
            }
            s
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::ctx;
    use crate::{build, ControlInput};
    use nalgebra::Vector2;

    fn boxed() -> ThetaBox {
        ThetaBox::new("t", &DEFAULT_THETA_MAX, &Theta::zeros()).unwrap()
    }

    #[test]
    fn inertia_is_positive_definite_on_the_whole_box() {
        let c = ctx();
        let b = boxed();
        for corner in 0..32u32 {
            let th = Theta::from_fn(|i, _| if corner >> i & 1 == 1 { b.hi[i] } else { 0.0 });
            for k in 0..64 {
                let q = Vector2::new(0.1 * k as f64, -0.37 * k as f64);
                assert!(
                    inertia_pd(&c.nominal.with_theta(&th), &q).is_ok(),
                    "{th:?} {q:?}"
                );
            }
        }
        // and the payload is the only entry that can break it: m_p < 0 can
        let mut th = Theta::zeros();
        th[0] = -10.0;
        assert!((0..64).any(|k| inertia_pd(
            &c.nominal.with_theta(&th),
            &Vector2::new(0.0, 0.1 * k as f64)
        )
        .is_err()));
    }

    /// Reference: projected gradient descent on (x − z)ᵀΓ⁻¹(x − z), many steps.
    fn reference_projection(b: &ThetaBox, z: &Theta, gamma: &Matrix5) -> Theta {
        let m = gamma.try_inverse().unwrap();
        let step = 1.0 / m.symmetric_eigenvalues().max();
        let mut x = *z;
        b.clip(&mut x);
        for _ in 0..200_000 {
            x -= m * (x - z) * step;
            b.clip(&mut x);
        }
        x
    }

    #[test]
    fn the_metric_projection_is_the_nearest_point_of_the_box_in_the_gamma_inverse_metric() {
        let b = boxed();
        let mut rng = crate::mlp::SplitMix64::new(11);
        for case in 0..30 {
            let a = Matrix5::from_fn(|_, _| rng.uniform_pm1());
            let gamma = a * a.transpose() + Matrix5::identity() * 0.05;
            let z = Theta::from_fn(|_, _| 15.0 * rng.uniform_pm1() + 5.0);
            let (x, active) = b.project_metric(&z, &gamma);
            assert!(b.contains(&x), "case {case}: {x:?}");
            assert_eq!(active, !b.contains(&z));
            let r = reference_projection(&b, &z, &gamma);
            let m = gamma.try_inverse().unwrap();
            let cost = |p: &Theta| (p - z).dot(&(m * (p - z)));
            assert!(
                cost(&x) <= cost(&r) * (1.0 + 1e-6) + 1e-9,
                "case {case}: {} vs reference {}: {x:?} vs {r:?}",
                cost(&x),
                cost(&r)
            );
        }
    }

    /// The discrete form of "V̇ no larger than unprojected": for every θ in
    /// Θ the projected estimate is no farther from θ (in the law's metric)
    /// than the unprojected one.
    #[test]
    fn projection_never_moves_the_estimate_away_from_any_parameter_in_the_box() {
        let b = boxed();
        let mut rng = crate::mlp::SplitMix64::new(5);
        for _ in 0..200 {
            let a = Matrix5::from_fn(|_, _| rng.uniform_pm1());
            let gamma = a * a.transpose() + Matrix5::identity() * 0.1;
            let m = gamma.try_inverse().unwrap();
            let z = Theta::from_fn(|_, _| 30.0 * rng.uniform_pm1());
            let th = Theta::from_fn(|i, _| b.hi[i] * 0.5 * (1.0 + rng.uniform_pm1()));
            let (x, _) = b.project_metric(&z, &gamma);
            let d = |p: &Theta| (p - th).dot(&(m * (p - th)));
            assert!(d(&x) <= d(&z) * (1.0 + 1e-9), "{} > {}", d(&x), d(&z));
            let mut c = z;
            b.clip(&mut c);
            assert!((c - th).norm() <= (z - th).norm() * (1.0 + 1e-12));
        }
    }

    /// An input whose tracking error pushes every estimate hard one way,
    /// tick after tick: the estimates are driven into the boundary of Θ.
    fn pushing_input(k: u64, sign: f64) -> ControlInput {
        let t = k as f64 * 1e-3;
        ControlInput {
            t,
            seq: k,
            dt: 1e-3,
            q: Vector2::new(0.3 * (2.0 * t).sin(), 0.8 + 0.5 * (3.0 * t).cos()),
            qd: Vector2::new(0.6 * (2.0 * t).cos(), -1.5 * (3.0 * t).sin()),
            qdd: Vector2::new(-1.2 * (2.0 * t).sin(), -4.5 * (3.0 * t).cos()),
            q_d: Vector2::new(
                0.3 * (2.0 * t).sin() + 0.05 * sign,
                0.8 + 0.5 * (3.0 * t).cos() + 0.05 * sign,
            ),
            qd_d: Vector2::new(
                0.6 * (2.0 * t).cos() + 0.5 * sign,
                -1.5 * (3.0 * t).sin() + 0.5 * sign,
            ),
            qdd_d: Vector2::new(-1.2 * (2.0 * t).sin(), -4.5 * (3.0 * t).cos()),
        }
    }

    #[test]
    fn an_estimate_driven_at_the_boundary_stays_inside_the_box_and_the_law_keeps_working() {
        let c = ctx();
        let b = boxed();
        for law in ["adaptive-direct", "slotine-li", "adaptive-indirect"] {
            for sign in [1.0, -1.0] {
                let mut l = build(law, &toml::Table::new(), &c).unwrap();
                let first = pushing_input(0, sign);
                l.activate(&first);
                let mut touched = [false; 5];
                for k in 0..20_000 {
                    let tau = l.update(&pushing_input(k, sign));
                    assert!(tau.is_ok(), "{law} sign {sign} tick {k}: {tau:?}");
                    let th = l.theta_hat().unwrap();
                    assert!(
                        b.contains(&th),
                        "{law} sign {sign} tick {k}: θ̂ {th:?} left the box"
                    );
                    for i in 0..5 {
                        touched[i] |= th[i] == 0.0 || th[i] == b.hi[i];
                    }
                }
                // the push did reach the boundary (else the test proves nothing)
                assert!(
                    touched.iter().any(|t| *t),
                    "{law} sign {sign}: never at the boundary"
                );
            }
        }
    }
}
