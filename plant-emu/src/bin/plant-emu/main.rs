//! `plant-emu`: the real-time plant emulator (docs/design.md section 4).
//!
//! At every tick t_k it integrates [t_{k-1}, t_k] with the command it holds (RK4), samples, publishes
//! state k, then takes the newest command: on time if it answers state k-1 and was published by t_k, and
//! then applied on [t_k, t_{k+1}); otherwise the previous command is held and a deadline miss is counted.
//! The model clock stays frozen at t = 0 until the first command arrives.

#[cfg(test)]
mod fuzz_test;
mod plant_loop;

use anyhow::Context;
use clap::Parser;
use ipc_types::{CommandSample, StateSample};
use plant_loop::{Counters, PlantEvent, PlantLoop, PlantRecord};
use std::process::ExitCode;
use std::time::{Duration, Instant, SystemTime};
use turret_config::Config;
use turret_physics::Plant;
use turret_rt::cli::{CommonArgs, Fail, check_cpu, effective_config, fail, run_main, write_status};
use turret_rt::hlog::HlogStorage;
use turret_rt::monotonic_now_ns;
use turret_rt::ring::{Consumer, RingBuffer};
use turret_rt::setup::{RtRequest, apply};
use turret_rt::signal;
use turret_rt::ticker::Ticker;
use turret_telemetry::{FaultEvent, FaultLog, ProcessStatus};

const NAME: &str = "plant-emu";
const RING_RECORDS: usize = 4096;
/// The plant's histograms, in the order the writer records them.
const METRICS: [&str; 2] = turret_telemetry::metrics::PLANT;
/// Fault events kept at each end of the status file's list.
const MAX_FAULTS: usize = turret_telemetry::fault_log::KEEP_EACH_END;

/// The real-time plant emulator: integrates the truth physics one period per tick on the shared 1 kHz grid,
/// publishes the state over iceoryx2 and latches the controller's command at the next tick. Start it before
/// the controller. Stops on the controller's END_OF_RUN, on SIGINT/SIGTERM, or after --max-duration-s.
#[derive(Debug, Parser)]
#[command(name = "plant-emu", version)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// Wall-time limit, s (default run.duration_s + 30).
    #[arg(long, value_name = "S")]
    max_duration_s: Option<f64>,
}

/// TLSF over a locked pool on the RT thread, the system allocator elsewhere (turret_rt::pool).
#[global_allocator]
static ALLOC: turret_rt::pool::RtAlloc = turret_rt::pool::RtAlloc;

fn main() -> ExitCode {
    run_main::<Args>(NAME, run)
}

fn config_of(args: &Args) -> Result<(Config, f64), Fail> {
    let config = effective_config(&args.common).map_err(|e| fail(2, format!("refused configuration: {e}")))?;
    check_cpu("rt.plant_cpu", config.rt.plant_cpu).map_err(|e| fail(2, format!("refused configuration: {e}")))?;
    let max = args.max_duration_s.unwrap_or(config.run.duration_s + 30.0);
    if !(max.is_finite() && max > 0.0) {
        return Err(fail(2, format!("--max-duration-s {max}: must be a positive number of seconds")));
    }
    Ok((config, max))
}

struct WriterOutput {
    faults: Vec<FaultEvent>,
    fault_counters: Vec<(String, u64)>,
    /// The first I/O error, naming the output; the ring is drained to the end regardless.
    error: Option<String>,
}

fn fault_of(rec: &PlantRecord) -> Option<FaultEvent> {
    let (kind, detail): (&str, String) = match rec.event {
        PlantEvent::None => return None,
        PlantEvent::PeerLoss => {
            ("peer_loss", "no fresh command over plant.watchdog_periods on-time ticks; safe command applied".into())
        }
        PlantEvent::PeerDeath => ("peer_loss", "the controller's process ended; safe command applied".into()),
        PlantEvent::PeerBack => ("peer_back", "fresh commands again; applying them".into()),
        PlantEvent::NonFiniteCommand => ("nonfinite_command", "command with NaN/Inf voltage refused".into()),
        PlantEvent::Overrun => ("overrun", "ticks skipped after an overrun".into()),
        PlantEvent::Divergence => ("divergence", "integration produced a non-finite state; plant stopped".into()),
        PlantEvent::ReceiveFailed(e) => {
            ("receive_error", format!("receiving commands failed ({e:?}); counted in receive_errors while it lasts"))
        }
        PlantEvent::SleepFailed(e) => ("clock_fault", turret_rt::ticker::sleep_error_message(e)),
    };
    Some(FaultEvent { t_s: rec.t_s, cycle: rec.step, kind: kind.into(), detail })
}

fn spawn_writer(
    mut hlogs: HlogStorage,
    mut ring: Consumer<PlantRecord>,
    base_time: SystemTime,
    base_mono: u64,
) -> std::io::Result<std::thread::JoinHandle<WriterOutput>> {
    const HLOGS: &str = "the interval logs (round_trip, plant_wake_latency .hlog)";
    std::thread::Builder::new().name("plant-writer".into()).spawn(move || {
        let mut faults = FaultLog::new(MAX_FAULTS);
        let mut error = None;
        // After a failure the logs are given up but the ring is still drained, so the RT thread never stalls.
        let mut set = match hlogs.begin(base_time, base_mono) {
            Ok(s) => Some(s),
            Err(e) => {
                error = Some(format!("{HLOGS}: {e}"));
                None
            }
        };
        let mut last_t = base_mono;
        loop {
            let mut got = false;
            while let Ok(rec) = ring.pop() {
                got = true;
                if rec.t_ns != 0 {
                    last_t = rec.t_ns;
                    if let Some(s) = set.as_mut() {
                        let r = match rec.round_trip_ns {
                            Some(rt) => s.record(0, rec.t_ns, rt),
                            None => Ok(()),
                        }
                        .and_then(|()| s.record(1, rec.t_ns, rec.wake_latency_ns));
                        if let Err(e) = r {
                            error.get_or_insert(format!("{HLOGS}: {e}"));
                            set = None;
                        }
                    }
                }
                if let Some(f) = fault_of(&rec) {
                    faults.push(f);
                }
            }
            if !got {
                if ring.is_abandoned() && ring.is_empty() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        if let Some(s) = set
            && let Err(e) = s.finish(last_t).and_then(|()| hlogs.flush())
        {
            error.get_or_insert(format!("{HLOGS}: {e}"));
        }
        WriterOutput { fault_counters: faults.counters(), faults: faults.into_events(), error }
    })
}

fn run(args: Args) -> Result<u8, Fail> {
    let (config, max_duration_s) = config_of(&args)?;
    let lockstep = args.common.lockstep;
    let out = &args.common.out;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create output directory {}", out.display()))?;
    turret_rt::cli::reserve_status(out, "plant")
        .with_context(|| format!("cannot set the status file's room aside in {}", out.display()))?;
    signal::install_stop_handler().map_err(|e| fail(1, e))?;

    let hlogs = HlogStorage::create(out, &METRICS).context("cannot create the interval logs")?;
    let (mut producer, consumer) = RingBuffer::<PlantRecord>::new(RING_RECORDS);
    let base_time = SystemTime::now();
    let base_mono = monotonic_now_ns();
    let writer = spawn_writer(hlogs, consumer, base_time, base_mono).context("cannot start the writer thread")?;

    let rt_settings = if lockstep {
        let _ = nix::sys::prctl::set_timerslack(1);
        turret_rt::setup::none()
    } else {
        let guard = apply(&RtRequest {
            cpu: config.rt.plant_cpu,
            priority: config.rt.plant_priority,
            mlockall: config.rt.mlockall,
            cpu_dma_latency: config.rt.cpu_dma_latency,
        });
        let s = guard.settings.clone();
        for f in &s.failures {
            eprintln!("{NAME}: {f}");
        }
        if config.rt.require_rt && !s.failures.is_empty() {
            drop(producer);
            let _ = writer.join();
            return Err(fail(2, "refusing to run without the RT settings above (--require-rt / rt.require_rt)"));
        }
        std::mem::forget(guard);
        s
    };

    // Ports after the RT set-up, so --require-rt refuses before touching shared memory.
    let prefix = &config.rt.service_prefix;
    let node = ipc_types::create_node_in("plant_emu", &config.rt.ipc_root_dir).map_err(|e| fail(1, e.to_string()))?;
    let (cleaned, failed) = ipc_types::cleanup_dead_nodes(&node);
    if cleaned > 0 {
        eprintln!("{NAME}: cleaned the stale resources of {cleaned} dead iceoryx2 node(s)");
    }
    if failed > 0 {
        eprintln!("{NAME}: could not clean the resources of {failed} dead iceoryx2 node(s)");
    }
    let state_name = ipc_types::state_service_name(prefix);
    let cmd_name = ipc_types::command_service_name(prefix);
    let state_service = ipc_types::open_service::<StateSample>(&node, &state_name, config.rt.period_ns)
        .map_err(|e| fail(e.exit_code(), e.to_string()))?;
    let publisher = ipc_types::create_publisher(&state_service, &state_name).map_err(|e| fail(1, e.to_string()))?;
    let cmd_service = ipc_types::open_service::<CommandSample>(&node, &cmd_name, config.rt.period_ns)
        .map(std::sync::Arc::new)
        .map_err(|e| fail(e.exit_code(), e.to_string()))?;
    let subscriber = ipc_types::create_subscriber(&cmd_service, &cmd_name).map_err(|e| fail(1, e.to_string()))?;

    let mut pl = PlantLoop::new(Plant::new(&config), &config);
    // The controller's death, seen from its process (a pidfd of the command publisher's), off the RT thread.
    let mut peer_watch = None;
    if !lockstep {
        let dir = ipc_types::peer::ServicePublisher::new(cmd_service.clone(), &node);
        let w = turret_rt::peer::PeerWatch::spawn("plant-peer", dir).context("cannot start the peer watcher")?;
        pl = pl.with_peer(w.flag());
        peer_watch = Some(w);
    }
    let started = Instant::now();
    let max = Duration::from_secs_f64(max_duration_s);
    let mut exit = "completed".to_string();
    let mut code = 0u8;

    // The loop allocates from the locked TLSF pool (iceoryx2's per-loan Rc), nothing else.
    let pool_warning = turret_rt::pool::install_default();
    if let Some(w) = &pool_warning {
        eprintln!("{NAME}: {w}");
    }
    let rt_alloc = turret_rt::pool::RtScope::enter();
    if lockstep {
        let mut last_publish = Instant::now();
        pl.publish_lockstep(&publisher);
        loop {
            if signal::stop_requested() {
                break;
            }
            if started.elapsed() > max {
                exit = "max duration".into();
                break;
            }
            match pl.lockstep_poll(&subscriber, &mut producer) {
                plant_loop::Step::EndOfRun => break,
                plant_loop::Step::Diverged => {
                    exit = "error: divergence".into();
                    code = 1;
                    break;
                }
                plant_loop::Step::Advanced => {
                    pl.publish_lockstep(&publisher);
                    last_publish = Instant::now();
                }
                plant_loop::Step::Waiting => {
                    // Republish now and then so a controller that joined late gets the current state.
                    if last_publish.elapsed() > Duration::from_millis(10) {
                        pl.publish_lockstep(&publisher);
                        last_publish = Instant::now();
                    }
                    std::thread::sleep(Duration::from_micros(20));
                }
            }
        }
    } else {
        let mut ticker = Ticker::starting_after(monotonic_now_ns(), config.rt.period_ns, 0);
        loop {
            if started.elapsed() > max {
                exit = "max duration".into();
                break;
            }
            let Some(rel) = ticker.wait(signal::stop_requested) else { break };
            match pl.tick(&publisher, &subscriber, &mut producer, rel) {
                plant_loop::Step::EndOfRun => break,
                plant_loop::Step::Diverged => {
                    exit = "error: divergence".into();
                    code = 1;
                    break;
                }
                _ => {}
            }
        }
    }
    drop(rt_alloc);
    if let Some(sig) = signal::stop_signal() {
        exit = format!("signal {}", signal::signal_name(sig));
        code = 0;
    }
    if code == 1 {
        eprintln!("{NAME}: the integration produced a non-finite state at t = {} s; stopped", pl.plant().time_s());
    }

    drop(producer);
    let written = writer.join().map_err(|_| fail(1, "the writer thread panicked"))?;
    let c: Counters = pl.counters;
    let mut faults = written.faults;
    // A failed output does not end the run (issue 11): the status names it.
    if let Some(e) = &written.error {
        eprintln!("{NAME}: writing outputs failed, the run went on without them: {e}");
        faults.push(FaultEvent { t_s: 0.0, cycle: pl.plant().steps(), kind: "write_error".into(), detail: e.clone() });
    }
    if let Some(sig) = signal::stop_signal() {
        faults.push(FaultEvent {
            t_s: pl.plant().time_s(),
            cycle: pl.plant().steps(),
            kind: "signal".into(),
            detail: format!("stopped by {}", signal::signal_name(sig)),
        });
    }
    for (kind, detail) in turret_rt::process_faults().into_iter().chain(pool_warning.map(|w| ("rt_setting", w))) {
        faults.push(FaultEvent { t_s: pl.plant().time_s(), cycle: pl.plant().steps(), kind: kind.into(), detail });
    }
    for f in &rt_settings.failures {
        faults.push(FaultEvent { t_s: 0.0, cycle: 0, kind: "rt_setting".into(), detail: f.clone() });
    }
    if let Some(detail) = peer_watch.as_mut().and_then(|w| {
        w.stop();
        w.fault()
    }) {
        faults.push(FaultEvent { t_s: 0.0, cycle: pl.plant().steps(), kind: "peer_watch".into(), detail });
    }
    let status = ProcessStatus {
        process: "plant".into(),
        mode: if lockstep { "lockstep" } else { "run" }.into(),
        rt: rt_settings,
        cycles: pl.plant().steps(),
        counters: [
            ("deadline_misses", c.deadline_misses),
            ("safe_commands", c.safe_commands),
            ("rejected_commands", c.rejected_commands),
            ("lost_records", c.lost_records),
            ("overrun_skips", c.overrun_skips),
            ("peer_losses", c.peer_losses),
            ("peer_deaths", c.peer_deaths),
            ("longest_silence_periods", u64::from(pl.longest_silence())),
            ("publish_failures", c.publish_failures),
            ("receive_errors", c.receive_errors),
            ("clock_faults", c.clock_faults),
            ("clock_read_errors", turret_rt::clock_read_errors().0),
        ]
        .into_iter()
        .chain(turret_rt::pool::status_counters())
        .map(|(k, v)| (k.to_string(), v))
        .chain(written.fault_counters)
        .collect(),
        faults,
        exit,
    };
    write_status(out, &status).with_context(|| format!("cannot write the status file in {}", out.display()))?;
    drop(peer_watch);
    drop(subscriber);
    drop(publisher);
    drop(cmd_service);
    drop(state_service);
    drop(node);
    Ok(code)
}
