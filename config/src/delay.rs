//! The stability rule of the sampled boundary layer under a command delay of a fraction of a period.
//!
//! The capped law makes each sliding variable a discrete integrator: s' = -lambda_cap s, sampled with period
//! T, the command computed from s_k applied from t_k + d on (d = delta T, 0 <= delta <= 1) while the previous
//! one acts on [t_k, t_k + d). Over one period
//!
//!   s_(k+1) = (1 - a (1 - delta)) s_k - a delta s_(k-1),   a = lambda_cap T,
//!
//! with characteristic polynomial z^2 - (1 - a (1 - delta)) z + a delta. By Jury's test both roots lie inside
//! the unit circle iff a delta < 1 (the product of the roots), a > 0, and 2 - a (1 - 2 delta) > 0. So the loop
//! is stable iff
//!
//!   a < 1 / delta                      and, for delta < 1/2,   a < 2 / (1 - 2 delta).
//!
//! delta = 0 (the command at once, zero-order hold only): a < 2. delta = 1 (the next-period timing of the
//! real-time loop: c_k applied on [t_(k+1), t_(k+2))): a < 1, the refusal rule of `controller.lambda_cap_per_s`.
//! delta = 0.01 (a command 10 us after its state at 1 kHz): a < 2.04. The bound peaks at delta = 1/4 (a < 4),
//! where the delayed part of the period damps the oscillation the undelayed part would start.

/// The supremum of lambda_cap T for which the sampled boundary layer is stable with the command applied
/// `delay_frac` of a period after its state (module docs). None for a fraction outside [0, 1] or NaN.
pub fn max_stable_cap_product(delay_frac: f64) -> Option<f64> {
    if !(0.0..=1.0).contains(&delay_frac) {
        return None;
    }
    let by_product = if delay_frac > 0.0 { 1.0 / delay_frac } else { f64::INFINITY };
    let by_sum = if delay_frac < 0.5 { 2.0 / (1.0 - 2.0 * delay_frac) } else { f64::INFINITY };
    Some(by_product.min(by_sum))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The recurrence itself, iterated from s_0 = s_(-1) = 1: whether it has decayed after many periods.
    fn decays(a: f64, delta: f64) -> bool {
        let (mut prev, mut s) = (1.0f64, 1.0f64);
        for _ in 0..20_000 {
            let next = (1.0 - a * (1.0 - delta)) * s - a * delta * prev;
            (prev, s) = (s, next);
        }
        s.abs() < 1e-6 && prev.abs() < 1e-6
    }

    #[test]
    fn the_known_cases_zero_order_hold_one_period_and_the_peak() {
        assert_eq!(max_stable_cap_product(0.0), Some(2.0));
        assert_eq!(max_stable_cap_product(1.0), Some(1.0));
        assert_eq!(max_stable_cap_product(0.5), Some(2.0));
        assert_eq!(max_stable_cap_product(0.25), Some(4.0));
        let b = max_stable_cap_product(0.01).unwrap();
        assert!((b - 2.0 / 0.98).abs() < 1e-12, "{b}");
        assert_eq!(max_stable_cap_product(-0.1), None);
        assert_eq!(max_stable_cap_product(1.5), None);
        assert_eq!(max_stable_cap_product(f64::NAN), None);
    }

    #[test]
    fn the_rule_is_what_the_recurrence_does_on_either_side_of_the_bound() {
        for delta in [0.0, 0.01, 0.1, 0.2, 0.25, 0.3, 0.4, 0.5, 0.7, 0.9, 1.0] {
            let b = max_stable_cap_product(delta).unwrap();
            assert!(decays(0.97 * b, delta), "delta {delta}: a = 0.97 x {b} should be stable");
            assert!(!decays(1.03 * b, delta), "delta {delta}: a = 1.03 x {b} should be unstable");
            assert!(decays(0.1, delta), "delta {delta}: a small cap is stable");
        }
    }
}
