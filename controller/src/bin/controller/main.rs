//! `controller`: the 1 kHz real-time control process (docs/design.md section 4).
//!
//! Set-up (config, ports, writer thread, RT settings) may allocate and print; the loop does neither.

#[cfg(test)]
mod alloc_test;
mod authz;
mod cycle;
#[cfg(test)]
mod fuzz_test;
mod live;
mod writer;

use anyhow::Context;
use clap::Parser;
use cycle::{Cycle, CycleTiming, Outcome, Record};
use ipc_types::{CommandSample, StateSample};
use std::process::ExitCode;
use std::time::{Duration, Instant};
use turret_config::live::{Schedule, change_set_line, scheduled_change_sets};
use turret_config::{Config, PeerLossPolicy};
use turret_law::SampledController;
use turret_rt::cli::{CommonArgs, Fail, LawParser, check_cpu, effective_config, fail, refused, run_main};
use turret_rt::process::{Identity, Ports, RunEnd, Shell};
use turret_rt::signal;
use turret_rt::{hlog::HlogStorage, monotonic_now_ns};
use turret_telemetry::inputs::InputsFile;
use turret_telemetry::{Counter, TraceWriter};

const NAME: &str = "controller";
const ID: Identity = Identity { name: NAME, process: "controller", node: "controller" };

/// The real-time controller: polls the newest plant state at t_k + phase, runs the sampled ARC (or LQR),
/// publishes the command over iceoryx2 and times every cycle into HdrHistograms. Start plant-emu first.
/// Exit codes: 0 ok, 1 failure, 2 usage or refused configuration, 3 stopped by peer loss
/// (controller.on_peer_loss = "exit"), 4 ended on the plant's divergence (a state flagged DIVERGED: the safe
/// command published, END_OF_RUN sent).
#[derive(Debug, Parser)]
#[command(name = "controller", version)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// Control law (overrides controller.law).
    #[arg(long, value_parser = LawParser)]
    law: Option<turret_config::Law>,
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
    let mut config = effective_config(&args.common).map_err(refused)?;
    if let Some(law) = args.law {
        config.controller.law = law;
    }
    config.validate().map_err(refused)?;
    check_cpu("rt.controller_cpu", config.rt.controller_cpu).map_err(refused)?;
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
    let law = SampledController::new(&config).map_err(refused)?;
    let out = &args.common.out;
    let mut shell = Shell::prepare(ID, out, lockstep)?;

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
    let hlogs = HlogStorage::create_rotated(out, &writer::METRICS, turret_rt::trace_out::hlog_rotation(&config.run))
        .context("cannot create the interval logs")?;
    let inputs_path = out.join("inputs.bin");
    let source = if lockstep { "lockstep" } else { "run" };
    let rotation = turret_rt::trace_out::trace_options(&config.run);
    let inputs = InputsFile::create(&inputs_path, config.rt.period_ns, source, &config.to_toml_string(), rotation)
        .with_context(|| format!("cannot create {}", inputs_path.display()))?;
    // The schedule's change sets, prepared (and their event texts built) before the loop.
    let schedule = Schedule::of(&config).map_err(refused)?;
    let schedule_text: Vec<String> =
        scheduled_change_sets(&config).iter().map(|(_, set)| change_set_line(set)).collect();
    // Who may change the run (`turret set`): resolved before anything runs, so a missing group is refused.
    let policy = authz::Policy::of_this_process(&config.rt.operator_group).map_err(refused)?;
    let live_texts = live::LiveTexts::default();
    let changes =
        writer::ChangeTexts { schedule: schedule_text, live: live_texts.clone(), period_s: config.rt.period_s() };
    let sink = writer::ControllerSink::new(trace, inputs, changes);
    let mut writer = turret_rt::writer::spawn::<Record, _>("controller-writer", sink, hlogs)
        .context("cannot start the writer thread")?;
    // `turret set`'s server, SCHED_OTHER like the writer; it opens its service after the RT set-up.
    let live_pending = live::spawn(&config, live_texts, policy).map_err(|e| fail(1, e))?;

    if let Err(refusal) = shell.enter_rt(config.rt.controller_cpu, config.rt.controller_priority, &config.rt) {
        drop(live_pending);
        return Err(writer.stop_with(refusal));
    }

    // Ports after the RT set-up, so --require-rt refuses before touching shared memory.
    let prefix = &config.rt.service_prefix;
    let ports = Ports::<CommandSample, StateSample>::open(
        &ID,
        &config.rt,
        ipc_types::command_service_name(prefix),
        ipc_types::state_service_name(prefix),
    )?;
    let (publisher, subscriber, state_name) = (&ports.publisher, &ports.subscriber, &ports.sub_name);

    let (live_server, live_link) = live_pending.start().map_err(|e| fail(1, e))?;
    let mut cycle = Cycle::new(law, config.controller.watchdog_periods)
        .with_schedule(schedule, config.controller.on_peer_loss)
        .with_live(live_link);
    // Our life lock for the plant to watch; the plant's death seen from its process (its life lock, else a pidfd
    // of the state publisher's), off the RT thread.
    let mut peer_watch = shell.watch_peer(&ports, "controller-peer", turret_rt::life::Role::Controller, &config.rt)?;
    if let Some(w) = &peer_watch {
        cycle = cycle.with_peer(w.flag());
    }

    // Wait for the first state (before the run's first cycle), off the hot path.
    let timeout = Duration::from_secs_f64(args.connect_timeout_s);
    let first = match wait_for_first_state(subscriber, timeout) {
        Ok(first) => first,
        Err(()) => {
            return Err(writer.stop_with(fail(
                1,
                format!(
                    "no state on service `{state_name}` within {} s: is plant-emu running with the same service prefix?",
                    args.connect_timeout_s
                ),
            )));
        }
    };

    let producer = &mut writer.producer;
    // The loop allocates from the locked TLSF pool (iceoryx2's per-loan Rc), nothing else.
    let rt_alloc = shell.enter_pool();
    let ports_in = PortsIn { publisher, subscriber, state_name };
    let end = if signal::stop_requested() {
        LoopEnd::stopped()
    } else if lockstep {
        run_lockstep(&mut cycle, &ports_in, producer, &config, first, timeout)
    } else {
        run_clocked(&mut cycle, &ports_in, producer, &config, first)
    };
    let LoopEnd { mut exit, mut code, mut completed, diverged } = end;
    drop(rt_alloc);
    // A change set still waiting is answered as not applied.
    let live_counters = live_server.stop();
    if let Some(sig_exit) = turret_rt::process::signal_exit()
        && !diverged
    {
        exit = sig_exit;
        code = 0;
        completed = false;
    }
    // Tell the plant the run is over (END_OF_RUN: all cycles run, or its divergence answered) or, on any other
    // stop, leave it the safe command.
    let final_cmd = cycle.final_command(completed || diverged);
    if cycle::publish(publisher, final_cmd).is_none() {
        eprintln!("{NAME}: could not publish the final command on `{}`", ports.pub_name);
    }

    let written = writer.finish()?;
    // A failed output does not end the run (a full disk must not stop the controller): the status names it
    // and its rows count as lost.
    let mut c = cycle.core.counters;
    c.lost_records += written.out.unwritten;
    let mut faults = written.out.changes;
    faults.extend(written.faults);
    faults.extend(shell.write_error_faults(&written.errors, c.cycles, |e| {
        let lost = if e.starts_with("trace.csv") {
            format!(
                "; {} trace row(s) not written, counted in lost_write_failed (and lost_records)",
                written.out.unwritten
            )
        } else {
            String::new()
        };
        format!("{e}{lost}")
    }));
    let end = RunEnd {
        cycles: c.cycles,
        t_s: c.cycles as f64 * config.rt.period_s(),
        process_faults_t_s: 0.0,
        exit: exit.clone(),
    };
    let counters = status_counters(&cycle, &c, written.out.unwritten, &live_counters);
    shell.write_status(end, faults, counters, written.fault_counters, peer_watch.as_mut())?;
    if written.out.rows != c.cycles.saturating_sub(cycle.core.counters.lost_records) {
        eprintln!(
            "{NAME}: trace has {} rows for {} cycles ({} lost records)",
            written.out.rows, c.cycles, c.lost_records
        );
    }
    if code == 3 {
        eprintln!("{NAME}: plant lost (no fresh state for {} periods); exiting", config.controller.watchdog_periods);
    }
    if diverged {
        eprintln!(
            "{NAME}: the plant diverged (its last finite state flagged DIVERGED at cycle {}); safe command published, \
             END_OF_RUN sent; exiting with code {}",
            c.cycles.saturating_sub(1),
            turret_telemetry::DIVERGED_EXIT_CODE
        );
    }
    drop(peer_watch);
    drop(ports);
    shell.release_life();
    Ok(code)
}

/// The ports the loop uses, and the state service's name for its messages.
struct PortsIn<'a> {
    publisher: &'a iceoryx2::port::publisher::Publisher<ipc_types::Svc, CommandSample, ()>,
    subscriber: &'a iceoryx2::port::subscriber::Subscriber<ipc_types::Svc, StateSample, ()>,
    state_name: &'a str,
}

/// How the loop ended: the exit reason and code, whether every cycle ran, and whether it ended on the plant's
/// divergence (a clean end in the safe state, END_OF_RUN told to the plant).
struct LoopEnd {
    exit: String,
    code: u8,
    completed: bool,
    diverged: bool,
}

impl LoopEnd {
    fn stopped() -> LoopEnd {
        LoopEnd { exit: "completed".to_string(), code: 0, completed: false, diverged: false }
    }

    fn of(cycle: &Cycle, cycles: u64, exit: String, code: u8, diverged: bool) -> LoopEnd {
        let completed = !diverged && cycle.core.counters.cycles >= cycles;
        LoopEnd { exit, code, completed, diverged }
    }

    fn diverged(cycle: &Cycle, cycles: u64) -> LoopEnd {
        let exit = turret_telemetry::ExitReason::PlantDiverged.to_string();
        LoopEnd::of(cycle, cycles, exit, turret_telemetry::DIVERGED_EXIT_CODE, true)
    }
}

/// Lock-step: one cycle per new state, no clock; `[scenario.timing]` drawn as plant-emu and `turret sim` draw it.
fn run_lockstep(
    cycle: &mut Cycle,
    ports: &PortsIn<'_>,
    producer: &mut turret_rt::ring::Producer<Record>,
    config: &Config,
    first: Option<StateSample>,
    wait_limit: Duration,
) -> LoopEnd {
    let (publisher, subscriber) = (ports.publisher, ports.subscriber);
    let cycles = config.run.cycles(config.rt.period_ns);
    let mut pending = first;
    // [scenario.timing]: the same seeded draws as plant-emu's and `turret sim`'s, one per cycle.
    let mut faults = turret_config::TimingFaults::new(&config.scenario.timing);
    while cycle.core.counters.cycles < cycles {
        let fault = faults.next_cycle();
        if fault.drop_state || fault.stall {
            // The plant does not wait for this cycle's command, and the cycle uses no state.
            cycle.run_with_faults(publisher, producer, None, fault, ipc_types::Drained::of(None));
            continue;
        }
        // The next state is the one of this cycle (seq = cycle in lock-step): after the last answered (a
        // republished state is not new) and not one a dropped cycle left behind.
        let k = cycle.core.counters.cycles;
        let mut waited = Instant::now();
        let s = loop {
            if signal::stop_requested() {
                return LoopEnd::of(cycle, cycles, "completed".to_string(), 0, false);
            }
            // A diverged plant's last state is taken whatever its seq (it may follow drawn drops).
            if let Some(s) = pending.take().or_else(|| cycle::poll_newest(subscriber).newest)
                && cycle.last_seq().is_none_or(|l| s.seq > l)
                && (s.seq >= k || s.flags & ipc_types::state_flags::DIVERGED != 0)
            {
                break s;
            }
            if waited.elapsed() > wait_limit {
                eprintln!(
                    "{NAME}: lock-step: no new state on `{}` for {} s; plant-emu stopped answering",
                    ports.state_name,
                    wait_limit.as_secs_f64()
                );
                return LoopEnd::of(cycle, cycles, "peer lost".to_string(), 1, false);
            }
            std::thread::sleep(Duration::from_micros(20));
            if waited.elapsed() > Duration::from_secs(3600) {
                waited = Instant::now();
            }
        };
        let outcome = cycle.run_with_faults(publisher, producer, None, fault, ipc_types::Drained::of(Some(s)));
        if outcome == Outcome::PlantDiverged {
            return LoopEnd::diverged(cycle, cycles);
        }
    }
    LoopEnd::of(cycle, cycles, "completed".to_string(), 0, false)
}

/// The clocked loop on the grid, in the configured `rt.timing` (docs/design.md section 4).
fn run_clocked(
    cycle: &mut Cycle,
    ports: &PortsIn<'_>,
    producer: &mut turret_rt::ring::Producer<Record>,
    config: &Config,
    first: Option<StateSample>,
) -> LoopEnd {
    let (publisher, subscriber) = (ports.publisher, ports.subscriber);
    let cycles = config.run.cycles(config.rt.period_ns);
    let timing = CycleTiming::of(&config.rt);
    let mut ticker = timing.ticker(monotonic_now_ns());
    // Next-period: the state seen while connecting counts for the first cycle if nothing newer came.
    // Same-period: it is older than the first cycle's state, which the cycle waits for.
    let mut pending = first.filter(|_| !timing.same_period);
    // Same-period: while the plant is lost, one poll a cycle instead of a wait to the deadline (60 % of the
    // core spent on a plant that is not there); the first state of its return ends the loss.
    let mut lost = false;
    while cycle.core.counters.cycles < cycles {
        let Some(rel) = ticker.wait(signal::stop_requested) else { break };
        let clock = timing.clock(&rel);
        let mut input = if timing.same_period && !lost {
            cycle::poll_until_new(subscriber, clock.grid_tick(), clock.deadline_ns)
        } else {
            cycle::poll_newest(subscriber)
        };
        input.newest = input.newest.or(pending.take());
        let outcome = cycle.run(publisher, producer, Some(clock), input);
        lost = outcome == Outcome::PeerLost;
        if outcome == Outcome::PeerLost && cycle.on_peer_loss() == PeerLossPolicy::Exit {
            return LoopEnd::of(cycle, cycles, "peer lost".to_string(), 3, false);
        }
        if outcome == Outcome::PlantDiverged {
            return LoopEnd::diverged(cycle, cycles);
        }
    }
    LoopEnd::of(cycle, cycles, "completed".to_string(), 0, false)
}

/// The first state, polled every millisecond until it comes (Ok(None) on a stop request), Err(()) after
/// `timeout`.
fn wait_for_first_state(
    subscriber: &iceoryx2::port::subscriber::Subscriber<ipc_types::Svc, StateSample, ()>,
    timeout: Duration,
) -> Result<Option<StateSample>, ()> {
    let t_connect = Instant::now();
    loop {
        if signal::stop_requested() {
            return Ok(None);
        }
        if t_connect.elapsed() > timeout {
            return Err(());
        }
        if let Some(s) = cycle::poll_newest(subscriber).newest {
            return Ok(Some(s));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// The controller's status counters, in the order controller-status.json lists them.
fn status_counters(
    cycle: &Cycle,
    c: &turret_cycle::Counters,
    unwritten: u64,
    live: &live::LiveCounters,
) -> [(Counter, u64); 19] {
    [
        (Counter::DeadlineMisses, c.deadline_misses),
        (Counter::StaleInputs, c.stale_inputs),
        (Counter::LostRecords, c.lost_records),
        (Counter::LostRingFull, cycle.core.counters.lost_records),
        (Counter::LostWriteFailed, unwritten),
        (Counter::RejectedStates, c.rejected_states),
        (Counter::SafeCommands, c.safe_commands),
        (Counter::AlphaClamps, c.alpha_clamps),
        (Counter::OverrunSkips, c.overrun_skips),
        (Counter::PeerLosses, c.peer_losses),
        (Counter::PeerDeaths, c.peer_deaths),
        (Counter::LongestSilencePeriods, u64::from(cycle.longest_silence())),
        (Counter::PublishFailures, c.publish_failures),
        (Counter::ReceiveErrors, c.receive_errors),
        (Counter::ClockFaults, c.clock_faults),
        (Counter::PlantDivergences, c.plant_divergences),
        (Counter::LiveChangesApplied, live.applied),
        (Counter::LiveChangesRefused, live.refused),
        (Counter::LiveReceiveErrors, live.receive_errors),
    ]
}
