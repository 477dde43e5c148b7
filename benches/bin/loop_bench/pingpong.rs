//! (c) A bare iceoryx2 publish-subscribe ping-pong with the system's payloads (StateSample -> CommandSample),
//! the system's QoS (ipc_types::open_service) and the system's RT settings: the "plant" thread on the plant's
//! core and priority, the "controller" thread on the controller's, at 1 kHz on the same grid. No physics, no
//! control law, no ring, no trace: what is left is what iceoryx2 and the scheduler cost.
//!
//! Two schedules:
//! - `Immediate`: the responder is already awake (it wakes `LEAD_NS` before t_k and polls until the state is
//!   there) and answers at once; the plant polls for the answer right after publishing. Measures the pure
//!   transport: state publish -> command received.
//! - `Phase`: the responder wakes at t_k + phase, polls the newest state once and answers, as the controller
//!   does; the plant takes the newest command at its next tick, as plant-emu does. Measures exactly what the
//!   system's `round_trip` measures (command publish stamp - state sample stamp).
//!
//! The busy polls are bounded (LEAD_NS + T/2 per period at most): a SCHED_FIFO thread that spins for good is
//! throttled by the kernel (sched_rt_runtime_us), which would measure the throttle, not iceoryx2.

use crate::Side;
use hdrhistogram::Histogram;
use ipc_types::{CommandSample, StateSample};
use std::sync::Arc;
use std::sync::Barrier;
use turret_rt::monotonic_now_ns;
use turret_rt::setup::{RtRequest, apply};
use turret_rt::ticker::Ticker;

/// How early the `Immediate` responder wakes before t_k, ns.
pub const LEAD_NS: u64 = 200_000;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Schedule {
    Immediate,
    Phase,
}

#[derive(Debug)]
pub struct PingPongResult {
    /// Immediate: state publish -> command received at the plant thread.
    pub publish_to_received: Histogram<u64>,
    /// Both: command publish stamp - state sample stamp (the system's `round_trip` definition).
    pub publish_to_publish: Histogram<u64>,
    /// Phase: wake-up latency of the responder on the controller's core.
    pub responder_wake: Histogram<u64>,
    /// Periods without an (on-time) answer.
    pub missed: u64,
    pub exchanges: u64,
    pub rt_failures: Vec<String>,
}

fn request(side: Side) -> RtRequest {
    RtRequest { cpu: side.cpu, priority: side.priority, mlockall: side.mlockall, cpu_dma_latency: side.cpu_dma_latency }
}

struct PlantOut {
    received: Histogram<u64>,
    publish: Histogram<u64>,
    missed: u64,
    exchanges: u64,
    failures: Vec<String>,
}

struct CtrlOut {
    wake: Histogram<u64>,
    failures: Vec<String>,
}

/// Runs `cycles` exchanges starting on tick `k0` of the grid. `prefix` must be unique to this run.
#[allow(clippy::too_many_arguments)]
pub fn run(
    schedule: Schedule,
    plant: Side,
    ctrl: Side,
    period_ns: u64,
    k0: u64,
    cycles: u64,
    prefix: &str,
    ipc_root_dir: &str,
) -> anyhow::Result<PingPongResult> {
    let state_name = ipc_types::state_service_name(prefix);
    let cmd_name = ipc_types::command_service_name(prefix);
    // Both threads have their ports before the first tick, so no exchange is lost to discovery.
    let ready = Arc::new(Barrier::new(2));

    let ex = Exchange { schedule, period_ns, k0, cycles, state_name, cmd_name, root: ipc_root_dir.to_string() };
    let plant_thread = {
        let (ex, ready) = (ex.clone(), Arc::clone(&ready));
        std::thread::Builder::new().name("pingpong-plant".into()).spawn(move || plant_side(&ex, plant, &ready))?
    };
    let ctrl_thread = {
        let ready = Arc::clone(&ready);
        std::thread::Builder::new()
            .name("pingpong-controller".into())
            .spawn(move || controller_side(&ex, ctrl, &ready))?
    };

    let p = plant_thread.join().map_err(|_| anyhow::anyhow!("the ping-pong plant thread panicked"))??;
    let c = ctrl_thread.join().map_err(|_| anyhow::anyhow!("the ping-pong controller thread panicked"))??;
    let mut rt_failures = p.failures;
    rt_failures.extend(c.failures);
    rt_failures.dedup();
    Ok(PingPongResult {
        publish_to_received: p.received,
        publish_to_publish: p.publish,
        responder_wake: c.wake,
        missed: p.missed,
        exchanges: p.exchanges,
        rt_failures,
    })
}

/// The exchange both threads run: schedule, grid, length, services.
#[derive(Debug, Clone)]
struct Exchange {
    schedule: Schedule,
    period_ns: u64,
    k0: u64,
    cycles: u64,
    state_name: String,
    cmd_name: String,
    root: String,
}

/// The plant thread: publishes state k at each tick and takes the answer as the schedule says.
fn plant_side(ex: &Exchange, plant: Side, ready: &Barrier) -> anyhow::Result<PlantOut> {
    let Exchange { schedule, period_ns, k0, cycles, ref state_name, ref cmd_name, ref root } = *ex;
    let node = ipc_types::create_node_in("loop_bench_plant", root)?;
    let state_svc = ipc_types::open_service::<StateSample>(&node, state_name, period_ns)?;
    let publisher = ipc_types::create_publisher(&state_svc, state_name)?;
    let cmd_svc = ipc_types::open_service::<CommandSample>(&node, cmd_name, period_ns)?;
    let sub = ipc_types::create_subscriber(&cmd_svc, cmd_name)?;
    ready.wait();
    let guard = apply(&request(plant));
    let mut received = turret_rt::hlog::new_histogram();
    let mut publish = turret_rt::hlog::new_histogram();
    let (mut missed, mut exchanges) = (0u64, 0u64);
    let mut ticker = Ticker::starting_after(k0 * period_ns - 1, period_ns, 0);
    let end_k = k0 + cycles;
    while ticker.next_k() < end_k {
        let Some(rel) = ticker.wait(turret_rt::signal::stop_requested) else { break };
        let k = rel.k;
        // Publish state k, stamped after the loan as plant-emu does.
        let Ok(sample) = publisher.loan_uninit() else {
            missed += 1;
            continue;
        };
        let t_state = monotonic_now_ns();
        let state = StateSample { seq: k, step: k - k0, t_sample_ns: t_state, ..Default::default() };
        if sample.write_payload(state).send().is_err() {
            missed += 1;
            continue;
        }
        match schedule {
            Schedule::Immediate => {
                let deadline = t_state + period_ns / 2;
                let mut answered = false;
                while !answered {
                    while let Ok(Some(c)) = sub.receive() {
                        if c.answers_seq == k {
                            let t_recv = monotonic_now_ns();
                            received.saturating_record(t_recv.saturating_sub(t_state).max(1));
                            publish.saturating_record(c.t_publish_ns.saturating_sub(c.t_state_ns).max(1));
                            answered = true;
                        }
                    }
                    if !answered && monotonic_now_ns() > deadline {
                        break;
                    }
                }
                exchanges += 1;
                if !answered {
                    missed += 1;
                }
            }
            Schedule::Phase => {
                // The newest command; on time if it answers state k-1 and was published before t_k.
                let mut newest: Option<CommandSample> = None;
                while let Ok(Some(c)) = sub.receive() {
                    newest = Some(*c);
                }
                if k > k0 {
                    exchanges += 1;
                    match newest {
                        Some(c) if c.answers_seq + 1 == k && c.t_publish_ns < rel.release_ns => {
                            publish.saturating_record(c.t_publish_ns.saturating_sub(c.t_state_ns).max(1));
                        }
                        _ => missed += 1,
                    }
                }
            }
        }
    }
    let failures = guard.settings.failures.clone();
    drop(sub);
    drop(publisher);
    Ok(PlantOut { received, publish, missed, exchanges, failures })
}

/// The controller thread: answers each state, at once or at the controller's phase.
fn controller_side(ex: &Exchange, ctrl: Side, ready: &Barrier) -> anyhow::Result<CtrlOut> {
    let Exchange { schedule, period_ns, k0, cycles, ref state_name, ref cmd_name, ref root } = *ex;
    let node = ipc_types::create_node_in("loop_bench_controller", root)?;
    let cmd_svc = ipc_types::open_service::<CommandSample>(&node, cmd_name, period_ns)?;
    let publisher = ipc_types::create_publisher(&cmd_svc, cmd_name)?;
    let state_svc = ipc_types::open_service::<StateSample>(&node, state_name, period_ns)?;
    let sub = ipc_types::create_subscriber(&state_svc, state_name)?;
    ready.wait();
    let guard = apply(&request(ctrl));
    let mut wake = turret_rt::hlog::new_histogram();
    let reply = |s: &StateSample, cycle: u64| {
        if let Ok(sample) = publisher.loan_uninit() {
            let t = monotonic_now_ns();
            let c = CommandSample {
                answers_seq: s.seq,
                t_state_ns: s.t_sample_ns,
                t_publish_ns: t,
                cycle,
                ..Default::default()
            };
            let _ = sample.write_payload(c).send();
        }
    };
    let end_k = k0 + cycles;
    match schedule {
        Schedule::Immediate => {
            // Release j at t_{j+1} - LEAD_NS, i.e. LEAD_NS before the plant's tick j+1.
            let phase = period_ns - LEAD_NS;
            let mut ticker = Ticker::starting_after(k0 * period_ns - LEAD_NS - 1, period_ns, phase);
            while ticker.next_k() + 1 < end_k {
                let Some(rel) = ticker.wait(turret_rt::signal::stop_requested) else { break };
                let k = rel.k + 1;
                let deadline = rel.release_ns + LEAD_NS + period_ns / 2;
                'wait: loop {
                    while let Ok(Some(s)) = sub.receive() {
                        if s.seq >= k {
                            reply(&s, k);
                            break 'wait;
                        }
                    }
                    if monotonic_now_ns() > deadline {
                        break;
                    }
                }
            }
        }
        Schedule::Phase => {
            let phase = ctrl.phase_ns;
            let mut ticker = Ticker::starting_after(k0 * period_ns + phase - 1, period_ns, phase);
            let mut last_seq = None;
            while ticker.next_k() < end_k {
                let Some(rel) = ticker.wait(turret_rt::signal::stop_requested) else { break };
                wake.saturating_record(rel.wake_latency_ns().max(1));
                // The controller's poll: drain, keep the newest.
                let mut newest: Option<StateSample> = None;
                while let Ok(Some(s)) = sub.receive() {
                    if newest.is_none_or(|n| s.seq >= n.seq) {
                        newest = Some(*s);
                    }
                }
                if let Some(s) = newest
                    && last_seq.is_none_or(|l| s.seq > l)
                {
                    last_seq = Some(s.seq);
                    reply(&s, rel.k);
                }
            }
        }
    }
    let failures = guard.settings.failures.clone();
    drop(sub);
    drop(publisher);
    Ok(CtrlOut { wake, failures })
}
