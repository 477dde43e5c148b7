//! Hostile states (NaN, Inf, out-of-range angle or rate, repeated or old sequence number,
//! future time stamp) are rejected and counted; the controller holds the safe command while they last and
//! never publishes a non-finite command.

use serde_json::Value;
use std::process::Command;
use std::time::Duration;
use turret_tests::*;

const KINDS: usize = 8;
const BURST: u64 = 10;
const GAP: u64 = 150;
const WARMUP: u64 = 300;

#[test]
fn hostile_states_are_rejected_counted_and_never_reach_a_command() {
    let _rt = rt_lock();
    let tmp = TempDir::new("hostile");
    let prefix = unique_prefix("hostile");
    let report_path = tmp.join("hostile.json");
    let mut hcmd = Command::new(hostile_bin());
    hcmd.args(["--service-prefix", &prefix, "--duration-s", "15"])
        .args(["--warmup", &WARMUP.to_string(), "--burst", &BURST.to_string(), "--gap", &GAP.to_string()])
        .arg("--report")
        .arg(&report_path);
    let mut hostile = Proc::spawn("hostile-plant", hcmd, tmp.path());
    assert!(
        wait_for(Duration::from_secs(10), || hostile.stderr().contains("publishing on")),
        "hostile-plant did not open its services:\n{}",
        hostile.stderr()
    );
    let mut c_args = RtArgs::new(&tmp.subdir("controller"), &prefix);
    c_args.duration_s = Some(2.5);
    let mut controller = spawn_controller("controller", &c_args);
    controller.expect_exit(Duration::from_secs(20), 0);
    hostile.expect_exit(Duration::from_secs(20), 0);

    let report: Value = serde_json::from_str(&std::fs::read_to_string(&report_path).unwrap()).unwrap();
    let bad: u64 =
        report["bad_published"].as_object().expect("bad_published").values().map(|v| v.as_u64().unwrap()).sum();
    assert_eq!(bad, KINDS as u64 * BURST, "the script did not run through: {report:#}");
    assert_eq!(report["nonfinite_commands"], 0, "a non-finite command reached the plant: {report:#}");
    // Exercised, whatever the load: commands answering the bad bursts reached the plant (how many of the 2500
    // commands a starved hostile-plant drains in time is the VM's business, not the controller's).
    assert!(report["commands_answering_bad_ticks"].as_u64().unwrap() >= KINDS as u64, "{report:#}");
    assert_eq!(
        report["commands_answering_bad_ticks_not_safe"], 0,
        "the law acted on a bad state instead of holding the safe command: {report:#}"
    );
    assert_eq!(report["end_of_run"], true, "END_OF_RUN not seen");

    let rows = read_trace(&c_args.out);
    assert_eq!(rows.len(), 2500);
    // The rejected states and the safe commands they caused replay bit for bit (every cycle is
    // replayable, refusals included). The controller
    // ran on its own, so replay uses the configuration recorded in inputs.bin.
    assert_replays_identically(&c_args.out, 2500);
    assert_consecutive_cycles(&rows);
    for r in &rows {
        assert!(
            r.u_v.iter().all(|u| u.is_finite()) && r.alpha_hat.is_finite(),
            "cycle {}: non-finite output {r:?}",
            r.cycle
        );
    }
    let rejected = count_flag(&rows, flags::REJECTED_STATE) as u64;
    eprintln!("hostile: {bad} bad states published, {rejected} cycles rejected");
    // Each bad state is answered by at most one cycle (good states are accepted); how many a stall of the VM
    // lets the controller skip (it takes the newest sample) is the load's business, so the floor is one per
    // kind, which the clusters below pin to their bursts.
    assert!(rejected >= KINDS as u64 && rejected <= bad, "{rejected} rejected cycles for {bad} bad states");
    for r in rows.iter().filter(|r| r.flags & flags::REJECTED_STATE != 0) {
        assert!(r.flags & flags::SAFE_COMMAND != 0, "cycle {}: rejected state without the safe command", r.cycle);
        assert_eq!(r.u_v, [0.0, 0.0], "cycle {}: the safe command is zero volts", r.cycle);
    }
    // Every kind was rejected: the rejected cycles form one cluster per burst (bursts are GAP ticks apart).
    let runs = flag_runs(&rows, flags::REJECTED_STATE);
    let mut clusters: Vec<(usize, usize)> = Vec::new();
    for (s, l) in runs {
        match clusters.last_mut() {
            Some((_, end)) if s < *end + (GAP as usize) / 2 => *end = s + l,
            _ => clusters.push((s, s + l)),
        }
    }
    assert_eq!(clusters.len(), KINDS, "rejections should come in {KINDS} bursts (one per bad kind): {clusters:?}");
    // After the last burst the controller is back to normal.
    let tail = &rows[clusters[KINDS - 1].1 + 20..];
    assert!(
        tail.iter().filter(|r| r.flags & (flags::SAFE_COMMAND | flags::REJECTED_STATE) == 0).count() > tail.len() / 2,
        "the controller did not resume after the bad states"
    );

    let status = read_status(&c_args.out, "controller");
    assert_eq!(status.counter("rejected_states"), rejected, "rejected_states counter vs trace flags");
    assert!(status.faults.iter().any(|f| f.kind == "rejected_state"), "no rejected_state fault: {:?}", status.faults);
    assert_eq!(status.exit, "completed");
}
