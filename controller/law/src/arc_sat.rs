//! Saturation-aware ARC (`controller.law = "arc-sat"`), derived in docs/arc-sat.md: desired compensation
//! (Yao's DCARC) on the generated reference, projected estimates, the robust feedback saturated to the budget
//! left after compensation (Hong & Yao's saturated DCARC), and adaptation blind to the error that saturation
//! itself causes (Karason & Annaswamy's augmented error).
//!
//! Per axis i (turret 1, barrel 2), with x_i'' = f_i(x) + B_i(theta_2) u_i + Delta_i:
//! - u_a,i = -f_i(x_d) / B_i(x_d): the nominal model evaluated on the desired state of the next hold interval,
//!   bounded a priori by the generator's limits (and cut to the actuator limit if the limit cannot hold it).
//! - u_i = sat_U(c_i + u_s,i), c_i = u_a,i - theta-hat_i / B_i cut to (1 - reserve) U (the feedback always
//!   keeps `feedback_reserve_frac` of the limit), u_s,i = -g_i s_i / B_i saturated to what c_i leaves,
//!   g_i = min(k_s,i (1 + alpha-hat), lambda_cap), on the state predicted one period ahead (the one-sample
//!   delay); s_i = e_i' + phi_i(e_i) with phi_i = lambda_i e_i near 0 and, beyond, the braking curve
//!   sqrt(2 a_i |e_i|) of the acceleration a_i the feedback's budget can give (proximate time-optimal servo).
//! - theta-hat_i' = Proj(gamma_i s~_i), alpha-hat' = Proj(k_alpha sum |s~_i| - k2 alpha-hat), with
//!   s~_i = s_i - s_Delta,i and s_Delta,i' = -g_i s_Delta,i + B_i (u_i - u_unsat,i) the part of s_i the clipping caused.
//!
//! The plan's costs use each axis' input gain as learned online from the model's prediction errors
//! ([`crate::gain_estimate`], docs/arc-sat.md item 11).
//!
//! Pure: its state is a few f64 (estimates, s_Delta, the last command and its prediction, the gain estimates);
//! [`ArcSatLaw::step`] allocates nothing.

use crate::gain_estimate::GainEstimator;
use crate::model::{MotionCosts, NominalModel};
use crate::shaping::{AxisLimits, ReferenceGenerator, rest_time_bound_s};
use crate::{Command, Measurement, flags};
use turret_config::{Config, LiveParams, ReferenceSample, live_bits};

/// The law's state and parameters.
#[derive(Debug, Clone, Copy)]
pub struct ArcSatLaw {
    model: NominalModel,
    costs: MotionCosts,
    generator: ReferenceGenerator,
    /// The generated reference of the coming period (stepped one period ahead, for the delay).
    next_ref: Option<[ReferenceSample; 2]>,
    period_s: f64,
    lambda_per_s: [f64; 2],
    k_s_per_s: [f64; 2],
    lambda_cap_per_s: f64,
    alpha_max: f64,
    k_alpha_per_rad: f64,
    k2: f64,
    theta_max_frac: [f64; 2],
    gamma_theta: [f64; 2],
    shaping_budget_frac: f64,
    feedback_reserve_frac: f64,
    surface_accel_frac: f64,
    /// The actuator budget [Um, Uc] the generator's limits come from (um_max_v, uc_max_v).
    budget_v: [f64; 2],
    /// Some(limits) when the actuators saturate (`controller.saturate`).
    saturation_v: Option<[f64; 2]>,
    /// theta-hat_i: lumped disturbance estimates, rad/s^2, |theta-hat_i| <= theta_max_i.
    theta_hat: [f64; 2],
    /// s_Delta,i: the part of s_i caused by clipping (the augmented error), rad/s.
    s_delta: [f64; 2],
    /// The command the plant holds over the current period (sent last update; 0 V before the first).
    u_prev_v: [f64; 2],
    /// The barrel's joint angles from where its plan is now to where its reference goes (rad), planned each
    /// update from the first on: the turret's acceleration bound is planned with its inertia over that range,
    /// not over every angle.
    barrel_path_rad: Option<BarrelPath>,
    road_share_frac: f64,
    /// Per axis, the volts following the road asks: a peak-hold of its acceleration and rate costs, decaying
    /// over ROAD_MEMORY_S.
    road_need_v: [f64; 2],
    /// Per axis, the share of the road the axis counters (1: stabilised in base space, the paper's aim; 0: it
    /// holds its joint and rides with the vehicle), low-passed over ROAD_KAPPA_S.
    kappa: [f64; 2],
    /// Per axis, the truth's input gain learned from the model's prediction errors (item 11): the plan's
    /// costs.
    gain_est: [GainEstimator; 2],
    /// `learn_gain`: sample the estimators (false: the plan keeps the model's gains).
    learn_gain: bool,
    /// What the last update predicted for the interval the plant is in now, to be checked by the next state.
    pending: Option<Prediction>,
}

/// The barrel's planned joint angles ([`ArcSatLaw::replan_path`]), rad.
#[derive(Debug, Clone, Copy, PartialEq)]
struct BarrelPath {
    /// From where its plan is now to where its reference goes: [lo, hi].
    lo_rad: f64,
    hi_rad: f64,
    /// The road the joint angles are taken off the base angles with.
    road_rad: f64,
    /// Where the barrel is (measured).
    joint_rad: f64,
}

/// One update's prediction of the hold interval that follows it ([`GainEstimator`]'s sample).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Prediction {
    t_s: f64,
    /// Base-space rates at t_s, rad/s.
    rate_rad_s: [f64; 2],
    /// The nominal base-space acceleration under the held command, rad/s^2.
    accel_rad_s2: [f64; 2],
    /// Per axis [B u, joint rate, 1 (the offset)].
    phi: [[f64; 3]; 2],
}

/// How long a road's peak demand is remembered, s (several periods of the slowest road, 0.2 rad/s).
pub const ROAD_MEMORY_S: f64 = 30.0;
/// Time constant of the road share kappa, s: a change of kappa moves the followed reference by (dkappa) x
/// road, so it must be slow against the loop.
pub const ROAD_KAPPA_S: f64 = 1.0;

/// Widening of the barrel's planned range for the road and the tracking error, rad: the turret's inertia is
/// taken at its largest over this much beyond the barrel's path.
pub const BARREL_PATH_MARGIN_RAD: f64 = 0.5;

/// Periods added to the turret's move bound for the filter's discretisation ([`rest_time_bound_s`]; the
/// filter was measured up to 16 periods past it).
pub const MOVE_SLACK_PERIODS: f64 = 20.0;

/// The angles a reference visits.
pub(crate) fn reference_range(r: &turret_config::Reference) -> (f64, f64) {
    use turret_config::Reference;
    match *r {
        Reference::Constant { value_rad } => (value_rad, value_rad),
        Reference::SmoothStep { from_rad, to_rad, .. } => (from_rad.min(to_rad), from_rad.max(to_rad)),
        Reference::Sine { offset_rad, amplitude_rad, .. } => {
            (offset_rad - amplitude_rad.abs(), offset_rad + amplitude_rad.abs())
        }
    }
}

/// One step's result besides the command: the next alpha-hat (projected).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcSatOutput {
    /// The command (u, alpha-hat used, x, theta_hat, reference, flags).
    pub command: Command,
    /// alpha-hat for the next update, in [0, alpha_max).
    pub alpha_hat_next: f64,
    /// theta-hat after this update.
    pub theta_hat: [f64; 2],
}

impl ArcSatLaw {
    /// The law of `config` (its `[controller.arc_sat]` table, the limits and the nominal model of `[plant]`).
    pub fn new(config: &Config) -> ArcSatLaw {
        let c = &config.controller;
        let a = &c.arc_sat;
        let model = NominalModel::from_config(&config.plant);
        let costs = model.motion_costs();
        let budget_v = [c.um_max_v, c.uc_max_v];
        let period_s = config.rt.period_s();
        let limits = costs.limits(budget_v, a.shaping_budget_frac);
        ArcSatLaw {
            model,
            costs,
            generator: ReferenceGenerator::new(
                [config.scenario.reference1, config.scenario.reference2],
                limits,
                period_s,
            ),
            next_ref: None,
            period_s,
            lambda_per_s: a.lambda_per_s,
            k_s_per_s: a.k_s_per_s,
            lambda_cap_per_s: c.lambda_cap_per_s,
            alpha_max: a.alpha_max,
            k_alpha_per_rad: a.k_alpha_per_rad,
            k2: c.k2,
            theta_max_frac: a.theta_max_frac,
            gamma_theta: a.gamma_theta_per_s2,
            shaping_budget_frac: a.shaping_budget_frac,
            feedback_reserve_frac: a.feedback_reserve_frac,
            surface_accel_frac: a.surface_accel_frac,
            budget_v,
            saturation_v: c.saturate.then_some(budget_v),
            theta_hat: [0.0; 2],
            s_delta: [0.0; 2],
            u_prev_v: [0.0; 2],
            barrel_path_rad: None,
            road_share_frac: a.road_share_frac,
            road_need_v: [0.0; 2],
            kappa: [1.0; 2],
            gain_est: [GainEstimator::new(period_s); 2],
            learn_gain: a.learn_gain,
            pending: None,
        }
    }

    /// The generator's bounds for the budget in force: the turret's acceleration with its inertia over the
    /// barrel's path once that is known (the worst case over every angle before), and its rate with the spin
    /// the cylinder can hold the barrel against along that path (item 12). Of the path, only the part the
    /// barrel's plan can reach while the turret's move lasts (item 13): the move's time bounded on the bounds
    /// of the whole path, which the part's can only raise. `costs` are the plan's
    /// ([`plan_costs`](Self::plan_costs)), which an update computes once for this and for the road.
    fn plan_limits(&self, costs: MotionCosts) -> [AxisLimits; 2] {
        let Some(path) = self.barrel_path_rad else { return self.limits_over(costs, None) };
        let whole = self.limits_over(costs, Some((path.lo_rad, path.hi_rad)));
        let (lo, hi) = self.barrel_reach_rad(self.turret_move_bound_s(whole[0]), whole[1]);
        let part = ((lo - path.road_rad).max(path.lo_rad), (hi - path.road_rad).min(path.hi_rad));
        let part = (part.0.min(path.joint_rad), part.1.max(path.joint_rad));
        // Not narrower (a reach beyond the path, a bound not finite): the whole path.
        let narrower = part.0 <= part.1 && (part.0 > path.lo_rad || part.1 < path.hi_rad);
        if !narrower {
            return whole;
        }
        self.limits_over(costs, Some(part))
    }

    /// The base angles the barrel's plan can visit over the next `horizon_s` under its bounds `limits`, rad:
    /// a smooth step it follows exactly, between where the step is now and where it is at the horizon (the
    /// quintic is monotone); otherwise as far as its rate and acceleration take it.
    fn barrel_reach_rad(&self, horizon_s: f64, limits: AxisLimits) -> (f64, f64) {
        use turret_config::Reference;
        let ((x, v), t_s) = self.generator.axis_state(1);
        let target = self.generator.targets()[1];
        if let (true, Reference::SmoothStep { .. }) = (self.generator.follows_exactly(1), target) {
            let (a, b) = (target.eval(t_s).theta_d_rad, target.eval(t_s + horizon_s).theta_d_rad);
            return (x.min(a).min(b), x.max(a).max(b));
        }
        let reach = (v.abs() * horizon_s + 0.5 * limits.a_max_rad_s2 * horizon_s * horizon_s)
            .min(v.abs().max(limits.v_max_rad_s) * horizon_s);
        (x - reach, x + reach)
    }

    /// The generator's bounds with the turret's inertia and spin taken over the barrel's joint angles `range`
    /// widened by BARREL_PATH_MARGIN_RAD (None: over every angle).
    fn limits_over(&self, costs: MotionCosts, range: Option<(f64, f64)>) -> [AxisLimits; 2] {
        let range = range.map(|(lo, hi)| (lo - BARREL_PATH_MARGIN_RAD, hi + BARREL_PATH_MARGIN_RAD));
        let mut costs = costs;
        if let Some((lo, hi)) = range {
            // Learned like the other costs: over the barrel's gain ratio.
            costs.barrel_v_per_turret_rad2_s2 =
                self.model.barrel_v_per_turret_rad2_s2_over(lo, hi) / self.plan_gain_ratio()[1];
        }
        let mut l = costs.limits(self.budget_v, self.shaping_budget_frac);
        if let Some((lo, hi)) = range {
            let v_per_a = self.model.turret_v_per_rad_s2_over(lo, hi).min(self.costs.turret_v_per_rad_s2);
            // The gain B_1 grows by the same ratio for acceleration and damping.
            let gain = self.costs.turret_v_per_rad_s2 / v_per_a;
            l[0].a_max_rad_s2 *= gain;
            l[0].damping_per_s *= gain;
        }
        l
    }

    /// How long the turret's plan may still move under bounds `limits` (or any above them), s: until its
    /// target's end, then to rest there ([`rest_time_bound_s`]), plus MOVE_SLACK_PERIODS for the filter's
    /// discretisation. Infinite for a sine, which never ends.
    fn turret_move_bound_s(&self, limits: AxisLimits) -> f64 {
        use turret_config::Reference;
        let ((x, v), t_s) = self.generator.axis_state(0);
        // The plan brakes on the bound in force: on the whole path's lower one, a plan braking late on the
        // higher would look unable to stop, and the move's bound (and the part of the path) would jump up.
        let brake_rad_s2 = self.generator.limits()[0].a_max_rad_s2;
        let slack_s = MOVE_SLACK_PERIODS * self.period_s;
        match self.generator.targets()[0] {
            Reference::Constant { value_rad } => rest_time_bound_s(value_rad - x, v, limits, brake_rad_s2) + slack_s,
            // Followed exactly, it ends with the step; else it is approached, or gone to straight from the
            // step's start.
            Reference::SmoothStep { to_rad, start_s, duration_s, .. } => {
                let ends_s = (start_s + duration_s - t_s).max(0.0);
                if self.generator.follows_exactly(0) {
                    ends_s + slack_s
                } else {
                    ends_s.max((start_s - t_s).max(0.0) + rest_time_bound_s(to_rad - x, v, limits, brake_rad_s2))
                        + slack_s
                }
            }
            Reference::Sine { .. } => f64::INFINITY,
        }
    }

    /// The barrel's path from its desired angle `from_rad` (base space) to its reference, in joint angles
    /// (the measured road `road_rad` taken off), and the bounds planned with it and the plan's `costs`.
    fn replan_path(&mut self, from_rad: f64, road_rad: f64, joint_rad: f64, costs: MotionCosts) {
        let (lo, hi) = reference_range(&self.generator.targets()[1]);
        self.barrel_path_rad = Some(BarrelPath {
            lo_rad: lo.min(from_rad) - road_rad,
            hi_rad: hi.max(from_rad) - road_rad,
            road_rad,
            joint_rad,
        });
        self.generator.set_limits(self.plan_limits(costs));
    }

    /// The motion costs the plan is made with: the nominal model's, with the gains the estimators have made
    /// significant (item 11).
    fn plan_costs(&self) -> MotionCosts {
        self.costs.scaled(self.plan_gain_ratio())
    }

    /// The truth's input gain over the model's that the plan uses, per axis (1 until the data say otherwise).
    pub fn plan_gain_ratio(&self) -> [f64; 2] {
        [self.gain_est[0].plan_ratio(), self.gain_est[1].plan_ratio()]
    }

    /// The generated reference of the coming period (None before the first update).
    pub fn generator_reference(&self) -> Option<[ReferenceSample; 2]> {
        self.next_ref
    }

    /// The generator's bounds in force.
    pub fn generator_limits(&self) -> [AxisLimits; 2] {
        self.generator.limits()
    }

    /// The known bound of theta-hat_i, rad/s^2: the fraction theta_max_frac of what the limit gives at least.
    pub fn theta_max(&self) -> [f64; 2] {
        [
            self.theta_max_frac[0] * self.budget_v[0] / self.costs.turret_v_per_rad_s2,
            self.theta_max_frac[1] * self.budget_v[1] / self.costs.barrel_v_per_rad_s2,
        ]
    }

    /// theta-hat now.
    pub fn theta_hat(&self) -> [f64; 2] {
        self.theta_hat
    }

    /// The share of the road each axis counters now, kappa_i in [0, 1] (1: all of it).
    pub fn road_share(&self) -> [f64; 2] {
        self.kappa
    }

    /// Live values: references (re-planned from the current desired state), cap, k2, limits.
    #[inline]
    pub(crate) fn apply(&mut self, p: &LiveParams) {
        if p.has(live_bits::REFERENCE1) {
            self.generator.retarget(0, p.references[0]);
        }
        if p.has(live_bits::REFERENCE2) {
            // The turret's bound follows the barrel's new path from the next update on.
            self.generator.retarget(1, p.references[1]);
        }
        if p.has(live_bits::K2) {
            self.k2 = p.k2;
        }
        if p.has(live_bits::LAMBDA_CAP) {
            self.lambda_cap_per_s = p.lambda_cap_per_s;
        }
        if p.has(live_bits::SATURATION) {
            self.budget_v = [p.um_max_v, p.uc_max_v];
            self.saturation_v = p.saturate.then_some(self.budget_v);
            self.generator.set_limits(self.plan_limits(self.plan_costs()));
        }
    }

    /// One update at measurement `m` with alpha-hat `alpha_hat`: the command for the next hold interval and
    /// the projected next estimates. The state is changed only through the returned values' bookkeeping
    /// ([`commit`](Self::commit)), so a non-finite result leaves the law as it was.
    #[inline]
    pub fn step(&self, m: &Measurement, alpha_hat: f64) -> (ArcSatOutput, ArcSatLaw) {
        let mut next = *self;
        let t = self.period_s;
        let theta_hat_rad = [m.theta_rad[0] + m.theta_bar_rad[0], m.theta_rad[1] + m.theta_bar_rad[1]];
        let theta_hat_dot =
            [m.theta_dot_rad_s[0] + m.theta_bar_dot_rad_s[0], m.theta_dot_rad_s[1] + m.theta_bar_dot_rad_s[1]];
        // The last prediction against this state (item 11): one sample per estimator, when exactly one period
        // has passed (a dropped state spans two commands, and is skipped).
        if let Some(p) = self.pending.filter(|p| self.learn_gain && ((m.t_s - p.t_s) / t).round() == 1.0) {
            for i in 0..2 {
                let y = (theta_hat_dot[i] - p.rate_rad_s[i]) / t - p.accel_rad_s2[i];
                next.gain_est[i].sample(y, p.phi[i]);
            }
        }
        // The generated reference now (r_k) and over the hold interval of this command (r_k+1).
        let start = [(theta_hat_rad[0], theta_hat_dot[0]), (theta_hat_rad[1], theta_hat_dot[1])];
        let r_now = match self.next_ref {
            Some(r) => r,
            // The first update: the plan starts where the plant is, its first sample already under the turret's
            // bound along the barrel's path from there (under the bound over every angle, a smooth step the
            // path's bound can follow was not locked from the start, and the plan then ran ahead of it).
            None => {
                next.generator.start_at(m.t_s, start);
                next.replan_path(start[1].0, m.theta_bar_rad[1], m.theta_rad[1], next.plan_costs());
                next.generator.step(m.t_s, start)
            }
        };
        // The turret's bound from its inertia along the barrel's path from where its plan is now (item 9): the
        // path only shrinks as the barrel goes, so the bound the turret brakes on never falls below the one it
        // planned with (a window around the barrel's angle now bounded more scenarios, but let the turret of
        // examples/actuator-limits.toml overshoot by 2.7 rad when the barrel reached a heavier angle).
        let costs = next.plan_costs();
        next.replan_path(r_now[1].theta_d_rad, m.theta_bar_rad[1], m.theta_rad[1], costs);
        let mut r_next = next.generator.step(m.t_s + t, start);
        next.next_ref = Some(r_next);
        // The road each axis can afford to counter: what following the road costs (its acceleration and rate
        // through the nominal model's worst case), against what the compensation's share of the limit leaves
        // beside the plan's motion now (and the barrel's gravity at worst), and never less than
        // road_share_frac of the limit. The part it cannot afford the axis rides with the vehicle: it follows
        // theta_d + (1 - kappa) road, so the base-space error is at most that part of the road, instead of a
        // saturated fight that opens the loop.
        let mut r_now = r_now;
        if let Some(limit) = self.saturation_v {
            let cost = [
                (costs.turret_v_per_rad_s2, costs.turret_v_per_rad_s),
                (costs.barrel_v_per_rad_s2, costs.barrel_v_per_rad_s),
            ];
            let hold = [0.0, costs.barrel_gravity_v];
            let decay = (-t / ROAD_MEMORY_S).exp();
            for i in 0..2 {
                // Volts of a motion (acceleration, rate) on axis i at the plan's costs: the road's, the plan's.
                let volts = |accel: f64, rate: f64| accel.abs() * cost[i].0 + rate.abs() * cost[i].1;
                let need = volts(m.theta_bar_ddot_rad_s2[i], m.theta_bar_dot_rad_s[i]);
                next.road_need_v[i] = need.max(self.road_need_v[i] * decay);
                let plan_use = volts(r_now[i].theta_d_ddot_rad_s2, r_now[i].theta_d_dot_rad_s) + hold[i];
                let idle = (1.0 - self.feedback_reserve_frac) * limit[i] - plan_use;
                let afford = idle.max(self.road_share_frac * limit[i]);
                let target = if next.road_need_v[i] > afford { afford / next.road_need_v[i] } else { 1.0 };
                next.kappa[i] = self.kappa[i] + (t / ROAD_KAPPA_S) * (target - self.kappa[i]);
                let ride = 1.0 - next.kappa[i];
                for r in [&mut r_now, &mut r_next] {
                    r[i].theta_d_rad += ride * m.theta_bar_rad[i];
                    r[i].theta_d_dot_rad_s += ride * m.theta_bar_dot_rad_s[i];
                    r[i].theta_d_ddot_rad_s2 += ride * m.theta_bar_ddot_rad_s2[i];
                }
            }
        }

        // The nominal model at the measured state: errors, input gains, and the drift under the last command.
        let now = self.model.terms(m, &r_now);
        let b = [now.b12, now.b22];
        let x_ddot = self.model.predict_x_ddot(&now, self.u_prev_v);
        next.pending = Some(Prediction {
            t_s: m.t_s,
            rate_rad_s: theta_hat_dot,
            // x_i'' is relative to r_k's acceleration; the base-space acceleration adds it back.
            accel_rad_s2: [x_ddot[0] + r_now[0].theta_d_ddot_rad_s2, x_ddot[1] + r_now[1].theta_d_ddot_rad_s2],
            phi: [
                [b[0] * self.u_prev_v[0], m.theta_dot_rad_s[0], 1.0],
                [b[1] * self.u_prev_v[1], m.theta_dot_rad_s[1], 1.0],
            ],
        });

        // Desired compensation: the nominal model on the desired state of the next interval (the measured road).
        let mut md = *m;
        for i in 0..2 {
            md.theta_rad[i] = r_next[i].theta_d_rad - m.theta_bar_rad[i];
            md.theta_dot_rad_s[i] = r_next[i].theta_d_dot_rad_s - m.theta_bar_dot_rad_s[i];
        }
        let des = self.model.terms(&md, &r_next);
        let u_a = [-des.drift12 / des.b12, -des.drift22 / des.b22];
        // With limits, the compensation never takes the feedback's reserve: a desired motion the actuator
        // cannot carry (the road's acceleration on the turret, say) is followed as far as it can be, and the
        // feedback keeps the budget to hold the error (without it, the feedback would be left nothing and the
        // loop would run open).
        let comp_unsat = [u_a[0] - self.theta_hat[0] / b[0], u_a[1] - self.theta_hat[1] / b[1]];
        let mut comp = comp_unsat;
        let mut accel_fb = [f64::INFINITY; 2];
        for i in 0..2 {
            if let Some(limit) = self.saturation_v {
                let cap = (1.0 - self.feedback_reserve_frac) * limit[i];
                comp[i] = comp[i].clamp(-cap, cap);
                accel_fb[i] = self.surface_accel_frac * b[i].abs() * (limit[i] - comp[i].abs());
            }
        }

        // Predicted base-space state at t_k+1 (the command acts from then on: the one-sample delay), with the
        // estimated disturbance; errors against r_k+1, and the sliding variable on them.
        let mut s = [0.0; 2];
        let mut e_next = [0.0; 2];
        for i in 0..2 {
            // x_i'' is relative to r_k's acceleration; the base-space acceleration adds it back.
            let acc = x_ddot[i] + r_now[i].theta_d_ddot_rad_s2 + self.theta_hat[i];
            let th = theta_hat_rad[i] + t * theta_hat_dot[i] + 0.5 * t * t * acc;
            let thd = theta_hat_dot[i] + t * acc;
            e_next[i] = th - r_next[i].theta_d_rad;
            s[i] = (thd - r_next[i].theta_d_dot_rad_s) + surface(e_next[i], self.lambda_per_s[i], accel_fb[i]);
        }

        let mut flags = 0;
        let mut u_v = [0.0; 2];
        let mut u_unsat = [0.0; 2];
        let mut gain = [0.0; 2];
        for i in 0..2 {
            gain[i] = self.k_s_per_s[i] * (1.0 + alpha_hat);
            if gain[i] > self.lambda_cap_per_s {
                gain[i] = self.lambda_cap_per_s;
                flags |= flags::GAIN_CAPPED;
            }
            let u_s = -gain[i] * s[i] / b[i];
            u_unsat[i] = comp_unsat[i] + u_s;
            u_v[i] = match self.saturation_v {
                Some(limit) => {
                    let l = limit[i];
                    // The robust feedback gets the budget the compensation left, on either side. (The outer
                    // clamp only absorbs the rounding of comp + (l - comp).)
                    let u = (comp[i] + u_s.clamp(-l - comp[i], l - comp[i])).clamp(-l, l);
                    if u != u_unsat[i] {
                        flags |= flags::SATURATED;
                    }
                    u
                }
                None => u_unsat[i],
            };
        }

        // Adaptation on the saturation-free error s~ = s - s_Delta (Karason & Annaswamy).
        let mut s_tilde = [0.0; 2];
        for i in 0..2 {
            s_tilde[i] = s[i] - self.s_delta[i];
            next.s_delta[i] = self.s_delta[i] + t * (-gain[i] * self.s_delta[i] + b[i] * (u_v[i] - u_unsat[i]));
        }
        let theta_max = self.theta_max();
        for i in 0..2 {
            // Discontinuous projection (Yao): the estimate stays in its known set [-theta_max, theta_max].
            next.theta_hat[i] =
                (self.theta_hat[i] + t * self.gamma_theta[i] * s_tilde[i]).clamp(-theta_max[i], theta_max[i]);
        }
        let rate = self.k_alpha_per_rad * (s_tilde[0].abs() + s_tilde[1].abs()) - self.k2 * alpha_hat;
        let alpha_hat_next = project_alpha(alpha_hat, rate, t, self.alpha_max);
        next.u_prev_v = u_v;

        let command = Command { u_v, alpha_hat, x: now.x, theta_hat_rad, flags, reference: r_now };
        (ArcSatOutput { command, alpha_hat_next, theta_hat: next.theta_hat }, next)
    }
}

/// The sliding surface's position term phi(e): lambda e in the linear zone |e| <= e_l = a / (2 lambda^2),
/// and beyond it sign(e) (sqrt(2 a |e|) - a / (2 lambda)), the braking curve of acceleration `a`, joined with
/// value and slope continuous (Workman's proximate time-optimal servo). Held at s = 0 the error then decays
/// along a curve the feedback's acceleration can follow, instead of the line e' = -lambda e that a saturated
/// actuator cannot follow from a large error (which turns the loop into a limit cycle). `a` infinite (no
/// limits) is the line everywhere.
#[inline]
pub fn surface(e: f64, lambda: f64, a: f64) -> f64 {
    let e_l = a / (2.0 * lambda * lambda);
    if e.abs() <= e_l { lambda * e } else { e.signum() * ((2.0 * a * e.abs()).sqrt() - a / (2.0 * lambda)) }
}

/// alpha-hat advanced by `rate` over `t` and projected into [0, alpha_max): growth is scaled by the room left,
/// alpha + (alpha_max - alpha)(1 - exp(-t rate / alpha_max)), so it approaches alpha_max smoothly and never
/// reaches it for a finite rate; decay stops at 0.
#[inline]
pub fn project_alpha(alpha: f64, rate: f64, t: f64, alpha_max: f64) -> f64 {
    if rate > 0.0 {
        let room = (alpha_max - alpha).max(0.0);
        let grown = alpha + room * -(-t * rate / alpha_max).exp_m1();
        // exp_m1 saturates at -1 for a huge rate: alpha_max itself; keep one ulp inside.
        grown.min(f64::from_bits(alpha_max.to_bits() - 1))
    } else {
        (alpha + t * rate).max(0.0)
    }
}

#[cfg(test)]
mod part_oracle;
#[cfg(test)]
mod step_oracle;
