//! Line charts written as both SVG and PNG, shared by `turret report` and `turret sim` (the paper's figures).
//!
//! Text is measured and drawn with the bundled DejaVu Sans through plotters' ab_glyph backend, so a PNG needs
//! no fontconfig or system font. Series with many points are decimated per pixel column (min and max kept),
//! so peaks survive and files stay small. Log axes drop the points they cannot show (<= 0, non-finite).

use anyhow::{Context as _, anyhow};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Once;

/// DejaVu Sans (Bitstream Vera licence, see tools/assets/DejaVuSans-LICENSE.txt).
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers the bundled font under the family names plotters asks for. Idempotent.
pub fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        for family in ["sans-serif", "serif", "monospace"] {
            for style in [FontStyle::Normal, FontStyle::Bold] {
                // The font is a constant, valid TrueType file; a failure would show as missing text only.
                let _ = plotters::style::register_font(family, style, FONT);
            }
        }
    });
}

/// Default bitmap size, readable on a screen and in a document.
pub const DEFAULT_SIZE: (u32, u32) = (1200, 700);

/// A named curve.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    /// Dashed line (e.g. a reference or a bound).
    pub dashed: bool,
    /// A fixed colour (RGB); None takes the next colour of the palette.
    pub color: Option<(u8, u8, u8)>,
}

impl Series {
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self { name: name.into(), points, dashed: false, color: None }
    }

    #[allow(dead_code)] // API for `turret sim`
    pub fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }

    #[allow(dead_code)] // API for `turret sim`
    pub fn color(mut self, rgb: (u8, u8, u8)) -> Self {
        self.color = Some(rgb);
        self
    }
}

/// How an axis' tick values are written.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum TickFormat {
    /// Plain numbers with a few significant digits.
    #[default]
    Auto,
    /// x = 1/(1-p) shown as the percentile p (`90%`, `99.9%`): HdrHistogram's percentile plots.
    PercentileFromInverseTail,
}

/// Where the legend goes; Auto takes the corner with the fewest data points.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum LegendPos {
    #[default]
    Auto,
    UpperLeft,
    UpperRight,
    LowerLeft,
    LowerRight,
}

/// One chart (a panel). Build with [`Panel::new`] and the setters.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    pub log_x: bool,
    pub log_y: bool,
    pub x_ticks: TickFormat,
    /// Horizontal reference lines (label, y), drawn dashed in the legend's colours after the series.
    pub hlines: Vec<(String, f64)>,
    /// Fit the y axis to the series only; reference lines outside it are left out.
    pub hlines_outside_range: bool,
    /// Fixed axis ranges; None fits the data.
    pub x_range: Option<(f64, f64)>,
    pub y_range: Option<(f64, f64)>,
    pub legend: LegendPos,
}

impl Panel {
    pub fn new(title: impl Into<String>, x_label: impl Into<String>, y_label: impl Into<String>) -> Self {
        Self { title: title.into(), x_label: x_label.into(), y_label: y_label.into(), ..Default::default() }
    }

    pub fn series(mut self, s: Vec<Series>) -> Self {
        self.series = s;
        self
    }

    pub fn log_x(mut self, on: bool) -> Self {
        self.log_x = on;
        self
    }

    pub fn log_y(mut self, on: bool) -> Self {
        self.log_y = on;
        self
    }

    pub fn hline(mut self, label: impl Into<String>, y: f64) -> Self {
        self.hlines.push((label.into(), y));
        self
    }

    pub fn legend(mut self, pos: LegendPos) -> Self {
        self.legend = pos;
        self
    }

    /// The y axis fits the series alone (a far-away bound would squash them).
    pub fn y_range_fit_data(mut self) -> Self {
        self.hlines_outside_range = true;
        self
    }

    pub fn x_ticks(mut self, f: TickFormat) -> Self {
        self.x_ticks = f;
        self
    }

    pub fn x_range(mut self, lo: f64, hi: f64) -> Self {
        self.x_range = Some((lo, hi));
        self
    }

    #[allow(dead_code)] // API for `turret sim`
    pub fn y_range(mut self, lo: f64, hi: f64) -> Self {
        self.y_range = Some((lo, hi));
        self
    }
}

/// One chart with several series and a legend, written to `<path_stem>.svg` and `<path_stem>.png`
/// (DEFAULT_SIZE). Returns the two paths.
#[allow(dead_code)] // API for `turret sim`
pub fn line_chart(
    path_stem: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    log_y: bool,
) -> anyhow::Result<Vec<PathBuf>> {
    let panel = Panel::new(title, x_label, y_label).series(series.to_vec()).log_y(log_y);
    write_figure(path_stem, "", &[panel], 1, DEFAULT_SIZE)
}

/// A single [`Panel`] at DEFAULT_SIZE.
pub fn panel_chart(path_stem: &Path, panel: &Panel) -> anyhow::Result<Vec<PathBuf>> {
    write_figure(path_stem, "", std::slice::from_ref(panel), 1, DEFAULT_SIZE)
}

/// Several panels in a grid of `columns` columns (row-major), an optional overall title, written as
/// `<path_stem>.svg` and `<path_stem>.png` of `size` pixels.
pub fn write_figure(
    path_stem: &Path,
    title: &str,
    panels: &[Panel],
    columns: usize,
    size: (u32, u32),
) -> anyhow::Result<Vec<PathBuf>> {
    register_fonts();
    if panels.is_empty() {
        return Err(anyhow!("no panel to draw for {}", path_stem.display()));
    }
    if let Some(dir) = path_stem.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let svg = path_stem.with_extension("svg");
    let png = path_stem.with_extension("png");
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        draw_figure(&root, title, panels, columns).with_context(|| format!("drawing {}", svg.display()))?;
        root.present().map_err(|e| anyhow!("writing {}: {e}", svg.display()))?;
    }
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        draw_figure(&root, title, panels, columns).with_context(|| format!("drawing {}", png.display()))?;
        root.present().map_err(|e| anyhow!("writing {}: {e}", png.display()))?;
    }
    Ok(vec![svg, png])
}

const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

fn draw_figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    panels: &[Panel],
    columns: usize,
) -> anyhow::Result<()> {
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let area = if title.is_empty() {
        root.clone()
    } else {
        root.titled(title, ("sans-serif", 26)).map_err(|e| anyhow!("{e}"))?
    };
    let columns = columns.max(1);
    let rows = panels.len().div_ceil(columns);
    let cells = area.split_evenly((rows, columns));
    for (panel, cell) in panels.iter().zip(cells.iter()) {
        draw_panel_auto(cell, panel)?;
    }
    Ok(())
}

/// The points a panel can show, decimated to about `max_points` per series.
fn visible(panel: &Panel, s: &Series, max_points: usize) -> Vec<(f64, f64)> {
    let pts: Vec<(f64, f64)> = s
        .points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite() && (!panel.log_x || *x > 0.0) && (!panel.log_y || *y > 0.0))
        .collect();
    decimate(&pts, max_points)
}

/// Min/max decimation over `buckets` equal x intervals (points in x order), so a spike stays visible.
/// Returns the input when it is small enough.
pub fn decimate(points: &[(f64, f64)], max_points: usize) -> Vec<(f64, f64)> {
    let buckets = (max_points / 4).max(1);
    if points.len() <= max_points {
        return points.to_vec();
    }
    let per = points.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(buckets * 4);
    for chunk in points.chunks(per) {
        let (mut imin, mut imax) = (0, 0);
        for (i, p) in chunk.iter().enumerate() {
            if p.1 < chunk[imin].1 {
                imin = i;
            }
            if p.1 > chunk[imax].1 {
                imax = i;
            }
        }
        let mut idx = vec![0, imin, imax, chunk.len() - 1];
        idx.sort_unstable();
        idx.dedup();
        out.extend(idx.into_iter().map(|i| chunk[i]));
    }
    out
}

fn data_range(values: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() || !hi.is_finite() {
        return if log { (1.0, 10.0) } else { (0.0, 1.0) };
    }
    if log {
        // Whole decades read best on a log axis; a little room so a curve does not run along the frame.
        let (l, h) = ((lo / 1.2).log10().floor(), (hi * 1.2).log10().ceil());
        (10f64.powf(l), 10f64.powf(h.max(l + 1.0)))
    } else if hi - lo <= f64::EPSILON * hi.abs().max(1.0) {
        let pad = if hi == 0.0 { 1.0 } else { hi.abs() * 0.1 };
        (lo - pad, hi + pad)
    } else {
        let pad = 0.05 * (hi - lo);
        (lo - pad, hi + pad)
    }
}

fn draw_panel_auto<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, panel: &Panel) -> anyhow::Result<()> {
    let (w, _) = area.dim_in_pixel();
    let max_points = (w as usize * 2).max(400);
    let data: Vec<Vec<(f64, f64)>> = panel.series.iter().map(|s| visible(panel, s, max_points)).collect();
    let (x0, x1) = panel.x_range.unwrap_or_else(|| data_range(data.iter().flatten().map(|p| p.0), panel.log_x));
    let ys = data
        .iter()
        .flatten()
        .map(|p| p.1)
        .chain(panel.hlines.iter().filter(|_| !panel.hlines_outside_range).map(|h| h.1));
    let ys: Vec<f64> = ys.filter(|y| y.is_finite() && (!panel.log_y || *y > 0.0)).collect();
    let (y0, y1) = panel.y_range.unwrap_or_else(|| data_range(ys.into_iter(), panel.log_y));
    match (panel.log_x, panel.log_y) {
        (false, false) => draw_panel(area, panel, &data, x0..x1, y0..y1),
        (true, false) => draw_panel(area, panel, &data, (x0..x1).log_scale(), y0..y1),
        (false, true) => draw_panel(area, panel, &data, x0..x1, (y0..y1).log_scale()),
        (true, true) => draw_panel(area, panel, &data, (x0..x1).log_scale(), (y0..y1).log_scale()),
    }
}

/// Tick labels: a few significant digits, no float noise.
pub fn tick_label(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e6).contains(&a) {
        let s = format!("{v:.1e}");
        return s.replace(".0e", "e");
    }
    let decimals = (3 - a.log10().floor() as i32 - 1).clamp(0, 6) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s }
}

/// x = 1/(1-p) as the percentile p.
pub fn percentile_label(x: f64) -> String {
    if x <= 1.0 {
        return "0%".into();
    }
    let p = 100.0 * (1.0 - 1.0 / x);
    let s = if p < 90.0 { format!("{p:.0}") } else { format!("{p:.6}") };
    let s = if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s };
    format!("{s}%")
}

fn draw_panel<DB, XS, YS>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    data: &[Vec<(f64, f64)>],
    xs: XS,
    ys: YS,
) -> anyhow::Result<()>
where
    DB: DrawingBackend,
    XS: AsRangedCoord<Value = f64>,
    YS: AsRangedCoord<Value = f64>,
    XS::CoordDescType: ValueFormatter<f64>,
    YS::CoordDescType: ValueFormatter<f64>,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("{e}");
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 20))
        .margin(12)
        .margin_right(36)
        .x_label_area_size(45)
        .y_label_area_size(75)
        .build_cartesian_2d(xs, ys)
        .map_err(err)?;
    let x_fmt = |v: &f64| match panel.x_ticks {
        TickFormat::Auto => tick_label(*v),
        TickFormat::PercentileFromInverseTail => percentile_label(*v),
    };
    chart
        .configure_mesh()
        .x_desc(panel.x_label.as_str())
        .y_desc(panel.y_label.as_str())
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&|v: &f64| tick_label(*v))
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .x_labels(10)
        .y_labels(8)
        .draw()
        .map_err(err)?;
    let mut palette = PALETTE.iter().cycle();
    for (s, pts) in panel.series.iter().zip(data) {
        let color = match s.color {
            Some((r, g, b)) => RGBColor(r, g, b),
            None => *palette.next().unwrap_or(&BLACK),
        };
        let style = color.stroke_width(2);
        let anno = if s.dashed {
            chart.draw_series(DashedLineSeries::new(pts.iter().copied(), 8, 5, style)).map_err(err)?
        } else {
            chart.draw_series(LineSeries::new(pts.iter().copied(), style)).map_err(err)?
        };
        anno.label(s.name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3)));
    }
    let (xr0, xr1) = {
        let r = chart.x_range();
        (r.start, r.end)
    };
    for (i, (label, y)) in panel.hlines.iter().enumerate() {
        let yr = chart.y_range();
        if !y.is_finite() || (panel.log_y && *y <= 0.0) || *y < yr.start.min(yr.end) || *y > yr.start.max(yr.end) {
            continue;
        }
        let color = [RGBColor(0, 0, 0), RGBColor(200, 0, 0), RGBColor(120, 120, 120)][i % 3];
        chart
            .draw_series(DashedLineSeries::new([(xr0, *y), (xr1, *y)], 10, 6, color.stroke_width(2)))
            .map_err(err)?
            .label(label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3)));
    }
    if !panel.series.is_empty() || !panel.hlines.is_empty() {
        let pos = legend_position(panel, data, (xr0, xr1), chart.y_range());
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .label_font(("sans-serif", 14))
            .position(pos)
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// The panel's legend corner; Auto: the corner (a quarter of each axis) holding the fewest points.
fn legend_position(
    panel: &Panel,
    data: &[Vec<(f64, f64)>],
    xr: (f64, f64),
    yr: std::ops::Range<f64>,
) -> SeriesLabelPosition {
    let norm = |v: f64, lo: f64, hi: f64, log: bool| {
        if log { (v.ln() - lo.ln()) / (hi.ln() - lo.ln()) } else { (v - lo) / (hi - lo) }
    };
    let corners = [
        (LegendPos::UpperRight, SeriesLabelPosition::UpperRight),
        (LegendPos::UpperLeft, SeriesLabelPosition::UpperLeft),
        (LegendPos::LowerRight, SeriesLabelPosition::LowerRight),
        (LegendPos::LowerLeft, SeriesLabelPosition::LowerLeft),
    ];
    if let Some((_, p)) = corners.iter().find(|(l, _)| *l == panel.legend) {
        return p.clone();
    }
    let mut counts = [0usize; 4];
    for &(x, y) in data.iter().flatten() {
        let u = norm(x, xr.0, xr.1, panel.log_x);
        let v = norm(y, yr.start, yr.end, panel.log_y);
        let (right, left, top, bottom) = (u > 0.6, u < 0.4, v > 0.65, v < 0.35);
        for (i, hit) in [right && top, left && top, right && bottom, left && bottom].into_iter().enumerate() {
            counts[i] += usize::from(hit);
        }
    }
    // Ties keep the order above (upper right first).
    let best = (0..4).min_by_key(|&i| counts[i]).unwrap_or(0);
    corners[best].1.clone()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_the_spike_and_the_ends() {
        let mut pts: Vec<(f64, f64)> = (0..100_000).map(|i| (i as f64, 0.0)).collect();
        pts[54_321].1 = 7.0;
        let d = decimate(&pts, 1000);
        assert!(d.len() <= 1000, "{}", d.len());
        assert!(d.contains(&(54_321.0, 7.0)));
        assert_eq!(d.first(), pts.first());
        assert_eq!(d.last(), pts.last());
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0));
    }

    #[test]
    fn labels() {
        assert_eq!(percentile_label(1.0), "0%");
        assert_eq!(percentile_label(10.0), "90%");
        assert_eq!(percentile_label(1000.0), "99.9%");
        assert_eq!(percentile_label(10_000.0), "99.99%");
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(1500.0), "1500");
        assert_eq!(tick_label(1e-6), "1e-6");
    }

    #[test]
    fn writes_svg_and_png_with_the_series_names() {
        let dir = std::env::temp_dir().join(format!("turret-plot-test-{}", std::process::id()));
        let stem = dir.join("demo");
        let s1 = Series::new("alpha curve", (0..500).map(|i| (i as f64 * 0.01, (i as f64 * 0.01).sin())).collect());
        let s2 = Series::new("beta curve", (0..500).map(|i| (i as f64 * 0.01, 0.5)).collect()).dashed();
        let files = line_chart(&stem, "demo chart", "t (s)", "y", &[s1, s2], false).unwrap();
        let svg = std::fs::read_to_string(&files[0]).unwrap();
        assert!(svg.contains("alpha curve") && svg.contains("beta curve") && svg.contains("demo chart"));
        let png = std::fs::read(&files[1]).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let log = Panel::new("log", "p", "v").series(vec![Series::new("s", vec![(1.0, 1.0), (1e4, 50.0)])]);
        let log = log.log_x(true).log_y(true).x_ticks(TickFormat::PercentileFromInverseTail).hline("T", 20.0);
        panel_chart(&dir.join("log"), &log).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }
}
