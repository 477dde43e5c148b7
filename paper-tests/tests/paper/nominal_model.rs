//! The controller's nominal model (26)-(50) against the paper's formulas and against (6), (21) written out
//! in physical form.

use crate::common::{close, config, instants, measurement};
use paper_tests::{Actual, Phys, joint_accelerations, state_space};
use turret_config::Config;
use turret_law::NominalModel;

#[test]
fn model_terms_are_27_to_48_at_chosen_states() {
    let c = config();
    let model = NominalModel::from_config(&c.plant);
    let p = Phys::of(&c.plant);
    for i in instants() {
        let r = turret_law::References::from_config(&c).eval(i.t);
        let t = model.terms(&measurement(&i), &r);
        let want = state_space(&p, &i);
        close(t.d_bar, want.d_bar, 1e-13, 0.0, "D-bar (35)");
        close(t.b12, want.b12, 1e-13, 0.0, "B12 (38)");
        close(t.b22, want.b22, 1e-13, 0.0, "B22 (46)");
        close(t.m2_inv_inertia, want.m2, 1e-13, 0.0, "M2 (31)");
        close(t.h2, want.h2, 1e-13, 0.0, "H2 (33)");
        close(t.c12, want.c12, 1e-13, 0.0, "G1 H1 - ke N^2 - N^2 Bm");
        close(t.drift12, want.omega_f12, 1e-12, 1e-9, "omega + f12 (41)-(42)");
        close(t.drift22, want.f22, 1e-12, 1e-9, "f22 (48)");
        assert_eq!(t.joint_rate_rad_s, i.th_dot);
        for k in 0..4 {
            close(t.x[k], i.x()[k], 1e-14, 1e-12, "x (22)-(23)");
        }
    }
}

/// The model's x'' with input u equals e'' = th'' + thb'' - thd'' of the physical form (6), (21).
#[test]
fn predicted_error_acceleration_is_the_physical_form_plus_road_minus_reference() {
    let c = config();
    let model = NominalModel::from_config(&c.plant);
    let p = Phys::of(&c.plant);
    for i in instants() {
        let r = turret_law::References::from_config(&c).eval(i.t);
        let t = model.terms(&measurement(&i), &r);
        for u in [[0.0, 0.0], [2.0e3, -4.0e4], [-7.0e2, 9.0e5]] {
            let got = model.predict_x_ddot(&t, u);
            let z = [i.th[0], i.th_dot[0], i.th[1], i.th_dot[1]];
            let th_dd = joint_accelerations(&p, &Actual::nominal(&p), z, u);
            for k in 0..2 {
                let want = th_dd[k] + i.thb_ddot[k] - i.thd_ddot[k];
                let scale = (t.b12 * u[0]).abs().max((t.b22 * u[1]).abs()).max(1.0);
                close(got[k], want, 1e-12, scale, "x'' of axis");
            }
        }
    }
}

#[test]
fn section_vi_defaults_are_the_printed_numbers() {
    // The configuration's defaults are what the paper prints; the other tests read them from the config.
    assert_eq!(Phys::of(&Config::default().plant), Phys::section_vi());
}
