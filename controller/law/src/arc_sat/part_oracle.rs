//! The part of the barrel's path the turret's bound is planned on (docs/arc-sat.md item 13), written out and
//! compared with one re-plan of the law: the turret's move bounded in time on the whole path's bounds, the
//! barrel's reach over it, in joint angles under a road, with the barrel's measured angle, widened by the
//! margin; and the turret's bound from the largest inertia there.

use super::*;
use crate::shaping::{lockable, rest_time_bound_s};
use turret_config::{Law, Reference};

const T0_S: f64 = 1.0;
const ROAD_RAD: f64 = 0.3;
const TURRET0_RAD: f64 = 0.7;

/// arc-sat with limits, nothing learned, no road drawn (the road is set by hand below).
fn config(turret: Reference, barrel: Reference) -> Config {
    let mut c = Config::default();
    c.controller.law = Law::ArcSat;
    c.controller.saturate = true;
    c.controller.um_max_v = 3000.0;
    c.controller.uc_max_v = 3.0e5;
    c.controller.arc_sat.learn_gain = false;
    c.scenario.road1.enabled = false;
    c.scenario.road2.enabled = false;
    (c.scenario.reference1, c.scenario.reference2) = (turret, barrel);
    c
}

/// The generator's bounds after the law's first re-plan at T0_S, the plan started at rest on the turret and
/// at (angle, rate) on the barrel (base space), the barrel under a still road of ROAD_RAD.
fn planned(c: &Config, barrel: (f64, f64)) -> [AxisLimits; 2] {
    let mut law = ArcSatLaw::new(c);
    law.generator.start_at(T0_S, [(TURRET0_RAD, 0.0), barrel]);
    let costs = law.plan_costs();
    law.replan_path(barrel.0, ROAD_RAD, barrel.0 - ROAD_RAD, costs);
    law.generator.limits()
}

#[test]
fn the_turret_s_bound_is_planned_on_the_barrel_s_reach_over_the_turret_s_move() {
    // Cases: a turret set-point, and smooth steps followed exactly, beyond the bounds with time to spare, and
    // beyond them without, against a barrel step it follows exactly; and a barrel set-point, its reach by its
    // acceleration in one case and by its rate in the other.
    let slack_s = MOVE_SLACK_PERIODS * 1e-3;
    let m_ = BARREL_PATH_MARGIN_RAD;
    let barrel_step = Reference::SmoothStep { from_rad: -2.5, to_rad: 2.5, start_s: 0.0, duration_s: 10.0 };
    // On its step at T0_S, angle and rate, so the barrel follows it exactly from the start.
    let on_step = (barrel_step.eval(T0_S).theta_d_rad, barrel_step.eval(T0_S).theta_d_dot_rad_s);
    let stepped =
        |to_rad, duration_s| Reference::SmoothStep { from_rad: TURRET0_RAD, to_rad, start_s: 1.2, duration_s };
    let sine = Reference::Sine { offset_rad: TURRET0_RAD, amplitude_rad: 0.1, freq_rad_s: 0.5, phase_rad: 0.0 };
    // A barrel set-point short of the level barrel (joint 0, the turret's largest inertia), approached from
    // below: the part's upper end sets the inertia.
    let short_of_level = Reference::Constant { value_rad: 0.0 };
    // A barrel step down from 2.5 rad that starts after T0_S: the part is cut at its lower end only.
    let step_down = Reference::SmoothStep { from_rad: 2.5, to_rad: -2.5, start_s: 1.5, duration_s: 10.0 };
    // The whole path's bounds: a turret sine's move never ends.
    let whole_of = |barrel: Reference, state: (f64, f64)| planned(&config(sine, barrel), state);
    // A step beyond the bounds that lasts 1.15x the move's bound: it ends after the move could.
    let spare_s = 1.15 * rest_time_bound_s(0.5, 0.0, whole_of(barrel_step, on_step)[0], 0.0);
    let cases = [
        ("set-point", Reference::Constant { value_rad: TURRET0_RAD + 0.5 }, barrel_step, on_step),
        ("step followed", stepped(TURRET0_RAD + 0.1, 2.0), barrel_step, on_step),
        ("step with time to spare", stepped(TURRET0_RAD + 0.5, spare_s), barrel_step, on_step),
        ("fast step", stepped(TURRET0_RAD + 0.5, 0.2), barrel_step, on_step),
        ("barrel step down", Reference::Constant { value_rad: TURRET0_RAD + 0.5 }, step_down, (2.5, 0.0)),
        ("barrel by acceleration", Reference::Constant { value_rad: TURRET0_RAD + 0.1 }, short_of_level, (-2.2, 0.3)),
        ("barrel by rate", Reference::Constant { value_rad: TURRET0_RAD + 0.03 }, short_of_level, (-2.2, 3.0)),
    ];
    let model = NominalModel::from_config(&config(sine, barrel_step).plant);
    let costs = model.motion_costs();
    let worst = costs.limits([3000.0, 3.0e5], config(sine, barrel_step).controller.arc_sat.shaping_budget_frac);
    let mut binding = [false; 2];
    let mut branches = [false; 3];
    let mut cut_low_only = false;
    for (name, turret, barrel, (b0, b_rate)) in cases {
        let got = planned(&config(turret, barrel), (b0, b_rate))[0];
        let whole = whole_of(barrel, (b0, b_rate));
        // The turret's move: rest at a set-point; a step's end when followed exactly (locked at the start:
        // lockable under the bounds in force, and at rest on its start), else the later of that end and its
        // start plus rest at its end. Braking on the larger of the bounds in force and the whole path's.
        let move_s = slack_s
            + match turret {
                Reference::Constant { value_rad } => rest_time_bound_s(value_rad - TURRET0_RAD, 0.0, whole[0], 0.0),
                Reference::SmoothStep { to_rad, start_s, duration_s, .. } => {
                    let ends_s = start_s + duration_s - T0_S;
                    let rest_s = start_s - T0_S + rest_time_bound_s(to_rad - TURRET0_RAD, 0.0, whole[0], 0.0);
                    branches[usize::from(lockable(&turret, worst[0]).is_some()) + usize::from(ends_s > rest_s)] = true;
                    if lockable(&turret, worst[0]).is_some() { ends_s } else { ends_s.max(rest_s) }
                }
                Reference::Sine { .. } => unreachable!(),
            };
        // The barrel's reach over the move, base angles.
        let (lo, hi) = match barrel {
            Reference::SmoothStep { .. } => {
                let (a, b) = (barrel.eval(T0_S).theta_d_rad, barrel.eval(T0_S + move_s).theta_d_rad);
                (b0.min(a).min(b), b0.max(a).max(b))
            }
            _ => {
                let by_accel = b_rate * move_s + 0.5 * whole[1].a_max_rad_s2 * move_s * move_s;
                let by_rate = b_rate.max(whole[1].v_max_rad_s) * move_s;
                binding[usize::from(by_rate < by_accel)] = true;
                (b0 - by_accel.min(by_rate), b0 + by_accel.min(by_rate))
            }
        };
        // In joint angles, within the path, with where the barrel is.
        let (r_lo, r_hi) = reference_range(&barrel);
        let (path_lo, path_hi) = (r_lo.min(b0) - ROAD_RAD, r_hi.max(b0) - ROAD_RAD);
        let joint = b0 - ROAD_RAD;
        let part = ((lo - ROAD_RAD).max(path_lo).min(joint), (hi - ROAD_RAD).min(path_hi).max(joint));
        assert!(part.0 > path_lo || part.1 < path_hi, "{name}: the case must plan on a part of the path");
        cut_low_only |= part.0 > path_lo && part.1 == path_hi;
        let v_per_a = model.turret_v_per_rad_s2_over(part.0 - m_, part.1 + m_).min(costs.turret_v_per_rad_s2);
        let want = worst[0].a_max_rad_s2 * costs.turret_v_per_rad_s2 / v_per_a;
        assert!((got.a_max_rad_s2 - want).abs() <= 1e-12 * want, "{name}: a_max {} against {want}", got.a_max_rad_s2);
        assert!(want > 1.01 * whole[0].a_max_rad_s2, "{name}: the part must tell from the whole path");
    }
    assert_eq!(binding, [true; 2], "the barrel's reach bound by its acceleration in one case, its rate in the other");
    assert_eq!(branches, [true; 3], "steps followed, beyond the bounds ending after the move, and before");
    assert!(cut_low_only, "a case whose part is cut at its lower end only");
}
