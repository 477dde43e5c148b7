//! Watchdogs both ways, crash (kill -9) and restart of either side, a second instance
//! with the same prefix refused.

use std::process::Command;
use std::time::Duration;
use turret_tests::*;

/// Watchdog length used by these tests (the default, set explicitly so the assertion reads it from here).
const W: usize = 5;

fn config(tmp: &TempDir, prefix: &str) -> std::path::PathBuf {
    config_timed(tmp, prefix, "next-period")
}

fn config_timed(tmp: &TempDir, prefix: &str, timing: &str) -> std::path::PathBuf {
    tmp.write_config(
        "cfg.toml",
        &format!(
            "[rt]\nservice_prefix = \"{prefix}\"\ntiming = \"{timing}\"\n[controller]\nwatchdog_periods = {W}\n\
             on_peer_loss = \"wait\"\n[plant]\nwatchdog_periods = {W}\nsafe_command = \"zero\"\n"
        ),
    )
}

fn args(tmp: &TempDir, cfg: &std::path::Path, prefix: &str, out: &str, duration_s: Option<f64>) -> RtArgs {
    let mut a = RtArgs::new(&tmp.subdir(out), prefix);
    a.config = Some(cfg.to_path_buf());
    a.duration_s = duration_s;
    a
}

fn has_fault(status: &turret_telemetry::ProcessStatus, kind: &str) -> bool {
    status.faults.iter().any(|f| f.kind == kind)
}

#[test]
fn plant_crash_controller_goes_safe_then_resumes_on_restart() {
    plant_crash_case("next-period");
}

/// The same under same-period timing: the controller's wait for state k does not hold it up while the plant is
/// gone (it polls once a cycle then), and the restarted plant's states are answered within their period again.
#[test]
fn plant_crash_in_same_period_timing_goes_safe_then_resumes_on_restart() {
    plant_crash_case("same-period");
}

fn plant_crash_case(timing: &str) {
    let _rt = rt_lock();
    let tmp = TempDir::new(&format!("plant-crash-{timing}"));
    let prefix = unique_prefix(&format!("plant-crash-{timing}"));
    let cfg = config_timed(&tmp, &prefix, timing);
    let c_args = args(&tmp, &cfg, &prefix, "controller", Some(5.0));

    let mut plant1 = spawn_plant("plant-emu-1", &args(&tmp, &cfg, &prefix, "plant1", None));
    let mut controller = spawn_controller("controller", &c_args);
    wait_for_trace_rows(&mut controller, &c_args.out, 1000, Duration::from_secs(10));
    assert!(plant1.is_running(), "plant ended early:\n{}", plant1.stderr());
    plant1.kill9();
    let rows_at_kill = trace_rows_so_far(&c_args.out).len();

    // The controller waits (policy `wait`) under the safe command; a new plant with the same prefix cleans
    // the dead one's leftovers and takes over without restarting the controller. Restart it once the trace
    // shows the safe command held for a while (an outage of OUTAGE cycles at least).
    const OUTAGE: usize = 600;
    wait_for_trace_rows(&mut controller, &c_args.out, rows_at_kill + OUTAGE, Duration::from_secs(10));
    assert!(
        trace_rows_so_far(&c_args.out)[rows_at_kill..].iter().any(|r| r.flags & flags::SAFE_COMMAND != 0),
        "no safe command in the {OUTAGE} cycles after the plant's crash"
    );
    let mut plant2 = spawn_plant("plant-emu-2", &args(&tmp, &cfg, &prefix, "plant2", None));
    controller.expect_exit(Duration::from_secs(20), 0);
    plant2.expect_exit(Duration::from_secs(10), 0);

    let rows = read_trace(&c_args.out);
    assert_eq!(rows.len(), 5000, "one row per cycle, through the outage too");
    // The outage (stale cycles, the watchdog, the safe command, the plant's return) replays bit for bit.
    assert_replays_identically(&c_args.out, 5000);
    assert_consecutive_cycles(&rows);
    assert!(rows.iter().all(|r| r.u_v.iter().all(|u| u.is_finite())), "non-finite command in the trace");

    // The outage is the longest run of stale cycles (~1 s; a VM hiccup is at most tens of ms).
    let (start, len) = flag_runs(&rows, flags::STALE_INPUT).into_iter().max_by_key(|r| r.1).expect("no stale cycle");
    assert!(
        len >= OUTAGE - 100,
        "the plant's crash should leave >= {OUTAGE} stale cycles, found a longest run of {len}"
    );
    let first_safe = (start..start + len)
        .find(|&i| rows[i].flags & flags::SAFE_COMMAND != 0)
        .unwrap_or_else(|| panic!("no safe command during the {len} stale cycles from cycle {start}"));
    let cycles_to_safe = first_safe - start + 1;
    eprintln!("plant crash: safe command on stale cycle {cycles_to_safe} (watchdog {W}), outage {len} cycles");
    // The safe command begins at the very cycle the watchdog declares the loss (how many stale cycles that
    // took depends on the machine and is printed, not bounded; death against silence: peer_death.rs).
    let status = read_status(&c_args.out, "controller");
    let cycle = rows[first_safe].cycle;
    assert!(
        status.faults.iter().any(|f| f.kind == "peer_loss" && f.cycle == cycle),
        "no peer_loss fault at cycle {cycle}, the first safe command of the outage: {:?}",
        status.faults
    );
    for r in &rows[first_safe..start + len] {
        assert!(r.flags & flags::SAFE_COMMAND != 0, "cycle {}: safe command not held while the plant is gone", r.cycle);
        assert_eq!(r.u_v, [0.0, 0.0], "cycle {}: the safe command is zero volts", r.cycle);
    }
    // Resumed: fresh states and the law's commands after the outage.
    let resumed =
        rows[start + len..].iter().filter(|r| r.flags & (flags::STALE_INPUT | flags::SAFE_COMMAND) == 0).count();
    assert!(resumed >= 1000, "only {resumed} normal cycles after the plant came back");

    assert!(status.counter("peer_losses") >= 1, "peer_losses not counted: {:?}", status.counters);
    assert!(has_fault(&status, "peer_loss"), "no peer_loss fault: {:?}", status.faults);
    assert!(has_fault(&status, "peer_back"), "no peer_back fault: {:?}", status.faults);
    assert_eq!(status.exit, "completed");
}

#[test]
fn controller_crash_plant_goes_safe_then_new_controller_takes_over() {
    let _rt = rt_lock();
    let tmp = TempDir::new("controller-crash");
    let prefix = unique_prefix("controller-crash");
    let cfg = config(&tmp, &prefix);
    let p_args = args(&tmp, &cfg, &prefix, "plant", None);
    let c2_args = args(&tmp, &cfg, &prefix, "controller2", Some(2.0));

    let mut plant = spawn_plant("plant-emu", &p_args);
    let monitor_log = tmp.join("monitor.csv");
    let stop_file = tmp.join("monitor.stop");
    let mut mcmd = Command::new(bin("ipc-monitor"));
    mcmd.args(["--service-prefix", &prefix, "--duration-s", "30", "--out"])
        .arg(&monitor_log)
        .arg("--stop-file")
        .arg(&stop_file);
    let mut monitor = Proc::spawn("ipc-monitor", mcmd, tmp.path());
    assert!(
        wait_for(Duration::from_secs(10), || monitor.stderr().contains("watching")),
        "ipc-monitor did not start:\n{}",
        monitor.stderr()
    );
    let c1_args = args(&tmp, &cfg, &prefix, "controller1", Some(10.0));
    let mut controller1 = spawn_controller("controller-1", &c1_args);
    wait_for_trace_rows(&mut controller1, &c1_args.out, 1000, Duration::from_secs(10));
    controller1.kill9();

    // Restart once the monitor has seen the plant hold its safe command for a while.
    let safe_states_seen = || {
        complete_lines(&monitor_log)
            .iter()
            .filter(|l| l.starts_with("state,"))
            .filter_map(|l| l.split(',').nth(2)?.parse::<u32>().ok())
            .filter(|f| f & ipc_types::state_flags::SAFE_APPLIED != 0)
            .count()
    };
    assert!(
        wait_for(Duration::from_secs(10), || safe_states_seen() >= 500),
        "the monitor saw only {} safe states in 10 s after the controller's crash",
        safe_states_seen()
    );
    assert!(plant.is_running(), "the plant must keep emulating after the controller's crash:\n{}", plant.stderr());
    // Same prefix: the new controller must clean the dead one's command publisher (only one is allowed).
    let mut controller2 = spawn_controller("controller-2", &c2_args);
    controller2.expect_exit(Duration::from_secs(20), 0);
    plant.expect_exit(Duration::from_secs(10), 0);
    std::fs::write(&stop_file, b"").unwrap();
    monitor.expect_exit(Duration::from_secs(10), 0);

    // Time to safe state, in periods, from what crossed the services: the plant's safe run is the longest
    // run of states flagged SAFE_APPLIED; L = the newest command the dead controller got out before it.
    let seen = read_monitor(&monitor_log);
    let states: Vec<(usize, Seen)> = seen.iter().copied().enumerate().filter(|(_, s)| s.state).collect();
    assert!(states.len() > 1000, "monitor saw only {} states", states.len());
    let mut best: Option<(usize, usize)> = None; // (index into states, length)
    let mut i = 0;
    while i < states.len() {
        if states[i].1.flags & ipc_types::state_flags::SAFE_APPLIED != 0 {
            let j = (i..states.len())
                .find(|&j| states[j].1.flags & ipc_types::state_flags::SAFE_APPLIED == 0)
                .unwrap_or(states.len());
            if best.is_none_or(|(_, l)| j - i > l) {
                best = Some((i, j - i));
            }
            i = j;
        } else {
            i += 1;
        }
    }
    let (si, slen) = best.expect("the plant never flagged its safe command after the controller's crash");
    assert!(slen >= 300, "the plant's safe run is only {slen} states; the monitor saw 500 before the restart");
    let (line_of_first_safe, first_safe) = states[si];
    let last_cmd = seen[..line_of_first_safe]
        .iter()
        .filter(|s| !s.state)
        .map(|s| s.seq)
        .max()
        .expect("no command seen before the plant went safe");
    // Applied at tick first_safe - 1; the last command answered L and was latched at tick L + 1. How many
    // periods lie between depends on the machine: printed, not bounded.
    let periods = first_safe.seq as i64 - last_cmd as i64 - 1;
    eprintln!(
        "controller crash: last command answered state {last_cmd}, first safe state {} -> {periods} periods \
         without a fresh command (plant.watchdog_periods {W})",
        first_safe.seq
    );
    for (_, s) in &states[si + 1..si + slen] {
        assert_eq!(s.u, [0.0, 0.0], "state {}: safe command applied must be zero volts", s.seq);
    }

    let status = read_status(&p_args.out, "plant");
    assert!(has_fault(&status, "peer_loss"), "plant status has no peer_loss fault: {:?}", status.faults);
    // The crash was told as the controller's death (from its process), whatever the silence count did.
    assert!(status.counter("peer_deaths") >= 1, "the kill was not seen as a death: {:?}", status.counters);
    assert!(status.counter("safe_commands") as usize >= slen - 2, "plant safe_commands {:?}", status.counters);
    assert_eq!(status.exit, "completed", "the plant ends on the new controller's END_OF_RUN");

    // The new controller took over: fresh states, the law's commands.
    let rows = read_trace(&c2_args.out);
    assert_eq!(rows.len(), 2000);
    assert_consecutive_cycles(&rows);
    let normal = rows.iter().filter(|r| r.flags & (flags::STALE_INPUT | flags::SAFE_COMMAND) == 0).count();
    assert!(normal >= 1500, "only {normal} normal cycles of the new controller");
    assert_eq!(read_status(&c2_args.out, "controller").exit, "completed");
}

#[test]
fn second_instance_with_the_same_prefix_is_refused() {
    let _rt = rt_lock();
    let tmp = TempDir::new("second-instance");
    let prefix = unique_prefix("second-instance");
    let cfg = config(&tmp, &prefix);
    let c_args = args(&tmp, &cfg, &prefix, "controller", Some(3.0));
    let mut plant = spawn_plant("plant-emu", &args(&tmp, &cfg, &prefix, "plant", None));
    let mut controller = spawn_controller("controller", &c_args);
    // The first pair owns both services once the controller's loop runs.
    wait_for_trace_rows(&mut controller, &c_args.out, 300, Duration::from_secs(10));

    for (name, mut second, service) in [
        ("plant-emu", spawn_plant("plant-emu-second", &args(&tmp, &cfg, &prefix, "plant-second", None)), "state"),
        (
            "controller",
            spawn_controller("controller-second", &args(&tmp, &cfg, &prefix, "controller-second", Some(1.0))),
            "command",
        ),
    ] {
        let st = second.wait_or_kill(Duration::from_secs(10));
        let err = second.stderr();
        assert!(!st.success(), "a second {name} with the same prefix was not refused:\n{err}");
        let service_name = format!("{prefix}/{service}");
        assert!(
            err.contains(&service_name) && err.lines().all(|l| l.starts_with(&format!("{name}:"))),
            "the refusal of the second {name} should name service `{service_name}`, every line prefixed `{name}:`:\n{err}"
        );
        eprintln!("second {name} refused with {st}: {}", err.trim());
    }

    // The first pair was not disturbed.
    controller.expect_exit(Duration::from_secs(15), 0);
    plant.expect_exit(Duration::from_secs(10), 0);
    let rows = read_trace(&c_args.out);
    assert_eq!(rows.len(), 3000);
    assert_eq!(count_flag(&rows, flags::REJECTED_STATE), 0, "the first controller saw states of the second plant");
    assert_eq!(read_status(&c_args.out, "controller").exit, "completed");
}
