//! The signals of turret-arc that every side shares, with no dependency at all:
//!
//! - [`Measurement`]: what the plant's encoders and IMU give at one sample, the ONE sensor type of the
//!   workspace (the physics samples it, the wire carries it, the laws consume it, the input record stores it);
//! - [`flags`]: the per-cycle flag bits of the trace and of the law's commands;
//! - [`state_flags`] / [`command_flags`]: the flag bits of the two wire samples.
//!
//! Adding a sensor channel means adding a field here and its slot in [`Measurement::to_fields`] /
//! [`Measurement::from_fields`]; every user converts through those.

#![warn(missing_docs)]

/// What the plant publishes at one sample: joint encoders and the IMU's road excitation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    /// Model time of the sample, s; the references are evaluated here.
    pub t_s: f64,
    /// Joint angles [theta_1, theta_2] (turret, barrel), rad.
    pub theta_rad: [f64; 2],
    /// Joint rates, rad/s.
    pub theta_dot_rad_s: [f64; 2],
    /// Road excitation theta_bar of both axes, rad.
    pub theta_bar_rad: [f64; 2],
    /// Its first derivative, rad/s.
    pub theta_bar_dot_rad_s: [f64; 2],
    /// Its second derivative, rad/s^2.
    pub theta_bar_ddot_rad_s2: [f64; 2],
}

impl Measurement {
    /// Number of scalar fields, the length of [`to_fields`](Self::to_fields).
    pub const FIELDS: usize = 11;

    /// The fields in their one order: t_s, theta (2), theta' (2), theta_bar (2), theta_bar' (2),
    /// theta_bar'' (2). The input record (`inputs.bin`) stores them in this order.
    #[inline]
    pub fn to_fields(&self) -> [f64; Self::FIELDS] {
        let [a, b] = [self.theta_rad, self.theta_dot_rad_s];
        let [c, d, e] = [self.theta_bar_rad, self.theta_bar_dot_rad_s, self.theta_bar_ddot_rad_s2];
        [self.t_s, a[0], a[1], b[0], b[1], c[0], c[1], d[0], d[1], e[0], e[1]]
    }

    /// The inverse of [`to_fields`](Self::to_fields).
    #[inline]
    pub fn from_fields(f: &[f64; Self::FIELDS]) -> Measurement {
        Measurement {
            t_s: f[0],
            theta_rad: [f[1], f[2]],
            theta_dot_rad_s: [f[3], f[4]],
            theta_bar_rad: [f[5], f[6]],
            theta_bar_dot_rad_s: [f[7], f[8]],
            theta_bar_ddot_rad_s2: [f[9], f[10]],
        }
    }

    /// Whether every field is finite (no NaN, no Inf).
    #[inline]
    pub fn is_finite(&self) -> bool {
        self.to_fields().iter().all(|v| v.is_finite())
    }

    /// Base-space (measured) angles theta_hat = theta + theta_bar, rad.
    #[inline]
    pub fn theta_hat_rad(&self) -> [f64; 2] {
        [self.theta_rad[0] + self.theta_bar_rad[0], self.theta_rad[1] + self.theta_bar_rad[1]]
    }
}

/// Per-cycle flag bits: the `flags` column of trace.csv, the law's command flags, the wire's `law_flags`.
pub mod flags {
    /// The command for this cycle was not published before its deadline: t_{k+1}, or under same-period timing
    /// t_k + `rt.same_period_deadline_frac` T.
    pub const DEADLINE_MISS: u32 = 1 << 0;
    /// No new state arrived for this cycle; the previous one was reused.
    pub const STALE_INPUT: u32 = 1 << 1;
    /// The newest state was rejected (NaN/Inf, out of range, old or future stamp).
    pub const REJECTED_STATE: u32 = 1 << 2;
    /// The safe command was published instead of the law's output.
    pub const SAFE_COMMAND: u32 = 1 << 3;
    /// The sampled ARC's gain cap lambda_cap was active on at least one axis.
    pub const GAIN_CAPPED: u32 = 1 << 4;
    /// Actuator saturation clipped at least one axis.
    pub const SATURATED: u32 = 1 << 5;
    /// alpha-hat hit its configured bound.
    pub const ALPHA_CLAMPED: u32 = 1 << 6;
    /// Releases were skipped after an overrun (count-and-skip, never burst).
    pub const OVERRUN_SKIPPED: u32 = 1 << 7;
    /// The flags that mark an event worth keeping in a decimated trace. The gain cap and saturation are
    /// operating regimes (the capped ARC is capped on most cycles), not events, so they do not count.
    pub const EVENTS: u32 =
        DEADLINE_MISS | STALE_INPUT | REJECTED_STATE | SAFE_COMMAND | ALPHA_CLAMPED | OVERRUN_SKIPPED;
}

/// State flag bits (`StateSample::flags` on the wire).
pub mod state_flags {
    /// The model clock is frozen at step 0: no command has arrived yet.
    pub const FROZEN: u32 = 1 << 0;
    /// `round_trip_ns` holds the round trip of the previous command.
    pub const ROUND_TRIP_VALID: u32 = 1 << 1;
    /// The plant is applying its safe command (its watchdog fired).
    pub const SAFE_APPLIED: u32 = 1 << 2;
    /// Lock-step mode: no clocks, timestamps are model time.
    pub const LOCKSTEP: u32 = 1 << 3;
    /// The plant's integration diverged: this is its last finite state (step and model time frozen there),
    /// the plant applies its safe command and stops once the controller answers END_OF_RUN (or after its
    /// watchdog window). Never set on a state with a non-finite field.
    pub const DIVERGED: u32 = 1 << 4;
}

/// Command flag bits (`CommandSample::flags` on the wire).
pub mod command_flags {
    /// The controller's run is over; the plant stops cleanly.
    pub const END_OF_RUN: u32 = 1 << 0;
    /// This is the safe command (0 V), not the law's output.
    pub const SAFE_COMMAND: u32 = 1 << 1;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_round_trip_in_their_order() {
        let m = Measurement {
            t_s: 1.0,
            theta_rad: [2.0, 3.0],
            theta_dot_rad_s: [4.0, 5.0],
            theta_bar_rad: [6.0, 7.0],
            theta_bar_dot_rad_s: [8.0, 9.0],
            theta_bar_ddot_rad_s2: [10.0, 11.0],
        };
        let f = m.to_fields();
        assert_eq!(f, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0]);
        assert_eq!(Measurement::from_fields(&f), m);
        assert_eq!(m.theta_hat_rad(), [8.0, 10.0]);
    }

    #[test]
    fn any_non_finite_field_is_seen() {
        for i in 0..Measurement::FIELDS {
            let mut f = [0.0; Measurement::FIELDS];
            f[i] = f64::NAN;
            assert!(!Measurement::from_fields(&f).is_finite(), "field {i}");
        }
        assert!(Measurement::default().is_finite());
    }
}
