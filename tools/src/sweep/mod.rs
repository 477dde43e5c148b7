//! `turret sweep`: a Monte Carlo campaign of closed loops over scenarios drawn from a seed, in parallel,
//! sharded across machines if need be, and `turret sweep merge` to put shards back together.

mod draw;
pub mod feasibility;
mod output;
mod plots;
mod spec;
mod submit;
#[cfg(test)]
mod tests;

use crate::UsageError;
use anyhow::{Context, bail};
use output::{CampaignFile, Row, Summarised};
use spec::Spec;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, mpsc};
use std::time::Instant;
pub use turret_sim::metrics;

#[derive(Debug, clap::Args)]
#[command(
    args_conflicts_with_subcommands = true,
    long_about = "Monte Carlo robustness campaign: COUNT scenarios drawn from SEED (truth parameters, uncertainty \
                  and road profiles, initial angles, references, timing faults, sensor noise, actuator limits \
                  relative to what the scenario needs, cap and gains, each from a range of the sweep file), \
                  one sampled closed loop per scenario and law (1 kHz, one-sample delay, no trace; every law \
                  of --laws on the same scenarios), in parallel over --jobs threads. A scenario's result \
                  depends only on the campaign and its id, never on --jobs, the shard or the order.\n\n\
                  Each scenario is also judged from physics alone (the truth plant, the references, the \
                  disturbances and the drawn limits, never the law): feasible when an actuator of that limit \
                  can hold each axis within outcome.bound_rad of its reference and, time-optimally, get there \
                  by outcome.settle_s (t_min_s, a lower bound); feasible with margin when the limits also meet \
                  the needs of the same truth at its worst (largest inertia and damping, disturbance and \
                  gravity against the move); docs/robustness.md.\n\n\
                  Writes DIR/sweep.csv (one row per scenario and law: the drawn values, feasible, \
                  infeasible_reason, t_min_s, the limits in V, feasible_margin and its needs, outcome and \
                  figures, in_bound_s: from when on both errors stayed within outcome.bound_rad, like for \
                  like with t_min_s, overshoot_e1_rad and overshoot_e2_rad: how far past its target each axis \
                  went), DIR/summary.json (per law \"N of M feasible scenarios bounded, K of L \
                  feasible with margin\", the feasible set-point scenarios in bound by 1.5 x t_min_s and past the target by more than \
                  outcome.bound_rad, the \
                  side-by-side table, quantiles, the worst, \
                  the drawn values' influence; the counts and the worst over every scenario, the quantiles, \
                  medians, influence and plots over the first 20 000), DIR/plots/ (fraction bounded over \
                  limit / need, one line per law), DIR/campaign.json and, for each law's worst K and every feasible scenario it did not \
                  bound, DIR/scenarios/scenario-ID-LAW.toml, which `turret sim --config FILE --out D` \
                  reproduces exactly (D/metrics.json). Outcomes: diverged (with time and quantity), unbounded \
                  (|e_i| > outcome.bound_rad after outcome.settle_s), bounded.\n\n\
                  sweep.csv is streamed in (id, law) order as the closed loops finish. Rerun into a DIR that \
                  holds the same campaign (a killed shard, an interrupted run), it resumes: the rows already in \
                  sweep.csv are kept, not run again. A DIR holding another campaign is refused. Ctrl-C stops \
                  taking scenarios, keeps the finished rows and writes the summary of what ran (exit 1). \
                  Without --config the built-in campaign runs (`--print-default` shows it). `turret sweep \
                  submit --slurm` runs a campaign as a Slurm array job, `merge` joins shards."
)]
pub struct Args {
    #[command(subcommand)]
    pub command: Option<SweepCommand>,
    #[command(flatten)]
    pub campaign: CampaignArgs,
    /// Worker threads (default: all cores).
    #[arg(long, value_name = "J")]
    pub jobs: Option<usize>,
    /// Run only slice I of N (scenario ids with id % N == I), for batch schedulers; `merge` joins them.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "sweep")]
    pub out: PathBuf,
    /// No SVG/PNG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Print the built-in sweep file and exit.
    #[arg(long)]
    pub print_default: bool,
}

/// What a campaign is: the sweep file and the command line's overrides of it.
#[derive(Debug, Clone, clap::Args)]
pub struct CampaignArgs {
    #[command(flatten)]
    pub draw: DrawArgs,
    /// Laws run side by side on every scenario, comma-separated (default: campaign.laws): arc (the paper's
    /// adaptive law), arc-freeze (alpha-hat frozen while clipped), lqr (the LQR baseline), arc-sat
    /// (saturation-aware ARC on a shaped reference).
    #[arg(long, value_name = "LAW,LAW", value_delimiter = ',')]
    pub laws: Option<Vec<String>>,
    /// Reproducer configs for the K worst (default: campaign.worst).
    #[arg(long, value_name = "K")]
    pub worst: Option<usize>,
}

/// What a campaign's scenarios are: the sweep file and the overrides that change what is drawn and how it is
/// judged (shared by a campaign and `turret sweep scenario`).
#[derive(Debug, Clone, clap::Args)]
pub struct DrawArgs {
    /// Sweep file (the built-in one is the template: every key is required).
    #[arg(long, value_name = "SWEEP.toml")]
    pub config: Option<PathBuf>,
    /// Scenarios (default: campaign.count of the sweep file, 1000 built in).
    #[arg(long, value_name = "N")]
    pub count: Option<u64>,
    /// Campaign seed (default: campaign.seed).
    #[arg(long, value_name = "S")]
    pub seed: Option<u64>,
    /// Simulated seconds per scenario (default: campaign.duration_s).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Unbounded above this |e_i| after --settle-s (default: outcome.bound_rad).
    #[arg(long, value_name = "RAD")]
    pub bound_rad: Option<f64>,
    /// Start of the window the bound is checked over (default: outcome.settle_s).
    #[arg(long, value_name = "S")]
    pub settle_s: Option<f64>,
}

#[derive(Debug, clap::Subcommand)]
pub enum SweepCommand {
    /// Join shard directories of one campaign into what the unsharded sweep writes.
    Merge(MergeArgs),
    /// Submit a campaign to a batch scheduler: shards as an array job, then their merge.
    Submit(Box<submit::SubmitArgs>),
    /// How far a submitted campaign is: shards done, running, pending, failed; the merge.
    Status(submit::StatusArgs),
    /// Write one scenario's reproducer (to trace it with `turret sim`) without running the campaign.
    Scenario(Box<ScenarioArgs>),
}

#[derive(Debug, clap::Args)]
#[command(long_about = "Writes the reproducer of scenario ID of a campaign with LAW applied, the file `turret \
                        sweep` writes as DIR/scenarios/scenario-ID-LAW.toml (byte for byte) but only for its \
                        worst and its failures: what the scenario is depends only on the sweep file, the seed, \
                        the duration, the outcome's window and the id, so one scenario is drawn and its \
                        closed loop run once (for the header's outcome) in a fraction of a second. `turret sim \
                        --config FILE --out D` then reproduces its sweep.csv row (D/metrics.json) and writes \
                        its trace. Pass the campaign's own --config, --seed, --count, --duration, --bound-rad \
                        and --settle-s; an ID the campaign does not hold is refused.")]
pub struct ScenarioArgs {
    /// The scenario's id, 0 to count - 1 (sweep.csv's `id`).
    #[arg(value_name = "ID")]
    pub id: u64,
    /// The law applied: arc, arc-freeze, lqr or arc-sat (sweep.csv's `law`).
    #[arg(long, value_name = "LAW")]
    pub law: String,
    // The campaign: its own --config, --seed, --count, --duration, --bound-rad and --settle-s.
    #[command(flatten)]
    pub draw: DrawArgs,
    /// The reproducer to write.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Replace FILE if it exists.
    #[arg(long)]
    pub overwrite: bool,
}

#[derive(Debug, clap::Args)]
#[command(long_about = "Joins the shard directories of one campaign (all N of them, each complete) into DIR: \
                        sweep.csv, summary.json, campaign.json and scenarios/ byte for byte what the unsharded \
                        `turret sweep` writes. Plots only if every shard has them (or --plots). A DIR that \
                        already holds a campaign is refused; --overwrite replaces what a merge writes there \
                        (campaign.json, sweep.csv, summary.json, scenarios/, plots/) and nothing else.")]
pub struct MergeArgs {
    /// Shard output directories (all N shards of one campaign).
    #[arg(required = true, value_name = "DIR")]
    pub dirs: Vec<PathBuf>,
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// No plots, even if the shards have them.
    #[arg(long, conflicts_with = "plots")]
    pub no_plots: bool,
    /// Plots, even if the shards were run with --no-plots.
    #[arg(long)]
    pub plots: bool,
    /// Replace the campaign --out holds (only the files and directories a merge writes).
    #[arg(long)]
    pub overwrite: bool,
}

pub(crate) fn parse_shard(s: &str) -> Result<[u64; 2], UsageError> {
    let bad = || UsageError(format!("--shard {s}: must be I/N with 0 <= I < N (e.g. 0/4)"));
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n) = (i.trim().parse::<u64>().map_err(|_| bad())?, n.trim().parse::<u64>().map_err(|_| bad())?);
    if n == 0 || i >= n {
        return Err(bad());
    }
    Ok([i, n])
}

pub(crate) fn load_spec(args: &CampaignArgs) -> anyhow::Result<Spec> {
    let d = &args.draw;
    let mut spec = match &d.config {
        None => Spec::builtin(),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| UsageError(format!("cannot read sweep file {}: {e}", p.display())))?;
            Spec::from_toml_str(&text).map_err(|e| UsageError(format!("{}: {e}", p.display())))?
        }
    };
    let c = &mut spec.campaign;
    c.count = d.count.unwrap_or(c.count);
    c.seed = d.seed.unwrap_or(c.seed);
    c.duration_s = d.duration.unwrap_or(c.duration_s);
    c.worst = args.worst.unwrap_or(c.worst);
    if let Some(l) = &args.laws {
        c.laws = l.iter().map(|s| s.trim().to_string()).collect();
    }
    spec.outcome.bound_rad = d.bound_rad.unwrap_or(spec.outcome.bound_rad);
    spec.outcome.settle_s = d.settle_s.unwrap_or(spec.outcome.settle_s);
    spec.validate().map_err(|e| UsageError(format!("sweep (file and command line): {e}")))?;
    Ok(spec)
}

pub use turret_sim::run_scenario;

/// `turret sweep scenario`: one scenario's reproducer, as the campaign would write it.
fn scenario(args: &ScenarioArgs) -> anyhow::Result<()> {
    let campaign = CampaignArgs { draw: args.draw.clone(), laws: Some(vec![args.law.clone()]), worst: None };
    let spec = load_spec(&campaign)?;
    let count = spec.campaign.count;
    if args.id >= count {
        return Err(UsageError(format!(
            "scenario {}: the campaign holds ids 0 to {} (--count {count})",
            args.id,
            count.saturating_sub(1)
        ))
        .into());
    }
    if args.out.exists() && !args.overwrite {
        return Err(UsageError(format!("{} exists: pass --overwrite to replace it", args.out.display())).into());
    }
    // (load_spec has validated the law's name.)
    let law = spec::sweep_law(&args.law).ok_or_else(|| UsageError(format!("--law {}: unknown law", args.law)))?;
    let mut s = draw::scenario(&spec, args.id);
    law.apply(&mut s.config.controller);
    let m = run_scenario(&s.config);
    let f = &s.feasibility;
    let text = output::reproducer_text(&spec, law.name, &s, m.outcome, f.feasible, &f.reason_text());
    std::fs::write(&args.out, text).with_context(|| format!("cannot write {}", args.out.display()))?;
    println!(
        "scenario {} of campaign seed {}, law {}: outcome {}, {}; wrote {} (`turret sim --config {} --out DIR` traces it)",
        args.id,
        spec.campaign.seed,
        law.name,
        m.outcome.as_str(),
        f.verdict_text(),
        args.out.display(),
        args.out.display()
    );
    Ok(())
}

/// Shows progress: a bar on a terminal, a line per 10 % otherwise.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    total: u64,
    next_tenth: u64,
    start: Instant,
}

impl Progress {
    fn new(total: u64) -> Progress {
        let bar = std::io::stderr().is_terminal().then(|| {
            let b = indicatif::ProgressBar::new(total);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "sweep [{elapsed_precise}] {bar:40} {pos}/{len} scenarios ({per_sec}, eta {eta}) {msg}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            b
        });
        Progress { bar, total, next_tenth: 1, start: Instant::now() }
    }

    fn update(&mut self, done: u64, not_bounded: u64) {
        if let Some(b) = &self.bar {
            b.set_position(done);
            b.set_message(format!("{not_bounded} not bounded"));
        } else {
            while self.next_tenth <= 10 && done * 10 >= self.next_tenth * self.total {
                eprintln!(
                    "sweep: {}0 % ({done}/{}), {not_bounded} not bounded, {:.1} s",
                    self.next_tenth,
                    self.total,
                    self.start.elapsed().as_secs_f64()
                );
                self.next_tenth += 1;
            }
        }
    }

    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish();
        }
    }
}

pub fn main(args: Args) -> anyhow::Result<()> {
    match args.command {
        Some(SweepCommand::Merge(m)) => return merge(&m),
        Some(SweepCommand::Submit(s)) => return submit::submit(&s),
        Some(SweepCommand::Status(s)) => return submit::status(&s),
        Some(SweepCommand::Scenario(s)) => return scenario(&s),
        None => {}
    }
    if args.print_default {
        print!("{}", spec::DEFAULT_SWEEP);
        return Ok(());
    }
    let spec = load_spec(&args.campaign)?;
    let shard = args.shard.as_deref().map(parse_shard).transpose()?;
    let jobs = match args.jobs {
        Some(0) => return Err(UsageError("--jobs 0: must be >= 1".into()).into()),
        Some(j) => j,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let campaign = CampaignFile { sweep: spec.to_toml_string(), shard };
    let names: Vec<String> = draw::scenario(&spec, 0).values.into_iter().map(|(n, _)| n).collect();
    // The laws in campaign order (validated by load_spec).
    let laws: Vec<&spec::SweepLaw> = spec.campaign.laws.iter().filter_map(|l| spec::sweep_law(l)).collect();
    let units = Units::new(spec.campaign.count, shard, laws.iter().map(|l| l.name).collect());
    let out = &args.out;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;

    // The directory is new, or holds this very campaign (then the rows it has are kept), never another one.
    let mut rows =
        Summarised::new(&spec.campaign.laws, names.len(), units.scenarios, spec.campaign.worst, spec.outcome.bound_rad);
    let csv_path = out.join("sweep.csv");
    let (resumed, append) = claim_campaign_dir(out, &campaign, &csv_path, &names, &units, &mut rows)?;
    // What the end writes again from the whole sweep.csv: a stale copy must not pass for this run's. The
    // reproducers of the rows kept are written again at the end (a killed run may have torn one).
    output::remove_outputs(out, &["summary.json", "throughput.json", "plots", "scenarios"])?;
    std::fs::create_dir_all(out.join("scenarios"))
        .with_context(|| format!("cannot create {}/scenarios", out.display()))?;
    output::write_campaign(out, &campaign)?;
    let mut sink =
        if append { output::CsvSink::append(&csv_path)? } else { output::CsvSink::create(&csv_path, &names)? };
    if resumed > 0 {
        eprintln!("sweep: resuming {}: {resumed} of {} closed loops already in sweep.csv", out.display(), units.len());
    }
    let todo = resumed..units.len();

    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        // A second handler cannot be installed in one process (tests call main once per process).
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let next = AtomicU64::new(0);
    let (tx, rx) = mpsc::channel::<(usize, Row, anyhow::Result<bool>)>();
    let start = Instant::now();
    let mut progress = Progress::new(units.len() as u64);
    let mut written = 0usize;
    let mut simulated_s = 0.0;
    let mut write_error = None;
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(todo.len().max(1)) {
            let tx = tx.clone();
            let (next, stop, spec, laws, units, todo) = (&next, &stop, &spec, &laws, &units, &todo);
            let out = out.as_path();
            scope.spawn(move || {
                while !stop.load(Ordering::SeqCst) {
                    let i = next.fetch_add(1, Ordering::SeqCst) as usize;
                    if todo.start + i >= todo.end {
                        break;
                    }
                    let (id, name) = units.get(todo.start + i);
                    let Some(law) = laws.iter().find(|l| l.name == name) else { break };
                    let mut s = draw::scenario(spec, id);
                    law.apply(&mut s.config.controller);
                    let row = Row::new(&s, law.name, run_scenario(&s.config));
                    // Written here, in parallel and without drawing the scenario again, rather than at the end.
                    let reproduced = if output::always_reproduced(&row) {
                        let (o, f, why) = (row.metrics.outcome, row.feasible, &row.infeasible_reason);
                        output::write_reproducer(out, spec, law.name, &s, o, f, why).map(|()| true)
                    } else {
                        Ok(false)
                    };
                    if tx.send((i, row, reproduced)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        // Rows arrive as they finish; they are written in unit (id, law) order, so at most about `jobs` wait here.
        let mut waiting = std::collections::BTreeMap::new();
        for (i, row, reproduced) in rx {
            waiting.insert(i, (row, reproduced));
            while let Some((row, reproduced)) = waiting.remove(&written) {
                if write_error.is_none()
                    && let Err(e) = reproduced.and_then(|r| {
                        sink.write(&row)?;
                        rows.push(&row, r)
                    })
                {
                    write_error = Some(e);
                    stop.store(true, Ordering::SeqCst);
                }
                simulated_s += row.metrics.cycles as f64 * 1e-3;
                written += 1;
                progress.update((resumed + written) as u64, rows.not_bounded());
            }
        }
    });
    progress.finish();
    if let Some(e) = write_error {
        return Err(e);
    }
    sink.flush()?;
    let wall_s = start.elapsed().as_secs_f64();
    let interrupted = rows.len() < units.len();
    let summary = output::write_summary(out, &spec, &names, &rows, interrupted, args.no_plots, jobs)?;
    let per_wall_s = simulated_s / wall_s.max(1e-9);
    let throughput = serde_json::json!({
        "jobs": jobs, "scenarios": written, "resumed_after": resumed, "wall_s": wall_s, "simulated_s": simulated_s,
        "scenario_s_per_wall_s": per_wall_s, "scenario_s_per_wall_s_per_job": per_wall_s / jobs as f64,
    });
    std::fs::write(out.join("throughput.json"), serde_json::to_string_pretty(&throughput)? + "\n")?;
    for line in &summary.headline {
        println!("sweep: {line}");
    }
    for (law, id, file) in &summary.worst {
        println!("  worst {law}: scenario {id} ({})", out.join(file).display());
    }
    println!(
        "  {written} closed loops, {simulated_s:.0} simulated s in {wall_s:.1} s wall on {jobs} jobs: \
         {per_wall_s:.0} scenario-s per wall s ({:.0} per job); {}",
        per_wall_s / jobs as f64,
        out.display()
    );
    if interrupted {
        bail!(
            "interrupted: {} of {} closed loops ran; their rows and summary are in {} (the same command resumes)",
            rows.len(),
            units.len(),
            out.display()
        );
    }
    Ok(())
}

/// Whether `out` may take this campaign: a new directory, or one holding this very campaign, whose rows are
/// read back into `rows` (a resumed run). Another campaign's directory is refused. Returns the rows kept and
/// whether sweep.csv is appended to.
fn claim_campaign_dir<'u>(
    out: &std::path::Path,
    campaign: &CampaignFile,
    csv_path: &std::path::Path,
    names: &[String],
    units: &Units<'u>,
    rows: &mut Summarised,
) -> anyhow::Result<(usize, bool)> {
    Ok(match output::read_campaign(out)? {
        Some(prev) if prev != *campaign => {
            return Err(UsageError(format!(
                "{} holds another campaign (its campaign.json differs from this one's sweep file, count, seed or \
         shard): choose another --out",
                out.display()
            ))
            .into());
        }
        Some(_) if csv_path.exists() => {
            let kept =
                output::CsvSource::resume(csv_path, names, units.len(), |i| units.get(i), |r| rows.push(&r, false))
                    .with_context(|| format!("cannot resume from {}", csv_path.display()))?;
            (kept, true)
        }
        Some(_) => (0, false),
        None => {
            if let Some(f) = output::RUN_OUTPUTS.iter().find(|f| out.join(f).exists()) {
                return Err(UsageError(format!(
                    "{} holds {f} but no campaign.json: not a campaign this can resume; choose another --out",
                    out.display()
                ))
                .into());
            }
            (0, false)
        }
    })
}

/// The units of work of a campaign or shard, one scenario with one law each, in (id, law) order (the order of
/// sweep.csv): computed from their index, not listed, so a large campaign costs no memory here.
struct Units<'a> {
    first: u64,
    step: u64,
    scenarios: usize,
    laws: Vec<&'a str>,
}

impl<'a> Units<'a> {
    fn new(count: u64, shard: Option<[u64; 2]>, laws: Vec<&'a str>) -> Units<'a> {
        let [first, step] = shard.unwrap_or([0, 1]);
        let scenarios = count.saturating_sub(first).div_ceil(step) as usize;
        Units { first, step, scenarios, laws }
    }

    fn len(&self) -> usize {
        self.scenarios * self.laws.len()
    }

    /// The (id, law) of unit `i < len()`.
    fn get(&self, i: usize) -> (u64, &'a str) {
        let l = self.laws.len();
        (self.first + (i / l) as u64 * self.step, self.laws[i % l])
    }
}

/// The scenario ids of a campaign of `count`, or of one shard of it, in order.
pub(crate) fn shard_ids(count: u64, shard: Option<[u64; 2]>) -> Vec<u64> {
    match shard {
        Some([i, n]) => (i..count).step_by(n as usize).collect(),
        None => (0..count).collect(),
    }
}

fn merge(args: &MergeArgs) -> anyhow::Result<()> {
    let usage = |m: String| -> anyhow::Error { UsageError(m).into() };
    for dir in &args.dirs {
        if same_dir(dir, &args.out) {
            return Err(usage(format!("--out {}: is one of the shards", args.out.display())));
        }
    }
    // Checked before any shard is read, so a refused merge leaves everything as it was.
    if !args.overwrite
        && let Some(f) = output::MERGE_OUTPUTS.iter().find(|f| args.out.join(f).exists())
    {
        return Err(usage(format!(
            "--out {} already holds a campaign ({f}): merge into a new directory, or --overwrite to replace what a \
             merge writes there (campaign.json, sweep.csv, summary.json, scenarios/, plots/)",
            args.out.display()
        )));
    }
    let mut campaign: Option<CampaignFile> = None;
    let mut by_index: Vec<Option<&PathBuf>> = Vec::new();
    for dir in &args.dirs {
        let c = output::read_campaign(dir)?
            .ok_or_else(|| usage(format!("{}: no campaign.json (not a shard directory)", dir.display())))?;
        let Some(shard) = c.shard.filter(|s| s[0] < s[1]) else {
            return Err(usage(format!("{}: not a shard (no --shard I/N in its campaign.json)", dir.display())));
        };
        if let Some(first) = &campaign
            && (first.sweep != c.sweep || first.shard.map(|s| s[1]) != Some(shard[1]))
        {
            return Err(usage(format!(
                "{}: a shard of another campaign than {}",
                dir.display(),
                args.dirs[0].display()
            )));
        }
        by_index.resize(shard[1] as usize, None);
        if by_index[shard[0] as usize].is_some() {
            return Err(usage(format!("{}: shard {}/{} given twice", dir.display(), shard[0], shard[1])));
        }
        by_index[shard[0] as usize] = Some(dir);
        campaign = Some(c);
    }
    let Some(mut campaign) = campaign else { bail!("no shard given") };
    let n = by_index.len() as u64;
    let missing: Vec<usize> = (0..by_index.len()).filter(|&i| by_index[i].is_none()).collect();
    if !missing.is_empty() {
        return Err(usage(format!("shards {missing:?} of {n} are missing")));
    }
    let dirs: Vec<&PathBuf> = by_index.into_iter().flatten().collect();
    campaign.shard = None;
    let spec = Spec::from_toml_str(&campaign.sweep).map_err(|e| usage(format!("campaign.json sweep: {e}")))?;
    raise_open_file_limit(dirs.len() as u64 + 64);
    let mut sources = Vec::with_capacity(dirs.len());
    for dir in &dirs {
        let src = output::CsvSource::open(&dir.join("sweep.csv"))?;
        if sources.first().is_some_and(|f: &output::CsvSource| f.names != src.names) {
            return Err(usage(format!("{}: sweep.csv columns differ from {}'s", dir.display(), dirs[0].display())));
        }
        sources.push(src);
    }
    let names = sources[0].names.clone();
    let plots = args.plots || (!args.no_plots && dirs.iter().all(|d| d.join("plots").is_dir()));

    if args.overwrite {
        output::remove_outputs(&args.out, output::MERGE_OUTPUTS)?;
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let laws = &spec.campaign.laws;
    let joined = (|| -> anyhow::Result<Summarised> {
        output::write_campaign(&args.out, &campaign)?;
        let mut sink = output::CsvSink::create(&args.out.join("sweep.csv"), &names)?;
        let mut rows = Summarised::new(
            laws,
            names.len(),
            spec.campaign.count as usize,
            spec.campaign.worst,
            spec.outcome.bound_rad,
        );
        // Shard i holds ids i, i + n, ... in order, each with its laws in campaign order: reading them
        // round-robin, one id's rows at a time, gives the whole campaign in order.
        for id in 0..spec.campaign.count {
            let i = (id % n) as usize;
            for (j, law) in laws.iter().enumerate() {
                let row = sources[i].next_row()?.ok_or_else(|| {
                    let expected = shard_ids(spec.campaign.count, Some([i as u64, n])).len() * laws.len();
                    usage(format!(
                        "{}: incomplete, its sweep.csv ends after {} of {expected} closed loops (rerun the shard: \
                         it resumes)",
                        dirs[i].display(),
                        (id / n) as usize * laws.len() + j
                    ))
                })?;
                if row.id != id || &row.law != law {
                    bail!(
                        "{}: sweep.csv holds scenario {} law {} where {id} law {law} belongs",
                        dirs[i].display(),
                        row.id,
                        row.law
                    );
                }
                sink.write(&row)?;
                rows.push(&row, false)?;
            }
        }
        for (src, dir) in sources.iter_mut().zip(&dirs) {
            if let Some(row) = src.next_row()? {
                bail!("{}: sweep.csv holds scenario {} beyond the campaign", dir.display(), row.id);
            }
        }
        sink.flush()?;
        Ok(rows)
    })();
    let rows = match joined {
        Ok(b) => b,
        Err(e) => {
            // No half-merged directory that could pass for a campaign.
            let _ = output::remove_outputs(&args.out, &["campaign.json", "sweep.csv"]);
            return Err(e);
        }
    };
    let jobs = std::thread::available_parallelism().map_or(1, |n| n.get());
    let written = output::write_summary(&args.out, &spec, &names, &rows, false, !plots, jobs)?;
    println!("sweep merge: {} shards -> {}:", n, args.out.display());
    for line in &written.headline {
        println!("  {line}");
    }
    Ok(())
}

fn same_dir(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    }
}

/// A merge of many shards reads all their files at once: up to the hard limit of open files.
fn raise_open_file_limit(want: u64) {
    use nix::sys::resource::{Resource, getrlimit, setrlimit};
    if let Ok((soft, hard)) = getrlimit(Resource::RLIMIT_NOFILE)
        && soft < want
    {
        let _ = setrlimit(Resource::RLIMIT_NOFILE, want.min(hard), hard);
    }
}

#[cfg(test)]
#[test]
fn units_are_the_shards_ids_with_each_law_in_order() {
    for (count, shard) in [(10, None), (10, Some([0, 3])), (10, Some([2, 3])), (2, Some([3, 4])), (0, None)] {
        let u = Units::new(count, shard, vec!["a", "b"]);
        let listed: Vec<(u64, &str)> =
            shard_ids(count, shard).into_iter().flat_map(|id| [(id, "a"), (id, "b")]).collect();
        assert_eq!((0..u.len()).map(|i| u.get(i)).collect::<Vec<_>>(), listed, "{count} {shard:?}");
    }
}

/// For `turret sim`: the path of the metrics file of a run directory.
pub fn metrics_path(dir: &Path) -> PathBuf {
    dir.join("metrics.json")
}
