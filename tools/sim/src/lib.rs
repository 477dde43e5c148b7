//! The closed loop that `turret sim` and `turret sweep` run (the sampled loop with its one-sample delay, driven
//! by the one cycle core; divergence as a value; the outcome metrics of a run), as a library so that the benches
//! measure this very code, not a copy of it.

pub mod divergence;
pub mod metrics;
pub mod sampled;

pub use divergence::Divergence;
use metrics::{Metrics, MetricsAcc};
use sampled::sampled_rows;
use turret_config::Config;

/// One scenario's closed loop, without a trace: what `turret sweep` runs per scenario. A divergence is an
/// outcome, never an error.
pub fn run_scenario(config: &Config) -> Metrics {
    let mut acc = MetricsAcc::new(&config.outcome);
    if config.controller.shapes_reference() {
        acc = acc.against_targets([config.scenario.reference1, config.scenario.reference2]);
    }
    let mut divergence = None;
    match sampled_rows(config) {
        Ok(run) => {
            for item in run {
                match item {
                    Ok(row) => acc.push(&row),
                    Err(d) => divergence = Some(d),
                }
            }
        }
        Err(e) => {
            divergence =
                Some(Divergence { t_s: 0.0, cycle: 0, quantity: "control design".to_string(), detail: e.to_string() })
        }
    }
    acc.finish(divergence.as_ref())
}
