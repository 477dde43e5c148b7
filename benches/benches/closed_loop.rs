//! Closed-loop simulation speed at 1 kHz without trace output (the sweep's speed target, so that a campaign of a
//! thousand 10 s scenarios takes seconds: at least 1000 simulated
//! seconds per wall second per core, i.e. one simulated second in at most 1 ms). Each iteration is one
//! closed-loop second of the sampled ARC law on the RK4 truth plant with the one-sample delay, through the code
//! `turret sweep` runs, not a copy: `turret_sim::run_scenario` (the loop and the run's figures, what a sweep
//! scenario costs) and `turret_sim::sampled::sampled_rows` (the loop alone, rows dropped). Criterion's
//! elements/s are closed-loop cycles per second: divide by 1000 for simulated s per wall s.

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use turret_config::Config;
use turret_sim::run_scenario;
use turret_sim::sampled::sampled_rows;

fn closed_loop(c: &mut Criterion) {
    let mut one_s = Config::default();
    one_s.run.duration_s = 1.0;
    let cycles = one_s.run.cycles(one_s.rt.period_ns);
    assert_eq!(cycles, 1000, "one second at 1 kHz");

    let mut g = c.benchmark_group("closed_loop_1s");
    g.throughput(Throughput::Elements(cycles));
    g.bench_function("sweep scenario, t = 0-1 s (run_scenario: loop + figures)", |b| {
        b.iter(|| black_box(run_scenario(black_box(&one_s))))
    });
    g.bench_function("loop only, t = 0-1 s (sampled_rows)", |b| {
        b.iter(|| {
            for row in sampled_rows(black_box(&one_s)).expect("design") {
                black_box(row.expect("no divergence in the Section VI scenario"));
            }
        })
    });
    // A second in the middle of the run (t = 5-6 s): the transient is over, alpha-hat has grown.
    let mut ten_s = Config::default();
    ten_s.run.duration_s = 10.0;
    let mut mid = sampled_rows(&ten_s).expect("design");
    for _ in 0..5000 {
        mid.next().expect("a row").expect("no divergence");
    }
    g.bench_function("loop only, t = 5-6 s (sampled_rows)", |b| {
        b.iter_batched_ref(
            || mid.clone(),
            |run| {
                for row in run.by_ref().take(1000) {
                    black_box(row.expect("no divergence"));
                }
            },
            BatchSize::SmallInput,
        )
    });
    g.finish();
}

criterion_group!(benches, closed_loop);
criterion_main!(benches);
