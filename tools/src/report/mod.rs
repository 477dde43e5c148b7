//! `turret report`: the latency and tracking report of a run directory (docs/design.md sections 4-5).
//!
//! Library side, for `turret run` and `turret sim`: [`finish_run`] turns a run directory into
//! `summary.json`, `report.txt` and plots; [`render_summary`] prints a `summary.json` the same way.

mod build;
pub(crate) mod load;
mod plots;
mod text;

// The library side used by `turret run` and `turret sim`.
#[allow(unused_imports)]
pub use build::{CounterCheck, CycleEvent, MetricDetail, Report};
#[allow(unused_imports)]
pub use load::{METRICS, Problem};
#[allow(unused_imports)]
pub use text::render_summary;

use anyhow::Context as _;
use std::path::{Path, PathBuf};

#[derive(Debug, clap::Args)]
#[command(
    about = "Latency and tracking report of a run directory (text, JSON, plots)",
    after_help = "Reads RUN_DIR (config.toml, trace.csv, *.hlog, controller-status.json, plant-status.json) and \
                  prints, per measured latency, a cyclictest-like table (count, min, p50 .. p99.99, max in us with \
                  ns precision), the deadline misses with the worst cycles, stale inputs and lost records, \
                  alpha-hat and whether it stayed within its bound, the tracking figures, the RT settings in force \
                  and a one-line verdict. Writes report.txt, summary.json (not over a simulator's own) and plots \
                  (SVG and PNG) into RUN_DIR.\n\n\
                  Works on a `turret sim` directory too (no latencies there). A file that cannot be read, a bad \
                  line or missing cycles are named with file and line; what is sound is still reported and the \
                  exit code is 1."
)]
pub struct Args {
    /// Run directory (written by `turret run` or `turret sim`).
    #[arg(value_name = "RUN_DIR", required_unless_present = "compare")]
    pub run_dir: Option<PathBuf>,
    /// Text only: write no plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Print the report as JSON (the same content) instead of text.
    #[arg(long)]
    pub json: bool,
    /// Put two run directories side by side, with ratios B/A.
    #[arg(long, num_args = 2, value_names = ["A", "B"], conflicts_with = "run_dir")]
    pub compare: Option<Vec<PathBuf>>,
}

/// What [`finish_run`] produced.
#[derive(Debug, Clone)]
pub struct ReportOutcome {
    /// The report as printed and written to report.txt.
    pub text: String,
    pub report: Report,
    /// Plot files written (empty with plots off or when plotting failed, see `report.notes`).
    pub plots: Vec<PathBuf>,
}

impl ReportOutcome {
    /// False when some input file was missing, unreadable or inconsistent: the caller should exit 1.
    pub fn is_sound(&self) -> bool {
        self.report.problems.is_empty()
    }
}

/// Reads `run_dir` and writes summary.json, report.txt and the plots. `source` is `run` or `lockstep`
/// (what `turret run` launched). Input problems do not fail the call: they are listed in the report
/// (see [`ReportOutcome::is_sound`]); only an unusable directory or a failed write is an error.
pub fn finish_run(run_dir: &Path, source: &str, plots: bool) -> anyhow::Result<ReportOutcome> {
    report_dir(run_dir, Some(source), plots, true)
}

/// Shared by `finish_run` and `turret report`.
fn report_dir(run_dir: &Path, source: Option<&str>, plots: bool, write_summary: bool) -> anyhow::Result<ReportOutcome> {
    let mut run = load::load_run(run_dir, source)?;
    let mut report = build::build_report(&mut run, source);
    // Never overwrite the simulator's own summary.json: it holds what only the simulator knows.
    let sim_owned = report.summary.source == "sim" && run.previous_summary.is_some();
    if write_summary && !sim_owned {
        let json = serde_json::to_string_pretty(&report.summary).context("serialising summary.json")?;
        let path = run_dir.join("summary.json");
        std::fs::write(&path, json + "\n").with_context(|| format!("writing {}", path.display()))?;
    }
    let mut written = Vec::new();
    if plots {
        match plots::write_run_plots(&run, &report) {
            Ok(files) => written = files,
            Err(e) => report.notes.push(format!("plots not written: {e:#}")),
        }
    }
    let text = text::render_report(&report);
    let path = run_dir.join("report.txt");
    std::fs::write(&path, &text).with_context(|| format!("writing {}", path.display()))?;
    Ok(ReportOutcome { text, report, plots: written })
}

pub fn main(args: Args) -> anyhow::Result<()> {
    if let Some(pair) = &args.compare {
        let [a, b] = pair.as_slice() else {
            return Err(crate::UsageError("--compare takes two run directories".into()).into());
        };
        let ra = build::build_report(&mut load::load_run(a, None)?, None);
        let rb = build::build_report(&mut load::load_run(b, None)?, None);
        if args.json {
            let v = serde_json::json!({ "a": ra, "b": rb });
            outln!("{}", serde_json::to_string_pretty(&v)?);
        } else {
            out!("{}", text::render_compare(&ra, &rb));
        }
        let bad = ra.problems.len() + rb.problems.len();
        if bad > 0 {
            anyhow::bail!("{bad} problem(s) in the input (listed above); the comparison is partial");
        }
        return Ok(());
    }
    let dir = args.run_dir.as_deref().ok_or_else(|| crate::UsageError("RUN_DIR is required".into()))?;
    let outcome = report_dir(dir, None, !args.no_plots, true)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&outcome.report)?);
    } else {
        out!("{}", outcome.text);
    }
    if !outcome.is_sound() {
        let first = &outcome.report.problems[0];
        anyhow::bail!(
            "{} problem(s) in {} (first: {first}); the report is partial",
            outcome.report.problems.len(),
            dir.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use turret_telemetry::{ProcessStatus, TraceRow, TraceWriter};

    fn lockstep_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("turret-report-unit-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut config = turret_config::Config::default();
        config.run.duration_s = 0.3;
        config.controller.alpha_hat_max = 5.0;
        std::fs::write(dir.join("config.toml"), config.to_toml_string()).unwrap();
        let mut w = TraceWriter::new(std::fs::File::create(dir.join("trace.csv")).unwrap()).unwrap();
        for k in 0..300u64 {
            let t = k as f64 * 1e-3;
            w.write(&TraceRow {
                t_s: t,
                x: [1.0 - t, 0.0, 0.5, 0.0],
                alpha_hat: 20.0 * t,
                cycle: k,
                ..Default::default()
            })
            .unwrap();
        }
        w.flush().unwrap();
        for p in ["controller", "plant"] {
            let s = ProcessStatus {
                process: p.into(),
                mode: "lockstep".into(),
                cycles: 300,
                exit: "completed".into(),
                ..Default::default()
            };
            std::fs::write(dir.join(format!("{p}-status.json")), serde_json::to_string(&s).unwrap()).unwrap();
        }
        dir
    }

    #[test]
    fn finish_run_on_a_lockstep_directory() {
        let dir = lockstep_dir("lockstep");
        let out = finish_run(&dir, "lockstep", true).unwrap();
        assert!(out.is_sound(), "{:?}", out.report.problems);
        let s: turret_telemetry::Summary =
            serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
        assert_eq!((s.source.as_str(), s.cycles, s.deadline_misses), ("lockstep", 300, 0));
        // alpha-hat reached 5.98 > alpha_hat_max = 5: reported as leaving its bound.
        assert!(!s.alpha_hat.within_bound);
        assert!((s.alpha_hat.max - 5.98).abs() < 1e-12);
        assert!(out.text.contains("verdict: lock-step: 300 cycles of arc"), "{}", out.text);
        assert!(out.text.contains("alpha-hat LEFT its bound [0, 5]"), "{}", out.text);
        assert_eq!(std::fs::read_to_string(dir.join("report.txt")).unwrap(), out.text);
        assert!(out.plots.iter().any(|p| p.ends_with("trajectories.png")), "{:?}", out.plots);
        let rendered = render_summary(&s, "sim summary");
        assert!(rendered.contains("alpha-hat") && rendered.contains("lock-step"), "{rendered}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_clamped_alpha_hat_is_named_in_the_verdict() {
        let dir = lockstep_dir("clamped");
        // alpha-hat rises at 20/s and is held at its bound 5 from t = 0.25 s on, flagged as the law flags it.
        let mut w = TraceWriter::new(std::fs::File::create(dir.join("trace.csv")).unwrap()).unwrap();
        for k in 0..300u64 {
            let t = k as f64 * 1e-3;
            let alpha_hat = (20.0 * t).min(5.0);
            let flags = if k >= 250 { turret_telemetry::flags::ALPHA_CLAMPED } else { 0 };
            w.write(&TraceRow {
                t_s: t,
                x: [1.0 - t, 0.0, 0.5, 0.0],
                alpha_hat,
                cycle: k,
                flags,
                ..Default::default()
            })
            .unwrap();
        }
        w.flush().unwrap();
        let out = finish_run(&dir, "lockstep", true).unwrap();
        let s: turret_telemetry::Summary =
            serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
        assert!(s.alpha_hat.within_bound);
        assert_eq!((s.alpha_hat.clamped_cycles, s.alpha_hat.first_clamped_s), (50, Some(0.25)));
        let verdict = out.text.lines().find(|l| l.starts_with("verdict:")).unwrap_or_default().to_string();
        assert!(
            verdict
                .contains("alpha-hat CLAMPED at its upper bound in 50 cycles (first at t=0.250 s; start-up bound 5)"),
            "{verdict}"
        );
        assert!(!verdict.contains("within"), "{verdict}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn lockstep_header_only_logs_are_expected_not_problems() {
        let dir = lockstep_dir("lockstep-hlog");
        std::fs::write(dir.join("wake_latency.hlog"), "#[StartTime: 0.000 (seconds since epoch)]\n").unwrap();
        let out = finish_run(&dir, "lockstep", false).unwrap();
        assert!(out.is_sound(), "{:?}", out.report.problems);
        assert!(out.report.notes.iter().any(|n| n.contains("lock-step run: no clocks")), "{:?}", out.report.notes);
        assert!(out.plots.is_empty());
        // The same file in a clocked run is a problem.
        let out = finish_run(&dir, "run", false).unwrap();
        assert!(out.report.problems.iter().any(|p| p.file == "wake_latency.hlog"), "{:?}", out.report.problems);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn finish_run_names_missing_run_files() {
        let dir = lockstep_dir("missing");
        std::fs::remove_file(dir.join("plant-status.json")).unwrap();
        // As a clocked run, every hlog is required.
        let out = finish_run(&dir, "run", true).unwrap();
        assert!(!out.is_sound());
        let all: Vec<String> = out.report.problems.iter().map(ToString::to_string).collect();
        assert!(
            all.iter().any(|p| p
                == "plant-status.json: missing: the process did not finish writing its status (crashed or killed?)"),
            "{all:?}"
        );
        assert!(all.iter().any(|p| p == "response_time.hlog: missing"), "{all:?}");
        assert!(finish_run(&dir.join("nope"), "run", true).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
