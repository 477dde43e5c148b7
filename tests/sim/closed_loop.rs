//! `turret sim` closed loops against the paper's Section VI-B claims, run through the release binary.
//!
//! Why these bands: the ARC drives s_i = e_i + e_i' to (nearly) zero, so e_i(t) ~ 5 e^{-t}; that enters
//! 2 % of e(0) = 0.1 rad at ln 50 = 3.91 s. The paper claims e1 "near 0 before 4 s" (we require the 0.1 rad
//! band from 4.0 s on) and e2 "before 3.8 s": 5 e^{-3.8} = 0.112 rad, so at 3.8 s we require |e2| <= 0.125 rad
//! (2.5 %). Afterwards e2 is not held inside 0.1 rad: as alpha-hat decays (k2 = 1) the barrel wanders with the
//! 1 rad/s road excitation by up to ~0.2 rad (measured 0.205 continuous, 0.201 at 1 kHz), so the practical-
//! stability neighbourhood we assert after 3.8 s is 0.25 rad (5 % of e(0)) - a band, not the paper's word.

use std::path::Path;
use std::process::Command;
use std::time::Duration;
use turret_telemetry::TraceRow;
use turret_tests::{TempDir, assert_consecutive_cycles, read_summary, read_trace, run_to_end, turret_bin};

fn sim(dir: &Path, args: &[&str]) -> Vec<TraceRow> {
    let mut cmd = Command::new(turret_bin());
    cmd.arg("sim").args(args).arg("--out").arg(dir);
    let done = run_to_end("turret-sim", cmd, dir.parent().unwrap(), Duration::from_secs(120));
    assert_eq!(done.code(), Some(0), "turret sim {args:?} failed:\n{}\n{}", done.stdout, done.stderr);
    assert!(done.stdout.contains("sim speed"), "no sim speed printed:\n{}", done.stdout);
    read_trace(dir)
}

fn max_abs_from(rows: &[TraceRow], t0: f64, f: impl Fn(&TraceRow) -> f64) -> f64 {
    rows.iter().filter(|r| r.t_s >= t0).map(|r| f(r).abs()).fold(0.0, f64::max)
}

fn at(rows: &[TraceRow], t: f64) -> &TraceRow {
    rows.iter().find(|r| r.t_s >= t - 1e-9).expect("trace shorter than expected")
}

fn check_arc_settling(rows: &[TraceRow], dir: &Path) {
    assert_eq!(rows.len(), 20_000, "one row per 1 ms over 20 s");
    assert_consecutive_cycles(rows);
    assert!((rows[1].t_s - 0.001).abs() < 1e-12 && (rows[19_999].t_s - 19.999).abs() < 1e-9);
    assert!(rows.iter().all(|r| r.u_v.iter().chain(&r.x).all(|v| v.is_finite())));
    let e1_after = max_abs_from(rows, 4.0, |r| r.x[0]);
    assert!(e1_after <= 0.1, "e1 not within 0.1 rad from 4 s on: max {e1_after}");
    let e2_at = at(rows, 3.8).x[2].abs();
    assert!(e2_at <= 0.125, "|e2(3.8 s)| = {e2_at} > 0.125 rad");
    let e2_after = max_abs_from(rows, 3.8, |r| r.x[2]);
    assert!(e2_after <= 0.25, "e2 left the 0.25 rad neighbourhood after 3.8 s: max {e2_after}");
    // The error was not small from the start (the test would be vacuous otherwise).
    assert!(at(rows, 1.0).x[0] > 1.0 && at(rows, 1.0).x[2] > 1.0);

    let s = read_summary(dir);
    assert_eq!(s.source, "sim");
    assert_eq!(s.cycles, 20_000);
    assert!(s.faults.is_empty(), "{:?}", s.faults);
    assert!(s.sim_speed.is_some_and(|v| v > 0.0));
    assert!(s.alpha_hat.within_bound && s.alpha_hat.min >= 0.0, "{:?}", s.alpha_hat);
    assert!(s.alpha_hat.max < 1e3, "alpha_hat grew to {}", s.alpha_hat.max);
    // The leakage term k2 brings alpha_hat back down once the error is small.
    assert!(s.alpha_hat.final_value < 1.0, "alpha_hat ended at {}", s.alpha_hat.final_value);
    assert_eq!(s.tracking.settling_e1_s.map(|t| t < 4.0), Some(true), "{:?}", s.tracking);
    assert!(s.tracking.s_e1 > 4.0 && s.tracking.s_e1 < 6.0, "S_e1 = {} (5 for 5 e^-t)", s.tracking.s_e1);
}

#[test]
fn sampled_arc_1khz_with_one_sample_delay_settles_and_alpha_hat_stays_bounded() {
    let tmp = TempDir::new("sim-arc-1khz");
    let dir = tmp.join("arc");
    let rows = sim(&dir, &["--law", "arc", "--rate", "1000", "--delay-samples", "1"]);
    check_arc_settling(&rows, &dir);
    assert_eq!(read_summary(&dir).period_ns, 1_000_000);
}

#[test]
fn continuous_paper_arc_settles() {
    let tmp = TempDir::new("sim-arc-continuous");
    let dir = tmp.join("cont");
    let rows = sim(&dir, &["--continuous", "--law", "arc-paper"]);
    check_arc_settling(&rows, &dir);
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("integrator.json")).unwrap()).unwrap();
    // Stiff: steps down to ~1e-9 s at the start, up to the 1 ms output step later.
    assert!(info["h_min_s"].as_f64().unwrap() < 1e-6, "{info}");
    assert!(info["h_max_s"].as_f64().unwrap() > 1e-4, "{info}");
}

#[test]
fn lqr_baseline_does_what_the_paper_reports_for_e1_and_e2() {
    let tmp = TempDir::new("sim-lqr");
    let dir = tmp.join("lqr");
    let rows = sim(&dir, &["--continuous", "--law", "lqr"]);
    // e1 drifts away (the paper: "becomes divergent"), e2 sits near 7.5 rad after 10 s.
    let e1_late = max_abs_from(&rows, 15.0, |r| r.x[0]);
    assert!(e1_late > 10.0, "e1 did not run away: max |e1| after 15 s = {e1_late}");
    let late: Vec<f64> = rows.iter().filter(|r| r.t_s >= 10.0).map(|r| r.x[2]).collect();
    let mean = late.iter().sum::<f64>() / late.len() as f64;
    assert!((mean - 7.5).abs() < 0.75, "mean e2 over [10, 20) s = {mean}");
}

#[test]
fn sampled_runs_are_deterministic_and_the_delay_matters() {
    let tmp = TempDir::new("sim-determinism");
    let (a, b, c) = (tmp.join("a"), tmp.join("b"), tmp.join("c"));
    sim(&a, &["--duration", "2"]);
    sim(&b, &["--duration", "2", "--delay-samples", "1"]);
    let ta = std::fs::read(a.join("trace.csv")).unwrap();
    assert_eq!(ta, std::fs::read(b.join("trace.csv")).unwrap(), "two identical runs gave different traces");
    let rows_c = sim(&c, &["--duration", "2", "--delay-samples", "0"]);
    let rows_a = read_trace(&a);
    // Same first state and command; with no delay command 0 already acts on [t0, t1).
    assert_eq!(rows_a[0], rows_c[0]);
    assert_ne!(rows_a[1].x, rows_c[1].x);
}

/// `examples/actuator-limits.toml` is judged in a window its limits allow, from the physics alone: its
/// feasibility.json (what any law could do) puts the time the truth at its worst needs before the window
/// opens, and the law is then bounded there with both commands inside the limits. The same file judged from
/// the paper's 5 s is feasible but not with margin, and the run says so beside any outcome it does not meet.
#[test]
fn the_limits_example_is_judged_in_a_window_its_physics_allows() {
    let tmp = TempDir::new("sim-limits-example");
    let example = turret_tests::workspace_root().join("examples/actuator-limits.toml");
    let text = std::fs::read_to_string(&example).unwrap();
    let read = |dir: &Path, file: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join(file)).unwrap()).unwrap()
    };
    let run = |dir: &Path, config: &Path| {
        let mut cmd = Command::new(turret_bin());
        cmd.arg("sim").arg("--config").arg(config).arg("--no-trace").arg("--out").arg(dir);
        let done = run_to_end("turret-sim", cmd, tmp.path(), Duration::from_secs(120));
        assert_eq!(done.code(), Some(0), "{}\n{}", done.stdout, done.stderr);
        done.stdout
    };

    let dir = tmp.join("example");
    let stdout = run(&dir, &example);
    let (f, m) = (read(&dir, "feasibility.json"), read(&dir, "metrics.json"));
    let num = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k}: {v}"));
    assert_eq!(f["limits_v"], serde_json::json!([3000.0, 390000.0]), "{f}");
    assert_eq!((f["feasible"].as_bool(), f["feasible_margin"].as_bool()), (Some(true), Some(true)), "{f}");
    let (t_min, t_sure, from) = (num(&f, "t_min_s"), num(&f, "t_sure_s"), num(&f, "judged_from_s"));
    assert!(0.0 < t_min && t_min < t_sure && t_sure <= from, "{f}");
    assert_eq!(m["outcome"], "bounded", "{m}");
    assert!(num(&m, "u_m_peak_v") <= 3000.0 && num(&m, "u_c_peak_v") <= 390000.0, "{m}");
    assert!(stdout.contains("outcome bounded") && stdout.contains("feasible with margin"), "{stdout}");
    assert!(!stdout.contains("note:"), "{stdout}");

    // From 5 s: the same physics, a window shorter than t_sure.
    let at_5 = tmp.write_config("at5.toml", &text.replace("settle_s = 7.0", "settle_s = 5.0"));
    let dir = tmp.join("at5");
    let stdout = run(&dir, &at_5);
    let (f5, m5) = (read(&dir, "feasibility.json"), read(&dir, "metrics.json"));
    assert_eq!(num(&f5, "judged_from_s"), 5.0, "{f5}");
    assert_eq!((f5["feasible"].as_bool(), f5["feasible_margin"].as_bool()), (Some(true), Some(false)), "{f5}");
    assert_eq!((num(&f5, "t_min_s"), num(&f5, "t_sure_s")), (t_min, t_sure), "the time bounds do not move");
    assert!(f5["margin_need_v"][0].as_f64().unwrap() > 3000.0, "the motor's margin need from 5 s: {f5}");
    let short = m5["outcome"] != "bounded";
    assert_eq!(
        stdout.contains("note: the outcome is judged from outcome.settle_s = 5 s, before t_sure"),
        short,
        "{stdout}"
    );
}
