//! The hand-written Lyapunov and Riccati solves against closed forms and residuals computed here.

use nalgebra::{Matrix2, Matrix4, Vector4};
use turret_law::solve::{
    RESIDUAL_TOL, care_accepts, care_residual, care4, lyapunov_accepts, lyapunov_residual, lyapunov2, lyapunov4,
};

#[test]
fn lyapunov2_of_a_companion_matrix_is_the_closed_form() {
    // A = [0 1; -a -b]: p12 = q11/(2a), p22 = (q22 + 2 p12)/(2b), p11 = a p22 + b p12 - q12.
    for (a, b, q11, q12, q22) in [(1.0, 2.0, 2.0, 0.0, 2.0), (1.5, 2.5, 2.0, 0.3, 1.0), (40.0, 0.2, 0.5, -0.1, 7.0)] {
        let p = lyapunov2(&Matrix2::new(0.0, 1.0, -a, -b), &Matrix2::new(q11, q12, q12, q22)).unwrap();
        let p12 = q11 / (2.0 * a);
        let p22 = (q22 + 2.0 * p12) / (2.0 * b);
        let p11 = a * p22 + b * p12 - q12;
        let want = Matrix2::new(p11, p12, p12, p22);
        assert!((p - want).norm() <= 1e-12 * want.norm(), "{p} vs {want}");
    }
}

#[test]
fn lyapunov2_of_a_diagonal_matrix_is_q_over_the_eigenvalue_sums() {
    // A = diag(l1, l2): P_ij = -Q_ij / (l_i + l_j).
    let (l1, l2) = (-0.5, -3.0);
    let q = Matrix2::new(1.0, 0.4, 0.4, 2.0);
    let p = lyapunov2(&Matrix2::new(l1, 0.0, 0.0, l2), &q).unwrap();
    let want = Matrix2::new(-1.0 / (2.0 * l1), -0.4 / (l1 + l2), -0.4 / (l1 + l2), -2.0 / (2.0 * l2));
    assert!((p - want).norm() <= 1e-13 * want.norm(), "{p} vs {want}");
}

#[test]
fn lyapunov2_of_a_full_matrix_has_zero_residual() {
    let a = Matrix2::new(-1.0, 2.0, -3.0, -4.0);
    let q = Matrix2::new(3.0, -0.5, -0.5, 1.0);
    let p = lyapunov2(&a, &q).unwrap();
    // A^T P + P A + Q by hand, entry by entry.
    let r = |i: usize, j: usize| (0..2).map(|k| a[(k, i)] * p[(k, j)] + p[(i, k)] * a[(k, j)]).sum::<f64>() + q[(i, j)];
    for (i, j) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
        assert!(r(i, j).abs() < 1e-13, "residual ({i},{j}) = {}", r(i, j));
    }
    assert_eq!(p[(0, 1)], p[(1, 0)]);
}

#[test]
fn lyapunov_without_a_unique_solution_is_refused() {
    // l1 + l2 = 0: the Lyapunov operator is singular.
    assert!(lyapunov2(&Matrix2::new(1.0, 0.0, 0.0, -1.0), &Matrix2::identity()).is_none());
    assert!(lyapunov2(&Matrix2::new(0.0, 1.0, 0.0, 1.0), &(2.0 * Matrix2::identity())).is_none());
    let a = Matrix4::from_diagonal(&Vector4::new(-1.0, 1.0, -2.0, -3.0));
    assert!(lyapunov4(&a, &Matrix4::identity()).is_none());
}

#[test]
fn lyapunov4_of_a_diagonal_matrix_is_q_over_the_eigenvalue_sums() {
    let l = [-0.5, -1.0, -2.5, -7.0];
    let q = Matrix4::from_fn(|i, j| if i == j { 1.0 + i as f64 } else { 0.1 * (i + j) as f64 });
    let p = lyapunov4(&Matrix4::from_diagonal(&Vector4::from_column_slice(&l)), &q).unwrap();
    let want = Matrix4::from_fn(|i, j| -q[(i, j)] / (l[i] + l[j]));
    assert!((p - want).norm() <= 1e-13 * want.norm(), "{p} vs {want}");
}

#[test]
fn lyapunov4_of_a_full_matrix_has_zero_residual() {
    // Upper triangular with a negative diagonal: Hurwitz, and every entry of the Kronecker form is used.
    let a = Matrix4::new(-1.0, 0.5, -0.3, 0.2, 0.0, -2.0, 0.7, -0.4, 0.0, 0.0, -0.8, 0.9, 0.0, 0.0, 0.0, -3.0)
        + Matrix4::from_fn(|i, j| if i > j { 0.05 * (i + 2 * j) as f64 } else { 0.0 });
    let q = Matrix4::from_fn(|i, j| if i == j { 2.0 } else { 0.2 / (1 + i + j) as f64 });
    let p = lyapunov4(&a, &q).unwrap();
    let mut worst = 0.0f64;
    for i in 0..4 {
        for j in 0..4 {
            let r: f64 = (0..4).map(|k| a[(k, i)] * p[(k, j)] + p[(i, k)] * a[(k, j)]).sum::<f64>() + q[(i, j)];
            worst = worst.max(r.abs());
        }
    }
    assert!(worst < 1e-12, "residual {worst}");
    assert_eq!(p, p.transpose());
}

#[test]
fn residuals_are_the_frobenius_norms_of_the_equations() {
    let a = Matrix4::from_fn(|i, j| (i as f64 - 2.0 * j as f64) / 3.0);
    let p = Matrix4::from_fn(|i, j| 1.0 / (1 + i + j) as f64);
    let q = Matrix4::from_fn(|i, j| if i == j { 1.5 } else { 0.25 });
    let s = Matrix4::from_fn(|i, j| 0.1 * (i * j) as f64);
    let frob = |m: Matrix4<f64>| m.iter().map(|v| v * v).sum::<f64>().sqrt();
    let lyap = frob(a.transpose() * p + p * a + q);
    let care = frob(a.transpose() * p + p * a - p * s * p + q);
    assert!((lyapunov_residual(&a, &p, &q) - lyap).abs() < 1e-14 * lyap);
    assert!((care_residual(&a, &s, &q, &p) - care).abs() < 1e-14 * care);
}

/// Decoupled scalar Riccati equations 2 a p - s p^2 + q = 0: the stabilising root is (a + sqrt(a^2 + s q)) / s,
/// for stable and unstable a alike.
#[test]
fn care4_of_decoupled_scalars_is_the_stabilising_root() {
    let a = [1.5, -0.5, 0.0, 3.0];
    let s = [2.0, 0.5, 1.0, 0.1];
    let q = [1.0, 3.0, 0.2, 5.0];
    let d = |v: [f64; 4]| Matrix4::from_diagonal(&Vector4::from_column_slice(&v));
    let p = care4(&d(a), &d(s), &d(q)).unwrap();
    for i in 0..4 {
        let want = (a[i] + (a[i] * a[i] + s[i] * q[i]).sqrt()) / s[i];
        assert!((p[(i, i)] - want).abs() < 1e-12 * want, "p{i}{i} = {} want {want}", p[(i, i)]);
        for j in 0..4 {
            if i != j {
                assert!(p[(i, j)].abs() < 1e-12, "off-diagonal ({i},{j}) = {}", p[(i, j)]);
            }
        }
    }
}

/// Double integrators x'' = b u with Q = I, R = 1: p12 = 1/b, p22 = sqrt(1 + 2/b)/b, p11 = b p22; badly
/// scaled b on one pair.
#[test]
fn care4_of_double_integrators_is_the_closed_form_even_badly_scaled() {
    for (b1, b2) in [(1.0, 1.0), (1e3, 0.02), (1.75e-4, 6.5e-6)] {
        let mut a = Matrix4::zeros();
        a[(0, 1)] = 1.0;
        a[(2, 3)] = 1.0;
        let s = Matrix4::from_diagonal(&Vector4::new(0.0, b1 * b1, 0.0, b2 * b2));
        let p = care4(&a, &s, &Matrix4::identity()).unwrap();
        for (k, b) in [(0, b1), (2, b2)] {
            let p22 = (1.0 + 2.0 / b).sqrt() / b;
            let want = [b * p22, 1.0 / b, p22];
            let got = [p[(k, k)], p[(k, k + 1)], p[(k + 1, k + 1)]];
            for n in 0..3 {
                assert!((got[n] - want[n]).abs() < 1e-11 * want[n], "b = {b}: {got:?} vs {want:?}");
            }
        }
    }
}

#[test]
fn care4_refuses_an_unstabilisable_pair() {
    // An unstable mode (a = 1 on state 1) that the input (on state 2 only) cannot reach.
    let a = Matrix4::identity();
    let s = Matrix4::from_diagonal(&Vector4::new(0.0, 1.0, 1.0, 1.0));
    assert!(care4(&a, &s, &Matrix4::identity()).is_none());
}

/// The sign iteration's determinant scaling needs det(H) > 0 in floating point; with the Hamiltonian's eigenvalues
/// ~1e-45 it underflows to 0 and the iteration runs unscaled, which still converges: the decoupled stabilising
/// roots (a + sqrt(a^2 + s q)) / s come out as for well-scaled data.
#[test]
fn care4_solves_a_system_whose_hamiltonian_determinant_underflows() {
    let tiny = 1e-45;
    let a = [1.0, -2.0, 0.0, 3.0].map(|v| v * tiny);
    let s = [1.0, 2.0, 0.5, 1.0].map(|v| v * tiny);
    let q = [1.0, 0.5, 2.0, 3.0].map(|v| v * tiny);
    let d = |v: [f64; 4]| Matrix4::from_diagonal(&Vector4::from_column_slice(&v));
    let mut h = nalgebra::SMatrix::<f64, 8, 8>::zeros();
    for i in 0..4 {
        (h[(i, i)], h[(i, i + 4)], h[(i + 4, i)], h[(i + 4, i + 4)]) = (a[i], -s[i], -q[i], -a[i]);
    }
    assert_eq!(h.determinant(), 0.0, "det(H) must underflow for this test to mean anything");
    let p = care4(&d(a), &d(s), &d(q)).expect("solved unscaled");
    assert_decoupled_roots(&p, a, s, q);
}

/// P of decoupled scalar Riccati equations 2 a p - s p^2 + q = 0: each diagonal entry is the stabilising
/// root (a + sqrt(a^2 + s q)) / s, to 1e-10.
fn assert_decoupled_roots(p: &Matrix4<f64>, a: [f64; 4], s: [f64; 4], q: [f64; 4]) {
    for i in 0..4 {
        let want = (a[i] + (a[i] * a[i] + s[i] * q[i]).sqrt()) / s[i];
        assert!((p[(i, i)] - want).abs() < 1e-10 * want, "p{i}{i} = {} want {want}", p[(i, i)]);
    }
}

/// Widely spread scales: one decoupled pair with a = 1e60, the others ~1. Unscaled, the sign iteration would
/// need ~log2(1e60) ~ 200 halvings for the large eigenvalue; the determinant scaling (det(H) = 1e240 is
/// representable) brings it within the iteration limit, and the roots (a + sqrt(a^2 + s q)) / s come out.
#[test]
fn care4_solves_decoupled_scalars_spread_over_sixty_decades() {
    let a = [1e60, -1.0, 0.5, 2.0];
    let s = [1.0, 2.0, 0.5, 1.0];
    let q = [1.0, 0.5, 2.0, 3.0];
    let d = |v: [f64; 4]| Matrix4::from_diagonal(&Vector4::from_column_slice(&v));
    let p = care4(&d(a), &d(s), &d(q)).expect("solved");
    assert_decoupled_roots(&p, a, s, q);
}

/// Numerical failure is a value: a Q holding NaN gives a NaN P from the linear solve, which the residual check
/// refuses (the 2x2 and the 4x4 solve alike).
#[test]
fn a_lyapunov_solve_with_a_nan_q_is_refused() {
    let q2 = Matrix2::new(1.0, 0.0, 0.0, f64::NAN);
    assert!(lyapunov2(&Matrix2::new(0.0, 1.0, -1.0, -2.0), &q2).is_none());
    let mut q4 = Matrix4::identity();
    q4[(2, 1)] = f64::NAN;
    assert!(lyapunov4(&Matrix4::from_diagonal(&Vector4::new(-1.0, -2.0, -3.0, -4.0)), &q4).is_none());
}

/// The Lyapunov acceptance rule is the one its documentation states: a residual just under
/// RESIDUAL_TOL (2 ||A|| ||P|| + ||Q||) is accepted, just over is refused, and a non-finite one never is.
/// The norms are chosen so that each term and factor of the scale moves it by far more than the 1 % margins.
#[test]
fn lyapunov_acceptance_is_the_relative_residual_bound() {
    for (a, p, q) in [(3.0, 5.0, 7.0), (0.5, 40.0, 3.0), (10.0, 0.2, 9.0)] {
        let bound = RESIDUAL_TOL * (2.0 * a * p + q);
        assert!(lyapunov_accepts(0.99 * bound, a, p, q), "{a} {p} {q}");
        assert!(!lyapunov_accepts(1.01 * bound, a, p, q), "{a} {p} {q}");
        assert!(!lyapunov_accepts(f64::NAN, a, p, q) && !lyapunov_accepts(f64::INFINITY, a, p, q));
    }
}

/// The Riccati acceptance rule: a P whose residual is just under RESIDUAL_TOL (2 ||A^T P|| + ||P S P|| + ||Q||)
/// is accepted and just over refused. The residual is made to measure: for chosen A, S, P and a residual
/// matrix E, Q := E - (A^T P + P A - P S P) makes A^T P + P A - P S P + Q = E exactly (up to rounding far below
/// the 1 % margins). The three terms of the scale are of one size, so every term and factor counts.
#[test]
fn care_acceptance_is_the_relative_residual_bound() {
    let a = Matrix4::new(0.0, 1.0, 0.0, 0.0, -2.0, -0.3, 0.5, 0.0, 0.0, 0.0, 0.0, 1.0, 0.4, 0.0, -3.0, -0.7);
    let s = Matrix4::from_diagonal(&Vector4::new(0.0, 0.8, 0.0, 1.3));
    let p = Matrix4::new(2.0, 0.3, 0.1, 0.0, 0.3, 1.5, 0.0, 0.2, 0.1, 0.0, 1.8, 0.4, 0.0, 0.2, 0.4, 1.1);
    let e_dir: Matrix4<f64> = Matrix4::from_fn(|i, j| if i == j { 1.0 } else { 0.25 });
    let terms = a.transpose() * p + p * a - p * s * p;
    let q_of = |r: f64| e_dir * (r / e_dir.norm()) - terms;
    // The scale with Q at zero residual; E changes ||Q|| by ~1e-9 of itself.
    let q0 = q_of(0.0);
    let scale = 2.0 * (a.transpose() * p).norm() + (p * s * p).norm() + q0.norm();
    let (t1, t2, t3) = (2.0 * (a.transpose() * p).norm(), (p * s * p).norm(), q0.norm());
    assert!(t1.min(t2).min(t3) > 0.1 * scale, "each term matters: {t1} {t2} {t3}");
    for (factor, accepted) in [(0.99, true), (1.01, false)] {
        let q = q_of(factor * RESIDUAL_TOL * scale);
        let r = care_residual(&a, &s, &q, &p);
        assert!((r / (factor * RESIDUAL_TOL * scale) - 1.0).abs() < 1e-3, "residual made to measure: {r}");
        assert_eq!(care_accepts(&a, &s, &q, &p), accepted, "residual {factor} of the bound");
    }
}
