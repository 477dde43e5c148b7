//! A run as MCAP (`turret export`, `turret run --mcap`) read back by an independent reader (PyPI's
//! `mcap`, tests/python/read_mcap.py), and the live Zenoh bridge: values received on loopback equal the
//! trace, SIGKILL of the bridge leaves the run undisturbed, `turret watch` shows the cycles advancing in a pty.

use std::net::TcpListener;
use std::path::Path;
use std::process::Command;
use std::time::Duration;
use turret_config::Config;
use turret_telemetry::TraceRow;
use turret_tests::*;

fn turret_run(cfg: &Path, out: &Path, duration_s: u32, extra: &[&str]) -> Command {
    let mut cmd = Command::new(turret_bin());
    cmd.args(["run", "--no-plots", "--duration", &duration_s.to_string(), "--config"])
        .arg(cfg)
        .arg("--out")
        .arg(out)
        .args(extra);
    cmd
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").expect("bind a loopback port").local_addr().unwrap().port()
}

fn bridge(run: &Path, endpoint: &str, extra: &[&str]) -> Command {
    let mut cmd = Command::new(turret_bin());
    cmd.args(["bridge", "--run"]).arg(run).args(["--listen", endpoint]).args(extra);
    cmd
}

/// tests/python/read_mcap.py on FILE against RUN's trace.
fn read_back(file: &Path, run: &Path, period_ns: u64) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/read_mcap.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg(file)
        .arg(run.join("trace.csv"))
        .arg(period_ns.to_string())
        .output()
        .expect("python3 (with PyPI's mcap; .ci/run installs it)");
    assert!(out.status.success(), "read_mcap.py failed:\n{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("read_mcap.py prints JSON")
}

fn assert_equals_trace(file: &Path, run: &Path, rows: usize, period_ns: u64) {
    let got = read_back(file, run, period_ns);
    for topic in ["/loop", "/timing", "/plant"] {
        assert_eq!(got["counts"][topic], rows, "{}: {topic} message count != cycles: {got}", file.display());
    }
    assert_eq!(got["counts"]["/status"], 1, "{got}");
    assert_eq!(got["mismatches"], 0, "{}: values differ from trace.csv: {got}", file.display());
    assert_eq!(got["off_grid"], 0, "log times not on the grid: {got}");
    assert_eq!(got["compression"], serde_json::json!(["zstd"]), "{got}");
    assert_eq!(got["encodings"]["/loop"], serde_json::json!(["turret.Loop", "jsonschema", "json"]), "{got}");
    assert_eq!(got["metadata"], serde_json::json!(["config", "run"]), "{got}");
    assert_eq!(got["config_toml_has_rt"], true, "{got}");
}

#[test]
fn export_and_live_recording_equal_the_trace_and_bad_files_are_named() {
    let _rt = rt_lock();
    let tmp = TempDir::new("telemetry-export");
    let cfg = tmp.write_run_config("telemetry-export");
    let dir = tmp.join("run");
    let live = tmp.join("live.mcap");
    std::fs::create_dir_all(&dir).unwrap();
    // A bridge with nobody listening follows the whole run and ends with it on its own.
    let port = free_port();
    let mut bridge = Proc::spawn(
        "bridge",
        bridge(&dir, &format!("tcp/127.0.0.1:{port}"), &["--from-start", "--wait-s", "30"]),
        tmp.path(),
    );
    let run = run_to_end(
        "turret-run",
        turret_run(&cfg, &dir, 2, &["--mcap", live.to_str().unwrap()]),
        tmp.path(),
        Duration::from_secs(60),
    );
    assert_eq!(run.code(), Some(0), "turret run failed:\n{}", run.stderr);
    bridge.expect_exit(Duration::from_secs(20), 0);
    assert!(bridge.stderr().contains("run ended"), "{}", bridge.stderr());

    let config = Config::from_toml_str(&std::fs::read_to_string(dir.join("config.toml")).unwrap()).unwrap();
    let rows = read_trace(&dir);
    assert_eq!(rows.len() as u64, config.run.cycles(config.rt.period_ns));
    assert_equals_trace(&live, &dir, rows.len(), config.rt.period_ns);

    let file = tmp.join("run.mcap");
    let export = |run_dir: &Path| {
        let mut cmd = Command::new(turret_bin());
        cmd.arg("export").arg(run_dir).arg("--mcap").arg(&file);
        run_to_end("export", cmd, tmp.path(), Duration::from_secs(60))
    };
    let ok = export(&dir);
    assert_eq!(ok.code(), Some(0), "{}", ok.stderr);
    assert_equals_trace(&file, &dir, rows.len(), config.rt.period_ns);

    // A corrupt row: exit 1 naming trace.csv and its line; the sound rows are still exported.
    let bad = tmp.subdir("bad-row");
    for f in ["config.toml", "controller-status.json", "plant-status.json"] {
        std::fs::copy(dir.join(f), bad.join(f)).unwrap();
    }
    let mut text = read_trace_text(&dir);
    let line_start = text.match_indices('\n').nth(10).unwrap().0 + 1;
    text.insert_str(line_start, "0.5,not-a-number\n");
    std::fs::write(bad.join("trace.csv"), &text).unwrap();
    let r = export(&bad);
    assert_eq!(r.code(), Some(1), "{}", r.stderr);
    assert!(r.stderr.contains("trace.csv line 12"), "does not name the file and line:\n{}", r.stderr);
    assert_eq!(read_back(&file, &bad, config.rt.period_ns)["counts"]["/loop"], rows.len(), "sound rows lost");

    // A corrupt status file: exit 1 naming it.
    std::fs::copy(dir.join("trace.csv"), bad.join("trace.csv")).unwrap();
    std::fs::write(bad.join("plant-status.json"), "{ not json").unwrap();
    let r = export(&bad);
    assert_eq!(r.code(), Some(1), "{}", r.stderr);
    assert!(r.stderr.contains("plant-status.json"), "{}", r.stderr);

    // No trace at all: exit 1 naming trace.csv.
    std::fs::remove_file(bad.join("trace.csv")).unwrap();
    let r = export(&bad);
    assert_eq!(r.code(), Some(1), "{}", r.stderr);
    assert!(r.stderr.contains("trace.csv"), "{}", r.stderr);
    // And a missing directory.
    let r = export(&tmp.join("nowhere"));
    assert_eq!(r.code(), Some(1), "{}", r.stderr);
    assert!(r.stderr.contains("nowhere"), "{}", r.stderr);
}

/// The JSON lines of `turret watch --json`: (key, value).
fn json_lines(text: &str) -> Vec<(String, serde_json::Value)> {
    text.lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .map(|v| (v["key"].as_str().unwrap_or_default().to_string(), v["value"].clone()))
        .collect()
}

fn assert_loop_equals_row(v: &serde_json::Value, r: &TraceRow) {
    let f = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("field {k} missing in {v}"));
    let pairs = [
        ("t_s", r.t_s),
        ("e1_rad", r.x[0]),
        ("e1dot_rad_s", r.x[1]),
        ("e2_rad", r.x[2]),
        ("e2dot_rad_s", r.x[3]),
        ("theta_hat1_rad", r.theta_hat_rad[0]),
        ("theta_hat2_rad", r.theta_hat_rad[1]),
        ("u_m_v", r.u_v[0]),
        ("u_c_v", r.u_v[1]),
        ("alpha_hat", r.alpha_hat),
    ];
    for (k, want) in pairs {
        assert_eq!(f(k).to_bits(), want.to_bits(), "cycle {}: {k} = {} but the trace has {want}", r.cycle, f(k));
    }
    assert_eq!(v["flags"].as_u64(), Some(u64::from(r.flags)), "cycle {}", r.cycle);
}

#[test]
fn bridge_on_loopback_carries_the_trace_and_its_sigkill_leaves_the_run_undisturbed() {
    let _rt = rt_lock();
    let tmp = TempDir::new("telemetry-bridge");
    let cfg = tmp.write_run_config("telemetry-bridge");
    let dir = tmp.join("run");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut run = Proc::spawn("turret-run", turret_run(&cfg, &dir, 6, &[]), tmp.path());
    assert!(wait_for(Duration::from_secs(20), || dir.join("trace.csv").exists()), "the run wrote no trace");
    // Found by the run's own service prefix (what `turret run` prints), not by its directory.
    let run_prefix = std::fs::read_to_string(dir.join("service-prefix")).expect("turret run names its prefix");
    let run_prefix = run_prefix.trim().to_string();
    let mut by_prefix = Command::new(turret_bin());
    by_prefix.args(["bridge", "--prefix", &run_prefix, "--from-start", "--listen", &endpoint]);
    let mut bridge = Proc::spawn("bridge", by_prefix, tmp.path());
    let mut watch_json = Command::new(turret_bin());
    watch_json.args(["watch", "--json", "--duration", "3", "--connect", &endpoint]);
    let mut watch_json = Proc::spawn("watch-json", watch_json, tmp.path());
    // The terminal view, in a pseudo-terminal (util-linux `script`).
    let view_cmd = format!("{} watch --duration 3 --connect {endpoint}", turret_bin().display());
    let mut view = Command::new("script");
    view.args(["-qfec", &view_cmd, "/dev/null"]);
    let mut view = Proc::spawn("watch-pty", view, tmp.path());

    watch_json.expect_exit(Duration::from_secs(30), 0);
    view.expect_exit(Duration::from_secs(30), 0);
    // The run is still going (6 s): kill the bridge mid-run.
    assert!(run.is_running(), "the run ended before the bridge could be killed: {}", run.stderr());
    assert!(bridge.is_running(), "the bridge ended early:\n{}", bridge.stderr());
    bridge.kill9();
    let st = run.wait_or_kill(Duration::from_secs(60));
    assert_eq!(st.code(), Some(0), "the run did not complete after the bridge was killed:\n{}", run.stderr());

    // The run is undisturbed: every cycle, no lost record, no peer loss on either side.
    let config = Config::from_toml_str(&std::fs::read_to_string(dir.join("config.toml")).unwrap()).unwrap();
    let rows = read_trace(&dir);
    assert_eq!(rows.len() as u64, config.run.cycles(config.rt.period_ns));
    assert_consecutive_cycles(&rows);
    for process in ["controller", "plant"] {
        let s = read_status(&dir, process);
        assert_eq!(s.exit, "completed", "{process}");
        assert_eq!(s.counter("lost_records"), 0, "{process}: {:?}", s.counters);
        assert_eq!(s.counter("peer_losses"), 0, "{process}: {:?}", s.counters);
    }

    // Received loop and timing samples equal the trace rows of the same cycle.
    let got = json_lines(&watch_json.stdout());
    let loops: Vec<&serde_json::Value> = got.iter().filter(|(k, _)| k.ends_with("/loop")).map(|(_, v)| v).collect();
    assert!(loops.len() >= 500, "only {} loop samples received in 3 s:\n{}", loops.len(), watch_json.stderr());
    for v in &loops {
        let cycle = v["cycle"].as_u64().unwrap() as usize;
        assert_loop_equals_row(v, &rows[cycle]);
    }
    let mut timing = 0;
    for (_, v) in got.iter().filter(|(k, _)| k.ends_with("/timing")) {
        let r = &rows[v["cycle"].as_u64().unwrap() as usize];
        assert_eq!(v["wake_latency_ns"].as_u64(), r.wake_latency_ns, "cycle {}", r.cycle);
        assert_eq!(v["response_ns"].as_u64(), r.response_ns, "cycle {}", r.cycle);
        timing += 1;
    }
    // The watch may stop between a cycle's loop and timing samples.
    assert!(timing + 1 >= loops.len(), "{timing} timing samples for {} loop samples", loops.len());
    assert!(got.iter().any(|(k, _)| k.ends_with("/status")), "no status received");
    // The keys carry the run's own prefix (the configured one made unique per run), so two runs never share them.
    let base = &config.rt.service_prefix;
    assert!(run_prefix.starts_with(&format!("{base}-")), "{run_prefix} is not made from {base}");
    assert!(got.iter().all(|(k, _)| k.starts_with(&format!("turret/{run_prefix}/"))), "keys: {:?}", got.first());
    assert!(
        bridge.stderr().contains(&format!("{}", dir.display())),
        "the bridge did not find the run:\n{}",
        bridge.stderr()
    );

    // The view showed the cycles advancing.
    let screen = view.stdout();
    let cycles: Vec<u64> =
        screen.match_indices("cycles ").filter_map(|(i, _)| screen[i + 7..].split('/').next()?.parse().ok()).collect();
    assert!(cycles.len() >= 2, "the view drew fewer than two status lines:\n{screen}");
    assert!(cycles.windows(2).all(|w| w[0] <= w[1]) && cycles.last() > cycles.first(), "{cycles:?}");
    for what in ["e1 (rad)", "e2 (rad)", "alpha-hat", "wake-up latency, last second: p50"] {
        assert!(screen.contains(what), "the view lacks `{what}`:\n{screen}");
    }
}

#[test]
fn watch_names_an_unreachable_bridge_and_bad_arguments() {
    let tmp = TempDir::new("telemetry-watch-refusals");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut cmd = Command::new(turret_bin());
    cmd.args(["watch", "--wait-s", "2", "--connect", &endpoint]);
    let r = run_to_end("watch", cmd, tmp.path(), Duration::from_secs(60));
    assert_eq!(r.code(), Some(1), "{}", r.stderr);
    assert!(r.stderr.contains(&endpoint), "does not name the endpoint:\n{}", r.stderr);

    let mut cmd = Command::new(turret_bin());
    cmd.args(["bridge", "--run"]).arg(tmp.join("nowhere"));
    let r = run_to_end("bridge", cmd, tmp.path(), Duration::from_secs(60));
    assert_eq!(r.code(), Some(2), "{}", r.stderr);
    assert!(r.stderr.contains("nowhere"), "{}", r.stderr);

    let mut cmd = Command::new(turret_bin());
    cmd.args(["bridge", "--rate-hz", "0", "--run"]).arg(tmp.path());
    let r = run_to_end("bridge-rate", cmd, tmp.path(), Duration::from_secs(60));
    assert_eq!(r.code(), Some(2), "{}", r.stderr);
    assert!(r.stderr.contains("--rate-hz"), "{}", r.stderr);

    // A prefix no running run has: exit 1 naming it; --run and --prefix together, or neither: usage.
    let mut cmd = Command::new(turret_bin());
    cmd.args(["bridge", "--prefix", "telemetry-no-such-run-prefix"]);
    let r = run_to_end("bridge-prefix", cmd, tmp.path(), Duration::from_secs(60));
    assert_eq!(r.code(), Some(1), "{}", r.stderr);
    assert!(r.stderr.contains("--prefix telemetry-no-such-run-prefix"), "{}", r.stderr);
    for args in [&["bridge", "--prefix", "p", "--run", "x"][..], &["bridge"][..]] {
        let mut cmd = Command::new(turret_bin());
        cmd.args(args);
        let r = run_to_end("bridge-usage", cmd, tmp.path(), Duration::from_secs(60));
        assert_eq!(r.code(), Some(2), "{args:?}: {}", r.stderr);
    }
}

#[test]
fn watch_ends_with_a_clear_error_when_the_bridge_goes_without_its_final_status() {
    let tmp = TempDir::new("telemetry-watch-bridge-gone");
    let dir = tmp.join("run");
    let mut sim = Command::new(turret_bin());
    sim.args(["sim", "--duration", "1", "--out"]).arg(&dir);
    let r = run_to_end("sim", sim, tmp.path(), Duration::from_secs(60));
    assert_eq!(r.code(), Some(0), "{}", r.stderr);
    // A simulated run has no status files: the bridge publishes its status until it is killed.
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut bridge = Proc::spawn("bridge", bridge(&dir, &endpoint, &["--from-start"]), tmp.path());
    let mut watch = Command::new(turret_bin());
    watch.args(["watch", "--json", "--wait-s", "3", "--connect", &endpoint]);
    let mut watch = Proc::spawn("watch", watch, tmp.path());
    assert!(
        wait_for(Duration::from_secs(30), || watch.stdout().contains("/status")),
        "the watch received no status:\n{}\n{}",
        watch.stderr(),
        bridge.stderr()
    );
    bridge.kill9();
    watch.expect_exit(Duration::from_secs(30), 1);
    let err = watch.stderr();
    assert!(err.contains("the bridge has gone") && err.contains(&endpoint), "{err}");
}
