//! A directory that already holds a run is never silently overwritten: `turret run --out` and `turret sim
//! --out` refuse it (exit 2) unless `--overwrite`, which removes the earlier run's files first so no stale
//! hlog or plot of the old run sits next to the new one. Files a run never writes are left alone.

use crate::UsageError;
use std::path::Path;

/// What `turret run` and `turret sim` write, and over what.
#[derive(Debug, Clone, clap::Args)]
pub struct OutputArgs {
    /// Replace the run already in the output directory (its files are removed first); without it such a
    /// directory is refused.
    #[arg(long)]
    pub overwrite: bool,
    /// Write no trace.csv: the summary, metrics and report still are (offline, from every row).
    #[arg(long, conflicts_with = "decimate")]
    pub no_trace: bool,
    /// Write every N-th cycle to trace.csv (cycles flagged with an event are always kept).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub decimate: Option<u64>,
}

/// Names (or suffixes) of what `turret run`, `turret sim` and `turret report` write into a run directory.
const RUN_FILES: [&str; 9] = [
    "config.toml",
    "trace.csv",
    "summary.json",
    "metrics.json",
    "feasibility.json",
    "report.txt",
    "integrator.json",
    "rss.csv",
    turret_telemetry::SERVICE_PREFIX_FILE,
];
const RUN_SUFFIXES: [&str; 4] = [".hlog", "-status.json", ".svg", ".png"];

/// What a process sets aside at start-up for its status file (`turret_rt::cli::reserve_status`), left behind
/// when it stops before writing the status.
const STATUS_RESERVES: [&str; 2] = [".controller-status.reserve", ".plant-status.reserve"];

/// Removes the status reserves left in `dir` (call it once both processes have ended).
pub fn remove_status_reserves(dir: &Path) {
    for f in STATUS_RESERVES {
        let _ = std::fs::remove_file(dir.join(f));
    }
}

fn is_run_file(name: &str) -> bool {
    STATUS_RESERVES.contains(&name)
        || RUN_FILES.contains(&name)
        || RUN_SUFFIXES.iter().any(|s| name.ends_with(s))
        || turret_telemetry::segments::is_trace_file(name)
        || turret_telemetry::segments::is_inputs_file(name)
}

/// The run files directly in `dir`, sorted; empty when `dir` is missing.
pub fn run_files(dir: &Path) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(dir) else { return Vec::new() };
    let mut names: Vec<String> = entries
        .flatten()
        .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
        .filter_map(|e| e.file_name().into_string().ok())
        .filter(|n| is_run_file(n))
        .collect();
    names.sort();
    names
}

/// Refuses (exit 2) a directory holding a run unless `overwrite`; changes nothing.
pub fn claim_check(dir: &Path, overwrite: bool) -> anyhow::Result<()> {
    let files = run_files(dir);
    if !files.is_empty() && !overwrite {
        let shown = if files.len() > 8 {
            format!("{}, ... ({} files)", files[..8].join(", "), files.len())
        } else {
            files.join(", ")
        };
        return Err(UsageError(format!(
            "{} already holds a run ({shown}); refusing to overwrite it: pass --overwrite to replace it, or choose \
             another --out",
            dir.display()
        ))
        .into());
    }
    Ok(())
}

/// [`claim_check`], then (with `overwrite`) removes the earlier run's files.
pub fn claim(dir: &Path, overwrite: bool) -> anyhow::Result<()> {
    claim_check(dir, overwrite)?;
    for f in run_files(dir) {
        let p = dir.join(&f);
        std::fs::remove_file(&p).map_err(|e| anyhow::anyhow!("--overwrite: cannot remove {}: {e}", p.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_is_refused_other_files_are_not_runs_and_overwrite_keeps_them() {
        let d = std::env::temp_dir().join(format!("turret-rundir-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("my-own-file.txt"), "mine").unwrap();
        claim(&d, false).unwrap();
        std::fs::write(d.join("trace.csv"), "x").unwrap();
        std::fs::write(d.join("wake_latency.hlog"), "x").unwrap();
        let e = claim(&d, false).unwrap_err();
        assert!(e.downcast_ref::<UsageError>().is_some());
        let msg = e.to_string();
        assert!(msg.contains("already holds a run") && msg.contains("trace.csv, wake_latency.hlog"), "{msg}");
        claim(&d, true).unwrap();
        assert_eq!(run_files(&d), Vec::<String>::new());
        assert_eq!(std::fs::read_to_string(d.join("my-own-file.txt")).unwrap(), "mine");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn trace_segments_and_status_reserves_belong_to_the_run() {
        let d = std::env::temp_dir().join(format!("turret-rundir-seg-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        // (metrics.json and feasibility.json too: a continuous run writes neither, so an --overwrite that kept
        // them would leave an earlier sampled run's verdict beside the new run.)
        let files = ["trace-000003.csv", ".plant-status.reserve", ".controller-status.reserve"];
        for f in files.iter().chain(&["metrics.json", "feasibility.json"]) {
            std::fs::write(d.join(f), "x").unwrap();
        }
        let all = [".controller-status.reserve", ".plant-status.reserve", "feasibility.json", "metrics.json"];
        assert_eq!(run_files(&d), [&all[..], &["trace-000003.csv"]].concat());
        remove_status_reserves(&d);
        assert_eq!(run_files(&d), ["feasibility.json", "metrics.json", "trace-000003.csv"]);
        claim(&d, true).unwrap();
        assert_eq!(run_files(&d), Vec::<String>::new());
        std::fs::remove_dir_all(&d).unwrap();
    }
}
