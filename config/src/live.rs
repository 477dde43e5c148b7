//! Live changes: which dotted keys a running controller may change, and applying a change set to a
//! configuration with exactly the file's validation. Used by `turret set` (the request), the controller
//! (which builds the new law off its RT thread from the result) and the `[[schedule]]` of a config file.
//!
//! A change set is all-or-nothing: every key is checked, the changed configuration must pass every rule of
//! [`Config::validate`], and only then is anything applied. The result of a refused set is the old
//! configuration untouched.

use crate::{Config, ConfigError};
use serde::{Deserialize, Serialize};

/// The keys a running controller may change, with their whole subtrees (a reference can be replaced by any
/// reference kind, or one of its fields changed).
pub const LIVE_KEYS: &[&str] = &[
    "scenario.reference1",
    "scenario.reference2",
    "controller.gamma",
    "controller.k1",
    "controller.k2",
    "controller.lambda_cap_per_s",
    "controller.saturate",
    "controller.um_max_v",
    "controller.uc_max_v",
    "controller.alpha_hat_max",
    "controller.watchdog_periods",
    "controller.on_peer_loss",
    "controller.max_abs_angle_rad",
    "controller.max_abs_rate_rad_s",
];

/// One key and its new value, e.g. `controller.gamma` = 50.0 or `scenario.reference1` = an inline table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Change {
    /// Dotted key, e.g. `controller.gamma`.
    pub key: String,
    /// The new value.
    pub value: toml::Value,
}

impl Change {
    /// Parses `KEY=VALUE` as typed on a command line. VALUE is a TOML value (`4.0`, `true`,
    /// `{ kind = "constant", value_rad = 2.0 }`); a bare word that is not TOML is taken as a string
    /// (`controller.on_peer_loss=exit`).
    pub fn parse(arg: &str) -> Result<Change, ConfigError> {
        let Some((key, value)) = arg.split_once('=') else {
            return Err(err(arg, "", "expected KEY=VALUE (a dotted key as `turret config` prints it)"));
        };
        let key = key.trim();
        let text = value.trim();
        if key.is_empty() || text.is_empty() {
            return Err(err(key, text, "expected KEY=VALUE with a non-empty key and value"));
        }
        let value = match toml::from_str::<toml::Table>(&format!("v = {text}")) {
            Ok(mut t) => t.remove("v").unwrap_or(toml::Value::String(text.to_string())),
            Err(_) if text.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') => {
                toml::Value::String(text.to_string())
            }
            Err(e) => return Err(err(key, text, &format!("not a TOML value: {}", e.message().trim()))),
        };
        Ok(Change { key: key.to_string(), value })
    }

    /// `key = value` in TOML syntax (inline tables for tables), one line.
    pub fn to_line(&self) -> String {
        format!("{} = {}", self.key, inline(&self.value))
    }
}

/// A change set as one line, `key = value; key = value` (for event lists).
pub fn change_set_line(set: &[Change]) -> String {
    set.iter().map(Change::to_line).collect::<Vec<_>>().join("; ")
}

/// A value as one line of TOML.
pub(crate) fn inline(v: &toml::Value) -> String {
    match v {
        toml::Value::Table(t) => {
            // A reference's kind first, as people write it.
            let mut entries: Vec<_> = t.iter().collect();
            entries.sort_by_key(|(k, _)| *k != "kind");
            let fields: Vec<String> = entries.iter().map(|(k, v)| format!("{k} = {}", inline(v))).collect();
            format!("{{ {} }}", fields.join(", "))
        }
        toml::Value::Array(a) => format!("[{}]", a.iter().map(inline).collect::<Vec<_>>().join(", ")),
        other => other.to_string(),
    }
}

fn err(key: &str, value: impl std::fmt::Display, rule: &str) -> ConfigError {
    ConfigError { key: key.to_string(), value: value.to_string(), rule: rule.to_string() }
}

/// Whether `key` (a dotted path) may be changed while running.
pub fn is_live(key: &str) -> bool {
    LIVE_KEYS.contains(&key) || ["scenario.reference1.", "scenario.reference2."].iter().any(|p| key.starts_with(p))
}

/// Why a key that exists is not live.
fn not_live_reason(key: &str) -> String {
    let first = key.split('.').next().unwrap_or("");
    let why = match first {
        "rt" => "the real-time set-up (period, phase, cores, priorities, services) is fixed when the processes start",
        "plant" => "the plant's physics belong to plant-emu (and a real plant): the controller cannot change them",
        "run" => "the run's length and output directory are fixed when it starts",
        "schedule" => "the schedule is part of the run's file; send the changes themselves",
        "envelope" => "the operating envelope is fixed when the run starts: it bounds the live changes themselves",
        "scenario" => {
            "the initial state, uncertainty and road excitation are the emulated world, not a controller setting"
        }
        "controller" => match key {
            "controller.law" => "switching laws needs a new law state and a bumpless transfer: start a new run",
            "controller.alpha_hat0" => "the initial alpha-hat only means something at the start of a run",
            "controller" => "the table holds keys that are not live: change its live keys one by one",
            _ => {
                "changes V1 = x^T P x (a new Lyapunov or Riccati solve): alpha-hat was adapted against the old P, \
                 so the theorem's bound no longer holds across the switch; start a new run"
            }
        },
        _ => "it is not a key of the configuration",
    };
    let live = LIVE_KEYS.join(", ");
    format!("not a live key: {why} (live keys: {live})")
}

/// The table entry at a dotted path, if it exists.
fn lookup<'a>(root: &'a toml::Table, key: &str) -> Option<&'a toml::Value> {
    let mut parts = key.split('.');
    let mut cur = root.get(parts.next()?)?;
    for p in parts {
        cur = cur.as_table()?.get(p)?;
    }
    Some(cur)
}

fn set(root: &mut toml::Table, key: &str, value: toml::Value) -> bool {
    let parts: Vec<&str> = key.split('.').collect();
    let (last, path) = parts.split_last().expect("split yields at least one part");
    let mut table = root;
    for p in path {
        match table.get_mut(*p).and_then(toml::Value::as_table_mut) {
            Some(t) => table = t,
            None => return false,
        }
    }
    table.insert((*last).to_string(), value);
    true
}

impl Config {
    /// The configuration with every change of `changes` applied, validated as a whole exactly like a file.
    /// Refused (naming the key and the rule) when a key is unknown or not live, a value has the wrong type,
    /// or the result breaks a rule; `self` is never modified.
    pub fn with_changes(&self, changes: &[Change]) -> Result<Config, ConfigError> {
        let mut c = self.clone();
        // The schedule belongs to the file; validating it again for every change would recurse.
        let schedule = std::mem::take(&mut c.schedule);
        let mut root = toml::Table::try_from(&c).map_err(|e| err("", "", &format!("cannot serialise: {e}")))?;
        for ch in changes {
            let key = ch.key.as_str();
            let shown = inline(&ch.value);
            let reference_field = ["scenario.reference1.", "scenario.reference2."].iter().any(|p| key.starts_with(p));
            let old = lookup(&root, key);
            if old.is_none() && !reference_field {
                return Err(err(key, &shown, "unknown key (the keys are the dotted paths `turret config` prints)"));
            }
            if !is_live(key) {
                return Err(err(key, &shown, &not_live_reason(key)));
            }
            // TOML writes 50 for 50.0; a float key takes an integer value as the same number.
            let value = match (old, &ch.value) {
                (Some(toml::Value::Float(_)), toml::Value::Integer(i)) => toml::Value::Float(*i as f64),
                (_, v) => v.clone(),
            };
            if let (Some(o), v) = (old, &value)
                && o.type_str() != v.type_str()
            {
                return Err(err(key, &shown, &format!("must be a {}, not a {}", o.type_str(), v.type_str())));
            }
            if !set(&mut root, key, value) {
                return Err(err(key, &shown, "unknown key"));
            }
            // Each key is checked for type on its own, so a bad value is named by its own key.
            toml::Value::Table(root.clone())
                .try_into::<Config>()
                .map_err(|e| err(key, &shown, e.message().trim().lines().next().unwrap_or("invalid value")))?;
        }
        let mut out: Config = toml::Value::Table(root)
            .try_into()
            .map_err(|e| err("", "", &format!("invalid change set: {}", e.message().trim())))?;
        crate::validate::validate_base(&out)?;
        out.schedule = schedule;
        Ok(out)
    }
}

/// Which live values a [`LiveParams`] block carries (its `mask`).
pub mod live_bits {
    /// `scenario.reference1`.
    pub const REFERENCE1: u32 = 1 << 0;
    /// `scenario.reference2`.
    pub const REFERENCE2: u32 = 1 << 1;
    /// `controller.gamma`.
    pub const GAMMA: u32 = 1 << 2;
    /// `controller.k1`.
    pub const K1: u32 = 1 << 3;
    /// `controller.k2`.
    pub const K2: u32 = 1 << 4;
    /// `controller.lambda_cap_per_s`.
    pub const LAMBDA_CAP: u32 = 1 << 5;
    /// saturate, um_max_v and uc_max_v together: they form one limit.
    pub const SATURATION: u32 = 1 << 6;
    /// `controller.alpha_hat_max`.
    pub const ALPHA_HAT_MAX: u32 = 1 << 7;
    /// `controller.max_abs_angle_rad`.
    pub const MAX_ABS_ANGLE: u32 = 1 << 8;
    /// `controller.max_abs_rate_rad_s`.
    pub const MAX_ABS_RATE: u32 = 1 << 9;
    /// `controller.watchdog_periods`.
    pub const WATCHDOG_PERIODS: u32 = 1 << 10;
    /// `controller.on_peer_loss`.
    pub const ON_PEER_LOSS: u32 = 1 << 11;
}

pub(crate) fn live_bit(key: &str) -> u32 {
    use live_bits::*;
    match key {
        k if k == "scenario.reference1" || k.starts_with("scenario.reference1.") => REFERENCE1,
        k if k == "scenario.reference2" || k.starts_with("scenario.reference2.") => REFERENCE2,
        "controller.gamma" => GAMMA,
        "controller.k1" => K1,
        "controller.k2" => K2,
        "controller.lambda_cap_per_s" => LAMBDA_CAP,
        "controller.saturate" | "controller.um_max_v" | "controller.uc_max_v" => SATURATION,
        "controller.alpha_hat_max" => ALPHA_HAT_MAX,
        "controller.max_abs_angle_rad" => MAX_ABS_ANGLE,
        "controller.max_abs_rate_rad_s" => MAX_ABS_RATE,
        "controller.watchdog_periods" => WATCHDOG_PERIODS,
        "controller.on_peer_loss" => ON_PEER_LOSS,
        _ => 0,
    }
}

/// The values a change set gives its live keys, prebuilt off the RT thread: `Copy`, pointer-free, fixed
/// size, so it goes through a fixed ring and is applied at a cycle boundary by plain stores. It carries only
/// the keys of its change set (`mask`), so changes from different sources (a schedule, `turret set`) compose
/// in the order they are applied and never undo each other. No rule of the configuration relates two live
/// keys to each other, so a block valid on its own is valid in any order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveParams {
    /// [`live_bits`] of the values this block sets.
    pub mask: u32,
    /// `scenario.reference1`, `scenario.reference2`: theta_1^d(t) of the turret, theta_2^d(t) of the barrel.
    pub references: [crate::Reference; 2],
    /// `controller.gamma`: the gain gamma of (81).
    pub gamma: f64,
    /// `controller.k1`: k1 of the adaptive law (80).
    pub k1: f64,
    /// `controller.k2`: k2 of the adaptive law (80).
    pub k2: f64,
    /// `controller.lambda_cap_per_s`: the closed-loop rate cap lambda_cap, 1/s.
    pub lambda_cap_per_s: f64,
    /// `controller.saturate`: whether the actuator voltages are limited.
    pub saturate: bool,
    /// `controller.um_max_v`: the turret motor's voltage limit Um, V.
    pub um_max_v: f64,
    /// `controller.uc_max_v`: the electric cylinder's voltage limit Uc, V.
    pub uc_max_v: f64,
    /// `controller.alpha_hat_max`: the upper clamp of alpha_hat.
    pub alpha_hat_max: f64,
    /// `controller.max_abs_angle_rad`: the largest accepted |joint angle|, rad.
    pub max_abs_angle_rad: f64,
    /// `controller.max_abs_rate_rad_s`: the largest accepted |joint rate|, rad/s.
    pub max_abs_rate_rad_s: f64,
    /// `controller.watchdog_periods`: the controller's silence window, periods.
    pub watchdog_periods: u32,
    /// `controller.on_peer_loss`: what the controller does after its watchdog fired.
    pub on_peer_loss: crate::PeerLossPolicy,
}

impl LiveParams {
    /// The block of `changes`, with the values they have in `after` (the configuration with them applied).
    pub fn of_changes(after: &Config, changes: &[Change]) -> LiveParams {
        let c = &after.controller;
        LiveParams {
            mask: changes.iter().fold(0, |m, ch| m | live_bit(&ch.key)),
            references: [after.scenario.reference1, after.scenario.reference2],
            gamma: c.gamma,
            k1: c.k1,
            k2: c.k2,
            lambda_cap_per_s: c.lambda_cap_per_s,
            saturate: c.saturate,
            um_max_v: c.um_max_v,
            uc_max_v: c.uc_max_v,
            alpha_hat_max: c.alpha_hat_max,
            max_abs_angle_rad: c.max_abs_angle_rad,
            max_abs_rate_rad_s: c.max_abs_rate_rad_s,
            watchdog_periods: c.watchdog_periods,
            on_peer_loss: c.on_peer_loss,
        }
    }

    /// Whether this block sets the value(s) of `bit`, a [`live_bits`] constant.
    pub fn has(&self, bit: u32) -> bool {
        self.mask & bit != 0
    }
}

/// A change set checked against `current` (the configuration running now) and against the operating envelope
/// of `start` (the one the run started with, [`crate::envelope::check`]), and turned into the block the RT
/// thread applies, with the configuration that results (the new `current`). All or nothing: a refusal leaves
/// `current` as it was.
pub fn prepare(start: &Config, current: &Config, changes: &[Change]) -> Result<(Config, LiveParams), ConfigError> {
    let after = current.with_changes(changes)?;
    crate::envelope::check(start, &after, changes)?;
    let block = LiveParams::of_changes(&after, changes);
    Ok((after, block))
}

impl LiveParams {
    /// The change set this block stands for, each value resolved in full (a whole reference, all three
    /// saturation keys), so it means the same whatever configuration it is applied to. This is what the
    /// input record stores for replay.
    pub fn to_changes(&self) -> Vec<Change> {
        use live_bits::*;
        let f = toml::Value::Float;
        let mut out = Vec::new();
        let mut push = |key: &str, value: toml::Value| out.push(Change { key: key.to_string(), value });
        for (bit, i) in [(REFERENCE1, 0), (REFERENCE2, 1)] {
            if self.has(bit) {
                let v = toml::Value::try_from(self.references[i]).unwrap_or(toml::Value::Boolean(false));
                push(&format!("scenario.reference{}", i + 1), v);
            }
        }
        for (bit, key, v) in [
            (GAMMA, "gamma", self.gamma),
            (K1, "k1", self.k1),
            (K2, "k2", self.k2),
            (LAMBDA_CAP, "lambda_cap_per_s", self.lambda_cap_per_s),
        ] {
            if self.has(bit) {
                push(&format!("controller.{key}"), f(v));
            }
        }
        if self.has(SATURATION) {
            push("controller.saturate", toml::Value::Boolean(self.saturate));
            push("controller.um_max_v", f(self.um_max_v));
            push("controller.uc_max_v", f(self.uc_max_v));
        }
        for (bit, key, v) in [
            (ALPHA_HAT_MAX, "alpha_hat_max", self.alpha_hat_max),
            (MAX_ABS_ANGLE, "max_abs_angle_rad", self.max_abs_angle_rad),
            (MAX_ABS_RATE, "max_abs_rate_rad_s", self.max_abs_rate_rad_s),
        ] {
            if self.has(bit) {
                push(&format!("controller.{key}"), f(v));
            }
        }
        if self.has(WATCHDOG_PERIODS) {
            push("controller.watchdog_periods", toml::Value::Integer(i64::from(self.watchdog_periods)));
        }
        if self.has(ON_PEER_LOSS) {
            let v = toml::Value::try_from(self.on_peer_loss).unwrap_or(toml::Value::Boolean(false));
            push("controller.on_peer_loss", v);
        }
        out
    }
}

/// The change set as text, one `key = value` line each (inline tables), and back.
pub fn changes_to_text(changes: &[Change]) -> String {
    changes.iter().map(|c| c.to_line() + "\n").collect()
}

/// The change set of a text written by [`changes_to_text`].
pub fn changes_from_text(text: &str) -> Result<Vec<Change>, ConfigError> {
    text.lines().filter(|l| !l.trim().is_empty()).map(|l| Change::parse(&l.replacen(" = ", "=", 1))).collect()
}

/// The configuration's scheduled change sets as blocks, each prepared on top of the ones before it (and of
/// nothing else): what the controller and the simulator apply at those cycles.
pub fn scheduled_blocks(config: &Config) -> Result<Vec<(u64, LiveParams)>, ConfigError> {
    let mut cur = config.clone();
    let mut out = Vec::new();
    for (cycle, set) in scheduled_change_sets(config) {
        let (after, block) = prepare(config, &cur, &set)?;
        cur = after;
        out.push((cycle, block));
    }
    Ok(out)
}

/// The configuration's scheduled change sets as a loop applies them, one due check per cycle boundary: the
/// controller's cycle, the simulator and replay share it, so they agree on which set applies at which cycle.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Schedule {
    blocks: Vec<(u64, LiveParams)>,
    next: usize,
}

impl Schedule {
    /// The schedule of `config`, every block prepared (off the RT thread).
    pub fn of(config: &Config) -> Result<Schedule, ConfigError> {
        Ok(Schedule { blocks: scheduled_blocks(config)?, next: 0 })
    }

    /// The block due at the boundary before `cycle`, if any, with its number as the input record stores it
    /// (1 + its index). At most one per call: sets are grouped by cycle, so two never share one.
    #[inline]
    pub fn due(&mut self, cycle: u64) -> Option<(u32, LiveParams)> {
        let (at, block) = *self.blocks.get(self.next)?;
        if at > cycle {
            return None;
        }
        self.next += 1;
        Some((self.next as u32, block))
    }
}

/// A change the configuration file schedules at model time `at_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleEntry {
    /// `at_s` of a `[[schedule]]` entry: the model time of the change, s.
    pub at_s: f64,
    /// `key` of a `[[schedule]]` entry: the dotted key to change (a live key).
    pub key: String,
    /// `value` of a `[[schedule]]` entry: the key's new value.
    pub value: toml::Value,
}

impl ScheduleEntry {
    /// The cycle it takes effect at: the first k with k T >= at_s (cycle k answers the state of t_k = k T).
    pub fn cycle(&self, period_ns: u64) -> u64 {
        // A tolerance of a nanosecond keeps at_s = 4.0 on the 1 ms grid at cycle 4000, not 4001.
        ((self.at_s * 1e9 - 1.0) / period_ns as f64).ceil().max(0.0) as u64
    }
}

/// The scheduled changes of a configuration grouped by the cycle they take effect at, in cycle order
/// (entries of the same cycle form one change set, in file order).
pub fn scheduled_change_sets(config: &Config) -> Vec<(u64, Vec<Change>)> {
    let mut entries: Vec<(u64, Change)> = config
        .schedule
        .iter()
        .map(|e| (e.cycle(config.rt.period_ns), Change { key: e.key.clone(), value: e.value.clone() }))
        .collect();
    entries.sort_by_key(|(k, _)| *k);
    let mut sets: Vec<(u64, Vec<Change>)> = Vec::new();
    for (k, ch) in entries {
        match sets.last_mut() {
            Some((last, set)) if *last == k => set.push(ch),
            _ => sets.push((k, vec![ch])),
        }
    }
    sets
}

/// Every scheduled change set must apply on top of the ones before it; a refusal names `schedule[i]`.
pub(crate) fn validate_schedule(config: &Config) -> Result<(), ConfigError> {
    for (i, e) in config.schedule.iter().enumerate() {
        if !(e.at_s.is_finite() && e.at_s >= 0.0) {
            return Err(err(&format!("schedule[{i}].at_s"), e.at_s, "must be a finite time >= 0 s"));
        }
    }
    let mut cur = config.clone();
    for (cycle, set) in scheduled_change_sets(config) {
        cur = prepare(config, &cur, &set).map(|(after, _)| after).map_err(|e| {
            let i = config.schedule.iter().position(|s| s.key == e.key && s.cycle(config.rt.period_ns) == cycle);
            let at = i.map_or_else(|| "schedule".to_string(), |i| format!("schedule[{i}] ({})", e.key));
            ConfigError { key: at, value: e.value, rule: e.rule }
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Reference;

    fn ch(arg: &str) -> Change {
        Change::parse(arg).unwrap()
    }

    #[test]
    fn a_leaf_and_a_whole_reference_apply() {
        let c = Config::default();
        let n = c.with_changes(&[ch("controller.gamma=50"), ch("scenario.reference1.value_rad=4.0")]).unwrap();
        assert_eq!(n.controller.gamma, 50.0);
        assert_eq!(n.scenario.reference1, Reference::Constant { value_rad: 4.0 });
        let step = ch(
            "scenario.reference1={ kind = \"smooth-step\", from_rad = 5.0, to_rad = 2.0, start_s = 4.0, duration_s = 1.0 }",
        );
        let n = c.with_changes(&[step]).unwrap();
        assert_eq!(
            n.scenario.reference1,
            Reference::SmoothStep { from_rad: 5.0, to_rad: 2.0, start_s: 4.0, duration_s: 1.0 }
        );
        assert_eq!(c, Config::default(), "the original is untouched");
    }

    #[test]
    fn refusals_name_the_key_and_why() {
        let c = Config::default();
        let e = c.with_changes(&[ch("controller.gama=3")]).unwrap_err();
        assert!(e.key == "controller.gama" && e.rule.contains("unknown key"), "{e}");
        let e = c.with_changes(&[ch("rt.period_ns=500000")]).unwrap_err();
        assert!(e.key == "rt.period_ns" && e.rule.contains("not a live key"), "{e}");
        let e = c.with_changes(&[ch("controller.a=[2.0, 2.0]")]).unwrap_err();
        assert!(e.rule.contains("Lyapunov"), "{e}");
        let e = c.with_changes(&[ch("controller.law=lqr")]).unwrap_err();
        assert!(e.key == "controller.law" && e.rule.contains("not a live key"), "{e}");
        let e = c.with_changes(&[ch("controller.lambda_cap_per_s=1000")]).unwrap_err();
        assert!(e.key == "controller.lambda_cap_per_s" && e.rule.contains("< 1"), "{e}");
        let e = c.with_changes(&[ch("controller.gamma=\"big\"")]).unwrap_err();
        assert!(e.key == "controller.gamma" && e.rule.contains("must be a float"), "{e}");
        let e = c.with_changes(&[ch("controller.gamma=-1")]).unwrap_err();
        assert!(e.key == "controller.gamma" && e.rule.contains("> 0"), "{e}");
        let e = c.with_changes(&[ch("scenario.reference1.to_rad=2.0")]).unwrap_err();
        assert!(e.key == "scenario.reference1.to_rad" && e.rule.contains("unknown field"), "{e}");
        let e = c.with_changes(&[ch("controller.saturate=true"), ch("plant.m1_kg=1")]).unwrap_err();
        assert_eq!(e.key, "plant.m1_kg", "{e}");
        assert!(Change::parse("controller.gamma").is_err());
    }

    #[test]
    fn a_block_as_text_is_the_same_block_anywhere() {
        let base = Config::default();
        let (after, block) =
            prepare(&base, &base, &[ch("scenario.reference1.value_rad=4.0"), ch("controller.uc_max_v=9")]).unwrap();
        let text = changes_to_text(&block.to_changes());
        assert!(text.contains("scenario.reference1 = { kind = \"constant\", value_rad = 4.0 }"), "{text}");
        let (again_after, again) = prepare(&base, &base, &changes_from_text(&text).unwrap()).unwrap();
        assert_eq!(again, block, "{text}");
        assert_eq!(again_after, after);
    }

    #[test]
    fn bare_words_are_strings() {
        let n = Config::default().with_changes(&[ch("controller.on_peer_loss=exit")]).unwrap();
        assert_eq!(n.controller.on_peer_loss, crate::PeerLossPolicy::Exit);
    }

    #[test]
    fn schedule_parses_groups_by_cycle_and_is_validated() {
        let text = "[[schedule]]\nat_s = 4.0\nkey = \"scenario.reference1\"\n\
                    value = { kind = \"smooth-step\", from_rad = 5.0, to_rad = 2.0, start_s = 4.0, duration_s = 1.0 }\n\
                    [[schedule]]\nat_s = 4.0\nkey = \"controller.gamma\"\nvalue = 200.0\n\
                    [[schedule]]\nat_s = 1.0005\nkey = \"controller.k2\"\nvalue = 2.0\n";
        let c = Config::from_toml_str(text).unwrap();
        let sets = scheduled_change_sets(&c);
        assert_eq!(sets.iter().map(|(k, s)| (*k, s.len())).collect::<Vec<_>>(), vec![(1001, 1), (4000, 2)]);
        assert_eq!(Config::from_toml_str(&c.to_toml_string()).unwrap(), c, "round trip");
        let e = Config::from_toml_str("[[schedule]]\nat_s = 1.0\nkey = \"rt.phase_ns\"\nvalue = 3\n").unwrap_err();
        assert!(e.key.starts_with("schedule[0]") && e.rule.contains("not a live key"), "{e}");
        let e = Config::from_toml_str("[[schedule]]\nat_s = -1.0\nkey = \"controller.k1\"\nvalue = 3.0\n").unwrap_err();
        assert_eq!(e.key, "schedule[0].at_s");
    }
}
