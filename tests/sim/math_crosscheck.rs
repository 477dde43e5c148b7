//! The plant (physical form) and the controller's model (the paper's state-space form) are two independent
//! derivations of the same dynamics: with the uncertainties off they must predict the same accelerations.

use proptest::prelude::*;
use turret_config::{Config, Reference, UncertaintyConfig};
use turret_law::{Measurement, NominalModel, References};
use turret_physics::Plant;

fn nominal_config() -> Config {
    let mut c = Config::default();
    c.scenario.uncertainty = UncertaintyConfig::none();
    c.scenario.reference1 = Reference::Sine { offset_rad: 1.0, amplitude_rad: 0.5, freq_rad_s: 2.0, phase_rad: 0.1 };
    c.scenario.reference2 = Reference::SmoothStep { from_rad: 0.2, to_rad: 1.2, start_s: 0.5, duration_s: 3.0 };
    c
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]
    #[test]
    fn plant_and_model_accelerations_agree(
        th1 in -10.0f64..10.0, th1d in -3.0f64..3.0, th2 in -10.0f64..10.0, th2d in -3.0f64..3.0,
        t in 0.0f64..20.0, um in -1e5f64..1e5, uc in -1e7f64..1e7,
    ) {
        let c = nominal_config();
        let plant = Plant::new(&c);
        let z = [th1, th1d, th2, th2d];
        let dz = plant.derivative(t, &z, [um, uc]);
        let s = &c.scenario;
        let [b1, b1d, b1dd] = s.road1.eval3(t);
        let [b2, b2d, b2dd] = s.road2.eval3(t);
        let m = Measurement {
            t_s: t,
            theta_rad: [th1, th2],
            theta_dot_rad_s: [th1d, th2d],
            theta_bar_rad: [b1, b2],
            theta_bar_dot_rad_s: [b1d, b2d],
            theta_bar_ddot_rad_s2: [b1dd, b2dd],
        };
        let refs = References::from_config(&c);
        let r = refs.eval(t);
        let model = NominalModel::from_config(&c.plant);
        let terms = model.terms(&m, &r);
        let [x12d, x22d] = model.predict_x_ddot(&terms, [um, uc]);
        // e'' = th'' + thb'' - thd''.
        let want = [dz[1] + b1dd - r[0].theta_d_ddot_rad_s2, dz[3] + b2dd - r[1].theta_d_ddot_rad_s2];
        for (got, want) in [(x12d, want[0]), (x22d, want[1])] {
            // Scale by the largest term so a cancellation does not make the relative error meaningless.
            let scale = want.abs().max(terms.b12 * um.abs()).max(terms.b22 * uc.abs()).max(1.0);
            prop_assert!((got - want).abs() / scale < 1e-12, "model {got} plant {want}");
        }
    }
}
