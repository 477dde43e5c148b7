//! What the truth's input gain is, learned online for the plan (arc-sat item 11, docs/arc-sat.md): the
//! indirect half of Yao's integrated direct/indirect ARC (Yao & Palmer, "Indirect adaptive robust control of
//! SISO nonlinear systems in semi-strict feedback forms", 2002), where a least-squares estimator on the
//! model's prediction error supplies the parameters, here the ones the generator's bounds are made of.
//!
//! Per axis, each update, the measured change of the base-space rate over the last hold interval against
//! the nominal model's prediction for the command that was held:
//!   y = (rate_k+1 - rate_k) / T - (f_k + B_k u_k) = delta B_k u_k + p_rate rate_k + p_3 phi_3,k + noise,
//! with delta = (truth's gain / the model's) - 1, p_rate the damping's error and p_3 an offset (the
//! disturbances' mean, the barrel's gravity error). A gravity regressor in place of the barrel's offset
//! separated the truth's gravity but bounded fewer (seeds 1 / 2 / 3: 510 / 535 / 538 against 509 / 534 / 539).
//! Recursive least squares with exponential forgetting (memory GAIN_MEMORY_S), the forgetting stopped while
//! the covariance is at its start (no excitation, no windup), innovations clipped at CLIP_SD residual
//! deviations once a memory's worth of samples has set that deviation (a late command is one wrong sample,
//! not a new gain).
//!
//! The plan moves away from the model only by what the data make significant: a parameter's plan value is
//! its estimate less SIGNIFICANCE standard errors towards 0 (0 while that interval holds 0), bounded to what
//! the truth can be ([`RATIO_MIN`], [`RATIO_MAX`]). Pure and `Copy`: a few f64, nothing allocated.
//!
//! Tried and not kept (2026-12-24, the campaign's margin-feasible scenarios bounded, seeds 1 / 2 / 3, measured
//! on the first version, which regressed the barrel on gravity's term: 510 / 535 / 538): samples averaged over 50 ms blocks, 507 / 534 (10 ms: 508 / 533); the command's
//! regressor instrumented by its desired compensation B u_a (instrumental variables, against the
//! closed loop's bias), 501 / 524 per sample and 506 / 533 / 538 in 50 ms blocks: a weak instrument is noise.
//! Against the ratio's wandering under a saturated command (2026-12-25, seeds 1-5, 2683 with margin as kept;
//! docs/arc-sat.md item 11): the turret's offset prior scaled to 0.1 of its acceleration at the limit, 2680;
//! no sample while the held command is at its limit, 2682.

use nalgebra::{Matrix3, Vector3};

/// Memory of the estimate, s: long against the noise of one sample, short against the run (10 s: 508 / 534).
pub const GAIN_MEMORY_S: f64 = 5.0;
/// The least gain ratio the plan takes. The campaign draws each of the truth's masses, lengths and motor
/// constants within +-30 %, and their products reach further: over ten seeds' 10 000 truths the turret's ratio
/// is below 0.5 somewhere over the barrel's angles in 8.7 % (least 0.26) and above 2.5 in 3.8 % (most 4.1), the
/// barrel's in 11 % (0.16) and 6.2 % (7.5). Widened to [0.15, 8] the plan bounded no more (3088 feasible
/// against 3093 on seeds 1-5; docs/arc-sat.md item 11), so the bounds stay where they were set.
pub const RATIO_MIN: f64 = 0.5;
/// The largest gain ratio the plan takes.
pub const RATIO_MAX: f64 = 2.5;
/// Prior variances of [delta, p_rate, p_3] (in their units squared: 1, 1/s^2, (rad/s^2)^2), the start of
/// the covariance.
const PRIOR_VAR: [f64; 3] = [1.0, 1.0, 1.0];
/// Standard errors a parameter must clear before the plan moves off the model (seeds 1 / 2, margin-feasible
/// bounded at 0 / 1 / 2: 510 / 533, 510 / 535, 508 / 534).
const SIGNIFICANCE: f64 = 1.0;
/// Innovations beyond this many residual deviations are clipped.
const CLIP_SD: f64 = 3.0;

/// One axis' estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainEstimator {
    theta: Vector3<f64>,
    p: Matrix3<f64>,
    /// Residual variance, (rad/s^2)^2, forgotten like the data; None until the first sample.
    residual_var: Option<f64>,
    forget: f64,
    /// Samples taken, up to one memory: innovations are clipped only once the residual variance has a
    /// memory's worth of them (started from one sample, the clip would starve the estimate of real errors).
    warm: u32,
}

impl GainEstimator {
    /// An estimator sampled every `period_s` (nothing learned: the model's gain).
    pub fn new(period_s: f64) -> GainEstimator {
        GainEstimator {
            theta: Vector3::zeros(),
            p: Matrix3::from_diagonal(&Vector3::from(PRIOR_VAR)),
            residual_var: None,
            forget: 1.0 - period_s / GAIN_MEMORY_S,
            warm: 0,
        }
    }

    /// One period's sample: the prediction error `y` (rad/s^2) and its regressor [B u, rate, phi_3]. A
    /// non-finite sample, or one that would make the estimate non-finite, is refused (false) and changes
    /// nothing.
    #[inline]
    pub fn sample(&mut self, y: f64, phi: [f64; 3]) -> bool {
        // A non-finite y or phi makes the estimate below non-finite, and is refused there.
        let phi = Vector3::from(phi);
        let innovation = y - phi.dot(&self.theta);
        let var = self.residual_var.unwrap_or(innovation * innovation);
        let warmed = f64::from(self.warm) * (1.0 - self.forget) >= 1.0;
        let limit = CLIP_SD * var.sqrt();
        let clipped = if warmed { innovation.clamp(-limit, limit) } else { innovation };
        let p_phi = self.p * phi;
        let denom = self.forget + phi.dot(&p_phi);
        // P stays positive semi-definite, so denom >= forget > 0 whenever it is finite.
        if !denom.is_finite() {
            return false;
        }
        let gain = p_phi / denom;
        let theta = self.theta + gain * clipped;
        let mut p = self.p - gain * p_phi.transpose();
        // Forget only while the data have shrunk the covariance below its start: at rest (phi ~ 0) the
        // covariance would otherwise grow without bound and the next sample would move the estimate wildly.
        if p.trace() < PRIOR_VAR.iter().sum::<f64>() {
            p /= self.forget;
        }
        let var_next = self.forget * var + (1.0 - self.forget) * clipped * clipped;
        if !(theta.iter().all(|v| v.is_finite()) && p.iter().all(|v| v.is_finite()) && var_next.is_finite()) {
            return false;
        }
        self.theta = theta;
        self.p = p;
        self.residual_var = Some(var_next);
        if !warmed {
            self.warm += 1;
        }
        true
    }

    /// The estimate [delta, p_rate, p_3] as it stands.
    pub fn estimate(&self) -> [f64; 3] {
        self.theta.into()
    }

    /// Parameter `j`'s value for the plan: its estimate less SIGNIFICANCE standard errors towards 0, and 0
    /// while that interval holds 0.
    #[inline]
    pub fn significant(&self, j: usize) -> f64 {
        let se = (self.p[(j, j)].max(0.0) * self.residual_var.unwrap_or(f64::INFINITY)).sqrt();
        let x = self.theta[j];
        x.signum() * (x.abs() - SIGNIFICANCE * se).max(0.0)
    }

    /// The truth's gain over the model's, for the plan: 1 + the significant part of delta, in
    /// [RATIO_MIN, RATIO_MAX].
    #[inline]
    pub fn plan_ratio(&self) -> f64 {
        (1.0 + self.significant(0)).clamp(RATIO_MIN, RATIO_MAX)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic axis: y = delta b u + c rate + d, with noise, excited by a sine command.
    fn run(delta: f64, noise: f64, seconds: f64) -> GainEstimator {
        let t = 1e-3;
        let mut e = GainEstimator::new(t);
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = || {
            // xorshift, uniform in [-1, 1): deterministic noise without a dependency.
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        };
        for k in 0..(seconds / t) as usize {
            let s = k as f64 * t;
            let bu = 0.3 * (1.3 * s).sin() + 0.1 * (7.0 * s).sin();
            let rate = 0.5 * (1.3 * s).cos();
            let y = delta * bu - 0.2 * rate + 0.05 + noise * rnd();
            assert!(e.sample(y, [bu, rate, 1.0]));
        }
        e
    }

    #[test]
    fn a_lighter_truth_is_learned_and_the_plan_moves_to_it_less_its_uncertainty() {
        let e = run(0.8, 0.3, 20.0);
        let [d, c, o] = e.estimate();
        assert!((d - 0.8).abs() < 0.05, "delta {d}");
        assert!((c + 0.2).abs() < 0.05, "rate {c}");
        assert!((o - 0.05).abs() < 0.05, "offset {o}");
        let r = e.plan_ratio();
        assert!(r > 1.7 && r < 1.0 + d, "plan ratio {r} between the data's lower bound and the estimate {d}");
    }

    #[test]
    fn a_heavier_truth_lowers_the_plan_and_a_matching_one_leaves_it_at_the_model() {
        let heavy = run(-0.4, 0.3, 20.0).plan_ratio();
        assert!(heavy < 0.65 && heavy > 0.6 - 0.05, "heavier: {heavy}");
        assert_eq!(run(0.0, 0.3, 20.0).plan_ratio(), 1.0, "no significant error: the model's gain");
    }

    #[test]
    fn the_plan_stays_at_the_model_until_the_data_are_significant_and_within_its_bounds() {
        // A few noisy samples say little: the plan keeps the model.
        assert_eq!(run(0.8, 3.0, 0.01).plan_ratio(), 1.0);
        assert_eq!(run(5.0, 0.01, 20.0).plan_ratio(), RATIO_MAX);
        assert_eq!(run(-0.9, 0.01, 20.0).plan_ratio(), RATIO_MIN);
    }

    #[test]
    fn the_estimate_follows_a_gain_that_changes_within_a_few_memories() {
        // delta 0.8 for 20 s, then 0.2 for 20 s (four memories): the estimate follows, which it could not
        // without forgetting (it would sit between the two) or with the forgetting turned into remembering.
        let mut e = run(0.8, 0.3, 20.0);
        let t = 1e-3;
        for k in 0..20_000 {
            let s = k as f64 * t;
            let bu = 0.3 * (1.3 * s).sin() + 0.1 * (7.0 * s).sin();
            let rate = 0.5 * (1.3 * s).cos();
            e.sample(0.2 * bu - 0.2 * rate + 0.05, [bu, rate, 1.0]);
        }
        assert!((e.estimate()[0] - 0.2).abs() < 0.02, "delta {}", e.estimate()[0]);
    }

    #[test]
    fn an_innovation_beyond_the_clip_counts_as_the_clip_and_one_within_it_as_itself() {
        let e = run(0.8, 0.3, 20.0);
        let limit = CLIP_SD * e.residual_var.unwrap().sqrt();
        let after = |innovation: f64| {
            let mut x = e;
            let phi = [0.3, 0.1, 1.0];
            let predicted: f64 = phi.iter().zip(e.estimate()).map(|(p, t)| p * t).sum();
            assert!(x.sample(predicted + innovation, phi));
            x.estimate()
        };
        assert_eq!(after(1.01 * limit), after(10.0 * limit), "both clipped to the limit");
        assert_ne!(after(0.5 * limit), after(0.99 * limit), "within the limit, taken as they are");
        assert_ne!(after(0.99 * limit), after(1.01 * limit));
    }

    #[test]
    fn at_rest_the_covariance_stays_within_its_start_and_one_wrong_sample_barely_moves_the_estimate() {
        let mut e = run(0.8, 0.3, 20.0);
        // One sample 300 deviations off (a late command, say) is clipped.
        let mut hit = e;
        hit.sample(100.0, [0.3, 0.0, 1.0]);
        assert!((hit.estimate()[0] - e.estimate()[0]).abs() < 0.05, "one outlier moved delta to {}", hit.estimate()[0]);
        // Ten memories at rest (phi = [0, 0, 1], noise on y): forgetting stops at the start's covariance.
        for k in 0..50_000 {
            e.sample(if k % 2 == 0 { 0.3 } else { -0.3 }, [0.0, 0.0, 1.0]);
        }
        let trace = e.p.trace();
        assert!(trace <= PRIOR_VAR.iter().sum::<f64>() * 1.001, "covariance wound up: {trace}");
        assert!(e.p.iter().all(|v| v.is_finite()));
        // A sample with no regressor carries no information: the covariance is left as it is, here and at
        // the start (where it is the prior exactly).
        let before = e.p;
        e.sample(0.1, [0.0; 3]);
        assert_eq!(e.p, before);
        let mut fresh = GainEstimator::new(1e-3);
        fresh.sample(0.1, [0.0; 3]);
        assert_eq!(fresh.p, GainEstimator::new(1e-3).p);
    }

    #[test]
    fn a_non_finite_sample_is_skipped_and_changes_nothing() {
        let mut e = run(0.8, 0.3, 1.0);
        let before = e;
        assert!(!e.sample(f64::NAN, [0.1, 0.0, 1.0]));
        assert!(!e.sample(0.1, [f64::INFINITY, 0.0, 1.0]));
        assert_eq!(e, before);
        // Finite, but its square overflows the residual variance (before the clip is armed).
        let mut fresh = GainEstimator::new(1e-3);
        let start = fresh;
        assert!(!fresh.sample(1e200, [0.1, 0.0, 1.0]));
        assert_eq!(fresh, start);
    }
}
