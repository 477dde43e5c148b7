//! A real-time run through `turret run`, and lock-step against the offline simulator.

use std::process::Command;
use std::time::Duration;
use turret_config::Config;
use turret_tests::*;

/// Runs `turret sim` on `config` (a file) for `duration_s` with a one-sample delay, into `out`.
fn run_sim(tmp: &TempDir, config: &std::path::Path, duration_s: f64, law: &str, out: &std::path::Path) -> Finished {
    let mut cmd = Command::new(turret_bin());
    cmd.args(["sim", "--config"])
        .arg(config)
        .args(["--duration", &duration_s.to_string(), "--delay-samples", "1", "--law", law, "--no-plots", "--out"])
        .arg(out);
    run_to_end(&format!("sim-{law}"), cmd, tmp.path(), Duration::from_secs(120))
}

/// `turret sim` (ARC) on the configuration a run in `dir` wrote, to just past `t_s`: its row at model time `t_s`.
fn sim_row_at(tmp: &TempDir, dir: &std::path::Path, t_s: f64) -> turret_telemetry::TraceRow {
    let sim_dir = tmp.join("sim");
    let sim = run_sim(tmp, &dir.join("config.toml"), t_s + 0.01, "arc", &sim_dir);
    assert_eq!(sim.code(), Some(0), "turret sim failed:\n{}", sim.stderr);
    let sim_row = read_trace(&sim_dir)
        .into_iter()
        .min_by(|a, b| (a.t_s - t_s).abs().total_cmp(&(b.t_s - t_s).abs()))
        .expect("the simulator wrote rows");
    assert!((sim_row.t_s - t_s).abs() < 1e-9, "no simulator row at t = {t_s} s");
    sim_row
}

#[test]
fn realtime_run_via_turret_run() {
    let _rt = rt_lock();
    let tmp = TempDir::new("rt-run");
    let prefix = unique_prefix("rt-run");
    let cfg_path = tmp.write_config("cfg.toml", &format!("[rt]\nservice_prefix = \"{prefix}\"\n"));
    let dir = tmp.join("run");
    let duration_s = 3.0;

    let mut cmd = Command::new(turret_bin());
    cmd.args(["run", "--duration", "3", "--no-plots", "--config"]).arg(&cfg_path).arg("--out").arg(&dir);
    let run = run_to_end("turret-run", cmd, tmp.path(), Duration::from_secs(60));
    assert_eq!(
        run.code(),
        Some(0),
        "turret run failed ({}):\nstderr:\n{}\nstdout:\n{}",
        run.status,
        run.stderr,
        run.stdout
    );
    assert!(!run.stdout.trim().is_empty(), "turret run printed no report");

    // The effective configuration was written and is what the run used.
    let written = std::fs::read_to_string(dir.join("config.toml")).expect("config.toml");
    let config = Config::from_toml_str(&written).expect("config.toml is a valid configuration");
    assert_eq!(config.run.duration_s, duration_s);
    let expected_cycles = config.run.cycles(config.rt.period_ns);
    assert_eq!(expected_cycles, 3000);

    // One row per cycle, none missing.
    let rows = read_trace(&dir);
    assert_eq!(rows.len() as u64, expected_cycles, "one trace row per control cycle");
    assert_consecutive_cycles(&rows);
    for (i, r) in rows.iter().enumerate() {
        assert!(r.u_v.iter().chain(&r.x).all(|v| v.is_finite()), "row {i} not finite: {r:?}");
        assert!(r.wake_latency_ns.is_some(), "row {i}: wake latency empty in run mode");
        // A stale cycle computes and publishes nothing new (the plant holds the previous command).
        if r.flags & flags::STALE_INPUT == 0 {
            assert!(r.compute_ns.is_some() && r.response_ns.is_some(), "row {i}: timing columns empty: {r:?}");
        }
    }

    // The summary's counts are the trace's.
    let summary = read_summary(&dir);
    let status = read_status(&dir, "controller");
    assert_eq!(summary.cycles, rows.len() as u64, "summary.cycles vs trace rows");
    assert_eq!(status.cycles, rows.len() as u64, "controller-status cycles vs trace rows");
    let misses = count_flag(&rows, flags::DEADLINE_MISS) as u64;
    assert_eq!(summary.deadline_misses, misses, "summary.deadline_misses vs DEADLINE_MISS rows");
    assert_eq!(status.counter("deadline_misses"), misses, "controller-status deadline_misses vs trace");
    assert_eq!(summary.stale_inputs, count_flag(&rows, flags::STALE_INPUT) as u64, "summary.stale_inputs vs trace");
    assert_eq!(summary.rejected_states, count_flag(&rows, flags::REJECTED_STATE) as u64);
    assert_eq!(summary.safe_commands, count_flag(&rows, flags::SAFE_COMMAND) as u64);
    assert_eq!(summary.alpha_clamps, count_flag(&rows, flags::ALPHA_CLAMPED) as u64);
    assert_eq!(summary.lost_records, 0, "no trace record may be lost");
    assert_eq!(status.exit, "completed");
    assert_eq!(read_status(&dir, "plant").exit, "completed");
    // Nothing ended it early: no end cause, no divergence counted on either side.
    assert_eq!(summary.ended_by, None, "a run that ran to its end names no end cause");
    assert_eq!((status.counter("plant_divergences"), read_status(&dir, "plant").counter("divergences")), (0, 0));
    for metric in ["wake_latency", "compute_time", "response_time", "state_age", "round_trip", "plant_wake_latency"] {
        let m = summary.metrics.get(metric).unwrap_or_else(|| panic!("summary.metrics has no `{metric}`"));
        assert!(m.count > 0, "metric {metric} recorded nothing");
        assert!(dir.join(format!("{metric}.hlog")).is_file(), "{metric}.hlog missing");
    }

    // alpha-hat within its bound, in the trace and in the summary.
    let bound = config.controller.alpha_hat_max;
    let (amin, amax) =
        rows.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| (lo.min(r.alpha_hat), hi.max(r.alpha_hat)));
    assert!(amin >= 0.0 && amax <= bound, "alpha-hat left [0, {bound}]: [{amin}, {amax}]");
    assert!(summary.alpha_hat.within_bound);
    // serde_json's default float parser may be one ulp off the shortest round-trip text.
    assert!(
        (summary.alpha_hat.max - amax).abs() <= 1e-12 * amax.abs(),
        "summary alpha max {} vs trace {amax}",
        summary.alpha_hat.max
    );

    // Tracking converges. Starting from e(0) = 5 rad on both axes, the sampled ARC drives s_i = e_i + e_i' to
    // a boundary layer within ~0.1 s (lambda_cap = 250/s), then e_i decays like exp(-t): ~5 e^-3 = 0.25 rad
    // at 3 s. A gross check independent of the simulator: |e(3 s)| < 20 % of the start and shrinking.
    let e = |r: &turret_telemetry::TraceRow| [r.x[0].abs(), r.x[2].abs()];
    let (first, mid, last) = (e(&rows[0]), e(&rows[rows.len() / 2]), e(&rows[rows.len() - 1]));
    for axis in 0..2 {
        assert!(first[axis] > 4.0, "axis {axis}: the run did not start from the 5 rad error: {first:?}");
        assert!(last[axis] < 1.0, "axis {axis}: |e| = {} after 3 s (start {})", last[axis], first[axis]);
        assert!(
            last[axis] < mid[axis] && mid[axis] < first[axis],
            "axis {axis}: |e| not decreasing: {first:?} {mid:?} {last:?}"
        );
    }

    // Deadline misses are the VM's (hypervisor stalls, builds beside us: 0 to 5 % seen), so they are printed, not
    // bounded (tests never assert timings); what they cost the loop is bounded just below.

    // Tracking like the simulator's: `turret sim --delay-samples 1` models the same one-sample delay. The real
    // run differs only where a command came late (held one more period) or a state was stale; each such
    // period perturbs e by at most ~T |e'| (~1e-3 rad near the start, falling as exp(-t)), and the loop
    // corrects it. The plant's model time runs on while the controller skips releases (a VM stall), so the
    // last row is compared with the simulator's row of the same model time, not of the same cycle. With misses
    // of a few percent, the final errors agree to 0.02 rad + 5 %.
    let t_last = rows[rows.len() - 1].t_s;
    let sim_last = e(&sim_row_at(&tmp, &dir, t_last));
    eprintln!(
        "rt run: {misses} deadline misses in {expected_cycles} cycles, last state at t = {t_last} s; final |e| \
         {last:?} (simulator {sim_last:?})"
    );
    for axis in 0..2 {
        let tol = 0.02 + 0.05 * sim_last[axis];
        assert!(
            (last[axis] - sim_last[axis]).abs() <= tol,
            "axis {axis}: real-time |e| = {} vs simulator {} at t = {t_last} s (tolerance {tol}, {misses} misses)",
            last[axis],
            sim_last[axis]
        );
    }
}

/// A clocked run under same-period timing: the controller answers state k on arrival and the plant applies the
/// command within the period of its state. The run completes without faults, says its timing and deadline in
/// the summary, flags exactly the commands published at or after the deadline, measures the round trip at the
/// plant (state sampled -> command received), and tracks as the simulator with the same-period delay does.
#[test]
fn same_period_realtime_run() {
    let _rt = rt_lock();
    let tmp = TempDir::new("rt-same-period");
    let prefix = unique_prefix("rt-same-period");
    let cfg = tmp.write_config("cfg.toml", &format!("[rt]\nservice_prefix = \"{prefix}\"\ntiming = \"same-period\"\n"));
    let dir = tmp.join("run");
    let mut cmd = Command::new(turret_bin());
    cmd.args(["run", "--duration", "2", "--no-plots", "--config"]).arg(&cfg).arg("--out").arg(&dir);
    let run = run_to_end("turret-run-same-period", cmd, tmp.path(), Duration::from_secs(60));
    assert_eq!(run.code(), Some(0), "turret run (same-period) failed:\n{}\n{}", run.stderr, run.stdout);

    let summary = read_summary(&dir);
    assert_eq!((summary.timing.as_str(), summary.deadline_after_ns), ("same-period", 500_000));
    assert_eq!(summary.ended_by, None);
    // A VM stall may skip a release (an overrun, counted): anything else would be the timing's fault.
    let faults: Vec<_> = summary.faults.iter().filter(|f| f.kind != "overrun").collect();
    assert!(faults.is_empty(), "a same-period run reports no faults but the VM's overruns: {faults:?}");
    let rows = read_trace(&dir);
    assert_eq!(rows.len(), 2000);
    assert_consecutive_cycles(&rows);
    for (i, r) in rows.iter().enumerate() {
        let late = r.response_ns.is_some_and(|ns| ns >= 500_000);
        assert_eq!(late, r.flags & flags::DEADLINE_MISS != 0, "row {i}: deadline flag vs response: {r:?}");
    }
    let report = std::fs::read_to_string(dir.join("report.txt")).unwrap_or_default();
    assert!(report.contains("same-period timing: command published before t_k + 500"), "{report}");
    // The plant measured its round trips (every on-time command's), and handed them to the controller's trace.
    assert!(
        summary.metrics.get("round_trip").is_some_and(|m| m.count > 1000),
        "{:?}",
        summary.metrics.get("round_trip")
    );
    assert!(dir.join("round_trip.hlog").is_file(), "the plant writes round_trip.hlog");

    // Tracking as the simulator's same-period model (the clocked delay is the real one, not 1 % of T: a few
    // microseconds to a few hundred after a VM stall), compared at the last row's model time.
    let t_last = rows[rows.len() - 1].t_s;
    let e = |r: &turret_telemetry::TraceRow| [r.x[0].abs(), r.x[2].abs()];
    let (last, sim_last) = (e(&rows[rows.len() - 1]), e(&sim_row_at(&tmp, &dir, t_last)));
    for axis in 0..2 {
        let tol = 0.02 + 0.05 * sim_last[axis];
        assert!(
            (last[axis] - sim_last[axis]).abs() <= tol,
            "axis {axis}: same-period |e| = {} vs simulator {} at t = {t_last} s",
            last[axis],
            sim_last[axis]
        );
    }
}

/// Lock-step (`turret run --lockstep`) and the simulator with the one-sample delay give the same trace.csv,
/// byte for byte, for the sampled ARC and the LQR baseline, for ARC on a truth plant heavier in the turret
/// and lighter in the barrel than the controller's nominal model (`[truth]`), for the saturation-aware law, and
/// under same-period timing.
#[test]
fn lockstep_equals_simulator() {
    let _rt = rt_lock();
    let tmp = TempDir::new("lockstep");
    let mut traces = Vec::new();
    for (case, law, extra) in [
        ("arc", "arc", ""),
        ("lqr", "lqr", ""),
        ("arc-truth", "arc", "[truth]\nm1_kg = 6760.0\nm2_kg = 1670.52\n"),
        // The saturation-aware law with real limits: its generator, estimates and delay predictor are state
        // the lock-step controller must carry exactly as the simulator's.
        ("arc-sat", "arc-sat", "[controller]\nsaturate = true\num_max_v = 6000.0\nuc_max_v = 4.0e5\n"),
        // Same-period timing (lines of the [rt] table): both integrate each period in two pieces around the
        // modelled switch, and the cap the shorter delay makes stable (lambda_cap T = 1.5).
        ("arc-same-period", "arc", "timing = \"same-period\"\n[controller]\nlambda_cap_per_s = 1500.0\n"),
    ] {
        let prefix = unique_prefix(&format!("lockstep-{case}"));
        let cfg_path =
            tmp.write_config(&format!("{case}.toml"), &format!("[rt]\nservice_prefix = \"{prefix}\"\n{extra}"));
        let dir = tmp.join(format!("lockstep-{case}"));
        let mut cmd = Command::new(turret_bin());
        cmd.args(["run", "--lockstep", "--duration", "0.5", "--no-plots", "--law", law, "--config"])
            .arg(&cfg_path)
            .arg("--out")
            .arg(&dir);
        let run = run_to_end(&format!("turret-lockstep-{law}"), cmd, tmp.path(), Duration::from_secs(60));
        assert_eq!(run.code(), Some(0), "turret run --lockstep ({law}) failed:\n{}", run.stderr);

        let sim_dir = tmp.join(format!("sim-{case}"));
        let sim = run_sim(&tmp, &dir.join("config.toml"), 0.5, law, &sim_dir);
        assert_eq!(sim.code(), Some(0), "turret sim ({law}) failed:\n{}", sim.stderr);

        let a = read_trace_text(&dir);
        let b = read_trace_text(&sim_dir);
        traces.push(a.clone());
        let rows = a.lines().count() - 1;
        assert_eq!(rows, 500, "{law}: lock-step trace has {rows} rows, expected 500");
        if a != b {
            let first_diff = a.lines().zip(b.lines()).position(|(x, y)| x != y);
            match first_diff {
                Some(i) => panic!(
                    "{law}: lock-step and sim traces differ first at line {}:\n  lockstep: {}\n  sim:      {}",
                    i + 1,
                    a.lines().nth(i).unwrap_or(""),
                    b.lines().nth(i).unwrap_or("")
                ),
                None => panic!("{law}: traces differ in length: {} vs {} lines", a.lines().count(), b.lines().count()),
            }
        }
    }
    assert_ne!(traces[2], traces[0], "the [truth] masses made no difference to the closed loop");
}

/// `[scenario.timing]` and `[scenario.sensor]` in lock-step: plant-emu and the controller draw the same seeded
/// faults as `turret sim` (dropped states, late commands, stall bursts longer than both watchdog windows) and
/// plant-emu's sensors quantise and add noise, so the lock-step trace equals the simulator's byte for byte; the
/// trace's flagged rows are exactly the drawn events, and the run replays identically.
#[test]
fn lockstep_honours_timing_faults_and_sensor_realism_as_the_simulator() {
    let _rt = rt_lock();
    let tmp = TempDir::new("lockstep-faults");
    let prefix = unique_prefix("lockstep-faults");
    let faults = "[scenario.timing]\nseed = 11\ndrop_state_prob = 0.03\nlate_command_prob = 0.03\nstall_prob = 0.005\n\
                  stall_periods = [3, 12]\n[scenario.sensor]\nseed = 5\nangle_quantum_rad = 1e-5\n\
                  angle_noise_rad = 2e-5\nrate_noise_rad_s = 1e-3\n[controller]\nwatchdog_periods = 5\n\
                  [plant]\nwatchdog_periods = 5\n";
    let cfg = tmp.write_config("faults.toml", &format!("[rt]\nservice_prefix = \"{prefix}\"\n{faults}"));
    let dir = tmp.join("lockstep");
    let mut cmd = Command::new(turret_bin());
    cmd.args(["run", "--lockstep", "--duration", "2", "--no-plots", "--config"]).arg(&cfg).arg("--out").arg(&dir);
    let run = run_to_end("turret-lockstep-faults", cmd, tmp.path(), Duration::from_secs(60));
    assert_eq!(run.code(), Some(0), "{}", run.stderr);
    let sim_dir = tmp.join("sim");
    let sim = run_sim(&tmp, &dir.join("config.toml"), 2.0, "arc", &sim_dir);
    assert_eq!(sim.code(), Some(0), "{}", sim.stderr);
    let (a, b) = (read_trace_text(&dir), read_trace_text(&sim_dir));
    if let Some(i) = a.lines().zip(b.lines()).position(|(x, y)| x != y) {
        panic!(
            "lock-step and sim differ first at line {}:\n  {}\n  {}",
            i + 1,
            a.lines().nth(i).unwrap(),
            b.lines().nth(i).unwrap()
        );
    }
    assert_eq!(a.lines().count(), b.lines().count());

    // The flagged rows are the drawn events, cycle by cycle.
    let config = Config::from_toml_str(&std::fs::read_to_string(dir.join("config.toml")).unwrap()).unwrap();
    let mut draws = turret_config::TimingFaults::new(&config.scenario.timing);
    let rows = read_trace(&dir);
    let (mut drops, mut lates, mut stalls) = (0, 0, 0);
    for r in &rows {
        let f = draws.next_cycle();
        let flagged = |bit| r.flags & bit != 0;
        assert_eq!(flagged(turret_telemetry::flags::STALE_INPUT), f.drop_state, "cycle {}: {f:?} {r:?}", r.cycle);
        assert_eq!(flagged(turret_telemetry::flags::DEADLINE_MISS), f.late_command, "cycle {}: {f:?}", r.cycle);
        assert_eq!(flagged(turret_telemetry::flags::OVERRUN_SKIPPED), f.stall, "cycle {}: {f:?}", r.cycle);
        drops += usize::from(f.drop_state);
        lates += usize::from(f.late_command);
        stalls += usize::from(f.stall);
    }
    assert!(drops > 20 && lates > 20 && stalls > 10, "drops {drops}, lates {lates}, stalls {stalls}");
    assert!(count_flag(&rows, turret_telemetry::flags::SAFE_COMMAND) > 0, "a stall burst outlasted the window");
    assert_replays_identically(&dir, 2000);
}
