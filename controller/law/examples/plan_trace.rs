//! The arc-sat plan beside the truth it is made for, along one closed loop: the gain ratio the plan has
//! learned (docs/arc-sat.md item 11) against the truth's own (its B_i over the model's at the same state),
//! the turret's bounds and its plan against where the turret is. A diagnostic for traces such as
//! docs/robustness.md's (seed 4's 711, seed 6's 564): `turret sweep scenario ID --law arc-sat --seed S --out
//! FILE.toml`, then
//!
//!   cargo run --release -p turret-law --example plan_trace -- FILE.toml [EVERY_MS]
//!
//! The loop is the plant stepped under the command of the period before (the one-sample delay) with the
//! file's sensor noise but not its timing faults, so it differs in detail from `turret sim` of the same file.

use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(path), every) = (args.first(), args.get(1).map(|s| s.parse::<usize>())) else {
        eprintln!("usage: plan_trace FILE.toml [EVERY_MS]  (a config whose controller.law is arc-sat)");
        return ExitCode::from(2);
    };
    let every = match every {
        None => 500,
        Some(Ok(n)) if n > 0 => n,
        Some(_) => {
            eprintln!("EVERY_MS must be a whole number of periods > 0, got {:?}", args[1]);
            return ExitCode::from(2);
        }
    };
    let c = match turret_config::Config::load(Some(std::path::Path::new(path))) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{path}: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut ctl = match turret_law::SampledController::new(&c) {
        Ok(ctl) if ctl.arc_sat().is_some() => ctl,
        Ok(_) => {
            eprintln!("{path}: controller.law is not arc-sat");
            return ExitCode::FAILURE;
        }
        Err(e) => {
            eprintln!("{path}: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut plant = turret_physics::Plant::new(&c);
    let nominal = turret_law::NominalModel::from_config(&c.plant);
    let truth = turret_law::NominalModel::from_config(&c.truth_plant());
    println!(
        "t_s,plan_ratio1,plan_ratio2,truth_ratio1,truth_ratio2,a_max1_rad_s2,v_max1_rad_s,theta_d1_rad,theta_d1dot_rad_s,theta_d1ddot_rad_s2,theta1_rad,theta2_rad,u_m_v"
    );
    let mut u_held = [0.0; 2];
    for k in 0..c.run.cycles(c.rt.period_ns) {
        let m = plant.sample();
        let cmd = match ctl.update(&m) {
            Ok(cmd) => cmd,
            Err(e) => {
                eprintln!("t = {} s: the law refused the state: {e:?}", m.t_s);
                return ExitCode::FAILURE;
            }
        };
        if let Err(e) = plant.step(u_held) {
            eprintln!("t = {} s: the plant failed: {e:?}", m.t_s);
            return ExitCode::FAILURE;
        }
        u_held = cmd.u_v;
        if k % every as u64 == 0 {
            let law = ctl.arc_sat().expect("checked above");
            let (l, ratio) = (law.generator_limits(), law.plan_gain_ratio());
            let r = law.generator_reference().expect("set by the first update");
            let (tn, tt) = (nominal.terms(&m, &cmd.reference), truth.terms(&m, &cmd.reference));
            println!(
                "{},{},{},{},{},{},{},{},{},{},{},{},{}",
                m.t_s,
                ratio[0],
                ratio[1],
                tt.b12 / tn.b12,
                tt.b22 / tn.b22,
                l[0].a_max_rad_s2,
                l[0].v_max_rad_s,
                r[0].theta_d_rad,
                r[0].theta_d_dot_rad_s,
                r[0].theta_d_ddot_rad_s2,
                m.theta_rad[0],
                m.theta_rad[1],
                cmd.u_v[0]
            );
        }
    }
    ExitCode::SUCCESS
}
