//! The real-time pair through `turret run` and what reads or changes a live run: both timings and lock-step
//! against `turret sim`, replay of real-time runs, `turret set` and its authorization, the envelope, the trace's
//! rotation, MCAP, the Zenoh bridge, `turret watch` and the Foxglove bridge. One binary (its modules run
//! concurrently, two at a time): every test that runs a pair holds `turret_tests::rt_lock()`, so the pairs run
//! one after another; the tests without it are short refusals and usage errors (and one `turret sim` of a few
//! seconds in `trace_rotation`) that create no iceoryx2 service of their own.

mod envelope;
mod foxglove;
mod live_authz;
mod live_set;
mod replay;
mod run;
mod telemetry;
mod trace_rotation;
