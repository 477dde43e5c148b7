//! Long runs (docs/long-runs.md): trace rotation (`run.trace_rotate_kib`, `run.trace_rotate_s`) and the keep-last-K
//! bound (`run.trace_keep_segments`), through the release binaries. Lock-step is deterministic, so a rotated run must
//! report exactly what the same run unrotated reports; the segments hold whole rows and together the
//! unrotated trace; the readers (report, export, sim) take segments; bad keys are refused naming the key.
//! The same keys bound the replay record (inputs-NNNNNN.bin, cut where the trace is cut, replayed as one; refused
//! naming the cycles once its oldest segments are deleted) and the interval logs (read by the report).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;
use turret_tests::*;

fn turret(args: &[&str]) -> Command {
    let mut c = Command::new(turret_bin());
    c.args(args);
    c
}

/// The segment files of DIR's trace, in index order; none named trace.csv.
fn segments(dir: &Path) -> Vec<PathBuf> {
    let mut segs: Vec<(u64, PathBuf)> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            let digits = name.strip_prefix("trace-")?.strip_suffix(".csv")?;
            Some((digits.parse().ok()?, e.path()))
        })
        .collect();
    segs.sort();
    segs.into_iter().map(|(_, p)| p).collect()
}

/// The segments named `<stem>-NNNNNN.<ext>` in DIR, in index order, with their indices.
fn named_segments(dir: &Path, stem: &str, ext: &str) -> Vec<(u64, PathBuf)> {
    let mut segs: Vec<(u64, PathBuf)> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            let digits = name.strip_prefix(&format!("{stem}-"))?.strip_suffix(&format!(".{ext}"))?;
            Some((digits.parse().ok()?, e.path()))
        })
        .collect();
    segs.sort();
    segs
}

/// Values in the intervals of one interval log (HdrHistogram's own reader, not the report's).
fn hlog_values(log: &[u8]) -> u64 {
    use hdrhistogram::serialization::Deserializer;
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut de = Deserializer::new();
    let mut n = 0;
    for e in IntervalLogIterator::new(log) {
        if let Ok(LogEntry::Interval(iv)) = e {
            let (mut bytes, mut acc, mut bits) = (Vec::new(), 0u32, 0);
            for c in iv.encoded_histogram().bytes() {
                let Some(v) = T.iter().position(|&x| x == c) else { continue };
                acc = (acc << 6) | v as u32;
                bits += 6;
                if bits >= 8 {
                    bits -= 8;
                    bytes.push((acc >> bits) as u8);
                }
            }
            let h: hdrhistogram::Histogram<u64> = de.deserialize(&mut &bytes[..]).unwrap();
            n += h.len();
        }
    }
    n
}

/// `turret replay DIR`.
fn replay(runs: &Runs, dir: &Path, tag: &str) -> Finished {
    run_to_end(tag, turret(&["replay", dir.to_str().unwrap()]), runs.tmp.path(), Duration::from_secs(120))
}

/// Each segment's text: the trace header, then whole rows (it ends with an end of line).
fn segment_rows(seg: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(seg).unwrap();
    assert!(text.ends_with('\n'), "{} ends inside a row", seg.display());
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(turret_telemetry::TRACE_HEADER), "{}: no header", seg.display());
    let rows: Vec<String> = lines.map(str::to_string).collect();
    for (i, r) in rows.iter().enumerate() {
        turret_telemetry::TraceRow::parse_csv(r).unwrap_or_else(|e| panic!("{} line {}: {e}", seg.display(), i + 2));
    }
    rows
}

/// A run's report.txt and summary.json with its directory's name taken out (the only thing that may differ).
fn report_of(dir: &Path) -> (String, serde_json::Value) {
    let name = dir.file_name().unwrap().to_str().unwrap();
    let text = std::fs::read_to_string(dir.join("report.txt")).unwrap().replace(&dir.display().to_string(), "DIR");
    let summary = std::fs::read_to_string(dir.join("summary.json")).unwrap().replace(&dir.display().to_string(), "DIR");
    let summary: serde_json::Value = serde_json::from_str(&summary).unwrap();
    (text.replace(name, "NAME"), summary)
}

struct Runs {
    tmp: TempDir,
    prefix: String,
}

impl Runs {
    /// `turret run --lockstep` of `duration` s with `[run]` keys `run_keys`; the run directory.
    fn lockstep(&self, name: &str, duration: &str, run_keys: &str, extra: &[&str]) -> (PathBuf, Finished) {
        let cfg = self.tmp.write_config(
            &format!("{name}.toml"),
            &format!("[rt]\nservice_prefix = \"{}\"\n[run]\n{run_keys}", self.prefix),
        );
        let dir = self.tmp.join(name);
        let mut c = turret(&["run", "--lockstep", "--duration", duration, "--no-plots", "--config"]);
        c.arg(&cfg).arg("--out").arg(&dir).args(extra);
        let r = run_to_end(name, c, self.tmp.path(), Duration::from_secs(180));
        assert_eq!(r.code(), Some(0), "{name}: {}\n{}", r.stdout, r.stderr);
        (dir, r)
    }
}

#[test]
fn a_rotated_lockstep_run_reports_exactly_what_the_unrotated_one_does() {
    let _rt = rt_lock();
    let runs = Runs { tmp: TempDir::new("rotation-lockstep"), prefix: unique_prefix("rotation") };
    let (plain, _) = runs.lockstep("plain", "3", "", &[]);
    let plain_rows: Vec<String> = read_trace_text(&plain).lines().skip(1).map(str::to_string).collect();
    assert_eq!(plain_rows.len(), 3000);
    assert!(segments(&plain).is_empty(), "the default must stay one trace.csv");

    // By size: 64 KiB segments; by model time: one per 0.5 s.
    for (name, keys, n_segments) in
        [("by-size", "trace_rotate_kib = 64\n", None), ("by-time", "trace_rotate_s = 0.5\n", Some(6))]
    {
        let (dir, _) = runs.lockstep(name, "3", keys, &[]);
        assert!(!dir.join("trace.csv").exists(), "{name}: a rotated run writes segments only");
        let segs = segments(&dir);
        assert!(segs.len() >= 5, "{name}: {} segments", segs.len());
        if let Some(n) = n_segments {
            assert_eq!(segs.len(), n, "{name}");
        } else {
            for s in &segs {
                assert!(std::fs::metadata(s).unwrap().len() <= 64 * 1024, "{} over 64 KiB", s.display());
            }
        }
        let rows: Vec<String> = segs.iter().flat_map(|s| segment_rows(s)).collect();
        assert!(rows == plain_rows, "{name}: the segments together are not the unrotated trace");
        let (text, summary) = report_of(&dir);
        let (plain_text, plain_summary) = report_of(&plain);
        // The RT pool's allocation counts of the processes depend on how often lock-step republished while it
        // waited (timing), not on the trace: left out of the comparison.
        let strip = |t: &str| {
            t.lines()
                .map(|l| l.split(", ").filter(|item| !item.starts_with("rt_pool")).collect::<Vec<_>>().join(", "))
                .collect::<Vec<_>>()
                .join("\n")
        };
        assert_eq!(strip(&text), strip(&plain_text), "{name}: report.txt differs");
        assert_eq!(summary, plain_summary, "{name}: summary.json differs");

        // The replay record is cut where the trace is: segment i of both starts at the same cycle, each is a
        // whole input file, and together they replay exactly as the unrotated inputs.bin does.
        assert!(!dir.join("inputs.bin").exists(), "{name}: a rotated run writes input segments only");
        let inputs = named_segments(&dir, "inputs", "bin");
        assert_eq!(inputs.len(), segs.len(), "{name}: {inputs:?}");
        for (i, ((index, seg), trace_seg)) in inputs.iter().zip(&segs).enumerate() {
            assert_eq!(*index, i as u64);
            let one = turret_telemetry::inputs::read_inputs(&std::fs::read(seg).unwrap())
                .unwrap_or_else(|e| panic!("{}: not a whole input file: {e}", seg.display()));
            let first_row = turret_telemetry::TraceRow::parse_csv(&segment_rows(trace_seg)[0]).unwrap();
            assert_eq!(one.header.first_cycle, first_row.cycle, "{name}: {} is cut elsewhere", seg.display());
            assert!(one.config.is_some(), "{}: no configuration record", seg.display());
            if n_segments.is_none() {
                assert!(std::fs::metadata(seg).unwrap().len() <= 64 * 1024, "{} over 64 KiB", seg.display());
            }
        }
        let (rotated, _) = turret_telemetry::inputs::read_run_inputs(&dir.join("inputs.bin")).unwrap();
        let (unrotated, _) = turret_telemetry::inputs::read_run_inputs(&plain.join("inputs.bin")).unwrap();
        assert!(rotated.cycles == unrotated.cycles, "{name}: the segments' cycle records are not the unrotated ones");
        let (r, p) = (replay(&runs, &dir, name), replay(&runs, &plain, "plain"));
        assert_eq!((r.code(), p.code()), (Some(0), Some(0)), "{name}: {}\n{}\n{}", r.stdout, r.stderr, p.stderr);
        assert_eq!(r.stdout, p.stdout, "{name}: the rotated record replays differently");
        assert!(r.stdout.contains("replayed 3000 cycles: identical"), "{}", r.stdout);

        // `turret report` again, and the export, read the segments as one trace.
        let r = run_to_end(
            &format!("{name}-report"),
            turret(&["report", dir.to_str().unwrap()]),
            runs.tmp.path(),
            Duration::from_secs(60),
        );
        assert_eq!(r.code(), Some(0), "{}\n{}", r.stdout, r.stderr);
        let export = |d: &Path, tag: &str| {
            let mcap = runs.tmp.join(format!("{tag}.mcap"));
            let mut c = turret(&["export", d.to_str().unwrap(), "--mcap"]);
            c.arg(&mcap);
            let r = run_to_end(tag, c, runs.tmp.path(), Duration::from_secs(60));
            assert_eq!(r.code(), Some(0), "{tag}: {}", r.stderr);
            // "turret export: N cycles, M messages on C channels -> ..."
            let line = r
                .stderr
                .lines()
                .find(|l| l.contains(" cycles, "))
                .unwrap_or_else(|| panic!("{}", r.stderr))
                .to_string();
            line.split(" -> ").next().unwrap().to_string()
        };
        assert_eq!(export(&dir, name), export(&plain, &format!("{name}-plain")));
    }
}

#[test]
fn keep_last_k_bounds_the_trace_and_the_report_says_what_it_covers() {
    let _rt = rt_lock();
    let runs = Runs { tmp: TempDir::new("rotation-keep"), prefix: unique_prefix("rotation-keep") };
    let (dir, r) = runs.lockstep("keep", "3", "trace_rotate_kib = 32\ntrace_keep_segments = 3\n", &[]);
    let segs = segments(&dir);
    assert_eq!(segs.len(), 3, "{segs:?}");
    let first: u64 = segs[0].file_name().unwrap().to_str().unwrap()[6..12].parse().unwrap();
    assert!(first >= 5, "the oldest segments should be gone, the first left is {first}");
    let total: u64 = segs.iter().map(|s| std::fs::metadata(s).unwrap().len()).sum();
    assert!(total <= 3 * 32 * 1024, "{total} bytes on disk");
    // The rows left are the last ones, whole and in order up to the run's last cycle.
    let rows: Vec<turret_telemetry::TraceRow> =
        segs.iter().flat_map(|s| segment_rows(s)).map(|l| turret_telemetry::TraceRow::parse_csv(&l).unwrap()).collect();
    assert!(rows.windows(2).all(|w| w[1].cycle == w[0].cycle + 1));
    assert_eq!(rows.last().unwrap().cycle, 2999);
    // The report is sound (exit 0 above), counts every cycle, and says the trace starts late.
    assert_eq!(read_summary(&dir).cycles, 3000);
    let report = std::fs::read_to_string(dir.join("report.txt")).unwrap();
    assert!(
        report.contains(&format!("its first {first} segment(s) were deleted (run.trace_keep_segments = 3)"))
            && report.contains(&format!("starts at cycle {}", rows[0].cycle)),
        "{report}\n{}",
        r.stdout
    );
    // The replay record is bounded alike: the same 3 segments are left, and replay, which needs the record
    // from cycle 0, refuses it with exit 1 naming the cycles gone.
    let inputs = named_segments(&dir, "inputs", "bin");
    assert_eq!(inputs.iter().map(|(i, _)| *i).collect::<Vec<_>>(), (first..first + 3).collect::<Vec<_>>());
    let done = replay(&runs, &dir, "replay-keep");
    assert_eq!(done.code(), Some(1), "{}\n{}", done.stdout, done.stderr);
    let missing = format!("the record of cycles 0 to {} is missing", rows[0].cycle - 1);
    assert!(
        done.stderr.contains(&missing)
            && done.stderr.contains("run.trace_keep_segments = 3")
            && done.stderr.contains("from cycle 0"),
        "{}",
        done.stderr
    );
}

#[test]
fn rotated_interval_logs_are_bounded_and_read_by_the_report() {
    let _rt = rt_lock();
    let tmp = TempDir::new("rotation-hlog");
    let prefix = unique_prefix("rotation-hlog");
    // A clocked run (lock-step has no clocks, so no intervals): one segment per second of log time, 2 kept.
    let cfg = tmp.write_config(
        "hlog.toml",
        &format!("[rt]\nservice_prefix = \"{prefix}\"\n[run]\ntrace_rotate_s = 1.0\ntrace_keep_segments = 2\n"),
    );
    let dir = tmp.join("clocked");
    let mut c = turret(&["run", "--duration", "4", "--no-plots", "--config"]);
    c.arg(&cfg).arg("--out").arg(&dir);
    let r = run_to_end("clocked", c, tmp.path(), Duration::from_secs(180));
    assert_eq!(r.code(), Some(0), "{}\n{}", r.stdout, r.stderr);
    let summary = read_summary(&dir);
    for (metric, _) in turret_telemetry::metrics::METRICS {
        assert!(!dir.join(format!("{metric}.hlog")).exists(), "{metric}: a rotated run writes log segments only");
        let segs = named_segments(&dir, metric, "hlog");
        assert_eq!(segs.len(), 2, "{metric}: {segs:?}");
        assert!(segs[0].0 >= 2, "{metric}: the oldest log segments should be gone: {segs:?}");
        // The report's distribution is that of the intervals kept: fewer values than cycles, all of them read.
        let kept: u64 = segs.iter().map(|(_, p)| hlog_values(&std::fs::read(p).unwrap())).sum();
        let m = &summary.metrics[metric];
        assert!(kept > 0 && m.count == kept, "{metric}: the report counts {}, the kept segments hold {kept}", m.count);
        assert!(m.count < summary.cycles, "{metric}: {} values for {} cycles", m.count, summary.cycles);
    }
    let report = std::fs::read_to_string(dir.join("report.txt")).unwrap();
    assert!(report.contains("interval logs rotated: their first"), "{report}");
    assert_eq!(summary.cycles, 4000, "the status still counts every cycle");
}

#[test]
fn sim_rotates_too_and_bad_keys_are_refused_naming_them() {
    let tmp = TempDir::new("rotation-sim");
    let cfg = tmp.write_config("rot.toml", "[run]\ntrace_rotate_kib = 16\n");
    let out = tmp.join("sim");
    let mut c = turret(&["sim", "--duration", "1", "--decimate", "2", "--config"]);
    c.arg(&cfg).arg("--out").arg(&out);
    let r = run_to_end("sim", c, tmp.path(), Duration::from_secs(60));
    assert_eq!(r.code(), Some(0), "{}", r.stderr);
    let segs = segments(&out);
    assert!(segs.len() >= 3 && !out.join("trace.csv").exists(), "{segs:?}");
    let plain = tmp.join("plain");
    let mut c = turret(&["sim", "--duration", "1", "--decimate", "2", "--out"]);
    c.arg(&plain);
    assert_eq!(run_to_end("plain", c, tmp.path(), Duration::from_secs(60)).code(), Some(0));
    let plain_rows: Vec<String> = read_trace_text(&plain).lines().skip(1).map(str::to_string).collect();
    assert_eq!(plain_rows.len(), 500);
    assert!(segs.iter().flat_map(|s| segment_rows(s)).collect::<Vec<_>>() == plain_rows);
    // A second sim into the same directory (--overwrite) replaces every segment of the first.
    let cfg2 = tmp.write_config("plain.toml", "");
    let mut c = turret(&["sim", "--duration", "1", "--overwrite", "--config"]);
    c.arg(&cfg2).arg("--out").arg(&out);
    assert_eq!(run_to_end("again", c, tmp.path(), Duration::from_secs(60)).code(), Some(0));
    assert!(segments(&out).is_empty() && out.join("trace.csv").exists());

    // `turret config` prints the keys with their defaults (no rotation).
    let r = run_to_end("config", turret(&["config"]), tmp.path(), Duration::from_secs(30));
    for key in ["trace_rotate_kib = 0", "trace_rotate_s = 0.0", "trace_keep_segments = 0", "trace_decimate = 1"] {
        assert!(r.stdout.contains(key), "`turret config` lacks {key}:\n{}", r.stdout);
    }
    for (toml, key) in [
        ("[run]\ntrace_keep_segments = 4\n", "run.trace_keep_segments"),
        ("[run]\ntrace_rotate_s = -2.0\n", "run.trace_rotate_s"),
        ("[run]\ntrace_rotate_kib = \"big\"\n", "run.trace_rotate_kib"),
    ] {
        let bad = tmp.write_config("bad.toml", toml);
        let mut c = turret(&["config"]);
        c.arg(&bad);
        let r = run_to_end("bad", c, tmp.path(), Duration::from_secs(30));
        assert_eq!(r.code(), Some(2), "{toml}: {}", r.stderr);
        assert!(r.stderr.contains(key), "{toml}: the refusal does not name {key}: {}", r.stderr);
    }
}
