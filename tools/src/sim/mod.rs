//! `turret sim`: the offline closed loop (sampled like the real-time system, or continuous-time with a stiff
//! integrator), its trace and summary, and the paper's Figs 6-13 (`--figures`).

mod continuous;
mod figures;
#[cfg(test)]
mod realism_tests;
mod rosenbrock;

pub use turret_sim::{divergence, sampled};

pub use divergence::Divergence;
#[allow(unused_imports)] // for the lock-step comparison of `turret run`
pub use sampled::{DelaySamples, SampledRun, sampled_rows, sampled_rows_with_delay, trace_decimation, trace_row};

use crate::UsageError;
use crate::sweep::feasibility::{self, Feasibility};
use anyhow::Context;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use turret_config::{Config, Law};
use turret_telemetry::inputs::InputsFile;
use turret_telemetry::{
    Decimation, FaultEvent, FaultKind, Summary, TraceOptions, TraceRow, TraceStats, TraceWriter, flags,
};

use turret_rt::cli::LawParser;

#[derive(Debug, clap::Args)]
#[command(long_about = "Offline closed loop of the truth plant and a control law.\n\n\
                  Sampled (default): the plant is stepped at 1/RATE with zero-order hold and the controller \
                  updated each period, with the real-time loop's one-sample delay (--delay-samples 1): the \
                  command computed from state k is applied on [t_(k+1), t_(k+2)). Continuous (--continuous): \
                  the paper-exact law on the truth plant, integrated by a stiff Rosenbrock method with error \
                  control.\n\n\
                  Writes DIR/trace.csv (one row per 1 ms; --decimate N keeps every N-th, --no-trace none), \
                  DIR/summary.json (from every row, whatever is written), DIR/config.toml and, sampled, \
                  DIR/metrics.json (the figures of a `turret sweep` row, judged by [outcome]) and, without a \
                  [[schedule]], DIR/feasibility.json (what physics allows the scenario with its limits, whatever \
                  the law: feasible, with margin, t_min_s and t_sure_s, as `turret sweep` judges it). The output is \
                  estimated first and refused (exit 2) when it does not fit the free space; a DIR that already \
                  holds a run is refused unless --overwrite. Divergence \
                  (a non-finite value, |u| > 1e12 V, |x| > 1e6, alpha_hat above controller.alpha_hat_max) \
                  stops the run with exit code 1 and names the time and the quantity.\n\n\
                  --figures runs continuous ARC, 1 kHz ARC and LQR into DIR/<case>/ and draws the paper's \
                  Figs 6-13 overlaid, with a table against the paper's claims.")]
pub struct Args {
    /// TOML file overlaid on the embedded defaults (the paper's Section VI).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Control law (default: controller.law of the configuration, `arc` by default). With --continuous,
    /// `arc` and `arc-paper` both run the paper's continuous law.
    #[arg(long, value_parser = LawParser)]
    pub law: Option<Law>,
    /// Sampling rate, Hz; the period 1/RATE must be a whole number of microseconds. Default: 1e9 /
    /// rt.period_ns when the --config file sets it, else 1000.
    #[arg(long, value_name = "HZ", conflicts_with = "continuous")]
    pub rate: Option<f64>,
    /// Continuous-time law and stiff integration instead of sampling.
    #[arg(long)]
    pub continuous: bool,
    /// Periods between a state and the start of its command's hold interval (1 = the real-time loop).
    #[arg(long, value_name = "0|1", default_value_t = 1, value_parser = clap::value_parser!(u8).range(0..=1),
          conflicts_with = "continuous")]
    pub delay_samples: u8,
    /// Simulated time, s. Default: run.duration_s when the --config file sets it, else 20.
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Output directory (created). Required unless --figures (default `sim-figures`).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Run the paper comparison (continuous ARC, 1 kHz ARC, LQR) and draw Figs 6-13.
    #[arg(long)]
    pub figures: bool,
    /// Write the figure data (CSV) but no SVG/PNG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Relative tolerance of the continuous integrator.
    #[arg(long, value_name = "TOL", default_value_t = 1e-6)]
    pub rtol: f64,
    /// Absolute tolerance of the continuous integrator.
    #[arg(long, value_name = "TOL", default_value_t = 1e-9)]
    pub atol: f64,
    #[command(flatten)]
    pub output: crate::rundir::OutputArgs,
}

/// What reaches trace.csv.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceOut {
    pub write: bool,
    pub decimation: Decimation,
}

impl TraceOut {
    pub fn from_args(no_trace: bool, decimate: Option<u64>) -> TraceOut {
        TraceOut { write: !no_trace, decimation: decimate.and_then(Decimation::every).unwrap_or_default() }
    }

    /// Writes the choice into the configuration that goes to DIR/config.toml, for `turret report`.
    pub fn record_in(&self, config: &mut Config) {
        config.run.trace = self.write;
        config.run.trace_decimate = self.decimation.n();
    }

    /// Rows of trace.csv out of `rows` candidate rows (flagged ones not counted: they are rare offline).
    pub fn rows_of(&self, rows: u64) -> u64 {
        if self.write { rows.div_ceil(self.decimation.n()) } else { 0 }
    }
}

pub const DEFAULT_RATE_HZ: f64 = 1000.0;
pub const DEFAULT_DURATION_S: f64 = 20.0;

/// The rate (from rt.period_ns) and duration (run.duration_s) a config file sets explicitly, so that a
/// complete file (a sweep reproducer) replays with no option while a partial one keeps the CLI defaults.
fn file_rate_and_duration(file: Option<&Path>) -> (Option<f64>, Option<f64>) {
    let Some(table) = file.and_then(|p| std::fs::read_to_string(p).ok()).and_then(|t| t.parse::<toml::Table>().ok())
    else {
        return (None, None);
    };
    let get = |t: &str, k: &str| table.get(t).and_then(|v| v.get(k)).cloned();
    let rate = get("rt", "period_ns").and_then(|v| v.as_integer()).filter(|p| *p > 0).map(|p| 1e9 / p as f64);
    let duration = get("run", "duration_s").and_then(|v| v.as_float());
    (rate, duration)
}

/// How one simulation is to be run.
#[derive(Debug, Clone)]
pub struct Case {
    pub config: Config,
    pub continuous: bool,
    pub delay: DelaySamples,
    pub rtol: f64,
    pub atol: f64,
    pub trace: TraceOut,
    /// Keep every output row in memory (the figures need them; a long run must not).
    pub keep_rows: bool,
}

impl Case {
    /// Output rows on the 1 ms grid (sampled faster than 1 kHz: every 1 ms; slower: every period).
    pub fn output_rows(&self) -> u64 {
        let c = &self.config;
        if self.continuous {
            (c.run.duration_s / continuous::OUTPUT_STEP_S).ceil() as u64 + 1
        } else {
            c.run.cycles(c.rt.period_ns) / trace_decimation(c.rt.period_ns)
        }
    }

    pub fn estimate(&self) -> crate::estimate::Estimate {
        let row_bytes = turret_telemetry::estimated_row_bytes(false);
        // One row per 1 ms before decimation.
        let rows_per_s = 1000.0 / self.trace.decimation.n() as f64;
        let rows = self.trace.rows_of(self.output_rows());
        crate::estimate::Estimate {
            trace_rows: crate::estimate::rows_kept(&self.config.run, rows, row_bytes, rows_per_s),
            row_bytes,
            hlog_lines: 0,
            input_records: self.input_records(),
        }
    }

    /// The inputs.bin cycle records kept on disk: one per sampled cycle (continuous time writes none).
    pub fn input_records(&self) -> u64 {
        if self.continuous { 0 } else { crate::estimate::input_records(&self.config) }
    }
}

/// A finished (or diverged) simulation.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The output rows, when the case keeps them.
    pub rows: Vec<TraceRow>,
    /// Output rows produced (1 ms grid) and rows written to trace.csv.
    pub output_rows: u64,
    pub trace_rows: u64,
    pub summary: Summary,
    pub divergence: Option<Divergence>,
    pub wall_s: f64,
    /// Continuous runs: integrator counters.
    pub integrator: Option<rosenbrock::Stats>,
    /// Sampled runs: the figures of metrics.json.
    pub metrics: Option<crate::sweep::metrics::Metrics>,
    /// Sampled runs without a schedule: what physics allows the scenario with its limits (feasibility.json).
    pub physics: Option<Feasibility>,
}

/// The period for a rate in Hz, if it is a whole number of microseconds.
fn period_ns_for_rate(rate_hz: f64) -> Result<u64, UsageError> {
    let bad = |why: &str| UsageError(format!("--rate {rate_hz}: {why}"));
    if !rate_hz.is_finite() || rate_hz <= 0.0 {
        return Err(bad("must be a positive number of Hz"));
    }
    let period_us = 1e6 / rate_hz;
    let whole = period_us.round();
    if whole < 1.0 || (period_us - whole).abs() > 1e-9 * whole.max(1.0) {
        return Err(bad(&format!("the period 1/rate = {period_us} us is not a whole number of microseconds")));
    }
    Ok(whole as u64 * 1000)
}

/// The effective configuration of a sampled or continuous run: FILE, then the command-line overrides.
pub fn build_config(
    base: &Config,
    law: Option<Law>,
    rate_hz: f64,
    continuous: bool,
    duration_s: f64,
) -> Result<Config, UsageError> {
    let mut c = base.clone();
    if let Some(l) = law {
        c.controller.law = l;
    }
    if !duration_s.is_finite() || duration_s <= 0.0 {
        return Err(UsageError(format!("--duration {duration_s}: must be a positive number of seconds")));
    }
    c.run.duration_s = duration_s;
    if !continuous {
        c.rt.period_ns = period_ns_for_rate(rate_hz)?;
        if c.rt.phase_ns >= c.rt.period_ns {
            c.rt.phase_ns = c.rt.period_ns / 2;
        }
    }
    match c.validate() {
        Ok(()) => Ok(c),
        // The 100 us floor is about this VM's real-time loop; offline, faster sampling is legitimate.
        Err(e) if e.key == "rt.period_ns" && c.rt.period_ns.is_multiple_of(1000) && c.rt.period_ns > 0 => Ok(c),
        Err(e) => Err(UsageError(format!("with --rate {rate_hz} --duration {duration_s}: {e}"))),
    }
}

/// Prints `sim: t = ...` on stderr now and then for runs that take more than a moment.
struct Progress {
    label: String,
    total_s: f64,
    start: Instant,
    last: Instant,
    tty: bool,
    printed: bool,
}

impl Progress {
    fn new(label: &str, total_s: f64) -> Self {
        let now = Instant::now();
        Progress {
            label: label.to_string(),
            total_s,
            start: now,
            last: now,
            tty: std::io::stderr().is_terminal(),
            printed: false,
        }
    }

    fn update(&mut self, t_s: f64) {
        let interval = if self.tty { Duration::from_millis(200) } else { Duration::from_secs(2) };
        if self.last.elapsed() < interval || self.start.elapsed() < Duration::from_secs(1) {
            return;
        }
        self.last = Instant::now();
        let wall = self.start.elapsed().as_secs_f64();
        let line = format!(
            "sim {}: t = {t_s:.3} / {} s ({:.0} %), {wall:.1} s wall, {:.2} sim s / wall s",
            self.label,
            self.total_s,
            100.0 * t_s / self.total_s,
            t_s / wall
        );
        if self.tty {
            err!("\r{line}   ");
        } else {
            errln!("{line}");
        }
        self.printed = true;
    }

    fn finish(&self) {
        if self.printed && self.tty {
            errln!();
        }
    }
}

/// The event of scheduled change set `index` taking effect at `cycle` (model time `t_s`).
pub fn schedule_event(config: &Config, index: usize, cycle: u64, t_s: f64) -> FaultEvent {
    let sets = turret_config::live::scheduled_change_sets(config);
    let text = sets.get(index).map(|(_, set)| turret_config::live::change_set_line(set));
    FaultEvent {
        t_s,
        cycle,
        kind: FaultKind::Change.into(),
        detail: format!("schedule: {}", text.unwrap_or_else(|| format!("set {index}"))),
    }
}

/// Runs one case into `dir` (trace.csv as it goes, then summary.json and config.toml).
pub fn run_case(case: &Case, dir: &Path, label: &str) -> anyhow::Result<Outcome> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create output directory {}", dir.display()))?;
    let config = &case.config;
    std::fs::write(dir.join("config.toml"), config.to_toml_string())
        .with_context(|| format!("cannot write {}", dir.join("config.toml").display()))?;
    let trace_path = dir.join("trace.csv");
    // --decimate counts output rows (1 ms); a sampled run faster than 1 kHz has several cycles per row.
    let decimation = if case.continuous {
        case.trace.decimation
    } else {
        Decimation::every(case.trace.decimation.n() * trace_decimation(config.rt.period_ns)).unwrap_or_default()
    };
    let mut writer = if case.trace.write {
        // Rotation as the controller's (run.trace_rotate_*): segments beside where trace.csv would be.
        let opts = TraceOptions { decimation, ..turret_rt::trace_out::trace_options(&config.run) };
        Some(
            TraceWriter::create(&trace_path, opts)
                .with_context(|| format!("cannot create {}", trace_path.display()))?,
        )
    } else {
        None
    };
    let mut stats = TraceStats::default();
    let mut rows = Vec::new();
    let mut cycles = 0u64;
    let mut alpha_clamps = 0u64;
    let mut events = Vec::new();
    let mut metrics = crate::sweep::metrics::MetricsAcc::new(&config.outcome);
    // A shaped reference is judged against the user's target (without a schedule, which would move it).
    if config.controller.shapes_reference() && config.schedule.is_empty() {
        metrics = metrics.against_targets([config.scenario.reference1, config.scenario.reference2]);
    }
    let mut progress = Progress::new(label, config.run.duration_s);
    let write_err = |e: std::io::Error| anyhow::Error::new(e).context(format!("cannot write {}", trace_path.display()));
    let start = Instant::now();
    let (law_name, period_ns, divergence, integrator) = if case.continuous {
        let law = continuous::ContinuousLaw::new(config).map_err(|e| UsageError(format!("control design: {e}")))?;
        let opts = rosenbrock::Options { rtol: case.rtol, atol: case.atol, ..Default::default() };
        let result = continuous::run(config, &law, opts, |row: &TraceRow| -> anyhow::Result<()> {
            if let Some(w) = writer.as_mut() {
                w.write(row).map_err(write_err)?;
            }
            stats.push(row);
            if case.keep_rows {
                rows.push(*row);
            }
            cycles += 1;
            progress.update(row.t_s);
            Ok(())
        })?;
        let (div, st) = match result {
            Ok(st) => (None, Some(st)),
            Err(d) => (Some(d), None),
        };
        // Continuous time has no sampling period.
        (law.name(), 0, div, st)
    } else {
        let run = match case.delay {
            DelaySamples::Zero => sampled_rows_with_delay(config, DelaySamples::Zero),
            // The config's rt.timing: one period, or the same-period fraction.
            _ => sampled_rows(config),
        }
        .map_err(|e| UsageError(e.to_string()))?;
        let every = trace_decimation(config.rt.period_ns);
        let mut divergence = None;
        let inputs_path = dir.join("inputs.bin");
        let inputs_err =
            |e: std::io::Error| anyhow::Error::new(e).context(format!("cannot write {}", inputs_path.display()));
        // Segments as the trace's, cut at the same cycles (docs/input-record.md).
        let opts = turret_rt::trace_out::trace_options(&config.run);
        let mut inputs = InputsFile::create(&inputs_path, config.rt.period_ns, "sim", &config.to_toml_string(), opts)
            .map_err(inputs_err)?;
        let mut run = run;
        while let Some(item) = run.next() {
            match item {
                Ok(row) => {
                    let rec = *run.last_input();
                    let own_cut = inputs.due(row.t_s, None);
                    if own_cut && let Some(w) = writer.as_mut() {
                        w.start_segment().map_err(write_err)?;
                    }
                    if row.cycle % every == 0 {
                        if let Some(w) = writer.as_mut() {
                            w.write(&row).map_err(write_err)?;
                        }
                        stats.push(&row);
                        if case.keep_rows {
                            rows.push(row);
                        }
                        if row.cycle % 1000 == 0 {
                            progress.update(row.t_s);
                        }
                    }
                    if let Some(i) = inputs.cut_to(own_cut, writer.as_ref().map(|w| w.segments() - 1)) {
                        inputs.start_segment(i, rec.cycle).map_err(inputs_err)?;
                    }
                    inputs.cycle(&rec, row.t_s).map_err(inputs_err)?;
                    if rec.schedule_set != 0 {
                        events.push(schedule_event(config, rec.schedule_set as usize - 1, rec.cycle, row.t_s));
                    }
                    cycles += 1;
                    metrics.push(&row);
                    if row.flags & flags::ALPHA_CLAMPED != 0 {
                        alpha_clamps += 1;
                    }
                }
                Err(d) => divergence = Some(d),
            }
        }
        inputs.flush().map_err(inputs_err)?;
        (config.controller.law.as_str(), config.rt.period_ns, divergence, None)
    };
    let trace_rows = match writer.as_mut() {
        Some(w) => {
            w.flush().map_err(write_err)?;
            w.rows_written()
        }
        None => 0,
    };
    let output_rows = stats.rows();
    let wall_s = start.elapsed().as_secs_f64();
    progress.finish();
    // Sampled: every cycle integrated one period; continuous: every 1 ms output row.
    let simulated_s = match &divergence {
        Some(d) => d.t_s,
        None if case.continuous => cycles as f64 * continuous::OUTPUT_STEP_S,
        None => cycles as f64 * config.rt.period_s(),
    };
    let summary = sim_summary(
        config,
        law_name,
        period_ns,
        simulated_s,
        cycles,
        alpha_clamps,
        &stats,
        &divergence,
        wall_s,
        events,
    );
    let json = serde_json::to_string_pretty(&summary)?;
    std::fs::write(dir.join("summary.json"), json + "\n")
        .with_context(|| format!("cannot write {}", dir.join("summary.json").display()))?;
    let metrics = if case.continuous {
        None
    } else {
        let m = metrics.finish(divergence.as_ref());
        std::fs::write(crate::sweep::metrics_path(dir), serde_json::to_string_pretty(&m)? + "\n")
            .with_context(|| format!("cannot write {}", crate::sweep::metrics_path(dir).display()))?;
        Some(m)
    };
    // What the outcome is judged against: the scenario's references (a schedule moves them; then there is
    // nothing fixed to judge).
    let physics = (metrics.is_some() && config.schedule.is_empty()).then(|| feasibility::judge(config));
    if let Some(f) = &physics {
        write_feasibility(dir, config, f)?;
    }
    if let Some(st) = &integrator {
        write_integrator_info(dir, case, st, wall_s)?;
    }
    Ok(Outcome { rows, output_rows, trace_rows, summary, divergence, wall_s, integrator, metrics, physics })
}

/// feasibility.json of a sampled run: the scenario's verdict from the physics alone, the one `turret sweep`
/// gives its rows (docs/robustness.md, "Feasibility"), with the time bounds that say whether the outcome's
/// window is one the limits allow. Non-finite times (never) are written as null.
fn write_feasibility(dir: &Path, config: &turret_config::Config, f: &Feasibility) -> anyhow::Result<()> {
    let k = &config.controller;
    let finite = |x: f64| x.is_finite().then_some(x);
    let info = serde_json::json!({
        "judged_from_s": config.outcome.settle_s, "bound_rad": config.outcome.bound_rad,
        "limits_v": k.saturate.then_some([k.um_max_v, k.uc_max_v]),
        "feasible": f.feasible, "infeasible_reason": f.reason_text(), "feasible_margin": f.feasible_margin,
        "t_min_s": finite(f.t_min_s), "t_sure_s": finite(f.t_sure_s),
        "need_v": f.need_v, "margin_need_v": f.margin_need_v,
    });
    let path = dir.join("feasibility.json");
    std::fs::write(&path, serde_json::to_string_pretty(&info)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// summary.json of an offline run.
#[allow(clippy::too_many_arguments)]
fn sim_summary(
    config: &turret_config::Config,
    law_name: &str,
    period_ns: u64,
    simulated_s: f64,
    cycles: u64,
    alpha_clamps: u64,
    stats: &TraceStats,
    divergence: &Option<Divergence>,
    wall_s: f64,
    events: Vec<FaultEvent>,
) -> Summary {
    Summary {
        source: "sim".to_string(),
        law: law_name.to_string(),
        period_ns,
        duration_s: simulated_s,
        cycles,
        alpha_clamps,
        alpha_hat: stats.alpha(config.controller.alpha_hat_max),
        tracking: stats.tracking(),
        faults: divergence
            .iter()
            .map(|d| FaultEvent {
                t_s: d.t_s,
                cycle: d.cycle,
                kind: FaultKind::Divergence.into(),
                detail: d.to_string(),
            })
            .collect(),
        ended_by: divergence.as_ref().map(|d| turret_telemetry::EndCause {
            kind: FaultKind::Divergence.into(),
            t_s: d.t_s,
            cycle: d.cycle,
            quantity: Some(d.quantity.clone()),
            detail: d.to_string(),
        }),
        sim_speed: Some(simulated_s / wall_s.max(1e-9)),
        events,
        ..Default::default()
    }
}

/// integrator.json of a continuous run: the stiff integrator's settings and statistics.
fn write_integrator_info(dir: &Path, case: &Case, s: &rosenbrock::Stats, wall_s: f64) -> anyhow::Result<()> {
    let info = serde_json::json!({
        "method": "Rodas3 (order 3, embedded order 2, L-stable), finite-difference Jacobian",
        "rtol": case.rtol, "atol": case.atol,
        "accepted_steps": s.accepted, "rejected_steps": s.rejected, "rhs_evals": s.rhs_evals,
        "jacobians": s.jacobians, "lu_decompositions": s.lu_decompositions, "rhs_refusals": s.rhs_refusals,
        "h_min_s": s.h_min_accepted, "h_max_s": s.h_max_accepted, "wall_s": wall_s,
    });
    std::fs::write(dir.join("integrator.json"), serde_json::to_string_pretty(&info)? + "\n")
        .with_context(|| format!("cannot write {}", dir.join("integrator.json").display()))?;
    Ok(())
}

/// The outcome of metrics.json beside what physics allows (feasibility.json), and a note when the window
/// judged is shorter than the limits can promise: then an outcome other than bounded says as much about the
/// window as about the law.
fn print_judgement(m: &crate::sweep::metrics::Metrics, f: &Feasibility, config: &Config) {
    let settle_s = config.outcome.settle_s;
    if !config.controller.saturate {
        outln!(
            "  outcome {} (judged from {settle_s} s, metrics.json); actuators unlimited (controller.saturate off)",
            m.outcome.as_str()
        );
        return;
    }
    let time = |t: f64| if t.is_finite() { format!("{t:.3} s") } else { "never".to_string() };
    outln!(
        "  outcome {} (judged from {settle_s} s, metrics.json); physics (feasibility.json): {}, in the band \
         no sooner than {} (t_min), surely by {} (t_sure)",
        m.outcome.as_str(),
        f.verdict_text(),
        time(f.t_min_s),
        time(f.t_sure_s)
    );
    if f.feasible && settle_s < f.t_sure_s && m.outcome != crate::sweep::metrics::Outcome::Bounded {
        outln!(
            "  note: the outcome is judged from outcome.settle_s = {settle_s} s, before t_sure: these limits do \
             not make sure that the truth at its worst is in the band by then, whatever the law; [outcome] \
             settle_s >= t_sure judges the law (docs/robustness.md)"
        );
    }
}

fn print_outcome(label: &str, o: &Outcome, config: &Config) {
    let s = &o.summary;
    let t = &s.tracking;
    let fmt_settle = |v: Option<f64>| v.map_or("never".to_string(), |v| format!("{v:.3} s"));
    outln!(
        "{label}: {} rows ({} in trace.csv), {} s simulated in {:.2} s wall: sim speed {:.1} sim s / wall s",
        o.output_rows,
        o.trace_rows,
        s.duration_s,
        o.wall_s,
        s.sim_speed.unwrap_or(0.0)
    );
    outln!(
        "  settling (band {:.3}/{:.3} rad): e1 {}, e2 {}; final e1 {:.3e}, e2 {:.3e}; S_e1 {:.4}, S_e2 {:.4}",
        t.settling_band_rad[0],
        t.settling_band_rad[1],
        fmt_settle(t.settling_e1_s),
        fmt_settle(t.settling_e2_s),
        t.e1_final,
        t.e2_final,
        t.s_e1,
        t.s_e2
    );
    outln!(
        "  alpha_hat in [{:.4e}, {:.4e}], final {:.4e} (bound {:e}, clamped {} cycles)",
        s.alpha_hat.min,
        s.alpha_hat.max,
        s.alpha_hat.final_value,
        s.alpha_hat.bound,
        s.alpha_clamps
    );
    if let (Some(m), Some(f)) = (&o.metrics, &o.physics) {
        print_judgement(m, f, config);
    }
    if let Some(i) = &o.integrator {
        outln!(
            "  integrator: {} accepted, {} rejected steps, {} f evals, {} Jacobians; h in [{:.3e}, {:.3e}] s",
            i.accepted,
            i.rejected,
            i.rhs_evals,
            i.jacobians,
            i.h_min_accepted,
            i.h_max_accepted
        );
    }
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let base = crate::config_cmd::load(args.config.as_deref())?;
    if !(args.rtol > 0.0 && args.rtol < 1.0) {
        return Err(UsageError(format!("--rtol {}: must be in (0, 1)", args.rtol)).into());
    }
    if !(args.atol > 0.0 && args.atol.is_finite()) {
        return Err(UsageError(format!("--atol {}: must be > 0", args.atol)).into());
    }
    if args.figures {
        let out = args.out.clone().unwrap_or_else(|| PathBuf::from("sim-figures"));
        return figures::main(&base, &args, &out);
    }
    let Some(out) = args.out.clone() else {
        return Err(UsageError("--out DIR is required (unless --figures)".to_string()).into());
    };
    let (file_rate, file_duration) = file_rate_and_duration(args.config.as_deref());
    let rate = args.rate.or(file_rate).unwrap_or(DEFAULT_RATE_HZ);
    let duration = args.duration.or(file_duration).unwrap_or(DEFAULT_DURATION_S);
    let mut config = build_config(&base, args.law, rate, args.continuous, duration)?;
    let trace = TraceOut::from_args(args.output.no_trace, args.output.decimate);
    trace.record_in(&mut config);
    let delay = if args.delay_samples == 0 { DelaySamples::Zero } else { DelaySamples::One };
    if args.continuous && !config.schedule.is_empty() {
        return Err(UsageError(
            "--continuous does not honour [[schedule]] (the paper-exact law has no live hand-over); \
             run sampled, or remove the schedule"
                .to_string(),
        )
        .into());
    }
    let case =
        Case { config, continuous: args.continuous, delay, rtol: args.rtol, atol: args.atol, trace, keep_rows: false };
    // Nothing is written before both checks pass: an earlier run stays as it was.
    crate::rundir::claim_check(&out, args.output.overwrite)?;
    let est = case.estimate();
    let what = match est.input_records {
        0 => format!("{} rows of trace.csv", est.trace_rows),
        n => format!("{} rows of trace.csv and {n} records of inputs.bin", est.trace_rows),
    };
    if let Some(w) = crate::estimate::check(&out, &est, case.config.run.output_warn_mib, &what)? {
        errln!("{w}");
    }
    crate::rundir::claim(&out, args.output.overwrite)?;
    let label = if case.continuous {
        format!("{} continuous", case.config.controller.law.as_str())
    } else {
        let delay = match (args.delay_samples, case.config.rt.timing) {
            (0, _) => "0".to_string(),
            (_, turret_config::CommandTiming::SamePeriod) => {
                format!("{} (same-period)", case.config.rt.same_period_delay_frac)
            }
            _ => "1".to_string(),
        };
        format!("{} at {} Hz, delay {delay}", case.config.controller.law.as_str(), rate)
    };
    let outcome = run_case(&case, &out, &label)?;
    print_outcome(&label, &outcome, &case.config);
    std::io::stdout().flush().ok();
    if let Some(d) = outcome.divergence {
        anyhow::bail!(
            "{label} {d} (partial trace of {} rows kept in {}; summary.json records the divergence)",
            outcome.trace_rows,
            out.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_must_give_whole_microsecond_periods() {
        assert_eq!(period_ns_for_rate(1000.0).unwrap(), 1_000_000);
        assert_eq!(period_ns_for_rate(1e6).unwrap(), 1_000);
        assert_eq!(period_ns_for_rate(400.0).unwrap(), 2_500_000);
        for bad in [3000.0, 0.0, -1.0, f64::NAN, f64::INFINITY, 2e6, 7.0] {
            let e = period_ns_for_rate(bad).unwrap_err();
            assert!(e.0.starts_with("--rate"), "{bad}: {e}");
        }
    }

    #[test]
    fn offline_rates_beyond_the_rt_floor_are_allowed_but_the_cap_rule_is_kept() {
        let base = Config::default();
        let c = build_config(&base, Some(Law::ArcPaper), 1e6, false, 1.0).unwrap();
        assert_eq!(c.rt.period_ns, 1_000);
        assert!(c.rt.phase_ns < c.rt.period_ns);
        let e = build_config(&base, Some(Law::Arc), 100.0, false, 1.0).unwrap_err();
        assert!(e.0.contains("controller.lambda_cap_per_s"), "{e}");
    }
}
