//! `turret run` then `turret replay`: a real-time run (clocked and lock-step, ARC and LQR, next-period and
//! same-period timing) recomputed bit for bit from its config.toml and inputs.bin; a lock-step run with a
//! `[[schedule]]` equals `turret sim` with it.

use std::process::Command;
use std::time::Duration;
use turret_tests::*;

/// The turret target moves 5 -> 2 rad with a smooth step from t = 0.3 s (5.6 rad/s at most: inside the default
/// envelope) and gamma is raised.
const SCHEDULE: &str = "[[schedule]]\nat_s = 0.3\nkey = \"scenario.reference1\"\n\
    value = { kind = \"smooth-step\", from_rad = 5.0, to_rad = 2.0, start_s = 0.3, duration_s = 1.0 }\n\
    [[schedule]]\nat_s = 0.3\nkey = \"controller.gamma\"\nvalue = 400.0\n";

fn turret(tmp: &TempDir, name: &str, args: &[&str]) -> Finished {
    let mut cmd = Command::new(turret_bin());
    cmd.args(args);
    run_to_end(name, cmd, tmp.path(), Duration::from_secs(120))
}

#[test]
fn clocked_and_lockstep_runs_replay_identically_for_arc_and_lqr_in_both_timings() {
    let _rt = rt_lock();
    let tmp = TempDir::new("replay-rt");
    for (law, lockstep, timing) in [
        ("arc", false, "next-period"),
        ("lqr", false, "next-period"),
        ("arc", true, "next-period"),
        ("lqr", true, "next-period"),
        ("arc", false, "same-period"),
        ("arc", true, "same-period"),
    ] {
        let case = format!("{law}-{}-{timing}", if lockstep { "lockstep" } else { "clocked" });
        let prefix = unique_prefix(&format!("replay-{case}"));
        let cfg = tmp.write_config(
            &format!("{case}.toml"),
            &format!("[rt]\nservice_prefix = \"{prefix}\"\ntiming = \"{timing}\"\n{SCHEDULE}"),
        );
        let dir = tmp.join(&case);
        let mut args = vec!["run", "--duration", "0.6", "--no-plots", "--law", law, "--config", cfg.to_str().unwrap()];
        if lockstep {
            args.push("--lockstep");
        }
        args.extend(["--out", dir.to_str().unwrap()]);
        let run = turret(&tmp, &format!("turret-run-{case}"), &args);
        assert_eq!(run.code(), Some(0), "{case}: {}\n{}", run.stderr, run.stdout);
        assert_replays_identically(&dir, 600);
        // The scheduled change is an event of the run at cycle 300, listed in the report, not a fault.
        let status = read_status(&dir, "controller");
        let changes: Vec<_> = status.faults.iter().filter(|f| f.kind == "change").collect();
        assert_eq!(changes.len(), 1, "{case}: {:?}", status.faults);
        assert_eq!(changes[0].cycle, 300, "{case}: {:?}", changes[0]);
        let report = std::fs::read_to_string(dir.join("report.txt")).unwrap_or_default();
        assert!(report.contains("events (1)") && report.contains("cycle 300: change schedule:"), "{case}: {report}");
        if lockstep {
            // Lock-step with the schedule equals the simulator with the same schedule, byte for byte.
            let sim_dir = tmp.join(format!("sim-{case}"));
            let sim = turret(
                &tmp,
                "turret-sim",
                &[
                    "sim",
                    "--config",
                    dir.join("config.toml").to_str().unwrap(),
                    "--duration",
                    "0.6",
                    "--law",
                    law,
                    "--no-plots",
                    "--out",
                    sim_dir.to_str().unwrap(),
                ],
            );
            assert_eq!(sim.code(), Some(0), "{}", sim.stderr);
            assert_eq!(read_trace_text(&dir), read_trace_text(&sim_dir), "{case}: lock-step and sim traces differ");
        }
    }
}
