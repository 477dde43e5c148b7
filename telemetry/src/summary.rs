//! The schema of `summary.json` (docs/design.md section 5). Latencies are in ns.

use serde::{Deserialize, Deserializer, Serialize};
use std::collections::BTreeMap;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Summary {
    /// `run`, `lockstep` or `sim`.
    pub source: String,
    /// `arc`, `arc-paper` or `lqr`.
    pub law: String,
    pub period_ns: u64,
    pub duration_s: f64,
    pub cycles: u64,
    pub deadline_misses: u64,
    pub stale_inputs: u64,
    pub lost_records: u64,
    #[serde(default)]
    pub rejected_states: u64,
    #[serde(default)]
    pub safe_commands: u64,
    #[serde(default)]
    pub alpha_clamps: u64,
    #[serde(default)]
    pub overrun_skips: u64,
    /// Per measured quantity (wake_latency, compute_time, response_time, state_age, round_trip,
    /// plant_wake_latency): percentiles in ns.
    #[serde(default)]
    pub metrics: BTreeMap<String, MetricSummary>,
    pub alpha_hat: AlphaSummary,
    pub tracking: TrackingSummary,
    /// RT settings actually in force, per process (`controller`, `plant`).
    #[serde(default)]
    pub rt: BTreeMap<String, RtSettings>,
    /// Faults with their time (peer loss, rejected states, divergence, signals, ...).
    #[serde(default)]
    pub faults: Vec<FaultEvent>,
    /// Parameter changes (kind `change`: scheduled or live) with the cycle and time they took effect.
    /// Events, not faults: a clean run with changes still reports no faults.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub events: Vec<FaultEvent>,
    /// Offline simulator speed, simulated seconds per wall second.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sim_speed: Option<f64>,
}

/// JSON has no NaN: serde_json writes a figure that was never measured (a run without trace.csv has no
/// alpha-hat) as null, and this reads it back as NaN, so such a summary.json still parses.
fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct MetricSummary {
    pub count: u64,
    pub min: u64,
    pub p50: u64,
    pub p90: u64,
    pub p99: u64,
    pub p999: u64,
    pub p9999: u64,
    pub max: u64,
    pub mean: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct AlphaSummary {
    #[serde(deserialize_with = "nan_if_null")]
    pub min: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub max: f64,
    #[serde(rename = "final", deserialize_with = "nan_if_null")]
    pub final_value: f64,
    /// The configured clamp controller.alpha_hat_max.
    pub bound: f64,
    pub within_bound: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct TrackingSummary {
    #[serde(deserialize_with = "nan_if_null")]
    pub e1_final: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub e2_final: f64,
    #[serde(rename = "S_e1", deserialize_with = "nan_if_null")]
    pub s_e1: f64,
    #[serde(rename = "S_e2", deserialize_with = "nan_if_null")]
    pub s_e2: f64,
    /// First time after which |e_i| stayed inside its band, s; None if it never settled.
    pub settling_e1_s: Option<f64>,
    pub settling_e2_s: Option<f64>,
    pub settling_band_rad: [f64; 2],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct RtSettings {
    /// `SCHED_FIFO` or `SCHED_OTHER` (what is in force, not what was asked).
    pub policy: String,
    pub priority: u8,
    pub cpu: Option<usize>,
    pub mlockall: bool,
    pub cpu_dma_latency: bool,
    /// Each setting that could not be applied, and why.
    pub failures: Vec<String>,
    /// The kernel's preemption model (`PREEMPT_RT`, `full`, `lazy`, `voluntary`, `none`, ... or `unknown`);
    /// empty where no RT set-up was asked for (lock-step).
    #[serde(default)]
    pub preempt_model: String,
    /// Where the model was read (debugfs, /sys/kernel/realtime, the boot log, `uname -v`).
    #[serde(default)]
    pub preempt_source: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultEvent {
    pub t_s: f64,
    pub cycle: u64,
    /// Short machine-readable kind, e.g. `peer_loss`, `rejected_state`, `alpha_clamp`, `divergence`, `signal`.
    pub kind: String,
    pub detail: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_summary_without_alpha_hat_round_trips() {
        let s = Summary {
            alpha_hat: AlphaSummary { min: f64::NAN, max: f64::NAN, final_value: f64::NAN, ..Default::default() },
            tracking: TrackingSummary { e1_final: f64::NAN, ..Default::default() },
            ..Default::default()
        };
        let json = serde_json::to_string(&s).unwrap();
        assert!(json.contains("\"min\":null"), "{json}");
        let back: Summary = serde_json::from_str(&json).unwrap();
        assert!(back.alpha_hat.max.is_nan() && back.tracking.e1_final.is_nan());
        assert_eq!(back.tracking.s_e1, 0.0);
    }
}
