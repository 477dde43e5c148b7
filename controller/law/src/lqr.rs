//! The LQR baseline (100)-(102): the nominal model linearised about x = 0, t = 0, and the Riccati equation
//! with the paper's factor 2 kept as printed (A^T P + P A - 2 P B R^-1 B^T P + Q = 0), u = -R^-1 B^T P x.
//!
//! The paper leaves open whether u is the applied voltage or u1 - varpi; here the LQR drives the applied
//! voltages u1 directly (a standard LQR on the linearised plant has no varpi).

use crate::model::NominalModel;
use crate::solve::care4;
use crate::{Command, DesignError, LawError, Measurement, References};
use nalgebra::{Matrix2, Matrix4, SMatrix};
use turret_config::Config;

/// The LQR baseline: the gain K of (102) from the Riccati solution of the start-up linearisation.
#[derive(Debug, Clone, Copy)]
pub struct Lqr {
    model: NominalModel,
    refs: References,
    /// u1 = -K x.
    k: SMatrix<f64, 2, 4>,
    a: Matrix4<f64>,
    b: SMatrix<f64, 4, 2>,
    p: Matrix4<f64>,
}

impl Lqr {
    /// Linearises the nominal model of `config` and solves (101) for K.
    pub fn new(config: &Config) -> Result<Self, DesignError> {
        let model = NominalModel::from_config(&config.plant);
        let refs = References::from_config(config);
        let (a, b) = linearise(&model, &refs, config);
        let c = &config.controller;
        let q = Matrix4::from_diagonal(&nalgebra::Vector4::from_column_slice(&c.lqr_q_diag));
        let r_inv = Matrix2::from_diagonal(&nalgebra::Vector2::new(1.0 / c.lqr_r_diag[0], 1.0 / c.lqr_r_diag[1]));
        let s = 2.0 * b * r_inv * b.transpose();
        let p = care4(&a, &s, &q).ok_or(DesignError::Riccati)?;
        let k = r_inv * b.transpose() * p;
        Ok(Lqr { model, refs, k, a, b, p })
    }

    /// A new reference is tracked with the gain K of the start-up linearisation (K is not re-solved live).
    #[inline]
    pub(crate) fn apply(&mut self, p: &turret_config::LiveParams) {
        crate::arc::apply_references(&mut self.refs, p);
    }

    /// Starts the blend of a reference changed at the boundary, at the update's time `t_s`.
    #[inline]
    pub(crate) fn begin_retargets(&mut self, t_s: f64) {
        self.refs.begin(t_s);
    }

    /// A~, B~ of (100).
    pub fn linearisation(&self) -> (Matrix4<f64>, SMatrix<f64, 4, 2>) {
        (self.a, self.b)
    }

    /// P of the Riccati equation (101).
    pub fn riccati_p(&self) -> Matrix4<f64> {
        self.p
    }

    /// K = R^-1 B~^T P of (102).
    pub fn gain(&self) -> SMatrix<f64, 2, 4> {
        self.k
    }

    /// The command u1 = -K x at one measurement (the caller checked it).
    #[inline]
    pub fn eval(&self, m: &Measurement) -> Result<Command, LawError> {
        let r = self.refs.eval(m.t_s);
        let t = self.model.terms(m, &r);
        let x = nalgebra::Vector4::from_column_slice(&t.x);
        let u = -(self.k * x);
        let u_v = [u[0], u[1]];
        if !(u_v[0].is_finite() && u_v[1].is_finite()) {
            return Err(LawError::NonFiniteCommand);
        }
        let theta_hat_rad = [m.theta_rad[0] + m.theta_bar_rad[0], m.theta_rad[1] + m.theta_bar_rad[1]];
        Ok(Command { u_v, alpha_hat: 0.0, x: t.x, theta_hat_rad, flags: 0, reference: r })
    }
}

/// The measurement that corresponds to error state x at time t (inverse of (22)-(25)).
pub(crate) fn measurement_at(x: &[f64; 4], t_s: f64, refs: &References, config: &Config) -> Measurement {
    let r = refs.eval(t_s);
    let s = &config.scenario;
    let [b1, b1d, b1dd] = s.road1.eval3(t_s);
    let [b2, b2d, b2dd] = s.road2.eval3(t_s);
    Measurement {
        t_s,
        theta_rad: [x[0] - b1 + r[0].theta_d_rad, x[2] - b2 + r[1].theta_d_rad],
        theta_dot_rad_s: [x[1] - b1d + r[0].theta_d_dot_rad_s, x[3] - b2d + r[1].theta_d_dot_rad_s],
        theta_bar_rad: [b1, b2],
        theta_bar_dot_rad_s: [b1d, b2d],
        theta_bar_ddot_rad_s2: [b1dd, b2dd],
    }
}

/// Jacobians of the nominal x-dynamics at x = 0, t = 0 by central differences (the model is smooth and the
/// step is chosen for ~1e-10 relative accuracy); B~ is exact since the model is affine in u.
fn linearise(model: &NominalModel, refs: &References, config: &Config) -> (Matrix4<f64>, SMatrix<f64, 4, 2>) {
    let f = |x: &[f64; 4]| {
        let m = measurement_at(x, 0.0, refs, config);
        let t = model.terms(&m, &refs.eval(0.0));
        let [x12d, x22d] = model.predict_x_ddot(&t, [0.0, 0.0]);
        [x[1], x12d, x[3], x22d]
    };
    let mut a = Matrix4::zeros();
    let h = 1e-5;
    for j in 0..4 {
        let (mut xp, mut xm) = ([0.0; 4], [0.0; 4]);
        xp[j] = h;
        xm[j] = -h;
        let (fp, fm) = (f(&xp), f(&xm));
        for i in 0..4 {
            a[(i, j)] = (fp[i] - fm[i]) / (2.0 * h);
        }
    }
    let t0 = model.terms(&measurement_at(&[0.0; 4], 0.0, refs, config), &refs.eval(0.0));
    let mut b = SMatrix::<f64, 4, 2>::zeros();
    b[(1, 0)] = t0.b12;
    b[(3, 1)] = t0.b22;
    (a, b)
}
