//! `turret replay`: a recorded run recomputed bit for bit from its config and input record; damage and
//! edits found and named. (Real-time runs are replayed in `tests/rt/replay.rs`.)

use std::process::Command;
use std::time::Duration;
use turret_tests::{Finished, TempDir, read_summary, read_trace, run_to_end, turret_bin};

fn turret(tmp: &TempDir, args: &[&str]) -> Finished {
    let mut cmd = Command::new(turret_bin());
    cmd.args(args);
    run_to_end("turret", cmd, tmp.path(), Duration::from_secs(120))
}

/// The README's example: the turret target moves 5 -> 2 rad with a smooth step at t = 4 s, gamma raised.
pub const SCHEDULE: &str = "[[schedule]]\nat_s = 4.0\nkey = \"scenario.reference1\"\n\
    value = { kind = \"smooth-step\", from_rad = 5.0, to_rad = 2.0, start_s = 4.0, duration_s = 1.0 }\n\
    [[schedule]]\nat_s = 4.0\nkey = \"controller.gamma\"\nvalue = 400.0\n";

#[test]
fn sim_with_a_schedule_replays_identically_and_lists_the_change() {
    let tmp = TempDir::new("replay-sim-schedule");
    let cfg = tmp.write_config("sched.toml", SCHEDULE);
    let dir = tmp.join("s");
    let done =
        turret(&tmp, &["sim", "--duration", "5", "--config", cfg.to_str().unwrap(), "--out", dir.to_str().unwrap()]);
    assert_eq!(done.code(), Some(0), "{}", done.stderr);
    let done = turret(&tmp, &["replay", dir.to_str().unwrap()]);
    assert_eq!(done.code(), Some(0), "{}\n{}", done.stdout, done.stderr);
    assert!(done.stdout.contains("replayed 5000 cycles: identical"), "{}", done.stdout);
    // The change is an event at cycle 4000, not a fault, and the reference moves there and not before.
    let s = read_summary(&dir);
    assert!(s.faults.is_empty(), "{:?}", s.faults);
    assert_eq!(s.events.len(), 1, "{:?}", s.events);
    assert_eq!((s.events[0].cycle, s.events[0].kind.as_str()), (4000, "change"));
    assert!(s.events[0].detail.contains("controller.gamma = 400.0"), "{:?}", s.events[0]);
    let rows = read_trace(&dir);
    // theta_d = theta_hat - e: constant 5 rad up to cycle 4001, then on its way to 2 rad.
    let theta_d = |k: usize| rows[k].theta_hat_rad[0] - rows[k].x[0];
    assert!((theta_d(3999) - 5.0).abs() < 1e-9 && (theta_d(4000) - 5.0).abs() < 1e-9);
    assert!(theta_d(4100) < 5.0 - 1e-6, "{}", theta_d(4100));
    let report = std::fs::read_to_string(dir.join("report.txt")).unwrap_or_default()
        + &turret(&tmp, &["report", "--no-plots", dir.to_str().unwrap()]).stdout;
    assert!(report.contains("events (1)") && report.contains("cycle 4000: change schedule:"), "{report}");
}

/// arc-sat with real limits and a scheduled retarget: the generator re-plans from its desired state at the
/// change, and the whole run (generator, projected estimates, delay predictor) replays bit for bit.
#[test]
fn arc_sat_with_a_retarget_replays_identically() {
    let tmp = TempDir::new("replay-arc-sat");
    let text =
        format!("[controller]\nlaw = \"arc-sat\"\nsaturate = true\num_max_v = 6000.0\nuc_max_v = 4.0e5\n{SCHEDULE}");
    let cfg = tmp.write_config("arc-sat.toml", &text);
    let dir = tmp.join("s");
    let done =
        turret(&tmp, &["sim", "--duration", "5", "--config", cfg.to_str().unwrap(), "--out", dir.to_str().unwrap()]);
    assert_eq!(done.code(), Some(0), "{}", done.stderr);
    let done = turret(&tmp, &["replay", dir.to_str().unwrap()]);
    assert_eq!(done.code(), Some(0), "{}\n{}", done.stdout, done.stderr);
    assert!(done.stdout.contains("replayed 5000 cycles: identical"), "{}", done.stdout);
    let rows = read_trace(&dir);
    // The generated reference is in the trace: it starts where the plant is (10 rad), never jumps, and its
    // rate changes by at most a_max T per period.
    assert_eq!(rows[0].theta_d_rad[0], rows[0].theta_hat_rad[0]);
    for w in rows.windows(2) {
        let dv = (w[1].theta_d_dot_rad_s[0] - w[0].theta_d_dot_rad_s[0]).abs();
        assert!(dv <= w[0].theta_d_ddot_rad_s2[0].abs() * 1e-3 + 1e-12, "rate jumped at cycle {}", w[1].cycle);
    }
    for r in &rows {
        assert!(r.u_v[0].abs() <= 6000.0 && r.u_v[1].abs() <= 4.0e5, "cycle {}: {:?}", r.cycle, r.u_v);
    }
}

#[test]
fn a_flipped_bit_or_an_edited_config_is_found_and_named() {
    let tmp = TempDir::new("replay-damage");
    let cfg = tmp.write_config("sched.toml", SCHEDULE);
    let dir = tmp.join("s");
    let done =
        turret(&tmp, &["sim", "--duration", "4.5", "--config", cfg.to_str().unwrap(), "--out", dir.to_str().unwrap()]);
    assert_eq!(done.code(), Some(0), "{}", done.stderr);
    let inputs = dir.join("inputs.bin");
    let good = std::fs::read(&inputs).unwrap();

    // A flipped bit in a record: named by record index, exit 1.
    let mut bad = good.clone();
    let byte = 64 + 160 * 2000 + 70;
    bad[byte] ^= 0x10;
    std::fs::write(&inputs, &bad).unwrap();
    let done = turret(&tmp, &["replay", dir.to_str().unwrap()]);
    assert_eq!(done.code(), Some(1), "{}", done.stdout);
    assert!(done.stderr.contains("inputs.bin: record 2000") && done.stderr.contains("damaged"), "{}", done.stderr);
    // Cut short: named too.
    std::fs::write(&inputs, &good[..good.len() - 100]).unwrap();
    let done = turret(&tmp, &["replay", dir.to_str().unwrap()]);
    assert_eq!(done.code(), Some(1));
    assert!(done.stderr.contains("truncated"), "{}", done.stderr);
    std::fs::write(&inputs, &good).unwrap();

    // An edited config: the key named, and the first cycle it changes with the fields that differ.
    let config = dir.join("config.toml");
    let text = std::fs::read_to_string(&config).unwrap();
    std::fs::write(&config, text.replace("to_rad = 2.0", "to_rad = 2.5")).unwrap();
    let done = turret(&tmp, &["replay", dir.to_str().unwrap()]);
    assert_eq!(done.code(), Some(1), "{}", done.stdout);
    assert!(done.stdout.contains("`schedule[0].value.to_rad` recorded 2.0, now 2.5"), "{}", done.stdout);
    // The step starts from zero rate at t = 4 s, so cycle 4000 is still the same; 4001 is not.
    assert!(done.stdout.contains("replay differs at cycle 4001"), "{}", done.stdout);
    assert!(done.stdout.contains("u_m") && done.stdout.contains("recorded"), "{}", done.stdout);
    // Any edit of the base configuration is named by its key.
    let base = text.replace("\ngamma = 100.0", "\ngamma = 100.5");
    assert_ne!(base, text);
    std::fs::write(&config, &base).unwrap();
    let done = turret(&tmp, &["replay", dir.to_str().unwrap()]);
    assert_eq!(done.code(), Some(1), "{}", done.stdout);
    assert!(done.stdout.contains("`controller.gamma` recorded 100.0, now 100.5"), "{}", done.stdout);

    let done = turret(&tmp, &["replay", tmp.join("nope").to_str().unwrap()]);
    assert_eq!(done.code(), Some(2), "{}", done.stderr);
}

#[test]
fn stale_cycles_watchdog_periods_and_sensor_noise_replay_identically() {
    // Dropped states and stall bursts (long enough to fire a 5-period watchdog, set here: the default is 50) with noisy sensors: the
    // replay recomputes the held and safe commands from its own cycle rules, not from the record.
    let tmp = TempDir::new("replay-sim-faults");
    let cfg = tmp.write_config(
        "faults.toml",
        &format!(
            "[controller]\nwatchdog_periods = 5\n[plant]\nwatchdog_periods = 5\n\
             [scenario.timing]\nseed = 7\ndrop_state_prob = 0.05\nstall_prob = 0.01\nstall_periods = [3, 12]\n\
             [scenario.sensor]\nseed = 3\nangle_noise_rad = 1e-4\n{SCHEDULE}"
        ),
    );
    let dir = tmp.join("s");
    let done =
        turret(&tmp, &["sim", "--duration", "5", "--config", cfg.to_str().unwrap(), "--out", dir.to_str().unwrap()]);
    assert_eq!(done.code(), Some(0), "{}", done.stderr);
    let rows = read_trace(&dir);
    let safe = rows.iter().filter(|r| r.flags & turret_telemetry::flags::SAFE_COMMAND != 0).count();
    assert!(safe > 0, "no watchdog period in the run: the test covers nothing");
    let done = turret(&tmp, &["replay", dir.to_str().unwrap()]);
    assert_eq!(done.code(), Some(0), "{}\n{}", done.stdout, done.stderr);
    assert!(done.stdout.contains("replayed 5000 cycles: identical"), "{}", done.stdout);
}

#[test]
fn a_bad_schedule_is_refused_naming_the_entry() {
    let tmp = TempDir::new("replay-bad-schedule");
    for (toml, needle) in [
        ("[[schedule]]\nat_s = 1.0\nkey = \"rt.period_ns\"\nvalue = 500000\n", "not a live key"),
        ("[[schedule]]\nat_s = 1.0\nkey = \"controller.lambda_cap_per_s\"\nvalue = 2000.0\n", "< 1"),
        ("[[schedule]]\nat_s = 1.0\nkey = \"controller.gama\"\nvalue = 2.0\n", "unknown key"),
    ] {
        let cfg = tmp.write_config("bad.toml", toml);
        let done = turret(
            &tmp,
            &["sim", "--duration", "2", "--config", cfg.to_str().unwrap(), "--out", tmp.join("x").to_str().unwrap()],
        );
        assert_eq!(done.code(), Some(2), "{toml}: {}", done.stderr);
        assert!(done.stderr.contains("schedule[0]") && done.stderr.contains(needle), "{toml}: {}", done.stderr);
    }
}
