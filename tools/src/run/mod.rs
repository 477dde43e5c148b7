//! `turret run`: launch `plant-emu` and `controller` as two real-time processes on one run directory, show a
//! live status while they run, forward SIGINT/SIGTERM, then produce and print the report.
//!
//! The launcher never touches the RT path: the live status is read off the growing `trace.csv` that the
//! controller's non-RT writer thread produces.

mod live;

use crate::UsageError;
use anyhow::Context as _;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use turret_config::{Config, Law};
use turret_telemetry::{ProcessStatus, status_file_name};

/// How long the controller may wait for the plant's first state (its --connect-timeout-s default).
const CONNECT_TIMEOUT_S: f64 = 5.0;
/// After a stop request (signal, or a peer that ended), how long a child gets before SIGKILL.
const STOP_GRACE: Duration = Duration::from_secs(5);
/// After the controller ended, how long the plant gets to see END_OF_RUN and stop by itself.
const PLANT_END_GRACE: Duration = Duration::from_secs(2);

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LawArg {
    /// Sampled ARC with the per-axis gain cap (DESIGN.md section 3).
    Arc,
    /// LQR baseline (100)-(102).
    Lqr,
    /// The paper's continuous-time law as printed; diverges when sampled.
    ArcPaper,
}

impl From<LawArg> for Law {
    fn from(l: LawArg) -> Law {
        match l {
            LawArg::Arc => Law::Arc,
            LawArg::Lqr => Law::Lqr,
            LawArg::ArcPaper => Law::ArcPaper,
        }
    }
}

#[derive(Debug, clap::Args)]
#[command(long_about = "Launch plant-emu (first) and controller (second) as separate real-time processes, \
    with one unique iceoryx2 service prefix per run, and collect everything into one run directory: \
    config.toml (the full effective configuration both processes read), trace.csv, *.hlog, the status files, \
    then summary.json, report.txt and plots.\n\n\
    The two binaries are looked up next to this executable (build them with \
    `cargo build --release --workspace --bins`). SIGINT/SIGTERM are forwarded to both; they stop cleanly and \
    the report is still written, naming the fault. Exit 0 only if both processes completed the run, \
    1 otherwise, 2 for a refused configuration.")]
pub struct Args {
    /// Length of the run, s (default: run.duration_s of the configuration, 10).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Control law (default: controller.law of the configuration, arc).
    #[arg(long, value_enum)]
    pub law: Option<LawArg>,
    /// TOML file overlaid on the embedded defaults.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Run directory (default: <run.out_dir>/<UTC timestamp>/).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// No clocks: the plant advances one period per command (trace equals `turret sim --delay-samples 1`).
    #[arg(long)]
    pub lockstep: bool,
    /// Refuse to run (exit 2) if any RT setting (SCHED_FIFO, affinity, mlockall, cpu_dma_latency) fails.
    #[arg(long)]
    pub require_rt: bool,
    /// Do not draw plots in the report.
    #[arg(long)]
    pub no_plots: bool,
    /// Also record the run as MCAP into FILE while it runs (what `turret export` writes), from the trace the
    /// controller's writer thread writes; the events and final counters are added at the end.
    #[arg(long, value_name = "FILE")]
    pub mcap: Option<PathBuf>,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let config = effective_config(&args)?;
    let (controller_bin, plant_bin) = find_binaries()?;
    let dir = make_run_dir(args.out.as_deref(), &config)?;
    let config_path = dir.join("config.toml");
    std::fs::write(&config_path, config.to_toml_string())
        .with_context(|| format!("cannot write {}", config_path.display()))?;
    let prefix = unique_prefix(&config.rt.service_prefix);
    let mode = if args.lockstep { "lockstep" } else { "run" };
    eprintln!(
        "turret: {mode} of {} s ({} cycles, law {}) in {}, service prefix `{prefix}`",
        config.run.duration_s,
        config.run.cycles(config.rt.period_ns),
        config.controller.law.as_str(),
        dir.display()
    );

    // A handler that only records the signal (turret-rt's, shared with the RT shells): the children start with
    // the default disposition and an unblocked mask, so a forwarded signal reaches their own handlers.
    turret_rt::signal::install_stop_handler().map_err(|e| anyhow::anyhow!(e))?;

    let child_args = ChildArgs {
        config: &config_path,
        out: &dir,
        prefix: &prefix,
        lockstep: args.lockstep,
        require_rt: args.require_rt,
    };
    let mut plant = spawn(&plant_bin, &child_args).with_context(|| format!("cannot start {}", plant_bin.display()))?;
    let mut controller = match spawn(&controller_bin, &child_args) {
        Ok(c) => c,
        Err(e) => {
            stop(&mut plant, "plant-emu");
            return Err(e).with_context(|| format!("cannot start {}", controller_bin.display()));
        }
    };

    let mut mcap = match &args.mcap {
        Some(path) => match crate::export::McapSink::create(path, &config, Some(mode)) {
            Ok(sink) => Some(sink),
            Err(e) => {
                stop(&mut controller, "controller");
                stop(&mut plant, "plant-emu");
                return Err(e);
            }
        },
        None => None,
    };
    let outcome = supervise(&mut plant, &mut controller, &config, &dir, args.lockstep, &mut mcap);
    if let Some(sink) = mcap {
        let written = finish_mcap(sink, &dir, &config);
        match (&written, &args.mcap) {
            (Ok(n), Some(path)) => eprintln!("turret: {n} MCAP messages in {}", path.display()),
            (Err(e), Some(path)) => eprintln!("turret: error: the MCAP recording {} failed: {e:#}", path.display()),
            _ => {}
        }
    }
    let stopped_by = turret_rt::signal::stop_signal().and_then(|s| Signal::try_from(s).ok());

    let verdict = judge(&dir, &outcome, stopped_by);
    if let Some(refused) = verdict.refused {
        // Nothing ran: no report to make.
        return Err(UsageError(refused).into());
    }
    let report = produce_report(&dir, mode, args.no_plots);
    match &report {
        Ok((text, sound)) => {
            print!("{text}");
            // The exit code says whether both processes completed; input problems are the report's to list.
            if !sound {
                eprintln!("turret: warning: the report lists problems in the run's files");
            }
        }
        Err(e) => eprintln!("turret: error: the report of {} could not be produced: {e:#}", dir.display()),
    }

    if !verdict.problems.is_empty() {
        anyhow::bail!("the run in {} did not complete: {}", dir.display(), verdict.problems.join("; "));
    }
    Ok(())
}

/// Defaults, then FILE, then the command line; validated as a whole, plus the online-CPU rule the binaries
/// also apply, so a bad value is refused before anything starts.
fn effective_config(args: &Args) -> anyhow::Result<Config> {
    let mut config = crate::config_cmd::load(args.config.as_deref())?;
    if let Some(d) = args.duration {
        config.run.duration_s = d;
    }
    if let Some(l) = args.law {
        config.controller.law = l.into();
    }
    if args.require_rt {
        config.rt.require_rt = true;
    }
    config.validate().map_err(|e| UsageError(e.to_string()))?;
    let online = online_cpus();
    for (key, cpu) in [("rt.controller_cpu", config.rt.controller_cpu), ("rt.plant_cpu", config.rt.plant_cpu)] {
        if cpu >= online {
            return Err(UsageError(format!(
                "config key `{key}` = {cpu}: this machine has {online} online CPUs (0..={}); pick one of them",
                online.saturating_sub(1)
            ))
            .into());
        }
    }
    Ok(config)
}

/// Number of online CPUs (highest id + 1 of /sys/devices/system/cpu/online, e.g. "0-1" -> 2).
fn online_cpus() -> usize {
    let from_sysfs = std::fs::read_to_string("/sys/devices/system/cpu/online").ok().and_then(|s| {
        s.trim().split(',').filter_map(|part| part.rsplit('-').next()?.parse::<usize>().ok()).max().map(|m| m + 1)
    });
    from_sysfs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

/// `controller` and `plant-emu` live next to `turret` (cargo puts all workspace binaries in one directory).
fn find_binaries() -> anyhow::Result<(PathBuf, PathBuf)> {
    let exe = std::env::current_exe().context("cannot locate the turret executable")?;
    let dir = exe.parent().context("the turret executable has no parent directory")?;
    let find = |name: &str| -> anyhow::Result<PathBuf> {
        let p = dir.join(name);
        if p.is_file() {
            Ok(p)
        } else {
            anyhow::bail!(
                "`{name}` not found next to turret in {}: build them with cargo build --release --workspace --bins",
                dir.display()
            )
        }
    };
    Ok((find("controller")?, find("plant-emu")?))
}

fn make_run_dir(out: Option<&Path>, config: &Config) -> anyhow::Result<PathBuf> {
    if let Some(dir) = out {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create run directory {}", dir.display()))?;
        return Ok(dir.to_path_buf());
    }
    let parent = PathBuf::from(&config.run.out_dir);
    std::fs::create_dir_all(&parent).with_context(|| format!("cannot create {}", parent.display()))?;
    let stamp = utc_stamp(SystemTime::now());
    // create_dir (not _all) claims the name atomically; two runs in one second get -2, -3, ...
    for n in 1..1000 {
        let name = if n == 1 { stamp.clone() } else { format!("{stamp}-{n}") };
        let dir = parent.join(name);
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e).with_context(|| format!("cannot create run directory {}", dir.display())),
        }
    }
    anyhow::bail!("cannot find a free run directory name under {}", parent.display())
}

/// `YYYYMMDDTHHMMSSZ` in UTC (civil-from-days, Howard Hinnant's algorithm; no time-zone database needed).
fn utc_stamp(t: SystemTime) -> String {
    let secs = t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}{month:02}{day:02}T{:02}{:02}{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}

/// The configured prefix made unique per run, so two runs (or a crashed run's leftovers) never share services.
fn unique_prefix(base: &str) -> String {
    let nanos = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos());
    format!("{base}-{}-{:x}", std::process::id(), (nanos % (1u128 << 40)) as u64)
}

struct ChildArgs<'a> {
    config: &'a Path,
    out: &'a Path,
    prefix: &'a str,
    lockstep: bool,
    require_rt: bool,
}

fn spawn(bin: &Path, a: &ChildArgs<'_>) -> std::io::Result<Child> {
    let mut cmd = Command::new(bin);
    cmd.arg("--config").arg(a.config).arg("--out").arg(a.out).arg("--service-prefix").arg(a.prefix);
    if a.lockstep {
        cmd.arg("--lockstep");
    }
    if a.require_rt {
        cmd.arg("--require-rt");
    }
    // Own process group: a terminal's Ctrl-C reaches turret only, which forwards it exactly once.
    cmd.stdin(Stdio::null()).process_group(0);
    cmd.spawn()
}

fn signal(child: &Child, sig: Signal) {
    // The child may have exited already (ESRCH); nothing to do then.
    let _ = kill(Pid::from_raw(child.id() as i32), sig);
}

/// SIGTERM, then SIGKILL after the grace period; returns the exit status.
fn stop(child: &mut Child, name: &str) -> Option<ExitStatus> {
    if let Ok(Some(st)) = child.try_wait() {
        return Some(st);
    }
    signal(child, Signal::SIGTERM);
    wait_until(child, Instant::now() + STOP_GRACE).or_else(|| {
        eprintln!("turret: {name} did not stop within {} s of SIGTERM; killing it", STOP_GRACE.as_secs());
        let _ = child.kill();
        child.wait().ok()
    })
}

fn wait_until(child: &mut Child, deadline: Instant) -> Option<ExitStatus> {
    loop {
        match child.try_wait() {
            Ok(Some(st)) => return Some(st),
            Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(20)),
            _ => return None,
        }
    }
}

#[derive(Debug, Default)]
struct Outcome {
    plant: Option<ExitStatus>,
    controller: Option<ExitStatus>,
    /// Stops turret had to impose, in words (for the verdict).
    interventions: Vec<String>,
}

/// Waits for both children, printing the live status, forwarding stop signals, and cleaning up a side whose
/// peer has ended.
fn supervise(
    plant: &mut Child,
    controller: &mut Child,
    config: &Config,
    dir: &Path,
    lockstep: bool,
    mcap: &mut Option<crate::export::McapSink>,
) -> Outcome {
    let mut out = Outcome::default();
    let total = config.run.cycles(config.rt.period_ns);
    let mut live = live::LiveStatus::new(dir.join("trace.csv"), total);
    // A generous wall-clock limit: connection, the run itself (lock-step may be slower or faster), teardown.
    let limit =
        Duration::from_secs_f64(CONNECT_TIMEOUT_S + config.run.duration_s * if lockstep { 10.0 } else { 1.0 } + 30.0);
    let started = Instant::now();
    let mut forwarded = false;
    let mut last_status = Instant::now();
    let mut controller_ended_at: Option<Instant> = None;

    loop {
        if out.controller.is_none() {
            out.controller = controller.try_wait().ok().flatten();
            if out.controller.is_some() {
                controller_ended_at = Some(Instant::now());
            }
        }
        if out.plant.is_none() {
            out.plant = plant.try_wait().ok().flatten();
            if let Some(st) = out.plant
                && !st.success()
                && out.controller.is_none()
            {
                // No one will restart the plant: the controller would only publish safe commands until the end.
                eprintln!("turret: plant-emu ended ({}) before the controller; stopping the controller", describe(st));
                out.interventions.push(format!("plant-emu ended early ({})", describe(st)));
                out.controller = stop(controller, "controller");
            }
        }
        if out.plant.is_some() && out.controller.is_some() {
            break;
        }
        if let Some(sig) = turret_rt::signal::stop_signal()
            && !forwarded
        {
            forwarded = true;
            if let Ok(s) = Signal::try_from(sig) {
                live.finish();
                eprintln!("turret: {s} received; stopping both processes");
                for child in [&*controller, &*plant] {
                    signal(child, s);
                }
            }
        }
        if forwarded && started.elapsed() > limit + STOP_GRACE {
            break;
        }
        if let Some(t) = controller_ended_at
            && out.plant.is_none()
            && t.elapsed() > PLANT_END_GRACE
        {
            eprintln!("turret: the controller ended but plant-emu is still running; stopping it");
            out.interventions.push("plant-emu had to be stopped after the controller ended".into());
            out.plant = stop(plant, "plant-emu");
            break;
        }
        if !forwarded && started.elapsed() > limit {
            live.finish();
            eprintln!(
                "turret: the run exceeded its wall-clock limit of {} s; stopping both processes",
                limit.as_secs()
            );
            out.interventions.push(format!("wall-clock limit of {} s exceeded", limit.as_secs()));
            break;
        }
        if last_status.elapsed() >= Duration::from_secs(1) && !forwarded {
            last_status = Instant::now();
            live.update();
            record(mcap, &live.new_rows);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    if out.controller.is_none() {
        out.controller = stop(controller, "controller");
    }
    if out.plant.is_none() {
        out.plant = stop(plant, "plant-emu");
    }
    live.update();
    record(mcap, &live.new_rows);
    live.finish();
    out
}

/// Appends the rows to the MCAP recording; a failed write ends the recording, never the run.
fn record(mcap: &mut Option<crate::export::McapSink>, rows: &[turret_telemetry::TraceRow]) {
    if let Some(sink) = mcap
        && let Err(e) = rows.iter().try_for_each(|r| sink.row(r))
    {
        eprintln!("turret: error: MCAP recording stopped: {e:#}");
        *mcap = None;
    }
}

/// The events of both status files and the final counters, then the MCAP summary.
fn finish_mcap(mut sink: crate::export::McapSink, dir: &Path, config: &Config) -> anyhow::Result<u64> {
    let mut status = std::collections::BTreeMap::new();
    for p in crate::report::load::PROCESSES {
        if let Ok(text) = std::fs::read_to_string(dir.join(turret_telemetry::status_file_name(p)))
            && let Ok(s) = serde_json::from_str::<turret_telemetry::ProcessStatus>(&text)
        {
            status.insert(p.to_string(), s);
        }
    }
    for e in crate::export::events_of(&status) {
        sink.event(&e)?;
    }
    sink.status(&crate::export::final_status(&status, sink.last_row(), config.run.cycles(config.rt.period_ns)))?;
    sink.finish()
}

fn describe(st: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt as _;
    match (st.code(), st.signal()) {
        (Some(c), _) => format!("exit {c}"),
        (None, Some(s)) => Signal::try_from(s).map_or_else(|_| format!("signal {s}"), |s| format!("killed by {s}")),
        _ => "unknown exit".into(),
    }
}

struct Verdict {
    /// A child refused its configuration or RT settings (exit 2): turret run exits 2 too.
    refused: Option<String>,
    problems: Vec<String>,
}

/// Completed means: both exited 0, no stop was forced or forwarded, both status files say `completed`.
fn judge(dir: &Path, out: &Outcome, stopped_by: Option<Signal>) -> Verdict {
    let mut problems = out.interventions.clone();
    let mut refused = None;
    if let Some(s) = stopped_by {
        problems.push(format!("stopped by {s}"));
    }
    for (name, process, st) in [("plant-emu", "plant", out.plant), ("controller", "controller", out.controller)] {
        match st {
            Some(st) if st.code() == Some(2) => {
                refused.get_or_insert(format!("{name} refused to start (exit 2): see its message above"));
            }
            Some(st) if !st.success() => problems.push(format!("{name} {}", describe(st))),
            Some(_) => {}
            None => problems.push(format!("{name}: exit status unknown")),
        }
        let path = dir.join(status_file_name(process));
        match std::fs::read_to_string(&path)
            .map_err(|e| e.to_string())
            .and_then(|s| serde_json::from_str::<ProcessStatus>(&s).map_err(|e| format!("unreadable: {e}")))
        {
            Ok(status) if status.exit == "completed" => {}
            Ok(status) => problems.push(format!("{name} stopped: {}", status.exit)),
            Err(e) => problems.push(format!("{}: {e}", path.display())),
        }
    }
    problems.dedup();
    Verdict { refused, problems }
}

/// The report step (summary.json, report.txt, plots): the text to print, and whether every input was sound.
fn produce_report(dir: &Path, source: &str, no_plots: bool) -> anyhow::Result<(String, bool)> {
    let mut outcome = crate::report::finish_run(dir, source, !no_plots)?;
    if !outcome.plots.is_empty() {
        let names: Vec<String> =
            outcome.plots.iter().filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned())).collect();
        outcome.text.push_str(&format!("plots: {}\n", names.join(", ")));
    }
    Ok((outcome.text.clone(), outcome.is_sound()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_stamp_known_instants() {
        assert_eq!(utc_stamp(UNIX_EPOCH), "19700101T000000Z");
        // 2024-02-29T23:59:59Z, a leap day.
        assert_eq!(utc_stamp(UNIX_EPOCH + Duration::from_secs(1_709_251_199)), "20240229T235959Z");
        assert_eq!(utc_stamp(UNIX_EPOCH + Duration::from_secs(951_782_400)), "20000229T000000Z");
    }

    #[test]
    fn unique_prefix_keeps_the_base_and_valid_chars() {
        let p = unique_prefix("turret");
        assert!(p.starts_with("turret-"));
        assert!(p.chars().all(|c| c.is_ascii_alphanumeric() || "-_./".contains(c)), "{p}");
        let mut c = Config::default();
        c.rt.service_prefix = p;
        c.validate().unwrap();
    }

    #[test]
    fn online_cpus_is_at_least_one() {
        assert!(online_cpus() >= 1);
    }
}
