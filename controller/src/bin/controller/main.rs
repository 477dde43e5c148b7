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
use turret_rt::RtProcess;
use turret_rt::cli::{CommonArgs, Fail, LawParser, check_cpu, effective_config, fail, refused, run_main};
use turret_rt::peer::PeerWatch;
use turret_rt::process::{Identity, Ports, RunEnd, Shell};
use turret_rt::program::{Ending, Place};
use turret_rt::signal;
use turret_rt::writer::Written;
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
    run_main::<Args>(NAME, |args| turret_rt::run(Controller::new(args)?))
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

/// The controller on the shell: its options and configuration, then what it adds to each step of
/// `turret_rt::run`.
struct Controller {
    args: Args,
    config: Config,
    /// The law, until the cycle takes it.
    law: Option<SampledController>,
    /// The schedule and the `turret set` server, from the outputs to the connection.
    schedule: Option<Schedule>,
    policy: Option<authz::Policy>,
    live_texts: live::LiveTexts,
    live_pending: Option<live::Pending>,
    live_server: Option<live::LiveServer>,
    live_counters: live::LiveCounters,
    /// From the connection on.
    cycle: Option<Cycle>,
    first: Option<StateSample>,
    /// For the messages after the status file.
    rows: u64,
    cycles: u64,
    lost_records: u64,
    lost_ring_full: u64,
    code: u8,
    diverged: bool,
}

impl Controller {
    fn new(args: Args) -> Result<Controller, Fail> {
        let config = config_of(&args)?;
        let law = SampledController::new(&config).map_err(refused)?;
        Ok(Controller {
            args,
            config,
            law: Some(law),
            schedule: None,
            policy: None,
            live_texts: live::LiveTexts::default(),
            live_pending: None,
            live_server: None,
            live_counters: live::LiveCounters::default(),
            cycle: None,
            first: None,
            rows: 0,
            cycles: 0,
            lost_records: 0,
            lost_ring_full: 0,
            code: 0,
            diverged: false,
        })
    }

    fn cycle(&mut self) -> &mut Cycle {
        self.cycle.as_mut().expect("connected")
    }
}

impl RtProcess for Controller {
    type Record = Record;
    type Sink = writer::ControllerSink;
    type Pub = CommandSample;
    type Sub = StateSample;
    type LoopEnd = LoopEnd;

    fn place(&self) -> Place<'_> {
        let prefix = &self.config.rt.service_prefix;
        Place {
            id: ID,
            lockstep: self.args.common.lockstep,
            out: &self.args.common.out,
            cpu: self.config.rt.controller_cpu,
            priority: self.config.rt.controller_priority,
            rt: &self.config.rt,
            pub_name: ipc_types::command_service_name(prefix),
            sub_name: ipc_types::state_service_name(prefix),
            role: turret_rt::life::Role::Controller,
            writer_thread: "controller-writer",
            peer_thread: "controller-peer",
        }
    }

    fn outputs(&mut self) -> Result<(writer::ControllerSink, HlogStorage), Fail> {
        let (config, out, lockstep) = (&self.config, &self.args.common.out, self.args.common.lockstep);
        let trace_path = out.join("trace.csv");
        // run.trace / run.trace_decimate / run.trace_rotate_*: `turret run --no-trace / --decimate N`, segments.
        let trace = match config.run.trace {
            true => Some(
                TraceWriter::create(&trace_path, turret_rt::trace_out::trace_options(&config.run))
                    .with_context(|| format!("cannot create {}", trace_path.display()))?,
            ),
            false => None,
        };
        let hlogs =
            HlogStorage::create_rotated(out, &writer::METRICS, turret_rt::trace_out::hlog_rotation(&config.run))
                .context("cannot create the interval logs")?;
        let inputs_path = out.join("inputs.bin");
        let source = if lockstep { "lockstep" } else { "run" };
        let rotation = turret_rt::trace_out::trace_options(&config.run);
        let inputs = InputsFile::create(&inputs_path, config.rt.period_ns, source, &config.to_toml_string(), rotation)
            .with_context(|| format!("cannot create {}", inputs_path.display()))?;
        // The schedule's change sets, prepared (and their event texts built) before the loop.
        self.schedule = Some(Schedule::of(config).map_err(refused)?);
        let schedule_text: Vec<String> =
            scheduled_change_sets(config).iter().map(|(_, set)| change_set_line(set)).collect();
        // Who may change the run (`turret set`): resolved before anything runs, so a missing group is refused.
        self.policy = Some(authz::Policy::of_this_process(&config.rt.operator_group).map_err(refused)?);
        let changes = writer::ChangeTexts {
            schedule: schedule_text,
            live: self.live_texts.clone(),
            period_s: config.rt.period_s(),
        };
        Ok((writer::ControllerSink::new(trace, inputs, changes), hlogs))
    }

    fn spawn_helpers(&mut self) -> Result<(), Fail> {
        // `turret set`'s server, SCHED_OTHER like the writer; it opens its service after the RT set-up.
        let policy = self.policy.take().expect("outputs first");
        self.live_pending = Some(live::spawn(&self.config, self.live_texts.clone(), policy).map_err(|e| fail(1, e))?);
        Ok(())
    }

    fn connect(&mut self, ports: &Ports<CommandSample, StateSample>, peer: Option<&PeerWatch>) -> Result<(), Fail> {
        let pending = self.live_pending.take().expect("helpers first");
        let (live_server, live_link) = pending.start().map_err(|e| fail(1, e))?;
        self.live_server = Some(live_server);
        let law = self.law.take().expect("one connection");
        let schedule = self.schedule.take().expect("outputs first");
        let mut cycle = Cycle::new(law, self.config.controller.watchdog_periods)
            .with_schedule(schedule, self.config.controller.on_peer_loss)
            .with_live(live_link);
        // The plant's death seen from its process, off the RT thread.
        if let Some(w) = peer {
            cycle = cycle.with_peer(w.flag());
        }
        self.cycle = Some(cycle);
        // Wait for the first state (before the run's first cycle), off the hot path.
        let timeout = Duration::from_secs_f64(self.args.connect_timeout_s);
        match wait_for_first_state(&ports.subscriber, timeout) {
            Ok(first) => {
                self.first = first;
                Ok(())
            }
            Err(()) => Err(fail(
                1,
                format!(
                    "no state on service `{}` within {} s: is plant-emu running with the same service prefix?",
                    ports.sub_name, self.args.connect_timeout_s
                ),
            )),
        }
    }

    fn run_loop(
        &mut self,
        ports: &Ports<CommandSample, StateSample>,
        producer: &mut turret_rt::ring::Producer<Record>,
    ) -> LoopEnd {
        let ports_in =
            PortsIn { publisher: &ports.publisher, subscriber: &ports.subscriber, state_name: &ports.sub_name };
        let timeout = Duration::from_secs_f64(self.args.connect_timeout_s);
        let (first, lockstep) = (self.first.take(), self.args.common.lockstep);
        let Some(cycle) = self.cycle.as_mut() else { return LoopEnd::stopped() };
        if signal::stop_requested() {
            LoopEnd::stopped()
        } else if lockstep {
            run_lockstep(cycle, &ports_in, producer, &self.config, first, timeout)
        } else {
            run_clocked(cycle, &ports_in, producer, &self.config, first)
        }
    }

    fn after_loop(&mut self, ports: &Ports<CommandSample, StateSample>, end: &mut LoopEnd) {
        // A change set still waiting is answered as not applied.
        if let Some(s) = self.live_server.take() {
            self.live_counters = s.stop();
        }
        if let Some(sig_exit) = turret_rt::process::signal_exit()
            && !end.diverged
        {
            end.exit = sig_exit;
            end.code = 0;
            end.completed = false;
        }
        // Tell the plant the run is over (END_OF_RUN: all cycles run, or its divergence answered) or, on any
        // other stop, leave it the safe command.
        let final_cmd = self.cycle().final_command(end.completed || end.diverged);
        if cycle::publish(&ports.publisher, final_cmd).is_none() {
            eprintln!("{NAME}: could not publish the final command on `{}`", ports.pub_name);
        }
    }

    fn ending(&mut self, shell: &Shell, end: LoopEnd, written: Written<writer::WriterOutput>) -> Ending {
        let cycle = self.cycle.as_ref().expect("connected");
        // A failed output does not end the run (a full disk must not stop the controller): the status names it
        // and its rows count as lost.
        let mut c = cycle.core.counters;
        c.lost_records += written.out.unwritten;
        let mut faults = written.out.changes;
        faults.extend(written.faults);
        let unwritten = written.out.unwritten;
        faults.extend(shell.write_error_faults(&written.errors, c.cycles, |e| {
            let lost = if e.starts_with("trace.csv") {
                format!("; {unwritten} trace row(s) not written, counted in lost_write_failed (and lost_records)")
            } else {
                String::new()
            };
            format!("{e}{lost}")
        }));
        let run_end = RunEnd {
            cycles: c.cycles,
            t_s: c.cycles as f64 * self.config.rt.period_s(),
            process_faults_t_s: 0.0,
            exit: end.exit.clone(),
        };
        let counters = status_counters(cycle, &c, unwritten, &self.live_counters).to_vec();
        (self.rows, self.cycles, self.lost_records) = (written.out.rows, c.cycles, c.lost_records);
        self.lost_ring_full = cycle.core.counters.lost_records;
        (self.code, self.diverged) = (end.code, end.diverged);
        Ending { end: run_end, faults, counters, code: end.code }
    }

    fn after_status(&self) {
        if self.rows != self.cycles.saturating_sub(self.lost_ring_full) {
            eprintln!(
                "{NAME}: trace has {} rows for {} cycles ({} lost records)",
                self.rows, self.cycles, self.lost_records
            );
        }
        if self.code == 3 {
            eprintln!(
                "{NAME}: plant lost (no fresh state for {} periods); exiting",
                self.config.controller.watchdog_periods
            );
        }
        if self.diverged {
            eprintln!(
                "{NAME}: the plant diverged (its last finite state flagged DIVERGED at cycle {}); safe command \
                 published, END_OF_RUN sent; exiting with code {}",
                self.cycles.saturating_sub(1),
                turret_telemetry::DIVERGED_EXIT_CODE
            );
        }
    }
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
