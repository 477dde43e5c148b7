//! `[truth]`, `[scenario.timing]`, `[scenario.sensor]` and the alpha-hat-under-saturation option in the
//! sampled loop: off, nothing changes bit for bit; on, the loop does what each promises.

use super::sampled::{sampled_rows, trace_row};
use turret_config::{AlphaHatUnderSaturation, Config, TimingConfig, TimingFaults};
use turret_law::{ArcLaw, SampledController};
use turret_physics::Plant;
use turret_telemetry::{TraceRow, flags};

fn rows(config: &Config) -> Vec<TraceRow> {
    sampled_rows(config).unwrap().map(|r| r.unwrap()).collect()
}

fn short() -> Config {
    let mut c = Config::default();
    c.run.duration_s = 0.5;
    c
}

#[test]
fn empty_truth_and_faults_off_leave_the_trace_unchanged() {
    let base = rows(&short());
    // Every [truth] key set to its [plant] value, faults and sensor seeded but off: the same bits.
    let mut c = short();
    let plant = toml::Table::try_from(&c.plant).unwrap();
    for (k, v) in plant {
        if let toml::Value::Float(x) = v {
            c.truth.insert(k, x);
        }
    }
    c.scenario.timing.seed = 99;
    c.scenario.sensor.seed = 98;
    c.controller.alpha_hat_under_saturation = AlphaHatUnderSaturation::Paper;
    c.validate().unwrap();
    assert_eq!(rows(&c), base);
}

#[test]
fn truth_masses_change_the_plant_but_not_the_controller_model() {
    let mut c = short();
    c.truth.insert("m1_kg".into(), 6760.0);
    c.truth.insert("m2_kg".into(), 1670.52);
    let got = rows(&c);
    let nominal = rows(&short());
    assert_eq!(got[0], nominal[0], "the first state is the same initial condition");
    assert_ne!(got, nominal, "a heavier turret and lighter barrel made no difference");
    // Replay: truth plant from the overlay, controller from [plant].
    let mut truth_only = c.clone();
    truth_only.plant = c.truth_plant();
    truth_only.truth.clear();
    let mut plant = Plant::new(&truth_only);
    let mut ctl = SampledController::new(&short()).unwrap();
    let mut held = [0.0; 2];
    for (k, row) in got.iter().enumerate() {
        let m = plant.sample();
        let cmd = ctl.update(&m).unwrap();
        assert_eq!(*row, trace_row(&m, &cmd, k as u64), "row {k}");
        plant.step(held).unwrap();
        held = cmd.u_v;
    }
}

fn faulty(drop: f64, late: f64, stall: f64) -> Config {
    let mut c = short();
    c.scenario.timing = TimingConfig {
        seed: 11,
        drop_state_prob: drop,
        late_command_prob: late,
        stall_prob: stall,
        stall_periods: [2, 6],
    };
    c
}

#[test]
fn fault_counts_in_the_trace_match_the_drawn_events() {
    let c = faulty(0.05, 0.05, 0.01);
    let got = rows(&c);
    let mut f = TimingFaults::new(&c.scenario.timing);
    let drawn: Vec<_> = (0..got.len()).map(|_| f.next_cycle()).collect();
    let count = |bit: u32| got.iter().filter(|r| r.flags & bit != 0).count();
    let drops = drawn.iter().filter(|e| e.drop_state).count();
    let lates = drawn.iter().filter(|e| e.late_command).count();
    let stalls = drawn.iter().filter(|e| e.stall).count();
    assert!(drops > 5 && lates > 5 && stalls > 5, "{drops} {lates} {stalls}");
    assert_eq!(count(flags::STALE_INPUT), drops);
    assert_eq!(count(flags::DEADLINE_MISS), lates);
    assert_eq!(count(flags::OVERRUN_SKIPPED), stalls);
    for (row, e) in got.iter().zip(&drawn) {
        assert_eq!(row.flags & flags::STALE_INPUT != 0, e.drop_state, "cycle {}", row.cycle);
    }
    assert_ne!(got, rows(&short()));
}

#[test]
fn late_and_dropped_cycles_make_the_plant_hold_its_command() {
    let c = faulty(0.1, 0.1, 0.02);
    let got = rows(&c);
    // By hand: the plant applies what it latched; a cycle without a command leaves the latch as it was,
    // and after plant.watchdog_periods of them the plant applies 0 V.
    let mut plant = Plant::new(&c);
    let mut ctl = SampledController::new(&c).unwrap();
    let mut f = TimingFaults::new(&c.scenario.timing);
    let (mut held, mut misses) = ([0.0; 2], 0);
    for (k, row) in got.iter().enumerate() {
        let e = f.next_cycle();
        let m = plant.sample();
        let mut latched = None;
        if !(e.drop_state || e.stall) {
            let cmd = ctl.update(&m).unwrap();
            let mut want = trace_row(&m, &cmd, k as u64);
            if e.late_command {
                want.flags |= flags::DEADLINE_MISS;
            } else {
                latched = Some(cmd.u_v);
            }
            assert_eq!(*row, want, "row {k}");
        } else {
            assert_eq!(row.alpha_hat, ctl.alpha_hat(), "alpha-hat moved on a stale cycle {k}");
        }
        plant.step(held).unwrap();
        match latched {
            Some(u) => (held, misses) = (u, 0),
            None => {
                misses += 1;
                if misses >= c.plant.watchdog_periods {
                    held = [0.0; 2];
                }
            }
        }
    }
}

#[test]
fn sensor_noise_and_quantisation_change_the_measurement_only() {
    let mut c = short();
    c.scenario.sensor.angle_quantum_rad = 1e-3;
    let q = rows(&c);
    assert!(q.iter().all(|r| {
        let counts = (r.theta_hat_rad[0] - 0.1 * (r.t_s).sin()) / 1e-3;
        (counts - counts.round()).abs() < 1e-6
    }));
    c.scenario.sensor.rate_noise_rad_s = 1e-2;
    c.scenario.sensor.seed = 5;
    let noisy = rows(&c);
    assert_ne!(noisy, q);
    assert_eq!(noisy, rows(&c), "the seed fixes the noise");
}

fn saturated() -> Config {
    let mut c = short();
    c.run.duration_s = 1.0;
    c.controller.saturate = true;
    c.controller.um_max_v = 2000.0;
    c.controller.uc_max_v = 2.0e5;
    c
}

#[test]
fn freeze_option_stops_alpha_hat_growing_on_clipped_cycles() {
    let paper = rows(&saturated());
    let mut c = saturated();
    c.controller.alpha_hat_under_saturation = AlphaHatUnderSaturation::Freeze;
    let frozen = rows(&c);
    let clipped = |r: &&TraceRow| r.flags & flags::SATURATED != 0;
    assert!(paper.iter().filter(clipped).count() > 100);
    let grew = |rs: &[TraceRow]| rs.windows(2).filter(|w| clipped(&&w[0]) && w[1].alpha_hat > w[0].alpha_hat).count();
    assert!(grew(&paper) > 0, "the paper's law never grew alpha-hat while clipped: the test shows nothing");
    assert_eq!(grew(&frozen), 0);
    assert!(frozen.last().unwrap().alpha_hat < paper.last().unwrap().alpha_hat);
}

#[test]
fn paper_option_is_the_papers_adaptive_law_bit_for_bit() {
    let c = saturated();
    let got = rows(&c);
    let law = ArcLaw::new(&c).unwrap();
    let mut plant = Plant::new(&c);
    let (mut alpha, mut held) = (c.controller.alpha_hat0, [0.0; 2]);
    let t = c.rt.period_s();
    for (k, row) in got.iter().enumerate() {
        let m = plant.sample();
        let out = law.eval(&m, alpha, true);
        assert_eq!((row.alpha_hat, row.u_v), (alpha, out.u_v), "row {k}");
        alpha = (alpha + t * out.alpha_hat_dot).min(c.controller.alpha_hat_max).max(0.0);
        plant.step(held).unwrap();
        held = out.u_v;
    }
}
