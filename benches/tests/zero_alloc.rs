//! The pure cores of the hot path allocate nothing: one ARC update, one LQR update and one plant step,
//! repeated over a whole closed-loop transient, with a counting global allocator.

use turret_benches::counting_alloc::{CountingAlloc, allocations_on_this_thread};
use turret_benches::measurement_of;
use turret_config::{Config, Law};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fn closed_loop_allocations(law: Law) -> u64 {
    let mut config = Config::default();
    config.controller.law = law;
    closed_loop_allocations_of(&config)
}

fn closed_loop_allocations_of(config: &Config) -> u64 {
    let config = config.clone();
    let mut plant = turret_physics::Plant::new(&config);
    let mut ctl = turret_law::SampledController::new(&config).unwrap();
    let mut applied = [0.0; 2];
    let before = allocations_on_this_thread();
    for _ in 0..5000 {
        let Ok(cmd) = ctl.update(&measurement_of(&plant)) else { break };
        if plant.step(applied).is_err() {
            break;
        }
        applied = cmd.u_v;
    }
    allocations_on_this_thread() - before
}

#[test]
fn arc_update_and_plant_step_allocate_nothing() {
    assert_eq!(closed_loop_allocations(Law::Arc), 0);
}

#[test]
fn lqr_update_allocates_nothing() {
    assert_eq!(closed_loop_allocations(Law::Lqr), 0);
}

#[test]
fn paper_law_failing_allocates_nothing_either() {
    assert_eq!(closed_loop_allocations(Law::ArcPaper), 0);
}

#[test]
fn arc_sat_update_with_generator_and_saturation_allocates_nothing() {
    let mut config = Config::default();
    config.controller.law = Law::ArcSat;
    config.controller.saturate = true;
    config.controller.um_max_v = 3000.0;
    config.controller.uc_max_v = 3.0e5;
    assert_eq!(closed_loop_allocations_of(&config), 0);
}

#[test]
fn shaped_arc_update_allocates_nothing() {
    let mut config = Config::default();
    config.controller.reference_shaping = turret_config::ReferenceShaping::On;
    assert_eq!(closed_loop_allocations_of(&config), 0);
}

#[test]
fn the_counter_counts() {
    let before = allocations_on_this_thread();
    let v: Vec<u64> = Vec::with_capacity(16);
    std::hint::black_box(&v);
    assert!(allocations_on_this_thread() > before, "a test that cannot fail proves nothing");
}

#[test]
fn same_period_plant_step_in_two_pieces_allocates_nothing() {
    let config = Config::default();
    let mut plant = turret_physics::Plant::new(&config);
    let mut ctl = turret_law::SampledController::new(&config).unwrap();
    let mut held = [0.0; 2];
    let before = allocations_on_this_thread();
    for _ in 0..5000 {
        let Ok(cmd) = ctl.update(&measurement_of(&plant)) else { break };
        if plant.step_switched(held, cmd.u_v, 0.01).is_err() {
            break;
        }
        held = cmd.u_v;
    }
    assert_eq!(allocations_on_this_thread() - before, 0);
    assert!(plant.steps() > 4000, "the closed loop ran: {} steps", plant.steps());
}
