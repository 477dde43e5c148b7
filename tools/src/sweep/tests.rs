use super::draw::scenario;
use super::metrics::{Metrics, Outcome};
use super::spec::Spec;
use super::*;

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
        let s = scenario(&spec, [1000.0, 8.0e4], id);
        s.config.validate().unwrap_or_else(|e| panic!("scenario {id}: {e}"));
        let back = Config::from_toml_str(&s.config.to_toml_string()).unwrap();
        assert_eq!(back, s.config, "scenario {id} does not round-trip through its file");
        assert_eq!(s.values.len(), scenario(&spec, [1000.0, 8.0e4], 0).values.len());
    }
}

#[test]
fn a_scenario_depends_only_on_seed_and_id() {
    let spec = small();
    let a = scenario(&spec, [1.0, 2.0], 17);
    let _ = scenario(&spec, [1.0, 2.0], 3);
    let b = scenario(&spec, [1.0, 2.0], 17);
    assert_eq!(a.config, b.config);
    assert_eq!(a.values, b.values);
    assert_ne!(a.config, scenario(&spec, [1.0, 2.0], 18).config);
    let mut other = small();
    other.campaign.seed += 1;
    assert_ne!(a.config, scenario(&other, [1.0, 2.0], 17).config);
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
fn the_nominal_run_is_bounded_and_its_steady_state_voltages_are_positive() {
    let mut c = Config::default();
    c.run.duration_s = 6.0;
    assert_eq!(c.outcome.settle_s, 5.0);
    assert_eq!(run_scenario(&c).outcome, Outcome::Bounded);
    let u = nominal_steady_state_v(6.0).unwrap();
    assert!(u[0] > 0.0 && u[1] > 0.0, "{u:?}");
}
