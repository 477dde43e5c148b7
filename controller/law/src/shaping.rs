//! Reference shaping: a trajectory generator between the user's reference and the law, so the law is asked
//! only for motions its actuators can deliver (docs/arc-sat.md, "The trajectory generator").
//!
//! Each axis is the discrete-time nonlinear tracking filter of Zanasi, Guarino Lo Bianco and Tonielli
//! ("Nonlinear filters for the generation of smooth trajectories", Automatica 2000): a double integrator
//! whose acceleration is chosen each sample by a closed-form sliding rule, time-optimal in discrete time
//! under |theta_d''| <= a_max and |theta_d'| <= v_max, and tracking a moving target (r, r'). Hand-written
//! because it is a dozen flops a sample with no state beyond (theta_d, theta_d'): nothing to allocate, so it
//! runs on the RT thread, and a changed target is re-planned from the current desired state by construction
//! (the filter's state is the desired state). `rsruckig` plans full jerk-limited profiles but allocates in
//! its planner, so it could only plan off the RT thread when a target changes; the filter needs no planner.
//!
//! Pure and `Copy`: no allocation, no clock; its state is a function of the targets it was stepped with, so a
//! replay that feeds the same measurements reproduces it bit for bit.

use turret_config::{Reference, ReferenceSample};

/// Velocity and acceleration bounds of one axis' generated reference.
///
/// A damped axis (the turret: its back-EMF and friction cost volts in proportion to its rate) has less
/// acceleration the faster it moves: speeding up is bounded by a_max - damping |theta_d'|, while braking,
/// which the damping helps, keeps a_max. This is the actuator's own curve (B (U - k_v |v|)), so the plan
/// accelerates at the full budget from rest instead of splitting it into a constant acceleration and a rate
/// (the turret's time constant J / c is ~10 s: a constant-acceleration plan under it moved at half the speed
/// the limit allows).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisLimits {
    /// |theta_d'| <= v_max_rad_s (rad/s, > 0).
    pub v_max_rad_s: f64,
    /// |theta_d''| <= a_max_rad_s2 (rad/s^2, > 0).
    pub a_max_rad_s2: f64,
    /// Acceleration lost per unit rate while speeding up (1/s, >= 0; 0 for an undamped axis).
    pub damping_per_s: f64,
}

impl AxisLimits {
    /// Bounds of an undamped axis.
    pub fn undamped(v_max_rad_s: f64, a_max_rad_s2: f64) -> AxisLimits {
        AxisLimits { v_max_rad_s, a_max_rad_s2, damping_per_s: 0.0 }
    }

    /// The acceleration available to speed up from rate `v_rad_s`.
    #[inline]
    pub fn speed_up_rad_s2(&self, v_rad_s: f64) -> f64 {
        (self.a_max_rad_s2 - self.damping_per_s * v_rad_s.abs()).max(0.0)
    }
}

/// One axis of the generator: the filter's state (theta_d, theta_d') and its bounds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisShaper {
    limits: AxisLimits,
    period_s: f64,
    theta_d_rad: f64,
    theta_d_dot_rad_s: f64,
    locked: bool,
    /// A smooth step beyond the bounds: its move to the end has begun ([`ReferenceGenerator`]).
    moving: bool,
}

impl AxisShaper {
    /// A shaper at rest at `start_rad` with the given bounds, stepped every `period_s`.
    pub fn new(limits: AxisLimits, period_s: f64, start_rad: f64) -> AxisShaper {
        AxisShaper { limits, period_s, theta_d_rad: start_rad, theta_d_dot_rad_s: 0.0, locked: false, moving: false }
    }

    /// Restarts the filter from a desired state (angle, rate), e.g. the measured one at the first update.
    pub fn reset(&mut self, theta_d_rad: f64, theta_d_dot_rad_s: f64) {
        self.theta_d_rad = theta_d_rad;
        self.theta_d_dot_rad_s = theta_d_dot_rad_s;
    }

    /// New bounds from the next step on; the state is kept (bumpless).
    pub fn set_limits(&mut self, limits: AxisLimits) {
        self.limits = limits;
    }

    /// The bounds in force.
    pub fn limits(&self) -> AxisLimits {
        self.limits
    }

    /// The desired state now: theta_d, theta_d' (theta_d'' of the last step is not kept).
    pub fn state(&self) -> (f64, f64) {
        (self.theta_d_rad, self.theta_d_dot_rad_s)
    }

    /// One sample: the acceleration held over [t_k, t_k+T) toward `target` (its angle and rate), and the
    /// state advanced by it. Returns theta_d, theta_d' at t_k and that acceleration as theta_d''.
    #[inline]
    pub fn step(&mut self, target: &ReferenceSample) -> ReferenceSample {
        self.step_with(target, 0.0, 0.0)
    }

    /// One sample toward a target whose own acceleration (fed forward) stays within `peak_rad_s2` of the
    /// bound: the sliding rule closes the error on what is left, a_max - peak, so the filter follows the
    /// target exactly instead of chasing it bang-bang.
    #[inline]
    pub fn step_fed(&mut self, target: &ReferenceSample, peak_rad_s2: f64) -> ReferenceSample {
        self.step_with(target, target.theta_d_ddot_rad_s2, peak_rad_s2)
    }

    #[inline]
    fn step_with(&mut self, target: &ReferenceSample, ff_rad_s2: f64, peak_rad_s2: f64) -> ReferenceSample {
        let t = self.period_s;
        let a_max = self.limits.a_max_rad_s2;
        // The generator's peaks are at most LOCK_FRAC of a_max; the floor keeps a caller's larger peak from
        // leaving the sliding rule no bound at all.
        let u_max = (a_max - peak_rad_s2).max(0.05 * a_max);
        let v_max = self.limits.v_max_rad_s;
        let tu = t * u_max;
        let (x, xd) = (self.theta_d_rad, self.theta_d_dot_rad_s);
        let e = x - target.theta_d_rad;
        let ed = xd - target.theta_d_dot_rad_s;
        // Zanasi's sliding variable in the normalised coordinates of the discrete double integrator.
        let z = (e / t + ed / 2.0) / tu;
        let zd = ed / tu;
        let m = ((1.0 + (1.0 + 8.0 * z.abs()).sqrt()) / 2.0).floor();
        let sigma = zd + z / m + (m - 1.0) / 2.0 * sign(z);
        // No acceleration that would push |theta_d'| beyond v_max (the gate of the velocity-bounded filter).
        let gate = if xd * sign(sigma) + v_max - tu > 0.0 { 1.0 } else { 0.0 };
        let mut a = (ff_rad_s2 - u_max * sigma.clamp(-1.0, 1.0) * gate).clamp(-a_max, a_max);
        if a * xd > 0.0 {
            // Speeding up: what the damping leaves (braking keeps u_max, which the damping only helps).
            let up = self.limits.speed_up_rad_s2(xd);
            a = a.clamp(-up, up);
        }
        if !a.is_finite() {
            // A non-finite target: hold the desired state rather than publish NaN downstream.
            a = 0.0;
        }
        let xd1 = xd + t * a;
        let out = ReferenceSample { theta_d_rad: x, theta_d_dot_rad_s: xd, theta_d_ddot_rad_s2: a };
        if xd1.is_finite() {
            self.theta_d_rad = x + 0.5 * t * (xd + xd1);
            self.theta_d_dot_rad_s = xd1;
        }
        out
    }
}

/// sign with sign(0) = 0, as the filter's formulas use it.
#[inline]
fn sign(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Both axes: the user's references ([`Reference`]) shaped into what the actuators can follow.
///
/// API for every caller (the arc-sat law, and any shell that routes live reference changes through it):
/// [`new`](Self::new) with the bounds, [`retarget`](Self::retarget) when a reference changes (the plan starts
/// again from the current desired state), [`step`](Self::step) once per control period returning theta_d,
/// theta_d', theta_d'' per axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceGenerator {
    targets: [Reference; 2],
    axes: [AxisShaper; 2],
    started: bool,
    period_s: f64,
    last_t_s: f64,
}

/// The most periods a step catches up on one by one ([`ReferenceGenerator::step`]); beyond, the filter closes
/// the rest as it closes any error. 64 steps of two axes are a few microseconds.
pub const MAX_CATCH_UP_PERIODS: usize = 64;

impl ReferenceGenerator {
    /// A generator for `targets` with per-axis bounds, stepped every `period_s`. It starts at the state
    /// handed to the first [`step`](Self::step) (`start`), so the first desired state is where the plant is.
    pub fn new(targets: [Reference; 2], limits: [AxisLimits; 2], period_s: f64) -> ReferenceGenerator {
        ReferenceGenerator {
            targets,
            axes: [AxisShaper::new(limits[0], period_s, 0.0), AxisShaper::new(limits[1], period_s, 0.0)],
            started: false,
            period_s,
            last_t_s: 0.0,
        }
    }

    /// A new user reference for `axis` (0 turret, 1 barrel), followed from the current desired state.
    pub fn retarget(&mut self, axis: usize, target: Reference) {
        self.targets[axis] = target;
        self.axes[axis].locked = false;
        self.axes[axis].moving = false;
    }

    /// New bounds (e.g. after an actuator limit changed); the desired state is kept.
    pub fn set_limits(&mut self, limits: [AxisLimits; 2]) {
        self.axes[0].set_limits(limits[0]);
        self.axes[1].set_limits(limits[1]);
    }

    /// The bounds in force, per axis.
    pub fn limits(&self) -> [AxisLimits; 2] {
        [self.axes[0].limits(), self.axes[1].limits()]
    }

    /// The user references being followed.
    pub fn targets(&self) -> [Reference; 2] {
        self.targets
    }

    /// Starts the plan at `start` (angle, rate per axis) at model time `t_s` before its first
    /// [`step`](Self::step), so bounds can be set from where it starts; that step, at the same `t_s`, then
    /// samples from there. (Without it, the first step starts the plan itself.)
    pub fn start_at(&mut self, t_s: f64, start: [(f64, f64); 2]) {
        self.axes[0].reset(start[0].0, start[0].1);
        self.axes[1].reset(start[1].0, start[1].1);
        self.started = true;
        self.last_t_s = t_s;
    }

    /// The desired state of `axis` now (theta_d, theta_d') and the model time it was last stepped at.
    pub fn axis_state(&self, axis: usize) -> ((f64, f64), f64) {
        (self.axes[axis].state(), self.last_t_s)
    }

    /// Whether `axis` follows its target exactly ([`lockable`]: a smooth step as given, a sine at LOCK_FRAC of
    /// the bounds) from its next step on: locked, or within the tolerance that locks it there.
    pub fn follows_exactly(&self, axis: usize) -> bool {
        let a = &self.axes[axis];
        let Some(lock) = lockable(&self.targets[axis], a.limits()) else { return false };
        a.locked || lock.caught(a.state(), &lock.approach.eval(self.last_t_s))
    }

    /// One period at model time `t_s`: the shaped theta_d, theta_d', theta_d'' of both axes. `start`
    /// (angle, rate per axis) seeds the desired state on the first call only. When `t_s` is more than one
    /// period after the last step (a dropped state), the periods between are stepped first, up to
    /// MAX_CATCH_UP_PERIODS, so the plan stays on the targets' clock: closed at once, a period's lag on a
    /// moving target made the filter's sliding rule ask up to a_max for one sample (seed 1, scenario 990:
    /// 829 rad/s^2 of the barrel's plan after one dropped state, which the law followed with -1e8 V).
    #[inline]
    pub fn step(&mut self, t_s: f64, start: [(f64, f64); 2]) -> [ReferenceSample; 2] {
        if !self.started {
            self.axes[0].reset(start[0].0, start[0].1);
            self.axes[1].reset(start[1].0, start[1].1);
            self.started = true;
        } else {
            let periods = ((t_s - self.last_t_s) / self.period_s).round();
            // NaN and a step back in time compare false: no catching up.
            let skipped = if periods > 1.0 { (periods - 1.0).min(MAX_CATCH_UP_PERIODS as f64) as usize } else { 0 };
            for j in (1..=skipped).rev() {
                let t = t_s - j as f64 * self.period_s;
                self.step_axis(0, t);
                self.step_axis(1, t);
            }
        }
        self.last_t_s = t_s;
        [self.step_axis(0, t_s), self.step_axis(1, t_s)]
    }

    /// One axis' sample. A target the filter can follow exactly once it has caught up ([`lockable`]) is
    /// approached as [`followable`] gives it (the filter alone chases a moving target bang-bang, without its
    /// acceleration); once the filter is within LOCK_TOL of it the axis is locked and follows it with its
    /// acceleration fed forward (a sine at LOCK_FRAC of the bounds), until the target changes. A smooth step
    /// beyond the bounds is replaced by its end once half the time it leaves the plan to spare has passed
    /// (from its start, when it leaves none); a constant is stepped as given.
    #[inline]
    fn step_axis(&mut self, i: usize, t_s: f64) -> ReferenceSample {
        let axis = &mut self.axes[i];
        let l = axis.limits();
        let target = self.targets[i];
        let lock = lockable(&target, l);
        let approach = match (target, lock) {
            (_, Some(lock)) => lock.approach.eval(t_s),
            // A smooth step beyond the bounds: straight to its end, time-optimally. Chased as it moves, the filter
            // overshot it (seed 2, scenario 883: a 9.9 rad step in 0.61 s asking 156 rad/s^2 of 85 was passed
            // by 4.4 rad). The move begins once half the time the step leaves beyond what the move needs has
            // passed, so the plan lags the step and then leads it, centred on it, instead of leading it all the
            // way from its start (the error against the user's step, S_e, was up to 3x the paper's law's).
            (Reference::SmoothStep { from_rad, to_rad, start_s, duration_s }, None) => {
                let elapsed_s = t_s - start_s;
                if !axis.moving && elapsed_s >= 0.0 {
                    let (x, v) = axis.state();
                    let need_s = rest_time_bound_s(to_rad - x, v, l, l.a_max_rad_s2);
                    axis.moving = elapsed_s >= 0.5 * (duration_s - need_s);
                }
                Reference::Constant { value_rad: if axis.moving { to_rad } else { from_rad } }.eval(t_s)
            }
            // A constant: held exactly as given.
            _ => target.eval(t_s),
        };
        // Bounds that no longer admit the lock (a limit changed) release it.
        axis.locked &= lock.is_some();
        if let Some(lock) = lock {
            if !axis.locked {
                axis.locked = lock.caught(axis.state(), &approach);
            }
            if axis.locked {
                return axis.step_fed(&lock.held.eval(t_s), lock.peak_rad_s2);
            }
        }
        axis.step(&approach)
    }
}

/// What a locked axis follows ([`lockable`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lock {
    /// The reference approached until caught ([`followable`] of the target).
    pub approach: Reference,
    /// The reference held once locked.
    pub held: Reference,
    /// Its peak acceleration plus the damping's share at its peak rate, rad/s^2 (< a_max).
    pub peak_rad_s2: f64,
    /// Caught up: within this of the approached reference in angle, rad ...
    pub tol_rad: f64,
    /// ... and in rate, rad/s.
    pub tol_rad_s: f64,
}

impl Lock {
    /// Whether a desired state (angle, rate) has caught the approached reference's sample `approach`: within
    /// both tolerances.
    #[inline]
    pub fn caught(&self, (x, xd): (f64, f64), approach: &ReferenceSample) -> bool {
        (x - approach.theta_d_rad).abs() <= self.tol_rad && (xd - approach.theta_d_dot_rad_s).abs() <= self.tol_rad_s
    }
}

/// Peak rate and acceleration of the quintic smooth step per unit span: 15/8 / T and 10/sqrt(3) / T^2.
const SMOOTH_STEP_PEAK_RATE: f64 = 1.875;
const SMOOTH_STEP_PEAK_ACCEL: f64 = 5.773_502_691_896_258;

/// The reference an axis locks onto under `limits`, if any: a sine at LOCK_FRAC of the bounds (approached at
/// FOLLOW_FRAC), or a smooth step whose own peaks are within LOCK_FRAC of them (followed as given; the
/// generator takes one that asks more straight to its end). A constant needs no lock: the filter holds it
/// exactly.
#[inline]
pub fn lockable(target: &Reference, limits: AxisLimits) -> Option<Lock> {
    match *target {
        Reference::Sine { .. } => {
            let approach = followable_share(target, limits, FOLLOW_FRAC);
            let (approach_amp, w) = sine_amplitude_freq(&approach);
            let held = followable_share(target, limits, LOCK_FRAC);
            let (amp, _) = sine_amplitude_freq(&held);
            Some(Lock {
                approach,
                held,
                peak_rad_s2: amp * (w * w + limits.damping_per_s * w),
                tol_rad: LOCK_TOL * approach_amp,
                tol_rad_s: LOCK_TOL * approach_amp * w,
            })
        }
        Reference::SmoothStep { from_rad, to_rad, duration_s, .. } => {
            let span = (to_rad - from_rad).abs();
            let v = SMOOTH_STEP_PEAK_RATE * span / duration_s;
            let a = SMOOTH_STEP_PEAK_ACCEL * span / (duration_s * duration_s) + limits.damping_per_s * v;
            (v <= LOCK_FRAC * limits.v_max_rad_s && a <= LOCK_FRAC * limits.a_max_rad_s2).then_some(Lock {
                approach: *target,
                held: *target,
                peak_rad_s2: a,
                tol_rad: LOCK_TOL * 0.5 * span,
                tol_rad_s: LOCK_TOL * v,
            })
        }
        Reference::Constant { .. } => None,
    }
}

/// A sine's |amplitude| and |frequency| ((0, 0) for the other kinds).
fn sine_amplitude_freq(r: &Reference) -> (f64, f64) {
    match *r {
        Reference::Sine { amplitude_rad, freq_rad_s, .. } => (amplitude_rad.abs(), freq_rad_s.abs()),
        _ => (0.0, 0.0),
    }
}

/// Of the bounds' rate and acceleration, the share a moving target may use: the filter tracks a target
/// within its bounds exactly once it has caught up, and needs the rest to catch up and correct its phase.
/// 0.7, chosen on the campaign (2026-12-24, seeds 1 and 2, margin-feasible scenarios bounded at 0.5 / 0.6 /
/// 0.7 / 0.8: 498 / 500 / 500 / 495 of 514 on seed 1; 0.7 and 0.8 on seed 2: 522 and 520 of 539): at 0.8 a
/// sine near the bound kept the filter in a bang-bang orbit ~40 % larger than the sine (seed 1, scenario 813:
/// 0.62 rad at 1.06 rad/s on a damped turret, planned as 0.88 rad).
pub const FOLLOW_FRAC: f64 = 0.7;

/// Of the bounds, the share a sine may use once the filter has caught up with it (locked,
/// `ReferenceGenerator`): its acceleration is fed forward, so the filter follows it exactly instead of chasing
/// it, and the sliding rule closes what is left on the remaining 10 % of a_max. Chosen on the campaign
/// (2026-12-24, seeds 1 and 2, margin-feasible scenarios bounded at 0.8 / 0.9 / 0.95: 502 / 503 / 504 of 514
/// and 527 / 531 / 531 of 539; without the lock, at 0.7, 501 and 527).
pub const LOCK_FRAC: f64 = 0.9;

/// Caught up: within this share of the approach sine's amplitude in angle, and of its peak rate in rate.
const LOCK_TOL: f64 = 0.05;

/// The part of `target` the filter can follow under `limits`: a sine whose peak rate A w or acceleration
/// A w^2 is beyond FOLLOW_FRAC of the bounds is followed at the largest amplitude within them (same offset,
/// frequency and phase: of the sines of that frequency, the one closest to the target in the worst case).
/// A target whose acceleration the filter cannot match makes it chase in a growing orbit (measured: a
/// 0.51 rad sine at 1.4 rad/s against a 0.3 rad/s^2 bound drove the plan 3.3 rad past the sine's peak), so
/// the plan follows a smaller motion it can hold. Set-points and smooth steps are left as given (the generator
/// follows a smooth step within its bounds exactly, [`lockable`], and goes straight to the end of one beyond
/// them).
#[inline]
pub fn followable(target: &Reference, limits: AxisLimits) -> Reference {
    followable_share(target, limits, FOLLOW_FRAC)
}

/// [`followable`] at a share `frac` of the bounds.
#[inline]
fn followable_share(target: &Reference, limits: AxisLimits, frac: f64) -> Reference {
    match *target {
        Reference::Sine { offset_rad, amplitude_rad, freq_rad_s, phase_rad } => {
            let w = freq_rad_s.abs();
            // Peak acceleration plus the damping's share at peak rate within the share of a_max (peaks a
            // quarter period apart, so this is conservative).
            let a = amplitude_rad
                .abs()
                .min(frac * limits.v_max_rad_s / w)
                .min(frac * limits.a_max_rad_s2 / (w * w + limits.damping_per_s * w));
            // w = 0 gives infinite bounds above (a constant): the amplitude as given.
            Reference::Sine { offset_rad, amplitude_rad: a.copysign(amplitude_rad), freq_rad_s, phase_rad }
        }
        other => other,
    }
}

/// An upper bound on the time the filter takes to bring an axis from rate `v_rad_s` to rest at a fixed
/// target `d_rad` ahead of it, speeding up under `limits` and braking at `brake_rad_s2` (at least
/// `limits.a_max_rad_s2` counts; a plan under larger bounds brakes harder), s; infinite for bounds that cannot
/// move it. Below v_c = min(v_max, a_max / (2 damping)) the axis can always speed up at a = a_max -
/// damping v_c, so the time-optimal profile of a double integrator that speeds up at a, brakes at b and cruises
/// at v_c is one it can fly: brake to rest first when it moves away or cannot stop short of the target, down to
/// v_c when faster, then speed up, cruise and brake. The filter is time-optimal under bounds at least these, so
/// it is no slower, but for its discretisation (a few periods, the caller's to add).
pub fn rest_time_bound_s(d_rad: f64, v_rad_s: f64, limits: AxisLimits, brake_rad_s2: f64) -> f64 {
    let c = limits.damping_per_s;
    let v_c = if c > 0.0 { limits.v_max_rad_s.min(0.5 * limits.a_max_rad_s2 / c) } else { limits.v_max_rad_s };
    let a = limits.speed_up_rad_s2(v_c);
    let b = brake_rad_s2.max(limits.a_max_rad_s2);
    if !(a > 0.0 && v_c > 0.0 && b.is_finite() && d_rad.is_finite() && v_rad_s.is_finite()) {
        return f64::INFINITY;
    }
    // The target ahead: d >= 0.
    let (mut d, mut v) = if d_rad >= 0.0 { (d_rad, v_rad_s) } else { (-d_rad, -v_rad_s) };
    let mut t = 0.0;
    if v < 0.0 || v * v / (2.0 * b) > d {
        // Moving away, or past the target before it can stop: to rest first, then from where it stopped.
        t += v.abs() / b;
        d = (d - v.signum() * v * v / (2.0 * b)).abs();
        v = 0.0;
    }
    if v > v_c {
        // Down to v_c first (it can stop short of the target from v, so from v_c too).
        t += (v - v_c) / b;
        d -= (v * v - v_c * v_c) / (2.0 * b);
        v = v_c;
    }
    // Speeding up from v to v_p at a and braking from v_p at b cover d.
    let v_peak = ((2.0 * a * b * d + b * v * v) / (a + b)).sqrt();
    if v_peak <= v_c {
        t + (v_peak - v) / a + v_peak / b
    } else {
        let ramps_rad = (v_c * v_c - v * v) / (2.0 * a) + v_c * v_c / (2.0 * b);
        t + (v_c - v) / a + v_c / b + (d - ramps_rad).max(0.0) / v_c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: f64 = 1e-3;

    fn run(s: &mut AxisShaper, target: ReferenceSample, n: usize) -> Vec<ReferenceSample> {
        (0..n).map(|_| s.step(&target)).collect()
    }

    #[test]
    fn a_set_point_is_reached_within_the_bounds_and_held() {
        let limits = AxisLimits::undamped(0.8, 2.0);
        let mut s = AxisShaper::new(limits, T, 10.0);
        let target = ReferenceSample { theta_d_rad: 5.0, ..Default::default() };
        let out = run(&mut s, target, 12_000);
        for (k, r) in out.iter().enumerate() {
            assert!(r.theta_d_dot_rad_s.abs() <= limits.v_max_rad_s + 1e-12, "v at {k}: {r:?}");
            assert!(r.theta_d_ddot_rad_s2.abs() <= limits.a_max_rad_s2 + 1e-12, "a at {k}: {r:?}");
        }
        // Time-optimal bound for 5 rad at v 0.8, a 2: 5/0.8 + 0.8/2 = 6.65 s; a few samples of slack.
        let near = |r: &ReferenceSample| (r.theta_d_rad - 5.0).abs() < 1e-9 && r.theta_d_dot_rad_s.abs() < 1e-9;
        let k = out.iter().position(near).expect("never reached the target");
        assert!((k as f64) * T < 6.65 + 0.02, "arrived at {} s", k as f64 * T);
        assert!((k as f64) * T > 6.65 - 0.02, "faster than time-optimal: {} s", k as f64 * T);
        // Held there: no drift and no chatter beyond rounding.
        assert!(out[k..].iter().all(|r| near(r) && r.theta_d_ddot_rad_s2.abs() < 1e-6), "not held");
        let (x, v) = s.state();
        assert!((x - 5.0).abs() < 1e-9 && v.abs() < 1e-9, "state {x} {v}");
        // New bounds apply from the next step, the state kept.
        s.set_limits(AxisLimits::undamped(0.4, 1.0));
        assert_eq!(s.limits(), AxisLimits::undamped(0.4, 1.0));
        let next = s.step(&ReferenceSample { theta_d_rad: 0.0, ..Default::default() });
        assert_eq!((next.theta_d_rad, next.theta_d_ddot_rad_s2), (x, -1.0));
    }

    #[test]
    fn the_rest_time_bound_is_the_closed_form_undamped_and_the_filter_is_never_later() {
        // Undamped from rest: the triangle 2 sqrt(d / a) below v^2 / a, the trapezoid d / v + v / a beyond.
        let l = AxisLimits::undamped(0.8, 2.0);
        assert!((rest_time_bound_s(0.2, 0.0, l, 0.0) - 2.0 * (0.2f64 / 2.0).sqrt()).abs() < 1e-12);
        assert!((rest_time_bound_s(-5.0, 0.0, l, 0.0) - 6.65).abs() < 1e-12);
        // Already there: nothing; bounds that cannot move an axis or a state not finite: never.
        assert_eq!(rest_time_bound_s(0.0, 0.0, l, 0.0), 0.0);
        assert_eq!(rest_time_bound_s(1.0, 0.0, AxisLimits::undamped(0.0, 2.0), 0.0), f64::INFINITY);
        assert_eq!(rest_time_bound_s(f64::NAN, 0.0, l, 0.0), f64::INFINITY);
        assert_eq!(rest_time_bound_s(1.0, f64::INFINITY, l, 0.0), f64::INFINITY);
        // No acceleration to speed up with, or no rate to move at: never, even braking hard or already there.
        assert_eq!(rest_time_bound_s(1.0, 0.0, AxisLimits::undamped(1.0, 0.0), 2.0), f64::INFINITY);
        assert_eq!(rest_time_bound_s(0.0, 0.0, AxisLimits::undamped(0.0, 2.0), 0.0), f64::INFINITY);
        // A damped axis is bounded on v_c = min(v_max, a_max / (2 c)) and a_max - c v_c, braking at a_max:
        // here 1 rad/s, 0.1 rad/s^2 up and 0.2 down, 20 rad in 10 s up, 5 s down and 12.5 s at 1 rad/s.
        let damped = AxisLimits { v_max_rad_s: 2.0, a_max_rad_s2: 0.2, damping_per_s: 0.1 };
        assert!((rest_time_bound_s(20.0, 0.0, damped, 0.0) - 27.5).abs() < 1e-12);
        // Braking harder than a_max (a plan under larger bounds): the peak where speeding up at 2 and braking
        // at 4 cover 0.2 rad, v_p^2 = 2 a b d / (a + b).
        let v_p = (2.0f64 * 2.0 * 4.0 * 0.2 / 6.0).sqrt();
        assert!((rest_time_bound_s(0.2, 0.0, l, 4.0) - (v_p / 2.0 + v_p / 4.0)).abs() < 1e-12);
        // From moving states, written out. Moving away at 0.7 rad/s: to rest in 0.35 s, 0.1225 rad further,
        // then the trapezoid over 5.1225 rad.
        let close = |got: f64, want: f64| assert!((got - want).abs() <= 1e-12 * want, "{got} against {want}");
        close(rest_time_bound_s(5.0, -0.7, l, 0.0), 0.35 + 5.1225 / 0.8 + 0.8 / 2.0);
        close(rest_time_bound_s(-5.0, 0.7, l, 0.0), 0.35 + 5.1225 / 0.8 + 0.8 / 2.0);
        // At 0.8 rad/s, 0.1 rad short: it stops 0.06 rad past, in 0.4 s, and comes back on a triangle.
        close(rest_time_bound_s(0.1, 0.8, l, 0.0), 0.4 + 2.0 * (0.06f64 / 2.0).sqrt());
        // At 1 rad/s, above v_c = 0.8, 5 rad short: down to v_c in 0.1 s over 0.09 rad, then 0.16 rad of ramps
        // (0.4 s) and 4.75 rad at v_c.
        close(rest_time_bound_s(5.0, 1.0, l, 0.0), 0.1 + 0.4 + 4.75 / 0.8);
        // Damped (v_c 1 rad/s, up at 0.1, down at 0.2): at 1.5 rad/s, 10 rad short, down to v_c in 2.5 s over
        // 3.125 rad, then 2.5 rad of ramps (5 s down) and 4.375 rad at v_c.
        close(rest_time_bound_s(10.0, 1.5, damped, 0.0), 2.5 + 5.0 + 4.375);
        // ... moving away at 0.3 rad/s, 2 rad short: to rest at 0.2 (1.5 s, 0.225 rad further), then a
        // triangle up at 0.1 and down at 0.2 (braking first and speeding up are not the same here).
        let v_p2 = (2.0f64 * 0.1 * 0.2 * 2.225 / 0.3).sqrt();
        close(rest_time_bound_s(2.0, -0.3, damped, 0.0), 1.5 + v_p2 / 0.1 + v_p2 / 0.2);
        // ... and at 0.2 rad/s, 0.5 rad short: up to v_p^2 = (2 a b d + b v^2) / (a + b), then down.
        let v_p = ((2.0f64 * 0.1 * 0.2 * 0.5 + 0.2 * 0.04) / 0.3).sqrt();
        close(rest_time_bound_s(-0.5, -0.2, damped, 0.0), (v_p - 0.2) / 0.1 + v_p / 0.2);
        // From moving states (towards, away, too fast to stop short, faster than v_c), undamped and damped,
        // the filter is at rest on the target no later than the bound and the slack the law adds to it
        // (MOVE_SLACK_PERIODS, 20; up to 16 measured).
        for (lim, d, v) in [
            (l, 5.0, 0.5),
            (l, 5.0, -0.7),
            (l, 0.1, 0.8),
            (l, -3.0, 0.8),
            (damped, 8.0, 1.8),
            (damped, 8.0, -1.0),
            (damped, 0.5, 1.5),
            (damped, -4.0, 0.3),
        ] {
            let mut s = AxisShaper::new(lim, T, 0.0);
            s.reset(0.0, v);
            let target = ReferenceSample { theta_d_rad: d, ..Default::default() };
            let bound = rest_time_bound_s(d, v, lim, 0.0);
            let near = |r: &ReferenceSample| (r.theta_d_rad - d).abs() < 1e-6 && r.theta_d_dot_rad_s.abs() < 1e-6;
            let out = run(&mut s, target, (bound / T) as usize + 200);
            let k = out.iter().position(near).unwrap_or_else(|| panic!("({d}, {v}): not at rest by {bound} s"));
            let slack_s = crate::arc_sat::MOVE_SLACK_PERIODS * T;
            assert!(k as f64 * T <= bound + slack_s, "({d}, {v}): {} s against the bound {bound} s", k as f64 * T);
        }
    }

    #[test]
    fn a_damped_axis_speeds_up_on_its_curve_brakes_at_a_max_and_beats_the_split_budget() {
        // A turret-like axis: 0.2 rad/s^2 from rest, 0.1 of it lost per rad/s (rate bound 2 rad/s).
        let damped = AxisLimits { v_max_rad_s: 2.0, a_max_rad_s2: 0.2, damping_per_s: 0.1 };
        let mut s = AxisShaper::new(damped, T, 0.0);
        let target = ReferenceSample { theta_d_rad: 8.0, ..Default::default() };
        let out = run(&mut s, target, 40_000);
        let (mut braked, mut on_curve) = (false, false);
        for (k, r) in out.iter().enumerate() {
            let (v, a) = (r.theta_d_dot_rad_s, r.theta_d_ddot_rad_s2);
            if a * v > 0.0 {
                // The curve written out: 0.2 - 0.1 |v|.
                let curve = 0.2 - 0.1 * v.abs();
                assert!(a.abs() <= curve + 1e-12, "speeding up beyond the curve at {k}: {r:?}");
                on_curve |= v.abs() > 0.5 && (a.abs() - curve).abs() < 1e-12;
            }
            assert!(a.abs() <= damped.a_max_rad_s2 + 1e-12 && v.abs() <= damped.v_max_rad_s + 1e-12, "{k}: {r:?}");
            braked |= a * v < 0.0 && a.abs() > 0.19;
        }
        assert!(braked, "braking must use the full a_max, which the damping only helps");
        assert!(on_curve, "speeding up at speed must ride the curve, not a constant");
        assert!((damped.speed_up_rad_s2(-1.5) - 0.05).abs() < 1e-15);
        assert_eq!(damped.speed_up_rad_s2(5.0), 0.0, "no less than nothing beyond the rate bound");
        let near = |r: &ReferenceSample| (r.theta_d_rad - 8.0).abs() < 1e-9 && r.theta_d_dot_rad_s.abs() < 1e-9;
        let k = out.iter().position(near).expect("never reached the target");
        assert!(out[k..].iter().all(near), "not held");
        // The split plan it replaces (half the budget for acceleration, half for rate) is slower.
        let mut split = AxisShaper::new(AxisLimits::undamped(1.0, 0.1), T, 0.0);
        let k_split = run(&mut split, target, 40_000).iter().position(near).expect("split never arrived");
        assert!(k < k_split * 9 / 10, "damped plan {k} samples, split plan {k_split}");
    }

    #[test]
    fn a_retarget_starts_from_the_current_desired_state() {
        let limits = AxisLimits::undamped(1.0, 4.0);
        let mut g = ReferenceGenerator::new(
            [Reference::Constant { value_rad: 2.0 }, Reference::Constant { value_rad: 0.0 }],
            [limits; 2],
            T,
        );
        let mut last = g.step(0.0, [(0.0, 0.0); 2]);
        for k in 1..1000 {
            last = g.step(k as f64 * T, [(9.0, 9.0); 2]);
        }
        assert!(last[0].theta_d_dot_rad_s > 0.9, "{last:?}");
        g.retarget(0, Reference::Constant { value_rad: -1.0 });
        let next = g.step(1.0, [(9.0, 9.0); 2]);
        // Continuous in angle and rate across the change: no jump, only the acceleration turns.
        assert!((next[0].theta_d_rad - (last[0].theta_d_rad + T * last[0].theta_d_dot_rad_s)).abs() < 1e-2);
        assert!((next[0].theta_d_dot_rad_s - last[0].theta_d_dot_rad_s).abs() <= 4.0 * T + 1e-12);
        assert_eq!(next[0].theta_d_ddot_rad_s2, -4.0);
        let mut end = next;
        for k in 0..10_000 {
            end = g.step(1.0 + k as f64 * T, [(9.0, 9.0); 2]);
            assert!(end[0].theta_d_dot_rad_s.abs() <= 1.0 + 1e-12 && end[0].theta_d_ddot_rad_s2.abs() <= 4.0);
        }
        assert!((end[0].theta_d_rad + 1.0).abs() < 1e-9 && end[0].theta_d_dot_rad_s.abs() < 1e-9, "{end:?}");
    }

    #[test]
    fn a_followable_sine_is_tracked_and_a_fast_one_is_bounded() {
        let sine =
            |amp: f64, w: f64| Reference::Sine { offset_rad: 1.0, amplitude_rad: amp, freq_rad_s: w, phase_rad: 0.0 };
        let limits = AxisLimits::undamped(1.0, 2.0);
        let mut g = ReferenceGenerator::new([sine(0.5, 1.0), sine(3.0, 5.0)], [limits; 2], T);
        let mut worst_slow = 0.0f64;
        for k in 0..20_000 {
            let t = k as f64 * T;
            let r = g.step(t, [(1.0, 0.5), (1.0, 0.0)]);
            for a in r {
                assert!(a.theta_d_dot_rad_s.abs() <= 1.0 + 1e-9 && a.theta_d_ddot_rad_s2.abs() <= 2.0 + 1e-12);
            }
            if t > 5.0 {
                worst_slow = worst_slow.max((r[0].theta_d_rad - sine(0.5, 1.0).eval(t).theta_d_rad).abs());
            }
        }
        assert!(worst_slow < 1e-3, "a sine within the bounds must be tracked: {worst_slow}");
    }

    #[test]
    fn a_sine_beyond_the_bounds_is_followed_at_the_amplitude_the_bounds_allow() {
        let limits = AxisLimits::undamped(10.0, 0.3);
        let sine = Reference::Sine { offset_rad: 4.0, amplitude_rad: 0.5, freq_rad_s: 1.4, phase_rad: 0.0 };
        let Reference::Sine { amplitude_rad, offset_rad, .. } = followable(&sine, limits) else { panic!() };
        assert_eq!(offset_rad, 4.0);
        assert!((amplitude_rad - FOLLOW_FRAC * 0.3 / (1.4 * 1.4)).abs() < 1e-15, "{amplitude_rad}");
        // The rate bound binds a slow sine: A w <= FOLLOW_FRAC v_max.
        let slow_axis = AxisLimits::undamped(0.2, 100.0);
        let wide = Reference::Sine { offset_rad: 0.0, amplitude_rad: 1.0, freq_rad_s: 2.0, phase_rad: 0.0 };
        let Reference::Sine { amplitude_rad: a_rate, .. } = followable(&wide, slow_axis) else { panic!() };
        assert!((a_rate - FOLLOW_FRAC * 0.2 / 2.0).abs() < 1e-15, "{a_rate}");
        // A damped axis' rate costs acceleration too: the amplitude shrinks by w^2 / (w^2 + d w).
        let damped = AxisLimits { damping_per_s: 0.5, ..limits };
        let Reference::Sine { amplitude_rad: a_damped, .. } = followable(&sine, damped) else { panic!() };
        assert!((a_damped - FOLLOW_FRAC * 0.3 / (1.4 * 1.4 + 0.5 * 1.4)).abs() < 1e-15, "{a_damped}");
        // Within the bounds it is left alone; so are the other kinds.
        let slow = Reference::Sine { offset_rad: 0.0, amplitude_rad: 0.1, freq_rad_s: 1.0, phase_rad: 0.0 };
        assert_eq!(followable(&slow, limits), slow);
        let c = Reference::Constant { value_rad: 3.0 };
        assert_eq!(followable(&c, limits), c);
        // Followed from the sine's start, the plan stays near the reduced sine (no growing orbit) and within the bounds.
        let mut g = ReferenceGenerator::new([sine, c], [limits, limits], T);
        let mut worst: f64 = 0.0;
        for k in 0..30_000 {
            let t = k as f64 * T;
            let r = g.step(t, [(4.0, 0.0), (3.0, 0.0)]);
            assert!(r[0].theta_d_ddot_rad_s2.abs() <= limits.a_max_rad_s2 + 1e-12);
            if t > 10.0 {
                worst = worst.max((r[0].theta_d_rad - sine.eval(t).theta_d_rad).abs());
            }
        }
        // The reduced amplitude 0.12 rad leaves at most 0.5 - 0.12 plus the filter's small lag.
        assert!(worst < 0.45, "plan {worst} rad from the sine");
    }

    #[test]
    fn a_sine_is_caught_then_followed_exactly_at_the_lock_share_until_the_target_changes() {
        // Beyond the bounds (0.5 rad at 1.4 rad/s asks 0.98 rad/s^2 of 0.3): approached at FOLLOW_FRAC,
        // held at LOCK_FRAC with its acceleration fed forward, on an undamped and a damped axis.
        let sine = Reference::Sine { offset_rad: 4.0, amplitude_rad: 0.5, freq_rad_s: 1.4, phase_rad: 0.0 };
        for damping_per_s in [0.0, 0.5] {
            let limits = AxisLimits { v_max_rad_s: 10.0, a_max_rad_s2: 0.3, damping_per_s };
            let held = LOCK_FRAC * 0.3 / (1.4 * 1.4 + damping_per_s * 1.4);
            let c = Reference::Constant { value_rad: 0.0 };
            let mut g = ReferenceGenerator::new([sine, c], [limits; 2], T);
            let (mut worst, mut worst_a): (f64, f64) = (0.0, 0.0);
            for k in 0..60_000 {
                let t = k as f64 * T;
                // From rest 2 rad away.
                let r = g.step(t, [(2.0, 0.0), (0.0, 0.0)]);
                let (v, a) = (r[0].theta_d_dot_rad_s, r[0].theta_d_ddot_rad_s2);
                assert!(a.abs() <= 0.3 + 1e-12, "{damping_per_s}: a at {t}: {r:?}");
                if a * v > 0.0 {
                    assert!(a.abs() <= limits.speed_up_rad_s2(v) + 1e-12, "{damping_per_s}: beyond the curve at {t}");
                }
                if t > 40.0 {
                    worst = worst.max((r[0].theta_d_rad - (4.0 + held * (1.4 * t).sin())).abs());
                    worst_a = worst_a.max((a + held * 1.96 * (1.4 * t).sin()).abs());
                }
            }
            assert!(g.axes[0].locked, "{damping_per_s}: never caught up with the approach sine");
            assert!(worst < 1e-4, "{damping_per_s}: the plan is {worst} rad from the held sine");
            assert!(worst_a < 1e-2, "{damping_per_s}: its acceleration is {worst_a} rad/s^2 from the sine's");
            assert!(!g.axes[1].locked, "a constant is never locked");
            // A new target is approached again from the current desired state.
            g.retarget(0, Reference::Sine { offset_rad: 4.0, amplitude_rad: 0.2, freq_rad_s: 1.4, phase_rad: 0.0 });
            assert!(!g.axes[0].locked);
        }
    }

    #[test]
    fn a_smooth_step_within_the_bounds_is_followed_exactly_and_one_beyond_them_is_reached_without_overshoot() {
        let limits = AxisLimits { v_max_rad_s: 10.0, a_max_rad_s2: 8.0, damping_per_s: 0.1 };
        let step = |duration_s: f64| Reference::SmoothStep { from_rad: 1.0, to_rad: 4.0, start_s: 0.5, duration_s };
        // 3 rad in 2 s: peaks 2.8 rad/s and 4.3 + 0.28 rad/s^2, within 0.9 of the bounds.
        let slow = step(2.0);
        assert!(lockable(&slow, limits).is_some());
        let mut g = ReferenceGenerator::new([slow, Reference::Constant { value_rad: 0.0 }], [limits; 2], T);
        for k in 0..4000 {
            let t = k as f64 * T;
            let r = g.step(t, [(1.0, 0.0), (0.0, 0.0)]);
            let want = slow.eval(t);
            assert!((r[0].theta_d_rad - want.theta_d_rad).abs() < 1e-6, "at {t}: {r:?} against {want:?}");
            // The acceleration within a few samples of jerk (22.5 rad/s^3 at most) of the step's.
            assert!((r[0].theta_d_ddot_rad_s2 - want.theta_d_ddot_rad_s2).abs() < 0.1, "at {t}: {r:?}");
        }
        // 3 rad in 0.9 s asks 21 rad/s^2 of 8: not lockable. Chased as it moves, the filter passed 4 rad at
        // 4 rad/s; now straight to 4 rad, never past it, and about as fast as a bang-bang move of the bounds
        // (2 sqrt(3 / 8) = 1.22 s without the damping).
        let fast = step(0.9);
        assert!(lockable(&fast, limits).is_none());
        let mut g = ReferenceGenerator::new([fast, Reference::Constant { value_rad: 0.0 }], [limits; 2], T);
        let mut arrived = None;
        for k in 0..6000 {
            let t = k as f64 * T;
            let r = g.step(t, [(1.0, 0.0), (0.0, 0.0)]);
            assert!(r[0].theta_d_rad <= 4.0 + 1e-9, "past the end at {t}: {r:?}");
            assert!(r[0].theta_d_ddot_rad_s2.abs() <= 8.0 + 1e-12);
            if t < 0.5 {
                assert_eq!(r[0].theta_d_rad, 1.0, "moved before the step's start");
            }
            // No time to spare: the move begins with the step.
            if k == 500 {
                assert!(r[0].theta_d_ddot_rad_s2 > 0.0, "not moving at the step's start: {r:?}");
            }
            if arrived.is_none() && (r[0].theta_d_rad - 4.0).abs() < 1e-9 && r[0].theta_d_dot_rad_s.abs() < 1e-9 {
                arrived = Some(t);
            }
        }
        let arrived = arrived.expect("never reached the end");
        assert!(arrived - 0.5 < 1.22 * 1.1, "arrived {} s after the start", arrived - 0.5);
    }

    #[test]
    fn a_plan_started_ahead_of_its_first_step_samples_from_there_and_says_what_it_follows_exactly() {
        // A smooth step within the bounds (3 rad in 2 s from 1 rad at 0.5 s) and a constant.
        let limits = AxisLimits { v_max_rad_s: 10.0, a_max_rad_s2: 8.0, damping_per_s: 0.1 };
        let step = Reference::SmoothStep { from_rad: 1.0, to_rad: 4.0, start_s: 0.5, duration_s: 2.0 };
        let lock = lockable(&step, limits).expect("within the bounds");
        let targets = [step, Reference::Constant { value_rad: 2.0 }];
        // Started at 0.7 s on the step (angle and rate): that is where it is, and it follows the step exactly
        // from its next step on; a constant is never "followed exactly" (the filter holds it as given).
        let on = step.eval(0.7);
        let mut g = ReferenceGenerator::new(targets, [limits; 2], T);
        g.start_at(0.7, [(on.theta_d_rad, on.theta_d_dot_rad_s), (-1.0, 0.5)]);
        assert_eq!(g.axis_state(0), ((on.theta_d_rad, on.theta_d_dot_rad_s), 0.7));
        assert_eq!(g.axis_state(1), ((-1.0, 0.5), 0.7));
        assert!(g.follows_exactly(0) && !g.follows_exactly(1));
        // Its first step samples from where it was started, not from the start handed to that step.
        let r = g.step(0.7, [(9.0, 9.0), (9.0, 9.0)]);
        assert_eq!((r[0].theta_d_rad, r[1].theta_d_rad), (on.theta_d_rad, -1.0));
        assert!(g.follows_exactly(0) && g.axes[0].locked, "locked on its first step");
        // Off the step by more than the lock's tolerance in angle, or in rate alone: not (yet) followed
        // exactly; just inside both: followed.
        for (dx, dv, follows) in [
            (1.01 * lock.tol_rad, 0.0, false),
            (-1.01 * lock.tol_rad, 0.0, false),
            (0.0, 1.01 * lock.tol_rad_s, false),
            (0.0, -1.01 * lock.tol_rad_s, false),
            (0.99 * lock.tol_rad, 0.99 * lock.tol_rad_s, true),
        ] {
            let mut g = ReferenceGenerator::new(targets, [limits; 2], T);
            g.start_at(0.7, [(on.theta_d_rad + dx, on.theta_d_dot_rad_s + dv), (0.0, 0.0)]);
            assert_eq!(g.follows_exactly(0), follows, "off by {dx} rad, {dv} rad/s");
        }
        // A step beyond the bounds is never followed exactly, even on it.
        let fast = Reference::SmoothStep { from_rad: 1.0, to_rad: 4.0, start_s: 0.5, duration_s: 0.2 };
        let mut g = ReferenceGenerator::new([fast, targets[1]], [limits; 2], T);
        g.start_at(0.0, [(1.0, 0.0), (0.0, 0.0)]);
        assert!(!g.follows_exactly(0));
    }

    #[test]
    fn a_step_beyond_the_bounds_with_time_to_spare_is_moved_through_centred_on_it() {
        // 3 rad in 2.4 s asks 2.34 rad/s of 2: not lockable, but a bang-bang move of the bounds needs only
        // 3 / 2 + 2 / 8 = 1.75 s. The move begins when half the 0.65 s to spare has passed (0.825 s), so the
        // plan lags the step first and leads it after, rather than leading it all the way (straight to the end
        // from the step's start, as before): closer to the user's step throughout, and still at the end before
        // the step is.
        let limits = AxisLimits::undamped(2.0, 8.0);
        let step = Reference::SmoothStep { from_rad: 1.0, to_rad: 4.0, start_s: 0.5, duration_s: 2.4 };
        assert!(lockable(&step, limits).is_none());
        let mut g = ReferenceGenerator::new([step, Reference::Constant { value_rad: 0.0 }], [limits; 2], T);
        let mut early = AxisShaper::new(limits, T, 1.0);
        let (mut off, mut off_early, mut began, mut arrived) = (0.0f64, 0.0f64, None, None);
        for k in 0..4000 {
            let t = k as f64 * T;
            let r = g.step(t, [(1.0, 0.0), (0.0, 0.0)])[0];
            let e = if t >= 0.5 { early.step(&ReferenceSample { theta_d_rad: 4.0, ..Default::default() }) } else { r };
            let want = step.eval(t).theta_d_rad;
            off = off.max((r.theta_d_rad - want).abs());
            off_early = off_early.max((e.theta_d_rad - want).abs());
            if began.is_none() && r.theta_d_ddot_rad_s2 != 0.0 {
                began = Some(t);
            }
            if arrived.is_none() && (r.theta_d_rad - 4.0).abs() < 1e-9 && r.theta_d_dot_rad_s.abs() < 1e-9 {
                arrived = Some(t);
            }
        }
        let (began, arrived) = (began.expect("never moved"), arrived.expect("never arrived"));
        assert!((began - 0.825).abs() <= 2.0 * T, "began at {began} s");
        // A new step back (a retarget at 4 s, the same span and duration) is centred again, not begun at once.
        g.retarget(0, Reference::SmoothStep { from_rad: 4.0, to_rad: 1.0, start_s: 4.0, duration_s: 2.4 });
        let again = (4000..8000)
            .map(|k| k as f64 * T)
            .find(|&t| g.step(t, [(0.0, 0.0); 2])[0].theta_d_ddot_rad_s2 != 0.0)
            .expect("never moved back");
        assert!((again - 4.325).abs() <= 2.0 * T, "began back at {again} s");
        assert!(arrived <= 2.9, "arrived at {arrived} s, after the step's end");
        // (0.085 rad against 0.72 measured.)
        assert!(off < 0.25 * off_early, "{off} rad off the step, against {off_early} straight from its start");
    }

    #[test]
    fn a_dropped_state_is_stepped_through_and_not_closed_in_one_sample() {
        // A locked sine stepped every period, and the same with the state of one period missing: the plan
        // after the gap is the same, with no acceleration beyond the sine's (0.5 rad/s^2) to make up for it.
        let sine = Reference::Sine { offset_rad: 1.0, amplitude_rad: 0.5, freq_rad_s: 1.0, phase_rad: 0.0 };
        let limits = AxisLimits::undamped(1.0, 20.0);
        let mut every = ReferenceGenerator::new([sine, sine], [limits; 2], T);
        let mut gappy = every;
        for k in 0..3000 {
            let t = k as f64 * T;
            let a = every.step(t, [(1.0, 0.5); 2]);
            if k == 2000 || k == 2500 {
                continue;
            }
            let b = gappy.step(t, [(1.0, 0.5); 2]);
            for (x, y) in a.iter().zip(b.iter()) {
                assert!((x.theta_d_rad - y.theta_d_rad).abs() < 1e-12, "at {t}: {a:?} and {b:?}");
                assert!((x.theta_d_ddot_rad_s2 - y.theta_d_ddot_rad_s2).abs() < 1e-6, "at {t}: {a:?} and {b:?}");
            }
        }
        // Beyond MAX_CATCH_UP_PERIODS the filter closes the rest itself, within its bounds.
        let late = gappy.step(3.0 + (MAX_CATCH_UP_PERIODS + 10) as f64 * T, [(1.0, 0.5); 2]);
        assert!(late[0].theta_d_ddot_rad_s2.abs() <= 20.0 + 1e-12, "{late:?}");
    }

    #[test]
    fn the_lock_s_reference_peak_and_tolerances_are_written_out() {
        let limits = AxisLimits { v_max_rad_s: 3.0, a_max_rad_s2: 2.0, damping_per_s: 0.25 };
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1e-300);
        // A sine beyond the bounds: held at LOCK_FRAC of them, caught within LOCK_TOL of the approach sine.
        let (w, d) = (1.5, 0.25);
        let sine = Reference::Sine { offset_rad: 2.0, amplitude_rad: 4.0, freq_rad_s: w, phase_rad: 0.3 };
        let lock = lockable(&sine, limits).expect("a sine is always lockable");
        let held = LOCK_FRAC * 2.0 / (w * w + d * w);
        let approach = FOLLOW_FRAC * 2.0 / (w * w + d * w);
        assert_eq!(lock.approach, followable(&sine, limits));
        let Reference::Sine { offset_rad, amplitude_rad, freq_rad_s, phase_rad } = lock.held else { panic!() };
        assert!(close(amplitude_rad, held) && (offset_rad, freq_rad_s, phase_rad) == (2.0, w, 0.3), "{lock:?}");
        assert!(close(lock.peak_rad_s2, held * (w * w + d * w)), "{lock:?}");
        assert!(close(lock.tol_rad, LOCK_TOL * approach) && close(lock.tol_rad_s, LOCK_TOL * approach * w), "{lock:?}");
        // A smooth step: its peaks 15/8 span / T and 10/sqrt(3) span / T^2 (plus the damping at the peak rate).
        let step =
            |to_rad: f64, duration_s: f64| Reference::SmoothStep { from_rad: 1.0, to_rad, start_s: 0.2, duration_s };
        let s = step(-2.0, 4.0);
        let lock = lockable(&s, limits).expect("within the bounds");
        let (v, a) = (1.875 * 3.0 / 4.0, 10.0 / 3f64.sqrt() * 3.0 / 16.0);
        assert_eq!((lock.approach, lock.held), (s, s));
        assert!(close(lock.peak_rad_s2, a + d * v), "{lock:?}");
        assert!(close(lock.tol_rad, LOCK_TOL * 1.5) && close(lock.tol_rad_s, LOCK_TOL * v), "{lock:?}");
        // The boundary: the step whose peak acceleration (with the damping) is LOCK_FRAC of a_max, by the
        // root of 5.77 span x^2 + 1.875 d span x = LOCK_FRAC a_max in x = 1 / T; a hair shorter is not lockable.
        let (qa, qb, qc) = (10.0 / 3f64.sqrt() * 3.0, 1.875 * d * 3.0, LOCK_FRAC * 2.0);
        let t_edge = 2.0 * qa / (-qb + (qb * qb + 4.0 * qa * qc).sqrt());
        assert!(lockable(&step(-2.0, t_edge * (1.0 + 1e-9)), limits).is_some());
        assert!(lockable(&step(-2.0, t_edge * (1.0 - 1e-9)), limits).is_none());
        // And the rate's: 1.875 span / T = LOCK_FRAC v_max, on an axis whose acceleration is ample.
        let fast_axis = AxisLimits { a_max_rad_s2: 1e6, ..limits };
        let t_rate = 1.875 * 3.0 / (LOCK_FRAC * 3.0);
        assert!(lockable(&step(-2.0, t_rate * (1.0 + 1e-9)), fast_axis).is_some());
        assert!(lockable(&step(-2.0, t_rate * (1.0 - 1e-9)), fast_axis).is_none());
        assert_eq!(lockable(&Reference::Constant { value_rad: 1.0 }, limits), None);
        // Caught means in angle and in rate: on the sine's angle but moving the other way is not caught.
        let slow = Reference::Sine { offset_rad: 2.0, amplitude_rad: 0.2, freq_rad_s: 1.0, phase_rad: 0.0 };
        let c = Reference::Constant { value_rad: 0.0 };
        for (rate, caught) in [(0.2, true), (-0.2, false)] {
            let mut g = ReferenceGenerator::new([slow, c], [limits; 2], T);
            g.step(0.0, [(2.0, rate), (0.0, 0.0)]);
            assert_eq!(g.axes[0].locked, caught, "starting at 2 rad, {rate} rad/s");
        }
    }
}
