//! The paper's formulas written out a second time, straight from its printed equations (with the misprints
//! resolved as docs/results.md's "The mathematics, and where the paper is wrong" says), sharing no code with
//! `controller` or `plant-emu`. The tests in `tests/` hold the pure cores to these expectations, so that a
//! changed operator or constant in a core is noticed (`benches/scripts/mutants.sh` checks that it is).
//!
//! Written for clarity, not speed, and deliberately in a different arrangement than the cores: powers instead
//! of products, the printed grouping of (6), (21), (69)-(81) instead of the cores' factored forms.

use std::f64::consts::PI;
use turret_config::PlantConfig;

/// The constant physical parameters of Sections II and VI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Phys {
    pub m1: f64,
    pub m2: f64,
    pub r1: f64,
    pub r2: f64,
    pub g: f64,
    pub n: f64,
    pub kt: f64,
    pub ke: f64,
    pub j: f64,
    pub bm: f64,
    pub ja: f64,
    pub jb: f64,
    pub n_tilde: f64,
    pub ph: f64,
    pub km: f64,
    pub eta: f64,
    pub ldt: f64,
    pub la: f64,
    pub a0: f64,
    pub ba: f64,
    pub bb: f64,
}

impl Phys {
    /// Section VI's numbers as printed (nominal parts of J, B_m, B_a, B_b), typed in again.
    pub fn section_vi() -> Phys {
        Phys {
            m1: 5200.0,
            m2: 2088.15,
            r1: 4.12,
            r2: 8.5,
            g: 9.8,
            n: 20.0,
            kt: 1.85,
            ke: 23.7725,
            j: 0.021,
            bm: 0.0088,
            ja: 0.0495,
            jb: 0.012,
            n_tilde: 12.0,
            ph: 0.2,
            km: 2.7e-3,
            eta: 0.8,
            ldt: 0.4,
            la: 0.5,
            a0: 0.6f64.asin(),
            ba: 0.0153,
            bb: 0.0063,
        }
    }

    /// The same quantities read from a plant configuration (for tests that vary them).
    pub fn of(p: &PlantConfig) -> Phys {
        Phys {
            m1: p.m1_kg,
            m2: p.m2_kg,
            r1: p.r1_m,
            r2: p.r2_m,
            g: p.g_m_s2,
            n: p.n_gear,
            kt: p.kt_nm_per_a,
            ke: p.ke_v_s_per_rad,
            j: p.j_kg_m2,
            bm: p.bm_nm_s_per_rad,
            ja: p.ja_kg_m2,
            jb: p.jb_kg_m2,
            n_tilde: p.n_tilde,
            ph: p.ph_m,
            km: p.km_nm_per_a,
            eta: p.eta,
            ldt: p.ldt_m,
            la: p.la_m,
            a0: p.a0_rad,
            ba: p.ba_nm_s_per_rad,
            bb: p.bb_nm_s_per_rad,
        }
    }

    /// s1 of (19).
    pub fn s1(&self) -> f64 {
        2.0 * PI * self.eta * self.n_tilde * self.ldt * self.km / self.ph
    }

    /// s2 of (19).
    pub fn s2(&self) -> f64 {
        4.0 * PI.powi(2) * self.eta * self.n_tilde.powi(2) * self.la * self.ldt.powi(2) * (self.ja + self.jb)
            / self.ph.powi(2)
    }

    /// s3 of (19).
    pub fn s3(&self) -> f64 {
        4.0 * PI.powi(2) * self.eta * self.n_tilde.powi(2) * self.la * self.ldt.powi(2) / self.ph.powi(2)
    }

    /// (l_a^2 + l_dt^2 - 2 l_a l_dt cos(th2 + a0)), the square of the cylinder length of (12).
    pub fn l_squared(&self, th2: f64) -> f64 {
        self.la.powi(2) + self.ldt.powi(2) - 2.0 * self.la * self.ldt * (th2 + self.a0).cos()
    }

    /// M1 of (27) at joint angle th2 (the bracket of (1a)).
    pub fn m1_of(&self, th2: f64) -> f64 {
        let (m1, m2, r1, r2) = (self.m1, self.m2, self.r1, self.r2);
        m1 * r1.powi(2) / 2.0 + m2 * r1.powi(2) + m2 * r1 * r2 * th2.cos() + m2 * r2.powi(2) * th2.cos().powi(2) / 3.0
    }

    /// G1 of (28).
    pub fn g1_of(&self, th2: f64) -> f64 {
        self.m2 * self.r1 * self.r2 * th2.sin() + self.m2 * self.r2.powi(2) * (2.0 * th2).sin() / 3.0
    }
}

/// The values the uncertain quantities take at one instant: J, B_m, B_a, B_b and the torques d1, d_t, d2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actual {
    pub j: f64,
    pub bm: f64,
    pub ba: f64,
    pub bb: f64,
    pub d1: f64,
    pub dt: f64,
    pub d2: f64,
}

impl Actual {
    /// Nominal parameters, no disturbance.
    pub fn nominal(p: &Phys) -> Actual {
        Actual { j: p.j, bm: p.bm, ba: p.ba, bb: p.bb, d1: 0.0, dt: 0.0, d2: 0.0 }
    }
}

/// Joint accelerations [th1'', th2''] by (6) and (21) as printed, z = [th1, th1', th2, th2'], u = [u_m, u_c].
pub fn joint_accelerations(p: &Phys, a: &Actual, z: [f64; 4], u: [f64; 2]) -> [f64; 2] {
    let [_, th1d, th2, th2d] = z;
    // (6): every term carries (M1 + J N^2)^-1.
    let inv = 1.0 / (p.m1_of(th2) + a.j * p.n.powi(2));
    let th1dd = inv * p.g1_of(th2) * th1d * th2d - inv * (p.ke * p.n.powi(2) + a.bm * p.n.powi(2)) * th1d
        + p.kt * p.n * inv * u[0]
        - inv * (a.d1 - a.dt);
    // (21), with (...)^(-1/2) and (...)^(-3/2) of the printed text.
    let l2 = p.l_squared(th2);
    let phi = th2 + p.a0;
    let bracket = p.m2 * p.r2.powi(2) / 3.0 + p.s2() * l2.powf(-0.5) * phi.sin();
    let braces = p.s2() * p.la * p.ldt * l2.powf(-1.5) * phi.sin().powi(2) * th2d.powi(2)
        - p.s2() * l2.powf(-0.5) * phi.cos() * th2d.powi(2)
        - p.s3() * (a.ba + a.bb) * l2.powf(-0.5) * phi.sin() * th2d
        - p.m2 * p.r1 * p.r2 * th2.sin() * th1d.powi(2) / 2.0
        - p.m2 * p.r2.powi(2) * (2.0 * th2).sin() * th1d.powi(2) / 6.0
        - p.m2 * p.g * p.r2 * th2.cos() / 2.0
        - a.d2
        + p.s1() * u[1];
    [th1dd, braces / bracket]
}

/// One instant as the controller sees it: joint state, road excitation thb and references thd (value, rate,
/// acceleration per axis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Instant {
    pub t: f64,
    pub th: [f64; 2],
    pub th_dot: [f64; 2],
    pub thb: [f64; 2],
    pub thb_dot: [f64; 2],
    pub thb_ddot: [f64; 2],
    pub thd: [f64; 2],
    pub thd_dot: [f64; 2],
    pub thd_ddot: [f64; 2],
}

impl Instant {
    /// x = [e1, e1', e2, e2'] of (22)-(23).
    pub fn x(&self) -> [f64; 4] {
        [
            self.th[0] + self.thb[0] - self.thd[0],
            self.th_dot[0] + self.thb_dot[0] - self.thd_dot[0],
            self.th[1] + self.thb[1] - self.thd[1],
            self.th_dot[1] + self.thb_dot[1] - self.thd_dot[1],
        ]
    }
}

/// The state-space terms of Section III at one instant, nominal parameters, nominal disturbances zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateSpace {
    /// D-bar of (35).
    pub d_bar: f64,
    /// B12 (38), B22 (46).
    pub b12: f64,
    pub b22: f64,
    /// M2, H2 of (31), (33) (brackets restored).
    pub m2: f64,
    pub h2: f64,
    /// omega + f12 of (41)-(42), f22 of (48).
    pub omega_f12: f64,
    pub f22: f64,
    /// G1 H1 - k_e N^2 - N^2 B_m-bar of (37) and (69).
    pub c12: f64,
}

/// (27)-(48) at an instant. With x12 - thb1' + thd1' = th1' (25) the printed forms reduce to joint rates.
pub fn state_space(p: &Phys, i: &Instant) -> StateSpace {
    let th2 = i.th[1];
    let (th1d, th2d) = (i.th_dot[0], i.th_dot[1]);
    let d_bar = 1.0 / (p.m1_of(th2) + p.n.powi(2) * p.j);
    let b12 = p.kt * p.n * d_bar;
    let h1 = th2d;
    let c12 = p.g1_of(th2) * h1 - p.ke * p.n.powi(2) - p.n.powi(2) * p.bm;
    // (41) + (42), the road acceleration in the place of "th1''".
    let omega_f12 = (p.g1_of(th2) * h1 * d_bar - p.ke * p.n.powi(2) * d_bar - p.n.powi(2) * d_bar * p.bm) * th1d
        + i.thb_ddot[0]
        - i.thd_ddot[0];
    let l = p.l_squared(th2).sqrt();
    let phi = th2 + p.a0;
    let m2 = 1.0 / (p.m2 * p.r2.powi(2) / 3.0 + p.s2() * phi.sin() / l);
    let g2 = p.s2() * p.la * p.ldt * phi.sin().powi(2) / l.powi(3) - p.s2() * phi.cos() / l;
    let h2 = -p.s3() * phi.sin() / l;
    let y2 = -p.m2 * p.r1 * p.r2 * th2.sin() / 2.0 - p.m2 * p.r2.powi(2) * (2.0 * th2).sin() / 6.0;
    let f22 = m2 * g2 * th2d.powi(2) + m2 * y2 * th1d.powi(2) - m2 * p.m2 * p.g * p.r2 * th2.cos() / 2.0
        + m2 * h2 * (p.ba + p.bb) * th2d
        + i.thb_ddot[1]
        - i.thd_ddot[1];
    StateSpace { d_bar, b12, b22: m2 * p.s1(), m2, h2, omega_f12, f22, c12 }
}

/// The design choices of Section VI: f_i2bar = -a_i x_i1 - b_i x_i2 (98)-(99), V1 = sum x_i^T P_i x_i.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Design {
    pub a: [f64; 2],
    pub b: [f64; 2],
    /// Q_i = [[q11, q12], [q12, q22]].
    pub q: [[f64; 3]; 2],
    pub gamma: f64,
    pub k1: f64,
    pub k2: f64,
}

impl Design {
    /// P_i of A_i^T P_i + P_i A_i + Q_i = 0 for A_i = [0 1; -a -b], in closed form: entry (1,1) gives
    /// p12 = q11 / (2a), entry (2,2) p22 = (q22 + 2 p12) / (2b), entry (1,2) p11 = a p22 + b p12 - q12.
    pub fn p(&self, axis: usize) -> [[f64; 2]; 2] {
        let (a, b) = (self.a[axis], self.b[axis]);
        let [q11, q12, q22] = self.q[axis];
        let p12 = q11 / (2.0 * a);
        let p22 = (q22 + 2.0 * p12) / (2.0 * b);
        let p11 = a * p22 + b * p12 - q12;
        [[p11, p12], [p12, p22]]
    }
}

/// What (69)-(81) give at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcExpectation {
    /// rho_1 .. rho_8 of (69)-(76).
    pub rho: [f64; 8],
    /// Pi-hat of (79).
    pub pi_hat: f64,
    /// grad_x V1^T B = [2 B12 (P1 x1)_2, 2 B22 (P2 x2)_2].
    pub grad_v_b: [f64; 2],
    /// (80): alpha-hat'.
    pub alpha_hat_dot: f64,
    /// (81): u = -gamma B^T grad V1 Pi^2, Pi = alpha-hat Pi-hat.
    pub u: [f64; 2],
    /// varpi_m, varpi_c of (40), (47).
    pub varpi: [f64; 2],
}

pub fn arc(p: &Phys, d: &Design, i: &Instant, alpha_hat: f64) -> ArcExpectation {
    let ss = state_space(p, i);
    let x = i.x();
    let f12_bar = -d.a[0] * x[0] - d.b[0] * x[1];
    let f22_bar = -d.a[1] * x[2] - d.b[1] * x[3];
    let (th1d, th2d) = (i.th_dot[0], i.th_dot[1]);
    let n2 = p.n.powi(2);
    // Nominal disturbances d1bar = dtbar = d2bar = 0 (Section VI's disturbances are zero-mean).
    let rho = [
        ((ss.c12 * th1d).abs() + (-f12_bar / ss.d_bar).abs()) / ss.b12,
        n2 * ss.d_bar * th1d.abs() / ss.b12,
        n2 * th1d.abs() / ss.b12,
        ss.d_bar / ss.b12,
        1.0 / ss.b12,
        (ss.m2 * ss.h2 * th2d / ss.b22).abs(),
        (ss.m2 / ss.b22).abs(),
        ss.omega_f12.abs() / ss.b12 + (ss.f22 / ss.b22).abs(),
    ];
    let pi_hat = rho.iter().map(|r| r.powi(2)).sum::<f64>().powf(0.5);
    let (p1, p2) = (d.p(0), d.p(1));
    // grad V1 = 2 [P1 x1; P2 x2]; B has B12 in row 2 and B22 in row 4.
    let grad = [
        2.0 * (p1[0][0] * x[0] + p1[0][1] * x[1]),
        2.0 * (p1[1][0] * x[0] + p1[1][1] * x[1]),
        2.0 * (p2[0][0] * x[2] + p2[0][1] * x[3]),
        2.0 * (p2[1][0] * x[2] + p2[1][1] * x[3]),
    ];
    let grad_v_b = [ss.b12 * grad[1], ss.b22 * grad[3]];
    let norm = grad_v_b[0].hypot(grad_v_b[1]);
    let alpha_hat_dot = d.k1 * pi_hat * norm / 2.0 - d.k2 * alpha_hat;
    let big_pi = alpha_hat * pi_hat;
    let u = [-d.gamma * grad_v_b[0] * big_pi.powi(2), -d.gamma * grad_v_b[1] * big_pi.powi(2)];
    ArcExpectation { rho, pi_hat, grad_v_b, alpha_hat_dot, u, varpi: [f12_bar / ss.b12, f22_bar / ss.b22] }
}
