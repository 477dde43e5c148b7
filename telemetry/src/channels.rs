//! The telemetry channels a run is seen through outside its own files: the MCAP recording of
//! `turret export` and the Zenoh key expressions of `turret bridge` carry the same JSON messages, each with a
//! JSON Schema (MCAP `jsonschema` schema encoding, `json` message encoding, as Foxglove and PlotJuggler read
//! them). Field names carry their units; values are the trace's own (floats round-trip exactly through JSON;
//! a non-finite float is written as `null`).

use crate::{EventKind, FaultEvent, FaultKind, TraceRow, flags};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The channels, by short name (MCAP topic `/<name>`, Zenoh key `turret/<prefix>/<name>`).
pub const CHANNELS: [&str; 5] = ["loop", "timing", "plant", "events", "status"];

/// The live Foxglove view's log topic: the events as `foxglove.Log` messages, so the app's *Log* panel lists
/// faults and live changes with their level (the `/events` channel carries the same events with their fields).
pub const LOG_TOPIC: &str = "/log";

/// The grid instant k T nearest to model time `t_s`, ns: the log time of a message about that instant, in the
/// MCAP recording and in the live Foxglove view alike (0 for a time before the run or not finite).
pub fn grid_log_time_ns(t_s: f64, period_ns: u64) -> u64 {
    let period_ns = period_ns.max(1);
    if !(t_s.is_finite() && t_s > 0.0) {
        return 0;
    }
    let k = (t_s * 1e9 / period_ns as f64).round();
    (k as u64).saturating_mul(period_ns)
}

/// Per-cycle loop data: errors, measured angles, references, commands, alpha-hat, flags.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LoopMsg {
    /// Model time of the state the command answers, s.
    pub t_s: f64,
    /// Controller cycle index.
    pub cycle: u64,
    /// Turret error e1 = theta_hat1 - theta_d1, rad.
    pub e1_rad: f64,
    /// Its rate, rad/s.
    pub e1dot_rad_s: f64,
    /// Barrel error e2 = theta_hat2 - theta_d2, rad.
    pub e2_rad: f64,
    /// Its rate, rad/s.
    pub e2dot_rad_s: f64,
    /// Measured base-space angles theta_hat = theta + theta_bar.
    pub theta_hat1_rad: f64,
    /// The barrel's (theta_hat1_rad above: the turret's), rad.
    pub theta_hat2_rad: f64,
    /// References theta^d_i(t) (from the run's configuration; absent without one).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub theta_d1_rad: Option<f64>,
    /// The barrel's reference, rad.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub theta_d2_rad: Option<f64>,
    /// Turret motor voltage u_m, V.
    pub u_m_v: f64,
    /// Barrel actuator voltage u_c, V.
    pub u_c_v: f64,
    /// The adaptive gain estimate alpha-hat (dimensionless).
    pub alpha_hat: f64,
    /// The trace's flag bits; the booleans below spell them out.
    pub flags: u32,
    /// The command was not published before t_(k+1).
    pub deadline_miss: bool,
    /// No new state this cycle.
    pub stale_input: bool,
    /// The state was rejected (NaN/Inf, range, stamp).
    pub rejected_state: bool,
    /// The safe command was published instead of the law's.
    pub safe_command: bool,
    /// The sampled ARC's gain cap was active.
    pub gain_capped: bool,
    /// Actuator saturation clipped the command.
    pub saturated: bool,
    /// alpha-hat was at its bound.
    pub alpha_clamped: bool,
    /// Releases were skipped after an overrun.
    pub overrun_skipped: bool,
}

/// Per-cycle timing, ns (absent where the source has no clock or the cycle had no such value).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimingMsg {
    /// Model time of the state the cycle answers, s.
    pub t_s: f64,
    /// Controller cycle index.
    pub cycle: u64,
    /// The controller's wake-up latency.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wake_latency_ns: Option<u64>,
    /// One law update.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub compute_ns: Option<u64>,
    /// Command publish - t_k.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub response_ns: Option<u64>,
    /// Age of the state at use.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub state_age_ns: Option<u64>,
    /// State sampled -> its command at the plant.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub round_trip_ns: Option<u64>,
    /// The plant's wake-up latency.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plant_wake_ns: Option<u64>,
}

/// The plant's state as the controller received it. The joint angles and rates are reconstructed from the
/// measured base-space values and the configured road excitation (theta = theta_hat - theta_bar), so they
/// agree with the plant's own samples to rounding.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlantMsg {
    /// Model time of the state, s.
    pub t_s: f64,
    /// Controller cycle index.
    pub cycle: u64,
    /// Turret joint angle, rad.
    pub theta1_rad: f64,
    /// Barrel joint angle, rad.
    pub theta2_rad: f64,
    /// Turret joint rate, rad/s.
    pub theta1_dot_rad_s: f64,
    /// Barrel joint rate, rad/s.
    pub theta2_dot_rad_s: f64,
    /// Road excitation of the turret, rad.
    pub theta_bar1_rad: f64,
    /// Road excitation of the barrel, rad.
    pub theta_bar2_rad: f64,
    /// Measured base-space turret angle, rad.
    pub theta_hat1_rad: f64,
    /// Measured base-space barrel angle, rad.
    pub theta_hat2_rad: f64,
    /// The plant's wake-up latency of that tick, ns.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plant_wake_ns: Option<u64>,
    /// Round trip of the previous command, ns.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub round_trip_ns: Option<u64>,
}

/// A fault or other event with its time (peer loss, rejected states, alpha clamp, overruns, signals, ...).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventMsg {
    /// Model time, s.
    pub t_s: f64,
    /// Controller cycle index (the plant's step for its events).
    pub cycle: u64,
    /// `controller`, `plant` or `bridge`.
    pub process: String,
    /// The event's kind (`peer_loss`, `rejected_state`, ...).
    pub kind: EventKind,
    /// What happened, in words.
    pub detail: String,
}

/// The run's status: counters so far (live) or at exit (export).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct StatusMsg {
    /// Model time, s.
    pub t_s: f64,
    /// Cycles run so far.
    pub cycles: u64,
    /// Cycles the run is configured for (0 if unknown).
    pub total_cycles: u64,
    /// Commands not published before the next tick.
    pub deadline_misses: u64,
    /// Cycles that published the safe command.
    pub safe_commands: u64,
    /// States rejected (NaN/Inf, range, stamp).
    pub rejected_states: u64,
    /// The latest alpha-hat (dimensionless; absent before the first cycle).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub alpha_hat: Option<f64>,
    /// Wake-up latency over the last second, ns (absent before any clocked cycle).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wake_p50_ns: Option<u64>,
    /// Its 99th percentile, ns.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wake_p99_ns: Option<u64>,
    /// Its maximum, ns.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wake_max_ns: Option<u64>,
    /// The processes' own counters when their status files exist (end of run), by process.
    pub counters: BTreeMap<String, BTreeMap<String, u64>>,
    /// `running`, or how each process ended (`controller: completed`, ...).
    pub state: String,
}

impl LoopMsg {
    /// `theta_d`: the references at the row's time, when the configuration is known.
    pub fn from_row(r: &TraceRow, theta_d: Option<[f64; 2]>) -> Self {
        let f = |bit: u32| r.flags & bit != 0;
        Self {
            t_s: r.t_s,
            cycle: r.cycle,
            e1_rad: r.x[0],
            e1dot_rad_s: r.x[1],
            e2_rad: r.x[2],
            e2dot_rad_s: r.x[3],
            theta_hat1_rad: r.theta_hat_rad[0],
            theta_hat2_rad: r.theta_hat_rad[1],
            theta_d1_rad: theta_d.map(|d| d[0]),
            theta_d2_rad: theta_d.map(|d| d[1]),
            u_m_v: r.u_v[0],
            u_c_v: r.u_v[1],
            alpha_hat: r.alpha_hat,
            flags: r.flags,
            deadline_miss: f(flags::DEADLINE_MISS),
            stale_input: f(flags::STALE_INPUT),
            rejected_state: f(flags::REJECTED_STATE),
            safe_command: f(flags::SAFE_COMMAND),
            gain_capped: f(flags::GAIN_CAPPED),
            saturated: f(flags::SATURATED),
            alpha_clamped: f(flags::ALPHA_CLAMPED),
            overrun_skipped: f(flags::OVERRUN_SKIPPED),
        }
    }
}

impl TimingMsg {
    /// The timing columns of trace row `r`.
    pub fn from_row(r: &TraceRow) -> Self {
        Self {
            t_s: r.t_s,
            cycle: r.cycle,
            wake_latency_ns: r.wake_latency_ns,
            compute_ns: r.compute_ns,
            response_ns: r.response_ns,
            state_age_ns: r.state_age_ns,
            round_trip_ns: r.round_trip_ns,
            plant_wake_ns: r.plant_wake_ns,
        }
    }
}

/// Reference and road values of one instant, as [`PlantMsg::from_row`] needs them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ProfileSample {
    /// theta^d_i and its rate.
    pub theta_d_rad: [f64; 2],
    /// The references' rates, rad/s.
    pub theta_d_dot_rad_s: [f64; 2],
    /// theta_bar_i and its rate.
    pub theta_bar_rad: [f64; 2],
    /// The road excitation's rates, rad/s.
    pub theta_bar_dot_rad_s: [f64; 2],
}

impl PlantMsg {
    /// The plant's state of trace row `r`, with the references and road values `p` at its time.
    pub fn from_row(r: &TraceRow, p: &ProfileSample) -> Self {
        // theta_hat' = e' + theta_d'; theta' = theta_hat' - theta_bar'.
        let rate = |i: usize| r.x[2 * i + 1] + p.theta_d_dot_rad_s[i] - p.theta_bar_dot_rad_s[i];
        Self {
            t_s: r.t_s,
            cycle: r.cycle,
            theta1_rad: r.theta_hat_rad[0] - p.theta_bar_rad[0],
            theta2_rad: r.theta_hat_rad[1] - p.theta_bar_rad[1],
            theta1_dot_rad_s: rate(0),
            theta2_dot_rad_s: rate(1),
            theta_bar1_rad: p.theta_bar_rad[0],
            theta_bar2_rad: p.theta_bar_rad[1],
            theta_hat1_rad: r.theta_hat_rad[0],
            theta_hat2_rad: r.theta_hat_rad[1],
            plant_wake_ns: r.plant_wake_ns,
            round_trip_ns: r.round_trip_ns,
        }
    }
}

impl EventMsg {
    /// The event of fault `f` of process `process`.
    pub fn from_fault(process: &str, f: &FaultEvent) -> Self {
        Self {
            t_s: f.t_s,
            cycle: f.cycle,
            process: process.to_string(),
            kind: f.kind.clone(),
            detail: f.detail.clone(),
        }
    }
}

/// Foxglove's well-known `foxglove.Log` message in its JSON form (the app's *Log* panel reads it by schema
/// name): an event with its time and a level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogMsg {
    /// The event's model time on the run's grid.
    pub timestamp: LogTime,
    /// `foxglove.Log` level: 1 debug, 2 info, 3 warning, 4 error, 5 fatal.
    pub level: u8,
    /// `kind: detail`.
    pub message: String,
    /// The process the event is from (`controller`, `plant`, `bridge`).
    pub name: String,
    /// Unused (`foxglove.Log` names a source file); empty.
    pub file: String,
    /// Unused; 0.
    pub line: u32,
}

/// A `foxglove.Time`: seconds and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LogTime {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds within the second.
    pub nsec: u32,
}

/// `foxglove.Log` levels.
pub mod log_level {
    /// Something done as asked (a live change applied, a peer back).
    pub const INFO: u8 = 2;
    /// A fault the run rides through (deadline miss, rejected state, safe command, clamp).
    pub const WARNING: u8 = 3;
    /// A fault that ends or degrades the run (peer loss, divergence, a signal, a write error).
    pub const ERROR: u8 = 4;
}

impl LogMsg {
    /// Event `e` as a log line at `log_ns` (its grid time). The level comes from its kind.
    pub fn of_event(e: &EventMsg, log_ns: u64) -> Self {
        use FaultKind as K;
        let level = match e.kind.known() {
            Some(K::Change | K::LiveChange | K::PeerBack | K::Applied) => log_level::INFO,
            Some(
                K::DeadlineMiss
                | K::StaleInput
                | K::RejectedState
                | K::SafeCommand
                | K::AlphaClamp
                | K::Overrun
                | K::FaultsDropped
                | K::Refused,
            ) => log_level::WARNING,
            _ => log_level::ERROR,
        };
        Self {
            timestamp: LogTime { sec: (log_ns / 1_000_000_000) as u32, nsec: (log_ns % 1_000_000_000) as u32 },
            level,
            message: format!("{}: {}", e.kind, e.detail),
            name: e.process.clone(),
            file: String::new(),
            line: 0,
        }
    }

    /// `foxglove.Log`'s JSON Schema (Foxglove's published schema, reduced to what this message carries).
    pub fn schema() -> (&'static str, String) {
        let v = serde_json::json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "foxglove.Log",
            "description": "A log message",
            "type": "object",
            "properties": {
                "timestamp": {
                    "type": "object",
                    "title": "time",
                    "properties": {
                        "sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
                    },
                    "description": "Timestamp of log message"
                },
                "level": {
                    "title": "foxglove.LogLevel",
                    "description": "Log level",
                    "oneOf": [
                        {"title": "UNKNOWN", "const": 0},
                        {"title": "DEBUG", "const": 1},
                        {"title": "INFO", "const": 2},
                        {"title": "WARNING", "const": 3},
                        {"title": "ERROR", "const": 4},
                        {"title": "FATAL", "const": 5}
                    ]
                },
                "message": {"type": "string", "description": "Log message"},
                "name": {"type": "string", "description": "Process or node name"},
                "file": {"type": "string", "description": "Filename"},
                "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"}
            }
        });
        ("foxglove.Log", v.to_string())
    }
}

/// Schema name (`turret.Loop`, ...) and JSON Schema of a channel.
pub fn schema(channel: &str) -> Option<(&'static str, String)> {
    let num = |d: &str| serde_json::json!({"type": "number", "description": d});
    // A value a message may lack is declared with its one type and left out of `required`; the message omits
    // it. Not `"type": ["number", "null"]`: the Foxglove app's (and Lichtblick's) schema reader takes one type
    // per field and drops the whole channel otherwise (seen in a live session, docs/telemetry-foxglove.md).
    let num_or_absent = |d: &str| serde_json::json!({"type": "number", "description": d, "x-optional": true});
    let int = |d: &str| serde_json::json!({"type": "integer", "description": d});
    let int_or_absent = |d: &str| serde_json::json!({"type": "integer", "description": d, "x-optional": true});
    let boolean = |d: &str| serde_json::json!({"type": "boolean", "description": d});
    let string = |d: &str| serde_json::json!({"type": "string", "description": d});
    let object = |title: &str, desc: &str, props: Vec<(&str, serde_json::Value)>| {
        let required: Vec<&str> =
            props.iter().filter(|(_, v)| v.get("x-optional").is_none()).map(|(k, _)| *k).collect();
        let properties: serde_json::Map<String, serde_json::Value> = props
            .into_iter()
            .map(|(k, mut v)| {
                if let Some(o) = v.as_object_mut() {
                    o.remove("x-optional");
                }
                (k.to_string(), v)
            })
            .collect();
        serde_json::json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": title,
            "description": desc,
            "type": "object",
            "properties": properties,
            "required": required,
        })
    };
    let t = || num("model time of the state the cycle answers, s");
    let cycle = || int("controller cycle index");
    let (name, value) = match channel {
        "loop" => (
            "turret.Loop",
            object(
                "turret.Loop",
                "one control cycle: tracking errors, measured angles, references, commands, alpha-hat, flags",
                vec![
                    ("t_s", t()),
                    ("cycle", cycle()),
                    ("e1_rad", num("turret error e1 = theta_hat1 - theta_d1, rad")),
                    ("e1dot_rad_s", num("its rate, rad/s")),
                    ("e2_rad", num("barrel error e2 = theta_hat2 - theta_d2, rad")),
                    ("e2dot_rad_s", num("its rate, rad/s")),
                    ("theta_hat1_rad", num("measured base-space turret angle, rad")),
                    ("theta_hat2_rad", num("measured base-space barrel angle, rad")),
                    ("theta_d1_rad", num_or_absent("turret reference theta_d1(t), rad")),
                    ("theta_d2_rad", num_or_absent("barrel reference theta_d2(t), rad")),
                    ("u_m_v", num("turret motor voltage, V")),
                    ("u_c_v", num("barrel actuator voltage, V")),
                    ("alpha_hat", num("adaptive gain estimate alpha-hat")),
                    ("flags", int("trace flag bits (see the booleans)")),
                    ("deadline_miss", boolean("command not published before t_(k+1)")),
                    ("stale_input", boolean("no new state this cycle")),
                    ("rejected_state", boolean("state rejected (NaN/Inf, range, stamp)")),
                    ("safe_command", boolean("safe command published instead of the law's")),
                    ("gain_capped", boolean("sampled ARC gain cap active")),
                    ("saturated", boolean("actuator saturation clipped")),
                    ("alpha_clamped", boolean("alpha-hat at its bound")),
                    ("overrun_skipped", boolean("releases skipped after an overrun")),
                ],
            ),
        ),
        "timing" => (
            "turret.Timing",
            object(
                "turret.Timing",
                "one control cycle's timing, ns; a value is absent without a clock",
                vec![
                    ("t_s", t()),
                    ("cycle", cycle()),
                    ("wake_latency_ns", int_or_absent("controller wake-up latency")),
                    ("compute_ns", int_or_absent("one law update")),
                    ("response_ns", int_or_absent("command publish - t_k")),
                    ("state_age_ns", int_or_absent("age of the state at use")),
                    ("round_trip_ns", int_or_absent("state sampled -> its command at the plant")),
                    ("plant_wake_ns", int_or_absent("plant wake-up latency")),
                ],
            ),
        ),
        "plant" => (
            "turret.PlantState",
            object(
                "turret.PlantState",
                "the plant's state as the controller received it; joint values reconstructed as theta_hat - \
                 theta_bar from the configured road excitation",
                vec![
                    ("t_s", t()),
                    ("cycle", cycle()),
                    ("theta1_rad", num("turret joint angle, rad")),
                    ("theta2_rad", num("barrel joint angle, rad")),
                    ("theta1_dot_rad_s", num("turret joint rate, rad/s")),
                    ("theta2_dot_rad_s", num("barrel joint rate, rad/s")),
                    ("theta_bar1_rad", num("road excitation of the turret, rad")),
                    ("theta_bar2_rad", num("road excitation of the barrel, rad")),
                    ("theta_hat1_rad", num("measured base-space turret angle, rad")),
                    ("theta_hat2_rad", num("measured base-space barrel angle, rad")),
                    ("plant_wake_ns", int_or_absent("the plant's wake-up latency of that tick")),
                    ("round_trip_ns", int_or_absent("round trip of the previous command")),
                ],
            ),
        ),
        "events" => (
            "turret.Event",
            object(
                "turret.Event",
                "a fault or event with its time",
                vec![
                    ("t_s", num("model time, s")),
                    ("cycle", cycle()),
                    ("process", string("controller, plant or bridge")),
                    ("kind", string("peer_loss, peer_back, rejected_state, alpha_clamp, overrun, signal, ...")),
                    ("detail", string("what happened")),
                ],
            ),
        ),
        "status" => {
            let v = object(
                "turret.Status",
                "the run's status line: counters so far and the last second's wake-up latency",
                vec![
                    ("t_s", num("model time of the newest cycle, s")),
                    ("cycles", int("cycles so far")),
                    ("total_cycles", int("cycles the run is configured for, 0 if unknown")),
                    ("deadline_misses", int("cycles so far with a deadline miss")),
                    ("safe_commands", int("cycles so far with the safe command")),
                    ("rejected_states", int("cycles so far with a rejected state")),
                    ("alpha_hat", num_or_absent("newest alpha-hat (absent before the first cycle)")),
                    ("wake_p50_ns", int_or_absent("wake-up latency p50 over the last second")),
                    ("wake_p99_ns", int_or_absent("wake-up latency p99 over the last second")),
                    ("wake_max_ns", int_or_absent("wake-up latency max over the last second")),
                    ("counters", serde_json::json!({"type": "object", "description": "per process: its counters"})),
                    ("state", string("running, or how each process ended")),
                ],
            );
            ("turret.Status", v)
        }
        _ => return None,
    };
    Some((name, value.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_channel_has_a_schema_naming_every_field() {
        let row =
            TraceRow { t_s: 0.25, x: [1.0, 2.0, 3.0, f64::NAN], flags: flags::SAFE_COMMAND, ..Default::default() };
        let samples: [(&str, serde_json::Value); 5] = [
            ("loop", serde_json::to_value(LoopMsg::from_row(&row, Some([5.0, 5.0]))).unwrap()),
            ("timing", serde_json::to_value(TimingMsg::from_row(&row)).unwrap()),
            ("plant", serde_json::to_value(PlantMsg::from_row(&row, &ProfileSample::default())).unwrap()),
            (
                "events",
                serde_json::to_value(EventMsg::from_fault(
                    "controller",
                    &FaultEvent { t_s: 0.0, cycle: 0, kind: "x".into(), detail: "y".into() },
                ))
                .unwrap(),
            ),
            ("status", serde_json::to_value(StatusMsg::default()).unwrap()),
        ];
        let full_timing = TraceRow {
            wake_latency_ns: Some(1),
            compute_ns: Some(2),
            response_ns: Some(3),
            state_age_ns: Some(4),
            round_trip_ns: Some(5),
            plant_wake_ns: Some(6),
            ..row
        };
        let full = [
            ("timing", serde_json::to_value(TimingMsg::from_row(&full_timing)).unwrap()),
            ("plant", serde_json::to_value(PlantMsg::from_row(&full_timing, &ProfileSample::default())).unwrap()),
            (
                "status",
                serde_json::to_value(StatusMsg {
                    alpha_hat: Some(1.0),
                    wake_p50_ns: Some(1),
                    wake_p99_ns: Some(2),
                    wake_max_ns: Some(3),
                    ..StatusMsg::default()
                })
                .unwrap(),
            ),
        ];
        for (channel, value) in samples.iter().chain(&full) {
            let (_, schema) = schema(channel).unwrap();
            let schema: serde_json::Value = serde_json::from_str(&schema).unwrap();
            let props = schema["properties"].as_object().unwrap();
            let required: Vec<&str> =
                schema["required"].as_array().unwrap().iter().map(|r| r.as_str().unwrap()).collect();
            let fields = value.as_object().unwrap();
            // Every field sent is declared, every required one is sent.
            for k in fields.keys() {
                assert!(props.contains_key(k), "channel {channel}: field {k} not in the schema");
            }
            for k in &required {
                assert!(fields.contains_key(*k), "channel {channel}: required {k} not sent in {value}");
            }
            // One type per field: the Foxglove app's schema reader drops a channel with a type array.
            for (k, p) in props {
                assert!(p["type"].is_string(), "channel {channel}: field {k} has type {}", p["type"]);
            }
        }
        // With every value there, a message carries every field of its schema.
        for (channel, value) in &full {
            let (_, schema) = schema(channel).unwrap();
            let schema: serde_json::Value = serde_json::from_str(&schema).unwrap();
            let mut a: Vec<&String> = schema["properties"].as_object().unwrap().keys().collect();
            let mut b: Vec<&String> = value.as_object().unwrap().keys().collect();
            a.sort();
            b.sort();
            assert_eq!(a, b, "channel {channel}");
        }
        // An absent value is an absent key, not null.
        let text = serde_json::to_string(&TimingMsg::from_row(&row)).unwrap();
        assert!(!text.contains("wake_latency_ns"), "{text}");
        assert!(schema("nope").is_none());
        // A non-finite value is null in JSON, never an invalid document.
        let text = serde_json::to_string(&LoopMsg::from_row(&row, None)).unwrap();
        assert!(text.contains("\"e2dot_rad_s\":null"), "{text}");
        assert!(text.contains("\"safe_command\":true"), "{text}");
    }

    #[test]
    fn log_times_are_on_the_grid_and_events_become_foxglove_logs() {
        assert_eq!(grid_log_time_ns(0.0015004, 1_000_000), 2_000_000);
        assert_eq!(grid_log_time_ns(-1.0, 1_000_000), 0);
        assert_eq!(grid_log_time_ns(f64::NAN, 1_000_000), 0);
        let e = EventMsg {
            t_s: 2.5,
            cycle: 2500,
            process: "controller".into(),
            kind: "peer_loss".into(),
            detail: "no state".into(),
        };
        let l = LogMsg::of_event(&e, grid_log_time_ns(e.t_s, 1_000_000));
        assert_eq!((l.timestamp.sec, l.timestamp.nsec), (2, 500_000_000));
        assert_eq!(l.level, log_level::ERROR);
        assert_eq!(l.message, "peer_loss: no state");
        let change = EventMsg { kind: "change".into(), ..e };
        assert_eq!(LogMsg::of_event(&change, 0).level, log_level::INFO);
        let (name, schema) = LogMsg::schema();
        let schema: serde_json::Value = serde_json::from_str(&schema).unwrap();
        let fields = serde_json::to_value(&l).unwrap();
        let mut a: Vec<&String> = schema["properties"].as_object().unwrap().keys().collect();
        let mut b: Vec<&String> = fields.as_object().unwrap().keys().collect();
        a.sort();
        b.sort();
        assert_eq!((name, a), ("foxglove.Log", b));
    }
}
