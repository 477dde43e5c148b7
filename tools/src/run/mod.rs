//! `turret run`: launch `plant-emu` and `controller` as two real-time processes on one run directory, show a
//! live status while they run, forward SIGINT/SIGTERM, then produce and print the report.
//!
//! The launcher never touches the RT path: the live status is read off the growing `trace.csv` that the
//! controller's non-RT writer thread produces.

pub mod ipc_dir;
mod live;
mod reserve;

use crate::UsageError;
use anyhow::Context as _;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use turret_config::Config;
use turret_telemetry::{ExitReason, ProcessStatus, status_file_name};

/// How long the controller may wait for the plant's first state (its --connect-timeout-s default).
const CONNECT_TIMEOUT_S: f64 = 5.0;
/// After a stop request (signal, or a peer that ended), how long a child gets before SIGKILL.
const STOP_GRACE: Duration = Duration::from_secs(5);
/// After the controller ended, how long the plant gets to see END_OF_RUN and stop by itself.
const PLANT_END_GRACE: Duration = Duration::from_secs(2);
/// After the plant ended on its divergence (exit 4), how long the controller gets to take the DIVERGED state
/// and end by itself (it does within a period or two; a controller that does not is stopped).
const CONTROLLER_DIVERGED_GRACE: Duration = Duration::from_secs(3);

use turret_rt::cli::LawParser;

#[derive(Debug, clap::Args)]
#[command(long_about = "Launch plant-emu (first) and controller (second) as separate real-time processes, \
    with one unique iceoryx2 service prefix per run, and collect everything into one run directory: \
    config.toml (the full effective configuration both processes read), trace.csv, *.hlog, the status files, \
    then summary.json, report.txt and plots.\n\n\
    The two binaries are looked up next to this executable (build them with \
    `cargo build --release --workspace --bins`). SIGINT/SIGTERM are forwarded to both; they stop cleanly and \
    the report is still written, naming the fault. A plant that diverges ends the run in the safe state \
    (both processes exit 4, summary.json's ended_by names the divergence). Exit 0 only if both processes \
    completed the run, 1 otherwise, 2 for a refused configuration.\n\n\
    Before anything is written: a --out DIR that already holds a run is refused unless --overwrite; the \
    output is estimated and refused when it does not fit the free space (--no-trace and --decimate N \
    write less); the two cores are reserved (/tmp/turret-cores/cpu<N>.lock), and a run whose cores \
    overlap a running one is refused naming it, unless --allow-shared-cores. Where iceoryx2's global \
    directory is not usable (an unprivileged user, a /tmp/iceoryx2 of root's) and rt.ipc_root_dir is \
    not set, the run uses a per-user one ($XDG_RUNTIME_DIR, else /tmp/turret-<uid>, 0700).")]
pub struct Args {
    /// Length of the run, s (default: run.duration_s of the configuration, 10).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Control law (default: controller.law of the configuration, arc).
    #[arg(long, value_parser = LawParser)]
    pub law: Option<turret_config::Law>,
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
    #[command(flatten)]
    pub output: crate::rundir::OutputArgs,
    /// Run even when another run holds one of the cores (both will measure each other).
    #[arg(long)]
    pub allow_shared_cores: bool,
    /// Start this driver command (run through `sh -c`) in place of plant-emu (overrides run.plant_command).
    /// It gets plant-emu's arguments appended (--config FILE --out DIR --service-prefix P [--lockstep]
    /// [--require-rt]) and the same values as TURRET_CONFIG, TURRET_OUT, TURRET_SERVICE_PREFIX,
    /// TURRET_LOCKSTEP=1, TURRET_REQUIRE_RT=1 (docs/driver-contract.md). The controller is unchanged.
    #[arg(long, value_name = "CMD")]
    pub plant: Option<String>,
    /// Also record the run as MCAP into FILE while it runs (what `turret export` writes), from the trace the
    /// controller's writer thread writes; the events and final counters are added at the end.
    #[arg(long, value_name = "FILE")]
    pub mcap: Option<PathBuf>,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let mut config = effective_config(&args)?;
    let (controller_bin, plant_emu_bin) = find_binaries()?;
    let plant = PlantSide::of(&config, plant_emu_bin);
    match ipc_dir::choose(&config.rt.ipc_root_dir, Path::new(ipc_dir::ICEORYX2_ROOT)) {
        Ok(ipc_dir::Choice::Keep) => {}
        Ok(ipc_dir::Choice::PerUser { root, why }) => {
            errln!("turret: {why}; this run keeps iceoryx2's state in {root} instead (rt.ipc_root_dir sets it)");
            config.rt.ipc_root_dir = root;
        }
        Err(e) => return Err(UsageError(e).into()),
    }

    // Refusals first, so a refused run changes nothing on disk.
    if let Some(out) = &args.out {
        crate::rundir::claim_check(out, args.output.overwrite)?;
    }
    let parent = args.out.clone().unwrap_or_else(|| PathBuf::from(&config.run.out_dir));
    let est = estimate(&config);
    let what = if config.run.trace {
        format!(
            "{} rows of trace.csv, {} records of inputs.bin and six interval logs",
            est.trace_rows, est.input_records
        )
    } else {
        format!("{} records of inputs.bin and six interval logs, no trace", est.input_records)
    };
    if let Some(w) = crate::estimate::check(&parent, &est, config.run.output_warn_mib, &what)? {
        errln!("{w}");
    }
    let cores = [config.rt.plant_cpu, config.rt.controller_cpu];
    let mut reservation =
        reserve::reserve(Path::new(reserve::DIR), &cores, args.allow_shared_cores).map_err(|e| match e {
            reserve::ReserveError::Held { .. } => anyhow::Error::new(UsageError(e.to_string())),
            reserve::ReserveError::Io(m) => anyhow::anyhow!(m),
        })?;
    for line in &reservation.taken_over {
        errln!("turret: {line}");
    }
    for (core, holder) in &reservation.shared {
        errln!(
            "turret: warning: core {core} is also used by the run of {} (--allow-shared-cores): the two runs \
             will measure each other",
            holder.describe()
        );
    }
    let dir = make_run_dir(args.out.as_deref(), &config, args.output.overwrite)?;
    let prefix = unique_prefix(&config.rt.service_prefix);
    reservation
        .record(&dir, &cores, &prefix)
        .with_context(|| format!("cannot write the core reservation in {}", reserve::DIR))?;
    reservation.inherit_into_children().context("cannot pass the core reservation to the RT processes")?;
    // The run's own prefix, for `turret bridge` (its Zenoh keys; --prefix finds the run by it) and `turret set`;
    // then config.toml. Each appears whole (written aside, renamed), config.toml last: a reader that finds it
    // (`turret set --run` during the start) finds a complete run directory.
    let prefix_path = dir.join(SERVICE_PREFIX_FILE);
    write_whole(&prefix_path, format!("{prefix}\n").as_bytes())
        .with_context(|| format!("cannot write {}", prefix_path.display()))?;
    let config_path = dir.join("config.toml");
    write_whole(&config_path, config.to_toml_string().as_bytes())
        .with_context(|| format!("cannot write {}", config_path.display()))?;
    let mode = if args.lockstep { "lockstep" } else { "run" };
    errln!(
        "turret: {mode} of {} s ({} cycles, law {}) in {}, service prefix `{prefix}`{}",
        config.run.duration_s,
        config.run.cycles(config.rt.period_ns),
        config.controller.law.as_str(),
        dir.display(),
        if plant.driver.is_some() { format!(", plant side `{}`", plant.name) } else { String::new() }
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
    let mut plant_child =
        plant.spawn(&child_args).with_context(|| format!("cannot start the plant side `{}`", plant.name))?;
    let plant_err = forward_stderr(&mut plant_child);
    let mut controller = match spawn(&controller_bin, &child_args) {
        Ok(c) => c,
        Err(e) => {
            stop(&mut plant_child, &plant.name);
            return Err(e).with_context(|| format!("cannot start {}", controller_bin.display()));
        }
    };
    let controller_err = forward_stderr(&mut controller);

    let mut mcap = match &args.mcap {
        Some(path) => match crate::export::McapSink::create(path, &config, Some(mode)) {
            Ok(sink) => Some(sink),
            Err(e) => {
                stop(&mut controller, "controller");
                stop(&mut plant_child, &plant.name);
                return Err(e);
            }
        },
        None => None,
    };
    let outcome = supervise(&mut plant_child, &mut controller, &config, &dir, args.lockstep, &plant.name, &mut mcap);
    // Both processes have ended: the cores are free again (before any output, which may end us early).
    drop(reservation);
    if let Some(sink) = mcap {
        let written = finish_mcap(sink, &dir, &config);
        match (&written, &args.mcap) {
            (Ok(n), Some(path)) => errln!("turret: {n} MCAP messages in {}", path.display()),
            (Err(e), Some(path)) => errln!("turret: error: the MCAP recording {} failed: {e:#}", path.display()),
            _ => {}
        }
    }
    let stopped_by = turret_rt::signal::stop_signal().and_then(|s| Signal::try_from(s).ok());
    // Both have ended: their stderr pipes are at EOF.
    let plant_lines = plant_err.and_then(|h| h.join().ok()).unwrap_or_default();
    let controller_lines = controller_err.and_then(|h| h.join().ok()).unwrap_or_default();
    // A process that stopped before writing its status (a refusal, a crash) leaves the room it set aside for it
    // (turret_rt::cli::reserve_status); both have ended, so it serves nothing now.
    crate::rundir::remove_status_reserves(&dir);

    let verdict = judge(&dir, &outcome, stopped_by, &plant.name);
    if let Some(refused) = verdict.refused {
        // Nothing ran: no report to make.
        return Err(UsageError(refused).into());
    }
    if stopped_by.is_none()
        && let Some(why) = did_not_start(&dir, &outcome, &plant_lines, &controller_lines)
    {
        // A report of 0 cycles would only list consequences of this one cause.
        anyhow::bail!("the run did not start, so there is no report: {why}");
    }
    let report = produce_report(&dir, mode, args.no_plots);
    match &report {
        Ok((text, sound)) => {
            out!("{text}");
            // The exit code says whether both processes completed; input problems are the report's to list.
            if !sound {
                errln!("turret: warning: the report lists problems in the run's files");
            }
        }
        Err(e) => errln!("turret: error: the report of {} could not be produced: {e:#}", dir.display()),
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
        config.controller.law = l;
    }
    if args.require_rt {
        config.rt.require_rt = true;
    }
    if args.output.no_trace {
        config.run.trace = false;
    }
    if let Some(n) = args.output.decimate {
        config.run.trace_decimate = n;
    }
    if let Some(p) = &args.plant {
        config.run.plant_command = p.clone();
    }
    config.validate().map_err(|e| UsageError(e.to_string()))?;
    for (key, cpu) in [("rt.controller_cpu", config.rt.controller_cpu), ("rt.plant_cpu", config.rt.plant_cpu)] {
        turret_rt::cli::check_cpu(key, cpu).map_err(|e| UsageError(e.to_string()))?;
    }
    Ok(config)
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

/// What the run writes: the controller's trace rows, inputs.bin's cycle records and the six interval logs of 1 s.
fn estimate(config: &Config) -> crate::estimate::Estimate {
    let cycles = config.run.cycles(config.rt.period_ns);
    let rows = if config.run.trace { cycles.div_ceil(config.run.trace_decimate.max(1)) } else { 0 };
    let row_bytes = turret_telemetry::estimated_row_bytes(true);
    let rows_per_s = 1e9 / config.rt.period_ns as f64 / config.run.trace_decimate.max(1) as f64;
    crate::estimate::Estimate {
        // Rotation with run.trace_keep_segments bounds what stays on disk.
        trace_rows: crate::estimate::rows_kept(&config.run, rows, row_bytes, rows_per_s),
        row_bytes,
        hlog_lines: 6 * (config.run.duration_s.ceil() as u64 + 1),
        input_records: crate::estimate::input_records(config),
    }
}

fn make_run_dir(out: Option<&Path>, config: &Config, overwrite: bool) -> anyhow::Result<PathBuf> {
    if let Some(dir) = out {
        crate::rundir::claim(dir, overwrite)?;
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

use turret_telemetry::SERVICE_PREFIX_FILE;

/// Writes `path` under a temporary name beside it, then renames it into place: readers see all of it or none.
fn write_whole(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".partial");
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

/// The configured prefix made unique per run, so two runs (or a crashed run's leftovers) never share services.
fn unique_prefix(base: &str) -> String {
    let nanos = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos());
    format!("{base}-{}-{:x}", std::process::id(), (nanos % (1u128 << 40)) as u64)
}

/// What `turret run` starts on the plant side: plant-emu, or a driver command (run.plant_command / --plant).
struct PlantSide {
    /// For messages: `plant-emu` or the driver command.
    name: String,
    driver: Option<String>,
    plant_emu: PathBuf,
}

impl PlantSide {
    fn of(config: &Config, plant_emu: PathBuf) -> PlantSide {
        let cmd = config.run.plant_command.trim();
        if cmd.is_empty() {
            PlantSide { name: "plant-emu".into(), driver: None, plant_emu }
        } else {
            PlantSide { name: cmd.to_string(), driver: Some(cmd.to_string()), plant_emu }
        }
    }

    fn spawn(&self, a: &ChildArgs<'_>) -> std::io::Result<Child> {
        let Some(cmd) = &self.driver else { return spawn(&self.plant_emu, a) };
        // `sh -c 'CMD "$@"' sh ARGS...`: the driver's own words, then plant-emu's arguments; the environment
        // carries the same values for drivers that prefer it, and where turret is (for `turret config`).
        let mut c = Command::new("sh");
        c.arg("-c").arg(format!("{cmd} \"$@\"")).arg("sh").args(child_argv(a));
        c.env("TURRET_CONFIG", a.config).env("TURRET_OUT", a.out).env("TURRET_SERVICE_PREFIX", a.prefix);
        if a.lockstep {
            c.env("TURRET_LOCKSTEP", "1");
        }
        if a.require_rt {
            c.env("TURRET_REQUIRE_RT", "1");
        }
        if let Ok(exe) = std::env::current_exe() {
            c.env("TURRET_BIN", exe);
        }
        c.stdin(Stdio::null()).stderr(Stdio::piped()).process_group(0);
        c.spawn()
    }
}

struct ChildArgs<'a> {
    config: &'a Path,
    out: &'a Path,
    prefix: &'a str,
    lockstep: bool,
    require_rt: bool,
}

/// Copies a child's stderr to ours line by line, ignoring a closed terminal (so a `| head` that ended never
/// makes an RT process fail on a write), and keeps the first lines for the verdict.
fn forward_stderr(child: &mut Child) -> Option<std::thread::JoinHandle<Vec<String>>> {
    use std::io::BufRead as _;
    let pipe = child.stderr.take()?;
    std::thread::Builder::new()
        .name("stderr-forward".into())
        .spawn(move || {
            let mut kept = Vec::new();
            for line in std::io::BufReader::new(pipe).lines().map_while(Result::ok) {
                errln!("{line}");
                if kept.len() < 50 {
                    kept.push(line);
                }
            }
            kept
        })
        .ok()
}

/// Why a run never got going (a process failed before its first cycle), from what the processes said.
fn did_not_start(dir: &Path, out: &Outcome, plant: &[String], controller: &[String]) -> Option<String> {
    let status = |process: &str| -> Option<ProcessStatus> {
        let text = std::fs::read_to_string(dir.join(status_file_name(process))).ok()?;
        serde_json::from_str(&text).ok()
    };
    // A controller killed with -9 writes no status: its trace rows (any segment holding one) say it ran.
    let traced = || {
        turret_telemetry::segments::trace_files(&dir.join("trace.csv")).ok().flatten().is_some_and(|t| {
            t.files.iter().any(|f| {
                use std::io::BufRead;
                std::fs::File::open(f).is_ok_and(|f| std::io::BufReader::new(f).lines().nth(1).is_some())
            })
        })
    };
    let ran = status("controller").is_some_and(|s| s.cycles > 0) || traced();
    if ran {
        return None;
    }
    // The first process that failed is the cause; the other one's failure follows from it.
    let failed = [("plant-emu", out.plant, plant), ("controller", out.controller, controller)]
        .into_iter()
        .find(|(_, st, _)| st.is_some_and(|st| !st.success()))?;
    let (name, st, lines) = failed;
    let said = lines.iter().rev().find(|l| !l.trim().is_empty()).cloned().unwrap_or_default();
    Some(format!("{name} {} before its first cycle: {said}", st.map(describe).unwrap_or_default()))
}

/// The arguments both RT binaries (and a driver in plant-emu's place) get.
fn child_argv(a: &ChildArgs<'_>) -> Vec<std::ffi::OsString> {
    let mut v: Vec<std::ffi::OsString> = vec![
        "--config".into(),
        a.config.into(),
        "--out".into(),
        a.out.into(),
        "--service-prefix".into(),
        a.prefix.into(),
    ];
    if a.lockstep {
        v.push("--lockstep".into());
    }
    if a.require_rt {
        v.push("--require-rt".into());
    }
    v
}

fn spawn(bin: &Path, a: &ChildArgs<'_>) -> std::io::Result<Child> {
    let mut cmd = Command::new(bin);
    cmd.args(child_argv(a));
    // Own process group: a terminal's Ctrl-C reaches turret only, which forwards it exactly once.
    cmd.stdin(Stdio::null()).stderr(Stdio::piped()).process_group(0);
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
        errln!("turret: {name} did not stop within {} s of SIGTERM; killing it", STOP_GRACE.as_secs());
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
    plant_name: &str,
    mcap: &mut Option<crate::export::McapSink>,
) -> Outcome {
    let mut out = Outcome::default();
    let total = config.run.cycles(config.rt.period_ns);
    let mut live = live::LiveStatus::new(dir.join("trace.csv"), total, config.run.trace);
    // A generous wall-clock limit: connection, the run itself (lock-step may be slower or faster), teardown.
    let limit =
        Duration::from_secs_f64(CONNECT_TIMEOUT_S + config.run.duration_s * if lockstep { 10.0 } else { 1.0 } + 30.0);
    let started = Instant::now();
    let mut forwarded = false;
    let mut last_status = Instant::now();
    let mut controller_ended_at: Option<Instant> = None;
    let mut plant_diverged_at: Option<Instant> = None;
    let diverged = |st: &ExitStatus| st.code() == Some(i32::from(turret_telemetry::DIVERGED_EXIT_CODE));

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
                && diverged(&st)
            {
                // The plant's safe stop: the controller has been told (DIVERGED) and ends by itself.
                plant_diverged_at = Some(Instant::now());
            } else if let Some(st) = out.plant
                && !st.success()
                && out.controller.is_none()
            {
                // No one will restart the plant: the controller would only publish safe commands until the end.
                errln!("turret: {plant_name} ended ({}) before the controller; stopping the controller", describe(st));
                out.interventions.push(format!("{plant_name} ended early ({})", describe(st)));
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
                errln!("turret: {s} received; stopping both processes");
                for child in [&*controller, &*plant] {
                    signal(child, s);
                }
            }
        }
        if forwarded && started.elapsed() > limit + STOP_GRACE {
            break;
        }
        if let Some(t) = plant_diverged_at
            && out.controller.is_none()
            && t.elapsed() > CONTROLLER_DIVERGED_GRACE
        {
            errln!("turret: {plant_name} diverged and stopped, but the controller did not end; stopping it");
            out.interventions.push(format!("the controller had to be stopped after {plant_name} diverged"));
            out.controller = stop(controller, "controller");
        }
        if let Some(t) = controller_ended_at
            && out.plant.is_none()
            && t.elapsed() > PLANT_END_GRACE
        {
            errln!("turret: the controller ended but {plant_name} is still running; stopping it");
            out.interventions.push(format!("{plant_name} had to be stopped after the controller ended"));
            out.plant = stop(plant, plant_name);
            break;
        }
        if !forwarded && started.elapsed() > limit {
            live.finish();
            errln!("turret: the run exceeded its wall-clock limit of {} s; stopping both processes", limit.as_secs());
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
        out.plant = stop(plant, plant_name);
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
        errln!("turret: error: MCAP recording stopped: {e:#}");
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
fn judge(dir: &Path, out: &Outcome, stopped_by: Option<Signal>, plant_name: &str) -> Verdict {
    let mut problems = out.interventions.clone();
    let mut refused = None;
    // The divergence, named once from the first status that records it (the plant's names what diverged).
    let mut divergence = None;
    if let Some(s) = stopped_by {
        problems.push(format!("stopped by {s}"));
    }
    for (name, process, st) in [(plant_name, "plant", out.plant), ("controller", "controller", out.controller)] {
        let path = dir.join(status_file_name(process));
        let status = std::fs::read_to_string(&path)
            .map_err(|e| e.to_string())
            .and_then(|s| serde_json::from_str::<ProcessStatus>(&s).map_err(|e| format!("unreadable: {e}")));
        // Exit 4 with the status saying so is the divergence's safe stop, named once below, not a failure.
        let diverged = status.as_ref().is_ok_and(|s| s.exit_reason() == Some(ExitReason::PlantDiverged));
        match st {
            Some(st) if st.code() == Some(2) => {
                refused.get_or_insert(format!("{name} refused to start (exit 2): see its message above"));
            }
            Some(st) if diverged && st.code() == Some(i32::from(turret_telemetry::DIVERGED_EXIT_CODE)) => {}
            Some(st) if !st.success() => problems.push(format!("{name} {}", describe(st))),
            Some(_) => {}
            None => problems.push(format!("{name}: exit status unknown")),
        }
        match status {
            Ok(status) if status.exit_reason() == Some(ExitReason::Completed) => {}
            Ok(status) if diverged => {
                divergence.get_or_insert_with(|| divergence_problem(&status));
            }
            Ok(status) => problems.push(format!("{name} stopped: {}", status.exit)),
            // A driver in plant-emu's place need not write a status file (docs/driver-contract.md).
            Err(_) if process == "plant" && plant_name != "plant-emu" && !path.exists() => {}
            Err(e) => problems.push(format!("{}: {e}", path.display())),
        }
    }
    problems.extend(divergence);
    problems.dedup();
    Verdict { refused, problems }
}

/// The divergence as the verdict names it, from the fault the process recorded (the plant's names what
/// diverged).
fn divergence_problem(status: &ProcessStatus) -> String {
    match turret_telemetry::EndCause::of_divergence(&status.faults) {
        Some(e) => format!(
            "the plant diverged at t = {} s (step {}){}, the run ended in the safe state",
            e.t_s,
            e.cycle,
            e.quantity.map_or_else(String::new, |q| format!(": {q} not finite"))
        ),
        None => "the plant diverged, the run ended in the safe state".to_string(),
    }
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

    /// inputs.bin has a record per cycle whatever the trace's decimation (replay needs each), 160 bytes, and
    /// the trace's rotation bounds it too.
    #[test]
    fn the_estimate_counts_every_cycle_of_inputs_bin() {
        let mut c = Config::default();
        c.run.duration_s = 3600.0;
        c.run.trace_decimate = 10;
        let est = estimate(&c);
        assert_eq!(est.trace_rows, 360_000);
        assert_eq!(est.input_records, 3_600_000);
        // The measured 0.58 GB of inputs.bin per hour (docs/long-runs.md).
        assert_eq!(est.input_records * crate::estimate::INPUT_RECORD_BYTES, 576_000_000);
        c.run.trace = false;
        assert_eq!((estimate(&c).trace_rows, estimate(&c).input_records), (0, 3_600_000));
        c.run.trace_rotate_kib = 1024;
        c.run.trace_keep_segments = 3;
        assert_eq!(estimate(&c).input_records, 3 * (1024 * 1024 / 160));
    }
}
