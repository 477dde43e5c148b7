//! The physical equations: turret (1a)+(5), barrel (1b)+(17) with the linkage (12)-(15).

use turret_config::PlantConfig;

/// Constant physical parameters, with the derived linkage constants s1, s2, s3 of (19).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    pub m1_kg: f64,
    pub m2_kg: f64,
    pub r1_m: f64,
    pub r2_m: f64,
    pub g_m_s2: f64,
    pub n_gear: f64,
    pub kt_nm_per_a: f64,
    pub ke_v_s_per_rad: f64,
    pub j_kg_m2: f64,
    pub bm_nm_s_per_rad: f64,
    pub ba_nm_s_per_rad: f64,
    pub bb_nm_s_per_rad: f64,
    pub la_m: f64,
    pub ldt_m: f64,
    pub a0_rad: f64,
    pub s1: f64,
    pub s2: f64,
    pub s3: f64,
}

/// The parameters that vary in time (Section VI), evaluated at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeVarying {
    pub j_kg_m2: f64,
    pub bm_nm_s_per_rad: f64,
    pub ba_nm_s_per_rad: f64,
    pub bb_nm_s_per_rad: f64,
    pub dt_nm: f64,
    pub d1_nm: f64,
    pub d2_nm: f64,
}

/// Electric-cylinder linkage at one barrel angle: phi = th2 + a0 and the cylinder length L of (12).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linkage {
    pub sin_phi: f64,
    pub cos_phi: f64,
    pub l_m: f64,
}

impl Params {
    pub fn from_config(p: &PlantConfig) -> Params {
        let [s1, s2, s3] = crate::linkage_constants(p);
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
