//! `plant-emu`: the real-time plant emulator (docs/design.md section 4).
//!
//! At every tick t_k it integrates [t_{k-1}, t_k] with the command it holds (RK4), samples, publishes
//! state k, then takes the newest command: on time if it answers state k-1 and was published by t_k, and
//! then applied on [t_k, t_{k+1}); otherwise the previous command is held and a deadline miss is counted.
//! The model clock stays frozen at t = 0 until the first command arrives.

#[cfg(test)]
mod fuzz_test;
mod plant_loop;
#[cfg(test)]
mod safe_stop_test;

use anyhow::Context;
use clap::Parser;
use ipc_types::{CommandSample, StateSample};
use plant_loop::{Counters, PlantEvent, PlantLoop, PlantRecord};
use std::process::ExitCode;
use std::time::{Duration, Instant};
use turret_config::Config;
use turret_physics::Plant;
use turret_rt::RtProcess;
use turret_rt::cli::{CommonArgs, Fail, check_cpu, effective_config, fail, refused, run_main};
use turret_rt::hlog::HlogStorage;
use turret_rt::monotonic_now_ns;
use turret_rt::peer::PeerWatch;
use turret_rt::process::{Identity, Ports, RunEnd, Shell};
use turret_rt::program::{Ending, Place};
use turret_rt::signal;
use turret_rt::ticker::Ticker;
use turret_rt::writer::{Errors, Sink, Written};
use turret_telemetry::{Counter, FaultEvent, FaultKind};

const NAME: &str = "plant-emu";
const ID: Identity = Identity { name: NAME, process: "plant", node: "plant_emu" };
/// The plant's histograms, in the order its sink hands their values over.
const METRICS: [&str; 2] = turret_telemetry::metrics::PLANT;

/// The real-time plant emulator: integrates the truth physics one period per tick on the shared 1 kHz grid,
/// publishes the state over iceoryx2 and latches the controller's command at the next tick. Start it before
/// the controller. Stops on the controller's END_OF_RUN, on SIGINT/SIGTERM, or after --max-duration-s.
/// Exit codes: 0 ok, 1 failure, 2 refusal, 4 ended on its divergence (the last finite state published
/// flagged DIVERGED, the safe command held until the controller's END_OF_RUN or plant.watchdog_periods).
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
    run_main::<Args>(NAME, |args| {
        let (config, max_duration_s) = config_of(&args)?;
        turret_rt::run(PlantEmu { args, config, max_duration_s, pl: None })
    })
}

fn config_of(args: &Args) -> Result<(Config, f64), Fail> {
    let config = effective_config(&args.common).map_err(refused)?;
    check_cpu("rt.plant_cpu", config.rt.plant_cpu).map_err(refused)?;
    let max = args.max_duration_s.unwrap_or(config.run.duration_s + 30.0);
    if !(max.is_finite() && max > 0.0) {
        return Err(fail(2, format!("--max-duration-s {max}: must be a positive number of seconds")));
    }
    Ok((config, max))
}

fn fault_of(rec: &PlantRecord) -> Option<FaultEvent> {
    let (kind, detail): (FaultKind, String) = match rec.event {
        PlantEvent::None => return None,
        PlantEvent::PeerLoss => (
            FaultKind::PeerLoss,
            "no fresh command over plant.watchdog_periods on-time ticks; safe command applied".into(),
        ),
        PlantEvent::PeerDeath => (FaultKind::PeerLoss, "the controller's process ended; safe command applied".into()),
        PlantEvent::PeerBack => (FaultKind::PeerBack, "fresh commands again; applying them".into()),
        PlantEvent::NonFiniteCommand => (FaultKind::NonfiniteCommand, "command with NaN/Inf voltage refused".into()),
        PlantEvent::Overrun => (FaultKind::Overrun, "ticks skipped after an overrun".into()),
        PlantEvent::Divergence(q) => (
            FaultKind::Divergence,
            turret_telemetry::summary::plant_divergence_detail(
                q.name(),
                q.meaning(),
                "in the integration after this step (the last finite state); it was published again flagged \
                 DIVERGED with the safe command applied (plant.safe_command), and the plant stopped",
            ),
        ),
        PlantEvent::DivergenceUnanswered => (
            FaultKind::DivergenceUnanswered,
            "no END_OF_RUN from the controller for the DIVERGED state within plant.watchdog_periods (or the \
             controller ended); plant stopped anyway"
                .into(),
        ),
        PlantEvent::ReceiveFailed(e) => (
            FaultKind::ReceiveError,
            format!("receiving commands failed ({e:?}); counted in receive_errors while it lasts"),
        ),
        PlantEvent::SleepFailed(e) => (FaultKind::ClockFault, turret_rt::ticker::sleep_error_message(e)),
    };
    Some(FaultEvent { t_s: rec.t_s, cycle: rec.step, kind: kind.into(), detail })
}

/// The plant writes no output of its own: its records are interval-log values and fault events.
#[derive(Debug)]
struct PlantSink;

impl Sink<PlantRecord> for PlantSink {
    type Values = [Option<u64>; 2];
    type Output = ();

    fn write(&mut self, _: &PlantRecord, _: &mut Errors) {}

    fn hlog(&self, rec: &PlantRecord) -> Option<(u64, [Option<u64>; 2])> {
        (rec.t_ns != 0).then_some((rec.t_ns, [rec.round_trip_ns, Some(rec.wake_latency_ns)]))
    }

    fn fault(&self, rec: &PlantRecord) -> Option<FaultEvent> {
        fault_of(rec)
    }

    fn finish(self, _: &mut Errors) {}
}

/// The plant on the shell: its options and configuration, then what it adds to each step of `turret_rt::run`.
struct PlantEmu {
    args: Args,
    config: Config,
    max_duration_s: f64,
    /// From the connection on.
    pl: Option<PlantLoop>,
}

/// How the plant's loop ended: the exit reason and code.
struct PlantEnd {
    exit: String,
    code: u8,
}

impl RtProcess for PlantEmu {
    type Record = PlantRecord;
    type Sink = PlantSink;
    type Pub = StateSample;
    type Sub = CommandSample;
    type LoopEnd = PlantEnd;

    fn place(&self) -> Place<'_> {
        let prefix = &self.config.rt.service_prefix;
        Place {
            id: ID,
            lockstep: self.args.common.lockstep,
            out: &self.args.common.out,
            cpu: self.config.rt.plant_cpu,
            priority: self.config.rt.plant_priority,
            rt: &self.config.rt,
            pub_name: ipc_types::state_service_name(prefix),
            sub_name: ipc_types::command_service_name(prefix),
            role: turret_rt::life::Role::Plant,
            writer_thread: "plant-writer",
            peer_thread: "plant-peer",
        }
    }

    fn outputs(&mut self) -> Result<(PlantSink, HlogStorage), Fail> {
        let hlogs = HlogStorage::create_rotated(
            &self.args.common.out,
            &METRICS,
            turret_rt::trace_out::hlog_rotation(&self.config.run),
        )
        .context("cannot create the interval logs")?;
        Ok((PlantSink, hlogs))
    }

    fn connect(&mut self, _: &Ports<StateSample, CommandSample>, peer: Option<&PeerWatch>) -> Result<(), Fail> {
        let mut pl = PlantLoop::new(Plant::new(&self.config), &self.config);
        // The controller's death seen from its process, off the RT thread.
        if let Some(w) = peer {
            pl = pl.with_peer(w.flag());
        }
        self.pl = Some(pl);
        Ok(())
    }

    fn run_loop(
        &mut self,
        ports: &Ports<StateSample, CommandSample>,
        producer: &mut turret_rt::ring::Producer<PlantRecord>,
    ) -> PlantEnd {
        let (publisher, subscriber) = (&ports.publisher, &ports.subscriber);
        let started = Instant::now();
        let max = Duration::from_secs_f64(self.max_duration_s);
        let mut end = PlantEnd { exit: "completed".to_string(), code: 0 };
        let Some(pl) = self.pl.as_mut() else { return end };
        if self.args.common.lockstep {
            let mut last_publish = Instant::now();
            pl.publish_lockstep(publisher);
            loop {
                if signal::stop_requested() {
                    break;
                }
                if started.elapsed() > max {
                    end.exit = "max duration".into();
                    break;
                }
                match pl.lockstep_poll(subscriber, producer) {
                    plant_loop::Step::EndOfRun | plant_loop::Step::Diverged => break,
                    plant_loop::Step::Advanced | plant_loop::Step::Diverging => {
                        pl.publish_lockstep(publisher);
                        last_publish = Instant::now();
                    }
                    plant_loop::Step::Waiting => {
                        // Republish now and then so a controller that joined late gets the current state; in the
                        // safe stop each republish without an answer counts against its wait.
                        if last_publish.elapsed() > Duration::from_millis(10) {
                            if pl.divergence().is_some()
                                && pl.lockstep_diverged_republished(producer) == plant_loop::Step::Diverged
                            {
                                break;
                            }
                            pl.publish_lockstep(publisher);
                            last_publish = Instant::now();
                        }
                        std::thread::sleep(Duration::from_micros(20));
                    }
                }
            }
        } else {
            let mut ticker = Ticker::starting_after(monotonic_now_ns(), self.config.rt.period_ns, 0);
            loop {
                if started.elapsed() > max {
                    end.exit = "max duration".into();
                    break;
                }
                let Some(rel) = ticker.wait(signal::stop_requested) else { break };
                if matches!(
                    pl.tick(publisher, subscriber, producer, rel),
                    plant_loop::Step::EndOfRun | plant_loop::Step::Diverged
                ) {
                    break;
                }
            }
        }
        end
    }

    fn after_loop(&mut self, _: &Ports<StateSample, CommandSample>, end: &mut PlantEnd) {
        if let Some(sig_exit) = turret_rt::process::signal_exit() {
            end.exit = sig_exit;
            end.code = 0;
        }
        // A divergence is the run's end whatever ended its wait (the answer, the window, a signal, the limit).
        if let Some(pl) = &self.pl
            && let Some(d) = pl.divergence()
        {
            end.exit = turret_telemetry::ExitReason::PlantDiverged.to_string();
            end.code = turret_telemetry::DIVERGED_EXIT_CODE;
            eprintln!(
                "{NAME}: the integration diverged after step {} (t = {} s): {} ({}) not finite; the last finite \
                 state was published flagged DIVERGED with the safe command applied, {}; exiting with code {}",
                d.step,
                pl.plant().time_s(),
                d.quantity.name(),
                d.quantity.meaning(),
                if d.answered { "the controller answered END_OF_RUN" } else { "the controller did not answer" },
                end.code
            );
        }
    }

    fn ending(&mut self, shell: &Shell, end: PlantEnd, written: Written<()>) -> Ending {
        let pl = self.pl.as_ref().expect("connected");
        let c: Counters = pl.counters;
        let (steps, t_s) = (pl.plant().steps(), pl.plant().time_s());
        let mut faults = written.faults;
        // A failed output does not end the run (a full disk must not stop the plant): the status names it.
        faults.extend(shell.write_error_faults(&written.errors, steps, str::to_string));
        let run_end = RunEnd { cycles: steps, t_s, process_faults_t_s: t_s, exit: end.exit };
        let counters = vec![
            (Counter::DeadlineMisses, c.deadline_misses),
            (Counter::SafeCommands, c.safe_commands),
            (Counter::RejectedCommands, c.rejected_commands),
            (Counter::LostRecords, c.lost_records),
            // The plant writes no per-record output: every lost record is one its ring could not take.
            (Counter::LostRingFull, c.lost_records),
            (Counter::LostWriteFailed, 0),
            (Counter::OverrunSkips, c.overrun_skips),
            (Counter::PeerLosses, c.peer_losses),
            (Counter::PeerDeaths, c.peer_deaths),
            (Counter::LongestSilencePeriods, u64::from(pl.longest_silence())),
            (Counter::PublishFailures, c.publish_failures),
            (Counter::ReceiveErrors, c.receive_errors),
            (Counter::ClockFaults, c.clock_faults),
            (Counter::Divergences, u64::from(pl.divergence().is_some())),
        ];
        Ending { end: run_end, faults, counters, code: end.code }
    }
}
