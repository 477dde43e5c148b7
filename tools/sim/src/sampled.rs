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

use crate::divergence::{Divergence, check_row, law_error, plant_error};
use ipc_types::{StateSample, state_flags};
use turret_config::live::Schedule;
use turret_config::{CommandTiming, Config, ConfigError, SensorModel, TimingFaults};
use turret_cycle::latch::Latch;
use turret_cycle::{CycleCore, Inputs, Outcome, Reject};
use turret_law::{Command, DesignError, Measurement, SampledController, ShellLive};
use turret_physics::Plant;
use turret_telemetry::TraceRow;
use turret_telemetry::inputs::CycleRecord;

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

/// How long after its state a command reaches the plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DelaySamples {
    /// At once: command k held on [t_k, t_(k+1)).
    Zero,
    /// One period (the real-time loop's next-period timing): command k held on [t_(k+1), t_(k+2)).
    One,
    /// This fraction of a period (`rt.timing = "same-period"`): command k from t_k + f T on, the previous one
    /// before it; the plant integrates the period in the two pieces.
    Fraction(f64),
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
    /// The controller's cycle: the one core the real-time controller and replay drive (watchdog, schedule,
    /// admission, law or safe command, the record), fed every period on time with the peer alive.
    core: CycleCore,
    delay: DelaySamples,
    /// The plant's latch: what it holds over the next period (0 V before the first command), its watchdog over
    /// the cycles without a command at its latch and its safe command: plant-emu's own (every period on time,
    /// the peer never dead: there is no clock and no process here).
    latch: Latch,
    faults: TimingFaults,
    sensor: SensorModel,
    cycle: u64,
    cycles: u64,
    /// A plant failure after the last good row, reported by the next call.
    pending: Option<Divergence>,
    /// Set when the plant diverged: its last finite state (as measured) and that state's cycle. The next cycle
    /// that takes a state answers it with the safe command, as the real-time controller's last cycle does;
    /// cycles drawn as dropped or stalled before it are stale as ever. The divergence comes after that row.
    diverged: Option<(Measurement, u64)>,
    done: bool,
    /// The input record of the last cycle returned.
    last_input: CycleRecord,
}

/// The sampled closed loop of `config` (law, period, duration) with the delay its `rt.timing` gives: the
/// real-time loop's one-sample delay, or the same-period fraction.
pub fn sampled_rows(config: &Config) -> Result<SampledRun, SetupError> {
    let delay = match config.rt.timing {
        CommandTiming::NextPeriod => DelaySamples::One,
        CommandTiming::SamePeriod => DelaySamples::Fraction(config.rt.same_period_delay_frac),
    };
    sampled_rows_with_delay(config, delay)
}

pub fn sampled_rows_with_delay(config: &Config, delay: DelaySamples) -> Result<SampledRun, SetupError> {
    let controller = SampledController::new(config).map_err(SetupError::Design)?;
    let schedule = Schedule::of(config).map_err(SetupError::Schedule)?;
    Ok(SampledRun {
        plant: Plant::new(config),
        core: CycleCore::new(controller, ShellLive::of(config), schedule),
        delay,
        latch: Latch::new(config.plant.watchdog_periods, config.plant.safe_command),
        faults: TimingFaults::new(&config.scenario.timing),
        sensor: SensorModel::new(&config.scenario.sensor),
        cycle: 0,
        cycles: config.run.cycles(config.rt.period_ns),
        pending: None,
        diverged: None,
        done: false,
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
        let fail = |this: &mut Self, d: Divergence| {
            this.done = true;
            Some(Err(d))
        };
        let after_divergence = self.diverged.is_some();
        let sample = self.plant.sample();
        // What the sensors report of it ([scenario.sensor]); the divergence report names the true values.
        let mut m = sample;
        (m.theta_rad, m.theta_dot_rad_s) = self.sensor.measure(m.theta_rad, m.theta_dot_rad_s);
        // The state on the wire: state k numbered k + 1 (lock-step's plant publishes its initial state first);
        // after a divergence the plant's last finite state, flagged DIVERGED, one past the last one's number.
        let state = match self.diverged {
            Some((last, last_cycle)) => {
                StateSample { flags: state_flags::DIVERGED, ..StateSample::new(last_cycle + 2, last_cycle + 1, &last) }
            }
            None => StateSample::new(k + 1, k, &m),
        };
        let decided = self.core.decide(Inputs::offline(Some(state), fault), None, &mut || None);
        match (decided.outcome, decided.rejected) {
            // The simulator ends where the controller would refuse its state: the plant had already blown up.
            (_, Some(Reject::Law(e))) => {
                return fail(self, law_error(m.t_s, k, e, &sample.theta_rad, &sample.theta_dot_rad_s));
            }
            (Outcome::Answered, _) => {
                if let Err(d) = check_row(&decided.row, self.core.law.alpha_hat_max()) {
                    return fail(self, d);
                }
            }
            (Outcome::PlantDiverged, _) => self.diverged = None,
            _ => {}
        }
        // The command that reaches the plant's latch for the next interval, if any: not a late one (the plant
        // misses it), not one after the divergence (the plant has stopped).
        let sent = decided.to_send();
        let latched = sent.filter(|_| !fault.late_command && decided.outcome == Outcome::Answered).map(|c| c.u_v);
        let record = self.core.finish(decided, sent.map(|_| Some(0)), |_, _, _| {});
        self.last_input = record.input;
        let row = record.row;
        self.cycle += 1;
        // After a divergence the plant has stopped: no step, whether this cycle answered its DIVERGED state or
        // was stale.
        if !after_divergence && self.cycle < self.cycles {
            // The plant's latch (every period on time, the peer never dead): what it held, and what it holds now.
            let before = self.latch.held_v();
            self.latch.period(latched, true, false);
            let after = self.latch.held_v();
            let (stepped, applied) = match self.delay {
                DelaySamples::Zero => (self.plant.step(after), after),
                DelaySamples::One => (self.plant.step(before), before),
                DelaySamples::Fraction(f) => (self.plant.step_switched(before, after, f), after),
            };
            if let Err(e) = stepped {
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

#[cfg(test)]
mod tests {
    use super::*;
    use turret_telemetry::flags;
    use turret_telemetry::inputs::{input, verdict};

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
    fn a_command_one_whole_period_late_is_the_next_period_timing_and_same_period_sits_between() {
        let config = Config::default();
        let one = rows(&config, DelaySamples::One, 300);
        assert_eq!(rows(&config, DelaySamples::Fraction(1.0), 300), one, "delay fraction 1 is one period");
        assert_eq!(rows(&config, DelaySamples::Fraction(0.0), 300), rows(&config, DelaySamples::Zero, 300));
        let mut same = config.clone();
        same.rt.timing = CommandTiming::SamePeriod;
        let frac = rows(&same, DelaySamples::Fraction(0.01), 300);
        assert_eq!(sampled_rows(&same).unwrap().take(300).map(|r| r.unwrap()).collect::<Vec<_>>(), frac);
        assert_ne!(frac, one, "the delay made no difference");
        // Row 0 answers state 0 whatever the delay; from row 2 on the plant has run under the switched input.
        assert_eq!(frac[0], one[0]);
        assert_ne!(frac[2].x, one[2].x);
    }

    #[test]
    fn the_cap_that_diverges_one_period_late_holds_ten_microseconds_late() {
        // lambda_cap T = 1.5: beyond the next-period bound (1), within the same-period one (2.04 at 1 %).
        let mut config = Config::default();
        config.run.duration_s = 3.0;
        config.controller.lambda_cap_per_s = 1500.0;
        config.rt.timing = CommandTiming::SamePeriod;
        let rows: Vec<_> = sampled_rows(&config).unwrap().collect();
        assert_eq!(rows.len(), 3000, "the run ended early: {:?}", rows.last());
        let late = sampled_rows_with_delay(&config, DelaySamples::One).unwrap();
        let peak = |rows: &[TraceRow]| rows.iter().map(|r| r.x[2].abs()).fold(0.0, f64::max);
        let same: Vec<TraceRow> = rows.into_iter().map(|r| r.unwrap()).collect();
        let next: Vec<TraceRow> = late.take_while(|r| r.is_ok()).map(|r| r.unwrap()).collect();
        assert!(
            next.len() < 3000 || peak(&next[1000..]) > 10.0 * peak(&same[1000..]),
            "one period late the same cap should blow up: |e2| peak {} vs {}",
            peak(&next[next.len().min(1000)..]),
            peak(&same[1000..])
        );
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
