//! `turret sim` refusals and divergence: exit codes and messages.

use std::process::Command;
use std::time::Duration;
use turret_tests::{Finished, TempDir, read_summary, read_trace, run_to_end, turret_bin};

fn sim(tmp: &TempDir, args: &[&str]) -> Finished {
    let mut cmd = Command::new(turret_bin());
    cmd.arg("sim").args(args);
    run_to_end("turret-sim", cmd, tmp.path(), Duration::from_secs(60))
}

#[test]
fn paper_law_sampled_at_1khz_stops_with_exit_1_naming_time_and_quantity() {
    let tmp = TempDir::new("sim-arc-paper-diverges");
    let dir = tmp.join("paper");
    let done = sim(&tmp, &["--law", "arc-paper", "--rate", "1000", "--out", dir.to_str().unwrap()]);
    assert_eq!(done.code(), Some(1), "{}\n{}", done.stdout, done.stderr);
    assert!(done.stderr.contains("diverged at t = "), "{}", done.stderr);
    assert!(done.stderr.contains("u_m") || done.stderr.contains("u_c"), "no quantity named: {}", done.stderr);
    // The partial trace parses (no NaN), and the summary records the divergence instead of claiming success.
    let rows = read_trace(&dir);
    assert!(rows.iter().all(|r| r.u_v.iter().chain(&r.x).all(|v| v.is_finite() && v.abs() <= 1e12)));
    assert!(rows.len() < 10, "{} rows before the divergence was caught", rows.len());
    let s = read_summary(&dir);
    assert_eq!(s.faults.len(), 1, "{:?}", s.faults);
    assert_eq!(s.faults[0].kind, "divergence");
    assert!(s.duration_s < 0.01, "summary claims {} s simulated", s.duration_s);
}

#[test]
fn bad_rates_are_usage_errors_naming_rate() {
    let tmp = TempDir::new("sim-bad-rate");
    let out = tmp.join("x");
    for rate in ["3000", "0", "-10", "1e7", "abc", "inf"] {
        let flag = format!("--rate={rate}");
        let done = sim(&tmp, &[&flag, "--duration", "0.01", "--out", out.to_str().unwrap()]);
        assert_eq!(done.code(), Some(2), "--rate {rate}: {}\n{}", done.stdout, done.stderr);
        assert!(done.stderr.contains("--rate") || done.stderr.contains("'--rate"), "--rate {rate}: {}", done.stderr);
    }
    // A whole-microsecond period the gain cap cannot live with: refused, naming the configuration key.
    let done = sim(&tmp, &["--rate", "100", "--duration", "0.01", "--out", out.to_str().unwrap()]);
    assert_eq!(done.code(), Some(2), "{}", done.stderr);
    assert!(done.stderr.contains("lambda_cap"), "{}", done.stderr);
    // A legal odd rate runs.
    let done = sim(&tmp, &["--rate", "2000", "--duration", "0.01", "--out", out.to_str().unwrap()]);
    assert_eq!(done.code(), Some(0), "{}", done.stderr);
    assert_eq!(read_trace(&out).len(), 10, "2 kHz writes one row per 1 ms");
}

#[test]
fn bad_delay_and_missing_out_are_usage_errors() {
    let tmp = TempDir::new("sim-bad-args");
    let out = tmp.join("x");
    for d in ["2", "-1", "one"] {
        let flag = format!("--delay-samples={d}");
        let done = sim(&tmp, &[&flag, "--out", out.to_str().unwrap()]);
        assert_eq!(done.code(), Some(2), "--delay-samples {d}: {}", done.stderr);
        assert!(done.stderr.contains("delay-samples"), "{}", done.stderr);
    }
    let done = sim(&tmp, &["--duration", "0.01"]);
    assert_eq!(done.code(), Some(2), "{}", done.stderr);
    assert!(done.stderr.contains("--out"), "{}", done.stderr);
    let done = sim(&tmp, &["--continuous", "--rate", "1000", "--out", out.to_str().unwrap()]);
    assert_eq!(done.code(), Some(2), "{}", done.stderr);
    let done = sim(&tmp, &["--duration=-1", "--out", out.to_str().unwrap()]);
    assert_eq!(done.code(), Some(2), "{}", done.stderr);
    assert!(done.stderr.contains("--duration"), "{}", done.stderr);
}
