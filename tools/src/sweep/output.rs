//! What a campaign writes: `campaign.json` (its identity), `sweep.csv` (one row per scenario and law, in
//! (id, law) order, streamed as the units finish, numbers in round-trip precision), `summary.json` (counts, quantiles, worst, influence), reproducer configurations
//! and plots. Everything is a function of the campaign and its rows sorted by id, so the merge of shards
//! writes what the unsharded run writes.

use super::draw::{self, Scenario};
use super::metrics::{METRIC_COLUMNS, Metrics, Outcome};
use super::plots::{self, Group};
use super::spec::{RefKind, Spec};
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

/// One scenario's row for one law.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub id: u64,
    /// A name of `spec::LAWS`.
    pub law: String,
    /// Drawn values in column order (the names are the header's).
    pub values: Vec<f64>,
    pub kinds: [String; 2],
    /// Whether any controller could meet the outcome (physics only, the same for every law).
    pub feasible: bool,
    /// Why not, `a+b` (empty when feasible).
    pub infeasible_reason: String,
    /// Lower bound on the time to be within the tolerance with the drawn limits, s.
    pub t_min_s: f64,
    /// The drawn limits [um_max_v, uc_max_v], V.
    pub limits_v: [f64; 2],
    /// Whether the limits also meet the needs of the truth at its worst (physics only; implies feasible).
    pub feasible_margin: bool,
    /// Those needs [um, uc], V.
    pub margin_need_v: [f64; 2],
    /// Upper bound on the time an open-loop move of the truth at its worst takes to the tolerance with the
    /// drawn limits (decoupled axes; `feasibility::t_sure_s`), s; infinite when a limit leaves no force.
    pub t_sure_s: f64,
    pub metrics: Metrics,
}

impl Row {
    pub fn new(s: &Scenario, law: &str, metrics: Metrics) -> Row {
        let k = &s.config.controller;
        Row {
            id: s.id,
            law: law.to_string(),
            values: s.values.iter().map(|(_, v)| *v).collect(),
            kinds: [s.kinds[0].as_str().to_string(), s.kinds[1].as_str().to_string()],
            feasible: s.feasibility.feasible,
            infeasible_reason: s.feasibility.reason_text(),
            t_min_s: s.feasibility.t_min_s,
            limits_v: [k.um_max_v, k.uc_max_v],
            feasible_margin: s.feasibility.feasible_margin,
            margin_need_v: s.feasibility.margin_need_v,
            t_sure_s: s.feasibility.t_sure_s,
            metrics,
        }
    }

    /// The row's `sweep.csv` fields, in [`header`] order.
    pub fn record(&self) -> Vec<String> {
        let mut f = vec![self.id.to_string(), self.law.clone()];
        f.extend(self.values.iter().map(|v| v.to_string()));
        f.extend(self.kinds.iter().cloned());
        f.extend([
            self.feasible.to_string(),
            self.infeasible_reason.clone(),
            self.t_min_s.to_string(),
            self.limits_v[0].to_string(),
            self.limits_v[1].to_string(),
            self.feasible_margin.to_string(),
            self.margin_need_v[0].to_string(),
            self.margin_need_v[1].to_string(),
            self.t_sure_s.to_string(),
        ]);
        f.extend(self.metrics.to_fields());
        f
    }

    /// Reads the fields written by [`record`](Self::record) under a header whose drawn columns are `names`;
    /// the error names the column.
    pub fn from_record(names: &[String], f: &[&str]) -> Result<Row, String> {
        let n_values = names.len();
        let n_fields = 2 + n_values + FEASIBILITY_COLUMNS.len() + METRIC_COLUMNS.len();
        if f.len() != n_fields {
            return Err(format!("{} fields, the header has {n_fields}", f.len()));
        }
        let id = f[0].parse::<u64>().map_err(|_| format!("column `id`: {:?}", f[0]))?;
        let col = |i: usize| -> String {
            if (2..2 + n_values).contains(&i) {
                names[i - 2].clone()
            } else {
                FEASIBILITY_COLUMNS.get(i - 2 - n_values).map_or_else(String::new, |s| s.to_string())
            }
        };
        let num = |i: usize| f[i].parse::<f64>().map_err(|_| format!("column `{}`: {:?}", col(i), f[i]));
        let values = (2..2 + n_values).map(num).collect::<Result<Vec<_>, _>>()?;
        let at = 2 + n_values;
        let kinds = [f[at].to_string(), f[at + 1].to_string()];
        let flag = |i: usize| f[i].parse::<bool>().map_err(|_| format!("column `{}`: {:?}", col(i), f[i]));
        let feasible = flag(at + 2)?;
        let metrics = Metrics::from_fields(&f[at + FEASIBILITY_COLUMNS.len()..])?;
        Ok(Row {
            id,
            law: f[1].to_string(),
            values,
            kinds,
            feasible,
            infeasible_reason: f[at + 3].to_string(),
            t_min_s: num(at + 4)?,
            limits_v: [num(at + 5)?, num(at + 6)?],
            feasible_margin: flag(at + 7)?,
            margin_need_v: [num(at + 8)?, num(at + 9)?],
            t_sure_s: num(at + 10)?,
            metrics,
        })
    }
}

/// The columns between the drawn values and the metrics.
const FEASIBILITY_COLUMNS: [&str; 11] = [
    "reference1_kind",
    "reference2_kind",
    "feasible",
    "infeasible_reason",
    "t_min_s",
    "um_max_v",
    "uc_max_v",
    "feasible_margin",
    "um_margin_need_v",
    "uc_margin_need_v",
    "t_sure_s",
];

pub fn header(value_names: &[String]) -> Vec<String> {
    let mut h = vec!["id".to_string(), "law".to_string()];
    h.extend(value_names.iter().cloned());
    h.extend(FEASIBILITY_COLUMNS.iter().map(|s| s.to_string()));
    h.extend(METRIC_COLUMNS.iter().map(|s| s.to_string()));
    h
}

/// The drawn-value names of a `sweep.csv` header (the columns between `law` and the reference kinds).
fn names_of_header(head: &[String]) -> Option<Vec<String>> {
    let tail = FEASIBILITY_COLUMNS.len() + METRIC_COLUMNS.len();
    if head.len() < 2 + tail || head[0] != "id" || head[1] != "law" {
        return None;
    }
    let names = head[2..head.len() - tail].to_vec();
    (header(&names) == head).then_some(names)
}

/// `sweep.csv` written row by row as the units (a scenario with a law) finish, in (id, law) order, flushed now and then, so a killed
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
        let names = names_of_header(&head).with_context(|| {
            let last = METRIC_COLUMNS[METRIC_COLUMNS.len() - 1];
            if head.first().map(String::as_str) == Some("id") && head.last().map(String::as_str) != Some(last) {
                format!(
                    "{}: a sweep.csv of another version of turret sweep (its last column is not `{last}`): rerun \
                     the campaign into a new directory",
                    path.display()
                )
            } else {
                format!("{}: not a sweep.csv header", path.display())
            }
        })?;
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

    /// The whole rows of a killed run's `sweep.csv` whose (id, law) are `unit(0)`, `unit(1)`, ... (of `units`) in order, each given to
    /// `keep`; the file is cut after the last of them (a torn last line goes). Returns how many were kept, or an
    /// error if the file holds other columns than `names`.
    pub fn resume<'u>(
        path: &Path,
        names: &[String],
        units: usize,
        unit: impl Fn(usize) -> (u64, &'u str),
        mut keep: impl FnMut(Row) -> anyhow::Result<()>,
    ) -> anyhow::Result<usize> {
        let mut src = CsvSource::open(path)?;
        if src.names != names {
            bail!("{}: columns differ from this campaign's", path.display());
        }
        let len = std::fs::metadata(path)?.len();
        let mut end = src.r.position().byte();
        let mut kept = 0;
        while kept < units {
            let Ok(Some(row)) = src.next_row() else { break };
            // A whole record ends with its newline; a torn last one may parse but has none.
            let next = src.r.position().byte();
            if (row.id, row.law.as_str()) != unit(kept) || (next >= len && !ends_with_newline(path, next)?) {
                break;
            }
            end = next;
            kept += 1;
            keep(row)?;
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
fn badness(m: &Metrics) -> f64 {
    match m.outcome {
        Outcome::Diverged => 1e300 - m.diverged_at_s.unwrap_or(0.0),
        _ => m.worst_after_settle_rad(),
    }
}

/// (Fields of this and [`Worst`] in alphabetical order, the order summary.json has always had.)
#[derive(Debug, Serialize)]
struct Influence {
    /// Fraction bounded in each fifth of the scenarios ordered by this value: [min, max, fraction].
    bounded_by_quintile: Vec<[f64; 3]>,
    drawn: String,
    /// Spearman's rank correlation of the drawn value with the ultimate error (divergences ranked worst).
    spearman_vs_ultimate_error: f64,
}

#[derive(Debug, Serialize)]
struct Worst {
    config: String,
    diverged_at_s: Option<f64>,
    diverged_quantity: Option<String>,
    feasible: bool,
    id: u64,
    outcome: Outcome,
    worst_abs_e_after_settle_rad: f64,
}

fn reproducer_name(id: u64, law: &str) -> String {
    format!("scenarios/scenario-{id:06}-{law}.toml")
}

pub struct Written {
    /// One line per law.
    pub headline: Vec<String>,
    /// The worst scenario of each law: (law, id, reproducer).
    pub worst: Vec<(String, u64, String)>,
}

/// One law's counts over every row of a campaign: kept by [`Tally`] as the rows come, and the side-by-side
/// table's line (fields in its order).
#[derive(Debug, Default, Clone, Copy, Serialize)]
struct Counts {
    feasible: usize,
    bounded_of_feasible: usize,
    /// The feasible scenarios whose limits also meet the needs with margin, and how many of them it bounded.
    feasible_margin: usize,
    bounded_of_feasible_margin: usize,
    /// Of those, the ones whose limits are at least twice the margin need (the smaller ratio of the two), and how
    /// many it bounded.
    feasible_margin_2x: usize,
    bounded_of_feasible_margin_2x: usize,
    bounded: usize,
    unbounded: usize,
    diverged: usize,
    /// Scenarios whose alpha-hat reached controller.alpha_hat_max (feasible ones, then all).
    alpha_hat_at_bound_feasible: usize,
    alpha_hat_at_bound: usize,
    /// Feasible set-point scenarios (both references constant) that start outside the tolerance (t_min_s > 0),
    /// and those in which both errors were within outcome.bound_rad for good by 1.5 x t_min_s (`in_bound_s`).
    set_point_feasible: usize,
    set_point_in_bound_by_1_5_t_min: usize,
    /// And those in bound for good by `t_sure_s`: as soon as an open-loop move of the truth at its worst
    /// surely is (the decoupled axes: the turret's spin on the barrel is left out of t_sure_s).
    set_point_in_bound_by_t_sure: usize,
    /// Of those, the ones in which an axis went past its target by more than outcome.bound_rad (`Metrics::
    /// overshoot_rad`): a law can meet the window and still swing through the target on the way.
    set_point_overshot_band: usize,
}

/// The side-by-side table: one line per law, over the same scenarios.
#[derive(Debug, Serialize)]
struct LawLine {
    law: String,
    #[serde(flatten)]
    counts: Counts,
    /// Medians over the feasible scenarios that did not diverge.
    #[serde(rename = "S_e1_p50_feasible")]
    s_e1_p50_feasible: Option<f64>,
    #[serde(rename = "S_e2_p50_feasible")]
    s_e2_p50_feasible: Option<f64>,
    /// Over the set-point scenarios of [`Counts::set_point_feasible`] that got in bound: the medians of
    /// `in_bound_s`, of t_min_s and of their ratio.
    in_bound_s_p50: Option<f64>,
    t_min_s_p50: Option<f64>,
    in_bound_over_t_min_p50: Option<f64>,
    /// Over the same set-point scenarios that did not diverge: the 90th percentile of the larger overshoot
    /// of the two axes, rad.
    set_point_overshoot_p90_rad: Option<f64>,
}

#[derive(Debug, Serialize)]
struct Summary {
    headline: Vec<String>,
    table: Vec<LawLine>,
    scenarios: usize,
    /// The first this many scenarios (all of them up to `output::SAMPLE_SCENARIOS`), over which the quantiles,
    /// medians, influence and plots are computed; the counts, worst and reproducers are over every scenario.
    sample_scenarios: usize,
    feasible: usize,
    feasible_margin: usize,
    of_campaign: u64,
    interrupted: bool,
    laws: Vec<String>,
    seed: u64,
    duration_s: f64,
    settle_s: f64,
    bound_rad: f64,
    /// Infeasible scenarios by reason (a scenario may have several).
    infeasible_reasons: BTreeMap<String, usize>,
    per_law: Vec<LawSummary>,
}

/// One law's part of summary.json (its fields in the order the JSON has always had them: alphabetical).
#[derive(Debug, Serialize)]
struct LawSummary {
    bounded: usize,
    bounded_of_feasible: usize,
    diverged: usize,
    feasible: usize,
    headline: String,
    influence: Vec<Influence>,
    law: String,
    quantiles_of_non_diverged: BTreeMap<&'static str, BTreeMap<String, f64>>,
    reproducers: Reproducers,
    scenarios: usize,
    unbounded: usize,
    worst: Vec<Worst>,
}

/// The reproducers' file names, written as they are serialised: a campaign may list tens of thousands, and an id
/// is 8 bytes where its name would be a string.
#[derive(Debug)]
struct Reproducers {
    law: String,
    ids: Vec<u64>,
}

impl Serialize for Reproducers {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_seq(self.ids.iter().map(|&id| reproducer_name(id, &self.law)))
    }
}

fn p50(v: Vec<f64>) -> Option<f64> {
    quantiles(v).get("p50").copied()
}

fn p90(v: Vec<f64>) -> Option<f64> {
    quantiles(v).get("p90").copied()
}

/// The figures whose quantiles the summary gives, in its order.
type Get = fn(&Metrics) -> f64;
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
const WORST_E: usize = 4;
const ALPHA_PEAK: usize = 5;

/// Scenarios whose rows the summary keeps whole: its quantiles, medians, rank correlations, bounded-by-fifths and
/// plots are over the first this many scenarios of a campaign (all of them up to this size). Its counts, worst K
/// and reproducer list are over every scenario. The draws are independent per id, so the first N are an
/// unbiased sample; the cap keeps the summary's memory flat in the campaign's size (docs/campaigns.md).
pub const SAMPLE_SCENARIOS: usize = 20_000;

/// What the summary needs of one row (a scenario with a law) to rank it and give its figures: at most 120
/// bytes; the text fields are interned.
#[derive(Debug, Clone)]
struct Kept {
    badness: f64,
    figures: [f64; 8],
    /// When both errors were in bound for good (see `Metrics::in_bound_s`); infinite for never.
    in_bound_s: f64,
    t_min_s: f64,
    /// The larger overshoot of the two axes (`Metrics::overshoot_rad`), for its quantile; f32 keeps the row
    /// within its budget.
    overshoot_rad: f32,
    /// That overshoot beyond outcome.bound_rad, decided on the f64 (the f32 may round across the bound).
    overshot_band: bool,
    /// In bound for good by the row's `t_sure_s` (decided here: t_sure_s itself is not kept).
    in_bound_by_t_sure: bool,
    /// Both references constant.
    set_point: bool,
    diverged_at_s: Option<f64>,
    outcome: Outcome,
    feasible: bool,
    feasible_margin: bool,
    /// Index into [`Summarised::reasons`].
    reason: u16,
    /// Index into [`Summarised::quantities`], `u16::MAX` for none.
    quantity: u16,
    /// Its reproducer was written as the row was made (see [`always_reproduced`]).
    reproduced: bool,
}

/// The order of the worst: the larger badness first, then the smaller id.
fn worse(a: (f64, u64), b: (f64, u64)) -> std::cmp::Ordering {
    b.0.total_cmp(&a.0).then(a.1.cmp(&b.1))
}

/// A feasible row its law did not bound (its reproducer is always written): 24 bytes.
#[derive(Debug, Clone, Copy)]
struct Failure {
    badness: f64,
    id: u64,
    outcome: Outcome,
    reproduced: bool,
}

/// One law's counts over every row of a campaign, its worst K and its failures.
#[derive(Debug, Default)]
struct Tally {
    rows: usize,
    n: Counts,
    /// The worst `worst_k` rows in [`worse`] order.
    worst: Vec<(u64, Kept)>,
    failures: Vec<Failure>,
}

impl Tally {
    /// Counts row `id` (`k`); `margin_ratio`: the smaller of its limits over their margin needs.
    fn count(&mut self, id: u64, k: &Kept, margin_ratio: f64, alpha_max: f64, worst_k: usize) {
        let bounded = k.outcome == Outcome::Bounded;
        let at_bound = k.figures[ALPHA_PEAK] >= alpha_max;
        let n = &mut self.n;
        self.rows += 1;
        match k.outcome {
            Outcome::Bounded => n.bounded += 1,
            Outcome::Unbounded => n.unbounded += 1,
            Outcome::Diverged => n.diverged += 1,
        }
        n.alpha_hat_at_bound += usize::from(at_bound);
        n.feasible_margin += usize::from(k.feasible && k.feasible_margin);
        n.bounded_of_feasible_margin += usize::from(k.feasible && k.feasible_margin && bounded);
        let twice = k.feasible && k.feasible_margin && margin_ratio >= 2.0;
        n.feasible_margin_2x += usize::from(twice);
        n.bounded_of_feasible_margin_2x += usize::from(twice && bounded);
        if k.counts_as_set_point() {
            n.set_point_feasible += 1;
            n.set_point_in_bound_by_1_5_t_min += usize::from(k.in_bound_s <= 1.5 * k.t_min_s);
            n.set_point_in_bound_by_t_sure += usize::from(k.in_bound_by_t_sure);
            n.set_point_overshot_band += usize::from(k.overshot_band);
        }
        if k.feasible {
            n.feasible += 1;
            n.bounded_of_feasible += usize::from(bounded);
            n.alpha_hat_at_bound_feasible += usize::from(at_bound);
            if !bounded {
                self.failures.push(Failure { badness: k.badness, id, outcome: k.outcome, reproduced: k.reproduced });
            }
        }
        // Ids arrive in increasing order, so a row tied with the K-th is never worse than it.
        let at = self.worst.partition_point(|(i, w)| worse((w.badness, *i), (k.badness, id)).is_lt());
        if at < worst_k {
            self.worst.insert(at, (id, k.clone()));
            self.worst.truncate(worst_k);
        }
    }
}

impl Kept {
    /// A feasible set-point scenario that starts outside the tolerance: the settling target's denominator.
    fn counts_as_set_point(&self) -> bool {
        self.feasible && self.set_point && self.t_min_s > 0.0
    }
}

/// The rows of a campaign as the summary needs them, pushed in (id, law) order as `sweep.csv` holds them: per law
/// a [`Tally`] of every row; for the first [`SAMPLE_SCENARIOS`] scenarios their ids and drawn values (8 bytes
/// each, shared by their laws) and a [`Kept`] per row. The rows themselves go to `sweep.csv` and are dropped.
/// Memory: the sample (sized once, at most the cap) and 24 bytes per feasible row not bounded, whose reproducer
/// file is written anyway.
pub struct Summarised {
    laws: Vec<String>,
    n_values: usize,
    sample_cap: usize,
    worst_k: usize,
    alpha_max: f64,
    /// outcome.bound_rad: the band an overshoot is counted beyond.
    bound_rad: f64,
    ids: Vec<u64>,
    values: Vec<f64>,
    /// Per law, one per sampled scenario of `ids` (the last scenario of an interrupted run may lack its last laws).
    rows: Vec<Vec<Kept>>,
    tallies: Vec<Tally>,
    reasons: Vec<String>,
    /// Per entry of `reasons`, the scenarios (first law's rows) that are infeasible for it.
    reason_scenarios: Vec<usize>,
    quantities: Vec<String>,
    not_bounded: u64,
    /// The last scenario's id and how many of its laws were pushed.
    last: Option<(u64, usize)>,
}

/// One row seen through [`Summarised`].
#[derive(Clone, Copy)]
struct View<'a> {
    id: u64,
    values: &'a [f64],
    k: &'a Kept,
}

fn intern(list: &mut Vec<String>, s: &str) -> anyhow::Result<u16> {
    if let Some(i) = list.iter().position(|x| x == s) {
        return Ok(i as u16);
    }
    if list.len() >= u16::MAX as usize {
        bail!("more than {} distinct texts in one column", u16::MAX);
    }
    list.push(s.to_string());
    Ok((list.len() - 1) as u16)
}

impl Summarised {
    /// For a campaign of `laws` with `n_values` drawn values, its `worst` K and its outcome's `bound_rad`, room
    /// for `scenarios` (the sample takes at most [`SAMPLE_SCENARIOS`] of them).
    pub fn new(laws: &[String], n_values: usize, scenarios: usize, worst: usize, bound_rad: f64) -> Summarised {
        Self::with_sample(laws, n_values, scenarios, worst, bound_rad, SAMPLE_SCENARIOS)
    }

    fn with_sample(
        laws: &[String],
        n_values: usize,
        scenarios: usize,
        worst: usize,
        bound_rad: f64,
        cap: usize,
    ) -> Summarised {
        let sampled = scenarios.min(cap);
        Summarised {
            laws: laws.to_vec(),
            n_values,
            sample_cap: cap,
            worst_k: worst,
            alpha_max: turret_config::ControllerConfig::default().alpha_hat_max,
            bound_rad,
            ids: Vec::with_capacity(sampled),
            values: Vec::with_capacity(sampled * n_values),
            rows: laws.iter().map(|_| Vec::with_capacity(sampled)).collect(),
            tallies: laws.iter().map(|_| Tally::default()).collect(),
            reasons: Vec::new(),
            reason_scenarios: Vec::new(),
            quantities: Vec::new(),
            not_bounded: 0,
            last: None,
        }
    }

    /// Takes the next row; an error if it is out of (id, law) order. `reproduced`: its reproducer is written.
    pub fn push(&mut self, row: &Row, reproduced: bool) -> anyhow::Result<()> {
        let Some(j) = self.laws.iter().position(|l| *l == row.law) else {
            bail!("scenario {}: law {} is not one of the campaign's", row.id, row.law)
        };
        let in_order = match self.last {
            _ if j > 0 => self.last == Some((row.id, j)),
            None => true,
            Some((id, n)) => id < row.id && n == self.laws.len(),
        };
        if !in_order {
            bail!("scenario {} law {}: out of (id, law) order", row.id, row.law);
        }
        if j == 0 && row.values.len() != self.n_values {
            bail!("scenario {}: {} drawn values, the header has {}", row.id, row.values.len(), self.n_values);
        }
        let m = &row.metrics;
        let reason = intern(&mut self.reasons, &row.infeasible_reason)?;
        let overshoot_rad = m.overshoot_rad();
        let kept = Kept {
            badness: badness(m),
            figures: FIGURES.map(|(_, get)| get(m)),
            in_bound_s: m.in_bound_s.unwrap_or(f64::INFINITY),
            t_min_s: row.t_min_s,
            overshoot_rad: overshoot_rad as f32,
            overshot_band: overshoot_rad > self.bound_rad,
            in_bound_by_t_sure: m.in_bound_s.is_some_and(|t| t <= row.t_sure_s),
            set_point: row.kinds.iter().all(|k| k == RefKind::Constant.as_str()),
            diverged_at_s: m.diverged_at_s,
            outcome: m.outcome,
            feasible: row.feasible,
            feasible_margin: row.feasible_margin,
            reason,
            quantity: match &m.diverged_quantity {
                Some(q) => intern(&mut self.quantities, q)?,
                None => u16::MAX,
            },
            reproduced,
        };
        if j == 0 {
            if !row.feasible {
                self.reason_scenarios.resize(self.reasons.len(), 0);
                self.reason_scenarios[reason as usize] += 1;
            }
            if self.ids.len() < self.sample_cap {
                self.ids.push(row.id);
                self.values.extend_from_slice(&row.values);
            }
        }
        self.last = Some((row.id, j + 1));
        self.not_bounded += u64::from(m.outcome != Outcome::Bounded);
        let ratio = (row.limits_v[0] / row.margin_need_v[0]).min(row.limits_v[1] / row.margin_need_v[1]);
        self.tallies[j].count(row.id, &kept, ratio, self.alpha_max, self.worst_k);
        // In the sample: this law's row of the last sampled scenario.
        if self.ids.last() == Some(&row.id) && self.rows[j].len() < self.ids.len() {
            self.rows[j].push(kept);
        }
        Ok(())
    }

    /// Rows taken (scenarios times laws, less the missing tail of an interrupted run).
    pub fn len(&self) -> usize {
        self.tallies.iter().map(|t| t.rows).sum()
    }

    /// Rows taken whose outcome is not bounded.
    pub fn not_bounded(&self) -> u64 {
        self.not_bounded
    }

    /// The sampled rows of the law at `j` in id order.
    fn law(&self, j: usize) -> Vec<View<'_>> {
        let v = self.n_values;
        self.rows[j]
            .iter()
            .enumerate()
            .map(|(i, k)| View { id: self.ids[i], values: &self.values[i * v..(i + 1) * v], k })
            .collect()
    }

    fn reason(&self, k: &Kept) -> &str {
        &self.reasons[k.reason as usize]
    }

    fn quantity(&self, k: &Kept) -> Option<String> {
        self.quantities.get(k.quantity as usize).cloned()
    }
}

/// Writes summary.json, the reproducers and (unless `no_plots`) the plots of a campaign from its rows as
/// `sweep.csv` holds them. A function of the campaign and its rows only, so the merge of shards writes what
/// the unsharded run writes. The reproducers not yet written (see [`Summarised::push`]) are written on `jobs`
/// threads into `scenarios/`, which holds no other file: the caller cleared it.
pub fn write_summary(
    dir: &Path,
    spec: &Spec,
    names: &[String],
    rows: &Summarised,
    interrupted: bool,
    no_plots: bool,
    jobs: usize,
) -> anyhow::Result<Written> {
    let scen_dir = dir.join("scenarios");
    std::fs::create_dir_all(&scen_dir).with_context(|| format!("cannot create {}", scen_dir.display()))?;

    let mut headline = Vec::new();
    let mut table = Vec::new();
    let mut per_law = Vec::new();
    let mut worst_of = Vec::new();
    let mut by_law: Vec<(String, Vec<View>)> = Vec::new();
    for (j, law) in spec.campaign.laws.iter().enumerate() {
        let t = &rows.tallies[j];
        let lr = rows.law(j);
        let (json, worst) = law_summary(dir, spec, names, law, rows, j, &lr, jobs)?;
        // The medians are over the sample.
        let feas: Vec<&View> = lr.iter().filter(|r| r.k.feasible).collect();
        let feas_non_div = || feas.iter().filter(|r| r.k.outcome != Outcome::Diverged);
        let in_bound: Vec<(f64, f64)> = lr
            .iter()
            .filter(|r| r.k.counts_as_set_point() && r.k.in_bound_s.is_finite())
            .map(|r| (r.k.in_bound_s, r.k.t_min_s))
            .collect();
        let n = &t.n;
        headline.push(format!(
            "{law}: {} of {} feasible scenarios bounded, {} of {} feasible with margin, {} of {} from twice the \
             margin need ({} of {} in all: {} unbounded, {} diverged); in bound by 1.5 x t_min_s in {}, by t_sure_s \
             in {} of {} feasible set-point scenarios, past the target by more than the bound in {}",
            n.bounded_of_feasible,
            n.feasible,
            n.bounded_of_feasible_margin,
            n.feasible_margin,
            n.bounded_of_feasible_margin_2x,
            n.feasible_margin_2x,
            n.bounded,
            t.rows,
            n.unbounded,
            n.diverged,
            n.set_point_in_bound_by_1_5_t_min,
            n.set_point_in_bound_by_t_sure,
            n.set_point_feasible,
            n.set_point_overshot_band,
        ));
        table.push(LawLine {
            law: law.clone(),
            counts: t.n,
            s_e1_p50_feasible: p50(feas_non_div().map(|r| r.k.figures[S_E1]).collect()),
            s_e2_p50_feasible: p50(feas_non_div().map(|r| r.k.figures[S_E2]).collect()),
            in_bound_s_p50: p50(in_bound.iter().map(|p| p.0).collect()),
            t_min_s_p50: p50(in_bound.iter().map(|p| p.1).collect()),
            in_bound_over_t_min_p50: p50(in_bound.iter().map(|p| p.0 / p.1).collect()),
            set_point_overshoot_p90_rad: p90(lr
                .iter()
                .filter(|r| r.k.counts_as_set_point() && r.k.outcome != Outcome::Diverged)
                .map(|r| f64::from(r.k.overshoot_rad))
                .collect()),
        });
        per_law.push(json);
        if let Some(w) = worst {
            worst_of.push((law.clone(), w.0, w.1));
        }
        by_law.push((law.clone(), lr));
    }
    // Every law sees the same scenarios: the feasibility of the first law's rows is the campaign's.
    let first = rows.tallies.first();
    let mut infeasible_reasons = BTreeMap::new();
    for (text, &n) in rows.reasons.iter().zip(&rows.reason_scenarios).filter(|(_, n)| **n > 0) {
        for why in text.split('+') {
            *infeasible_reasons.entry(why.to_string()).or_insert(0) += n;
        }
    }
    let summary = Summary {
        headline: headline.clone(),
        table,
        scenarios: first.map_or(0, |t| t.rows),
        sample_scenarios: rows.ids.len(),
        feasible: first.map_or(0, |t| t.n.feasible),
        feasible_margin: first.map_or(0, |t| t.n.feasible_margin),
        of_campaign: spec.campaign.count,
        interrupted,
        laws: spec.campaign.laws.clone(),
        seed: spec.campaign.seed,
        duration_s: spec.campaign.duration_s,
        settle_s: spec.outcome.settle_s,
        bound_rad: spec.outcome.bound_rad,
        infeasible_reasons,
        per_law,
    };
    std::fs::write(dir.join("summary.json"), serde_json::to_string_pretty(&summary)? + "\n")?;
    if !no_plots && !rows.ids.is_empty() {
        let of = first.map_or(0, |t| t.rows);
        let sampled = (rows.ids.len() < of).then(|| format!(", the first {} of {of} scenarios", rows.ids.len()));
        write_plots(&dir.join("plots"), names, &by_law, sampled.as_deref().unwrap_or(""))?;
    }
    Ok(Written { headline, worst: worst_of })
}

/// Whether a row's reproducer is written whatever the rest of the campaign: a feasible scenario its law did not
/// bound (the worst K are known only at the end).
pub fn always_reproduced(row: &Row) -> bool {
    row.feasible && row.metrics.outcome != Outcome::Bounded
}

/// Writes the reproducer of scenario `s` (its law applied) of the campaign `spec` into `dir/scenarios/`.
pub fn write_reproducer(
    dir: &Path,
    spec: &Spec,
    law: &str,
    s: &Scenario,
    outcome: Outcome,
    feasible: bool,
    reason: &str,
) -> anyhow::Result<()> {
    let text = reproducer_text(spec, law, s, outcome, feasible, reason);
    let path = dir.join(reproducer_name(s.id, law));
    std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// The reproducer of scenario `s` (its law applied): a header saying what it is, then its configuration.
pub fn reproducer_text(spec: &Spec, law: &str, s: &Scenario, outcome: Outcome, feasible: bool, reason: &str) -> String {
    format!(
        "# Scenario {id} of the turret sweep campaign with seed {seed}, law {law}: outcome {o}{f}.\n\
         # `turret sim --config THIS_FILE --out DIR` reproduces its sweep.csv row (DIR/metrics.json): the file\n\
         # carries the duration (run.duration_s), the law, the rate (rt.period_ns) and the seeds; the delay is\n\
         # turret sim's default, one sample, as in the campaign.\n{}",
        s.config.to_toml_string(),
        id = s.id,
        seed = spec.campaign.seed,
        o = outcome.as_str(),
        f = if feasible { String::from(", feasible") } else { format!(", infeasible ({reason})") },
    )
}

/// A reproducer the summary lists: its scenario, what its header says, and whether it is written already.
struct Repro<'a> {
    id: u64,
    outcome: Outcome,
    feasible: bool,
    reason: &'a str,
    reproduced: bool,
}

/// Writes the reproducers of `repro` not yet written, on `jobs` threads; the first error wins.
fn write_reproducers(dir: &Path, spec: &Spec, law: &str, repro: &[Repro], jobs: usize) -> anyhow::Result<()> {
    let the_law = super::spec::sweep_law(law).ok_or_else(|| anyhow::anyhow!("campaign.laws: unknown law {law}"))?;
    let repro: Vec<&Repro> = repro.iter().filter(|r| !r.reproduced).collect();
    let one = |r: &Repro| -> anyhow::Result<()> {
        let mut s = draw::scenario(spec, r.id);
        the_law.apply(&mut s.config.controller);
        write_reproducer(dir, spec, law, &s, r.outcome, r.feasible, r.reason)
    };
    let jobs = jobs.clamp(1, repro.len().max(1));
    let chunk = repro.len().div_ceil(jobs).max(1);
    std::thread::scope(|scope| {
        let handles: Vec<_> =
            repro.chunks(chunk).map(|part| scope.spawn(move || part.iter().try_for_each(|r| one(r)))).collect();
        handles.into_iter().try_for_each(|h| h.join().unwrap_or_else(|_| bail!("a reproducer writer panicked")))
    })
}

/// One law's part of the summary (counts, quantiles, worst, influence, reproducers); writes the reproducers of
/// its worst K and of every feasible scenario it did not bound. `rows` are its sampled rows, `j` its index.
/// Returns the worst (id, reproducer).
#[allow(clippy::too_many_arguments)]
fn law_summary(
    dir: &Path,
    spec: &Spec,
    names: &[String],
    law: &str,
    all: &Summarised,
    j: usize,
    rows: &[View],
    jobs: usize,
) -> anyhow::Result<(LawSummary, Option<(u64, String)>)> {
    let t = &all.tallies[j];
    // The worst K, then every other feasible row not bounded, worst first: the infeasible ones fail whatever the
    // law, so only the feasible failures are the law's to reproduce.
    let mut failures: Vec<&Failure> =
        t.failures.iter().filter(|f| !t.worst.iter().any(|(id, _)| *id == f.id)).collect();
    failures.sort_by(|a, b| worse((a.badness, a.id), (b.badness, b.id)));
    let repro: Vec<Repro> = t
        .worst
        .iter()
        .map(|(id, k)| Repro {
            id: *id,
            outcome: k.outcome,
            feasible: k.feasible,
            reason: all.reason(k),
            reproduced: k.reproduced,
        })
        .chain(failures.iter().map(|f| Repro {
            id: f.id,
            outcome: f.outcome,
            feasible: true,
            reason: "",
            reproduced: f.reproduced,
        }))
        .collect();
    write_reproducers(dir, spec, law, &repro, jobs)?;

    let non_div: Vec<&View> = rows.iter().filter(|r| r.k.outcome != Outcome::Diverged).collect();
    let mut q = BTreeMap::new();
    for (f, (name, _)) in FIGURES.iter().enumerate() {
        q.insert(*name, quantiles(non_div.iter().map(|r| r.k.figures[f]).collect()));
    }

    let influence = influence(rows, names);
    let headline = format!(
        "{} of {} feasible scenarios bounded ({} of {} bounded, {} unbounded, {} diverged)",
        t.n.bounded_of_feasible, t.n.feasible, t.n.bounded, t.rows, t.n.unbounded, t.n.diverged
    );
    let worst: Vec<Worst> = t
        .worst
        .iter()
        .map(|(id, k)| Worst {
            id: *id,
            outcome: k.outcome,
            feasible: k.feasible,
            worst_abs_e_after_settle_rad: k.figures[WORST_E],
            diverged_at_s: k.diverged_at_s,
            diverged_quantity: all.quantity(k),
            config: reproducer_name(*id, law),
        })
        .collect();
    let first = worst.first().map(|w| (w.id, w.config.clone()));
    let reproducers = Reproducers { law: law.to_string(), ids: repro.iter().map(|r| r.id).collect() };
    drop(repro);
    let json = LawSummary {
        bounded: t.n.bounded,
        bounded_of_feasible: t.n.bounded_of_feasible,
        diverged: t.n.diverged,
        feasible: t.n.feasible,
        headline,
        influence,
        law: law.to_string(),
        quantiles_of_non_diverged: q,
        reproducers,
        scenarios: t.rows,
        unbounded: t.n.unbounded,
        worst,
    };
    Ok((json, first))
}

/// Every drawn value's rank correlation with the badness and its bounded fraction by fifths.
fn influence(rows: &[View], names: &[String]) -> Vec<Influence> {
    let m = rows.len();
    let score: Vec<f64> = rows.iter().map(|r| r.k.badness).collect();
    let score_rank = ranks(&score);
    drop(score);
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
                    let ok = part.iter().filter(|&&i| rows[i].k.outcome == Outcome::Bounded).count();
                    Some([v[*first], v[*last], ok as f64 / part.len() as f64])
                })
                .collect();
            Influence { drawn: name.clone(), spearman_vs_ultimate_error: rho, bounded_by_quintile: quint }
        })
        .collect();
    influence.sort_by(|a, b| {
        b.spearman_vs_ultimate_error.abs().total_cmp(&a.spearman_vs_ultimate_error.abs()).then(a.drawn.cmp(&b.drawn))
    });
    influence
}

fn write_plots(dir: &Path, names: &[String], by_law: &[(String, Vec<View>)], sampled: &str) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    let col = |name: &str| names.iter().position(|n| n == name);
    let (Some(xm), Some(xc)) = (col("um_limit_rel"), col("uc_limit_rel")) else {
        bail!("sweep.csv has no um_limit_rel/uc_limit_rel columns")
    };
    // The binding actuator: the smaller of the two limits relative to its need (below 1: infeasible).
    let binding = move |r: &View| r.values[xm].min(r.values[xc]);
    let groups = |rows: &[View], x: &dyn Fn(&View) -> f64, y: &dyn Fn(&View) -> f64| -> Vec<Group> {
        [
            (Outcome::Bounded, plots::BOUNDED),
            (Outcome::Unbounded, plots::UNBOUNDED),
            (Outcome::Diverged, plots::DIVERGED),
        ]
        .into_iter()
        .map(|(o, color)| Group {
            name: o.as_str().to_string(),
            color,
            points: rows.iter().filter(|r| r.k.outcome == o).map(|r| (x(r), y(r))).collect(),
        })
        .collect()
    };
    let lines = |x: &dyn Fn(&View) -> f64, only_feasible: bool| -> Vec<Series> {
        by_law
            .iter()
            .map(|(law, rows)| {
                let rows: Vec<&View> = rows.iter().filter(|r| !only_feasible || r.k.feasible).collect();
                Series::new(law.clone(), bounded_by_bins(&rows, x, 12))
            })
            .collect()
    };
    let panel = crate::plot::Panel::new(
        format!(
            "fraction bounded over limit / need of the binding actuator (12 equal-count bins, same scenarios per \
             law{sampled})"
        ),
        "min(u_m limit / u_m need, u_c limit / u_c need); below 1 no controller can",
        "fraction bounded",
    )
    .series(lines(&binding, false))
    .log_x(true)
    .y_range(0.0, 1.05);
    crate::plot::panel_chart(&dir.join("bounded_vs_limit_over_need"), &panel)?;
    if let Some(x) = col("timing_fault_rate") {
        let rate = move |r: &View| r.values[x];
        plots::fraction_line(
            &dir.join("bounded_vs_timing_fault_rate"),
            &format!("fraction of the feasible scenarios bounded by timing-fault rate (12 equal-count bins{sampled})"),
            "expected fraction of cycles without a fresh command",
            lines(&rate, true),
        )?;
    }
    for (law, rows) in by_law {
        let non_div = |f: usize| -> Vec<f64> {
            rows.iter().filter(|r| r.k.outcome != Outcome::Diverged).map(|r| r.k.figures[f]).collect()
        };
        plots::log_histogram(
            &dir.join(format!("hist_S_e_{law}")),
            &format!("{law}: S_e = integral of |e| dt (non-diverged scenarios{sampled})"),
            "S_e, rad s",
            &[("S_e1", non_div(S_E1)), ("S_e2", non_div(S_E2))],
        )?;
        plots::scatter(
            &dir.join(format!("outcome_limits_over_need_{law}")),
            &format!("{law}: outcome over the actuator limits relative to the scenario's need{sampled}"),
            ("u_m limit / u_m need", "u_c limit / u_c need"),
            (true, true),
            &groups(rows, &|r: &View| r.values[xm], &|r: &View| r.values[xc]),
        )?;
    }
    Ok(())
}

/// (mean x, fraction bounded) over `bins` equal-count bins of `x`.
fn bounded_by_bins(rows: &[&View], x: &dyn Fn(&View) -> f64, bins: usize) -> Vec<(f64, f64)> {
    let mut idx: Vec<usize> = (0..rows.len()).collect();
    idx.sort_by(|&a, &b| x(rows[a]).total_cmp(&x(rows[b])).then(rows[a].id.cmp(&rows[b].id)));
    let n = idx.len();
    let bins = bins.min(n);
    (0..bins)
        .map(|b| {
            let part = &idx[b * n / bins..(b + 1) * n / bins];
            let mean = part.iter().map(|&i| x(rows[i])).sum::<f64>() / part.len() as f64;
            let ok = part.iter().filter(|&&i| rows[i].k.outcome == Outcome::Bounded).count();
            (mean, ok as f64 / part.len() as f64)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(id: u64, law: &str) -> Row {
        let mut s = draw::scenario(&Spec::builtin(), id);
        s.config.run.duration_s = 0.01;
        Row::new(&s, law, turret_sim::run_scenario(&s.config))
    }

    #[test]
    fn what_the_summary_keeps_of_a_row_stays_small() {
        // The per-row part of a campaign's memory (docs/campaigns.md quotes it).
        assert!(std::mem::size_of::<Kept>() <= 120, "{} bytes", std::mem::size_of::<Kept>());
    }

    #[test]
    fn a_sampled_summary_counts_ranks_and_lists_every_row() {
        // The same rows into a summary that samples 3 scenarios and one that keeps all 9: the counts, the worst
        // and the reproducer list are over every row; only the kept rows are the first 3 scenarios'.
        let laws = vec!["arc-sat".to_string(), "lqr".to_string()];
        let outcomes = [Outcome::Bounded, Outcome::Unbounded, Outcome::Diverged];
        let rows: Vec<Row> = (0..9u64)
            .flat_map(|id| {
                laws.iter().enumerate().map(move |(j, law)| {
                    let mut r = row(id, law);
                    r.metrics.outcome = outcomes[(id as usize + j) % 3];
                    r.metrics.diverged_at_s = (r.metrics.outcome == Outcome::Diverged).then_some(id as f64);
                    r.metrics.max_abs_e1_after_settle_rad = (id * 7 % 5) as f64;
                    r.feasible = id % 4 != 1;
                    r.feasible_margin = r.feasible && id % 2 == 0;
                    if id % 3 != 1 {
                        r.kinds = ["constant".to_string(), "constant".to_string()];
                    }
                    r.t_min_s = if id == 6 { 0.0 } else { 1.0 };
                    r.t_sure_s = if id % 2 == 0 { 0.5 } else { 5.0 };
                    r.metrics.in_bound_s = (id != 3).then_some(0.3 * (id + j as u64) as f64);
                    r.metrics.overshoot_e1_rad = Some(0.1 * (id + j as u64) as f64);
                    r.metrics.overshoot_e2_rad = (id == 2).then_some(0.9);
                    r
                })
            })
            .collect();
        let n = rows[0].values.len();
        let mut sampled = Summarised::with_sample(&laws, n, 9, 2, 0.5, 3);
        let mut whole = Summarised::with_sample(&laws, n, 9, 2, 0.5, 100);
        for r in &rows {
            sampled.push(r, false).unwrap();
            whole.push(r, false).unwrap();
        }
        assert_eq!(sampled.len(), 18);
        assert_eq!(sampled.ids, [0, 1, 2]);
        assert_eq!(sampled.law(1).iter().map(|v| v.id).collect::<Vec<_>>(), [0, 1, 2]);
        assert_eq!(whole.ids.len(), 9);
        for (a, b) in sampled.tallies.iter().zip(&whole.tallies) {
            assert_eq!(format!("{a:?}"), format!("{b:?}"));
            assert!(!a.failures.is_empty() && a.worst.len() == 2);
        }
        // Against the rows themselves: the worst two by badness (ties to the smaller id), every failure, the counts.
        for (j, law) in laws.iter().enumerate() {
            let mut mine: Vec<(f64, u64)> =
                rows.iter().filter(|r| &r.law == law).map(|r| (badness(&r.metrics), r.id)).collect();
            mine.sort_by(|a, b| worse(*a, *b));
            let t = &sampled.tallies[j];
            assert_eq!(t.worst.iter().map(|(id, _)| *id).collect::<Vec<_>>(), [mine[0].1, mine[1].1], "{law}");
            let failed: Vec<u64> = rows
                .iter()
                .filter(|r| &r.law == law && r.feasible && r.metrics.outcome != Outcome::Bounded)
                .map(|r| r.id)
                .collect();
            assert_eq!(t.failures.iter().map(|f| f.id).collect::<Vec<_>>(), failed, "{law}");
            let twice = |r: &&Row| {
                r.feasible_margin && (0..2).all(|i| r.limits_v[i] >= 2.0 * r.margin_need_v[i]) && &r.law == law
            };
            let ok = |r: &&Row| r.metrics.outcome == Outcome::Bounded;
            let want = (rows.iter().filter(twice).count(), rows.iter().filter(twice).filter(ok).count());
            assert_eq!((t.n.feasible_margin_2x, t.n.bounded_of_feasible_margin_2x), want, "{law}");
            assert!(
                want.0 > 0 && want.0 > want.1,
                "{law}: the case must have margin rows both bounded and not: {want:?}"
            );
            let set_point =
                |r: &&Row| &r.law == law && r.feasible && r.kinds.iter().all(|k| k == "constant") && r.t_min_s > 0.0;
            let quick = |r: &&Row| r.metrics.in_bound_s.is_some_and(|t| t <= 1.5 * r.t_min_s);
            let want = (rows.iter().filter(set_point).count(), rows.iter().filter(set_point).filter(quick).count());
            assert_eq!((t.n.set_point_feasible, t.n.set_point_in_bound_by_1_5_t_min), want, "{law}");
            assert!(want.0 > want.1 && want.1 > 0, "{law}: set points both quick and not: {want:?}");
            let sure = |r: &&Row| r.metrics.in_bound_s.is_some_and(|t| t <= r.t_sure_s);
            let by_sure = rows.iter().filter(set_point).filter(sure).count();
            assert_eq!(t.n.set_point_in_bound_by_t_sure, by_sure, "{law}");
            assert!(want.0 > by_sure && by_sure > 0 && by_sure != want.1, "{law}: by t_sure {by_sure}, {want:?}");
            let past =
                |r: &&Row| [r.metrics.overshoot_e1_rad, r.metrics.overshoot_e2_rad].iter().flatten().any(|&o| o > 0.5);
            let swung = rows.iter().filter(set_point).filter(past).count();
            assert_eq!(t.n.set_point_overshot_band, swung, "{law}");
            assert!(want.0 > swung && swung > 0, "{law}: set points both past the band and not: {swung}");
            let count = |o: Outcome| rows.iter().filter(|r| &r.law == law && r.metrics.outcome == o).count();
            assert_eq!(
                (t.n.bounded, t.n.unbounded, t.n.diverged),
                (count(Outcome::Bounded), count(Outcome::Unbounded), count(Outcome::Diverged))
            );
        }
        assert_eq!(sampled.reason_scenarios, whole.reason_scenarios);
        assert_eq!(sampled.reason_scenarios.iter().sum::<usize>(), 2, "scenarios 1 and 5 are infeasible");
    }

    #[test]
    fn a_sweep_csv_of_another_version_is_named_as_such() {
        let dir = std::env::temp_dir().join(format!("turret-csv-version-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("sweep.csv");
        let names = vec!["a".to_string()];
        let mut old = header(&names);
        old.truncate(old.len() - 2);
        std::fs::write(&path, old.join(",") + "\n").unwrap();
        let e = format!("{:#}", CsvSource::open(&path).err().expect("an old header must be refused"));
        assert!(e.contains("another version") && e.contains("rerun"), "{e}");
        std::fs::write(&path, "x,y\n").unwrap();
        let e = format!("{:#}", CsvSource::open(&path).err().expect("a foreign header must be refused"));
        assert!(e.contains("not a sweep.csv header"), "{e}");
        std::fs::write(&path, header(&names).join(",") + "\n").unwrap();
        assert!(CsvSource::open(&path).is_ok());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn rows_out_of_id_and_law_order_are_refused() {
        let laws = vec!["arc-sat".to_string(), "lqr".to_string()];
        let n = row(0, "arc-sat").values.len();
        let mut s = Summarised::new(&laws, n, 3, 2, 0.05);
        s.push(&row(0, "arc-sat"), false).unwrap();
        assert!(s.push(&row(1, "arc-sat"), false).is_err(), "scenario 0 lacks its lqr row");
        s.push(&row(0, "lqr"), false).unwrap();
        assert!(s.push(&row(0, "lqr"), false).is_err(), "a row twice");
        assert!(s.push(&row(2, "lqr"), false).is_err(), "lqr before arc-sat");
        assert!(s.push(&row(1, "arc"), false).is_err(), "not a law of the campaign");
        s.push(&row(2, "arc-sat"), false).unwrap();
        assert_eq!(s.len(), 3);
        assert_eq!(s.law(0).iter().map(|v| v.id).collect::<Vec<_>>(), [0, 2]);
    }
}
