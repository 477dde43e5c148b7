//! The nominal model in the paper's state-space form (26)-(50), x = [e1, e1', e2, e2'].
//!
//! Derived here from the paper's state-space definitions ((27)-(34), (38), (41)-(42), (46), (48) with the
//! corrections of docs/design.md section 2), independently of `plant-emu`'s physical form; tests cross-check the two.
//! Nominal parameters are Section VI's constant parts; the nominal disturbances d1bar, dtbar, d2bar are zero
//! (Section VI's disturbances are zero-mean sinusoids).

use crate::Measurement;
use turret_config::{PlantConfig, ReferenceSample};

/// Nominal constants of the model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalModel {
    m1_kg: f64,
    m2_kg: f64,
    r1_m: f64,
    r2_m: f64,
    g_m_s2: f64,
    n_gear: f64,
    kt: f64,
    ke: f64,
    j_bar: f64,
    bm_bar: f64,
    ba_bar: f64,
    bb_bar: f64,
    la_m: f64,
    ldt_m: f64,
    a0_rad: f64,
    s1: f64,
    s2: f64,
    s3: f64,
    d1_bar: f64,
    dt_bar: f64,
    d2_bar: f64,
    /// The angles in [0, pi] where Y2 of (34) is stationary (None for a root of no angle), fixed by the
    /// masses and lengths: [`barrel_v_per_turret_rad2_s2_over`](Self::barrel_v_per_turret_rad2_s2_over) runs
    /// every update and needs only their copies inside its interval.
    y2_stationary_rad: [Option<f64>; 2],
}

/// Y2 of (34) is -(a sin theta_2 + b sin 2 theta_2): its coefficients [a, b].
fn y2_coefficients(m2_kg: f64, r1_m: f64, r2_m: f64) -> [f64; 2] {
    [0.5 * m2_kg * r1_m * r2_m, m2_kg * r2_m * r2_m / 6.0]
}

/// Everything the laws need at one instant, evaluated once per update.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ModelTerms {
    /// x = [e1, e1', e2, e2'].
    pub x: [f64; 4],
    /// Joint rates th1' = x12 - thb1' + thd1', th2' = x22 - thb2' + thd2'.
    pub joint_rate_rad_s: [f64; 2],
    /// D-bar = 1 / (M1 + N^2 J-bar), (35).
    pub d_bar: f64,
    /// M2 of (31).
    pub m2_inv_inertia: f64,
    /// H2 of (33).
    pub h2: f64,
    /// B12 = kt N D-bar (38).
    pub b12: f64,
    /// B22 = M2 s1 (46).
    pub b22: f64,
    /// omega + f12 of (41)-(42): the nominal drift of x12' with zero input.
    pub drift12: f64,
    /// f22 of (48): the nominal drift of x22' with zero input.
    pub drift22: f64,
    /// G1 H1 - ke N^2 - N^2 Bm-bar, the rate coefficient in (37) and (69).
    pub c12: f64,
}

impl NominalModel {
    /// The nominal model of the `[plant]` parameters, with zero nominal disturbances.
    pub fn from_config(p: &PlantConfig) -> NominalModel {
        // (19): s1, s2, s3 of the electric cylinder linkage.
        let [s1, s2, s3] = p.linkage_constants();
        // Y2' = -(a cos + 2b cos 2theta) = 0 where 4b c^2 + a c - 2b = 0, c = cos(theta_2).
        let [a, b] = y2_coefficients(p.m2_kg, p.r1_m, p.r2_m);
        let disc = (a * a + 32.0 * b * b).sqrt();
        let y2_stationary_rad =
            [(-a + disc) / (8.0 * b), (-a - disc) / (8.0 * b)].map(|c| (-1.0..=1.0).contains(&c).then(|| c.acos()));
        NominalModel {
            m1_kg: p.m1_kg,
            m2_kg: p.m2_kg,
            r1_m: p.r1_m,
            r2_m: p.r2_m,
            g_m_s2: p.g_m_s2,
            n_gear: p.n_gear,
            kt: p.kt_nm_per_a,
            ke: p.ke_v_s_per_rad,
            j_bar: p.j_kg_m2,
            bm_bar: p.bm_nm_s_per_rad,
            ba_bar: p.ba_nm_s_per_rad,
            bb_bar: p.bb_nm_s_per_rad,
            la_m: p.la_m,
            ldt_m: p.ldt_m,
            a0_rad: p.a0_rad,
            s1,
            s2,
            s3,
            d1_bar: 0.0,
            dt_bar: 0.0,
            d2_bar: 0.0,
            y2_stationary_rad,
        }
    }

    /// The model terms at a measurement and the references it is tracking.
    #[inline]
    pub fn terms(&self, m: &Measurement, r: &[ReferenceSample; 2]) -> ModelTerms {
        let theta_hat = [m.theta_rad[0] + m.theta_bar_rad[0], m.theta_rad[1] + m.theta_bar_rad[1]];
        let theta_hat_dot =
            [m.theta_dot_rad_s[0] + m.theta_bar_dot_rad_s[0], m.theta_dot_rad_s[1] + m.theta_bar_dot_rad_s[1]];
        let x = [
            theta_hat[0] - r[0].theta_d_rad,
            theta_hat_dot[0] - r[0].theta_d_dot_rad_s,
            theta_hat[1] - r[1].theta_d_rad,
            theta_hat_dot[1] - r[1].theta_d_dot_rad_s,
        ];
        // (25): th2 = x21 - thb2 + thd2 and the joint rates; taken from the measurement they are exact.
        let th2 = m.theta_rad[1];
        let th1d = m.theta_dot_rad_s[0];
        let th2d = m.theta_dot_rad_s[1];
        let (m1, m2, r1, r2) = (self.m1_kg, self.m2_kg, self.r1_m, self.r2_m);
        let n2 = self.n_gear * self.n_gear;
        let (sin2, cos2) = th2.sin_cos();

        // Turret: (27) M1, (28) G1, (29) H1 = th2', (35) D-bar, (38) B12.
        let big_m1 = 0.5 * m1 * r1 * r1 + m2 * r1 * r1 + m2 * r1 * r2 * cos2 + m2 * r2 * r2 * cos2 * cos2 / 3.0;
        let g1 = m2 * r1 * r2 * sin2 + m2 * r2 * r2 * (2.0 * th2).sin() / 3.0;
        let h1 = th2d;
        let d_bar = 1.0 / (big_m1 + n2 * self.j_bar);
        let b12 = self.kt * self.n_gear * d_bar;
        let c12 = g1 * h1 - self.ke * n2 - n2 * self.bm_bar;
        // (41)+(42): omega + f12; the road acceleration is "th1''" of (42), docs/design.md section 2.
        let drift12 = d_bar * c12 * th1d + m.theta_bar_ddot_rad_s2[0]
            - r[0].theta_d_ddot_rad_s2
            - d_bar * (self.d1_bar - self.dt_bar);

        // Barrel: phi = th2 + a0, L of (12); M2, G2, H2 with the brackets of (31)-(33) restored; Y2 of (34).
        let (sin_phi, cos_phi) = (th2 + self.a0_rad).sin_cos();
        let l = (self.la_m * self.la_m + self.ldt_m * self.ldt_m - 2.0 * self.la_m * self.ldt_m * cos_phi).sqrt();
        let big_m2 = 1.0 / (m2 * r2 * r2 / 3.0 + self.s2 * sin_phi / l);
        let g2 = self.s2 * self.la_m * self.ldt_m * sin_phi * sin_phi / (l * l * l) - self.s2 * cos_phi / l;
        let h2 = -self.s3 * sin_phi / l;
        let y2 = -0.5 * m2 * r1 * r2 * sin2 - m2 * r2 * r2 * (2.0 * th2).sin() / 6.0;
        let b22 = big_m2 * self.s1;
        // (48): f22.
        let drift22 = big_m2 * g2 * th2d * th2d + big_m2 * y2 * th1d * th1d
            - 0.5 * big_m2 * m2 * self.g_m_s2 * r2 * cos2
            + big_m2 * h2 * (self.ba_bar + self.bb_bar) * th2d
            + m.theta_bar_ddot_rad_s2[1]
            - r[1].theta_d_ddot_rad_s2
            - big_m2 * self.d2_bar;

        ModelTerms {
            x,
            joint_rate_rad_s: [th1d, th2d],
            d_bar,
            m2_inv_inertia: big_m2,
            h2,
            b12,
            b22,
            drift12,
            drift22,
            c12,
        }
    }

    /// Nominal prediction of [x12', x22'] for applied voltages `u_v`: (36) and (44a) with the uncertainty off.
    #[inline]
    pub fn predict_x_ddot(&self, t: &ModelTerms, u_v: [f64; 2]) -> [f64; 2] {
        [t.drift12 + t.b12 * u_v[0], t.drift22 + t.b22 * u_v[1]]
    }

    /// Pi-hat of (79) from rho_1..rho_8 of (69)-(76); f12bar, f22bar are the chosen nominal dynamics (98)-(99).
    #[inline]
    pub fn pi_hat(&self, t: &ModelTerms, f12_bar: f64) -> f64 {
        let n2 = self.n_gear * self.n_gear;
        let th1d = t.joint_rate_rad_s[0];
        let th2d = t.joint_rate_rad_s[1];
        let inv_b12 = 1.0 / t.b12;
        let inv_b22 = 1.0 / t.b22;
        let rho = [
            inv_b12 * ((t.c12 * th1d).abs() + (self.d1_bar - self.dt_bar - f12_bar / t.d_bar).abs()),
            inv_b12 * n2 * t.d_bar * th1d.abs(),
            inv_b12 * n2 * th1d.abs(),
            inv_b12 * t.d_bar,
            inv_b12,
            (inv_b22 * t.m2_inv_inertia * t.h2 * th2d).abs(),
            (inv_b22 * t.m2_inv_inertia).abs(),
            inv_b12 * t.drift12.abs() + (inv_b22 * t.drift22).abs(),
        ];
        rho.iter().map(|r| r * r).sum::<f64>().sqrt()
    }

    /// What the actuators must give per unit of motion, bounded over the barrel's angle (the linkage makes
    /// the barrel's input gain and the turret's inertia vary with it): the basis of the generator's limits.
    /// Evaluated on a grid of theta_2 over one turn at design time, never on the RT path.
    pub fn motion_costs(&self) -> MotionCosts {
        use std::f64::consts::PI;
        const GRID: usize = 720;
        let n2 = self.n_gear * self.n_gear;
        let (m1, m2, r1, r2) = (self.m1_kg, self.m2_kg, self.r1_m, self.r2_m);
        let mut b12_min = f64::INFINITY;
        let mut b22_min = f64::INFINITY;
        let mut g2_abs_max = 0.0f64;
        let mut h2_abs_max = 0.0f64;
        for j in 0..GRID {
            let th2 = -PI + 2.0 * PI * j as f64 / GRID as f64;
            let cos2 = th2.cos();
            let big_m1 = 0.5 * m1 * r1 * r1 + m2 * r1 * r1 + m2 * r1 * r2 * cos2 + m2 * r2 * r2 * cos2 * cos2 / 3.0;
            b12_min = b12_min.min(self.kt * self.n_gear / (big_m1 + n2 * self.j_bar));
            let (sin_phi, cos_phi) = (th2 + self.a0_rad).sin_cos();
            let l = (self.la_m * self.la_m + self.ldt_m * self.ldt_m - 2.0 * self.la_m * self.ldt_m * cos_phi).sqrt();
            let inertia2 = m2 * r2 * r2 / 3.0 + self.s2 * sin_phi / l;
            if inertia2 > 0.0 {
                b22_min = b22_min.min(self.s1 / inertia2);
            }
            let g2 = self.s2 * self.la_m * self.ldt_m * sin_phi * sin_phi / (l * l * l) - self.s2 * cos_phi / l;
            g2_abs_max = g2_abs_max.max(g2.abs());
            h2_abs_max = h2_abs_max.max((self.s3 * sin_phi / l).abs());
        }
        MotionCosts {
            turret_v_per_rad_s2: 1.0 / b12_min,
            turret_v_per_rad_s: (self.ke * n2 + n2 * self.bm_bar) / (self.kt * self.n_gear),
            barrel_v_per_rad_s2: 1.0 / b22_min,
            barrel_v_per_rad_s: h2_abs_max * (self.ba_bar + self.bb_bar) / self.s1,
            barrel_v_per_rad2_s2: g2_abs_max / self.s1,
            barrel_gravity_v: 0.5 * m2 * self.g_m_s2 * r2 / self.s1,
            barrel_v_per_turret_rad2_s2: self.barrel_v_per_turret_rad2_s2_over(-PI, PI),
        }
    }
}

impl NominalModel {
    /// u_m per rad/s^2 of turret acceleration with the barrel anywhere in [lo, hi] (joint angles, rad): the
    /// largest (M1(theta_2) + N^2 J) / (kt N) there. M1 is convex in cos(theta_2), so its largest value over the
    /// interval is at an end of the interval's range of cos; an interval of a turn or more is the worst case.
    pub fn turret_v_per_rad_s2_over(&self, lo: f64, hi: f64) -> f64 {
        use std::f64::consts::PI;
        let (m1, m2, r1, r2) = (self.m1_kg, self.m2_kg, self.r1_m, self.r2_m);
        let inertia = |c: f64| {
            0.5 * m1 * r1 * r1
                + m2 * r1 * r1
                + m2 * r1 * r2 * c
                + m2 * r2 * r2 * c * c / 3.0
                + self.n_gear * self.n_gear * self.j_bar
        };
        let (lo, hi) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        // cos over [lo, hi]: its ends, and +-1 where a multiple of pi lies inside.
        let (mut c_lo, mut c_hi) = (lo.cos().min(hi.cos()), lo.cos().max(hi.cos()));
        if !(hi - lo).is_finite() || hi - lo >= 2.0 * PI {
            (c_lo, c_hi) = (-1.0, 1.0);
        } else {
            // At most three multiples of pi fit in an interval shorter than a turn. Counted, not looped on
            // x <= hi: beyond ~3e16 rad, x + pi == x and such a loop would never end on the RT path.
            let first = (lo / PI).ceil();
            for n in 0..3 {
                let x = (first + f64::from(n)) * PI;
                if x <= hi {
                    let c = x.cos();
                    c_lo = c_lo.min(c);
                    c_hi = c_hi.max(c);
                }
            }
        }
        inertia(c_lo).max(inertia(c_hi)) / (self.kt * self.n_gear)
    }

    /// u_c per (rad/s)^2 of turret rate with the barrel anywhere in [lo, hi] (joint angles, rad): the largest
    /// |Y2(theta_2)| / s1 there, Y2 of (34) the turret's spin thrown on the barrel (f22 holds M2 Y2 theta_1'^2
    /// and B22 = M2 s1, so its volts do not depend on the barrel's inertia). In closed form, as this runs
    /// every update: its largest magnitude is at an end of the interval or at a stationary angle of Y2 inside
    /// it (`y2_stationary_rad`, found once at design).
    pub fn barrel_v_per_turret_rad2_s2_over(&self, lo: f64, hi: f64) -> f64 {
        use std::f64::consts::{PI, TAU};
        let [a, b] = y2_coefficients(self.m2_kg, self.r1_m, self.r2_m);
        let y2 = |th: f64| (a * th.sin() + b * (2.0 * th).sin()).abs();
        let (lo, hi) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        // An interval of a turn or more holds a copy of every stationary angle among the candidates below.
        let (lo, hi) = if (hi - lo).is_finite() { (lo, hi) } else { (-PI, PI) };
        let mut best = y2(lo).max(y2(hi));
        for th0 in self.y2_stationary_rad.into_iter().flatten() {
            for base in [th0, -th0] {
                // The first th = base + 2 k pi at or above lo, and the next (within a turn of lo).
                let first = base + ((lo - base) / TAU).ceil() * TAU;
                for th in [first, first + TAU] {
                    if th <= hi {
                        best = best.max(y2(th));
                    }
                }
            }
        }
        best / self.s1
    }
}

/// Nominal voltages per unit of motion, worst case over the barrel's angle (see [`NominalModel::motion_costs`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionCosts {
    /// u_m per rad/s^2 of turret acceleration: 1 / min B12.
    pub turret_v_per_rad_s2: f64,
    /// u_m per rad/s of turret rate: back-EMF and viscous friction, (ke N^2 + N^2 Bm) / (kt N).
    pub turret_v_per_rad_s: f64,
    /// u_c per rad/s^2 of barrel acceleration: 1 / min B22.
    pub barrel_v_per_rad_s2: f64,
    /// u_c per rad/s of barrel rate: viscous friction through the linkage, max |H2| (Ba + Bb) / s1.
    pub barrel_v_per_rad_s: f64,
    /// u_c per (rad/s)^2 of barrel rate: the linkage's centripetal term, max |G2| / s1.
    pub barrel_v_per_rad2_s2: f64,
    /// u_c that holds the barrel against gravity at worst (horizontal): m2 g R2 / (2 s1).
    pub barrel_gravity_v: f64,
    /// u_c per (rad/s)^2 of turret rate that holds the barrel against the turret's spin (the centripetal
    /// coupling Y2 of (34)), worst case over the barrel's angle: max |Y2| / s1.
    pub barrel_v_per_turret_rad2_s2: f64,
}

impl MotionCosts {
    /// The costs of a truth whose input gains are `gain_ratio` [turret, barrel] times the model's (learned
    /// online, `gain_estimate`): every cost per unit of motion divided by the gain ratio. Holding against
    /// gravity costs the same volts whatever the inertia, and keeps the model's value. Holding against the
    /// turret's spin does too in the model, but follows the barrel's ratio, which carries the cylinder's
    /// constant s1 as well as the inertia (kept at the model's value it bounded 1 / 1 / 4 fewer feasible
    /// scenarios on seeds 1 / 2 / 3, 2026-12-24).
    pub fn scaled(&self, gain_ratio: [f64; 2]) -> MotionCosts {
        let [r1, r2] = gain_ratio;
        MotionCosts {
            turret_v_per_rad_s2: self.turret_v_per_rad_s2 / r1,
            turret_v_per_rad_s: self.turret_v_per_rad_s / r1,
            barrel_v_per_rad_s2: self.barrel_v_per_rad_s2 / r2,
            barrel_v_per_rad_s: self.barrel_v_per_rad_s / r2,
            barrel_v_per_rad2_s2: self.barrel_v_per_rad2_s2 / r2,
            barrel_gravity_v: self.barrel_gravity_v,
            barrel_v_per_turret_rad2_s2: self.barrel_v_per_turret_rad2_s2 / r2,
        }
    }
    /// The generator's bounds for actuator limits `limit_v` = [Um, Uc] when the shaped motion may use the
    /// fraction `frac` of what is left after holding (gravity). Both axes are damped (`AxisLimits::
    /// damping_per_s`): all of the share for acceleration from rest, less what the rate costs as the axis
    /// speeds up. The turret's rate costs its back-EMF and friction (linear); the barrel's the friction through
    /// the linkage and its centripetal term, taken by their chord. (The barrel had half the share for
    /// acceleration and half for rate until 2026-12-24, as the turret had before it.)
    pub fn limits(&self, limit_v: [f64; 2], frac: f64) -> [crate::shaping::AxisLimits; 2] {
        // The barrel's budget is what is left after gravity at its worst; a limit below that cannot hold the
        // barrel everywhere, and then the motion still gets a share of the limit (the feedback does the rest).
        let left2 = if limit_v[1] > 2.0 * self.barrel_gravity_v {
            limit_v[1] - self.barrel_gravity_v
        } else {
            0.5 * limit_v[1]
        };
        let share2 = frac * left2;
        // The rate bound: where friction v + centripetal v^2 take the whole share.
        let (a, b) = (self.barrel_v_per_rad2_s2, self.barrel_v_per_rad_s);
        let v2 = if a > 0.0 { (-b + (b * b + 4.0 * a * share2).sqrt()) / (2.0 * a) } else { share2 / b.max(1e-300) };
        let a2 = share2 / self.barrel_v_per_rad_s2;
        // The turret is damped (back-EMF and friction): the whole share for acceleration from rest, less
        // what its rate costs (AxisLimits::damping_per_s), up to the rate at which the rate takes it all.
        let all1 = frac * limit_v[0];
        // The turret never spins faster than the cylinder can hold the barrel against: its spin throws the
        // barrel (towards level) with Y2 theta_1'^2, and past the cylinder's budget after gravity the barrel
        // is pinned off its plan, at an inertia the turret's plan did not brake on (docs/arc-sat.md item 12).
        let v1_coupling = (left2 / self.barrel_v_per_turret_rad2_s2).sqrt();
        [
            crate::shaping::AxisLimits {
                v_max_rad_s: (all1 / self.turret_v_per_rad_s).min(v1_coupling),
                a_max_rad_s2: all1 / self.turret_v_per_rad_s2,
                damping_per_s: self.turret_v_per_rad_s / self.turret_v_per_rad_s2,
            },
            // The rate's cost (convex in the rate) lies below its chord from rest to v2, so taking the chord as
            // the damping leaves the plan less than the true remainder at every rate in between.
            crate::shaping::AxisLimits { v_max_rad_s: v2, a_max_rad_s2: a2, damping_per_s: a2 / v2 },
        ]
    }
}
