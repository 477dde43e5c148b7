//! `loop-bench`: the real-time loop and IPC of the system against bare references, in ONE invocation on the
//! same machine state, so that the ratios against the machine's floor compare like with like:
//!
//! (a) a bare absolute-timer loop with the controller's RT settings and release grid (and one with the
//!     plant's, at the same time, as the two processes run);
//! (b) a real run of plant-emu + controller, read back from its interval logs and status files, under
//!     next-period timing and (b') again under same-period timing;
//! (c) a bare iceoryx2 ping-pong with the system's payloads and QoS, at once and at the controller's phase;
//! (d) with --cyclictest, Debian's cyclictest with the controller's settings, the kernel's own floor;
//! (e) with --parts ...,witness, another real run with bare witness loops in this process (SCHED_FIFO below
//!     both processes, on their cores) and a passive command subscriber, so that every deadline miss is
//!     checked against a witness stall at the same moment (witness.rs).
//!
//! The parts run one after the other (running them at once would make each the other's load); each is
//! `--duration` seconds. Progress goes to stderr, the table and the ratios to stdout, everything also to
//! `<out>/loop-bench.json`.

mod bare;
mod cyclictest;
mod pingpong;
mod stats;
mod system;
mod witness;

use anyhow::Context;
use clap::Parser;
use stats::{Row, Stat, table};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{SystemTime, UNIX_EPOCH};
use turret_config::{CommandTiming, Config};
use turret_rt::monotonic_now_ns;

/// The RT settings and release phase of one side (the controller's or the plant's).
#[derive(Debug, Clone, Copy)]
pub struct Side {
    pub name: &'static str,
    pub cpu: usize,
    pub priority: u8,
    pub phase_ns: u64,
    pub mlockall: bool,
    pub cpu_dma_latency: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Part {
    /// (a) bare absolute-timer loops.
    Bare,
    /// (b) plant-emu + controller, next-period timing (the command answering state k applied at t_(k+1)).
    System,
    /// (b') plant-emu + controller, same-period timing (answered on arrival, applied within the period).
    SystemSamePeriod,
    /// (c) bare iceoryx2 ping-pong (both schedules).
    Ipc,
    /// (e) plant-emu + controller again, with witness loops and a command subscriber in this process.
    Witness,
}

/// Compare the controller's loop and the state -> command round trip with a bare timer loop, a bare iceoryx2
/// ping-pong and (optionally) cyclictest, measured one after the other in this one invocation with the same
/// RT settings (the configuration's rt section: controller core 1 SCHED_FIFO 80, plant core 0 SCHED_FIFO 70,
/// mlockall, /dev/cpu_dma_latency 0). Needs root or CAP_SYS_NICE + CAP_IPC_LOCK for the RT settings (without
/// them it runs best-effort and says so), and the release binaries next to it
/// (cargo build --release --workspace --bins). Holds /tmp/turret-rt.lock so no RT test runs meanwhile.
/// Prints p50/p99/p99.9/max per metric and the ratios of the targets; exit 0 when every part ran,
/// 1 otherwise, 2 for bad arguments.
#[derive(Debug, Parser)]
#[command(name = "loop-bench", version)]
struct Args {
    /// Seconds per part (each part runs this long, one after the other).
    #[arg(long, value_name = "S", default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=86_400))]
    duration: u64,
    /// TOML configuration (its rt section sets cores, priorities, period, phase; the system run uses it all).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Output directory: the system run's files, cyclictest's output, loop-bench.json
    /// (default: /tmp/turret-loop-bench-<time>-<pid>).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Parts to run (comma-separated).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "bare,system,system-same-period,ipc")]
    parts: Vec<Part>,
    /// Also run cyclictest (Debian rt-tests) with the controller's core, priority and period.
    #[arg(long)]
    cyclictest: bool,
    /// (e) SCHED_FIFO priority of the witness loops (must be below the plant's and the controller's; the
    /// command subscriber polls at this minus 10).
    #[arg(long, value_name = "P", default_value_t = 60, value_parser = clap::value_parser!(u8).range(11..=98))]
    witness_priority: u8,
    /// (e) Cores of the witness loops, comma-separated (default: the controller's, then the plant's).
    #[arg(long, value_name = "CPU", value_delimiter = ',')]
    witness_cpus: Vec<usize>,
    /// (e) A witness wake-up later than this is a stall, us.
    #[arg(long, value_name = "US", default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..))]
    witness_stall_us: u64,
    /// (e) A stall within this many ms of a miss's span (t_k .. publish) coincides with it.
    #[arg(long, value_name = "MS", default_value_t = 2, value_parser = clap::value_parser!(u64).range(0..=1000))]
    witness_window_ms: u64,
    /// (e) Release phase of the witness loops after t_k, us (default: the phase of the process on the
    /// witness' core - the controller's on its core, 0 on the plant's - so a witness is released at the very
    /// instant that process is and stalls with it; a witness between releases misses stalls shorter than
    /// the gap to its next release).
    #[arg(long, value_name = "US")]
    witness_phase_us: Option<u64>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(args) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("loop-bench: error: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn load_config(path: Option<&std::path::Path>) -> anyhow::Result<Config> {
    let config = match path {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
            Config::from_toml_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
        }
        None => Config::default(),
    };
    config.validate().map_err(|e| anyhow::anyhow!("refused configuration: {e}"))?;
    Ok(config)
}

fn nonce() -> String {
    let nanos = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos());
    format!("{}-{:x}", std::process::id(), (nanos % (1u128 << 40)) as u64)
}

/// The first tick of a part: far enough ahead for the threads to set up.
fn start_tick(period_ns: u64) -> u64 {
    (monotonic_now_ns() + 300_000_000) / period_ns + 1
}

fn ratio(num: Option<u64>, den: Option<u64>) -> Option<f64> {
    match (num, den) {
        (Some(n), Some(d)) if d > 0 => Some(n as f64 / d as f64),
        _ => None,
    }
}

/// The figures the ratios are made of, as the parts measure them.
#[derive(Debug, Default)]
struct Figures {
    bare_ctrl_p999: Option<u64>,
    bare_ctrl_p99: Option<u64>,
    bare_plant_p999: Option<u64>,
    sys_wake_p99: Option<u64>,
    sys_wake_p999: Option<u64>,
    sys_plant_wake_p999: Option<u64>,
    sys_rt_p99: Option<u64>,
    sys_same_rt_p99: Option<u64>,
    ipc_phase_p99: Option<u64>,
    ipc_now_p99: Option<u64>,
    ct_p999: Option<u64>,
}

/// What the parts hand to the table, the notes and loop-bench.json, and whether every part ran.
#[derive(Debug, Default)]
struct Collected {
    rows: Vec<Row>,
    notes: Vec<String>,
    json: serde_json::Map<String, serde_json::Value>,
    rt_failures: Vec<String>,
    all_ok: bool,
    f: Figures,
}

fn p999(s: &Result<Stat, String>) -> Option<u64> {
    s.as_ref().ok().map(|s| s.p999_ns)
}

fn p99(s: &Result<Stat, String>) -> Option<u64> {
    s.as_ref().ok().map(|s| s.p99_ns)
}

fn run(args: Args) -> anyhow::Result<bool> {
    let mut config = load_config(args.config.as_deref())?;
    config.run.duration_s = args.duration as f64;
    config.validate().map_err(|e| anyhow::anyhow!("refused configuration: {e}"))?;
    let rt = config.rt.clone();
    let period_ns = rt.period_ns;
    let cycles = config.run.cycles(period_ns);
    let ctrl = Side {
        name: "controller",
        cpu: rt.controller_cpu,
        priority: rt.controller_priority,
        phase_ns: rt.phase_ns,
        mlockall: rt.mlockall,
        cpu_dma_latency: rt.cpu_dma_latency,
    };
    let plant = Side { name: "plant", cpu: rt.plant_cpu, priority: rt.plant_priority, phase_ns: 0, ..ctrl };
    let online = turret_rt::setup::online_cpus();
    for (key, cpu) in [("rt.controller_cpu", ctrl.cpu), ("rt.plant_cpu", plant.cpu)] {
        anyhow::ensure!(cpu < online, "config key `{key}` = {cpu}: this machine has {online} online CPUs");
    }
    let witness_cpus = if args.witness_cpus.is_empty() { vec![ctrl.cpu, plant.cpu] } else { args.witness_cpus.clone() };
    if args.parts.contains(&Part::Witness) {
        use clap::CommandFactory as _;
        let usage = |msg: String| Args::command().error(clap::error::ErrorKind::ValueValidation, msg).exit();
        if args.witness_priority >= plant.priority.min(ctrl.priority) {
            usage(format!(
                "--witness-priority {} must be below the plant's ({}) and the controller's ({}) SCHED_FIFO priority",
                args.witness_priority, plant.priority, ctrl.priority
            ));
        }
        if let Some(cpu) = witness_cpus.iter().find(|c| **c >= online) {
            usage(format!("--witness-cpus: core {cpu} does not exist (this machine has {online} online CPUs)"));
        }
        if let Some(p) = args.witness_phase_us.filter(|p| p * 1000 >= period_ns) {
            usage(format!("--witness-phase-us {p} must be below the period ({} us)", period_ns / 1000));
        }
    }

    let out = args.out.clone().unwrap_or_else(|| {
        let secs = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
        std::env::temp_dir().join(format!("turret-loop-bench-{secs}-{}", std::process::id()))
    });
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    turret_rt::signal::install_stop_handler().map_err(|e| anyhow::anyhow!(e))?;

    // Never alongside another RT pair (tests, turret run under a test): the machine has two cores.
    let lock_path = std::path::Path::new("/tmp/turret-rt.lock");
    let lock = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(lock_path)
        .with_context(|| format!("cannot open {}", lock_path.display()))?;
    if lock.try_lock().is_err() {
        eprintln!("loop-bench: waiting for {} (another real-time run holds it)", lock_path.display());
        lock.lock().with_context(|| format!("cannot lock {}", lock_path.display()))?;
    }

    let d = args.duration;
    eprintln!(
        "loop-bench: {d} s per part, T = {} us, controller core {} FIFO {} phase {} us, plant core {} FIFO {}; \
         outputs in {}",
        period_ns / 1000,
        ctrl.cpu,
        ctrl.priority,
        ctrl.phase_ns / 1000,
        plant.cpu,
        plant.priority,
        out.display()
    );
    let mut c = Collected { all_ok: true, ..Default::default() };
    let ctx =
        Ctx { args: &args, config: &config, ctrl, plant, period_ns, cycles, d, out: &out, witness_cpus: &witness_cpus };

    bare_part(&mut c, &ctx)?;

    for (part, timing) in
        [(Part::System, CommandTiming::NextPeriod), (Part::SystemSamePeriod, CommandTiming::SamePeriod)]
    {
        if !args.parts.contains(&part) || turret_rt::signal::stop_requested() {
            continue;
        }
        let mut cfg = config.clone();
        cfg.rt.timing = timing;
        let sys = system_part(&cfg, &out, d)?;
        c.rows.extend(sys.rows);
        c.notes.extend(sys.notes);
        c.json.extend(sys.json);
        c.rt_failures.extend(sys.rt_failures);
        c.all_ok &= sys.ok;
        match timing {
            CommandTiming::NextPeriod => {
                (c.f.sys_wake_p99, c.f.sys_wake_p999, c.f.sys_plant_wake_p999, c.f.sys_rt_p99) =
                    (sys.wake_p99, sys.wake_p999, sys.plant_wake_p999, sys.round_trip_p99);
            }
            CommandTiming::SamePeriod => c.f.sys_same_rt_p99 = sys.round_trip_p99,
        }
    }

    ipc_part(&mut c, &ctx);

    let witness_lines = witness_part(&mut c, &ctx)?;
    cyclictest_part(&mut c, &ctx);
    drop(lock);

    report(c, &ctx, &witness_lines)
}

/// What every part needs: the arguments, the configuration, both sides' RT settings, the grid, the output.
#[derive(Clone, Copy)]
struct Ctx<'a> {
    args: &'a Args,
    config: &'a Config,
    ctrl: Side,
    plant: Side,
    period_ns: u64,
    cycles: u64,
    d: u64,
    out: &'a std::path::Path,
    witness_cpus: &'a [usize],
}

/// (a) bare absolute-timer loops on both cores.
fn bare_part(c: &mut Collected, ctx: &Ctx<'_>) -> anyhow::Result<()> {
    let Ctx { args, ctrl, plant, period_ns, cycles, d, .. } = *ctx;
    if args.parts.contains(&Part::Bare) && !turret_rt::signal::stop_requested() {
        eprintln!("loop-bench: (a) bare timer loops on cores {} and {} for {d} s", ctrl.cpu, plant.cpu);
        let results = bare::run(&[ctrl, plant], period_ns, start_tick(period_ns), cycles)?;
        for r in results {
            let metric = format!("wake latency, core {} FIFO {} ({} grid)", r.side.cpu, r.side.priority, r.side.name);
            let row = Row::new("(a) bare timer loop", &metric, &r.wake_latency);
            if r.side.name == "controller" {
                c.f.bare_ctrl_p999 = p999(&row.stat);
                c.f.bare_ctrl_p99 = p99(&row.stat);
            } else {
                c.f.bare_plant_p999 = p999(&row.stat);
            }
            if r.overrun_skips > 0 {
                c.notes.push(format!("(a) {} loop skipped {} releases (overruns)", r.side.name, r.overrun_skips));
            }
            c.rt_failures.extend(r.settings.failures.iter().map(|f| format!("(a) {}: {f}", r.side.name)));
            c.json.insert(format!("bare_{}_wake_latency", r.side.name), stat_json(&row.stat));
            c.rows.push(row);
        }
    }
    Ok(())
}

/// (c) the bare iceoryx2 ping-pong, answering at once and at the controller's phase.
fn ipc_part(c: &mut Collected, ctx: &Ctx<'_>) {
    let Ctx { args, config, ctrl, plant, period_ns, cycles, d, .. } = *ctx;
    if args.parts.contains(&Part::Ipc) && !turret_rt::signal::stop_requested() {
        for schedule in [pingpong::Schedule::Immediate, pingpong::Schedule::Phase] {
            if turret_rt::signal::stop_requested() {
                break;
            }
            let (tag, what) = match schedule {
                pingpong::Schedule::Immediate => ("now", "(c1) iceoryx2, answer at once"),
                pingpong::Schedule::Phase => ("phase", "(c2) iceoryx2, controller's phase"),
            };
            eprintln!("loop-bench: {what}, cores {} <-> {}, for {d} s", plant.cpu, ctrl.cpu);
            let prefix = format!("loop-bench-ipc-{tag}-{}", nonce());
            match pingpong::run(
                schedule,
                plant,
                ctrl,
                period_ns,
                start_tick(period_ns),
                cycles,
                &prefix,
                &config.rt.ipc_root_dir,
            ) {
                Ok(r) => {
                    c.rt_failures.extend(r.rt_failures.iter().map(|f| format!("(c) {f}")));
                    c.notes.push(format!("{what}: {} of {} periods without an on-time answer", r.missed, r.exchanges));
                    match schedule {
                        pingpong::Schedule::Immediate => {
                            let a = Row::new(what, "state publish -> command received", &r.publish_to_received);
                            let b = Row::new(what, "state sampled -> command published", &r.publish_to_publish);
                            c.f.ipc_now_p99 = p99(&a.stat);
                            c.json.insert("ipc_now_publish_to_received".into(), stat_json(&a.stat));
                            c.json.insert("ipc_now_publish_to_publish".into(), stat_json(&b.stat));
                            c.rows.push(a);
                            c.rows.push(b);
                        }
                        pingpong::Schedule::Phase => {
                            let a = Row::new(what, "state sampled -> command published", &r.publish_to_publish);
                            let b = Row::new(what, "responder wake latency", &r.responder_wake);
                            c.f.ipc_phase_p99 = p99(&a.stat);
                            c.json.insert("ipc_phase_round_trip".into(), stat_json(&a.stat));
                            c.json.insert("ipc_phase_responder_wake".into(), stat_json(&b.stat));
                            c.rows.push(a);
                            c.rows.push(b);
                        }
                    }
                }
                Err(e) => {
                    c.all_ok = false;
                    c.rows.push(Row::missing(what, "all", format!("{e:#}")));
                }
            }
        }
    }
}

/// (e) the system with witness loops and a command subscriber; returns the lines of its section.
fn witness_part(c: &mut Collected, ctx: &Ctx<'_>) -> anyhow::Result<Vec<String>> {
    let Ctx { args, config, ctrl, plant, period_ns, d, out, witness_cpus, .. } = *ctx;
    let mut witness_lines: Vec<String> = Vec::new();
    if args.parts.contains(&Part::Witness) && !turret_rt::signal::stop_requested() {
        eprintln!(
            "loop-bench: (e) plant-emu + controller for {d} s with witness loops on cores {witness_cpus:?} FIFO {} \
         and a command subscriber",
            args.witness_priority
        );
        let dir = out.join("witness");
        std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let config_path = dir.join("config.toml");
        std::fs::write(&config_path, config.to_toml_string())
            .with_context(|| format!("cannot write {}", config_path.display()))?;
        let prefix = format!("{}-loop-bench-w-{}", config.rt.service_prefix, nonce());
        let spec = |cpu, priority, phase_ns| witness::ThreadSpec { cpu, priority, phase_ns, mlockall: ctrl.mlockall };
        let plan = witness::Plan {
            period_ns,
            witnesses: witness_cpus
                .iter()
                .map(|&c| {
                    let phase_ns = args.witness_phase_us.map_or(
                        if c == ctrl.cpu {
                            ctrl.phase_ns
                        } else if c == plant.cpu {
                            plant.phase_ns
                        } else {
                            period_ns / 4
                        },
                        |p| p * 1000,
                    );
                    spec(c, args.witness_priority, phase_ns)
                })
                .collect(),
            // After the controller's publish, before the plant's next tick; on the plant's (less busy) core.
            monitor: spec(plant.cpu, args.witness_priority - 10, period_ns * 3 / 4),
            threshold_ns: args.witness_stall_us * 1000,
            window_ns: args.witness_window_ms * 1_000_000,
            ipc_root_dir: config.rt.ipc_root_dir.clone(),
            controller_cpu: ctrl.cpu,
            controller_phase_ns: ctrl.phase_ns,
        };
        match witness::run(&plan, &config_path, &dir, &prefix, d) {
            Ok(rep) => {
                for w in &rep.witnesses {
                    let mut h = turret_rt::hlog::new_histogram();
                    for s in &w.samples {
                        h.saturating_record(s.latency_ns().max(1));
                    }
                    let metric = format!(
                        "wake latency, core {} FIFO {} phase {} us (during the run)",
                        w.spec.cpu,
                        w.spec.priority,
                        w.spec.phase_ns / 1000
                    );
                    c.rows.push(Row::new("(e) witness loop", &metric, &h));
                    c.rt_failures
                        .extend(w.settings.failures.iter().map(|f| format!("(e) witness core {}: {f}", w.spec.cpu)));
                }
                c.rt_failures
                    .extend(rep.monitor.settings.failures.iter().map(|f| format!("(e) command subscriber: {f}")));
                if let Ok(h) = &rep.system.metrics["wake_latency"] {
                    c.rows.push(Row::new("(e) system", "controller wake_latency (with witnesses)", h));
                }
                for (name, st, exit) in [
                    ("controller", &rep.system.controller, rep.system.controller_exit),
                    ("plant", &rep.system.plant, rep.system.plant_exit),
                ] {
                    if !exit.is_some_and(|e| e.success()) {
                        c.all_ok = false;
                        c.notes.push(format!("(e) {name} did not exit 0 ({exit:?})"));
                    }
                    if let Ok(s) = st {
                        c.rt_failures.extend(s.rt.failures.iter().map(|f| format!("(e) {name}: {f}")));
                    }
                }
                c.notes.push(format!("(e) run files in {}", rep.system.dir.display()));
                witness_lines = rep.lines();
                c.json.insert("witness".into(), rep.json());
            }
            Err(e) => {
                c.all_ok = false;
                witness_lines.push(format!("unavailable: {e:#}"));
            }
        }
    }
    Ok(witness_lines)
}

/// (d) Debian's cyclictest with the controller's settings.
fn cyclictest_part(c: &mut Collected, ctx: &Ctx<'_>) {
    let Ctx { args, ctrl, period_ns, d, out, .. } = *ctx;
    if args.cyclictest && !turret_rt::signal::stop_requested() {
        let a = cyclictest::args(ctrl.cpu, ctrl.priority, period_ns / 1000, d);
        eprintln!("loop-bench: (d) cyclictest {} ({d} s)", a.join(" "));
        match cyclictest::run(ctrl.cpu, ctrl.priority, period_ns / 1000, d, &out.join("cyclictest.txt")) {
            Ok(r) => {
                let row = Row::new(
                    "(d) cyclictest",
                    &format!("latency, core {} FIFO {}", ctrl.cpu, ctrl.priority),
                    &r.latency,
                );
                c.f.ct_p999 = p999(&row.stat);
                c.notes.push(format!(
                    "(d) `{}`: 1 us buckets; {} overflows (> {} us, counted at its max)",
                    r.command,
                    r.overflows,
                    cyclictest::HIST_MAX_US
                ));
                c.json.insert("cyclictest_latency".into(), stat_json(&row.stat));
                c.rows.push(row);
            }
            Err(e) => {
                c.all_ok = false;
                c.rows.push(Row::missing("(d) cyclictest", "latency", format!("{e:#}")));
            }
        }
    }
}

/// The ratios of the targets, the table, the notes and loop-bench.json; Ok(whether every part ran).
fn report(mut c: Collected, ctx: &Ctx<'_>, witness_lines: &[String]) -> anyhow::Result<bool> {
    let Ctx { args, ctrl, plant, period_ns, d, out, .. } = *ctx;
    let mut ratios = Vec::new();
    let mut add_ratio = |name: &str, key: &str, value: Option<f64>, target: Option<f64>| {
        let text = match (value, target) {
            (Some(v), Some(t)) => {
                format!("{name} = {v:.2}  (target <= {t:.2}: {})", if v <= t { "met" } else { "missed" })
            }
            (Some(v), None) => format!("{name} = {v:.2}"),
            (None, _) => format!("{name} = n/a (a part is missing)"),
        };
        ratios.push(text);
        c.json.insert(format!("ratio_{key}"), value.map_or(serde_json::Value::Null, serde_json::Value::from));
    };
    add_ratio(
        "controller wake p99.9 / bare loop (core of the controller) p99.9",
        "controller_wake_p999",
        ratio(c.f.sys_wake_p999, c.f.bare_ctrl_p999),
        Some(1.1),
    );
    add_ratio(
        "controller wake p99 / bare loop (core of the controller) p99 (p99.9 is decided by a few hypervisor stalls)",
        "controller_wake_p99",
        ratio(c.f.sys_wake_p99, c.f.bare_ctrl_p99),
        None,
    );
    add_ratio(
        "system round_trip p99 / iceoryx2 at the controller's phase p99",
        "round_trip_p99_vs_ipc_phase",
        ratio(c.f.sys_rt_p99, c.f.ipc_phase_p99),
        Some(1.2),
    );
    add_ratio(
        "system round_trip p99 / iceoryx2 answer-at-once p99 (includes the phase wait)",
        "round_trip_p99_vs_ipc_now",
        ratio(c.f.sys_rt_p99, c.f.ipc_now_p99),
        None,
    );
    add_ratio(
        "same-period round_trip p99 / iceoryx2 answer-at-once p99",
        "same_period_round_trip_p99_vs_ipc_now",
        ratio(c.f.sys_same_rt_p99, c.f.ipc_now_p99),
        Some(2.0),
    );
    add_ratio(
        "plant wake p99.9 / bare loop (core of the plant) p99.9",
        "plant_wake_p999",
        ratio(c.f.sys_plant_wake_p999, c.f.bare_plant_p999),
        None,
    );
    if args.cyclictest {
        add_ratio(
            "bare loop (controller core) p99.9 / cyclictest p99.9",
            "bare_vs_cyclictest_p999",
            ratio(c.f.bare_ctrl_p999, c.f.ct_p999),
            None,
        );
    }

    println!(
        "loop-bench: {d} s per part, T = {} us, phase {} us; controller core {} SCHED_FIFO {}, plant core {} \
     SCHED_FIFO {}, mlockall {}, cpu_dma_latency 0 {}",
        period_ns / 1000,
        ctrl.phase_ns / 1000,
        ctrl.cpu,
        ctrl.priority,
        plant.cpu,
        plant.priority,
        ctrl.mlockall,
        ctrl.cpu_dma_latency
    );
    print!("{}", table(&c.rows));
    println!("ratios:");
    for r in &ratios {
        println!("  {r}");
    }
    if !witness_lines.is_empty() {
        println!("(e) witness: deadline misses against bare-loop stalls at the same moment:");
        for l in witness_lines {
            println!("  {l}");
        }
    }
    if !c.notes.is_empty() {
        println!("notes:");
        for n in &c.notes {
            println!("  {n}");
        }
    }
    c.rt_failures.dedup();
    if !c.rt_failures.is_empty() {
        println!("RT settings NOT applied (the figures are best-effort):");
        for f in &c.rt_failures {
            println!("  {f}");
        }
    }
    c.json.insert("duration_s_per_part".into(), d.into());
    c.json.insert("period_ns".into(), period_ns.into());
    c.json.insert("phase_ns".into(), ctrl.phase_ns.into());
    c.json.insert("notes".into(), c.notes.into());
    c.json.insert("rt_failures".into(), c.rt_failures.into());
    let json_path = out.join("loop-bench.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&serde_json::Value::Object(c.json))? + "\n")
        .with_context(|| format!("cannot write {}", json_path.display()))?;
    eprintln!("loop-bench: wrote {}", json_path.display());
    if turret_rt::signal::stop_requested() {
        eprintln!("loop-bench: stopped by a signal; the parts after it did not run");
        return Ok(false);
    }
    Ok(c.all_ok)
}

/// What one system part (b) hands to the table, the notes and loop-bench.json, and the figures of the ratios.
#[derive(Debug, Default)]
struct SystemPart {
    rows: Vec<Row>,
    notes: Vec<String>,
    json: serde_json::Map<String, serde_json::Value>,
    rt_failures: Vec<String>,
    ok: bool,
    wake_p99: Option<u64>,
    wake_p999: Option<u64>,
    plant_wake_p999: Option<u64>,
    round_trip_p99: Option<u64>,
}

/// (b) plant-emu + controller for `d` s under `config` (its `rt.timing` names the part), in `out/system` or
/// `out/system-same-period`.
fn system_part(config: &Config, out: &std::path::Path, d: u64) -> anyhow::Result<SystemPart> {
    let same = config.rt.timing == CommandTiming::SamePeriod;
    let (part, sub, json_prefix) = if same {
        ("(b') same-period", "system-same-period", "system_same_period")
    } else {
        ("(b) system", "system", "system")
    };
    eprintln!("loop-bench: {part}: plant-emu + controller ({} timing) for {d} s", config.rt.timing_name());
    let mut r = SystemPart { ok: true, ..Default::default() };
    let dir = out.join(sub);
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let config_path = dir.join("config.toml");
    std::fs::write(&config_path, config.to_toml_string())
        .with_context(|| format!("cannot write {}", config_path.display()))?;
    let prefix = format!("{}-loop-bench-{}", config.rt.service_prefix, nonce());
    let sys = match system::run(&config_path, &dir, &prefix, d) {
        Ok(sys) => sys,
        Err(e) => {
            r.ok = false;
            r.rows.push(Row::missing(part, "all", format!("{e:#}")));
            return Ok(r);
        }
    };
    let round_trip = if same {
        "round_trip (state sampled -> command received at the plant)"
    } else {
        "round_trip (state sampled -> command published)"
    };
    let labels = [
        ("wake_latency", "controller wake_latency"),
        ("plant_wake_latency", "plant_wake_latency"),
        ("round_trip", round_trip),
        ("compute_time", "compute_time"),
        ("response_time", "response_time (command published - t_k)"),
        (
            "state_age",
            if same { "state_age (at the controller's take)" } else { "state_age (at the controller's poll)" },
        ),
    ];
    for (key, label) in labels {
        let row = match &sys.metrics[key] {
            Ok(h) => Row::new(part, label, h),
            Err(e) => {
                r.ok = false;
                Row::missing(part, label, e.clone())
            }
        };
        let stat = row.stat.as_ref().ok();
        match key {
            "wake_latency" => (r.wake_p999, r.wake_p99) = (stat.map(|s| s.p999_ns), stat.map(|s| s.p99_ns)),
            "plant_wake_latency" => r.plant_wake_p999 = stat.map(|s| s.p999_ns),
            "round_trip" => r.round_trip_p99 = stat.map(|s| s.p99_ns),
            _ => {}
        }
        r.json.insert(format!("{json_prefix}_{key}"), stat_json(&row.stat));
        r.rows.push(row);
    }
    let mut counters = serde_json::Map::new();
    for (name, st, exit) in
        [("controller", &sys.controller, sys.controller_exit), ("plant", &sys.plant, sys.plant_exit)]
    {
        if !exit.is_some_and(|e| e.success()) {
            r.ok = false;
            r.notes.push(format!("{part} {name} did not exit 0 ({exit:?})"));
        }
        match st {
            Ok(s) => {
                let c = |k: turret_telemetry::Counter| s.counter(k);
                r.notes.push(format!(
                    "{part} {name}: {} cycles, exit `{}`, deadline_misses {}, overrun_skips {}, stale_inputs {}, \
                     lost_records {}, peer_losses {}",
                    s.cycles,
                    s.exit,
                    c(turret_telemetry::Counter::DeadlineMisses),
                    c(turret_telemetry::Counter::OverrunSkips),
                    c(turret_telemetry::Counter::StaleInputs),
                    c(turret_telemetry::Counter::LostRecords),
                    c(turret_telemetry::Counter::PeerLosses)
                ));
                r.rt_failures.extend(s.rt.failures.iter().map(|f| format!("{part} {name}: {f}")));
                let mut m = serde_json::Map::new();
                m.insert("cycles".into(), s.cycles.into());
                m.insert("exit".into(), s.exit.clone().into());
                for (k, v) in &s.counters {
                    m.insert(k.clone(), (*v).into());
                }
                counters.insert(name.into(), m.into());
            }
            Err(e) => {
                r.ok = false;
                r.notes.push(format!("{part} {name}: no status ({e})"));
            }
        }
    }
    r.notes.push(format!("{part} run files in {}", sys.dir.display()));
    r.json.insert(format!("{json_prefix}_status"), counters.into());
    Ok(r)
}

fn stat_json(s: &Result<Stat, String>) -> serde_json::Value {
    match s {
        Ok(s) => s.json(),
        Err(e) => serde_json::json!({ "unavailable": e }),
    }
}
