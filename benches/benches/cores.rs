//! Cost of one sampled ARC update, one LQR update and one RK4 plant step (the pure cores of the 1 kHz loop).
//! Zero allocations per call are proven by `tests/zero_alloc.rs` in this package.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use turret_benches::{measurement_of, mid_transient};
use turret_config::{Config, Law};

fn cores(c: &mut Criterion) {
    let config = Config::default();
    let (plant, ctl) = mid_transient(&config);
    let m = measurement_of(&plant);

    let mut arc = ctl;
    c.bench_function("arc_update (sampled, capped)", |b| b.iter(|| arc.update(black_box(&m))));

    let mut lqr_cfg = config.clone();
    lqr_cfg.controller.law = Law::Lqr;
    let mut lqr = turret_law::SampledController::new(&lqr_cfg).expect("LQR design");
    c.bench_function("lqr_update", |b| b.iter(|| lqr.update(black_box(&m))));

    let u = [-123.0, 4.5e4];
    c.bench_function("plant_step (RK4, 1 ms)", |b| {
        b.iter_batched_ref(|| plant.clone(), |p| p.step(black_box(u)), criterion::BatchSize::SmallInput)
    });
}

criterion_group!(benches, cores);
criterion_main!(benches);
