//! The operating envelope and the one boundary rule, end to end: `turret set` outside the envelope exits 2
//! naming the key, the value and the envelope entry and applies nothing (a set is all or nothing), a change
//! at its edge is applied, a schedule outside it is refused at start, and a `[[schedule]]` that lowers
//! `controller.alpha_hat_max` below the running alpha-hat gives the same trace in `turret sim` and lock-step
//! and replays identically.

use std::process::Command;
use std::time::Duration;
use turret_telemetry::flags;
use turret_tests::*;

fn turret(tmp: &TempDir, name: &str, args: &[&str]) -> Finished {
    let mut cmd = Command::new(turret_bin());
    cmd.args(args);
    run_to_end(name, cmd, tmp.path(), Duration::from_secs(120))
}

#[test]
fn changes_outside_the_envelope_are_refused_whole_and_one_at_its_edge_is_applied() {
    let _rt = rt_lock();
    let tmp = TempDir::new("envelope-set");
    let prefix = unique_prefix("envelope-set");
    // Saturation on at start, so switching it off is a refusal to test.
    let cfg = tmp.write_config(
        "run.toml",
        &format!("[rt]\nservice_prefix = \"{prefix}\"\n[controller]\nsaturate = true\num_max_v = 800.0\n"),
    );
    let dir = tmp.join("lockstep");
    let mut cmd = Command::new(turret_bin());
    cmd.args(["run", "--lockstep", "--duration", "60", "--no-plots", "--config", cfg.to_str().unwrap()])
        .args(["--out", dir.to_str().unwrap()]);
    let mut run = Proc::spawn("turret-run-envelope", cmd, tmp.path());
    // One case per envelope clause; the last set has a change inside (k2) and one outside (gamma): all of
    // it is refused.
    for (args, key, value, entry) in [
        (
            &["scenario.reference1.value_rad=1e6"][..],
            "scenario.reference1.value_rad",
            "1000000.0",
            "envelope.reference_rad[0]",
        ),
        (
            &[
                "scenario.reference2={ kind = \"smooth-step\", from_rad = 5.0, to_rad = 2.0, start_s = 1.0, duration_s = 0.01 }",
            ][..],
            "scenario.reference2",
            "smooth-step",
            "envelope.reference_rate_rad_s[1]",
        ),
        (&["controller.gamma=1e12"][..], "controller.gamma", "1000000000000.0", "envelope.gamma = [1, 1000]"),
        (&["controller.lambda_cap_per_s=5"][..], "controller.lambda_cap_per_s", "5", "envelope.lambda_cap_per_s"),
        (
            &["controller.um_max_v=1e15", "controller.uc_max_v=1e15"][..],
            "controller.um_max_v",
            "1000000000000000",
            "start-up value controller.um_max_v = 800 V",
        ),
        (&["controller.saturate=false"][..], "controller.saturate", "false", "cannot be switched off"),
        (&["controller.k2=2.0", "controller.gamma=1000.5"][..], "controller.gamma", "1000.5", "envelope.gamma"),
    ] {
        let r = set_when_up(&tmp, &dir, args);
        assert_eq!(r.code(), Some(2), "{args:?}: {}", r.stderr);
        for needle in ["refused by the controller", "outside the operating envelope", key, value, entry] {
            assert!(r.stderr.contains(needle), "{args:?}: no `{needle}` in: {}", r.stderr);
        }
    }
    // At the edge: applied.
    let edge = set_when_up(&tmp, &dir, &["controller.gamma=1000", "controller.um_max_v=800"]);
    assert_eq!(edge.code(), Some(0), "{}\n{}", edge.stdout, edge.stderr);
    let n = applied_cycle(&edge.stdout);
    let done = run.wait_or_kill(Duration::from_secs(180));
    assert_eq!(done.code(), Some(0), "{}", run.stderr());

    let status = read_status(&dir, "controller");
    assert_eq!(status.counters.get("live_changes_refused"), Some(&7), "{:?}", status.counters);
    assert_eq!(status.counters.get("live_changes_applied"), Some(&1), "{:?}", status.counters);
    let changes: Vec<_> = status.faults.iter().filter(|f| f.kind == "change").collect();
    assert_eq!(changes.len(), 1, "only the edge set is an applied change: {:?}", status.faults);
    // Nothing refused took effect: up to the edge set the run is the simulator's run of its file.
    let sim_dir = tmp.join("sim");
    let config = dir.join("config.toml");
    let sim = turret(
        &tmp,
        "turret-sim",
        &["sim", "--config", config.to_str().unwrap(), "--no-plots", "--out", sim_dir.to_str().unwrap()],
    );
    assert_eq!(sim.code(), Some(0), "{}", sim.stderr);
    let (run_rows, sim_rows) = (read_trace(&dir), read_trace(&sim_dir));
    let before = |rows: &[turret_telemetry::TraceRow]| rows.iter().filter(|r| r.cycle < n).copied().collect::<Vec<_>>();
    assert!(n > 0 && before(&run_rows) == before(&sim_rows), "a refused set changed the run before cycle {n}");
    assert_replays_identically(&dir, 60_000);
}

/// The default run's alpha-hat is ~64 at t = 0.5 s: a bound lowered to 50 there clamps it at that boundary,
/// by the same rule in the simulator, the controller and replay.
const LOWER_ALPHA_HAT_MAX: &str = "[[schedule]]\nat_s = 0.5\nkey = \"controller.alpha_hat_max\"\nvalue = 50.0\n";

#[test]
fn a_lowered_alpha_hat_max_acts_alike_in_sim_lockstep_and_replay() {
    let _rt = rt_lock();
    let tmp = TempDir::new("envelope-alpha");
    let prefix = unique_prefix("envelope-alpha");
    let cfg = tmp.write_config("alpha.toml", &format!("[rt]\nservice_prefix = \"{prefix}\"\n{LOWER_ALPHA_HAT_MAX}"));
    let (sim_dir, ls_dir) = (tmp.join("sim"), tmp.join("lockstep"));
    let sim = turret(
        &tmp,
        "turret-sim",
        &[
            "sim",
            "--duration",
            "1",
            "--no-plots",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            sim_dir.to_str().unwrap(),
        ],
    );
    assert_eq!(sim.code(), Some(0), "the simulator runs on: {}\n{}", sim.stderr, sim.stdout);
    let run = turret(
        &tmp,
        "turret-run",
        &["run", "--lockstep", "--duration", "1", "--no-plots", "--config", cfg.to_str().unwrap()]
            .into_iter()
            .chain(["--out", ls_dir.to_str().unwrap()])
            .collect::<Vec<_>>(),
    );
    assert_eq!(run.code(), Some(0), "{}\n{}", run.stderr, run.stdout);
    assert_eq!(read_trace_text(&ls_dir), read_trace_text(&sim_dir), "lock-step and sim traces differ");
    let rows = read_trace(&ls_dir);
    let at = rows.iter().position(|r| r.cycle == 500).expect("row of cycle 500");
    assert!(rows[at - 1].alpha_hat > 50.0, "alpha-hat was above the new bound before it: {}", rows[at - 1].alpha_hat);
    assert!(rows[at..].iter().all(|r| r.alpha_hat <= 50.0), "alpha-hat above 50 after the boundary");
    assert!(count_flag(&rows[at..], flags::ALPHA_CLAMPED) > 0, "no clamped cycle after the boundary");
    assert_replays_identically(&ls_dir, 1000);
    assert_replays_identically(&sim_dir, 1000);
    let report = std::fs::read_to_string(ls_dir.join("report.txt")).unwrap_or_default();
    assert!(report.contains("alpha-hat CLAMPED at its upper bound"), "{report}");
}

#[test]
fn a_schedule_outside_the_envelope_is_refused_at_start_and_turret_config_prints_it() {
    let tmp = TempDir::new("envelope-schedule");
    let cfg = tmp.write_config("bad.toml", "[[schedule]]\nat_s = 0.5\nkey = \"controller.gamma\"\nvalue = 1e12\n");
    for cmd in ["sim", "run"] {
        let mut args = vec![cmd, "--duration", "1", "--no-plots", "--config", cfg.to_str().unwrap()];
        if cmd == "run" {
            args.push("--lockstep");
        }
        let out = tmp.join(format!("out-{cmd}"));
        args.extend(["--out", out.to_str().unwrap()]);
        let done = turret(&tmp, &format!("turret-{cmd}"), &args);
        assert_eq!(done.code(), Some(2), "{cmd}: {}", done.stderr);
        for needle in ["schedule[0] (controller.gamma)", "1000000000000", "envelope.gamma = [1, 1000]"] {
            assert!(done.stderr.contains(needle), "{cmd}: no `{needle}` in: {}", done.stderr);
        }
    }
    let printed = turret(&tmp, "turret-config", &["config"]);
    assert_eq!(printed.code(), Some(0), "{}", printed.stderr);
    assert!(
        printed.stdout.contains("[envelope]") && printed.stdout.contains("gamma = [1.0, 1000.0]"),
        "{}",
        printed.stdout
    );
}
