//! Divergence is an error, never a NaN row: every command is checked before its row is written, and the
//! first non-finite or absurd quantity stops the simulation with its time and name.

use std::fmt;
use turret_law::{Command, LawError};
use turret_physics::PlantError;
use turret_telemetry::TraceRow;

/// Beyond these a simulation is not tracking, it is blowing up (the paper's continuous law needs ~1e10 V
/// for a few microseconds; nothing physical needs 1e12 V or an error of 1e6 rad).
pub const MAX_ABS_U_V: f64 = 1e12;
pub const MAX_ABS_X: f64 = 1e6;

#[derive(Debug, Clone, PartialEq)]
pub struct Divergence {
    pub t_s: f64,
    /// Output row (sampled: control cycle) at which it was detected.
    pub cycle: u64,
    /// The quantity that blew up, e.g. `u_m`, `e2dot`, `alpha_hat`, `step size`.
    pub quantity: String,
    pub detail: String,
}

impl fmt::Display for Divergence {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Times are k T: print them to the ns, without float noise such as 0.0000010000000000000002.
        let t = format!("{:.9}", self.t_s);
        let t = t.trim_end_matches('0').trim_end_matches('.');
        write!(f, "diverged at t = {t} s (row {}): {}: {}", self.cycle, self.quantity, self.detail)
    }
}

impl std::error::Error for Divergence {}

fn div(t_s: f64, cycle: u64, quantity: &str, detail: String) -> Divergence {
    Divergence { t_s, cycle, quantity: quantity.to_string(), detail }
}

/// The first non-finite or absurd value of a command, if any.
pub fn check_command(t_s: f64, cycle: u64, c: &Command, alpha_hat_max: f64) -> Result<(), Divergence> {
    check_values(t_s, cycle, c.u_v, c.x, c.theta_hat_rad, c.alpha_hat, alpha_hat_max)
}

/// [`check_command`] of the command a trace row carries (the law's, answering the row's state).
pub fn check_row(row: &TraceRow, alpha_hat_max: f64) -> Result<(), Divergence> {
    check_values(row.t_s, row.cycle, row.u_v, row.x, row.theta_hat_rad, row.alpha_hat, alpha_hat_max)
}

fn check_values(
    t_s: f64,
    cycle: u64,
    u_v: [f64; 2],
    x: [f64; 4],
    theta_hat_rad: [f64; 2],
    alpha_hat: f64,
    alpha_hat_max: f64,
) -> Result<(), Divergence> {
    for (name, v) in [("u_m", u_v[0]), ("u_c", u_v[1])] {
        if !v.is_finite() || v.abs() > MAX_ABS_U_V {
            return Err(div(t_s, cycle, name, format!("{name} = {v:e} V, beyond |u| <= {MAX_ABS_U_V:e} V")));
        }
    }
    for (name, v) in ["e1", "e1dot", "e2", "e2dot"].into_iter().zip(x) {
        if !v.is_finite() || v.abs() > MAX_ABS_X {
            return Err(div(t_s, cycle, name, format!("{name} = {v:e}, beyond |x| <= {MAX_ABS_X:e}")));
        }
    }
    for (name, v) in [("theta_hat1", theta_hat_rad[0]), ("theta_hat2", theta_hat_rad[1])] {
        if !v.is_finite() {
            return Err(div(t_s, cycle, name, format!("{name} = {v}")));
        }
    }
    if !alpha_hat.is_finite() || alpha_hat > alpha_hat_max {
        return Err(div(
            t_s,
            cycle,
            "alpha_hat",
            format!("alpha_hat = {alpha_hat:e}, beyond controller.alpha_hat_max = {alpha_hat_max:e}"),
        ));
    }
    Ok(())
}

/// A control law that refused its input: the state it was given had already blown up.
pub fn law_error(t_s: f64, cycle: u64, e: LawError, theta_rad: &[f64; 2], theta_dot_rad_s: &[f64; 2]) -> Divergence {
    div(
        t_s,
        cycle,
        "plant state",
        format!(
            "the control law refused the state ({e}): theta = {theta_rad:?} rad, theta_dot = {theta_dot_rad_s:?} rad/s"
        ),
    )
}

pub fn plant_error(t_s: f64, cycle: u64, e: PlantError, u_v: [f64; 2]) -> Divergence {
    // The component of the plant's state that overflowed, as plant-emu names it.
    let quantity = match e {
        PlantError::NonFiniteState(q) => q.name(),
        PlantError::NonFiniteInput => "plant input",
    };
    div(t_s, cycle, quantity, format!("the plant integration failed ({e}) under u = {u_v:?} V"))
}
