//! `controller`: the 1 kHz real-time control process (docs/design.md section 4).
//!
//! Set-up (config, ports, writer thread, RT settings) may allocate and print; the loop does neither.

#[cfg(test)]
mod alloc_test;
mod cycle;
#[cfg(test)]
mod fuzz_test;
mod writer;

use anyhow::Context;
use clap::Parser;
use cycle::{Clocked, Cycle, Outcome, Record};
use ipc_types::{CommandSample, StateSample};
use std::process::ExitCode;
use std::time::{Duration, Instant, SystemTime};
use turret_config::live::{change_set_line, scheduled_blocks, scheduled_change_sets};
use turret_config::{Config, PeerLossPolicy};
use turret_law::SampledController;
use turret_rt::cli::{CommonArgs, Fail, LawArg, check_cpu, effective_config, fail, run_main, write_status};
use turret_rt::ring::RingBuffer;
use turret_rt::setup::{RtRequest, apply};
use turret_rt::signal;
use turret_rt::ticker::Ticker;
use turret_rt::{hlog::HlogStorage, monotonic_now_ns};
use turret_telemetry::inputs::InputsWriter;
use turret_telemetry::{ProcessStatus, TraceWriter};

const NAME: &str = "controller";
/// Ring capacity in records: 4 s at 1 kHz, so a writer stall of seconds loses nothing.
const RING_RECORDS: usize = 4096;

/// The real-time controller: polls the newest plant state at t_k + phase, runs the sampled ARC (or LQR),
/// publishes the command over iceoryx2 and times every cycle into HdrHistograms. Start plant-emu first.
/// Exit codes: 0 ok, 1 failure, 2 usage or refused configuration, 3 stopped by peer loss
/// (controller.on_peer_loss = "exit").
#[derive(Debug, Parser)]
#[command(name = "controller", version)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// Control law (overrides controller.law).
    #[arg(long, value_enum)]
    law: Option<LawArg>,
    /// How long to wait for the first state before giving up, s.
    #[arg(long, value_name = "S", default_value_t = 5.0)]
    connect_timeout_s: f64,
}

/// TLSF over a locked pool on the RT thread, the system allocator elsewhere (turret_rt::pool).
#[global_allocator]
static ALLOC: turret_rt::pool::RtAlloc = turret_rt::pool::RtAlloc;

fn main() -> ExitCode {
    run_main::<Args>(NAME, run)
}

fn config_of(args: &Args) -> Result<Config, Fail> {
    let mut config = effective_config(&args.common).map_err(|e| fail(2, format!("refused configuration: {e}")))?;
    if let Some(law) = args.law {
        config.controller.law = law.into();
    }
    config.validate().map_err(|e| fail(2, format!("refused configuration: {e}")))?;
    check_cpu("rt.controller_cpu", config.rt.controller_cpu)
        .map_err(|e| fail(2, format!("refused configuration: {e}")))?;
    if !(args.connect_timeout_s.is_finite() && args.connect_timeout_s > 0.0) {
        return Err(fail(
            2,
            format!("--connect-timeout-s {}: must be a positive number of seconds", args.connect_timeout_s),
        ));
    }
    Ok(config)
}

fn run(args: Args) -> Result<u8, Fail> {
    let config = config_of(&args)?;
    let lockstep = args.common.lockstep;
    let law = SampledController::new(&config).map_err(|e| fail(2, format!("refused configuration: {e}")))?;
    let out = &args.common.out;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create output directory {}", out.display()))?;
    turret_rt::cli::reserve_status(out, "controller")
        .with_context(|| format!("cannot set the status file's room aside in {}", out.display()))?;
    signal::install_stop_handler().map_err(|e| fail(1, e))?;

    // Outputs and the writer thread, spawned before the RT set-up so it keeps SCHED_OTHER and all CPUs.
    let trace_path = out.join("trace.csv");
    // run.trace / run.trace_decimate / run.trace_rotate_*: `turret run --no-trace / --decimate N`, segments.
    let trace = match config.run.trace {
        true => Some(
            TraceWriter::create(&trace_path, turret_rt::trace_out::trace_options(&config.run))
                .with_context(|| format!("cannot create {}", trace_path.display()))?,
        ),
        false => None,
    };
    let hlogs = HlogStorage::create(out, &writer::METRICS).context("cannot create the interval logs")?;
    let inputs_path = out.join("inputs.bin");
    let inputs = std::fs::File::create(&inputs_path)
        .map(std::io::BufWriter::new)
        .and_then(|f| InputsWriter::new(f, config.rt.period_ns, if lockstep { "lockstep" } else { "run" }))
        .and_then(|mut w| w.config(&config.to_toml_string()).map(|()| w))
        .with_context(|| format!("cannot create {}", inputs_path.display()))?;
    // The schedule's change sets, prepared (and their event texts built) before the loop.
    let schedule = scheduled_blocks(&config).map_err(|e| fail(2, format!("refused configuration: {e}")))?;
    let schedule_text: Vec<String> =
        scheduled_change_sets(&config).iter().map(|(_, set)| change_set_line(set)).collect();
    let (mut producer, consumer) = RingBuffer::<Record>::new(RING_RECORDS);
    let base_time = SystemTime::now();
    let base_mono = monotonic_now_ns();
    let writer = writer::spawn(trace, hlogs, consumer, base_time, base_mono, inputs, schedule_text)
        .context("cannot start the writer thread")?;

    let rt_settings = if lockstep {
        // No clocks in lock-step; a short timer slack keeps the polling hand-over quick.
        let _ = nix::sys::prctl::set_timerslack(1);
        turret_rt::setup::none()
    } else {
        let guard = apply(&RtRequest {
            cpu: config.rt.controller_cpu,
            priority: config.rt.controller_priority,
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
        // Keep the guard (and /dev/cpu_dma_latency) for the whole run.
        std::mem::forget(guard);
        s
    };

    // Ports after the RT set-up, so --require-rt refuses before touching shared memory.
    // Ports. A crashed earlier instance or peer leaves resources: clean them before claiming the service.
    let prefix = &config.rt.service_prefix;
    let node = ipc_types::create_node_in(NAME, &config.rt.ipc_root_dir).map_err(|e| fail(1, e.to_string()))?;
    let (cleaned, failed) = ipc_types::cleanup_dead_nodes(&node);
    if cleaned > 0 {
        eprintln!("{NAME}: cleaned the stale resources of {cleaned} dead iceoryx2 node(s)");
    }
    if failed > 0 {
        eprintln!("{NAME}: could not clean the resources of {failed} dead iceoryx2 node(s)");
    }
    let cmd_name = ipc_types::command_service_name(prefix);
    let state_name = ipc_types::state_service_name(prefix);
    let cmd_service = ipc_types::open_service::<CommandSample>(&node, &cmd_name, config.rt.period_ns)
        .map_err(|e| fail(e.exit_code(), e.to_string()))?;
    let publisher = ipc_types::create_publisher(&cmd_service, &cmd_name).map_err(|e| fail(1, e.to_string()))?;
    let state_service = ipc_types::open_service::<StateSample>(&node, &state_name, config.rt.period_ns)
        .map(std::sync::Arc::new)
        .map_err(|e| fail(e.exit_code(), e.to_string()))?;
    let subscriber = ipc_types::create_subscriber(&state_service, &state_name).map_err(|e| fail(1, e.to_string()))?;

    let mut cycle =
        Cycle::new(law, config.controller.watchdog_periods).with_schedule(schedule, config.controller.on_peer_loss);
    // The plant's death, seen from its process (a pidfd of the state publisher's), off the RT thread.
    let mut peer_watch = None;
    if !lockstep {
        let dir = ipc_types::peer::ServicePublisher::new(state_service.clone(), &node);
        let w = turret_rt::peer::PeerWatch::spawn("controller-peer", dir).context("cannot start the peer watcher")?;
        cycle = cycle.with_peer(w.flag());
        peer_watch = Some(w);
    }

    // Wait for the first state (before the run's first cycle), off the hot path.
    let t_connect = Instant::now();
    let timeout = Duration::from_secs_f64(args.connect_timeout_s);
    let mut first: Option<StateSample> = None;
    while first.is_none() {
        if signal::stop_requested() {
            break;
        }
        if t_connect.elapsed() > timeout {
            drop(producer);
            let _ = writer.join();
            return Err(fail(
                1,
                format!(
                    "no state on service `{state_name}` within {} s: is plant-emu running with the same service prefix?",
                    args.connect_timeout_s
                ),
            ));
        }
        first = cycle::poll_newest(&subscriber).newest;
        if first.is_none() {
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    let cycles = config.run.cycles(config.rt.period_ns);
    let mut exit = "completed".to_string();
    let mut code = 0u8;
    let mut completed = false;

    // The loop allocates from the locked TLSF pool (iceoryx2's per-loan Rc), nothing else.
    let pool_warning = turret_rt::pool::install_default();
    if let Some(w) = &pool_warning {
        eprintln!("{NAME}: {w}");
    }
    let rt_alloc = turret_rt::pool::RtScope::enter();
    if !signal::stop_requested() {
        if lockstep {
            let mut pending = first;
            let wait_limit = timeout;
            'run: while cycle.counters.cycles < cycles {
                // The next state is the one after the last answered (a republished state is not new).
                let mut waited = Instant::now();
                let s = loop {
                    if signal::stop_requested() {
                        break 'run;
                    }
                    if let Some(s) = pending.take().or_else(|| cycle::poll_newest(&subscriber).newest)
                        && cycle.last_seq().is_none_or(|l| s.seq > l)
                    {
                        break s;
                    }
                    if waited.elapsed() > wait_limit {
                        exit = "peer lost".to_string();
                        code = 1;
                        eprintln!(
                            "{NAME}: lock-step: no new state on `{state_name}` for {} s; plant-emu stopped answering",
                            wait_limit.as_secs_f64()
                        );
                        break 'run;
                    }
                    std::thread::sleep(Duration::from_micros(20));
                    if waited.elapsed() > Duration::from_secs(3600) {
                        waited = Instant::now();
                    }
                };
                cycle.run(&publisher, &mut producer, None, ipc_types::Drained::of(Some(s)));
            }
            completed = cycle.counters.cycles >= cycles;
        } else {
            let period = config.rt.period_ns;
            let phase = config.rt.phase_ns;
            let mut ticker = Ticker::starting_after(monotonic_now_ns(), period, phase);
            let mut pending = first;
            while cycle.counters.cycles < cycles {
                let Some(rel) = ticker.wait(signal::stop_requested) else { break };
                let clock = Clocked {
                    t_k_ns: rel.release_ns - phase,
                    period_ns: period,
                    release_ns: rel.release_ns,
                    wake_ns: rel.wake_ns,
                    skipped: rel.skipped,
                    sleep_error: rel.sleep_error,
                };
                // The state seen while connecting counts for the first cycle if nothing newer came.
                let mut input = cycle::poll_newest(&subscriber);
                input.newest = input.newest.or(pending.take());
                let outcome = cycle.run(&publisher, &mut producer, Some(clock), input);
                if outcome == Outcome::PeerLost && cycle.on_peer_loss() == PeerLossPolicy::Exit {
                    exit = "peer lost".to_string();
                    code = 3;
                    break;
                }
            }
            completed = cycle.counters.cycles >= cycles;
        }
    }
    drop(rt_alloc);
    if let Some(sig) = signal::stop_signal() {
        exit = format!("signal {}", signal::signal_name(sig));
        code = 0;
        completed = false;
    }
    // Tell the plant the run is over (END_OF_RUN) or, on any other stop, leave it the safe command.
    let final_cmd = cycle.final_command(completed);
    if cycle::publish(&publisher, final_cmd).is_none() {
        eprintln!("{NAME}: could not publish the final command on `{cmd_name}`");
    }

    drop(producer);
    let written = writer.join().map_err(|_| fail(1, "the writer thread panicked"))?;
    // A failed output does not end the run (issue 11): the status names it and its rows count as lost.
    let mut c = cycle.counters;
    c.lost_records += written.unwritten;
    let mut faults = written.changes;
    faults.extend(written.faults);
    for e in &written.errors {
        eprintln!("{NAME}: writing an output failed, the run went on without it: {e}");
        let lost = if e.starts_with("trace.csv") {
            format!("; {} trace row(s) not written, counted in lost_records", written.unwritten)
        } else {
            String::new()
        };
        faults.push(turret_telemetry::FaultEvent {
            t_s: 0.0,
            cycle: c.cycles,
            kind: "write_error".into(),
            detail: format!("{e}{lost}"),
        });
    }
    if let Some(sig) = signal::stop_signal() {
        faults.push(turret_telemetry::FaultEvent {
            t_s: c.cycles as f64 * config.rt.period_s(),
            cycle: c.cycles,
            kind: "signal".into(),
            detail: format!("stopped by {}", signal::signal_name(sig)),
        });
    }
    for (kind, detail) in turret_rt::process_faults().into_iter().chain(pool_warning.map(|w| ("rt_setting", w))) {
        faults.push(turret_telemetry::FaultEvent { t_s: 0.0, cycle: c.cycles, kind: kind.into(), detail });
    }
    for f in &rt_settings.failures {
        faults.push(turret_telemetry::FaultEvent { t_s: 0.0, cycle: 0, kind: "rt_setting".into(), detail: f.clone() });
    }
    if let Some(detail) = peer_watch.as_mut().and_then(|w| {
        w.stop();
        w.fault()
    }) {
        faults.push(turret_telemetry::FaultEvent { t_s: 0.0, cycle: c.cycles, kind: "peer_watch".into(), detail });
    }
    let status = ProcessStatus {
        process: NAME.into(),
        mode: if lockstep { "lockstep" } else { "run" }.into(),
        rt: rt_settings,
        cycles: c.cycles,
        counters: [
            ("deadline_misses", c.deadline_misses),
            ("stale_inputs", c.stale_inputs),
            ("lost_records", c.lost_records),
            ("rejected_states", c.rejected_states),
            ("safe_commands", c.safe_commands),
            ("alpha_clamps", c.alpha_clamps),
            ("overrun_skips", c.overrun_skips),
            ("peer_losses", c.peer_losses),
            ("peer_deaths", c.peer_deaths),
            ("longest_silence_periods", u64::from(cycle.longest_silence())),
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
        exit: exit.clone(),
    };
    write_status(out, &status).with_context(|| format!("cannot write the status file in {}", out.display()))?;
    if written.rows != c.cycles.saturating_sub(cycle.counters.lost_records) {
        eprintln!("{NAME}: trace has {} rows for {} cycles ({} lost records)", written.rows, c.cycles, c.lost_records);
    }
    if code == 3 {
        eprintln!("{NAME}: plant lost (no fresh state for {} periods); exiting", config.controller.watchdog_periods);
    }
    drop(peer_watch);
    drop(subscriber);
    drop(publisher);
    drop(state_service);
    drop(cmd_service);
    drop(node);
    Ok(code)
}
