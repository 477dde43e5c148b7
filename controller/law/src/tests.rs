use super::*;
use crate::lqr::measurement_at;
use nalgebra::Matrix2;

fn initial_measurement(config: &Config) -> Measurement {
    let refs = References::from_config(config);
    // x(0) = [5, -0.1 + 0.1, 5, 0]: th_hat(0) = 10 rad, joint rates -thb'(0).
    measurement_at(&[5.0, 0.0, 5.0, 0.0], 0.0, &refs, config)
}

#[test]
fn default_design_gives_the_papers_lyapunov_p() {
    let law = ArcLaw::new(&Config::default()).unwrap();
    for p in law.lyapunov_p() {
        assert!((p - Matrix2::new(3.0, 1.0, 1.0, 1.0)).norm() < 1e-12, "{p}");
    }
}

#[test]
fn printed_non_hurwitz_choice_is_refused_by_the_design() {
    let mut c = Config::default();
    c.controller.a = [0.0, 1.0];
    c.controller.b = [-1.0, 2.0];
    assert_eq!(SampledController::new(&c).unwrap_err(), DesignError::NotHurwitz { axis: 1 });
}

#[test]
fn hostile_measurements_are_errors_and_change_nothing() {
    let c = Config::default();
    let mut ctl = SampledController::new(&c).unwrap();
    let good = initial_measurement(&c);
    ctl.update(&good).unwrap();
    let alpha = ctl.alpha_hat();
    let mut nan = good;
    nan.theta_dot_rad_s[1] = f64::NAN;
    assert_eq!(ctl.update(&nan), Err(LawError::NonFiniteMeasurement));
    let mut inf = good;
    inf.theta_bar_ddot_rad_s2[0] = f64::INFINITY;
    assert_eq!(ctl.update(&inf), Err(LawError::NonFiniteMeasurement));
    let mut far = good;
    far.theta_rad[0] = 2.0e3;
    assert_eq!(ctl.update(&far), Err(LawError::AngleOutOfRange));
    let mut fast = good;
    fast.theta_dot_rad_s[0] = -2.0e3;
    assert_eq!(ctl.update(&fast), Err(LawError::RateOutOfRange));
    assert_eq!(ctl.alpha_hat(), alpha);
}

/// A road beyond any physical one (a faulty IMU) is a bad sample, as a joint's would be: arc-sat plans the
/// barrel's path from the joint angle, `from - theta_bar`, and before the road was range-checked a road of
/// 1e17 rad reached that plan (and hung it, until the inertia search counted its candidates).
#[test]
fn an_absurd_road_is_rejected_before_any_law_sees_it() {
    for saturate in [false, true] {
        let c = arc_sat_config(saturate);
        let mut ctl = SampledController::new(&c).unwrap();
        let good = initial_measurement(&c);
        ctl.update(&good).unwrap();
        let (alpha, theta) = (ctl.alpha_hat(), ctl.arc_sat().unwrap().theta_hat());
        for axis in 0..2 {
            let mut far = good;
            far.theta_bar_rad[axis] = 1e17;
            assert_eq!(ctl.update(&far), Err(LawError::AngleOutOfRange), "axis {axis}");
            let mut fast = good;
            fast.theta_bar_dot_rad_s[axis] = -1e17;
            assert_eq!(ctl.update(&fast), Err(LawError::RateOutOfRange), "axis {axis}");
        }
        assert_eq!((ctl.alpha_hat(), ctl.arc_sat().unwrap().theta_hat()), (alpha, theta), "nothing learned");
    }
}

#[test]
fn first_sampled_step_is_capped_and_alpha_hat_grows_from_zero() {
    let c = Config::default();
    let mut ctl = SampledController::new(&c).unwrap();
    let m = initial_measurement(&c);
    let first = ctl.update(&m).unwrap();
    // alpha(0) = 0: no robust term yet, only varpi; alpha-hat then jumps by T * k1/2 * pi_hat * |phi|.
    assert_eq!(first.alpha_hat, 0.0);
    assert_eq!(first.flags & flags::GAIN_CAPPED, 0);
    assert!(ctl.alpha_hat() > 0.0);
    let second = ctl.update(&m).unwrap();
    assert_ne!(second.flags & flags::GAIN_CAPPED, 0, "the paper's gain must hit the cap at 1 kHz");
    // With the cap, B_i2 K_i = lambda_cap: u_m = -(lambda_cap / B12) s1 + varpi_m.
    let law = ArcLaw::new(&c).unwrap();
    let out = law.eval(&m, second.alpha_hat, true);
    let t = law.model().terms(&m, &References::from_config(&c).eval(0.0));
    assert!((out.gain[0] * t.b12 - c.controller.lambda_cap_per_s).abs() < 1e-9);
    assert!((out.gain[1] * t.b22 - c.controller.lambda_cap_per_s).abs() < 1e-9);
    assert_eq!(second.u_v, out.u_v);
}

#[test]
fn paper_law_is_uncapped() {
    let mut c = Config::default();
    c.controller.law = Law::ArcPaper;
    let law = ArcLaw::new(&c).unwrap();
    let m = initial_measurement(&c);
    let capped = law.eval(&m, 10.0, true);
    let exact = law.eval(&m, 10.0, false);
    assert!(exact.u_v[0].abs() > 1e3 * capped.u_v[0].abs(), "{exact:?} vs {capped:?}");
}

#[test]
fn saturation_clips_and_flags() {
    let mut c = Config::default();
    c.controller.saturate = true;
    c.controller.um_max_v = 100.0;
    c.controller.uc_max_v = 50.0;
    let mut ctl = SampledController::new(&c).unwrap();
    let m = initial_measurement(&c);
    ctl.update(&m).unwrap();
    let cmd = ctl.update(&m).unwrap();
    assert_ne!(cmd.flags & flags::SATURATED, 0);
    assert!(cmd.u_v[0].abs() <= 100.0 && cmd.u_v[1].abs() <= 50.0);
}

#[test]
fn alpha_hat_clamp_is_flagged() {
    let mut c = Config::default();
    c.controller.alpha_hat_max = 1e-6;
    let mut ctl = SampledController::new(&c).unwrap();
    let m = initial_measurement(&c);
    let cmd = ctl.update(&m).unwrap();
    assert_ne!(cmd.flags & flags::ALPHA_CLAMPED, 0);
    assert_eq!(ctl.alpha_hat(), 1e-6);
}

#[test]
fn lqr_design_passes_its_residual_and_stabilises_the_linearisation() {
    let mut c = Config::default();
    c.controller.law = Law::Lqr;
    let lqr = Lqr::new(&c).unwrap();
    let (a, b) = lqr.linearisation();
    let p = lqr.riccati_p();
    let s = 2.0 * b * b.transpose();
    let res = solve::care_residual(&a, &s, &nalgebra::Matrix4::identity(), &p);
    let scale = (a.transpose() * p).norm() + (p * s * p).norm() + 1.0;
    assert!(res / scale < 1e-9, "relative residual {}", res / scale);
    let eig = (a - b * lqr.gain()).complex_eigenvalues();
    assert!(eig.iter().all(|l| l.re < 0.0), "{eig}");
    // Rows 1 and 3 of A~ are the kinematics x11' = x12, x21' = x22.
    assert_eq!((a[(0, 1)], a[(2, 3)]), (1.0, 1.0));
}

#[test]
fn linearisation_matches_the_nonlinear_model_near_zero() {
    let c = Config::default();
    let model = NominalModel::from_config(&c.plant);
    let refs = References::from_config(&c);
    let mut cl = c.clone();
    cl.controller.law = Law::Lqr;
    let (a, _) = Lqr::new(&cl).unwrap().linearisation();
    let f = |x: &[f64; 4]| {
        let m = measurement_at(x, 0.0, &refs, &c);
        let t = model.terms(&m, &refs.eval(0.0));
        model.predict_x_ddot(&t, [0.0, 0.0])
    };
    // The linearisation error must shrink quadratically: 100x smaller for a 10x smaller x.
    let err = |scale: f64| {
        let x = [scale, -2.0 * scale, 3.0 * scale, scale];
        let (f0, fx) = (f(&[0.0; 4]), f(&x));
        let ax = a * nalgebra::Vector4::from_column_slice(&x);
        ((fx[0] - f0[0] - ax[1]).abs(), (fx[1] - f0[1] - ax[3]).abs())
    };
    let (big, small) = (err(1e-2), err(1e-3));
    assert!(small.0 < big.0 / 50.0 && small.1 < big.1 / 50.0, "{big:?} {small:?}");
}

#[test]
fn a_live_block_equals_a_controller_built_from_the_changed_config() {
    // Applying a change set at cycle k gives the same commands as a controller designed from the changed
    // configuration and carrying the same alpha-hat: the hand-over loses nothing and adds nothing. (A changed
    // reference is blended in instead of stepped, so it is left out here: retarget.rs tests the blend.)
    use turret_config::{Change, live::prepare};
    let base = Config::default();
    let changes: Vec<Change> =
        ["controller.gamma=300", "controller.k2=2.5", "controller.saturate=true", "controller.lambda_cap_per_s=100"]
            .iter()
            .map(|a| Change::parse(a).unwrap())
            .collect();
    let (after, block) = prepare(&base, &base, &changes).unwrap();
    let mut live = SampledController::new(&base).unwrap();
    let m0 = Measurement { t_s: 0.0, theta_rad: [9.0, 9.5], ..Default::default() };
    live.update(&m0).unwrap();
    live.apply(&block);
    let mut fresh = SampledController::new(&after).unwrap();
    // Same state: run the fresh one's alpha-hat up to the live one's through the accessor-free path.
    let a = live.alpha_hat();
    fresh.alpha_hat = a;
    for k in 1..50 {
        let m = Measurement { t_s: k as f64 * 1e-3, theta_rad: [9.0 - k as f64 * 0.01, 9.5], ..Default::default() };
        let (x, y) = (live.update(&m).unwrap(), fresh.update(&m).unwrap());
        assert_eq!(x.u_v.map(f64::to_bits), y.u_v.map(f64::to_bits), "cycle {k}");
        assert_eq!(x.alpha_hat.to_bits(), y.alpha_hat.to_bits(), "cycle {k}");
        assert_eq!(x.flags, y.flags);
    }
    assert_ne!(SampledController::new(&base).unwrap().update(&m0).unwrap().u_v, fresh.update(&m0).unwrap().u_v);
}

/// The cylinder's budget after holding the barrel against gravity at worst (`gravity_v`), written out for the
/// tests: a limit `uc` above twice the hold keeps the rest, one below it half of the limit.
fn cylinder_left_after_gravity_v(uc: f64, gravity_v: f64) -> f64 {
    if uc > 2.0 * gravity_v { uc - gravity_v } else { 0.5 * uc }
}

fn arc_sat_config(saturate: bool) -> Config {
    let mut c = Config::default();
    c.controller.law = Law::ArcSat;
    c.controller.saturate = saturate;
    c.controller.um_max_v = 3000.0;
    c.controller.uc_max_v = 3.0e5;
    c
}

/// A measurement the law cannot follow: the plant stuck far from every reference, its rates and the road
/// swinging, so the errors and the saturation-free error stay large for as long as the test runs.
fn hostile_measurement(c: &Config, k: u64) -> Measurement {
    let t = k as f64 * 1e-3;
    let mut m = initial_measurement(c);
    m.t_s = t;
    m.theta_rad = [-20.0 + (3.0 * t).sin(), 40.0 * (0.7 * t).cos()];
    m.theta_dot_rad_s = [200.0 * (5.0 * t).sin(), -150.0 * (2.0 * t).cos()];
    m.theta_bar_ddot_rad_s2 = [(9.0 * t).sin(), (4.0 * t).cos()];
    m
}

#[test]
fn arc_sat_estimates_stay_strictly_inside_their_bounds_when_driven_hard() {
    for saturate in [true, false] {
        let c = arc_sat_config(saturate);
        let mut ctl = SampledController::new(&c).unwrap();
        let alpha_max = c.controller.arc_sat.alpha_max;
        let theta_max = ctl.arc_sat().unwrap().theta_max();
        let mut peak_alpha = 0.0f64;
        let mut peak_theta = [0.0f64; 2];
        for k in 0..50_000 {
            let cmd = ctl.update(&hostile_measurement(&c, k)).unwrap();
            assert_eq!(cmd.flags & flags::ALPHA_CLAMPED, 0, "the clamp was reached at cycle {k}");
            let a = ctl.alpha_hat();
            assert!((0.0..alpha_max).contains(&a), "alpha-hat {a} outside [0, {alpha_max}) at {k}");
            let th = ctl.arc_sat().unwrap().theta_hat();
            for i in 0..2 {
                assert!(th[i].abs() <= theta_max[i], "theta-hat {th:?} beyond {theta_max:?} at {k}");
                peak_theta[i] = peak_theta[i].max(th[i].abs());
            }
            peak_alpha = peak_alpha.max(a);
        }
        // Driven hard means driven to the bounds: otherwise the test shows nothing about the projection.
        assert!(peak_alpha > 0.9 * alpha_max, "alpha-hat only reached {peak_alpha}");
        assert!(peak_theta.iter().zip(theta_max).all(|(p, m)| *p > 0.99 * m), "{peak_theta:?} of {theta_max:?}");
    }
}

#[test]
fn alpha_projection_never_reaches_its_bound_for_any_rate() {
    for rate in [0.0, 1.0, 1e3, 1e12, 1e300, f64::MAX] {
        let mut a = 0.0;
        for _ in 0..10_000 {
            a = arc_sat::project_alpha(a, rate, 1e-3, 4.0);
            assert!((0.0..4.0).contains(&a), "rate {rate}: {a}");
        }
    }
    assert_eq!(arc_sat::project_alpha(1.0, -1e9, 1e-3, 4.0), 0.0, "decay stops at 0");
}

#[test]
fn arc_sat_command_never_exceeds_the_limits() {
    let c = arc_sat_config(true);
    let mut ctl = SampledController::new(&c).unwrap();
    let mut saturated = 0;
    for k in 0..20_000 {
        let cmd = ctl.update(&hostile_measurement(&c, k)).unwrap();
        assert!(cmd.u_v[0].abs() <= c.controller.um_max_v, "u_m {} at {k}", cmd.u_v[0]);
        assert!(cmd.u_v[1].abs() <= c.controller.uc_max_v, "u_c {} at {k}", cmd.u_v[1]);
        saturated += (cmd.flags & flags::SATURATED != 0) as u32;
    }
    assert!(saturated > 1000, "the test never made the law saturate ({saturated} cycles)");
}

#[test]
fn arc_sat_follows_the_generated_reference_and_reports_it() {
    let c = arc_sat_config(true);
    let mut ctl = SampledController::new(&c).unwrap();
    let m = initial_measurement(&c);
    let first = ctl.update(&m).unwrap();
    // The generator starts at the measured state: no initial error, whatever the set-point.
    assert_eq!(first.x, [0.0; 4]);
    assert_eq!(first.reference[0].theta_d_rad, m.theta_rad[0] + m.theta_bar_rad[0]);
    let limits = ctl.arc_sat().unwrap().generator_limits();
    assert!(first.reference.iter().zip(limits).all(|(r, l)| r.theta_d_ddot_rad_s2.abs() <= l.a_max_rad_s2));
    assert!(first.reference.iter().any(|r| r.theta_d_ddot_rad_s2 != 0.0), "it must head for the target");
}

#[test]
fn the_shaped_arc_law_takes_its_errors_against_the_generated_reference() {
    let mut c = Config::default();
    c.controller.reference_shaping = turret_config::ReferenceShaping::On;
    let mut shaped = SampledController::new(&c).unwrap();
    let mut plain = SampledController::new(&Config::default()).unwrap();
    let m = initial_measurement(&c);
    assert_eq!(shaped.update(&m).unwrap().x, [0.0; 4]);
    assert_eq!(plain.update(&m).unwrap().x[0], 5.0);
}

#[test]
fn the_sliding_surface_is_the_line_near_zero_and_the_braking_curve_beyond() {
    let (lambda, a) = (10.0, 2.0);
    let e_l = a / (2.0 * lambda * lambda);
    // Linear zone, and the line everywhere without a limit.
    assert_eq!(arc_sat::surface(0.5 * e_l, lambda, a), lambda * 0.5 * e_l);
    assert_eq!(arc_sat::surface(-7.0, lambda, f64::INFINITY), -70.0);
    // Value and slope continuous at the joint.
    let h = 1e-9;
    let (below, above) = (arc_sat::surface(e_l - h, lambda, a), arc_sat::surface(e_l + h, lambda, a));
    assert!((above - below).abs() < 1e-7, "{below} {above}");
    let slope = (arc_sat::surface(e_l + 2.0 * h, lambda, a) - above) / h;
    assert!((slope - lambda).abs() < 1e-3 * lambda, "slope {slope}");
    // Beyond, held at s = 0 the rate is the braking curve's: e' = -sqrt(2 a e) + a / (2 lambda), odd in e.
    let e = 3.0;
    assert!((arc_sat::surface(e, lambda, a) - ((2.0 * a * e).sqrt() - a / (2.0 * lambda))).abs() < 1e-12);
    assert_eq!(arc_sat::surface(-e, lambda, a), -arc_sat::surface(e, lambda, a));
    // The joint is at e_l = a / (2 lambda^2) itself: just beyond it, and at twice it, the braking curve.
    for e in [1.01 * e_l, 2.0 * e_l, -2.0 * e_l] {
        let curve = e.signum() * ((2.0 * a * e.abs()).sqrt() - a / (2.0 * lambda));
        assert!((arc_sat::surface(e, lambda, a) - curve).abs() < 1e-15, "at {e}");
        assert!(arc_sat::surface(e, lambda, a).abs() < lambda * e.abs(), "below the line at {e}");
    }
    // No budget left: no position term, the feedback only damps.
    assert_eq!(arc_sat::surface(3.0, lambda, 0.0), 0.0);
}

#[test]
fn arc_sat_compensation_never_takes_the_feedback_reserve() {
    // A road the turret cannot counter asks a compensation far beyond the limit; the feedback must still
    // have its reserve on both sides: the command follows the error, not the road alone.
    let c = arc_sat_config(true);
    let reserve = c.controller.arc_sat.feedback_reserve_frac * c.controller.um_max_v;
    let mut commands = Vec::new();
    for offset_rad in [-0.1, 0.1] {
        let mut ctl = SampledController::new(&c).unwrap();
        let mut m = initial_measurement(&c);
        // Seed the generator at the measured state, then offset the turret by a small error.
        ctl.update(&m).unwrap();
        m.t_s = 1e-3;
        // ~2e4 V of road compensation (the turret's ~1.5e5 kg m^2 behind 37 N m/V), 7x the limit.
        m.theta_bar_ddot_rad_s2 = [5.0, 0.0];
        m.theta_rad[0] += offset_rad;
        commands.push(ctl.update(&m).unwrap().u_v[0]);
    }
    assert!(commands.iter().all(|u| u.abs() <= c.controller.um_max_v), "{commands:?}");
    assert!(commands[0] - commands[1] >= 1.9 * reserve, "feedback swing {commands:?} below 2 x {reserve}");
}

#[test]
fn arc_sat_rides_a_road_its_limit_cannot_counter_and_counters_one_it_can() {
    // The turret's road 0.3 (1 - cos(3 t)): 2.7 rad/s^2 at its peak, ~1.8e4 V of the nominal worst case. It
    // starts at rest, so the plan seeded from the first state stays at the target and the reference's motion
    // is the ridden part alone.
    let road = |t: f64| [0.3 * (1.0 - (3.0 * t).cos()), 0.9 * (3.0 * t).sin(), 2.7 * (3.0 * t).cos()];
    let (mut ridden, mut kappas) = (Vec::new(), Vec::new());
    for um_max_v in [2000.0, 1e9] {
        let mut c = arc_sat_config(true);
        c.controller.um_max_v = um_max_v;
        let m0 = initial_measurement(&c);
        let start = m0.theta_rad[0] + m0.theta_bar_rad[0];
        c.scenario.reference1 = turret_config::Reference::Constant { value_rad: start };
        let mut ctl = SampledController::new(&c).unwrap();
        let mut last = 0.0;
        for k in 0..6000 {
            let t = k as f64 * 1e-3;
            let mut m = m0;
            m.t_s = t;
            let [b, bd, bdd] = road(t);
            // The joint held where it started: the base-space angle moves with the road.
            m.theta_bar_rad[0] = b;
            m.theta_bar_dot_rad_s[0] = bd;
            m.theta_bar_ddot_rad_s2[0] = bdd;
            m.theta_rad[0] = m0.theta_rad[0];
            m.theta_dot_rad_s[0] = 0.0;
            let cmd = ctl.update(&m).unwrap();
            // The plan stays at rest on the target: the reference's rate and acceleration are the ridden part's.
            let ride = 1.0 - ctl.arc_sat().unwrap().road_share()[0];
            let r = cmd.reference[0];
            assert!((r.theta_d_dot_rad_s - ride * bd).abs() < 1e-9, "rate {r:?} at {k}, ride {ride}");
            assert!((r.theta_d_ddot_rad_s2 - ride * bdd).abs() < 1e-9, "acceleration {r:?} at {k}, ride {ride}");
            // At the road's peak (3 t = pi + 2 pi n), how far the followed reference moved with it.
            if k > 3000 && ((3.0 * t) % std::f64::consts::TAU - std::f64::consts::PI).abs() < 1.5e-3 {
                last = (cmd.reference[0].theta_d_rad - start) / b;
            }
        }
        ridden.push(last);
        kappas.push(ctl.arc_sat().unwrap().road_share()[0]);
    }
    assert!(ridden[0] > 0.8 && ridden[0] <= 1.0, "2 kV cannot counter ~1.8e4 V of road: it rides most ({ridden:?})");
    assert!((ridden[0] - (1.0 - kappas[0])).abs() < 0.01, "the ridden part is 1 - kappa ({ridden:?}, {kappas:?})");
    assert!(ridden[1].abs() < 1e-9, "an unlimited turret counters the road in full ({ridden:?})");
    assert_eq!(kappas[1], 1.0);
}

/// `examples/actuator-limits.toml`'s case in a unit test: arc-sat on the Section VI truth plant (RK4, the
/// one-sample delay of the RT loop) with limits a real pair of drives could have, from Section VI's initial
/// errors (5 rad on both axes) and with its road and disturbances.
fn arc_sat_closed_loop(c: &Config, seconds: f64) -> (Vec<(f64, [f64; 2], Command)>, SampledController) {
    let mut plant = turret_physics::Plant::new(c);
    let mut ctl = SampledController::new(c).unwrap();
    let mut u_held = [0.0; 2];
    let mut out = Vec::new();
    let steps = (seconds / plant.period_s()).round() as usize;
    for _ in 0..steps {
        let m = plant.sample();
        let cmd = ctl.update(&m).unwrap();
        // Base-space error against the user's reference (not the shaped one the law reports).
        let t = m.t_s;
        let want = [c.scenario.reference1.eval(t).theta_d_rad, c.scenario.reference2.eval(t).theta_d_rad];
        let e = [0, 1].map(|i| m.theta_rad[i] + m.theta_bar_rad[i] - want[i]);
        out.push((t, e, cmd));
        plant.step(u_held).unwrap();
        u_held = cmd.u_v;
    }
    (out, ctl)
}

#[test]
fn arc_sat_brings_the_truth_plant_to_its_targets_within_the_limits() {
    let mut c = arc_sat_config(true);
    c.controller.uc_max_v = 3.9e5;
    let (run, ctl) = arc_sat_closed_loop(&c, 20.0);
    let (um, uc) = (c.controller.um_max_v, c.controller.uc_max_v);
    assert!(run.iter().all(|(_, _, k)| k.u_v[0].abs() <= um && k.u_v[1].abs() <= uc), "a command beyond a limit");
    assert!(run.iter().any(|(_, _, k)| k.flags & flags::SATURATED != 0), "the case must use its limits");
    // Settled on the user's targets over the last second, and on the shaped reference from 10 s on (measured
    // 2026-12-24: 4.5e-7 rad both; the bounds leave 20x).
    let last: f64 = run[run.len() - 1000..].iter().map(|(_, e, _)| e[0].abs().max(e[1].abs())).fold(0.0, f64::max);
    assert!(last < 1e-5, "last second's error {last} rad");
    let late_x = run[10_000..].iter().map(|(_, _, k)| k.x[0].abs().max(k.x[2].abs())).fold(0.0, f64::max);
    assert!(late_x < 1e-5, "error against the shaped reference from 10 s on: {late_x} rad");
    // Started 5 rad off: the errors were large, so the test is not passing on a plant already there.
    assert!(run[0].1.iter().all(|e| e.abs() > 4.0), "{:?}", run[0].1);
    // Neither estimate near its bound.
    // alpha-hat stays small where the model is the plant (measured peak 0.017 of its bound 4).
    assert!(run.iter().all(|(_, _, k)| k.alpha_hat < 0.2), "alpha-hat grew on a matched model");
    let law = ctl.arc_sat().unwrap();
    assert!(law.theta_hat().iter().zip(law.theta_max()).all(|(h, m)| h.abs() < m));
}

#[test]
fn arc_sat_with_unlimited_actuators_tracks_the_shaped_reference_closely() {
    // Without limits the surface is the line and the plan uses the budget's bounds: the shaped reference is
    // followed all along (measured 2026-12-24: worst 2.8e-5 rad, rates 2.3e-5 rad/s after 1 s; the bounds
    // leave ~7x), and the target is reached.
    let c = arc_sat_config(false);
    let (run, _) = arc_sat_closed_loop(&c, 20.0);
    let worst_x = run.iter().map(|(_, _, k)| k.x[0].abs().max(k.x[2].abs())).fold(0.0, f64::max);
    assert!(worst_x < 2e-4, "worst error against the shaped reference {worst_x} rad");
    let worst_rate = run[1000..].iter().map(|(_, _, k)| k.x[1].abs().max(k.x[3].abs())).fold(0.0, f64::max);
    assert!(worst_rate < 2e-4, "worst rate error after 1 s {worst_rate} rad/s");
    let (_, e, _) = run.last().unwrap();
    assert!(e[0].abs() < 1e-5 && e[1].abs() < 1e-5, "final {e:?}");
}

/// The truth's input gains over the model's where the plant is now ([turret, barrel]).
fn truth_gain_ratio(c: &Config, m: &Measurement, cmd: &Command) -> [f64; 2] {
    let nominal = crate::NominalModel::from_config(&c.plant).terms(m, &cmd.reference);
    let truth = crate::NominalModel::from_config(&c.truth_plant()).terms(m, &cmd.reference);
    [truth.b12 / nominal.b12, truth.b22 / nominal.b22]
}

#[test]
fn arc_sat_learns_a_lighter_truth_s_gains_and_plans_with_them() {
    // Masses 30 % lighter than the model's: both gains higher (~1.4). Learned on the move to the targets, the
    // turret's plan ratio comes within 10 % of the truth's and not above it (the plan takes the estimate less
    // one standard error), and its bound grows by as much. The barrel's ratio varies with its angle (the
    // linkage's inertia is not the barrel's mass), so its estimate is the average over the move: within 10 %
    // of the ratio where the barrel ends (measured 2026-12-24: turret 1.424 of 1.429, barrel 1.425 of 1.443).
    let mut c = arc_sat_config(true);
    c.controller.uc_max_v = 3.9e5;
    c.truth.insert("m1_kg".into(), 0.7 * c.plant.m1_kg);
    c.truth.insert("m2_kg".into(), 0.7 * c.plant.m2_kg);
    let mut plant = turret_physics::Plant::new(&c);
    let mut ctl = SampledController::new(&c).unwrap();
    let (mut u_held, mut last) = ([0.0; 2], None);
    for _ in 0..10_000 {
        let m = plant.sample();
        let cmd = ctl.update(&m).unwrap();
        plant.step(u_held).unwrap();
        u_held = cmd.u_v;
        last = Some((m, cmd));
    }
    let (m, cmd) = last.unwrap();
    let truth = truth_gain_ratio(&c, &m, &cmd);
    let law = ctl.arc_sat().unwrap();
    let learned = law.plan_gain_ratio();
    assert!(truth[0] > 1.3 && truth[1] > 1.05, "the case must be a lighter truth: {truth:?}");
    assert!(learned[0] <= truth[0] * 1.01 && learned[0] >= 0.9 * truth[0], "turret: {learned:?} of {truth:?}");
    assert!((learned[1] / truth[1] - 1.0).abs() < 0.1, "barrel: {learned:?} of {truth:?}");
    // The turret's rate: bound by the spin the cylinder holds the barrel against along its path (item 12), a
    // cost learned like the others (divided by the barrel's ratio). The barrel's path at its target (5 rad,
    // +-0.5) takes in a largest |Y2| (at 2 pi - 0.99 rad): its cost is the worst case over every angle.
    let costs = crate::NominalModel::from_config(&c.plant).motion_costs();
    assert_eq!(c.scenario.reference2, turret_config::Reference::Constant { value_rad: 5.0 });
    let uc = c.controller.uc_max_v;
    let left2 = cylinder_left_after_gravity_v(uc, costs.barrel_gravity_v);
    let spin = (left2 * learned[1] / costs.barrel_v_per_turret_rad2_s2).sqrt();
    let emf = c.controller.um_max_v * learned[0] / costs.turret_v_per_rad_s;
    let v_max = law.generator_limits()[0].v_max_rad_s;
    assert!(spin < emf && (v_max - spin).abs() <= 1e-9 * spin, "{v_max} against {spin} (back-EMF {emf}) rad/s");
    let mut fixed = c.clone();
    fixed.controller.arc_sat.learn_gain = false;
    let bound = law.generator_limits()[0].a_max_rad_s2;
    let plain = crate::ArcSatLaw::new(&fixed).generator_limits()[0].a_max_rad_s2;
    assert!(bound > 1.2 * plain, "the turret's bound {bound} against the model's {plain}");
}

#[test]
fn arc_sat_plans_on_the_model_where_the_truth_is_the_model() {
    // Same move, no parameter error (Section VI's disturbances and time-varying friction and inertia remain):
    // the plan stays within 3 % of the model's gains.
    let mut c = arc_sat_config(true);
    c.controller.uc_max_v = 3.9e5;
    let (_, ctl) = arc_sat_closed_loop(&c, 10.0);
    let learned = ctl.arc_sat().unwrap().plan_gain_ratio();
    assert!(learned.iter().all(|r| (r - 1.0).abs() < 0.03), "{learned:?}");
}

#[test]
fn reference_range_is_what_each_kind_visits() {
    use turret_config::Reference;
    assert_eq!(arc_sat::reference_range(&Reference::Constant { value_rad: 2.5 }), (2.5, 2.5));
    let step = |from_rad, to_rad| Reference::SmoothStep { from_rad, to_rad, start_s: 1.0, duration_s: 2.0 };
    assert_eq!(arc_sat::reference_range(&step(3.0, -1.0)), (-1.0, 3.0));
    assert_eq!(arc_sat::reference_range(&step(-1.0, 3.0)), (-1.0, 3.0));
    let sine = Reference::Sine { offset_rad: 1.0, amplitude_rad: -0.25, freq_rad_s: 2.0, phase_rad: 0.3 };
    assert_eq!(arc_sat::reference_range(&sine), (0.75, 1.25));
}

#[test]
fn the_turret_s_bound_grows_as_the_barrel_s_plan_leaves_the_level_behind_and_never_falls() {
    // The barrel planned from -1 rad up to the vertical (1.57 rad), no road: while its path from where its
    // plan is covers the level barrel, the turret plans on the largest inertia; as the plan passes it, the
    // path shrinks and the bound grows. It never falls, so the turret brakes on at least what it planned.
    let mut c = arc_sat_config(true);
    // The plant is held still whatever the command: nothing to learn a gain from.
    c.controller.arc_sat.learn_gain = false;
    c.scenario.reference2 = turret_config::Reference::Constant { value_rad: 1.57 };
    c.scenario.road1.enabled = false;
    c.scenario.road2.enabled = false;
    let mut m = initial_measurement(&c);
    m.theta_bar_rad = [0.0; 2];
    m.theta_bar_dot_rad_s = [0.0; 2];
    m.theta_bar_ddot_rad_s2 = [0.0; 2];
    (m.theta_rad[1], m.theta_dot_rad_s[1]) = (-1.0, 0.0);
    let mut ctl = SampledController::new(&c).unwrap();
    let mut bound = Vec::new();
    for k in 0..20_000 {
        // The plan runs on from its first state whatever the plant does; the plant is left where it started.
        let _ = ctl.update(&Measurement { t_s: k as f64 * 1e-3, ..m });
        bound.push(ctl.arc_sat().unwrap().generator_limits()[0].a_max_rad_s2);
    }
    assert!(bound.windows(2).all(|w| w[1] >= w[0]), "the turret's bound fell");
    assert!(bound[bound.len() - 1] > 1.25 * bound[0], "never grew: {} -> {}", bound[0], bound[bound.len() - 1]);
}

#[test]
fn the_turret_plans_on_the_part_of_the_barrel_path_its_move_overlaps_and_keeps_the_bound_it_brakes_on() {
    // The barrel follows a slow smooth step from -2.5 rad through the level barrel (the turret's largest
    // inertia, at 0) to 2.5 rad in 6 s; the turret moves 0.5 rad, done in about a second and a half, while
    // the barrel is still below -1.9 rad. Its bound is planned with the inertia over the barrel's angles in
    // that time only: above the whole path's, within the barrel's start's. With a sine for the turret (a
    // move that never ends), the whole path. The plan runs on whatever the plant does; the plant is held
    // where it started, with no road and nothing learned.
    use turret_config::Reference;
    let m_ = crate::arc_sat::BARREL_PATH_MARGIN_RAD;
    let step = Reference::SmoothStep { from_rad: -2.5, to_rad: 2.5, start_s: 0.0, duration_s: 10.0 };
    for sine in [false, true] {
        let mut c = arc_sat_config(true);
        c.controller.arc_sat.learn_gain = false;
        c.scenario.road1.enabled = false;
        c.scenario.road2.enabled = false;
        c.scenario.reference2 = step;
        let mut m = initial_measurement(&c);
        (m.theta_bar_rad, m.theta_bar_dot_rad_s, m.theta_bar_ddot_rad_s2) = ([0.0; 2], [0.0; 2], [0.0; 2]);
        (m.theta_rad[1], m.theta_dot_rad_s) = (-2.5, [0.0; 2]);
        c.scenario.reference1 = if sine {
            Reference::Sine { offset_rad: m.theta_rad[0], amplitude_rad: 0.1, freq_rad_s: 0.5, phase_rad: 0.0 }
        } else {
            Reference::Constant { value_rad: m.theta_rad[0] + 0.5 }
        };
        let model = crate::model::NominalModel::from_config(&c.plant);
        let costs = model.motion_costs();
        let worst =
            costs.limits([c.controller.um_max_v, c.controller.uc_max_v], c.controller.arc_sat.shaping_budget_frac);
        let gain_over = |lo: f64, hi: f64| costs.turret_v_per_rad_s2 / model.turret_v_per_rad_s2_over(lo - m_, hi + m_);
        let mut ctl = SampledController::new(&c).unwrap();
        ctl.update(&m).unwrap();
        let gain = ctl.arc_sat().unwrap().generator_limits()[0].a_max_rad_s2 / worst[0].a_max_rad_s2;
        let (whole, start) = (gain_over(-2.5, 2.5), gain_over(-2.5, -2.5));
        assert!(start > 2.0 * whole, "the case must tell the barrel's start from its whole path");
        if sine {
            assert!((gain - whole).abs() < 1e-12 * whole, "a sine's move never ends: {gain} against {whole}");
            continue;
        }
        assert!(gain > 1.5 * whole && gain <= start * (1.0 + 1e-12), "gain {gain}: whole path {whole}, start {start}");
        // Over the move the bound never falls: the turret brakes on at least what it planned with.
        let mut bound = vec![gain];
        let mut moved = false;
        for k in 1..20_000 {
            ctl.update(&Measurement { t_s: k as f64 * 1e-3, ..m }).unwrap();
            let law = ctl.arc_sat().unwrap();
            let r = law.generator_reference().expect("planned")[0];
            let at_rest = r.theta_d_dot_rad_s.abs() < 1e-6 && (r.theta_d_rad - (m.theta_rad[0] + 0.5)).abs() < 1e-6;
            if at_rest && moved {
                break;
            }
            moved |= r.theta_d_dot_rad_s != 0.0;
            bound.push(law.generator_limits()[0].a_max_rad_s2 / worst[0].a_max_rad_s2);
        }
        assert!(moved && bound.len() < 19_999, "the turret's move must end within the test ({} samples)", bound.len());
        // The move's time bound falls by about a period per period, so the barrel's angle at its end barely
        // moves; at the end the filter's last approach outlasts the bound's floor (MOVE_SLACK_PERIODS), and the
        // barrel's advance lowers the bound by a few parts in 1e5 (3.8e-5 measured).
        let mut highest = 0.0f64;
        for (k, b) in bound.iter().enumerate() {
            highest = highest.max(*b);
            assert!(
                *b >= highest * (1.0 - 1e-4),
                "the turret's bound fell during its move at {k}: {b} after {highest}"
            );
        }
    }
}

#[test]
fn the_turret_plan_uses_its_inertia_along_the_barrel_path_and_its_bound_for_the_estimates() {
    // A barrel that stays near the vertical (base angle 1.8 rad, joint 1.5 rad under a 0.3 rad road) leaves the
    // turret a fraction of its level-barrel inertia: its plan may accelerate harder, in proportion, and lose
    // the same share per rad/s. At a base angle of -0.4 (joint -0.7) the path's margin reaches the level barrel
    // on one side only: the largest inertia is at its upper end.
    let model_of = |c: &Config| crate::model::NominalModel::from_config(&c.plant);
    let mut differs = [false; 2];
    for (base_rad, big_gain) in [(1.8, true), (-0.4, false)] {
        let mut c = arc_sat_config(true);
        c.scenario.reference2 = turret_config::Reference::Constant { value_rad: base_rad };
        let mut m = initial_measurement(&c);
        m.theta_bar_rad[1] = 0.3;
        m.theta_rad[1] = base_rad - 0.3;
        let model = model_of(&c);
        let costs = model.motion_costs();
        let budget = [c.controller.um_max_v, c.controller.uc_max_v];
        let worst = costs.limits(budget, c.controller.arc_sat.shaping_budget_frac);
        let mut ctl = SampledController::new(&c).unwrap();
        assert_eq!(ctl.arc_sat().unwrap().generator_limits(), worst, "before the first state: the worst case");
        ctl.update(&m).unwrap();
        let l = ctl.arc_sat().unwrap().generator_limits();
        let (joint, m_) = (base_rad - 0.3, crate::arc_sat::BARREL_PATH_MARGIN_RAD);
        let gain = costs.turret_v_per_rad_s2 / model.turret_v_per_rad_s2_over(joint - m_, joint + m_);
        // The path in joint angles (the road taken off), widened on both sides: not the base angles, and not
        // one side only.
        let off = costs.turret_v_per_rad_s2 / model.turret_v_per_rad_s2_over(base_rad - m_, base_rad + m_);
        let narrow = costs.turret_v_per_rad_s2 / model.turret_v_per_rad_s2_over(joint - m_, joint - m_);
        differs[0] |= (gain - off).abs() > 1e-3;
        differs[1] |= (gain - narrow).abs() > 1e-3;
        assert_eq!(big_gain, gain > 1.5, "gain {gain} at {base_rad} rad");
        assert!((l[0].a_max_rad_s2 / worst[0].a_max_rad_s2 - gain).abs() < 1e-12, "{l:?} {worst:?}");
        assert!((l[0].damping_per_s / worst[0].damping_per_s - gain).abs() < 1e-12, "{l:?} {worst:?}");
        // The turret's rate: what the cylinder can hold the barrel against along the same path (or the
        // back-EMF's bound, whichever is lower).
        let (uc, g) = (budget[1], costs.barrel_gravity_v);
        let left2 = cylinder_left_after_gravity_v(uc, g);
        let spin = (left2 / model.barrel_v_per_turret_rad2_s2_over(joint - m_, joint + m_)).sqrt();
        let emf = c.controller.arc_sat.shaping_budget_frac * budget[0] / costs.turret_v_per_rad_s;
        assert!((l[0].v_max_rad_s - spin.min(emf)).abs() <= 1e-12 * spin, "{l:?} {spin} {emf}");
        assert!(l[0].v_max_rad_s >= worst[0].v_max_rad_s, "{l:?} {worst:?}");
        assert_eq!(l[1], worst[1], "the barrel's bounds do not depend on its path");
        // The estimates' bound: theta_max_frac of what the limit gives at least, per axis.
        let f = c.controller.arc_sat.theta_max_frac;
        let want = [f[0] * budget[0] / costs.turret_v_per_rad_s2, f[1] * budget[1] / costs.barrel_v_per_rad_s2];
        assert_eq!(ctl.arc_sat().unwrap().theta_max(), want);
    }
    assert_eq!(differs, [true; 2], "the cases must tell the joint path from the base one and both ends from one");
}

#[test]
fn arc_sat_live_limits_replan_the_generator_as_a_law_built_with_them() {
    // A live change of the actuator limits re-plans the generator's bounds and the estimates' bound exactly as
    // a law designed from the changed configuration has them (after the same first state, which fixes the
    // barrel's path), and the next command keeps within the new limits.
    use turret_config::{Change, live::prepare};
    let base = arc_sat_config(true);
    let changes: Vec<Change> =
        ["controller.um_max_v=1500", "controller.uc_max_v=2e5"].iter().map(|a| Change::parse(a).unwrap()).collect();
    let (after, block) = prepare(&base, &base, &changes).unwrap();
    let m0 = initial_measurement(&base);
    let mut live = SampledController::new(&base).unwrap();
    live.update(&m0).unwrap();
    let before = *live.arc_sat().unwrap();
    live.apply(&block);
    let mut fresh = SampledController::new(&after).unwrap();
    fresh.update(&m0).unwrap();
    let (l, f) = (live.arc_sat().unwrap(), fresh.arc_sat().unwrap());
    assert_eq!(l.generator_limits(), f.generator_limits());
    assert_ne!(l.generator_limits(), before.generator_limits(), "the change must move the bounds");
    assert_eq!(l.theta_max(), f.theta_max());
    // The next command keeps within the new limits.
    let x = live.update(&Measurement { t_s: 1e-3, ..m0 }).unwrap();
    assert!(x.u_v[0].abs() <= 1500.0 && x.u_v[1].abs() <= 2e5, "{:?}", x.u_v);
}

#[test]
fn arc_sat_forgets_a_road_it_rode_once_the_road_has_gone() {
    // A road the 2 kV turret cannot counter for 3 s: it rides most of it. Then no road: the peak demand decays
    // over ROAD_MEMORY_S (30 s) and kappa follows over ROAD_KAPPA_S: the ~1.8e4 V peak falls below what 2 kV
    // affords with the plan at rest ((1 - feedback_reserve_frac) x 2000 V = 1500 V) after ln(12) x 30 s = 75
    // s, and the turret counters (any road) in full again.
    let mut c = arc_sat_config(true);
    c.controller.um_max_v = 2000.0;
    // The plant is held still whatever the command: the nominal model's costs, nothing learned.
    c.controller.arc_sat.learn_gain = false;
    let m0 = initial_measurement(&c);
    c.scenario.reference1 = turret_config::Reference::Constant { value_rad: m0.theta_rad[0] + m0.theta_bar_rad[0] };
    let mut ctl = SampledController::new(&c).unwrap();
    let kappa = |ctl: &SampledController| ctl.arc_sat().unwrap().road_share()[0];
    for k in 0..3000 {
        let t = k as f64 * 1e-3;
        let mut m = m0;
        m.t_s = t;
        m.theta_bar_rad[0] = 0.3 * (3.0 * t).sin();
        m.theta_bar_dot_rad_s[0] = 0.9 * (3.0 * t).cos();
        m.theta_bar_ddot_rad_s2[0] = -2.7 * (3.0 * t).sin();
        ctl.update(&m).unwrap();
    }
    let ridden = kappa(&ctl);
    assert!(ridden < 0.2, "kappa {ridden} with a road it cannot counter");
    let mut mid = 0.0;
    for k in 3000..153_000 {
        let m = Measurement { t_s: k as f64 * 1e-3, theta_bar_rad: [0.0; 2], theta_bar_dot_rad_s: [0.0; 2], ..m0 };
        ctl.update(&m).unwrap();
        if k == 13_000 {
            mid = kappa(&ctl);
        }
    }
    // Remembered for a while (10 s on, the decayed peak still exceeds what 2 kV affords), forgotten at 150 s.
    assert!(mid < 0.5, "kappa {mid} 10 s after the road: the peak is held over ROAD_MEMORY_S");
    assert!(kappa(&ctl) > 0.95, "kappa {} 150 s after the road", kappa(&ctl));
}

/// The turret's kappa after `seconds` of a steady road demand (0.5 rad/s^2, 0.3 rad/s, as over a long bend)
/// with a 2 kV turret held at rest in base space whatever the command (the nominal model's costs, nothing
/// learned), its plan starting at rest `move_rad` from its target; and that road's cost in volts.
fn kappa_on_a_steady_road(road_share_frac: f64, move_rad: f64, seconds: f64) -> ([f64; 2], f64) {
    let mut c = arc_sat_config(true);
    c.controller.um_max_v = 2000.0;
    c.controller.arc_sat.road_share_frac = road_share_frac;
    c.controller.arc_sat.learn_gain = false;
    let m0 = initial_measurement(&c);
    let start = m0.theta_rad[0] + m0.theta_bar_rad[0];
    c.scenario.reference1 = turret_config::Reference::Constant { value_rad: start + move_rad };
    let mut ctl = SampledController::new(&c).unwrap();
    let (acc, rate) = (0.5, 0.3);
    for k in 0..(seconds * 1e3) as usize {
        let mut m = m0;
        m.t_s = k as f64 * 1e-3;
        m.theta_bar_ddot_rad_s2 = [acc, 0.0];
        m.theta_bar_dot_rad_s = [-rate, 0.0];
        // The joint turning against the vehicle: at rest in base space, so the plan starts at rest.
        m.theta_dot_rad_s = [rate, 0.0];
        ctl.update(&m).unwrap();
    }
    // The plant never answered the commands, and learn_gain = false kept the plan on the model's gains.
    assert_eq!(ctl.arc_sat().unwrap().plan_gain_ratio(), [1.0; 2]);
    let costs = crate::model::NominalModel::from_config(&c.plant).motion_costs();
    (ctl.arc_sat().unwrap().road_share(), acc * costs.turret_v_per_rad_s2 + rate * costs.turret_v_per_rad_s)
}

#[test]
fn arc_sat_road_share_is_what_the_limit_affords_of_the_road_s_cost() {
    // With the plan at rest on its target, kappa settles (time constant ROAD_KAPPA_S) at what the
    // compensation's share of the limit affords of the road's nominal worst-case cost: (1 -
    // feedback_reserve_frac) x limit / cost; road_share_frac is the floor, and binds when it is the larger.
    let reserve = arc_sat_config(true).controller.arc_sat.feedback_reserve_frac;
    let (kappa, need) = kappa_on_a_steady_road(0.25, 0.0, 15.0);
    let want = (1.0 - reserve) * 2000.0 / need;
    assert!(want < 0.7, "the case must be one the limit cannot afford in full: {want}");
    assert!((kappa[0] - want).abs() < 1e-4, "kappa {kappa:?}, want {want}");
    assert_eq!(kappa[1], 1.0, "no road on the barrel: countered in full");
    let (kappa, _) = kappa_on_a_steady_road(0.9, 0.0, 15.0);
    assert!((kappa[0] - 0.9 * 2000.0 / need).abs() < 1e-4, "kappa {kappa:?} on the floor of 0.9");
}

#[test]
fn arc_sat_road_share_gives_way_to_the_plan_s_motion() {
    // The same road while the plan accelerates the turret 8 rad away on its whole budget: the road gets the
    // floor, road_share_frac x limit, and kappa falls from 1 towards it over ROAD_KAPPA_S: after 2 s within
    // 2 % of floor + (1 - floor) e^-2 (low-passed from the first update). At rest the same 2 s take it
    // towards what the compensation's share leaves, (1 - feedback_reserve_frac) x limit.
    let reserve = arc_sat_config(true).controller.arc_sat.feedback_reserve_frac;
    let (moving, need) = kappa_on_a_steady_road(0.25, 8.0, 2.0);
    let (resting, _) = kappa_on_a_steady_road(0.25, 0.0, 2.0);
    let after_2_s = |share: f64| share + (1.0 - share) * (-2.0f64).exp();
    let (floor, idle) = (0.25 * 2000.0 / need, (1.0 - reserve) * 2000.0 / need);
    assert!(idle > floor + 0.2, "the case must tell the two apart: {floor} {idle}");
    let want = after_2_s(floor);
    assert!((moving[0] - want).abs() < 0.02 * want, "kappa {moving:?} while the plan moves, want ~{want}");
    let want = after_2_s(idle);
    assert!((resting[0] - want).abs() < 0.02 * want, "kappa {resting:?} at rest, want ~{want}");
}

#[test]
fn arc_sat_gain_is_k_s_times_one_plus_alpha_hat_up_to_the_cap() {
    // g = k_s (1 + alpha-hat) = 50 (1 + a0) per axis, GAIN_CAPPED exactly when it exceeds lambda_cap.
    for (alpha0, cap, capped) in [(0.0, 50.5, false), (0.0, 49.5, true), (1.0, 99.5, true), (1.0, 100.5, false)] {
        let mut c = arc_sat_config(true);
        c.controller.alpha_hat0 = alpha0;
        c.controller.lambda_cap_per_s = cap;
        let mut ctl = SampledController::new(&c).unwrap();
        let cmd = ctl.update(&initial_measurement(&c)).unwrap();
        assert_eq!(cmd.flags & flags::GAIN_CAPPED != 0, capped, "alpha-hat0 {alpha0}, cap {cap}");
    }
}

#[test]
fn alpha_projection_grows_by_the_room_left() {
    // alpha + (alpha_max - alpha)(1 - exp(-t rate / alpha_max)), written out; decay is the Euler step.
    let (a, rate, t, a_max): (f64, f64, f64, f64) = (1.0, 200.0, 1e-3, 4.0);
    let want = a + (a_max - a) * (1.0 - (-t * rate / a_max).exp());
    assert!((arc_sat::project_alpha(a, rate, t, a_max) - want).abs() < 1e-15);
    assert_eq!(arc_sat::project_alpha(a, -50.0, t, a_max), a - t * 50.0);
}

#[test]
fn the_plan_s_bounds_are_the_budget_s_share_written_out() {
    // MotionCosts::limits by hand, at a share other than the default 1 (which would hide a `* frac` turned
    // into `/ frac`), for a cylinder limit above twice the gravity hold and one below it.
    let c = arc_sat_config(true);
    // The turret's rate: the first case is bound by the cylinder holding the barrel against the turret's spin,
    // the second by the motor's back-EMF.
    let k = crate::model::NominalModel::from_config(&c.plant).motion_costs();
    let mut bound_by = Vec::new();
    for (um, uc, frac) in [(2000.0, 3.0 * k.barrel_gravity_v, 0.6), (500.0, 1.5 * k.barrel_gravity_v, 0.3)] {
        let l = k.limits([um, uc], frac);
        let all1 = frac * um;
        let left2 = cylinder_left_after_gravity_v(uc, k.barrel_gravity_v);
        let (emf, spin) = (all1 / k.turret_v_per_rad_s, (left2 / k.barrel_v_per_turret_rad2_s2).sqrt());
        bound_by.push(spin < emf);
        assert!((l[0].v_max_rad_s - emf.min(spin)).abs() <= 1e-12 * l[0].v_max_rad_s, "{l:?}");
        assert!((l[0].a_max_rad_s2 - all1 / k.turret_v_per_rad_s2).abs() <= 1e-12 * l[0].a_max_rad_s2, "{l:?}");
        assert!((l[0].damping_per_s - k.turret_v_per_rad_s / k.turret_v_per_rad_s2).abs() <= 1e-12, "{l:?}");
        let share2 = frac * left2;
        assert!((l[1].a_max_rad_s2 - share2 / k.barrel_v_per_rad_s2).abs() <= 1e-12 * l[1].a_max_rad_s2, "{l:?}");
        // The rate: friction v + centripetal v^2 = the whole share at v_max.
        let v = l[1].v_max_rad_s;
        let cost = k.barrel_v_per_rad_s * v + k.barrel_v_per_rad2_s2 * v * v;
        assert!((cost - share2).abs() <= 1e-9 * share2, "rate cost {cost} V, share {share2} V");
        // Damped by the chord from rest to v_max: speeding up never asks more than the share at any rate.
        assert!((l[1].damping_per_s - l[1].a_max_rad_s2 / v).abs() <= 1e-12 * l[1].damping_per_s, "{l:?}");
        for j in 1..10 {
            let vj = v * j as f64 / 10.0;
            let volts = l[1].speed_up_rad_s2(vj) * k.barrel_v_per_rad_s2
                + k.barrel_v_per_rad_s * vj
                + k.barrel_v_per_rad2_s2 * vj * vj;
            assert!(volts <= share2 * (1.0 + 1e-12), "at {vj} rad/s the plan asks {volts} V of {share2} V");
        }
    }
    assert_eq!(bound_by, [true, false], "one case bound by the barrel, one by the back-EMF");
    // Without a centripetal term the rate bound is friction's alone: v_max = share / (V per rad/s).
    let flat = crate::model::MotionCosts { barrel_v_per_rad2_s2: 0.0, ..k };
    let l = flat.limits([2000.0, 3.0 * k.barrel_gravity_v], 0.6);
    let share2 = 0.6 * 2.0 * k.barrel_gravity_v;
    assert!((l[1].v_max_rad_s - share2 / k.barrel_v_per_rad_s).abs() <= 1e-12 * l[1].v_max_rad_s, "{l:?}");
}

#[test]
fn the_turret_s_inertia_along_the_path_is_its_largest_there_and_always_found() {
    // The largest (M1(theta_2) + N^2 J) / (kt N) over an interval against a fine grid of it: intervals with
    // none, one and two multiples of pi inside, reversed, a turn or more; and at angles so large that x + pi
    // == x (~3e16 rad), where a search stepping by pi would never end, a finite value within the bounds.
    let c = arc_sat_config(true);
    let model = crate::NominalModel::from_config(&c.plant);
    let p = &c.plant;
    let v_per_a = |th: f64| {
        let cos = th.cos();
        (0.5 * p.m1_kg * p.r1_m * p.r1_m
            + p.m2_kg * p.r1_m * p.r1_m
            + p.m2_kg * p.r1_m * p.r2_m * cos
            + p.m2_kg * p.r2_m * p.r2_m * cos * cos / 3.0
            + p.n_gear * p.n_gear * p.j_kg_m2)
            / (p.kt_nm_per_a * p.n_gear)
    };
    let grid =
        |lo: f64, hi: f64| (0..=20_000).map(|j| v_per_a(lo + (hi - lo) * j as f64 / 20_000.0)).fold(0.0, f64::max);
    let whole = grid(-std::f64::consts::PI, std::f64::consts::PI);
    // Short intervals around pi and 2 pi (where the multiple, not an end, is the largest), one of 5.15 rad
    // holding only pi, and a single point at the largest finite angle.
    let cases = [
        (0.5, 1.5),
        (2.0, 4.0),
        (-0.1, 3.2),
        (-3.3, 0.2),
        (9.0, 5.0),
        (-40.0, -39.2),
        (3.0, 3.3),
        (-3.3, -3.0),
        (6.1, 6.4),
        (0.65, 5.8),
        (f64::MAX, f64::MAX),
    ];
    for (lo, hi) in cases {
        let got = model.turret_v_per_rad_s2_over(lo, hi);
        let want = grid(lo.min(hi), lo.max(hi));
        assert!((got - want).abs() <= 1e-6 * whole, "[{lo}, {hi}]: {got} against the grid's {want}");
    }
    for (lo, hi) in [(-5.0, 5.0), (0.0, f64::INFINITY), (f64::NEG_INFINITY, 0.0), (f64::NAN, 1.0), (-1e300, 1e300)] {
        assert_eq!(model.turret_v_per_rad_s2_over(lo, hi), whole.max(model.turret_v_per_rad_s2_over(0.0, 0.0)));
    }
    let least = (0..=20_000)
        .map(|j| v_per_a(-std::f64::consts::PI + std::f64::consts::TAU * j as f64 / 20_000.0))
        .fold(f64::INFINITY, f64::min);
    for lo in [4.0e16, -4.0e16, 1.0e300] {
        let got = model.turret_v_per_rad_s2_over(lo, lo + 1.0);
        assert!(got.is_finite() && got >= 0.999 * least && got <= 1.001 * whole, "at {lo}: {got}");
    }
}

#[test]
fn the_turret_s_spin_on_the_barrel_is_its_largest_along_the_path_in_closed_form() {
    // max |Y2| / s1 over an interval against a fine grid of it: intervals inside one turn, across the
    // stationary angles, reversed, beyond a turn and not finite (the whole turn).
    let c = arc_sat_config(true);
    let model = crate::NominalModel::from_config(&c.plant);
    let (m2, r1, r2) = (c.plant.m2_kg, c.plant.r1_m, c.plant.r2_m);
    let s1 = c.plant.linkage_constants()[0];
    let y2 = |th: f64| (0.5 * m2 * r1 * r2 * th.sin() + m2 * r2 * r2 * (2.0 * th).sin() / 6.0).abs() / s1;
    let grid = |lo: f64, hi: f64| (0..=20_000).map(|j| y2(lo + (hi - lo) * j as f64 / 20_000.0)).fold(0.0, f64::max);
    let whole = grid(-std::f64::consts::PI, std::f64::consts::PI);
    let cases = [(0.0, 0.1), (-0.3, 0.2), (0.5, 1.5), (-2.5, -0.5), (1.8, 2.9), (2.5, 3.0), (-40.0, -39.2), (7.0, 3.0)];
    for (lo, hi) in cases {
        let got = model.barrel_v_per_turret_rad2_s2_over(lo, hi);
        let want = grid(lo.min(hi), lo.max(hi));
        assert!((got - want).abs() <= 1e-6 * whole, "[{lo}, {hi}]: {got} against the grid's {want}");
    }
    // Each of the two stationary angles inside an interval: more than either end.
    for (lo, hi) in [(0.3, 1.5), (2.5, 3.0)] {
        let inside = model.barrel_v_per_turret_rad2_s2_over(lo, hi);
        assert!(inside > 1.01 * y2(lo).max(y2(hi)), "[{lo}, {hi}]: {inside}");
    }
    for (lo, hi) in [(-5.0, 5.0), (-3.0, 9.0), (0.0, f64::INFINITY), (f64::NAN, 1.0), (-f64::MAX, f64::MAX)] {
        let got = model.barrel_v_per_turret_rad2_s2_over(lo, hi);
        assert!((got - whole).abs() <= 1e-6 * whole, "[{lo}, {hi}]: {got} against {whole}");
    }
    let costs = model.motion_costs();
    assert!((costs.barrel_v_per_turret_rad2_s2 - whole).abs() <= 1e-6 * whole);
}

#[test]
fn the_turret_spins_no_faster_than_the_cylinder_holds_the_barrel_against() {
    // A motor far beyond the turret's need (92 kV) and a cylinder at 1.5 MV (~6x the gravity hold): the
    // turret's plan could spin it at ~22 rad/s, and Y2 theta_1'^2 would ask ~50x the cylinder's limit to hold
    // the barrel, which (measured 2026-12-24 before the cap) was thrown 4.4 rad off its plan, at an inertia
    // the turret's braking was not planned on, and the turret passed its target by 4.9 rad. With the turret's
    // rate held to what the cylinder can hold the barrel against along its path, the barrel stays on its plan
    // (measured: 0.096 rad) and the turret stops at its target (0.026 rad past it); the bounds leave ~3x.
    let mut c = arc_sat_config(true);
    c.controller.um_max_v = 92_200.0;
    c.controller.uc_max_v = 1.53e6;
    c.scenario.theta_hat0_rad = [8.05, -0.04];
    c.scenario.reference1 = turret_config::Reference::Constant { value_rad: -3.93 };
    c.scenario.reference2 = turret_config::Reference::Constant { value_rad: -3.16 };
    c.scenario.road1.enabled = false;
    c.scenario.road2.enabled = false;
    let (run, _) = arc_sat_closed_loop(&c, 8.0);
    // Both errors start positive: past the target is negative.
    assert!(run[0].1[0] > 11.0 && run[0].1[1] > 3.0, "{:?}", run[0].1);
    let past1 = run.iter().map(|(_, e, _)| -e[0]).fold(0.0, f64::max);
    let off_plan2 = run.iter().map(|(_, _, k)| k.x[2].abs()).fold(0.0, f64::max);
    assert!(past1 < 0.1, "the turret passed its target by {past1} rad");
    assert!(off_plan2 < 0.3, "the barrel was {off_plan2} rad off its plan");
    // The cap is what held it: from the first update, the plan's turret rate is bound by the cylinder (the
    // barrel's path takes in its worst angle), far below the back-EMF's bound.
    let costs = crate::NominalModel::from_config(&c.plant).motion_costs();
    let emf = c.controller.um_max_v / costs.turret_v_per_rad_s;
    let spin = ((c.controller.uc_max_v - costs.barrel_gravity_v) / costs.barrel_v_per_turret_rad2_s2).sqrt();
    let mut ctl = SampledController::new(&c).unwrap();
    ctl.update(&turret_physics::Plant::new(&c).sample()).unwrap();
    let v_max = ctl.arc_sat().unwrap().generator_limits()[0].v_max_rad_s;
    assert!((v_max - spin).abs() <= 1e-9 * spin && spin < 0.1 * emf, "{v_max} {spin} {emf} rad/s");
    let (_, e, _) = run.last().unwrap();
    assert!(e[0].abs() < 1e-3 && e[1].abs() < 1e-3, "final {e:?}");
}

#[test]
fn scaled_costs_divide_each_motion_cost_by_its_axis_ratio_and_keep_gravity() {
    let k = crate::NominalModel::from_config(&arc_sat_config(true).plant).motion_costs();
    let s = k.scaled([2.0, 4.0]);
    let want = crate::model::MotionCosts {
        turret_v_per_rad_s2: k.turret_v_per_rad_s2 / 2.0,
        turret_v_per_rad_s: k.turret_v_per_rad_s / 2.0,
        barrel_v_per_rad_s2: k.barrel_v_per_rad_s2 / 4.0,
        barrel_v_per_rad_s: k.barrel_v_per_rad_s / 4.0,
        barrel_v_per_rad2_s2: k.barrel_v_per_rad2_s2 / 4.0,
        barrel_gravity_v: k.barrel_gravity_v,
        barrel_v_per_turret_rad2_s2: k.barrel_v_per_turret_rad2_s2 / 4.0,
    };
    assert_eq!(s, want);
}
