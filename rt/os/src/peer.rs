//! Peer death, seen from the peer's process itself: a non-RT thread finds the process that publishes to us
//! (through a [`PeerDirectory`], e.g. iceoryx2's record of the service's publisher and its node) and blocks
//! until that process ends (kill -9, crash or exit), then sets a flag that the RT loop reads with one atomic
//! load per period: wait-free, no syscall on the RT thread.
//!
//! Two signals, the faster one first:
//! - the peer's **life lock** ([`crate::life`]), when the peer's process holds its role's slot: the kernel
//!   releases it first thing in the exit, about 0.1 ms after a kill -9. plant-emu and the controller hold one;
//! - a **pidfd** of the publisher's process, for any peer (a driver in Python or C that holds no life lock):
//!   it turns readable only after the kernel tore the address space down (1.3-6 ms for an mlocked process).
//!
//! The lock is watched only once its holder's pid is the publisher's, and an orderly release (unlock) sends the
//! watcher back to the pidfd, so a lock never speaks for another process than the one publishing.
//!
//! The peer may start after us and be restarted after its death: while no live peer is watched the thread looks
//! for a new publisher every [`RESCAN`], and acquiring one clears the flag.
//!
//! A reused pid is not taken for the peer: after `pidfd_open` the directory confirms that the publisher's node
//! is still alive by the IPC layer's own liveness check (a pidfd of a live process pins its pid).
//!
//! The thread runs SCHED_FIFO at priority 1 on every CPU when the process may (below both RT loops, above every
//! best-effort task, so that its wake-up on a death is not queued behind a build), best-effort otherwise.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU8, AtomicU64, Ordering};
use std::time::Duration;

use crate::life::{Holder, LifeSegment, Role, Wait};

/// How often the thread looks for a new publisher while no live peer is watched (and how long it blocks on a
/// watched peer's pidfd before it checks its stop flag).
pub const RESCAN: Duration = Duration::from_millis(2);
const BLOCK: Duration = Duration::from_millis(20);

/// The process publishing to us, as the directory knows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PeerProcess {
    /// An id unique to the publisher's node (a restarted peer has a new one).
    pub node: u128,
    /// Its process id, for the pidfd.
    pub pid: i32,
}

/// Where the watcher learns who the peer is.
pub trait PeerDirectory: Send + 'static {
    /// The process publishing on the watched service now, None when there is none.
    fn publisher(&mut self) -> Option<PeerProcess>;
    /// Whether `node` is alive by the IPC layer's own liveness check; None when that cannot be told.
    fn node_alive(&mut self, node: u128) -> Option<bool>;
}

// States of `Shared::state`; 0 (the default) = no peer acquired yet.
const ALIVE: u8 = 1;
const DEAD: u8 = 2;

#[derive(Debug, Default)]
struct Shared {
    /// 0, ALIVE or DEAD.
    state: AtomicU8,
    stop: AtomicBool,
    deaths: AtomicU64,
    acquired: AtomicU64,
    pid: AtomicI32,
    /// errno of a failed pidfd_open on a live peer (then only the silence window detects a lost peer).
    unwatchable: AtomicI32,
    /// Deaths told by the peer's life lock (the rest by its pidfd).
    deaths_by_lock: AtomicU64,
    /// Error number of a life lock that could not be waited on (then the pidfd watched that peer).
    lock_broken: AtomicI32,
}

/// What the RT loop holds: one atomic load per period.
#[derive(Debug, Clone)]
pub struct PeerFlag(Arc<Shared>);

impl PeerFlag {
    /// The peer's process has ended and no successor has been acquired yet.
    #[inline]
    pub fn is_dead(&self) -> bool {
        self.0.state.load(Ordering::Acquire) == DEAD
    }

    /// A flag that never reports a death (lock-step, unit tests).
    pub fn never() -> Self {
        PeerFlag(Arc::default())
    }
}

/// The watcher thread; stopped and joined on [`PeerWatch::stop`] or drop.
#[derive(Debug)]
pub struct PeerWatch {
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl PeerWatch {
    /// Starts watching the peer `directory` names, by its pidfd only.
    pub fn spawn(name: &str, directory: impl PeerDirectory) -> std::io::Result<PeerWatch> {
        Self::spawn_with_life(name, directory, None)
    }

    /// Starts watching the peer `directory` names, by the slot `life` of the segment where its process holds
    /// one, by its pidfd where not.
    pub fn spawn_with_life(
        name: &str,
        directory: impl PeerDirectory,
        life: Option<(LifeSegment, Role)>,
    ) -> std::io::Result<PeerWatch> {
        let shared = Arc::new(Shared::default());
        let s = shared.clone();
        let thread = std::thread::Builder::new().name(name.into()).spawn(move || {
            leave_rt_cpu();
            watch(&s, directory, life)
        })?;
        Ok(PeerWatch { shared, thread: Some(thread) })
    }

    /// The flag the RT loop reads every period: set while the peer's process is gone.
    pub fn flag(&self) -> PeerFlag {
        PeerFlag(self.shared.clone())
    }

    /// Peer processes seen to end.
    pub fn deaths(&self) -> u64 {
        self.shared.deaths.load(Ordering::Relaxed)
    }

    /// Of [`PeerWatch::deaths`], those told by the peer's life lock.
    pub fn deaths_by_lock(&self) -> u64 {
        self.shared.deaths_by_lock.load(Ordering::Relaxed)
    }

    /// Peer processes acquired (1 for a peer that never restarted).
    pub fn acquired(&self) -> u64 {
        self.shared.acquired.load(Ordering::Relaxed)
    }

    /// Why a live peer could not be watched, if it could not (then only the silence window applies).
    pub fn fault(&self) -> Option<String> {
        match self.shared.unwatchable.load(Ordering::Relaxed) {
            0 => match self.shared.lock_broken.load(Ordering::Relaxed) {
                0 => None,
                e => Some(format!(
                    "the peer's life lock could not be waited on ({}); its death was seen by its pidfd",
                    rustix::io::Errno::from_raw_os_error(e)
                )),
            },
            e => {
                let e = rustix::io::Errno::from_raw_os_error(e);
                Some(format!(
                    "pidfd_open of the peer (pid {}) failed with {e}; its death is seen only by the silence window",
                    self.shared.pid.load(Ordering::Relaxed)
                ))
            }
        }
    }

    /// Stops the watcher thread and waits for it (also done on drop).
    pub fn stop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for PeerWatch {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Off the RT CPU and the RT priority the spawning thread may have passed on: every CPU, SCHED_FIFO 1 if
/// allowed (a failure only costs wake-up latency on a loaded machine).
fn leave_rt_cpu() {
    use nix::sched::{CpuSet, sched_setaffinity};
    use thread_priority::{
        RealtimeThreadSchedulePolicy, ThreadPriority, ThreadSchedulePolicy, set_thread_priority_and_policy,
        thread_native_id,
    };
    let mut all = CpuSet::new();
    for cpu in 0..CpuSet::count() {
        let _ = all.set(cpu);
    }
    let _ = sched_setaffinity(nix::unistd::Pid::from_raw(0), &all);
    let fifo = ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo);
    // Where SCHED_FIFO is refused the spawning thread could not have it either: best-effort is what we have.
    if let Ok(p) = ThreadPriority::try_from(1u8) {
        let _ = set_thread_priority_and_policy(thread_native_id(), p, fifo);
    }
}

fn timespec(d: Duration) -> rustix::event::Timespec {
    rustix::event::Timespec { tv_sec: d.as_secs() as _, tv_nsec: d.subsec_nanos() as _ }
}

/// Blocks on `fd` up to `d`: true when the process ended.
fn ended(fd: &rustix::fd::OwnedFd, d: Duration) -> bool {
    use rustix::event::{PollFd, PollFlags, poll};
    let mut fds = [PollFd::new(fd, PollFlags::IN)];
    match poll(&mut fds, Some(&timespec(d))) {
        Ok(n) => n > 0 && !fds[0].revents().is_empty(),
        // EINTR and the like: look again on the next round.
        Err(_) => false,
    }
}

/// The peer's slot in the life segment; reopened when the segment was made anew (its last user removed it).
struct Life {
    seg: LifeSegment,
    role: Role,
}

impl Life {
    /// Whether the slot is held by `pid` now, or `pid` died holding it (then `Err`).
    fn held_by(&mut self, pid: i32) -> Result<bool, ()> {
        if !self.seg.is_current()
            && let Ok(seg) = LifeSegment::open(self.seg.path())
        {
            self.seg = seg;
        }
        match self.seg.holder(self.role) {
            Holder::Held(p) => Ok(p == pid),
            Holder::Died(p) if p == pid => Err(()),
            Holder::Died(_) | Holder::Free => Ok(false),
        }
    }
}

/// The peer being watched.
struct Watched {
    node: u128,
    pid: i32,
    fd: rustix::fd::OwnedFd,
    /// Its process holds its life lock: wait on that, not on the pidfd.
    by_lock: bool,
}

fn watch(s: &Shared, mut dir: impl PeerDirectory, life: Option<(LifeSegment, Role)>) {
    let mut life = life.map(|(seg, role)| Life { seg, role });
    let own_pid = std::process::id() as i32;
    let mut watched: Option<Watched> = None;
    // The node last seen dead: its publisher stays listed until someone cleans it up.
    let mut dead_node: Option<u128> = None;
    let die = |s: &Shared| {
        if s.state.swap(DEAD, Ordering::AcqRel) != DEAD {
            s.deaths.fetch_add(1, Ordering::Relaxed);
        }
    };
    // A pidfd of another process than the peer's (the peer in another pid namespace): not watched again.
    let mut unwatchable_node: Option<u128> = None;
    let unwatchable = |s: &Shared, pid: i32, e: rustix::io::Errno| {
        s.pid.store(pid, Ordering::Relaxed);
        s.unwatchable.store(e.raw_os_error(), Ordering::Relaxed);
    };
    while !s.stop.load(Ordering::Relaxed) {
        if let Some(w) = &mut watched {
            // The peer may take its lock after it started publishing: look each round until it holds it.
            let mut lock_death = false;
            if !w.by_lock
                && let Some(l) = &mut life
            {
                match l.held_by(w.pid) {
                    Ok(held) => w.by_lock = held,
                    Err(()) => lock_death = true,
                }
            }
            if !lock_death && w.by_lock {
                let l = life.as_mut().expect("by_lock is set only with a life segment");
                match l.seg.wait(l.role, BLOCK) {
                    Wait::Held => {}
                    Wait::Died(_) => lock_death = true,
                    // An orderly end (or a lock no longer usable): the pidfd tells when the process is gone.
                    Wait::Released => w.by_lock = false,
                    Wait::Broken(e) => {
                        s.lock_broken.store(e, Ordering::Relaxed);
                        w.by_lock = false;
                        life = None;
                    }
                }
            }
            if lock_death {
                // The kernel marks the lock only when its holder thread dies: no liveness check needed (the
                // node's own lock is released later in the same exit).
                dead_node = Some(w.node);
                watched = None;
                s.deaths_by_lock.fetch_add(u64::from(s.state.load(Ordering::Acquire) != DEAD), Ordering::Relaxed);
                die(s);
            } else if !w.by_lock && ended(&w.fd, BLOCK) {
                let (node, pid) = (w.node, w.pid);
                watched = None;
                // The node's liveness lock is released before the pidfd turns readable: a node still alive
                // means the pid was not the peer's.
                if dir.node_alive(node) == Some(true) {
                    unwatchable_node = Some(node);
                    unwatchable(s, pid, rustix::io::Errno::SRCH);
                } else {
                    dead_node = Some(node);
                    die(s);
                }
            }
            continue;
        }
        let Some(p) = dir
            .publisher()
            .filter(|p| p.pid != own_pid && Some(p.node) != dead_node && Some(p.node) != unwatchable_node)
        else {
            std::thread::sleep(RESCAN);
            continue;
        };
        let opened = rustix::process::Pid::from_raw(p.pid)
            .ok_or(rustix::io::Errno::SRCH)
            .and_then(|pid| rustix::process::pidfd_open(pid, rustix::process::PidfdFlags::empty()));
        match (opened, dir.node_alive(p.node)) {
            // Gone already (or its pid reused): a death, whether or not we had watched it before.
            (Ok(_), Some(false)) | (Err(rustix::io::Errno::SRCH), Some(false) | None) => {
                dead_node = Some(p.node);
                die(s);
            }
            (Ok(fd), _) => {
                s.pid.store(p.pid, Ordering::Relaxed);
                s.acquired.fetch_add(1, Ordering::Relaxed);
                s.state.store(ALIVE, Ordering::Release);
                watched = Some(Watched { node: p.node, pid: p.pid, fd, by_lock: false });
            }
            // No such pid here yet a live node (another pid namespace), or no pidfd support: report, keep trying.
            (Err(e), _) => {
                unwatchable(s, p.pid, e);
                std::thread::sleep(BLOCK);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::{Command, Stdio};
    use std::sync::Mutex;

    /// A directory over a shared slot the test fills in; `alive` is what its liveness check answers.
    struct Slot(Arc<Mutex<Option<PeerProcess>>>, Option<bool>);

    impl PeerDirectory for Slot {
        fn publisher(&mut self) -> Option<PeerProcess> {
            *self.0.lock().unwrap()
        }
        fn node_alive(&mut self, _: u128) -> Option<bool> {
            self.1
        }
    }

    fn wait_until(mut cond: impl FnMut() -> bool) -> bool {
        let t = std::time::Instant::now();
        while t.elapsed() < Duration::from_secs(10) {
            if cond() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        false
    }

    fn sleeper() -> std::process::Child {
        Command::new("sleep").arg("30").stdin(Stdio::null()).spawn().expect("spawn sleep")
    }

    #[test]
    fn a_killed_peer_is_seen_dead_and_a_restarted_one_is_acquired() {
        let slot = Arc::new(Mutex::new(None));
        let mut w = PeerWatch::spawn("peer-test", Slot(slot.clone(), None)).unwrap();
        let flag = w.flag();
        assert!(!flag.is_dead(), "no peer yet is not a dead one");
        for round in 1..=3u64 {
            let mut child = sleeper();
            *slot.lock().unwrap() = Some(PeerProcess { node: u128::from(round), pid: child.id() as i32 });
            assert!(wait_until(|| w.acquired() == round), "peer {round} not acquired");
            assert!(!flag.is_dead());
            child.kill().unwrap();
            // Not reaped yet: a zombie has ended as far as the pidfd is concerned.
            assert!(wait_until(|| flag.is_dead()), "death {round} not seen");
            assert_eq!(w.deaths(), round);
            child.wait().unwrap();
        }
        assert_eq!(w.fault(), None);
        w.stop();
    }

    #[test]
    fn a_listed_publisher_whose_process_is_gone_is_dead_and_counted_once() {
        let mut child = sleeper();
        let pid = child.id() as i32;
        child.kill().unwrap();
        child.wait().unwrap();
        let slot = Arc::new(Mutex::new(Some(PeerProcess { node: 7, pid })));
        let w = PeerWatch::spawn("peer-test", Slot(slot, None)).unwrap();
        assert!(wait_until(|| w.flag().is_dead()));
        std::thread::sleep(RESCAN * 5);
        assert_eq!(w.deaths(), 1, "the same dead node is one death");
        assert_eq!(w.acquired(), 0);
    }

    #[test]
    fn our_own_pid_is_never_the_peer() {
        let slot = Arc::new(Mutex::new(Some(PeerProcess { node: 1, pid: std::process::id() as i32 })));
        let w = PeerWatch::spawn("peer-test", Slot(slot, None)).unwrap();
        std::thread::sleep(RESCAN * 5);
        assert_eq!(w.acquired(), 0);
        assert!(!w.flag().is_dead());
    }

    #[test]
    fn a_pid_that_is_not_the_live_nodes_is_reported_unwatchable_never_a_death() {
        // The node is alive by the IPC layer's check, yet its pid names no process here or one that ends: the
        // peer is in another pid namespace. Never a death (that would hold the safe state for good).
        let mut child = sleeper();
        let pid = child.id() as i32;
        child.kill().unwrap();
        child.wait().unwrap();
        let slot = Arc::new(Mutex::new(Some(PeerProcess { node: 9, pid })));
        let w = PeerWatch::spawn("peer-test", Slot(slot.clone(), Some(true))).unwrap();
        assert!(wait_until(|| w.fault().is_some()), "no fault for an unwatchable peer");
        assert!(!w.flag().is_dead());
        drop(w);
        let mut other = sleeper();
        *slot.lock().unwrap() = Some(PeerProcess { node: 10, pid: other.id() as i32 });
        let w = PeerWatch::spawn("peer-test", Slot(slot, Some(true))).unwrap();
        assert!(wait_until(|| w.acquired() == 1));
        other.kill().unwrap();
        assert!(wait_until(|| w.fault().is_some()), "an ended process of a live node is not the peer");
        assert!(!w.flag().is_dead());
        assert_eq!(w.deaths(), 0);
        other.wait().unwrap();
    }

    #[test]
    fn the_never_flag_is_never_dead() {
        assert!(!PeerFlag::never().is_dead());
    }
}
