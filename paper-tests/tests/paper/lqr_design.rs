//! The LQR baseline (100)-(102): its linearisation against finite differences of the paper's state-space
//! form evaluated here, its Riccati solution by the residual computed here, its gain and its command.

use crate::common::{close, config, reference};
use nalgebra::{Matrix2, Matrix4, SMatrix, Vector4};
use paper_tests::{Instant, Phys, state_space};
use turret_config::{Config, Law, LiveParams, Reference, live_bits};
use turret_law::{Lqr, SampledController};

fn lqr_config() -> Config {
    let mut c = config();
    c.controller.law = Law::Lqr;
    // Weights unlike the identity, so that a lost or transposed weight shows.
    c.controller.lqr_q_diag = [2.0, 0.5, 3.0, 1.5];
    c.controller.lqr_r_diag = [0.25, 4.0];
    c
}

/// The instant with error state x at time t: th = x - thb + thd (25), road from the configuration.
fn instant_at(c: &Config, x: [f64; 4], t: f64) -> Instant {
    let s = &c.scenario;
    let (r1, r2) = (reference(0, t), reference(1, t));
    let (b1, b2) = (s.road1, s.road2);
    let road = |r: turret_config::Sinusoid| {
        let arg = r.freq_rad_s * t + r.phase_rad;
        let on = if r.enabled { 1.0 } else { 0.0 };
        let (a, w) = (r.amplitude * on, r.freq_rad_s);
        [a * arg.sin(), a * w * arg.cos(), -a * w * w * arg.sin()]
    };
    let (q1, q2) = (road(b1), road(b2));
    Instant {
        t,
        th: [x[0] - q1[0] + r1.0, x[2] - q2[0] + r2.0],
        th_dot: [x[1] - q1[1] + r1.1, x[3] - q2[1] + r2.1],
        thb: [q1[0], q2[0]],
        thb_dot: [q1[1], q2[1]],
        thb_ddot: [q1[2], q2[2]],
        thd: [r1.0, r2.0],
        thd_dot: [r1.1, r2.1],
        thd_ddot: [r1.2, r2.2],
    }
}

/// x' of the nominal state-space form with u1 = 0: [x12, omega + f12, x22, f22].
fn x_dot(c: &Config, x: [f64; 4]) -> [f64; 4] {
    let ss = state_space(&Phys::of(&c.plant), &instant_at(c, x, 0.0));
    [x[1], ss.omega_f12, x[3], ss.f22]
}

/// A~ of `c`'s LQR against the central-difference Jacobian of [`x_dot`] at x = 0; returns B~.
fn assert_a_is_the_jacobian(c: &Config, what: &str) -> SMatrix<f64, 4, 2> {
    let (a, b) = Lqr::new(c).unwrap().linearisation();
    let h = 1e-4;
    for j in 0..4 {
        let (mut xp, mut xm) = ([0.0; 4], [0.0; 4]);
        xp[j] = h;
        xm[j] = -h;
        let (fp, fm) = (x_dot(c, xp), x_dot(c, xm));
        for i in 0..4 {
            close(a[(i, j)], (fp[i] - fm[i]) / (2.0 * h), 1e-6, 1e-6, &format!("A~({i},{j}){what}"));
        }
    }
    b
}

#[test]
fn linearisation_is_the_jacobian_of_the_state_space_form_at_zero() {
    let c = lqr_config();
    let b = assert_a_is_the_jacobian(&c, "");
    let ss = state_space(&Phys::of(&c.plant), &instant_at(&c, [0.0; 4], 0.0));
    let mut want_b = SMatrix::<f64, 4, 2>::zeros();
    want_b[(1, 0)] = ss.b12;
    want_b[(3, 1)] = ss.b22;
    assert!((b - want_b).norm() <= 1e-14 * want_b.norm(), "{b} vs {want_b}");
}

#[test]
fn riccati_solution_satisfies_101_and_stabilises() {
    let c = lqr_config();
    let lqr = Lqr::new(&c).unwrap();
    let (a, b) = lqr.linearisation();
    let p = lqr.riccati_p();
    let q = Matrix4::from_diagonal(&Vector4::new(2.0, 0.5, 3.0, 1.5));
    let r_inv = Matrix2::new(4.0, 0.0, 0.0, 0.25);
    // (101): A^T P + P A - 2 P B R^-1 B^T P + Q = 0, written out here.
    let res = a.transpose() * p + p * a - 2.0 * p * b * r_inv * b.transpose() * p + q;
    let scale = (a.transpose() * p).norm() + (p * b * r_inv * b.transpose() * p).norm() + q.norm();
    assert!(res.norm() < 1e-9 * scale, "relative residual {}", res.norm() / scale);
    assert!(p.symmetric_eigenvalues().min() > 0.0);
    // (102): K = R^-1 B^T P; the closed loop of (100) under (102) is Hurwitz.
    let k = r_inv * b.transpose() * p;
    assert!((lqr.gain() - k).norm() <= 1e-12 * k.norm(), "{} vs {k}", lqr.gain());
    let eig = (a - b * k).complex_eigenvalues();
    assert!(eig.iter().all(|l| l.re < 0.0), "{eig}");
}

#[test]
fn lqr_command_is_minus_k_x_applied_directly() {
    let c = lqr_config();
    let lqr = Lqr::new(&c).unwrap();
    let k = lqr.gain();
    let mut ctl = SampledController::new(&c).unwrap();
    for (x, t) in [([0.3, -0.2, 1.1, 0.4], 0.5), ([-2.0, 0.7, 0.1, -1.5], 3.2)] {
        let i = instant_at(&c, x, t);
        let m = crate::common::measurement(&i);
        let cmd = ctl.update(&m).unwrap();
        assert_eq!(cmd, lqr.eval(&m).unwrap());
        let xv = Vector4::from_column_slice(&i.x());
        for row in 0..2 {
            let want = -(k.row(row) * xv)[0];
            close(cmd.u_v[row], want, 1e-12, 1e-9, "u = -K x");
        }
        assert_eq!((cmd.alpha_hat, cmd.flags), (0.0, 0));
        assert_eq!(cmd.theta_hat_rad, [i.th[0] + i.thb[0], i.th[1] + i.thb[1]]);
        for n in 0..4 {
            close(cmd.x[n], i.x()[n], 1e-12, 1e-12, "x");
        }
    }
    // The LQR controller keeps no alpha-hat.
    assert_eq!(ctl.alpha_hat(), c.controller.alpha_hat0);
}

/// A live reference change (`turret set scenario.reference1=...`) is tracked with the start-up gain (K is not
/// re-solved live): once it is blended in, the command is -K x with x measured against the new reference, axis
/// by axis.
#[test]
fn a_live_reference_is_tracked_with_the_start_up_gain() {
    let mut c = lqr_config();
    // Envelope limits so wide that the blend into the new reference lasts well under a period: the update
    // after the one that starts it tracks the new reference itself.
    (c.envelope.reference_rate_rad_s, c.envelope.reference_accel_rad_s2) = ([1e9; 2], [1e9; 2]);
    let k = Lqr::new(&c).unwrap().gain();
    let mut ctl = SampledController::new(&c).unwrap();
    let value_rad = [0.7, -0.4];
    let mut after = c.clone();
    after.scenario.reference1 = Reference::Constant { value_rad: value_rad[0] };
    after.scenario.reference2 = Reference::Constant { value_rad: value_rad[1] };
    let mut live = LiveParams::of_changes(&after, &[]);
    let (start, before) = (instant_at(&c, [0.3, -0.2, 1.1, 0.4], 0.8), instant_at(&c, [0.3, -0.2, 1.1, 0.4], 0.801));
    for (bit, changed_axes) in [(live_bits::REFERENCE1, 1), (live_bits::REFERENCE2, 2)] {
        live.mask = bit;
        ctl.apply(&live);
        ctl.update(&crate::common::measurement(&start)).unwrap();
        // The same physical state, measured against the references in force now.
        let mut i = before;
        for axis in 0..changed_axes {
            (i.thd[axis], i.thd_dot[axis], i.thd_ddot[axis]) = (value_rad[axis], 0.0, 0.0);
        }
        let cmd = ctl.update(&crate::common::measurement(&before)).unwrap();
        let xv = Vector4::from_column_slice(&i.x());
        for row in 0..2 {
            close(cmd.u_v[row], -(k.row(row) * xv)[0], 1e-12, 1e-9, "u = -K x against the new reference");
        }
        for n in 0..4 {
            close(cmd.x[n], i.x()[n], 1e-12, 1e-12, "x against the new reference");
        }
    }
}

/// (100) linearised where the road is not at zero at t = 0 (phased road profiles): the barrel's angle at the
/// linearisation point is x21 - thb2(0) + thd2(0), so A~ is still the Jacobian computed here.
#[test]
fn linearisation_holds_with_the_road_away_from_zero_at_t0() {
    let mut c = lqr_config();
    c.scenario.road1.phase_rad = 0.9;
    c.scenario.road2 = turret_config::Sinusoid { enabled: true, amplitude: 0.6, freq_rad_s: 1.0, phase_rad: 1.2 };
    assert_a_is_the_jacobian(&c, ", phased road");
}

/// A command that overflows on one axis only is withheld: u = -K x with one entry of x (through the road
/// angle or rate, with the measurement limits opened up to f64::MAX) so large that |K_rj x_j| exceeds
/// f64::MAX on one row and not on the other.
#[test]
fn an_lqr_command_non_finite_on_one_axis_is_withheld() {
    let mut c = lqr_config();
    (c.controller.max_abs_angle_rad, c.controller.max_abs_rate_rad_s) = (f64::MAX, f64::MAX);
    let k = Lqr::new(&c).unwrap().gain();
    let mut ctl = SampledController::new(&c).unwrap();
    // A column of K with one row at least four times the other (the axes are nearly decoupled).
    let (row, col) = (0..4)
        .flat_map(|j| [(0, j), (1, j)])
        .find(|&(r, j)| k[(r, j)].abs() > 2.0 && k[(r, j)].abs() > 4.0 * k[(1 - r, j)].abs())
        .expect("a column of K dominated by one row");
    let x_big = 1.5 * (f64::MAX / k[(row, col)].abs());
    assert!(x_big.is_finite() && (k[(1 - row, col)] * x_big).is_finite() && !(k[(row, col)] * x_big).is_finite());
    let i = instant_at(&c, [0.0; 4], 0.5);
    let mut m = crate::common::measurement(&i);
    // x = theta + theta_bar - theta_d: the road entries move x_col alone.
    match col {
        0 => m.theta_bar_rad[0] += x_big,
        1 => m.theta_bar_dot_rad_s[0] += x_big,
        2 => m.theta_bar_rad[1] += x_big,
        _ => m.theta_bar_dot_rad_s[1] += x_big,
    }
    assert!(m.is_finite());
    assert_eq!(ctl.update(&m), Err(turret_law::LawError::NonFiniteCommand), "K = {k}, column {col}");
}
