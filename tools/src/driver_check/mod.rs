//! `turret driver-check`: plays the controller's side of the wire contract (docs/driver-contract.md) against
//! a driver already running on a service prefix, then judges what it recorded clause by clause.
//!
//! The session is a fixed script on the controller's grid (t_k + phase; same-period timing: answered on
//! arrival): commands with distinct test
//! voltages, a two-command gap (the driver must hold), two NaN and two Inf commands (rejected, held), a silence
//! longer than the driver's watchdog (safe state), commands again, then END_OF_RUN (the driver stops). The
//! loop only records; [`judge`] reads the records afterwards, so the clauses are pure functions of them.

mod judge;

use crate::UsageError;
use anyhow::Context as _;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use ipc_types::{CommandSample, StateSample, Svc, command_flags};
use judge::{Plan, Recorded, SeenState, SentCommand};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use turret_cycle::CycleTiming;
use turret_rt::monotonic_now_ns;

#[derive(Debug, clap::Args)]
#[command(long_about = "Play the controller's side of the driver contract (docs/driver-contract.md) against a \
    driver already running on service prefix P (e.g. `plant-emu --out /tmp/d --service-prefix P`, or your own), \
    and check it clause by clause: frozen until the first command, one state per tick with seq + 1, stamps \
    monotonic and on the grid, the command latched at the next tick (under rt.timing = \"same-period\": applied \
    within the period of its state, before its deadline), the previous command held when one is \
    missing, NaN/Inf commands rejected, the safe state after the watchdog window, END_OF_RUN ends it. Prints \
    PASS/FAIL per clause with the evidence (cycle, values), and whether the driver holds its life lock (optional: \
    a driver that holds it is seen dead at the start of its exit, one that does not by its pidfd, milliseconds \
    later). Takes about 1.5 s plus the connection.\n\n\
    Start the driver first, with the same configuration (period, watchdog, safe command). Exit 0 when every \
    clause passes, 1 when one fails or no driver answers, 2 for bad arguments or a service that is not the \
    contract's.")]
pub struct Args {
    /// Service prefix the driver runs on.
    #[arg(long, value_name = "P")]
    pub prefix: String,
    /// TOML configuration the driver runs with (rt.period_ns, rt.phase_ns, rt.timing and its same-period keys,
    /// plant.watchdog_periods, plant.safe_command); default: the embedded defaults.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// How long to wait for the driver's first state, s.
    #[arg(long, value_name = "S", default_value_t = 5.0)]
    pub connect_timeout_s: f64,
    /// Also write the recorded states and commands as CSV into DIR (driver-check-states.csv, -commands.csv).
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
}

/// Test voltages: distinct per cycle and never 0, so "applied 0 V" (the safe state) and "held" are told apart.
fn test_voltage(cycle: u64) -> [f64; 2] {
    let i = (cycle % 97) as f64;
    [0.5 + 0.01 * i, -0.5 - 0.005 * i]
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let config = crate::config_cmd::load(args.config.as_deref())?;
    config.validate().map_err(|e| UsageError(e.to_string()))?;
    if !(args.connect_timeout_s.is_finite() && args.connect_timeout_s > 0.0) {
        return Err(UsageError(format!(
            "--connect-timeout-s {}: must be a positive number of seconds",
            args.connect_timeout_s
        ))
        .into());
    }
    let period = config.rt.period_ns;
    // The controller's place on the grid (docs/driver-contract.md): same-period timing wakes before t_k, polls
    // for state k and answers it at once; next-period timing wakes at t_k + `rt.phase_ns`, takes the newest.
    let grid = CycleTiming::of(&config.rt);
    let timing = config.rt.timing_name();
    let watchdog = u64::from(config.plant.watchdog_periods.max(1));
    let plan = Plan::new(watchdog, matches!(config.plant.safe_command, turret_config::SafeCommand::Zero));

    turret_rt::signal::install_stop_handler().map_err(|e| anyhow::anyhow!(e))?;
    let rt = turret_rt::setup::apply(&turret_rt::setup::RtRequest {
        cpu: config.rt.controller_cpu,
        priority: config.rt.controller_priority,
        mlockall: config.rt.mlockall,
        cpu_dma_latency: config.rt.cpu_dma_latency,
    });
    for f in &rt.settings.failures {
        eprintln!("turret driver-check: {f}");
    }

    let node =
        ipc_types::create_node_in("turret_driver_check", &config.rt.ipc_root_dir).map_err(|e| anyhow::anyhow!(e))?;
    ipc_types::cleanup_dead_nodes(&node);
    let cmd_name = ipc_types::command_service_name(&args.prefix);
    let state_name = ipc_types::state_service_name(&args.prefix);
    let refuse = |e: ipc_types::IpcError| -> anyhow::Error {
        if e.exit_code() == 2 { UsageError(e.to_string()).into() } else { anyhow::anyhow!(e) }
    };
    let cmd_service =
        ipc_types::open_service_timed::<CommandSample>(&node, &cmd_name, period, timing).map_err(refuse)?;
    let publisher = ipc_types::create_publisher(&cmd_service, &cmd_name).map_err(refuse)?;
    let state_service = std::sync::Arc::new(
        ipc_types::open_service_timed::<StateSample>(&node, &state_name, period, timing).map_err(refuse)?,
    );
    let subscriber = ipc_types::create_subscriber(&state_service, &state_name).map_err(refuse)?;

    let mut rec = Recorded::default();
    let drain = |rec: &mut Recorded, cycle: u64, late_ns: u64| drain(&subscriber, rec, cycle, late_ns);

    eprintln!("turret driver-check: waiting for a state on `{state_name}` ...");
    let t0 = Instant::now();
    while rec.states.is_empty() {
        if turret_rt::signal::stop_requested() {
            anyhow::bail!("stopped by a signal before the driver answered");
        }
        if t0.elapsed() > Duration::from_secs_f64(args.connect_timeout_s) {
            anyhow::bail!(
                "no state on `{state_name}` within {} s: is the driver running with --service-prefix {}?",
                args.connect_timeout_s,
                args.prefix
            );
        }
        drain(&mut rec, 0, 0);
        std::thread::sleep(Duration::from_millis(1));
    }
    eprintln!("turret driver-check: driver found; running the {}-cycle script", plan.total_cycles());
    // The driver is in its loop now: a driver that takes its life lock holds it.
    let life = life_lock_note(
        &mut ipc_types::peer::ServicePublisher::new(state_service.clone(), &node),
        &turret_rt::life::segment_path(&config.rt.ipc_root_dir, &args.prefix),
    );

    play_script(&plan, &grid, &subscriber, &publisher, &mut rec)?;
    // After END_OF_RUN: listen for a while; a driver that ignores it keeps publishing.
    let listen_until = Instant::now() + Duration::from_millis(plan.listen_after_end_ms());
    while Instant::now() < listen_until {
        drain(&mut rec, plan.total_cycles(), 0);
        std::thread::sleep(Duration::from_micros(200));
    }
    rec.period_ns = period;
    rec.same_period_deadline_ns = grid.same_period.then(|| config.rt.command_deadline_after_ns());
    rec.end_sent_ns = rec.commands.iter().find(|c| c.action == judge::Action::EndOfRun).map(|c| c.c.t_publish_ns);

    if let Some(dir) = &args.record {
        judge::write_csv(dir, &rec).with_context(|| format!("cannot write the records into {}", dir.display()))?;
    }
    let clauses = judge::judge(&plan, &rec);
    let mut failed = 0;
    println!("driver-check of `{}` ({} states, {} commands):", args.prefix, rec.states.len(), rec.commands.len());
    for c in &clauses {
        if !c.pass {
            failed += 1;
        }
        println!("{} {}: {}", if c.pass { "PASS" } else { "FAIL" }, c.name, c.evidence);
    }
    println!("life lock: {life}");
    drop(subscriber);
    drop(publisher);
    if failed > 0 {
        anyhow::bail!("{failed} of {} clauses failed", clauses.len());
    }
    println!("all {} clauses pass", clauses.len());
    Ok(())
}

/// What the plant slot of the driver's life segment says, for the report (not a clause: the lock is optional).
/// Never creates the segment: a driver that takes no lock leaves none to find.
fn life_lock_note(publisher: &mut ipc_types::peer::ServicePublisher<StateSample>, path: &std::path::Path) -> String {
    use turret_rt::life::{Holder, LifeSegment, Role};
    let not_held = "a crash of the driver is seen by its pidfd only, some milliseconds after its exit \
                    (docs/driver-contract.md, \"The life lock\")";
    let Some((_, pid)) = publisher.publisher() else {
        return "not judged: iceoryx2 lists no publisher on the state service".to_string();
    };
    if !path.exists() {
        return format!("not held (no life segment {}): {not_held}", path.display());
    }
    match LifeSegment::open(path).map(|seg| seg.holder(Role::Plant)) {
        Err(e) => format!("unusable: {}: {e}; {not_held}", path.display()),
        Ok(Holder::Held(p)) if p == pid => {
            format!("held by the driver (pid {pid}, the state publisher): a crash is seen at the start of its exit")
        }
        Ok(Holder::Held(p)) => format!(
            "held by pid {p}, not by the state publisher (pid {pid}): the controller ignores such a lock; {not_held}"
        ),
        Ok(Holder::Free | Holder::Died(_)) => {
            format!("not held (the plant slot of {} is free): {not_held}", path.display())
        }
    }
}
/// Drains the state subscriber into `rec`, each state stamped with its arrival and our cycle.
fn drain(subscriber: &Subscriber<Svc, StateSample, ()>, rec: &mut Recorded, cycle: u64, late_ns: u64) {
    while let Ok(Some(s)) = subscriber.receive() {
        rec.states.push(SeenState { s: *s, cycle, t_recv_ns: monotonic_now_ns(), our_late_ns: late_ns });
    }
}

/// Plays the controller's script on the grid: a command per cycle as `plan` says, answering the newest state.
fn play_script(
    plan: &Plan,
    grid: &CycleTiming,
    subscriber: &Subscriber<Svc, StateSample, ()>,
    publisher: &Publisher<Svc, CommandSample, ()>,
    rec: &mut Recorded,
) -> anyhow::Result<()> {
    let drain = |rec: &mut Recorded, cycle: u64, late_ns: u64| drain(subscriber, rec, cycle, late_ns);
    let mut ticker = grid.ticker(monotonic_now_ns());
    let mut last_seen_seq: Option<u64> = None;
    for cycle in 0..plan.total_cycles() {
        if turret_rt::signal::stop_requested() {
            anyhow::bail!("stopped by a signal");
        }
        let Some(rel) = ticker.wait(turret_rt::signal::stop_requested) else { break };
        let before = rec.states.len();
        drain(rec, cycle, rel.wake_latency_ns());
        if grid.same_period {
            // Poll until state k is there or its deadline passed (bounded: never a spin for good).
            let clock = grid.clock(&rel);
            let k = clock.grid_tick();
            while !rec.states[before..].iter().any(|x| x.s.seq >= k) && monotonic_now_ns() < clock.deadline_ns {
                std::hint::spin_loop();
                drain(rec, cycle, rel.wake_latency_ns());
            }
        }
        let newest = rec.states[before..].iter().map(|x| x.s).max_by_key(|s| s.seq);
        let Some(action) = plan.action(cycle) else { continue };
        let (answers, t_state) = match newest {
            Some(s) if last_seen_seq.is_none_or(|l| s.seq > l) => {
                last_seen_seq = Some(s.seq);
                (s.seq, s.t_sample_ns)
            }
            // END_OF_RUN goes out regardless, answering the last state seen (as the controller's final command).
            _ if action == judge::Action::EndOfRun => (last_seen_seq.unwrap_or(0), 0),
            // Nothing new this cycle: the controller would count a stale input and send nothing.
            _ => continue,
        };
        let mut cmd = CommandSample {
            answers_seq: answers,
            t_state_ns: t_state,
            cycle,
            u_v: test_voltage(cycle),
            ..Default::default()
        };
        match action {
            judge::Action::Normal => {}
            judge::Action::Silent => continue,
            judge::Action::NaN => cmd.u_v = [f64::NAN, 0.25],
            judge::Action::Inf => cmd.u_v = [0.25, f64::INFINITY],
            judge::Action::EndOfRun => {
                cmd.u_v = [0.0; 2];
                cmd.flags = command_flags::END_OF_RUN | command_flags::SAFE_COMMAND;
            }
        }
        let Ok(sample) = publisher.loan_uninit() else { continue };
        cmd.t_publish_ns = monotonic_now_ns();
        if sample.write_payload(cmd).send().is_ok() {
            rec.commands.push(SentCommand { c: cmd, action });
        }
    }
    Ok(())
}
