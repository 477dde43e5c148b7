//! The seeded fault and sensor draws of `[scenario.timing]` and `[scenario.sensor]`, cycle by cycle.
//!
//! Both are streams advanced once per control period and draw the same number of values every period
//! (whether a fault happens or not), so the schedule of cycle k depends only on the seed and k: the offline
//! simulator and any other loop that steps the same stream see the same faults. Xoshiro256++ is rand's
//! portable generator (its output for a seed is fixed), which `turret sweep`'s reproducer files rely on.

use crate::{SensorConfig, TimingConfig};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};

/// What happens to one control cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CycleFaults {
    /// The controller sees no new state this cycle (and so computes and publishes nothing).
    pub drop_state: bool,
    /// The command of this cycle misses the plant's latch; the plant holds what it applied.
    pub late_command: bool,
    /// The controller is stalled: no command at all this cycle (part of a burst).
    pub stall: bool,
}

/// The timing-fault schedule of one run.
#[derive(Debug, Clone)]
pub struct TimingFaults {
    config: TimingConfig,
    rng: Xoshiro256PlusPlus,
    /// Periods of the current stall burst still to come.
    stall_left: u32,
}

impl TimingFaults {
    /// The fault schedule of `config`, its draws seeded with `config.seed`.
    pub fn new(config: &TimingConfig) -> Self {
        TimingFaults { config: config.clone(), rng: Xoshiro256PlusPlus::seed_from_u64(config.seed), stall_left: 0 }
    }

    /// The faults of the next cycle. A stall covers its whole burst; inside a burst no other fault is drawn
    /// for the cycle (there is no command to drop or delay), but the draws are still made.
    #[inline]
    pub fn next_cycle(&mut self) -> CycleFaults {
        if !self.config.enabled() {
            return CycleFaults::default();
        }
        let c = &self.config;
        let (u_stall, u_drop, u_late): (f64, f64, f64) = (self.rng.random(), self.rng.random(), self.rng.random());
        let [lo, hi] = c.stall_periods;
        let len = self.rng.random_range(lo..=hi);
        if self.stall_left == 0 && u_stall < c.stall_prob {
            self.stall_left = len;
        }
        if self.stall_left > 0 {
            self.stall_left -= 1;
            return CycleFaults { stall: true, ..Default::default() };
        }
        let drop_state = u_drop < c.drop_state_prob;
        CycleFaults { drop_state, late_command: !drop_state && u_late < c.late_command_prob, stall: false }
    }
}

/// Encoder quantisation and white noise on the measured joint angles and rates.
#[derive(Debug, Clone)]
pub struct SensorModel {
    config: SensorConfig,
    rng: Xoshiro256PlusPlus,
}

impl SensorModel {
    /// The sensor model of `config`, its draws seeded with `config.seed`.
    pub fn new(config: &SensorConfig) -> Self {
        SensorModel { config: config.clone(), rng: Xoshiro256PlusPlus::seed_from_u64(config.seed) }
    }

    /// The measured angles and rates for the true ones. Off (all zero), the values pass unchanged, bit for
    /// bit; on, four normal draws are made every call.
    #[inline]
    pub fn measure(&mut self, theta_rad: [f64; 2], theta_dot_rad_s: [f64; 2]) -> ([f64; 2], [f64; 2]) {
        let c = &self.config;
        if !c.enabled() {
            return (theta_rad, theta_dot_rad_s);
        }
        let mut th = theta_rad;
        let mut thd = theta_dot_rad_s;
        for i in 0..2 {
            let n_angle: f64 = StandardNormal.sample(&mut self.rng);
            let n_rate: f64 = StandardNormal.sample(&mut self.rng);
            if c.angle_quantum_rad > 0.0 {
                th[i] = (th[i] / c.angle_quantum_rad).round() * c.angle_quantum_rad;
            }
            if c.angle_noise_rad > 0.0 {
                th[i] += c.angle_noise_rad * n_angle;
            }
            if c.rate_noise_rad_s > 0.0 {
                thd[i] += c.rate_noise_rad_s * n_rate;
            }
        }
        (th, thd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn timing(drop: f64, late: f64, stall: f64) -> TimingConfig {
        TimingConfig {
            seed: 7,
            drop_state_prob: drop,
            late_command_prob: late,
            stall_prob: stall,
            stall_periods: [2, 4],
        }
    }

    #[test]
    fn off_draws_nothing() {
        let mut f = TimingFaults::new(&TimingConfig::default());
        assert!((0..1000).all(|_| f.next_cycle() == CycleFaults::default()));
        let mut s = SensorModel::new(&SensorConfig::default());
        let (a, b) = s.measure([-0.0, 1.0 / 3.0], [f64::MIN_POSITIVE, -2.5]);
        assert_eq!((a[0].to_bits(), a[1], b), ((-0.0f64).to_bits(), 1.0 / 3.0, [f64::MIN_POSITIVE, -2.5]));
    }

    #[test]
    fn rates_follow_the_probabilities_and_the_seed_fixes_the_schedule() {
        let n = 20_000;
        let draw = |c: &TimingConfig| {
            let mut f = TimingFaults::new(c);
            (0..n).map(|_| f.next_cycle()).collect::<Vec<_>>()
        };
        let a = draw(&timing(0.1, 0.05, 0.0));
        assert_eq!(a, draw(&timing(0.1, 0.05, 0.0)));
        let drops = a.iter().filter(|f| f.drop_state).count() as f64 / n as f64;
        let lates = a.iter().filter(|f| f.late_command).count() as f64 / n as f64;
        assert!((drops - 0.1).abs() < 0.01, "{drops}");
        assert!((lates - 0.9 * 0.05).abs() < 0.01, "{lates}");
        assert!(a.iter().all(|f| !(f.stall || f.drop_state && f.late_command)));
        let mut other = timing(0.1, 0.05, 0.0);
        other.seed = 8;
        assert_ne!(a, draw(&other));
    }

    #[test]
    fn stall_bursts_have_lengths_in_range() {
        let mut f = TimingFaults::new(&timing(0.0, 0.0, 0.01));
        let flags: Vec<bool> = (0..50_000).map(|_| f.next_cycle().stall).collect();
        let mut bursts = Vec::new();
        let mut run = 0;
        for s in flags {
            if s {
                run += 1;
            } else if run > 0 {
                bursts.push(run);
                run = 0;
            }
        }
        assert!(bursts.len() > 100, "{}", bursts.len());
        // Back-to-back bursts merge, so a run is a whole number of bursts of 2..=4.
        assert!(bursts.iter().all(|&b| b >= 2), "{bursts:?}");
        assert!(bursts.iter().filter(|&&b| b <= 4).count() > bursts.len() * 9 / 10);
    }

    #[test]
    fn quantisation_rounds_to_the_count() {
        let mut s = SensorModel::new(&SensorConfig { angle_quantum_rad: 0.01, ..Default::default() });
        let (th, thd) = s.measure([0.123_4, -0.005_1], [1.0, 2.0]);
        assert!((th[0] - 0.12).abs() < 1e-15 && (th[1] + 0.01).abs() < 1e-15, "{th:?}");
        assert_eq!(thd, [1.0, 2.0]);
    }
}
