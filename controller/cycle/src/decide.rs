//! The decisions of the controller's cycle, as a pure core: which state the cycle uses, whether it is admitted
//! (sequence number, stamp), what the watchdog's period records, the law's or the safe command and the trace row
//! that goes with it, the counters, the one event of the cycle and the replay record.
//!
//! No port, clock, ring or file here: [`crate::CycleCore`] runs these steps in their order and the shells (the
//! controller's, replay's, `turret sim`'s) poll, read the clock, publish and push the record. That keeps the
//! decisions under fast unit tests and mutation testing (benches/scripts/mutants.sh, group `cycle`).

use iceoryx2::port::ReceiveError;
use ipc_types::{CommandSample, StateSample, command_flags, state_flags};
use nix::errno::Errno;
use turret_config::CycleFaults;
use turret_law::{Command, LawError, flags};
use turret_os::watchdog::{self, Cause, Transition, Watchdog};
use turret_telemetry::TraceRow;
use turret_telemetry::inputs::{CycleRecord, Verdict, input};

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
    /// The plant diverged: a state flagged DIVERGED, its last finite one after `step` periods, answered with
    /// the safe command; the run ends.
    PlantDiverged {
        step: u64,
    },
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
    /// States flagged DIVERGED answered (the first ends the run, so 0 or 1).
    pub plant_divergences: u64,
}

/// Timing of one clocked cycle (None in lock-step).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Clocked {
    /// Grid tick t_k of the state this cycle answers, ns.
    pub t_k_ns: u64,
    pub period_ns: u64,
    /// The command is late from this instant on (the plant no longer latches it for its period): t_(k+1)
    /// under next-period timing, t_k + `rt.same_period_deadline_frac` T under same-period timing.
    pub deadline_ns: u64,
    pub release_ns: u64,
    pub wake_ns: u64,
    pub skipped: u64,
    /// clock_nanosleep failed waiting for this release.
    pub sleep_error: Option<Errno>,
}

impl Clocked {
    /// The grid index k of the state this cycle answers (the contract's `seq = k`).
    #[inline]
    pub fn grid_tick(&self) -> u64 {
        self.t_k_ns / self.period_ns
    }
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
    /// The plant flagged its state DIVERGED: the safe command went out, the run ends (END_OF_RUN).
    PlantDiverged,
}

/// What the watchdog step decided: the state to use (None when none came or the plant is dead) and the
/// watchdog's transition.
#[derive(Debug, Clone, Copy)]
pub struct Watch {
    pub newest: Option<StateSample>,
    pub transition: Transition,
}

/// What the steps of one cycle add up: its index, the one event it reports, extra trace flags, and what the
/// replay record needs of the steps (input kind with the watchdog's bits, verdict, the state's sequence number
/// and measurement, the changes applied at the boundary, alpha-hat at the start).
#[derive(Debug, Clone, Copy)]
pub struct Step {
    pub cycle: u64,
    pub event: Event,
    pub flags: u32,
    pub input: u8,
    pub verdict: Verdict,
    pub seq: u64,
    pub measurement: [f64; 11],
    pub schedule_set: u32,
    pub change_id: u32,
    pub alpha_hat_start: f64,
    /// A drawn stall (lock-step faults): the cycle did not run, so it is no stale input.
    pub stall: bool,
    /// A drawn late command (lock-step faults): published, but flagged DEADLINE_MISS.
    pub late: bool,
}

impl Step {
    /// Cycle `cycle` before any step, under its drawn faults.
    pub fn new(cycle: u64, fault: &CycleFaults) -> Step {
        Step {
            cycle,
            event: Event::None,
            flags: 0,
            input: input::NONE,
            verdict: Verdict::NoState,
            seq: 0,
            measurement: [0.0; 11],
            schedule_set: 0,
            change_id: 0,
            alpha_hat_start: 0.0,
            stall: fault.stall,
            late: fault.late_command,
        }
    }
}

#[inline]
pub fn wake_latency_ns(c: &Clocked) -> u64 {
    c.wake_ns.saturating_sub(c.release_ns)
}

/// Whether the cycle ran on time (its period is evidence of the plant's silence); lock-step has no clock and
/// is always on time.
#[inline]
pub fn on_time(clock: Option<Clocked>) -> bool {
    clock.is_none_or(|c| watchdog::on_time(c.skipped, wake_latency_ns(&c), c.period_ns))
}

/// A drawn drop or stall is a cycle whose command reaches no plant (as in `turret sim`).
#[inline]
pub fn reaches_plant(fault: &CycleFaults) -> bool {
    !(fault.drop_state || fault.stall)
}

/// A state stamped after the instant it was polled (only a clocked cycle polls at a known instant).
#[inline]
pub fn stamped_after_poll(t_poll_ns: Option<u64>, t_sample_ns: u64) -> bool {
    t_poll_ns.is_some_and(|t| t_sample_ns > t)
}

/// A state the plant flagged DIVERGED (its last finite state), with a new sequence number: the cycle answers it
/// with the safe command and ends the run. A repeated one is just an old sequence number.
#[inline]
pub fn is_divergence(last_seq: Option<u64>, s: &StateSample) -> bool {
    s.flags & state_flags::DIVERGED != 0 && last_seq.is_none_or(|l| s.seq > l)
}

/// The cycle's own checks of a state before the law's: a new sequence number, not stamped after the poll.
#[inline]
pub fn validate(last_seq: Option<u64>, seq: u64, stamped_after_poll: bool) -> Result<(), Reject> {
    if last_seq.is_some_and(|l| seq <= l) {
        Err(Reject::OldSeq)
    } else if stamped_after_poll {
        Err(Reject::FutureStamp)
    } else {
        Ok(())
    }
}

/// The verdict of a state, as the replay record holds it.
pub fn verdict_of(v: &Result<Command, Reject>) -> Verdict {
    match v {
        Ok(_) => Verdict::LawOk,
        Err(Reject::OldSeq) => Verdict::OldSeq,
        Err(Reject::FutureStamp) => Verdict::FutureStamp,
        Err(Reject::Law(LawError::NonFiniteMeasurement)) => Verdict::NonFiniteMeasurement,
        Err(Reject::Law(LawError::AngleOutOfRange)) => Verdict::AngleOutOfRange,
        Err(Reject::Law(LawError::RateOutOfRange)) => Verdict::RateOutOfRange,
        Err(Reject::Law(LawError::NonFiniteCommand)) => Verdict::NonFiniteCommand,
    }
}

/// The timing columns of a clocked cycle's trace row, all of this cycle (a column this cycle did not measure is
/// empty, never the previous row's): wake latency, the law's compute time, the response (publish - t_k), and of
/// the state used its age at the poll, the plant's wake latency and the round trip when the plant marked it valid.
#[inline]
pub fn columns(
    row: &mut TraceRow,
    c: &Clocked,
    t_poll_ns: u64,
    compute_ns: Option<u64>,
    response_ns: Option<u64>,
    state: Option<&StateSample>,
) {
    row.wake_latency_ns = Some(wake_latency_ns(c));
    row.compute_ns = compute_ns;
    row.response_ns = response_ns;
    row.state_age_ns = state.map(|s| t_poll_ns.saturating_sub(s.t_sample_ns));
    row.plant_wake_ns = state.map(|s| s.plant_wake_ns);
    row.round_trip_ns = state.filter(|s| s.flags & state_flags::ROUND_TRIP_VALID != 0).map(|s| s.round_trip_ns);
}

/// The safe command, answering `answers_seq` (stamped `t_state_ns`) in cycle `cycle`.
pub fn safe_command(answers_seq: u64, t_state_ns: u64, cycle: u64, alpha_hat: f64) -> CommandSample {
    // Every field written out (t_publish_ns is stamped at the send): none is left to a default by accident.
    CommandSample {
        answers_seq,
        t_state_ns,
        t_publish_ns: 0,
        cycle,
        u_v: turret_law::safe_command(),
        alpha_hat,
        flags: command_flags::SAFE_COMMAND,
        law_flags: 0,
    }
}

/// The cycle's memory between cycles: the last sequence number admitted or refused on its content, the watchdog,
/// which reported conditions are still on (reported once per run of cycles), the last row's model data and the
/// command the plant holds.
#[derive(Debug, Clone)]
pub struct Core {
    last_seq: Option<u64>,
    watchdog: Watchdog,
    in_reject: bool,
    in_clamp: bool,
    in_receive_error: bool,
    last_row: TraceRow,
    last_u_v: [f64; 2],
}

impl Core {
    pub fn new(watchdog_periods: u32) -> Self {
        Self {
            last_seq: None,
            watchdog: Watchdog::new(watchdog_periods),
            in_reject: false,
            in_clamp: false,
            in_receive_error: false,
            last_row: TraceRow::default(),
            last_u_v: [0.0; 2],
        }
    }

    pub fn last_seq(&self) -> Option<u64> {
        self.last_seq
    }

    /// The longest silence of the plant seen while it was not lost, periods.
    pub fn longest_silence(&self) -> u32 {
        self.watchdog.longest_silence()
    }

    /// A live change of the watchdog's window.
    pub fn set_window(&mut self, watchdog_periods: u32) {
        self.watchdog.set_window(watchdog_periods);
    }

    /// Watchdog: the plant's death at once; its silence only over cycles this controller ran on time. The last
    /// samples of a dead plant are not used. Records the watchdog's two inputs besides the state, so that replay
    /// runs the same watchdog.
    #[inline]
    pub fn watch(&mut self, newest: Option<StateSample>, on_time: bool, peer_dead: bool, acc: &mut Step) -> Watch {
        let newest = if peer_dead { None } else { newest };
        let transition = self.watchdog.period(newest.is_some(), on_time, peer_dead);
        acc.input |= (if on_time { 0 } else { input::OWNER_LATE }) | (if peer_dead { input::PEER_DEAD } else { 0 });
        Watch { newest, transition }
    }

    /// The loop's own faults of this cycle: a drawn stall (lock-step), releases skipped after an overrun, a
    /// failed sleep (the last one found is the cycle's event).
    #[inline]
    pub fn loop_faults(stall: bool, clock: Option<Clocked>, counters: &mut Counters, acc: &mut Step) {
        if stall {
            counters.overrun_skips += 1;
            acc.flags |= flags::OVERRUN_SKIPPED;
        }
        let Some(c) = clock else { return };
        if c.skipped > 0 {
            counters.overrun_skips += c.skipped;
            acc.flags |= flags::OVERRUN_SKIPPED;
            acc.event = Event::Overrun(c.skipped);
        }
        if let Some(e) = c.sleep_error {
            counters.clock_faults += 1;
            acc.event = Event::SleepFailed(e);
        }
    }

    /// A failed receive is counted every cycle it lasts, reported once (unless the cycle has its event).
    #[inline]
    pub fn receive_fault(&mut self, error: Option<ReceiveError>, counters: &mut Counters, acc: &mut Step) {
        match error {
            Some(e) => {
                counters.receive_errors += 1;
                if !self.in_receive_error && acc.event == Event::None {
                    acc.event = Event::ReceiveFailed(e);
                }
                self.in_receive_error = true;
            }
            None => self.in_receive_error = false,
        }
    }

    /// A fresh state's part of the replay record: its kind (stamped after the poll or not), seq, measurement.
    #[inline]
    pub fn state_input(s: &StateSample, stamped_after_poll: bool, acc: &mut Step) {
        acc.input |= if stamped_after_poll { input::FUTURE_STATE } else { input::STATE };
        acc.seq = s.seq;
        acc.measurement = s.measurement().to_fields();
    }

    /// What answers fresh state `s` given its `verdict` (the cycle's checks, then the law's): the law's command,
    /// or the safe one for a refused state. `alpha_hat`: the law's after the verdict; `transition`: the
    /// watchdog's of this cycle (the plant back after a loss is reported unless the answer has its own event).
    #[inline]
    pub fn answer(
        &mut self,
        s: &StateSample,
        verdict: Result<Command, Reject>,
        alpha_hat: f64,
        transition: Transition,
        counters: &mut Counters,
        acc: &mut Step,
    ) -> (TraceRow, CommandSample) {
        if transition == Transition::Back {
            acc.event = Event::PeerBack;
        }
        acc.verdict = verdict_of(&verdict);
        if !matches!(verdict, Err(Reject::OldSeq)) {
            self.last_seq = Some(s.seq);
        }
        let (mut row, cmd) = match verdict {
            Ok(cmd) => {
                self.in_reject = false;
                if cmd.flags & flags::ALPHA_CLAMPED != 0 {
                    counters.alpha_clamps += 1;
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
                    theta_d_rad: [cmd.reference[0].theta_d_rad, cmd.reference[1].theta_d_rad],
                    theta_d_dot_rad_s: [cmd.reference[0].theta_d_dot_rad_s, cmd.reference[1].theta_d_dot_rad_s],
                    theta_d_ddot_rad_s2: [cmd.reference[0].theta_d_ddot_rad_s2, cmd.reference[1].theta_d_ddot_rad_s2],
                    ..Default::default()
                };
                let out = CommandSample {
                    answers_seq: s.seq,
                    t_state_ns: s.t_sample_ns,
                    t_publish_ns: 0,
                    cycle: acc.cycle,
                    u_v: cmd.u_v,
                    alpha_hat: cmd.alpha_hat,
                    flags: 0,
                    law_flags: cmd.flags,
                };
                (row, out)
            }
            Err(reason) => {
                counters.rejected_states += 1;
                counters.safe_commands += 1;
                if !self.in_reject {
                    acc.event = Event::Rejected(reason);
                }
                self.in_reject = true;
                let row = TraceRow {
                    t_s: if s.t_s.is_finite() { s.t_s } else { self.last_row.t_s },
                    u_v: turret_law::safe_command(),
                    alpha_hat,
                    cycle: acc.cycle,
                    flags: flags::REJECTED_STATE | flags::SAFE_COMMAND | acc.flags,
                    ..self.last_row
                };
                (row, safe_command(s.seq, s.t_sample_ns, acc.cycle, alpha_hat))
            }
        };
        if acc.late {
            counters.deadline_misses += 1;
            row.flags |= flags::DEADLINE_MISS;
        }
        (row, cmd)
    }

    /// The plant's last finite state flagged DIVERGED: the law is not run on it, the safe command answers it,
    /// counted (plant_divergences, safe_commands) and reported once; the row keeps the last row's model data at
    /// the state's model time. The replay record names the state (kind DIVERGED_STATE) and the verdict.
    #[inline]
    pub fn diverged(
        &mut self,
        s: &StateSample,
        alpha_hat: f64,
        counters: &mut Counters,
        acc: &mut Step,
    ) -> (TraceRow, CommandSample) {
        acc.input |= input::DIVERGED_STATE;
        acc.seq = s.seq;
        acc.measurement = s.measurement().to_fields();
        acc.verdict = Verdict::PlantDiverged;
        acc.event = Event::PlantDiverged { step: s.step };
        self.last_seq = Some(s.seq);
        counters.plant_divergences += 1;
        counters.safe_commands += 1;
        let row = TraceRow {
            // A plant that breaks the contract (a DIVERGED state with NaN) still ends the run, with a finite row.
            t_s: if s.t_s.is_finite() { s.t_s } else { self.last_row.t_s },
            u_v: turret_law::safe_command(),
            alpha_hat,
            cycle: acc.cycle,
            flags: flags::SAFE_COMMAND | acc.flags,
            ..self.last_row
        };
        (row, safe_command(s.seq, s.t_sample_ns, acc.cycle, alpha_hat))
    }

    /// No fresh state: the plant holds the last command, or after the watchdog's window the safe command.
    /// `alpha_hat`: the law's (not updated this cycle).
    #[inline]
    pub fn stale(
        &mut self,
        transition: Transition,
        alpha_hat: f64,
        counters: &mut Counters,
        acc: &mut Step,
    ) -> (TraceRow, Option<CommandSample>, Outcome) {
        if !acc.stall {
            counters.stale_inputs += 1;
            acc.flags |= flags::STALE_INPUT;
        }
        let lost = self.watchdog.is_lost();
        let (publish, outcome) = if lost {
            if let Transition::Lost(cause) = transition {
                counters.peer_losses += 1;
                acc.event = Event::PeerLoss;
                if cause == Cause::Death {
                    counters.peer_deaths += 1;
                    acc.event = Event::PeerDeath;
                }
            }
            counters.safe_commands += 1;
            acc.flags |= flags::SAFE_COMMAND;
            (Some(safe_command(self.last_seq.unwrap_or(0), 0, acc.cycle, alpha_hat)), Outcome::PeerLost)
        } else {
            (None, Outcome::Stale)
        };
        let row = TraceRow {
            u_v: if lost { turret_law::safe_command() } else { self.last_u_v },
            alpha_hat,
            cycle: acc.cycle,
            flags: acc.flags,
            ..self.last_row
        };
        (row, publish, outcome)
    }

    /// The publish of `cmd` ended at `t_publish_ns` (None: it failed). A sent command is the one the plant
    /// holds; when clocked it is late from the cycle's deadline on. Returns the response time (publish - t_k) when
    /// clocked.
    #[inline]
    pub fn published(
        &mut self,
        cmd: &CommandSample,
        t_publish_ns: Option<u64>,
        clock: Option<Clocked>,
        counters: &mut Counters,
        row: &mut TraceRow,
    ) -> Option<u64> {
        let Some(t_pub) = t_publish_ns else {
            counters.publish_failures += 1;
            return None;
        };
        self.last_u_v = cmd.u_v;
        let c = clock?;
        if t_pub >= c.deadline_ns {
            counters.deadline_misses += 1;
            row.flags |= flags::DEADLINE_MISS;
        }
        Some(t_pub.saturating_sub(c.t_k_ns))
    }

    /// The cycle's record for the writer (trace row, event, replay input); keeps the row's model data for the
    /// rows of cycles without a usable state (both rows built from it set their own flags and cycle).
    /// `alpha_hat_end`: the law's after the cycle.
    #[inline]
    pub fn record(&mut self, row: TraceRow, acc: &Step, alpha_hat_end: f64, clock: Option<Clocked>) -> Record {
        self.last_row = row;
        let input = CycleRecord {
            cycle: acc.cycle,
            input: acc.input,
            verdict: acc.verdict.code(),
            flags: row.flags,
            seq: acc.seq,
            change_id: acc.change_id,
            schedule_set: acc.schedule_set,
            measurement: acc.measurement,
            alpha_hat_start: acc.alpha_hat_start,
            u_v: row.u_v,
            alpha_hat_end,
        };
        Record { row, t_ns: clock.map_or(0, |c| c.release_ns), event: acc.event, input }
    }

    /// The last command of a run after `cycles` cycles: safe, flagged END_OF_RUN (the plant stops on it) or not
    /// (signal stop).
    pub fn final_command(&self, cycles: u64, alpha_hat: f64, end_of_run: bool) -> CommandSample {
        let mut c = safe_command(self.last_seq.unwrap_or(0), 0, cycles, alpha_hat);
        if end_of_run {
            c.flags |= command_flags::END_OF_RUN;
        }
        c
    }
}

#[cfg(test)]
mod tests {
    //! Each test writes its expectation out by hand (tables of inputs and verdicts, the watchdog's rule, the
    //! fields a command must carry), never by calling the code under test a second time.
    use super::*;
    use turret_law::flags as f;

    const PERIOD_NS: u64 = 1_000_000;

    fn state(seq: u64, t_sample_ns: u64, t_s: f64) -> StateSample {
        StateSample {
            seq,
            step: seq,
            t_sample_ns,
            t_s,
            theta_rad: [1.0, 2.0],
            theta_dot_rad_s: [3.0, 4.0],
            theta_bar_rad: [5.0, 6.0],
            theta_bar_dot_rad_s: [7.0, 8.0],
            theta_bar_ddot_rad_s2: [9.0, 10.0],
            plant_wake_ns: 4321,
            round_trip_ns: 777,
            ..Default::default()
        }
    }

    fn law_command(u_v: [f64; 2], alpha_hat: f64, flags: u32) -> Command {
        Command { u_v, alpha_hat, x: [0.1, 0.2, 0.3, 0.4], theta_hat_rad: [0.5, 0.6], flags, ..Default::default() }
    }

    fn clocked(release_ns: u64, wake_ns: u64, skipped: u64) -> Clocked {
        Clocked {
            t_k_ns: release_ns,
            period_ns: PERIOD_NS,
            deadline_ns: release_ns + PERIOD_NS,
            release_ns,
            wake_ns,
            skipped,
            sleep_error: None,
        }
    }

    fn step(cycle: u64) -> Step {
        Step::new(cycle, &CycleFaults::default())
    }

    #[test]
    fn a_state_is_admitted_only_with_a_sequence_number_above_the_last_and_a_stamp_not_after_the_poll() {
        use Reject::{FutureStamp, OldSeq};
        // (last seq seen, seq, stamped after the poll) -> verdict; an old seq is named before a future stamp.
        type Admission = (Option<u64>, u64, bool, Result<(), Reject>);
        let table: [Admission; 12] = [
            (None, 0, false, Ok(())),
            (None, 0, true, Err(FutureStamp)),
            (None, u64::MAX, false, Ok(())),
            (Some(0), 0, false, Err(OldSeq)),
            (Some(0), 1, false, Ok(())),
            (Some(5), 4, false, Err(OldSeq)),
            (Some(5), 5, false, Err(OldSeq)),
            (Some(5), 6, false, Ok(())),
            (Some(5), 5, true, Err(OldSeq)),
            (Some(5), 6, true, Err(FutureStamp)),
            (Some(5), 100, false, Ok(())),
            (Some(u64::MAX), u64::MAX, false, Err(OldSeq)),
        ];
        for (last, seq, future, want) in table {
            assert_eq!(validate(last, seq, future), want, "last {last:?}, seq {seq}, stamped after poll {future}");
        }
    }

    #[test]
    fn a_stamp_is_after_the_poll_only_when_strictly_later_than_a_clocked_poll() {
        // (poll instant, sample stamp) -> stamped after the poll; lock-step (no poll instant) never is.
        let table = [
            (None, 0, false),
            (None, u64::MAX, false),
            (Some(100), 0, false),
            (Some(100), 99, false),
            (Some(100), 100, false),
            (Some(100), 101, true),
            (Some(0), u64::MAX, true),
        ];
        for (t_poll, t_sample, want) in table {
            assert_eq!(stamped_after_poll(t_poll, t_sample), want, "poll {t_poll:?}, stamp {t_sample}");
        }
    }

    #[test]
    fn each_verdict_has_its_own_replay_code() {
        // inputs.bin's verdict numbers (telemetry/src/inputs.rs, `verdict`), written out.
        let table: [(Result<Command, Reject>, u8); 7] = [
            (Ok(Command::default()), 0),
            (Err(Reject::Law(LawError::NonFiniteMeasurement)), 1),
            (Err(Reject::Law(LawError::AngleOutOfRange)), 2),
            (Err(Reject::Law(LawError::RateOutOfRange)), 3),
            (Err(Reject::Law(LawError::NonFiniteCommand)), 4),
            (Err(Reject::OldSeq), 5),
            (Err(Reject::FutureStamp), 6),
        ];
        for (v, code) in table {
            assert_eq!(verdict_of(&v).code(), code, "{v:?}");
        }
        assert_eq!(step(0).verdict.code(), 7, "a cycle without a state is NO_STATE until a state is judged");
    }

    #[test]
    fn a_rejection_names_what_was_wrong() {
        assert_eq!(Reject::OldSeq.to_string(), "repeated or old sequence number");
        assert_eq!(Reject::FutureStamp.to_string(), "time stamp from the future");
        for e in [
            LawError::NonFiniteMeasurement,
            LawError::AngleOutOfRange,
            LawError::RateOutOfRange,
            LawError::NonFiniteCommand,
        ] {
            assert_eq!(Reject::Law(e).to_string(), e.to_string(), "the law's own words");
        }
    }

    #[test]
    fn a_cycle_is_on_time_when_it_skipped_no_release_and_woke_within_half_a_period() {
        // The watchdog's evidence rule written out: skipped == 0 and wake - release < period / 2.
        let r = 7_000_000;
        let table = [
            (clocked(r, r, 0), true),
            (clocked(r, r + 499_999, 0), true),
            (clocked(r, r + 500_000, 0), false),
            (clocked(r, r + 3_000_000, 0), false),
            (clocked(r, r, 1), false),
            // A wake stamped before its release (clock granularity) is no latency, not a huge one.
            (clocked(r, r - 5, 0), true),
        ];
        for (c, want) in table {
            assert_eq!(on_time(Some(c)), want, "{c:?}");
        }
        assert!(on_time(None), "lock-step has no clock: every cycle is evidence");
        assert_eq!(wake_latency_ns(&clocked(r, r + 250, 0)), 250);
        assert_eq!(wake_latency_ns(&clocked(r, r - 250, 0)), 0);
    }

    #[test]
    fn only_a_drawn_drop_or_stall_keeps_the_command_off_the_wire() {
        let table = [
            ((false, false, false), true),
            ((false, true, false), true),
            ((true, false, false), false),
            ((false, false, true), false),
            ((true, false, true), false),
        ];
        for ((drop_state, late_command, stall), want) in table {
            let fault = CycleFaults { drop_state, late_command, stall };
            assert_eq!(reaches_plant(&fault), want, "{fault:?}");
        }
    }

    #[test]
    fn a_dead_plant_s_last_state_is_not_used_and_the_watchdog_s_inputs_are_recorded() {
        // (on time, peer dead) -> the state used, the record's watchdog bits (inputs.bin v2: 0x40 owner late,
        // 0x80 peer dead).
        let table = [((true, false), true, 0x00), ((false, false), true, 0x40), ((true, true), false, 0x80)];
        for ((on_time, dead), used, bits) in table {
            let mut core = Core::new(3);
            let mut acc = step(0);
            let w = core.watch(Some(state(1, 0, 0.0)), on_time, dead, &mut acc);
            assert_eq!(w.newest.is_some(), used, "on time {on_time}, dead {dead}");
            assert_eq!(acc.input, bits, "on time {on_time}, dead {dead}");
        }
        let mut core = Core::new(3);
        let mut acc = step(0);
        let w = core.watch(Some(state(1, 0, 0.0)), false, true, &mut acc);
        assert_eq!((w.newest.is_none(), w.transition, acc.input), (true, Transition::Lost(Cause::Death), 0xc0));
    }

    /// One cycle through the core as the shell runs it, with no clock: the state (or none), peer dead or not,
    /// on time or not, the law's answer when a state is admitted. Returns the row, what was sent, the outcome
    /// and the step.
    fn cycle(
        core: &mut Core,
        counters: &mut Counters,
        s: Option<StateSample>,
        on_time: bool,
        law: Result<Command, Reject>,
    ) -> (TraceRow, Option<CommandSample>, Outcome, Step) {
        let mut acc = step(counters.cycles);
        let w = core.watch(s, on_time, false, &mut acc);
        counters.cycles += 1;
        let (mut row, cmd, outcome) = match w.newest {
            Some(s) => {
                Core::state_input(&s, false, &mut acc);
                let v = validate(core.last_seq(), s.seq, false).and(law);
                let (row, cmd) = core.answer(&s, v, 1.25, w.transition, counters, &mut acc);
                (row, Some(cmd), Outcome::Answered)
            }
            None => core.stale(w.transition, 1.25, counters, &mut acc),
        };
        if let Some(c) = cmd {
            core.published(&c, Some(10), None, counters, &mut row);
        }
        core.record(row, &acc, 1.25, None);
        (row, cmd, outcome, acc)
    }

    #[test]
    fn silence_over_the_window_of_on_time_cycles_is_a_peer_loss_and_safe_commands_follow_until_a_state() {
        // The watchdog's rule written out for a window of 3: a cycle without a state counts as evidence when it
        // and the cycle before it ran on time; the loss is the third such cycle since the last state, reported
        // once; every lost cycle sends the safe command answering the last seq seen; a state ends the loss.
        let (mut core, mut counters) = (Core::new(3), Counters::default());
        let ok = Ok(law_command([1.5, -2.5], 0.5, 0));
        let (_, cmd, outcome, _) = cycle(&mut core, &mut counters, Some(state(41, 0, 0.041)), true, ok);
        assert_eq!((outcome, cmd.map(|c| c.u_v)), (Outcome::Answered, Some([1.5, -2.5])));
        // (on time, outcome, event, safe command sent)
        let silent = [
            (true, Outcome::Stale, Event::None, false),       // evidence 1
            (false, Outcome::Stale, Event::None, false),      // late: no evidence
            (true, Outcome::Stale, Event::None, false),       // after a late one: no evidence
            (true, Outcome::Stale, Event::None, false),       // evidence 2
            (true, Outcome::PeerLost, Event::PeerLoss, true), // evidence 3: lost
            (true, Outcome::PeerLost, Event::None, true),
            (false, Outcome::PeerLost, Event::None, true),
        ];
        for (i, (on_time, want_outcome, want_event, safe)) in silent.into_iter().enumerate() {
            let (row, cmd, outcome, acc) = cycle(&mut core, &mut counters, None, on_time, ok);
            assert_eq!((outcome, acc.event, cmd.is_some()), (want_outcome, want_event, safe), "silent cycle {i}");
            assert_eq!(acc.verdict, Verdict::NoState, "no state judged");
            if safe {
                let c = cmd.unwrap();
                assert_eq!((c.answers_seq, c.t_state_ns, c.cycle, c.u_v), (41, 0, 1 + i as u64, [0.0, 0.0]));
                assert_eq!((c.flags, c.alpha_hat), (command_flags::SAFE_COMMAND, 1.25));
                assert_eq!(row.flags, f::STALE_INPUT | f::SAFE_COMMAND);
                assert_eq!(row.u_v, [0.0, 0.0]);
            } else {
                assert_eq!(row.flags, f::STALE_INPUT);
                assert_eq!(row.u_v, [1.5, -2.5], "the plant holds the last command");
            }
        }
        assert_eq!(core.longest_silence(), 3, "the evidence run that reached the window");
        let want = Counters { cycles: 8, stale_inputs: 7, safe_commands: 3, peer_losses: 1, ..Default::default() };
        assert_eq!(counters, want);
        // A state ends the loss: the plant is back, the law answers.
        let (_, cmd, outcome, acc) = cycle(&mut core, &mut counters, Some(state(49, 0, 0.049)), true, ok);
        assert_eq!((outcome, acc.event, cmd.unwrap().answers_seq), (Outcome::Answered, Event::PeerBack, 49));
    }

    #[test]
    fn a_live_window_takes_effect_at_once() {
        let (mut core, mut counters) = (Core::new(50), Counters::default());
        core.set_window(1);
        let (_, _, outcome, acc) = cycle(&mut core, &mut counters, None, true, Ok(Command::default()));
        assert_eq!((outcome, acc.event), (Outcome::PeerLost, Event::PeerLoss), "one silent cycle is the window");
    }

    #[test]
    fn the_plant_s_death_is_a_loss_at_once_counted_as_a_death() {
        let (mut core, mut counters) = (Core::new(50), Counters::default());
        cycle(&mut core, &mut counters, Some(state(12, 0, 0.012)), true, Ok(law_command([3.0, 4.0], 0.5, 0)));
        for i in 0..2 {
            let mut acc = step(1 + i);
            let w = core.watch(Some(state(13 + i, 0, 0.0)), true, true, &mut acc);
            let (row, cmd, outcome) = core.stale(w.transition, 0.75, &mut counters, &mut acc);
            let want_event = if i == 0 { Event::PeerDeath } else { Event::None };
            assert_eq!((outcome, acc.event), (Outcome::PeerLost, want_event), "dead cycle {i}");
            let c = cmd.unwrap();
            assert_eq!((c.answers_seq, c.u_v, c.flags, c.alpha_hat), (12, [0.0; 2], command_flags::SAFE_COMMAND, 0.75));
            assert_eq!((row.u_v, row.alpha_hat, row.cycle), ([0.0; 2], 0.75, 1 + i));
        }
        assert_eq!(
            counters,
            Counters {
                cycles: 1,
                stale_inputs: 2,
                safe_commands: 2,
                peer_losses: 1,
                peer_deaths: 1,
                ..Default::default()
            }
        );
    }

    #[test]
    fn a_stale_cycle_holds_the_last_sent_command_and_a_stalled_one_is_not_stale() {
        let (mut core, mut counters) = (Core::new(5), Counters::default());
        let s = state(1, 0, 0.001);
        cycle(&mut core, &mut counters, Some(s), true, Ok(law_command([1.5, -2.5], 0.5, f::SATURATED)));
        // A command whose publish failed is not the one the plant holds.
        let mut acc = step(1);
        Core::state_input(&state(2, 0, 0.002), false, &mut acc);
        let (mut row, cmd) = core.answer(
            &state(2, 0, 0.002),
            Ok(law_command([9.0, 9.0], 0.5, 0)),
            0.5,
            Transition::None,
            &mut counters,
            &mut acc,
        );
        assert_eq!(core.published(&cmd, None, None, &mut counters, &mut row), None);
        assert_eq!(counters.publish_failures, 1);
        core.record(row, &acc, 0.5, None);

        let mut acc = step(2);
        let (row, cmd, outcome) = core.stale(Transition::None, 0.625, &mut counters, &mut acc);
        assert_eq!((cmd.is_none(), outcome), (true, Outcome::Stale));
        assert_eq!(row.u_v, [1.5, -2.5]);
        // The row keeps the last row's model data, with this cycle's own flags only.
        assert_eq!((row.t_s, row.x, row.theta_hat_rad), (0.002, [0.1, 0.2, 0.3, 0.4], [0.5, 0.6]));
        assert_eq!((row.alpha_hat, row.cycle, row.flags), (0.625, 2, f::STALE_INPUT));
        assert_eq!(counters.stale_inputs, 1);

        let mut stalled = Step::new(3, &CycleFaults { stall: true, ..Default::default() });
        let (row, cmd, outcome) = core.stale(Transition::None, 0.625, &mut counters, &mut stalled);
        assert_eq!((cmd.is_none(), outcome, row.flags), (true, Outcome::Stale, 0));
        assert_eq!(counters.stale_inputs, 1, "a stalled cycle did not run: it is no stale input");
    }

    #[test]
    fn a_law_command_answers_its_state_and_carries_the_law_s_values() {
        let (mut core, mut counters) = (Core::new(5), Counters::default());
        let s = state(7, 123_456, 0.007);
        let mut acc = step(3);
        acc.flags = f::OVERRUN_SKIPPED;
        let cmd = law_command([1.5, -2.5], 0.5, f::GAIN_CAPPED);
        let (row, out) = core.answer(&s, Ok(cmd), 9.0, Transition::None, &mut counters, &mut acc);
        let want_row = TraceRow {
            t_s: 0.007,
            x: [0.1, 0.2, 0.3, 0.4],
            theta_hat_rad: [0.5, 0.6],
            u_v: [1.5, -2.5],
            alpha_hat: 0.5,
            cycle: 3,
            flags: f::GAIN_CAPPED | f::OVERRUN_SKIPPED,
            ..Default::default()
        };
        assert_eq!(row, want_row);
        let want = CommandSample {
            answers_seq: 7,
            t_state_ns: 123_456,
            t_publish_ns: 0,
            cycle: 3,
            u_v: [1.5, -2.5],
            alpha_hat: 0.5,
            flags: 0,
            law_flags: f::GAIN_CAPPED,
        };
        assert_eq!(out, want);
        assert_eq!((acc.verdict, acc.event, core.last_seq()), (Verdict::LawOk, Event::None, Some(7)));
        assert_eq!(counters, Counters::default());
    }

    #[test]
    fn a_refused_state_gets_the_safe_command_and_keeps_the_last_row_s_model_data() {
        let (mut core, mut counters) = (Core::new(5), Counters::default());
        cycle(&mut core, &mut counters, Some(state(1, 0, 0.001)), true, Ok(law_command([1.5, -2.5], 0.5, 0)));
        let counted = counters;
        // (seq, t_s of the state, why refused) -> the row's t_s, the last seq after.
        let nan = Reject::Law(LawError::NonFiniteMeasurement);
        let table = [
            (8, f64::NAN, nan, 0.001_f64, Some(8)),
            (9, 0.009, Reject::Law(LawError::AngleOutOfRange), 0.009, Some(9)),
            (9, 0.0095, Reject::OldSeq, 0.0095, Some(9)),
            (10, f64::INFINITY, Reject::FutureStamp, 0.0095, Some(10)),
        ];
        for (k, (seq, t_s, why, want_t_s, want_last)) in table.into_iter().enumerate() {
            let s = state(seq, 5_000 + seq, t_s);
            let mut acc = step(1 + k as u64);
            acc.flags = f::OVERRUN_SKIPPED;
            let (row, out) = core.answer(&s, Err(why), 0.75, Transition::None, &mut counters, &mut acc);
            assert_eq!(row.t_s.to_bits(), want_t_s.to_bits(), "{why:?}: a t_s that is not finite is the last row's");
            assert_eq!((row.x, row.theta_hat_rad), ([0.1, 0.2, 0.3, 0.4], [0.5, 0.6]), "{why:?}");
            assert_eq!((row.u_v, row.alpha_hat, row.cycle), ([0.0; 2], 0.75, 1 + k as u64), "{why:?}");
            assert_eq!(row.flags, f::REJECTED_STATE | f::SAFE_COMMAND | f::OVERRUN_SKIPPED, "{why:?}");
            let want = CommandSample {
                answers_seq: seq,
                t_state_ns: 5_000 + seq,
                t_publish_ns: 0,
                cycle: 1 + k as u64,
                u_v: [0.0; 2],
                alpha_hat: 0.75,
                flags: command_flags::SAFE_COMMAND,
                law_flags: 0,
            };
            assert_eq!(out, want, "{why:?}");
            assert_eq!(core.last_seq(), want_last, "{why:?}: only an old seq leaves the last seq as it was");
            core.record(row, &acc, 0.75, None);
        }
        let want = Counters { rejected_states: 4, safe_commands: 4, ..counted };
        assert_eq!(counters, want);
    }

    #[test]
    fn only_a_new_state_flagged_diverged_is_the_plant_s_divergence() {
        let diverged = |seq: u64| StateSample { flags: state_flags::DIVERGED, ..state(seq, 0, 0.0) };
        // (last seq, state) -> a divergence: a new seq with the flag; a repeated one is just an old seq.
        assert!(is_divergence(None, &diverged(0)));
        assert!(is_divergence(Some(4), &diverged(5)));
        assert!(!is_divergence(Some(5), &diverged(5)));
        assert!(!is_divergence(Some(4), &state(5, 0, 0.0)));
        let safe_applied = StateSample { flags: state_flags::SAFE_APPLIED, ..state(5, 0, 0.0) };
        assert!(!is_divergence(Some(4), &safe_applied), "the plant's watchdog is not a divergence");
    }

    #[test]
    fn the_diverged_state_gets_the_safe_command_a_typed_event_and_the_last_row_s_model_data() {
        let (mut core, mut counters) = (Core::new(5), Counters::default());
        cycle(&mut core, &mut counters, Some(state(1, 0, 0.001)), true, Ok(law_command([1.5, -2.5], 0.5, 0)));
        let counted = counters;
        let s = StateSample { flags: state_flags::DIVERGED | state_flags::SAFE_APPLIED, ..state(2, 7_000, 0.001) };
        let mut acc = step(1);
        acc.flags = f::OVERRUN_SKIPPED;
        let (row, out) = core.diverged(&s, 0.75, &mut counters, &mut acc);
        // The last finite state's model time, the previous row's model data, the safe command, not the law.
        assert_eq!((row.t_s, row.x, row.theta_hat_rad), (0.001, [0.1, 0.2, 0.3, 0.4], [0.5, 0.6]));
        assert_eq!((row.u_v, row.alpha_hat, row.cycle), ([0.0; 2], 0.75, 1));
        assert_eq!(row.flags, f::SAFE_COMMAND | f::OVERRUN_SKIPPED);
        let want = CommandSample {
            answers_seq: 2,
            t_state_ns: 7_000,
            t_publish_ns: 0,
            cycle: 1,
            u_v: [0.0; 2],
            alpha_hat: 0.75,
            flags: command_flags::SAFE_COMMAND,
            law_flags: 0,
        };
        assert_eq!(out, want);
        assert_eq!(acc.event, Event::PlantDiverged { step: 2 });
        assert_eq!((acc.input, acc.verdict, acc.seq), (input::DIVERGED_STATE, Verdict::PlantDiverged, 2));
        assert_eq!(acc.measurement, s.measurement().to_fields(), "replay's record names the state");
        assert_eq!(core.last_seq(), Some(2));
        assert_eq!(counters, Counters { plant_divergences: 1, safe_commands: 1, ..counted });
    }

    #[test]
    fn a_run_of_refused_states_is_reported_once_and_again_after_an_admitted_one() {
        let (mut core, mut counters) = (Core::new(5), Counters::default());
        let bad = Err(Reject::Law(LawError::RateOutOfRange));
        let ok = Ok(law_command([0.0; 2], 0.5, 0));
        // (verdict, event set before by an earlier step) -> the cycle's event: the first refusal of a run is
        // reported even over an earlier step's event.
        let table = [
            (bad, Event::Overrun(2), Event::Rejected(Reject::Law(LawError::RateOutOfRange))),
            (bad, Event::None, Event::None),
            (ok, Event::None, Event::None),
            (bad, Event::None, Event::Rejected(Reject::Law(LawError::RateOutOfRange))),
        ];
        for (k, (v, before, want)) in table.into_iter().enumerate() {
            let mut acc = step(k as u64);
            acc.event = before;
            core.answer(&state(1 + k as u64, 0, 0.0), v, 0.5, Transition::None, &mut counters, &mut acc);
            assert_eq!(acc.event, want, "cycle {k}");
        }
    }

    #[test]
    fn a_run_of_clamped_commands_is_reported_once_unless_the_cycle_has_its_event() {
        let (mut core, mut counters) = (Core::new(5), Counters::default());
        let clamped = law_command([0.0; 2], 0.5, f::ALPHA_CLAMPED | f::SATURATED);
        let free = law_command([0.0; 2], 0.5, f::SATURATED | f::GAIN_CAPPED);
        let table = [
            (clamped, Event::None, Event::AlphaClamp),
            (clamped, Event::None, Event::None),
            (free, Event::None, Event::None),
            (clamped, Event::Overrun(1), Event::Overrun(1)),
            // The run began at the cycle before, reported or not.
            (clamped, Event::None, Event::None),
        ];
        for (k, (cmd, before, want)) in table.into_iter().enumerate() {
            let mut acc = step(k as u64);
            acc.event = before;
            core.answer(&state(1 + k as u64, 0, 0.0), Ok(cmd), 0.5, Transition::None, &mut counters, &mut acc);
            assert_eq!(acc.event, want, "cycle {k}");
        }
        assert_eq!(counters, Counters { alpha_clamps: 4, ..Default::default() });
    }

    #[test]
    fn the_plant_back_after_a_loss_is_reported_unless_the_answer_has_its_own_event() {
        let bad = Reject::Law(LawError::NonFiniteMeasurement);
        let clamped = law_command([0.0; 2], 0.5, f::ALPHA_CLAMPED);
        let table = [
            (Transition::Back, Ok(law_command([0.0; 2], 0.5, 0)), Event::PeerBack),
            (Transition::Back, Ok(clamped), Event::PeerBack),
            (Transition::Back, Err(bad), Event::Rejected(bad)),
            (Transition::None, Ok(law_command([0.0; 2], 0.5, 0)), Event::None),
        ];
        for (transition, v, want) in table {
            let (mut core, mut counters) = (Core::new(5), Counters::default());
            let mut acc = step(0);
            core.answer(&state(1, 0, 0.0), v, 0.5, transition, &mut counters, &mut acc);
            assert_eq!(acc.event, want, "{transition:?} {v:?}");
        }
    }

    #[test]
    fn a_drawn_late_command_is_sent_and_flagged_a_deadline_miss() {
        let late = CycleFaults { late_command: true, ..Default::default() };
        for v in [Ok(law_command([1.0, 2.0], 0.5, 0)), Err(Reject::OldSeq)] {
            let (mut core, mut counters) = (Core::new(5), Counters::default());
            let mut acc = Step::new(0, &late);
            let (row, cmd) = core.answer(&state(1, 0, 0.0), v, 0.5, Transition::None, &mut counters, &mut acc);
            assert_ne!(row.flags & f::DEADLINE_MISS, 0, "{v:?}");
            assert_eq!(cmd.flags & command_flags::END_OF_RUN, 0);
            assert_eq!(counters.deadline_misses, 1, "{v:?}");
        }
        let (mut core, mut counters) = (Core::new(5), Counters::default());
        let (row, _) = core.answer(
            &state(1, 0, 0.0),
            Ok(law_command([1.0, 2.0], 0.5, 0)),
            0.5,
            Transition::None,
            &mut counters,
            &mut step(0),
        );
        assert_eq!((row.flags, counters.deadline_misses), (0, 0), "on time");
    }

    #[test]
    fn a_command_is_late_from_its_deadline_on() {
        let t_k = 5_000_000;
        let c = Clocked {
            t_k_ns: t_k,
            period_ns: PERIOD_NS,
            deadline_ns: t_k + PERIOD_NS,
            release_ns: t_k + 100,
            wake_ns: t_k + 200,
            skipped: 0,
            sleep_error: None,
        };
        // (publish instant) -> (response, deadline missed)
        let table = [
            (t_k + 999_999, 999_999, false),
            (t_k + 1_000_000, 1_000_000, true),
            (t_k + 3_000_000, 3_000_000, true),
            (t_k - 1, 0, false),
        ];
        for (t_pub, response, missed) in table {
            let (mut core, mut counters) = (Core::new(5), Counters::default());
            let mut row = TraceRow::default();
            let cmd = CommandSample { u_v: [2.0, 3.0], ..Default::default() };
            assert_eq!(core.published(&cmd, Some(t_pub), Some(c), &mut counters, &mut row), Some(response), "{t_pub}");
            assert_eq!(
                (row.flags == f::DEADLINE_MISS, counters.deadline_misses),
                (missed, u64::from(missed)),
                "{t_pub}"
            );
        }
        // Same-period timing: late from t_k + the deadline fraction on, the response still counted from t_k.
        let same = Clocked { deadline_ns: t_k + PERIOD_NS / 2, ..c };
        for (t_pub, missed) in [(t_k + 12_000, false), (t_k + PERIOD_NS / 2 - 1, false), (t_k + PERIOD_NS / 2, true)] {
            let (mut core, mut counters) = (Core::new(5), Counters::default());
            let mut row = TraceRow::default();
            let cmd = CommandSample { u_v: [2.0, 3.0], ..Default::default() };
            assert_eq!(core.published(&cmd, Some(t_pub), Some(same), &mut counters, &mut row), Some(t_pub - t_k));
            assert_eq!(counters.deadline_misses, u64::from(missed), "same-period {t_pub}");
        }
        // Lock-step: no deadline, no response time.
        let (mut core, mut counters) = (Core::new(5), Counters::default());
        let mut row = TraceRow::default();
        assert_eq!(core.published(&CommandSample::default(), Some(u64::MAX), None, &mut counters, &mut row), None);
        assert_eq!((row.flags, counters), (0, Counters::default()));
    }

    #[test]
    fn skipped_releases_and_a_failed_sleep_are_counted_and_the_sleep_is_the_event() {
        let r = 9_000_000;
        let failed = Clocked { sleep_error: Some(Errno::EINTR), ..clocked(r, r, 3) };
        // (drawn stall, clock) -> (overrun skips, clock faults, flagged, event)
        let table = [
            (false, None, (0, 0, false, Event::None)),
            (true, None, (1, 0, true, Event::None)),
            (false, Some(clocked(r, r, 0)), (0, 0, false, Event::None)),
            (false, Some(clocked(r, r, 1)), (1, 0, true, Event::Overrun(1))),
            (false, Some(clocked(r, r, 3)), (3, 0, true, Event::Overrun(3))),
            (true, Some(clocked(r, r, 3)), (4, 0, true, Event::Overrun(3))),
            (false, Some(failed), (3, 1, true, Event::SleepFailed(Errno::EINTR))),
            (false, Some(Clocked { skipped: 0, ..failed }), (0, 1, false, Event::SleepFailed(Errno::EINTR))),
        ];
        for (stall, clock, (skips, faults, flagged, event)) in table {
            let mut counters = Counters::default();
            let mut acc = step(0);
            Core::loop_faults(stall, clock, &mut counters, &mut acc);
            assert_eq!(
                counters,
                Counters { overrun_skips: skips, clock_faults: faults, ..Default::default() },
                "{stall} {clock:?}"
            );
            assert_eq!((acc.flags == f::OVERRUN_SKIPPED, acc.event), (flagged, event), "{stall} {clock:?}");
        }
    }

    #[test]
    fn a_failed_receive_is_counted_every_cycle_and_reported_once_per_run() {
        let e = ReceiveError::ExceedsMaxBorrows;
        let (mut core, mut counters) = (Core::new(5), Counters::default());
        // (receive error, event of an earlier step) -> event
        let table = [
            (Some(e), Event::Overrun(1), Event::Overrun(1)),
            (Some(e), Event::None, Event::None),
            (None, Event::None, Event::None),
            (Some(e), Event::None, Event::ReceiveFailed(e)),
            (Some(e), Event::None, Event::None),
        ];
        for (k, (error, before, want)) in table.into_iter().enumerate() {
            let mut acc = step(k as u64);
            acc.event = before;
            core.receive_fault(error, &mut counters, &mut acc);
            assert_eq!(acc.event, want, "cycle {k}");
        }
        assert_eq!(counters, Counters { receive_errors: 4, ..Default::default() });
        // The first failure of a run with no other event is the cycle's.
        let mut core = Core::new(5);
        let mut acc = step(0);
        core.receive_fault(Some(e), &mut counters, &mut acc);
        assert_eq!(acc.event, Event::ReceiveFailed(e));
    }

    #[test]
    fn the_replay_record_holds_the_state_the_verdict_and_the_command_of_the_cycle() {
        let mut core = Core::new(5);
        let s = state(33, 0, 0.033);
        // The state's part, after the watchdog's bits (inputs.bin: kind 1 a state, 2 one stamped after the poll).
        for (future, kind) in [(false, 1), (true, 2)] {
            let mut acc = step(0);
            acc.input = 0x40;
            Core::state_input(&s, future, &mut acc);
            assert_eq!(acc.input, 0x40 | kind);
            assert_eq!((acc.seq, acc.measurement), (33, [0.033, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]));
        }
        let mut acc = step(4);
        Core::state_input(&s, false, &mut acc);
        acc.verdict = Verdict::OldSeq;
        acc.change_id = 17;
        acc.schedule_set = 2;
        acc.alpha_hat_start = 0.25;
        acc.event = Event::AlphaClamp;
        let row = TraceRow { t_s: 0.033, u_v: [1.0, -1.0], flags: f::SAFE_COMMAND, cycle: 4, ..Default::default() };
        let r = core.record(row, &acc, 0.375, Some(clocked(8_000_000, 8_000_010, 0)));
        let want = CycleRecord {
            cycle: 4,
            input: 1,
            verdict: 5,
            flags: f::SAFE_COMMAND,
            seq: 33,
            change_id: 17,
            schedule_set: 2,
            measurement: [0.033, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0],
            alpha_hat_start: 0.25,
            u_v: [1.0, -1.0],
            alpha_hat_end: 0.375,
        };
        assert_eq!(r, Record { row, t_ns: 8_000_000, event: Event::AlphaClamp, input: want });
        assert_eq!(core.record(row, &acc, 0.375, None).t_ns, 0, "lock-step records carry no instant");
    }

    #[test]
    fn the_timing_columns_are_all_of_this_cycle() {
        let c = clocked(2_000_000, 2_000_300, 0);
        let mut valid = state(1, 2_000_100, 0.0);
        valid.flags = state_flags::ROUND_TRIP_VALID | state_flags::LOCKSTEP;
        let mut invalid = valid;
        invalid.flags = state_flags::LOCKSTEP | state_flags::FROZEN;
        // (state, poll instant) -> (state age, plant wake, round trip)
        let table = [
            (Some(valid), 2_000_400, (Some(300), Some(4321), Some(777))),
            (Some(invalid), 2_000_400, (Some(300), Some(4321), None)),
            (Some(valid), 2_000_000, (Some(0), Some(4321), Some(777))),
            (None, 2_000_400, (None, None, None)),
        ];
        for (s, t_poll, (age, wake, rt)) in table {
            let mut row = TraceRow {
                round_trip_ns: Some(1),
                state_age_ns: Some(1),
                plant_wake_ns: Some(1),
                ..Default::default()
            };
            columns(&mut row, &c, t_poll, Some(55), Some(66), s.as_ref());
            assert_eq!((row.wake_latency_ns, row.compute_ns, row.response_ns), (Some(300), Some(55), Some(66)));
            assert_eq!((row.state_age_ns, row.plant_wake_ns, row.round_trip_ns), (age, wake, rt), "{s:?} {t_poll}");
        }
    }

    #[test]
    fn the_final_command_is_safe_and_ends_the_run_only_when_completed() {
        let (mut core, mut counters) = (Core::new(5), Counters::default());
        // Driver contract: command flags END_OF_RUN = 1, SAFE_COMMAND = 2.
        let c = core.final_command(0, 1.0, true);
        assert_eq!((c.answers_seq, c.cycle, c.flags, c.u_v, c.alpha_hat), (0, 0, 3, [0.0; 2], 1.0));
        cycle(&mut core, &mut counters, Some(state(12, 0, 0.0)), true, Ok(law_command([1.0, 1.0], 0.5, 0)));
        let c = core.final_command(1000, 2.0, false);
        assert_eq!(
            (c.answers_seq, c.t_state_ns, c.cycle, c.flags, c.u_v, c.alpha_hat),
            (12, 0, 1000, 2, [0.0; 2], 2.0)
        );
        let c = core.final_command(1000, 2.0, true);
        assert_eq!(c.flags, 3);
    }

    #[test]
    fn the_steps_only_add_to_the_bits_the_cycle_already_holds() {
        // A step sets its flags and input bits; it never clears one an earlier step set.
        let all = u32::MAX;
        let mut counters = Counters::default();
        let mut core = Core::new(1);
        let mut acc = step(0);
        acc.input = 0xc0;
        core.watch(None, false, true, &mut acc);
        assert_eq!(acc.input, 0xc0);
        for (stall, clock) in [(true, None), (false, Some(clocked(1_000_000, 1_000_000, 2)))] {
            acc.flags = all;
            Core::loop_faults(stall, clock, &mut counters, &mut acc);
            assert_eq!(acc.flags, all, "{stall} {clock:?}");
        }
        acc.input = 0xc3;
        Core::state_input(&state(1, 0, 0.0), true, &mut acc);
        Core::state_input(&state(1, 0, 0.0), false, &mut acc);
        assert_eq!(acc.input, 0xc3);
        let (row, _, _) = core.stale(Transition::None, 0.5, &mut counters, &mut acc);
        assert_eq!((row.flags, acc.flags), (all, all));
        let late = CycleFaults { late_command: true, ..Default::default() };
        for v in [Ok(law_command([0.0; 2], 0.5, all)), Err(Reject::OldSeq)] {
            let mut acc = Step::new(0, &late);
            acc.flags = all;
            let (mut row, cmd) = core.answer(&state(9, 0, 0.0), v, 0.5, Transition::None, &mut counters, &mut acc);
            assert_eq!(row.flags, all, "{v:?}");
            row.flags = all;
            core.published(&cmd, Some(u64::MAX), Some(clocked(0, 0, 0)), &mut counters, &mut row);
            assert_eq!(row.flags, all);
        }
    }
}
