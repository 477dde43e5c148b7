//! Arbitrary bit patterns as command payloads into the plant's tick (bad input is a counted
//! value, never a panic), interleaved with
//! on-time plausible commands so the model runs. Properties: no panic; the voltages the plant applies (the
//! `applied_u_v` of each state it publishes) are always finite; every non-finite command is counted as
//! rejected, before the plant's start as after it.

use crate::plant_loop::{PlantLoop, PlantRecord, Step};
use ipc_types::{CommandSample, StateSample};
use proptest::prelude::*;
use turret_config::Config;
use turret_physics::Plant;
use turret_rt::monotonic_now_ns;
use turret_rt::ring::RingBuffer;
use turret_rt::ticker::Release;

fn raw_command(w: &[u64; 9]) -> CommandSample {
    CommandSample {
        answers_seq: w[0],
        t_state_ns: w[1],
        t_publish_ns: w[2],
        cycle: w[3],
        u_v: [f64::from_bits(w[4]), f64::from_bits(w[5])],
        alpha_hat: f64::from_bits(w[6]),
        flags: w[7] as u32,
        law_flags: w[8] as u32,
    }
}

#[derive(Debug, Clone)]
enum Input {
    /// Any bits; `on_time` forces answers_seq/t_publish_ns so that the plant would take it if it were finite.
    Raw {
        w: [u64; 9],
        on_time: bool,
    },
    Plausible(f64, f64),
    Nothing,
}

fn input() -> impl Strategy<Value = Input> {
    let bits = prop_oneof![any::<u64>(), Just(f64::NAN.to_bits()), Just(f64::INFINITY.to_bits()), Just(0u64)];
    prop_oneof![
        3 => (prop::array::uniform9(bits), any::<bool>()).prop_map(|(w, on_time)| Input::Raw { w, on_time }),
        3 => (-5.0f64..5.0, -5.0f64..5.0).prop_map(|(a, b)| Input::Plausible(a, b)),
        1 => Just(Input::Nothing),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_command_payloads_are_never_applied_when_not_finite(inputs in prop::collection::vec(input(), 1..150)) {
        let prefix = format!("fuzz-commands-{}-{}", std::process::id(), monotonic_now_ns());
        let node = ipc_types::create_node("plant_fuzz").unwrap();
        let state_name = ipc_types::state_service_name(&prefix);
        let cmd_name = ipc_types::command_service_name(&prefix);
        let state_service = ipc_types::open_service::<StateSample>(&node, &state_name, Config::default().rt.period_ns).unwrap();
        let cmd_service = ipc_types::open_service::<CommandSample>(&node, &cmd_name, Config::default().rt.period_ns).unwrap();
        let state_pub = ipc_types::create_publisher(&state_service, &state_name).unwrap();
        let state_sub = ipc_types::create_subscriber(&state_service, &state_name).unwrap();
        let cmd_pub = ipc_types::create_publisher(&cmd_service, &cmd_name).unwrap();
        let cmd_sub = ipc_types::create_subscriber(&cmd_service, &cmd_name).unwrap();
        let config = Config::default();
        let mut pl = PlantLoop::new(Plant::new(&config), &config);
        let (mut producer, mut consumer) = RingBuffer::<PlantRecord>::new(16);
        let period = config.rt.period_ns;
        let mut nonfinite_sent = 0u64;
        let base = monotonic_now_ns() / period + 10;
        for (i, inp) in inputs.iter().enumerate() {
            let k = base + i as u64;
            let cmd = match inp {
                Input::Raw { w, on_time } => {
                    let mut c = raw_command(w);
                    if *on_time {
                        c.answers_seq = k - 1;
                        c.t_publish_ns = 0;
                    }
                    Some(c)
                }
                Input::Plausible(a, b) => Some(CommandSample { answers_seq: k - 1, u_v: [*a, *b], ..Default::default() }),
                Input::Nothing => None,
            };
            let nonfinite = cmd.is_some_and(|c| !c.u_v.iter().all(|v| v.is_finite()));
            if let Some(c) = cmd {
                cmd_pub.loan_uninit().unwrap().write_payload(c).send().unwrap();
            }
            // Tick k latches the command answering state k - 1 (published before t_k).
            let t_k = k * period;
            let rel = Release { k, release_ns: t_k, wake_ns: t_k, skipped: 0, sleep_error: None };
            let step = pl.tick(&state_pub, &cmd_sub, &mut producer, rel);
            while let Ok(Some(s)) = state_sub.receive() {
                prop_assert!(s.applied_u_v.iter().all(|v| v.is_finite()), "applied {:?}", s.applied_u_v);
                // Never a non-finite state on the wire, a diverged integration included.
                prop_assert!(s.measurement().is_finite(), "published {:?}", s.measurement());
            }
            while consumer.pop().is_ok() {}
            // A tick whose integration diverged enters the safe stop before it looks at the commands.
            if nonfinite && !matches!(step, Step::Diverging | Step::Diverged) {
                nonfinite_sent += 1;
            }
            if matches!(step, Step::Diverging | Step::Diverged | Step::EndOfRun) {
                break;
            }
        }
        // One command per tick, and each tick drains what came: every non-finite one it saw was counted.
        prop_assert_eq!(pl.counters.rejected_commands, nonfinite_sent, "{:?}", pl.counters);
    }
}
