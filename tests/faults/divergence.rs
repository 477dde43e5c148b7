//! A plant that diverges ends the run in the safe state (docs/faults.md "A plant that diverges"): plant-emu
//! publishes its last finite state flagged DIVERGED with its safe command applied, the controller answers with
//! its safe command and END_OF_RUN and ends by itself, both exit 4, and summary.json and `turret report` name
//! the divergence as the cause; `turret replay` reproduces the run, lock-step still equals `turret sim`.
//!
//! The divergence is provoked by the configuration alone: a torque disturbance on the barrel
//! (`scenario.uncertainty.d2_nm`) that the validation allows (it is finite) but that grows past what any
//! command holds (1e12 N m sin(0.1 t)); once the barrel spins, th1'' and th2'' grow with the rates squared and
//! the integration overflows within some 0.2 s.

use ipc_types::state_flags;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;
use turret_telemetry::inputs::{input, read_run_inputs, verdict};
use turret_tests::*;

/// The exit code of both processes after the divergence's safe stop (turret_telemetry::DIVERGED_EXIT_CODE).
const DIVERGED: i32 = 4;

/// The ramped barrel disturbance that diverges the plant (see the module's comment); 5 s is never reached.
fn diverging_config(tmp: &TempDir, name: &str, prefix: &str) -> PathBuf {
    tmp.write_config(
        name,
        &format!(
            "[rt]\nservice_prefix = \"{prefix}\"\n[run]\nduration_s = 5.0\n[plant]\nsafe_command = \"zero\"\n\
             [scenario.uncertainty.d2_nm]\nenabled = true\namplitude = 1e12\nfreq_rad_s = 0.1\nphase_rad = 0.0\n"
        ),
    )
}

/// One state line of ipc-monitor's log: seq, flags, applied voltages, step, t_s, th1, th2, th1', th2'.
#[derive(Debug, Clone, Copy, PartialEq)]
struct StateSeen {
    seq: u64,
    flags: u32,
    u: [f64; 2],
    step: u64,
    values: [f64; 5],
}

fn states_seen(log: &Path) -> Vec<StateSeen> {
    let text = std::fs::read_to_string(log).unwrap_or_else(|e| panic!("{}: {e}", log.display()));
    text.lines()
        .filter(|l| l.starts_with("state,"))
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            assert_eq!(c.len(), 11, "not a state line of ipc-monitor: {l}");
            let f = |i: usize| -> f64 { c[i].parse().unwrap_or_else(|e| panic!("{l}: field {i}: {e}")) };
            StateSeen {
                seq: c[1].parse().unwrap(),
                flags: c[2].parse().unwrap(),
                u: [f(3), f(4)],
                step: c[5].parse().unwrap(),
                values: [f(6), f(7), f(8), f(9), f(10)],
            }
        })
        .collect()
}

fn fault<'a>(s: &'a turret_telemetry::ProcessStatus, kind: &str) -> Option<&'a turret_telemetry::FaultEvent> {
    s.faults.iter().find(|f| f.kind == kind)
}

#[test]
fn a_diverging_plant_ends_both_processes_in_the_safe_state_and_the_report_names_it() {
    let _rt = rt_lock();
    let tmp = TempDir::new("divergence");
    let prefix = unique_prefix("divergence");
    let cfg = diverging_config(&tmp, "cfg.toml", &prefix);
    let dir = tmp.subdir("run");
    // As turret run leaves it, so that `turret report` reads the run's configuration.
    std::fs::copy(&cfg, dir.join("config.toml")).unwrap();
    let mut args = RtArgs::new(&dir, &prefix);
    args.config = Some(cfg.clone());

    let monitor_log = tmp.join("monitor.csv");
    let stop_file = tmp.join("monitor.stop");
    let mut mcmd = Command::new(bin("ipc-monitor"));
    mcmd.args(["--service-prefix", &prefix, "--duration-s", "60", "--out"])
        .arg(&monitor_log)
        .arg("--stop-file")
        .arg(&stop_file);
    let mut plant = spawn_plant("plant-emu", &args);
    let mut monitor = Proc::spawn("ipc-monitor", mcmd, tmp.path());
    wait_until("ipc-monitor watching the services", PATIENCE, || monitor.stderr().contains("watching"));
    let mut controller = spawn_controller("controller", &args);

    // Both end by themselves with the divergence's code: nobody is killed.
    controller.expect_exit(PATIENCE, DIVERGED);
    plant.expect_exit(PATIENCE, DIVERGED);
    std::fs::write(&stop_file, "").unwrap();
    monitor.expect_exit(PATIENCE, 0);

    // The plant: the divergence at its last finite step, named, answered (no unanswered fault).
    let ps = read_status(&dir, "plant");
    assert_eq!(ps.exit, "plant diverged", "{ps:?}");
    assert_eq!(ps.counter("divergences"), 1, "{ps:?}");
    let d = fault(&ps, "divergence").unwrap_or_else(|| panic!("no divergence fault: {:?}", ps.faults)).clone();
    let quantity = d.detail.split(' ').next().unwrap().to_string();
    assert!(["th1", "th1_dot", "th2", "th2_dot"].contains(&quantity.as_str()), "{}", d.detail);
    assert!(fault(&ps, "divergence_unanswered").is_none(), "the controller did not answer: {:?}", ps.faults);
    let step = d.cycle;
    assert!(step > 50, "diverged at step {step}: the disturbance ramps for some 0.1 s first");

    // The controller: told, counted, the fault typed, ended by itself.
    let cs = read_status(&dir, "controller");
    assert_eq!(cs.exit, "plant diverged", "{cs:?}");
    assert_eq!(cs.counter("plant_divergences"), 1, "{cs:?}");
    let told = fault(&cs, "plant_diverged").unwrap_or_else(|| panic!("no plant_diverged fault: {:?}", cs.faults));
    assert!(told.detail.contains(&format!("after step {step}")), "{}", told.detail);
    assert!(controller.stderr().contains("the plant diverged"), "{}", controller.stderr());

    // What crossed the wire: never a non-finite state; the DIVERGED state is the last finite one again (the
    // plant's step frozen there, the same values), with the safe command applied; the controller's answer
    // and END_OF_RUN.
    let states = states_seen(&monitor_log);
    for s in &states {
        assert!(s.values.iter().chain(&s.u).all(|v| v.is_finite()), "a non-finite state was published: {s:?}");
    }
    let flagged: Vec<&StateSeen> = states.iter().filter(|s| s.flags & state_flags::DIVERGED != 0).collect();
    assert!(!flagged.is_empty(), "the monitor saw no DIVERGED state among {} states", states.len());
    for s in &flagged {
        assert_eq!(s.step, step, "a DIVERGED state not at the last finite step: {s:?}");
        assert_eq!(s.u, [0.0; 2], "the DIVERGED state does not apply the safe command (zero): {s:?}");
        assert!(s.flags & state_flags::SAFE_APPLIED != 0, "{s:?}");
        assert_eq!(s.values, flagged[0].values, "the DIVERGED states differ");
    }
    let first = flagged[0];
    assert!(!states.iter().any(|s| s.seq > first.seq && s.flags & state_flags::DIVERGED == 0), "a state after it");
    if let Some(before) = states.iter().rev().find(|s| s.seq < first.seq && s.step == step) {
        assert_eq!(before.values, first.values, "the DIVERGED state is not the last finite one: {before:?}");
    }
    let seen = read_monitor(&monitor_log);
    assert!(
        seen.iter().any(|c| !c.state && c.flags & ipc_types::command_flags::END_OF_RUN != 0 && c.u == [0.0; 2]),
        "no END_OF_RUN with the safe command on the wire"
    );

    // The trace ends with the cycle that answered the DIVERGED state: the safe command at its model time.
    let rows = read_trace(&dir);
    assert_consecutive_cycles(&rows);
    assert_eq!(rows.len() as u64, cs.cycles);
    let last = rows.last().unwrap();
    assert_eq!((last.u_v, last.flags & flags::SAFE_COMMAND), ([0.0; 2], flags::SAFE_COMMAND), "{last:?}");
    assert_eq!(last.t_s, d.t_s, "the answered state's model time is the plant's last finite one");
    assert!(rows.iter().all(|r| r.u_v.iter().chain(&r.x).all(|v| v.is_finite())), "non-finite trace values");

    // inputs.bin: that cycle took the DIVERGED state (the same measurement as the last finite state the
    // controller saw), with its verdict.
    let (inputs, _) = read_run_inputs(&dir.join("inputs.bin")).unwrap_or_else(|e| panic!("inputs.bin: {e}"));
    let records = &inputs.cycles;
    let last_record = records.last().unwrap();
    assert_eq!(last_record.input & input::KIND_MASK, input::DIVERGED_STATE, "{last_record:?}");
    assert_eq!(last_record.verdict, verdict::PLANT_DIVERGED, "{last_record:?}");
    // The last state the controller admitted before it, if it was the one at the same model time.
    if let Some(prev) = records.iter().rev().skip(1).find(|r| r.input & input::KIND_MASK == input::STATE)
        && prev.measurement[0] == last_record.measurement[0]
    {
        assert_eq!(prev.measurement, last_record.measurement, "the DIVERGED state is not the last finite one");
    }
    assert_replays_identically(&dir, cs.cycles);

    // summary.json and the report name the divergence as the cause.
    let mut rcmd = Command::new(turret_bin());
    rcmd.args(["report", "--no-plots"]).arg(&dir);
    let report = run_to_end("turret-report", rcmd, tmp.path(), Duration::from_secs(60));
    assert_eq!(report.code(), Some(0), "{}\n{}", report.stdout, report.stderr);
    let summary = read_summary(&dir);
    let ended = summary.ended_by.clone().unwrap_or_else(|| panic!("no ended_by in summary.json: {summary:?}"));
    assert_eq!((ended.kind.as_str(), ended.cycle, ended.t_s), ("divergence", step, d.t_s), "{ended:?}");
    assert_eq!(ended.quantity.as_deref(), Some(quantity.as_str()), "{ended:?}");
    assert!(report.stdout.contains("ended by: divergence at t = "), "{}", report.stdout);
    assert!(report.stdout.contains("verdict: ENDED EARLY by divergence at t="), "{}", report.stdout);
    eprintln!("diverged after step {step} ({quantity}); {} cycles; {} DIVERGED states seen", cs.cycles, flagged.len());
}

/// `turret run` lets the controller end by itself after plant-emu's exit 4 (no intervention), and says why
/// the run did not complete.
#[test]
fn turret_run_lets_the_controller_end_by_itself_and_names_the_divergence() {
    let _rt = rt_lock();
    let tmp = TempDir::new("divergence-run");
    let prefix = unique_prefix("divergence-run");
    let cfg = diverging_config(&tmp, "cfg.toml", &prefix);
    let dir = tmp.join("run");
    let mut cmd = Command::new(turret_bin());
    cmd.args(["run", "--no-plots", "--config"]).arg(&cfg).arg("--out").arg(&dir);
    let run = run_to_end("turret-run", cmd, tmp.path(), Duration::from_secs(120));
    assert_eq!(run.code(), Some(1), "{}\n{}", run.stdout, run.stderr);
    assert!(run.stderr.contains("did not complete: the plant diverged at t = "), "{}", run.stderr);
    for intervention in ["stopping the controller", "had to be stopped", "killing"] {
        assert!(!run.stderr.contains(intervention), "turret run intervened ({intervention}):\n{}", run.stderr);
    }
    assert!(!run.stderr.contains("exit 4"), "exit 4 reported as a failure:\n{}", run.stderr);
    for p in ["controller", "plant"] {
        assert_eq!(read_status(&dir, p).exit, "plant diverged", "{p}");
    }
    let summary = read_summary(&dir);
    let ended = summary.ended_by.unwrap_or_else(|| panic!("no ended_by: {}", run.stdout));
    assert_eq!(ended.kind, "divergence");
    assert!(summary.faults.iter().any(|f| f.kind == "divergence"), "{:?}", summary.faults);
    assert!(run.stdout.contains("ended by: divergence"), "{}", run.stdout);
}

/// A plant that diverges in its very first period (a disturbance of 1e300 N m): lock-step's trace equals the
/// simulator's byte for byte, the answer to the DIVERGED state included, also when cycles drawn as dropped
/// (`[scenario.timing]`, seed 3: cycles 1 to 3) come between the divergence and that answer; both summaries end
/// by it, and the run replays.
#[test]
fn lockstep_equals_the_simulator_through_a_plant_divergence() {
    let _rt = rt_lock();
    let tmp = TempDir::new("divergence-lockstep");
    for (case, timing, rows) in
        [("plain", "", 2), ("dropped", "[scenario.timing]\nseed = 3\ndrop_state_prob = 0.5\n", 5)]
    {
        let prefix = unique_prefix(&format!("divergence-lockstep-{case}"));
        let cfg = tmp.write_config(
            &format!("{case}.toml"),
            &format!(
                "[rt]\nservice_prefix = \"{prefix}\"\n[run]\nduration_s = 0.5\n{timing}\
                 [scenario.uncertainty.d2_nm]\nenabled = true\namplitude = 1e300\nfreq_rad_s = 1.0\n\
                 phase_rad = 1.5707963267948966\n"
            ),
        );
        let dir = tmp.join(format!("lockstep-{case}"));
        let mut cmd = Command::new(turret_bin());
        cmd.args(["run", "--lockstep", "--no-plots", "--config"]).arg(&cfg).arg("--out").arg(&dir);
        let run = run_to_end("turret-lockstep", cmd, tmp.path(), Duration::from_secs(60));
        assert_eq!(run.code(), Some(1), "{case}: {}\n{}", run.stdout, run.stderr);
        assert!(run.stderr.contains("the plant diverged"), "{case}: {}", run.stderr);

        let sim_dir = tmp.join(format!("sim-{case}"));
        let mut cmd = Command::new(turret_bin());
        cmd.args(["sim", "--delay-samples", "1", "--no-plots", "--config"]).arg(&cfg).arg("--out").arg(&sim_dir);
        let sim = run_to_end("turret-sim", cmd, tmp.path(), Duration::from_secs(60));
        assert_eq!(sim.code(), Some(1), "{case}: {}\n{}", sim.stdout, sim.stderr);

        let (a, b) = (read_trace_text(&dir), read_trace_text(&sim_dir));
        assert_eq!(a, b, "{case}: lock-step and sim traces differ through the divergence");
        let trace = read_trace(&dir);
        assert_eq!(trace.len(), rows, "{case}: row 0, the dropped cycles, then the answer to the DIVERGED state");
        let last = trace.last().unwrap();
        assert_eq!((last.u_v, last.flags), ([0.0; 2], flags::SAFE_COMMAND), "{case}");
        assert!(trace[1..rows - 1].iter().all(|r| r.flags == flags::STALE_INPUT), "{case}: {trace:?}");
        for d in [&dir, &sim_dir] {
            let ended = read_summary(d).ended_by.unwrap_or_else(|| panic!("{}: no ended_by", d.display()));
            assert_eq!(ended.kind, "divergence", "{}", d.display());
        }
        assert_replays_identically(&dir, rows as u64);
    }
}

/// The example Python driver (drivers/python/truth_plant.py) in plant-emu's place follows the same rule of
/// the contract: clocked, its divergence ends both sides in the safe state, named in summary.json.
#[test]
fn the_python_driver_s_divergence_ends_the_run_the_same_way() {
    let _rt = rt_lock();
    let tmp = TempDir::new("divergence-python");
    let prefix = unique_prefix("divergence-python");
    let cfg = diverging_config(&tmp, "cfg.toml", &prefix);
    let dir = tmp.join("run");
    let plant = format!("python3 {}", workspace_root().join("drivers/python/truth_plant.py").display());
    let mut cmd = Command::new(turret_bin());
    cmd.args(["run", "--no-plots", "--plant", &plant, "--config"]).arg(&cfg).arg("--out").arg(&dir);
    cmd.env("TURRET_BIN", turret_bin());
    let run = run_to_end("turret-run-python", cmd, tmp.path(), Duration::from_secs(120));
    assert_eq!(run.code(), Some(1), "{}\n{}", run.stdout, run.stderr);
    assert!(run.stderr.contains("did not complete: the plant diverged at t = "), "{}", run.stderr);
    assert!(!run.stderr.contains("had to be stopped"), "{}", run.stderr);
    for p in ["controller", "plant"] {
        assert_eq!(read_status(&dir, p).exit, "plant diverged", "{p}");
    }
    assert_eq!(read_status(&dir, "controller").counter("plant_divergences"), 1);
    let ended = read_summary(&dir).ended_by.unwrap_or_else(|| panic!("no ended_by: {}", run.stdout));
    assert!(ended.quantity.is_some_and(|q| q.starts_with("th")), "the Python driver names the quantity too");
    let last = read_trace(&dir).pop().unwrap();
    assert_eq!((last.u_v, last.flags & flags::SAFE_COMMAND), ([0.0; 2], flags::SAFE_COMMAND));
}

/// The Python driver's RK4 step ends as a divergence, never as an exception, when a stage overflows: Python's
/// math.sin raises on an infinite angle where the Rust plant's sin gives NaN (seen once in CI: the driver
/// died with "math domain error" before it could report the divergence, and the run ended as a crash).
#[test]
fn the_python_driver_s_step_reports_an_overflow_as_a_divergence() {
    let script = r#"
import truth_plant as tp
cfg = tp.load_config(None)
for z, quantity in (([0.0, 0.0, 1.0, 1e160], 3), ([0.0, 0.0, 1e308, 1e308], 2), ([0.0, 1e200, 1.0, 1e200], 1)):
    p = tp.TruthPlant(cfg)
    p.z = list(z)
    assert p.step([0.0, 0.0]) is False, z
    assert p.z == z and p.nonfinite == quantity, (z, p.z, p.nonfinite)
print("ok")
"#;
    let out = Command::new("python3")
        .arg("-c")
        .arg(script)
        .env("PYTHONPATH", workspace_root().join("drivers/python"))
        .env("TURRET_BIN", turret_bin())
        .output()
        .expect("python3 runs");
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success() && stdout.trim() == "ok", "{stdout}\n{stderr}");
}
