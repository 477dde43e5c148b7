//! How much a run or simulation will write, checked against the free space of the filesystem it writes to
//! before anything is written: refused (exit 2) when it cannot fit, a warning above `run.output_warn_mib`.

use crate::UsageError;
use std::path::Path;

/// Bytes of one interval line of a `*.hlog` (1 s, V2 + DEFLATE + base64), rounded up: the six logs of a 1 s
/// default run are 0.5-1.1 kB each, header included.
pub const HLOG_INTERVAL_BYTES: u64 = 600;
/// Bytes of one cycle record of inputs.bin (docs/input-record.md).
pub const INPUT_RECORD_BYTES: u64 = turret_telemetry::inputs::RECORD_SIZE as u64;
/// summary.json, report.txt, config.toml, status files and the plots of one run (a 1 s run without plots:
/// 0.26 MB in all).
pub const FIXED_BYTES: u64 = 2 << 20;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub trace_rows: u64,
    pub row_bytes: u64,
    pub hlog_lines: u64,
    /// Cycle records of inputs.bin (every cycle, whatever the trace's decimation: replay needs each one).
    pub input_records: u64,
}

impl Estimate {
    pub fn bytes(&self) -> u64 {
        self.trace_rows
            .saturating_mul(self.row_bytes)
            .saturating_add(self.hlog_lines.saturating_mul(HLOG_INTERVAL_BYTES))
            .saturating_add(self.input_records.saturating_mul(INPUT_RECORD_BYTES))
            .saturating_add(FIXED_BYTES)
    }
}

/// The trace rows (or inputs.bin records) that stay on disk out of `rows`: with rotation and
/// `run.trace_keep_segments` = K, at most K segments of (the size bound / `row_bytes`) or (the time bound x
/// `rows_per_s`) rows each. An upper bound: a segment may be cut sooner by the other file's bound.
pub fn rows_kept(run: &turret_config::RunConfig, rows: u64, row_bytes: u64, rows_per_s: f64) -> u64 {
    if run.trace_keep_segments == 0 || !run.trace_rotates() {
        return rows;
    }
    let by_size =
        (run.trace_rotate_kib > 0).then(|| (run.trace_rotate_kib.saturating_mul(1024) / row_bytes.max(1)).max(1));
    let by_time = (run.trace_rotate_s > 0.0).then(|| ((run.trace_rotate_s * rows_per_s).ceil() as u64).max(1));
    let per_segment = by_size.into_iter().chain(by_time).min().unwrap_or(rows);
    rows.min(per_segment.saturating_mul(run.trace_keep_segments))
}

/// The inputs.bin cycle records of a sampled run of `config` that stay on disk: one per cycle, whatever the
/// trace's decimation (replay needs each), bounded by the same rotation.
pub fn input_records(config: &turret_config::Config) -> u64 {
    let per_s = 1e9 / config.rt.period_ns as f64;
    rows_kept(&config.run, config.run.cycles(config.rt.period_ns), INPUT_RECORD_BYTES, per_s)
}

/// `1.2 GB`-style size (decimal units, as `df -H`).
pub fn human(bytes: u64) -> String {
    let b = bytes as f64;
    match bytes {
        0..1_000_000 => format!("{:.0} kB", b / 1e3),
        1_000_000..1_000_000_000 => format!("{:.1} MB", b / 1e6),
        1_000_000_000..1_000_000_000_000 => format!("{:.1} GB", b / 1e9),
        _ => format!("{:.1} TB", b / 1e12),
    }
}

/// Free bytes for an unprivileged writer on the filesystem holding `dir` (or its nearest existing parent).
pub fn free_bytes(dir: &Path) -> Option<u64> {
    let abs = std::path::absolute(dir).ok()?;
    let existing = abs.ancestors().find(|p| p.exists())?;
    let st = nix::sys::statvfs::statvfs(existing).ok()?;
    Some((st.blocks_available() as u64).saturating_mul(st.fragment_size() as u64))
}

/// Refuses (exit 2) an output larger than the free space; returns the warning line to print above
/// `warn_mib`, if any. `what` describes the rows, e.g. `20000 rows of trace.csv`.
pub fn check(dir: &Path, est: &Estimate, warn_mib: u64, what: &str) -> anyhow::Result<Option<String>> {
    let need = est.bytes();
    let free = free_bytes(dir);
    if let Some(free) = free
        && need > free
    {
        return Err(UsageError(format!(
            "the output would need about {} ({what}) but the filesystem of {} has {} free; shorten --duration, \
             use --decimate N or --no-trace (the trace), bound every file with run.trace_rotate_kib and \
             run.trace_keep_segments, or choose another --out",
            human(need),
            dir.display(),
            human(free)
        ))
        .into());
    }
    if need > warn_mib.saturating_mul(1 << 20) {
        let free = free.map_or("unknown free space".to_string(), |f| format!("{} free", human(f)));
        return Ok(Some(format!(
            "turret: warning: this writes about {} ({what}) into {} ({free}); --decimate N or --no-trace write \
             a smaller trace, run.trace_rotate_kib with run.trace_keep_segments bounds every file \
             (run.output_warn_mib = {warn_mib} sets this warning)",
            human(need),
            dir.display()
        )));
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_impossible_output_is_refused_naming_estimate_and_free_space() {
        let est = Estimate { trace_rows: u64::MAX / 1000, row_bytes: 210, hlog_lines: 0, input_records: 0 };
        let e = check(Path::new("/tmp/definitely/not/there"), &est, 1024, "many rows").unwrap_err();
        assert!(e.downcast_ref::<UsageError>().is_some());
        let msg = e.to_string();
        assert!(msg.contains("would need about") && msg.contains("free") && msg.contains("many rows"), "{msg}");
        let small = Estimate { trace_rows: 10, row_bytes: 210, hlog_lines: 6, input_records: 10 };
        // A week at 1 kHz, 24 segments of 64 MiB kept: bounded by the segments, not the week.
        let run = turret_config::RunConfig { trace_rotate_kib: 65_536, trace_keep_segments: 24, ..Default::default() };
        let week = 7 * 86_400 * 1000;
        assert_eq!(rows_kept(&run, week, 245, 1000.0), 24 * ((64 << 20) / 245));
        let run = turret_config::RunConfig { trace_rotate_s: 3600.0, trace_keep_segments: 2, ..Default::default() };
        assert_eq!(rows_kept(&run, week, 245, 1000.0), 2 * 3_600_000);
        assert_eq!(rows_kept(&turret_config::RunConfig::default(), week, 245, 1000.0), week);
        assert_eq!(check(Path::new("/tmp"), &small, 1024, "x").unwrap(), None);
        let warn = check(Path::new("/tmp"), &small, 0, "x").unwrap().unwrap();
        assert!(warn.contains("warning") && warn.contains("run.output_warn_mib"), "{warn}");
        assert_eq!(human(27_000_000_000), "27.0 GB");
    }
}
