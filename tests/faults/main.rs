//! The faults of docs/faults.md and docs/long-runs.md, through the release binaries: watchdogs both ways, peer
//! death and silence, signals, a diverging plant, hostile states, refused configurations, an unprivileged run and
//! a full disk. One binary (its modules run concurrently, two at a time): every test here runs a real-time pair
//! and holds `turret_tests::rt_lock()` for its whole length, so they run one after another; `sigterm` compares the
//! whole iceoryx2 directories before and after its run, which holds only because no test of this binary creates
//! iceoryx2 files without the lock.

mod disk_full;
mod divergence;
mod hostile;
mod peer_death;
mod refusals;
mod sigterm;
mod unprivileged;
mod watchdog;
