//! The operating envelope (`[envelope]`): what a live change (`turret set`) or a `[[schedule]]` entry may
//! ask of a running turret. It is fixed when the run starts (never a live key): a change set with any value
//! outside it is refused as a whole, naming the key, the value and the envelope entry. The start-up file
//! itself is not held to it: it is the operator's deliberate choice, made before anything moves; the
//! envelope bounds what may change while something does. docs/envelope.md gives the defaults and why.

use crate::live::{Change, live_bits};
use crate::{Config, ConfigError, Reference};
use serde::{Deserialize, Serialize};

/// `[envelope]`: per axis (index 0 the turret, 1 the barrel) the references a change may ask for, the range of
/// each live gain, of the cap and of the measurement limits. The actuator limits are bounded by the start-up
/// configuration itself: a change may lower `controller.um_max_v` / `uc_max_v`, never raise them above their
/// start-up values, and may not switch `controller.saturate` off when the run started with it on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Envelope {
    /// `envelope.reference_rad`: per axis, [min, max] of every angle a changed reference takes, rad.
    pub reference_rad: [[f64; 2]; 2],
    /// `envelope.reference_rate_rad_s`: per axis, the largest |rate| a changed reference asks for, rad/s
    /// (a step of a constant reference is taken at this rate: docs/envelope.md).
    pub reference_rate_rad_s: [f64; 2],
    /// `envelope.reference_accel_rad_s2`: per axis, the largest |acceleration| a changed reference asks for,
    /// rad/s^2.
    pub reference_accel_rad_s2: [f64; 2],
    /// `envelope.gamma`: [min, max] of a live `controller.gamma`.
    pub gamma: [f64; 2],
    /// `envelope.k1`: [min, max] of a live `controller.k1`.
    pub k1: [f64; 2],
    /// `envelope.k2`: [min, max] of a live `controller.k2`.
    pub k2: [f64; 2],
    /// `envelope.lambda_cap_per_s`: [min, max] of a live `controller.lambda_cap_per_s` (the gain cap), 1/s.
    pub lambda_cap_per_s: [f64; 2],
    /// `envelope.alpha_hat_max`: [min, max] of a live `controller.alpha_hat_max` (the cap on alpha-hat).
    pub alpha_hat_max: [f64; 2],
    /// `envelope.max_abs_angle_rad`: [min, max] of a live `controller.max_abs_angle_rad`, rad.
    pub max_abs_angle_rad: [f64; 2],
    /// `envelope.max_abs_rate_rad_s`: [min, max] of a live `controller.max_abs_rate_rad_s`, rad/s.
    pub max_abs_rate_rad_s: [f64; 2],
    /// `envelope.watchdog_periods`: [min, max] of a live `controller.watchdog_periods`, periods.
    pub watchdog_periods: [u32; 2],
}

impl Default for Envelope {
    fn default() -> Self {
        // docs/envelope.md says why each one.
        Self {
            reference_rad: [[-10.0, 10.0], [-10.0, 10.0]],
            reference_rate_rad_s: [6.0, 6.0],
            reference_accel_rad_s2: [50.0, 50.0],
            gamma: [1.0, 1000.0],
            k1: [1e-4, 1.0],
            k2: [1e-2, 100.0],
            lambda_cap_per_s: [10.0, 500.0],
            alpha_hat_max: [1.0, 1.0e6],
            max_abs_angle_rad: [1.0, 1.0e3],
            max_abs_rate_rad_s: [1.0, 1.0e3],
            watchdog_periods: [1, 1000],
        }
    }
}

fn err(key: &str, value: impl std::fmt::Display, rule: &str) -> ConfigError {
    ConfigError { key: key.to_string(), value: value.to_string(), rule: rule.to_string() }
}

fn range(key: &str, r: [f64; 2], positive: bool) -> Result<(), ConfigError> {
    let shown = format!("[{}, {}]", r[0], r[1]);
    if !(r[0].is_finite() && r[1].is_finite() && r[0] <= r[1]) {
        return Err(err(key, shown, "must be [min, max] of finite numbers with min <= max"));
    }
    if positive && r[0] <= 0.0 {
        return Err(err(key, shown, "must be [min, max] with 0 < min <= max"));
    }
    Ok(())
}

/// The envelope's own rules: finite ranges, min <= max, positive where the key it bounds must be.
pub(crate) fn validate(e: &Envelope) -> Result<(), ConfigError> {
    for i in 0..2 {
        range(&format!("envelope.reference_rad[{i}]"), e.reference_rad[i], false)?;
        for (name, v) in [
            ("reference_rate_rad_s", e.reference_rate_rad_s[i]),
            ("reference_accel_rad_s2", e.reference_accel_rad_s2[i]),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(err(&format!("envelope.{name}[{i}]"), v, "must be a finite number > 0"));
            }
        }
    }
    for (name, r) in [
        ("gamma", e.gamma),
        ("k1", e.k1),
        ("k2", e.k2),
        ("lambda_cap_per_s", e.lambda_cap_per_s),
        ("alpha_hat_max", e.alpha_hat_max),
        ("max_abs_angle_rad", e.max_abs_angle_rad),
        ("max_abs_rate_rad_s", e.max_abs_rate_rad_s),
    ] {
        range(&format!("envelope.{name}"), r, true)?;
    }
    let [lo, hi] = e.watchdog_periods;
    if lo == 0 || lo > hi {
        return Err(err(
            "envelope.watchdog_periods",
            format!("[{lo}, {hi}]"),
            "must be [min, max] with 1 <= min <= max",
        ));
    }
    Ok(())
}

/// What a reference asks of an axis over all time: the range of its angle, its largest |rate| and
/// |acceleration|.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceExtent {
    /// The smallest and largest angle it takes, rad.
    pub angle_rad: [f64; 2],
    /// The largest |rate|, rad/s.
    pub max_rate_rad_s: f64,
    /// The largest |acceleration|, rad/s^2.
    pub max_accel_rad_s2: f64,
}

impl ReferenceExtent {
    /// The extent of `r`, in closed form for each kind.
    pub fn of(r: &Reference) -> ReferenceExtent {
        match *r {
            Reference::Constant { value_rad } => {
                ReferenceExtent { angle_rad: [value_rad; 2], max_rate_rad_s: 0.0, max_accel_rad_s2: 0.0 }
            }
            Reference::SmoothStep { from_rad, to_rad, duration_s, .. } => {
                // s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5: s' peaks at 15/8 (tau = 1/2), |s''| at 10/sqrt(3)
                // (tau = 1/2 -+ sqrt(3)/6).
                let span = (to_rad - from_rad).abs();
                ReferenceExtent {
                    angle_rad: [from_rad.min(to_rad), from_rad.max(to_rad)],
                    max_rate_rad_s: 1.875 * span / duration_s,
                    max_accel_rad_s2: 10.0 / 3f64.sqrt() * span / (duration_s * duration_s),
                }
            }
            Reference::Sine { offset_rad, amplitude_rad, freq_rad_s, .. } => {
                let (a, w) = (amplitude_rad.abs(), freq_rad_s.abs());
                ReferenceExtent {
                    angle_rad: [offset_rad - a, offset_rad + a],
                    max_rate_rad_s: a * w,
                    max_accel_rad_s2: a * w * w,
                }
            }
        }
    }
}

fn outside(ch: &Change, entry: &str, bound: &str, what: &str) -> ConfigError {
    err(
        &ch.key,
        crate::live::inline(&ch.value),
        &format!("outside the operating envelope: {what}, beyond {entry} = {bound} (fixed at start; docs/envelope.md)"),
    )
}

fn within(ch: &Change, name: &str, v: f64, r: [f64; 2]) -> Result<(), ConfigError> {
    if v >= r[0] && v <= r[1] {
        Ok(())
    } else {
        Err(outside(ch, &format!("envelope.{name}"), &format!("[{}, {}]", r[0], r[1]), &format!("{v}")))
    }
}

fn reference(ch: &Change, e: &Envelope, axis: usize, r: &Reference) -> Result<(), ConfigError> {
    let x = ReferenceExtent::of(r);
    let [lo, hi] = e.reference_rad[axis];
    if x.angle_rad[0] < lo || x.angle_rad[1] > hi {
        let what = format!("the reference takes angles in [{}, {}] rad", x.angle_rad[0], x.angle_rad[1]);
        return Err(outside(ch, &format!("envelope.reference_rad[{axis}]"), &format!("[{lo}, {hi}]"), &what));
    }
    let rate = e.reference_rate_rad_s[axis];
    if x.max_rate_rad_s > rate {
        let what = format!("the reference asks for a rate of {} rad/s", x.max_rate_rad_s);
        return Err(outside(ch, &format!("envelope.reference_rate_rad_s[{axis}]"), &rate.to_string(), &what));
    }
    let accel = e.reference_accel_rad_s2[axis];
    if x.max_accel_rad_s2 > accel {
        let what = format!("the reference asks for an acceleration of {} rad/s^2", x.max_accel_rad_s2);
        return Err(outside(ch, &format!("envelope.reference_accel_rad_s2[{axis}]"), &accel.to_string(), &what));
    }
    Ok(())
}

/// Whether the change set `changes`, which turned the running configuration into `after`, stays inside the
/// envelope of `start` (the configuration the run started with: its `[envelope]` and its actuator limits).
/// The first change outside it is refused naming its key, its value and the envelope entry.
pub fn check(start: &Config, after: &Config, changes: &[Change]) -> Result<(), ConfigError> {
    let e = &start.envelope;
    let (s, c) = (&start.controller, &after.controller);
    for ch in changes {
        match ch.key.as_str() {
            k if crate::live::live_bit(k) == live_bits::REFERENCE1 => {
                reference(ch, e, 0, &after.scenario.reference1)?;
            }
            k if crate::live::live_bit(k) == live_bits::REFERENCE2 => {
                reference(ch, e, 1, &after.scenario.reference2)?;
            }
            "controller.gamma" => within(ch, "gamma", c.gamma, e.gamma)?,
            "controller.k1" => within(ch, "k1", c.k1, e.k1)?,
            "controller.k2" => within(ch, "k2", c.k2, e.k2)?,
            "controller.lambda_cap_per_s" => within(ch, "lambda_cap_per_s", c.lambda_cap_per_s, e.lambda_cap_per_s)?,
            "controller.alpha_hat_max" => within(ch, "alpha_hat_max", c.alpha_hat_max, e.alpha_hat_max)?,
            "controller.max_abs_angle_rad" => {
                within(ch, "max_abs_angle_rad", c.max_abs_angle_rad, e.max_abs_angle_rad)?;
            }
            "controller.max_abs_rate_rad_s" => {
                within(ch, "max_abs_rate_rad_s", c.max_abs_rate_rad_s, e.max_abs_rate_rad_s)?;
            }
            "controller.watchdog_periods" => {
                let r = e.watchdog_periods.map(f64::from);
                within(ch, "watchdog_periods", f64::from(c.watchdog_periods), r)?;
            }
            "controller.saturate" if s.saturate && !c.saturate => {
                return Err(err(
                    &ch.key,
                    "false",
                    "outside the operating envelope: the run started with controller.saturate = true, and \
                     the actuator limits cannot be switched off while it runs (docs/envelope.md)",
                ));
            }
            "controller.um_max_v" if c.um_max_v > s.um_max_v => {
                return Err(limit_raised(ch, "controller.um_max_v", c.um_max_v, s.um_max_v));
            }
            "controller.uc_max_v" if c.uc_max_v > s.uc_max_v => {
                return Err(limit_raised(ch, "controller.uc_max_v", c.uc_max_v, s.uc_max_v));
            }
            _ => {}
        }
    }
    Ok(())
}

fn limit_raised(ch: &Change, key: &str, v: f64, start_v: f64) -> ConfigError {
    err(
        &ch.key,
        v,
        &format!(
            "outside the operating envelope: an actuator limit may be lowered live, never raised above its \
             start-up value {key} = {start_v} V (docs/envelope.md)"
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::live::prepare;

    fn ch(arg: &str) -> Change {
        Change::parse(arg).unwrap()
    }

    /// The refusal of `set` on the defaults (and, when given, `start`), which must name `key` and `entry`.
    fn refused(start: &Config, set: &[&str], key: &str, entry: &str) -> ConfigError {
        let changes: Vec<Change> = set.iter().map(|s| ch(s)).collect();
        let e = prepare(start, start, &changes).expect_err("outside the envelope");
        assert_eq!(e.key, key, "{e}");
        assert!(e.rule.contains("outside the operating envelope") && e.rule.contains(entry), "{e}");
        e
    }

    #[test]
    fn a_reference_beyond_the_angles_is_refused() {
        let e = refused(
            &Config::default(),
            &["scenario.reference1.value_rad=1e6"],
            "scenario.reference1.value_rad",
            "envelope.reference_rad[0] = [-10, 10]",
        );
        assert_eq!(e.value, "1000000.0", "{e}");
        refused(
            &Config::default(),
            &["scenario.reference2={ kind = \"sine\", offset_rad = 9.5, amplitude_rad = 1.0, freq_rad_s = 0.1 }"],
            "scenario.reference2",
            "envelope.reference_rad[1]",
        );
    }

    #[test]
    fn a_reference_too_fast_or_too_sharp_is_refused() {
        // 4 rad in 1 s: 7.5 rad/s at mid-transition.
        let step = "scenario.reference1={ kind = \"smooth-step\", from_rad = 5.0, to_rad = 1.0, start_s = 1.0, duration_s = 1.0 }";
        let e = refused(&Config::default(), &[step], "scenario.reference1", "envelope.reference_rate_rad_s[0] = 6");
        assert!(e.rule.contains("7.5 rad/s"), "{e}");
        // 1.9 rad/s peak but 10/sqrt(3) * 0.1 / 0.01 = 57.7 rad/s^2 (sine: a w = 0.5, a w^2 = 5; fine).
        let sharp = "scenario.reference2={ kind = \"smooth-step\", from_rad = 5.0, to_rad = 5.1, start_s = 1.0, duration_s = 0.1 }";
        refused(&Config::default(), &[sharp], "scenario.reference2", "envelope.reference_accel_rad_s2[1] = 50");
        let sine = "scenario.reference2={ kind = \"sine\", offset_rad = 1.0, amplitude_rad = 0.5, freq_rad_s = 1.0 }";
        prepare(&Config::default(), &Config::default(), &[ch(sine)]).unwrap();
    }

    #[test]
    fn a_gain_or_cap_outside_its_range_is_refused() {
        let c = Config::default();
        let e = refused(&c, &["controller.gamma=1e12"], "controller.gamma", "envelope.gamma = [1, 1000]");
        assert!(e.to_string().contains("config key `controller.gamma` = 1000000000000.0"), "{e}");
        refused(&c, &["controller.k1=2.0"], "controller.k1", "envelope.k1");
        refused(&c, &["controller.k2=1e-3"], "controller.k2", "envelope.k2");
        refused(&c, &["controller.lambda_cap_per_s=5"], "controller.lambda_cap_per_s", "envelope.lambda_cap_per_s");
        refused(
            &c,
            &["controller.alpha_hat_max=0.5"],
            "controller.alpha_hat_max",
            "envelope.alpha_hat_max = [1, 1000000]",
        );
        refused(
            &c,
            &["controller.max_abs_rate_rad_s=1e4"],
            "controller.max_abs_rate_rad_s",
            "envelope.max_abs_rate_rad_s",
        );
        refused(
            &c,
            &["controller.max_abs_angle_rad=0.5"],
            "controller.max_abs_angle_rad",
            "envelope.max_abs_angle_rad",
        );
        refused(
            &c,
            &["controller.watchdog_periods=100000"],
            "controller.watchdog_periods",
            "envelope.watchdog_periods",
        );
    }

    #[test]
    fn an_actuator_limit_is_never_raised_above_its_start_up_value() {
        let mut start = Config::default();
        (start.controller.saturate, start.controller.um_max_v, start.controller.uc_max_v) = (true, 24.0, 36.0);
        let e =
            refused(&start, &["controller.um_max_v=1e15", "controller.uc_max_v=1e15"], "controller.um_max_v", "24 V");
        assert!(e.rule.contains("start-up value controller.um_max_v = 24 V"), "{e}");
        refused(&start, &["controller.uc_max_v=36.5"], "controller.uc_max_v", "controller.uc_max_v = 36 V");
        // Lowered, then raised back to (not beyond) the start-up value: both inside.
        let (lowered, _) = prepare(&start, &start, &[ch("controller.um_max_v=12")]).unwrap();
        let (back, _) = prepare(&start, &lowered, &[ch("controller.um_max_v=24")]).unwrap();
        assert_eq!(back.controller.um_max_v, 24.0);
        let e = prepare(&start, &lowered, &[ch("controller.um_max_v=24.001")]).unwrap_err();
        assert_eq!(e.key, "controller.um_max_v", "{e}");
    }

    #[test]
    fn saturation_cannot_be_switched_off_once_on() {
        let mut start = Config::default();
        start.controller.saturate = true;
        let e = refused(&start, &["controller.saturate=false"], "controller.saturate", "cannot be switched off");
        assert_eq!(e.value, "false");
        // A run that started without it may switch it on, and off again.
        let c = Config::default();
        let (on, _) = prepare(&c, &c, &[ch("controller.saturate=true"), ch("controller.um_max_v=100")]).unwrap();
        prepare(&c, &on, &[ch("controller.saturate=false")]).unwrap();
    }

    #[test]
    fn a_refused_set_changes_nothing_and_the_edge_is_inside() {
        let c = Config::default();
        // The first key is inside, the second outside: the set is refused as a whole.
        let e = prepare(&c, &c, &[ch("controller.k2=2.0"), ch("controller.gamma=1000.5")]).unwrap_err();
        assert_eq!(e.key, "controller.gamma");
        assert_eq!(c, Config::default(), "the running configuration is untouched");
        // Every edge of the default envelope is inside it.
        let edge = [
            "controller.gamma=1000",
            "controller.k1=1e-4",
            "controller.k2=100",
            "controller.lambda_cap_per_s=500",
            "controller.alpha_hat_max=1",
            "controller.max_abs_angle_rad=1000",
            "controller.max_abs_rate_rad_s=1",
            "controller.watchdog_periods=1000",
            "controller.um_max_v=1000",
            "scenario.reference1.value_rad=-10",
            // 15/8 * 8 / 2.5 = 6 rad/s exactly (10/sqrt(3) * 8 / 6.25 = 7.4 rad/s^2).
            "scenario.reference2={ kind = \"smooth-step\", from_rad = 2.0, to_rad = 10.0, start_s = 1.0, duration_s = 2.5 }",
        ];
        let (after, _) = prepare(&c, &c, &edge.map(ch)).unwrap();
        assert_eq!((after.controller.gamma, after.controller.watchdog_periods), (1000.0, 1000));
    }

    #[test]
    fn a_schedule_outside_the_envelope_is_refused_at_start() {
        let text = "[[schedule]]\nat_s = 0.5\nkey = \"controller.gamma\"\nvalue = 1e12\n";
        let e = Config::from_toml_str(text).unwrap_err();
        assert!(e.key.starts_with("schedule[0]") && e.rule.contains("envelope.gamma"), "{e}");
        // The same schedule inside a wider envelope is accepted.
        Config::from_toml_str(&format!("{text}[envelope]\ngamma = [1.0, 1e12]\n")).unwrap();
        let e = Config::from_toml_str("[envelope]\ngamma = [10.0, 1.0]\n").unwrap_err();
        assert_eq!(e.key, "envelope.gamma", "{e}");
        let e = Config::default().with_changes(&[ch("envelope.gamma=[1.0, 1e12]")]).unwrap_err();
        assert!(e.rule.contains("not a live key: the operating envelope"), "{e}");
    }

    #[test]
    fn extents_are_the_closed_forms() {
        let x =
            ReferenceExtent::of(&Reference::SmoothStep { from_rad: 1.0, to_rad: 4.0, start_s: 0.5, duration_s: 2.0 });
        // Sampled finely, the profile's peaks agree with the closed forms.
        let r = Reference::SmoothStep { from_rad: 1.0, to_rad: 4.0, start_s: 0.5, duration_s: 2.0 };
        let (mut rate, mut accel) = (0f64, 0f64);
        for i in 0..=200_000 {
            let s = r.eval(0.5 + 2.0 * i as f64 / 200_000.0);
            rate = rate.max(s.theta_d_dot_rad_s.abs());
            accel = accel.max(s.theta_d_ddot_rad_s2.abs());
        }
        assert!((rate - x.max_rate_rad_s).abs() < 1e-9 && (accel - x.max_accel_rad_s2).abs() < 1e-6, "{x:?}");
        assert_eq!(x.angle_rad, [1.0, 4.0]);
    }
}
