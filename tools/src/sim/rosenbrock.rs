//! Rodas3: a 4-stage, order-3, L-stable, stiffly accurate Rosenbrock method with an embedded order-2
//! error estimate (Sandu et al. 1997, "Benchmarking stiff ODE solvers for atmospheric chemistry problems
//! II: Rosenbrock solvers", the coefficients of KPP's `Rodas3`), with a finite-difference Jacobian, an
//! nalgebra LU per step and step-size control.
//!
//! Why hand-written: the continuous ARC closed loop has time constants from ~0.1 s down to ~1 ns, so it needs
//! an L-stable linearly-implicit method with error control. No maintained Rust crate offers a stiff
//! Rosenbrock method with error control for small fixed-size systems (the ODE crates found either stop at
//! explicit Runge-Kutta or are unmaintained/dynamic-size only); a 5-state Rosenbrock step is ~100 lines.
//!
//! Stage equations, in the form that needs no matrix-vector product with J:
//!   (I / (h gamma) - J) k_i = f(t + alpha_i h, y + sum_j a_ij k_j) + sum_j (c_ij / h) k_j + h gamma_i df/dt,
//!   y_new = y + sum_i m_i k_i,   err = sum_i e_i k_i.
//! L-stability matters here: the fast modes (~1e9 1/s) are damped at any step size instead of ringing.

use nalgebra::{Const, DimMin, SMatrix, SVector};

const GAMMA: f64 = 0.5;
/// a_ij (i > j), row-major lower triangle: a21, a31, a32, a41, a42, a43.
const A: [f64; 6] = [0.0, 2.0, 0.0, 2.0, 0.0, 1.0];
/// c_ij (i > j): c21, c31, c32, c41, c42, c43.
const C: [f64; 6] = [4.0, 1.0, -1.0, 1.0, -1.0, -8.0 / 3.0];
const M: [f64; 4] = [2.0, 0.0, 1.0, 1.0];
const E: [f64; 4] = [0.0, 0.0, 0.0, 1.0];
const ALPHA: [f64; 4] = [0.0, 0.0, 1.0, 1.0];
const GAMMA_I: [f64; 4] = [0.5, 1.5, 0.0, 0.0];
/// Order of the embedded error estimate + 1 (the exponent of the step-size rule).
const ERROR_ORDER: f64 = 3.0;

fn lower(k: usize, i: usize, j: usize) -> f64 {
    // Index of (i, j), i > j >= 0, in a packed strictly-lower triangle of a 4x4 matrix.
    let idx = i * (i - 1) / 2 + j;
    if k == 0 { A[idx] } else { C[idx] }
}

/// Tolerances and limits of an integration.
#[derive(Debug, Clone, Copy)]
pub struct Options {
    pub rtol: f64,
    pub atol: f64,
    /// First trial step, s.
    pub h0: f64,
    /// Largest step, s.
    pub h_max: f64,
    /// Steps smaller than this (relative to |t|, plus an absolute floor) count as a failure.
    pub h_min: f64,
    /// Accepted + rejected steps allowed over the whole integration.
    pub max_steps: u64,
}

impl Default for Options {
    fn default() -> Self {
        Self { rtol: 1e-6, atol: 1e-9, h0: 1e-6, h_max: f64::INFINITY, h_min: 1e-15, max_steps: 50_000_000 }
    }
}

/// Work counters.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Stats {
    pub accepted: u64,
    pub rejected: u64,
    pub rhs_evals: u64,
    pub jacobians: u64,
    pub lu_decompositions: u64,
    /// Steps retried because the right-hand side refused a trial state.
    pub rhs_refusals: u64,
    /// Smallest and largest accepted step, s (0 before the first).
    pub h_min_accepted: f64,
    pub h_max_accepted: f64,
}

/// Why an integration stopped early.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Failure {
    /// The step size needed fell below the floor: the solution is (numerically) blowing up or singular.
    StepSizeUnderflow {
        t: f64,
        h: f64,
    },
    /// The iteration matrix was singular.
    SingularMatrix {
        t: f64,
        h: f64,
    },
    TooManySteps {
        t: f64,
        steps: u64,
    },
    /// The right-hand side refused the current (accepted) state itself.
    RhsRefused {
        t: f64,
    },
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Failure::StepSizeUnderflow { t, h } => write!(f, "step size underflow at t = {t} s (h = {h:e} s)"),
            Failure::SingularMatrix { t, h } => write!(f, "singular iteration matrix at t = {t} s (h = {h:e} s)"),
            Failure::TooManySteps { t, steps } => write!(f, "step limit {steps} reached at t = {t} s"),
            Failure::RhsRefused { t } => write!(f, "the model refused the state at t = {t} s"),
        }
    }
}

/// Integrator state: the current solution and the step size the controller proposes next.
#[derive(Debug, Clone)]
pub struct Rodas3<const N: usize> {
    pub t: f64,
    pub y: SVector<f64, N>,
    h: f64,
    pub opts: Options,
    pub stats: Stats,
}

/// One attempted step: the candidate solution and its scaled error (<= 1 accepts).
struct Attempt<const N: usize> {
    y_new: SVector<f64, N>,
    err: SVector<f64, N>,
}

impl<const N: usize> Rodas3<N>
where
    // What nalgebra's LU needs of a fixed size.
    Const<N>: DimMin<Const<N>, Output = Const<N>>,
{
    pub fn new(t0: f64, y0: SVector<f64, N>, opts: Options) -> Self {
        Self { t: t0, y: y0, h: opts.h0, opts, stats: Stats::default() }
    }

    fn eval<F>(&mut self, f: &mut F, t: f64, y: &SVector<f64, N>) -> Option<SVector<f64, N>>
    where
        F: FnMut(f64, &SVector<f64, N>) -> Option<SVector<f64, N>>,
    {
        self.stats.rhs_evals += 1;
        f(t, y).filter(|v| v.iter().all(|x| x.is_finite()))
    }

    /// Forward-difference Jacobian and time derivative at (t, y) (Hairer's increment rule).
    fn jacobian<F>(&mut self, f: &mut F, f0: &SVector<f64, N>) -> Option<(SMatrix<f64, N, N>, SVector<f64, N>)>
    where
        F: FnMut(f64, &SVector<f64, N>) -> Option<SVector<f64, N>>,
    {
        self.stats.jacobians += 1;
        let (t, y) = (self.t, self.y);
        let mut jac = SMatrix::<f64, N, N>::zeros();
        for j in 0..N {
            let delta = (f64::EPSILON * y[j].abs().max(1e-5)).sqrt();
            let mut yp = y;
            yp[j] += delta;
            let fp = self.eval(f, t, &yp)?;
            jac.set_column(j, &((fp - f0) / delta));
        }
        let dt = (f64::EPSILON * t.abs().max(1e-5)).sqrt();
        let ft = self.eval(f, t + dt, &y)?;
        Some((jac, (ft - f0) / dt))
    }

    /// One Rodas3 step of size h from (t, y) with Jacobian `jac`; None if f refused a stage or LU failed.
    fn attempt<F>(
        &mut self,
        f: &mut F,
        h: f64,
        f0: &SVector<f64, N>,
        jac: &SMatrix<f64, N, N>,
        dfdt: &SVector<f64, N>,
    ) -> Result<Option<Attempt<N>>, Failure>
    where
        F: FnMut(f64, &SVector<f64, N>) -> Option<SVector<f64, N>>,
    {
        let (t, y) = (self.t, self.y);
        let mut g = -jac;
        for i in 0..N {
            g[(i, i)] += 1.0 / (h * GAMMA);
        }
        self.stats.lu_decompositions += 1;
        let lu = g.lu();
        if !lu.is_invertible() {
            return Err(Failure::SingularMatrix { t, h });
        }
        let mut k = [SVector::<f64, N>::zeros(); 4];
        for s in 0..4 {
            // A stage at (t, y) itself (Rodas3's second one: a21 = 0, alpha2 = 0) reuses f0.
            let same_point = ALPHA[s] == 0.0 && (0..s).all(|j| lower(0, s, j) == 0.0);
            let mut rhs = if same_point {
                *f0
            } else {
                let mut ys = y;
                for (j, kj) in k.iter().enumerate().take(s) {
                    let a = lower(0, s, j);
                    if a != 0.0 {
                        ys += kj * a;
                    }
                }
                match self.eval(f, t + ALPHA[s] * h, &ys) {
                    Some(v) => v,
                    None => return Ok(None),
                }
            };
            for (j, kj) in k.iter().enumerate().take(s) {
                rhs += kj * (lower(1, s, j) / h);
            }
            if GAMMA_I[s] != 0.0 {
                rhs += dfdt * (h * GAMMA_I[s]);
            }
            match lu.solve(&rhs) {
                Some(ks) => k[s] = ks,
                None => return Err(Failure::SingularMatrix { t, h }),
            }
        }
        let mut y_new = y;
        let mut err = SVector::<f64, N>::zeros();
        for s in 0..4 {
            y_new += k[s] * M[s];
            err += k[s] * E[s];
        }
        Ok(Some(Attempt { y_new, err }))
    }

    fn error_norm(&self, a: &Attempt<N>) -> f64 {
        let mut sum = 0.0;
        for i in 0..N {
            let scale = self.opts.atol + self.opts.rtol * self.y[i].abs().max(a.y_new[i].abs());
            sum += (a.err[i] / scale).powi(2);
        }
        (sum / N as f64).sqrt()
    }

    /// Advances to exactly `t_end` with adaptive steps (the last step is shortened to land on it).
    pub fn integrate_to<F>(&mut self, f: &mut F, t_end: f64) -> Result<(), Failure>
    where
        F: FnMut(f64, &SVector<f64, N>) -> Option<SVector<f64, N>>,
    {
        while self.t < t_end {
            self.step(f, t_end)?;
        }
        Ok(())
    }

    /// One accepted step, not past `t_limit` (retrying rejected trials). Returns the step taken.
    pub fn step<F>(&mut self, f: &mut F, t_limit: f64) -> Result<f64, Failure>
    where
        F: FnMut(f64, &SVector<f64, N>) -> Option<SVector<f64, N>>,
    {
        let t = self.t;
        let Some(f0) = self.eval(f, t, &self.y.clone()) else { return Err(Failure::RhsRefused { t }) };
        let Some((jac, dfdt)) = self.jacobian(f, &f0) else { return Err(Failure::RhsRefused { t }) };
        let mut rejected_last = false;
        loop {
            if self.stats.accepted + self.stats.rejected >= self.opts.max_steps {
                return Err(Failure::TooManySteps { t, steps: self.opts.max_steps });
            }
            let h_floor = self.opts.h_min * t.abs().max(1.0);
            let mut h = self.h.min(self.opts.h_max);
            // Land exactly on t_limit; do not leave a sliver smaller than a hundredth of a step.
            let remaining = t_limit - t;
            let clipped = h >= remaining || remaining - h < 0.01 * h;
            if clipped {
                h = remaining;
            }
            if h < h_floor && !clipped {
                return Err(Failure::StepSizeUnderflow { t, h });
            }
            let attempt = self.attempt(f, h, &f0, &jac, &dfdt)?;
            let Some(attempt) = attempt else {
                // A stage left the model's domain: a smaller step keeps the stages near y.
                self.stats.rhs_refusals += 1;
                self.stats.rejected += 1;
                self.h = h * 0.25;
                rejected_last = true;
                continue;
            };
            let err = self.error_norm(&attempt);
            let err_ok = err.is_finite() && attempt.y_new.iter().all(|v| v.is_finite());
            let factor = if err_ok { (0.9 * err.max(1e-10).powf(-1.0 / ERROR_ORDER)).clamp(0.2, 6.0) } else { 0.2 };
            if err_ok && err <= 1.0 {
                self.t = if clipped { t_limit } else { t + h };
                self.y = attempt.y_new;
                self.stats.h_min_accepted = if self.stats.accepted == 0 { h } else { self.stats.h_min_accepted.min(h) };
                self.stats.h_max_accepted = self.stats.h_max_accepted.max(h);
                self.stats.accepted += 1;
                let grow = if rejected_last { factor.min(1.0) } else { factor };
                // A step clipped to land on t_limit says little about the natural step: keep the larger.
                let proposed = h * grow;
                self.h = if clipped { proposed.max(self.h.min(self.opts.h_max)) } else { proposed };
                return Ok(h);
            }
            self.stats.rejected += 1;
            rejected_last = true;
            self.h = h * factor.min(1.0);
            if self.h < h_floor {
                return Err(Failure::StepSizeUnderflow { t, h: self.h });
            }
        }
    }

    #[cfg(test)]
    fn single_step_for_test<F>(&mut self, f: &mut F, h: f64) -> (SVector<f64, N>, SVector<f64, N>)
    where
        F: FnMut(f64, &SVector<f64, N>) -> Option<SVector<f64, N>>,
    {
        let y = self.y;
        let f0 = self.eval(f, self.t, &y).unwrap();
        let (jac, dfdt) = self.jacobian(f, &f0).unwrap();
        let a = self.attempt(f, h, &f0, &jac, &dfdt).unwrap().unwrap();
        (a.y_new, a.err)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Vector1, Vector2, Vector3};

    #[test]
    fn local_error_has_order_four_and_the_estimate_order_three() {
        // y' = -y + sin(t) (non-autonomous, exercises the df/dt terms); exact flow from y(0) = 1.
        let exact = |t: f64| 1.5 * (-t).exp() + 0.5 * (t.sin() - t.cos());
        let mut f = |t: f64, y: &Vector1<f64>| Some(Vector1::new(-y[0] + t.sin()));
        let mut errs = Vec::new();
        let mut ests = Vec::new();
        for h in [0.05, 0.025, 0.0125] {
            let mut r = Rodas3::new(0.3, Vector1::new(exact(0.3)), Options::default());
            let (y, e) = r.single_step_for_test(&mut f, h);
            errs.push((y[0] - exact(0.3 + h)).abs());
            ests.push(e[0].abs());
        }
        for w in errs.windows(2) {
            let ratio = w[0] / w[1];
            assert!(ratio > 12.0 && ratio < 20.0, "local error ratio {ratio} (errs {errs:?}), order 3 gives 16");
        }
        for w in ests.windows(2) {
            let ratio = w[0] / w[1];
            assert!(ratio > 6.0 && ratio < 10.0, "estimate ratio {ratio} (ests {ests:?}), order 2 gives 8");
        }
    }

    #[test]
    fn stiff_linear_system_matches_its_closed_form() {
        // y' = A y with eigenvalues -1 and -1e8 (eigenvectors v1 = [1, 1], v2 = [1, -1]): the fast mode
        // must be damped at steps far beyond 1e-8 s, and the slow one followed to the tolerance.
        let (l1, l2) = (-1.0, -1.0e8);
        let a = nalgebra::Matrix2::new((l1 + l2) / 2.0, (l1 - l2) / 2.0, (l1 - l2) / 2.0, (l1 + l2) / 2.0);
        let mut f = |_t: f64, y: &Vector2<f64>| Some(a * y);
        let y0 = Vector2::new(2.0, 0.0); // = v1 + v2
        let opts = Options { rtol: 1e-8, atol: 1e-10, ..Options::default() };
        let mut r = Rodas3::new(0.0, y0, opts);
        r.integrate_to(&mut f, 5.0).unwrap();
        let exact = Vector2::new((l1 * 5.0_f64).exp(), (l1 * 5.0_f64).exp());
        let err = (r.y - exact).amax();
        assert!(err < 1e-8, "error {err:e}, y {:?}", r.y);
        // ~1.5k steps at lambda = -1e6; at -1e8 the finite-difference Jacobian's roundoff costs ~4x more steps.
        assert!(r.stats.accepted < 10_000, "{:?}", r.stats);
    }

    #[test]
    fn prothero_robinson_is_followed_at_large_steps() {
        // y' = lambda (y - g) + g', g = cos t, lambda = -1e9: the solution is g, the problem is as stiff as the
        // ARC loop at its worst; Rodas3 is stiffly accurate, so it stays on g without order reduction trouble.
        let lambda = -1.0e9;
        let mut f = |t: f64, y: &Vector1<f64>| Some(Vector1::new(lambda * (y[0] - t.cos()) - t.sin()));
        let mut r = Rodas3::new(0.0, Vector1::new(1.0), Options { rtol: 1e-7, atol: 1e-9, ..Options::default() });
        for k in 1..=100 {
            let t = k as f64 * 0.1;
            r.integrate_to(&mut f, t).unwrap();
            assert!((r.y[0] - t.cos()).abs() < 1e-6, "t {t}: {} vs {}", r.y[0], t.cos());
        }
        assert!(r.stats.accepted < 5_000, "{:?}", r.stats);
    }

    #[test]
    fn robertson_matches_the_reference_solution() {
        // Hairer & Wanner's reference values at t = 40.
        let mut f = |_t: f64, y: &Vector3<f64>| {
            Some(Vector3::new(
                -0.04 * y[0] + 1e4 * y[1] * y[2],
                0.04 * y[0] - 1e4 * y[1] * y[2] - 3e7 * y[1] * y[1],
                3e7 * y[1] * y[1],
            ))
        };
        let opts = Options { rtol: 1e-8, atol: 1e-14, ..Options::default() };
        let mut r = Rodas3::new(0.0, Vector3::new(1.0, 0.0, 0.0), opts);
        r.integrate_to(&mut f, 40.0).unwrap();
        let reference = [0.715_827_068_7, 9.185_534_765e-6, 0.284_163_745_7];
        for i in 0..3 {
            let rel = (r.y[i] - reference[i]).abs() / reference[i];
            assert!(rel < 1e-5, "component {i}: {} vs {} (rel {rel:e})", r.y[i], reference[i]);
        }
        assert!(((r.y[0] + r.y[1] + r.y[2]) - 1.0).abs() < 1e-10, "mass not conserved: {:?}", r.y);
    }

    #[test]
    fn van_der_pol_mu_1e3_converges_with_tolerance() {
        // No closed form: the solution at loose tolerance must approach the one at tight tolerance, with
        // an error that shrinks as the tolerance does, on a problem whose stiffness ratio is ~1e6.
        let mu = 1.0e3;
        let mut f = |_t: f64, y: &Vector2<f64>| Some(Vector2::new(y[1], mu * (1.0 - y[0] * y[0]) * y[1] - y[0]));
        type Rhs<'a> = &'a mut dyn FnMut(f64, &Vector2<f64>) -> Option<Vector2<f64>>;
        let run = |rtol: f64, f: Rhs| {
            let mut r = Rodas3::new(0.0, Vector2::new(2.0, 0.0), Options { rtol, atol: rtol, ..Options::default() });
            let mut g = |t: f64, y: &Vector2<f64>| f(t, y);
            r.integrate_to(&mut g, 2000.0).unwrap();
            (r.y, r.stats)
        };
        let (reference, _) = run(1e-10, &mut f);
        let (loose, stats_loose) = run(1e-5, &mut f);
        let (mid, _) = run(1e-7, &mut f);
        let e_loose = (loose[0] - reference[0]).abs();
        let e_mid = (mid[0] - reference[0]).abs();
        assert!(e_loose < 1e-2, "rtol 1e-5: y1 {} vs {}", loose[0], reference[0]);
        assert!(e_mid < e_loose || e_mid < 1e-6, "tighter tolerance did not help: {e_mid:e} vs {e_loose:e}");
        // A stiff solver crosses the relaxation oscillation in hundreds of steps, an explicit one in ~1e6.
        assert!(stats_loose.accepted < 5_000, "{stats_loose:?}");
        // After ~1.2 periods (period ~ (3 - 2 ln 2) mu = 1614) the orbit is on the limit cycle, |y1| <= ~2.02.
        assert!(reference[0].abs() < 2.1, "{reference:?}");
    }
}
