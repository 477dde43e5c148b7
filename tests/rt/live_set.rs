//! `turret set` against a running run: the change takes effect at the cycle the controller answers with, the
//! trace shows it at exactly that cycle, the report lists it, and `turret replay` reproduces it; refused
//! changes (unknown key, non-live key, invalid value, no such run) exit 2 with the reason and leave the run
//! exactly as it would have been (a lock-step run with refused attempts equals `turret sim`).

use std::process::Command;
use std::time::Duration;
use turret_telemetry::flags;
use turret_tests::*;

fn turret(tmp: &TempDir, name: &str, args: &[&str]) -> Finished {
    let mut cmd = Command::new(turret_bin());
    cmd.args(args);
    run_to_end(name, cmd, tmp.path(), Duration::from_secs(60))
}

fn start_run(tmp: &TempDir, case: &str, extra: &[&str]) -> (Proc, std::path::PathBuf) {
    let prefix = unique_prefix(&format!("live-{case}"));
    let cfg = tmp.write_config(&format!("{case}.toml"), &format!("[rt]\nservice_prefix = \"{prefix}\"\n"));
    let dir = tmp.join(case);
    let mut cmd = Command::new(turret_bin());
    cmd.args(["run", "--no-plots", "--config", cfg.to_str().unwrap(), "--out", dir.to_str().unwrap()]).args(extra);
    (Proc::spawn(&format!("turret-run-{case}"), cmd, tmp.path()), dir)
}

#[test]
fn a_live_change_takes_effect_at_its_cycle_is_reported_and_replays_identically() {
    let _rt = rt_lock();
    let tmp = TempDir::new("live-set");
    let (mut run, dir) = start_run(&tmp, "clocked", &["--duration", "3"]);
    wait_for_trace_rows(&mut run, &dir, 300, Duration::from_secs(30));
    // The turret's target moves from 5 rad to 2 rad and gamma is raised, in one set: one cycle for both.
    let set = set_when_up(
        &tmp,
        &dir,
        &["scenario.reference1={ kind = \"constant\", value_rad = 2.0 }", "controller.gamma=400"],
    );
    assert_eq!(set.code(), Some(0), "{}\n{}", set.stdout, set.stderr);
    let n = applied_cycle(&set.stdout);
    assert!(set.stdout.contains("controller.gamma = 400.0"), "{}", set.stdout);

    // Refusals, each naming the key and why; the run goes on.
    for (args, key, why) in [
        (&["controller.gama=3"][..], "controller.gama", "unknown key"),
        (&["plant.m1_kg=3000"][..], "plant.m1_kg", "not a live key"),
        (&["controller.lambda_cap_per_s=2000"][..], "controller.lambda_cap_per_s", "must be < 1"),
        (&["controller.gamma=-1"][..], "controller.gamma", "> 0"),
    ] {
        let r = set_when_up(&tmp, &dir, args);
        assert_eq!(r.code(), Some(2), "{args:?}: {}", r.stderr);
        assert!(r.stderr.contains(key) && r.stderr.contains(why), "{args:?}: {}", r.stderr);
    }
    let done = run.wait_or_kill(Duration::from_secs(60));
    assert_eq!(done.code(), Some(0), "{}", run.stderr());

    // The turret's reference theta1_d = theta_hat1 - e1 does not step at the change: from the first law row of
    // cycle >= n it moves from 5 rad toward 2 rad no faster than envelope.reference_rate_rad_s (6 rad/s), and
    // has reached 2 rad once the blend is over (15/8 * 3 rad / 6 rad/s = 0.94 s).
    let rows = read_trace(&dir);
    let law_rows: Vec<_> =
        rows.iter().filter(|r| r.flags & (flags::STALE_INPUT | flags::REJECTED_STATE) == 0).collect();
    let first_after = law_rows.iter().position(|r| r.cycle >= n).expect("law rows after the change");
    assert!(first_after > 0, "the change came after the first row");
    let theta_d = |r: &turret_telemetry::TraceRow| r.theta_hat_rad[0] - r.x[0];
    assert!((theta_d(law_rows[first_after]) - 5.0).abs() < 1e-6, "theta1_d stepped at cycle {n}");
    for w in law_rows.windows(2) {
        // Over the states' model times: a late cycle answers a newer state than the cycle count says.
        let rate = (theta_d(w[1]) - theta_d(w[0])).abs() / (w[1].t_s - w[0].t_s);
        assert!(rate <= 6.0 + 1e-6, "theta1_d moves at {rate} rad/s at cycle {}", w[1].cycle);
    }
    let last = law_rows.last().expect("rows");
    assert!(last.cycle > n + 940 && (theta_d(last) - 2.0).abs() < 1e-9, "theta1_d = {} at the end", theta_d(last));

    // The status lists exactly one change, at n; the report shows it; replay reproduces every cycle.
    let status = read_status(&dir, "controller");
    let changes: Vec<_> = status.faults.iter().filter(|f| f.kind == "change").collect();
    assert_eq!(changes.len(), 1, "{:?}", status.faults);
    assert_eq!(changes[0].cycle, n, "{:?}", changes[0]);
    assert!(changes[0].detail.contains("turret set") && changes[0].detail.contains("gamma = 400"), "{:?}", changes[0]);
    let report = std::fs::read_to_string(dir.join("report.txt")).unwrap_or_default();
    assert!(report.contains(&format!("cycle {n}: change live")), "{report}");
    let counters = &status.counters;
    assert_eq!(counters.get("live_changes_applied"), Some(&1), "{counters:?}");
    assert_eq!(counters.get("live_changes_refused"), Some(&4), "{counters:?}");
    assert_replays_identically(&dir, 3000);
}

#[test]
fn refused_changes_leave_a_lockstep_run_equal_to_the_simulator() {
    let _rt = rt_lock();
    let tmp = TempDir::new("live-refused");
    let (mut run, dir) = start_run(&tmp, "lockstep", &["--lockstep", "--duration", "60"]);
    for args in [&["controller.law=lqr"][..], &["rt.period_ns=500000"][..], &["controller.k1=\"big\""][..]] {
        let r = set_when_up(&tmp, &dir, args);
        assert_eq!(r.code(), Some(2), "{args:?}: {}", r.stderr);
        assert!(r.stderr.contains("refused by the controller"), "{args:?}: {}", r.stderr);
    }
    let done = run.wait_or_kill(Duration::from_secs(120));
    assert_eq!(done.code(), Some(0), "{}", run.stderr());
    let status = read_status(&dir, "controller");
    assert_eq!(status.counters.get("live_changes_refused"), Some(&3), "{:?}", status.counters);
    assert!(!status.faults.iter().any(|f| f.kind == "change"), "{:?}", status.faults);
    let sim_dir = tmp.join("sim");
    let config = dir.join("config.toml");
    let sim = turret(
        &tmp,
        "turret-sim",
        &["sim", "--config", config.to_str().unwrap(), "--no-plots", "--out", sim_dir.to_str().unwrap()],
    );
    assert_eq!(sim.code(), Some(0), "{}", sim.stderr);
    assert!(read_trace_text(&dir) == read_trace_text(&sim_dir), "lock-step trace differs from turret sim");
}

#[test]
fn set_without_a_run_or_with_bad_arguments_exits_2_naming_the_problem() {
    let tmp = TempDir::new("live-usage");
    let none = turret(&tmp, "set-none", &["set", "--prefix", &unique_prefix("nobody"), "controller.gamma=2"]);
    assert_eq!(none.code(), Some(2), "{}", none.stderr);
    assert!(none.stderr.contains("no such run"), "{}", none.stderr);
    let nodir = tmp.join("absent");
    let r = turret(&tmp, "set-nodir", &["set", "--run", nodir.to_str().unwrap(), "controller.gamma=2"]);
    assert_eq!(r.code(), Some(2), "{}", r.stderr);
    assert!(r.stderr.contains("no such run directory"), "{}", r.stderr);
    let r = turret(&tmp, "set-syntax", &["set", "--prefix", "p", "controller.gamma"]);
    assert_eq!(r.code(), Some(2), "{}", r.stderr);
    assert!(r.stderr.contains("KEY=VALUE"), "{}", r.stderr);
    let r = turret(&tmp, "set-noaddr", &["set", "controller.gamma=2"]);
    assert_eq!(r.code(), Some(2), "{}", r.stderr);
}
