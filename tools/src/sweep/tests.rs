use super::draw::scenario;
use super::metrics::{Metrics, Outcome};
use super::spec::Spec;
use super::*;
use turret_config::{Config, Law};

fn small() -> Spec {
    let mut s = Spec::builtin();
    s.campaign.duration_s = 0.5;
    s.outcome.settle_s = 0.25;
    s
}

#[test]
fn every_drawn_scenario_is_a_valid_configuration_that_round_trips() {
    let spec = Spec::builtin();
    for id in 0..200 {
        let s = scenario(&spec, id);
        s.config.validate().unwrap_or_else(|e| panic!("scenario {id}: {e}"));
        let back = Config::from_toml_str(&s.config.to_toml_string()).unwrap();
        assert_eq!(back, s.config, "scenario {id} does not round-trip through its file");
        assert_eq!(s.values.len(), scenario(&spec, 0).values.len());
    }
}

#[test]
fn a_scenario_depends_only_on_seed_and_id() {
    let spec = small();
    let a = scenario(&spec, 17);
    let _ = scenario(&spec, 3);
    let b = scenario(&spec, 17);
    assert_eq!(a.config, b.config);
    assert_eq!(a.values, b.values);
    assert_ne!(a.config, scenario(&spec, 18).config);
    let mut other = small();
    other.campaign.seed += 1;
    assert_ne!(a.config, scenario(&other, 17).config);
}

#[test]
fn divergence_is_an_outcome_with_time_and_quantity() {
    let mut c = Config::default();
    c.run.duration_s = 0.1;
    c.controller.law = Law::ArcPaper;
    let m: Metrics = run_scenario(&c);
    assert_eq!(m.outcome, Outcome::Diverged);
    assert!(m.diverged_at_s.is_some_and(|t| t > 0.0 && t < 0.01), "{m:?}");
    assert!(m.diverged_quantity.as_deref().is_some_and(|q| q.starts_with("u_")), "{m:?}");
    let fields = m.to_fields();
    let back = Metrics::from_fields(&fields.iter().map(String::as_str).collect::<Vec<_>>()).unwrap();
    assert_eq!(back, m);
}

#[test]
fn the_nominal_run_is_bounded() {
    let mut c = Config::default();
    c.run.duration_s = 6.0;
    assert_eq!(c.outcome.settle_s, 5.0);
    assert_eq!(run_scenario(&c).outcome, Outcome::Bounded);
}

#[test]
fn limits_are_drawn_relative_to_the_scenarios_need_and_judged_against_it() {
    // limit / need below 1 on either actuator is infeasible, at or above 1 on both is feasible: the draw and
    // the verdict use the same needs.
    let spec = Spec::builtin();
    let col = |s: &draw::Scenario, name: &str| s.values.iter().find(|(n, _)| n == name).unwrap().1;
    let (mut feasible, mut infeasible) = (0, 0);
    for id in 0..200 {
        let s = scenario(&spec, id);
        let (um, uc) = (col(&s, "um_limit_rel"), col(&s, "uc_limit_rel"));
        let k = &s.config.controller;
        assert!((k.um_max_v - um * col(&s, "um_need_v")).abs() <= 1e-9 * k.um_max_v.abs().max(1.0));
        assert!((k.uc_max_v - uc * col(&s, "uc_need_v")).abs() <= 1e-9 * k.uc_max_v.abs().max(1.0));
        let need_met = um >= 1.0 && uc >= 1.0;
        assert_eq!(s.feasibility.feasible, need_met, "scenario {id}: {:?}", s.feasibility);
        if s.feasibility.feasible {
            assert!(s.feasibility.t_min_s <= spec.outcome.settle_s, "scenario {id}: {:?}", s.feasibility);
            feasible += 1;
        } else {
            assert!(!s.feasibility.reasons.is_empty());
            infeasible += 1;
        }
    }
    assert!(feasible > 50 && infeasible > 10, "{feasible} feasible, {infeasible} infeasible");
}

#[test]
fn the_lqr_baseline_is_designed_for_every_drawn_scenario_with_a_stable_closed_loop() {
    // The campaign's linearisations are badly scaled (B entries 1e-4 to 1e-6 against A of order 1) but always
    // stabilisable with Q > 0: a stabilising Riccati solution exists for each, and the design must find it.
    let spec = Spec::builtin();
    let mut refused = Vec::new();
    for id in 0..300 {
        let mut s = scenario(&spec, id);
        s.config.controller.law = Law::Lqr;
        match turret_law::Lqr::new(&s.config) {
            Ok(l) => {
                let (a, b) = l.linearisation();
                let r = s.config.controller.lqr_r_diag;
                let r_inv = nalgebra::Matrix2::from_diagonal(&nalgebra::Vector2::new(1.0 / r[0], 1.0 / r[1]));
                let sm = 2.0 * b * r_inv * b.transpose();
                let eig = (a - sm * l.riccati_p()).complex_eigenvalues();
                assert!(eig.iter().all(|e| e.re < 0.0), "scenario {id}: A - S P not Hurwitz: {eig}");
            }
            Err(e) => refused.push((id, e)),
        }
    }
    assert!(refused.is_empty(), "{} of 300 refused: {:?}", refused.len(), &refused[..refused.len().min(10)]);
}
