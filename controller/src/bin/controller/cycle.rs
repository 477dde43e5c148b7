//! The controller's cycle body, shared by run mode, lock-step and the allocation test:
//! poll the newest state (drain, keep the newest), validate, update the law, publish, hand a fixed record to
//! the writer thread. No allocation, lock, log or syscall other than the clock and the ports.
//!
//! This is the shell: ports, clock, rings and the live channel. What the cycle decides (the watchdog's inputs,
//! the boundary's changes, admission of a state, the law or safe command, flags, counters, event and replay
//! record) is the one cycle core, [`turret_cycle::CycleCore`], which `turret sim` and `turret replay` drive too.

use crate::live::LiveLink;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use ipc_types::{CommandSample, Drained, StateSample, Svc};
use turret_config::live::Schedule;
use turret_config::{CycleFaults, PeerLossPolicy};
use turret_cycle::decide;
use turret_cycle::{CycleCore, Inputs, LiveChange};
use turret_law::{SampledController, ShellLive};
use turret_rt::monotonic_now_ns;
use turret_rt::peer::PeerFlag;
use turret_rt::ring::Producer;
use turret_telemetry::TraceRow;

pub use turret_cycle::{Clocked, CycleTiming, Event, Outcome, Record, Reject};

/// The cycle's time, taken once: lock-step has no clock, so every check here is on time and every timing
/// column empty; the steps ask this instead of each looking at the clock.
#[derive(Debug)]
struct Timing {
    clock: Option<Clocked>,
    /// Whether the cycle ran on time (its period is evidence of the plant's silence).
    on_time: bool,
    /// When the state was polled (clocked only).
    t_poll_ns: Option<u64>,
}

impl Timing {
    #[inline]
    fn begin(clock: Option<Clocked>) -> Timing {
        Timing { clock, on_time: decide::on_time(clock), t_poll_ns: clock.map(|_| monotonic_now_ns()) }
    }

    /// Now, when there is a clock.
    #[inline]
    fn now(&self) -> Option<u64> {
        self.clock.map(|_| monotonic_now_ns())
    }

    /// The timing columns of the trace row, all of this cycle when clocked; lock-step rows have none.
    #[inline]
    fn columns(
        &self,
        row: &mut TraceRow,
        compute_ns: Option<u64>,
        response_ns: Option<u64>,
        state: Option<&StateSample>,
    ) {
        let (Some(c), Some(t_poll)) = (self.clock, self.t_poll_ns) else { return };
        decide::columns(row, &c, t_poll, compute_ns, response_ns, state);
    }
}

pub struct Cycle {
    /// The cycle core: the law, the counters, the schedule and the cycle's memory.
    pub core: CycleCore,
    peer: PeerFlag,
    /// The live channel of `turret set`.
    live: Option<LiveLink>,
}

impl std::fmt::Debug for Cycle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cycle").field("counters", &self.core.counters).field("last_seq", &self.core.last_seq()).finish()
    }
}

/// Drains the subscriber and keeps the newest sample (by seq), with the receive error that ended the drain.
#[inline]
pub fn poll_newest(sub: &Subscriber<Svc, StateSample, ()>) -> Drained<StateSample> {
    ipc_types::drain_newest(sub, |s, n| s.seq >= n.seq)
}

/// Same-period timing: polls until state `want_seq` (the grid tick of this cycle: the contract's `seq = k`) or a
/// newer one arrives, or a receive fails, at most until `until_ns`; returns the newest state drained over all
/// the polls. An older state left in the buffer (one whose own cycle missed it) does not end the wait: answering
/// it at once would answer every state one period late from then on. The poll is bounded by the deadline, so a
/// SCHED_FIFO thread never spins for good.
#[inline]
pub fn poll_until_new(sub: &Subscriber<Svc, StateSample, ()>, want_seq: u64, until_ns: u64) -> Drained<StateSample> {
    let mut best: Option<StateSample> = None;
    loop {
        let d = poll_newest(sub);
        if let Some(s) = d.newest
            && best.is_none_or(|b| s.seq >= b.seq)
        {
            best = Some(s);
        }
        if best.is_some_and(|s| s.seq >= want_seq) || d.error.is_some() || monotonic_now_ns() >= until_ns {
            return Drained { newest: best, error: d.error };
        }
        std::hint::spin_loop();
    }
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
        let shell = ShellLive { watchdog_periods, on_peer_loss: PeerLossPolicy::Wait };
        Self { core: CycleCore::new(law, shell, Schedule::default()), peer: PeerFlag::never(), live: None }
    }

    /// The scheduled change sets, applied at the boundary before their cycle, and the peer-loss policy.
    pub fn with_schedule(mut self, schedule: Schedule, on_peer_loss: PeerLossPolicy) -> Self {
        self.core = self.core.with_schedule(schedule, on_peer_loss);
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
        self.core.on_peer_loss()
    }

    pub fn last_seq(&self) -> Option<u64> {
        self.core.last_seq()
    }

    /// One control cycle on `input` (from [`poll_newest`]; its newest is None when nothing new arrived).
    /// `clock` is None in lock-step (no time checks, no timing columns).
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
    /// drawing the same faults, does not latch it). The shell's part: the clock, the live change, the publish
    /// and the record's way to the writer; the core decides the rest.
    #[inline]
    pub fn run_with_faults(
        &mut self,
        publisher: &Publisher<Svc, CommandSample, ()>,
        ring: &mut Producer<Record>,
        clock: Option<Clocked>,
        fault: CycleFaults,
        input: Drained<StateSample>,
    ) -> Outcome {
        let timing = Timing::begin(clock);
        let inputs = Inputs {
            newest: input.newest,
            receive_error: input.error,
            on_time: timing.on_time,
            peer_dead: self.peer.is_dead(),
            stamped_after_poll: input
                .newest
                .is_some_and(|s| decide::stamped_after_poll(timing.t_poll_ns, s.t_sample_ns)),
            fault,
            clock,
        };
        let live = self.live.as_mut().and_then(|l| l.take());
        let change = live.as_ref().map(|l| LiveChange { change_id: l.change_id, block: &l.block });
        let decided = self.core.decide(inputs, change, &mut || timing.now());
        let sent = decided.to_send().map(|cmd| publish(publisher, cmd));
        let outcome = decided.outcome;
        let compute_ns = decided.compute_ns;
        let record = self
            .core
            .finish(decided, sent, |row, response_ns, state| timing.columns(row, compute_ns, response_ns, state));
        if let Some(l) = self.live.as_mut() {
            l.end_cycle(record.input.cycle, record.input.change_id, record.row.t_s);
        }
        if ring.push(record).is_err() {
            self.core.counters.lost_records += 1;
        }
        outcome
    }

    /// The last command of a run: safe, flagged END_OF_RUN (the plant stops on it) or not (signal stop).
    pub fn final_command(&self, end_of_run: bool) -> CommandSample {
        self.core.final_command(end_of_run)
    }
}
