//! The continuous-time closed loop: the paper-exact law (or LQR) on the truth plant, integrated as one ODE in
//! the augmented state y = [z (4), alpha_hat] by the stiff Rodas3 integrator, output at every 1 ms.
//!
//! The output grid is hit exactly (each output time is an integration end point), so no interpolation is
//! involved; steps are never longer than 1 ms, which the 10 rad/s disturbances need anyway.

use super::divergence::{Divergence, check_command};
use super::rosenbrock::{Failure, Options, Rodas3, Stats};
use super::sampled::trace_row;
use nalgebra::SVector;
use turret_config::{Config, Law};
use turret_law::{Command, ContinuousArc, DesignError, LawError, Lqr, Measurement};
use turret_physics::Plant;
use turret_telemetry::TraceRow;

pub const OUTPUT_STEP_S: f64 = 1e-3;

type Y = SVector<f64, 5>;

/// A continuous-time law: command and alpha_hat' at one instant.
#[derive(Debug)]
pub enum ContinuousLaw {
    Arc(Box<ContinuousArc>),
    Lqr(Box<Lqr>),
}

impl ContinuousLaw {
    /// `arc` and `arc-paper` both run the paper-exact law here: the gain cap exists for sampling only.
    pub fn new(config: &Config) -> Result<Self, DesignError> {
        Ok(match config.controller.law {
            Law::Arc | Law::ArcPaper => ContinuousLaw::Arc(Box::new(ContinuousArc::new(config)?)),
            Law::Lqr => ContinuousLaw::Lqr(Box::new(Lqr::new(config)?)),
            Law::ArcSat => return Err(DesignError::SampledOnly),
        })
    }

    /// The law's name as it runs (continuous ARC is the paper's law).
    pub fn name(&self) -> &'static str {
        match self {
            ContinuousLaw::Arc(_) => Law::ArcPaper.as_str(),
            ContinuousLaw::Lqr(_) => Law::Lqr.as_str(),
        }
    }

    fn eval(&self, m: &Measurement, alpha_hat: f64) -> Result<(Command, f64), LawError> {
        match self {
            ContinuousLaw::Arc(l) => l.eval(m, alpha_hat),
            ContinuousLaw::Lqr(l) => l.eval(m).map(|c| (c, 0.0)),
        }
    }
}

/// The measurement of joint state z at time t: road excitation from the scenario's own profiles.
fn measurement(config: &Config, t_s: f64, y: &Y) -> Measurement {
    let r1 = config.scenario.road1.eval3(t_s);
    let r2 = config.scenario.road2.eval3(t_s);
    Measurement {
        t_s,
        theta_rad: [y[0], y[2]],
        theta_dot_rad_s: [y[1], y[3]],
        theta_bar_rad: [r1[0], r2[0]],
        theta_bar_dot_rad_s: [r1[1], r2[1]],
        theta_bar_ddot_rad_s2: [r1[2], r2[2]],
    }
}

/// Runs the continuous loop of `config` for `config.run.duration_s`, handing each 1 ms row to `on_row`
/// (rows 0..N, t = 0 .. duration - 1 ms, as the sampled run). Stops at the first divergence or integrator failure.
pub fn run<E>(
    config: &Config,
    law: &ContinuousLaw,
    opts: Options,
    mut on_row: impl FnMut(&TraceRow) -> Result<(), E>,
) -> Result<Result<Stats, Divergence>, E> {
    let plant = Plant::new(config);
    let z0 = plant.state();
    let y0 = Y::new(z0[0], z0[1], z0[2], z0[3], config.controller.alpha_hat0);
    let alpha_hat_max = config.controller.alpha_hat_max;
    let mut rhs = |t: f64, y: &Y| -> Option<Y> {
        let m = measurement(config, t, y);
        let (c, alpha_dot) = law.eval(&m, y[4]).ok()?;
        let dz = plant.derivative(t, &[y[0], y[1], y[2], y[3]], c.u_v);
        Some(Y::new(dz[0], dz[1], dz[2], dz[3], alpha_dot))
    };
    let opts = Options { h_max: opts.h_max.min(OUTPUT_STEP_S), ..opts };
    let mut ode = Rodas3::new(0.0, y0, opts);
    let rows = (config.run.duration_s / OUTPUT_STEP_S).round() as u64;
    for k in 0..rows {
        let t_k = k as f64 * OUTPUT_STEP_S;
        if let Err(f) = ode.integrate_to(&mut rhs, t_k) {
            return Ok(Err(integrator_failure(f, &ode, k)));
        }
        let m = measurement(config, t_k, &ode.y);
        let c = match law.eval(&m, ode.y[4]) {
            Ok(c) => c.0,
            Err(e) => {
                return Ok(Err(super::divergence::law_error(t_k, k, e, &m.theta_rad, &m.theta_dot_rad_s)));
            }
        };
        if let Err(d) = check_command(t_k, k, &c, alpha_hat_max) {
            return Ok(Err(d));
        }
        on_row(&trace_row(&m, &c, k))?;
    }
    Ok(Ok(ode.stats))
}

fn integrator_failure(f: Failure, ode: &Rodas3<5>, k: u64) -> Divergence {
    let t = match f {
        Failure::StepSizeUnderflow { t, .. }
        | Failure::SingularMatrix { t, .. }
        | Failure::TooManySteps { t, .. }
        | Failure::RhsRefused { t } => t,
    };
    let y = ode.y;
    Divergence {
        t_s: t,
        cycle: k,
        quantity: "integration".to_string(),
        detail: format!("{f}; state z = [{:e}, {:e}, {:e}, {:e}], alpha_hat = {:e}", y[0], y[1], y[2], y[3], y[4]),
    }
}
