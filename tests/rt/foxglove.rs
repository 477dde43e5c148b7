//! `turret bridge --foxglove`: a real two-process run (`turret run`) served over the Foxglove WebSocket
//! protocol and read by the protocol's reference client (npm @foxglove/ws-protocol under Node,
//! tests/foxglove/client.mjs; `.ci/run` installs it with `npm ci`). The values received equal trace.csv's bit
//! for bit, the channels are advertised with the schemas of the run's MCAP export, a client that stalls or
//! drops its connection costs the run nothing, and a live change from the client goes through `turret set`
//! (applied, or refused with the reason shown to the client); a read-only bridge lets nothing through.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;
use turret_config::Config;
use turret_telemetry::TraceRow;
use turret_telemetry::channels::{LOG_TOPIC, grid_log_time_ns, log_level};
use turret_tests::*;

fn client_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("foxglove")
}

/// `node client.mjs MODE URL SECONDS [EXTRA]`. The client's packages must be installed: no silent skip.
fn client(mode: &str, url: &str, seconds: u32, extra: Option<&str>) -> Command {
    let dir = client_dir();
    assert!(
        dir.join("node_modules/@foxglove/ws-protocol").is_dir() && dir.join("node_modules/ws").is_dir(),
        "the reference client is not installed: run `npm ci --prefix tests/foxglove` (.ci/run does)"
    );
    let mut cmd = Command::new("node");
    cmd.current_dir(&dir).arg("client.mjs").args([mode, url, &seconds.to_string()]);
    cmd.args(extra);
    cmd
}

/// The client's JSON lines.
fn lines(text: &str) -> Vec<serde_json::Value> {
    text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect()
}

fn events<'a>(lines: &'a [serde_json::Value], event: &str) -> Vec<&'a serde_json::Value> {
    lines.iter().filter(|l| l["event"] == event).collect()
}

/// `turret bridge --run DIR --foxglove 127.0.0.1:0 EXTRA...`, and the ws:// URL it serves on (port 0: the
/// server's own free port, which it prints, so no other process can take it between choosing and binding).
fn start_bridge(tmp: &TempDir, name: &str, dir: &Path, extra: &[&str]) -> (Proc, String) {
    let mut cmd = Command::new(turret_bin());
    cmd.args(["bridge", "--run"]).arg(dir).args(["--foxglove", "127.0.0.1:0"]).args(extra);
    let bridge = Proc::spawn(name, cmd, tmp.path());
    let url = |b: &Proc| {
        let err = b.stderr();
        let at = err.find("ws://127.0.0.1:")?;
        Some(err[at..].split_whitespace().next()?.to_string())
    };
    wait_until(&format!("{name} to print its ws:// URL"), PATIENCE, || url(&bridge).is_some());
    let url = url(&bridge).expect("printed");
    (bridge, url)
}

/// JSON number `v` is `want` bit for bit (JSON has no NaN or infinity: serde_json writes them as null).
fn same_f64(v: &serde_json::Value, want: f64) -> bool {
    match v.as_f64() {
        Some(got) => got.to_bits() == want.to_bits(),
        None => v.is_null() && !want.is_finite(),
    }
}

/// A message the subscriber received: topic, log time, and its value parsed from the bytes the server sent.
struct Received {
    topic: String,
    log_ns: u64,
    value: serde_json::Value,
}

fn received(lines: &[serde_json::Value]) -> Vec<Received> {
    events(lines, "message")
        .into_iter()
        .map(|m| Received {
            topic: m["topic"].as_str().expect("a topic").to_string(),
            log_ns: m["log_time_ns"].as_str().and_then(|s| s.parse().ok()).expect("log_time_ns"),
            value: serde_json::from_str(m["raw"].as_str().expect("raw")).expect("a JSON message"),
        })
        .collect()
}

/// The received messages of `topic`, each with its trace row (same cycle); they come in cycle order, and at
/// least 1000 of them (1 s of the run).
fn with_rows<'a>(got: &'a [Received], topic: &str, rows: &'a [TraceRow]) -> Vec<(&'a Received, &'a TraceRow)> {
    let of: Vec<(&Received, &TraceRow)> = got
        .iter()
        .filter(|m| m.topic == topic)
        .map(|m| {
            let cycle = m.value["cycle"].as_u64().unwrap_or_else(|| panic!("{topic}: no cycle in {}", m.value));
            let row = rows.get(cycle as usize).unwrap_or_else(|| panic!("{topic}: cycle {cycle} is not in the trace"));
            (m, row)
        })
        .collect();
    assert!(of.len() >= 1000, "only {} {topic} messages received", of.len());
    assert!(of.windows(2).all(|w| w[0].1.cycle < w[1].1.cycle), "{topic}: not in cycle order");
    of
}

/// The number parameter `name` in a parameterValues answer, if it is there.
fn parameter(l: &serde_json::Value, name: &str) -> Option<f64> {
    l["parameters"].as_array()?.iter().find(|p| p["name"] == name)?["value"].as_f64()
}

#[test]
fn foxglove_clients_see_the_trace_and_cost_the_run_nothing_and_live_changes_go_through_turret_set() {
    let _rt = rt_lock();
    let tmp = TempDir::new("foxglove-bridge");
    // Watchdogs of 200 periods: a peer loss here would be the bridge's (TempDir::write_run_config).
    let cfg = tmp.write_run_config("foxglove-bridge");
    let dir = tmp.join("run");
    let mut run_cmd = Command::new(turret_bin());
    run_cmd.args(["run", "--no-plots", "--duration", "10", "--config"]).arg(&cfg).arg("--out").arg(&dir);
    let mut run = Proc::spawn("turret-run", run_cmd, tmp.path());
    wait_for_trace_rows(&mut run, &dir, 1, PATIENCE);

    // Every cycle (--rate-hz 1000 at T = 1 ms): the most the bridge can send, and every value has its row.
    let (mut bridge, url) = start_bridge(&tmp, "bridge", &dir, &["--foxglove-set", "--rate-hz", "1000"]);
    // A second, read-only bridge on the same run: nothing a client sends it may reach the run.
    let (mut read_only, ro_url) = start_bridge(&tmp, "bridge-read-only", &dir, &[]);

    let mut legacy = Proc::spawn("client-legacy", client("legacy", &url, 20, None), tmp.path());
    let mut sub = Proc::spawn("client-subscribe", client("subscribe", &url, 60, None), tmp.path());
    let mut stall = Proc::spawn("client-stall", client("stall", &url, 5, None), tmp.path());
    let mut drop = Proc::spawn("client-drop", client("drop", &url, 20, None), tmp.path());
    // The live changes' log lines reach only a subscriber already subscribed to /log: its first message
    // (it subscribes to every channel at once) says it is.
    wait_until("the subscriber's first message", PATIENCE, || sub.stdout().contains(r#""event":"message""#));
    // One change the controller takes (a whole number for a float key, as the app sends it), then one it
    // refuses (gamma must be > 0), each waited for: their answers are broadcast statuses.
    let set = |name: &str, url: &str, json: &str| {
        let mut p = Proc::spawn(name, client("set", url, 30, Some(json)), tmp.path());
        p.expect_exit(Duration::from_secs(40), 0);
        p
    };
    let applied = set("client-set-ok", &url, r#"[{"name":"controller.gamma","value":60}]"#);
    let refused = set("client-set-refused", &url, r#"[{"name":"controller.gamma","value":-1}]"#);
    let ignored = set("client-set-read-only", &ro_url, r#"[{"name":"controller.gamma","value":90}]"#);
    assert!(run.is_running(), "the run ended before the live changes were all made:\n{}", run.stderr());
    legacy.expect_exit(Duration::from_secs(30), 0);
    stall.expect_exit(Duration::from_secs(30), 0);
    drop.expect_exit(Duration::from_secs(30), 0);

    let st = run.wait_or_kill(Duration::from_secs(60));
    assert_eq!(st.code(), Some(0), "the run did not complete:\n{}", run.stderr());
    bridge.expect_exit(Duration::from_secs(30), 0);
    read_only.expect_exit(Duration::from_secs(30), 0);
    sub.expect_exit(Duration::from_secs(30), 0);

    // The run is undisturbed by the clients: every cycle, no lost record, no peer loss on either side.
    let config = Config::from_toml_str(&std::fs::read_to_string(dir.join("config.toml")).unwrap()).unwrap();
    let rows = read_trace(&dir);
    assert_eq!(rows.len() as u64, config.run.cycles(config.rt.period_ns));
    assert_consecutive_cycles(&rows);
    let summary = read_summary(&dir);
    assert_eq!(summary.lost_records, 0, "summary: {:?}", summary.faults);
    assert!(!summary.faults.iter().any(|f| f.kind == "peer_loss"), "summary: {:?}", summary.faults);
    let mut status = BTreeMap::new();
    for process in ["controller", "plant"] {
        let s = read_status(&dir, process);
        assert_eq!(s.exit, "completed", "{process}");
        assert_eq!(s.counter("lost_records"), 0, "{process}: {:?}", s.counters);
        assert_eq!(s.counter("peer_losses"), 0, "{process}: {:?}", s.counters);
        status.insert(process, s);
    }
    let stall_out = lines(&stall.stdout());
    assert!(!events(&stall_out, "stalled").is_empty(), "the stalling client never stalled:\n{}", stall.stdout());
    // Its messages waited for it meanwhile (in the kernel's buffers and the server's queue): the stall was real.
    let resumed = events(&stall_out, "resumed");
    assert!(resumed.first().is_some_and(|r| r["received"].as_u64() > Some(0)), "{}", stall.stdout());
    let drop_out = lines(&drop.stdout());
    assert!(!events(&drop_out, "dropped").is_empty(), "the client never dropped:\n{}", drop.stdout());

    // The handshake: the server negotiates foxglove.sdk.v1 (what the client offers), and refuses the protocol's
    // old name, which is what FoxgloveClient.SUPPORTED_SUBPROTOCOL still says (docs/telemetry-foxglove.md).
    let got_lines = lines(&sub.stdout());
    assert_eq!(events(&got_lines, "open").first().map(|o| &o["protocol"]), Some(&"foxglove.sdk.v1".into()));
    let legacy_out = lines(&legacy.stdout());
    let refusal = events(&legacy_out, "refused");
    assert!(
        refusal.first().is_some_and(|r| r["status"] == 400 && r["offered"] == "foxglove.websocket.v1"),
        "foxglove.websocket.v1 alone was not refused:\n{}",
        legacy.stdout()
    );
    let info = events(&got_lines, "serverInfo");
    let caps = info.first().map(|i| i["capabilities"].clone()).expect("no serverInfo");
    for c in ["time", "parameters"] {
        assert!(caps.as_array().unwrap().iter().any(|x| x == c), "capability {c} not offered: {caps}");
    }

    // Advertised: the MCAP export's channels with its schemas and encodings, as the export file has them; and
    // /log as foxglove.Log.
    let mcap_file = tmp.join("run.mcap");
    let mut export = Command::new(turret_bin());
    export.arg("export").arg(&dir).arg("--mcap").arg(&mcap_file);
    let e = run_to_end("export", export, tmp.path(), Duration::from_secs(60));
    assert_eq!(e.code(), Some(0), "{}", e.stderr);
    let bytes = std::fs::read(&mcap_file).unwrap();
    let mcap = mcap::Summary::read(&bytes).expect("an MCAP summary").expect("the export has a summary");
    let adverts = events(&got_lines, "advertise");
    assert_eq!(adverts.len(), mcap.channels.len() + 1, "{adverts:?}");
    for c in mcap.channels.values() {
        let s = c.schema.as_ref().expect("every channel has a schema");
        let a = adverts.iter().find(|a| a["topic"] == c.topic).unwrap_or_else(|| panic!("{} not advertised", c.topic));
        assert_eq!(a["encoding"], c.message_encoding.as_str(), "{}", c.topic);
        assert_eq!(a["schemaName"], s.name.as_str(), "{}", c.topic);
        assert_eq!(a["schemaEncoding"], s.encoding.as_str(), "{}", c.topic);
        assert_eq!(a["schema"].as_str().map(str::as_bytes), Some(&s.data[..]), "{}: not the MCAP schema", c.topic);
    }
    assert!(adverts.iter().any(|a| a["topic"] == LOG_TOPIC && a["schemaName"] == "foxglove.Log"), "{adverts:?}");

    // Received loop, timing and plant values equal the trace row of their cycle, at its grid log time.
    let got = received(&got_lines);
    let grid = |r: &TraceRow| grid_log_time_ns(r.t_s, config.rt.period_ns);
    for (m, r) in with_rows(&got, "/loop", &rows) {
        let v = &m.value;
        for (k, want) in [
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
        ] {
            assert!(same_f64(&v[k], want), "/loop cycle {}: {k} = {} but the trace has {want:?}", r.cycle, v[k]);
        }
        assert_eq!(v["flags"].as_u64(), Some(u64::from(r.flags)), "/loop cycle {}", r.cycle);
        assert_eq!(m.log_ns, grid(r), "/loop cycle {}: log time off the grid", r.cycle);
    }
    for (m, r) in with_rows(&got, "/timing", &rows) {
        let v = &m.value;
        for (k, want) in [
            ("wake_latency_ns", r.wake_latency_ns),
            ("compute_ns", r.compute_ns),
            ("response_ns", r.response_ns),
            ("state_age_ns", r.state_age_ns),
            ("round_trip_ns", r.round_trip_ns),
            ("plant_wake_ns", r.plant_wake_ns),
        ] {
            assert_eq!(v[k].as_u64(), want, "/timing cycle {}: {k}", r.cycle);
        }
        assert_eq!(m.log_ns, grid(r), "/timing cycle {}", r.cycle);
    }
    for (m, r) in with_rows(&got, "/plant", &rows) {
        let v = &m.value;
        assert!(same_f64(&v["theta_hat1_rad"], r.theta_hat_rad[0]), "/plant cycle {}: {v}", r.cycle);
        assert!(same_f64(&v["theta_hat2_rad"], r.theta_hat_rad[1]), "/plant cycle {}: {v}", r.cycle);
        assert_eq!(v["round_trip_ns"].as_u64(), r.round_trip_ns, "/plant cycle {}", r.cycle);
        assert_eq!(m.log_ns, grid(r), "/plant cycle {}", r.cycle);
    }
    // The final status: how both processes ended, with their counters as their status files have them.
    let last = got.iter().rfind(|m| m.topic == "/status").map(|m| &m.value).expect("no /status received");
    assert_eq!(last["state"], "controller: completed, plant: completed", "{last}");
    for (process, s) in &status {
        assert_eq!(last["counters"][process], serde_json::to_value(&s.counters).unwrap(), "{process}");
    }

    // The applied change: through `turret set`, so in the run's own record at the cycle the client was told.
    let ok = lines(&applied.stdout());
    let said = events(&ok, "status")
        .into_iter()
        .find(|l| l["level"] == 0)
        .and_then(|l| l["message"].as_str())
        .unwrap_or_else(|| panic!("no info status for the applied change:\n{}", applied.stdout()));
    assert!(said.contains("controller.gamma = 60.0"), "{said}");
    let n = applied_cycle(said);
    let given = events(&ok, "parameterValues");
    let before = given.iter().find(|l| l["id"] == "get-1").expect("no getParameters answer");
    assert_eq!(parameter(before, "controller.gamma"), Some(config.controller.gamma), "{before}");
    assert!(
        given.iter().any(|l| l["id"] == "set-1" && parameter(l, "controller.gamma") == Some(60.0)),
        "the applied value was not reported back:\n{}",
        applied.stdout()
    );
    let changes: Vec<_> = status["controller"].faults.iter().filter(|f| f.kind == "change").collect();
    assert_eq!(changes.len(), 1, "{changes:?}");
    assert_eq!(changes[0].cycle, n, "{:?}", changes[0]);
    assert!(changes[0].detail.contains("gamma = 60"), "{:?}", changes[0]);
    // The refusal: the controller's reason as an error status, and the value in force sent back.
    let no = lines(&refused.stdout());
    let why = events(&no, "status")
        .into_iter()
        .find(|l| l["level"] == 2)
        .and_then(|l| l["message"].as_str())
        .unwrap_or_else(|| panic!("no error status for the refused change:\n{}", refused.stdout()));
    assert!(
        why.contains("refused by the controller") && why.contains("controller.gamma") && why.contains("> 0"),
        "{why}"
    );
    assert!(
        events(&no, "parameterValues")
            .iter()
            .any(|l| l["id"] == "set-1" && parameter(l, "controller.gamma") == Some(60.0)),
        "after the refusal the client was not told the value in force:\n{}",
        refused.stdout()
    );
    // The read-only bridge: no parameters, the set refused by the server; the controller saw one applied and
    // one refused change, so nothing of the third reached it.
    let ro = lines(&ignored.stdout());
    assert!(
        events(&ro, "status").iter().any(
            |l| l["level"] == 2 && l["message"].as_str().is_some_and(|m| m.contains("does not support parameters"))
        ),
        "{}",
        ignored.stdout()
    );
    let c = &status["controller"];
    assert_eq!((c.counter("live_changes_applied"), c.counter("live_changes_refused")), (1, 1), "{:?}", c.counters);
    // Both outcomes on /log as foxglove.Log lines for the app's Log panel, and the change on /events at the end.
    let logs: Vec<&serde_json::Value> = got.iter().filter(|m| m.topic == LOG_TOPIC).map(|m| &m.value).collect();
    for (level, kind) in [(log_level::INFO, "change"), (log_level::WARNING, "refused")] {
        assert!(
            logs.iter().any(|l| l["level"] == level
                && l["name"] == "bridge"
                && l["message"].as_str().is_some_and(|m| m.starts_with(kind))),
            "no {kind} line at level {level} on /log: {logs:?}"
        );
    }
    assert!(
        got.iter().any(|m| m.topic == "/events"
            && m.value["process"] == "controller"
            && m.value["kind"] == "change"
            && m.value["cycle"] == n),
        "the controller's change record did not reach /events"
    );
}

#[test]
fn foxglove_bridge_names_bad_arguments() {
    let tmp = TempDir::new("foxglove-args");
    let mut cmd = Command::new(turret_bin());
    cmd.args(["bridge", "--run"]).arg(tmp.path()).args(["--foxglove", "nonsense"]);
    let r = run_to_end("bridge-addr", cmd, tmp.path(), Duration::from_secs(60));
    assert_eq!(r.code(), Some(2), "{}", r.stderr);
    assert!(r.stderr.contains("--foxglove nonsense") && r.stderr.contains("ADDR:PORT"), "{}", r.stderr);
    // --foxglove-set needs --foxglove; --foxglove excludes the Zenoh options.
    for args in [&["--foxglove-set"][..], &["--foxglove", "127.0.0.1:0", "--listen", "tcp/127.0.0.1:7447"][..]] {
        let mut cmd = Command::new(turret_bin());
        cmd.args(["bridge", "--run"]).arg(tmp.path()).args(args);
        let r = run_to_end("bridge-usage", cmd, tmp.path(), Duration::from_secs(60));
        assert_eq!(r.code(), Some(2), "{args:?}: {}", r.stderr);
        assert!(r.stderr.contains("--foxglove"), "{args:?}: {}", r.stderr);
    }
}
