//! Nominal model of the marching turret-barrel in the paper's state-space form, and the control laws:
//! adaptive robust control (ARC) paper-exact and sampled, and the LQR baseline.
//!
//! Where the paper's law is: `arc.rs` (ARC (69)-(81): the adaptive law (80), Pi-hat (79) through
//! [`NominalModel::pi_hat`], the per-axis gain cap), `model.rs` (the state-space model), `lqr.rs`, `solve.rs`,
//! and here the sampled step ([`SampledController::update`]: forward Euler of alpha-hat, its clamp).
//!
//! Pure: no I/O, no clocks, no allocation in [`SampledController::update`]. The shells (the real-time
//! `controller` binary, `turret sim`) feed [`Measurement`]s and publish [`Command`]s.

#![warn(missing_docs)]

use std::fmt;
use turret_config::{AlphaHatUnderSaturation, Config, Law, LiveParams, Reference, ReferenceSample, live_bits};

mod arc;
pub mod arc_sat;
pub mod boundary;
pub mod gain_estimate;
mod lqr;
pub mod model;
mod retarget;
pub mod shaping;
pub mod solve;

pub use arc::{ArcLaw, ArcOutput, ContinuousArc};
pub use arc_sat::ArcSatLaw;
pub use boundary::{ShellLive, apply_at_boundary};
pub use lqr::Lqr;
pub use model::{ModelTerms, NominalModel};
pub use shaping::{AxisLimits, AxisShaper, ReferenceGenerator};
pub use turret_signals::{Measurement, flags};

/// One command and what it was computed from.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// Applied voltages u1 = [u_m, u_c] (law output plus varpi); always finite.
    pub u_v: [f64; 2],
    /// alpha-hat used for this command (before its Euler update).
    pub alpha_hat: f64,
    /// Tracking-error state x = [e1, e1', e2, e2'].
    pub x: [f64; 4],
    /// Measured base-space angles theta_hat = theta + theta_bar.
    pub theta_hat_rad: [f64; 2],
    /// [`flags`] bits: GAIN_CAPPED, SATURATED, ALPHA_CLAMPED.
    pub flags: u32,
    /// theta^d, theta^d', theta^d'' per axis the errors were taken against (the shaped reference when the
    /// trajectory generator is on, else the configured one).
    pub reference: [ReferenceSample; 2],
}

/// Why a measurement produced no command. The controller's state is unchanged after any of these.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LawError {
    /// NaN or Inf in the measurement.
    NonFiniteMeasurement,
    /// |theta| beyond controller.max_abs_angle_rad.
    AngleOutOfRange,
    /// |theta'| beyond controller.max_abs_rate_rad_s.
    RateOutOfRange,
    /// The law produced a NaN/Inf voltage or alpha-hat: the command is withheld.
    NonFiniteCommand,
}

impl fmt::Display for LawError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            LawError::NonFiniteMeasurement => "measurement holds NaN or Inf",
            LawError::AngleOutOfRange => "joint or road angle beyond controller.max_abs_angle_rad",
            LawError::RateOutOfRange => "joint or road rate beyond controller.max_abs_rate_rad_s",
            LawError::NonFiniteCommand => "law produced a non-finite command",
        })
    }
}

impl std::error::Error for LawError {}

/// Why a controller could not be designed from a configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DesignError {
    /// A_i = [0 1; -a_i -b_i] is not Hurwitz, so the Lyapunov equation has no positive definite P_i (axis 1 or 2).
    NotHurwitz {
        /// 1 or 2.
        axis: u8,
    },
    /// The Lyapunov solve for axis `axis` failed its residual check.
    Lyapunov {
        /// 1 or 2.
        axis: u8,
    },
    /// The LQR Riccati equation (101) has no stabilising solution that passes the residual check.
    Riccati,
    /// The law has sampled-only state (arc-sat: trajectory generator, projected estimates, the delay
    /// predictor), so it has no continuous-time form.
    SampledOnly,
}

impl fmt::Display for DesignError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DesignError::NotHurwitz { axis } => write!(
                f,
                "controller.a/b of axis {axis}: A = [0 1; -a -b] is not Hurwitz, the Lyapunov equation has no positive definite P"
            ),
            DesignError::Lyapunov { axis } => write!(f, "Lyapunov solve for axis {axis} failed its residual check"),
            DesignError::Riccati => f.write_str("LQR Riccati equation (101) has no stabilising solution"),
            DesignError::SampledOnly => {
                f.write_str("arc-sat is a sampled law (generator, projections, delay predictor): run it sampled")
            }
        }
    }
}

impl std::error::Error for DesignError {}

/// Zero volts on both actuators.
pub const fn safe_command() -> [f64; 2] {
    [0.0, 0.0]
}

/// Rejects NaN/Inf and out-of-range angles and rates, the joints' and the road's, before any law sees them.
/// The road's are held to the same limits: they enter the law as the joints' do (the base-space angle
/// theta + theta_bar, arc-sat's path from - theta_bar), and a finite but absurd one (1e17 rad) is as much a
/// faulty sensor as a joint angle would be.
#[inline]
pub fn check_measurement(m: &Measurement, max_abs_angle_rad: f64, max_abs_rate_rad_s: f64) -> Result<(), LawError> {
    if !m.is_finite() {
        return Err(LawError::NonFiniteMeasurement);
    }
    if m.theta_rad.iter().chain(&m.theta_bar_rad).any(|v| v.abs() > max_abs_angle_rad) {
        return Err(LawError::AngleOutOfRange);
    }
    if m.theta_dot_rad_s.iter().chain(&m.theta_bar_dot_rad_s).any(|v| v.abs() > max_abs_rate_rad_s) {
        return Err(LawError::RateOutOfRange);
    }
    Ok(())
}

/// The references theta^d of both axes, evaluated together; a changed one is blended in within the envelope's
/// rate and acceleration (`retarget.rs`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct References {
    axes: [retarget::BlendedReference; 2],
    /// `envelope.reference_rate_rad_s`, `envelope.reference_accel_rad_s2`: the blend's limits per axis.
    max_rate_rad_s: [f64; 2],
    max_accel_rad_s2: [f64; 2],
}

impl References {
    /// `scenario.reference1`, `scenario.reference2`, with the envelope's limits for later changes.
    pub fn from_config(config: &Config) -> References {
        let r = [config.scenario.reference1, config.scenario.reference2];
        References {
            axes: r.map(retarget::BlendedReference::new),
            max_rate_rad_s: config.envelope.reference_rate_rad_s,
            max_accel_rad_s2: config.envelope.reference_accel_rad_s2,
        }
    }

    /// theta^d and its two derivatives of both axes at `t_s`.
    #[inline]
    pub fn eval(&self, t_s: f64) -> [ReferenceSample; 2] {
        [self.axes[0].eval(t_s), self.axes[1].eval(t_s)]
    }

    /// A new reference for `axis`, blended in from the next [`References::begin`].
    #[inline]
    pub(crate) fn retarget(&mut self, axis: usize, r: Reference) {
        self.axes[axis].retarget(r);
    }

    /// Starts the blends of references changed since the last update, at the update's time `t_s`.
    #[inline]
    pub(crate) fn begin(&mut self, t_s: f64) {
        for i in 0..2 {
            self.axes[i].begin(t_s, self.max_rate_rad_s[i], self.max_accel_rad_s2[i]);
        }
    }
}

/// The controller of the 1 kHz loop: one [`update`](Self::update) per period. `Copy` and pointer-free, so
/// a controller built from a changed configuration off the RT thread can be handed to it through a fixed ring.
#[derive(Debug, Clone, Copy)]
pub struct SampledController {
    law: Law,
    arc: ArcLaw,
    lqr: Option<Lqr>,
    /// The saturation-aware law, when it is the law.
    arc_sat: Option<ArcSatLaw>,
    /// The trajectory generator of `arc` with `controller.reference_shaping = "on"`.
    shaper: Option<ReferenceGenerator>,
    alpha_hat: f64,
    alpha_hat_max: f64,
    /// Conditional integration of alpha-hat while clipped (beyond the paper; off by default).
    freeze_alpha_when_saturated: bool,
    period_s: f64,
    max_abs_angle_rad: f64,
    max_abs_rate_rad_s: f64,
}

impl SampledController {
    /// Designs the controller of `config` (ARC always, LQR when it is the law) with alpha-hat at alpha_hat0.
    pub fn new(config: &Config) -> Result<Self, DesignError> {
        let c = &config.controller;
        let arc = ArcLaw::new(config)?;
        let lqr = if c.law == Law::Lqr { Some(Lqr::new(config)?) } else { None };
        let arc_sat = (c.law == Law::ArcSat).then(|| ArcSatLaw::new(config));
        let shaper = (c.law == Law::Arc && c.shapes_reference()).then(|| {
            let costs = arc.model().motion_costs();
            ReferenceGenerator::new(
                [config.scenario.reference1, config.scenario.reference2],
                costs.limits([c.um_max_v, c.uc_max_v], c.arc_sat.shaping_budget_frac),
                config.rt.period_s(),
            )
        });
        Ok(SampledController {
            law: c.law,
            arc,
            lqr,
            arc_sat,
            shaper,
            alpha_hat: c.alpha_hat0,
            alpha_hat_max: c.alpha_hat_max,
            freeze_alpha_when_saturated: c.alpha_hat_under_saturation == AlphaHatUnderSaturation::Freeze,
            period_s: config.rt.period_s(),
            max_abs_angle_rad: c.max_abs_angle_rad,
            max_abs_rate_rad_s: c.max_abs_rate_rad_s,
        })
    }

    /// The law it runs.
    pub fn law(&self) -> Law {
        self.law
    }

    /// alpha-hat now (the value the next update uses).
    pub fn alpha_hat(&self) -> f64 {
        self.alpha_hat
    }

    /// The upper clamp of alpha-hat now (`controller.alpha_hat_max`, a live key).
    pub fn alpha_hat_max(&self) -> f64 {
        self.alpha_hat_max
    }

    /// The sampling period T of the forward-Euler step, s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Applies a prebuilt block of live values at a cycle boundary (plain stores: no allocation, no solve).
    /// alpha-hat, the law's only memory, is kept, so the change is bumpless in it, except that a bound
    /// lowered below it clamps it at once: the command of this very cycle honours the new bound
    /// (docs/envelope.md, "Lowering alpha_hat_max"). The shells call this through [`apply_at_boundary`].
    #[inline]
    pub fn apply(&mut self, p: &LiveParams) {
        self.arc.apply(p);
        if p.has(live_bits::ALPHA_HAT_MAX) {
            self.alpha_hat_max = p.alpha_hat_max;
            self.alpha_hat = self.alpha_hat.min(self.alpha_hat_max);
        }
        if p.has(live_bits::MAX_ABS_ANGLE) {
            self.max_abs_angle_rad = p.max_abs_angle_rad;
        }
        if p.has(live_bits::MAX_ABS_RATE) {
            self.max_abs_rate_rad_s = p.max_abs_rate_rad_s;
        }
        if let Some(lqr) = &mut self.lqr {
            lqr.apply(p);
        }
        if let Some(law) = &mut self.arc_sat {
            law.apply(p);
        }
        if let Some(g) = &mut self.shaper {
            for (axis, bit) in [(0, live_bits::REFERENCE1), (1, live_bits::REFERENCE2)] {
                if p.has(bit) {
                    g.retarget(axis, p.references[axis]);
                }
            }
        }
    }

    /// The saturation-aware law's state (arc-sat only).
    pub fn arc_sat(&self) -> Option<&ArcSatLaw> {
        self.arc_sat.as_ref()
    }

    /// The command for one measurement, and alpha-hat advanced by one period (forward Euler, docs/design.md
    /// section 3). On error nothing changes and no command exists.
    #[inline]
    pub fn update(&mut self, m: &Measurement) -> Result<Command, LawError> {
        check_measurement(m, self.max_abs_angle_rad, self.max_abs_rate_rad_s)?;
        // A reference changed at the boundary starts its blend at this state's time.
        self.arc.begin_retargets(m.t_s);
        if let Some(lqr) = &mut self.lqr {
            lqr.begin_retargets(m.t_s);
            return lqr.eval(m);
        }
        if let Some(law) = &mut self.arc_sat {
            let (out, next_law) = law.step(m, self.alpha_hat);
            let mut cmd = out.command;
            let mut next = out.alpha_hat_next;
            let finite = cmd.u_v.iter().chain(out.theta_hat.iter()).all(|v| v.is_finite()) && next.is_finite();
            if !finite {
                return Err(LawError::NonFiniteCommand);
            }
            // The projection keeps alpha-hat below arc_sat.alpha_max < alpha_hat_max; only a live lowering of
            // alpha_hat_max below it could reach the clamp, and then it is flagged as for the other laws.
            if next > self.alpha_hat_max {
                next = self.alpha_hat_max;
                cmd.flags |= flags::ALPHA_CLAMPED;
            }
            *law = next_law;
            self.alpha_hat = next;
            return Ok(cmd);
        }
        let capped = self.law == Law::Arc;
        // The generator is stepped on a copy, committed with alpha-hat: on error nothing changes.
        let mut shaper = self.shaper;
        let out = match &mut shaper {
            Some(g) => {
                let start = [
                    (m.theta_rad[0] + m.theta_bar_rad[0], m.theta_dot_rad_s[0] + m.theta_bar_dot_rad_s[0]),
                    (m.theta_rad[1] + m.theta_bar_rad[1], m.theta_dot_rad_s[1] + m.theta_bar_dot_rad_s[1]),
                ];
                let r = g.step(m.t_s, start);
                self.arc.eval_with(m, r, self.alpha_hat, capped)
            }
            None => self.arc.eval(m, self.alpha_hat, capped),
        };
        let mut alpha_hat_dot = out.alpha_hat_dot;
        if self.freeze_alpha_when_saturated && out.flags & flags::SATURATED != 0 {
            // The clipped command cannot deliver more gain, so a larger alpha-hat would only wind up.
            alpha_hat_dot = alpha_hat_dot.min(0.0);
        }
        let mut next = self.alpha_hat + self.period_s * alpha_hat_dot;
        let mut flags = out.flags;
        if !(next.is_finite() && out.u_v[0].is_finite() && out.u_v[1].is_finite()) {
            return Err(LawError::NonFiniteCommand);
        }
        if next > self.alpha_hat_max {
            next = self.alpha_hat_max;
            flags |= flags::ALPHA_CLAMPED;
        }
        // The leakage law keeps alpha-hat >= 0 from alpha(0) >= 0 in continuous time; Euler may undershoot.
        next = next.max(0.0);
        debug_assert!(next.is_finite() && next >= 0.0 && next <= self.alpha_hat_max.max(0.0), "alpha-hat {next}");
        let cmd = Command {
            u_v: out.u_v,
            alpha_hat: self.alpha_hat,
            x: out.x,
            theta_hat_rad: out.theta_hat_rad,
            flags,
            reference: out.reference,
        };
        self.alpha_hat = next;
        self.shaper = shaper;
        Ok(cmd)
    }
}

#[cfg(test)]
mod tests;
