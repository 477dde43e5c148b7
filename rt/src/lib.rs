#![warn(missing_docs)]
//! The process shell of both real-time programs (`controller`, `plant-emu`), over the OS primitives of
//! [`turret_os`] (re-exported here under their names: [`ticker`], [`setup`], [`pool`], [`ring`], [`life`],
//! [`peer`], [`watchdog`], [`signal`], [`kernel`], the clock):
//! - [`program`]: the one start-up and shut-down sequence, [`run`] over the [`RtProcess`] each binary is;
//! - [`process`]: the RT-process skeleton's steps around each binary's own cycle: output directory, RT set-up and the
//!   `--require-rt` refusal, ports and the dead nodes' clean-up, the peer watcher, the pool, the status file;
//! - [`writer`]: the one non-RT writer thread: drains the ring, records the interval logs, keeps the fault list,
//!   hands each record to the process's [`writer::Sink`];
//! - [`hlog`]: HdrHistogram interval logs (V2 + DEFLATE, 1 s intervals) written off the RT thread;
//! - [`cli`]: the options both binaries take, config loading with overrides, and the status file;
//! - [`trace_out`]: the trace's layout (decimation, rotation) from the configuration.
//!
//! What this layer adds to a primitive is what the status file and the command line need of it: the pool's
//! status counters ([`pool::status_counters`]), the record of the RT settings ([`setup::record`]), the
//! iceoryx2 publisher as the peer watcher's directory ([`process::PublisherDirectory`]).

pub mod cli;
pub mod hlog;
pub mod process;
pub mod program;
pub mod trace_out;
pub mod writer;

pub use program::{RtProcess, run};
pub use turret_os::{clock_read_errors, clock_read_fault, monotonic_now_ns, try_monotonic_now_ns};
pub use turret_os::{kernel, life, peer, ring, signal, ticker, watchdog};

/// The locked TLSF pool ([`turret_os::pool`]) and its figures as status counters.
pub mod pool {
    pub use turret_os::pool::*;
    use turret_telemetry::Counter;

    /// The pool's figures as status counters (`rt_system_allocs` is the one that must stay 0).
    pub fn status_counters() -> [(Counter, u64); 5] {
        let s = stats();
        [
            (Counter::RtPoolBytes, s.size_bytes as u64),
            (Counter::RtPoolPeakBytes, s.peak_bytes as u64),
            (Counter::RtPoolAllocs, s.pool_allocs),
            (Counter::RtSystemAllocs, s.rt_system_allocs),
            (Counter::RtSystemFrees, s.rt_system_frees),
        ]
    }
}

/// RT set-up ([`turret_os::setup`]) and its record in the status file.
pub mod setup {
    pub use turret_os::setup::*;
    use turret_telemetry::RtSettings;

    /// The status file's record of the settings `a` in force.
    pub fn record(a: &Applied) -> RtSettings {
        RtSettings {
            policy: a.policy.clone(),
            priority: a.priority,
            cpu: a.cpu,
            mlockall: a.mlockall,
            cpu_dma_latency: a.cpu_dma_latency,
            failures: a.failures.clone(),
            preempt_model: a.preempt_model.clone(),
            preempt_source: a.preempt_source.clone(),
        }
    }

    /// Settings of a process that asked for no RT set-up (lock-step).
    pub fn none() -> RtSettings {
        RtSettings { policy: "SCHED_OTHER".to_string(), ..Default::default() }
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
