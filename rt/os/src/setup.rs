//! RT set-up of the calling thread (and the process-wide memory lock). Each setting that cannot be
//! applied is recorded as one line naming it and why, and the process goes on best-effort (or the shell
//! refuses with `--require-rt`).

use nix::errno::Errno;
use nix::sched::{CpuSet, sched_setaffinity};
use nix::sys::mman::{MlockAllFlags, mlockall};
use nix::unistd::Pid;
use std::fs::File;
use std::io::Write;
use thread_priority::{
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadSchedulePolicy, set_thread_priority_and_policy,
    thread_native_id, thread_schedule_policy_param,
};

/// What a shell asks for.
#[derive(Debug, Clone, PartialEq)]
pub struct RtRequest {
    /// The CPU the calling thread is pinned to.
    pub cpu: usize,
    /// Its SCHED_FIFO priority (1..=99).
    pub priority: u8,
    /// Lock all current and future pages of the process (mlockall), the stack prefaulted first.
    pub mlockall: bool,
    /// Hold /dev/cpu_dma_latency at 0 (no deep C-states) while the guard lives.
    pub cpu_dma_latency: bool,
}

/// The RT settings in force after [`apply`] (what is in force, not what was asked), the values the shell
/// records in the status file's `rt`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Applied {
    /// `SCHED_FIFO`, `SCHED_RR` or `SCHED_OTHER`.
    pub policy: String,
    /// SCHED_FIFO priority in force (0 under SCHED_OTHER).
    pub priority: u8,
    /// The CPU the thread is pinned to, None if not pinned.
    pub cpu: Option<usize>,
    /// Whether all pages are locked.
    pub mlockall: bool,
    /// Whether /dev/cpu_dma_latency is held at 0.
    pub cpu_dma_latency: bool,
    /// Each setting that could not be applied, and why, one line each.
    pub failures: Vec<String>,
    /// The kernel's preemption model ([`crate::kernel::preemption`]).
    pub preempt_model: String,
    /// Where the model was read.
    pub preempt_source: String,
}

/// Settings in force; keeps /dev/cpu_dma_latency open (the kernel drops the request when it is closed).
#[derive(Debug)]
pub struct RtGuard {
    /// What was applied and, one line each, what failed and why.
    pub settings: Applied,
    _cpu_dma_latency: Option<File>,
}

/// Bytes of stack touched before the loop so the RT thread never page-faults on its own stack.
pub const PREFAULT_STACK_BYTES: usize = 256 * 1024;

fn hint(e: Errno, privilege: &str) -> String {
    match e {
        Errno::EPERM | Errno::EACCES => format!("{e:?}: needs {privilege}"),
        other => format!("{other:?}: {}", other.desc()),
    }
}

/// Number of online CPUs (from /sys, so it is not limited by our own affinity mask).
pub fn online_cpus() -> usize {
    let parsed = std::fs::read_to_string("/sys/devices/system/cpu/online").ok().and_then(|s| {
        let mut max = None;
        for part in s.trim().split(',') {
            let last = part.rsplit('-').next()?.parse::<usize>().ok()?;
            max = Some(max.map_or(last, |m: usize| m.max(last)));
        }
        max.map(|m| m + 1)
    });
    parsed.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1))
}

/// Touches PREFAULT_STACK_BYTES of stack so those pages are resident (and locked by mlockall).
#[inline(never)]
pub fn prefault_stack() {
    let mut buf = [0u8; PREFAULT_STACK_BYTES];
    let mut i = 0;
    while i < buf.len() {
        buf[i] = 1;
        i += 4096;
    }
    std::hint::black_box(&mut buf);
}

/// Applies the request to the calling thread (affinity, SCHED_FIFO, timer slack) and the process
/// (mlockall, cpu_dma_latency). Never fails: what could not be applied is in `settings.failures`.
pub fn apply(req: &RtRequest) -> RtGuard {
    let mut failures = Vec::new();

    let mut cpu = None;
    let mut set = CpuSet::new();
    match set.set(req.cpu).and_then(|_| sched_setaffinity(Pid::from_raw(0), &set)) {
        Ok(()) => cpu = Some(req.cpu),
        Err(e) => failures.push(format!(
            "CPU affinity to core {} refused ({}); the thread may migrate",
            req.cpu,
            hint(e, "CAP_SYS_NICE or root")
        )),
    }

    let fifo = ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo);
    let prio = ThreadPriority::try_from(req.priority);
    let fifo_result = match prio {
        Ok(p) => set_thread_priority_and_policy(thread_native_id(), p, fifo).map_err(|e| match e {
            thread_priority::Error::OS(code) => hint(Errno::from_raw(code), "CAP_SYS_NICE or root"),
            other => other.to_string(),
        }),
        Err(e) => Err(e.to_string()),
    };
    if let Err(why) = fifo_result {
        failures.push(format!(
            "SCHED_FIFO priority {} refused ({why}); running best-effort under SCHED_OTHER",
            req.priority
        ));
    }
    // Record what is in force, not what was asked.
    let (policy, priority) = match thread_schedule_policy_param(thread_native_id()) {
        Ok((ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo), param)) => {
            ("SCHED_FIFO".to_string(), param.sched_priority.clamp(0, 99) as u8)
        }
        Ok((ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::RoundRobin), param)) => {
            ("SCHED_RR".to_string(), param.sched_priority.clamp(0, 99) as u8)
        }
        _ => ("SCHED_OTHER".to_string(), 0),
    };

    if let Err(e) = nix::sys::prctl::set_timerslack(1) {
        failures.push(format!("timer slack 1 ns refused ({e:?}); sleeps may overshoot by the default 50 us"));
    }

    let mut locked = false;
    if req.mlockall {
        match mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
            Ok(()) => locked = true,
            Err(e) => failures.push(format!(
                "mlockall(MCL_CURRENT|MCL_FUTURE) refused ({}); pages may fault on the RT path",
                match e {
                    Errno::ENOMEM =>
                        "ENOMEM: RLIMIT_MEMLOCK too small, needs CAP_IPC_LOCK or a larger limit".to_string(),
                    other => hint(other, "CAP_IPC_LOCK or root"),
                }
            )),
        }
    }
    prefault_stack();

    let mut dma = None;
    if req.cpu_dma_latency {
        let opened = std::fs::OpenOptions::new().write(true).open("/dev/cpu_dma_latency");
        match opened.and_then(|mut f| f.write_all(&0i32.to_ne_bytes()).map(|_| f)) {
            Ok(f) => dma = Some(f),
            Err(e) => failures.push(format!(
                "/dev/cpu_dma_latency not held at 0 ({}); deep CPU idle states may add wake-up latency",
                match e.raw_os_error().map(Errno::from_raw) {
                    Some(errno) => hint(errno, "root (write access to /dev/cpu_dma_latency)"),
                    None => e.to_string(),
                }
            )),
        }
    }

    let preempt = crate::kernel::preemption();
    RtGuard {
        settings: Applied {
            policy,
            priority,
            cpu,
            mlockall: locked,
            cpu_dma_latency: dma.is_some(),
            failures,
            preempt_model: preempt.model,
            preempt_source: preempt.source,
        },
        _cpu_dma_latency: dma,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn online_cpus_is_positive() {
        assert!(online_cpus() >= 1);
    }

    #[test]
    fn apply_reports_every_setting_and_never_panics() {
        // Run in a helper thread so the test harness' threads keep their policy.
        let g = std::thread::spawn(|| {
            let g = apply(&RtRequest { cpu: 0, priority: 10, mlockall: false, cpu_dma_latency: false });
            (g.settings.clone(), g.settings.failures.len())
        })
        .join()
        .unwrap();
        let (s, n) = g;
        assert!(s.policy == "SCHED_FIFO" || s.failures.iter().any(|f| f.contains("SCHED_FIFO")), "{s:?}");
        assert!(!s.mlockall);
        assert_eq!(n, s.failures.len());
    }
}
