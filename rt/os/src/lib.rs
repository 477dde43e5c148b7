#![warn(missing_docs)]
//! The OS primitives of the real-time processes, the lowest layer (as iceoryx2 layers its building blocks under
//! its services): each takes plain values and reports failures as small values, and none knows the command
//! line, the configuration, the status file or an error crate. `turret-rt` builds the process shell on it.
//! - [`ticker`]: the absolute-deadline `clock_nanosleep` ticker on the grid t_k = k T with count-and-skip;
//! - [`setup`]: CPU affinity, SCHED_FIFO, mlockall with a prefaulted stack, /dev/cpu_dma_latency held at 0,
//!   1 ns timer slack; each failure is a value (a line in [`setup::Applied::failures`]), never a panic;
//! - [`pool`]: the global allocator of both RT processes: TLSF over a locked pool on the RT threads;
//! - [`ring`]: the fixed wait-free SPSC ring (rtrb) from the RT thread to its writer thread;
//! - [`life`]: the life lock, a robust process-shared mutex each RT process holds, released by the kernel first
//!   thing when the process dies;
//! - [`peer`]: the peer-death watcher (the peer's life lock or a pidfd of its process, blocked on by a non-RT
//!   thread), over any [`peer::PeerDirectory`];
//! - [`watchdog`]: the peer watchdog (silence counted over the owner's on-time periods, death immediate);
//! - [`signal`]: SIGINT/SIGTERM -> an atomic stop flag;
//! - [`kernel`]: the kernel's preemption model;
//! - [`panic`]: a panic on any thread ends the process (the release profile unwinds);
//! - the clock: [`monotonic_now_ns`], its failures counted ([`clock_read_errors`]).

pub mod kernel;
pub mod life;
pub mod panic;
pub mod peer;
pub mod pool;
pub mod setup;
pub mod signal;
pub mod ticker;
pub mod watchdog;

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

#[cfg(test)]
mod tests {
    #[test]
    fn a_clean_process_has_no_clock_faults_and_time_moves() {
        let a = super::monotonic_now_ns();
        let b = super::monotonic_now_ns();
        assert!(a > 0 && b >= a);
        assert_eq!(super::clock_read_errors(), (0, None));
        assert_eq!(super::clock_read_fault(), None);
    }

    /// The layer's point: nothing of the shell above it. Its manifest names no command-line, error or
    /// configuration crate, nor any turret crate.
    #[test]
    fn the_primitives_depend_on_no_shell_crate() {
        let manifest = include_str!("../Cargo.toml");
        let deps = manifest.split("[dependencies]").nth(1).unwrap().split("\n[").next().unwrap();
        for line in deps.lines().filter(|l| !l.trim().is_empty() && !l.starts_with('#')) {
            let name = line.split(['.', '=', ' ']).next().unwrap();
            assert!(
                !["clap", "anyhow", "serde_json", "hdrhistogram", "iceoryx2"].contains(&name)
                    && !name.starts_with("turret")
                    && name != "ipc-types",
                "turret-os depends on {name}"
            );
        }
    }
}
