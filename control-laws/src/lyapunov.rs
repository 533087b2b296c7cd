//! The continuous Lyapunov equation AᵀP + PA = −Q of eq 14, solved in code.
//!
//! For the 4×4 error dynamics A_m = [[0, I], [−K_p, −K_v]] of eq 12 the equation
//! is linear in the 16 entries of P. With the column-major vectorisation
//! vec(AXB) = (Bᵀ ⊗ A) vec(X):
//!
//!   vec(AᵀP + PA) = (I ⊗ Aᵀ + Aᵀ ⊗ I) vec(P) = −vec(Q),
//!
//! a 16×16 fixed-size system solved once, at configure time (LU with partial
//! pivoting, on the stack). It has a unique solution iff no two eigenvalues of A
//! sum to zero, which holds for a Hurwitz A; P is then symmetric positive
//! definite for Q = Qᵀ > 0, which [`solve_lyapunov4`] checks.

use nalgebra::{Cholesky, Matrix4, SMatrix, SVector, Vector2};

/// A_m of eq 12 for diagonal gains: x = [e1, e2, ė1, ė2].
pub fn error_dynamics(kp: &Vector2<f64>, kv: &Vector2<f64>) -> Matrix4<f64> {
    let mut a = Matrix4::zeros();
    a[(0, 2)] = 1.0;
    a[(1, 3)] = 1.0;
    a[(2, 0)] = -kp[0];
    a[(3, 1)] = -kp[1];
    a[(2, 2)] = -kv[0];
    a[(3, 3)] = -kv[1];
    a
}

/// Solves AᵀP + PA = −Q. `None` if the vectorised system is singular (A not
/// Hurwitz, say) or the solution is not symmetric positive definite.
pub fn solve_lyapunov4(a: &Matrix4<f64>, q: &Matrix4<f64>) -> Option<Matrix4<f64>> {
    let mut k = SMatrix::<f64, 16, 16>::zeros();
    let mut rhs = SVector::<f64, 16>::zeros();
    // Row of equation (r, c) and column of unknown P[(m, n)]: index col*4 + row.
    for c in 0..4 {
        for r in 0..4 {
            let row = c * 4 + r;
            rhs[row] = -q[(r, c)];
            for m in 0..4 {
                // (AᵀP)[(r,c)] = Σ_m A[(m,r)] P[(m,c)]
                k[(row, c * 4 + m)] += a[(m, r)];
                // (PA)[(r,c)] = Σ_m P[(r,m)] A[(m,c)]
                k[(row, m * 4 + r)] += a[(m, c)];
            }
        }
    }
    let v = k.lu().solve(&rhs)?;
    let mut p = Matrix4::zeros();
    for c in 0..4 {
        for r in 0..4 {
            p[(r, c)] = v[c * 4 + r];
        }
    }
    let p = (p + p.transpose()) * 0.5;
    if !p.iter().all(|x| x.is_finite()) {
        return None;
    }
    Cholesky::new(p)?;
    Some(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn residual(a: &Matrix4<f64>, p: &Matrix4<f64>, q: &Matrix4<f64>) -> f64 {
        (a.transpose() * p + p * a + q).abs().max()
    }

    #[test]
    fn lyapunov_solution_satisfies_its_equation_for_the_paper_gains() {
        let a = error_dynamics(&Vector2::new(50.0, 50.0), &Vector2::new(6.0, 15.0));
        let q = Matrix4::identity();
        let p = solve_lyapunov4(&a, &q).unwrap();
        assert!(
            residual(&a, &p, &q) < 1e-12,
            "residual {}",
            residual(&a, &p, &q)
        );
        assert!((p - p.transpose()).abs().max() == 0.0);
        assert!(p.symmetric_eigenvalues().min() > 0.0);
    }

    #[test]
    fn lyapunov_solution_matches_the_per_joint_closed_form() {
        // Per joint, A = [[0,1],[−a,−b]], Q = diag(q1, q2):
        // p12 = q1/(2a), p22 = (q2 + 2 p12)/(2b), p11 = b p12 + a p22.
        let (kp, kv) = (Vector2::new(50.0, 30.0), Vector2::new(6.0, 15.0));
        let qd = [2.0, 0.5, 3.0, 0.1];
        let q = Matrix4::from_diagonal(&nalgebra::Vector4::from(qd));
        let p = solve_lyapunov4(&error_dynamics(&kp, &kv), &q).unwrap();
        for j in 0..2 {
            let (a, b) = (kp[j], kv[j]);
            let p12 = qd[j] / (2.0 * a);
            let p22 = (qd[j + 2] + 2.0 * p12) / (2.0 * b);
            let p11 = b * p12 + a * p22;
            assert!((p[(j, j)] - p11).abs() < 1e-12);
            assert!((p[(j, j + 2)] - p12).abs() < 1e-12);
            assert!((p[(j + 2, j + 2)] - p22).abs() < 1e-12);
        }
        // the joints do not couple
        assert!(p[(0, 1)].abs() < 1e-14 && p[(0, 3)].abs() < 1e-14 && p[(2, 3)].abs() < 1e-14);
    }

    #[test]
    fn lyapunov_solver_handles_a_coupled_hurwitz_matrix_and_rejects_an_unstable_one() {
        let mut a = error_dynamics(&Vector2::new(20.0, 40.0), &Vector2::new(5.0, 9.0));
        a[(2, 1)] = -3.0;
        a[(3, 2)] = 1.5;
        let q = Matrix4::identity() * 2.0;
        let p = solve_lyapunov4(&a, &q).unwrap();
        assert!(residual(&a, &p, &q) < 1e-11);
        let unstable = -a;
        assert!(solve_lyapunov4(&unstable, &q).is_none());
    }
}
