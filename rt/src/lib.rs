//! What both real-time shells (`controller`, `plant-emu`) share:
//! - [`setup`]: CPU affinity, SCHED_FIFO, mlockall with a prefaulted stack, /dev/cpu_dma_latency held at 0,
//!   1 ns timer slack; each failure is a value (a line in `RtSettings.failures`), never a panic;
//! - [`ticker`]: the absolute-deadline `clock_nanosleep` ticker on the grid t_k = k T with count-and-skip;
//! - [`signal`]: SIGINT/SIGTERM -> an atomic stop flag;
//! - [`kernel`]: the kernel's preemption model, recorded with the RT settings;
//! - [`hlog`]: HdrHistogram interval logs (V2 + DEFLATE, 1 s intervals) written off the RT thread;
//! - [`cli`]: the options both binaries take, config loading with overrides, and the status file;
//! - [`ring`]: the fixed wait-free SPSC ring (rtrb) from the RT thread to its writer thread.

pub mod cli;
pub mod hlog;
pub mod kernel;
pub mod setup;
pub mod signal;
pub mod ticker;

/// The fixed, preallocated, wait-free single-producer single-consumer ring to the non-RT writer thread.
pub mod ring {
    pub use rtrb::{Consumer, Producer, RingBuffer};
}

/// CLOCK_MONOTONIC now, ns (vDSO: no syscall on the RT path).
pub fn monotonic_now_ns() -> u64 {
    match nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC) {
        Ok(ts) => (ts.tv_sec() as u64).wrapping_mul(1_000_000_000).wrapping_add(ts.tv_nsec() as u64),
        Err(_) => 0,
    }
}
