#![warn(missing_docs)]
//! What both real-time shells (`controller`, `plant-emu`) share:
//! - [`process`]: the RT-process skeleton around each binary's own cycle: output directory, RT set-up and the
//!   `--require-rt` refusal, ports and the dead nodes' clean-up, the peer watcher, the pool, the status file;
//! - [`writer`]: the one non-RT writer thread: drains the ring, records the interval logs, keeps the fault list,
//!   hands each record to the process's [`writer::Sink`];
//! - [`setup`]: CPU affinity, SCHED_FIFO, mlockall with a prefaulted stack, /dev/cpu_dma_latency held at 0,
//!   1 ns timer slack; each failure is a value (a line in `RtSettings.failures`), never a panic;
//! - [`ticker`]: the absolute-deadline `clock_nanosleep` ticker on the grid t_k = k T with count-and-skip;
//! - [`signal`]: SIGINT/SIGTERM -> an atomic stop flag;
//! - [`kernel`]: the kernel's preemption model, recorded with the RT settings;
//! - [`hlog`]: HdrHistogram interval logs (V2 + DEFLATE, 1 s intervals) written off the RT thread;
//! - [`cli`]: the options both binaries take, config loading with overrides, and the status file;
//! - [`pool`]: the global allocator of both RT processes: TLSF over a locked pool on the RT threads;
//! - [`ring`]: the fixed wait-free SPSC ring (rtrb) from the RT thread to its writer thread;
//! - [`watchdog`]: the peer watchdog (silence counted over the owner's on-time periods, death immediate);
//! - [`peer`]: the peer-death watcher (the peer's life lock or a pidfd of its process, blocked on by a non-RT
//!   thread);
//! - [`life`]: the life lock, a robust process-shared mutex each RT process holds, released by the kernel first
//!   thing when the process dies;
//! - [`trace_out`]: the trace's layout (decimation, rotation) from the configuration.

pub mod cli;
pub mod hlog;
pub mod kernel;
pub mod life;
pub mod peer;
pub mod pool;
pub mod process;
pub mod setup;
pub mod signal;
pub mod ticker;
pub mod trace_out;
pub mod watchdog;
pub mod writer;

use std::sync::atomic::{AtomicI32, AtomicU64, Ordering};

/// The fixed, preallocated, wait-free single-producer single-consumer ring to the non-RT writer thread.
pub mod ring {
    pub use rtrb::{Consumer, Producer, RingBuffer};
}

static CLOCK_READ_ERRORS: AtomicU64 = AtomicU64::new(0);
static LAST_CLOCK_ERRNO: AtomicI32 = AtomicI32::new(0);
static LAST_GOOD_NOW_NS: AtomicU64 = AtomicU64::new(0);

/// CLOCK_MONOTONIC now, ns, or the errno of a failed `clock_gettime`.
#[inline]
pub fn try_monotonic_now_ns() -> Result<u64, nix::errno::Errno> {
    nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC)
        .map(|ts| (ts.tv_sec() as u64).wrapping_mul(1_000_000_000).wrapping_add(ts.tv_nsec() as u64))
}

/// CLOCK_MONOTONIC now, ns (vDSO: no syscall on the RT path). A failed read is never a silent 0: it is
/// counted ([`clock_read_errors`], which the processes report as a fault with the errno) and the last good
/// reading is returned, so time never runs backwards.
#[inline]
pub fn monotonic_now_ns() -> u64 {
    match try_monotonic_now_ns() {
        Ok(t) => {
            LAST_GOOD_NOW_NS.store(t, Ordering::Relaxed);
            t
        }
        Err(e) => {
            CLOCK_READ_ERRORS.fetch_add(1, Ordering::Relaxed);
            LAST_CLOCK_ERRNO.store(e as i32, Ordering::Relaxed);
            LAST_GOOD_NOW_NS.load(Ordering::Relaxed)
        }
    }
}

/// How many CLOCK_MONOTONIC reads of this process failed, and the errno of the last failure.
pub fn clock_read_errors() -> (u64, Option<nix::errno::Errno>) {
    let n = CLOCK_READ_ERRORS.load(Ordering::Relaxed);
    let e = LAST_CLOCK_ERRNO.load(Ordering::Relaxed);
    (n, (n > 0).then(|| nix::errno::Errno::from_raw(e)))
}

/// The fault line for failed clock reads, None when there were none.
pub fn clock_read_fault() -> Option<String> {
    match clock_read_errors() {
        (0, _) => None,
        (n, e) => Some(format!(
            "clock_gettime(CLOCK_MONOTONIC) failed {n} time(s), last with {}; the last good reading was used",
            e.map_or_else(|| "an unknown error".to_string(), |e| format!("{e} ({})", e.desc()))
        )),
    }
}

/// The faults of this process that no cycle reports by itself, as (kind, detail): failed clock reads and
/// RT allocations the pool could not serve. For the status file at the end of a run.
pub fn process_faults() -> Vec<(turret_telemetry::FaultKind, String)> {
    use turret_telemetry::FaultKind;
    let mut out = Vec::new();
    if let Some(d) = clock_read_fault() {
        out.push((FaultKind::ClockFault, d));
    }
    if let Some(d) = pool::fault() {
        out.push((FaultKind::RtAlloc, d));
    }
    out
}

#[cfg(test)]
mod clock_tests {
    #[test]
    fn a_clean_process_has_no_clock_faults_and_time_moves() {
        let a = super::monotonic_now_ns();
        let b = super::monotonic_now_ns();
        assert!(a > 0 && b >= a);
        assert_eq!(super::clock_read_errors(), (0, None));
        assert_eq!(super::clock_read_fault(), None);
    }
}
