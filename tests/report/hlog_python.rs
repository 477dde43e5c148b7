//! The `*.hlog` files follow HdrHistogram's interval log format: an independent reader (PyPI's
//! `hdrhistogram` package, tests/python/check_hlog.py) reads a synthetic log and gets the same counts,
//! buckets and percentiles as `turret report`. Fails (does not skip) when python3 or the package is missing.

use crate::fixture::*;
use std::process::Command;

#[test]
fn python_hdrhistogram_reads_our_logs_identically() {
    let d = Dir::new("python");
    let hists = synthetic_run(d.path(), 1);
    // A wide, uneven distribution over many buckets, in three intervals: 1 ns .. ~1 s.
    let mut intervals = vec![Vec::new(), Vec::new(), Vec::new()];
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    for i in 0..10_000u64 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let v = 1 + (x % 1_000) * (1 + (x >> 20) % 1_000_000) / (1 + i % 7);
        intervals[(i % 3) as usize].push(v);
    }
    let wide = write_hlog(d.path(), "round_trip", &intervals);
    let report = turret_report(&[d.path().to_str().unwrap(), "--json", "--no-plots"]);
    assert_eq!(report.code, Some(0), "{}", report.stderr);
    let ours = read_json(&report.stdout);

    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("python/check_hlog.py");
    for (metric, h, n_intervals) in [("round_trip", &wide, 3), ("wake_latency", &hists["wake_latency"], 2)] {
        let file = d.path().join(format!("{metric}.hlog"));
        let out = Command::new("python3").arg(&script).arg(&file).output().unwrap_or_else(|e| {
            panic!("cannot run python3 (needed for this test, with `pip install hdrhistogram`): {e}")
        });
        assert!(
            out.status.success(),
            "check_hlog.py failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
        let py = read_json(&String::from_utf8_lossy(&out.stdout));
        let m = &ours["summary"]["metrics"][metric];
        assert_eq!(py["intervals"], n_intervals, "{metric}");
        assert_eq!(py["tags"][0], metric);
        for key in ["count", "min", "max"] {
            assert_eq!(py[key], m[key], "{metric} {key}: python {} ours {}", py[key], m[key]);
        }
        // Every recorded bucket, as the writer's histogram has it.
        let buckets: Vec<(u64, u64)> =
            h.iter_recorded().map(|v| (h.highest_equivalent(v.value_iterated_to()), v.count_at_value())).collect();
        let py_buckets: Vec<(u64, u64)> = py["buckets"]
            .as_array()
            .unwrap()
            .iter()
            .map(|b| (b[0].as_u64().unwrap(), b[1].as_u64().unwrap()))
            .collect();
        assert_eq!(py_buckets, buckets, "{metric}: bucket contents differ");
        // Percentiles: the two libraries agree where p * N is whole (see check_hlog.py); N = 10000 and 2000
        // make p50 .. p99.9 whole for both logs, p99.99 too for the first.
        let n = m["count"].as_u64().unwrap();
        for (key, q) in [("p50", 0.5), ("p90", 0.9), ("p99", 0.99), ("p999", 0.999), ("p9999", 0.9999)] {
            let whole = ((q * n as f64) - (q * n as f64).round()).abs() < 1e-6;
            if whole {
                assert_eq!(py[key], m[key], "{metric} {key}: python {} ours {}", py[key], m[key]);
            }
        }
        assert_eq!(py["p99"], m["p99"], "{metric} p99");
    }
}
