//! Closed-form time profiles: references theta^d(t) (C2, with two derivatives, as the law needs them) and
//! sinusoidal uncertainty and road-excitation profiles.

use serde::{Deserialize, Serialize};

/// `amplitude * sin(freq_rad_s * t + phase_rad)` when enabled, else 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Sinusoid {
    /// Off (false): the profile is 0.
    pub enabled: bool,
    /// Amplitude, in the unit of the profiled quantity (rad, N m, or relative).
    pub amplitude: f64,
    /// Angular frequency, rad/s.
    pub freq_rad_s: f64,
    /// Phase at t = 0, rad.
    pub phase_rad: f64,
}

impl Default for Sinusoid {
    fn default() -> Self {
        Self::off()
    }
}

impl Sinusoid {
    /// An enabled sinusoid of phase 0.
    pub const fn new(amplitude: f64, freq_rad_s: f64) -> Self {
        Self { enabled: true, amplitude, freq_rad_s, phase_rad: 0.0 }
    }

    /// The disabled sinusoid (value 0).
    pub const fn off() -> Self {
        Self { enabled: false, amplitude: 0.0, freq_rad_s: 0.0, phase_rad: 0.0 }
    }

    /// The value at time `t_s`, s.
    #[inline]
    pub fn value(&self, t_s: f64) -> f64 {
        if self.enabled { self.amplitude * (self.freq_rad_s * t_s + self.phase_rad).sin() } else { 0.0 }
    }

    /// Value, first and second time derivative.
    #[inline]
    pub fn eval3(&self, t_s: f64) -> [f64; 3] {
        if !self.enabled {
            return [0.0; 3];
        }
        let (s, c) = (self.freq_rad_s * t_s + self.phase_rad).sin_cos();
        let w = self.freq_rad_s;
        [self.amplitude * s, self.amplitude * w * c, -self.amplitude * w * w * s]
    }
}

/// theta^d, its rate and acceleration at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReferenceSample {
    /// theta^d, rad.
    pub theta_d_rad: f64,
    /// Rate of theta^d, rad/s.
    pub theta_d_dot_rad_s: f64,
    /// Acceleration of theta^d, rad/s^2.
    pub theta_d_ddot_rad_s2: f64,
}

/// A C2 reference profile.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Reference {
    /// Constant theta^d = `value_rad`.
    Constant {
        /// The angle, rad.
        value_rad: f64,
    },
    /// Quintic (C2) transition from `from_rad` to `to_rad` over [start_s, start_s + duration_s].
    SmoothStep {
        /// Angle before the transition, rad.
        from_rad: f64,
        /// Angle after the transition, rad.
        to_rad: f64,
        /// Start of the transition, s.
        start_s: f64,
        /// Length of the transition, s (> 0).
        duration_s: f64,
    },
    /// theta^d = offset_rad + amplitude_rad sin(freq_rad_s t + phase_rad).
    Sine {
        /// Mean angle, rad.
        offset_rad: f64,
        /// Amplitude, rad.
        amplitude_rad: f64,
        /// Angular frequency, rad/s.
        freq_rad_s: f64,
        /// Phase at t = 0, rad (default 0).
        #[serde(default)]
        phase_rad: f64,
    },
}

impl Reference {
    /// theta^d, its rate and acceleration at time `t_s`, s.
    #[inline]
    pub fn eval(&self, t_s: f64) -> ReferenceSample {
        match *self {
            Reference::Constant { value_rad } => ReferenceSample { theta_d_rad: value_rad, ..Default::default() },
            Reference::SmoothStep { from_rad, to_rad, start_s, duration_s } => {
                let span = to_rad - from_rad;
                let tau = ((t_s - start_s) / duration_s).clamp(0.0, 1.0);
                let inside = t_s > start_s && t_s < start_s + duration_s;
                // s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5: zero rate and acceleration at both ends.
                let s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
                let (ds, dds) = if inside {
                    let ds = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau);
                    let dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau);
                    (ds / duration_s, dds / (duration_s * duration_s))
                } else {
                    (0.0, 0.0)
                };
                ReferenceSample {
                    theta_d_rad: from_rad + span * s,
                    theta_d_dot_rad_s: span * ds,
                    theta_d_ddot_rad_s2: span * dds,
                }
            }
            Reference::Sine { offset_rad, amplitude_rad, freq_rad_s, phase_rad } => {
                let [v, d, dd] = Sinusoid { enabled: true, amplitude: amplitude_rad, freq_rad_s, phase_rad }.eval3(t_s);
                ReferenceSample { theta_d_rad: offset_rad + v, theta_d_dot_rad_s: d, theta_d_ddot_rad_s2: dd }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numeric_derivative(f: impl Fn(f64) -> f64, t: f64) -> f64 {
        let h = 1e-5;
        (f(t + h) - f(t - h)) / (2.0 * h)
    }

    #[test]
    fn smooth_step_derivatives_match_finite_differences() {
        let r = Reference::SmoothStep { from_rad: 1.0, to_rad: 4.0, start_s: 0.5, duration_s: 2.0 };
        for &t in &[0.7, 1.1, 1.5, 2.3] {
            let s = r.eval(t);
            assert!((s.theta_d_dot_rad_s - numeric_derivative(|t| r.eval(t).theta_d_rad, t)).abs() < 1e-7);
            assert!((s.theta_d_ddot_rad_s2 - numeric_derivative(|t| r.eval(t).theta_d_dot_rad_s, t)).abs() < 1e-6);
        }
        assert_eq!(r.eval(0.0).theta_d_rad, 1.0);
        assert_eq!(r.eval(3.0).theta_d_rad, 4.0);
    }

    #[test]
    fn sinusoid_derivatives_match_finite_differences() {
        let s = Sinusoid { enabled: true, amplitude: 0.1, freq_rad_s: 10.0, phase_rad: 0.3 };
        for &t in &[0.0, 0.4, 2.0] {
            let [_, d, dd] = s.eval3(t);
            assert!((d - numeric_derivative(|t| s.value(t), t)).abs() < 1e-7);
            assert!((dd - numeric_derivative(|t| s.eval3(t)[1], t)).abs() < 1e-5);
        }
        assert_eq!(Sinusoid::off().eval3(1.0), [0.0; 3]);
    }
}
