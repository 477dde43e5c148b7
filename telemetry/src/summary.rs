//! The schema of `summary.json` (docs/design.md section 5). Latencies are in ns.

use serde::{Deserialize, Deserializer, Serialize};
use std::collections::BTreeMap;

/// The whole `summary.json` of a run or simulation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Summary {
    /// `run`, `lockstep` or `sim`.
    pub source: String,
    /// `arc`, `arc-paper` or `lqr`.
    pub law: String,
    /// The control period T, ns.
    pub period_ns: u64,
    /// The run's configured length, s.
    pub duration_s: f64,
    /// Control cycles run.
    pub cycles: u64,
    /// Commands not published before t_(k+1).
    pub deadline_misses: u64,
    /// Cycles without a new state.
    pub stale_inputs: u64,
    /// Records the ring or a failed output lost (trace rows missing for them): `lost_ring_full` +
    /// `lost_write_failed`.
    pub lost_records: u64,
    /// Records the RT thread could not hand to the writer (its ring full).
    #[serde(default)]
    pub lost_ring_full: u64,
    /// Trace rows the writer could not write (a full or failing disk).
    #[serde(default)]
    pub lost_write_failed: u64,
    /// States rejected (NaN/Inf, range, sequence, stamp).
    #[serde(default)]
    pub rejected_states: u64,
    /// Cycles that published the safe command.
    #[serde(default)]
    pub safe_commands: u64,
    /// Cycles alpha-hat reached controller.alpha_hat_max.
    #[serde(default)]
    pub alpha_clamps: u64,
    /// Releases skipped after overruns.
    #[serde(default)]
    pub overrun_skips: u64,
    /// Per measured quantity (wake_latency, compute_time, response_time, state_age, round_trip,
    /// plant_wake_latency): percentiles in ns.
    #[serde(default)]
    pub metrics: BTreeMap<String, MetricSummary>,
    /// alpha-hat's range.
    pub alpha_hat: AlphaSummary,
    /// The tracking figures.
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

/// One measured quantity's distribution over a run, ns.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct MetricSummary {
    /// Values recorded.
    pub count: u64,
    /// Smallest, ns.
    pub min: u64,
    /// Median, ns.
    pub p50: u64,
    /// 90th percentile, ns.
    pub p90: u64,
    /// 99th percentile, ns.
    pub p99: u64,
    /// 99.9th percentile, ns.
    pub p999: u64,
    /// 99.99th percentile, ns.
    pub p9999: u64,
    /// Largest, ns.
    pub max: u64,
    /// Mean, ns.
    pub mean: f64,
}

/// alpha-hat over a run (dimensionless).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct AlphaSummary {
    /// Smallest alpha-hat of the run (NaN without rows).
    #[serde(deserialize_with = "nan_if_null")]
    pub min: f64,
    /// Largest.
    #[serde(deserialize_with = "nan_if_null")]
    pub max: f64,
    /// The last (JSON key `final`).
    #[serde(rename = "final", deserialize_with = "nan_if_null")]
    pub final_value: f64,
    /// The configured clamp controller.alpha_hat_max.
    pub bound: f64,
    /// Whether it never exceeded the bound.
    pub within_bound: bool,
    /// Cycles whose alpha-hat step was clamped at its upper bound (trace flag ALPHA_CLAMPED): an estimate
    /// held there is not an estimate of the uncertainty any more, and the verdict says so.
    #[serde(default)]
    pub clamped_cycles: u64,
    /// Model time of the first clamped cycle, s (None: never clamped).
    #[serde(default)]
    pub first_clamped_s: Option<f64>,
}

/// How well the run tracked its references.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct TrackingSummary {
    /// The turret error e1 at the last row, rad.
    #[serde(deserialize_with = "nan_if_null")]
    pub e1_final: f64,
    /// The barrel error e2 at the last row, rad.
    #[serde(deserialize_with = "nan_if_null")]
    pub e2_final: f64,
    /// S_e1 = integral of |e1| dt, rad s (JSON key `S_e1`).
    #[serde(rename = "S_e1", deserialize_with = "nan_if_null")]
    pub s_e1: f64,
    /// S_e2 = integral of |e2| dt, rad s.
    #[serde(rename = "S_e2", deserialize_with = "nan_if_null")]
    pub s_e2: f64,
    /// First time after which |e_i| stayed inside its band, s; None if it never settled.
    pub settling_e1_s: Option<f64>,
    /// The same for e2, s.
    pub settling_e2_s: Option<f64>,
    /// The settling bands of both axes, rad.
    pub settling_band_rad: [f64; 2],
}

/// The RT settings of one process as in force (docs/design.md section 4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct RtSettings {
    /// `SCHED_FIFO` or `SCHED_OTHER` (what is in force, not what was asked).
    pub policy: String,
    /// SCHED_FIFO priority in force (0 under SCHED_OTHER).
    pub priority: u8,
    /// The CPU the RT thread is pinned to, None if not pinned.
    pub cpu: Option<usize>,
    /// Whether all pages are locked.
    pub mlockall: bool,
    /// Whether /dev/cpu_dma_latency is held at 0.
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

/// One fault or event of a run, with when it happened.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultEvent {
    /// Model time of the fault, s (0 where it has none).
    pub t_s: f64,
    /// The cycle (the plant's step for its faults).
    pub cycle: u64,
    /// Short machine-readable kind, e.g. `peer_loss`, `rejected_state`, `alpha_clamp`, `divergence`, `signal`.
    pub kind: String,
    /// What happened, in words.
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
