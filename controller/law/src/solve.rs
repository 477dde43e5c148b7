//! Hand-written Lyapunov and Riccati solves on fixed-size stack matrices.
//!
//! Why by hand: the sizes are tiny and fixed (2x2, 4x4), the solves run once at start-up, and no maintained
//! Rust crate offers a continuous-time Lyapunov or algebraic Riccati solver on nalgebra's static matrices
//! without LAPACK/BLAS system libraries (which the build must not need). Each solve is checked by its residual
//! and returns `None` rather than an inaccurate answer.

use nalgebra::{Matrix2, Matrix3, Matrix4, SMatrix, SVector, Vector3};

type Matrix8 = SMatrix<f64, 8, 8>;
type Matrix16 = SMatrix<f64, 16, 16>;

/// Relative residual ||A^T P + P A + Q|| / (2 ||A|| ||P|| + ||Q||) accepted by the solvers.
pub const RESIDUAL_TOL: f64 = 1e-9;

/// P with A^T P + P A + Q = 0 for a 2x2 Hurwitz A and symmetric Q: a 3x3 linear system in (p11, p12, p22).
pub fn lyapunov2(a: &Matrix2<f64>, q: &Matrix2<f64>) -> Option<Matrix2<f64>> {
    let (a11, a12, a21, a22) = (a[(0, 0)], a[(0, 1)], a[(1, 0)], a[(1, 1)]);
    // Entries (1,1), (1,2), (2,2) of A^T P + P A, linear in (p11, p12, p22).
    let m = Matrix3::new(2.0 * a11, 2.0 * a21, 0.0, a12, a11 + a22, a21, 0.0, 2.0 * a12, 2.0 * a22);
    let rhs = -Vector3::new(q[(0, 0)], 0.5 * (q[(0, 1)] + q[(1, 0)]), q[(1, 1)]);
    let p = m.lu().solve(&rhs)?;
    let p = Matrix2::new(p[0], p[1], p[1], p[2]);
    lyapunov_accepts(lyapunov_residual(a, &p, q), a.norm(), p.norm(), q.norm()).then_some(p)
}

/// P with A^T P + P A + Q = 0 for a 4x4 A (no eigenvalue pair summing to 0), by the Kronecker form
/// (I (x) A^T + A^T (x) I) vec(P) = -vec(Q).
pub fn lyapunov4(a: &Matrix4<f64>, q: &Matrix4<f64>) -> Option<Matrix4<f64>> {
    let at = a.transpose();
    let mut k = Matrix16::zeros();
    for i in 0..4 {
        for j in 0..4 {
            for r in 0..4 {
                // Column-major vec: entry (r, c) of P sits at r + 4 c.
                k[(r + 4 * j, r + 4 * i)] += at[(j, i)];
                k[(i + 4 * r, j + 4 * r)] += at[(i, j)];
            }
        }
    }
    let rhs = -SVector::<f64, 16>::from_iterator(q.iter().copied());
    let v = k.lu().solve(&rhs)?;
    let p = Matrix4::from_iterator(v.iter().copied());
    let p = 0.5 * (p + p.transpose());
    lyapunov_accepts(lyapunov_residual(a, &p, q), a.norm(), p.norm(), q.norm()).then_some(p)
}

/// ||A^T P + P A + Q||, the unscaled residual of a Lyapunov solution.
pub fn lyapunov_residual<const N: usize>(
    a: &SMatrix<f64, N, N>,
    p: &SMatrix<f64, N, N>,
    q: &SMatrix<f64, N, N>,
) -> f64 {
    (a.transpose() * p + p * a + q).norm()
}

/// Stabilising P of the continuous algebraic Riccati equation A^T P + P A - P S P + Q = 0 (S = B R^-1 B^T
/// times whatever factor the caller wants), by the matrix sign function of the Hamiltonian with determinant
/// scaling, then the stable invariant subspace read off sign(H), refined by Newton (Kleinman) steps.
///
/// The problem is balanced first (a diagonal change of state x = T x~ and a scalar scaling of P, which leave
/// the closed-loop eigenvalues unchanged): the turret-barrel's B entries are 1e-4 to 1e-6 against an A of
/// order 1, so unbalanced the sign iteration stagnates above its tolerance and the solution's residual is
/// dominated by rounding in the largest entries. A solution is accepted when the closed loop A - S P is
/// Hurwitz and the balanced problem's relative residual passes [`care_accepts`].
pub fn care4(a: &Matrix4<f64>, s: &Matrix4<f64>, q: &Matrix4<f64>) -> Option<Matrix4<f64>> {
    let (t, c) = balance(s, q);
    // A~ = T^-1 A T, S~ = c T^-1 S T^-1, Q~ = T Q T / c; then P = c T^-1 P~ T^-1.
    let scale = |m: &Matrix4<f64>, f: &dyn Fn(usize, usize) -> f64| Matrix4::from_fn(|i, j| m[(i, j)] * f(i, j));
    let at = scale(a, &|i, j| t[j] / t[i]);
    let st = scale(s, &|i, j| c / (t[i] * t[j]));
    let qt = scale(q, &|i, j| t[i] * t[j] / c);
    let pt = care4_balanced(&at, &st, &qt)?;
    let p = scale(&pt, &|i, j| c / (t[i] * t[j]));
    let p = 0.5 * (p + p.transpose());
    p.iter().all(|v| v.is_finite()).then_some(p)
}

/// The diagonal T and the scalar c that balance S against Q: per axis pair (position, rate) with an input on
/// the rate, t = (S_rr / Q_rr)^(1/4) on both, so that the balanced S and Q are of one size on the rate; then c
/// makes ||S~|| = ||Q~||. Entries without an input keep t = 1.
fn balance(s: &Matrix4<f64>, q: &Matrix4<f64>) -> ([f64; 4], f64) {
    let mut t = [1.0; 4];
    for pair in [0, 2] {
        let (sr, qr) = (s[(pair + 1, pair + 1)], q[(pair + 1, pair + 1)]);
        if sr > 0.0 && qr > 0.0 && (sr / qr).is_finite() {
            let v = (sr / qr).powf(0.25);
            if v.is_finite() && v > 0.0 {
                t = if pair == 0 { [v, v, t[2], t[3]] } else { [t[0], t[1], v, v] };
            }
        }
    }
    let sn = Matrix4::from_fn(|i, j| s[(i, j)] / (t[i] * t[j])).norm();
    let qn = Matrix4::from_fn(|i, j| q[(i, j)] * t[i] * t[j]).norm();
    let c = (qn / sn).sqrt();
    (t, if c.is_finite() && c > 0.0 { c } else { 1.0 })
}

fn care4_balanced(a: &Matrix4<f64>, s: &Matrix4<f64>, q: &Matrix4<f64>) -> Option<Matrix4<f64>> {
    let mut h = Matrix8::zeros();
    h.fixed_view_mut::<4, 4>(0, 0).copy_from(a);
    h.fixed_view_mut::<4, 4>(0, 4).copy_from(&(-s));
    h.fixed_view_mut::<4, 4>(4, 0).copy_from(&(-q));
    h.fixed_view_mut::<4, 4>(4, 4).copy_from(&(-a.transpose()));

    let mut z = h;
    let mut converged = false;
    let mut last_change = f64::INFINITY;
    for _ in 0..200 {
        let inv = z.try_inverse()?;
        let det = z.determinant().abs();
        let c = if det.is_finite() && det > 0.0 { det.powf(1.0 / 8.0) } else { 1.0 };
        let next = 0.5 * (z / c + inv * c);
        let change = (next - z).norm() / next.norm();
        z = next;
        if !z.iter().all(|v| v.is_finite()) {
            return None;
        }
        // Converged, or stagnating at rounding level near convergence: the Newton steps below finish the job
        // and the acceptance rule judges the result.
        if change < 1e-13 || (change < 1e-8 && change >= last_change) {
            converged = true;
            break;
        }
        last_change = change;
    }
    if !converged {
        return None;
    }
    // The stable subspace is the null space of (sign(H) + I): [W11 + I, W12; W21, W22 + I] [I; P] = 0.
    let w11 = z.fixed_view::<4, 4>(0, 0).into_owned();
    let w12 = z.fixed_view::<4, 4>(0, 4).into_owned();
    let w21 = z.fixed_view::<4, 4>(4, 0).into_owned();
    let w22 = z.fixed_view::<4, 4>(4, 4).into_owned();
    let mut m = SMatrix::<f64, 8, 4>::zeros();
    m.fixed_view_mut::<4, 4>(0, 0).copy_from(&w12);
    m.fixed_view_mut::<4, 4>(4, 0).copy_from(&(w22 + Matrix4::identity()));
    let mut rhs = SMatrix::<f64, 8, 4>::zeros();
    rhs.fixed_view_mut::<4, 4>(0, 0).copy_from(&(-(w11 + Matrix4::identity())));
    rhs.fixed_view_mut::<4, 4>(4, 0).copy_from(&(-w21));
    // Least squares through the normal equations: M has full column rank when the pair is stabilisable.
    let p = (m.transpose() * m).lu().solve(&(m.transpose() * rhs))?;
    let mut p = 0.5 * (p + p.transpose());
    // Newton (Kleinman) refinement while it lowers the residual: each step is a Lyapunov solve of the closed
    // loop, quadratically convergent from a stabilising P.
    for _ in 0..8 {
        match newton_refine(a, s, q, &p) {
            Some(next) if care_residual(a, s, q, &next) < care_residual(a, s, q, &p) => p = next,
            _ => break,
        }
    }
    let hurwitz = (a - s * p).complex_eigenvalues().iter().all(|l| l.re < 0.0);
    (hurwitz && care_accepts(a, s, q, &p)).then_some(p)
}

/// The Riccati solvers' acceptance rule: ||A^T P + P A - P S P + Q|| <= RESIDUAL_TOL (2 ||A^T P|| + ||P S P|| +
/// ||Q||), the residual relative to the size of the equation's terms.
pub fn care_accepts(a: &Matrix4<f64>, s: &Matrix4<f64>, q: &Matrix4<f64>, p: &Matrix4<f64>) -> bool {
    let res = care_residual(a, s, q, p);
    let scale = 2.0 * (a.transpose() * p).norm() + (p * s * p).norm() + q.norm();
    res <= RESIDUAL_TOL * scale
}

fn newton_refine(a: &Matrix4<f64>, s: &Matrix4<f64>, q: &Matrix4<f64>, p: &Matrix4<f64>) -> Option<Matrix4<f64>> {
    let acl = a - s * p;
    lyapunov4(&acl, &(q + p * s * p))
}

/// ||A^T P + P A - P S P + Q||, the unscaled residual of a Riccati solution.
pub fn care_residual(a: &Matrix4<f64>, s: &Matrix4<f64>, q: &Matrix4<f64>, p: &Matrix4<f64>) -> f64 {
    (a.transpose() * p + p * a - p * s * p + q).norm()
}

/// The Lyapunov solvers' acceptance rule: a finite residual <= RESIDUAL_TOL (2 ||A|| ||P|| + ||Q||), given the
/// residual and the three Frobenius norms.
pub fn lyapunov_accepts(residual: f64, a_norm: f64, p_norm: f64, q_norm: f64) -> bool {
    residual.is_finite() && residual <= RESIDUAL_TOL * (2.0 * a_norm * p_norm + q_norm)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn section_vi_choice_gives_the_papers_p() {
        let a = Matrix2::new(0.0, 1.0, -1.0, -2.0);
        let p = lyapunov2(&a, &(2.0 * Matrix2::identity())).unwrap();
        assert!((p - Matrix2::new(3.0, 1.0, 1.0, 1.0)).norm() < 1e-12, "{p}");
    }

    #[test]
    fn lyapunov4_agrees_with_lyapunov2_on_a_block_diagonal_system() {
        let a2 = Matrix2::new(0.0, 1.0, -3.0, -0.5);
        let q2 = Matrix2::new(2.0, 0.3, 0.3, 1.0);
        let p2 = lyapunov2(&a2, &q2).unwrap();
        let mut a4 = Matrix4::zeros();
        let mut q4 = Matrix4::zeros();
        for blk in [0, 2] {
            a4.fixed_view_mut::<2, 2>(blk, blk).copy_from(&a2);
            q4.fixed_view_mut::<2, 2>(blk, blk).copy_from(&q2);
        }
        let p4 = lyapunov4(&a4, &q4).unwrap();
        assert!((p4.fixed_view::<2, 2>(2, 2) - p2).norm() < 1e-12);
        assert!(p4.fixed_view::<2, 2>(0, 2).norm() < 1e-12);
    }

    #[test]
    fn care_of_a_double_integrator_matches_the_closed_form() {
        // A = [0 1; 0 0], B = [0; 1], R = 1, Q = I: P = [sqrt3 1; 1 sqrt3], twice on the diagonal.
        let mut a = Matrix4::zeros();
        a[(0, 1)] = 1.0;
        a[(2, 3)] = 1.0;
        let mut s = Matrix4::zeros();
        s[(1, 1)] = 1.0;
        s[(3, 3)] = 1.0;
        let p = care4(&a, &s, &Matrix4::identity()).unwrap();
        let r3 = 3f64.sqrt();
        assert!((p[(0, 0)] - r3).abs() < 1e-10 && (p[(0, 1)] - 1.0).abs() < 1e-10 && (p[(1, 1)] - r3).abs() < 1e-10);
    }

    #[test]
    fn unstabilisable_pair_is_refused() {
        // An unstable mode that the input cannot reach has no stabilising solution.
        let mut a = Matrix4::identity();
        a[(0, 0)] = 1.0;
        let mut s = Matrix4::zeros();
        s[(1, 1)] = 1.0;
        assert!(care4(&a, &s, &Matrix4::identity()).is_none());
    }

    #[test]
    fn non_hurwitz_lyapunov2_gives_no_positive_definite_p() {
        // The printed a1 = 0, b1 = -1 (A = [0 1; 0 1]) is singular for this equation.
        let a = Matrix2::new(0.0, 1.0, 0.0, 1.0);
        assert!(lyapunov2(&a, &(2.0 * Matrix2::identity())).is_none());
    }

    proptest! {
        #[test]
        fn lyapunov2_residual_is_tiny(a in 0.01f64..100.0, b in 0.01f64..100.0, q11 in 0.1f64..10.0, q22 in 0.1f64..10.0, q12 in -0.09f64..0.09) {
            let am = Matrix2::new(0.0, 1.0, -a, -b);
            let q = Matrix2::new(q11, q12, q12, q22);
            let p = lyapunov2(&am, &q).unwrap();
            let rel = lyapunov_residual(&am, &p, &q) / (2.0 * am.norm() * p.norm() + q.norm());
            prop_assert!(rel < 1e-12, "relative residual {rel}");
            prop_assert!(p.symmetric_eigenvalues().min() > 0.0);
        }

        #[test]
        fn care4_residual_is_tiny_and_closed_loop_is_stable(
            entries in proptest::collection::vec(-2.0f64..2.0, 16),
            b_diag in proptest::collection::vec(0.1f64..10.0, 4),
        ) {
            let a = Matrix4::from_iterator(entries.iter().copied());
            let s = Matrix4::from_diagonal(&nalgebra::Vector4::from_iterator(b_diag.iter().map(|v| v * v)));
            let q = Matrix4::identity();
            let p = care4(&a, &s, &q).unwrap();
            let scale = 2.0 * (a.transpose() * p).norm() + (p * s * p).norm() + q.norm();
            prop_assert!(care_residual(&a, &s, &q, &p) / scale < 1e-10);
            let eig = (a - s * p).complex_eigenvalues();
            prop_assert!(eig.iter().all(|l| l.re < 0.0), "closed loop not Hurwitz: {eig}");
        }
    }
}
