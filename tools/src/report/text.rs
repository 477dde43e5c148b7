//! The report as text: cyclictest-like latency tables, counters, alpha-hat, tracking, RT settings, verdict.

use super::build::{CycleEvent, Report};
use super::load::METRICS;
use std::fmt::Write as _;
use turret_telemetry::{Counter, FAULT_COUNTER_PREFIX, MetricSummary, Summary};

/// A duration in ns, human scale: `850 ns`, `21.3 us`, `1.31 ms`, `2.05 s`.
pub fn fmt_ns(ns: u64) -> String {
    let v = ns as f64;
    if ns < 1_000 {
        format!("{ns} ns")
    } else if ns < 1_000_000 {
        format!("{:.1} us", v / 1e3)
    } else if ns < 1_000_000_000 {
        format!("{:.2} ms", v / 1e6)
    } else {
        format!("{:.2} s", v / 1e9)
    }
}

/// ns as us with ns precision (`1234567` -> `1234.567`).
pub fn us3(ns: u64) -> String {
    format!("{}.{:03}", ns / 1000, ns % 1000)
}

/// A float with about `sig` significant digits, plain notation when it reads well.
pub fn fmt_g(x: f64, sig: usize) -> String {
    if !x.is_finite() {
        return format!("{x}");
    }
    if x == 0.0 {
        return "0".into();
    }
    let mag = x.abs().log10().floor() as i32;
    if !(-4..=7).contains(&mag) {
        return format!("{:.*e}", sig.saturating_sub(1), x);
    }
    let decimals = (sig as i32 - 1 - mag).max(0) as usize;
    let s = format!("{x:.decimals$}");
    if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s }
}

fn pct(num: u64, den: u64) -> String {
    if den == 0 { "-".into() } else { format!("{:.2}%", 100.0 * num as f64 / den as f64) }
}

/// The one-line verdict.
pub fn verdict(s: &Summary, worst: Option<&CycleEvent>) -> String {
    let a = &s.alpha_hat;
    let alpha = if a.min.is_nan() {
        "alpha-hat: no trace".to_string()
    } else if a.within_bound && a.clamped_cycles > 0 {
        // Held at a bound, alpha-hat no longer estimates the uncertainty: a clamped run is not a clean one.
        format!(
            "alpha-hat CLAMPED at its upper bound in {} cycles (first at t={} s; start-up bound {}): range [{}, {}]",
            a.clamped_cycles,
            a.first_clamped_s.map_or_else(|| "?".to_string(), |t| format!("{t:.3}")),
            fmt_g(a.bound, 4),
            fmt_g(a.min, 4),
            fmt_g(a.max, 4)
        )
    } else if a.within_bound {
        format!("alpha-hat within [{}, {}]", fmt_g(a.min, 4), fmt_g(a.max, 4))
    } else {
        format!("alpha-hat LEFT its bound [0, {}]: range [{}, {}]", fmt_g(a.bound, 4), fmt_g(a.min, 4), fmt_g(a.max, 4))
    };
    // A run ended early says so first: its figures cover only the part before the end.
    let ended = match &s.ended_by {
        Some(e) => format!(
            "ENDED EARLY by {} at t={} s (cycle {}{}); ",
            e.kind,
            fmt_g(e.t_s, 6),
            e.cycle,
            e.quantity.as_ref().map_or_else(String::new, |q| format!(", {q}"))
        ),
        None => String::new(),
    };
    if s.source != "run" {
        let what = if s.source == "sim" { "simulated" } else { "lock-step" };
        return format!("{ended}{what}: {} cycles of {}, no clock and no deadline; {alpha}", s.cycles, s.law);
    }
    let met = s.cycles.saturating_sub(s.deadline_misses);
    let worst = match (worst, s.metrics.get("response_time")) {
        (Some(w), _) if w.response_ns.is_some() => {
            format!("worst response {} at t={:.3} s", fmt_ns(w.response_ns.unwrap_or(0)), w.t_s)
        }
        (_, Some(m)) if m.count > 0 => format!("worst response {} (histogram max)", fmt_ns(m.max)),
        _ => "no response times recorded".to_string(),
    };
    format!("{ended}deadline met in {met}/{} cycles ({}); {worst}; {alpha}", s.cycles, pct(met, s.cycles))
}

/// Per metric: significant digits, bucket width at p99 and at max, origin of the figures.
type Resolution<'a> = &'a dyn Fn(&str) -> Option<(u8, u64, u64, String)>;

fn metric_table(out: &mut String, s: &Summary, resolution: Option<Resolution>) {
    if s.metrics.is_empty() {
        return;
    }
    let _ = writeln!(
        out,
        "latency, us with ns precision (HdrHistogram buckets: min is its bucket's lower bound, the others upper bounds)"
    );
    let _ = writeln!(
        out,
        "  {:<20}{:>9}{:>12}{:>12}{:>12}{:>12}{:>12}{:>12}{:>12}",
        "metric", "count", "min", "p50", "p90", "p99", "p99.9", "p99.99", "max"
    );
    let order: Vec<&str> = METRICS.iter().map(|(m, _)| *m).collect();
    let mut names: Vec<&String> = s.metrics.keys().collect();
    names.sort_by_key(|n| order.iter().position(|o| o == n).unwrap_or(usize::MAX));
    for name in &names {
        let m: &MetricSummary = &s.metrics[*name];
        let _ = writeln!(
            out,
            "  {:<20}{:>9}{:>12}{:>12}{:>12}{:>12}{:>12}{:>12}{:>12}",
            name,
            m.count,
            us3(m.min),
            us3(m.p50),
            us3(m.p90),
            us3(m.p99),
            us3(m.p999),
            us3(m.p9999),
            us3(m.max)
        );
    }
    let mut lines = Vec::new();
    if let Some(res) = resolution {
        for name in &names {
            if let Some((sigfig, r99, rmax, origin)) = res(name) {
                lines.push(format!(
                    "    {name}: {sigfig} significant digits, bucket width {} ns at p99, {} ns at max ({origin})",
                    r99, rmax
                ));
            }
        }
    }
    if lines.is_empty() {
        let _ = writeln!(
            out,
            "  resolution: 3 significant digits (exact below 2.048 us; buckets 1/1024 of the value wide above, \
             e.g. 512 ns at 1 ms)"
        );
    } else {
        let _ = writeln!(out, "  resolution:");
        for l in lines {
            let _ = writeln!(out, "{l}");
        }
    }
    let _ = writeln!(out);
}

fn common_sections(out: &mut String, s: &Summary) {
    let a = &s.alpha_hat;
    let _ = writeln!(out, "alpha-hat");
    if a.min.is_nan() {
        let _ = writeln!(out, "  no trace rows");
    } else {
        let _ = writeln!(
            out,
            "  min {}  max {}  final {}  bound [0, {}]: {}",
            fmt_g(a.min, 6),
            fmt_g(a.max, 6),
            fmt_g(a.final_value, 6),
            fmt_g(a.bound, 6),
            if a.within_bound { "stayed within" } else { "LEFT the bound" }
        );
    }
    let t = &s.tracking;
    let settle =
        |v: Option<f64>| v.map_or("not settled (outside at the end)".to_string(), |x| format!("settled at {x:.3} s"));
    let _ = writeln!(out, "\ntracking (rad; S_e = integral of |e| dt, rad s)");
    let _ = writeln!(
        out,
        "  turret e1: final {}  S_e1 {}  band |e1| < {}: {}",
        fmt_g(t.e1_final, 6),
        fmt_g(t.s_e1, 6),
        fmt_g(t.settling_band_rad[0], 3),
        settle(t.settling_e1_s)
    );
    let _ = writeln!(
        out,
        "  barrel e2: final {}  S_e2 {}  band |e2| < {}: {}",
        fmt_g(t.e2_final, 6),
        fmt_g(t.s_e2, 6),
        fmt_g(t.settling_band_rad[1], 3),
        settle(t.settling_e2_s)
    );
    if !s.rt.is_empty() {
        let _ = writeln!(out, "\nRT settings in force");
        for (p, r) in &s.rt {
            let _ = writeln!(
                out,
                "  {:<11} {} priority {}, cpu {}, mlockall {}, cpu_dma_latency {}",
                p,
                r.policy,
                r.priority,
                r.cpu.map_or("unpinned".to_string(), |c| c.to_string()),
                if r.mlockall { "on" } else { "off" },
                if r.cpu_dma_latency { "held at 0" } else { "off" }
            );
            for f in &r.failures {
                let _ = writeln!(out, "              FAILED: {f}");
            }
        }
        if let Some(r) = s.rt.values().find(|r| !r.preempt_model.is_empty()) {
            let _ =
                writeln!(out, "  {:<11} preemption model {} (from {})", "kernel", r.preempt_model, r.preempt_source);
            if !turret_rt::kernel::is_realtime_capable(&r.preempt_model) {
                let _ = writeln!(out, "  WARNING: {}", turret_rt::kernel::NOT_PREEMPTIBLE_WARNING);
            }
        }
    }
    if !s.faults.is_empty() {
        let _ = writeln!(out, "\nfaults ({})", s.faults.len());
        for f in s.faults.iter().take(20) {
            let _ = writeln!(out, "  t={:.3} s cycle {}: {} {}", f.t_s, f.cycle, f.kind, f.detail);
        }
        if s.faults.len() > 20 {
            let _ = writeln!(out, "  ... {} more in summary.json", s.faults.len() - 20);
        }
    }
    if !s.events.is_empty() {
        let _ = writeln!(out, "\nevents ({})", s.events.len());
        for e in &s.events {
            let _ = writeln!(out, "  t={:.3} s cycle {}: {} {}", e.t_s, e.cycle, e.kind, e.detail);
        }
    }
    if let Some(speed) = s.sim_speed {
        let _ = writeln!(out, "\nsimulator speed: {} simulated s per wall s", fmt_g(speed, 4));
    }
}

/// Renders a `summary.json` on its own (what `turret sim` prints).
#[allow(dead_code)] // called by `turret sim`
pub fn render_summary(s: &Summary, title: &str) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{title}\n  source {}, law {}, period {}, {} cycles ({} s)\n",
        s.source,
        s.law,
        fmt_ns(s.period_ns),
        s.cycles,
        fmt_g(s.duration_s, 6)
    );
    metric_table(&mut out, s, None);
    if s.source == "run" || s.deadline_misses > 0 || s.stale_inputs > 0 || s.lost_records > 0 {
        let _ = writeln!(out, "cycles");
        let _ = writeln!(
            out,
            "  deadline misses {} ({}), stale inputs {}, lost records {} (ring full {}, write failed {}), \
             rejected states {}, safe commands {}, alpha clamps {}, overrun skips {}\n",
            s.deadline_misses,
            pct(s.deadline_misses, s.cycles),
            s.stale_inputs,
            s.lost_records,
            s.lost_ring_full,
            s.lost_write_failed,
            s.rejected_states,
            s.safe_commands,
            s.alpha_clamps,
            s.overrun_skips
        );
    }
    common_sections(&mut out, s);
    let _ = writeln!(out, "\nverdict: {}", verdict(s, None));
    out
}

/// Renders a full report.
pub fn render_report(r: &Report) -> String {
    let s = &r.summary;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "turret report: {}\n  source {}, law {}, period {}, {} cycles ({} s)",
        r.run_dir,
        s.source,
        s.law,
        fmt_ns(s.period_ns),
        s.cycles,
        fmt_g(s.duration_s, 6)
    );
    for (p, e) in &r.process_exit {
        let _ = writeln!(out, "  {p} exit: {e}");
    }
    if let Some(e) = &s.ended_by {
        let _ = writeln!(out, "  ended by: {e}");
    }
    let _ = writeln!(out);
    let res = |name: &str| {
        r.metric_details.get(name).map(|d| (d.sigfig, d.resolution_at_p99_ns, d.resolution_at_max_ns, d.origin.clone()))
    };
    if s.metrics.is_empty() {
        let _ = writeln!(out, "latency: no interval logs and no timing columns in the trace\n");
    }
    metric_table(&mut out, s, Some(&res));

    if s.source == "run" {
        let line = match (s.timing.as_str(), s.deadline_after_ns) {
            ("same-period", d) => format!(
                "deadline (same-period timing: command published before t_k + {}; the plant applies it on arrival)",
                fmt_ns(d)
            ),
            _ => format!("deadline (command published before t_k+1 = t_k + {})", fmt_ns(s.period_ns)),
        };
        let _ = writeln!(out, "{line}");
        let _ = writeln!(
            out,
            "  misses {} of {} cycles ({})",
            s.deadline_misses,
            s.cycles,
            pct(s.deadline_misses, s.cycles)
        );
        if let Some(p) = r.plant_counters.get(Counter::DeadlineMisses.as_str()) {
            let _ = writeln!(out, "  plant: {p} commands not on time at the latch (previous command held)");
        }
        if !r.missed_cycles.is_empty() {
            let list: Vec<String> = r
                .missed_cycles
                .iter()
                .map(|c| match c.response_ns {
                    Some(ns) => format!("{} (t={:.3} s, {})", c.cycle, c.t_s, fmt_ns(ns)),
                    None => format!("{} (t={:.3} s)", c.cycle, c.t_s),
                })
                .collect();
            let _ = writeln!(out, "  missed cycles (first {}): {}", list.len(), list.join(", "));
        }
        if !r.worst_responses.is_empty() {
            let _ = writeln!(out, "  worst responses:");
            for w in &r.worst_responses {
                let _ = writeln!(
                    out,
                    "    cycle {:>8}  t={:>9.3} s  {:>10}{}",
                    w.cycle,
                    w.t_s,
                    fmt_ns(w.response_ns.unwrap_or(0)),
                    if w.response_ns.unwrap_or(0) > s.period_ns { "  MISSED" } else { "" }
                );
            }
        }
        let _ = writeln!(out);
    }

    let _ = writeln!(out, "counters (controller-status.json / trace.csv flags)");
    for c in &r.counters {
        let show = |v: Option<u64>| v.map_or("-".to_string(), |x| x.to_string());
        if c.status.is_none() && c.trace_flags.is_none() {
            continue;
        }
        let _ = writeln!(out, "  {:<16}{:>10}  ({} / {})", c.name, c.value, show(c.status), show(c.trace_flags));
        if c.name == Counter::LostRecords {
            // Told apart: the RT thread's ring was full, or the writer could not write (a full or failing disk).
            let s = &r.summary;
            let _ = writeln!(out, "    ring full {}, write failed {}", s.lost_ring_full, s.lost_write_failed);
        }
    }
    let extra: Vec<String> = r
        .plant_counters
        .iter()
        .filter(|(k, _)| {
            ![Counter::DeadlineMisses.as_str(), Counter::FaultsDropped.as_str()].contains(&k.as_str())
                && !k.starts_with(FAULT_COUNTER_PREFIX)
        })
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    if !extra.is_empty() {
        let _ = writeln!(out, "  plant: {}", extra.join(", "));
    }
    let _ = writeln!(out, "  trace: {} rows, {} cycles missing from it", r.trace_rows, r.trace_missing_cycles);
    for (process, counts) in &r.fault_counts {
        let kinds: Vec<String> =
            counts.iter().filter(|(k, _)| k.as_str() != "faults_dropped").map(|(k, v)| format!("{k} {v}")).collect();
        let dropped = counts.get("faults_dropped").copied().unwrap_or(0);
        if kinds.is_empty() && dropped == 0 {
            continue;
        }
        let _ = writeln!(
            out,
            "  {process} fault events: {}{}",
            if kinds.is_empty() { "none".to_string() } else { kinds.join(", ") },
            if dropped > 0 {
                format!(" ({dropped} left out of the status list between its first and latest)")
            } else {
                String::new()
            }
        );
    }
    let _ = writeln!(out);

    common_sections(&mut out, s);

    if !r.notes.is_empty() {
        let _ = writeln!(out, "\nnotes");
        for n in &r.notes {
            let _ = writeln!(out, "  {n}");
        }
    }
    if !r.problems.is_empty() {
        let _ = writeln!(
            out,
            "\nPROBLEMS in the input ({}): the figures above cover only what could be read",
            r.problems.len()
        );
        for p in &r.problems {
            let _ = writeln!(out, "  {p}");
        }
    }
    let _ = writeln!(out, "\nverdict: {}", r.verdict);
    out
}

fn ratio(a: f64, b: f64) -> String {
    if a == 0.0 || !a.is_finite() || !b.is_finite() { "-".into() } else { format!("{:.3}", b / a) }
}

/// Two reports side by side: A, B and B/A.
pub fn render_compare(a: &Report, b: &Report) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "turret report --compare\n  A: {} ({}, {})\n  B: {} ({}, {})\n",
        a.run_dir, a.summary.source, a.summary.law, b.run_dir, b.summary.source, b.summary.law
    );
    let row = |out: &mut String, label: &str, x: f64, y: f64, fmt: &dyn Fn(f64) -> String| {
        let _ = writeln!(out, "  {:<28}{:>16}{:>16}{:>10}", label, fmt(x), fmt(y), ratio(x, y));
    };
    let _ = writeln!(out, "  {:<28}{:>16}{:>16}{:>10}", "", "A", "B", "B/A");
    let us = |v: f64| us3(v as u64);
    let order: Vec<&str> = METRICS.iter().map(|(m, _)| *m).collect();
    let mut names: Vec<&String> = a.summary.metrics.keys().chain(b.summary.metrics.keys()).collect();
    names.sort_by_key(|n| (order.iter().position(|o| o == n).unwrap_or(usize::MAX), n.as_str()));
    names.dedup();
    for name in names {
        let (ma, mb) = (a.summary.metrics.get(name), b.summary.metrics.get(name));
        let _ = writeln!(out, "  {name} (us)");
        let pick = |m: Option<&MetricSummary>, f: fn(&MetricSummary) -> u64| m.map_or(f64::NAN, |m| f(m) as f64);
        for (label, f) in [
            ("count", (|m: &MetricSummary| m.count) as fn(&MetricSummary) -> u64),
            ("p50", |m| m.p50),
            ("p90", |m| m.p90),
            ("p99", |m| m.p99),
            ("p99.9", |m| m.p999),
            ("p99.99", |m| m.p9999),
            ("max", |m| m.max),
        ] {
            let fmt: &dyn Fn(f64) -> String =
                if label == "count" { &|v: f64| if v.is_nan() { "-".into() } else { format!("{v}") } } else { &us };
            let fmt2 = |v: f64| if v.is_nan() { "-".to_string() } else { fmt(v) };
            row(&mut out, &format!("    {label}"), pick(ma, f), pick(mb, f), &fmt2);
        }
    }
    let int = |v: f64| format!("{v}");
    let g = |v: f64| fmt_g(v, 6);
    let _ = writeln!(out, "  cycles and counters");
    for (label, fa, fb) in [
        ("cycles", a.summary.cycles, b.summary.cycles),
        ("deadline misses", a.summary.deadline_misses, b.summary.deadline_misses),
        ("stale inputs", a.summary.stale_inputs, b.summary.stale_inputs),
        ("lost records", a.summary.lost_records, b.summary.lost_records),
        ("  ring full", a.summary.lost_ring_full, b.summary.lost_ring_full),
        ("  write failed", a.summary.lost_write_failed, b.summary.lost_write_failed),
        ("rejected states", a.summary.rejected_states, b.summary.rejected_states),
        ("safe commands", a.summary.safe_commands, b.summary.safe_commands),
    ] {
        row(&mut out, &format!("    {label}"), fa as f64, fb as f64, &int);
    }
    let _ = writeln!(out, "  alpha-hat");
    row(&mut out, "    min", a.summary.alpha_hat.min, b.summary.alpha_hat.min, &g);
    row(&mut out, "    max", a.summary.alpha_hat.max, b.summary.alpha_hat.max, &g);
    row(&mut out, "    final", a.summary.alpha_hat.final_value, b.summary.alpha_hat.final_value, &g);
    let _ = writeln!(out, "  tracking");
    let (ta, tb) = (&a.summary.tracking, &b.summary.tracking);
    row(&mut out, "    e1 final (rad)", ta.e1_final, tb.e1_final, &g);
    row(&mut out, "    e2 final (rad)", ta.e2_final, tb.e2_final, &g);
    row(&mut out, "    S_e1 (rad s)", ta.s_e1, tb.s_e1, &g);
    row(&mut out, "    S_e2 (rad s)", ta.s_e2, tb.s_e2, &g);
    let st = |v: Option<f64>| v.unwrap_or(f64::NAN);
    row(&mut out, "    settling e1 (s)", st(ta.settling_e1_s), st(tb.settling_e1_s), &g);
    row(&mut out, "    settling e2 (s)", st(ta.settling_e2_s), st(tb.settling_e2_s), &g);
    let _ = writeln!(out, "\n  A: {}\n  B: {}", a.verdict, b.verdict);
    for (tag, r) in [("A", a), ("B", b)] {
        for p in &r.problems {
            let _ = writeln!(out, "  PROBLEM in {tag}: {p}");
        }
    }
    out
}
