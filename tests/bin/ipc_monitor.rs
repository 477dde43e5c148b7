//! ipc-monitor: a passive observer for the fault tests. It subscribes to `<prefix>/state` and
//! `<prefix>/command` (one monitor subscriber per service is within the QoS) and logs every sample it sees,
//! one CSV line each, so a test can count in periods how long the plant took to apply its safe command after
//! the last command arrived.
//!
//! Output (`--out FILE`): `kind,seq,flags,u_m,u_c` with kind `state` (seq = state seq, flags = state flags,
//! u = applied voltages) or `command` (seq = answers_seq, flags = command flags, u = commanded voltages); a
//! state line goes on with `step,t_s,th1,th2,th1_dot,th2_dot` (what the plant published of its state).

use clap::Parser;
use ipc_types::{
    CommandSample, StateSample, command_service_name, create_node, create_subscriber, open_service, state_service_name,
};
use std::io::Write as _;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[derive(Debug, Parser)]
#[command(name = "ipc-monitor", about = "Test-only observer of a turret run's state and command services")]
struct Args {
    #[arg(long)]
    service_prefix: String,
    #[arg(long)]
    out: PathBuf,
    /// Stop after this long.
    #[arg(long, default_value_t = 20.0)]
    duration_s: f64,
    /// Stop once this file exists (the test's clean way to end the monitor).
    #[arg(long)]
    stop_file: Option<PathBuf>,
    /// The run's period (rt.period_ns): part of the services' contract attributes.
    #[arg(long, default_value_t = 1_000_000)]
    period_ns: u64,
}

fn main() -> std::process::ExitCode {
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("ipc-monitor: error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> Result<(), String> {
    let node = create_node("ipc_monitor").map_err(|e| e.to_string())?;
    let state_name = state_service_name(&args.service_prefix);
    let command_name = command_service_name(&args.service_prefix);
    let states = open_service::<StateSample>(&node, &state_name, args.period_ns).map_err(|e| e.to_string())?;
    let commands = open_service::<CommandSample>(&node, &command_name, args.period_ns).map_err(|e| e.to_string())?;
    let state_sub = create_subscriber(&states, &state_name).map_err(|e| e.to_string())?;
    let command_sub = create_subscriber(&commands, &command_name).map_err(|e| e.to_string())?;
    let file = std::fs::File::create(&args.out).map_err(|e| format!("cannot create {}: {e}", args.out.display()))?;
    let mut out = std::io::BufWriter::new(file);
    let _ = writeln!(out, "kind,seq,flags,u_m,u_c,step,t_s,th1,th2,th1_dot,th2_dot");
    eprintln!("ipc-monitor: watching `{state_name}` and `{command_name}`");

    let stop = Arc::new(AtomicBool::new(false));
    let started = Instant::now();
    let limit = Duration::from_secs_f64(args.duration_s);
    let mut polls = 0u64;
    while !stop.load(Ordering::Relaxed) && started.elapsed() < limit {
        while let Ok(Some(s)) = state_sub.receive() {
            let _ = writeln!(
                out,
                "state,{},{},{},{},{},{},{},{},{},{}",
                s.seq,
                s.flags,
                s.applied_u_v[0],
                s.applied_u_v[1],
                s.step,
                s.t_s,
                s.theta_rad[0],
                s.theta_rad[1],
                s.theta_dot_rad_s[0],
                s.theta_dot_rad_s[1]
            );
        }
        while let Ok(Some(c)) = command_sub.receive() {
            let _ = writeln!(out, "command,{},{},{},{}", c.answers_seq, c.flags, c.u_v[0], c.u_v[1]);
        }
        polls += 1;
        if polls.is_multiple_of(1000) {
            // Every ~0.2 s, so a test can wait for what the monitor has seen instead of sleeping.
            let _ = out.flush();
            if args.stop_file.as_ref().is_some_and(|f| f.exists()) {
                stop.store(true, Ordering::Relaxed);
            }
        }
        // Well under one period: the subscriber buffer holds two samples, so 0.2 ms polling loses none
        // except across a scheduling hiccup, which only makes a measured delay look longer, never shorter.
        std::thread::sleep(Duration::from_micros(200));
    }
    out.flush().map_err(|e| format!("cannot write {}: {e}", args.out.display()))?;
    Ok(())
}
