//! One update of [`ArcSatLaw::step`] written out term by term from docs/arc-sat.md and compared with the law's
//! result to 1e-12: the exact values that the closed-loop tests cannot see, because the feedback absorbs a
//! small wrong term (the next reference's time, the prediction's acceleration, the surface's braking
//! acceleration, the feedback's share of the budget, alpha-hat's rate). The states are set by hand so that
//! every branch is taken: a sine target (the reference depends on time), a road, errors beyond the surface's
//! linear zone, the feedback clipped on both sides with the compensation of either sign.

use super::*;
use turret_config::{Law, Reference};

/// What one update gives, and which branches it took.
#[derive(Debug)]
struct Expected {
    u_v: [f64; 2],
    alpha_hat_next: f64,
    theta_hat: [f64; 2],
    s_delta: [f64; 2],
    kappa: [f64; 2],
    gain_est: [GainEstimator; 2],
    pending: Prediction,
    reference: [ReferenceSample; 2],
    next_ref: [ReferenceSample; 2],
    /// Per axis: the error beyond phi's linear zone; the feedback clipped at its upper / lower bound with the
    /// compensation's sign.
    beyond_linear: [bool; 2],
    clipped: [Option<(bool, f64)>; 2],
    /// Per axis: the road afforded from what the plan leaves idle (true) or at the floor road_share_frac.
    road_idle: [bool; 2],
}

/// The update of docs/arc-sat.md, written out (not calling the law's own arithmetic; the nominal model and the
/// generator are their own tested units).
fn written_out(law: &ArcSatLaw, m: &Measurement, alpha: f64) -> Expected {
    let t = law.period_s;
    let limit = law.saturation_v.expect("a law with limits");
    let th: [f64; 2] = std::array::from_fn(|i| m.theta_rad[i] + m.theta_bar_rad[i]);
    let thd: [f64; 2] = std::array::from_fn(|i| m.theta_dot_rad_s[i] + m.theta_bar_dot_rad_s[i]);
    let start = [(th[0], thd[0]), (th[1], thd[1])];
    // r_k was planned by the last update (by the first, from where the plant is); the turret's bound is then
    // planned along the barrel's path from where r_k has it, and r_k+1 is the plan one period on, at t_k + T.
    // The last update's prediction against this state: one sample per axis when one period has passed.
    let mut planner = *law;
    if let Some(p) = law.pending.filter(|p| ((m.t_s - p.t_s) / t).round() == 1.0) {
        for i in 0..2 {
            planner.gain_est[i].sample((thd[i] - p.rate_rad_s[i]) / t - p.accel_rad_s2[i], p.phi[i]);
        }
    }
    let gain_est = planner.gain_est;
    let ratio = [gain_est[0].plan_ratio(), gain_est[1].plan_ratio()];
    let mut r_now = match law.next_ref {
        Some(r) => r,
        None => {
            planner.generator.start_at(m.t_s, start);
            planner.replan_path(start[1].0, m.theta_bar_rad[1], m.theta_rad[1], planner.plan_costs());
            planner.generator.step(m.t_s, start)
        }
    };
    planner.replan_path(r_now[1].theta_d_rad, m.theta_bar_rad[1], m.theta_rad[1], planner.plan_costs());
    let mut r_next = planner.generator.step(m.t_s + t, start);
    let next_ref = r_next;

    // The road share: kappa moves towards what the limit affords of the road's cost, and the reference rides
    // (1 - kappa) of the road. Affordable: the compensation's share, (1 - feedback_reserve_frac) x limit, less
    // the plan's motion now at the same costs (and the barrel's gravity at worst), at least road_share_frac x
    // limit.
    // The road's cost is the plan's: the model's per unit of motion over the learned gain.
    let cost = [
        (law.costs.turret_v_per_rad_s2 / ratio[0], law.costs.turret_v_per_rad_s / ratio[0]),
        (law.costs.barrel_v_per_rad_s2 / ratio[1], law.costs.barrel_v_per_rad_s / ratio[1]),
    ];
    let mut kappa = [0.0; 2];
    let mut road_idle = [false; 2];
    for i in 0..2 {
        let need = m.theta_bar_ddot_rad_s2[i].abs() * cost[i].0 + m.theta_bar_dot_rad_s[i].abs() * cost[i].1;
        let held = need.max(law.road_need_v[i] * (-t / ROAD_MEMORY_S).exp());
        let motion = r_now[i].theta_d_ddot_rad_s2.abs() * cost[i].0 + r_now[i].theta_d_dot_rad_s.abs() * cost[i].1;
        let gravity = if i == 1 { law.costs.barrel_gravity_v } else { 0.0 };
        let left = (1.0 - law.feedback_reserve_frac) * limit[i] - motion - gravity;
        road_idle[i] = left > law.road_share_frac * limit[i];
        let afford = if road_idle[i] { left } else { law.road_share_frac * limit[i] };
        let target = (afford / held).min(1.0);
        kappa[i] = law.kappa[i] + t / ROAD_KAPPA_S * (target - law.kappa[i]);
        for r in [&mut r_now, &mut r_next] {
            r[i].theta_d_rad += (1.0 - kappa[i]) * m.theta_bar_rad[i];
            r[i].theta_d_dot_rad_s += (1.0 - kappa[i]) * m.theta_bar_dot_rad_s[i];
            r[i].theta_d_ddot_rad_s2 += (1.0 - kappa[i]) * m.theta_bar_ddot_rad_s2[i];
        }
    }

    let now = law.model.terms(m, &r_now);
    let b = [now.b12, now.b22];
    let drift = [now.drift12, now.drift22];
    let mut desired = *m;
    for i in 0..2 {
        desired.theta_rad[i] = r_next[i].theta_d_rad - m.theta_bar_rad[i];
        desired.theta_dot_rad_s[i] = r_next[i].theta_d_dot_rad_s - m.theta_bar_dot_rad_s[i];
    }
    let des = law.model.terms(&desired, &r_next);
    let des_drift = [des.drift12, des.drift22];
    let des_b = [des.b12, des.b22];

    let mut e = Expected {
        u_v: [0.0; 2],
        alpha_hat_next: 0.0,
        theta_hat: [0.0; 2],
        s_delta: [0.0; 2],
        kappa,
        gain_est,
        // The prediction the next state checks: base-space rates, the nominal acceleration under the held
        // command (the drift is relative to r_k's acceleration), and the regressor.
        pending: Prediction {
            t_s: m.t_s,
            rate_rad_s: thd,
            accel_rad_s2: std::array::from_fn(|i| drift[i] + b[i] * law.u_prev_v[i] + r_now[i].theta_d_ddot_rad_s2),
            phi: std::array::from_fn(|i| [b[i] * law.u_prev_v[i], m.theta_dot_rad_s[i], 1.0]),
        },
        reference: r_now,
        next_ref,
        beyond_linear: [false; 2],
        clipped: [None; 2],
        road_idle,
    };
    let mut s_tilde = [0.0; 2];
    for i in 0..2 {
        // Desired compensation less the disturbance estimate, held out of the feedback's reserve.
        let comp_unsat = -des_drift[i] / des_b[i] - law.theta_hat[i] / b[i];
        let cap = (1.0 - law.feedback_reserve_frac) * limit[i];
        let comp = comp_unsat.max(-cap).min(cap);
        // The feedback's acceleration: what the budget left after the compensation gives, in part.
        let a_fb = law.surface_accel_frac * b[i].abs() * (limit[i] - comp.abs());
        // The state at t_k+1 under the last command (the one-sample delay), in base space.
        let x_ddot = drift[i] + b[i] * law.u_prev_v[i];
        let acc = x_ddot + r_now[i].theta_d_ddot_rad_s2 + law.theta_hat[i];
        let th_next = th[i] + t * thd[i] + t * t / 2.0 * acc;
        let thd_next = thd[i] + t * acc;
        let err = th_next - r_next[i].theta_d_rad;
        let lambda = law.lambda_per_s[i];
        let e_l = a_fb / (2.0 * lambda * lambda);
        e.beyond_linear[i] = err.abs() > e_l;
        let phi = if e.beyond_linear[i] {
            err.signum() * ((2.0 * a_fb * err.abs()).sqrt() - a_fb / (2.0 * lambda))
        } else {
            lambda * err
        };
        let s = thd_next - r_next[i].theta_d_dot_rad_s + phi;
        let gain = (law.k_s_per_s[i] * (1.0 + alpha)).min(law.lambda_cap_per_s);
        let u_s = -gain * s / b[i];
        let u_unsat = comp_unsat + u_s;
        // The feedback gets what the compensation left on either side.
        let (lo, hi) = (-limit[i] - comp, limit[i] - comp);
        let u_fb = u_s.max(lo).min(hi);
        if u_s > hi {
            e.clipped[i] = Some((true, comp));
        } else if u_s < lo {
            e.clipped[i] = Some((false, comp));
        }
        e.u_v[i] = (comp + u_fb).max(-limit[i]).min(limit[i]);
        s_tilde[i] = s - law.s_delta[i];
        e.s_delta[i] = law.s_delta[i] + t * (-gain * law.s_delta[i] + b[i] * (e.u_v[i] - u_unsat));
        // The estimates' known bound is the model's, never learned.
        let theta_max =
            law.theta_max_frac[i] * law.budget_v[i] / [law.costs.turret_v_per_rad_s2, law.costs.barrel_v_per_rad_s2][i];
        e.theta_hat[i] = (law.theta_hat[i] + t * law.gamma_theta[i] * s_tilde[i]).max(-theta_max).min(theta_max);
    }
    let rate = law.k_alpha_per_rad * s_tilde[0].abs() + law.k_alpha_per_rad * s_tilde[1].abs() - law.k2 * alpha;
    e.alpha_hat_next = if rate > 0.0 {
        alpha + (law.alpha_max - alpha) * (1.0 - (-t * rate / law.alpha_max).exp())
    } else {
        (alpha + t * rate).max(0.0)
    };
    e
}

/// An estimator that has learned `delta` exactly (noise-free samples): plan ratio 1 + delta.
fn learned(delta: f64) -> GainEstimator {
    let mut g = GainEstimator::new(1e-3);
    for k in 0..5000 {
        let bu = (2e-3 * k as f64).sin();
        g.sample(delta * bu, [bu, 0.0, 1.0]);
    }
    assert!((g.plan_ratio() - 1.0 - delta).abs() < 1e-3, "learned {}", g.plan_ratio());
    g
}

fn close(what: &str, got: f64, want: f64) {
    assert!((got - want).abs() <= 1e-12 * want.abs().max(1e-3), "{what}: {got} (law) against {want} (written out)");
}

#[test]
fn one_update_is_the_written_out_law_in_every_branch() {
    let mut c = Config::default();
    c.controller.law = Law::ArcSat;
    c.controller.saturate = true;
    c.controller.um_max_v = 3000.0;
    c.controller.uc_max_v = 3.0e5;
    c.controller.k2 = 0.7;
    c.scenario.reference1 = Reference::Sine { offset_rad: 0.5, amplitude_rad: 0.2, freq_rad_s: 3.0, phase_rad: 0.4 };
    c.scenario.reference2 = Reference::Sine { offset_rad: 0.3, amplitude_rad: 0.1, freq_rad_s: 2.0, phase_rad: 0.0 };
    let base = ArcSatLaw::new(&c);
    let m0 = Measurement {
        t_s: 0.0,
        theta_rad: [0.2, 0.1],
        theta_dot_rad_s: [0.0; 2],
        theta_bar_rad: [0.05, -0.02],
        theta_bar_dot_rad_s: [0.3, -0.1],
        theta_bar_ddot_rad_s2: [1.5, -0.8],
    };
    // Two seconds on the generated reference, so the generator has caught up with the sines and tracks them:
    // from there its next sample depends on the time it is asked for (far from its target it brakes or speeds
    // up at its bound whatever the time).
    let (mut first, mut alpha) = (base, 0.0);
    let mut on_reference = m0;
    let mut t_next_s = 0.0;
    for k in 0..2000 {
        on_reference.t_s = k as f64 * 1e-3;
        let (out, next) = first.step(&on_reference, alpha);
        (first, alpha) = (next, out.alpha_hat_next);
        let r = next.next_ref.expect("planned");
        for i in 0..2 {
            on_reference.theta_rad[i] = r[i].theta_d_rad - on_reference.theta_bar_rad[i];
            on_reference.theta_dot_rad_s[i] = r[i].theta_d_dot_rad_s - on_reference.theta_bar_dot_rad_s[i];
        }
        t_next_s = on_reference.t_s + 1e-3;
    }
    let theta_max = first.theta_max();
    let mut branches = ([false; 2], [false; 4], [false; 2]);
    let mut cases = 0;
    // Errors small to far (beyond phi's linear zone), rates of both signs, the estimates and the last command
    // anywhere in their ranges, the road moderate to more than the limit affords.
    for (k, (de, rate, th_frac, u_prev, road)) in [
        (0.0, 0.0, [0.0, 0.0], [0.0, 0.0], 0.2),
        (2.0, 1.0, [0.5, -0.4], [1500.0, -1.0e5], 1.0),
        (-3.0, -2.0, [-0.7, 0.6], [-2500.0, 2.0e5], 3.0),
        (0.01, -0.05, [0.9, 0.9], [2900.0, 2.9e5], 0.5),
        (-0.02, 0.3, [-0.9, -0.9], [-2900.0, -2.9e5], 8.0),
    ]
    .into_iter()
    .enumerate()
    {
        for alpha in [0.0, 1.3] {
            let mut law = first;
            law.theta_hat = [th_frac[0] * theta_max[0], th_frac[1] * theta_max[1]];
            law.s_delta = [0.02 * de, -0.03 * rate];
            law.u_prev_v = u_prev;
            law.kappa = [0.8, 0.6];
            // Half the cases plan on learned gains (a lighter turret, a heavier barrel).
            if k % 2 == 1 {
                law.gain_est = [learned(0.4), learned(-0.3)];
            }
            law.road_need_v = [100.0 * road, 1.0e4 * road];
            let mut m = m0;
            m.t_s = t_next_s;
            m.theta_rad = [on_reference.theta_rad[0] + de, on_reference.theta_rad[1] - 0.5 * de];
            m.theta_dot_rad_s = [rate, -rate];
            m.theta_bar_dot_rad_s = [0.3 * road, -0.1 * road];
            m.theta_bar_ddot_rad_s2 = [1.5 * road, -0.8 * road];
            let want = written_out(&law, &m, alpha);
            let (out, next) = law.step(&m, alpha);
            let case = format!("case {k}, alpha-hat {alpha}");
            for i in 0..2 {
                close(&format!("{case}: u_v[{i}]"), out.command.u_v[i], want.u_v[i]);
                close(&format!("{case}: theta_hat[{i}]"), out.theta_hat[i], want.theta_hat[i]);
                close(&format!("{case}: s_delta[{i}]"), next.s_delta[i], want.s_delta[i]);
                close(&format!("{case}: kappa[{i}]"), next.kappa[i], want.kappa[i]);
                let (r, w) = (out.command.reference[i], want.reference[i]);
                close(&format!("{case}: theta_d[{i}]"), r.theta_d_rad, w.theta_d_rad);
                close(&format!("{case}: theta_d'[{i}]"), r.theta_d_dot_rad_s, w.theta_d_dot_rad_s);
                close(&format!("{case}: theta_d''[{i}]"), r.theta_d_ddot_rad_s2, w.theta_d_ddot_rad_s2);
                let (r, w) = (next.next_ref.expect("planned")[i], want.next_ref[i]);
                close(&format!("{case}: next theta_d[{i}]"), r.theta_d_rad, w.theta_d_rad);
                close(&format!("{case}: next theta_d'[{i}]"), r.theta_d_dot_rad_s, w.theta_d_dot_rad_s);
                // The one part of the next sample that depends on the time it is planned for.
                close(&format!("{case}: next theta_d''[{i}]"), r.theta_d_ddot_rad_s2, w.theta_d_ddot_rad_s2);
                branches.0[i] |= want.beyond_linear[i];
                branches.2[usize::from(want.road_idle[i])] = true;
                match want.clipped[i] {
                    Some((true, comp)) if comp < 0.0 => branches.1[0] = true,
                    Some((true, comp)) if comp > 0.0 => branches.1[1] = true,
                    Some((false, comp)) if comp < 0.0 => branches.1[2] = true,
                    Some((false, comp)) if comp > 0.0 => branches.1[3] = true,
                    _ => {}
                }
            }
            close(&format!("{case}: alpha_hat_next"), out.alpha_hat_next, want.alpha_hat_next);
            assert_eq!(out.command.u_v, next.u_prev_v, "{case}: the command is the next update's last command");
            assert_eq!(next.gain_est, want.gain_est, "{case}: the estimators took this state's sample");
            let (p, w) = (next.pending.expect("a prediction"), want.pending);
            assert_eq!(p.t_s, w.t_s, "{case}");
            for i in 0..2 {
                close(&format!("{case}: predicted rate[{i}]"), p.rate_rad_s[i], w.rate_rad_s[i]);
                close(&format!("{case}: predicted acceleration[{i}]"), p.accel_rad_s2[i], w.accel_rad_s2[i]);
                for j in 0..3 {
                    close(&format!("{case}: regressor[{i}][{j}]"), p.phi[i][j], w.phi[i][j]);
                }
            }
            cases += 1;
        }
    }
    assert_eq!(cases, 10);
    // A dropped state (two periods since the last): the prediction spans two commands and is not sampled.
    let mut m = m0;
    m.t_s = t_next_s + 1e-3;
    m.theta_rad = on_reference.theta_rad;
    m.theta_dot_rad_s = [0.4, -0.2];
    let (_, next) = first.step(&m, alpha);
    assert_eq!(next.gain_est, first.gain_est, "a dropped state was sampled");
    assert_eq!(written_out(&first, &m, alpha).gain_est, first.gain_est);
    // A first update from a plant on its (followable) sines: the generator starts there, so its next sample's
    // acceleration is in the filter's linear zone, where it depends on the time it is planned for.
    let targets = [c.scenario.reference1, c.scenario.reference2];
    // At each t0 one axis' sine has no acceleration (w t0 + phase = pi): there the generator, started on it,
    // asks none either, well inside its linear zone.
    let mut linear = [false; 2];
    for t0 in [(std::f64::consts::PI - 0.4) / 3.0, std::f64::consts::FRAC_PI_2] {
        let mut m = m0;
        m.t_s = t0;
        // The barrel's bounds do not depend on its path; the turret's do (its inertia along the barrel's path).
        let barrel = crate::shaping::followable(&targets[1], base.generator_limits()[1]).eval(t0);
        let mut planned = base;
        planned.replan_path(barrel.theta_d_rad, m.theta_bar_rad[1], m.theta_rad[1], planned.plan_costs());
        let limits = planned.generator_limits();
        for i in 0..2 {
            let r = crate::shaping::followable(&targets[i], limits[i]).eval(t0);
            m.theta_rad[i] = r.theta_d_rad - m.theta_bar_rad[i];
            m.theta_dot_rad_s[i] = r.theta_d_dot_rad_s - m.theta_bar_dot_rad_s[i];
        }
        let mut law = base;
        law.theta_hat = [0.2 * theta_max[0], -0.3 * theta_max[1]];
        let want = written_out(&law, &m, 0.5);
        let (out, next) = law.step(&m, 0.5);
        for i in 0..2 {
            let (r, w) = (next.next_ref.expect("planned")[i], want.next_ref[i]);
            close(&format!("first update at {t0}: next theta_d''[{i}]"), r.theta_d_ddot_rad_s2, w.theta_d_ddot_rad_s2);
            linear[i] |= w.theta_d_ddot_rad_s2.abs() < 0.5 * limits[i].a_max_rad_s2;
            close(&format!("first update at {t0}: u_v[{i}]"), out.command.u_v[i], want.u_v[i]);
            close(&format!("first update at {t0}: theta_hat[{i}]"), out.theta_hat[i], want.theta_hat[i]);
        }
        close(&format!("first update at {t0}: alpha_hat_next"), out.alpha_hat_next, want.alpha_hat_next);
    }
    assert_eq!(linear, [true; 2], "each axis' next sample once inside the filter's linear zone");
    assert_eq!(branches.0, [true; 2], "an error beyond the linear zone on each axis");
    assert_eq!(branches.1, [true; 4], "the feedback clipped above and below, with the compensation of either sign");
    assert_eq!(branches.2, [true; 2], "the road afforded at the floor and from what the plan leaves idle");
}
