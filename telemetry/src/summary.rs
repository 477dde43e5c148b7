//! The schema of `summary.json` (docs/design.md section 5). Latencies are in ns.

use crate::{EventKind, FaultKind};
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
    /// `rt.timing` of a real-time run (`next-period`, `same-period`); empty in older summaries (next-period).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub timing: String,
    /// The command's deadline after t_k, ns: T under next-period timing, `rt.same_period_deadline_frac` T
    /// under same-period timing (0 in older summaries: T).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub deadline_after_ns: u64,
    /// Commands not published before their deadline.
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
    /// What ended the run before its end, if anything did: today a divergence (the plant's, in `turret run`; any,
    /// in `turret sim`), with its time, cycle and the quantity that diverged. None for a run that ran to its end.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ended_by: Option<EndCause>,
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
    pub kind: EventKind,
    /// What happened, in words.
    pub detail: String,
}

/// What ended a run early (`summary.json`'s `ended_by`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EndCause {
    /// The fault kind that ended it: `divergence`.
    pub kind: EventKind,
    /// Model time, s: of the last finite state for a plant's divergence.
    pub t_s: f64,
    /// The cycle (the plant's step of its last finite state, for its divergence; the row, in `turret sim`).
    pub cycle: u64,
    /// What diverged, e.g. `th2_dot` (the plant's state component) or `u_m` (in `turret sim`), when known.
    pub quantity: Option<String>,
    /// The fault's words.
    pub detail: String,
}

/// The start of the detail of plant-emu's `divergence` fault: `<quantity> (<meaning>) not finite`, so that the
/// quantity is read back ([`EndCause::of_divergence`]) from the one place that writes it.
pub fn plant_divergence_detail(quantity: &str, meaning: &str, rest: &str) -> String {
    format!("{quantity} ({meaning}) not finite {rest}")
}

impl EndCause {
    /// The divergence among a process's faults: the plant's `divergence` (naming the quantity), else the
    /// controller's `plant_diverged`.
    pub fn of_divergence(faults: &[FaultEvent]) -> Option<EndCause> {
        if let Some(f) = faults.iter().find(|f| f.kind == FaultKind::Divergence) {
            let quantity = f.detail.split_once(" (").map(|(q, _)| q.to_string()).filter(|q| !q.contains(' '));
            return Some(EndCause {
                kind: f.kind.clone(),
                t_s: f.t_s,
                cycle: f.cycle,
                quantity,
                detail: f.detail.clone(),
            });
        }
        let f = faults.iter().find(|f| f.kind == FaultKind::PlantDiverged)?;
        Some(EndCause {
            kind: FaultKind::Divergence.into(),
            t_s: f.t_s,
            cycle: f.cycle,
            quantity: None,
            detail: f.detail.clone(),
        })
    }
}

impl std::fmt::Display for EndCause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} at t = {} s (cycle {}): {}", self.kind, self.t_s, self.cycle, self.detail)
    }
}

fn is_zero(v: &u64) -> bool {
    *v == 0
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
        assert!(!json.contains("ended_by"), "a run that ran to its end has no ended_by: {json}");
    }

    #[test]
    fn the_divergence_that_ended_a_run_names_its_quantity_from_the_plant_s_fault() {
        let fault = |kind: &str, cycle: u64, detail: String| FaultEvent { t_s: 0.25, cycle, kind: kind.into(), detail };
        let plant = fault("divergence", 250, plant_divergence_detail("th2_dot", "barrel rate", "after this step"));
        let controller = fault("plant_diverged", 251, "the plant diverged after step 250".into());
        let e = EndCause::of_divergence(&[controller.clone(), plant]).unwrap();
        assert_eq!(
            (e.kind.as_str(), e.t_s, e.cycle, e.quantity.as_deref()),
            ("divergence", 0.25, 250, Some("th2_dot"))
        );
        assert_eq!(e.detail, "th2_dot (barrel rate) not finite after this step");
        // The controller's alone: no quantity (the wire does not carry it).
        let e = EndCause::of_divergence(&[controller]).unwrap();
        assert_eq!((e.cycle, e.quantity), (251, None));
        assert_eq!(EndCause::of_divergence(&[fault("peer_loss", 3, "gone".into())]), None);
    }
}
