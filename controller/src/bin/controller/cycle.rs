//! The controller's cycle body, shared by run mode, lock-step and the allocation test:
//! poll the newest state (drain, keep the newest), validate, update the law, publish, hand a fixed record to
//! the writer thread. No allocation, lock, log or syscall other than the clock and the ports.

use crate::live::LiveLink;
use iceoryx2::port::ReceiveError;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use ipc_types::{CommandSample, Drained, StateSample, Svc, command_flags, state_flags};
use nix::errno::Errno;
use turret_config::live::Schedule;
use turret_config::{CycleFaults, LiveParams, PeerLossPolicy, live_bits};
use turret_law::{LawError, SampledController, flags};
use turret_rt::monotonic_now_ns;
use turret_rt::peer::PeerFlag;
use turret_rt::ring::Producer;
use turret_rt::watchdog::{self, Cause, Transition, Watchdog};
use turret_telemetry::TraceRow;
use turret_telemetry::inputs::{CycleRecord, input, verdict};

/// Why a state was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reject {
    Law(LawError),
    /// seq not above the last one seen (repeated or old).
    OldSeq,
    /// Sampled after the instant the controller read it.
    FutureStamp,
}

impl std::fmt::Display for Reject {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Reject::Law(e) => e.fmt(f),
            Reject::OldSeq => f.write_str("repeated or old sequence number"),
            Reject::FutureStamp => f.write_str("time stamp from the future"),
        }
    }
}

/// Something the writer thread turns into a FaultEvent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Event {
    #[default]
    None,
    PeerLoss,
    /// The plant's process ended (seen by the peer-death watcher).
    PeerDeath,
    PeerBack,
    Rejected(Reject),
    AlphaClamp,
    Overrun(u64),
    /// The subscriber's receive failed (first cycle of a run of failures).
    ReceiveFailed(ReceiveError),
    /// clock_nanosleep failed waiting for this cycle's release.
    SleepFailed(Errno),
}

/// What goes through the ring: one trace row and at most one event.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Record {
    pub row: TraceRow,
    /// CLOCK_MONOTONIC instant of the cycle (its release), for the 1 s intervals; 0 in lock-step.
    pub t_ns: u64,
    pub event: Event,
    /// What the law consumed and produced (inputs.bin, for `turret replay`).
    pub input: CycleRecord,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counters {
    pub cycles: u64,
    pub deadline_misses: u64,
    pub stale_inputs: u64,
    pub lost_records: u64,
    pub rejected_states: u64,
    pub safe_commands: u64,
    pub alpha_clamps: u64,
    pub overrun_skips: u64,
    pub peer_losses: u64,
    /// Of the peer losses, those seen as the plant's process ending.
    pub peer_deaths: u64,
    pub publish_failures: u64,
    pub receive_errors: u64,
    pub clock_faults: u64,
}

/// Timing of one clocked cycle (None in lock-step).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Clocked {
    /// Grid tick t_k of the release, ns.
    pub t_k_ns: u64,
    pub period_ns: u64,
    pub release_ns: u64,
    pub wake_ns: u64,
    pub skipped: u64,
    /// clock_nanosleep failed waiting for this release.
    pub sleep_error: Option<Errno>,
}

/// How a cycle ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// A command answering a fresh state went out (law or safe).
    Answered,
    /// No new state this cycle.
    Stale,
    /// The watchdog fired this cycle or is still active.
    PeerLost,
}

/// What the watchdog step decided: the state to use (None when none came or the plant is dead) and the
/// watchdog's transition.
#[derive(Debug, Clone, Copy)]
struct Watch {
    newest: Option<StateSample>,
    transition: Transition,
}

/// What the steps of one cycle add up: its index, the one event it reports, extra trace flags, and what the
/// replay record needs of the steps (input kind with the watchdog's bits, verdict, the state's sequence number
/// and measurement, the changes applied at the boundary, alpha-hat at the start).
#[derive(Debug, Clone, Copy)]
struct Step {
    cycle: u64,
    event: Event,
    flags: u32,
    input: u8,
    verdict: u8,
    seq: u64,
    measurement: [f64; 11],
    schedule_set: u32,
    change_id: u32,
    alpha_hat_start: f64,
    /// A drawn stall (lock-step faults): the cycle did not run, so it is no stale input.
    stall: bool,
}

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
        let on_time = clock.is_none_or(|c| watchdog::on_time(c.skipped, wake_latency_ns(&c), c.period_ns));
        Timing { clock, on_time, t_poll_ns: clock.map(|_| monotonic_now_ns()), compute_ns: None }
    }

    /// Now, when there is a clock.
    #[inline]
    fn now(&self) -> Option<u64> {
        self.clock.map(|_| monotonic_now_ns())
    }

    /// The timing columns of the trace row, all of this cycle when clocked (a column this cycle did not
    /// measure is empty, never the previous row's); lock-step rows have none.
    #[inline]
    fn columns(&self, row: &mut TraceRow, response_ns: Option<u64>, state: Option<&StateSample>) {
        let (Some(c), Some(t_poll)) = (self.clock, self.t_poll_ns) else { return };
        row.wake_latency_ns = Some(wake_latency_ns(&c));
        row.compute_ns = self.compute_ns;
        row.response_ns = response_ns;
        row.state_age_ns = state.map(|s| t_poll.saturating_sub(s.t_sample_ns));
        row.plant_wake_ns = state.map(|s| s.plant_wake_ns);
        row.round_trip_ns = state.filter(|s| s.flags & state_flags::ROUND_TRIP_VALID != 0).map(|s| s.round_trip_ns);
    }
}

#[inline]
fn wake_latency_ns(c: &Clocked) -> u64 {
    c.wake_ns.saturating_sub(c.release_ns)
}

fn verdict_code(v: &Result<turret_law::Command, Reject>) -> u8 {
    match v {
        Ok(_) => verdict::LAW_OK,
        Err(Reject::OldSeq) => verdict::OLD_SEQ,
        Err(Reject::FutureStamp) => verdict::FUTURE_STAMP,
        Err(Reject::Law(LawError::NonFiniteMeasurement)) => verdict::NON_FINITE_MEASUREMENT,
        Err(Reject::Law(LawError::AngleOutOfRange)) => verdict::ANGLE_OUT_OF_RANGE,
        Err(Reject::Law(LawError::RateOutOfRange)) => verdict::RATE_OUT_OF_RANGE,
        Err(Reject::Law(LawError::NonFiniteCommand)) => verdict::NON_FINITE_COMMAND,
    }
}

pub struct Cycle {
    pub law: SampledController,
    pub counters: Counters,
    last_seq: Option<u64>,
    watchdog: Watchdog,
    peer: PeerFlag,
    in_reject: bool,
    in_clamp: bool,
    in_receive_error: bool,
    last_row: TraceRow,
    last_u_v: [f64; 2],
    /// The configuration's scheduled change sets (prepared before the loop), the live channel of
    /// `turret set`, and the peer-loss policy (a live key).
    schedule: Schedule,
    live: Option<LiveLink>,
    on_peer_loss: PeerLossPolicy,
}

impl std::fmt::Debug for Cycle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cycle").field("counters", &self.counters).field("last_seq", &self.last_seq).finish()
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
            last_seq: None,
            watchdog: Watchdog::new(watchdog_periods),
            peer: PeerFlag::never(),
            in_reject: false,
            in_clamp: false,
            in_receive_error: false,
            last_row: TraceRow::default(),
            last_u_v: [0.0; 2],
            schedule: Schedule::default(),
            live: None,
            on_peer_loss: PeerLossPolicy::Wait,
        }
    }

    /// The scheduled change sets, applied at the boundary before their cycle, and the peer-loss policy.
    pub fn with_schedule(mut self, schedule: Schedule, on_peer_loss: PeerLossPolicy) -> Self {
        self.schedule = schedule;
        self.on_peer_loss = on_peer_loss;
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
        self.watchdog.longest_silence()
    }

    pub fn on_peer_loss(&self) -> PeerLossPolicy {
        self.on_peer_loss
    }

    /// Applies a prebuilt block of live values (plain stores).
    #[inline]
    fn apply_block(&mut self, block: &LiveParams) {
        self.law.apply(block);
        if block.has(live_bits::WATCHDOG_PERIODS) {
            self.watchdog.set_window(block.watchdog_periods);
        }
        if block.has(live_bits::ON_PEER_LOSS) {
            self.on_peer_loss = block.on_peer_loss;
        }
    }

    pub fn last_seq(&self) -> Option<u64> {
        self.last_seq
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
        // A drawn drop or stall is a cycle whose command reaches no plant (as in `turret sim`): it uses no state,
        // and a watchdog's safe command of such a cycle stays in the trace, off the wire (lock-step would latch
        // it as an answer).
        let reaches_plant = !(fault.drop_state || fault.stall);
        if !reaches_plant {
            input.newest = None;
        }
        let mut timing = Timing::begin(clock);
        let mut acc = Step {
            cycle: self.counters.cycles,
            event: Event::None,
            flags: 0,
            input: input::NONE,
            verdict: verdict::NO_STATE,
            seq: 0,
            measurement: [0.0; 11],
            schedule_set: 0,
            change_id: 0,
            alpha_hat_start: 0.0,
            stall: fault.stall,
        };
        let watch = self.watch(&input, &timing, &mut acc);
        self.counters.cycles += 1;
        self.boundary(&mut acc);
        acc.alpha_hat_start = self.law.alpha_hat();
        if fault.stall {
            self.counters.overrun_skips += 1;
            acc.flags |= flags::OVERRUN_SKIPPED;
        }
        self.clock_faults(&timing, &mut acc);
        self.receive_fault(input.error, &mut acc);

        let (mut row, to_publish, outcome) = match watch.newest {
            Some(s) => {
                if watch.transition == Transition::Back {
                    acc.event = Event::PeerBack;
                }
                let (mut row, cmd) = self.answer(&s, &mut timing, &mut acc);
                if fault.late_command {
                    self.counters.deadline_misses += 1;
                    row.flags |= flags::DEADLINE_MISS;
                }
                (row, Some(cmd), Outcome::Answered)
            }
            None => self.stale(&watch, &mut acc),
        };
        let response_ns =
            to_publish.filter(|_| reaches_plant).and_then(|cmd| self.publish_step(publisher, cmd, &timing, &mut row));
        timing.columns(&mut row, response_ns, watch.newest.as_ref());
        self.account(ring, row, &acc, &timing);
        outcome
    }

    /// Watchdog: the plant's death at once; its silence only over cycles this controller ran on time. The
    /// last samples of a dead plant are not used.
    #[inline]
    fn watch(&mut self, input: &Drained<StateSample>, timing: &Timing, acc: &mut Step) -> Watch {
        let peer_dead = self.peer.is_dead();
        let newest = if peer_dead { None } else { input.newest };
        let transition = self.watchdog.period(newest.is_some(), timing.on_time, peer_dead);
        // The watchdog's two inputs besides the state, recorded so that replay runs the same watchdog.
        acc.input |= if timing.on_time { 0 } else { input::OWNER_LATE } | if peer_dead { input::PEER_DEAD } else { 0 };
        Watch { newest, transition }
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

    /// The clocked loop's own faults of this cycle: releases skipped after an overrun, a failed sleep.
    #[inline]
    fn clock_faults(&mut self, timing: &Timing, acc: &mut Step) {
        let Some(c) = timing.clock else { return };
        if c.skipped > 0 {
            self.counters.overrun_skips += c.skipped;
            acc.flags |= flags::OVERRUN_SKIPPED;
            acc.event = Event::Overrun(c.skipped);
        }
        if let Some(e) = c.sleep_error {
            self.counters.clock_faults += 1;
            acc.event = Event::SleepFailed(e);
        }
    }

    /// A failed receive is counted every cycle it lasts, reported once.
    #[inline]
    fn receive_fault(&mut self, error: Option<ReceiveError>, acc: &mut Step) {
        match error {
            Some(e) => {
                self.counters.receive_errors += 1;
                if !self.in_receive_error && acc.event == Event::None {
                    acc.event = Event::ReceiveFailed(e);
                }
                self.in_receive_error = true;
            }
            None => self.in_receive_error = false,
        }
    }

    /// Validation of a fresh state (sequence, stamp), then the law; a refused state gets the safe command.
    #[inline]
    fn answer(&mut self, s: &StateSample, timing: &mut Timing, acc: &mut Step) -> (TraceRow, CommandSample) {
        let m = s.measurement();
        let future = timing.t_poll_ns.is_some_and(|t| s.t_sample_ns > t);
        acc.input |= if future { input::FUTURE_STATE } else { input::STATE };
        acc.seq = s.seq;
        acc.measurement = m.to_fields();
        let verdict = self.validate(s.seq, future).and_then(|()| self.update_law(&m, timing));
        acc.verdict = verdict_code(&verdict);
        if !matches!(verdict, Err(Reject::OldSeq)) {
            self.last_seq = Some(s.seq);
        }
        match verdict {
            Ok(cmd) => {
                self.in_reject = false;
                if cmd.flags & flags::ALPHA_CLAMPED != 0 {
                    self.counters.alpha_clamps += 1;
                    if !self.in_clamp && acc.event == Event::None {
                        acc.event = Event::AlphaClamp;
                    }
                    self.in_clamp = true;
                } else {
                    self.in_clamp = false;
                }
                let row = TraceRow {
                    t_s: s.t_s,
                    x: cmd.x,
                    theta_hat_rad: cmd.theta_hat_rad,
                    u_v: cmd.u_v,
                    alpha_hat: cmd.alpha_hat,
                    cycle: acc.cycle,
                    flags: cmd.flags | acc.flags,
                    ..Default::default()
                };
                let out = CommandSample {
                    answers_seq: s.seq,
                    t_state_ns: s.t_sample_ns,
                    cycle: acc.cycle,
                    u_v: cmd.u_v,
                    alpha_hat: cmd.alpha_hat,
                    flags: 0,
                    law_flags: cmd.flags,
                    ..Default::default()
                };
                (row, out)
            }
            Err(reason) => {
                self.counters.rejected_states += 1;
                self.counters.safe_commands += 1;
                if !self.in_reject {
                    acc.event = Event::Rejected(reason);
                }
                self.in_reject = true;
                let row = TraceRow {
                    t_s: if s.t_s.is_finite() { s.t_s } else { self.last_row.t_s },
                    u_v: turret_law::safe_command(),
                    alpha_hat: self.law.alpha_hat(),
                    cycle: acc.cycle,
                    flags: flags::REJECTED_STATE | flags::SAFE_COMMAND | acc.flags,
                    ..self.last_row
                };
                (row, self.safe(s.seq, s.t_sample_ns, acc.cycle))
            }
        }
    }

    /// The cycle's own checks of a state before the law's: a new sequence number, not stamped after the poll.
    #[inline]
    fn validate(&self, seq: u64, stamped_after_poll: bool) -> Result<(), Reject> {
        if self.last_seq.is_some_and(|l| seq <= l) {
            Err(Reject::OldSeq)
        } else if stamped_after_poll {
            Err(Reject::FutureStamp)
        } else {
            Ok(())
        }
    }

    /// The law's update, timed when clocked (the compute_time histogram).
    #[inline]
    fn update_law(&mut self, m: &turret_law::Measurement, timing: &mut Timing) -> Result<turret_law::Command, Reject> {
        let t0 = timing.now();
        let r = self.law.update(m).map_err(Reject::Law);
        timing.compute_ns = t0.map(|t0| monotonic_now_ns().saturating_sub(t0));
        r
    }

    /// No fresh state: the plant holds the last command, or after the watchdog's window the safe command.
    #[inline]
    fn stale(&mut self, watch: &Watch, acc: &mut Step) -> (TraceRow, Option<CommandSample>, Outcome) {
        if !acc.stall {
            self.counters.stale_inputs += 1;
            acc.flags |= flags::STALE_INPUT;
        }
        let lost = self.watchdog.is_lost();
        let (publish, outcome) = if lost {
            if let Transition::Lost(cause) = watch.transition {
                self.counters.peer_losses += 1;
                acc.event = Event::PeerLoss;
                if cause == Cause::Death {
                    self.counters.peer_deaths += 1;
                    acc.event = Event::PeerDeath;
                }
            }
            self.counters.safe_commands += 1;
            acc.flags |= flags::SAFE_COMMAND;
            (Some(self.safe(self.last_seq.unwrap_or(0), 0, acc.cycle)), Outcome::PeerLost)
        } else {
            (None, Outcome::Stale)
        };
        let row = TraceRow {
            u_v: if lost { turret_law::safe_command() } else { self.last_u_v },
            alpha_hat: self.law.alpha_hat(),
            cycle: acc.cycle,
            flags: acc.flags,
            ..self.last_row
        };
        (row, publish, outcome)
    }

    /// Publishes the command (zero copy) and, when clocked, accounts its deadline; returns the response
    /// time (publish - t_k) when clocked.
    #[inline]
    fn publish_step(
        &mut self,
        publisher: &Publisher<Svc, CommandSample, ()>,
        cmd: CommandSample,
        timing: &Timing,
        row: &mut TraceRow,
    ) -> Option<u64> {
        let Some(t_pub) = publish(publisher, cmd) else {
            self.counters.publish_failures += 1;
            return None;
        };
        self.last_u_v = cmd.u_v;
        let c = timing.clock?;
        let (t_k, period) = (c.t_k_ns, c.period_ns);
        if t_pub >= t_k + period {
            self.counters.deadline_misses += 1;
            row.flags |= flags::DEADLINE_MISS;
        }
        Some(t_pub.saturating_sub(t_k))
    }

    /// The cycle's record (trace row, event, replay input) to the writer thread; the live change's
    /// acknowledgement with the model time it took effect at.
    #[inline]
    fn account(&mut self, ring: &mut Producer<Record>, row: TraceRow, acc: &Step, timing: &Timing) {
        // Keep the last good row's model data for the rows of cycles without a usable state.
        let mut keep = row;
        keep.flags = 0;
        self.last_row = keep;
        if let Some(l) = self.live.as_mut() {
            l.end_cycle(acc.cycle, acc.change_id, row.t_s);
        }
        let input = CycleRecord {
            cycle: acc.cycle,
            input: acc.input,
            verdict: acc.verdict,
            flags: row.flags,
            seq: acc.seq,
            change_id: acc.change_id,
            schedule_set: acc.schedule_set,
            measurement: acc.measurement,
            alpha_hat_start: acc.alpha_hat_start,
            u_v: row.u_v,
            alpha_hat_end: self.law.alpha_hat(),
        };
        let record = Record { row, t_ns: timing.clock.map_or(0, |c| c.release_ns), event: acc.event, input };
        if ring.push(record).is_err() {
            self.counters.lost_records += 1;
        }
    }

    fn safe(&self, answers_seq: u64, t_state_ns: u64, cycle: u64) -> CommandSample {
        CommandSample {
            answers_seq,
            t_state_ns,
            cycle,
            u_v: turret_law::safe_command(),
            alpha_hat: self.law.alpha_hat(),
            flags: command_flags::SAFE_COMMAND,
            ..Default::default()
        }
    }

    /// The last command of a run: safe, flagged END_OF_RUN (the plant stops on it) or not (signal stop).
    pub fn final_command(&self, end_of_run: bool) -> CommandSample {
        let mut c = self.safe(self.last_seq.unwrap_or(0), 0, self.counters.cycles);
        if end_of_run {
            c.flags |= command_flags::END_OF_RUN;
        }
        c
    }
}
