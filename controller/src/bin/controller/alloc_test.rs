//! The controller's cycle body allocates nothing of its own: a counting global allocator (counting only on
//! the thread that runs the cycle) around poll / validate / update / publish / ring push, after warm-up,
//! over normal, stale, rejected and peer-lost cycles.
//!
//! One allocation is not ours: iceoryx2 0.10's `Publisher::loan_uninit` puts the loan's shared state in an
//! `Rc` (ChunkMutSharedState via the SingleThreaded ArcSyncPolicy), one 48-byte malloc freed at `send`.
//! The test pins that down exactly: every cycle that publishes allocates exactly once, every other cycle
//! allocates nothing, so any allocation added by the shell, the law or the ring fails it.

use crate::cycle::{self, Clocked, Cycle, Record};
use controller::SampledController;
use ipc_types::{CommandSample, StateSample};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use turret_config::Config;
use turret_rt::monotonic_now_ns;
use turret_rt::ring::RingBuffer;

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

#[allow(unsafe_code)]
// SAFETY: forwards to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn counted<R>(f: impl FnOnce() -> R) -> R {
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    r
}

#[test]
fn controller_cycle_allocates_nothing_but_the_iceoryx2_loan() {
    let prefix = format!("alloc-test-{}", std::process::id());
    let node = ipc_types::create_node("alloc_test").unwrap();
    let state_name = ipc_types::state_service_name(&prefix);
    let cmd_name = ipc_types::command_service_name(&prefix);
    let state_service = ipc_types::open_service::<StateSample>(&node, &state_name, 1_000_000).unwrap();
    let cmd_service = ipc_types::open_service::<CommandSample>(&node, &cmd_name, 1_000_000).unwrap();
    let plant_pub = ipc_types::create_publisher(&state_service, &state_name).unwrap();
    let plant_sub = ipc_types::create_subscriber(&cmd_service, &cmd_name).unwrap();
    let publisher = ipc_types::create_publisher(&cmd_service, &cmd_name).unwrap();
    let subscriber = ipc_types::create_subscriber(&state_service, &state_name).unwrap();

    let config = Config::default();
    let mut cyc = Cycle::new(SampledController::new(&config).unwrap(), 5);
    let (mut producer, mut consumer) = RingBuffer::<Record>::new(64);
    let period = config.rt.period_ns;

    let warm_up = 200u64;
    let total = 3000u64;
    let mut answered = 0u64;
    let mut measured_publishes = 0u64;
    let mut silent_cycles = 0u64;
    let mut seq = 0u64;
    for i in 0..total {
        if i == warm_up {
            ALLOCATIONS.store(0, Ordering::Relaxed);
        }
        // The test plays the plant outside the counted region: mostly good states, some missing (stale and,
        // in a run of 8, peer loss), some hostile (NaN).
        let missing = i % 50 >= 40 && i % 50 < 48 || i % 10 == 7;
        if !missing {
            seq += 1;
            let t = seq as f64 * 1e-3;
            let mut s = StateSample {
                seq,
                step: seq,
                t_sample_ns: monotonic_now_ns(),
                t_s: t,
                theta_rad: [5.0 - t, 5.0 - t],
                theta_bar_rad: [0.1 * t.sin(), 0.1 * t.sin()],
                theta_bar_dot_rad_s: [0.1 * t.cos(); 2],
                ..Default::default()
            };
            if i % 13 == 0 {
                s.theta_dot_rad_s[1] = f64::NAN;
            }
            plant_pub.loan_uninit().unwrap().write_payload(s).send().unwrap();
        }
        let now = monotonic_now_ns();
        let t_k = now - now % period;
        let clock = Clocked { t_k_ns: t_k, period_ns: period, release_ns: t_k, wake_ns: now, skipped: 0 };
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        counted(|| {
            let newest = cycle::poll_newest(&subscriber);
            cyc.run(&publisher, &mut producer, Some(clock), newest);
        });
        let allocs = ALLOCATIONS.load(Ordering::Relaxed) - before;
        let mut published = 0;
        while let Ok(Some(c)) = plant_sub.receive() {
            assert!(c.u_v.iter().all(|v| v.is_finite()));
            published += 1;
        }
        answered += published;
        if i >= warm_up {
            assert_eq!(allocs, published, "cycle {i}: {allocs} allocation(s) for {published} published command(s)");
            measured_publishes += published;
            if published == 0 {
                silent_cycles += 1;
            }
        }
        while consumer.pop().is_ok() {}
    }
    let c = cyc.counters;
    assert!(c.rejected_states > 0 && c.stale_inputs > 0 && c.peer_losses > 0, "{c:?}");
    assert!(answered > total / 2, "{answered}");
    assert!(silent_cycles > 0, "some measured cycles must publish nothing (stale before the watchdog)");
    assert_eq!(
        ALLOCATIONS.load(Ordering::Relaxed),
        measured_publishes,
        "allocations in {} measured cycles: only iceoryx2's one per loan is allowed",
        total - warm_up
    );
}
