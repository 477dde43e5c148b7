//! The controller's cycle body, shared by run mode, lock-step and the allocation test:
//! poll the newest state (drain, keep the newest), validate, update the law, publish, hand a fixed record to
//! the writer thread. No allocation, lock, log or syscall other than the clock and the ports.
//!
//! This is the shell: ports, clock, rings, the boundary's changes and the law's update. What the cycle decides
//! (admission of a state, the watchdog's inputs, the command, flags, counters, event and replay record) is the
//! pure core in [`decide`].

mod decide;

use crate::live::LiveLink;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use ipc_types::{CommandSample, Drained, StateSample, Svc};
use turret_config::live::Schedule;
use turret_config::{CycleFaults, LiveParams, PeerLossPolicy};
use turret_law::{SampledController, ShellLive};
use turret_rt::monotonic_now_ns;
use turret_rt::peer::PeerFlag;
use turret_rt::ring::Producer;
use turret_telemetry::TraceRow;

pub use decide::{Clocked, Counters, Event, Outcome, Record, Reject};
use decide::{Core, Step};

/// The cycle's time, taken once: lock-step has no clock, so every check here is on time and every timing
/// column empty; the steps ask this instead of each looking at the clock.
#[derive(Debug)]
struct Timing {
    clock: Option<Clocked>,
    /// Whether the cycle ran on time (its period is evidence of the plant's silence).
    on_time: bool,
    /// When the state was polled (clocked only).
    t_poll_ns: Option<u64>,
    /// The law's compute time, set by the law step (clocked only).
    compute_ns: Option<u64>,
}

impl Timing {
    #[inline]
    fn begin(clock: Option<Clocked>) -> Timing {
        Timing {
            clock,
            on_time: decide::on_time(clock),
            t_poll_ns: clock.map(|_| monotonic_now_ns()),
            compute_ns: None,
        }
    }

    /// Now, when there is a clock.
    #[inline]
    fn now(&self) -> Option<u64> {
        self.clock.map(|_| monotonic_now_ns())
    }

    /// The timing columns of the trace row, all of this cycle when clocked; lock-step rows have none.
    #[inline]
    fn columns(&self, row: &mut TraceRow, response_ns: Option<u64>, state: Option<&StateSample>) {
        let (Some(c), Some(t_poll)) = (self.clock, self.t_poll_ns) else { return };
        decide::columns(row, &c, t_poll, self.compute_ns, response_ns, state);
    }
}

pub struct Cycle {
    pub law: SampledController,
    pub counters: Counters,
    core: Core,
    peer: PeerFlag,
    /// The configuration's scheduled change sets (prepared before the loop), the live channel of
    /// `turret set`, and the shell's live values (the watchdog's window, the peer-loss policy).
    schedule: Schedule,
    live: Option<LiveLink>,
    shell: ShellLive,
}

impl std::fmt::Debug for Cycle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cycle").field("counters", &self.counters).field("last_seq", &self.core.last_seq()).finish()
    }
}

/// Drains the subscriber and keeps the newest sample (by seq), with the receive error that ended the drain.
#[inline]
pub fn poll_newest(sub: &Subscriber<Svc, StateSample, ()>) -> Drained<StateSample> {
    ipc_types::drain_newest(sub, |s, n| s.seq >= n.seq)
}

/// Loans uninitialised shared memory, writes the command there and sends it (zero copy).
#[inline]
pub fn publish(publisher: &Publisher<Svc, CommandSample, ()>, mut cmd: CommandSample) -> Option<u64> {
    let sample = publisher.loan_uninit().ok()?;
    cmd.t_publish_ns = monotonic_now_ns();
    let t = cmd.t_publish_ns;
    sample.write_payload(cmd).send().ok()?;
    Some(t)
}

impl Cycle {
    pub fn new(law: SampledController, watchdog_periods: u32) -> Self {
        Self {
            law,
            counters: Counters::default(),
            core: Core::new(watchdog_periods),
            peer: PeerFlag::never(),
            schedule: Schedule::default(),
            live: None,
            shell: ShellLive { watchdog_periods, on_peer_loss: PeerLossPolicy::Wait },
        }
    }

    /// The scheduled change sets, applied at the boundary before their cycle, and the peer-loss policy.
    pub fn with_schedule(mut self, schedule: Schedule, on_peer_loss: PeerLossPolicy) -> Self {
        self.schedule = schedule;
        self.shell.on_peer_loss = on_peer_loss;
        self
    }

    /// The live-change channel (`turret set`): at most one change set per cycle boundary, after the schedule's.
    pub fn with_live(mut self, link: LiveLink) -> Self {
        self.live = Some(link);
        self
    }

    /// The peer-death watcher's flag (run mode).
    pub fn with_peer(mut self, peer: PeerFlag) -> Self {
        self.peer = peer;
        self
    }

    /// The longest silence of the plant seen while it was not lost, periods.
    pub fn longest_silence(&self) -> u32 {
        self.core.longest_silence()
    }

    pub fn on_peer_loss(&self) -> PeerLossPolicy {
        self.shell.on_peer_loss
    }

    /// Applies a prebuilt block of live values by the one boundary rule (`turret sim` and replay share it).
    #[inline]
    fn apply_block(&mut self, block: &LiveParams) {
        turret_law::apply_at_boundary(&mut self.law, &mut self.shell, block);
        self.core.set_window(self.shell.watchdog_periods);
    }

    pub fn last_seq(&self) -> Option<u64> {
        self.core.last_seq()
    }

    /// One control cycle on `input` (from [`poll_newest`]; its newest is None when nothing new arrived).
    /// `clock` is None in lock-step (no time checks, no timing columns). The steps, in order: the changes
    /// at the boundary, the watchdog, validation and the law (or the stale path), publishing, accounting.
    #[inline]
    pub fn run(
        &mut self,
        publisher: &Publisher<Svc, CommandSample, ()>,
        ring: &mut Producer<Record>,
        clock: Option<Clocked>,
        input: Drained<StateSample>,
    ) -> Outcome {
        self.run_with_faults(publisher, ring, clock, CycleFaults::default(), input)
    }

    /// [`Cycle::run`] under a lock-step cycle's drawn `[scenario.timing]` faults, as `turret sim` applies
    /// them: a dropped state is a stale cycle, a stall a cycle without any command (flagged OVERRUN_SKIPPED,
    /// not STALE_INPUT), a late command is computed and published but flagged DEADLINE_MISS (the plant,
    /// drawing the same faults, does not latch it).
    #[inline]
    pub fn run_with_faults(
        &mut self,
        publisher: &Publisher<Svc, CommandSample, ()>,
        ring: &mut Producer<Record>,
        clock: Option<Clocked>,
        fault: CycleFaults,
        mut input: Drained<StateSample>,
    ) -> Outcome {
        // A drawn drop or stall uses no state, and a watchdog's safe command of such a cycle stays in the trace,
        // off the wire (lock-step would latch it as an answer).
        let reaches_plant = decide::reaches_plant(&fault);
        if !reaches_plant {
            input.newest = None;
        }
        let mut timing = Timing::begin(clock);
        let mut acc = Step::new(self.counters.cycles, &fault);
        let watch = self.core.watch(input.newest, timing.on_time, self.peer.is_dead(), &mut acc);
        self.counters.cycles += 1;
        self.boundary(&mut acc);
        acc.alpha_hat_start = self.law.alpha_hat();
        Core::loop_faults(fault.stall, timing.clock, &mut self.counters, &mut acc);
        self.core.receive_fault(input.error, &mut self.counters, &mut acc);

        let (mut row, to_publish, outcome) = match watch.newest {
            Some(s) if decide::is_divergence(self.core.last_seq(), &s) => {
                let (row, cmd) = self.core.diverged(&s, self.law.alpha_hat(), &mut self.counters, &mut acc);
                (row, Some(cmd), Outcome::PlantDiverged)
            }
            Some(s) => {
                let (row, cmd) = self.answer(&s, watch.transition, &mut timing, &mut acc);
                (row, Some(cmd), Outcome::Answered)
            }
            None => self.core.stale(watch.transition, self.law.alpha_hat(), &mut self.counters, &mut acc),
        };
        let response_ns = match to_publish.filter(|_| reaches_plant) {
            Some(cmd) => {
                let t_publish_ns = publish(publisher, cmd);
                self.core.published(&cmd, t_publish_ns, timing.clock, &mut self.counters, &mut row)
            }
            None => None,
        };
        timing.columns(&mut row, response_ns, watch.newest.as_ref());
        self.account(ring, row, &acc, &timing);
        outcome
    }

    /// The changes of the boundary before the cycle: the schedule's set due, then a live one (`turret set`).
    #[inline]
    fn boundary(&mut self, acc: &mut Step) {
        if let Some((set, block)) = self.schedule.due(acc.cycle) {
            self.apply_block(&block);
            acc.schedule_set = set;
        }
        if let Some(live) = self.live.as_mut().and_then(|l| l.take()) {
            self.apply_block(&live.block);
            acc.change_id = live.change_id;
        }
    }

    /// Validation of a fresh state (sequence, stamp), then the law (timed when clocked); the core decides
    /// what answers it.
    #[inline]
    fn answer(
        &mut self,
        s: &StateSample,
        transition: turret_rt::watchdog::Transition,
        timing: &mut Timing,
        acc: &mut Step,
    ) -> (TraceRow, CommandSample) {
        let future = decide::stamped_after_poll(timing.t_poll_ns, s.t_sample_ns);
        Core::state_input(s, future, acc);
        let verdict = decide::validate(self.core.last_seq(), s.seq, future).and_then(|()| {
            let t0 = timing.now();
            let r = self.law.update(&s.measurement()).map_err(Reject::Law);
            timing.compute_ns = t0.map(|t0| monotonic_now_ns().saturating_sub(t0));
            r
        });
        self.core.answer(s, verdict, self.law.alpha_hat(), transition, &mut self.counters, acc)
    }

    /// The cycle's record (trace row, event, replay input) to the writer thread; the live change's
    /// acknowledgement with the model time it took effect at.
    #[inline]
    fn account(&mut self, ring: &mut Producer<Record>, row: TraceRow, acc: &Step, timing: &Timing) {
        let record = self.core.record(row, acc, self.law.alpha_hat(), timing.clock);
        if let Some(l) = self.live.as_mut() {
            l.end_cycle(acc.cycle, acc.change_id, row.t_s);
        }
        if ring.push(record).is_err() {
            self.counters.lost_records += 1;
        }
    }

    /// The last command of a run: safe, flagged END_OF_RUN (the plant stops on it) or not (signal stop).
    pub fn final_command(&self, end_of_run: bool) -> CommandSample {
        self.core.final_command(self.counters.cycles, self.law.alpha_hat(), end_of_run)
    }
}
