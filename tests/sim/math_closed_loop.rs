//! Closed loops of the pure cores, 1 kHz with the real-time system's one-sample delay: the settling the paper
//! claims in Section VI-B, alpha-hat bounded, the paper-exact law diverging when sampled.

use turret_config::{Config, Law};
use turret_law::{Command, SampledController};
use turret_physics::Plant;

struct Run {
    commands: Vec<Command>,
    diverged_at: Option<usize>,
}

/// State k -> command c_k -> applied on [t_{k+1}, t_{k+2}); 0 V before the first command.
fn run(config: &Config, cycles: usize) -> Run {
    let mut plant = Plant::new(config);
    let mut ctl = SampledController::new(config).unwrap();
    let mut applied = [0.0; 2];
    let mut commands = Vec::with_capacity(cycles);
    for k in 0..cycles {
        let m = plant.sample();
        let Ok(cmd) = ctl.update(&m) else { return Run { commands, diverged_at: Some(k) } };
        if plant.step(applied).is_err() {
            return Run { commands, diverged_at: Some(k) };
        }
        applied = cmd.u_v;
        commands.push(cmd);
    }
    Run { commands, diverged_at: None }
}

fn first_time_within(commands: &[Command], axis: usize, band_rad: f64) -> Option<f64> {
    let last_out = commands.iter().rposition(|c| c.x[2 * axis].abs() > band_rad)?;
    Some((last_out + 1) as f64 * 1e-3)
}

#[test]
fn sampled_arc_settles_as_the_paper_claims_with_alpha_hat_bounded() {
    let c = Config::default();
    let r = run(&c, 10_000);
    assert_eq!(r.diverged_at, None);
    // The paper: e1 near 0 before 4 s, e2 before 3.8 s. On the sliding surface s_i = x_i1 + x_i2 = 0 the error
    // decays as exp(-t), so from 5 rad it is 0.09 rad at 4 s: "near 0" is read as within 0.1 rad (2% of 5 rad).
    let t1 = first_time_within(&r.commands, 0, 0.1).unwrap_or(f64::INFINITY);
    let t2 = first_time_within(&r.commands, 1, 0.1).unwrap_or(f64::INFINITY);
    assert!(t1 < 4.5 && t2 < 4.5, "settling e1 {t1} s, e2 {t2} s");
    let last = r.commands.last().unwrap();
    assert!(last.x[0].abs() < 0.01 && last.x[2].abs() < 0.01, "final error {:?}", last.x);
    let alpha_max = r.commands.iter().map(|c| c.alpha_hat).fold(0.0, f64::max);
    assert!(alpha_max.is_finite() && alpha_max < c.controller.alpha_hat_max);
    assert!(r.commands.iter().all(|c| c.alpha_hat >= 0.0));
}

#[test]
fn paper_exact_law_diverges_when_sampled() {
    let mut c = Config::default();
    c.controller.law = Law::ArcPaper;
    let r = run(&c, 2000);
    let k = r.diverged_at.expect("the uncapped law must blow up at 1 kHz");
    assert!(k < 50, "diverged only at cycle {k}");
}

/// The paper's LQR baseline (100)-(102), Section VI-B: "e1 diverges" and "e2 close to 7.5 after 10 s". The same
/// holds sampled at 1 kHz with the one-sample delay; the commands stay finite throughout.
#[test]
fn lqr_baseline_fails_as_the_paper_reports_e1_diverging_and_e2_near_7_5() {
    let mut c = Config::default();
    c.controller.law = Law::Lqr;
    let r = run(&c, 10_000);
    assert_eq!(r.diverged_at, None, "the LQR loop is slow, not numerically unstable, over 10 s");
    assert!(r.commands.iter().all(|c| c.u_v.iter().all(|u| u.is_finite())));
    let e1_at = |t_s: f64| r.commands[(t_s * 1e3) as usize - 1].x[0];
    // Diverging: |e1| beyond its initial 5 rad and still growing over the last 5 s.
    assert!(e1_at(10.0).abs() > 5.0, "e1(10 s) = {}", e1_at(10.0));
    assert!(e1_at(10.0).abs() > e1_at(5.0).abs() + 1.0, "e1(5 s) = {}, e1(10 s) = {}", e1_at(5.0), e1_at(10.0));
    let e2_late: Vec<f64> = r.commands[8_000..].iter().map(|c| c.x[2]).collect();
    let e2_mean = e2_late.iter().sum::<f64>() / e2_late.len() as f64;
    assert!((7.0..8.0).contains(&e2_mean), "mean e2 over 8-10 s = {e2_mean}, the paper says close to 7.5");
}
