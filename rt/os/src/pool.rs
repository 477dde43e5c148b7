//! Bounded-time allocation on the real-time threads: a TLSF allocator (crate `rlsf`: O(1) allocate and free,
//! no syscall) over one pool allocated, touched and locked before the loop, as the global allocator of both
//! RT processes. A thread inside an [`RtScope`] allocates from the pool; every other thread (the writer, the
//! set-up) uses the system allocator. A block is freed back where it came from (by address), so a pool block
//! dropped on another thread is no leak.
//!
//! Why a pool at all: iceoryx2 0.10 allocates a 48-byte `Rc` on every `Publisher::loan_uninit`. glibc's
//! thread cache usually serves that without a lock or syscall, but not always (a cache miss takes the arena
//! lock, a trim may call `madvise`); TLSF's worst case is a few bit scans.
//!
//! The pool is guarded by a spin lock: the RT thread is its only user in the loop, so the lock is uncontended
//! unless another thread frees a pool block at that very moment (a few instructions). An allocation that the
//! pool cannot serve (exhausted) falls back to the system allocator and is counted, never hidden:
//! [`PoolStats::rt_system_allocs`] is what the allocation test asserts to be zero.

#![allow(unsafe_code)]

use rlsf::Tlsf;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::{Cell, UnsafeCell};
use std::ptr::NonNull;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};

/// Default pool of each RT process. The loop itself holds at most a few blocks (one 48-byte `Rc` per
/// publish, freed at `send`); the rest is headroom for what the loop's crates may allocate on a rare path.
pub const DEFAULT_POOL_BYTES: usize = 1 << 20;

/// FLLEN 24 with the 32-byte granularity serves blocks up to 512 MiB; SLLEN 8 keeps the internal
/// fragmentation of a size class under 1/8.
type Pool = Tlsf<'static, u32, u8, 24, 8>;

struct Locked {
    busy: AtomicBool,
    tlsf: UnsafeCell<Pool>,
}

// SAFETY: `tlsf` is only touched between a successful `busy` acquire and its release.
unsafe impl Sync for Locked {}

impl Locked {
    #[inline]
    fn with<R>(&self, f: impl FnOnce(&mut Pool) -> R) -> R {
        while self.busy.compare_exchange_weak(false, true, Ordering::Acquire, Ordering::Relaxed).is_err() {
            std::hint::spin_loop();
        }
        // SAFETY: the flag above gives this thread exclusive access until it is released below.
        let r = f(unsafe { &mut *self.tlsf.get() });
        self.busy.store(false, Ordering::Release);
        r
    }
}

static POOL: Locked = Locked { busy: AtomicBool::new(false), tlsf: UnsafeCell::new(Tlsf::new()) };
static BASE: AtomicUsize = AtomicUsize::new(0);
static END: AtomicUsize = AtomicUsize::new(0);
static SIZE: AtomicUsize = AtomicUsize::new(0);
static IN_USE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
static POOL_ALLOCS: AtomicU64 = AtomicU64::new(0);
static RT_SYSTEM_ALLOCS: AtomicU64 = AtomicU64::new(0);
static RT_SYSTEM_FREES: AtomicU64 = AtomicU64::new(0);
static INSTALLED: AtomicBool = AtomicBool::new(false);

thread_local! {
    // const-initialised and without Drop: readable at any point of a thread's life, never allocates.
    static ON_RT: Cell<bool> = const { Cell::new(false) };
}

#[inline]
fn on_rt() -> bool {
    ON_RT.try_with(Cell::get).unwrap_or(false) && INSTALLED.load(Ordering::Acquire)
}

#[inline]
fn in_pool(ptr: *mut u8) -> bool {
    let p = ptr as usize;
    p >= BASE.load(Ordering::Relaxed) && p < END.load(Ordering::Relaxed)
}

/// The global allocator of the RT processes (`#[global_allocator] static A: RtAlloc = RtAlloc;`).
#[derive(Debug, Clone, Copy, Default)]
pub struct RtAlloc;

impl RtAlloc {
    #[inline]
    fn pool_alloc(layout: Layout) -> *mut u8 {
        match POOL.with(|t| t.allocate(layout)) {
            Some(p) => {
                POOL_ALLOCS.fetch_add(1, Ordering::Relaxed);
                let now = IN_USE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
                PEAK.fetch_max(now, Ordering::Relaxed);
                p.as_ptr()
            }
            None => {
                RT_SYSTEM_ALLOCS.fetch_add(1, Ordering::Relaxed);
                // SAFETY: the caller's layout contract holds for System too.
                unsafe { System.alloc(layout) }
            }
        }
    }

    #[inline]
    fn pool_free(ptr: *mut u8, layout: Layout) {
        IN_USE.fetch_sub(layout.size(), Ordering::Relaxed);
        // SAFETY: `ptr` lies in the pool, so the pool allocated it, with this layout's alignment.
        POOL.with(|t| unsafe { t.deallocate(NonNull::new_unchecked(ptr), layout.align()) });
    }
}

// SAFETY: every block is served by the pool or by System and freed back to the one that served it (by
// address range); both honour the layout.
unsafe impl GlobalAlloc for RtAlloc {
    #[inline]
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if on_rt() {
            Self::pool_alloc(layout)
        } else {
            // SAFETY: same contract as the caller's.
            unsafe { System.alloc(layout) }
        }
    }

    #[inline]
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if in_pool(ptr) {
            Self::pool_free(ptr, layout);
        } else {
            if on_rt() {
                RT_SYSTEM_FREES.fetch_add(1, Ordering::Relaxed);
            }
            // SAFETY: not a pool block, so System allocated it with this layout.
            unsafe { System.dealloc(ptr, layout) }
        }
    }

    #[inline]
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let pool_block = in_pool(ptr);
        if !pool_block && !on_rt() {
            // SAFETY: a System block, resized by System.
            return unsafe { System.realloc(ptr, layout, new_size) };
        }
        // SAFETY: the caller guarantees new_size > 0 and that it fits the alignment.
        let new_layout = unsafe { Layout::from_size_align_unchecked(new_size, layout.align()) };
        if pool_block {
            // SAFETY: a pool block with this alignment; O(size) copy at most.
            if let Some(p) = POOL.with(|t| unsafe { t.reallocate(NonNull::new_unchecked(ptr), new_layout) }) {
                let before = IN_USE.fetch_add(new_size, Ordering::Relaxed);
                IN_USE.fetch_sub(layout.size(), Ordering::Relaxed);
                PEAK.fetch_max(before + new_size - layout.size(), Ordering::Relaxed);
                return p.as_ptr();
            }
        }
        // Move: a new block from wherever this thread allocates, copy, free the old one where it came from.
        // SAFETY: layouts as the caller's; the old block is valid for layout.size() bytes.
        unsafe {
            let new = self.alloc(new_layout);
            if !new.is_null() {
                std::ptr::copy_nonoverlapping(ptr, new, layout.size().min(new_size));
                self.dealloc(ptr, layout);
            }
            new
        }
    }
}

/// What the pool is and how it was used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PoolStats {
    /// Bytes handed to TLSF (0: no pool installed).
    pub size_bytes: usize,
    /// Payload bytes allocated from the pool now.
    pub in_use_bytes: usize,
    /// The most payload bytes ever allocated from the pool at once.
    pub peak_bytes: usize,
    /// Allocations the pool served.
    pub pool_allocs: u64,
    /// Allocations on an RT thread that the pool could not serve (then System did): should be 0.
    pub rt_system_allocs: u64,
    /// Frees on an RT thread of blocks System had allocated (made before the loop, dropped in it).
    pub rt_system_frees: u64,
}

/// The pool's use so far.
pub fn stats() -> PoolStats {
    PoolStats {
        size_bytes: SIZE.load(Ordering::Relaxed),
        in_use_bytes: IN_USE.load(Ordering::Relaxed),
        peak_bytes: PEAK.load(Ordering::Relaxed),
        pool_allocs: POOL_ALLOCS.load(Ordering::Relaxed),
        rt_system_allocs: RT_SYSTEM_ALLOCS.load(Ordering::Relaxed),
        rt_system_frees: RT_SYSTEM_FREES.load(Ordering::Relaxed),
    }
}

/// Allocates the pool (`bytes`, from System, before the loop), writes every page so it is resident, locks
/// it with mlock and hands it to TLSF. Once per process; a second call returns the first pool's size.
/// Returns a warning when the pool could not be locked (it is still used: resident, but it may be paged
/// out under memory pressure); Err when it could not be allocated at all.
pub fn install(bytes: usize) -> Result<Option<String>, String> {
    if INSTALLED.load(Ordering::Acquire) {
        return Ok(None);
    }
    let page = 4096;
    let bytes = bytes.max(page).next_multiple_of(page);
    let layout = Layout::from_size_align(bytes, page).map_err(|e| format!("RT pool of {bytes} bytes: {e}"))?;
    // SAFETY: non-zero size; never freed (the pool lives as long as the process).
    let base = unsafe { System.alloc_zeroed(layout) };
    let Some(base) = NonNull::new(base) else {
        return Err(format!("cannot allocate the RT allocation pool of {bytes} bytes"));
    };
    // alloc_zeroed may map untouched zero pages; writing one byte per page makes each resident now.
    for off in (0..bytes).step_by(page) {
        // SAFETY: within the block just allocated.
        unsafe { base.as_ptr().add(off).write_volatile(0) };
    }
    let slice = NonNull::slice_from_raw_parts(base, bytes);
    // SAFETY: the block is valid for `bytes` bytes and never freed.
    let locked = unsafe { nix::sys::mman::mlock(base.cast(), bytes) };
    let warning = locked
        .err()
        .map(|e| format!("RT allocation pool ({} KiB) not locked (mlock: {e}); it may be paged out", bytes / 1024));
    // SAFETY: the pool owns the block from here on; it outlives everything (never freed).
    let usable = POOL.with(|t| unsafe { t.insert_free_block_ptr(slice) }).map_or(0, |n| n.get());
    if usable == 0 {
        return Err(format!("TLSF refused the RT allocation pool of {bytes} bytes"));
    }
    BASE.store(base.as_ptr() as usize, Ordering::Relaxed);
    END.store(base.as_ptr() as usize + bytes, Ordering::Relaxed);
    SIZE.store(usable, Ordering::Relaxed);
    INSTALLED.store(true, Ordering::Release);
    Ok(warning)
}

/// Installs the pool of [`DEFAULT_POOL_BYTES`]; a problem comes back as one line for stderr and the fault
/// list (the run goes on: allocations on the RT thread then fall back to the system allocator, counted).
pub fn install_default() -> Option<String> {
    match install(DEFAULT_POOL_BYTES) {
        Ok(warning) => warning,
        Err(e) => Some(format!("{e}; the RT thread allocates from the system allocator")),
    }
}

/// While alive, this thread allocates from the pool (when one is installed).
#[derive(Debug)]
pub struct RtScope {
    was: bool,
}

impl RtScope {
    /// Marks the calling thread as an RT thread until the scope is dropped.
    pub fn enter() -> RtScope {
        let was = ON_RT.with(|c| c.replace(true));
        RtScope { was }
    }
}

impl Drop for RtScope {
    fn drop(&mut self) {
        ON_RT.with(|c| c.set(self.was));
    }
}

/// A fault line when an RT thread had to fall back to the system allocator.
pub fn fault() -> Option<String> {
    let s = stats();
    (s.rt_system_allocs > 0).then(|| {
        format!(
            "{} allocation(s) on the RT thread fell back to the system allocator (pool of {} bytes exhausted or \
             not installed; peak use {} bytes)",
            s.rt_system_allocs, s.size_bytes, s.peak_bytes
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pool and its counters are process-wide: the tests take turns.
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

    #[test]
    fn rt_threads_allocate_from_the_pool_and_others_from_the_system() {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        install(DEFAULT_POOL_BYTES).unwrap();
        assert!(stats().size_bytes > DEFAULT_POOL_BYTES / 2, "{:?}", stats());
        let layout = Layout::from_size_align(48, 8).unwrap();
        let a = RtAlloc;
        // SAFETY: non-zero layout; each block freed once with its layout.
        unsafe {
            let outside = a.alloc(layout);
            assert!(!outside.is_null() && !in_pool(outside), "a non-RT thread must use the system allocator");
            let before = stats();
            let inside = {
                let _rt = RtScope::enter();
                let p = a.alloc(layout);
                // A block from System freed on the RT thread is counted, not pooled.
                a.dealloc(outside, layout);
                p
            };
            assert!(in_pool(inside), "an RT thread must allocate from the pool");
            let after = stats();
            assert_eq!(after.pool_allocs - before.pool_allocs, 1);
            assert_eq!(after.rt_system_allocs, before.rt_system_allocs);
            assert_eq!(after.rt_system_frees - before.rt_system_frees, 1);
            assert!(after.peak_bytes >= 48);
            // A pool block freed by a non-RT thread goes back to the pool.
            a.dealloc(inside, layout);
            let grown = {
                let _rt = RtScope::enter();
                let p = a.alloc(layout);
                let q = a.realloc(p, layout, 4096);
                assert!(in_pool(q));
                q.write_bytes(7, 4096);
                q
            };
            a.dealloc(grown, Layout::from_size_align(4096, 8).unwrap());
        }
    }

    #[test]
    fn an_exhausted_pool_falls_back_and_is_counted() {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        install(DEFAULT_POOL_BYTES).unwrap();
        let huge = Layout::from_size_align(DEFAULT_POOL_BYTES * 4, 8).unwrap();
        let before = stats().rt_system_allocs;
        // SAFETY: non-zero layout, freed once.
        unsafe {
            let p = {
                let _rt = RtScope::enter();
                RtAlloc.alloc(huge)
            };
            assert!(!p.is_null() && !in_pool(p));
            RtAlloc.dealloc(p, huge);
        }
        assert!(stats().rt_system_allocs > before);
        assert!(fault().is_some_and(|f| f.contains("fell back to the system allocator")));
    }
}
