//! A peer's death told at the start of its exit, not at its end: one robust, process-shared pthread mutex per
//! role (controller, plant) in a small shared file, locked by each RT process's main thread (the one that runs
//! its loop) for the whole run, and waited on by the other process's death watcher ([`crate::peer`]).
//!
//! Why: a pidfd turns readable only once the kernel has torn the dead process's address space down, which for our
//! mlocked RT processes takes 1.3-6 ms on this VM (docs/faults.md, "The watchdog"), more than the 2 periods the safe
//! state may take after a peer's death. The kernel walks a dying thread's robust-futex list first thing in its exit
//! (`exit_mm_release`, before the address space goes): it marks each mutex the thread held OWNER_DIED and wakes one
//! waiter, so the watcher blocked on the mutex returns `EOWNERDEAD` about 0.1 ms after `kill -9`, however much memory
//! the process had locked (`benches/scripts/exit_latency.py` measures both).
//!
//! Written by hand over `libc`: no maintained crate offers a robust process-shared mutex in a file mapping
//! (iceoryx2's own `bb-posix` mutex is robust but needs the same unsafe placement into shared memory). The
//! unsafe code is this file's: the mapping, and pthread calls on mutexes that live in it.
//!
//! The file is never trusted: it is created whole under a temporary name and linked into place (so no reader
//! sees it half made), and a file of another layout, size or user is refused. A crashed run's file is reused:
//! its dead holder's mutex is made consistent by whoever locks it next. The last process to end orderly
//! removes it. The protocol never blocks a loop: the holder locks before its loop and unlocks after it, the
//! watcher is a non-RT thread, and the RT loops only read the watcher's flag.

#![allow(unsafe_code)]

use std::cell::UnsafeCell;
use std::fs::File;
use std::marker::PhantomData;
use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::ptr::NonNull;
use std::sync::atomic::{AtomicI32, AtomicU64, Ordering};
use std::time::{Duration, Instant};

const MAGIC: [u8; 8] = *b"TURRLIFE";
const VERSION: u32 = 1;
/// The file's size: one page.
pub const SEGMENT_BYTES: usize = 4096;
/// How long [`LifeHold::acquire`] retries a slot that is busy (the other side's watcher probes it for a few
/// instructions at a time) before it reports the role taken.
const PATIENCE: Duration = Duration::from_millis(200);

/// Which process holds a slot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The controller process.
    Controller,
    /// The plant process (plant-emu or a driver).
    Plant,
}

impl Role {
    fn index(self) -> usize {
        match self {
            Role::Controller => 0,
            Role::Plant => 1,
        }
    }
    /// The peer's role.
    pub fn other(self) -> Role {
        match self {
            Role::Controller => Role::Plant,
            Role::Plant => Role::Controller,
        }
    }
    /// The role's name in messages.
    pub fn name(self) -> &'static str {
        match self {
            Role::Controller => "controller",
            Role::Plant => "plant",
        }
    }
}

#[repr(C)]
struct Slot {
    mutex: UnsafeCell<libc::pthread_mutex_t>,
    /// The holder's pid, written after it locked (0 after an orderly release); a dead holder's stays.
    holder_pid: AtomicI32,
}

#[repr(C)]
struct Segment {
    magic: [u8; 8],
    version: u32,
    /// `size_of::<pthread_mutex_t>()` of the creator: another C library's layout is refused.
    mutex_bytes: u32,
    slots: [Slot; 2],
    /// Orderly releases, for tests and curiosity.
    releases: AtomicU64,
}

const _: () = assert!(size_of::<Segment>() <= SEGMENT_BYTES);

/// Byte offsets of the segment's fields, the layout docs/driver-contract.md gives, for the drivers' mirrors
/// (`drivers/c/turret_life.h`, the Python kit) to be checked against.
pub mod layout {
    use super::{Segment, Slot};
    use std::mem::offset_of;
    /// The version field.
    pub const VERSION: usize = offset_of!(Segment, version);
    /// The `sizeof(pthread_mutex_t)` field.
    pub const MUTEX_BYTES_FIELD: usize = offset_of!(Segment, mutex_bytes);
    /// `sizeof(pthread_mutex_t)` of this C library.
    pub const MUTEX_BYTES: usize = size_of::<libc::pthread_mutex_t>();
    /// The controller's slot (its mutex first).
    pub const CONTROLLER_SLOT: usize = offset_of!(Segment, slots);
    /// The plant's slot.
    pub const PLANT_SLOT: usize = offset_of!(Segment, slots) + size_of::<Slot>();
    /// The holder's pid within a slot.
    pub const HOLDER_PID_IN_SLOT: usize = offset_of!(Slot, holder_pid);
    /// The orderly-release counter.
    pub const RELEASES: usize = offset_of!(Segment, releases);
}

/// Why the life segment could not be used (then deaths are seen by the pidfd alone).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LifeError {
    /// A system call on the file failed: the step and its errno.
    Sys(&'static str, i32),
    /// The file is not a life segment of this layout (foreign, another version, another C library).
    Foreign,
    /// The file belongs to another user (its uid).
    OtherUser(u32),
    /// Another live process holds the role (its pid).
    Taken(i32),
    /// A pthread call failed: the call and its error number.
    Pthread(&'static str, i32),
}

impl std::fmt::Display for LifeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let errno = |e: i32| nix::errno::Errno::from_raw(e).desc();
        match *self {
            LifeError::Sys(step, e) => write!(f, "{step} failed: {}", errno(e)),
            LifeError::Foreign => write!(f, "not a turret-arc life segment of this version (remove it)"),
            LifeError::OtherUser(uid) => write!(f, "owned by uid {uid}, not this user"),
            LifeError::Taken(pid) => write!(f, "the role is held by another live process (pid {pid})"),
            LifeError::Pthread(call, e) => write!(f, "{call} failed: {}", errno(e)),
        }
    }
}

impl std::error::Error for LifeError {}

/// The life segment of the service prefix `prefix` under iceoryx2 root `ipc_root_dir`: in /dev/shm beside
/// iceoryx2's own segments, named by the prefix's readable part and a hash of root and prefix (two prefixes
/// that read alike, or two iceoryx2 roots, never share one).
pub fn segment_path(ipc_root_dir: &str, prefix: &str) -> PathBuf {
    let readable: String = prefix
        .chars()
        .take(64)
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' })
        .collect();
    // FNV-1a, 64 bit: stable across builds and versions, unlike std's hasher.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in ipc_root_dir.bytes().chain([0]).chain(prefix.bytes()) {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    PathBuf::from(format!("/dev/shm/turret-life.{readable}.{h:016x}"))
}

/// A mapped life segment.
#[derive(Debug)]
pub struct LifeSegment {
    map: NonNull<Segment>,
    _file: File,
    path: PathBuf,
    ino: u64,
}

// SAFETY: the mapping is only touched through process-shared pthread mutexes and atomics, both made for
// concurrent use from any thread of any process.
unsafe impl Send for LifeSegment {}
// SAFETY: as above.
unsafe impl Sync for LifeSegment {}

fn sys(step: &'static str, e: std::io::Error) -> LifeError {
    LifeError::Sys(step, e.raw_os_error().unwrap_or(libc::EIO))
}

fn map_file(file: &File) -> Result<NonNull<Segment>, LifeError> {
    use nix::sys::mman::{MapFlags, ProtFlags, mmap};
    let len = std::num::NonZeroUsize::new(SEGMENT_BYTES).expect("a page is not empty");
    // SAFETY: a fresh shared mapping of a file we hold open; nothing else in this process aliases it.
    let p = unsafe { mmap(None, len, ProtFlags::PROT_READ | ProtFlags::PROT_WRITE, MapFlags::MAP_SHARED, file, 0) }
        .map_err(|e| LifeError::Sys("mmap", e as i32))?;
    Ok(p.cast())
}

fn unmap(p: NonNull<Segment>) {
    // SAFETY: `p` is a mapping of SEGMENT_BYTES made by `map_file`, no longer used.
    let _ = unsafe { nix::sys::mman::munmap(p.cast(), SEGMENT_BYTES) };
}

/// Creates the segment whole under a temporary name and links it into place; EEXIST (someone was first) is
/// not an error, the caller opens theirs.
fn create(path: &Path) -> Result<(), LifeError> {
    static SERIAL: AtomicU64 = AtomicU64::new(0);
    let tmp = PathBuf::from(format!(
        "{}.tmp-{}-{}",
        path.display(),
        std::process::id(),
        SERIAL.fetch_add(1, Ordering::Relaxed)
    ));
    let file =
        File::options().read(true).write(true).create_new(true).mode(0o600).open(&tmp).map_err(|e| sys("create", e))?;
    let made = (|| {
        file.set_len(SEGMENT_BYTES as u64).map_err(|e| sys("ftruncate", e))?;
        let p = map_file(&file)?;
        // SAFETY: the mapping is fresh, zeroed by ftruncate and private to us until it is linked.
        let init = unsafe { init_segment(p.as_ptr()) };
        unmap(p);
        init?;
        match std::fs::hard_link(&tmp, path) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(()),
            Err(e) => Err(sys("link", e)),
        }
    })();
    let _ = std::fs::remove_file(&tmp);
    made
}

/// # Safety
/// `seg` points to a zeroed, writable segment nobody else uses yet.
unsafe fn init_segment(seg: *mut Segment) -> Result<(), LifeError> {
    unsafe {
        (*seg).magic = MAGIC;
        (*seg).version = VERSION;
        (*seg).mutex_bytes = size_of::<libc::pthread_mutex_t>() as u32;
        let mut attr = std::mem::MaybeUninit::<libc::pthread_mutexattr_t>::uninit();
        let a = attr.as_mut_ptr();
        pthread("pthread_mutexattr_init", libc::pthread_mutexattr_init(a))?;
        let r = (|| {
            pthread(
                "pthread_mutexattr_setpshared",
                libc::pthread_mutexattr_setpshared(a, libc::PTHREAD_PROCESS_SHARED),
            )?;
            pthread("pthread_mutexattr_setrobust", libc::pthread_mutexattr_setrobust(a, libc::PTHREAD_MUTEX_ROBUST))?;
            for slot in &(*seg).slots {
                pthread("pthread_mutex_init", libc::pthread_mutex_init(slot.mutex.get(), a))?;
            }
            Ok(())
        })();
        libc::pthread_mutexattr_destroy(a);
        r
    }
}

fn pthread(call: &'static str, r: i32) -> Result<(), LifeError> {
    if r == 0 { Ok(()) } else { Err(LifeError::Pthread(call, r)) }
}

/// What a slot's mutex said to a non-blocking look.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Holder {
    /// Held by a live process (the pid it wrote, 0 if it has not written it yet).
    Held(i32),
    /// Nobody holds it.
    Free,
    /// Its holder died holding it (the pid it had written); the look made it consistent and free again.
    Died(i32),
}

/// What a wait on a held slot ended with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wait {
    /// Still held when the wait timed out.
    Held,
    /// Its holder unlocked it (an orderly end).
    Released,
    /// Its holder died holding it (the pid it had written); made consistent and free again.
    Died(i32),
    /// The mutex cannot be waited on (its error number): unrecoverable or broken by someone else.
    Broken(i32),
}

impl LifeSegment {
    /// Opens the segment at `path`, creating it if there is none, and checks that it is one.
    pub fn open(path: &Path) -> Result<LifeSegment, LifeError> {
        for _ in 0..4 {
            let file = match File::options().read(true).write(true).open(path) {
                Ok(f) => f,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                    create(path)?;
                    continue;
                }
                Err(e) => return Err(sys("open", e)),
            };
            let meta = file.metadata().map_err(|e| sys("fstat", e))?;
            if meta.uid() != rustix::process::geteuid().as_raw() {
                return Err(LifeError::OtherUser(meta.uid()));
            }
            if meta.len() != SEGMENT_BYTES as u64 {
                return Err(LifeError::Foreign);
            }
            let map = map_file(&file)?;
            // SAFETY: a mapping of SEGMENT_BYTES; the header fields are plain data.
            let ok = unsafe {
                let s = map.as_ptr();
                (*s).magic == MAGIC
                    && (*s).version == VERSION
                    && (*s).mutex_bytes == size_of::<libc::pthread_mutex_t>() as u32
            };
            if !ok {
                unmap(map);
                return Err(LifeError::Foreign);
            }
            return Ok(LifeSegment { map, _file: file, path: path.to_path_buf(), ino: meta.ino() });
        }
        // Created and removed again four times in a row: another process is churning this name.
        Err(LifeError::Sys("open", libc::ENOENT))
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the path still names this segment (it is removed by the last orderly user, and may be made
    /// anew by a later one).
    pub fn is_current(&self) -> bool {
        std::fs::metadata(&self.path).is_ok_and(|m| m.ino() == self.ino)
    }

    fn slot(&self, role: Role) -> &Slot {
        // SAFETY: the mapping lives as long as self; slots are only used through pthread calls and atomics.
        unsafe { &(*self.map.as_ptr()).slots[role.index()] }
    }

    /// Orderly releases recorded in the segment.
    pub fn releases(&self) -> u64 {
        // SAFETY: as in `slot`.
        unsafe { (*self.map.as_ptr()).releases.load(Ordering::Relaxed) }
    }

    fn trylock(&self, role: Role) -> i32 {
        // SAFETY: an initialised process-shared mutex in our mapping.
        unsafe { libc::pthread_mutex_trylock(self.slot(role).mutex.get()) }
    }

    fn unlock(&self, role: Role) {
        // SAFETY: called only by the thread that just locked it.
        unsafe { libc::pthread_mutex_unlock(self.slot(role).mutex.get()) };
    }

    /// After EOWNERDEAD: the mutex is ours and usable again.
    fn make_consistent(&self, role: Role) {
        // SAFETY: called only by the thread that got EOWNERDEAD for it.
        unsafe { libc::pthread_mutex_consistent(self.slot(role).mutex.get()) };
    }

    /// A non-blocking look at `role`'s slot. A look that finds it free holds it for a few instructions.
    pub fn holder(&self, role: Role) -> Holder {
        let pid = || self.slot(role).holder_pid.load(Ordering::Acquire);
        match self.trylock(role) {
            libc::EBUSY => Holder::Held(pid()),
            0 => {
                self.unlock(role);
                Holder::Free
            }
            libc::EOWNERDEAD => {
                let dead = pid();
                self.make_consistent(role);
                self.unlock(role);
                Holder::Died(dead)
            }
            // ENOTRECOVERABLE or worse: nobody can hold it, so nobody holds it.
            _ => Holder::Free,
        }
    }

    /// Blocks up to `timeout` on `role`'s slot: returns as soon as its holder dies or unlocks it.
    pub fn wait(&self, role: Role, timeout: Duration) -> Wait {
        let now = nix::time::clock_gettime(nix::time::ClockId::CLOCK_REALTIME)
            .map_or(0, |t| (t.tv_sec() as i128) * 1_000_000_000 + t.tv_nsec() as i128 + timeout.as_nanos() as i128);
        let deadline = libc::timespec {
            tv_sec: (now / 1_000_000_000) as libc::time_t,
            tv_nsec: (now % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: an initialised process-shared mutex in our mapping; the deadline outlives the call.
        match unsafe { libc::pthread_mutex_timedlock(self.slot(role).mutex.get(), &deadline) } {
            libc::ETIMEDOUT | libc::EINTR => Wait::Held,
            0 => {
                self.unlock(role);
                Wait::Released
            }
            libc::EOWNERDEAD => {
                let dead = self.slot(role).holder_pid.load(Ordering::Acquire);
                self.make_consistent(role);
                self.unlock(role);
                Wait::Died(dead)
            }
            e => Wait::Broken(e),
        }
    }
}

impl Drop for LifeSegment {
    fn drop(&mut self) {
        unmap(self.map);
    }
}

/// A role held by the calling thread for the process's run. Dropping it without [`LifeHold::release`] keeps
/// the mutex locked until the thread ends, so that an error exit reads as the death it is for the peer. Not
/// `Send`: a pthread mutex is unlocked by the thread that locked it.
#[derive(Debug)]
pub struct LifeHold {
    seg: LifeSegment,
    role: Role,
    _thread_bound: PhantomData<*const ()>,
}

impl LifeHold {
    /// Locks `role`'s slot of the segment at `path` on the calling thread (which must live as long as the
    /// process's run: its end is what the peer sees). A slot left by a dead holder is taken over.
    pub fn acquire(path: &Path, role: Role) -> Result<LifeHold, LifeError> {
        let give_up = Instant::now() + PATIENCE;
        loop {
            let seg = LifeSegment::open(path)?;
            match seg.trylock(role) {
                0 => {}
                libc::EOWNERDEAD => seg.make_consistent(role),
                libc::EBUSY if Instant::now() < give_up => {
                    std::thread::sleep(Duration::from_millis(1));
                    continue;
                }
                libc::EBUSY => return Err(LifeError::Taken(seg.slot(role).holder_pid.load(Ordering::Acquire))),
                e => return Err(LifeError::Pthread("pthread_mutex_trylock", e)),
            }
            // Removed by the other side's orderly end between our open and our lock: lock the file there is now.
            if !seg.is_current() {
                seg.unlock(role);
                continue;
            }
            seg.slot(role).holder_pid.store(std::process::id() as i32, Ordering::Release);
            return Ok(LifeHold { seg, role, _thread_bound: PhantomData });
        }
    }

    /// The segment's path.
    pub fn path(&self) -> &Path {
        self.seg.path()
    }

    /// The orderly end: unlocks the role, and removes the file when the other role is free too.
    pub fn release(self) {
        let (seg, role) = (&self.seg, self.role);
        seg.slot(role).holder_pid.store(0, Ordering::Release);
        // SAFETY: as in `slot`.
        unsafe { (*seg.map.as_ptr()).releases.fetch_add(1, Ordering::Relaxed) };
        let other = role.other();
        let other_held_by_us = match seg.trylock(other) {
            0 => true,
            libc::EOWNERDEAD => {
                seg.make_consistent(other);
                true
            }
            _ => false,
        };
        if other_held_by_us {
            // Both slots are ours: nobody is using the file, and anyone who opened it retries on the new one.
            if seg.is_current() {
                let _ = std::fs::remove_file(seg.path());
            }
            seg.unlock(other);
        }
        seg.unlock(role);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;

    struct Tmp(PathBuf);
    impl Drop for Tmp {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }
    fn tmp(name: &str) -> Tmp {
        Tmp(segment_path("/test-root", &format!("life-test-{name}-{}", std::process::id())))
    }

    /// A thread that holds `role` until told to go, then ends the hold with `end`; returned once it holds.
    fn holder_thread(path: &Path, role: Role, end: fn(LifeHold)) -> (std::thread::JoinHandle<()>, mpsc::Sender<()>) {
        let path = path.to_path_buf();
        let (held, go) = (mpsc::channel(), mpsc::channel::<()>());
        let holder = std::thread::spawn(move || {
            let hold = LifeHold::acquire(&path, role).unwrap();
            held.0.send(()).unwrap();
            go.1.recv().unwrap();
            end(hold);
        });
        held.1.recv().unwrap();
        (holder, go.0)
    }

    /// Waits (up to 10 s) for `role`'s holder to end its hold: what the wait saw.
    fn wait_past_held(seg: &LifeSegment, role: Role) -> Wait {
        for _ in 0..500 {
            let seen = seg.wait(role, Duration::from_millis(20));
            if seen != Wait::Held {
                return seen;
            }
        }
        Wait::Held
    }

    #[test]
    fn a_holder_thread_that_ends_holding_the_role_is_seen_dead_by_a_waiter() {
        let t = tmp("died");
        // Ends without releasing: the kernel's robust-list walk marks the mutex, as at a kill -9.
        let (holder, go) = holder_thread(&t.0, Role::Plant, std::mem::forget);
        let seg = LifeSegment::open(&t.0).unwrap();
        assert_eq!(seg.holder(Role::Plant), Holder::Held(std::process::id() as i32));
        assert_eq!(seg.holder(Role::Controller), Holder::Free);
        assert_eq!(seg.wait(Role::Plant, Duration::from_millis(5)), Wait::Held, "a live holder times the wait out");
        go.send(()).unwrap();
        let seen = wait_past_held(&seg, Role::Plant);
        holder.join().unwrap();
        assert_eq!(seen, Wait::Died(std::process::id() as i32));
        assert_eq!(seg.holder(Role::Plant), Holder::Free, "the waiter made the dead holder's slot usable again");
        // A successor takes the role over.
        let next = LifeHold::acquire(&t.0, Role::Plant).unwrap();
        next.release();
    }

    #[test]
    fn a_dead_holders_leftover_is_reported_once_by_a_look_and_taken_over_by_the_next_holder() {
        let t = tmp("leftover");
        let path = t.0.clone();
        std::thread::spawn(move || std::mem::forget(LifeHold::acquire(&path, Role::Controller).unwrap()))
            .join()
            .unwrap();
        let seg = LifeSegment::open(&t.0).unwrap();
        assert_eq!(seg.holder(Role::Controller), Holder::Died(std::process::id() as i32));
        assert_eq!(seg.holder(Role::Controller), Holder::Free);
        let path = t.0.clone();
        std::thread::spawn(move || std::mem::forget(LifeHold::acquire(&path, Role::Controller).unwrap()))
            .join()
            .unwrap();
        // Never looked at: the next holder finds EOWNERDEAD and takes over.
        let hold = LifeHold::acquire(&t.0, Role::Controller).unwrap();
        assert_eq!(seg.holder(Role::Controller), Holder::Held(std::process::id() as i32));
        hold.release();
    }

    #[test]
    fn an_orderly_release_wakes_the_waiter_as_released_and_the_last_one_out_removes_the_file() {
        let t = tmp("release");
        let (holder, go) = holder_thread(&t.0, Role::Controller, LifeHold::release);
        let seg = LifeSegment::open(&t.0).unwrap();
        go.send(()).unwrap();
        let seen = wait_past_held(&seg, Role::Controller);
        holder.join().unwrap();
        assert_eq!(seen, Wait::Released);
        assert_eq!(seg.releases(), 1);
        assert!(!t.0.exists(), "both roles free at the release: the file is removed");
        assert!(!seg.is_current());
    }

    #[test]
    fn a_release_while_the_other_role_is_held_keeps_the_file() {
        let t = tmp("keep");
        let a = LifeHold::acquire(&t.0, Role::Plant).unwrap();
        let path = t.0.clone();
        std::thread::spawn(move || LifeHold::acquire(&path, Role::Controller).unwrap().release()).join().unwrap();
        assert!(t.0.exists(), "the plant still holds its role");
        a.release();
        assert!(!t.0.exists());
    }

    #[test]
    fn a_role_held_by_a_live_holder_is_refused_to_a_second_one_naming_the_holder() {
        let t = tmp("taken");
        let hold = LifeHold::acquire(&t.0, Role::Plant).unwrap();
        let path = t.0.clone();
        let second =
            std::thread::spawn(move || LifeHold::acquire(&path, Role::Plant).map(|h| h.release())).join().unwrap();
        assert_eq!(second.unwrap_err(), LifeError::Taken(std::process::id() as i32));
        hold.release();
    }

    #[test]
    fn a_foreign_file_is_refused_and_left_alone() {
        let t = tmp("foreign");
        std::fs::write(&t.0, vec![7u8; SEGMENT_BYTES]).unwrap();
        assert_eq!(LifeSegment::open(&t.0).unwrap_err(), LifeError::Foreign);
        std::fs::write(&t.0, b"short").unwrap();
        assert_eq!(LifeSegment::open(&t.0).unwrap_err(), LifeError::Foreign);
        assert_eq!(std::fs::read(&t.0).unwrap(), b"short");
        assert!(LifeError::Foreign.to_string().contains("not a turret-arc life segment"));
    }

    #[test]
    fn the_layout_is_the_one_docs_driver_contract_gives_drivers() {
        // The offsets the drivers' mirrors are checked against (tests/drivers/layout.rs), as documented.
        assert_eq!(layout::VERSION, 8);
        assert_eq!(layout::MUTEX_BYTES_FIELD, 12);
        assert_eq!(layout::MUTEX_BYTES, 40);
        assert_eq!(layout::CONTROLLER_SLOT, 16);
        assert_eq!(layout::PLANT_SLOT, 64);
        assert_eq!(size_of::<Slot>(), 48);
        assert_eq!(layout::HOLDER_PID_IN_SLOT, 40);
        assert_eq!(layout::RELEASES, 112);
        // The path's hash, computed by hand for a prefix of one byte and an empty root: FNV-1a over [0, b'a'].
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        h = h.wrapping_mul(0x0100_0000_01b3); // the NUL between root and prefix: h ^ 0 = h
        h = (h ^ u64::from(b'a')).wrapping_mul(0x0100_0000_01b3);
        assert_eq!(segment_path("", "a"), PathBuf::from(format!("/dev/shm/turret-life.a.{h:016x}")));
    }

    #[test]
    fn paths_differ_by_prefix_and_root_and_keep_to_one_file_name() {
        let a = segment_path("", "turret/a");
        assert_ne!(a, segment_path("", "turret_a"), "prefixes that read alike");
        assert_ne!(a, segment_path("/tmp/other", "turret/a"), "another iceoryx2 root");
        assert_eq!(a, segment_path("", "turret/a"));
        assert_eq!(a.parent(), Some(Path::new("/dev/shm")));
        assert!(a.file_name().unwrap().to_str().unwrap().starts_with("turret-life.turret_a."));
    }
}
