//! The sampled-data closed loop: the truth plant stepped one period at a time with zero-order hold, the
//! sampled controller updated once per period, and the one-sample delay of the real-time loop
//! (docs/design.md sections 3-4: command c_k, computed from state k, is applied on [t_{k+1}, t_{k+2});
//! 0 V before the first command). With `DelaySamples::Zero`, c_k is applied on [t_k, t_{k+1}).
//!
//! `[scenario.timing]` faults act here as they do on the real-time loop: a dropped state is a stale cycle (no
//! law update, no command, the row repeats the last one flagged STALE_INPUT), a late command is computed but
//! misses the latch (row flagged DEADLINE_MISS), a stall is a cycle without any command (OVERRUN_SKIPPED); the
//! plant holds what it applied when no command reaches its latch, and applies `plant.safe_command` after
//! `plant.watchdog_periods` such periods. `[scenario.sensor]` changes the measured angles and rates.
//!
//! This is the one deterministic path the lock-step real-time mode is compared against: the row of cycle k
//! is built from exactly command k and the state k it answers.
//!
//! A plant whose integration diverges stops as plant-emu does (docs/faults.md): the next cycle that takes a
//! state answers its last finite state, flagged DIVERGED on the wire, with the safe command, and the
//! divergence ends the run after that row.

use super::divergence::{Divergence, check_command, law_error, plant_error};
use turret_config::live::Schedule;
use turret_config::{Config, ConfigError, CycleFaults, SafeCommand, SensorModel, TimingFaults};
use turret_law::{Command, DesignError, Measurement, SampledController, ShellLive};
use turret_physics::Plant;
use turret_rt::watchdog::Watchdog;
use turret_telemetry::inputs::{CycleRecord, input, verdict};
use turret_telemetry::{TraceRow, flags};

/// Why a sampled run could not be set up.
#[derive(Debug, Clone, PartialEq)]
pub enum SetupError {
    Design(DesignError),
    Schedule(ConfigError),
}

impl std::fmt::Display for SetupError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SetupError::Design(e) => write!(f, "control design: {e}"),
            SetupError::Schedule(e) => write!(f, "schedule: {e}"),
        }
    }
}

/// How many periods pass between a state and the start of the hold interval of its command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DelaySamples {
    Zero,
    One,
}

/// The trace row of one cycle: command k and the measurement k it answers; no timing columns offline.
pub fn trace_row(m: &Measurement, c: &Command, cycle: u64) -> TraceRow {
    TraceRow {
        t_s: m.t_s,
        x: c.x,
        theta_hat_rad: c.theta_hat_rad,
        u_v: c.u_v,
        alpha_hat: c.alpha_hat,
        cycle,
        flags: c.flags,
        theta_d_rad: [c.reference[0].theta_d_rad, c.reference[1].theta_d_rad],
        theta_d_dot_rad_s: [c.reference[0].theta_d_dot_rad_s, c.reference[1].theta_d_dot_rad_s],
        theta_d_ddot_rad_s2: [c.reference[0].theta_d_ddot_rad_s2, c.reference[1].theta_d_ddot_rad_s2],
        ..Default::default()
    }
}

/// Every how many cycles a row goes to trace.csv, for one row per 1 ms: periods that divide 1 ms are
/// decimated to it; any other period writes every cycle (there is no 1 ms grid to land on).
pub fn trace_decimation(period_ns: u64) -> u64 {
    if period_ns > 0 && period_ns < 1_000_000 && 1_000_000 % period_ns == 0 { 1_000_000 / period_ns } else { 1 }
}

/// Iterator over the cycles of a sampled run: `Ok(row)` per cycle, then at most one `Err` and the end.
#[derive(Debug, Clone)]
pub struct SampledRun {
    plant: Plant,
    controller: SampledController,
    delay: DelaySamples,
    /// The command the plant holds over the next period (0 V before the first one).
    held_v: [f64; 2],
    faults: TimingFaults,
    sensor: SensorModel,
    /// The plant's watchdog over the cycles without a command at its latch (the RT plant's, with every period
    /// on time and the peer never dead: there is no clock and no process here).
    plant_watchdog: Watchdog,
    plant_safe: SafeCommand,
    /// The controller's watchdog over the cycles without a state, as the RT controller's (on time, never dead);
    /// its window follows `shell.watchdog_periods`, which a scheduled change set may change.
    controller_watchdog: Watchdog,
    /// The controller shell's live values, changed at the boundary by the controller's own rule.
    shell: ShellLive,
    /// The last row built from a state, repeated (re-flagged) on cycles without one, as the RT controller does.
    last_row: TraceRow,
    cycle: u64,
    cycles: u64,
    /// A plant failure after the last good row, reported by the next call.
    pending: Option<Divergence>,
    /// Set when the plant diverged: its last finite state (as measured) and that state's cycle. The next cycle
    /// that takes a state answers it with the safe command, as the real-time controller's last cycle does;
    /// cycles drawn as dropped or stalled before it are stale as ever. The divergence comes after that row.
    diverged: Option<(Measurement, u64)>,
    done: bool,
    /// The configuration's scheduled change sets (the controller's and replay's `Schedule`).
    schedule: Schedule,
    /// The input record of the last cycle returned.
    last_input: CycleRecord,
}

/// The sampled closed loop of `config` (law, period, duration) with the real-time loop's one-sample delay.
pub fn sampled_rows(config: &Config) -> Result<SampledRun, SetupError> {
    sampled_rows_with_delay(config, DelaySamples::One)
}

pub fn sampled_rows_with_delay(config: &Config, delay: DelaySamples) -> Result<SampledRun, SetupError> {
    let controller = SampledController::new(config).map_err(SetupError::Design)?;
    let schedule = Schedule::of(config).map_err(SetupError::Schedule)?;
    Ok(SampledRun {
        plant: Plant::new(config),
        controller,
        delay,
        held_v: turret_law::safe_command(),
        faults: TimingFaults::new(&config.scenario.timing),
        sensor: SensorModel::new(&config.scenario.sensor),
        plant_watchdog: Watchdog::new(config.plant.watchdog_periods),
        plant_safe: config.plant.safe_command,
        controller_watchdog: Watchdog::new(config.controller.watchdog_periods),
        shell: ShellLive::of(config),
        last_row: TraceRow::default(),
        cycle: 0,
        cycles: config.run.cycles(config.rt.period_ns),
        pending: None,
        diverged: None,
        done: false,
        schedule,
        last_input: CycleRecord::default(),
    })
}

impl SampledRun {
    /// What the law consumed and produced in the last cycle returned (for `inputs.bin`).
    pub fn last_input(&self) -> &CycleRecord {
        &self.last_input
    }
}

impl Iterator for SampledRun {
    type Item = Result<TraceRow, Divergence>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.diverged.is_none()
            && let Some(d) = self.pending.take()
        {
            self.done = true;
            return Some(Err(d));
        }
        if self.done || self.cycle >= self.cycles {
            // A DIVERGED state no cycle was left to take: the divergence still ends the run.
            self.diverged = None;
            return self.pending.take().map(|d| {
                self.done = true;
                Err(d)
            });
        }
        let k = self.cycle;
        let fault = self.faults.next_cycle();
        // As the controller's cycle: its watchdog's period (with the window in force), then the scheduled
        // change set due at the boundary before the cycle, by the one boundary rule.
        self.controller_watchdog.period(!(fault.stall || fault.drop_state), true, false);
        let mut schedule_set = 0;
        if let Some((set, block)) = self.schedule.due(k) {
            turret_law::apply_at_boundary(&mut self.controller, &mut self.shell, &block);
            self.controller_watchdog.set_window(self.shell.watchdog_periods);
            schedule_set = set;
        }
        let sample = self.plant.sample();
        // What the sensors report of it ([scenario.sensor]); the divergence report names the true values.
        let mut m = sample;
        (m.theta_rad, m.theta_dot_rad_s) = self.sensor.measure(m.theta_rad, m.theta_dot_rad_s);
        let alpha_hat_start = self.controller.alpha_hat();
        let fail = |this: &mut Self, d: Divergence| {
            this.done = true;
            Some(Err(d))
        };
        if let Some((last, last_cycle)) = self.diverged {
            return Some(Ok(self.after_divergence(k, fault, schedule_set, &last, last_cycle)));
        }
        // The command that reaches the plant's latch for the next interval, if any.
        let mut latched = None;
        let row = if fault.stall || fault.drop_state {
            self.stale_row(k, fault)
        } else {
            let command = match self.controller.update(&m) {
                Ok(c) => c,
                Err(e) => return fail(self, law_error(m.t_s, k, e, &sample.theta_rad, &sample.theta_dot_rad_s)),
            };
            if let Err(d) = check_command(m.t_s, k, &command, self.controller.alpha_hat_max()) {
                return fail(self, d);
            }
            let mut row = trace_row(&m, &command, k);
            self.last_row = row;
            if fault.late_command {
                row.flags |= flags::DEADLINE_MISS;
            } else {
                latched = Some(command.u_v);
            }
            row
        };
        let stale = fault.stall || fault.drop_state;
        self.last_input = CycleRecord {
            cycle: k,
            input: if stale { input::NONE } else { input::STATE },
            verdict: if stale { verdict::NO_STATE } else { verdict::LAW_OK },
            flags: row.flags,
            seq: if stale { 0 } else { k + 1 },
            change_id: 0,
            schedule_set,
            measurement: if stale { [0.0; 11] } else { m.to_fields() },
            alpha_hat_start,
            u_v: row.u_v,
            alpha_hat_end: self.controller.alpha_hat(),
        };
        self.cycle += 1;
        if self.cycle < self.cycles {
            let applied = match self.delay {
                DelaySamples::Zero => self.latch(latched),
                DelaySamples::One => {
                    let applied = self.held_v;
                    self.latch(latched);
                    applied
                }
            };
            if let Err(e) = self.plant.step(applied) {
                // Row k is sound; the failure belongs to the interval after it and ends the run: the next cycle
                // that takes a state answers the plant's DIVERGED state (its last finite state, the
                // measurement of row k) with the safe command, then the divergence.
                self.pending = Some(plant_error(m.t_s + self.plant.period_s(), k + 1, e, applied));
                self.diverged = Some((m, k));
            }
        }
        Some(Ok(row))
    }
}

impl SampledRun {
    /// The plant's latch: a command that arrived is held from now on; without one the plant holds what it
    /// applied, and after its watchdog applies its safe command. Returns what is held.
    fn latch(&mut self, command: Option<[f64; 2]>) -> [f64; 2] {
        self.plant_watchdog.period(command.is_some(), true, false);
        match command {
            Some(u) => self.held_v = u,
            None if self.plant_watchdog.is_lost() && self.plant_safe == SafeCommand::Zero => {
                self.held_v = turret_law::safe_command();
            }
            None => {}
        }
        self.held_v
    }

    /// Cycle `k` after the plant diverged (its last finite state `last`, of cycle `last_cycle`): drawn dropped
    /// or stalled, a stale cycle as ever (no plant step: the plant has stopped); otherwise the real-time
    /// controller's answer to the DIVERGED state, the safe command on the last row's model data at the state's
    /// time, the law not run, and the divergence follows. Its input record as the controller writes it (seq
    /// one past the last state's: lock-step's DIVERGED state follows it).
    fn after_divergence(
        &mut self,
        k: u64,
        fault: CycleFaults,
        schedule_set: u32,
        last: &Measurement,
        last_cycle: u64,
    ) -> TraceRow {
        let alpha_hat = self.controller.alpha_hat();
        let stale = fault.stall || fault.drop_state;
        let row = if stale {
            self.stale_row(k, fault)
        } else {
            self.diverged = None;
            TraceRow {
                t_s: last.t_s,
                u_v: turret_law::safe_command(),
                alpha_hat,
                cycle: k,
                flags: flags::SAFE_COMMAND,
                ..self.last_row
            }
        };
        self.last_input = CycleRecord {
            cycle: k,
            input: if stale { input::NONE } else { input::DIVERGED_STATE },
            verdict: if stale { verdict::NO_STATE } else { verdict::PLANT_DIVERGED },
            flags: row.flags,
            seq: if stale { 0 } else { last_cycle + 2 },
            change_id: 0,
            schedule_set,
            measurement: if stale { [0.0; 11] } else { last.to_fields() },
            alpha_hat_start: alpha_hat,
            u_v: row.u_v,
            alpha_hat_end: alpha_hat,
        };
        self.cycle += 1;
        row
    }

    /// The row of a cycle without a state (dropped) or without a controller (stalled): the last good row,
    /// flagged, with the safe command once the controller's watchdog has fired.
    fn stale_row(&mut self, k: u64, fault: CycleFaults) -> TraceRow {
        let mut row = TraceRow { cycle: k, flags: 0, alpha_hat: self.controller.alpha_hat(), ..self.last_row };
        row.flags = if fault.stall { flags::OVERRUN_SKIPPED } else { flags::STALE_INPUT };
        if self.controller_watchdog.is_lost() {
            row.flags |= flags::SAFE_COMMAND;
            row.u_v = turret_law::safe_command();
        }
        row
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(config: &Config, delay: DelaySamples, n: usize) -> Vec<TraceRow> {
        sampled_rows_with_delay(config, delay).unwrap().take(n).map(|r| r.unwrap()).collect()
    }

    #[test]
    fn one_sample_delay_applies_command_k_on_the_interval_after_next() {
        let config = Config::default();
        let got = rows(&config, DelaySamples::One, 4);
        // Replay by hand: 0 V on [t0, t1), c0 on [t1, t2), c1 on [t2, t3).
        let mut plant = Plant::new(&config);
        let mut ctrl = SampledController::new(&config).unwrap();
        let mut commands = Vec::new();
        for (k, row) in got.iter().enumerate() {
            let m = plant.sample();
            let c = ctrl.update(&m).unwrap();
            assert_eq!(*row, trace_row(&m, &c, k as u64), "row {k}");
            let applied = if k == 0 { turret_law::safe_command() } else { commands[k - 1] };
            commands.push(c.u_v);
            plant.step(applied).unwrap();
        }
    }

    #[test]
    fn zero_delay_applies_command_k_at_once() {
        let config = Config::default();
        let got = rows(&config, DelaySamples::Zero, 3);
        let mut plant = Plant::new(&config);
        let mut ctrl = SampledController::new(&config).unwrap();
        for (k, row) in got.iter().enumerate() {
            let m = plant.sample();
            let c = ctrl.update(&m).unwrap();
            assert_eq!(*row, trace_row(&m, &c, k as u64), "row {k}");
            plant.step(c.u_v).unwrap();
        }
        assert_ne!(got[1], rows(&config, DelaySamples::One, 2)[1], "the delay made no difference");
    }

    #[test]
    fn the_controller_watchdog_holds_the_safe_command_from_the_window_th_cycle_without_a_state_on() {
        let mut config = Config::default();
        config.run.duration_s = 2.0;
        config.controller.watchdog_periods = 3;
        config.scenario.timing.seed = 11;
        config.scenario.timing.drop_state_prob = 0.3;
        config.scenario.timing.stall_prob = 0.01;
        config.scenario.timing.stall_periods = [2, 6];
        let got = rows(&config, DelaySamples::One, 2000);
        // The rule written out: the n-th consecutive cycle without a state is safe once n >= the window.
        let (mut run, mut safe_rows) = (0u32, 0);
        for row in &got {
            let stale = row.flags & (flags::STALE_INPUT | flags::OVERRUN_SKIPPED) != 0;
            run = if stale { run + 1 } else { 0 };
            let safe = row.flags & flags::SAFE_COMMAND != 0;
            assert_eq!(safe, run >= 3, "cycle {}: {run} cycle(s) without a state", row.cycle);
            if safe {
                assert_eq!(row.u_v, turret_law::safe_command(), "cycle {}", row.cycle);
                safe_rows += 1;
            }
        }
        assert!(safe_rows > 0, "no stale run reached the window: the test proves nothing");
    }

    #[test]
    fn the_plant_latch_holds_then_applies_its_safe_command_after_its_window() {
        let mut config = Config::default();
        config.plant.watchdog_periods = 3;
        config.plant.safe_command = SafeCommand::Zero;
        let mut run = sampled_rows(&config).unwrap();
        assert_eq!(run.latch(Some([1.0, 2.0])), [1.0, 2.0]);
        assert_eq!(run.latch(None), [1.0, 2.0]);
        assert_eq!(run.latch(None), [1.0, 2.0]);
        assert_eq!(run.latch(None), turret_law::safe_command(), "the third miss in a row trips the window");
        assert_eq!(run.latch(None), turret_law::safe_command());
        assert_eq!(run.latch(Some([3.0, 4.0])), [3.0, 4.0]);
        assert_eq!(run.latch(None), [3.0, 4.0], "a command restarts the count");
    }

    #[test]
    fn run_length_follows_duration_and_period() {
        let mut config = Config::default();
        config.run.duration_s = 0.25;
        assert_eq!(sampled_rows(&config).unwrap().count(), 250);
        assert_eq!(trace_decimation(1_000_000), 1);
        assert_eq!(trace_decimation(100_000), 10);
        assert_eq!(trace_decimation(300_000), 1);
        assert_eq!(trace_decimation(2_000_000), 1);
    }

    #[test]
    fn sampled_paper_law_ends_in_one_divergence_error() {
        let mut config = Config::default();
        config.controller.law = turret_config::Law::ArcPaper;
        let items: Vec<_> = sampled_rows(&config).unwrap().collect();
        let (last, good) = items.split_last().unwrap();
        assert!(good.iter().all(|r| r.is_ok()));
        let d = last.as_ref().unwrap_err();
        assert!(d.t_s > 0.0 && d.t_s < 0.01, "{d}");
        assert!(d.quantity == "u_m" || d.quantity == "u_c", "{d}");
    }

    /// A plant that diverges in its first period (1e300 N m on the barrel): row 0, then the real-time
    /// controller's answer to the DIVERGED state (the safe command on row 0's model data and time, its input
    /// record), then the divergence naming the state's component, then the end.
    #[test]
    fn a_plant_divergence_ends_with_the_answer_to_the_diverged_state_then_the_error() {
        let mut config = Config::default();
        config.scenario.uncertainty.d2_nm = turret_config::Sinusoid {
            phase_rad: std::f64::consts::FRAC_PI_2,
            ..turret_config::Sinusoid::new(1e300, 1.0)
        };
        let mut run = sampled_rows(&config).unwrap();
        let row0 = run.next().unwrap().unwrap();
        let row1 = run.next().unwrap().unwrap();
        let rec = *run.last_input();
        assert_eq!((row1.cycle, row1.t_s, row1.u_v, row1.flags), (1, row0.t_s, [0.0; 2], flags::SAFE_COMMAND));
        assert_eq!((row1.x, row1.theta_hat_rad, row1.theta_d_rad), (row0.x, row0.theta_hat_rad, row0.theta_d_rad));
        assert_eq!((rec.input, rec.verdict, rec.u_v), (input::DIVERGED_STATE, verdict::PLANT_DIVERGED, [0.0; 2]));
        let d = run.next().unwrap().unwrap_err();
        assert!(["th1", "th1_dot", "th2", "th2_dot"].contains(&d.quantity.as_str()), "{d}");
        assert_eq!(d.cycle, 1, "{d}");
        assert!(run.next().is_none());
    }
}
