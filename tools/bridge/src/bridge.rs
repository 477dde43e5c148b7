//! `turret bridge --run DIR` (or `--prefix P`): republishes a live run on Zenoh, read-only.
//!
//! The source is the run's growing trace.csv (written by the controller's non-RT writer thread) and, at the
//! end, the two status files: the bridge opens no iceoryx2 port, so it cannot take a subscriber slot, hold a
//! loaned sample or be waited for by the loop; killed or stalled, it leaves the run exactly as it was. Every
//! cycle the trace holds is published (or one per 1/`--rate-hz` of model time), a few hundred ms after the
//! cycle (the writer flushes in 64 KiB blocks).
//!
//! `--prefix P` finds the run by its service prefix rather than subscribing to `P/state` and `P/command`
//! itself: those services carry the plant's state and the command, not the errors, the timing or the flags the
//! loop channels publish (the RT thread computes them and only the trace records them), each allows
//! `ipc_types::MAX_SUBSCRIBERS` = 2 subscribers (the peer process and one monitor slot, which the bridge would
//! take from the tools that use it), and every extra subscriber is one more queue the RT publisher fills each
//! cycle. The running `turret run` names its run directory and prefix in its core reservation file.
//!
//! Nothing is read from the network: the bridge declares publishers only. With `--foxglove` it serves the
//! Foxglove WebSocket protocol instead of Zenoh (crate::foxglove_ws), with the same messages; only
//! `--foxglove-set` lets the app send anything back, and that goes through `turret set`.

use crate::UsageError;
use crate::foxglove_ws::{self, FoxgloveOut};
use crate::keys::{chunk_of, key, session_config};
use anyhow::Context as _;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use turret_config::Config;
use turret_telemetry::channels::{EventMsg, LoopMsg, PlantMsg, ProfileSample, StatusMsg, TimingMsg};
use turret_telemetry::{FaultKind, ProcessStatus, TraceRow, TraceTail, flags, status_file_name};
use zenoh::Wait as _;

#[derive(Debug, clap::Args)]
#[command(
    about = "Republish a live run on Zenoh (read-only): turret/<prefix>/{loop,timing,plant,events,status}",
    after_help = "Follows RUN_DIR/trace.csv as the controller's writer thread writes it and publishes, as JSON \
                  (Zenoh encoding application/json; the fields and units of docs/telemetry.md's channel table, the same \
                  messages as `turret export --mcap`): every cycle on .../loop, .../timing and .../plant (or \
                  decimated with --rate-hz), flag onsets and at the end both processes' faults on .../events, and \
                  10 times a second the status line with the last second's wake-up latency on .../status. \
                  <prefix> is the run's own service prefix (RUN_DIR/service-prefix, which `turret run` writes; \
                  rt.service_prefix of RUN_DIR/config.toml for a run without it). --prefix P finds the running \
                  `turret run` whose service prefix is P (its core reservation in /tmp/turret-cores names the run \
                  directory) and follows that.\n\n\
                  A non-real-time process that opens no shared-memory port: the loop never waits for it, and it \
                  can be killed at any time. Nothing from the network reaches the run. Listens on loopback \
                  unless --listen says otherwise; for TLS and access control pass --zenoh-config (example: \
                  tools/bridge/zenoh-bridge.example.json5). Exits 0 when the run has ended and everything is \
                  published."
)]
pub struct Args {
    /// The run directory to follow (`turret run --out DIR`, or runs/<stamp>).
    #[arg(long, value_name = "DIR", required_unless_present = "prefix", conflicts_with = "prefix")]
    pub run: Option<PathBuf>,
    /// Follow the running `turret run` with this service prefix (the one it prints, `<base>-<pid>-<hex>`).
    #[arg(long, value_name = "P")]
    pub prefix: Option<String>,
    /// Zenoh endpoint to listen on (repeatable). Default tcp/127.0.0.1:7447, or the --zenoh-config file's.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Publish at most this many cycles per second of model time on loop/timing/plant (default: every cycle).
    #[arg(long, value_name = "HZ")]
    pub rate_hz: Option<f64>,
    /// Key prefix instead of the run's service prefix.
    #[arg(long, value_name = "NAME")]
    pub key_prefix: Option<String>,
    /// A Zenoh JSON5 configuration (TLS, access control, ...); --listen overrides its listen endpoints.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Publish the trace from its first cycle (default: from the cycles completed after the bridge started).
    #[arg(long)]
    pub from_start: bool,
    /// Give up if no trace.csv appears in DIR within this many seconds.
    #[arg(long, value_name = "S", default_value_t = 30.0)]
    pub wait_s: f64,
    /// Serve the Foxglove WebSocket protocol on ADDR:PORT instead of Zenoh (the Foxglove app's *Open
    /// connection* -> *Foxglove WebSocket*, ws://ADDR:PORT). Topics /loop, /timing, /plant, /events, /status
    /// as in `turret export --mcap`, and /log; decimated to 100 Hz unless --rate-hz says otherwise.
    #[arg(long, value_name = "ADDR:PORT", num_args = 0..=1, default_missing_value = foxglove_ws::DEFAULT_ADDR,
          conflicts_with_all = ["listen", "zenoh_config", "key_prefix"])]
    pub foxglove: Option<String>,
    /// With --foxglove: offer the run's live keys as Foxglove parameters; a change from the app runs
    /// `turret set` (its validation, its answer shown in the app). Off by default.
    #[arg(long, requires = "foxglove")]
    pub foxglove_set: bool,
}

/// Cycles per second of model time sent to the Foxglove app by default: ten samples per 10 ms keeps every
/// feature of the closed loop (its bandwidth is a few Hz) while three per-cycle topics stay at ~300 JSON
/// messages/s, which the app's plots follow without falling behind; every cycle is in trace.csv and the MCAP.
pub const FOXGLOVE_DEFAULT_HZ: f64 = 100.0;

pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";
/// Status publications per second.
const STATUS_HZ: f64 = 10.0;

pub fn main(args: Args) -> anyhow::Result<()> {
    if let Some(r) = args.rate_hz
        && !(r.is_finite() && r > 0.0)
    {
        return Err(UsageError(format!("--rate-hz {r}: must be a positive number of cycles per second")).into());
    }
    if !(args.wait_s.is_finite() && args.wait_s >= 0.0) {
        return Err(UsageError(format!("--wait-s {}: must be a number of seconds >= 0", args.wait_s)).into());
    }
    let foxglove_addr = args.foxglove.as_deref().map(foxglove_ws::parse_addr).transpose()?;
    let run_dir = match (&args.run, &args.prefix) {
        (Some(dir), _) => dir.clone(),
        (None, Some(p)) => find_run(Path::new(RESERVATIONS_DIR), p)?,
        (None, None) => unreachable!("clap requires --run or --prefix"),
    };
    if !run_dir.is_dir() {
        return Err(UsageError(format!("--run {}: not a directory", run_dir.display())).into());
    }
    let trace_path = run_dir.join("trace.csv");
    let t_wait = Instant::now();
    // trace.csv, or the segments of a rotated trace (TraceTail follows them).
    while !turret_telemetry::segments::trace_files(&trace_path).is_ok_and(|f| f.is_some()) {
        if t_wait.elapsed().as_secs_f64() > args.wait_s {
            anyhow::bail!(
                "no {} (nor its segments trace-*.csv) after {} s: is a run writing there?",
                trace_path.display(),
                args.wait_s
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let config_path = run_dir.join("config.toml");
    let config = match std::fs::read_to_string(&config_path) {
        Ok(text) => Config::from_toml_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", config_path.display()))?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Config::default(),
        Err(e) => return Err(anyhow::anyhow!("cannot read {}: {e}", config_path.display())),
    };
    if let Some(addr) = foxglove_addr {
        return main_foxglove(&args, addr, &run_dir, &trace_path, &config);
    }
    let run_prefix = run_prefix(&run_dir, &config)?;
    let prefix = chunk_of(args.key_prefix.as_deref().unwrap_or(&run_prefix));

    let listen = if args.listen.is_empty() && args.zenoh_config.is_none() {
        vec![DEFAULT_LISTEN.to_string()]
    } else {
        args.listen.clone()
    };
    let zconfig = session_config(args.zenoh_config.as_deref(), "router", &listen, &[])?;
    let session = zenoh::open(zconfig)
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot open the Zenoh session listening on {}: {e}", listen.join(", ")))?;
    let publisher = |channel: &str| {
        session
            .declare_publisher(key(&prefix, channel))
            .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
            // A slow or dead subscriber costs it its samples, never the bridge its pace.
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot declare {}: {e}", key(&prefix, channel)))
    };
    let mut pubs = Out::Zenoh(Box::new(Publishers {
        loop_: publisher("loop")?,
        timing: publisher("timing")?,
        plant: publisher("plant")?,
        events: publisher("events")?,
        status: publisher("status")?,
    }));
    eprintln!(
        "turret bridge: {} -> turret/{prefix}/{{loop,timing,plant,events,status}} on {}",
        run_dir.display(),
        if listen.is_empty() { "the --zenoh-config endpoints".to_string() } else { listen.join(", ") }
    );

    let mut tail = if args.from_start {
        TraceTail::new(&trace_path)
    } else {
        TraceTail::from_end(&trace_path).with_context(|| format!("cannot read {}", trace_path.display()))?
    };
    let mut state = Live::new(&config, args.rate_hz);
    let mut rows = Vec::with_capacity(4096);
    let mut last_status = Instant::now();
    loop {
        rows.clear();
        tail.poll(&mut rows).with_context(|| format!("cannot read {}", trace_path.display()))?;
        for row in &rows {
            state.publish_row(row, &mut pubs)?;
        }
        let ended = ["controller", "plant"].iter().all(|p| run_dir.join(status_file_name(p)).exists());
        if last_status.elapsed().as_secs_f64() >= 1.0 / STATUS_HZ || ended {
            last_status = Instant::now();
            let s = state.status("running", Default::default());
            pubs.put("status", s.t_s, &s)?;
        }
        if ended {
            // The status files are written after the trace is flushed: one more read gets the last rows.
            rows.clear();
            tail.poll(&mut rows)?;
            for row in &rows {
                state.publish_row(row, &mut pubs)?;
            }
            let statuses = read_statuses(&run_dir);
            for (process, s) in &statuses {
                for f in &s.faults {
                    pubs.event(&EventMsg::from_fault(process, f))?;
                }
            }
            let state_text = statuses.iter().map(|(p, s)| format!("{p}: {}", s.exit)).collect::<Vec<_>>().join(", ");
            let counters = statuses.iter().map(|(p, s)| (p.clone(), s.counters.clone())).collect();
            // The final status is what ends a `turret watch`: it may wait for room in the queue (Block), which the
            // per-cycle samples may not; the run is over, so the bridge's pace no longer matters.
            let status_key = key(&prefix, "status");
            session
                .put(&status_key, serde_json::to_vec(&state.status(&state_text, counters))?)
                .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .wait()
                .map_err(|e| anyhow::anyhow!("publishing on {status_key}: {e}"))?;
            eprintln!("turret bridge: run ended ({state_text}); {} cycles published", state.published);
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // Let the last samples leave before the session closes.
    std::thread::sleep(Duration::from_millis(200));
    session.close().wait().map_err(|e| anyhow::anyhow!("closing the Zenoh session: {e}"))?;
    Ok(())
}

/// Where `turret run` records its core reservations (tools/src/run/reserve.rs): one file per core naming the
/// holder's `run_dir=` and `prefix=`, emptied when the run ends.
const RESERVATIONS_DIR: &str = "/tmp/turret-cores";
/// The run's own service prefix (`turret_telemetry::run_service_prefix`).
fn run_prefix(dir: &Path, config: &Config) -> anyhow::Result<String> {
    turret_telemetry::run_service_prefix(dir, &config.rt.service_prefix).map_err(anyhow::Error::msg)
}

/// The run directory of the running `turret run` whose service prefix is `prefix`, from the core reservations
/// in `reservations` (a run's files name its directory and prefix while it runs).
pub fn find_run(reservations: &Path, prefix: &str) -> anyhow::Result<PathBuf> {
    let mut running: Vec<(String, PathBuf)> = Vec::new();
    if let Ok(entries) = std::fs::read_dir(reservations) {
        for e in entries.flatten() {
            let Ok(text) = std::fs::read_to_string(e.path()) else { continue };
            let field = |k: &str| text.lines().find_map(|l| l.strip_prefix(k)?.strip_prefix('=').map(str::to_string));
            if let (Some(p), Some(dir)) = (field("prefix"), field("run_dir"))
                && !running.iter().any(|(q, _)| *q == p)
            {
                running.push((p, PathBuf::from(dir)));
            }
        }
    }
    if let Some((_, dir)) = running.iter().find(|(p, _)| p == prefix) {
        return Ok(dir.clone());
    }
    let known = if running.is_empty() {
        "none is running".to_string()
    } else {
        format!("running: {}", running.iter().map(|(p, _)| p.as_str()).collect::<Vec<_>>().join(", "))
    };
    anyhow::bail!(
        "--prefix {prefix}: no running `turret run` has this service prefix ({known}; from {}); pass --run DIR",
        reservations.display()
    )
}

fn read_statuses(dir: &std::path::Path) -> Vec<(String, ProcessStatus)> {
    ["controller", "plant"]
        .iter()
        .filter_map(|p| {
            let text = std::fs::read_to_string(dir.join(status_file_name(p))).ok()?;
            Some((p.to_string(), serde_json::from_str(&text).ok()?))
        })
        .collect()
}

struct Publishers<'a> {
    loop_: zenoh::pubsub::Publisher<'a>,
    timing: zenoh::pubsub::Publisher<'a>,
    plant: zenoh::pubsub::Publisher<'a>,
    events: zenoh::pubsub::Publisher<'a>,
    status: zenoh::pubsub::Publisher<'a>,
}

/// Where the bridge publishes: Zenoh, or the Foxglove WebSocket server.
enum Out<'a> {
    // Boxed: five Zenoh publishers are ~560 bytes against the Foxglove server's handle; one Out lives per bridge.
    Zenoh(Box<Publishers<'a>>),
    Foxglove(FoxgloveOut),
}

impl Out<'_> {
    /// `msg` on `channel` (an entry of `turret_telemetry::channels::CHANNELS`), about model time `t_s`.
    fn put<T: serde::Serialize>(&mut self, channel: &str, t_s: f64, msg: &T) -> anyhow::Result<()> {
        match self {
            Out::Zenoh(pubs) => {
                let p = match channel {
                    "loop" => &pubs.loop_,
                    "timing" => &pubs.timing,
                    "plant" => &pubs.plant,
                    "events" => &pubs.events,
                    _ => &pubs.status,
                };
                let bytes = serde_json::to_vec(msg)?;
                p.put(bytes).wait().map_err(|e| anyhow::anyhow!("publishing on {}: {e}", p.key_expr()))
            }
            Out::Foxglove(f) => f.put(channel, t_s, msg),
        }
    }

    fn event(&mut self, e: &EventMsg) -> anyhow::Result<()> {
        match self {
            Out::Zenoh(_) => self.put("events", e.t_s, e),
            Out::Foxglove(f) => f.event(e),
        }
    }
}

/// `turret bridge --foxglove ADDR:PORT`: the same reading loop as the Zenoh bridge, into a Foxglove WebSocket
/// server.
fn main_foxglove(
    args: &Args,
    addr: std::net::SocketAddr,
    run_dir: &Path,
    trace_path: &Path,
    config: &Config,
) -> anyhow::Result<()> {
    let set_run = if args.foxglove_set {
        // The run's effective values (its file with the defaults filled in): the parameters' starting values.
        let table = toml::Table::try_from(config).context("the run's configuration as TOML")?;
        Some((run_dir.to_path_buf(), table))
    } else {
        None
    };
    let fox = FoxgloveOut::start(addr, config.rt.period_ns, set_run)?;
    let hz = args.rate_hz.unwrap_or(FOXGLOVE_DEFAULT_HZ);
    let rate_hz = Some(hz);
    eprintln!(
        "turret bridge: {} -> Foxglove WebSocket {} (topics /loop /timing /plant /events /status /log; {} Hz{})",
        run_dir.display(),
        fox.addr,
        hz,
        if args.foxglove_set { "; live keys as parameters, set through `turret set`" } else { "; read-only" }
    );
    if args.foxglove_set && !addr.ip().is_loopback() {
        eprintln!("turret bridge: warning: --foxglove-set on {addr}: anyone who reaches it can change the run");
    }
    let mut tail = if args.from_start {
        TraceTail::new(trace_path)
    } else {
        TraceTail::from_end(trace_path).with_context(|| format!("cannot read {}", trace_path.display()))?
    };
    let mut state = Live::new(config, rate_hz);
    let mut out = Out::Foxglove(fox);
    let mut rows = Vec::with_capacity(4096);
    let mut last_status = Instant::now();
    loop {
        rows.clear();
        tail.poll(&mut rows).with_context(|| format!("cannot read {}", trace_path.display()))?;
        for row in &rows {
            state.publish_row(row, &mut out)?;
        }
        let ended = ["controller", "plant"].iter().all(|p| run_dir.join(status_file_name(p)).exists());
        if last_status.elapsed().as_secs_f64() >= 1.0 / STATUS_HZ || ended {
            last_status = Instant::now();
            let s = state.status("running", Default::default());
            out.put("status", s.t_s, &s)?;
        }
        if let Out::Foxglove(f) = &mut out {
            f.tick()?;
        }
        if ended {
            rows.clear();
            tail.poll(&mut rows)?;
            for row in &rows {
                state.publish_row(row, &mut out)?;
            }
            let statuses = read_statuses(run_dir);
            for (process, s) in &statuses {
                for f in &s.faults {
                    out.event(&EventMsg::from_fault(process, f))?;
                }
            }
            let state_text = statuses.iter().map(|(p, s)| format!("{p}: {}", s.exit)).collect::<Vec<_>>().join(", ");
            let counters = statuses.iter().map(|(p, s)| (p.clone(), s.counters.clone())).collect();
            let s = state.status(&state_text, counters);
            out.put("status", s.t_s, &s)?;
            if let Out::Foxglove(f) = &mut out {
                f.tick()?;
            }
            eprintln!("turret bridge: run ended ({state_text}); {} cycles published", state.published);
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // Let the last messages leave before the server closes.
    std::thread::sleep(Duration::from_millis(500));
    if let Out::Foxglove(mut f) = out {
        f.stop();
    }
    Ok(())
}

/// What the bridge keeps of the run: counters, the last second's wake-up latencies, flag onsets.
struct Live {
    config: Config,
    min_interval_s: Option<f64>,
    next_publish_t_s: f64,
    published: u64,
    rows: u64,
    misses: u64,
    safe: u64,
    rejected: u64,
    last: Option<TraceRow>,
    /// (t_s, wake latency ns) of the last second of model time.
    wake_window: VecDeque<(f64, u64)>,
}

impl Live {
    fn new(config: &Config, rate_hz: Option<f64>) -> Self {
        Self {
            config: config.clone(),
            min_interval_s: rate_hz.map(|r| 1.0 / r),
            next_publish_t_s: f64::NEG_INFINITY,
            published: 0,
            rows: 0,
            misses: 0,
            safe: 0,
            rejected: 0,
            last: None,
            wake_window: VecDeque::with_capacity(2048),
        }
    }

    fn profiles(&self, t_s: f64) -> ProfileSample {
        let sc = &self.config.scenario;
        let (d1, d2) = (sc.reference1.eval(t_s), sc.reference2.eval(t_s));
        let (b1, b2) = (sc.road1.eval3(t_s), sc.road2.eval3(t_s));
        ProfileSample {
            theta_d_rad: [d1.theta_d_rad, d2.theta_d_rad],
            theta_d_dot_rad_s: [d1.theta_d_dot_rad_s, d2.theta_d_dot_rad_s],
            theta_bar_rad: [b1[0], b2[0]],
            theta_bar_dot_rad_s: [b1[1], b2[1]],
        }
    }

    fn publish_row(&mut self, row: &TraceRow, pubs: &mut Out<'_>) -> anyhow::Result<()> {
        self.rows += 1;
        self.misses += u64::from(row.flags & flags::DEADLINE_MISS != 0);
        self.safe += u64::from(row.flags & flags::SAFE_COMMAND != 0);
        self.rejected += u64::from(row.flags & flags::REJECTED_STATE != 0);
        if let Some(w) = row.wake_latency_ns {
            self.wake_window.push_back((row.t_s, w));
        }
        while self.wake_window.front().is_some_and(|(t, _)| *t <= row.t_s - 1.0) {
            self.wake_window.pop_front();
        }
        // Events: each deadline miss, and the onset of a safe command, a rejected state, the alpha clamp, an
        // overrun skip.
        let before = self.last.map_or(0, |r| r.flags);
        let onsets = row.flags & !before;
        for (bit, kind, detail) in [
            (flags::DEADLINE_MISS, FaultKind::DeadlineMiss, "command not published before t_(k+1)"),
            (flags::SAFE_COMMAND, FaultKind::SafeCommand, "the safe command is published (watchdog or rejected state)"),
            (flags::REJECTED_STATE, FaultKind::RejectedState, "the newest state was rejected"),
            (flags::ALPHA_CLAMPED, FaultKind::AlphaClamp, "alpha-hat reached controller.alpha_hat_max"),
            (flags::OVERRUN_SKIPPED, FaultKind::Overrun, "releases skipped after an overrun"),
        ] {
            let fire = if bit == flags::DEADLINE_MISS { row.flags & bit != 0 } else { onsets & bit != 0 };
            if fire {
                let e = EventMsg {
                    t_s: row.t_s,
                    cycle: row.cycle,
                    process: "controller".into(),
                    kind: kind.into(),
                    detail: detail.into(),
                };
                pubs.event(&e)?;
            }
        }
        self.last = Some(*row);
        if let Some(dt) = self.min_interval_s {
            if row.t_s < self.next_publish_t_s {
                return Ok(());
            }
            // Stay on the decimated grid even after a gap.
            self.next_publish_t_s = (self.next_publish_t_s + dt).max(row.t_s + dt * 0.5);
        }
        let p = self.profiles(row.t_s);
        pubs.put("loop", row.t_s, &LoopMsg::from_row(row, Some(p.theta_d_rad)))?;
        pubs.put("timing", row.t_s, &TimingMsg::from_row(row))?;
        pubs.put("plant", row.t_s, &PlantMsg::from_row(row, &p))?;
        self.published += 1;
        Ok(())
    }

    fn status(
        &self,
        state: &str,
        counters: std::collections::BTreeMap<String, std::collections::BTreeMap<String, u64>>,
    ) -> StatusMsg {
        let mut w: Vec<u64> = self.wake_window.iter().map(|(_, v)| *v).collect();
        w.sort_unstable();
        let q = |p: f64| (!w.is_empty()).then(|| w[((w.len() - 1) as f64 * p).round() as usize]);
        StatusMsg {
            t_s: self.last.map_or(0.0, |r| r.t_s),
            cycles: self.last.map_or(0, |r| r.cycle + 1),
            total_cycles: self.config.run.cycles(self.config.rt.period_ns),
            deadline_misses: self.misses,
            safe_commands: self.safe,
            rejected_states: self.rejected,
            alpha_hat: self.last.map(|r| r.alpha_hat),
            wake_p50_ns: q(0.5),
            wake_p99_ns: q(0.99),
            wake_max_ns: w.last().copied(),
            counters,
            state: state.to_string(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use turret_telemetry::SERVICE_PREFIX_FILE;

    #[test]
    fn prefix_finds_the_running_run_and_an_unknown_one_is_named() {
        let d = std::env::temp_dir().join(format!("turret-bridge-find-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let holder = |dir: &str, prefix: &str| format!("pid=1\nrun_dir={dir}\ncores=0,1\nprefix={prefix}\n");
        std::fs::write(d.join("cpu0.lock"), holder("/runs/a", "turret-11-ab")).unwrap();
        std::fs::write(d.join("cpu1.lock"), holder("/runs/a", "turret-11-ab")).unwrap();
        std::fs::write(d.join("cpu2.lock"), holder("/runs/b", "turret-22-cd")).unwrap();
        // A run that ended empties its files; an older launcher wrote no prefix.
        std::fs::write(d.join("cpu3.lock"), "").unwrap();
        std::fs::write(d.join("cpu4.lock"), "pid=3\nrun_dir=/runs/c\ncores=4\n").unwrap();
        assert_eq!(find_run(&d, "turret-22-cd").unwrap(), PathBuf::from("/runs/b"));
        assert_eq!(find_run(&d, "turret-11-ab").unwrap(), PathBuf::from("/runs/a"));
        let e = find_run(&d, "turret").unwrap_err().to_string();
        assert!(e.contains("--prefix turret") && e.contains("turret-11-ab") && e.contains("turret-22-cd"), "{e}");
        assert!(!e.contains("/runs/c"), "{e}");
        let e = find_run(&d.join("missing"), "x").unwrap_err().to_string();
        assert!(e.contains("none is running"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn the_keys_use_the_run_s_own_prefix() {
        let d = std::env::temp_dir().join(format!("turret-bridge-prefix-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let config = Config::default();
        assert_eq!(run_prefix(&d, &config).unwrap(), config.rt.service_prefix, "no file: the configuration's");
        std::fs::write(d.join(SERVICE_PREFIX_FILE), "turret-42-beef\n").unwrap();
        assert_eq!(run_prefix(&d, &config).unwrap(), "turret-42-beef");
        std::fs::write(d.join(SERVICE_PREFIX_FILE), "\n").unwrap();
        assert!(run_prefix(&d, &config).unwrap_err().to_string().contains("service-prefix"));
        std::fs::remove_dir_all(&d).unwrap();
    }
}
