//! Truth physics of the marching turret-barrel in physical form.
//!
//! Joint state z = [th1, th1', th2, th2']. The turret is (1a) with the motor and gear (2)-(5); the barrel is (1b)
//! with the electric cylinder and its linkage (7)-(17), as corrected in docs/design.md section 2. The time-varying
//! modelling error, the disturbances and the road excitation are those of Section VI, each configurable.
//!
//! This crate is derived from the physical equations on purpose: the controller derives its model from the
//! paper's state-space form, and tests cross-check the two derivations.
//!
//! Integration is fixed-step RK4, one step per control period with the input held (zero-order hold), so the
//! input switches exactly at the hold instants. The open loop is not stiff (fastest time constant ~0.1 s), so
//! one step per millisecond is accurate to ~1e-7 rad over 10 s; the stiff continuous closed loop is the
//! simulator's business and uses [`Plant::derivative`].

#![warn(missing_docs)]

use std::fmt;
use turret_config::{Config, Sinusoid, UncertaintyConfig};
pub use turret_signals::Measurement;

mod physics;

pub use physics::{Linkage, Params};

/// Why a step was not taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlantError {
    /// The commanded voltage was NaN or infinite; the step was not taken.
    NonFiniteInput,
    /// The integration produced a non-finite state (the first such component of z); the step was not taken.
    NonFiniteState(Quantity),
}

/// A component of the joint state z = [th1, th1', th2, th2'], to name what diverged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    /// th1, the turret angle.
    Th1,
    /// th1', the turret rate.
    Th1Dot,
    /// th2, the barrel angle.
    Th2,
    /// th2', the barrel rate.
    Th2Dot,
}

impl Quantity {
    /// z's components in their order.
    pub const ALL: [Quantity; 4] = [Quantity::Th1, Quantity::Th1Dot, Quantity::Th2, Quantity::Th2Dot];

    /// The short name used in faults and summaries (`th1`, `th1_dot`, `th2`, `th2_dot`).
    pub fn name(self) -> &'static str {
        match self {
            Quantity::Th1 => "th1",
            Quantity::Th1Dot => "th1_dot",
            Quantity::Th2 => "th2",
            Quantity::Th2Dot => "th2_dot",
        }
    }

    /// What it is, in words.
    pub fn meaning(self) -> &'static str {
        match self {
            Quantity::Th1 => "turret angle",
            Quantity::Th1Dot => "turret rate",
            Quantity::Th2 => "barrel angle",
            Quantity::Th2Dot => "barrel rate",
        }
    }
}

impl fmt::Display for PlantError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlantError::NonFiniteInput => f.write_str("non-finite input voltage refused"),
            PlantError::NonFiniteState(q) => {
                write!(f, "integration produced a non-finite state ({}, the {})", q.name(), q.meaning())
            }
        }
    }
}

impl std::error::Error for PlantError {}

/// The emulated turret-barrel: parameters, uncertainty and road profiles, and the integrated state.
#[derive(Debug, Clone)]
pub struct Plant {
    params: Params,
    uncertainty: UncertaintyConfig,
    road: [Sinusoid; 2],
    period_s: f64,
    steps: u64,
    z: [f64; 4],
}

impl Plant {
    /// The truth plant at t = 0 in the scenario's initial condition: th_hat(0) from the configuration, joint
    /// rates th_hat'(0) - thb'(0) (so with the defaults the joints start at -0.1 rad/s). Its parameters are
    /// `[plant]` overlaid by `[truth]` (the controller's nominal model keeps `[plant]`).
    pub fn new(config: &Config) -> Plant {
        let s = &config.scenario;
        let road = [s.road1, s.road2];
        let [b1, b1d, _] = road[0].eval3(0.0);
        let [b2, b2d, _] = road[1].eval3(0.0);
        let z = [
            s.theta_hat0_rad[0] - b1,
            s.theta_hat_dot0_rad_s[0] - b1d,
            s.theta_hat0_rad[1] - b2,
            s.theta_hat_dot0_rad_s[1] - b2d,
        ];
        Plant {
            params: Params::from_config(&config.truth_plant()),
            uncertainty: s.uncertainty.clone(),
            road,
            period_s: config.rt.period_s(),
            steps: 0,
            z,
        }
    }

    /// The integration period T (one RK4 step), s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Periods integrated since t = 0.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Model time, `steps * T` (computed, never accumulated), s.
    pub fn time_s(&self) -> f64 {
        self.steps as f64 * self.period_s
    }

    /// z = [th1, th1', th2, th2'].
    pub fn state(&self) -> [f64; 4] {
        self.z
    }

    /// The constant parameters (the truth plant's).
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// Places the plant at an arbitrary state; `t_s` is rounded to the nearest period.
    pub fn set_state(&mut self, t_s: f64, z: [f64; 4]) {
        self.steps = (t_s / self.period_s).round().max(0.0) as u64;
        self.z = z;
    }

    /// dz/dt of the truth plant at time `t_s` with voltages `u_v = [u_m, u_c]`.
    #[inline]
    pub fn derivative(&self, t_s: f64, z: &[f64; 4], u_v: [f64; 2]) -> [f64; 4] {
        let u = &self.uncertainty;
        let truth = physics::TimeVarying {
            j_kg_m2: self.params.j_kg_m2 * (1.0 + u.j_rel.value(t_s)),
            bm_nm_s_per_rad: self.params.bm_nm_s_per_rad * (1.0 + u.bm_rel.value(t_s)),
            ba_nm_s_per_rad: self.params.ba_nm_s_per_rad * (1.0 + u.ba_rel.value(t_s)),
            bb_nm_s_per_rad: self.params.bb_nm_s_per_rad * (1.0 + u.bb_rel.value(t_s)),
            dt_nm: u.dt_nm.value(t_s),
            d1_nm: u.d1_nm.value(t_s),
            d2_nm: u.d2_nm.value(t_s) + u.ft_nm.value(t_s),
        };
        let [th1dd, th2dd] = self.params.accelerations(&truth, z, u_v);
        [z[1], th1dd, z[3], th2dd]
    }

    /// Integrates one period with the input held, by one classical RK4 step. On error nothing changes.
    #[inline]
    pub fn step(&mut self, u_v: [f64; 2]) -> Result<(), PlantError> {
        if !(u_v[0].is_finite() && u_v[1].is_finite()) {
            return Err(PlantError::NonFiniteInput);
        }
        let h = self.period_s;
        debug_assert!(h > 0.0 && h.is_finite(), "the period is validated positive: {h}");
        let next = self.rk4(self.time_s(), &self.z, h, u_v);
        self.commit(next)
    }

    /// Integrates one period in two pieces: `before_v` held for `switch_frac` of it, then `after_v` for the rest
    /// (a command that arrives within the period it acts in). One RK4 step per piece; a piece of zero length
    /// is skipped, so `switch_frac` 1 is [`Plant::step`] under `before_v` and 0 under `after_v`, bit for bit.
    /// On error nothing changes.
    #[inline]
    pub fn step_switched(&mut self, before_v: [f64; 2], after_v: [f64; 2], switch_frac: f64) -> Result<(), PlantError> {
        if !(before_v.iter().chain(&after_v).all(|v| v.is_finite()) && (0.0..=1.0).contains(&switch_frac)) {
            return Err(PlantError::NonFiniteInput);
        }
        if switch_frac == 0.0 {
            return self.step(after_v);
        }
        if switch_frac == 1.0 {
            return self.step(before_v);
        }
        let t = self.time_s();
        let h1 = switch_frac * self.period_s;
        let mid = self.rk4(t, &self.z, h1, before_v);
        let next = self.rk4(t + h1, &mid, self.period_s - h1, after_v);
        self.commit(next)
    }

    /// One classical RK4 step of length `h` from `(t, z)` under `u_v` held.
    #[inline]
    fn rk4(&self, t: f64, z: &[f64; 4], h: f64, u_v: [f64; 2]) -> [f64; 4] {
        let k1 = self.derivative(t, z, u_v);
        let k2 = self.derivative(t + 0.5 * h, &axpy(z, 0.5 * h, &k1), u_v);
        let k3 = self.derivative(t + 0.5 * h, &axpy(z, 0.5 * h, &k2), u_v);
        let k4 = self.derivative(t + h, &axpy(z, h, &k3), u_v);
        let mut next = *z;
        for i in 0..4 {
            next[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        next
    }

    /// The state after a period, if finite (else nothing changes).
    #[inline]
    fn commit(&mut self, next: [f64; 4]) -> Result<(), PlantError> {
        if let Some(i) = next.iter().position(|v| !v.is_finite()) {
            return Err(PlantError::NonFiniteState(Quantity::ALL[i]));
        }
        self.z = next;
        self.steps += 1;
        Ok(())
    }

    /// The sample an IMU and the encoders would give now (at model time [`time_s`](Self::time_s), step
    /// [`steps`](Self::steps)).
    #[inline]
    pub fn sample(&self) -> Measurement {
        let t = self.time_s();
        let [b1, b1d, b1dd] = self.road[0].eval3(t);
        let [b2, b2d, b2dd] = self.road[1].eval3(t);
        Measurement {
            t_s: t,
            theta_rad: [self.z[0], self.z[2]],
            theta_dot_rad_s: [self.z[1], self.z[3]],
            theta_bar_rad: [b1, b2],
            theta_bar_dot_rad_s: [b1d, b2d],
            theta_bar_ddot_rad_s2: [b1dd, b2dd],
        }
    }
}

#[inline]
fn axpy(z: &[f64; 4], a: f64, k: &[f64; 4]) -> [f64; 4] {
    [z[0] + a * k[0], z[1] + a * k[1], z[2] + a * k[2], z[3] + a * k[3]]
}

#[cfg(test)]
mod tests;
