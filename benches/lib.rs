//! Shared helpers of the benchmarks and the allocation tests: a counting global allocator and
//! representative inputs for the pure cores.

use turret_config::Config;
use turret_law::Measurement;
use turret_physics::Plant;

pub mod counting_alloc {
    //! A global allocator that counts allocations per thread, so a test can prove that a code path
    //! allocates nothing while other threads (the test harness) do what they like.
    //!
    //! `unsafe` is needed only to implement `GlobalAlloc`; every call forwards to the system allocator.
    #![allow(unsafe_code)]

    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;

    thread_local! {
        static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
    }

    #[derive(Debug)]
    pub struct CountingAlloc;

    fn bump() {
        // try_with: during thread teardown the slot may be gone; those allocations are not ours to count.
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
    }

    unsafe impl GlobalAlloc for CountingAlloc {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            bump();
            unsafe { System.alloc(layout) }
        }
        unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
            bump();
            unsafe { System.alloc_zeroed(layout) }
        }
        unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
            bump();
            unsafe { System.realloc(ptr, layout, new_size) }
        }
        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            unsafe { System.dealloc(ptr, layout) }
        }
    }

    /// Allocations made by the current thread so far (only meaningful with `CountingAlloc` installed).
    pub fn allocations_on_this_thread() -> u64 {
        ALLOCATIONS.with(|c| c.get())
    }
}

/// The plant's sample as the controller's measurement (what the IPC sample carries: one type throughout).
pub fn measurement_of(plant: &Plant) -> Measurement {
    plant.sample()
}

/// A measurement 1.5 s into the Section VI scenario (mid-transient, gain cap active), reached by running the
/// 1 kHz closed loop from x(0).
pub fn mid_transient(config: &Config) -> (Plant, turret_law::SampledController) {
    let mut plant = Plant::new(config);
    let mut ctl = turret_law::SampledController::new(config).expect("default design");
    let mut applied = [0.0; 2];
    for _ in 0..1500 {
        let cmd = ctl.update(&measurement_of(&plant)).expect("finite");
        plant.step(applied).expect("finite");
        applied = cmd.u_v;
    }
    (plant, ctl)
}
