//! What a campaign writes: `campaign.json` (its identity), `sweep.csv` (one row per scenario, numbers in
//! round-trip precision), `summary.json` (counts, quantiles, worst, influence), reproducer configurations
//! and plots. Everything is a function of the campaign and its rows sorted by id, so the merge of shards
//! writes what the unsharded run writes.

use super::draw::{self, Scenario, SteadyStateV};
use super::metrics::{METRIC_COLUMNS, Metrics, Outcome};
use super::plots::{self, Group};
use super::spec::Spec;
use crate::plot::Series;
use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The identity of a campaign (or of one shard of it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CampaignFile {
    /// The sweep file in force (after command-line overrides), as TOML.
    pub sweep: String,
    /// Peak |u_m|, |u_c| of the nominal run in steady state, V: the actuator limits are relative to these.
    pub u_ss_v: SteadyStateV,
    /// `[I, N]` for `--shard I/N`, absent for a whole campaign.
    pub shard: Option<[u64; 2]>,
}

/// What `turret sweep` writes into its directory.
pub const RUN_OUTPUTS: &[&str] =
    &["campaign.json", "sweep.csv", "summary.json", "throughput.json", "scenarios", "plots"];
/// What `turret sweep merge` writes (and `--overwrite` replaces).
pub const MERGE_OUTPUTS: &[&str] = &["campaign.json", "sweep.csv", "summary.json", "scenarios", "plots"];

/// The campaign.json of `dir`, `None` if it has none; an unreadable one is an error naming the file.
pub fn read_campaign(dir: &Path) -> anyhow::Result<Option<CampaignFile>> {
    let path = dir.join("campaign.json");
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(crate::UsageError(format!("{}: {e}", path.display())).into()),
    };
    let c = serde_json::from_str(&text).map_err(|e| crate::UsageError(format!("{}: {e}", path.display())))?;
    Ok(Some(c))
}

pub fn write_campaign(dir: &Path, campaign: &CampaignFile) -> anyhow::Result<()> {
    let path = dir.join("campaign.json");
    std::fs::write(&path, serde_json::to_string_pretty(campaign)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Removes those of `names` (files or directories) that `dir` holds, and nothing else.
pub fn remove_outputs(dir: &Path, names: &[&str]) -> anyhow::Result<()> {
    for name in names {
        let p = dir.join(name);
        let r = if p.is_dir() { std::fs::remove_dir_all(&p) } else { std::fs::remove_file(&p) };
        match r {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(e).with_context(|| format!("cannot remove {}", p.display()));
            }
            _ => {}
        }
    }
    Ok(())
}

/// One scenario's row.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub id: u64,
    /// Drawn values in column order (the names are the header's).
    pub values: Vec<f64>,
    pub kinds: [String; 2],
    pub metrics: Metrics,
}

impl Row {
    pub fn new(s: &Scenario, metrics: Metrics) -> Row {
        Row {
            id: s.id,
            values: s.values.iter().map(|(_, v)| *v).collect(),
            kinds: [s.kinds[0].as_str().to_string(), s.kinds[1].as_str().to_string()],
            metrics,
        }
    }

    /// The row's `sweep.csv` fields, in [`header`] order.
    pub fn record(&self) -> Vec<String> {
        let mut f = vec![self.id.to_string()];
        f.extend(self.values.iter().map(|v| v.to_string()));
        f.extend(self.kinds.iter().cloned());
        f.extend(self.metrics.to_fields());
        f
    }

    /// Reads the fields written by [`record`](Self::record) under a header with `n_values` drawn columns;
    /// the error names the column.
    pub fn from_record(names: &[String], f: &[&str]) -> Result<Row, String> {
        let n_values = names.len();
        if f.len() != 3 + n_values + METRIC_COLUMNS.len() {
            return Err(format!("{} fields, the header has {}", f.len(), 3 + n_values + METRIC_COLUMNS.len()));
        }
        let id = f[0].parse::<u64>().map_err(|_| format!("column `id`: {:?}", f[0]))?;
        let values = (0..n_values)
            .map(|i| f[1 + i].parse::<f64>().map_err(|_| format!("column `{}`: {:?}", names[i], f[1 + i])))
            .collect::<Result<Vec<_>, _>>()?;
        let kinds = [f[1 + n_values].to_string(), f[2 + n_values].to_string()];
        let metrics = Metrics::from_fields(&f[3 + n_values..])?;
        Ok(Row { id, values, kinds, metrics })
    }

    /// What the summary and the plots keep of the row (the rest is in `sweep.csv` only).
    pub fn brief(&self) -> Brief {
        let m = &self.metrics;
        Brief {
            id: self.id,
            values: self.values.clone().into_boxed_slice(),
            outcome: m.outcome,
            figures: FIGURES.map(|(_, get)| get(m)),
            diverged_at_s: m.diverged_at_s,
            diverged_quantity: m.diverged_quantity.clone(),
        }
    }
}

type Get = fn(&Metrics) -> f64;

/// The figures whose quantiles summary.json gives, in its order.
const FIGURES: [(&str, Get); 8] = [
    ("S_e1", |m| m.s_e1),
    ("S_e2", |m| m.s_e2),
    ("max_abs_e1_after_settle_rad", |m| m.max_abs_e1_after_settle_rad),
    ("max_abs_e2_after_settle_rad", |m| m.max_abs_e2_after_settle_rad),
    ("worst_abs_e_after_settle_rad", |m| m.worst_after_settle_rad()),
    ("alpha_hat_peak", |m| m.alpha_hat_peak),
    ("u_m_peak_v", |m| m.u_m_peak_v),
    ("u_c_peak_v", |m| m.u_c_peak_v),
];
const S_E1: usize = 0;
const S_E2: usize = 1;
const WORST: usize = 4;

/// The part of a row the summary needs: its drawn values, outcome and the summarised figures. A campaign
/// keeps one per scenario (about 8 bytes per drawn value plus ~150), and streams the rest to `sweep.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct Brief {
    pub id: u64,
    pub values: Box<[f64]>,
    pub outcome: Outcome,
    figures: [f64; 8],
    diverged_at_s: Option<f64>,
    diverged_quantity: Option<String>,
}

impl Brief {
    fn worst_after_settle_rad(&self) -> f64 {
        self.figures[WORST]
    }
}

pub fn header(value_names: &[String]) -> Vec<String> {
    let mut h = vec!["id".to_string()];
    h.extend(value_names.iter().cloned());
    h.extend(["reference1_kind".to_string(), "reference2_kind".to_string()]);
    h.extend(METRIC_COLUMNS.iter().map(|s| s.to_string()));
    h
}

/// The drawn-value names of a `sweep.csv` header (the columns between `id` and the reference kinds).
fn names_of_header(head: &[String]) -> Option<Vec<String>> {
    let n_metrics = METRIC_COLUMNS.len();
    if head.len() < 3 + n_metrics || head[0] != "id" || header(&head[1..head.len() - 2 - n_metrics]) != head {
        return None;
    }
    Some(head[1..head.len() - 2 - n_metrics].to_vec())
}

/// `sweep.csv` written row by row as the scenarios finish (in id order), flushed now and then, so a killed
/// run leaves every row it wrote but the last, and a rerun resumes after them.
pub struct CsvSink {
    w: csv::Writer<std::fs::File>,
    path: PathBuf,
    last_flush: Instant,
}

impl CsvSink {
    /// A new file with its header.
    pub fn create(path: &Path, value_names: &[String]) -> anyhow::Result<CsvSink> {
        let file = std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        let mut sink =
            CsvSink { w: csv::Writer::from_writer(file), path: path.to_path_buf(), last_flush: Instant::now() };
        sink.w.write_record(header(value_names)).with_context(|| format!("cannot write {}", path.display()))?;
        Ok(sink)
    }

    /// Appends to a file that [`CsvSource::resume`] has cut after its last whole row.
    pub fn append(path: &Path) -> anyhow::Result<CsvSink> {
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(path)
            .with_context(|| format!("cannot append to {}", path.display()))?;
        Ok(CsvSink { w: csv::Writer::from_writer(file), path: path.to_path_buf(), last_flush: Instant::now() })
    }

    pub fn write(&mut self, row: &Row) -> anyhow::Result<()> {
        self.w.write_record(row.record()).with_context(|| format!("cannot write {}", self.path.display()))?;
        if self.last_flush.elapsed().as_secs_f64() >= 1.0 {
            self.flush()?;
        }
        Ok(())
    }

    pub fn flush(&mut self) -> anyhow::Result<()> {
        self.last_flush = Instant::now();
        self.w.flush().with_context(|| format!("cannot write {}", self.path.display()))
    }
}

/// A `sweep.csv` read row by row; errors name the file, the line and the column.
pub struct CsvSource {
    r: csv::Reader<std::fs::File>,
    path: PathBuf,
    pub names: Vec<String>,
    record: csv::StringRecord,
    line: u64,
}

impl CsvSource {
    pub fn open(path: &Path) -> anyhow::Result<CsvSource> {
        let file = std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
        let mut r = csv::ReaderBuilder::new().flexible(true).from_reader(file);
        let head: Vec<String> = r.headers()?.iter().map(str::to_string).collect();
        let names = names_of_header(&head).with_context(|| format!("{}: not a sweep.csv header", path.display()))?;
        Ok(CsvSource { r, path: path.to_path_buf(), names, record: csv::StringRecord::new(), line: 1 })
    }

    /// The next row, `None` at the end.
    pub fn next_row(&mut self) -> anyhow::Result<Option<Row>> {
        self.line += 1;
        let bad = |line: u64, what: String| anyhow::anyhow!("{}: line {line}: {what}", self.path.display());
        if !self.r.read_record(&mut self.record).map_err(|e| bad(self.line, e.to_string()))? {
            return Ok(None);
        }
        let f: Vec<&str> = self.record.iter().collect();
        Row::from_record(&self.names, &f).map(Some).map_err(|e| bad(self.line, e))
    }

    /// The whole rows of a killed run's `sweep.csv` whose ids are `ids` in order, each given to `keep`; the
    /// file is cut after the last of them (a torn last line goes). Returns how many were kept, or an error if
    /// the file holds other columns than `names`.
    pub fn resume(path: &Path, names: &[String], ids: &[u64], mut keep: impl FnMut(Row)) -> anyhow::Result<usize> {
        let mut src = CsvSource::open(path)?;
        if src.names != names {
            bail!("{}: columns differ from this campaign's", path.display());
        }
        let len = std::fs::metadata(path)?.len();
        let mut end = src.r.position().byte();
        let mut kept = 0;
        while kept < ids.len() {
            let Ok(Some(row)) = src.next_row() else { break };
            // A whole record ends with its newline; a torn last one may parse but has none.
            let next = src.r.position().byte();
            if row.id != ids[kept] || (next >= len && !ends_with_newline(path, next)?) {
                break;
            }
            end = next;
            kept += 1;
            keep(row);
        }
        let file = std::fs::OpenOptions::new().write(true).open(path)?;
        file.set_len(end).with_context(|| format!("cannot cut {}", path.display()))?;
        Ok(kept)
    }
}

fn ends_with_newline(path: &Path, end: u64) -> anyhow::Result<bool> {
    use std::io::{Read, Seek, SeekFrom};
    if end == 0 {
        return Ok(false);
    }
    let mut f = std::fs::File::open(path)?;
    f.seek(SeekFrom::Start(end - 1))?;
    let mut b = [0u8; 1];
    f.read_exact(&mut b)?;
    Ok(b[0] == b'\n')
}

/// Nearest-rank quantiles of the finite values.
fn quantiles(mut v: Vec<f64>) -> BTreeMap<String, f64> {
    v.retain(|x| x.is_finite());
    v.sort_by(f64::total_cmp);
    let mut q = BTreeMap::new();
    if v.is_empty() {
        return q;
    }
    for (name, p) in [("p0", 0.0), ("p10", 0.1), ("p50", 0.5), ("p90", 0.9), ("p99", 0.99), ("p100", 1.0)] {
        let i = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
        q.insert(name.to_string(), v[i]);
    }
    q
}

/// Average ranks (ties share their mean rank), for Spearman's correlation.
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && v[idx[j + 1]] == v[idx[i]] {
            j += 1;
        }
        for k in i..=j {
            r[idx[k]] = 0.5 * (i + j) as f64 + 1.0;
        }
        i = j + 1;
    }
    r
}

fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa > 0.0 && sbb > 0.0 { sab / (saa * sbb).sqrt() } else { 0.0 }
}

/// The score a scenario is ranked by: divergence worst (earliest first), then the ultimate error.
fn badness(r: &Brief) -> f64 {
    match r.outcome {
        Outcome::Diverged => 1e300 - r.diverged_at_s.unwrap_or(0.0),
        _ => r.worst_after_settle_rad(),
    }
}

#[derive(Debug, Serialize)]
struct Influence {
    drawn: String,
    /// Spearman's rank correlation of the drawn value with the ultimate error (divergences ranked worst).
    spearman_vs_ultimate_error: f64,
    /// Fraction bounded in each fifth of the scenarios ordered by this value: [min, max, fraction].
    bounded_by_quintile: Vec<[f64; 3]>,
}

#[derive(Debug, Serialize)]
struct Worst {
    id: u64,
    outcome: Outcome,
    worst_abs_e_after_settle_rad: f64,
    diverged_at_s: Option<f64>,
    diverged_quantity: Option<String>,
    config: String,
}

fn reproducer_name(id: u64) -> String {
    format!("scenarios/scenario-{id:06}.toml")
}

pub struct Written {
    pub headline: String,
    pub worst: Vec<(u64, String)>,
}

/// Writes summary.json, the reproducers and (unless `no_plots`) the plots of a campaign whose rows (in id
/// order, as `sweep.csv` holds them) `briefs` summarise. A function of the campaign and its rows only, so the
/// merge of shards writes what the unsharded run writes.
pub fn write_summary(
    dir: &Path,
    spec: &Spec,
    campaign: &CampaignFile,
    names: &[String],
    rows: &[Brief],
    interrupted: bool,
    no_plots: bool,
) -> anyhow::Result<Written> {
    debug_assert!(rows.windows(2).all(|w| w[0].id < w[1].id));
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;

    let m = rows.len();
    let count = |o: Outcome| rows.iter().filter(|r| r.outcome == o).count();
    let (bounded, unbounded, diverged) = (count(Outcome::Bounded), count(Outcome::Unbounded), count(Outcome::Diverged));
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| badness(&rows[b]).total_cmp(&badness(&rows[a])).then(rows[a].id.cmp(&rows[b].id)));
    let k = spec.campaign.worst;
    let mut repro: Vec<usize> = order.iter().copied().take(k).collect();
    repro.extend(order.iter().copied().skip(k).filter(|&i| rows[i].outcome != Outcome::Bounded));
    let scen_dir = dir.join("scenarios");
    if scen_dir.exists() {
        std::fs::remove_dir_all(&scen_dir).with_context(|| format!("cannot clear {}", scen_dir.display()))?;
    }
    std::fs::create_dir_all(&scen_dir)?;
    for &i in &repro {
        let s = draw::scenario(spec, campaign.u_ss_v, rows[i].id);
        let text = format!(
            "# Scenario {id} of the turret sweep campaign with seed {seed}: outcome {o}.\n\
             # `turret sim --config THIS_FILE --out DIR` reproduces its sweep.csv row (DIR/metrics.json): the file\n\
             # carries the duration (run.duration_s), the law, the rate (rt.period_ns) and the seeds; the delay is\n\
             # turret sim's default, one sample, as in the campaign.\n{}",
            s.config.to_toml_string(),
            id = rows[i].id,
            seed = spec.campaign.seed,
            o = rows[i].outcome.as_str()
        );
        std::fs::write(dir.join(reproducer_name(rows[i].id)), text)?;
    }

    let non_div: Vec<&Brief> = rows.iter().filter(|r| r.outcome != Outcome::Diverged).collect();
    let mut q = BTreeMap::new();
    for (j, (name, _)) in FIGURES.iter().enumerate() {
        q.insert(*name, quantiles(non_div.iter().map(|r| r.figures[j]).collect()));
    }

    let score: Vec<f64> = rows.iter().map(badness).collect();
    let score_rank = ranks(&score);
    let mut influence: Vec<Influence> = names
        .iter()
        .enumerate()
        .map(|(j, name)| {
            let v: Vec<f64> = rows.iter().map(|r| r.values[j]).collect();
            let rho = if m > 2 { pearson(&ranks(&v), &score_rank) } else { 0.0 };
            let mut idx: Vec<usize> = (0..m).collect();
            idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]).then(a.cmp(&b)));
            let bins = if m >= 5 { 5 } else { 1 };
            let quint = (0..bins)
                .filter_map(|b| {
                    let part = &idx[b * m / bins..(b + 1) * m / bins];
                    let first = part.first()?;
                    let last = part.last()?;
                    let ok = part.iter().filter(|&&i| rows[i].outcome == Outcome::Bounded).count();
                    Some([v[*first], v[*last], ok as f64 / part.len() as f64])
                })
                .collect();
            Influence { drawn: name.clone(), spearman_vs_ultimate_error: rho, bounded_by_quintile: quint }
        })
        .collect();
    influence.sort_by(|a, b| {
        b.spearman_vs_ultimate_error.abs().total_cmp(&a.spearman_vs_ultimate_error.abs()).then(a.drawn.cmp(&b.drawn))
    });

    let headline = format!("{bounded} of {m} bounded ({unbounded} unbounded, {diverged} diverged)");
    let worst: Vec<Worst> = order
        .iter()
        .take(k)
        .map(|&i| {
            let r = &rows[i];
            Worst {
                id: r.id,
                outcome: r.outcome,
                worst_abs_e_after_settle_rad: r.worst_after_settle_rad(),
                diverged_at_s: r.diverged_at_s,
                diverged_quantity: r.diverged_quantity.clone(),
                config: reproducer_name(r.id),
            }
        })
        .collect();
    let summary = serde_json::json!({
        "headline": headline,
        "scenarios": m,
        "of_campaign": spec.campaign.count,
        "interrupted": interrupted,
        "bounded": bounded,
        "unbounded": unbounded,
        "diverged": diverged,
        "law": spec.campaign.law.as_str(),
        "alpha_hat_under_saturation": spec.campaign.alpha_hat_under_saturation,
        "seed": spec.campaign.seed,
        "duration_s": spec.campaign.duration_s,
        "settle_s": spec.outcome.settle_s,
        "bound_rad": spec.outcome.bound_rad,
        "u_ss_v": campaign.u_ss_v,
        "quantiles_of_non_diverged": q,
        "worst": worst,
        "influence": influence,
        "reproducers": repro.iter().map(|&i| reproducer_name(rows[i].id)).collect::<Vec<_>>(),
    });
    std::fs::write(dir.join("summary.json"), serde_json::to_string_pretty(&summary)? + "\n")?;
    if !no_plots && m > 0 {
        write_plots(&dir.join("plots"), names, rows, &influence)?;
    }
    Ok(Written { headline, worst: worst.iter().map(|w| (w.id, w.config.clone())).collect() })
}

fn write_plots(dir: &Path, names: &[String], rows: &[Brief], influence: &[Influence]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    let col = |name: &str| names.iter().position(|n| n == name);
    let groups = |x: usize, y: &dyn Fn(&Brief) -> f64| -> Vec<Group> {
        [
            (Outcome::Bounded, plots::BOUNDED),
            (Outcome::Unbounded, plots::UNBOUNDED),
            (Outcome::Diverged, plots::DIVERGED),
        ]
        .into_iter()
        .map(|(o, color)| Group {
            name: o.as_str().to_string(),
            color,
            points: rows.iter().filter(|r| r.outcome == o).map(|r| (r.values[x], y(r))).collect(),
        })
        .collect()
    };
    let non_div = |j: usize| -> Vec<f64> {
        rows.iter().filter(|r| r.outcome != Outcome::Diverged).map(|r| r.figures[j]).collect()
    };
    plots::log_histogram(
        &dir.join("hist_S_e"),
        "S_e = integral of |e| dt (non-diverged scenarios)",
        "S_e, rad s",
        &[("S_e1", non_div(S_E1)), ("S_e2", non_div(S_E2))],
    )?;
    // Diverged scenarios have no ultimate error: drawn at the top of the plot.
    let top = rows
        .iter()
        .filter(|r| r.outcome != Outcome::Diverged)
        .map(Brief::worst_after_settle_rad)
        .fold(1.0f64, f64::max)
        * 3.0;
    let ult = move |r: &Brief| if r.outcome == Outcome::Diverged { top } else { r.worst_after_settle_rad() };
    if let Some(first) = influence.first()
        && let Some(x) = col(&first.drawn)
    {
        plots::scatter(
            &dir.join("scatter_most_influential"),
            &format!("ultimate error against {} (Spearman {:.2})", first.drawn, first.spearman_vs_ultimate_error),
            (&first.drawn, "max |e_i| after settle_s, rad (diverged at top)"),
            (false, true),
            &groups(x, &ult),
        )?;
    }
    if let (Some(xm), Some(xc)) = (col("um_limit_rel"), col("uc_limit_rel")) {
        let pts = groups(xm, &|r: &Brief| r.values[xc]);
        plots::scatter(
            &dir.join("outcome_actuator_limits"),
            "outcome over the actuator limits (relative to the nominal steady-state peak)",
            ("u_m limit / nominal steady-state |u_m|", "u_c limit / nominal steady-state |u_c|"),
            (true, true),
            &pts,
        )?;
    }
    if let Some(x) = col("timing_fault_rate") {
        plots::scatter(
            &dir.join("outcome_timing_fault_rate"),
            "ultimate error over the timing-fault rate",
            ("expected fraction of cycles without a fresh command", "max |e_i| after settle_s, rad (diverged at top)"),
            (false, true),
            &groups(x, &ult),
        )?;
        plots::fraction_line(
            &dir.join("bounded_vs_timing_fault_rate"),
            "fraction bounded by timing-fault rate (5 equal-count bins)",
            "expected fraction of cycles without a fresh command",
            vec![Series::new("bounded", bounded_by_bins(rows, x, 5))],
        )?;
    }
    Ok(())
}

/// (mean value, fraction bounded) over `bins` equal-count bins of drawn column `x`.
pub fn bounded_by_bins(rows: &[Brief], x: usize, bins: usize) -> Vec<(f64, f64)> {
    let mut idx: Vec<usize> = (0..rows.len()).collect();
    idx.sort_by(|&a, &b| rows[a].values[x].total_cmp(&rows[b].values[x]));
    let n = idx.len();
    (0..bins.min(n))
        .map(|b| {
            let part = &idx[b * n / bins.min(n)..(b + 1) * n / bins.min(n)];
            let mean = part.iter().map(|&i| rows[i].values[x]).sum::<f64>() / part.len() as f64;
            let ok = part.iter().filter(|&&i| rows[i].outcome == Outcome::Bounded).count();
            (mean, ok as f64 / part.len() as f64)
        })
        .collect()
}
