//! The safe stop after a divergence, tick by tick (run mode): the tick that diverges publishes the last finite
//! state again flagged DIVERGED with the safe command applied, and every tick after it until the controller's
//! END_OF_RUN (answered) or `plant.watchdog_periods` ticks (unanswered, an event of its own).

use crate::plant_loop::{PlantEvent, PlantLoop, PlantRecord, Step};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use ipc_types::{CommandSample, StateSample, Svc, command_flags, state_flags};
use turret_config::{Config, SafeCommand};
use turret_physics::Plant;
use turret_rt::monotonic_now_ns;
use turret_rt::ring::{Consumer, Producer, RingBuffer};
use turret_rt::ticker::Release;

struct Rig {
    state_sub: Subscriber<Svc, StateSample, ()>,
    state_pub: Publisher<Svc, StateSample, ()>,
    cmd_pub: Publisher<Svc, CommandSample, ()>,
    cmd_sub: Subscriber<Svc, CommandSample, ()>,
    producer: Producer<PlantRecord>,
    consumer: Consumer<PlantRecord>,
    base: u64,
    period: u64,
}

impl Rig {
    fn new(test: &str, period: u64) -> Rig {
        let prefix = format!("{test}-{}-{}", std::process::id(), monotonic_now_ns());
        let node = ipc_types::create_node("plant_safe_stop").unwrap();
        let (state_name, cmd_name) = (ipc_types::state_service_name(&prefix), ipc_types::command_service_name(&prefix));
        let states = ipc_types::open_service::<StateSample>(&node, &state_name, period).unwrap();
        let commands = ipc_types::open_service::<CommandSample>(&node, &cmd_name, period).unwrap();
        let (producer, consumer) = RingBuffer::<PlantRecord>::new(64);
        Rig {
            state_pub: ipc_types::create_publisher(&states, &state_name).unwrap(),
            state_sub: ipc_types::create_subscriber(&states, &state_name).unwrap(),
            cmd_pub: ipc_types::create_publisher(&commands, &cmd_name).unwrap(),
            cmd_sub: ipc_types::create_subscriber(&commands, &cmd_name).unwrap(),
            producer,
            consumer,
            base: monotonic_now_ns() / period + 10,
            period,
        }
    }

    /// Tick `i` of the test, after sending `cmd` (if any); the states it published and its events.
    fn tick(
        &mut self,
        pl: &mut PlantLoop,
        i: u64,
        cmd: Option<CommandSample>,
    ) -> (Step, Vec<StateSample>, Vec<PlantEvent>) {
        let k = self.base + i;
        if let Some(mut c) = cmd {
            c.answers_seq = k - 1;
            self.cmd_pub.loan_uninit().unwrap().write_payload(c).send().unwrap();
        }
        let t_k = k * self.period;
        let rel = Release { k, release_ns: t_k, wake_ns: t_k, skipped: 0, sleep_error: None };
        let step = pl.tick(&self.state_pub, &self.cmd_sub, &mut self.producer, rel);
        let mut states = Vec::new();
        while let Ok(Some(s)) = self.state_sub.receive() {
            states.push(*s);
        }
        let mut events = Vec::new();
        while let Ok(r) = self.consumer.pop() {
            events.push(r.event);
        }
        (step, states, events)
    }
}

/// A config whose plant is driven to overflow by a command of 1e306 V on the turret motor.
fn config(window: u32, safe: SafeCommand) -> Config {
    let mut c = Config::default();
    c.plant.watchdog_periods = window;
    c.plant.safe_command = safe;
    c
}

const HUGE: CommandSample = CommandSample {
    answers_seq: 0,
    t_state_ns: 0,
    t_publish_ns: 0,
    cycle: 0,
    u_v: [1e306, 0.0],
    alpha_hat: 0.0,
    flags: 0,
    law_flags: 0,
};

/// Ticks under the huge command until the integration diverges; the state published just before.
fn diverge(rig: &mut Rig, pl: &mut PlantLoop) -> (u64, StateSample, Vec<StateSample>, Vec<PlantEvent>) {
    let mut last = None;
    for i in 0..200 {
        let (step, states, events) = rig.tick(pl, i, Some(HUGE));
        if step == Step::Diverging {
            return (i, last.expect("diverged on the first tick"), states, events);
        }
        assert_eq!(step, Step::Advanced);
        last = states.last().copied();
    }
    panic!("1e306 V did not diverge the plant in 200 ticks");
}

fn same_state(a: &StateSample, b: &StateSample) -> bool {
    (a.step, a.t_s, a.theta_rad, a.theta_dot_rad_s, a.theta_bar_rad)
        == (b.step, b.t_s, b.theta_rad, b.theta_dot_rad_s, b.theta_bar_rad)
}

#[test]
fn the_diverged_state_is_the_last_finite_one_flagged_until_the_controller_answers_end_of_run() {
    let mut rig = Rig::new("safe-stop-answered", Config::default().rt.period_ns);
    let config = config(50, SafeCommand::Zero);
    let mut pl = PlantLoop::new(Plant::new(&config), &config);
    let (i, before, states, events) = diverge(&mut rig, &mut pl);
    // The tick that diverged: one state, the last finite one again, flagged, applying 0 V.
    assert_eq!(states.len(), 1);
    let s = states[0];
    assert!(s.measurement().is_finite(), "{s:?}");
    assert!(same_state(&s, &before), "not the last finite state:\n{s:?}\n{before:?}");
    assert_eq!(
        s.flags & (state_flags::DIVERGED | state_flags::SAFE_APPLIED),
        state_flags::DIVERGED | state_flags::SAFE_APPLIED
    );
    assert_eq!((s.seq, s.applied_u_v), (rig.base + i, [0.0; 2]));
    assert!(matches!(events[..], [PlantEvent::Divergence(_)]), "{events:?}");
    let d = pl.divergence().unwrap();
    assert_eq!((d.step, d.answered), (before.step, false));
    // Ticks without an answer republish it (a new seq each); a command that is not END_OF_RUN is no answer.
    for j in 1..=3 {
        let (step, states, _) =
            rig.tick(&mut pl, i + j, Some(CommandSample { flags: command_flags::SAFE_COMMAND, ..HUGE }));
        assert_eq!(step, Step::Diverging);
        assert!(states.len() == 1 && same_state(&states[0], &before) && states[0].seq == rig.base + i + j);
        assert_eq!(states[0].applied_u_v, [0.0; 2], "the huge command is never applied again");
    }
    let end = CommandSample { u_v: [0.0; 2], flags: command_flags::SAFE_COMMAND | command_flags::END_OF_RUN, ..HUGE };
    let (step, _, events) = rig.tick(&mut pl, i + 4, Some(end));
    assert_eq!(step, Step::Diverged);
    assert!(events.is_empty(), "an answered divergence has no further event: {events:?}");
    assert!(pl.divergence().unwrap().answered);
    assert_eq!(pl.plant().steps(), before.step, "no step integrated after the divergence");
}

#[test]
fn without_an_answer_the_safe_stop_ends_after_the_window_with_its_event() {
    let mut rig = Rig::new("safe-stop-unanswered", Config::default().rt.period_ns);
    // Hold: the safe command is the command held when it diverged (reported, never integrated again).
    let config = config(4, SafeCommand::Hold);
    let mut pl = PlantLoop::new(Plant::new(&config), &config);
    let (i, _, states, _) = diverge(&mut rig, &mut pl);
    assert_eq!(states[0].applied_u_v, HUGE.u_v, "plant.safe_command = hold holds the last command");
    // The tick that diverged counts as the first of the window's 4.
    let mut steps = Vec::new();
    let mut events = Vec::new();
    for j in 1..=3 {
        let (step, _, ev) = rig.tick(&mut pl, i + j, None);
        steps.push(step);
        events.extend(ev);
    }
    assert_eq!(steps, [Step::Diverging, Step::Diverging, Step::Diverged]);
    assert_eq!(events, [PlantEvent::DivergenceUnanswered]);
    assert!(!pl.divergence().unwrap().answered);
}
