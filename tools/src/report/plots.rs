//! The plots of a run, SVG and PNG, into the run directory: latency percentile distribution (HdrHistogram
//! style), latency over time (per-interval p99 and max), the trajectories with alpha-hat, and the errors
//! around parameter changes when a run has any.

use super::build::Report;
use super::load::{METRICS, RunData};
use crate::plot::{LegendPos, Panel, Series, TickFormat, panel_chart, write_figure};
use std::path::PathBuf;

fn ordered_metrics(run: &RunData) -> Vec<&str> {
    METRICS.iter().map(|(m, _)| *m).filter(|m| run.metrics.contains_key(*m)).collect()
}

pub fn write_run_plots(run: &RunData, report: &Report) -> anyhow::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    let period_us = report.summary.period_ns as f64 * 1e-3;
    let metrics = ordered_metrics(run);

    if !metrics.is_empty() {
        // HdrHistogram's percentile plot: x = 1/(1-p), the value at p; the last point is the max at 1-1/N.
        let mut series = Vec::new();
        for name in &metrics {
            let h = &run.metrics[*name].hist;
            if h.is_empty() {
                continue;
            }
            let n = h.len() as f64;
            let mut pts: Vec<(f64, f64)> = h
                .iter_quantiles(5)
                .map(|v| (v.quantile_iterated_to(), v.value_iterated_to() as f64 * 1e-3))
                .filter(|(q, _)| *q < 1.0 - 1.0 / n)
                .map(|(q, v)| (1.0 / (1.0 - q), v))
                .collect();
            pts.push((n, h.max() as f64 * 1e-3));
            series.push(Series::new(*name, pts));
        }
        let n_max = series.iter().flat_map(|s| s.points.iter().map(|p| p.0)).fold(10.0, f64::max);
        let panel = Panel::new("latency by percentile", "percentile", "latency (us)")
            .series(series)
            .x_range(1.0, 10f64.powf(n_max.log10().ceil()))
            .log_x(true)
            .log_y(true)
            .x_ticks(TickFormat::PercentileFromInverseTail)
            .legend(LegendPos::UpperLeft)
            .hline(format!("deadline T = {} us", crate::plot::tick_label(period_us)), period_us);
        files.extend(panel_chart(&run.dir.join("latency_percentiles"), &panel)?);

        let panels: Vec<Panel> = metrics
            .iter()
            .map(|name| {
                let m = &run.metrics[*name];
                // Each interval's figure held over the interval.
                let steps = |f: fn(&super::load::IntervalPoint) -> u64| {
                    m.intervals
                        .iter()
                        .flat_map(|i| [(i.t_s, f(i) as f64 * 1e-3), (i.t_s + i.duration_s, f(i) as f64 * 1e-3)])
                        .collect::<Vec<_>>()
                };
                let (p99, max) = (steps(|i| i.p99_ns), steps(|i| i.max_ns));
                Panel::new(format!("{name} per interval"), "t (s)", "latency (us)")
                    .series(vec![Series::new(format!("{name} p99"), p99), Series::new(format!("{name} max"), max)])
                    .log_y(true)
                    .hline("deadline T", period_us)
            })
            .collect();
        let size = (1400, 350 * metrics.len().div_ceil(2) as u32 + 60);
        files.extend(write_figure(&run.dir.join("latency_over_time"), "latency over time", &panels, 2, size)?);
    }

    if let Some(trace) = run.trace.as_ref().filter(|t| !t.rows.is_empty()) {
        let rows = &trace.rows;
        let col = |f: fn(&turret_telemetry::TraceRow) -> f64| rows.iter().map(|r| (r.t_s, f(r))).collect::<Vec<_>>();
        let panels = vec![
            Panel::new("turret error e1", "t (s)", "e1 (rad)").series(vec![Series::new("e1", col(|r| r.x[0]))]),
            Panel::new("barrel error e2", "t (s)", "e2 (rad)").series(vec![Series::new("e2", col(|r| r.x[2]))]),
            Panel::new("measured angles", "t (s)", "theta_hat (rad)").series(vec![
                Series::new("theta_hat1", col(|r| r.theta_hat_rad[0])),
                Series::new("theta_hat2", col(|r| r.theta_hat_rad[1])),
            ]),
            Panel::new("alpha-hat", "t (s)", "alpha_hat")
                .series(vec![Series::new("alpha_hat", col(|r| r.alpha_hat))])
                .hline("bound", report.summary.alpha_hat.bound)
                .y_range_fit_data(),
            Panel::new("turret voltage", "t (s)", "u_m (V)").series(vec![Series::new("u_m", col(|r| r.u_v[0]))]),
            Panel::new("barrel voltage", "t (s)", "u_c (V)").series(vec![Series::new("u_c", col(|r| r.u_v[1]))]),
        ];
        let title = format!("trajectories ({}, {})", report.summary.source, report.summary.law);
        files.extend(write_figure(&run.dir.join("trajectories"), &title, &panels, 2, (1400, 1100))?);
        if let Some(f) = changes_figure(run, report, rows)? {
            files.extend(f);
        }
    }
    Ok(files)
}

/// With parameter changes (`turret set`, `[[schedule]]`): e1, e2 and alpha-hat from 1 s before the first
/// change to 4 s after the last (a smooth step set now may start later), each change a dashed vertical line,
/// into `changes.svg/png`.
fn changes_figure(
    run: &RunData,
    report: &Report,
    rows: &[turret_telemetry::TraceRow],
) -> anyhow::Result<Option<Vec<PathBuf>>> {
    // Only what changed the run: a refused live change changed nothing.
    let events: Vec<_> =
        report.summary.events.iter().filter(|e| e.kind == turret_telemetry::FaultKind::Change).collect();
    let (Some(first), Some(last)) = (events.first(), events.last()) else { return Ok(None) };
    let (lo, hi) = (first.t_s - 1.0, last.t_s + 4.0);
    let window: Vec<_> = rows.iter().filter(|r| r.t_s >= lo && r.t_s <= hi).collect();
    if window.is_empty() {
        return Ok(None);
    }
    let col = |f: fn(&turret_telemetry::TraceRow) -> f64| window.iter().map(|r| (r.t_s, f(r))).collect::<Vec<_>>();
    let panel = |title: &str, y: &str, name: &str, pts: Vec<(f64, f64)>| {
        let (y0, y1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
        let mut series = vec![Series::new(name, pts)];
        for (i, e) in events.iter().enumerate() {
            let label = if i == 0 { "change".to_string() } else { format!("change {}", i + 1) };
            series.push(Series::new(label, vec![(e.t_s, y0), (e.t_s, y1)]).dashed());
        }
        Panel::new(title, "t (s)", y).series(series).x_range(lo, hi)
    };
    let panels = vec![
        panel("turret error e1", "e1 (rad)", "e1", col(|r| r.x[0])),
        panel("barrel error e2", "e2 (rad)", "e2", col(|r| r.x[2])),
        panel("alpha-hat", "alpha_hat", "alpha_hat", col(|r| r.alpha_hat)),
        panel("turret voltage", "u_m (V)", "u_m", col(|r| r.u_v[0])),
    ];
    let title = format!("around the parameter changes ({}, {})", report.summary.source, report.summary.law);
    Ok(Some(write_figure(&run.dir.join("changes"), &title, &panels, 2, (1400, 750))?))
}
