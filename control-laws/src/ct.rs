//! `ct-exact` and `ct-nominal`: computed torque, eqs 3-4.
//!
//! T = Ĵ(q) T' + Ĥ(q, q̇),  T' = q̈_d + K_v ė + K_p e.
//! With the exact model the closed loop is ë + K_v ė + K_p e = 0 (eq 6); with the
//! nominal one the modelling error drives eq 5.

pub use crate::ct_common::{t_prime, ComputedTorque};
use crate::spec::{defaults_of, parse_params, LawSpec, NoParams};

pub const EXACT_SPEC: LawSpec = LawSpec {
    name: "ct-exact",
    summary: "computed torque (eqs 3-4) with the true model: the paper's ideal reference",
    param_docs: &[],
    defaults: defaults_of::<NoParams>,
    build: |t, ctx| {
        parse_params::<NoParams>("ct-exact", t)?;
        Ok(Box::new(ComputedTorque::new(
            "ct-exact",
            ctx.true_model,
            ctx,
        )))
    },
};

pub const NOMINAL_SPEC: LawSpec = LawSpec {
    name: "ct-nominal",
    summary: "computed torque (eqs 3-4) with the nominal model (no payload, no friction)",
    param_docs: &[],
    defaults: defaults_of::<NoParams>,
    build: |t, ctx| {
        parse_params::<NoParams>("ct-nominal", t)?;
        Ok(Box::new(ComputedTorque::new(
            "ct-nominal",
            ctx.nominal,
            ctx,
        )))
    },
};

#[cfg(test)]
mod tests {
    use crate::testutil::*;

    #[test]
    fn ct_exact_matches_the_closed_form_error_integral() {
        let r = run_law("ct-exact", 5.0);
        let (i1, i2) = closed_form_i(5.0);
        assert!((r.i[0] / i1 - 1.0).abs() < 0.02, "I1 {} vs {i1}", r.i[0]);
        assert!((r.i[1] / i2 - 1.0).abs() < 0.02, "I2 {} vs {i2}", r.i[1]);
    }

    #[test]
    fn ct_nominal_is_worse_than_ct_exact() {
        let ex = run_law("ct-exact", 10.0);
        let nom = run_law("ct-nominal", 10.0);
        assert!(
            nom.i[0] > 2.0 * ex.i[0] && nom.i[1] > 2.0 * ex.i[1],
            "{nom:?} vs {ex:?}"
        );
        assert!(
            nom.residual[0] > 100.0 * ex.residual[0],
            "{nom:?} vs {ex:?}"
        );
    }
}
