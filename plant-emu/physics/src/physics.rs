//! The physical equations: turret (1a)+(5), barrel (1b)+(17) with the linkage (12)-(15).

use turret_config::PlantConfig;

/// Constant physical parameters, with the derived linkage constants s1, s2, s3 of (19).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Turret mass m1.
    pub m1_kg: f64,
    /// Barrel mass m2.
    pub m2_kg: f64,
    /// r1 of (1a).
    pub r1_m: f64,
    /// r2 of (1b).
    pub r2_m: f64,
    /// Gravity g.
    pub g_m_s2: f64,
    /// Turret gear ratio N.
    pub n_gear: f64,
    /// Motor torque constant kt.
    pub kt_nm_per_a: f64,
    /// Motor back-EMF constant ke.
    pub ke_v_s_per_rad: f64,
    /// Motor inertia J (nominal; Section VI varies it in time).
    pub j_kg_m2: f64,
    /// Motor viscous friction Bm (nominal).
    pub bm_nm_s_per_rad: f64,
    /// Viscous friction Ba (nominal).
    pub ba_nm_s_per_rad: f64,
    /// Viscous friction Bb (nominal).
    pub bb_nm_s_per_rad: f64,
    /// Linkage length la of (12).
    pub la_m: f64,
    /// Linkage length ldt of (12).
    pub ldt_m: f64,
    /// Linkage angle a0 of (12).
    pub a0_rad: f64,
    /// Linkage constant s1 of (19).
    pub s1: f64,
    /// Linkage constant s2 of (19).
    pub s2: f64,
    /// Linkage constant s3 of (19).
    pub s3: f64,
}

/// The parameters that vary in time (Section VI), evaluated at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeVarying {
    /// J(t).
    pub j_kg_m2: f64,
    /// Bm(t).
    pub bm_nm_s_per_rad: f64,
    /// Ba(t).
    pub ba_nm_s_per_rad: f64,
    /// Bb(t).
    pub bb_nm_s_per_rad: f64,
    /// Disturbance torque dt(t) of the motor.
    pub dt_nm: f64,
    /// Disturbance torque d1(t) of the turret.
    pub d1_nm: f64,
    /// Disturbance torque d2(t) of the barrel (with the cylinder's ft).
    pub d2_nm: f64,
}

/// Electric-cylinder linkage at one barrel angle: phi = th2 + a0 and the cylinder length L of (12).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linkage {
    /// sin(phi).
    pub sin_phi: f64,
    /// cos(phi).
    pub cos_phi: f64,
    /// Cylinder length L.
    pub l_m: f64,
}

impl Params {
    /// The parameters of a `[plant]` (or truth) table, with s1, s2, s3 computed from it.
    pub fn from_config(p: &PlantConfig) -> Params {
        let [s1, s2, s3] = p.linkage_constants();
        Params {
            m1_kg: p.m1_kg,
            m2_kg: p.m2_kg,
            r1_m: p.r1_m,
            r2_m: p.r2_m,
            g_m_s2: p.g_m_s2,
            n_gear: p.n_gear,
            kt_nm_per_a: p.kt_nm_per_a,
            ke_v_s_per_rad: p.ke_v_s_per_rad,
            j_kg_m2: p.j_kg_m2,
            bm_nm_s_per_rad: p.bm_nm_s_per_rad,
            ba_nm_s_per_rad: p.ba_nm_s_per_rad,
            bb_nm_s_per_rad: p.bb_nm_s_per_rad,
            la_m: p.la_m,
            ldt_m: p.ldt_m,
            a0_rad: p.a0_rad,
            s1,
            s2,
            s3,
        }
    }

    /// The nominal values of the time-varying parameters, without disturbances.
    pub fn nominal(&self) -> TimeVarying {
        TimeVarying {
            j_kg_m2: self.j_kg_m2,
            bm_nm_s_per_rad: self.bm_nm_s_per_rad,
            ba_nm_s_per_rad: self.ba_nm_s_per_rad,
            bb_nm_s_per_rad: self.bb_nm_s_per_rad,
            dt_nm: 0.0,
            d1_nm: 0.0,
            d2_nm: 0.0,
        }
    }

    /// The linkage at barrel angle `th2_rad`.
    #[inline]
    pub fn linkage(&self, th2_rad: f64) -> Linkage {
        let (sin_phi, cos_phi) = (th2_rad + self.a0_rad).sin_cos();
        let (la, ldt) = (self.la_m, self.ldt_m);
        // la > ldt keeps L >= la - ldt > 0 for every angle, so the square root never sees a negative.
        let l_m = (la * la + ldt * ldt - 2.0 * la * ldt * cos_phi).sqrt();
        Linkage { sin_phi, cos_phi, l_m }
    }

    /// Joint accelerations [th1'', th2''] from the physical equations.
    #[inline]
    pub fn accelerations(&self, tv: &TimeVarying, z: &[f64; 4], u_v: [f64; 2]) -> [f64; 2] {
        let [_, th1d, th2, th2d] = *z;
        let (m1, m2, r1, r2) = (self.m1_kg, self.m2_kg, self.r1_m, self.r2_m);
        let n2 = self.n_gear * self.n_gear;
        let (sin2, cos2) = th2.sin_cos();

        // Turret, (1a) with the motor and gear (2)-(5) substituted for tau_1.
        let m1_eff = 0.5 * m1 * r1 * r1
            + m2 * r1 * r1
            + m2 * r1 * r2 * cos2
            + m2 * r2 * r2 * cos2 * cos2 / 3.0
            + tv.j_kg_m2 * n2;
        let g1 = m2 * r1 * r2 * sin2 + m2 * r2 * r2 * (2.0 * th2).sin() / 3.0;
        let tau1 = g1 * th1d * th2d - (self.ke_v_s_per_rad + tv.bm_nm_s_per_rad) * n2 * th1d
            + self.kt_nm_per_a * self.n_gear * u_v[0]
            - (tv.d1_nm - tv.dt_nm);
        let th1dd = tau1 / m1_eff;

        // Barrel, (1b) with tau_2 of (17): the cylinder's inertia enters through theta_a'' of (15).
        let lk = self.linkage(th2);
        let l = lk.l_m;
        let inertia = m2 * r2 * r2 / 3.0 + self.s2 * lk.sin_phi / l;
        let rhs = self.s2 * self.la_m * self.ldt_m * lk.sin_phi * lk.sin_phi / (l * l * l) * th2d * th2d
            - self.s2 * lk.cos_phi / l * th2d * th2d
            - self.s3 * (tv.ba_nm_s_per_rad + tv.bb_nm_s_per_rad) * lk.sin_phi / l * th2d
            - 0.5 * g1 * th1d * th1d
            - 0.5 * m2 * self.g_m_s2 * r2 * cos2
            - tv.d2_nm
            + self.s1 * u_v[1];
        [th1dd, rhs / inertia]
    }
}
