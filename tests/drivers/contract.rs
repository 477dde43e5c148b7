//! Drivers in place of plant-emu (docs/driver-contract.md): `turret driver-check` passes plant-emu (in both
//! timings) and the Python example driver, fails a deliberately broken driver on exactly the clause it breaks, and a service
//! pre-created by a foreign process with other QoS is refused by plant-emu and by the Python kit.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;
use turret_tests::{
    Finished, PATIENCE, Proc, RtArgs, TempDir, flag_runs, flags, normal_rows_since_last_safe, read_status, read_trace,
    rt_lock, run_to_end, spawn_controller, spawn_plant, trace_rows_so_far, turret_bin, unique_prefix, wait_until,
    workspace_root,
};

const CLAUSES: [&str; 8] = [
    "frozen until the first command",
    "one state per tick, seq + 1",
    "stamps monotonic, on the grid",
    "command latched at the next tick",
    "previous command held when one is missing",
    "NaN/Inf commands rejected",
    "safe state after the watchdog window",
    "END_OF_RUN ends it",
];

fn python_driver() -> PathBuf {
    workspace_root().join("drivers/python/truth_plant.py")
}

/// `python3 SCRIPT ARGS` with the turret binary the kit should ask for the configuration's defaults.
fn python(script: &Path, args: &[&str]) -> Command {
    let mut cmd = Command::new("python3");
    cmd.arg(script).args(args).env("TURRET_BIN", turret_bin());
    cmd
}

fn driver_check(tmp: &TempDir, name: &str, prefix: &str) -> Finished {
    let mut cmd = Command::new(turret_bin());
    cmd.args(["driver-check", "--prefix", prefix, "--connect-timeout-s", "20", "--record"]).arg(tmp.subdir(name));
    run_to_end(name, cmd, tmp.path(), Duration::from_secs(60))
}

/// The PASS/FAIL word of every clause, in order; panics if a clause line is missing.
fn verdicts(stdout: &str) -> Vec<(&'static str, bool)> {
    CLAUSES
        .iter()
        .map(|c| {
            let pass = stdout.lines().any(|l| l.starts_with(&format!("PASS {c}:")));
            let fail = stdout.lines().any(|l| l.starts_with(&format!("FAIL {c}:")));
            assert!(pass ^ fail, "clause `{c}` not reported exactly once:\n{stdout}");
            (*c, pass)
        })
        .collect()
}

/// driver-check found the driver's process holding its life lock (a report line, not a clause).
fn assert_life_lock_held(r: &Finished, who: &str) {
    let line = r
        .stdout
        .lines()
        .find(|l| l.starts_with("life lock: "))
        .unwrap_or_else(|| panic!("{who}: no life lock line:\n{}", r.stdout));
    assert!(line.starts_with("life lock: held by the driver (pid "), "{who}: {line}");
}

fn assert_all_pass(who: &str, r: &Finished) {
    let failed: Vec<_> = verdicts(&r.stdout).into_iter().filter(|(_, p)| !p).collect();
    assert!(failed.is_empty() && r.code() == Some(0), "{who}: {failed:?}\n{}\n{}", r.stdout, r.stderr);
}

#[test]
fn driver_check_passes_plant_emu() {
    let _rt = rt_lock();
    let tmp = TempDir::new("dc-plant-emu");
    let prefix = unique_prefix("dc-plant-emu");
    let mut args = RtArgs::new(&tmp.subdir("plant"), &prefix);
    args.extra = vec!["--max-duration-s".into(), "30".into()];
    let mut plant = spawn_plant("plant-emu", &args);
    let r = driver_check(&tmp, "check", &prefix);
    assert_all_pass("plant-emu", &r);
    assert_life_lock_held(&r, "plant-emu");
    // END_OF_RUN: plant-emu stops by itself.
    plant.expect_exit(Duration::from_secs(5), 0);
}

/// The same under same-period timing (`rt.timing = "same-period"` for both): driver-check answers each state
/// on arrival and judges the command applied within the period of its state, the safe state one tick earlier.
#[test]
fn driver_check_passes_plant_emu_in_same_period_timing() {
    let _rt = rt_lock();
    let tmp = TempDir::new("dc-plant-emu-same");
    let prefix = unique_prefix("dc-plant-emu-same");
    let cfg = tmp.write_config("same.toml", "[rt]\ntiming = \"same-period\"\n");
    let mut args = RtArgs::new(&tmp.subdir("plant"), &prefix);
    args.config = Some(cfg.clone());
    args.extra = vec!["--max-duration-s".into(), "30".into()];
    let mut plant = spawn_plant("plant-emu", &args);
    let mut cmd = Command::new(turret_bin());
    cmd.args(["driver-check", "--prefix", &prefix, "--connect-timeout-s", "20", "--config"]).arg(&cfg);
    let r = run_to_end("check-same", cmd, tmp.path(), Duration::from_secs(60));
    assert_eq!(r.code(), Some(0), "{}\n{}", r.stdout, r.stderr);
    assert!(r.stdout.lines().any(|l| l.starts_with("PASS command applied within its period: ")), "{}", r.stdout);
    let clause_lines: Vec<&str> =
        r.stdout.lines().filter(|l| l.starts_with("PASS ") || l.starts_with("FAIL ")).collect();
    assert_eq!(clause_lines.len(), CLAUSES.len(), "{}", r.stdout);
    assert!(clause_lines.iter().all(|l| l.starts_with("PASS ")), "{}", r.stdout);
    plant.expect_exit(Duration::from_secs(5), 0);
}

fn start_python(tmp: &TempDir, name: &str, script: &Path, pre: &[&str], prefix: &str) -> Proc {
    let out = tmp.subdir(name);
    let out_s = out.to_str().unwrap().to_string();
    let mut args: Vec<&str> = pre.to_vec();
    args.extend(["--out", &out_s, "--service-prefix", prefix, "--max-duration-s", "30"]);
    Proc::spawn(name, python(script, &args), &out)
}

#[test]
fn driver_check_passes_the_python_driver_and_it_reports_its_wake_latency() {
    let _rt = rt_lock();
    let tmp = TempDir::new("dc-python");
    let prefix = unique_prefix("dc-python");
    let mut driver = start_python(&tmp, "python-driver", &python_driver(), &[], &prefix);
    let r = driver_check(&tmp, "check", &prefix);
    assert_all_pass("the Python driver", &r);
    assert_life_lock_held(&r, "the Python driver");
    driver.expect_exit(Duration::from_secs(10), 0);
    // Its timing is Python's: reported (measured), not judged.
    let wake =
        std::fs::read_to_string(tmp.join("python-driver/python-driver-wake.json")).expect("wake-up latency file");
    let v: serde_json::Value = serde_json::from_str(&wake).unwrap();
    assert!(v["count"].as_u64().unwrap() > 500, "{wake}");
    eprintln!("python driver wake-up latency: {wake}");
    let status = std::fs::read_to_string(tmp.join("python-driver/plant-status.json")).unwrap();
    let s: turret_telemetry::ProcessStatus = serde_json::from_str(&status).unwrap();
    assert_eq!(s.exit, "completed");
    assert_eq!(s.counter("rejected_commands"), 4, "the two NaN and the two Inf commands: {status}");
}

#[test]
fn broken_drivers_fail_exactly_the_clauses_they_break() {
    let _rt = rt_lock();
    let tmp = TempDir::new("dc-broken");
    let script = workspace_root().join("tests/python/broken_driver.py");
    for (fault, broken) in [
        ("skip-seq", "one state per tick, seq + 1"),
        ("no-safe-state", "safe state after the watchdog window"),
        ("ignore-end", "END_OF_RUN ends it"),
        // The life lock is optional: no clause breaks, driver-check reports it.
        ("no-life-lock", ""),
    ] {
        let prefix = unique_prefix(&format!("dc-{fault}"));
        let mut driver = start_python(&tmp, &format!("driver-{fault}"), &script, &[fault], &prefix);
        let r = driver_check(&tmp, &format!("check-{fault}"), &prefix);
        let code = if broken.is_empty() { 0 } else { 1 };
        assert_eq!(r.code(), Some(code), "{fault}: driver-check's exit:\n{}\n{}", r.stdout, r.stderr);
        for (clause, pass) in verdicts(&r.stdout) {
            assert_eq!(
                pass,
                clause != broken,
                "{fault}: clause `{clause}` {}:\n{}",
                if pass { "passed" } else { "failed" },
                r.stdout
            );
        }
        if fault == "no-life-lock" {
            assert!(r.stdout.contains("life lock: not held (no life segment "), "{}", r.stdout);
        } else {
            assert_life_lock_held(&r, fault);
        }
        driver.signal(nix::sys::signal::Signal::SIGTERM);
        driver.wait_or_kill(Duration::from_secs(10));
    }
}

/// A foreign process creates `<prefix>/state` first with iceoryx2's default QoS (2 publishers, 8 subscribers)
/// and holds it open.
const FOREIGN: &str = r#"
import sys, time, ctypes
import iceoryx2 as iox2
sys.path.insert(0, sys.argv[2])
import turret_driver as td
iox2.set_log_level(iox2.LogLevel.Fatal)
node = iox2.NodeBuilder.new().signal_handling_mode(iox2.SignalHandlingMode.Disabled).create(iox2.ServiceType.Ipc)
svc = node.service_builder(iox2.ServiceName.new(sys.argv[1] + "/state")).publish_subscribe(td.StateSample).create()
print("created", flush=True)
time.sleep(30)
"#;

#[test]
fn a_foreign_pre_created_service_is_refused_by_plant_emu_and_the_python_kit() {
    let tmp = TempDir::new("dc-foreign");
    let prefix = unique_prefix("dc-foreign");
    let mut cmd = Command::new("python3");
    cmd.arg("-c").arg(FOREIGN).arg(&prefix).arg(workspace_root().join("drivers/python"));
    let mut foreign = Proc::spawn("foreign", cmd, tmp.path());
    assert!(
        turret_tests::wait_for(Duration::from_secs(20), || foreign.stdout().contains("created")),
        "the foreign service was not created: {}",
        foreign.stderr()
    );
    let state = format!("{prefix}/state");
    let args = RtArgs::new(&tmp.subdir("plant"), &prefix);
    let mut plant = spawn_plant("plant-emu", &args);
    plant.expect_exit(Duration::from_secs(10), 2);
    let msg = plant.stderr();
    assert!(msg.contains(&format!("`{state}`")) && msg.contains("QoS max_publishers") && msg.contains("is 2"), "{msg}");

    let out = tmp.subdir("py");
    let r = run_to_end(
        "python-driver",
        python(&python_driver(), &["--out", out.to_str().unwrap(), "--service-prefix", &prefix]),
        tmp.path(),
        Duration::from_secs(30),
    );
    assert_eq!(r.code(), Some(2), "{}", r.stderr);
    assert!(r.stderr.contains(&format!("`{state}`")) && r.stderr.contains("QoS max_publishers"), "{}", r.stderr);
    foreign.signal(nix::sys::signal::Signal::SIGTERM);
    foreign.wait_or_kill(Duration::from_secs(5));
}

/// `turret run --lockstep --plant "python3 drivers/python/truth_plant.py"`: the independent Python truth plant
/// in plant-emu's place gives the trace of `turret sim --delay-samples 1` to 1e-9 rad.
#[test]
fn python_driver_in_lockstep_gives_the_simulators_trace() {
    let _rt = rt_lock();
    let tmp = TempDir::new("dc-lockstep");
    let prefix = unique_prefix("dc-lockstep");
    let cfg = tmp.write_config("cfg.toml", &format!("[rt]\nservice_prefix = \"{prefix}\"\n"));
    let dir = tmp.join("run");
    let plant = format!("python3 {}", python_driver().display());
    let mut cmd = Command::new(turret_bin());
    cmd.args(["run", "--lockstep", "--duration", "2", "--no-plots", "--plant", &plant, "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&dir);
    let run = run_to_end("turret-run-python", cmd, tmp.path(), Duration::from_secs(120));
    assert_eq!(run.code(), Some(0), "turret run --plant failed:\n{}\n{}", run.stdout, run.stderr);
    assert!(run.stderr.contains("plant side `python3"), "{}", run.stderr);
    let status = turret_tests::read_status(&dir, "plant");
    assert_eq!((status.mode.as_str(), status.exit.as_str()), ("lockstep", "completed"));

    let sim_dir = tmp.join("sim");
    let mut sim = Command::new(turret_bin());
    sim.args(["sim", "--config"]).arg(dir.join("config.toml"));
    sim.args(["--duration", "2", "--delay-samples", "1", "--law", "arc", "--no-plots", "--out"]).arg(&sim_dir);
    let s = run_to_end("sim", sim, tmp.path(), Duration::from_secs(120));
    assert_eq!(s.code(), Some(0), "{}", s.stderr);

    let a = turret_tests::read_trace(&dir);
    let b = turret_tests::read_trace(&sim_dir);
    assert_eq!(a.len(), 2000);
    assert_eq!(a.len(), b.len());
    let mut worst = 0.0f64;
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(x.t_s, y.t_s, "row {i}: model time differs");
        // theta_hat1, theta_hat2, e1, e2 (rad).
        let (xa, ya) = (
            [x.theta_hat_rad[0], x.theta_hat_rad[1], x.x[0], x.x[2]],
            [y.theta_hat_rad[0], y.theta_hat_rad[1], y.x[0], y.x[2]],
        );
        for (k, (p, q)) in xa.iter().zip(&ya).enumerate() {
            let d = (p - q).abs();
            worst = worst.max(d);
            assert!(d <= 1e-9, "row {i} (t = {} s), angle {k}: lock-step {p} vs sim {q} (|d| = {d:e} rad)", x.t_s);
        }
    }
    eprintln!("python lock-step vs sim: largest angle difference {worst:e} rad over {} rows", a.len());
}

/// The Python driver holds its life lock (docs/driver-contract.md, "The life lock"): killed with -9 while the
/// controller runs with a silence window of 1000 periods, its death is told by the lock (the kernel's release
/// at the start of the exit), the controller holds the safe command, and the segment is removed at the end.
#[test]
fn a_killed_python_driver_is_seen_dead_by_its_life_lock() {
    let _rt = rt_lock();
    let tmp = TempDir::new("py-kill9");
    let prefix = unique_prefix("py-kill9");
    let cfg = tmp.write_config(
        "cfg.toml",
        &format!(
            "[rt]\nservice_prefix = \"{prefix}\"\n[controller]\nwatchdog_periods = 1000\non_peer_loss = \"wait\"\n"
        ),
    );
    let cfg_s = cfg.to_str().unwrap().to_string();
    let mut driver = start_python(&tmp, "python-driver", &python_driver(), &["--config", &cfg_s], &prefix);
    let mut c_args = RtArgs::new(&tmp.subdir("controller"), &prefix);
    c_args.config = Some(cfg.clone());
    c_args.duration_s = Some(60.0);
    let mut controller = spawn_controller("controller", &c_args);
    wait_until("the driver serving the controller for 500 cycles", PATIENCE, || {
        normal_rows_since_last_safe(&trace_rows_so_far(&c_args.out)) >= 500
    });
    assert!(driver.is_running(), "the driver ended early:\n{}", driver.stderr());
    assert!(!driver.stderr().contains("no life lock"), "{}", driver.stderr());
    driver.kill9();
    wait_until("the controller's safe command after the driver's death", PATIENCE, || {
        trace_rows_so_far(&c_args.out).iter().any(|r| r.flags & flags::SAFE_COMMAND != 0)
    });
    assert!(controller.is_running(), "controller ended early:\n{}", controller.stderr());
    controller.signal(nix::sys::signal::Signal::SIGTERM);
    controller.expect_exit(Duration::from_secs(20), 0);

    let status = read_status(&c_args.out, "controller");
    // The one loss was the death, told by the driver's life lock, not by the 1000-period silence window.
    assert_eq!(status.counter("peer_losses"), 1, "{:?}", status.counters);
    assert_eq!(status.counter("peer_deaths"), 1, "{:?}", status.counters);
    assert_eq!(status.counter("peer_deaths_by_lock"), 1, "told by the driver's life lock: {:?}", status.counters);
    let rows = read_trace(&c_args.out);
    let stale = flag_runs(&rows, flags::STALE_INPUT).into_iter().max_by_key(|r| r.1).expect("an outage");
    let first_safe = (stale.0..stale.0 + stale.1).find(|&i| rows[i].flags & flags::SAFE_COMMAND != 0);
    let first_safe = first_safe.expect("the safe command after the driver's death");
    eprintln!("python driver kill: safe command {} cycle(s) after its last state", first_safe + 1 - stale.0);
    assert!(rows[first_safe..].iter().all(|r| r.flags & flags::SAFE_COMMAND != 0 && r.u_v == [0.0, 0.0]));
    let readable: String = prefix
        .chars()
        .take(64)
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' })
        .collect();
    let left: Vec<_> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(&format!("turret-life.{readable}.")))
        .collect();
    assert!(left.is_empty(), "the controller, last out, removes the life segment: {left:?}");
}

/// Contract version 2: the timing is a service attribute, so a pair cannot run two timings. plant-emu
/// (next-period) opens the services first; a controller configured for same-period timing is then refused
/// before its first cycle, exit 2, naming `turret.timing` and both values. (Should the controller win the race
/// and create the services, the plant is the one refused, with the same message.)
#[test]
fn a_controller_of_the_other_timing_is_refused_naming_the_attribute() {
    let _rt = rt_lock();
    let tmp = TempDir::new("dc-timing");
    let prefix = unique_prefix("dc-timing");
    let mut plant_args = RtArgs::new(&tmp.subdir("plant"), &prefix);
    plant_args.duration_s = Some(20.0);
    let mut plant = spawn_plant("plant-emu", &plant_args);
    let cfg = tmp.write_config("same.toml", "[rt]\ntiming = \"same-period\"\n");
    let mut ctrl_args = RtArgs::new(&tmp.subdir("controller"), &prefix);
    ctrl_args.config = Some(cfg);
    ctrl_args.extra = vec!["--connect-timeout-s".into(), "3".into()];
    std::thread::sleep(Duration::from_millis(500));
    let mut ctrl = spawn_controller("controller", &ctrl_args);
    let refused = |msg: &str| {
        msg.contains("attribute `turret.timing`") && msg.contains("same-period") && msg.contains("next-period")
    };
    let code = ctrl.wait_or_kill(Duration::from_secs(15)).code();
    let (who, msg) = if code == Some(2) {
        ("controller", ctrl.stderr())
    } else {
        plant.expect_exit(Duration::from_secs(10), 2);
        ("plant-emu", plant.stderr())
    };
    assert!(refused(&msg), "{who}: {msg}");
    assert!(msg.contains(&prefix), "{who} names the service: {msg}");
    plant.signal(nix::sys::signal::Signal::SIGTERM);
    plant.wait_or_kill(Duration::from_secs(10));
}
