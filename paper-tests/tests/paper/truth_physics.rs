//! The truth plant (physical form + RK4 under zero-order hold) against (6), (21) evaluated by hand, and RK4
//! against a known solution and its order of convergence.

use crate::common::close;
use paper_tests::{Actual, Phys, joint_accelerations};
use turret_config::{Config, Sinusoid, UncertaintyConfig};
use turret_physics::{Params, Plant, PlantError};

fn states() -> Vec<[f64; 4]> {
    vec![
        [9.9, -0.1, 9.9, -0.1],
        [0.4, 1.3, -0.8, 0.6],
        [-3.0, -2.2, 2.1, -1.7],
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 0.7, 1.4, 2.5],
    ]
}

fn nominal_config() -> Config {
    let mut c = Config::default();
    c.scenario.uncertainty = UncertaintyConfig::none();
    c
}

#[test]
fn linkage_constants_are_19() {
    let c = Config::default();
    let p = Phys::of(&c.plant);
    let [s1, s2, s3] = c.plant.linkage_constants();
    close(s1, p.s1(), 1e-14, 0.0, "s1");
    close(s2, p.s2(), 1e-14, 0.0, "s2");
    close(s3, p.s3(), 1e-14, 0.0, "s3");
    let params = Params::from_config(&c.plant);
    assert_eq!([params.s1, params.s2, params.s3], [s1, s2, s3]);
}

#[test]
fn cylinder_length_is_12() {
    let c = Config::default();
    let params = Params::from_config(&c.plant);
    let p = Phys::of(&c.plant);
    for th2 in [-1.0, 0.0, 0.5, 2.0, 3.5] {
        let lk = params.linkage(th2);
        close(lk.l_m, p.l_squared(th2).sqrt(), 1e-14, 0.0, "L");
        close(lk.sin_phi, (th2 + p.a0).sin(), 1e-14, 1e-14, "sin phi");
        close(lk.cos_phi, (th2 + p.a0).cos(), 1e-14, 1e-14, "cos phi");
    }
}

#[test]
fn nominal_derivative_is_6_and_21() {
    let c = nominal_config();
    let plant = Plant::new(&c);
    let p = Phys::of(&c.plant);
    for z in states() {
        for u in [[0.0, 0.0], [1.5e3, -2.0e4], [-400.0, 7.0e5]] {
            let dz = plant.derivative(0.3, &z, u);
            let want = joint_accelerations(&p, &Actual::nominal(&p), z, u);
            assert_eq!((dz[0], dz[2]), (z[1], z[3]));
            close(dz[1], want[0], 1e-12, 1e-9, "th1''");
            close(dz[3], want[1], 1e-12, 1e-9, "th2''");
        }
    }
}

/// Section VI's time-varying J, B_m, B_a, B_b and disturbances, each with its own amplitude, frequency and
/// phase so that a swapped or mis-signed one shows; f_t enabled and added to d2.
#[test]
fn derivative_with_every_uncertainty_is_6_and_21_with_the_actual_values() {
    let mut c = Config::default();
    let sine =
        |amplitude: f64, freq_rad_s: f64, phase_rad: f64| Sinusoid { enabled: true, amplitude, freq_rad_s, phase_rad };
    let u = &mut c.scenario.uncertainty;
    u.j_rel = sine(0.1, 10.0, 0.0);
    u.bm_rel = sine(0.3, 7.0, 0.2);
    u.ba_rel = sine(0.25, 5.0, 0.4);
    u.bb_rel = sine(0.15, 3.0, 0.6);
    u.dt_nm = sine(4.0, 11.0, 0.8);
    u.d1_nm = sine(10.0, 10.0, 0.0);
    u.d2_nm = sine(6.0, 9.0, 1.0);
    u.ft_nm = sine(2.0, 13.0, 1.2);
    let plant = Plant::new(&c);
    let p = Phys::of(&c.plant);
    for t in [0.05f64, 0.4, 1.3] {
        let a = Actual {
            j: 0.021 * (1.0 + 0.1 * (10.0 * t).sin()),
            bm: 0.0088 * (1.0 + 0.3 * (7.0 * t + 0.2).sin()),
            ba: 0.0153 * (1.0 + 0.25 * (5.0 * t + 0.4).sin()),
            bb: 0.0063 * (1.0 + 0.15 * (3.0 * t + 0.6).sin()),
            d1: 10.0 * (10.0 * t).sin(),
            dt: 4.0 * (11.0 * t + 0.8).sin(),
            d2: 6.0 * (9.0 * t + 1.0).sin() + 2.0 * (13.0 * t + 1.2).sin(),
        };
        for z in states() {
            let u = [300.0, -5.0e4];
            let dz = plant.derivative(t, &z, u);
            let want = joint_accelerations(&p, &a, z, u);
            close(dz[1], want[0], 1e-12, 1e-9, "th1''");
            close(dz[3], want[1], 1e-12, 1e-9, "th2''");
        }
    }
}

#[test]
fn samples_carry_the_state_and_the_road_at_the_sample_time() {
    let mut c = Config::default();
    c.scenario.road1 = Sinusoid { enabled: true, amplitude: 0.1, freq_rad_s: 1.0, phase_rad: 0.0 };
    c.scenario.road2 = Sinusoid { enabled: true, amplitude: 0.05, freq_rad_s: 3.0, phase_rad: 0.5 };
    let mut plant = Plant::new(&c);
    let z = [0.3, -0.2, 1.1, 0.4];
    plant.set_state(0.0123456, z);
    assert_eq!(plant.steps(), 12);
    let s = plant.sample();
    let t = 0.012;
    close(s.t_s, t, 1e-15, 0.0, "t");
    assert_eq!((s.theta_rad, s.theta_dot_rad_s), ([z[0], z[2]], [z[1], z[3]]));
    let road2 = [0.05 * (3.0 * t + 0.5).sin(), 0.15 * (3.0 * t + 0.5).cos(), -0.45 * (3.0 * t + 0.5).sin()];
    let road1 = [0.1 * t.sin(), 0.1 * t.cos(), -0.1 * t.sin()];
    for k in 0..2 {
        let r = [road1, road2][k];
        close(s.theta_bar_rad[k], r[0], 1e-14, 1e-14, "thb");
        close(s.theta_bar_dot_rad_s[k], r[1], 1e-14, 1e-14, "thb'");
        close(s.theta_bar_ddot_rad_s2[k], r[2], 1e-14, 1e-14, "thb''");
    }
    assert_eq!(s.theta_hat_rad(), [z[0] + s.theta_bar_rad[0], z[2] + s.theta_bar_rad[1]]);
    // A negative time places the plant at step 0.
    plant.set_state(-0.5, z);
    assert_eq!(plant.steps(), 0);
    // The initial joint state is th_hat(0) - thb(0), th_hat'(0) - thb'(0).
    c.scenario.theta_hat0_rad = [2.0, 3.0];
    c.scenario.theta_hat_dot0_rad_s = [0.5, -0.25];
    let z0 = Plant::new(&c).state();
    let (b2, b2d) = (0.05 * 0.5f64.sin(), 0.15 * 0.5f64.cos());
    let want = [2.0, 0.5 - 0.1, 3.0 - b2, -0.25 - b2d];
    for k in 0..4 {
        close(z0[k], want[k], 1e-15, 1e-15, "z(0)");
    }
}

/// A plant whose turret alone moves, linearly: no gravity (and light masses if `light`), barrel at th2 = 0 at rest (G1(0) = 0,
/// so the barrel stays there), no disturbance. Then th1'' = lambda th1' + c u_m with
/// lambda = -(ke + Bm) N^2 / (M1(0) + J N^2), c = kt N / (M1(0) + J N^2).
fn linear_turret(period_ns: u64, light: bool, forcing: Option<Sinusoid>) -> (Config, f64, f64) {
    let mut c = Config::default();
    c.rt.period_ns = period_ns;
    c.scenario.uncertainty = UncertaintyConfig::none();
    if let Some(f) = forcing {
        c.scenario.uncertainty.d1_nm = f;
    }
    c.scenario.road1 = Sinusoid::off();
    c.scenario.road2 = Sinusoid::off();
    c.scenario.theta_hat0_rad = [0.0, 0.0];
    c.scenario.theta_hat_dot0_rad_s = [2.0, 0.0];
    let pc = &mut c.plant;
    pc.g_m_s2 = 0.0;
    if light {
        (pc.m1_kg, pc.m2_kg, pc.r1_m, pc.r2_m) = (1.0, 1.0, 1.0, 1.0);
    }
    let p = Phys::of(&c.plant);
    let inertia = p.m1_of(0.0) + p.j * p.n * p.n;
    (c, -(p.ke + p.bm) * p.n * p.n / inertia, p.kt * p.n / inertia)
}

/// For y' = lambda y, RK4 multiplies y by R(h lambda) = 1 + z + z^2/2 + z^3/6 + z^4/24 per step, exactly.
/// With a constant u_m, y = th1' - th1'_inf obeys that; h lambda = -0.85 makes every term of R count.
#[test]
fn rk4_step_is_the_fourth_order_taylor_polynomial_on_the_linear_turret() {
    let (c, lambda, gain) = linear_turret(1_000_000, true, None);
    let h = c.rt.period_s();
    let z = h * lambda;
    assert!(z < -0.8 && z > -0.9, "h lambda = {z}");
    let r = 1.0 + z + z * z / 2.0 + z.powi(3) / 6.0 + z.powi(4) / 24.0;
    let um = 30.0;
    let rate_inf = -gain * um / lambda;
    let mut plant = Plant::new(&c);
    for n in 1..=20 {
        plant.step([um, 0.0]).unwrap();
        let s = plant.state();
        close(s[1] - rate_inf, (2.0 - rate_inf) * r.powi(n), 1e-12, rate_inf.abs(), "th1' - th1'_inf");
        assert_eq!([s[2], s[3]], [0.0, 0.0], "the barrel stays at rest");
    }
    assert_eq!(plant.steps(), 20);
}

/// th1'' = lambda th1' - c' sin(w t) (a disturbance d1 = A sin(w t) enters (6) as -(M1 + J N^2)^-1 d1) has
/// the closed-form solution below; RK4 with the time-varying input evaluated at t, t + h/2, t + h must
/// converge to it at fourth order: halving h divides the error by ~16.
#[test]
fn rk4_converges_at_fourth_order_to_the_forced_linear_turret() {
    let (amp, w) = (4000.0, 30.0);
    let forcing = Sinusoid { enabled: true, amplitude: amp, freq_rad_s: w, phase_rad: 0.0 };
    let (duration, y0) = (0.2, 2.0);
    let mut errors = vec![];
    for period_ns in [8_000_000u64, 4_000_000, 2_000_000] {
        let (c, lambda, gain) = linear_turret(period_ns, false, Some(forcing));
        let f = amp * gain / (c.plant.kt_nm_per_a * c.plant.n_gear); // A / (M1 + J N^2)
        // y' = lambda y - f sin(w t): y = k e^(lambda t) + f (lambda sin wt + w cos wt) / (lambda^2 + w^2).
        let den = lambda * lambda + w * w;
        let particular = |t: f64| f * (lambda * (w * t).sin() + w * (w * t).cos()) / den;
        let k = y0 - particular(0.0);
        let rate = |t: f64| k * (lambda * t).exp() + particular(t);
        // th1 = integral of the rate from 0.
        let angle = |t: f64| {
            k * ((lambda * t).exp() - 1.0) / lambda
                + f * (-lambda * (w * t).cos() / w + (w * t).sin() + lambda / w) / den
        };
        let mut plant = Plant::new(&c);
        let steps = (duration / c.rt.period_s()).round() as usize;
        for _ in 0..steps {
            plant.step([0.0, 0.0]).unwrap();
        }
        let s = plant.state();
        errors.push(((s[1] - rate(duration)).abs(), (s[0] - angle(duration)).abs()));
    }
    for pair in errors.windows(2) {
        for (coarse, fine) in [(pair[0].0, pair[1].0), (pair[0].1, pair[1].1)] {
            let ratio = coarse / fine;
            assert!(ratio > 12.0 && ratio < 20.0, "error ratio {ratio} (errors {errors:?})");
        }
    }
}

#[test]
fn a_refused_step_changes_nothing() {
    let mut plant = Plant::new(&Config::default());
    let before = plant.state();
    assert_eq!(plant.step([f64::NAN, 0.0]), Err(PlantError::NonFiniteInput));
    assert_eq!(plant.step([0.0, f64::NEG_INFINITY]), Err(PlantError::NonFiniteInput));
    assert_eq!((plant.state(), plant.steps()), (before, 0));
    // A finite input whose step overflows: refused, state kept.
    let mut exploding = Plant::new(&Config::default());
    let mut last = exploding.state();
    let mut outcome = Ok(());
    for _ in 0..200 {
        outcome = exploding.step([1e306, 0.0]);
        if outcome.is_err() {
            break;
        }
        last = exploding.state();
    }
    assert!(matches!(outcome, Err(PlantError::NonFiniteState(_))), "{outcome:?}");
    assert_eq!(exploding.state(), last);
}

#[test]
fn plant_errors_say_what_was_refused_and_the_period_is_the_configured_one() {
    assert!(PlantError::NonFiniteInput.to_string().contains("non-finite input"));
    let barrel = PlantError::NonFiniteState(turret_physics::Quantity::Th2Dot).to_string();
    assert!(barrel.contains("non-finite state") && barrel.contains("th2_dot"), "{barrel}");
    let mut c = Config::default();
    c.rt.period_ns = 250_000;
    let plant = Plant::new(&c);
    assert_eq!(plant.period_s(), 250e-6);
    assert_eq!(plant.time_s(), 0.0);
}

/// The full nonlinear plant, barrel and turret moving, with every Section VI uncertainty: no closed form, but
/// RK4's own convergence shows its order - halving h divides the change of the end state by ~16.
#[test]
fn rk4_converges_at_fourth_order_on_the_moving_coupled_plant() {
    let end_state = |period_ns: u64| {
        let mut c = Config::default();
        c.rt.period_ns = period_ns;
        c.scenario.theta_hat0_rad = [0.5, 0.8];
        c.scenario.theta_hat_dot0_rad_s = [3.0, -2.0];
        let mut plant = Plant::new(&c);
        for _ in 0..(0.4 / c.rt.period_s()).round() as usize {
            plant.step([4.0e3, 2.0e5]).unwrap();
        }
        plant.state()
    };
    let runs = [end_state(8_000_000), end_state(4_000_000), end_state(2_000_000)];
    for i in 0..4 {
        let (coarse, fine) = ((runs[0][i] - runs[1][i]).abs(), (runs[1][i] - runs[2][i]).abs());
        let ratio = coarse / fine;
        assert!(ratio > 12.0 && ratio < 20.0, "component {i}: ratio {ratio} ({coarse:e} / {fine:e})");
    }
}
