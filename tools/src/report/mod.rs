//! `turret report`: the latency and tracking report of a run directory (DESIGN.md sections 4-5).
//!
//! Library side, for `turret run` and `turret sim`: [`finish_run`] turns a run directory into
//! `summary.json`, `report.txt` and plots; [`render_summary`] prints a `summary.json` the same way.

mod build;
mod load;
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
    long_about = "Reads RUN_DIR (config.toml, trace.csv, *.hlog, controller-status.json, plant-status.json) and \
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
    #[allow(dead_code)] // read by `turret run`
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
#[allow(dead_code)] // called by `turret run`
pub fn finish_run(run_dir: &Path, source: &str) -> anyhow::Result<ReportOutcome> {
    report_dir(run_dir, Some(source), true, true)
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
            println!("{}", serde_json::to_string_pretty(&v)?);
        } else {
            print!("{}", text::render_compare(&ra, &rb));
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
        println!("{}", serde_json::to_string_pretty(&outcome.report)?);
    } else {
        print!("{}", outcome.text);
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
