//! Adaptive robust control (69)-(81), paper-exact and with the sampled-data gain cap of docs/design.md section 3.

use crate::model::NominalModel;
use crate::solve::lyapunov2;
use crate::{Command, DesignError, LawError, Measurement, References, check_measurement, flags};
use nalgebra::Matrix2;
use turret_config::{Config, LiveParams, ReferenceSample, live_bits};

/// The law's evaluation at one state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ArcOutput {
    /// Applied voltages u1 = u + [varpi_m, varpi_c].
    pub u_v: [f64; 2],
    /// alpha-hat' of the adaptive law (80).
    pub alpha_hat_dot: f64,
    /// Tracking-error state x = [e1, e1', e2, e2'].
    pub x: [f64; 4],
    /// Measured base-space angles theta_hat = theta + theta_bar, rad.
    pub theta_hat_rad: [f64; 2],
    /// Pi-hat of (79), the bound of the lumped uncertainty.
    pub pi_hat: f64,
    /// Effective per-axis gains K_1, K_2 (V per unit of s_i), after the cap when it applies.
    pub gain: [f64; 2],
    /// [`flags`] bits: GAIN_CAPPED, SATURATED.
    pub flags: u32,
    /// The reference theta^d, theta^d', theta^d'' of both axes the errors are taken against.
    pub reference: [ReferenceSample; 2],
}

/// ARC with V1 = x1^T P1 x1 + x2^T P2 x2, P_i from the Lyapunov equation of the configured (a_i, b_i, Q_i).
#[derive(Debug, Clone, Copy)]
pub struct ArcLaw {
    model: NominalModel,
    refs: References,
    /// P_1, P_2.
    p: [Matrix2<f64>; 2],
    a: [f64; 2],
    b: [f64; 2],
    gamma: f64,
    k1: f64,
    k2: f64,
    lambda_cap_per_s: f64,
    saturation_v: Option<[f64; 2]>,
}

impl ArcLaw {
    /// Designs the law of `config`: P_i from the Lyapunov equation of each axis, the nominal model of `[plant]`.
    pub fn new(config: &Config) -> Result<Self, DesignError> {
        let c = &config.controller;
        let mut p = [Matrix2::zeros(); 2];
        for axis in 0..2 {
            let a = Matrix2::new(0.0, 1.0, -c.a[axis], -c.b[axis]);
            let q = if axis == 0 { c.q1 } else { c.q2 };
            let q = Matrix2::new(q[0][0], q[0][1], q[1][0], q[1][1]);
            let n = axis as u8 + 1;
            // Hurwitz first: for a non-Hurwitz A the solve may "succeed" with an indefinite P.
            if !(c.a[axis] > 0.0 && c.b[axis] > 0.0) {
                return Err(DesignError::NotHurwitz { axis: n });
            }
            let pi = lyapunov2(&a, &q).ok_or(DesignError::Lyapunov { axis: n })?;
            if pi.symmetric_eigenvalues().min() <= 0.0 {
                return Err(DesignError::NotHurwitz { axis: n });
            }
            p[axis] = pi;
        }
        Ok(ArcLaw {
            model: NominalModel::from_config(&config.plant),
            refs: References::from_config(config),
            p,
            a: c.a,
            b: c.b,
            gamma: c.gamma,
            k1: c.k1,
            k2: c.k2,
            lambda_cap_per_s: c.lambda_cap_per_s,
            saturation_v: c.saturate.then_some([c.um_max_v, c.uc_max_v]),
        })
    }

    /// The live values of `p` that belong to the law (references, gains, cap, saturation).
    #[inline]
    pub(crate) fn apply(&mut self, p: &LiveParams) {
        apply_references(&mut self.refs, p);
        if p.has(live_bits::GAMMA) {
            self.gamma = p.gamma;
        }
        if p.has(live_bits::K1) {
            self.k1 = p.k1;
        }
        if p.has(live_bits::K2) {
            self.k2 = p.k2;
        }
        if p.has(live_bits::LAMBDA_CAP) {
            self.lambda_cap_per_s = p.lambda_cap_per_s;
        }
        if p.has(live_bits::SATURATION) {
            self.saturation_v = p.saturate.then_some([p.um_max_v, p.uc_max_v]);
        }
    }

    /// Starts the blend of a reference changed at the boundary, at the update's time `t_s`.
    #[inline]
    pub(crate) fn begin_retargets(&mut self, t_s: f64) {
        self.refs.begin(t_s);
    }

    /// P_1, P_2 of V1.
    pub fn lyapunov_p(&self) -> [Matrix2<f64>; 2] {
        self.p
    }

    /// The nominal model the law is evaluated on.
    pub fn model(&self) -> &NominalModel {
        &self.model
    }

    /// The law at one measurement with alpha-hat `alpha_hat`. `capped` applies the per-axis gain cap
    /// K_i <= lambda_cap / B_i2 of the sampled realisation; without it this is the paper's (81) exactly.
    #[inline]
    pub fn eval(&self, m: &Measurement, alpha_hat: f64, capped: bool) -> ArcOutput {
        self.eval_with(m, self.refs.eval(m.t_s), alpha_hat, capped)
    }

    /// [`eval`](Self::eval) against the reference `r` (theta^d and two derivatives per axis) instead of the
    /// configured one: the shaped reference of the trajectory generator.
    #[inline]
    pub fn eval_with(&self, m: &Measurement, r: [ReferenceSample; 2], alpha_hat: f64, capped: bool) -> ArcOutput {
        let t = self.model.terms(m, &r);
        let x = t.x;
        // (98)-(99): the chosen nominal dynamics, cancelled through varpi (40), (47).
        let f12_bar = -self.a[0] * x[0] - self.b[0] * x[1];
        let f22_bar = -self.a[1] * x[2] - self.b[1] * x[3];
        let pi_hat = self.model.pi_hat(&t, f12_bar);
        // grad(V1)^T B = [2 B12 s1, 2 B22 s2] with s_i the second entry of P_i x_i.
        let s =
            [self.p[0][(1, 0)] * x[0] + self.p[0][(1, 1)] * x[1], self.p[1][(1, 0)] * x[2] + self.p[1][(1, 1)] * x[3]];
        let b = [t.b12, t.b22];
        // The cap lambda_cap / B_i2 and varpi divide by the input gains: positive for every physical state.
        debug_assert!(b.iter().all(|v| v.is_nan() || *v > 0.0), "input gains B12, B22 must be positive: {b:?}");
        let phi = [2.0 * b[0] * s[0], 2.0 * b[1] * s[1]];
        let phi_norm = (phi[0] * phi[0] + phi[1] * phi[1]).sqrt();
        let big_pi = alpha_hat * pi_hat;
        let mut flags = 0;
        let mut gain = [0.0; 2];
        for i in 0..2 {
            // (81) per axis: u_i = -gamma B_i2 (2 s_i) Pi^2 = -K_i s_i.
            gain[i] = 2.0 * self.gamma * b[i] * big_pi * big_pi;
            if capped {
                let cap = self.lambda_cap_per_s / b[i];
                if gain[i] > cap {
                    gain[i] = cap;
                    flags |= flags::GAIN_CAPPED;
                }
            }
        }
        let varpi = [f12_bar / b[0], f22_bar / b[1]];
        let mut u_v = [-gain[0] * s[0] + varpi[0], -gain[1] * s[1] + varpi[1]];
        if let Some(limit) = self.saturation_v {
            for i in 0..2 {
                if u_v[i].abs() > limit[i] {
                    u_v[i] = u_v[i].clamp(-limit[i], limit[i]);
                    flags |= flags::SATURATED;
                }
            }
        }
        // (80): leakage-type adaptive law.
        let alpha_hat_dot = 0.5 * self.k1 * pi_hat * phi_norm - self.k2 * alpha_hat;
        let theta_hat_rad = [m.theta_rad[0] + m.theta_bar_rad[0], m.theta_rad[1] + m.theta_bar_rad[1]];
        ArcOutput { u_v, alpha_hat_dot, x, theta_hat_rad, pi_hat, gain, flags, reference: r }
    }
}

/// A changed reference is blended in from the next update on, never stepped (`retarget.rs`).
#[inline]
pub(crate) fn apply_references(refs: &mut References, p: &LiveParams) {
    if p.has(live_bits::REFERENCE1) {
        refs.retarget(0, p.references[0]);
    }
    if p.has(live_bits::REFERENCE2) {
        refs.retarget(1, p.references[1]);
    }
}

/// The paper's continuous-time ARC, for the stiff offline reproduction of Figs 6-13.
#[derive(Debug, Clone, Copy)]
pub struct ContinuousArc {
    law: ArcLaw,
    max_abs_angle_rad: f64,
    max_abs_rate_rad_s: f64,
}

impl ContinuousArc {
    /// The continuous law of `config` (the sampled law's design, without the cap).
    pub fn new(config: &Config) -> Result<Self, DesignError> {
        Ok(ContinuousArc {
            law: ArcLaw::new(config)?,
            max_abs_angle_rad: config.controller.max_abs_angle_rad,
            max_abs_rate_rad_s: config.controller.max_abs_rate_rad_s,
        })
    }

    /// The law it evaluates.
    pub fn law(&self) -> &ArcLaw {
        &self.law
    }

    /// The command (81) and alpha-hat' (80) at one instant.
    #[inline]
    pub fn eval(&self, m: &Measurement, alpha_hat: f64) -> Result<(Command, f64), LawError> {
        check_measurement(m, self.max_abs_angle_rad, self.max_abs_rate_rad_s)?;
        let out = self.law.eval(m, alpha_hat, false);
        if !(out.u_v[0].is_finite() && out.u_v[1].is_finite() && out.alpha_hat_dot.is_finite()) {
            return Err(LawError::NonFiniteCommand);
        }
        let cmd = Command {
            u_v: out.u_v,
            alpha_hat,
            x: out.x,
            theta_hat_rad: out.theta_hat_rad,
            flags: out.flags,
            reference: out.reference,
        };
        Ok((cmd, out.alpha_hat_dot))
    }
}
