//! `turret sweep`: a Monte Carlo campaign of closed loops over scenarios drawn from a seed, in parallel,
//! sharded across machines if need be, and `turret sweep merge` to put shards back together.

mod draw;
pub mod feasibility;
mod output;
mod plots;
mod spec;
#[cfg(test)]
mod tests;

use crate::UsageError;
use anyhow::{Context, bail};
use output::{CampaignFile, Row};
use spec::Spec;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, mpsc};
use std::time::Instant;
pub use turret_tools::metrics;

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
                  by outcome.settle_s (t_min_s, a lower bound); docs/robustness.md.\n\n\
                  Writes DIR/sweep.csv (one row per scenario and law: the drawn values, feasible, \
                  infeasible_reason, t_min_s, the limits in V, outcome and figures), DIR/summary.json (per \
                  law \"N of M feasible scenarios bounded\", the side-by-side table, quantiles, the worst, \
                  the drawn values' influence), DIR/plots/ (fraction bounded over limit / need, one line per \
                  law), DIR/campaign.json and, for each law's worst K and every feasible scenario it did not \
                  bound, DIR/scenarios/scenario-ID-LAW.toml, which `turret sim --config FILE --out D` \
                  reproduces exactly (D/metrics.json). Outcomes: diverged (with time and quantity), unbounded \
                  (|e_i| > outcome.bound_rad after outcome.settle_s), bounded.\n\n\
                  Ctrl-C stops taking scenarios, keeps the finished rows and writes the summary of what ran \
                  (exit 1). Without --config the built-in campaign runs (`--print-default` shows it)."
)]
pub struct Args {
    #[command(subcommand)]
    pub command: Option<SweepCommand>,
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
    /// Laws run side by side on every scenario, comma-separated (default: campaign.laws): arc (the paper's
    /// adaptive law), arc-freeze (alpha-hat frozen while clipped), lqr (the LQR baseline), arc-sat
    /// (saturation-aware ARC on a shaped reference).
    #[arg(long, value_name = "LAW,LAW", value_delimiter = ',')]
    pub laws: Option<Vec<String>>,
    /// Unbounded above this |e_i| after --settle-s (default: outcome.bound_rad).
    #[arg(long, value_name = "RAD")]
    pub bound_rad: Option<f64>,
    /// Start of the window the bound is checked over (default: outcome.settle_s).
    #[arg(long, value_name = "S")]
    pub settle_s: Option<f64>,
    /// Reproducer configs for the K worst (default: campaign.worst).
    #[arg(long, value_name = "K")]
    pub worst: Option<usize>,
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

#[derive(Debug, clap::Subcommand)]
pub enum SweepCommand {
    /// Join shard directories of one campaign into what the unsharded sweep writes.
    Merge(MergeArgs),
}

#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// Shard output directories (all N shards of one campaign).
    #[arg(required = true, value_name = "DIR")]
    pub dirs: Vec<PathBuf>,
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    #[arg(long)]
    pub no_plots: bool,
}

fn parse_shard(s: &str) -> Result<[u64; 2], UsageError> {
    let bad = || UsageError(format!("--shard {s}: must be I/N with 0 <= I < N (e.g. 0/4)"));
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n) = (i.trim().parse::<u64>().map_err(|_| bad())?, n.trim().parse::<u64>().map_err(|_| bad())?);
    if n == 0 || i >= n {
        return Err(bad());
    }
    Ok([i, n])
}

fn load_spec(args: &Args) -> anyhow::Result<Spec> {
    let mut spec = match &args.config {
        None => Spec::builtin(),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| UsageError(format!("cannot read sweep file {}: {e}", p.display())))?;
            Spec::from_toml_str(&text).map_err(|e| UsageError(format!("{}: {e}", p.display())))?
        }
    };
    let c = &mut spec.campaign;
    c.count = args.count.unwrap_or(c.count);
    c.seed = args.seed.unwrap_or(c.seed);
    c.duration_s = args.duration.unwrap_or(c.duration_s);
    c.worst = args.worst.unwrap_or(c.worst);
    if let Some(l) = &args.laws {
        c.laws = l.iter().map(|s| s.trim().to_string()).collect();
    }
    spec.outcome.bound_rad = args.bound_rad.unwrap_or(spec.outcome.bound_rad);
    spec.outcome.settle_s = args.settle_s.unwrap_or(spec.outcome.settle_s);
    spec.validate().map_err(|e| UsageError(format!("sweep (file and command line): {e}")))?;
    Ok(spec)
}

pub use turret_tools::run_scenario;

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
    if let Some(SweepCommand::Merge(m)) = args.command {
        return merge(&m);
    }
    if args.print_default {
        print!("{}", spec::DEFAULT_SWEEP);
        return Ok(());
    }
    let spec = load_spec(&args)?;
    let shard = args.shard.as_deref().map(parse_shard).transpose()?;
    let jobs = match args.jobs {
        Some(0) => return Err(UsageError("--jobs 0: must be >= 1".into()).into()),
        Some(j) => j,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let ids: Vec<u64> = match shard {
        Some([i, n]) => (i..spec.campaign.count).step_by(n as usize).collect(),
        None => (0..spec.campaign.count).collect(),
    };
    let campaign = CampaignFile { sweep: spec.to_toml_string(), shard };
    let names: Vec<String> = draw::scenario(&spec, 0).values.into_iter().map(|(n, _)| n).collect();
    // The laws in campaign order (validated by load_spec).
    let laws: Vec<&spec::SweepLaw> = spec.campaign.laws.iter().filter_map(|l| spec::sweep_law(l)).collect();
    let n_laws = laws.len();
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;

    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        // A second handler cannot be installed in one process (tests call main once per process).
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let next = AtomicU64::new(0);
    let (tx, rx) = mpsc::channel::<Row>();
    let start = Instant::now();
    // One unit of work is one scenario with one law, so the laws of a slow scenario spread over the jobs.
    let units = ids.len() * n_laws;
    let mut rows = Vec::with_capacity(units);
    let mut progress = Progress::new(units as u64);
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(units.max(1)) {
            let tx = tx.clone();
            let (ids, next, stop, spec, laws) = (&ids, &next, &stop, &spec, &laws);
            scope.spawn(move || {
                while !stop.load(Ordering::SeqCst) {
                    let i = next.fetch_add(1, Ordering::SeqCst) as usize;
                    let Some(&id) = ids.get(i / n_laws) else { break };
                    let law = laws[i % n_laws];
                    let mut s = draw::scenario(spec, id);
                    law.apply(&mut s.config.controller);
                    let m = run_scenario(&s.config);
                    if tx.send(Row::new(&s, law.name, m)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        let mut not_bounded = 0;
        for row in rx {
            not_bounded += u64::from(row.metrics.outcome != metrics::Outcome::Bounded);
            rows.push(row);
            progress.update(rows.len() as u64, not_bounded);
        }
    });
    progress.finish();
    let wall_s = start.elapsed().as_secs_f64();
    let interrupted = rows.len() < units;
    let written = output::write_all(&args.out, &spec, &campaign, &names, &mut rows, interrupted, args.no_plots)?;
    let simulated_s: f64 = rows.iter().map(|r| r.metrics.cycles as f64 * 1e-3).sum();
    let throughput = serde_json::json!({
        "jobs": jobs, "scenarios": rows.len(), "wall_s": wall_s, "simulated_s": simulated_s,
        "scenario_s_per_wall_s": simulated_s / wall_s.max(1e-9),
    });
    std::fs::write(args.out.join("throughput.json"), serde_json::to_string_pretty(&throughput)? + "\n")?;
    for line in &written.headline {
        println!("sweep: {line}");
    }
    for (law, id, file) in &written.worst {
        println!("  worst {law}: scenario {id} ({})", args.out.join(file).display());
    }
    println!(
        "  {} closed loops, {simulated_s:.0} simulated s in {wall_s:.1} s wall on {jobs} jobs: {:.0} scenario-s per wall s; {}",
        rows.len(),
        simulated_s / wall_s.max(1e-9),
        args.out.display()
    );
    if interrupted {
        bail!(
            "interrupted: {} of {} closed loops ran; their rows and summary are in {}",
            rows.len(),
            units,
            args.out.display()
        );
    }
    Ok(())
}

fn merge(args: &MergeArgs) -> anyhow::Result<()> {
    let mut campaign: Option<CampaignFile> = None;
    let mut names: Option<Vec<String>> = None;
    let mut rows = Vec::new();
    let mut seen = Vec::new();
    for dir in &args.dirs {
        let path = dir.join("campaign.json");
        let text = std::fs::read_to_string(&path).map_err(|e| UsageError(format!("{}: {e}", path.display())))?;
        let c: CampaignFile =
            serde_json::from_str(&text).map_err(|e| UsageError(format!("{}: {e}", path.display())))?;
        let Some(shard) = c.shard else {
            return Err(UsageError(format!("{}: not a shard (no --shard)", dir.display())).into());
        };
        if let Some(first) = &campaign
            && (first.sweep != c.sweep || first.shard.map(|s| s[1]) != Some(shard[1]))
        {
            return Err(UsageError(format!(
                "{}: a shard of another campaign than {}",
                dir.display(),
                args.dirs[0].display()
            ))
            .into());
        }
        if seen.contains(&shard[0]) {
            return Err(UsageError(format!("{}: shard {}/{} given twice", dir.display(), shard[0], shard[1])).into());
        }
        seen.push(shard[0]);
        let (n, mut r) = output::read_csv(&dir.join("sweep.csv"))?;
        if names.as_ref().is_some_and(|m| *m != n) {
            return Err(UsageError(format!("{}: sweep.csv columns differ", dir.display())).into());
        }
        names = Some(n);
        rows.append(&mut r);
        campaign = Some(c);
    }
    let (Some(mut campaign), Some(names)) = (campaign, names) else { bail!("no shard given") };
    let n = campaign.shard.map_or(1, |s| s[1]);
    if seen.len() as u64 != n {
        let missing: Vec<u64> = (0..n).filter(|i| !seen.contains(i)).collect();
        return Err(UsageError(format!("shards {missing:?} of {n} are missing")).into());
    }
    campaign.shard = None;
    let spec = Spec::from_toml_str(&campaign.sweep).map_err(|e| UsageError(format!("campaign.json sweep: {e}")))?;
    let interrupted = rows.len() as u64 != spec.campaign.count * spec.campaign.laws.len() as u64;
    let written = output::write_all(&args.out, &spec, &campaign, &names, &mut rows, interrupted, args.no_plots)?;
    println!("sweep merge: {} shards -> {}:", n, args.out.display());
    for line in &written.headline {
        println!("  {line}");
    }
    Ok(())
}

/// For `turret sim`: the path of the metrics file of a run directory.
pub fn metrics_path(dir: &Path) -> PathBuf {
    dir.join("metrics.json")
}
