//! The controller's cycle body allocates nothing of its own and nothing from the system: the binary's global
//! allocator (turret_rt::pool, TLSF over a locked pool on RT threads) counts per thread kind, and this test
//! runs poll (next-period's drain and same-period's poll until the state of the tick) / validate / update /
//! publish / ring push in an RT scope, after warm-up, over normal, stale, rejected and peer-lost cycles.
//!
//! One allocation is not ours: iceoryx2 0.10's `Publisher::loan_uninit` puts the loan's shared state in an
//! `Rc` (ChunkMutSharedState via the SingleThreaded ArcSyncPolicy), one 48-byte allocation freed at `send`.
//! The test pins that down exactly: every cycle that publishes takes exactly one block from the pool, every
//! other cycle none, and no cycle touches the system allocator, so any allocation added by the shell, the law
//! or the ring fails it. It prints the pool's use.

use crate::cycle::{self, Clocked, Cycle, Record};
use crate::live::{LiveAck, LiveBlock, LiveLink};
use ipc_types::{CommandSample, StateSample};
use turret_config::Config;
use turret_law::SampledController;
use turret_rt::monotonic_now_ns;
use turret_rt::pool::{self, RtScope};
use turret_rt::ring::RingBuffer;

#[test]
fn controller_cycle_allocates_nothing_from_the_system_and_only_the_iceoryx2_loan_from_the_pool() {
    assert_eq!(pool::install(pool::DEFAULT_POOL_BYTES), Ok(None), "the test needs a locked pool");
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
    // The live-change channel in the loop, as in a run: a change set handed over every 100 cycles.
    let (mut live_tx, live_rx) = RingBuffer::<LiveBlock>::new(crate::live::LIVE_RING);
    let (ack_tx, mut ack_rx) = RingBuffer::<LiveAck>::new(crate::live::LIVE_RING);
    let link = LiveLink { blocks: live_rx, acks: ack_tx, cycle_now: Default::default() };
    let (_, block) = turret_config::live::prepare(
        &config,
        &config,
        &[turret_config::Change::parse("controller.gamma=150").unwrap()],
    )
    .unwrap();
    let mut cyc = Cycle::new(SampledController::new(&config).unwrap(), 5).with_live(link);
    let mut live_applied = 0u64;
    let (mut producer, mut consumer) = RingBuffer::<Record>::new(64);
    let period = config.rt.period_ns;

    let warm_up = 200u64;
    let total = 3000u64;
    let mut answered = 0u64;
    let mut measured_publishes = 0u64;
    let mut silent_cycles = 0u64;
    let mut seq = 0u64;
    let mut start = pool::stats();
    for i in 0..total {
        if i == warm_up {
            start = pool::stats();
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
        if i % 100 == 50 {
            live_tx.push(LiveBlock { change_id: i as u32, block }).unwrap();
        }
        let now = monotonic_now_ns();
        let t_k = now - now % period;
        let clock = Clocked {
            t_k_ns: t_k,
            period_ns: period,
            deadline_ns: t_k + period,
            release_ns: t_k,
            wake_ns: now,
            skipped: 0,
            sleep_error: None,
        };
        let before = pool::stats();
        {
            let _rt = RtScope::enter();
            // Both timings' polls: next-period's one drain, same-period's poll until state `seq` (at most 20 us).
            let input = if i % 2 == 0 {
                cycle::poll_newest(&subscriber)
            } else {
                cycle::poll_until_new(&subscriber, seq, now + 20_000)
            };
            cyc.run(&publisher, &mut producer, Some(clock), input);
        }
        let after = pool::stats();
        let allocs = after.pool_allocs - before.pool_allocs;
        assert_eq!(after.rt_system_allocs, before.rt_system_allocs, "cycle {i} allocated from the system");
        assert_eq!(after.rt_system_frees, before.rt_system_frees, "cycle {i} freed a system block");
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
        while let Ok(a) = ack_rx.pop() {
            assert_eq!(u64::from(a.change_id), a.cycle, "a change set is applied at the next cycle boundary");
            live_applied += 1;
        }
    }
    assert_eq!(live_applied, total / 100, "every handed-over change set applied");
    let c = cyc.core.counters;
    assert!(c.rejected_states > 0 && c.stale_inputs > 0 && c.peer_losses > 0, "{c:?}");
    assert!(answered > total / 2, "{answered}");
    assert!(silent_cycles > 0, "some measured cycles must publish nothing (stale before the watchdog)");
    let end = pool::stats();
    assert_eq!(
        end.pool_allocs - start.pool_allocs,
        measured_publishes,
        "pool allocations in {} measured cycles: only iceoryx2's one per loan is allowed",
        total - warm_up
    );
    assert_eq!(end.rt_system_allocs, 0, "no allocation on the RT thread may reach the system allocator");
    println!(
        "RT pool: {} bytes, peak use {} bytes, {} allocations over {} measured cycles ({} publishes), 0 system",
        end.size_bytes,
        end.peak_bytes,
        end.pool_allocs - start.pool_allocs,
        total - warm_up,
        measured_publishes
    );
}
