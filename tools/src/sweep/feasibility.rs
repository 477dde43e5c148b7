//! What physics allows a scenario, whatever the law: from the truth plant (`[plant]` overlaid by `[truth]`,
//! the equations of `turret-physics`), the references, the disturbances and the actuator limits, whether any
//! controller could meet the outcome (|e_i| <= bound_rad from settle_s on), and a lower bound on the time to
//! get there. Pure: no I/O, no simulation, nothing of the law under test.
//!
//! Per axis, two needs in volts (docs/robustness.md, "Feasibility"):
//! - hold: what the actuator must deliver to keep the axis on its reference: for the barrel, gravity
//!   0.5 m2 g r2 |cos th2| at the joint angle the reference asks (theta_d - road, the largest over the judged
//!   window); for both axes the disturbance bound (Section VI's torques at their amplitudes) and, for a
//!   reference that moves by more than the tolerance, the inertia (and the turret's back-EMF and friction) of
//!   the part of its motion the tolerance does not absorb. The tolerance is the outcome's allowance for
//!   error, not a place to park: a barrel whose band happens to hold the vertical is still held at its target;
//! - reach: the smallest limit with which the axis, with the most favourable force the limit allows (gain U
//!   plus every helping torque at its peak) on the least inertia over all angles, can enter the tolerance band
//!   of the reference by settle_s: the larger of two lower bounds, the time-optimal (bang-bang) move of a
//!   double integrator that arrives slowly enough to stay in the band, and, for the turret, the distance its
//!   back-EMF and friction let it cover at all (first-order speed limit, accelerating all the way). Both are
//!   true lower bounds for the decoupled axis; the Coriolis and centrifugal coupling (zero at rest, quadratic
//!   in the rates) is left out.
//!
//! A scenario is feasible when both limits are at least both needs; `t_min_s` is the bound with the drawn
//! limits (the larger of the two axes).
//!
//! Feasible is necessary, not sufficient: a law would have to be time-optimal with every torque helping. A
//! scenario is **feasible with margin** when the limits also meet the needs of the same truth at its worst:
//! the largest inertia over all angles and the inertia's uncertainty, the largest damping (the barrel's
//! friction through the linkage included), the disturbances and gravity's peak against the move, and a move
//! that exists (accelerate on the damped curve, brake without the damping's help, arrive at rest). An open
//! loop profile then reaches the band in time for every angle the barrel passes and every phase of the
//! disturbances: what a law can be held to, as far as the decoupled axes go (the coupling is left out here as
//! well).

use turret_config::{Config, Reference};
use turret_physics::Params;

/// Sampling step of the references over the judged window, s (the references are smooth and slow: a sine
/// of at most a few rad/s moves < 1 % of its amplitude in a step).
const REF_STEP_S: f64 = 2e-3;
/// Angles at which the barrel's inertia is minimised (the linkage term is smooth in the angle).
const INERTIA_GRID: usize = 7200;

/// One axis's physics, reduced to what the bounds need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Axis {
    /// Torque per volt of the actuator, N m / V (kt N for the turret motor, s1 for the cylinder).
    pub gain_nm_per_v: f64,
    /// Least inertia over all angles and the inertia's uncertainty, kg m^2.
    pub inertia_min_kg_m2: f64,
    /// Least viscous coefficient (back-EMF and friction), N m s / rad; 0 for the barrel (left out).
    pub damping_min_nm_s: f64,
    /// Largest inertia over all angles and the inertia's uncertainty, kg m^2 (the margin's worst case).
    pub inertia_max_kg_m2: f64,
    /// Largest viscous coefficient, N m s / rad: the turret's back-EMF and friction, the barrel's friction
    /// through the linkage at its worst angle (the margin's worst case).
    pub damping_max_nm_s: f64,
    /// Bound on the disturbance torques, N m.
    pub disturbance_nm: f64,
    /// Gravity's peak torque 0.5 m2 g r2, N m (0 for the turret).
    pub gravity_nm: f64,
    /// Joint angle and rate at t = 0.
    pub th0_rad: f64,
    pub v0_rad_s: f64,
    /// Road amplitude of the axis, rad (base-space = joint + road).
    pub road_rad: f64,
}

/// Why no controller can meet the outcome.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Infeasible {
    /// The cylinder cannot hold the barrel within the tolerance of its reference against gravity and the
    /// disturbance.
    CylinderCannotHold,
    /// The turret motor cannot hold the turret against the disturbance (and its reference's motion).
    MotorCannotHold,
    /// Even time-optimal, the turret cannot be within the tolerance by settle_s.
    TurretCannotReach,
    /// Even time-optimal, the barrel cannot be within the tolerance by settle_s.
    BarrelCannotReach,
}

impl Infeasible {
    pub fn as_str(self) -> &'static str {
        match self {
            Infeasible::CylinderCannotHold => "cylinder-cannot-hold",
            Infeasible::MotorCannotHold => "motor-cannot-hold",
            Infeasible::TurretCannotReach => "turret-cannot-reach",
            Infeasible::BarrelCannotReach => "barrel-cannot-reach",
        }
    }
}

/// The needs of one axis, V.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Need {
    pub hold_v: f64,
    pub reach_v: f64,
    /// The reference's range over the judged window, rad (what the axis must reach; [`judge_on`] bounds
    /// the time to it).
    pub ref_lo_rad: f64,
    pub ref_hi_rad: f64,
    /// The same two needs of the truth at its worst (the margin, see the module's note), V.
    pub hold_margin_v: f64,
    pub reach_margin_v: f64,
}

/// The least need, V: a limit is drawn as a multiple of the need and must stay positive.
pub const NEED_FLOOR_V: f64 = 1e-3;

impl Need {
    /// The larger of the two needs, at least [`NEED_FLOOR_V`].
    pub fn v(&self) -> f64 {
        self.hold_v.max(self.reach_v).max(NEED_FLOOR_V)
    }

    /// The larger of the two needs with margin, at least [`v`](Self::v).
    pub fn margin_v(&self) -> f64 {
        self.hold_margin_v.max(self.reach_margin_v).max(self.v())
    }
}

/// A scenario's verdict with its drawn limits.
#[derive(Debug, Clone, PartialEq)]
pub struct Feasibility {
    pub feasible: bool,
    /// Every reason, in the order of [`Infeasible`]'s variants (empty when feasible).
    pub reasons: Vec<Infeasible>,
    /// Lower bound on the time to be within the tolerance on both axes with the drawn limits, s (infinite
    /// when an axis can never get there).
    pub t_min_s: f64,
    /// Upper bound on the same time for the truth at its worst ([`t_sure_s`], the larger of the two axes):
    /// by then an open-loop move is in the band whatever the angles and the disturbances' phases (infinite
    /// when a limit leaves no force after the disturbance and gravity). An outcome judged from before it
    /// judges the window as much as the law.
    pub t_sure_s: f64,
    pub need_v: [f64; 2],
    /// The limits also meet the needs with margin (implies `feasible`).
    pub feasible_margin: bool,
    pub margin_need_v: [f64; 2],
}

impl Feasibility {
    /// The reasons as one field: `a+b`, empty when feasible.
    pub fn reason_text(&self) -> String {
        self.reasons.iter().map(|r| r.as_str()).collect::<Vec<_>>().join("+")
    }

    /// The verdict in words: "feasible with margin", "feasible, not with margin" or "infeasible (a+b)".
    pub fn verdict_text(&self) -> String {
        match (self.feasible, self.feasible_margin) {
            (true, true) => "feasible with margin".to_string(),
            (true, false) => "feasible, not with margin".to_string(),
            (false, _) => format!("infeasible ({})", self.reason_text()),
        }
    }
}

/// Minimum time for a double integrator with |acceleration| <= `a` starting at velocity `v0` (positive
/// towards the target) to travel `d` and arrive no faster than `v_f` (so that it can stop within the band),
/// by one acceleration and one braking arc. When even braking from the start arrives faster than `v_f`, the
/// time of arrival itself (a weaker but still valid bound). 0 when `d <= 0`; infinite when `a <= 0` and the
/// initial velocity does not get there.
pub fn bang_bang_time_s(d: f64, v0: f64, a: f64, v_f: f64) -> f64 {
    if d <= 0.0 {
        return 0.0;
    }
    if a.is_nan() || a <= 0.0 {
        return if v0 > 0.0 { d / v0 } else { f64::INFINITY };
    }
    let v_end = (v0 * v0 + 2.0 * a * d).sqrt();
    if v_end <= v_f {
        // Accelerating all the way (through a stop first when v0 < 0).
        return (v_end - v0) / a;
    }
    let v_peak = (0.5 * (2.0 * a * d + v0 * v0 + v_f * v_f)).sqrt();
    if v_peak >= v0 {
        return (2.0 * v_peak - v0 - v_f) / a;
    }
    // Too fast from the start: braking all the way still enters faster than v_f.
    let disc = (v0 * v0 - 2.0 * a * d).max(0.0);
    (v0 - disc.sqrt()) / a
}

/// Where an axis starts against the band [lo - w, hi + w].
#[derive(Debug, Clone, Copy, PartialEq)]
enum Start {
    /// Inside and at rest: there.
    In,
    /// Outside, `d` from the band, moving towards it at `v0` (negative: away).
    Out { d: f64, v0: f64 },
    /// Inside but moving at speed `v`, `ahead` from the edge it moves towards. Not "there": a turret the road
    /// has set coasting (its joint moves at the road's rate when it starts still in base space) leaves the
    /// band unless its limit stops it within that distance.
    Moving { ahead: f64, v: f64 },
}

/// The axis' start against the band [lo - w, hi + w], and the band's width.
fn approach(axis: &Axis, lo: f64, hi: f64, w: f64) -> (Start, f64) {
    let (l, h, th, v) = (lo - w, hi + w, axis.th0_rad, axis.v0_rad_s);
    let start = if th < l {
        Start::Out { d: l - th, v0: v }
    } else if th > h {
        Start::Out { d: th - h, v0: -v }
    } else if v == 0.0 {
        Start::In
    } else {
        Start::Moving { ahead: if v > 0.0 { h - th } else { th - l }, v: v.abs() }
    };
    (start, h - l)
}

/// Distance and time to stop from speed `v` (> 0) with braking force `f_nm` on inertia `j`, helped by the
/// damping `c`: v' = -(f + c v) / j.
fn damped_stop(v: f64, f_nm: f64, j: f64, c: f64) -> (f64, f64) {
    if f_nm == f64::INFINITY {
        return (0.0, 0.0);
    }
    if c > 0.0 {
        let (tau, ln) = (j / c, (c * v / f_nm).ln_1p());
        (tau * (v - f_nm / c * ln), tau * ln)
    } else {
        (0.5 * v * v * j / f_nm, v * j / f_nm)
    }
}

/// Lower bound on the time a damped inertia (force `f_nm`, inertia `j`, damping `c`, from velocity `v0`
/// towards the target) needs to cover `d`, accelerating all the way: x(t) = v_inf t + (v0 - v_inf) tau
/// (1 - exp(-t / tau)), tau = j / c, v_inf = f / c, is the farthest any admissible force gets in t. 0 when
/// `c <= 0` (no damping: no bound beyond the double integrator's).
pub fn damped_reach_time_s(d: f64, v0: f64, f_nm: f64, j: f64, c: f64) -> f64 {
    if d <= 0.0 || c.is_nan() || c <= 0.0 || f_nm == f64::INFINITY {
        return 0.0;
    }
    let (tau, v_inf) = (j / c, f_nm / c);
    let x = |t: f64| v_inf * t + (v0 - v_inf) * tau * (1.0 - (-t / tau).exp());
    // x falls while v < 0, then rises to v_inf: one crossing of d.
    least_meeting(tau.max(1e-3), 1e12, |t| x(t) >= d)
}

/// The least x >= 0 with `meets(x)`, for a `meets` false below some x* and true above it: doubling from `hi`
/// until it holds (infinite beyond `cap`), then bisection to a relative 1e-12. Returns the upper end, so
/// `meets` holds at the result.
fn least_meeting(mut hi: f64, cap: f64, meets: impl Fn(f64) -> bool) -> f64 {
    while !meets(hi) {
        hi *= 2.0;
        if !hi.is_finite() || hi > cap {
            return f64::INFINITY;
        }
    }
    let mut lo = 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if meets(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
        if hi - lo <= 1e-12 * hi {
            break;
        }
    }
    hi
}

/// Lower bound on entering (and being able to stay in) the band with limit `u_max_v`: the larger of the
/// undamped time-optimal move and the damped speed limit.
pub fn t_min_s(axis: &Axis, lo: f64, hi: f64, bound_rad: f64, u_max_v: f64) -> f64 {
    let w = bound_rad + axis.road_rad;
    let f_nm = axis.gain_nm_per_v * u_max_v.max(0.0) + axis.disturbance_nm + axis.gravity_nm;
    let (j, c) = (axis.inertia_min_kg_m2, axis.damping_min_nm_s);
    let a = f_nm / j;
    let (start, width) = approach(axis, lo, hi, w);
    let (d, v0, stop_s) = match start {
        Start::In => return 0.0,
        Start::Out { d, v0 } => (d, v0, 0.0),
        Start::Moving { ahead, v } => {
            // Braking at once, with the damping's help, is the shortest stop: within the band it stays, else
            // it comes back from where it stopped.
            let (stop_rad, t) = damped_stop(v, f_nm, j, c);
            if stop_rad <= ahead {
                return 0.0;
            }
            (stop_rad - ahead, 0.0, t)
        }
    };
    if d <= 0.0 {
        return 0.0;
    }
    let undamped = bang_bang_time_s(d, v0, a, (2.0 * a * width).sqrt());
    stop_s + undamped.max(damped_reach_time_s(d, v0, f_nm, j, c))
}

/// An upper bound on the time of a move of the axis at its worst to the band with limit `u_max_v` (see the
/// module's note): the force left after the disturbance and gravity's peak, on the largest inertia, speeding
/// up against the largest damping and braking at force / inertia, to arrive at rest at the band's edge; a
/// start moving away, or too fast to stop, first stops. Infinite when no force is left.
pub fn t_sure_s(axis: &Axis, lo: f64, hi: f64, bound_rad: f64, u_max_v: f64) -> f64 {
    // Riding the road, the joint must be within bound - road of the reference (see `axis_need`).
    let w = (bound_rad - axis.road_rad).max(0.0);
    let (start, width) = approach(axis, lo, hi, w);
    if start == Start::In {
        return 0.0;
    }
    let f_nm = axis.gain_nm_per_v * u_max_v.max(0.0) - axis.disturbance_nm - axis.gravity_nm;
    if f_nm.is_nan() || f_nm <= 0.0 {
        return f64::INFINITY;
    }
    let (j, c) = (axis.inertia_max_kg_m2, axis.damping_max_nm_s);
    let a_brake = f_nm / j;
    // Stop first (damping ignored: it only shortens the stop), then a rest-to-rest move of what is left; a
    // stop that lands inside the band is there.
    let (stop_s, left) = match start {
        // (Returned above: there, no stop and nothing left.)
        Start::In => (0.0, 0.0),
        // Inside and moving: stopped within the band it is there, else it comes back from where it stopped.
        Start::Moving { ahead, v } => {
            let left = (0.5 * v * v / a_brake - ahead).max(0.0);
            if left == 0.0 {
                return 0.0;
            }
            (v / a_brake, left)
        }
        Start::Out { d, v0 } => {
            let stop_rad = 0.5 * v0 * v0 / a_brake;
            let left = if v0 >= 0.0 { d - stop_rad } else { d + stop_rad };
            (v0.abs() / a_brake, if left < 0.0 && -left <= width { 0.0 } else { left.abs() })
        }
    };
    if left == 0.0 || f_nm == f64::INFINITY {
        return stop_s;
    }
    // Speeding up from rest on v' = (f - c v) / j, then braking from v over v^2 / (2 a_brake): the switch
    // time t1 at which the two cover `left`, found by bisection (the covered distance grows with t1).
    let run_up = |t: f64| -> (f64, f64) {
        if c > 0.0 {
            let (tau, v_inf) = (j / c, f_nm / c);
            let e = (-t / tau).exp();
            (v_inf * (t - tau * (1.0 - e)), v_inf * (1.0 - e))
        } else {
            (0.5 * a_brake * t * t, a_brake * t)
        }
    };
    let covers = |t: f64| {
        let (x, v) = run_up(t);
        x + 0.5 * v * v / a_brake >= left
    };
    let t1 = least_meeting((left / a_brake).sqrt().max(1e-6), 1e12, covers);
    stop_s + t1 + run_up(t1).1 / a_brake
}

/// The smallest limit with which [`t_min_s`] is at most `window_s` (bisection; returns the upper end, so the
/// need is met at the need).
pub fn reach_need_v(axis: &Axis, lo: f64, hi: f64, bound_rad: f64, window_s: f64) -> f64 {
    least_limit(|u| t_min_s(axis, lo, hi, bound_rad, u), window_s)
}

/// The smallest limit with which [`t_sure_s`] is at most `window_s`: the reach with margin.
pub fn reach_margin_need_v(axis: &Axis, lo: f64, hi: f64, bound_rad: f64, window_s: f64) -> f64 {
    least_limit(|u| t_sure_s(axis, lo, hi, bound_rad, u), window_s)
}

/// The smallest limit u with `t(u) <= window_s`, for a time that falls as the limit grows.
fn least_limit(t: impl Fn(f64) -> f64, window_s: f64) -> f64 {
    if t(0.0) <= window_s {
        return 0.0;
    }
    least_meeting(1.0, 1e300, |u| t(u) <= window_s)
}

/// The two axes of a configuration's truth plant.
pub fn axes(config: &Config) -> [Axis; 2] {
    let p = Params::from_config(&config.truth_plant());
    let s = &config.scenario;
    let u = &s.uncertainty;
    let amp = |x: &turret_config::Sinusoid| if x.enabled { x.amplitude.abs() } else { 0.0 };
    let rel_low = |x: &turret_config::Sinusoid| (1.0 - amp(x)).max(0.0);
    let n2 = p.n_gear * p.n_gear;
    // Turret: M1(th2) + J N^2 = k0 + k1 cos + k2 cos^2, least over cos in [-1, 1].
    let k0 = 0.5 * p.m1_kg * p.r1_m * p.r1_m + p.m2_kg * p.r1_m * p.r1_m;
    let k1 = p.m2_kg * p.r1_m * p.r2_m;
    let k2 = p.m2_kg * p.r2_m * p.r2_m / 3.0;
    let c = (-k1 / (2.0 * k2)).clamp(-1.0, 1.0);
    let m1_min = k0 + k1 * c + k2 * c * c + p.j_kg_m2 * rel_low(&u.j_rel) * n2;
    // The largest: a convex quadratic in cos is largest at cos = +-1.
    let m1_max = k0 + k1.abs() + k2 + p.j_kg_m2 * (1.0 + amp(&u.j_rel)) * n2;
    // Barrel: m2 r2^2 / 3 + s2 sin(phi) / L, least (and largest) over phi; its friction through the linkage
    // s3 (Ba + Bb) |sin(phi)| / L at its largest.
    let grid = (0..INERTIA_GRID).map(|i| p.linkage(i as f64 * std::f64::consts::TAU / INERTIA_GRID as f64 - p.a0_rad));
    let (link_min, link_max, fric_max) = grid.fold((f64::INFINITY, f64::NEG_INFINITY, 0.0f64), |(lo, hi, fr), lk| {
        let inertia = p.s2 * lk.sin_phi / lk.l_m;
        (lo.min(inertia), hi.max(inertia), fr.max(p.s3 * (lk.sin_phi / lk.l_m).abs()))
    });
    let i2_min = p.m2_kg * p.r2_m * p.r2_m / 3.0 + link_min;
    let i2_max = p.m2_kg * p.r2_m * p.r2_m / 3.0 + link_max;
    let rel_high = |x: &turret_config::Sinusoid| 1.0 + amp(x);
    let barrel_fric =
        fric_max * (p.ba_nm_s_per_rad * rel_high(&u.ba_rel) + p.bb_nm_s_per_rad * rel_high(&u.bb_rel)).abs();
    let [b1, b1d, _] = s.road1.eval3(0.0);
    let [b2, b2d, _] = s.road2.eval3(0.0);
    [
        Axis {
            gain_nm_per_v: p.kt_nm_per_a * p.n_gear,
            inertia_min_kg_m2: m1_min,
            damping_min_nm_s: (p.ke_v_s_per_rad + p.bm_nm_s_per_rad * rel_low(&u.bm_rel)) * n2,
            inertia_max_kg_m2: m1_max,
            damping_max_nm_s: (p.ke_v_s_per_rad + p.bm_nm_s_per_rad * rel_high(&u.bm_rel)) * n2,
            disturbance_nm: amp(&u.d1_nm) + amp(&u.dt_nm),
            gravity_nm: 0.0,
            th0_rad: s.theta_hat0_rad[0] - b1,
            v0_rad_s: s.theta_hat_dot0_rad_s[0] - b1d,
            road_rad: amp(&s.road1),
        },
        Axis {
            gain_nm_per_v: p.s1,
            inertia_min_kg_m2: i2_min,
            damping_min_nm_s: 0.0,
            inertia_max_kg_m2: i2_max,
            damping_max_nm_s: barrel_fric,
            disturbance_nm: amp(&u.d2_nm) + amp(&u.ft_nm),
            gravity_nm: 0.5 * p.m2_kg * p.g_m_s2 * p.r2_m,
            th0_rad: s.theta_hat0_rad[1] - b2,
            v0_rad_s: s.theta_hat_dot0_rad_s[1] - b2d,
            road_rad: amp(&s.road2),
        },
    ]
}

/// What one axis needs of its actuator to meet the outcome from `settle_s` to `duration_s`.
pub fn axis_need(
    axis: &Axis,
    r: &Reference,
    road: &turret_config::Sinusoid,
    settle_s: f64,
    duration_s: f64,
    bound_rad: f64,
) -> Need {
    let n = (((duration_s - settle_s) / REF_STEP_S).ceil() as usize).max(1);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut motion_nm: f64 = 0.0;
    let mut motion_margin_nm: f64 = 0.0;
    let mut gravity_frac: f64 = 0.0;
    for i in 0..=n {
        let t = (settle_s + i as f64 * REF_STEP_S).min(duration_s);
        let s = r.eval(t);
        // Base-space reference = joint + road: gravity acts on the joint angle the reference asks.
        let joint_rad = s.theta_d_rad - road.eval3(t)[0];
        lo = lo.min(s.theta_d_rad);
        hi = hi.max(s.theta_d_rad);
        motion_nm = motion_nm
            .max((axis.inertia_min_kg_m2 * s.theta_d_ddot_rad_s2 + axis.damping_min_nm_s * s.theta_d_dot_rad_s).abs());
        motion_margin_nm = motion_margin_nm.max(
            axis.inertia_max_kg_m2 * s.theta_d_ddot_rad_s2.abs() + axis.damping_max_nm_s * s.theta_d_dot_rad_s.abs(),
        );
        gravity_frac = gravity_frac.max(joint_rad.cos().abs());
    }
    // The tolerance absorbs a motion of half-range up to bound_rad; beyond it, the rest must be followed.
    let half = 0.5 * (hi - lo);
    let follow = if half > bound_rad { 1.0 - bound_rad / half } else { 0.0 };
    let hold_nm = axis.gravity_nm * gravity_frac + axis.disturbance_nm + follow * motion_nm;
    // With margin the two allowances do not add up: an axis that rides its road (base error = joint error +
    // road) has bound - road left for the reference; a road beyond the bound must be countered in part.
    let allowance = (bound_rad - axis.road_rad).max(0.0);
    let follow_margin = if half > allowance { 1.0 - allowance / half } else { 0.0 };
    let counter = if axis.road_rad > bound_rad { 1.0 - bound_rad / axis.road_rad } else { 0.0 };
    let w_road = road.freq_rad_s.abs();
    let road_nm = axis.road_rad * (axis.inertia_max_kg_m2 * w_road * w_road + axis.damping_max_nm_s * w_road);
    let hold_margin_nm =
        axis.gravity_nm * gravity_frac + axis.disturbance_nm + follow_margin * motion_margin_nm + counter * road_nm;
    Need {
        hold_v: hold_nm / axis.gain_nm_per_v,
        reach_v: reach_need_v(axis, lo, hi, bound_rad, settle_s),
        ref_lo_rad: lo,
        ref_hi_rad: hi,
        hold_margin_v: hold_margin_nm / axis.gain_nm_per_v,
        reach_margin_v: reach_margin_need_v(axis, lo, hi, bound_rad, settle_s),
    }
}

/// Both axes' needs of a configuration (its limits are not looked at); the tests' shorthand.
#[cfg(test)]
pub fn needs(config: &Config) -> [Need; 2] {
    needs_on(config, &axes(config))
}

/// Both axes' needs of a configuration (its limits are not looked at), on its axes ([`axes`]).
pub fn needs_on(config: &Config, ax: &[Axis; 2]) -> [Need; 2] {
    let o = &config.outcome;
    let s = &config.scenario;
    let refs = [s.reference1, s.reference2];
    let roads = [s.road1, s.road2];
    [0, 1].map(|i| axis_need(&ax[i], &refs[i], &roads[i], o.settle_s, config.run.duration_s, o.bound_rad))
}

/// The verdict of a configuration with its limits `controller.um_max_v`, `uc_max_v` (unlimited when
/// `controller.saturate` is off): [`judge_on`] on its own axes and needs.
pub fn judge(config: &Config) -> Feasibility {
    let ax = axes(config);
    judge_on(config, &ax, &needs_on(config, &ax))
}

/// The verdict of a configuration with its limits, on the axes and needs already computed (they do not
/// depend on the limits: the sweep draws the limits from the needs, then judges).
pub fn judge_on(config: &Config, ax: &[Axis; 2], need: &[Need; 2]) -> Feasibility {
    let k = &config.controller;
    let limit = if k.saturate { [k.um_max_v, k.uc_max_v] } else { [f64::INFINITY; 2] };
    let bound_rad = config.outcome.bound_rad;
    let (mut t_min, mut t_sure): (f64, f64) = (0.0, 0.0);
    for i in 0..2 {
        let (lo, hi) = (need[i].ref_lo_rad, need[i].ref_hi_rad);
        t_min = t_min.max(t_min_s(&ax[i], lo, hi, bound_rad, limit[i]));
        t_sure = t_sure.max(t_sure_s(&ax[i], lo, hi, bound_rad, limit[i]));
    }
    let mut reasons = Vec::new();
    for (fails, why) in [
        (limit[1] < need[1].hold_v, Infeasible::CylinderCannotHold),
        (limit[0] < need[0].hold_v, Infeasible::MotorCannotHold),
        (limit[0] < need[0].reach_v, Infeasible::TurretCannotReach),
        (limit[1] < need[1].reach_v, Infeasible::BarrelCannotReach),
    ] {
        if fails {
            reasons.push(why);
        }
    }
    let margin_need_v = [need[0].margin_v(), need[1].margin_v()];
    let feasible_margin = reasons.is_empty() && limit[0] >= margin_need_v[0] && limit[1] >= margin_need_v[1];
    Feasibility {
        feasible: reasons.is_empty(),
        reasons,
        t_min_s: t_min,
        t_sure_s: t_sure,
        need_v: [need[0].v(), need[1].v()],
        feasible_margin,
        margin_need_v,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inertia(m: f64) -> Axis {
        Axis {
            gain_nm_per_v: 1.0,
            inertia_min_kg_m2: m,
            damping_min_nm_s: 0.0,
            inertia_max_kg_m2: m,
            damping_max_nm_s: 0.0,
            disturbance_nm: 0.0,
            gravity_nm: 0.0,
            th0_rad: 0.0,
            v0_rad_s: 0.0,
            road_rad: 0.0,
        }
    }

    #[test]
    fn t_min_of_a_pure_inertia_is_the_closed_form() {
        // Rest to the band edge d = 10 - 0.5 with a = U / M: accelerate half-way, brake half-way, 2 sqrt(d / a),
        // unless the band (width 1 rad) lets it arrive at sqrt(2 a) or less.
        let ax = inertia(2.0);
        let a: f64 = 100.0 / 2.0;
        let d: f64 = 9.5;
        let v_f = (2.0 * a * 1.0).sqrt();
        // Accelerate to v_p, brake to v_f: v_p^2 = a d + v_f^2 / 2, T = (2 v_p - v_f) / a.
        let v_p = (a * d + 0.5 * v_f * v_f).sqrt();
        let want = (2.0 * v_p - v_f) / a;
        let got = t_min_s(&ax, 10.0, 10.0, 0.5, 100.0);
        assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        // With no band to stop in, the textbook rest-to-rest figure 2 sqrt(d / a).
        assert!((bang_bang_time_s(d, 0.0, a, 0.0) - 2.0 * (d / a).sqrt()).abs() < 1e-12);
        // Unbraked (any arrival speed): sqrt(2 d / a).
        assert!((bang_bang_time_s(d, 0.0, a, f64::INFINITY) - (2.0 * d / a).sqrt()).abs() < 1e-12);
        // Symmetric, and already inside the band is 0.
        let mut back = ax;
        back.th0_rad = 20.0;
        assert!((t_min_s(&back, 10.0, 10.0, 0.5, 100.0) - want).abs() < 1e-12);
        back.th0_rad = 10.3;
        assert_eq!(t_min_s(&back, 10.0, 10.0, 0.5, 100.0), 0.0);
        // Moving away first costs the stop: from v0 = -1 the time exceeds the one from rest.
        let mut away = ax;
        away.v0_rad_s = -1.0;
        assert!(t_min_s(&away, 10.0, 10.0, 0.5, 100.0) > want);
    }

    #[test]
    fn the_bang_bang_time_is_a_lower_bound_on_a_simulated_limited_move() {
        // Any admissible acceleration profile (here a crude P-D law clipped at a) takes at least t_min.
        let (a, d) = (3.0, 4.0);
        let t_min = bang_bang_time_s(d - 0.1, 0.0, a, (2.0 * a * 0.2).sqrt());
        let (mut x, mut v, mut t) = (0.0f64, 0.0f64, 0.0);
        let dt = 1e-4;
        while (x - d).abs() > 0.1 || v.abs() > 1e-3 {
            let acc = (20.0 * (d - x) - 8.0 * v).clamp(-a, a);
            v += acc * dt;
            x += v * dt;
            t += dt;
            assert!(t < 100.0);
        }
        assert!(t >= t_min, "simulated {t} < bound {t_min}");
    }

    #[test]
    fn reach_need_inverts_t_min() {
        let ax = inertia(1000.0);
        let u = reach_need_v(&ax, 10.0, 10.0, 0.5, 5.0);
        assert!(t_min_s(&ax, 10.0, 10.0, 0.5, u) <= 5.0);
        assert!(t_min_s(&ax, 10.0, 10.0, 0.5, u * 0.999) > 5.0);
        assert_eq!(reach_need_v(&ax, 0.2, 0.2, 0.5, 5.0), 0.0);
    }

    fn section_vi(um: f64, uc: f64) -> Config {
        let mut c = Config::default();
        c.run.duration_s = 30.0;
        c.outcome.settle_s = 20.0;
        c.controller.saturate = true;
        c.controller.um_max_v = um;
        c.controller.uc_max_v = uc;
        c
    }

    #[test]
    fn a_barrel_the_cylinder_cannot_hold_is_infeasible() {
        // Level barrel (th2 = 0, cos = 1 over the whole band 0 +- 0.6) needs > 0.8 of 0.5 m2 g r2 / s1 ~ 2.7e5 V.
        let mut c = section_vi(1e9, 1e5);
        c.scenario.reference2 = Reference::Constant { value_rad: 0.0 };
        c.scenario.theta_hat0_rad[1] = 0.0;
        let f = judge(&c);
        assert!(!f.feasible, "{f:?}");
        assert_eq!(f.reasons, vec![Infeasible::CylinderCannotHold]);
        assert!(f.need_v[1] > 2.0e5 && f.need_v[1] < 2.8e5, "{f:?}");
        // With 3e5 V it can.
        c.controller.uc_max_v = 3e5;
        assert!(judge(&c).feasible, "{:?}", judge(&c));
    }

    #[test]
    fn an_unlimited_actuator_is_feasible() {
        let mut c = section_vi(0.0, 0.0);
        c.controller.saturate = false;
        let f = judge(&c);
        assert!(f.feasible, "{f:?}");
        assert_eq!((f.t_min_s, f.t_sure_s), (0.0, 0.0), "unlimited acceleration gets there at once");
        assert_eq!(f.reason_text(), "");
    }

    #[test]
    fn a_turret_too_weak_for_the_distance_cannot_reach() {
        // 10 rad to 5 rad on the turret with 1 V: 37 N m against ~5e4 kg m^2 takes far longer than 20 s.
        let f = judge(&section_vi(1.0, 1e9));
        assert!(f.reasons.contains(&Infeasible::TurretCannotReach), "{f:?}");
        assert!(f.t_min_s > 20.0, "{f:?}");
        // At its need it just can.
        let need = needs(&section_vi(1.0, 1e9))[0].v();
        let f = judge(&section_vi(need, 1e9));
        assert!(f.feasible && f.t_min_s <= 20.0, "{f:?} at {need} V");
    }

    #[test]
    fn a_tolerance_band_that_holds_the_vertical_does_not_excuse_holding_the_target() {
        // Target 5.24 rad (cos = 0.5) with the vertical 3 pi / 2 = 4.71 rad within bound + road: the barrel must
        // still be held at the target, half of gravity's peak (~1.35e5 V), not parked at the vertical (~0 V).
        let mut c = section_vi(1e9, 1e9);
        c.scenario.reference2 = Reference::Constant { value_rad: 5.24 };
        c.scenario.theta_hat0_rad[1] = 5.24;
        c.outcome.bound_rad = 0.5;
        c.scenario.road2.enabled = false;
        let need = needs(&c)[1].hold_v;
        let level = {
            let mut l = c.clone();
            l.scenario.reference2 = Reference::Constant { value_rad: 0.0 };
            needs(&l)[1].hold_v
        };
        assert!((need / level - 5.24f64.cos()).abs() < 0.01, "{need} V vs level {level} V");
    }

    #[test]
    fn back_emf_bounds_the_turret_s_reach() {
        // A damped inertia can never outrun f / c: covering d takes longer than d / v_inf, and the bound
        // tends to it for a long move; without damping it is no bound at all.
        let (f, j, c) = (100.0, 10.0, 50.0);
        let v_inf = f / c;
        let t = damped_reach_time_s(100.0, 0.0, f, j, c);
        assert!(t > 100.0 / v_inf && t < 100.0 / v_inf + j / c + 1e-9, "{t}");
        assert_eq!(damped_reach_time_s(100.0, 0.0, f, j, 0.0), 0.0);
        // A simulated move under that force (accelerating all the way) covers d no sooner.
        let (mut x, mut v, mut s) = (0.0f64, 0.0f64, 0.0f64);
        let dt = 1e-5;
        while x < 100.0 {
            v += (f - c * v) / j * dt;
            x += v * dt;
            s += dt;
        }
        assert!(s >= t - 1e-3, "simulated {s} < bound {t}");
        // Moving away first costs time.
        assert!(damped_reach_time_s(100.0, -1.0, f, j, c) > t);
        // On the Section VI turret the back-EMF, not the inertia, binds a long move: 15 rad at 300 V.
        let c = section_vi(300.0, 1e9);
        let ax = axes(&c)[0];
        let undamped = {
            let mut a = ax;
            a.damping_min_nm_s = 0.0;
            t_min_s(&a, 15.0, 15.0, 0.5, 300.0)
        };
        assert!(t_min_s(&ax, 15.0, 15.0, 0.5, 300.0) > undamped);
    }

    #[test]
    fn t_sure_is_an_upper_bound_on_a_simulated_worst_case_move() {
        // The worst-case axis: force U - disturbance on the largest inertia against the largest damping. A
        // bang-bang move that switches at t_sure's switch point arrives by t_sure; the bound is no lower bound.
        let mut ax = inertia(2.0);
        ax.inertia_max_kg_m2 = 3.0;
        ax.damping_max_nm_s = 1.5;
        ax.disturbance_nm = 10.0;
        let (u, target) = (100.0, 10.0);
        let t_sure = t_sure_s(&ax, target, target, 0.5, u);
        assert!(t_sure.is_finite() && t_sure > t_min_s(&ax, target, target, 0.5, u), "{t_sure}");
        // Simulate the worst plant under a time-optimal-ish law: full force until the braking distance at
        // f / j (damping ignored, so it brakes early enough) reaches the band's edge, then full braking.
        let (f, j, c) = (u - 10.0, 3.0, 1.5);
        let (mut x, mut v, mut t) = (0.0f64, 0.0f64, 0.0f64);
        let dt = 1e-5;
        while x < target - 0.5 {
            let braking = v > 0.0 && x + 0.5 * v * v / (f / j) >= target - 0.5;
            let force = if braking { -f } else { f };
            v += (force - c * v) / j * dt;
            x += v * dt;
            t += dt;
            if braking && v <= 0.0 {
                break;
            }
            assert!(t < 100.0);
        }
        assert!(x >= target - 0.5 - 1e-3 && t <= t_sure + 1e-3, "arrived at x {x} at {t} s, bound {t_sure} s");
        // No force left after the disturbance: never.
        assert_eq!(t_sure_s(&ax, target, target, 0.5, 9.0), f64::INFINITY);
        // Moving away first costs the stop.
        let mut away = ax;
        away.v0_rad_s = -1.0;
        assert!(t_sure_s(&away, target, target, 0.5, u) > t_sure);
        assert!(reach_margin_need_v(&ax, target, target, 0.5, 5.0) >= reach_need_v(&ax, target, target, 0.5, 5.0));
    }

    #[test]
    fn feasible_with_margin_asks_more_than_feasible_and_is_met_well_above_it() {
        // Section VI's turret move (10 -> 5 rad in 20 s) at its bare need is feasible, not with margin: the
        // margin takes the largest inertia and damping and the disturbance against the move.
        let need = needs(&section_vi(1.0, 1e9));
        assert!(need[0].margin_v() > need[0].v(), "{need:?}");
        let bare = judge(&section_vi(need[0].v(), 1e9));
        assert!(bare.feasible && !bare.feasible_margin, "{bare:?}");
        let roomy = judge(&section_vi(need[0].margin_v(), 1e9));
        assert!(roomy.feasible && roomy.feasible_margin, "{roomy:?}");
        assert_eq!(roomy.margin_need_v[0], need[0].margin_v());
        // The verdict's t_sure says the same in time: beyond the window at the bare need, within it at the
        // margin need; never below t_min.
        let window_s = section_vi(1.0, 1e9).outcome.settle_s;
        assert!(bare.t_sure_s > window_s && roomy.t_sure_s <= window_s, "{bare:?} {roomy:?}");
        assert!(bare.t_min_s <= bare.t_sure_s && roomy.t_min_s <= roomy.t_sure_s, "{bare:?} {roomy:?}");
        // An infeasible scenario is never feasible with margin.
        let weak = judge(&section_vi(need[0].v() * 0.5, 1e9));
        assert!(!weak.feasible && !weak.feasible_margin, "{weak:?}");
        let words = [bare.verdict_text(), roomy.verdict_text(), weak.verdict_text()];
        assert_eq!(words[..2], ["feasible, not with margin", "feasible with margin"]);
        assert_eq!(words[2], format!("infeasible ({})", weak.reason_text()), "{weak:?}");
    }

    #[test]
    fn a_turret_coasting_out_of_its_band_must_be_stopped() {
        // At its target but with the joint moving at 0.7 rad/s (a road that yaws the vehicle at that rate when
        // the turret starts still in base space): ~1e5 kg m^2 coasts on a 10 s time constant far out of the
        // band, and a 15 V motor (550 N m) cannot stop it in 20 s. Before, a start inside the band counted as
        // there, whatever its speed.
        let mut c = section_vi(15.0, 1e9);
        c.scenario.reference1 = Reference::Constant { value_rad: 5.0 };
        c.scenario.theta_hat0_rad[0] = 5.0;
        c.scenario.theta_hat_dot0_rad_s[0] = -0.7;
        c.scenario.road1.enabled = false;
        let f = judge(&c);
        assert!(f.reasons.contains(&Infeasible::TurretCannotReach), "{f:?}");
        assert!(!f.feasible_margin && f.t_min_s > 20.0, "{f:?}");
        // A motor that stops it within the band: the turret is there at once (t_min_s is the barrel's move).
        let turret_t_min = |c: &Config| {
            let ax = axes(c)[0];
            let n = needs(c)[0];
            t_min_s(&ax, n.ref_lo_rad, n.ref_hi_rad, c.outcome.bound_rad, c.controller.um_max_v)
        };
        c.controller.um_max_v = 1e6;
        let f = judge(&c);
        assert!(f.feasible && f.feasible_margin && turret_t_min(&c) == 0.0, "{f:?}");
        // At rest inside the band: there at once, whatever the limit.
        c.controller.um_max_v = 15.0;
        c.scenario.theta_hat_dot0_rad_s[0] = 0.0;
        assert_eq!(turret_t_min(&c), 0.0);
        // The damped stop: v' = -(f + c v) / j from v covers less than the undamped v^2 j / (2 f), more than 0.
        let (x, t) = damped_stop(1.0, 10.0, 100.0, 5.0);
        assert!(x > 0.0 && x < 0.5 * 100.0 / 10.0 && t > 0.0 && t < 10.0, "{x} {t}");
    }
}
