//! A live or scheduled reference change is never a step: the new reference is blended in from where the
//! running one stands, at the envelope's rate and acceleration (`envelope.reference_rate_rad_s`,
//! `envelope.reference_accel_rad_s2`). Hand-written because it is a few flops per axis and sample with a
//! closed form (the quintic smooth step the references already use), so it runs on the RT thread.
//!
//! At the first update after the change (time t0) the running reference's angle, rate and acceleration
//! (p0, v0, a0) are frozen into q(t) = p0 + v0 (t - t0) + a0 (t - t0)^2 / 2, and the reference becomes
//! q + s(tau) (r - q), tau = (t - t0) / d, s the quintic 10 tau^3 - 15 tau^4 + 6 tau^5, r the new reference:
//! C2 at t0 (s, s', s'' vanish there) and r itself from t0 + d on. d is the shortest time that keeps the
//! blend's own rate and acceleration within the limits for the gap at t0: exact for a change at rest (a new
//! constant), a bound on the added motion otherwise (docs/envelope.md). Pure and `Copy`: replay and the
//! simulator compute it bit for bit as the controller does.

use turret_config::{Reference, ReferenceSample};

/// One axis: the target reference and the blend into it (inactive when `duration_s` is 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct BlendedReference {
    target: Reference,
    /// A target handed over at a boundary, taken at the next update (which knows the time).
    next: Option<Reference>,
    t0_s: f64,
    duration_s: f64,
    /// Angle, rate and acceleration of the reference at t0.
    p0: f64,
    v0: f64,
    a0: f64,
}

impl BlendedReference {
    pub(crate) fn new(target: Reference) -> BlendedReference {
        BlendedReference { target, next: None, t0_s: 0.0, duration_s: 0.0, p0: 0.0, v0: 0.0, a0: 0.0 }
    }

    /// A new target, blended in from the next update on.
    pub(crate) fn retarget(&mut self, target: Reference) {
        self.next = Some(target);
    }

    /// Starts a pending blend at `t_s` (the time of the first update after the change).
    #[inline]
    pub(crate) fn begin(&mut self, t_s: f64, max_rate_rad_s: f64, max_accel_rad_s2: f64) {
        let Some(next) = self.next.take() else { return };
        let now = self.eval(t_s);
        let r = next.eval(t_s);
        let gap = (r.theta_d_rad - now.theta_d_rad).abs();
        let rate_gap = (r.theta_d_dot_rad_s - now.theta_d_dot_rad_s).abs();
        // Peaks of the quintic: s' = 15/8, |s''| = 10/sqrt(3); a rate gap closes like an angle gap one order down.
        let d_rate = 1.875 * gap / max_rate_rad_s;
        let d_accel = (10.0 / 3f64.sqrt() * gap / max_accel_rad_s2).sqrt();
        let d_rate_gap = 1.875 * rate_gap / max_accel_rad_s2;
        let d = d_rate.max(d_accel).max(d_rate_gap);
        self.target = next;
        (self.t0_s, self.p0, self.v0, self.a0) = (t_s, now.theta_d_rad, now.theta_d_dot_rad_s, now.theta_d_ddot_rad_s2);
        self.duration_s = if d.is_finite() { d } else { 0.0 };
    }

    /// theta^d, its rate and acceleration at `t_s`.
    #[inline]
    pub(crate) fn eval(&self, t_s: f64) -> ReferenceSample {
        let r = self.target.eval(t_s);
        let d = self.duration_s;
        let dt = t_s - self.t0_s;
        if !(d > 0.0 && dt < d) {
            return r;
        }
        let dt = dt.max(0.0);
        let tau = dt / d;
        let s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
        let ds = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / d;
        let dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (d * d);
        let q = self.p0 + dt * (self.v0 + 0.5 * self.a0 * dt);
        let q_dot = self.v0 + self.a0 * dt;
        let (gap, gap_dot, gap_ddot) =
            (r.theta_d_rad - q, r.theta_d_dot_rad_s - q_dot, r.theta_d_ddot_rad_s2 - self.a0);
        ReferenceSample {
            theta_d_rad: q + s * gap,
            theta_d_dot_rad_s: q_dot + ds * gap + s * gap_dot,
            theta_d_ddot_rad_s2: self.a0 + dds * gap + 2.0 * ds * gap_dot + s * gap_ddot,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn peaks(b: &BlendedReference, from_s: f64, to_s: f64) -> (f64, f64) {
        let (mut rate, mut accel) = (0f64, 0f64);
        let n = 100_000;
        for i in 0..=n {
            let s = b.eval(from_s + (to_s - from_s) * i as f64 / n as f64);
            rate = rate.max(s.theta_d_dot_rad_s.abs());
            accel = accel.max(s.theta_d_ddot_rad_s2.abs());
        }
        (rate, accel)
    }

    #[test]
    fn a_new_constant_is_reached_at_the_rate_limit_without_a_step() {
        let mut b = BlendedReference::new(Reference::Constant { value_rad: 5.0 });
        b.retarget(Reference::Constant { value_rad: 2.0 });
        assert_eq!(b.eval(1.0).theta_d_rad, 5.0, "nothing moves before the first update after the change");
        b.begin(1.0, 2.0, 20.0);
        assert_eq!(b.eval(1.0).theta_d_rad, 5.0, "no step at the change");
        // 3 rad at 2 rad/s peak: 15/8 * 3 / 2 = 2.8125 s.
        assert_eq!(b.eval(1.0 + 2.8125).theta_d_rad, 2.0);
        assert_eq!(b.eval(10.0), Reference::Constant { value_rad: 2.0 }.eval(10.0));
        let (rate, accel) = peaks(&b, 1.0, 4.0);
        assert!((rate - 2.0).abs() < 1e-6 && accel <= 20.0, "rate {rate}, accel {accel}");
        // The same change limited by the acceleration: sqrt(10/sqrt(3) * 3 / 1) = 4.16 s.
        let mut b = BlendedReference::new(Reference::Constant { value_rad: 5.0 });
        b.retarget(Reference::Constant { value_rad: 2.0 });
        b.begin(0.0, 100.0, 1.0);
        let (rate, accel) = peaks(&b, 0.0, 5.0);
        assert!(rate < 100.0 && (accel - 1.0).abs() < 1e-6, "rate {rate}, accel {accel}");
    }

    #[test]
    fn a_change_mid_blend_is_continuous_in_angle_and_rate() {
        let mut b = BlendedReference::new(Reference::Constant { value_rad: 5.0 });
        b.retarget(Reference::Constant { value_rad: 2.0 });
        b.begin(0.0, 2.0, 20.0);
        let before = b.eval(1.0);
        b.retarget(Reference::Sine { offset_rad: 4.0, amplitude_rad: 0.5, freq_rad_s: 1.0, phase_rad: 0.0 });
        b.begin(1.0, 2.0, 20.0);
        let after = b.eval(1.0);
        assert_eq!((before.theta_d_rad, before.theta_d_dot_rad_s), (after.theta_d_rad, after.theta_d_dot_rad_s));
        let (rate, accel) = peaks(&b, 1.0, 8.0);
        assert!(rate.is_finite() && accel.is_finite() && rate < 4.0, "rate {rate}, accel {accel}");
    }

    #[test]
    fn no_change_no_blend() {
        let r = Reference::Constant { value_rad: 1.0 };
        let mut b = BlendedReference::new(r);
        b.retarget(r);
        b.begin(0.5, 2.0, 20.0);
        assert_eq!(b.eval(0.6), r.eval(0.6));
    }
}
