//! The ARC law (69)-(81), its sampled step (forward Euler of (80), the cap, the clamps) against the paper's
//! formulas evaluated in `paper_tests`, and against closed forms.

use crate::common::{close, config, design, instant, instants, measurement, on_surface};
use paper_tests::{Phys, arc, state_space};
use turret_config::{Config, Law};
use turret_law::{ArcLaw, ContinuousArc, LawError, SampledController, flags};

fn sampled(c: &Config, alpha_hat0: f64) -> SampledController {
    let mut c = c.clone();
    c.controller.alpha_hat0 = alpha_hat0;
    SampledController::new(&c).unwrap()
}

#[test]
fn pi_hat_is_79_over_rho_1_to_8_of_69_to_76() {
    let c = config();
    let law = ArcLaw::new(&c).unwrap();
    let p = Phys::of(&c.plant);
    for i in instants() {
        let out = law.eval(&measurement(&i), 0.5, false);
        let want = arc(&p, &design(), &i, 0.5);
        close(out.pi_hat, want.pi_hat, 1e-12, 0.0, "Pi-hat");
        for k in 0..4 {
            close(out.x[k], i.x()[k], 1e-14, 1e-12, "x");
        }
    }
}

/// With Section VI's masses rho_3 = N^2 |th1'| / B12 outweighs rho_2 = D-bar rho_3 by 1/D-bar ~ 1e5, so a wrong
/// rho_2 moves Pi-hat by less than rounding. A light turret, M1 + N^2 J ~ 1, makes D-bar ~ 1 and rho_2 count.
/// The light barrel's inertia m2 R2^2 / 3 + s2 sin(phi) / L stays positive only with the linkage in its working
/// range, 0 < phi < pi, so the instants keep th2 + a0 there.
#[test]
fn pi_hat_is_79_on_a_light_turret_where_rho_2_counts() {
    let mut c = config();
    let pc = &mut c.plant;
    (pc.m1_kg, pc.m2_kg, pc.r1_m, pc.r2_m, pc.j_kg_m2) = (1.0, 1.0, 0.5, 0.5, 1e-3);
    let law = ArcLaw::new(&c).unwrap();
    let p = Phys::of(&c.plant);
    let instants = [
        instant(0.37, [1.2, 0.4], [0.8, -0.6], [0.03, -0.02, 0.09, 0.05, -0.04, 0.07]),
        instant(1.9, [-2.5, -0.3], [-1.7, 2.2], [-0.08, 0.06, -0.03, 0.02, 0.08, -0.09]),
        instant(4.25, [0.1, 1.3], [-0.5, 0.4], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        instant(12.0, [6.0, 2.2], [3.0, -1.1], [0.05, 0.01, -0.07, 0.0, 0.02, 0.03]),
    ];
    for i in instants {
        let ss = state_space(&p, &i);
        assert!(ss.d_bar > 0.5 && ss.d_bar < 2.0, "D-bar = {}", ss.d_bar);
        assert!(ss.b22 > 0.0, "the light barrel's inertia must stay positive: B22 = {}", ss.b22);
        let want = arc(&p, &design(), &i, 0.5);
        // Losing rho_2 moves Pi-hat by share / 2 relative: at least ten times the tolerance.
        let tol = 1e-12;
        let share = want.rho[1].powi(2) / want.pi_hat.powi(2);
        assert!(share / 2.0 > 10.0 * tol, "rho_2 is {share:e} of Pi-hat^2: the test would not see it");
        let out = law.eval(&measurement(&i), 0.5, false);
        close(out.pi_hat, want.pi_hat, tol, 0.0, "Pi-hat (79), light turret");
    }
}

#[test]
fn adaptive_law_is_80_with_its_leakage_term() {
    let c = config();
    let law = ArcLaw::new(&c).unwrap();
    let p = Phys::of(&c.plant);
    for i in instants() {
        for alpha in [0.0, 0.02, 3.0, 250.0] {
            let got = law.eval(&measurement(&i), alpha, true).alpha_hat_dot;
            let want = arc(&p, &design(), &i, alpha);
            // Both terms of (80) at their own scale: the leakage -k2 alpha must be there in full.
            let scale = (design().k1 * want.pi_hat * want.grad_v_b[0].hypot(want.grad_v_b[1])).max(design().k2 * alpha);
            close(got, want.alpha_hat_dot, 1e-12, scale, "alpha-hat'");
        }
    }
}

#[test]
fn paper_law_is_81_plus_varpi() {
    let c = config();
    let law = ArcLaw::new(&c).unwrap();
    let p = Phys::of(&c.plant);
    for i in instants() {
        for alpha in [0.0, 1e-3, 0.7] {
            let out = law.eval(&measurement(&i), alpha, false);
            let want = arc(&p, &design(), &i, alpha);
            for k in 0..2 {
                let expect = want.u[k] + want.varpi[k];
                close(out.u_v[k], expect, 1e-12, want.u[k].abs() + want.varpi[k].abs(), "u1 = u + varpi");
            }
            assert_eq!(out.flags, 0, "the paper's law is neither capped nor saturated");
        }
    }
}

#[test]
fn continuous_arc_gives_81_and_80_at_one_instant() {
    let mut c = config();
    c.controller.law = Law::ArcPaper;
    let law = ContinuousArc::new(&c).unwrap();
    let p = Phys::of(&c.plant);
    for i in instants() {
        let (cmd, alpha_dot) = law.eval(&measurement(&i), 0.3).unwrap();
        let want = arc(&p, &design(), &i, 0.3);
        close(alpha_dot, want.alpha_hat_dot, 1e-12, 1e-9, "alpha-hat'");
        for k in 0..2 {
            close(cmd.u_v[k], want.u[k] + want.varpi[k], 1e-12, want.u[k].abs() + want.varpi[k].abs(), "u1");
        }
        assert_eq!(cmd.alpha_hat, 0.3);
        assert_eq!(cmd.theta_hat_rad, [i.th[0] + i.thb[0], i.th[1] + i.thb[1]]);
    }
}

#[test]
fn on_the_sliding_surface_the_adaptive_input_vanishes_and_alpha_hat_decays_by_one_minus_k2_t() {
    let c = config();
    let d = design();
    let p = Phys::of(&c.plant);
    let period = c.rt.period_s();
    for i in instants() {
        let i = on_surface(&d, &i);
        let want = arc(&p, &d, &i, 1.0);
        assert!(want.grad_v_b[0].abs() < 1e-12 && want.grad_v_b[1].abs() < 1e-12);
        // The paper's uncapped gain (~1e10 V per unit s) turns the rounding left in s ~ 1e-15 into volts: its
        // command is checked on the surface only for the capped law, its adaptive law for both.
        for (law, alpha0) in [(Law::Arc, 40.0), (Law::ArcPaper, 0.05)] {
            let mut c = c.clone();
            c.controller.law = law;
            let mut ctl = sampled(&c, alpha0);
            let m = measurement(&i);
            for k in 0..1000 {
                let cmd = ctl.update(&m).unwrap();
                // No robust term: the command is varpi (40), (47) alone, whatever alpha-hat is.
                if law == Law::Arc {
                    for axis in 0..2 {
                        close(cmd.u_v[axis], want.varpi[axis], 1e-9, 1e-6, "u1 on the surface");
                    }
                }
                let expect = alpha0 * (1.0 - d.k2 * period).powi(k + 1);
                // Rounding leaves |s| ~ 1e-14, whose adaptive input is ~1e-12 of the leakage per period.
                close(ctl.alpha_hat(), expect, 1e-8, 0.0, "alpha-hat on the surface");
            }
        }
    }
}

/// At the origin of the surface (both axes exactly on their moving references) s = 0 with no rounding: the
/// command is exactly zero and every period multiplies alpha-hat by (1 - k2 T), to the last bit or two.
#[test]
fn on_the_references_the_command_is_zero_and_alpha_hat_decays_by_exactly_one_minus_k2_t() {
    let c = config();
    let k2_t = design().k2 * c.rt.period_s();
    for i in instants() {
        let i = on_reference(&on_reference(&i, 0), 1);
        for law in [Law::Arc, Law::ArcPaper] {
            let mut c = c.clone();
            c.controller.law = law;
            let mut ctl = sampled(&c, 40.0);
            let m = measurement(&i);
            for _ in 0..200 {
                let before = ctl.alpha_hat();
                let cmd = ctl.update(&m).unwrap();
                assert_eq!(cmd.u_v, [0.0, 0.0]);
                close(ctl.alpha_hat(), before * (1.0 - k2_t), 4e-16, 0.0, "alpha-hat(k+1) / alpha-hat(k)");
            }
        }
    }
}

#[test]
fn sampled_step_is_forward_euler_of_80_and_reports_the_alpha_hat_it_used() {
    let c = config();
    let p = Phys::of(&c.plant);
    let period = c.rt.period_s();
    for i in instants() {
        for alpha in [0.0, 0.01, 5.0] {
            let mut ctl = sampled(&c, alpha);
            let cmd = ctl.update(&measurement(&i)).unwrap();
            let want = arc(&p, &design(), &i, alpha);
            assert_eq!(cmd.alpha_hat, alpha);
            let next = alpha + period * want.alpha_hat_dot;
            close(ctl.alpha_hat(), next, 1e-12, 0.0, "alpha-hat(k+1)");
            // x as the controller forms it: theta-hat minus the reference, the same sums, so bit-equal.
            assert_eq!(cmd.x, i.x());
            assert_eq!(cmd.theta_hat_rad, [i.th[0] + i.thb[0], i.th[1] + i.thb[1]]);
        }
    }
}

/// The cap: K_i = min(2 gamma B_i2 Pi^2, lambda_cap / B_i2), so that B_i2 (u_i - varpi_i) = -lambda_cap s_i.
#[test]
fn capped_gain_closes_each_axis_at_lambda_cap() {
    let c = config();
    let d = design();
    let p = Phys::of(&c.plant);
    let lambda = c.controller.lambda_cap_per_s;
    for i in instants() {
        let mut ctl = sampled(&c, 50.0);
        let cmd = ctl.update(&measurement(&i)).unwrap();
        let ss = state_space(&p, &i);
        let want = arc(&p, &d, &i, 50.0);
        let x = i.x();
        for (axis, b) in [(0, ss.b12), (1, ss.b22)] {
            let pi = d.p(axis);
            let s = pi[1][0] * x[2 * axis] + pi[1][1] * x[2 * axis + 1];
            let robust = cmd.u_v[axis] - want.varpi[axis];
            close(b * robust, -lambda * s, 1e-9, 1e-9, "B_i2 (u_i - varpi_i)");
        }
        assert_ne!(cmd.flags & flags::GAIN_CAPPED, 0);
    }
}

#[test]
fn below_the_cap_the_sampled_law_is_the_papers() {
    let c = config();
    let p = Phys::of(&c.plant);
    let d = design();
    for i in instants() {
        // A tenth of the alpha-hat at which the turret's gain 2 gamma B12 Pi^2 reaches lambda / B12.
        let ss = state_space(&p, &i);
        let pi_hat = arc(&p, &d, &i, 0.0).pi_hat;
        let alpha = 0.1 * (c.controller.lambda_cap_per_s / (2.0 * d.gamma * ss.b12 * ss.b12)).sqrt() / pi_hat;
        let mut ctl = sampled(&c, alpha);
        let cmd = ctl.update(&measurement(&i)).unwrap();
        let want = arc(&p, &design(), &i, alpha);
        for k in 0..2 {
            close(cmd.u_v[k], want.u[k] + want.varpi[k], 1e-12, want.u[k].abs() + want.varpi[k].abs(), "u1");
        }
        assert_eq!(cmd.flags & flags::GAIN_CAPPED, 0);
    }
}

/// B22 << B12, so the barrel's paper gain 2 gamma B22 Pi^2 reaches its cap lambda / B22 at a much larger Pi
/// than the turret's: between the two thresholds only the turret is capped.
#[test]
fn the_cap_applies_per_axis() {
    let c = config();
    let d = design();
    let p = Phys::of(&c.plant);
    let lambda = c.controller.lambda_cap_per_s;
    let i = instants()[1];
    let ss = state_space(&p, &i);
    let pi_hat = arc(&p, &d, &i, 0.0).pi_hat;
    // 2 gamma B^2 Pi^2 = lambda at the threshold of each axis.
    let threshold = |b: f64| (lambda / (2.0 * d.gamma * b * b)).sqrt() / pi_hat;
    let (t1, t2) = (threshold(ss.b12), threshold(ss.b22));
    assert!(t1 < t2 / 10.0);
    let alpha = (t1 * t2).sqrt();
    let cmd = sampled(&c, alpha).update(&measurement(&i)).unwrap();
    let want = arc(&p, &d, &i, alpha);
    let x = i.x();
    let p1 = d.p(0);
    let s1 = p1[1][0] * x[0] + p1[1][1] * x[1];
    close(ss.b12 * (cmd.u_v[0] - want.varpi[0]), -lambda * s1, 1e-9, 1e-9, "turret capped");
    close(cmd.u_v[1], want.u[1] + want.varpi[1], 1e-12, want.u[1].abs() + want.varpi[1].abs(), "barrel uncapped");
    assert_ne!(cmd.flags & flags::GAIN_CAPPED, 0);
}

#[test]
fn saturation_clips_each_axis_to_its_own_limit_and_leaves_the_other() {
    let mut c = config();
    c.controller.saturate = true;
    let i = instants()[1];
    // Unsaturated capped command, then limits just below / above each component.
    let free = sampled(&config(), 50.0).update(&measurement(&i)).unwrap().u_v;
    for (um_max, uc_max, clipped) in [
        (free[0].abs() / 2.0, free[1].abs() * 2.0, [true, false]),
        (free[0].abs() * 2.0, free[1].abs() / 2.0, [false, true]),
        (free[0].abs() / 3.0, free[1].abs() / 3.0, [true, true]),
        (free[0].abs() * 3.0, free[1].abs() * 3.0, [false, false]),
    ] {
        c.controller.um_max_v = um_max;
        c.controller.uc_max_v = uc_max;
        let cmd = sampled(&c, 50.0).update(&measurement(&i)).unwrap();
        for (k, limit) in [(0, um_max), (1, uc_max)] {
            let want = if clipped[k] { limit * free[k].signum() } else { free[k] };
            assert_eq!(cmd.u_v[k], want, "axis {k}, limits {um_max} {uc_max}");
        }
        assert_eq!(cmd.flags & flags::SATURATED != 0, clipped[0] || clipped[1]);
        // GAIN_CAPPED survives saturation (both axes are capped at alpha = 50).
        assert_ne!(cmd.flags & flags::GAIN_CAPPED, 0);
    }
}

#[test]
fn gain_capped_flag_is_set_when_both_axes_are_capped() {
    let c = config();
    for i in instants() {
        let out = ArcLaw::new(&c).unwrap().eval(&measurement(&i), 1e4, true);
        assert_eq!(out.flags, flags::GAIN_CAPPED);
    }
}

#[test]
fn alpha_hat_is_clamped_at_its_bound_and_the_clamp_is_flagged() {
    let mut c = config();
    let p = Phys::of(&c.plant);
    let period = c.rt.period_s();
    let i = instants()[2];
    let want = arc(&p, &design(), &i, 1.0);
    let next = 1.0 + period * want.alpha_hat_dot;
    assert!(next > 1.0);
    // Bound between alpha(k) and the Euler step: clamped to it and flagged.
    c.controller.alpha_hat_max = (1.0 + next) / 2.0;
    let mut ctl = sampled(&c, 1.0);
    let cmd = ctl.update(&measurement(&i)).unwrap();
    assert_eq!(ctl.alpha_hat(), (1.0 + next) / 2.0);
    assert_ne!(cmd.flags & flags::ALPHA_CLAMPED, 0);
    // Bound above the step: not clamped, not flagged.
    c.controller.alpha_hat_max = next * 1.0001;
    let mut ctl = sampled(&c, 1.0);
    let cmd = ctl.update(&measurement(&i)).unwrap();
    close(ctl.alpha_hat(), next, 1e-13, 0.0, "unclamped");
    assert_eq!(cmd.flags & flags::ALPHA_CLAMPED, 0);
}

#[test]
fn euler_undershoot_below_zero_is_clamped_to_zero() {
    // k2 T > 1: on the sliding surface the Euler step alpha (1 - k2 T) would go negative.
    let mut c = config();
    c.controller.k2 = 1500.0;
    let mut d = design();
    d.k2 = 1500.0;
    let i = on_surface(&d, &instants()[1]);
    let mut ctl = sampled(&c, 2.0);
    let cmd = ctl.update(&measurement(&i)).unwrap();
    assert_eq!(ctl.alpha_hat(), 0.0);
    assert_eq!(cmd.flags & flags::ALPHA_CLAMPED, 0, "the zero floor is not the alpha_hat_max bound");
}

#[test]
fn a_non_finite_voltage_or_alpha_hat_is_withheld_and_changes_nothing() {
    let mut c = config();
    c.controller.law = Law::ArcPaper;
    let off = instants()[1];
    // Half on the reference: x1 = 0 exactly, so s1 = 0 exactly; axis 2 not.
    let half = on_reference(&off, 0);
    // alpha-hat so large that Pi^2 overflows: the paper's gain is infinite.
    let huge = 1e200;
    for (saturate, i) in [(false, off), (false, half), (true, half)] {
        c.controller.saturate = saturate;
        let mut ctl = sampled(&c, huge);
        assert_eq!(ctl.update(&measurement(&i)), Err(LawError::NonFiniteCommand), "saturate {saturate}");
        assert_eq!(ctl.alpha_hat(), huge);
    }
    // Axis 2 on its surface, axis 1 not, saturated: u_m = -inf clipped to finite, u_c = 0 * inf = NaN.
    let other = on_reference(&off, 1);
    c.controller.saturate = true;
    let mut ctl = sampled(&c, huge);
    assert_eq!(ctl.update(&measurement(&other)), Err(LawError::NonFiniteCommand));
    // Saturated finite voltages but an infinite alpha-hat: its Euler step is inf - inf = NaN.
    let mut ctl = sampled(&c, f64::INFINITY);
    assert_eq!(ctl.update(&measurement(&off)), Err(LawError::NonFiniteCommand));
    // The continuous law withholds the same.
    let law = ContinuousArc::new(&c).unwrap();
    assert_eq!(law.eval(&measurement(&other), huge), Err(LawError::NonFiniteCommand));
    assert_eq!(law.eval(&measurement(&half), huge), Err(LawError::NonFiniteCommand));
    assert_eq!(law.eval(&measurement(&off), f64::INFINITY), Err(LawError::NonFiniteCommand));
}

/// Axis `axis` of `i` exactly on its reference (no road on it, joint = reference, the same floating-point
/// sums as the references of the configuration): x_i1 = x_i2 = 0 exactly.
fn on_reference(i: &paper_tests::Instant, axis: usize) -> paper_tests::Instant {
    let mut j = *i;
    let (thd, thd_dot, _) = crate::common::reference(axis, i.t);
    (j.thb[axis], j.thb_dot[axis], j.th[axis], j.th_dot[axis]) = (0.0, 0.0, thd, thd_dot);
    assert_eq!((j.x()[2 * axis], j.x()[2 * axis + 1]), (0.0, 0.0));
    j
}

/// A pure gravity case in closed form: both joints at rest, no road, constant references, the turret on its
/// reference, the barrel off by e2. Then rho_1..rho_3, rho_6 vanish and
/// Pi-hat^2 = 1/(kt N)^2 + ((M1 + N^2 J)/(kt N))^2 + 1/s1^2 + (m2 g R2 cos th2 / (2 s1))^2,
/// the barrel's drift is gravity alone, and alpha-hat' = k1/2 Pi-hat 2 B22 |p21 e2| - k2 alpha-hat.
#[test]
fn pure_gravity_case_has_the_closed_form_pi_hat_and_adaptive_rate() {
    let mut c = Config::default();
    c.scenario.road1 = turret_config::Sinusoid::off();
    c.scenario.road2 = turret_config::Sinusoid::off();
    let law = ArcLaw::new(&c).unwrap();
    let p = Phys::section_vi();
    for th2 in [0.3, 1.2, 2.0, -0.7] {
        let m = turret_law::Measurement { t_s: 0.5, theta_rad: [5.0, th2], ..Default::default() };
        let e2 = th2 - 5.0;
        let out = law.eval(&m, 2.0, false);
        let (kt_n, m1j) = (p.kt * p.n, p.m1_of(th2) + p.n * p.n * p.j);
        let s1 = p.s1();
        let gravity = p.m2 * p.g * p.r2 * th2.cos() / (2.0 * s1);
        let pi_hat = (1.0 / kt_n.powi(2) + (m1j / kt_n).powi(2) + 1.0 / s1.powi(2) + gravity.powi(2)).sqrt();
        close(out.pi_hat, pi_hat, 1e-12, 0.0, "Pi-hat at rest");
        let l = p.l_squared(th2).sqrt();
        let b22 = s1 / (p.m2 * p.r2 * p.r2 / 3.0 + p.s2() * (th2 + p.a0).sin() / l);
        // Section VI's P = [3 1; 1 1]: p21 = 1.
        let alpha_dot = 0.01 / 2.0 * pi_hat * 2.0 * b22 * e2.abs() - 1.0 * 2.0;
        close(out.alpha_hat_dot, alpha_dot, 1e-12, 0.0, "alpha-hat' at rest");
        // The barrel's nominal acceleration with zero input is gravity over the inertia of (21).
        let terms = law.model().terms(&m, &[Default::default(), Default::default()]);
        let inertia = p.m2 * p.r2 * p.r2 / 3.0 + p.s2() * (th2 + p.a0).sin() / l;
        close(terms.drift22, -p.m2 * p.g * p.r2 * th2.cos() / 2.0 / inertia, 1e-12, 0.0, "gravity");
        assert_eq!(terms.drift12, 0.0);
    }
}

#[test]
fn every_measured_value_is_checked_for_nan_and_limits_are_inclusive() {
    let c = config();
    let i = instants()[1];
    let good = measurement(&i);
    let fields: [fn(&mut turret_law::Measurement) -> &mut f64; 11] = [
        |m| &mut m.t_s,
        |m| &mut m.theta_rad[0],
        |m| &mut m.theta_rad[1],
        |m| &mut m.theta_dot_rad_s[0],
        |m| &mut m.theta_dot_rad_s[1],
        |m| &mut m.theta_bar_rad[0],
        |m| &mut m.theta_bar_rad[1],
        |m| &mut m.theta_bar_dot_rad_s[0],
        |m| &mut m.theta_bar_dot_rad_s[1],
        |m| &mut m.theta_bar_ddot_rad_s2[0],
        |m| &mut m.theta_bar_ddot_rad_s2[1],
    ];
    for (n, field) in fields.iter().enumerate() {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut m = good;
            *field(&mut m) = bad;
            assert_eq!(turret_law::check_measurement(&m, 1e3, 1e3), Err(LawError::NonFiniteMeasurement), "field {n}");
        }
    }
    // "Beyond" the limit is rejected; exactly at it is accepted, on every axis and with either sign, for the
    // joints' angles and rates and for the road's, held to the same limits.
    let (max_angle, max_rate) = (c.controller.max_abs_angle_rad, c.controller.max_abs_rate_rad_s);
    type Field = fn(&mut turret_law::Measurement) -> &mut [f64; 2];
    let limited: [(Field, f64, LawError); 4] = [
        (|m| &mut m.theta_rad, max_angle, LawError::AngleOutOfRange),
        (|m| &mut m.theta_dot_rad_s, max_rate, LawError::RateOutOfRange),
        (|m| &mut m.theta_bar_rad, max_angle, LawError::AngleOutOfRange),
        (|m| &mut m.theta_bar_dot_rad_s, max_rate, LawError::RateOutOfRange),
    ];
    for (n, (field, limit, error)) in limited.iter().enumerate() {
        for axis in 0..2 {
            for sign in [1.0, -1.0] {
                let mut m = good;
                field(&mut m)[axis] = sign * limit;
                assert_eq!(turret_law::check_measurement(&m, max_angle, max_rate), Ok(()), "field {n}");
                field(&mut m)[axis] = sign * limit * (1.0 + f64::EPSILON);
                assert_eq!(turret_law::check_measurement(&m, max_angle, max_rate), Err(*error), "field {n}");
            }
        }
    }
    // The controller applies its configured limits before the law.
    let mut far = good;
    far.theta_rad[1] = -max_angle * 1.5;
    let mut ctl = sampled(&c, 0.5);
    assert_eq!(ctl.update(&far), Err(LawError::AngleOutOfRange));
    let mut fast = good;
    fast.theta_dot_rad_s[0] = max_rate * 1.5;
    assert_eq!(ctl.update(&fast), Err(LawError::RateOutOfRange));
    assert_eq!(ctl.alpha_hat(), 0.5);
}

#[test]
fn an_alpha_hat_step_landing_exactly_on_its_bound_is_not_a_clamp() {
    let mut c = config();
    let i = instants()[2];
    let mut free = sampled(&c, 1.0);
    free.update(&measurement(&i)).unwrap();
    // The same computation again, with the bound set to exactly its result.
    c.controller.alpha_hat_max = free.alpha_hat();
    let mut ctl = sampled(&c, 1.0);
    let cmd = ctl.update(&measurement(&i)).unwrap();
    assert_eq!(ctl.alpha_hat(), free.alpha_hat());
    assert_eq!(cmd.flags & flags::ALPHA_CLAMPED, 0);
}

#[test]
fn a_voltage_exactly_at_its_limit_is_not_saturated_and_both_signs_are_clipped() {
    let mut c = config();
    c.controller.saturate = true;
    for i in instants() {
        let free = sampled(&config(), 50.0).update(&measurement(&i)).unwrap().u_v;
        (c.controller.um_max_v, c.controller.uc_max_v) = (free[0].abs(), free[1].abs());
        let cmd = sampled(&c, 50.0).update(&measurement(&i)).unwrap();
        assert_eq!(cmd.u_v, free);
        assert_eq!(cmd.flags & flags::SATURATED, 0);
        (c.controller.um_max_v, c.controller.uc_max_v) = (free[0].abs() / 2.0, free[1].abs() / 2.0);
        let cmd = sampled(&c, 50.0).update(&measurement(&i)).unwrap();
        assert_eq!(cmd.u_v, [free[0] / 2.0, free[1] / 2.0]);
    }
    // The chosen instants drive both axes both ways.
    let signs: Vec<[bool; 2]> = instants()
        .iter()
        .map(|i| sampled(&config(), 50.0).update(&measurement(i)).unwrap().u_v.map(|u| u > 0.0))
        .collect();
    for axis in 0..2 {
        assert!(signs.iter().any(|s| s[axis]) && signs.iter().any(|s| !s[axis]), "{signs:?}");
    }
}

#[test]
fn the_safe_command_is_zero_volts() {
    assert_eq!(turret_law::safe_command(), [0.0, 0.0]);
}

#[test]
fn errors_name_what_was_wrong() {
    for (e, key) in [
        (LawError::NonFiniteMeasurement, "NaN"),
        (LawError::AngleOutOfRange, "controller.max_abs_angle_rad"),
        (LawError::RateOutOfRange, "controller.max_abs_rate_rad_s"),
        (LawError::NonFiniteCommand, "non-finite command"),
    ] {
        assert!(e.to_string().contains(key), "{e}");
    }
    use turret_law::DesignError;
    for (e, key) in [
        (DesignError::NotHurwitz { axis: 2 }, "axis 2"),
        (DesignError::Lyapunov { axis: 1 }, "axis 1"),
        (DesignError::Riccati, "Riccati"),
    ] {
        assert!(e.to_string().contains(key), "{e}");
    }
}

#[test]
fn the_design_is_the_configured_one() {
    let mut c = config();
    let d = design();
    let law = ArcLaw::new(&c).unwrap();
    for (axis, p) in law.lyapunov_p().iter().enumerate() {
        let want = d.p(axis);
        for (r, cl) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            close(p[(r, cl)], want[r][cl], 1e-13, 0.0, "P_i");
        }
    }
    assert_eq!(ContinuousArc::new(&c).unwrap().law().lyapunov_p(), law.lyapunov_p());
    for law in [Law::Arc, Law::ArcPaper, Law::Lqr] {
        c.controller.law = law;
        c.rt.period_ns = 2_000_000;
        let ctl = SampledController::new(&c).unwrap();
        assert_eq!((ctl.law(), ctl.period_s()), (law, 2e-3));
    }
}

/// Conditional integration (`alpha_hat_under_saturation = "freeze"`): on a clipped cycle alpha-hat' is
/// min((80), 0), so alpha-hat may decay by its leakage but not grow; unclipped cycles and the paper's
/// setting keep (80).
#[test]
fn frozen_alpha_hat_under_saturation_may_decay_but_not_grow() {
    use turret_config::AlphaHatUnderSaturation;
    let p = Phys::of(&config().plant);
    let period = config().rt.period_s();
    let i = instants()[1];
    let mut signs = vec![];
    for alpha in [1e-3, 50.0, 1e4] {
        let want = arc(&p, &design(), &i, alpha);
        signs.push(want.alpha_hat_dot > 0.0);
        let free = alpha + period * want.alpha_hat_dot;
        for (mode, limit, clipped) in [
            (AlphaHatUnderSaturation::Freeze, 1e-3, true),
            (AlphaHatUnderSaturation::Freeze, 1e30, false),
            (AlphaHatUnderSaturation::Paper, 1e-3, true),
        ] {
            let mut c = config();
            c.controller.saturate = true;
            (c.controller.um_max_v, c.controller.uc_max_v) = (limit, limit);
            c.controller.alpha_hat_under_saturation = mode;
            c.controller.alpha_hat_max = 1e9;
            let mut ctl = sampled(&c, alpha);
            let cmd = ctl.update(&measurement(&i)).unwrap();
            assert_eq!(cmd.flags & flags::SATURATED != 0, clipped);
            let expect = if mode == AlphaHatUnderSaturation::Freeze && clipped { free.min(alpha) } else { free };
            close(ctl.alpha_hat(), expect, 1e-12, 0.0, "alpha-hat(k+1)");
        }
    }
    // Both branches of min(): the adaptive input wins at small alpha-hat, the leakage at large.
    assert_eq!(signs, [true, true, false]);
}

/// A block of live values (`turret set`) as the RT loop applies it: all of `bits`, with the values of `after`.
fn live(after: &Config, bits: u32) -> turret_config::LiveParams {
    let mut p = turret_config::LiveParams::of_changes(after, &[]);
    p.mask = bits;
    p
}

/// Live gamma, k1, k2: the next command is (81) + varpi and the next alpha-hat the Euler step of (80), evaluated
/// with the new values; alpha-hat is kept. (A live reference is blended in from where the running one stands,
/// within the envelope's rate and acceleration, rather than stepped: the law crate's retarget tests cover it.)
#[test]
fn live_gains_give_81_and_80_with_the_new_values() {
    use turret_config::live_bits as bit;
    let mut c = config();
    c.controller.law = Law::ArcPaper;
    let p = Phys::of(&c.plant);
    let period = c.rt.period_s();
    let mut after = c.clone();
    (after.controller.gamma, after.controller.k1, after.controller.k2) = (30.0, 0.11, 2.2);
    let d = paper_tests::Design { gamma: 30.0, k1: 0.11, k2: 2.2, ..design() };
    for i in instants() {
        let mut ctl = sampled(&c, 0.5);
        ctl.apply(&live(&after, bit::GAMMA | bit::K1 | bit::K2));
        let cmd = ctl.update(&measurement(&i)).unwrap();
        let want = arc(&p, &d, &i, 0.5);
        for k in 0..2 {
            let expect = want.u[k] + want.varpi[k];
            close(cmd.u_v[k], expect, 1e-12, want.u[k].abs() + want.varpi[k].abs(), "u1 with the live values");
        }
        assert_eq!(cmd.alpha_hat, 0.5, "alpha-hat is kept across the change");
        close(ctl.alpha_hat(), 0.5 + period * want.alpha_hat_dot, 1e-12, 0.0, "alpha-hat(k+1) with the live k1, k2");
    }
}

/// Live cap, saturation, alpha-hat bound and measurement limits take effect at the next update: the capped axis
/// closes at the new lambda_cap (B_i2 (u_i - varpi_i) = -lambda_cap s_i), the voltage is clipped at the new
/// limits, alpha-hat stops at the new bound, and a measurement beyond the new limits is refused.
#[test]
fn live_cap_saturation_and_bounds_take_effect_at_the_next_update() {
    use turret_config::live_bits as bit;
    let c = config();
    let d = design();
    let p = Phys::of(&c.plant);
    let i = instants()[1];
    let (ss, want, x) = (state_space(&p, &i), arc(&p, &d, &i, 50.0), i.x());
    let lambda = c.controller.lambda_cap_per_s / 4.0;
    let mut after = c.clone();
    after.controller.lambda_cap_per_s = lambda;
    let mut ctl = sampled(&c, 50.0);
    ctl.apply(&live(&after, bit::LAMBDA_CAP));
    let cmd = ctl.update(&measurement(&i)).unwrap();
    for (axis, b) in [(0, ss.b12), (1, ss.b22)] {
        let pi = d.p(axis);
        let s = pi[1][0] * x[2 * axis] + pi[1][1] * x[2 * axis + 1];
        close(b * (cmd.u_v[axis] - want.varpi[axis]), -lambda * s, 1e-9, 1e-9, "B_i2 (u_i - varpi_i), live cap");
    }
    // Saturation switched on live, at a third of each capped voltage.
    let free = cmd.u_v;
    (after.controller.saturate, after.controller.um_max_v, after.controller.uc_max_v) =
        (true, free[0].abs() / 3.0, free[1].abs() / 3.0);
    let mut ctl = sampled(&c, 50.0);
    ctl.apply(&live(&after, bit::LAMBDA_CAP | bit::SATURATION));
    let cmd = ctl.update(&measurement(&i)).unwrap();
    assert_eq!(cmd.u_v, [free[0].signum() * free[0].abs() / 3.0, free[1].signum() * free[1].abs() / 3.0]);
    assert_ne!(cmd.flags & flags::SATURATED, 0);
    // A bound lowered below alpha-hat clamps it at the boundary: this cycle's command already uses the bound.
    after.controller.alpha_hat_max = 10.0;
    let mut ctl = sampled(&c, 50.0);
    ctl.apply(&live(&after, bit::ALPHA_HAT_MAX));
    assert_eq!(ctl.alpha_hat(), 10.0);
    let cmd = ctl.update(&measurement(&i)).unwrap();
    assert_eq!(cmd.alpha_hat, 10.0);
    assert!(ctl.alpha_hat() <= 10.0);
    assert_eq!(cmd.flags & flags::ALPHA_CLAMPED != 0, ctl.alpha_hat() == 10.0, "flagged when it stops at the bound");
    // Limits below this measurement's |theta| = 2.5 rad and |theta'| = 2.2 rad/s (instants()[2]).
    let m = measurement(&instants()[2]);
    assert!(sampled(&c, 1.0).update(&m).is_ok());
    after.controller.max_abs_angle_rad = 2.4;
    let mut ctl = sampled(&c, 1.0);
    ctl.apply(&live(&after, bit::MAX_ABS_ANGLE));
    assert_eq!(ctl.update(&m), Err(LawError::AngleOutOfRange));
    after.controller.max_abs_angle_rad = c.controller.max_abs_angle_rad;
    after.controller.max_abs_rate_rad_s = 2.1;
    let mut ctl = sampled(&c, 1.0);
    ctl.apply(&live(&after, bit::MAX_ABS_RATE));
    assert_eq!(ctl.update(&m), Err(LawError::RateOutOfRange));
}
