//! Arbitrary bit patterns as state payloads into the controller's cycle (bad input is a
//! counted refusal, never a panic or a non-finite command): every field of
//! every `StateSample` drawn from all 64 (or 32) bits, interleaved with plausible states so the law also runs.
//! Properties: no panic; every state gets exactly one command; no published command is non-finite; every
//! state the law did not act on is counted as rejected or, flagged DIVERGED, as the plant's divergence
//! (rejected + divergences + law commands = states).

use crate::cycle::{Clocked, Cycle, Record};
use ipc_types::{CommandSample, Drained, StateSample, command_flags};
use proptest::prelude::*;
use turret_config::Config;
use turret_law::SampledController;
use turret_rt::monotonic_now_ns;
use turret_rt::ring::RingBuffer;

fn f(bits: u64) -> f64 {
    f64::from_bits(bits)
}

/// A state from raw bits, field by field (the payload has no padding, so this is every bit pattern).
fn raw_state(w: &[u64; 20]) -> StateSample {
    StateSample {
        seq: w[0],
        step: w[1],
        t_sample_ns: w[2],
        t_s: f(w[3]),
        theta_rad: [f(w[4]), f(w[5])],
        theta_dot_rad_s: [f(w[6]), f(w[7])],
        theta_bar_rad: [f(w[8]), f(w[9])],
        theta_bar_dot_rad_s: [f(w[10]), f(w[11])],
        theta_bar_ddot_rad_s2: [f(w[12]), f(w[13])],
        applied_u_v: [f(w[14]), f(w[15])],
        plant_wake_ns: w[16],
        round_trip_ns: w[17],
        flags: w[18] as u32,
        reserved: w[19] as u32,
    }
}

fn plausible(seq: u64, now_ns: u64) -> StateSample {
    let t = seq as f64 * 1e-3;
    StateSample {
        seq,
        step: seq,
        t_sample_ns: now_ns,
        t_s: t,
        theta_rad: [5.0 - t, 5.0 - t],
        theta_bar_rad: [0.1 * t.sin(); 2],
        theta_bar_dot_rad_s: [0.1 * t.cos(); 2],
        ..Default::default()
    }
}

#[derive(Debug, Clone)]
enum Input {
    Raw(Box<[u64; 20]>),
    Plausible,
}

fn input() -> impl Strategy<Value = Input> {
    prop_oneof![
        3 => prop::array::uniform20(any::<u64>()).prop_map(|w| Input::Raw(Box::new(w))),
        1 => prop::array::uniform20(prop_oneof![any::<u64>(), Just(f64::NAN.to_bits()), Just(0u64), Just(1e308f64.to_bits())])
            .prop_map(|w| Input::Raw(Box::new(w))),
        2 => Just(Input::Plausible),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_state_payloads_never_publish_a_nonfinite_command(inputs in prop::collection::vec(input(), 1..120)) {
        let prefix = format!("fuzz-states-{}-{}", std::process::id(), monotonic_now_ns());
        let node = ipc_types::create_node("fuzz_test").unwrap();
        let cmd_name = ipc_types::command_service_name(&prefix);
        let cmd_service = ipc_types::open_service::<CommandSample>(&node, &cmd_name, Config::default().rt.period_ns).unwrap();
        let publisher = ipc_types::create_publisher(&cmd_service, &cmd_name).unwrap();
        let plant_sub = ipc_types::create_subscriber(&cmd_service, &cmd_name).unwrap();
        let config = Config::default();
        let mut cyc = Cycle::new(SampledController::new(&config).unwrap(), 5);
        let (mut producer, mut consumer) = RingBuffer::<Record>::new(16);
        let period = config.rt.period_ns;
        let mut seq = 0u64;
        let (mut commands, mut law_commands) = (0u64, 0u64);
        for inp in &inputs {
            let now = monotonic_now_ns();
            let s = match inp {
                Input::Raw(w) => raw_state(w),
                Input::Plausible => {
                    seq = seq.max(cyc.last_seq().unwrap_or(0)).saturating_add(1);
                    plausible(seq, now)
                }
            };
            let t_k = now - now % period;
            let clock = Clocked { t_k_ns: t_k, period_ns: period, deadline_ns: t_k + period, release_ns: t_k, wake_ns: now, skipped: 0, sleep_error: None };
            cyc.run(&publisher, &mut producer, Some(clock), Drained::of(Some(s)));
            while let Ok(Some(c)) = plant_sub.receive() {
                prop_assert!(c.u_v.iter().all(|v| v.is_finite()), "non-finite command published: {:?} for {s:?}", c.u_v);
                commands += 1;
                if c.flags & command_flags::SAFE_COMMAND == 0 {
                    law_commands += 1;
                }
            }
            while consumer.pop().is_ok() {}
        }
        let n = inputs.len() as u64;
        let c = cyc.core.counters;
        prop_assert_eq!(c.cycles, n);
        prop_assert_eq!(commands + c.publish_failures, n, "every state gets one command");
        // A new state flagged DIVERGED (random flags set it) is answered safe without the law, not rejected.
        prop_assert_eq!(c.rejected_states + c.plant_divergences + law_commands + c.publish_failures, n, "{:?}", c);
        prop_assert_eq!(c.safe_commands, c.rejected_states + c.plant_divergences);
    }
}

#[test]
fn the_plausible_states_do_reach_the_law() {
    // Guard against a fuzz test that rejects everything: a run of plausible states yields law commands.
    let prefix = format!("fuzz-guard-{}-{}", std::process::id(), monotonic_now_ns());
    let node = ipc_types::create_node("fuzz_guard").unwrap();
    let cmd_name = ipc_types::command_service_name(&prefix);
    let cmd_service =
        ipc_types::open_service::<CommandSample>(&node, &cmd_name, Config::default().rt.period_ns).unwrap();
    let publisher = ipc_types::create_publisher(&cmd_service, &cmd_name).unwrap();
    let mut cyc = Cycle::new(SampledController::new(&Config::default()).unwrap(), 5);
    let (mut producer, _consumer) = RingBuffer::<Record>::new(64);
    for seq in 1..=20 {
        cyc.run(&publisher, &mut producer, None, Drained::of(Some(plausible(seq, seq))));
    }
    assert_eq!(cyc.core.counters.rejected_states, 0, "{:?}", cyc.core.counters);
}
