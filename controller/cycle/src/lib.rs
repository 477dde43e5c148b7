//! The one cycle core: what a control cycle decides, for every loop that runs the law. The controller's shell
//! (clocked and lock-step), `turret replay` and `turret sim`'s sampled loop all drive [`CycleCore`], so a cycle
//! rule is written once and the three cannot drift (docs/cycle.md).
//!
//! A cycle is two calls. [`CycleCore::decide`] takes the cycle's inputs ([`Inputs`]: the state or none, on
//! time, the peer's death, the drawn faults, the clock when there is one) and the live change of its boundary,
//! and runs, in order: the watchdog's period, the boundary's changes (the `[[schedule]]` set due, then the live
//! block, every key by `turret_law::apply_at_boundary`), the loop's faults, admission of the state, the law or
//! the safe command. It hands back a [`Decided`]: the trace row, the command to publish (if any) and why the
//! cycle ended. The shell publishes (or, offline, says the command was sent) and calls
//! [`CycleCore::finish`] with the outcome of the publish, which settles the held command and the deadline and
//! returns the cycle's [`Record`] (row, event, replay record).
//!
//! No port, clock, ring or file here: a clock is a closure the shell passes (none offline), a publish is its
//! result. The decisions themselves are the functions of [`decide`], under fast unit tests and mutation
//! testing (benches/scripts/mutants.sh, group `cycle`).

pub mod decide;
pub mod latch;
pub mod timing;

pub use decide::{Clocked, Counters, Event, Outcome, Record, Reject};
pub use timing::CycleTiming;

use decide::{Core, Step};
use iceoryx2::port::ReceiveError;
use ipc_types::{CommandSample, StateSample};
use turret_config::live::Schedule;
use turret_config::{CycleFaults, LiveParams, PeerLossPolicy};
use turret_law::{SampledController, ShellLive};
use turret_telemetry::TraceRow;

/// What a shell hands the core for one cycle.
#[derive(Debug, Clone, Copy, Default)]
pub struct Inputs {
    /// The newest state polled this cycle (None: none arrived, or the cycle's drawn drop or stall).
    pub newest: Option<StateSample>,
    /// The receive error that ended the drain, if any.
    pub receive_error: Option<ReceiveError>,
    /// Whether this cycle ran on time ([`decide::on_time`]; always in lock-step and offline; replay reads it
    /// from the record's input byte).
    pub on_time: bool,
    /// The peer-death watcher's flag.
    pub peer_dead: bool,
    /// Whether `newest` was stamped after the instant it was polled ([`decide::stamped_after_poll`]; only a
    /// clocked cycle can tell; replay reads it from the record's input kind).
    pub stamped_after_poll: bool,
    /// The cycle's drawn `[scenario.timing]` faults (lock-step and `turret sim`; none when clocked).
    pub fault: CycleFaults,
    /// The cycle's timing, when clocked (None: lock-step, replay, `turret sim`).
    pub clock: Option<Clocked>,
}

impl Inputs {
    /// An offline cycle (lock-step's rules without a clock): on time, the peer alive, no receive error, the
    /// state not from the future.
    pub fn offline(newest: Option<StateSample>, fault: CycleFaults) -> Inputs {
        Inputs { newest, on_time: true, fault, ..Inputs::default() }
    }
}

/// A live change taken at this cycle's boundary: its id (acknowledged to `turret set`, recorded in inputs.bin)
/// and its prepared block.
#[derive(Debug, Clone, Copy)]
pub struct LiveChange<'a> {
    pub change_id: u32,
    pub block: &'a LiveParams,
}

/// A cycle decided, its command not yet out: the shell publishes [`Decided::publish`] (if any, and if it
/// reaches a plant) and passes the result to [`CycleCore::finish`].
#[derive(Debug, Clone, Copy)]
pub struct Decided {
    /// The cycle's trace row; the shell may add its timing columns before [`CycleCore::finish`].
    pub row: TraceRow,
    /// The command to publish: the law's or the safe one answering a state, the safe one after the watchdog
    /// fired; None on a stale cycle before that (the plant holds its last command).
    pub publish: Option<CommandSample>,
    pub outcome: Outcome,
    /// The state the cycle used (None on a stale cycle or for a dead peer).
    pub state: Option<StateSample>,
    /// Why the state was refused, when it was (the cycle answered it with the safe command).
    pub rejected: Option<Reject>,
    /// The law's compute time, when the shell's clock timed it.
    pub compute_ns: Option<u64>,
    /// False for a drawn drop or stall: the cycle's command reaches no plant.
    pub reaches_plant: bool,
    /// The cycle's timing, as [`Inputs::clock`] gave it (for the deadline and the record).
    clock: Option<Clocked>,
    step: Step,
}

impl Decided {
    /// The command that goes on the wire: [`Decided::publish`] unless the cycle's drawn drop or stall keeps it
    /// off (the trace keeps a watchdog's safe command of such a cycle; lock-step's plant would latch it).
    #[inline]
    pub fn to_send(&self) -> Option<CommandSample> {
        self.publish.filter(|_| self.reaches_plant)
    }
}

/// The cycle's memory and the law it runs: the pure core of every loop (module docs).
#[derive(Debug, Clone)]
pub struct CycleCore {
    pub law: SampledController,
    pub counters: Counters,
    core: Core,
    /// The configuration's scheduled change sets, applied at the boundary before their cycle.
    schedule: Schedule,
    /// The shell's live values (the watchdog's window, the peer-loss policy), changed at the boundary.
    shell: ShellLive,
}

impl CycleCore {
    /// A core running `law` with the shell's start-up values `shell` and the scheduled change sets `schedule`.
    pub fn new(law: SampledController, shell: ShellLive, schedule: Schedule) -> Self {
        Self { law, counters: Counters::default(), core: Core::new(shell.watchdog_periods), schedule, shell }
    }

    /// The same core with the scheduled change sets `schedule` and the peer-loss policy `on_peer_loss`.
    pub fn with_schedule(mut self, schedule: Schedule, on_peer_loss: PeerLossPolicy) -> Self {
        self.schedule = schedule;
        self.shell.on_peer_loss = on_peer_loss;
        self
    }

    pub fn last_seq(&self) -> Option<u64> {
        self.core.last_seq()
    }

    /// The longest silence of the plant seen while it was not lost, periods.
    pub fn longest_silence(&self) -> u32 {
        self.core.longest_silence()
    }

    /// The peer-loss policy in force (a live key): the shell acts on it once the watchdog fired.
    pub fn on_peer_loss(&self) -> PeerLossPolicy {
        self.shell.on_peer_loss
    }

    /// Applies a prebuilt block of live values by the one boundary rule, the watchdog's window with it (a
    /// new window counts from the next period).
    #[inline]
    fn apply_block(&mut self, block: &LiveParams) {
        turret_law::apply_at_boundary(&mut self.law, &mut self.shell, block);
        self.core.set_window(self.shell.watchdog_periods);
    }

    /// Decides cycle `counters.cycles` (module docs). `now`: the shell's clock, to time the law (None offline).
    #[inline]
    pub fn decide(
        &mut self,
        input: Inputs,
        live: Option<LiveChange<'_>>,
        now: &mut impl FnMut() -> Option<u64>,
    ) -> Decided {
        let mut acc = Step::new(self.counters.cycles, &input.fault);
        // A drawn drop or stall uses no state (whatever the shell polled).
        let reaches_plant = decide::reaches_plant(&input.fault);
        let newest = if reaches_plant { input.newest } else { None };
        let watch = self.core.watch(newest, input.on_time, input.peer_dead, &mut acc);
        self.counters.cycles += 1;
        if let Some((set, block)) = self.schedule.due(acc.cycle) {
            self.apply_block(&block);
            acc.schedule_set = set;
        }
        if let Some(l) = live {
            self.apply_block(l.block);
            acc.change_id = l.change_id;
        }
        acc.alpha_hat_start = self.law.alpha_hat();
        Core::loop_faults(input.fault.stall, input.clock, &mut self.counters, &mut acc);
        self.core.receive_fault(input.receive_error, &mut self.counters, &mut acc);

        let mut rejected = None;
        let mut compute_ns = None;
        let (row, publish, outcome) = match watch.newest {
            Some(s) if decide::is_divergence(self.core.last_seq(), &s) => {
                let (row, cmd) = self.core.diverged(&s, self.law.alpha_hat(), &mut self.counters, &mut acc);
                (row, Some(cmd), Outcome::PlantDiverged)
            }
            Some(s) => {
                Core::state_input(&s, input.stamped_after_poll, &mut acc);
                let verdict = decide::validate(self.core.last_seq(), s.seq, input.stamped_after_poll).and_then(|()| {
                    let t0 = now();
                    let r = self.law.update(&s.measurement()).map_err(Reject::Law);
                    compute_ns = t0.and_then(|t0| now().map(|t1| t1.saturating_sub(t0)));
                    r
                });
                rejected = verdict.err();
                let (row, cmd) =
                    self.core.answer(&s, verdict, self.law.alpha_hat(), watch.transition, &mut self.counters, &mut acc);
                (row, Some(cmd), Outcome::Answered)
            }
            None => self.core.stale(watch.transition, self.law.alpha_hat(), &mut self.counters, &mut acc),
        };
        Decided {
            row,
            publish,
            outcome,
            state: watch.newest,
            rejected,
            compute_ns,
            reaches_plant,
            clock: input.clock,
            step: acc,
        }
    }

    /// Ends cycle `d`: `sent` is the publish's outcome (None: nothing was published; Some(None): the publish
    /// failed; Some(Some(t)): sent at `t`, CLOCK_MONOTONIC ns, any value offline). A sent command is the one
    /// the plant holds; clocked, it is late from t_k + T on. Returns the cycle's record for the writer and the
    /// response time (publish - t_k) when clocked. `timing_columns`: the shell's, applied to the row before it
    /// is recorded (the response time is known only here).
    #[inline]
    pub fn finish(
        &mut self,
        mut d: Decided,
        sent: Option<Option<u64>>,
        timing_columns: impl FnOnce(&mut TraceRow, Option<u64>, Option<&StateSample>),
    ) -> Record {
        let response_ns = match (sent, d.publish) {
            (Some(t_publish_ns), Some(cmd)) => {
                self.core.published(&cmd, t_publish_ns, d.clock, &mut self.counters, &mut d.row)
            }
            _ => None,
        };
        timing_columns(&mut d.row, response_ns, d.state.as_ref());
        self.core.record(d.row, &d.step, self.law.alpha_hat(), d.clock)
    }

    /// The last command of a run: safe, flagged END_OF_RUN (the plant stops on it) or not (signal stop).
    pub fn final_command(&self, end_of_run: bool) -> CommandSample {
        self.core.final_command(self.counters.cycles, self.law.alpha_hat(), end_of_run)
    }
}
