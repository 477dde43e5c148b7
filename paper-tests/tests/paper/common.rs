//! What the test modules share: the chosen instants, configurations that match them, and conversions.
#![allow(dead_code)]

use paper_tests::{Design, Instant};
use turret_config::{Config, Reference};
use turret_law::Measurement;

/// Sine references the tests evaluate by hand: offset + amp sin(w t + ph).
pub const REF: [(f64, f64, f64, f64); 2] = [(1.0, 0.5, 2.0, 0.1), (0.2, 0.3, 1.5, -0.4)];

pub fn reference(axis: usize, t: f64) -> (f64, f64, f64) {
    let (o, a, w, ph) = REF[axis];
    let arg = w * t + ph;
    (o + a * arg.sin(), a * w * arg.cos(), -a * w * w * arg.sin())
}

/// A design unlike Section VI's on each axis, so that swapped axes or entries show.
pub fn design() -> Design {
    Design { a: [1.5, 4.0], b: [2.5, 3.0], q: [[2.0, 0.3, 1.0], [1.0, -0.2, 3.0]], gamma: 70.0, k1: 0.37, k2: 1.3 }
}

/// Config::default() with the sine references and `design()`.
pub fn config() -> Config {
    let mut c = Config::default();
    c.scenario.reference1 = sine(0);
    c.scenario.reference2 = sine(1);
    let d = design();
    let cc = &mut c.controller;
    cc.a = d.a;
    cc.b = d.b;
    cc.q1 = [[d.q[0][0], d.q[0][1]], [d.q[0][1], d.q[0][2]]];
    cc.q2 = [[d.q[1][0], d.q[1][1]], [d.q[1][1], d.q[1][2]]];
    cc.gamma = d.gamma;
    cc.k1 = d.k1;
    cc.k2 = d.k2;
    c
}

fn sine(axis: usize) -> Reference {
    let (offset_rad, amplitude_rad, freq_rad_s, phase_rad) = REF[axis];
    Reference::Sine { offset_rad, amplitude_rad, freq_rad_s, phase_rad }
}

/// An instant with the sine references at time t.
pub fn instant(t: f64, th: [f64; 2], th_dot: [f64; 2], thb: [f64; 6]) -> Instant {
    let r = [reference(0, t), reference(1, t)];
    Instant {
        t,
        th,
        th_dot,
        thb: [thb[0], thb[1]],
        thb_dot: [thb[2], thb[3]],
        thb_ddot: [thb[4], thb[5]],
        thd: [r[0].0, r[1].0],
        thd_dot: [r[0].1, r[1].1],
        thd_ddot: [r[0].2, r[1].2],
    }
}

/// Chosen instants across the range: signs of every rate, barrel up and down, road and reference moving.
pub fn instants() -> Vec<Instant> {
    vec![
        instant(0.0, [9.9, 9.9], [-0.1, -0.1], [0.1, 0.1, 0.1, 0.1, 0.0, 0.0]),
        instant(0.37, [1.2, 0.4], [0.8, -0.6], [0.03, -0.02, 0.09, 0.05, -0.04, 0.07]),
        instant(1.9, [-2.5, -0.9], [-1.7, 2.2], [-0.08, 0.06, -0.03, 0.02, 0.08, -0.09]),
        instant(4.25, [0.1, 1.3], [0.02, 0.4], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        instant(12.0, [6.0, -2.0], [3.0, -1.1], [0.05, 0.01, -0.07, 0.0, 0.02, 0.03]),
    ]
}

pub fn measurement(i: &Instant) -> Measurement {
    Measurement {
        t_s: i.t,
        theta_rad: i.th,
        theta_dot_rad_s: i.th_dot,
        theta_bar_rad: i.thb,
        theta_bar_dot_rad_s: i.thb_dot,
        theta_bar_ddot_rad_s2: i.thb_ddot,
    }
}

/// |got - want| <= tol * max(|want|, floor): relative with a floor for values near zero.
#[track_caller]
pub fn close(got: f64, want: f64, tol: f64, floor: f64, what: &str) {
    let err = (got - want).abs();
    assert!(err <= tol * want.abs().max(floor), "{what}: got {got:e}, want {want:e} (error {err:e})");
}

/// Moves instant `i` onto the sliding surface of both axes of `d`: x_i2 = -(p21 / p22) x_i1, i.e. (P_i x_i)_2 = 0.
pub fn on_surface(d: &Design, i: &Instant) -> Instant {
    let mut j = *i;
    let x = i.x();
    for axis in 0..2 {
        let p = d.p(axis);
        let x_i2 = -p[1][0] / p[1][1] * x[2 * axis];
        j.th_dot[axis] = x_i2 - i.thb_dot[axis] + i.thd_dot[axis];
    }
    j
}
