//! The plant's per-tick body (run mode) and per-command body (lock-step). No allocation, lock or log.

use iceoryx2::port::ReceiveError;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use ipc_types::{CommandSample, StateSample, Svc, command_flags, state_flags};
use nix::errno::Errno;
use turret_config::{CommandTiming, Config, CycleFaults, SensorModel, TimingFaults};
use turret_cycle::latch::Latch;
use turret_physics::{Plant, PlantError, Quantity};
use turret_rt::monotonic_now_ns;
use turret_rt::peer::PeerFlag;
use turret_rt::ring::Producer;
use turret_rt::ticker::Release;
use turret_rt::watchdog::{self, Cause, Transition};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlantEvent {
    #[default]
    None,
    PeerLoss,
    /// The controller's process ended (seen by the peer-death watcher).
    PeerDeath,
    PeerBack,
    NonFiniteCommand,
    Overrun,
    /// The integration produced a non-finite value of this quantity: the last finite state is republished
    /// flagged DIVERGED, the safe command held.
    Divergence(Quantity),
    /// The controller did not answer the DIVERGED state with END_OF_RUN within the wait (or its process
    /// ended): the plant stops anyway.
    DivergenceUnanswered,
    /// The command subscriber's receive failed (first tick of a run of failures).
    ReceiveFailed(ReceiveError),
    /// clock_nanosleep failed waiting for this tick.
    SleepFailed(Errno),
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantRecord {
    /// Release instant t_k, ns (0 in lock-step).
    pub t_ns: u64,
    pub step: u64,
    pub t_s: f64,
    pub wake_latency_ns: u64,
    pub round_trip_ns: Option<u64>,
    pub event: PlantEvent,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counters {
    pub deadline_misses: u64,
    pub safe_commands: u64,
    pub rejected_commands: u64,
    pub lost_records: u64,
    pub overrun_skips: u64,
    pub peer_losses: u64,
    /// Of the peer losses, those seen as the controller's process ending.
    pub peer_deaths: u64,
    pub publish_failures: u64,
    pub receive_errors: u64,
    pub clock_faults: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    Advanced,
    Waiting,
    EndOfRun,
    /// The integration diverged, or did before: the plant republishes its last finite state flagged DIVERGED
    /// and waits for the controller's END_OF_RUN.
    Diverging,
    /// The divergence's safe stop is over (answered by END_OF_RUN, or the wait ran out): stop now.
    Diverged,
}

/// The safe stop after a divergence: what diverged, how long the plant has waited for the controller's
/// END_OF_RUN (periods; lock-step: republishes), and whether it came.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Divergence {
    pub quantity: Quantity,
    /// The step of the last finite state (its model time is the plant's, frozen there).
    pub step: u64,
    pub waited: u64,
    pub answered: bool,
}

#[derive(Debug)]
pub struct PlantLoop {
    plant: Plant,
    pub counters: Counters,
    period_ns: u64,
    /// The voltages applied over the current period and the watchdog over the controller's commands (silence
    /// counted over on-time ticks only: our own stalls do not count against the peer; death at once): the one
    /// latch `turret sim` uses too.
    latch: Latch,
    /// The model clock runs once the first command arrived.
    started: bool,
    peer: PeerFlag,
    /// Round trip of the last command taken, reported in the next state.
    round_trip_ns: Option<u64>,
    /// Lock-step: seq of the state last published (= step).
    seq: u64,
    last_wake_ns: u64,
    in_receive_error: bool,
    /// Lock-step: `[scenario.timing]` drawn once per state (the controller draws the same sequence), and this
    /// state's draw.
    faults: TimingFaults,
    fault: CycleFaults,
    /// Lock-step: `[scenario.sensor]`, drawn once per state, and what the sensors report of this state
    /// (angles, rates), republished unchanged.
    sensor: SensorModel,
    measured: ([f64; 2], [f64; 2]),
    /// Set once the integration diverged: the plant is in its safe stop.
    divergence: Option<Divergence>,
    /// How long the safe stop waits for END_OF_RUN: `plant.watchdog_periods` periods (lock-step: that many
    /// republishes, ~10 ms apart).
    divergence_wait: u64,
    /// `rt.timing = "same-period"`: command k is taken within the period of state k.
    same_period: Option<SamePeriod>,
    /// Same-period, clocked: the command held before the switch in the period under way and the fraction of
    /// the period at which the new one arrived (None: no switch, the held command throughout).
    switch: Option<([f64; 2], f64)>,
}

/// Same-period timing (docs/design.md section 4): the command answering state k is awaited right after state k
/// goes out, until t_k + `deadline_after_ns`, and applied from its arrival on (clocked) or from
/// `delay_frac` T on (lock-step, as `turret sim` models it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SamePeriod {
    pub deadline_after_ns: u64,
    pub delay_frac: f64,
}

impl SamePeriod {
    pub fn of(rt: &turret_config::RtConfig) -> Option<Self> {
        (rt.timing == CommandTiming::SamePeriod).then(|| SamePeriod {
            deadline_after_ns: rt.command_deadline_after_ns(),
            delay_frac: rt.same_period_delay_frac,
        })
    }
}

/// Skipped periods integrated after a stall, at most (each RK4 step costs ~0.8 us).
const MAX_CATCH_UP_PERIODS: u64 = 1000;

impl PlantLoop {
    pub fn new(plant: Plant, config: &Config) -> Self {
        let mut pl = Self {
            plant,
            counters: Counters::default(),
            period_ns: config.rt.period_ns,
            latch: Latch::new(config.plant.watchdog_periods, config.plant.safe_command),
            started: false,
            peer: PeerFlag::never(),
            round_trip_ns: None,
            seq: 0,
            last_wake_ns: 0,
            in_receive_error: false,
            faults: TimingFaults::new(&config.scenario.timing),
            fault: CycleFaults::default(),
            sensor: SensorModel::new(&config.scenario.sensor),
            measured: ([0.0; 2], [0.0; 2]),
            divergence: None,
            divergence_wait: u64::from(config.plant.watchdog_periods),
            same_period: SamePeriod::of(&config.rt),
            switch: None,
        };
        pl.draw_lockstep();
        pl
    }

    /// Lock-step: the timing fault and the sensor reading of the current state, drawn once per state in the
    /// order `turret sim` draws them.
    fn draw_lockstep(&mut self) {
        self.fault = self.faults.next_cycle();
        let m = self.plant.sample();
        self.measured = self.sensor.measure(m.theta_rad, m.theta_dot_rad_s);
    }

    /// Drains the subscriber, keeps the newest command (the last one received); a failed receive is counted
    /// (its first tick reported as an event) rather than read as "no command".
    #[inline]
    fn newest(&mut self, sub: &Subscriber<Svc, CommandSample, ()>, event: &mut PlantEvent) -> Option<CommandSample> {
        let d = ipc_types::drain_newest(sub, |_, _| true);
        match d.error {
            Some(e) => {
                self.counters.receive_errors += 1;
                if !self.in_receive_error && *event == PlantEvent::None {
                    *event = PlantEvent::ReceiveFailed(e);
                }
                self.in_receive_error = true;
            }
            None => self.in_receive_error = false,
        }
        d.newest
    }

    /// The peer-death watcher's flag (run mode).
    pub fn with_peer(mut self, peer: PeerFlag) -> Self {
        self.peer = peer;
        self
    }

    /// The longest silence of the controller seen while it was not lost, ticks.
    pub fn longest_silence(&self) -> u32 {
        self.latch.longest_silence()
    }

    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The divergence, once the integration diverged.
    pub fn divergence(&self) -> Option<Divergence> {
        self.divergence
    }

    fn state(&self, seq: u64, t_sample_ns: u64, applied_u_v: [f64; 2], flags: u32) -> StateSample {
        let mut flags = flags;
        if !self.started {
            flags |= state_flags::FROZEN;
        }
        if self.latch.is_lost() {
            flags |= state_flags::SAFE_APPLIED;
        }
        if self.round_trip_ns.is_some() {
            flags |= state_flags::ROUND_TRIP_VALID;
        }
        StateSample {
            t_sample_ns,
            applied_u_v,
            plant_wake_ns: self.last_wake_ns,
            round_trip_ns: self.round_trip_ns.unwrap_or(0),
            flags,
            ..StateSample::new(seq, self.plant.steps(), &self.plant.sample())
        }
    }

    /// Publishes `s` (stamped now when `stamp`); returns its sample stamp, None when the publish failed.
    fn send(&mut self, publisher: &Publisher<Svc, StateSample, ()>, mut s: StateSample, stamp: bool) -> Option<u64> {
        let Ok(sample) = publisher.loan_uninit() else {
            self.counters.publish_failures += 1;
            return None;
        };
        if stamp {
            s.t_sample_ns = monotonic_now_ns();
        }
        let t = s.t_sample_ns;
        if sample.write_payload(s).send().is_err() {
            self.counters.publish_failures += 1;
            return None;
        }
        Some(t)
    }

    fn push(&mut self, ring: &mut Producer<PlantRecord>, rec: PlantRecord) {
        if ring.push(rec).is_err() {
            self.counters.lost_records += 1;
        }
    }

    /// The integration failed with `e` at release `t_ns` (0 in lock-step): the plant kept its last finite
    /// state (a failed step changes nothing). Records the divergence, applies the safe command
    /// (`plant.safe_command`) and enters the safe stop; the caller publishes the DIVERGED state.
    #[cold]
    fn diverge(&mut self, ring: &mut Producer<PlantRecord>, t_ns: u64, e: PlantError) -> Step {
        // The held command is always finite (a non-finite one is refused), so the state is what failed.
        let quantity = match e {
            PlantError::NonFiniteState(q) => q,
            PlantError::NonFiniteInput => Quantity::Th1,
        };
        let step = self.plant.steps();
        let rec = PlantRecord {
            t_ns,
            step,
            t_s: self.plant.time_s(),
            event: PlantEvent::Divergence(quantity),
            ..Default::default()
        };
        self.push(ring, rec);
        self.divergence = Some(Divergence { quantity, step, waited: 0, answered: false });
        self.counters.safe_commands += 1;
        self.latch.apply_safe();
        self.round_trip_ns = None;
        Step::Diverging
    }

    /// The last finite state again, seq `seq`, flagged DIVERGED and SAFE_APPLIED, applying the safe command.
    fn diverged_state(&self, seq: u64, t_sample_ns: u64, flags: u32) -> StateSample {
        self.state(seq, t_sample_ns, self.latch.held_v(), flags | state_flags::DIVERGED | state_flags::SAFE_APPLIED)
    }

    /// One period of the safe stop, after the state went out: the controller's END_OF_RUN ends it (answered),
    /// and so do its death or the end of the wait (unanswered, an event of its own).
    fn wait_for_answer(&mut self, end_of_run: bool, peer_dead: bool, ring: &mut Producer<PlantRecord>) -> Step {
        let Some(d) = self.divergence.as_mut() else { return Step::Advanced };
        if end_of_run {
            d.answered = true;
            return Step::Diverged;
        }
        d.waited += 1;
        if peer_dead || d.waited >= self.divergence_wait {
            let rec = PlantRecord {
                step: self.plant.steps(),
                t_s: self.plant.time_s(),
                event: PlantEvent::DivergenceUnanswered,
                ..Default::default()
            };
            self.push(ring, rec);
            return Step::Diverged;
        }
        Step::Diverging
    }

    /// A clocked tick of the safe stop: republish the last finite state flagged DIVERGED (a new seq, so the
    /// controller takes it), then look for the controller's END_OF_RUN.
    #[cold]
    fn diverged_tick(
        &mut self,
        publisher: &Publisher<Svc, StateSample, ()>,
        sub: &Subscriber<Svc, CommandSample, ()>,
        ring: &mut Producer<PlantRecord>,
        k: u64,
    ) -> Step {
        let state = self.diverged_state(k, 0, 0);
        self.send(publisher, state, true);
        let mut event = PlantEvent::None;
        let end_of_run = self.newest(sub, &mut event).is_some_and(|c| c.flags & command_flags::END_OF_RUN != 0);
        let dead = self.peer.is_dead();
        self.wait_for_answer(end_of_run, dead, ring)
    }

    /// One clocked tick (run mode), under the configured `rt.timing`.
    #[inline]
    pub fn tick(
        &mut self,
        publisher: &Publisher<Svc, StateSample, ()>,
        sub: &Subscriber<Svc, CommandSample, ()>,
        ring: &mut Producer<PlantRecord>,
        rel: Release,
    ) -> Step {
        self.last_wake_ns = rel.wake_latency_ns();
        if self.divergence.is_some() {
            return self.diverged_tick(publisher, sub, ring, rel.k);
        }
        match self.same_period {
            Some(sp) => self.tick_same_period(publisher, sub, ring, rel, sp),
            None => self.tick_next_period(publisher, sub, ring, rel),
        }
    }

    /// The tick's own faults: skipped releases and a failed sleep, counted; the event to report.
    #[inline]
    fn release_event(&mut self, rel: &Release) -> PlantEvent {
        let mut event = PlantEvent::None;
        if rel.skipped > 0 {
            self.counters.overrun_skips += rel.skipped;
            event = PlantEvent::Overrun;
        }
        if let Some(e) = rel.sleep_error {
            self.counters.clock_faults += 1;
            event = PlantEvent::SleepFailed(e);
        }
        event
    }

    /// Next-period timing: state k goes out at t_k, the command answering it is latched at t_(k+1).
    #[inline]
    fn tick_next_period(
        &mut self,
        publisher: &Publisher<Svc, StateSample, ()>,
        sub: &Subscriber<Svc, CommandSample, ()>,
        ring: &mut Producer<PlantRecord>,
        rel: Release,
    ) -> Step {
        let k = rel.k;
        let t_k = rel.release_ns;
        let mut event = self.release_event(&rel);
        let on_time = |c: &CommandSample| c.answers_seq.wrapping_add(1) == k && c.t_publish_ns < t_k;

        let applied = self.latch.held_v();
        // Skipped ticks are integrated only when the model clock was running before them.
        let skipped = if self.started { rel.skipped } else { 0 };
        let mut first: Option<CommandSample> = None;
        if !self.started {
            // Frozen at t = 0 until the first command: it answers a step-0 state, so the period [t_0, t_1]
            // runs at 0 V and the command is applied from t_1 on, exactly the simulator's one-sample delay.
            if let Some(c) = self.newest(sub, &mut event) {
                // Refused before the start as after it: counted, never applied.
                let refused = self.refused(&c, &mut event);
                if c.flags & command_flags::END_OF_RUN != 0 {
                    return Step::EndOfRun;
                }
                if !refused && on_time(&c) && c.flags & command_flags::SAFE_COMMAND == 0 {
                    self.started = true;
                    first = Some(c);
                }
            }
        }
        if self.started
            && let Err(e) = self.advance(skipped)
        {
            // Never a non-finite state on the wire: the last finite one, flagged, this very tick.
            self.diverge(ring, t_k, e);
            return self.diverged_tick(publisher, sub, ring, k);
        }
        let state = self.state(k, 0, applied, 0);
        self.send(publisher, state, true);

        let mut result = Step::Advanced;
        let mut round_trip = None;
        let taken = match first {
            Some(c) => Some(c),
            None if self.started => self.newest(sub, &mut event),
            None => None,
        };
        if self.started {
            let mut fresh = None;
            if let Some(c) = taken {
                if c.flags & command_flags::END_OF_RUN != 0 {
                    result = Step::EndOfRun;
                }
                if !self.refused(&c, &mut event) && on_time(&c) {
                    fresh = Some(c.u_v);
                    if c.t_state_ns != 0 {
                        round_trip = Some(c.t_publish_ns.saturating_sub(c.t_state_ns));
                    }
                }
            }
            self.latch_tick(&rel, fresh, result == Step::EndOfRun, &mut event);
        }
        self.round_trip_ns = round_trip.or(if self.started { None } else { self.round_trip_ns });
        self.push_tick(ring, t_k, round_trip, event);
        result
    }

    /// Same-period timing: integrate the period just ended (in two pieces around the switch of its command),
    /// publish state k at t_k, then poll for the command answering it until t_k + the deadline and apply it from
    /// its arrival on. A command that misses the deadline is late: the previous one is kept (a deadline miss).
    /// The poll is bounded by the deadline, so a SCHED_FIFO thread never spins for good; it polls whether or not
    /// the controller is lost, so that its return is seen within the period.
    #[inline]
    fn tick_same_period(
        &mut self,
        publisher: &Publisher<Svc, StateSample, ()>,
        sub: &Subscriber<Svc, CommandSample, ()>,
        ring: &mut Producer<PlantRecord>,
        rel: Release,
        sp: SamePeriod,
    ) -> Step {
        let (k, t_k) = (rel.k, rel.release_ns);
        let mut event = self.release_event(&rel);
        if self.started
            && let Err(e) = self.advance(rel.skipped)
        {
            self.diverge(ring, t_k, e);
            return self.diverged_tick(publisher, sub, ring, k);
        }
        let t_sample = self.send(publisher, self.state(k, 0, self.latch.held_v(), 0), true);
        let deadline = t_k + sp.deadline_after_ns;
        let (taken, t_recv) = self.await_answer(sub, k, deadline, &mut event);

        let mut result = Step::Advanced;
        let mut fresh = None;
        let mut round_trip = None;
        if let Some(c) = taken {
            if c.flags & command_flags::END_OF_RUN != 0 {
                result = Step::EndOfRun;
            }
            if !self.refused(&c, &mut event) && c.answers_seq == k && t_recv < deadline {
                // Before the start only a law command starts the model clock (as in next-period timing).
                if self.started || c.flags & command_flags::SAFE_COMMAND == 0 {
                    self.started = true;
                    fresh = Some(c.u_v);
                    round_trip = t_sample.map(|t| t_recv.saturating_sub(t));
                }
            }
        }
        if result == Step::EndOfRun && !self.started {
            return result;
        }
        if self.started {
            let before = self.latch.held_v();
            self.latch_tick(&rel, fresh, result == Step::EndOfRun, &mut event);
            if fresh.is_some() {
                let frac = (t_recv.saturating_sub(t_k) as f64 / self.period_ns as f64).clamp(0.0, 1.0);
                self.switch = Some((before, frac));
            }
        }
        self.round_trip_ns = round_trip;
        self.push_tick(ring, t_k, round_trip, event);
        result
    }

    /// Same-period: polls for the command answering state `k` (or END_OF_RUN) until `deadline_ns`; returns the
    /// last command received (None: none at all) and when it was received.
    #[inline]
    fn await_answer(
        &mut self,
        sub: &Subscriber<Svc, CommandSample, ()>,
        k: u64,
        deadline_ns: u64,
        event: &mut PlantEvent,
    ) -> (Option<CommandSample>, u64) {
        let mut last = None;
        loop {
            let got = self.newest(sub, event);
            let now = monotonic_now_ns();
            if got.is_some() {
                last = got;
            }
            let answered = last.is_some_and(|c: CommandSample| {
                c.answers_seq >= k || c.flags & command_flags::END_OF_RUN != 0 || !c.u_v.iter().all(|v| v.is_finite())
            });
            if answered || now >= deadline_ns || self.in_receive_error {
                return (last, now);
            }
            std::hint::spin_loop();
        }
    }

    /// Integrates the periods since the last tick: the one just ended (under same-period timing in two pieces
    /// around the arrival of its command), then the `skipped` ones under the command held. The emulated plant
    /// does not stop while this process stalls, so model time stays on the grid; bounded, so that a long stall
    /// costs at most ~1 ms of RK4 here (then model time lags, which the overrun fault records).
    #[inline]
    fn advance(&mut self, skipped: u64) -> Result<(), PlantError> {
        let held = self.latch.held_v();
        match self.switch.take() {
            Some((before, frac)) => self.plant.step_switched(before, held, frac)?,
            None => self.plant.step(held)?,
        }
        for _ in 0..skipped.min(MAX_CATCH_UP_PERIODS) {
            self.plant.step(held)?;
        }
        Ok(())
    }

    /// The latch of a clocked tick: the controller's death at once (not when it just said END_OF_RUN), its
    /// silence over on-time ticks only.
    #[inline]
    fn latch_tick(&mut self, rel: &Release, fresh: Option<[f64; 2]>, end_of_run: bool, event: &mut PlantEvent) {
        let dead = self.peer.is_dead() && !end_of_run;
        let on_time = watchdog::on_time(rel.skipped, rel.wake_latency_ns(), self.period_ns);
        self.watch_controller(fresh, on_time, dead, event);
    }

    /// A command with NaN/Inf voltage: counted and reported, never applied.
    #[inline]
    fn refused(&mut self, c: &CommandSample, event: &mut PlantEvent) -> bool {
        let refused = !c.u_v.iter().all(|v| v.is_finite());
        if refused {
            self.counters.rejected_commands += 1;
            *event = PlantEvent::NonFiniteCommand;
        }
        refused
    }

    /// The record of a clocked tick (release `t_k_ns`), to the writer thread.
    #[inline]
    fn push_tick(
        &mut self,
        ring: &mut Producer<PlantRecord>,
        t_k_ns: u64,
        round_trip_ns: Option<u64>,
        event: PlantEvent,
    ) {
        let rec = PlantRecord {
            t_ns: t_k_ns,
            step: self.plant.steps(),
            t_s: self.plant.time_s(),
            wake_latency_ns: self.last_wake_ns,
            round_trip_ns,
            event,
        };
        self.push(ring, rec);
    }

    /// One period of the latch (`fresh`: the command latched, if one was) and what follows from it, in both
    /// modes: the loss and return events and counters, a missed latch, and the safe command applied
    /// (`plant.safe_command`) while the controller is lost.
    fn watch_controller(&mut self, fresh: Option<[f64; 2]>, on_time: bool, dead: bool, event: &mut PlantEvent) {
        match self.latch.period(fresh, on_time, dead) {
            Transition::Back => *event = PlantEvent::PeerBack,
            Transition::Lost(cause) => {
                self.counters.peer_losses += 1;
                *event = PlantEvent::PeerLoss;
                if cause == Cause::Death {
                    self.counters.peer_deaths += 1;
                    *event = PlantEvent::PeerDeath;
                }
            }
            Transition::None if fresh.is_none() && !self.latch.is_lost() => self.counters.deadline_misses += 1,
            Transition::None => {}
        }
        if self.latch.is_lost() {
            self.counters.safe_commands += 1;
        }
    }

    /// Lock-step: (re)publishes the current state as its sensors report it; seq = step, stamps are model time.
    /// In the safe stop, the last finite state flagged DIVERGED (seq one past it); the caller counts each
    /// republish without an answer against the wait ([`PlantLoop::lockstep_diverged_republished`]).
    pub fn publish_lockstep(&mut self, publisher: &Publisher<Svc, StateSample, ()>) {
        let t_ns = (self.plant.time_s() * 1e9).round() as u64;
        let mut state = match self.divergence {
            Some(_) => self.diverged_state(self.seq, t_ns, state_flags::LOCKSTEP),
            None => self.state(self.seq, t_ns, self.latch.held_v(), state_flags::LOCKSTEP),
        };
        (state.theta_rad, state.theta_dot_rad_s) = self.measured;
        self.send(publisher, state, false);
    }

    /// Lock-step: when the command answering the current state is there, advance one period. Under
    /// `[scenario.timing]` (the same seeded draws as the controller's and `turret sim`'s), a dropped state or a
    /// stall is a period without a command (the plant does not wait for one), a late command is waited for
    /// (the hand-over) but misses the latch; without a command the plant holds what it applies, and applies
    /// `plant.safe_command` after `plant.watchdog_periods` such periods.
    pub fn lockstep_poll(
        &mut self,
        sub: &Subscriber<Svc, CommandSample, ()>,
        ring: &mut Producer<PlantRecord>,
    ) -> Step {
        if self.divergence.is_some() {
            return self.lockstep_diverged_poll(sub, ring);
        }
        let mut answer = None;
        loop {
            match sub.receive() {
                Ok(Some(s)) => {
                    let c = *s;
                    if c.flags & command_flags::END_OF_RUN != 0 {
                        return Step::EndOfRun;
                    }
                    if c.answers_seq == self.seq {
                        answer = Some(c);
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    // Counted; lock-step just waits and polls again.
                    self.counters.receive_errors += 1;
                    break;
                }
            }
        }
        let no_command = self.fault.drop_state || self.fault.stall;
        if answer.is_none() && !no_command {
            return Step::Waiting;
        }
        let mut event = PlantEvent::None;
        // Next-period: c_k answers state k, applied on [t_{k+1}, t_{k+2}); [t_k, t_{k+1}] runs on c_{k-1}.
        // Same-period: c_k from t_k + delay_frac T on, c_{k-1} before.
        let latched = match answer {
            Some(c) if !no_command && !self.fault.late_command => {
                Some(if self.refused(&c, &mut event) { [0.0; 2] } else { c.u_v })
            }
            _ => None,
        };
        self.started = true;
        // Every lock-step period is on time; the controller's death is its END_OF_RUN or the wait limit.
        let stepped = match self.same_period {
            // Same-period: the latch first, then the period in two pieces around the modelled switch (as
            // `turret sim` integrates it, so lock-step equals it).
            Some(sp) => {
                let before = self.latch.held_v();
                self.watch_controller(latched, true, false, &mut event);
                self.plant.step_switched(before, self.latch.held_v(), sp.delay_frac)
            }
            None => self.plant.step(self.latch.held_v()).inspect(|()| {
                self.watch_controller(latched, true, false, &mut event);
            }),
        };
        if let Err(e) = stepped {
            // No clock in lock-step: t_ns = 0 keeps the record out of the interval logs. The DIVERGED state
            // gets the next seq (the controller takes only newer ones), the caller publishes it.
            self.seq += 1;
            return self.diverge(ring, 0, e);
        }
        self.seq += 1;
        self.draw_lockstep();
        if event != PlantEvent::None {
            self.push(
                ring,
                PlantRecord { step: self.plant.steps(), t_s: self.plant.time_s(), event, ..Default::default() },
            );
        }
        Step::Advanced
    }

    /// Lock-step safe stop: END_OF_RUN ends it; each wait without it is one republish (the caller's, ~10 ms
    /// apart) counted against `plant.watchdog_periods`.
    #[cold]
    fn lockstep_diverged_poll(
        &mut self,
        sub: &Subscriber<Svc, CommandSample, ()>,
        ring: &mut Producer<PlantRecord>,
    ) -> Step {
        let mut end_of_run = false;
        loop {
            match sub.receive() {
                Ok(Some(c)) => end_of_run |= c.flags & command_flags::END_OF_RUN != 0,
                Ok(None) => break,
                Err(_) => {
                    self.counters.receive_errors += 1;
                    break;
                }
            }
        }
        if end_of_run {
            return self.wait_for_answer(true, false, ring);
        }
        Step::Waiting
    }

    /// Lock-step: one republish of the DIVERGED state without an answer.
    pub fn lockstep_diverged_republished(&mut self, ring: &mut Producer<PlantRecord>) -> Step {
        self.wait_for_answer(false, false, ring)
    }
}
