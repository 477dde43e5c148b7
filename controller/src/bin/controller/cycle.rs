//! The controller's cycle body, shared by run mode, lock-step and the allocation test:
//! poll the newest state (drain, keep the newest), validate, update the law, publish, hand a fixed record to
//! the writer thread. No allocation, lock, log or syscall other than the clock and the ports.

use iceoryx2::port::ReceiveError;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use ipc_types::{CommandSample, Drained, StateSample, Svc, command_flags, state_flags};
use nix::errno::Errno;
use turret_config::{LiveParams, PeerLossPolicy, live_bits};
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
    /// The configuration's scheduled change sets (prepared before the loop), the next one due, and the
    /// peer-loss policy (a live key).
    schedule: Vec<(u64, LiveParams)>,
    next_set: usize,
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
            schedule: Vec::new(),
            next_set: 0,
            on_peer_loss: PeerLossPolicy::Wait,
        }
    }

    /// The scheduled change sets, applied at the boundary before their cycle, and the peer-loss policy.
    pub fn with_schedule(mut self, schedule: Vec<(u64, LiveParams)>, on_peer_loss: PeerLossPolicy) -> Self {
        self.schedule = schedule;
        self.on_peer_loss = on_peer_loss;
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
    /// `clock` is None in lock-step (no time checks, no timing columns).
    #[inline]
    pub fn run(
        &mut self,
        publisher: &Publisher<Svc, CommandSample, ()>,
        ring: &mut Producer<Record>,
        clock: Option<Clocked>,
        input: Drained<StateSample>,
    ) -> Outcome {
        // Watchdog: the plant's death at once; its silence only over cycles this controller ran on time. The
        // last samples of a dead plant are not used.
        let peer_dead = self.peer.is_dead();
        let on_time =
            clock.is_none_or(|c| watchdog::on_time(c.skipped, c.wake_ns.saturating_sub(c.release_ns), c.period_ns));
        let newest = if peer_dead { None } else { input.newest };
        let transition = self.watchdog.period(newest.is_some(), on_time, peer_dead);
        // The watchdog's two inputs besides the state, recorded so that replay runs the same watchdog.
        let watchdog_bits = if on_time { 0 } else { input::OWNER_LATE } | if peer_dead { input::PEER_DEAD } else { 0 };
        let cycle = self.counters.cycles;
        self.counters.cycles += 1;
        let mut schedule_set = 0;
        if let Some((at, block)) = self.schedule.get(self.next_set).copied()
            && at <= cycle
        {
            self.apply_block(&block);
            self.next_set += 1;
            schedule_set = self.next_set as u32;
        }
        let alpha_hat_start = self.law.alpha_hat();
        let (mut rec_input, mut rec_verdict, mut rec_seq, mut rec_m) = (input::NONE, verdict::NO_STATE, 0, [0.0; 11]);
        let t_poll_ns = clock.map(|_| monotonic_now_ns());
        let mut event = Event::None;
        let mut extra_flags = 0u32;
        if let Some(c) = clock
            && c.skipped > 0
        {
            self.counters.overrun_skips += c.skipped;
            extra_flags |= flags::OVERRUN_SKIPPED;
            event = Event::Overrun(c.skipped);
        }
        if let Some(e) = clock.and_then(|c| c.sleep_error) {
            self.counters.clock_faults += 1;
            event = Event::SleepFailed(e);
        }
        match input.error {
            Some(e) => {
                self.counters.receive_errors += 1;
                if !self.in_receive_error && event == Event::None {
                    event = Event::ReceiveFailed(e);
                }
                self.in_receive_error = true;
            }
            None => self.in_receive_error = false,
        }

        let mut row;
        let mut to_publish: Option<CommandSample> = None;
        let mut compute_ns = None;
        let mut state_age_ns = None;
        let mut round_trip_ns = None;
        let mut plant_wake_ns = None;
        let outcome;

        match newest {
            Some(s) => {
                if transition == Transition::Back {
                    event = Event::PeerBack;
                }
                if let Some(t) = t_poll_ns {
                    state_age_ns = Some(t.saturating_sub(s.t_sample_ns));
                    plant_wake_ns = Some(s.plant_wake_ns);
                    if s.flags & state_flags::ROUND_TRIP_VALID != 0 {
                        round_trip_ns = Some(s.round_trip_ns);
                    }
                }
                let m = s.measurement();
                rec_seq = s.seq;
                rec_m = m.to_fields();
                rec_input =
                    if t_poll_ns.is_some_and(|t| s.t_sample_ns > t) { input::FUTURE_STATE } else { input::STATE };
                let verdict = if self.last_seq.is_some_and(|l| s.seq <= l) {
                    Err(Reject::OldSeq)
                } else if t_poll_ns.is_some_and(|t| s.t_sample_ns > t) {
                    Err(Reject::FutureStamp)
                } else {
                    let t0 = clock.map(|_| monotonic_now_ns());
                    let r = self.law.update(&m).map_err(Reject::Law);
                    if let Some(t0) = t0 {
                        compute_ns = Some(monotonic_now_ns().saturating_sub(t0));
                    }
                    r
                };
                rec_verdict = match verdict {
                    Ok(_) => verdict::LAW_OK,
                    Err(Reject::OldSeq) => verdict::OLD_SEQ,
                    Err(Reject::FutureStamp) => verdict::FUTURE_STAMP,
                    Err(Reject::Law(LawError::NonFiniteMeasurement)) => verdict::NON_FINITE_MEASUREMENT,
                    Err(Reject::Law(LawError::AngleOutOfRange)) => verdict::ANGLE_OUT_OF_RANGE,
                    Err(Reject::Law(LawError::RateOutOfRange)) => verdict::RATE_OUT_OF_RANGE,
                    Err(Reject::Law(LawError::NonFiniteCommand)) => verdict::NON_FINITE_COMMAND,
                };
                if verdict.is_ok() || !matches!(verdict, Err(Reject::OldSeq)) {
                    self.last_seq = Some(s.seq);
                }
                match verdict {
                    Ok(cmd) => {
                        self.in_reject = false;
                        if cmd.flags & flags::ALPHA_CLAMPED != 0 {
                            self.counters.alpha_clamps += 1;
                            if !self.in_clamp && event == Event::None {
                                event = Event::AlphaClamp;
                            }
                            self.in_clamp = true;
                        } else {
                            self.in_clamp = false;
                        }
                        row = TraceRow {
                            t_s: s.t_s,
                            x: cmd.x,
                            theta_hat_rad: cmd.theta_hat_rad,
                            u_v: cmd.u_v,
                            alpha_hat: cmd.alpha_hat,
                            cycle,
                            flags: cmd.flags | extra_flags,
                            ..Default::default()
                        };
                        to_publish = Some(CommandSample {
                            answers_seq: s.seq,
                            t_state_ns: s.t_sample_ns,
                            cycle,
                            u_v: cmd.u_v,
                            alpha_hat: cmd.alpha_hat,
                            flags: 0,
                            law_flags: cmd.flags,
                            ..Default::default()
                        });
                    }
                    Err(reason) => {
                        self.counters.rejected_states += 1;
                        self.counters.safe_commands += 1;
                        if !self.in_reject {
                            event = Event::Rejected(reason);
                        }
                        self.in_reject = true;
                        row = TraceRow {
                            t_s: if s.t_s.is_finite() { s.t_s } else { self.last_row.t_s },
                            u_v: turret_law::safe_command(),
                            alpha_hat: self.law.alpha_hat(),
                            cycle,
                            flags: flags::REJECTED_STATE | flags::SAFE_COMMAND | extra_flags,
                            ..self.last_row
                        };
                        to_publish = Some(self.safe(s.seq, s.t_sample_ns, cycle));
                    }
                }
                outcome = Outcome::Answered;
            }
            None => {
                self.counters.stale_inputs += 1;
                extra_flags |= flags::STALE_INPUT;
                if self.watchdog.is_lost() {
                    if let Transition::Lost(cause) = transition {
                        self.counters.peer_losses += 1;
                        event = Event::PeerLoss;
                        if cause == Cause::Death {
                            self.counters.peer_deaths += 1;
                            event = Event::PeerDeath;
                        }
                    }
                    self.counters.safe_commands += 1;
                    extra_flags |= flags::SAFE_COMMAND;
                    to_publish = Some(self.safe(self.last_seq.unwrap_or(0), 0, cycle));
                    outcome = Outcome::PeerLost;
                } else {
                    outcome = Outcome::Stale;
                }
                row = TraceRow {
                    u_v: if self.watchdog.is_lost() { turret_law::safe_command() } else { self.last_u_v },
                    alpha_hat: self.law.alpha_hat(),
                    cycle,
                    flags: extra_flags,
                    ..self.last_row
                };
            }
        }

        let mut response_ns = None;
        if let Some(cmd) = to_publish {
            match publish(publisher, cmd) {
                Some(t_pub) => {
                    self.last_u_v = cmd.u_v;
                    if let Some(c) = clock {
                        response_ns = Some(t_pub.saturating_sub(c.t_k_ns));
                        if t_pub >= c.t_k_ns + c.period_ns {
                            self.counters.deadline_misses += 1;
                            row.flags |= flags::DEADLINE_MISS;
                        }
                    }
                }
                None => self.counters.publish_failures += 1,
            }
        }

        if let Some(c) = clock {
            row.wake_latency_ns = Some(c.wake_ns.saturating_sub(c.release_ns));
            row.compute_ns = compute_ns;
            row.response_ns = response_ns;
            row.state_age_ns = state_age_ns;
            row.round_trip_ns = round_trip_ns;
            row.plant_wake_ns = plant_wake_ns;
        }
        // Keep the last good row's model data for the rows of cycles without a usable state.
        let mut keep = row;
        keep.flags = 0;
        self.last_row = keep;

        let input = CycleRecord {
            cycle,
            input: rec_input | watchdog_bits,
            verdict: rec_verdict,
            flags: row.flags,
            seq: rec_seq,
            change_id: 0,
            schedule_set,
            measurement: rec_m,
            alpha_hat_start,
            u_v: row.u_v,
            alpha_hat_end: self.law.alpha_hat(),
        };
        let record = Record { row, t_ns: clock.map_or(0, |c| c.release_ns), event, input };
        if ring.push(record).is_err() {
            self.counters.lost_records += 1;
        }
        outcome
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
