//! SIGTERM/SIGINT stop both processes promptly, every output flushed, no shared-memory
//! leftovers; a run ended by a signal still gets its summary and report, naming the fault.

use nix::sys::signal::Signal;
use std::collections::BTreeSet;
use std::process::Command;
use std::time::Duration;
use turret_tests::*;

fn assert_no_leftovers(prefix: &str, before: &BTreeSet<std::path::PathBuf>) {
    let mentioning = ipc_files_mentioning(prefix);
    assert!(mentioning.is_empty(), "iceoryx2 files of prefix `{prefix}` remain: {mentioning:#?}");
    // iceoryx2 names most files by a hash, so also compare with before the run (the RT lock is held, so
    // no other pair created files meanwhile).
    let new: Vec<_> = ipc_files().difference(before).cloned().collect();
    assert!(new.is_empty(), "files created during the run remain under {IPC_DIRS:?}: {new:#?}");
}

#[test]
fn sigterm_stops_both_cleanly_with_outputs_flushed_and_no_leftovers() {
    let _rt = rt_lock();
    let tmp = TempDir::new("sigterm");
    let prefix = unique_prefix("sigterm");
    let before = ipc_files();
    let mut p_args = RtArgs::new(&tmp.subdir("plant"), &prefix);
    p_args.duration_s = Some(10.0);
    let mut c_args = RtArgs::new(&tmp.subdir("controller"), &prefix);
    c_args.duration_s = Some(10.0);
    let mut plant = spawn_plant("plant-emu", &p_args);
    let mut controller = spawn_controller("controller", &c_args);
    wait_for_trace_rows(&mut controller, &c_args.out, 1000, Duration::from_secs(10));
    assert!(plant.is_running(), "the plant ended early:\n{}", plant.stderr());

    controller.signal(Signal::SIGTERM);
    plant.signal(Signal::SIGTERM);
    // "Within a few periods" is the design; the test only rules out a hang (never a latency maximum).
    controller.expect_exit(Duration::from_secs(3), 0);
    plant.expect_exit(Duration::from_secs(3), 0);

    let status = read_status(&c_args.out, "controller");
    assert!(status.exit.contains("SIGTERM"), "controller status exit = {:?}", status.exit);
    assert!(status.faults.iter().any(|f| f.kind == "signal"), "no signal fault: {:?}", status.faults);
    let plant_status = read_status(&p_args.out, "plant");
    assert!(plant_status.exit.contains("SIGTERM"), "plant status exit = {:?}", plant_status.exit);

    // Flushed: the trace has every cycle up to the stop.
    let rows = read_trace(&c_args.out);
    assert_consecutive_cycles(&rows);
    assert_eq!(rows.len() as u64, status.cycles, "trace rows vs cycles the controller ran");
    assert!(
        (1000..9000).contains(&rows.len()),
        "stopped after {} cycles (signalled once 1000 rows were on disk)",
        rows.len()
    );
    for f in ["wake_latency", "compute_time", "response_time", "state_age"] {
        let len = std::fs::metadata(c_args.out.join(format!("{f}.hlog"))).map_or(0, |m| m.len());
        assert!(len > 0, "{f}.hlog empty or missing after SIGTERM");
    }
    for f in ["round_trip", "plant_wake_latency"] {
        let len = std::fs::metadata(p_args.out.join(format!("{f}.hlog"))).map_or(0, |m| m.len());
        assert!(len > 0, "{f}.hlog empty or missing after SIGTERM");
    }
    assert_no_leftovers(&prefix, &before);
}

#[test]
fn turret_run_interrupted_still_reports_the_fault() {
    let _rt = rt_lock();
    let tmp = TempDir::new("run-sigint");
    let prefix = unique_prefix("run-sigint");
    let before = ipc_files();
    let cfg = tmp.write_config("cfg.toml", &format!("[rt]\nservice_prefix = \"{prefix}\"\n"));
    let dir = tmp.join("run");
    let mut cmd = Command::new(turret_bin());
    cmd.args(["run", "--duration", "10", "--no-plots", "--config"]).arg(&cfg).arg("--out").arg(&dir);
    let mut turret = Proc::spawn("turret-run", cmd, tmp.path());
    wait_for_trace_rows(&mut turret, &dir, 1000, Duration::from_secs(15));
    turret.signal(Signal::SIGINT);
    let st = turret.wait_or_kill(Duration::from_secs(20));
    assert_eq!(st.code(), Some(1), "an interrupted run is not a completed one ({st}):\n{}", turret.stderr());

    let summary = read_summary(&dir);
    assert!(summary.faults.iter().any(|f| f.kind == "signal"), "summary names no signal fault: {:?}", summary.faults);
    assert!(dir.join("report.txt").is_file(), "report.txt missing");
    assert!(!turret.stdout().trim().is_empty(), "turret run printed no report");
    let rows = read_trace(&dir);
    assert_consecutive_cycles(&rows);
    assert_eq!(summary.cycles, rows.len() as u64);
    assert_no_leftovers(&prefix, &before);
}
