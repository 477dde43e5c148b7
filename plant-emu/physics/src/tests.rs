use super::*;

fn plant(config: &Config) -> Plant {
    Plant::new(config)
}

#[test]
fn initial_state_is_section_vi() {
    let p = plant(&Config::default());
    let s = p.sample();
    assert_eq!(p.steps(), 0);
    assert_eq!(s.theta_hat_rad(), [10.0, 10.0]);
    // thb'(0) = 0.1 rad/s, so the joints start at -0.1 rad/s for th_hat'(0) = 0.
    assert!((s.theta_dot_rad_s[0] + 0.1).abs() < 1e-15 && (s.theta_dot_rad_s[1] + 0.1).abs() < 1e-15);
    assert_eq!(s.theta_bar_dot_rad_s, [0.1, 0.1]);
}

#[test]
fn time_is_counted_not_accumulated() {
    let mut p = plant(&Config::default());
    for _ in 0..1000 {
        p.step([0.0, 0.0]).unwrap();
    }
    assert_eq!(p.sample().t_s, 1000.0 * 1e-3);
    assert_eq!(p.steps(), 1000);
}

#[test]
fn non_finite_input_is_refused_and_changes_nothing() {
    let mut p = plant(&Config::default());
    let before = p.state();
    assert_eq!(p.step([f64::NAN, 0.0]), Err(PlantError::NonFiniteInput));
    assert_eq!(p.step([0.0, f64::INFINITY]), Err(PlantError::NonFiniteInput));
    assert_eq!(p.state(), before);
    assert_eq!(p.steps(), 0);
}

#[test]
fn huge_input_gives_an_error_not_a_nan_state() {
    let mut p = plant(&Config::default());
    let mut outcome = Ok(());
    for _ in 0..100 {
        outcome = p.step([1e300, -1e300]);
        if outcome.is_err() {
            break;
        }
    }
    assert!(matches!(outcome, Err(PlantError::NonFiniteState(_))), "{outcome:?}");
    assert!(p.state().iter().all(|v| v.is_finite()));
}

/// One RK4 step per millisecond against 16 steps per millisecond over 2 s: the open loop is not stiff, so
/// the 1 ms step is accurate to far better than the 1e-7 rad docs/design.md promises over 10 s.
#[test]
fn rk4_at_one_millisecond_is_converged() {
    let coarse_cfg = Config::default();
    let mut fine_cfg = Config::default();
    fine_cfg.rt.period_ns = 62_500;
    let mut coarse = plant(&coarse_cfg);
    let mut fine = plant(&fine_cfg);
    let u = |t: f64| [2000.0 * (3.0 * t).sin(), 5.0e4 * (2.0 * t).cos()];
    for k in 0..2000 {
        let uk = u(k as f64 * 1e-3);
        coarse.step(uk).unwrap();
        for _ in 0..16 {
            fine.step(uk).unwrap();
        }
    }
    let (a, b) = (coarse.state(), fine.state());
    for i in 0..4 {
        assert!((a[i] - b[i]).abs() < 1e-8, "component {i}: {} vs {}", a[i], b[i]);
    }
}

#[test]
fn barrel_falls_under_gravity_while_the_idle_turret_stays_still() {
    // No input, no disturbance, no road, turret at rest: the coupling G1 th1' th2' vanishes, so the turret
    // must not move while gravity swings the barrel. (The paper's linkage term is not energy-conserving - its
    // G2 is -dI/dth2, not -dI/dth2 / 2 - so there is no energy invariant to test.)
    let mut c = Config::default();
    c.scenario.uncertainty = UncertaintyConfig::none();
    c.scenario.road1 = Sinusoid::off();
    c.scenario.road2 = Sinusoid::off();
    c.scenario.theta_hat0_rad = [0.0, 0.3];
    let mut p = plant(&c);
    let mut max_rate = 0.0f64;
    for _ in 0..2000 {
        p.step([0.0, 0.0]).unwrap();
        max_rate = max_rate.max(p.state()[3].abs());
    }
    assert!(max_rate > 0.01, "the barrel must fall under gravity");
    assert_eq!(p.state()[1], 0.0);
    assert_eq!(p.state()[0], 0.0);
}

#[test]
fn a_switched_period_is_the_plain_step_at_its_ends_and_two_rk4_pieces_between() {
    let config = Config::default();
    let (a, b) = ([1.0e3, 2.0e4], [-3.0e3, 5.0e4]);
    let after = |f: &dyn Fn(&mut Plant)| {
        let mut p = plant(&config);
        p.step([10.0, 20.0]).unwrap();
        f(&mut p);
        (p.z, p.steps())
    };
    assert_eq!(after(&|p| p.step_switched(a, b, 1.0).unwrap()), after(&|p| p.step(a).unwrap()));
    assert_eq!(after(&|p| p.step_switched(a, b, 0.0).unwrap()), after(&|p| p.step(b).unwrap()));
    // The same input on both pieces: two RK4 steps of the period agree with one to far below the model's error.
    let (two, n) = after(&|p| p.step_switched(a, a, 0.3).unwrap());
    let (one, _) = after(&|p| p.step(a).unwrap());
    assert_eq!(n, 2, "a switched period is one period");
    for i in 0..4 {
        assert!((two[i] - one[i]).abs() <= 1e-9 * (1.0 + one[i].abs()), "z[{i}]: {} vs {}", two[i], one[i]);
    }
    // Between the ends the input switches: the result lies between the two plain steps, axis by axis.
    let (mid, _) = after(&|p| p.step_switched(a, b, 0.5).unwrap());
    let (za, _) = after(&|p| p.step(a).unwrap());
    let (zb, _) = after(&|p| p.step(b).unwrap());
    for i in [1, 3] {
        assert!(mid[i] > za[i].min(zb[i]) && mid[i] < za[i].max(zb[i]), "rate {i}: {} not between", mid[i]);
    }
    let mut p = plant(&config);
    assert_eq!(p.step_switched(a, [f64::NAN, 0.0], 0.5), Err(PlantError::NonFiniteInput));
    assert_eq!(p.step_switched(a, b, 1.5), Err(PlantError::NonFiniteInput));
    assert_eq!(p.steps(), 0, "a refused period changes nothing");
}
