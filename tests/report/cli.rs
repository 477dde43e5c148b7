//! `turret report` end to end on synthetic run directories with known values: exact percentiles and
//! counts, the verdict, plots, JSON, --compare, a simulator directory, and bad input (exit 1, named
//! file and line, partial report, no panic).

use crate::fixture::*;

#[test]
fn synthetic_run_exact_figures() {
    let d = Dir::new("exact");
    let hists = synthetic_run(d.path(), 1);
    let out = turret_report(&[d.path().to_str().unwrap(), "--json"]);
    assert_eq!(out.code, Some(0), "stderr:\n{}\nstdout:\n{}", out.stderr, out.stdout);
    let v = read_json(&out.stdout);
    let s = &v["summary"];
    assert_eq!(s["source"], "run");
    assert_eq!(s["cycles"], CYCLES);
    assert_eq!(s["deadline_misses"], 2);
    assert_eq!(s["stale_inputs"], 3);
    assert_eq!(s["lost_records"], 0);

    // 1..=2000 ns, exact in a 3-digit histogram: p = ceil(q N) -th value.
    let w = &s["metrics"]["wake_latency"];
    for (key, want) in [
        ("count", 2000),
        ("min", 1),
        ("p50", 1000),
        ("p90", 1800),
        ("p99", 1980),
        ("p999", 1998),
        ("p9999", 2000),
        ("max", 2000),
    ] {
        assert_eq!(w[key], want, "wake_latency {key}: {w}");
    }
    // Every metric equals the histogram written (merging the intervals loses nothing).
    for (name, h) in &hists {
        let m = &s["metrics"][name];
        assert_eq!(m["count"], h.len(), "{name}");
        assert_eq!(m["p99"], h.value_at_quantile(0.99), "{name}");
        assert_eq!(m["max"], h.max(), "{name}");
        assert_eq!(m["min"], h.min(), "{name}");
    }
    // response: 98% at 0.5..0.5099 ms, two misses; max is the bucket of 1.31 ms.
    assert_eq!(s["metrics"]["response_time"]["max"], hists["response_time"].highest_equivalent(1_310_000));

    assert_eq!(s["alpha_hat"]["min"], 0.0);
    assert!((s["alpha_hat"]["max"].as_f64().unwrap() - 19.99).abs() < 1e-12);
    assert_eq!(s["alpha_hat"]["within_bound"], true);
    assert_eq!(s["rt"]["controller"]["failures"][0], "cpu_dma_latency: cannot open /dev/cpu_dma_latency (EACCES)");
    assert_eq!(s["faults"][0]["kind"], "overrun");

    // The worst cycles come from the trace, exact.
    assert_eq!(v["worst_responses"][0]["cycle"], 700);
    assert_eq!(v["worst_responses"][0]["response_ns"], 1_310_000);
    assert_eq!(v["worst_responses"][1]["cycle"], 1500);
    assert_eq!(v["missed_cycles"].as_array().unwrap().len(), 2);
    assert_eq!(
        v["verdict"],
        "deadline met in 1998/2000 cycles (99.90%); worst response 1.31 ms at t=0.700 s; alpha-hat within [0, 19.99]"
    );
    assert!(v["problems"].as_array().unwrap().is_empty(), "{}", v["problems"]);

    // Files: summary.json as the Summary schema, report.txt, plots with their series.
    let summary: turret_telemetry::Summary =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary.metrics["wake_latency"].p99, 1980);
    assert_eq!(summary.deadline_misses, 2);
    let txt = std::fs::read_to_string(d.path().join("report.txt")).unwrap();
    assert!(txt.contains("wake_latency") && txt.contains("1.980") && txt.contains("resolution"), "{txt}");
    assert!(txt.contains("FAILED: cpu_dma_latency"), "{txt}");
    for stem in ["latency_percentiles", "latency_over_time", "trajectories"] {
        for ext in ["svg", "png"] {
            let p = d.path().join(format!("{stem}.{ext}"));
            let len = std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0);
            assert!(len > 10_000, "{} missing or trivial ({len} bytes)", p.display());
        }
    }
    let svg = std::fs::read_to_string(d.path().join("latency_percentiles.svg")).unwrap();
    for name in
        ["wake_latency", "compute_time", "response_time", "state_age", "round_trip", "plant_wake_latency", "deadline T"]
    {
        assert!(svg.contains(name), "latency_percentiles.svg lacks {name}");
    }
    assert!(svg.contains("99.9%"), "percentile axis labels missing");
    let svg = std::fs::read_to_string(d.path().join("latency_over_time.svg")).unwrap();
    assert!(svg.contains("response_time p99") && svg.contains("response_time max"));
    let svg = std::fs::read_to_string(d.path().join("trajectories.svg")).unwrap();
    for name in ["e1", "e2", "theta_hat1", "theta_hat2", "u_m", "u_c", "alpha_hat"] {
        assert!(svg.contains(name), "trajectories.svg lacks {name}");
    }
}

#[test]
fn text_report_reads_like_cyclictest() {
    let d = Dir::new("text");
    synthetic_run(d.path(), 1);
    let out = turret_report(&[d.path().to_str().unwrap(), "--no-plots"]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let t = &out.stdout;
    let line = t.lines().find(|l| l.trim_start().starts_with("wake_latency")).expect("wake_latency row");
    let cols: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(cols, ["wake_latency", "2000", "0.001", "1.000", "1.800", "1.980", "1.998", "2.000", "2.000"]);
    assert!(t.contains("misses 2 of 2000 cycles (0.10%)"), "{t}");
    assert!(t.contains("cycle      700"), "{t}");
    assert!(t.contains("plant: 2 commands not on time"), "{t}");
    assert!(t.contains("verdict: deadline met in 1998/2000 cycles (99.90%)"), "{t}");
    // The preemption model in force, with the warning of a kernel that is not fully preemptible.
    assert!(t.contains("preemption model voluntary (from boot log (Dynamic Preempt))"), "{t}");
    assert!(t.contains("WARNING: the kernel is not fully preemptible"), "{t}");
    assert!(!d.path().join("trajectories.png").exists(), "--no-plots wrote plots");
}

#[test]
fn compare_two_runs_with_ratios() {
    let a = Dir::new("cmp-a");
    let b = Dir::new("cmp-b");
    synthetic_run(a.path(), 1);
    synthetic_run(b.path(), 2); // wake latencies doubled (still below 4096 ns: 1 ns wide buckets up to 2048, 2 above)
    let out = turret_report(&["--compare", a.path().to_str().unwrap(), b.path().to_str().unwrap()]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let p50 = out
        .stdout
        .lines()
        .skip_while(|l| l.trim() != "wake_latency (us)")
        .find(|l| l.trim_start().starts_with("p50"))
        .expect("p50 row under wake_latency");
    assert_eq!(p50.split_whitespace().collect::<Vec<_>>(), ["p50", "1.000", "2.000", "2.000"], "{}", out.stdout);
    let out = turret_report(&["--compare", a.path().to_str().unwrap(), b.path().to_str().unwrap(), "--json"]);
    let v = read_json(&out.stdout);
    assert_eq!(v["a"]["summary"]["metrics"]["wake_latency"]["p50"], 1000);
    assert_eq!(v["b"]["summary"]["metrics"]["wake_latency"]["p50"], 2000);
}

#[test]
fn simulator_directory_reports_what_is_there() {
    let d = Dir::new("sim");
    let mut w = turret_telemetry::TraceWriter::new(std::fs::File::create(d.path().join("trace.csv")).unwrap()).unwrap();
    for k in 0..500 {
        let mut r = trace_row(k);
        (r.wake_latency_ns, r.compute_ns, r.response_ns, r.state_age_ns, r.round_trip_ns, r.plant_wake_ns) =
            (None, None, None, None, None, None);
        r.flags = 0;
        w.write(&r).unwrap();
    }
    w.flush().unwrap();
    let sim_summary = turret_telemetry::Summary {
        source: "sim".into(),
        law: "arc".into(),
        sim_speed: Some(1234.0),
        ..Default::default()
    };
    let json = serde_json::to_string(&sim_summary).unwrap();
    std::fs::write(d.path().join("summary.json"), &json).unwrap();
    let out = turret_report(&[d.path().to_str().unwrap()]);
    assert_eq!(out.code, Some(0), "{}\n{}", out.stderr, out.stdout);
    assert!(out.stdout.contains("offline (simulated)"), "{}", out.stdout);
    assert!(out.stdout.contains("verdict: simulated: 500 cycles of arc"), "{}", out.stdout);
    assert!(out.stdout.contains("simulator speed: 1234"), "{}", out.stdout);
    // The simulator's own summary.json is left alone; trajectories are plotted, latencies are not.
    assert_eq!(std::fs::read_to_string(d.path().join("summary.json")).unwrap(), json);
    assert!(d.path().join("trajectories.svg").exists());
    assert!(!d.path().join("latency_percentiles.svg").exists());
}

#[test]
fn missing_directory_is_exit_1_with_its_name() {
    let out = turret_report(&["/nonexistent/turret-run-dir"]);
    assert_eq!(out.code, Some(1), "{out:?}");
    assert!(out.stderr.contains("/nonexistent/turret-run-dir"), "{}", out.stderr);
    assert!(!out.stderr.contains("panicked"), "{}", out.stderr);
}

#[test]
fn bad_arguments_are_exit_2() {
    let out = turret_report(&[]);
    assert_eq!(out.code, Some(2), "{out:?}");
}

#[test]
fn corrupt_run_names_file_and_line_and_reports_the_rest() {
    let d = Dir::new("corrupt");
    synthetic_run(d.path(), 1);
    // hlog: break the base64 of the second interval (the last line).
    let p = d.path().join("wake_latency.hlog");
    let text = std::fs::read_to_string(&p).unwrap();
    let n_lines = text.lines().count();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let last = lines.last_mut().unwrap();
    let cut = last.len() - 10;
    last.replace_range(cut.., "!!!!garbage");
    std::fs::write(&p, lines.join("\n") + "\n").unwrap();
    // trace: drop cycles 100..=104 (line numbers: header is line 1, cycle k on line k+2), a bad row at
    // cycle 300, and cut the last row in the middle.
    let p = d.path().join("trace.csv");
    let text = std::fs::read_to_string(&p).unwrap();
    let mut out_lines = Vec::new();
    for (i, l) in text.lines().enumerate() {
        let cycle = i as i64 - 1;
        if (100..=104).contains(&cycle) {
            continue;
        }
        if cycle == 300 {
            out_lines.push(l.replacen(',', ",zz,", 1).replacen(",zz,", ",not-a-number", 1));
            continue;
        }
        out_lines.push(l.to_string());
    }
    let mut body = out_lines.join("\n");
    body.truncate(body.len() - 20);
    std::fs::write(&p, body).unwrap();
    // status: the plant's file is missing.
    std::fs::remove_file(d.path().join("plant-status.json")).unwrap();

    let out = turret_report(&[d.path().to_str().unwrap(), "--no-plots"]);
    assert_eq!(out.code, Some(1), "stdout:\n{}\nstderr:\n{}", out.stdout, out.stderr);
    let t = &out.stdout;
    assert!(!out.stderr.contains("panicked"), "{}", out.stderr);
    assert!(t.contains(&format!("wake_latency.hlog line {n_lines}: ")), "{t}");
    // The cycle after the gap (105) is now on line 102.
    assert!(t.contains("trace.csv line 102: cycle jumps from 99 to 105 (5 cycles missing)"), "{t}");
    // Cycle 300 was on line 302, five lines moved up.
    assert!(t.contains("trace.csv line 297: bad row"), "{t}");
    assert!(t.contains("truncated last row"), "{t}");
    assert!(t.contains("plant-status.json: missing"), "{t}");
    assert!(out.stderr.contains("problem(s)"), "{}", out.stderr);
    // Partial report: the sound interval of wake_latency (1..=1000) and the other metrics are still there.
    let row = t.lines().find(|l| l.trim_start().starts_with("wake_latency")).expect("wake_latency row");
    assert_eq!(row.split_whitespace().nth(1), Some("1000"), "{row}");
    assert!(t.lines().any(|l| l.trim_start().starts_with("compute_time")), "{t}");
    assert!(t.contains("verdict: "), "{t}");
    assert!(d.path().join("report.txt").exists());
}

#[test]
fn truncated_run_directory_is_partial_and_exit_1() {
    let d = Dir::new("truncated");
    synthetic_run(d.path(), 1);
    // The controller died: no status, a hlog cut in its header, the trace cut after 1234 rows.
    std::fs::remove_file(d.path().join("controller-status.json")).unwrap();
    std::fs::write(d.path().join("response_time.hlog"), "#[StartTime: 1750000000.000 (seconds since epoch)]\n#[Ba")
        .unwrap();
    let p = d.path().join("trace.csv");
    let text = std::fs::read_to_string(&p).unwrap();
    let cut: Vec<&str> = text.lines().take(1235).collect();
    std::fs::write(&p, cut.join("\n") + "\n").unwrap();
    let out = turret_report(&[d.path().to_str().unwrap(), "--json", "--no-plots"]);
    assert_eq!(out.code, Some(1), "{}", out.stderr);
    let v = read_json(&out.stdout);
    let problems: Vec<String> = v["problems"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| format!("{} {} {}", p["file"], p["line"], p["message"]))
        .collect();
    assert!(problems.iter().any(|p| p.contains("controller-status.json") && p.contains("missing")), "{problems:?}");
    assert!(problems.iter().any(|p| p.contains("response_time.hlog") && p.contains(" 2 ")), "{problems:?}");
    assert_eq!(v["summary"]["cycles"], 1234);
    assert_eq!(v["summary"]["metrics"]["wake_latency"]["count"], 2000);
    // response_time figures fall back on the trace column, said in a note.
    assert_eq!(v["summary"]["metrics"]["response_time"]["count"], 1234);
    assert!(v["notes"].as_array().unwrap().iter().any(|n| n.as_str().unwrap().contains("response_time")));
}
