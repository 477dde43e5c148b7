//! The campaign's figures: histograms of S_e, the most influential drawn value against the ultimate error,
//! and the outcome maps over the two actuator limits and over the timing-fault rate. Scatter plots are drawn
//! here (plot.rs draws lines); both write SVG and PNG with the bundled font.

use crate::plot::{self, Panel, Series};
use anyhow::anyhow;
use plotters::prelude::*;
use std::path::Path;

/// One colour group of a scatter plot.
pub struct Group {
    pub name: String,
    pub color: RGBColor,
    pub points: Vec<(f64, f64)>,
}

pub const BOUNDED: RGBColor = RGBColor(44, 160, 44);
pub const UNBOUNDED: RGBColor = RGBColor(255, 127, 14);
pub const DIVERGED: RGBColor = RGBColor(214, 39, 40);

fn bounds(v: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v.filter(|x| x.is_finite() && (!log || *x > 0.0)) {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if !lo.is_finite() {
        return if log { (0.1, 10.0) } else { (0.0, 1.0) };
    }
    if log {
        (lo / 1.3, hi * 1.3)
    } else {
        let pad = ((hi - lo) * 0.05).max(1e-12);
        (lo - pad, hi + pad)
    }
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    labels: (&str, &str),
    log: (bool, bool),
    groups: &[Group],
) -> anyhow::Result<()> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("{e}");
    root.fill(&WHITE).map_err(e)?;
    let all = || groups.iter().flat_map(|g| g.points.iter().copied());
    let (x0, x1) = bounds(all().map(|p| p.0), log.0);
    let (y0, y1) = bounds(all().map(|p| p.1), log.1);
    let mut b = ChartBuilder::on(&root);
    b.caption(title, ("sans-serif", 24)).margin(15).x_label_area_size(45).y_label_area_size(75);
    macro_rules! body {
        ($chart:expr) => {{
            let mut chart = $chart;
            chart
                .configure_mesh()
                .x_desc(labels.0)
                .y_desc(labels.1)
                .x_label_formatter(&|v| plot::tick_label(*v))
                .y_label_formatter(&|v| plot::tick_label(*v))
                .draw()
                .map_err(e)?;
            for g in groups {
                let pts =
                    g.points.iter().copied().filter(|(x, y)| {
                        x.is_finite() && y.is_finite() && (!log.0 || *x > 0.0) && (!log.1 || *y > 0.0)
                    });
                let color = g.color;
                chart
                    .draw_series(pts.map(|p| Circle::new(p, 3, color.mix(0.7).filled())))
                    .map_err(e)?
                    .label(format!("{} ({})", g.name, g.points.len()))
                    .legend(move |(x, y)| Circle::new((x + 8, y), 4, color.filled()));
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(e)?;
        }};
    }
    match log {
        (true, true) => body!(b.build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale()).map_err(e)?),
        (true, false) => body!(b.build_cartesian_2d((x0..x1).log_scale(), y0..y1).map_err(e)?),
        (false, true) => body!(b.build_cartesian_2d(x0..x1, (y0..y1).log_scale()).map_err(e)?),
        (false, false) => body!(b.build_cartesian_2d(x0..x1, y0..y1).map_err(e)?),
    }
    root.present().map_err(e)?;
    Ok(())
}

/// A scatter plot as `<stem>.svg` and `<stem>.png`.
pub fn scatter(
    stem: &Path,
    title: &str,
    labels: (&str, &str),
    log: (bool, bool),
    groups: &[Group],
) -> anyhow::Result<()> {
    plot::register_fonts();
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    draw(SVGBackend::new(&svg, plot::DEFAULT_SIZE).into_drawing_area(), title, labels, log, groups)?;
    draw(BitMapBackend::new(&png, plot::DEFAULT_SIZE).into_drawing_area(), title, labels, log, groups)?;
    Ok(())
}

/// A histogram of log10(values) per series, as step lines (the shared line chart).
pub fn log_histogram(stem: &Path, title: &str, x_label: &str, series: &[(&str, Vec<f64>)]) -> anyhow::Result<()> {
    let logs: Vec<Vec<f64>> = series
        .iter()
        .map(|(_, v)| v.iter().filter(|x| **x > 0.0 && x.is_finite()).map(|x| x.log10()).collect())
        .collect();
    let lo = logs.iter().flatten().copied().fold(f64::INFINITY, f64::min);
    let hi = logs.iter().flatten().copied().fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if lo.is_finite() && hi > lo { (lo, hi) } else { (lo.min(0.0), lo.max(0.0) + 1.0) };
    let bins = 40;
    let w = (hi - lo) / bins as f64;
    let mut out = Vec::new();
    for ((name, _), l) in series.iter().zip(&logs) {
        let mut counts = vec![0u64; bins];
        for x in l {
            counts[(((x - lo) / w) as usize).min(bins - 1)] += 1;
        }
        let mut pts = vec![(10f64.powf(lo), 0.0)];
        for (i, c) in counts.iter().enumerate() {
            let (a, b) = (10f64.powf(lo + i as f64 * w), 10f64.powf(lo + (i + 1) as f64 * w));
            pts.extend([(a, *c as f64), (b, *c as f64)]);
        }
        pts.push((10f64.powf(hi), 0.0));
        out.push(Series::new(*name, pts));
    }
    let panel = Panel::new(title, x_label, "scenarios per bin").series(out).log_x(true);
    plot::panel_chart(stem, &panel)?;
    Ok(())
}

/// Fraction bounded per bin of a drawn value, one line per campaign label.
pub fn fraction_line(stem: &Path, title: &str, x_label: &str, series: Vec<Series>) -> anyhow::Result<()> {
    let panel = Panel::new(title, x_label, "fraction bounded").series(series).y_range(0.0, 1.05);
    plot::panel_chart(stem, &panel)?;
    Ok(())
}
