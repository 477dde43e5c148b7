//! From what was read ([`RunData`]) to the figures of a report: the `summary.json` content plus the details
//! only the report shows (worst cycles, counter cross-checks, histogram resolution).

use super::load::{METRICS, Problem, RunData};
use serde::Serialize;
use std::collections::BTreeMap;
use turret_telemetry::{Counter, FaultKind, MetricSummary, Summary, TraceRow, TraceStats, flags};

/// A control cycle singled out by the report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CycleEvent {
    pub cycle: u64,
    pub t_s: f64,
    pub response_ns: Option<u64>,
    pub flags: u32,
}

/// A counter as the controller's status file gives it and as the trace flags count it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CounterCheck {
    pub name: Counter,
    pub status: Option<u64>,
    pub trace_flags: Option<u64>,
    /// The value reported: the larger of the two, so nothing is hidden.
    pub value: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MetricDetail {
    /// `hlog` or `trace`.
    pub origin: String,
    pub sigfig: u8,
    pub intervals: usize,
    /// Width of the histogram bucket holding p99 and max, ns (the figures are bucket upper bounds).
    pub resolution_at_p99_ns: u64,
    pub resolution_at_max_ns: u64,
    /// Exact worst value and its cycle from the trace column, when the trace has it.
    pub worst_in_trace: Option<CycleEvent>,
    pub worst_in_trace_ns: Option<u64>,
}

/// Everything `turret report` prints, also its `--json` output.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub run_dir: String,
    pub summary: Summary,
    pub metric_details: BTreeMap<String, MetricDetail>,
    pub counters: Vec<CounterCheck>,
    /// plant-status.json counters (deadline_misses there = commands not on time at the latch).
    pub plant_counters: BTreeMap<String, u64>,
    pub process_exit: BTreeMap<String, String>,
    /// Per process, fault events counted per kind (`faults.<kind>` in its status, the ones its list dropped
    /// included) and `faults_dropped`, the number left out between the first and the latest kept.
    pub fault_counts: BTreeMap<String, BTreeMap<String, u64>>,
    /// The slowest responses (trace response_ns), worst first.
    pub worst_responses: Vec<CycleEvent>,
    /// The first cycles flagged as deadline misses in the trace.
    pub missed_cycles: Vec<CycleEvent>,
    pub trace_rows: u64,
    pub trace_missing_cycles: u64,
    pub verdict: String,
    pub notes: Vec<String>,
    pub problems: Vec<Problem>,
}

/// Percentiles of a histogram in the Summary's shape.
pub fn metric_summary(h: &hdrhistogram::Histogram<u64>) -> MetricSummary {
    if h.is_empty() {
        return MetricSummary::default();
    }
    MetricSummary {
        count: h.len(),
        min: h.min(),
        p50: h.value_at_quantile(0.50),
        p90: h.value_at_quantile(0.90),
        p99: h.value_at_quantile(0.99),
        p999: h.value_at_quantile(0.999),
        p9999: h.value_at_quantile(0.9999),
        max: h.max(),
        mean: h.mean(),
    }
}

fn trace_column(r: &TraceRow, column: &str) -> Option<u64> {
    match column {
        "wake_latency_ns" => r.wake_latency_ns,
        "compute_ns" => r.compute_ns,
        "response_ns" => r.response_ns,
        "state_age_ns" => r.state_age_ns,
        "round_trip_ns" => r.round_trip_ns,
        "plant_wake_ns" => r.plant_wake_ns,
        _ => None,
    }
}

fn event(r: &TraceRow) -> CycleEvent {
    CycleEvent { cycle: r.cycle, t_s: r.t_s, response_ns: r.response_ns, flags: r.flags }
}

/// Builds the report. `source` is `run`, `lockstep` or `sim`; None infers it from the files.
pub fn build_report(run: &mut RunData, source: Option<&str>) -> Report {
    let mut notes = std::mem::take(&mut run.notes);
    let mut problems = std::mem::take(&mut run.problems);
    let source = source.map_or_else(|| run.source.clone(), str::to_string);
    let config = run.config.clone().unwrap_or_default();
    let period_ns = config.rt.period_ns;
    let rows: &[TraceRow] = run.trace.as_ref().map_or(&[], |t| &t.rows);
    let missing = run.trace.as_ref().map_or(0, |t| t.missing_cycles());
    // Cycles before the first segment left of a rotated trace (run.trace_keep_segments): not in the trace.
    let before = run.trace.as_ref().map_or(0, |t| t.cycles_before);
    let ctrl = run.status.get("controller");
    let plant = run.status.get("plant");

    // Counters: the controller's own count, cross-checked against the per-cycle flags.
    let flag_count = |bit: u32| rows.iter().filter(|r| r.flags & bit != 0).count() as u64;
    let have_trace = run.trace.is_some();
    let counters = check_counters(rows, ctrl, have_trace, missing, before, &mut problems, &mut notes);
    let counter = |name: Counter| counters.iter().find(|c| c.name == name).map_or(0, |c| c.value);

    // Trace gaps: explained only by counted lost records.
    gap_problems(run, missing, &mut problems, &mut notes);

    // The deadline is t_k + T (same-period: + its fraction of T) and response_ns is measured from t_k: the flag
    // and the column must agree.
    let deadline_ns = config.rt.command_deadline_after_ns();
    let over_t = rows.iter().filter(|r| r.response_ns.is_some_and(|ns| ns >= deadline_ns)).count() as u64;
    let flagged = flag_count(flags::DEADLINE_MISS);
    if source == "run" && have_trace && over_t != flagged {
        notes.push(format!(
            "trace.csv: {over_t} cycles have response_ns >= the deadline {deadline_ns} ns after t_k, {flagged} carry \
             the deadline-miss flag"
        ));
    }

    // A decimated trace ends at its last kept cycle, up to decimate - 1 before the run's last.
    let decimate = run.trace.as_ref().map_or(1, |t| t.decimate);
    let trace_cycles = match rows.last() {
        Some(r) if decimate > 1 => (r.cycle / decimate + 1) * decimate,
        _ => before + rows.len() as u64 + missing,
    };
    let cycles = match ctrl {
        Some(s) => {
            if have_trace
                && trace_cycles + (decimate - 1) + counter(Counter::LostRecords).saturating_sub(missing) < s.cycles
            {
                problems.push(Problem {
                    file: run.trace.as_ref().map_or("trace.csv", |t| t.last_file()).into(),
                    // The line after the last row, when the trace is one file.
                    line: run.trace.as_ref().is_none_or(|t| t.files.len() <= 1).then_some(rows.len() + 1),
                    message: format!(
                        "ends after {} rows, but controller-status.json reports {} cycles (truncated trace?)",
                        rows.len(),
                        s.cycles
                    ),
                });
            }
            if decimate > 1 { s.cycles } else { s.cycles.max(trace_cycles) }
        }
        None => trace_cycles,
    };
    if let Some(s) = ctrl
        && run.config.is_some()
        && s.exit_reason() == Some(turret_telemetry::ExitReason::Completed)
        && s.cycles != config.run.cycles(period_ns)
    {
        notes.push(format!(
            "the controller completed {} cycles, the configuration asks for {}",
            s.cycles,
            config.run.cycles(period_ns)
        ));
    }

    // Latency metrics.
    let (metrics, metric_details) = latency_metrics(run, rows);

    // alpha-hat and tracking from the trace.
    let (alpha_hat, tracking) = trace_alpha_tracking(rows, config.controller.alpha_hat_max);

    let FromStatus { rt, mut faults, mut events, process_exit, fault_counts } = from_status(run);
    let prev = run.previous_summary.as_ref().filter(|s| s.source == "sim" && source == "sim");
    if let Some(p) = prev {
        faults.extend(p.faults.iter().cloned());
        events.extend(p.events.iter().cloned());
    }
    // A run the plant's divergence ended (either status says so): the plant's fault names what diverged.
    let diverged = run.status.values().any(|s| s.exit_reason() == Some(turret_telemetry::ExitReason::PlantDiverged));
    let ended_by = if diverged {
        ["plant", "controller"]
            .iter()
            .filter_map(|p| run.status.get(*p))
            .find_map(|s| turret_telemetry::EndCause::of_divergence(&s.faults))
    } else {
        prev.and_then(|p| p.ended_by.clone())
    };
    events.sort_by_key(|e| e.cycle);
    faults.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));

    let law = run
        .config
        .as_ref()
        .map(|c| c.controller.law.as_str().to_string())
        .or_else(|| run.previous_summary.as_ref().map(|s| s.law.clone()))
        .unwrap_or_else(|| "unknown".into());

    let summary = Summary {
        source: source.clone(),
        law,
        period_ns,
        duration_s: cycles as f64 * period_ns as f64 * 1e-9,
        cycles,
        timing: if source == "run" { config.rt.timing_name().to_string() } else { String::new() },
        deadline_after_ns: if source == "run" { deadline_ns } else { 0 },
        deadline_misses: counter(Counter::DeadlineMisses),
        stale_inputs: counter(Counter::StaleInputs),
        lost_records: counter(Counter::LostRecords),
        lost_ring_full: ctrl.map_or(0, |s| s.counter(Counter::LostRingFull)),
        lost_write_failed: ctrl.map_or(0, |s| s.counter(Counter::LostWriteFailed)),
        rejected_states: counter(Counter::RejectedStates),
        safe_commands: counter(Counter::SafeCommands),
        alpha_clamps: counter(Counter::AlphaClamps),
        overrun_skips: counter(Counter::OverrunSkips),
        metrics,
        alpha_hat,
        tracking,
        rt,
        faults,
        events,
        ended_by,
        sim_speed: prev.and_then(|p| p.sim_speed),
    };

    let mut worst: Vec<&TraceRow> = rows.iter().filter(|r| r.response_ns.is_some()).collect();
    worst.sort_by(|a, b| b.response_ns.cmp(&a.response_ns).then(a.cycle.cmp(&b.cycle)));
    let worst_responses: Vec<CycleEvent> = worst.iter().take(5).map(|r| event(r)).collect();
    let missed_cycles: Vec<CycleEvent> =
        rows.iter().filter(|r| r.flags & flags::DEADLINE_MISS != 0).take(20).map(event).collect();

    let mut report = Report {
        run_dir: run.dir.display().to_string(),
        summary,
        metric_details,
        counters,
        plant_counters: plant.map(|p| p.counters.clone()).unwrap_or_default(),
        process_exit,
        fault_counts,
        worst_responses,
        missed_cycles,
        trace_rows: rows.len() as u64,
        trace_missing_cycles: missing,
        verdict: String::new(),
        notes,
        problems,
    };
    report.verdict = super::text::verdict(&report.summary, report.worst_responses.first());
    report
}

/// What the processes' status files say beyond their counters: RT settings, faults and events (parameter
/// changes and refused live changes are events), exit reasons, fault counts.
#[derive(Default)]
struct FromStatus {
    rt: BTreeMap<String, turret_telemetry::RtSettings>,
    faults: Vec<turret_telemetry::FaultEvent>,
    events: Vec<turret_telemetry::FaultEvent>,
    process_exit: BTreeMap<String, String>,
    fault_counts: BTreeMap<String, BTreeMap<String, u64>>,
}

fn from_status(run: &RunData) -> FromStatus {
    let mut rt = BTreeMap::new();
    let mut faults = Vec::new();
    let mut events = Vec::new();
    let mut process_exit = BTreeMap::new();
    let mut fault_counts = BTreeMap::new();
    for (p, s) in &run.status {
        let counts: BTreeMap<String, u64> = s
            .counters
            .iter()
            .filter_map(|(k, v)| {
                if k == "faults_dropped" {
                    Some((k.clone(), *v))
                } else {
                    k.strip_prefix("faults.").map(|k| (k.to_string(), *v))
                }
            })
            .collect();
        if !counts.is_empty() {
            fault_counts.insert(p.clone(), counts);
        }
        rt.insert(p.clone(), s.rt.clone());
        // A process lists its parameter changes and refused live changes with its faults (kinds `change`,
        // `change_refused`); they are events.
        for f in &s.faults {
            if f.kind == FaultKind::Change || f.kind == FaultKind::ChangeRefused {
                events.push(f.clone())
            } else {
                faults.push(f.clone())
            }
        }
        process_exit.insert(p.clone(), s.exit.clone());
    }
    FromStatus { rt, faults, events, process_exit, fault_counts }
}

/// Trace gaps are explained only by counted lost records: the first 10 unexplained ones are problems.
fn gap_problems(run: &RunData, missing: u64, problems: &mut Vec<Problem>, notes: &mut Vec<String>) {
    let ctrl = run.status.get("controller");
    if let Some(t) = run.trace.as_ref() {
        let lost = ctrl.map_or(0, |s| s.counter(Counter::LostRecords));
        if missing > lost {
            for g in t.gaps.iter().take(10) {
                problems.push(Problem {
                    file: t.file_name(g.file).into(),
                    line: Some(g.line),
                    message: format!(
                        "cycle jumps from {} to {} ({} cycles missing)",
                        g.after_cycle,
                        g.next_cycle,
                        g.missing()
                    ),
                });
            }
            if t.gaps.len() > 10 {
                notes.push(format!("{} cycle gaps in trace.csv in all (first 10 named)", t.gaps.len()));
            }
        }
    }
}

/// The controller's own counts, cross-checked against the per-cycle flags of the trace (and the lost records
/// against its missing cycles): an inconsistency of a strict counter is a problem, of another a note.
#[allow(clippy::too_many_arguments)]
fn check_counters(
    rows: &[TraceRow],
    ctrl: Option<&turret_telemetry::ProcessStatus>,
    have_trace: bool,
    missing: u64,
    before: u64,
    problems: &mut Vec<Problem>,
    notes: &mut Vec<String>,
) -> Vec<CounterCheck> {
    let flag_count = |bit: u32| rows.iter().filter(|r| r.flags & bit != 0).count() as u64;
    let mut counters = Vec::new();
    for (name, bit, strict) in [
        (Counter::DeadlineMisses, Some(flags::DEADLINE_MISS), true),
        (Counter::StaleInputs, Some(flags::STALE_INPUT), true),
        (Counter::RejectedStates, Some(flags::REJECTED_STATE), false),
        (Counter::SafeCommands, Some(flags::SAFE_COMMAND), false),
        (Counter::AlphaClamps, Some(flags::ALPHA_CLAMPED), false),
        (Counter::OverrunSkips, Some(flags::OVERRUN_SKIPPED), false),
        (Counter::LostRecords, None, true),
        (Counter::PeerLosses, None, false),
    ] {
        let status = ctrl.map(|s| s.counter(name));
        let trace_flags = match bit {
            Some(b) if have_trace => Some(flag_count(b)),
            None if have_trace && name == Counter::LostRecords => Some(missing),
            _ => None,
        };
        let value = status.unwrap_or(0).max(trace_flags.unwrap_or(0));
        if let (Some(s), Some(t)) = (status, trace_flags) {
            // Rows lost from the trace may carry flags the trace cannot show.
            let consistent = if name == Counter::LostRecords { t <= s } else { t <= s && s <= t + missing + before };
            if !consistent {
                let msg = format!(
                    "controller-status.json counts {name} = {s}, trace.csv {} {t}{}",
                    if name == Counter::LostRecords { "misses cycles:" } else { "flags" },
                    if name == Counter::LostRecords { " (missing cycles not counted as lost records)" } else { "" }
                );
                if strict {
                    problems.push(Problem { file: "controller-status.json".into(), line: None, message: msg });
                } else {
                    notes.push(msg);
                }
            }
        }
        counters.push(CounterCheck { name, status, trace_flags, value });
    }
    counters
}

/// The latency metrics of the interval logs, each with its resolution and the worst cycle of the trace.
fn latency_metrics(
    run: &RunData,
    rows: &[TraceRow],
) -> (BTreeMap<String, MetricSummary>, BTreeMap<String, MetricDetail>) {
    let mut metrics = BTreeMap::new();
    let mut metric_details = BTreeMap::new();
    for (name, column) in METRICS {
        let Some(m) = run.metrics.get(name) else { continue };
        let s = metric_summary(&m.hist);
        let worst_row = rows.iter().filter_map(|r| trace_column(r, column).map(|v| (v, r))).max_by_key(|(v, _)| *v);
        metric_details.insert(
            name.to_string(),
            MetricDetail {
                origin: m.origin.into(),
                sigfig: m.hist.sigfig(),
                intervals: m.intervals.len(),
                resolution_at_p99_ns: m.hist.equivalent_range(s.p99),
                resolution_at_max_ns: m.hist.equivalent_range(s.max),
                worst_in_trace: worst_row.map(|(_, r)| event(r)),
                worst_in_trace_ns: worst_row.map(|(v, _)| v),
            },
        );
        metrics.insert(name.to_string(), s);
    }
    (metrics, metric_details)
}

/// alpha-hat's range against `bound` and the tracking figures, from the trace (NaN when it has no row).
fn trace_alpha_tracking(
    rows: &[TraceRow],
    bound: f64,
) -> (turret_telemetry::AlphaSummary, turret_telemetry::TrackingSummary) {
    let mut stats = TraceStats::default();
    for r in rows {
        stats.push(r);
    }
    if stats.rows() > 0 {
        (stats.alpha(bound), stats.tracking())
    } else {
        let mut a = turret_telemetry::AlphaSummary { bound, ..Default::default() };
        a.min = f64::NAN;
        a.max = f64::NAN;
        a.final_value = f64::NAN;
        (a, Default::default())
    }
}
