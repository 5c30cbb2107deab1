//! Discrete algebraic Riccati equation by fixed-point iteration, and the
//! zero-order-hold discretisation the LQ design needs.
//!
//! `P = AᵀPA − AᵀPB (R + BᵀPB)⁻¹ BᵀPA + Q`, iterated from `P₀ = Q` until the
//! largest change is below a tolerance; the optimal state feedback is
//! `u = −K x` with `K = (R + BᵀPB)⁻¹ BᵀPA`.

use nalgebra::{DMatrix, SMatrix};

/// Solution of the DARE.
#[derive(Debug, Clone, PartialEq)]
pub struct DareSolution<const N: usize, const M: usize> {
    /// Stabilising solution P (symmetric, positive semi-definite).
    pub p: SMatrix<f64, N, N>,
    /// Optimal gain K.
    pub k: SMatrix<f64, M, N>,
    /// Iterations used.
    pub iterations: usize,
}

/// Why the DARE iteration failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DareError {
    /// `R + BᵀPB` became singular.
    #[error("R + BᵀPB is singular")]
    Singular,
    /// No convergence within the iteration budget.
    #[error("no convergence after {0} iterations")]
    NoConvergence(usize),
}

/// Solve the DARE by iterating the Riccati difference equation.
pub fn solve_dare<const N: usize, const M: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, M>,
    q: &SMatrix<f64, N, N>,
    r: &SMatrix<f64, M, M>,
    tol: f64,
    max_iter: usize,
) -> Result<DareSolution<N, M>, DareError> {
    let mut p = *q;
    for it in 1..=max_iter {
        let s = r + b.transpose() * p * b;
        let s_inv = s.try_inverse().ok_or(DareError::Singular)?;
        let k = s_inv * b.transpose() * p * a;
        let next = a.transpose() * p * a - a.transpose() * p * b * k + q;
        let next = (next + next.transpose()) * 0.5;
        let delta = (next - p).abs().max();
        p = next;
        if delta < tol * (1.0 + p.abs().max()) {
            let s_inv = (r + b.transpose() * p * b)
                .try_inverse()
                .ok_or(DareError::Singular)?;
            let k = s_inv * b.transpose() * p * a;
            return Ok(DareSolution {
                p,
                k,
                iterations: it,
            });
        }
    }
    Err(DareError::NoConvergence(max_iter))
}

/// Largest absolute entry of the DARE residual for a candidate P.
pub fn dare_residual<const N: usize, const M: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, M>,
    q: &SMatrix<f64, N, N>,
    r: &SMatrix<f64, M, M>,
    p: &SMatrix<f64, N, N>,
) -> f64 {
    let s = r + b.transpose() * p * b;
    let s_inv = s.try_inverse().unwrap_or_else(SMatrix::zeros);
    let rhs = a.transpose() * p * a - a.transpose() * p * b * s_inv * b.transpose() * p * a + q;
    (rhs - p).abs().max()
}

/// Zero-order-hold discretisation of `ẋ = A x + B u` with period `dt_s`,
/// through the matrix exponential of the augmented `[[A, B], [0, 0]]`.
pub fn discretize_zoh<const N: usize, const M: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, M>,
    dt_s: f64,
) -> (SMatrix<f64, N, N>, SMatrix<f64, N, M>) {
    let mut aug = DMatrix::<f64>::zeros(N + M, N + M);
    aug.view_mut((0, 0), (N, N)).copy_from(&(a * dt_s));
    aug.view_mut((0, N), (N, M)).copy_from(&(b * dt_s));
    let e = aug.exp();
    let ad = SMatrix::<f64, N, N>::from_fn(|i, j| e[(i, j)]);
    let bd = SMatrix::<f64, N, M>::from_fn(|i, j| e[(i, N + j)]);
    (ad, bd)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix1, Matrix2, Vector2};

    #[test]
    fn scalar_dare_matches_the_closed_form() {
        // a=1, b=1, q=1, r=1: p = p − p²/(1+p) + 1 → p² − p − 1 = 0,
        // p = (1+√5)/2 (golden ratio), k = p/(1+p).
        let one = Matrix1::new(1.0);
        let sol = solve_dare(&one, &one, &one, &one, 1e-13, 10_000).unwrap();
        let phi = (1.0 + 5f64.sqrt()) / 2.0;
        assert!((sol.p[(0, 0)] - phi).abs() < 1e-9);
        assert!((sol.k[(0, 0)] - phi / (1.0 + phi)).abs() < 1e-9);
    }

    #[test]
    fn double_integrator_solution_satisfies_the_equation_and_stabilises() {
        let dt = 0.05;
        let a = Matrix2::new(1.0, dt, 0.0, 1.0);
        let b = Vector2::new(0.5 * dt * dt, dt);
        let q = Matrix2::new(1.0, 0.0, 0.0, 0.1);
        let r = Matrix1::new(0.5);
        let sol = solve_dare(&a, &b, &q, &r, 1e-14, 100_000).unwrap();
        assert!(dare_residual(&a, &b, &q, &r, &sol.p) < 1e-8);
        // Closed loop A − BK has spectral radius < 1.
        let acl = a - b * sol.k;
        let eig = acl.complex_eigenvalues();
        assert!(eig.iter().all(|l| l.norm() < 1.0), "{eig:?}");
        // A wrong P has a large residual (the check can fail).
        assert!(dare_residual(&a, &b, &q, &r, &(sol.p * 1.1)) > 1e-3);
    }

    #[test]
    fn zoh_of_a_first_order_lag_is_exact() {
        // ẋ = −x/T + u/T: a_d = e^{−dt/T}, b_d = 1 − e^{−dt/T}.
        let t = 0.4;
        let (ad, bd) = discretize_zoh(&Matrix1::new(-1.0 / t), &Matrix1::new(1.0 / t), 0.05);
        let e = (-0.05f64 / t).exp();
        assert!((ad[(0, 0)] - e).abs() < 1e-12);
        assert!((bd[(0, 0)] - (1.0 - e)).abs() < 1e-12);
    }
}
