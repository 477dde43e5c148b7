//! (e) The witness: while a real run of plant-emu + controller goes on (as (b) starts it), bare absolute-timer
//! loops in this process (SCHED_FIFO below both processes, one per witnessed core) record every wake-up
//! with its CLOCK_MONOTONIC instants, and a passive iceoryx2 subscriber on `<prefix>/command` records every
//! command's `t_publish_ns` (the trace has model time only). Afterwards each controller deadline miss (and
//! each plant tick without an on-time command, inferred from the commands) gets its CLOCK_MONOTONIC span,
//! and [`correlate`] decides whether a witness also stalled within +-window of it (the loop's target: "every
//! deadline miss at a moment when the bare loop also stalled": a miss the machine explains is not the code's).
//!
//! Caveat the report repeats: a witness shares its core with the controller or the plant at a LOWER
//! priority, so the RT process running long (not only the machine stalling) also delays it. A stall seen
//! by the witness of the OTHER core, or one longer than the controller's own busy time, is the stronger
//! evidence; the per-miss lines give both.

use crate::system::{self, SystemResult};
use ipc_types::{CommandSample, command_flags, command_service_name, create_node_in, create_subscriber, open_service};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use turret_rt::monotonic_now_ns;
use turret_rt::setup::{RtRequest, apply};
use turret_rt::ticker::Ticker;
use turret_telemetry::{Counter, RtSettings, TraceRow, flags};

/// One wake-up of a witness loop, CLOCK_MONOTONIC ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WakeSample {
    pub release_ns: u64,
    pub wake_ns: u64,
}

impl WakeSample {
    pub fn latency_ns(&self) -> u64 {
        self.wake_ns.saturating_sub(self.release_ns)
    }
}

/// An interval of CLOCK_MONOTONIC time an event occupied (a late cycle: from its t_k to its publish).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Span {
    pub start_ns: u64,
    pub end_ns: u64,
}

/// The largest witness stall that coincides with an event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StallHit {
    pub release_ns: u64,
    pub latency_ns: u64,
}

/// What the witnesses saw around one event.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Coincidence {
    /// Some witness was recording over the whole event span.
    pub covered: bool,
    /// Per witness (same order as given): its largest stall within the window, if any.
    pub stalls: Vec<Option<StallHit>>,
}

impl Coincidence {
    pub fn explained(&self) -> bool {
        self.stalls.iter().any(Option::is_some)
    }
}

/// One witness made ready for the search.
struct Prepared {
    /// Its stalls, by release.
    stalls: Vec<WakeSample>,
    /// The longest stall (bounds the backward scan).
    longest_ns: u64,
    /// First release .. last wake-up.
    coverage: Option<(u64, u64)>,
}

/// For each event span, the largest wake-up stall (latency > `threshold_ns`) of each witness whose
/// [release, wake] interval overlaps [start - window, end + window]. Pure: the unit tests feed it synthetic
/// instants.
pub fn correlate(events: &[Span], witnesses: &[&[WakeSample]], threshold_ns: u64, window_ns: u64) -> Vec<Coincidence> {
    let prepared: Vec<Prepared> = witnesses
        .iter()
        .map(|w| {
            let mut stalls: Vec<WakeSample> = w.iter().copied().filter(|s| s.latency_ns() > threshold_ns).collect();
            stalls.sort_by_key(|s| s.release_ns);
            let longest = stalls.iter().map(WakeSample::latency_ns).max().unwrap_or(0);
            let first = w.iter().map(|s| s.release_ns).min();
            let last = w.iter().map(|s| s.wake_ns).max();
            Prepared { stalls, longest_ns: longest, coverage: first.zip(last) }
        })
        .collect();
    events
        .iter()
        .map(|e| {
            let lo = e.start_ns.saturating_sub(window_ns);
            let hi = e.end_ns.saturating_add(window_ns);
            let covered = prepared.iter().any(|p| p.coverage.is_some_and(|(a, b)| a <= e.start_ns && b >= e.end_ns));
            let stalls = prepared
                .iter()
                .map(|p| {
                    let end = p.stalls.partition_point(|s| s.release_ns <= hi);
                    p.stalls[..end]
                        .iter()
                        .rev()
                        .take_while(|s| s.release_ns.saturating_add(p.longest_ns) >= lo)
                        .filter(|s| s.wake_ns >= lo)
                        .max_by_key(|s| s.latency_ns())
                        .map(|s| StallHit { release_ns: s.release_ns, latency_ns: s.latency_ns() })
                })
                .collect();
            Coincidence { covered, stalls }
        })
        .collect()
}

/// Whether a coinciding stall cannot be the controller itself holding its core: a witness on another core
/// stalled, or the one on the controller's core stalled longer than the controller ran in that cycle (from
/// its wake-up, t_k + phase + wake latency, to its publish, t_k + response). `witness_cpus[i]` is the core of
/// witness i of `c.stalls`.
pub fn stall_beyond_controller(
    m: &LocatedMiss,
    c: &Coincidence,
    witness_cpus: &[usize],
    controller_cpu: usize,
    phase_ns: u64,
) -> bool {
    let ran_ns = m.response_ns.saturating_sub(phase_ns + m.wake_latency_ns.unwrap_or(0));
    c.stalls.iter().zip(witness_cpus).any(|(s, cpu)| s.is_some_and(|s| *cpu != controller_cpu || s.latency_ns > ran_ns))
}

/// One command as the passive subscriber saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SeenCommand {
    pub cycle: u64,
    pub answers_seq: u64,
    pub t_state_ns: u64,
    pub t_publish_ns: u64,
    pub flags: u32,
}

impl SeenCommand {
    fn from_sample(c: &CommandSample) -> Self {
        Self {
            cycle: c.cycle,
            answers_seq: c.answers_seq,
            t_state_ns: c.t_state_ns,
            t_publish_ns: c.t_publish_ns,
            flags: c.flags,
        }
    }
}

/// How a miss got its CLOCK_MONOTONIC span.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Located {
    /// Its own command was seen: t_k = t_publish - response.
    Observed,
    /// Its command was not seen; t_k from the nearest observed cycle on the grid (no overrun skip between).
    Estimated { from_cycle: u64 },
    /// No usable anchor.
    Unknown,
}

/// A controller deadline miss with its instants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocatedMiss {
    pub cycle: u64,
    pub t_s: f64,
    pub response_ns: u64,
    pub wake_latency_ns: Option<u64>,
    pub compute_ns: Option<u64>,
    /// [t_k, t_k + response] on CLOCK_MONOTONIC.
    pub span: Option<Span>,
    pub located: Located,
}

/// The controller's deadline misses of `trace` (rows sorted by cycle), placed on CLOCK_MONOTONIC with the
/// commands the subscriber saw.
pub fn locate_misses(trace: &[TraceRow], seen: &[SeenCommand], period_ns: u64) -> Vec<LocatedMiss> {
    let response: BTreeMap<u64, u64> = trace.iter().filter_map(|r| r.response_ns.map(|v| (r.cycle, v))).collect();
    // t_k of every cycle whose command was seen (a cycle publishes at most one command; the END_OF_RUN one
    // comes after the last cycle and has no trace row of its own).
    let anchors: BTreeMap<u64, u64> = seen
        .iter()
        .filter(|c| c.flags & command_flags::END_OF_RUN == 0)
        .filter_map(|c| response.get(&c.cycle).map(|r| (c.cycle, c.t_publish_ns.saturating_sub(*r))))
        .collect();
    let skips: BTreeSet<u64> =
        trace.iter().filter(|r| r.flags & flags::OVERRUN_SKIPPED != 0).map(|r| r.cycle).collect();
    // Releases between cycles a < b are consecutive ticks unless some cycle in (a, b] skipped releases.
    let no_skip_between = |a: u64, b: u64| skips.range(a.min(b) + 1..=a.max(b)).next().is_none();
    trace
        .iter()
        .filter(|r| r.flags & flags::DEADLINE_MISS != 0)
        .filter_map(|r| {
            let response_ns = r.response_ns?;
            let (t_k, located) = if let Some(t_k) = anchors.get(&r.cycle) {
                (Some(*t_k), Located::Observed)
            } else {
                let before = anchors.range(..r.cycle).next_back();
                let after = anchors.range(r.cycle..).next();
                let pick = [before, after]
                    .into_iter()
                    .flatten()
                    .filter(|(c, _)| no_skip_between(**c, r.cycle))
                    .min_by_key(|(c, _)| c.abs_diff(r.cycle));
                match pick {
                    Some((&c, &t)) => {
                        let t_k = if c <= r.cycle {
                            t.saturating_add((r.cycle - c).saturating_mul(period_ns))
                        } else {
                            t.saturating_sub((c - r.cycle).saturating_mul(period_ns))
                        };
                        (Some(t_k), Located::Estimated { from_cycle: c })
                    }
                    None => (None, Located::Unknown),
                }
            };
            Some(LocatedMiss {
                cycle: r.cycle,
                t_s: r.t_s,
                response_ns,
                wake_latency_ns: r.wake_latency_ns,
                compute_ns: r.compute_ns,
                span: t_k.map(|t| Span { start_ns: t, end_ns: t.saturating_add(response_ns) }),
                located,
            })
        })
        .collect()
}

/// Plant ticks without an on-time command, inferred from the commands seen.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct PlantLate {
    /// Ticks j (t_j = j T) at which no command answering state j-1 had been published before t_j.
    pub late_ticks: Vec<u64>,
    /// Ticks left out because the subscriber lost a command that may have served them.
    pub uncertain_ticks: u64,
    /// The ticks examined: (first after the plant started, last served by the run).
    pub range: Option<(u64, u64)>,
}

/// The plant's rule (plant_loop.rs: on time at tick k iff answers_seq + 1 == k and t_publish < t_k, phase 0)
/// applied to the commands seen. `lost_cycles`: cycles that published a command (the trace has a response)
/// the subscriber did not see. A plant overrun's skipped ticks count here as late (the plant counts them
/// as overrun_skips instead).
pub fn plant_late_ticks(seen: &[SeenCommand], lost_cycles: &[u64], period_ns: u64) -> PlantLate {
    let mut cmds: Vec<SeenCommand> =
        seen.iter().copied().filter(|c| c.flags & command_flags::END_OF_RUN == 0).collect();
    cmds.sort_by_key(|c| c.cycle);
    let on_time = |c: &SeenCommand| c.t_publish_ns < c.answers_seq.saturating_add(1).saturating_mul(period_ns);
    let Some(first) = cmds.iter().find(|c| on_time(c) && c.flags & command_flags::SAFE_COMMAND == 0) else {
        return PlantLate::default();
    };
    let start = first.answers_seq + 1;
    let Some(end) = cmds.iter().map(|c| c.answers_seq + 1).max() else {
        return PlantLate::default();
    };
    let served: BTreeSet<u64> = cmds.iter().filter(|c| on_time(c)).map(|c| c.answers_seq + 1).collect();
    // A lost command answered a state between its seen neighbours' states: those ticks are unknown.
    let mut uncertain: Vec<(u64, u64)> = Vec::new();
    for &lost in lost_cycles {
        let i = cmds.partition_point(|c| c.cycle < lost);
        let a_prev = if i > 0 { cmds[i - 1].answers_seq } else { 0 };
        let a_next = cmds.get(i).map_or(u64::MAX, |c| c.answers_seq);
        // States a_prev < s < a_next, i.e. ticks a_prev + 2 ..= a_next.
        uncertain.push((a_prev.saturating_add(2), a_next));
    }
    let is_uncertain = |j: u64| uncertain.iter().any(|&(a, b)| a <= j && j <= b);
    let mut late_ticks = Vec::new();
    let mut uncertain_ticks = 0;
    for j in start + 1..=end {
        if served.contains(&j) {
            continue;
        }
        if is_uncertain(j) {
            uncertain_ticks += 1;
        } else {
            late_ticks.push(j);
        }
    }
    PlantLate { late_ticks, uncertain_ticks, range: Some((start + 1, end)) }
}

/// Cycles that published a command (response recorded) which the subscriber did not see.
pub fn lost_cycles(trace: &[TraceRow], seen: &[SeenCommand]) -> Vec<u64> {
    let seen_cycles: BTreeSet<u64> =
        seen.iter().filter(|c| c.flags & command_flags::END_OF_RUN == 0).map(|c| c.cycle).collect();
    trace.iter().filter(|r| r.response_ns.is_some() && !seen_cycles.contains(&r.cycle)).map(|r| r.cycle).collect()
}

// ---------------------------------------------------------------------------------------------------------
// The threads.

/// Where and how a witness (or the subscriber's poll loop) runs.
#[derive(Debug, Clone, Copy)]
pub struct ThreadSpec {
    pub cpu: usize,
    pub priority: u8,
    pub phase_ns: u64,
    pub mlockall: bool,
}

#[derive(Debug)]
pub struct WitnessRun {
    pub spec: ThreadSpec,
    pub samples: Vec<WakeSample>,
    /// The preallocated buffer filled up before the run ended (later wake-ups are not recorded).
    pub full: bool,
    pub settings: RtSettings,
}

fn rt_request(spec: &ThreadSpec) -> RtRequest {
    // The run's processes hold /dev/cpu_dma_latency; the witness must not change what they run under.
    RtRequest { cpu: spec.cpu, priority: spec.priority, mlockall: spec.mlockall, cpu_dma_latency: false }
}

/// A bare loop on the grid (phase `spec.phase_ns`) recording every wake-up until `stop` or `capacity`.
pub fn spawn_witness(
    spec: ThreadSpec,
    period_ns: u64,
    capacity: usize,
    stop: Arc<AtomicBool>,
) -> std::io::Result<JoinHandle<WitnessRun>> {
    std::thread::Builder::new().name(format!("witness-{}", spec.cpu)).spawn(move || {
        let guard = apply(&rt_request(&spec));
        // Written once up front so every page is resident before the loop.
        let mut samples = vec![WakeSample::default(); capacity];
        let mut n = 0;
        let mut full = false;
        let mut ticker = Ticker::starting_after(monotonic_now_ns(), period_ns, spec.phase_ns);
        let stopped = || stop.load(Ordering::Relaxed) || turret_rt::signal::stop_requested();
        while let Some(rel) = ticker.wait(stopped) {
            if n == samples.len() {
                full = true;
                break;
            }
            samples[n] = WakeSample { release_ns: rel.release_ns, wake_ns: rel.wake_ns };
            n += 1;
        }
        samples.truncate(n);
        WitnessRun { spec, samples, full, settings: turret_rt::setup::record(&guard.settings) }
    })
}

#[derive(Debug)]
pub struct MonitorRun {
    pub seen: Vec<SeenCommand>,
    pub full: bool,
    pub settings: RtSettings,
}

/// The passive subscriber on `<prefix>/command`, polled once a period at `spec.phase_ns` (its buffer holds
/// two commands, so it loses one only when held off for more than a period). Its subscriber exists before
/// this returns Ok, so it sees the run's first command.
pub fn spawn_monitor(
    spec: ThreadSpec,
    period_ns: u64,
    capacity: usize,
    prefix: &str,
    ipc_root_dir: &str,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<JoinHandle<MonitorRun>> {
    let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel::<Result<(), String>>(1);
    let name = command_service_name(prefix);
    let root = ipc_root_dir.to_string();
    let h = std::thread::Builder::new().name("command-monitor".into()).spawn(move || {
        let guard = apply(&rt_request(&spec));
        let empty = MonitorRun { seen: Vec::new(), full: false, settings: turret_rt::setup::record(&guard.settings) };
        let sub = match create_node_in("loop_bench_monitor", &root).and_then(|node| {
            let service = open_service::<CommandSample>(&node, &name, period_ns)?;
            let sub = create_subscriber(&service, &name)?;
            Ok((node, service, sub))
        }) {
            Ok(s) => s,
            Err(e) => {
                let _ = ready_tx.send(Err(e.to_string()));
                return empty;
            }
        };
        let (_node, _service, sub) = sub;
        let mut seen = vec![SeenCommand::default(); capacity];
        let mut n = 0;
        let mut full = false;
        let _ = ready_tx.send(Ok(()));
        let mut ticker = Ticker::starting_after(monotonic_now_ns(), period_ns, spec.phase_ns);
        let stopped = || stop.load(Ordering::Relaxed) || turret_rt::signal::stop_requested();
        'poll: while ticker.wait(stopped).is_some() {
            while let Ok(Some(sample)) = sub.receive() {
                if n == seen.len() {
                    full = true;
                    break 'poll;
                }
                seen[n] = SeenCommand::from_sample(&sample);
                n += 1;
            }
        }
        // The last command (END_OF_RUN) may arrive after the final poll.
        while let Ok(Some(sample)) = sub.receive() {
            if n < seen.len() {
                seen[n] = SeenCommand::from_sample(&sample);
                n += 1;
            }
        }
        seen.truncate(n);
        MonitorRun { seen, full, settings: turret_rt::setup::record(&guard.settings) }
    })?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(h),
        Ok(Err(e)) => {
            let _ = h.join();
            anyhow::bail!("command monitor on `{}`: {e}", command_service_name(prefix))
        }
        Err(_) => anyhow::bail!("the command monitor thread ended before subscribing"),
    }
}

// ---------------------------------------------------------------------------------------------------------
// The part.

#[derive(Debug, Clone)]
pub struct Plan {
    pub period_ns: u64,
    pub witnesses: Vec<ThreadSpec>,
    pub monitor: ThreadSpec,
    pub threshold_ns: u64,
    pub window_ns: u64,
    pub ipc_root_dir: String,
    pub controller_cpu: usize,
    pub controller_phase_ns: u64,
}

#[derive(Debug)]
pub struct Report {
    pub system: SystemResult,
    pub witnesses: Vec<WitnessRun>,
    pub monitor: MonitorRun,
    pub trace_rows: usize,
    pub misses: Vec<(LocatedMiss, Option<Coincidence>)>,
    pub lost_cycles: usize,
    pub plant_late: PlantLate,
    pub plant_coincidence: Vec<Coincidence>,
    pub threshold_ns: u64,
    pub window_ns: u64,
    pub period_ns: u64,
    pub controller_cpu: usize,
    pub controller_phase_ns: u64,
}

pub fn read_trace(path: &Path) -> anyhow::Result<Vec<TraceRow>> {
    let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        rows.push(TraceRow::parse_csv(line).map_err(|e| anyhow::anyhow!("{} line {}: {e}", path.display(), i + 1))?);
    }
    rows.sort_by_key(|r| r.cycle);
    Ok(rows)
}

/// Starts the witnesses and the subscriber, runs the pair for `duration_s` (system::run), stops the
/// threads, and places every miss.
pub fn run(plan: &Plan, config: &Path, dir: &Path, prefix: &str, duration_s: u64) -> anyhow::Result<Report> {
    // Connection (<= 5 s), the run, the flush and the stop grace of system::run, with room.
    let capacity = ((duration_s + 60) * 1_000_000_000 / plan.period_ns) as usize;
    let stop = Arc::new(AtomicBool::new(false));
    let monitor = spawn_monitor(plan.monitor, plan.period_ns, capacity, prefix, &plan.ipc_root_dir, stop.clone())?;
    let mut handles = Vec::new();
    for spec in &plan.witnesses {
        match spawn_witness(*spec, plan.period_ns, capacity, stop.clone()) {
            Ok(h) => handles.push(h),
            Err(e) => {
                stop.store(true, Ordering::Relaxed);
                return Err(anyhow::anyhow!("cannot start the witness on core {}: {e}", spec.cpu));
            }
        }
    }
    // Let the witnesses reach their loops before the pair starts.
    std::thread::sleep(std::time::Duration::from_millis(100));
    let system = system::run(config, dir, prefix, duration_s);
    stop.store(true, Ordering::Relaxed);
    let witnesses: Vec<WitnessRun> = handles
        .into_iter()
        .map(|h| h.join().map_err(|_| anyhow::anyhow!("a witness thread panicked")))
        .collect::<anyhow::Result<_>>()?;
    let monitor = monitor.join().map_err(|_| anyhow::anyhow!("the command monitor thread panicked"))?;
    let system = system?;

    let trace = read_trace(&dir.join("trace.csv"))?;
    let located = locate_misses(&trace, &monitor.seen, plan.period_ns);
    let samples: Vec<&[WakeSample]> = witnesses.iter().map(|w| &w.samples[..]).collect();
    let spans: Vec<Span> = located.iter().filter_map(|m| m.span).collect();
    let mut verdicts = correlate(&spans, &samples, plan.threshold_ns, plan.window_ns).into_iter();
    let misses = located.into_iter().map(|m| (m, m.span.and_then(|_| verdicts.next()))).collect();
    let lost = lost_cycles(&trace, &monitor.seen);
    let plant_late = plant_late_ticks(&monitor.seen, &lost, plan.period_ns);
    let plant_spans: Vec<Span> = plant_late
        .late_ticks
        .iter()
        .map(|j| Span { start_ns: (j - 1) * plan.period_ns, end_ns: j * plan.period_ns })
        .collect();
    let plant_coincidence = correlate(&plant_spans, &samples, plan.threshold_ns, plan.window_ns);
    Ok(Report {
        system,
        witnesses,
        monitor,
        trace_rows: trace.len(),
        misses,
        lost_cycles: lost.len(),
        plant_late,
        plant_coincidence,
        threshold_ns: plan.threshold_ns,
        window_ns: plan.window_ns,
        period_ns: plan.period_ns,
        controller_cpu: plan.controller_cpu,
        controller_phase_ns: plan.controller_phase_ns,
    })
}

fn us(ns: u64) -> String {
    format!("{:.0}", ns as f64 / 1000.0)
}

/// Counts of a set of verdicts: (explained, unexplained but covered, not covered or without instant).
fn tally<'a>(verdicts: impl Iterator<Item = Option<&'a Coincidence>>) -> (usize, usize, usize) {
    let (mut e, mut u, mut n) = (0, 0, 0);
    for v in verdicts {
        match v {
            Some(c) if c.explained() => e += 1,
            Some(c) if c.covered => u += 1,
            _ => n += 1,
        }
    }
    (e, u, n)
}

impl Report {
    /// Origin of the printed times: the first witness release.
    fn origin_ns(&self) -> u64 {
        self.witnesses.iter().filter_map(|w| w.samples.first().map(|s| s.release_ns)).min().unwrap_or(0)
    }

    fn stall_text(&self, c: &Coincidence) -> String {
        let parts: Vec<String> = c
            .stalls
            .iter()
            .zip(&self.witnesses)
            .filter_map(|(s, w)| s.map(|s| format!("core {} {} us", w.spec.cpu, us(s.latency_ns))))
            .collect();
        if parts.is_empty() { "none".into() } else { parts.join(", ") }
    }

    /// (misses with a stall on another core, misses with a stall the controller cannot have caused).
    fn stall_origins(&self) -> (usize, usize) {
        let cpus: Vec<usize> = self.witnesses.iter().map(|w| w.spec.cpu).collect();
        let mut elsewhere = 0;
        let mut beyond = 0;
        for (m, c) in &self.misses {
            let Some(c) = c else { continue };
            if c.stalls.iter().zip(&cpus).any(|(s, cpu)| s.is_some() && *cpu != self.controller_cpu) {
                elsewhere += 1;
            }
            if stall_beyond_controller(m, c, &cpus, self.controller_cpu, self.controller_phase_ns) {
                beyond += 1;
            }
        }
        (elsewhere, beyond)
    }

    /// The printed lines of part (e).
    pub fn lines(&self) -> Vec<String> {
        let mut out = Vec::new();
        let t0 = self.origin_ns();
        let rel_s = |t: u64| t.saturating_sub(t0) as f64 * 1e-9;
        for w in &self.witnesses {
            let stalls = w.samples.iter().filter(|s| s.latency_ns() > self.threshold_ns).count();
            let max = w.samples.iter().map(WakeSample::latency_ns).max().unwrap_or(0);
            out.push(format!(
                "witness core {} FIFO {} (phase {} us): {} wake-ups, {} stalls > {} us, max {} us{}",
                w.spec.cpu,
                w.spec.priority,
                us(w.spec.phase_ns),
                w.samples.len(),
                stalls,
                us(self.threshold_ns),
                us(max),
                if w.full { " (buffer full: the end of the run is not witnessed)" } else { "" }
            ));
        }
        out.push(format!(
            "command subscriber: {} commands seen, {} of the trace's {} rows' commands not seen{}",
            self.monitor.seen.len(),
            self.lost_cycles,
            self.trace_rows,
            if self.monitor.full { " (buffer full)" } else { "" }
        ));
        let (e, u, n) = tally(self.misses.iter().map(|(_, c)| c.as_ref()));
        let status_misses = self.system.controller.as_ref().ok().map(|s| s.counter(Counter::DeadlineMisses));
        out.push(format!(
            "controller deadline misses: {} in the trace (status: {}); with a witness stall > {} us within +-{} ms: \
             {e}; without: {u}; not placed or not witnessed: {n}",
            self.misses.len(),
            status_misses.map_or("n/a".into(), |v| v.to_string()),
            us(self.threshold_ns),
            self.window_ns as f64 * 1e-6,
        ));
        // Misses whose coinciding stall was also seen away from the controller's own core (stronger: not
        // merely the controller itself holding its core).
        let (elsewhere, beyond) = self.stall_origins();
        if e > 0 {
            out.push(format!(
                "  of the {e} with a stall: {elsewhere} with one on another core than the controller's (core {}); \
                 {beyond} with a stall the controller cannot have caused (on another core, or longer than the \
                 controller ran in that cycle)",
                self.controller_cpu,
            ));
        }
        // Every unexplained miss; the explained ones only up to a few.
        const EXPLAINED_SHOWN: usize = 10;
        let mut explained_shown = 0;
        for (m, c) in &self.misses {
            let explained = c.as_ref().is_some_and(Coincidence::explained);
            if explained {
                explained_shown += 1;
                if explained_shown > EXPLAINED_SHOWN {
                    continue;
                }
            }
            let at = match m.span {
                Some(s) => format!("{:.3} s after the witness start (t_k = {} ns)", rel_s(s.start_ns), s.start_ns),
                None => "no CLOCK_MONOTONIC instant".into(),
            };
            let how = match m.located {
                Located::Observed => String::new(),
                Located::Estimated { from_cycle } => format!(", instant estimated from cycle {from_cycle}"),
                Located::Unknown => String::new(),
            };
            out.push(format!(
                "  {} cycle {} (model t = {:.3} s) at {at}: response {} us (late by {} us), wake {} us, compute {} \
                 us{how}; witness stall: {}",
                if explained { "explained  " } else { "UNEXPLAINED" },
                m.cycle,
                m.t_s,
                us(m.response_ns),
                us(m.response_ns.saturating_sub(self.period_ns)),
                m.wake_latency_ns.map_or("-".into(), us),
                m.compute_ns.map_or("-".into(), us),
                c.as_ref().map_or("not witnessed".into(), |c| self.stall_text(c)),
            ));
        }
        if explained_shown > EXPLAINED_SHOWN {
            out.push(format!(
                "  ... and {} more explained (all in loop-bench.json)",
                explained_shown - EXPLAINED_SHOWN
            ));
        }
        let (pe, pu, pn) = tally(self.plant_coincidence.iter().map(Some));
        let plant_status = self.system.plant.as_ref().ok().map(|s| {
            let (m, safe, skips) = (
                s.counter(Counter::DeadlineMisses),
                s.counter(Counter::SafeCommands),
                s.counter(Counter::OverrunSkips),
            );
            format!("deadline_misses {m} + safe-command ticks {safe} + overrun_skips {skips} = {}", m + safe + skips)
        });
        out.push(format!(
            "plant ticks without an on-time command (inferred from the commands seen): {} (plant status: {}), {} \
             uncertain (commands not seen); with a witness stall: {pe}; without: {pu}; not witnessed: {pn}",
            self.plant_late.late_ticks.len(),
            plant_status.unwrap_or_else(|| "n/a".into()),
            self.plant_late.uncertain_ticks,
        ));
        for (j, c) in self.plant_late.late_ticks.iter().zip(&self.plant_coincidence) {
            if !c.explained() {
                out.push(format!(
                    "  UNEXPLAINED plant tick {j} at {:.3} s after the witness start",
                    rel_s(j * self.period_ns)
                ));
            }
        }
        out.push(
            "(a witness shares its core with the controller or the plant at a lower priority: the process \
             running long delays it too (a witness released with it wakes after it); a stall on the other core, or \
             longer than the controller ran in that cycle, points at the machine)"
                .to_string(),
        );
        out
    }

    pub fn json(&self) -> serde_json::Value {
        let t0 = self.origin_ns();
        let (e, u, n) = tally(self.misses.iter().map(|(_, c)| c.as_ref()));
        let (pe, pu, pn) = tally(self.plant_coincidence.iter().map(Some));
        let misses: Vec<serde_json::Value> = self
            .misses
            .iter()
            .map(|(m, c)| {
                serde_json::json!({
                    "cycle": m.cycle,
                    "t_s": m.t_s,
                    "response_ns": m.response_ns,
                    "wake_latency_ns": m.wake_latency_ns,
                    "compute_ns": m.compute_ns,
                    "t_k_mono_ns": m.span.map(|s| s.start_ns),
                    "since_witness_start_s": m.span.map(|s| s.start_ns.saturating_sub(t0) as f64 * 1e-9),
                    "estimated": !matches!(m.located, Located::Observed),
                    "witness_stalls_ns": c.as_ref().map(|c| c.stalls.iter().map(|s| s.map(|s| s.latency_ns)).collect::<Vec<_>>()),
                    "explained": c.as_ref().is_some_and(Coincidence::explained),
                })
            })
            .collect();
        serde_json::json!({
            "threshold_ns": self.threshold_ns,
            "window_ns": self.window_ns,
            "witness_cpus": self.witnesses.iter().map(|w| w.spec.cpu).collect::<Vec<_>>(),
            "witness_wakeups": self.witnesses.iter().map(|w| w.samples.len()).collect::<Vec<_>>(),
            "witness_stalls": self.witnesses.iter().map(|w| w.samples.iter().filter(|s| s.latency_ns() > self.threshold_ns).count()).collect::<Vec<_>>(),
            "commands_seen": self.monitor.seen.len(),
            "commands_not_seen": self.lost_cycles,
            "controller_misses": self.misses.len(),
            "controller_misses_with_stall": e,
            "controller_misses_without_stall": u,
            "controller_misses_unplaced": n,
            "controller_misses_with_stall_on_another_core": self.stall_origins().0,
            "controller_misses_with_stall_beyond_controller": self.stall_origins().1,
            "misses": misses,
            "plant_late_ticks": self.plant_late.late_ticks.len(),
            "plant_late_uncertain": self.plant_late.uncertain_ticks,
            "plant_late_with_stall": pe,
            "plant_late_without_stall": pu,
            "plant_late_unwitnessed": pn,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    const US: u64 = 1_000;

    /// A witness on the 1 ms grid from 0 to `n` ms with 5 us latency, except the given (tick, latency) stalls.
    fn witness(n: u64, stalls: &[(u64, u64)]) -> Vec<WakeSample> {
        (0..n)
            .map(|k| {
                let lat = stalls.iter().find(|(t, _)| *t == k).map_or(5 * US, |(_, l)| *l);
                WakeSample { release_ns: k * MS + 250 * US, wake_ns: k * MS + 250 * US + lat }
            })
            .collect()
    }

    #[test]
    fn a_miss_next_to_a_stall_is_explained_and_one_far_away_is_not() {
        let w = witness(1000, &[(100, 900 * US), (500, 150 * US)]);
        let events = [
            // Overlaps the 0.9 ms stall at 100.25 ms.
            Span { start_ns: 100 * MS, end_ns: 101 * MS + 200 * US },
            // 1.5 ms after the stall ended (101.15 ms): inside the 2 ms window.
            Span { start_ns: 102 * MS + 650 * US, end_ns: 103 * MS + 700 * US },
            // 3 ms after: outside.
            Span { start_ns: 104 * MS + 200 * US, end_ns: 105 * MS + 300 * US },
            // Next to a 150 us wake-up: below the 200 us threshold.
            Span { start_ns: 500 * MS, end_ns: 501 * MS + 100 * US },
        ];
        let v = correlate(&events, &[&w], 200 * US, 2 * MS);
        assert_eq!(v.len(), 4);
        assert_eq!(v[0].stalls[0], Some(StallHit { release_ns: 100 * MS + 250 * US, latency_ns: 900 * US }));
        assert!(v[0].explained() && v[1].explained());
        assert!(!v[2].explained() && v[2].covered);
        assert!(!v[3].explained() && v[3].covered);
    }

    #[test]
    fn the_stall_may_come_before_the_miss_window_edge_and_the_largest_wins() {
        let ev = [Span { start_ns: 42 * MS, end_ns: 43 * MS }];
        // A 9 ms stall released 8.75 ms before the event still overlaps its window.
        let w = witness(100, &[(33, 9 * MS), (40, 700 * US), (41, 300 * US)]);
        let v = correlate(&ev, &[&w], 200 * US, 2 * MS);
        assert_eq!(v[0].stalls[0].map(|s| s.latency_ns), Some(9 * MS));
        // Without it the larger of the two nearer stalls wins.
        let w2 = witness(100, &[(40, 700 * US), (41, 300 * US)]);
        let v = correlate(&ev, &[&w2], 200 * US, 2 * MS);
        assert_eq!(v[0].stalls[0].map(|s| s.latency_ns), Some(700 * US));
        // With a 1 ms window only the stall ending at 41.55 ms reaches [42.5, 43.5] ms.
        let v = correlate(&[Span { start_ns: 42 * MS + 500 * US, end_ns: 43 * MS + 500 * US }], &[&w2], 200 * US, MS);
        assert_eq!(v[0].stalls[0].map(|s| s.latency_ns), Some(300 * US));
        // A stall just after the window's end is out of reach.
        let late = witness(100, &[(46, MS)]);
        let v = correlate(&ev, &[&late], 200 * US, 2 * MS);
        assert_eq!(v[0].stalls[0], None);
    }

    #[test]
    fn per_witness_results_and_coverage() {
        let core1 = witness(200, &[]);
        let core0 = witness(200, &[(150, 2 * MS)]);
        let ev = [Span { start_ns: 151 * MS, end_ns: 152 * MS }, Span { start_ns: 500 * MS, end_ns: 501 * MS }];
        let v = correlate(&ev, &[&core1, &core0], 200 * US, 2 * MS);
        assert_eq!(v[0].stalls[0], None);
        assert!(v[0].stalls[1].is_some());
        assert!(v[0].explained() && v[0].covered);
        // After both witnesses stopped: not covered, not explained.
        assert!(!v[1].covered && !v[1].explained());
        assert!(correlate(&ev, &[], 200 * US, 2 * MS).iter().all(|c| !c.covered && !c.explained()));
    }

    #[test]
    fn a_stall_on_the_controllers_core_counts_only_when_longer_than_the_controller_ran() {
        let miss = |response_ns, wake_latency_ns| LocatedMiss {
            cycle: 0,
            t_s: 0.0,
            response_ns,
            wake_latency_ns: Some(wake_latency_ns),
            compute_ns: Some(US),
            span: None,
            located: Located::Observed,
        };
        let hit = |latency_ns| Some(StallHit { release_ns: 0, latency_ns });
        let on1 = Coincidence { covered: true, stalls: vec![hit(400 * US), None] };
        let on0 = Coincidence { covered: true, stalls: vec![None, hit(300 * US)] };
        let cpus = [1, 0];
        // Woken 6 ms late, ran 5 us: a 400 us witness stall on its core is not the controller's doing.
        assert!(stall_beyond_controller(&miss(6_505 * US, 6_000 * US), &on1, &cpus, 1, 500 * US));
        // Woken on time, ran 1.2 ms itself: the same stall may be the controller holding its core.
        assert!(!stall_beyond_controller(&miss(1_710 * US, 10 * US), &on1, &cpus, 1, 500 * US));
        // A stall on the other core always counts.
        assert!(stall_beyond_controller(&miss(1_710 * US, 10 * US), &on0, &cpus, 1, 500 * US));
        let none = Coincidence { covered: true, stalls: vec![None, None] };
        assert!(!stall_beyond_controller(&miss(6_505 * US, 6_000 * US), &none, &cpus, 1, 500 * US));
    }

    fn row(cycle: u64, response_ns: Option<u64>, fl: u32) -> TraceRow {
        TraceRow { cycle, response_ns, flags: fl, t_s: cycle as f64 * 1e-3, ..Default::default() }
    }

    fn cmd(cycle: u64, answers_seq: u64, t_publish_ns: u64) -> SeenCommand {
        SeenCommand { cycle, answers_seq, t_state_ns: answers_seq * MS, t_publish_ns, flags: 0 }
    }

    #[test]
    fn misses_are_placed_from_their_own_command_or_estimated_on_the_grid() {
        // Cycle c released at (1000 + c) ms + 0.5 ms; responses 0.52 ms except the misses.
        let resp = |c: u64| if c == 3 || c == 7 || c == 9 { 1_300 * US } else { 520 * US };
        let trace: Vec<TraceRow> = (0..10)
            .map(|c| {
                let fl = if resp(c) >= MS { flags::DEADLINE_MISS } else { 0 }
                    | if c == 8 { flags::OVERRUN_SKIPPED } else { 0 };
                row(c, Some(resp(c)), fl)
            })
            .collect();
        // The subscriber lost cycles 7 and 9 (and 8 skipped releases: 9 cannot be placed from 6).
        let seen: Vec<SeenCommand> =
            [0u64, 1, 2, 3, 4, 5, 6].iter().map(|&c| cmd(c, 1000 + c, (1000 + c) * MS + resp(c))).collect();
        let m = locate_misses(&trace, &seen, MS);
        assert_eq!(m.len(), 3);
        assert_eq!(m[0].located, Located::Observed);
        assert_eq!(m[0].span, Some(Span { start_ns: 1003 * MS, end_ns: 1003 * MS + 1_300 * US }));
        assert_eq!(m[1].located, Located::Estimated { from_cycle: 6 });
        assert_eq!(m[1].span.map(|s| s.start_ns), Some(1007 * MS));
        assert_eq!(m[2].located, Located::Unknown);
        assert_eq!(m[2].span, None);
        assert_eq!(lost_cycles(&trace, &seen), vec![7, 8, 9]);
    }

    #[test]
    fn reads_back_a_trace_written_by_the_trace_writer() {
        let path = std::env::temp_dir().join(format!("loop-bench-witness-trace-{}.csv", std::process::id()));
        {
            let f = std::fs::File::create(&path).unwrap();
            let mut w = turret_telemetry::TraceWriter::new(f).unwrap();
            for c in [1u64, 0, 2] {
                let fl = if c == 2 { flags::DEADLINE_MISS } else { 0 };
                w.write(&row(c, Some(400 * US + c * 700 * US), fl)).unwrap();
            }
            w.flush().unwrap();
        }
        let rows = read_trace(&path).unwrap();
        assert_eq!(rows.iter().map(|r| r.cycle).collect::<Vec<_>>(), vec![0, 1, 2]);
        assert_eq!(rows[2].response_ns, Some(1_800 * US));
        std::fs::write(&path, format!("{}\n1,2,3\n", turret_telemetry::TRACE_HEADER)).unwrap();
        let e = read_trace(&path).unwrap_err().to_string();
        assert!(e.contains("line 2"), "{e}");
        std::fs::remove_file(&path).ok();
        assert!(read_trace(&path).is_err());
    }

    #[test]
    fn plant_late_ticks_follow_the_plant_rule() {
        // States seq 100.. at (seq) ms; commands at seq ms + 0.5 ms, except seq 105 answered at 106.2 ms (late
        // for tick 106) and seq 108 never answered (a stale controller cycle).
        let mut seen = Vec::new();
        let mut cycle = 0;
        for seq in 100..112u64 {
            if seq == 108 {
                continue;
            }
            let t = if seq == 105 { 106 * MS + 200 * US } else { seq * MS + 500 * US };
            seen.push(cmd(cycle, seq, t));
            cycle += 1;
        }
        seen.push(SeenCommand { cycle, answers_seq: 111, flags: command_flags::END_OF_RUN, ..Default::default() });
        let p = plant_late_ticks(&seen, &[], MS);
        assert_eq!(p.range, Some((102, 112)));
        assert_eq!(p.late_ticks, vec![106, 109]);
        assert_eq!(p.uncertain_ticks, 0);
        // The subscriber lost the command between cycles 2 and 4 (cycle 3): ticks between are uncertain.
        let without3: Vec<SeenCommand> = seen.iter().copied().filter(|c| c.cycle != 3).collect();
        let p = plant_late_ticks(&without3, &[3], MS);
        assert_eq!(p.late_ticks, vec![106, 109]);
        assert_eq!(p.uncertain_ticks, 1);
        assert_eq!(plant_late_ticks(&[], &[], MS), PlantLate::default());
    }
}
