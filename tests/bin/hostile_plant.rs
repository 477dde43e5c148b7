//! hostile-plant: a broken plant for the fault tests. It owns `<prefix>/state` like plant-emu would, publishes
//! plausible states on the shared 1 kHz grid (t_k = k T on CLOCK_MONOTONIC), and injects scripted bad ones:
//! NaN, Inf, out-of-range angle or rate, a repeated or old sequence number, a time stamp from the future.
//! It listens on `<prefix>/command` and records every command it receives, so the test can check that none
//! was non-finite and that the safe command was held while the bad states lasted.
//!
//! The script: `--warmup` good ticks, then for each bad kind `--burst` bad ticks followed by `--gap` good
//! ticks, then good ticks until END_OF_RUN or `--duration-s`. A JSON report goes to `--report FILE`.

use clap::Parser;
use ipc_types::{
    CommandSample, StateSample, command_flags, command_service_name, create_node, create_publisher, create_subscriber,
    open_service, state_service_name,
};
use nix::time::{ClockId, clock_gettime};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Parser)]
#[command(
    name = "hostile-plant",
    about = "Test-only broken plant: publishes scripted bad states (turret-arc fault tests)"
)]
struct Args {
    #[arg(long)]
    service_prefix: String,
    #[arg(long, default_value_t = 1_000_000)]
    period_ns: u64,
    /// Good ticks before the first bad burst (the controller connects meanwhile).
    #[arg(long, default_value_t = 300)]
    warmup: u64,
    /// Bad ticks per kind.
    #[arg(long, default_value_t = 10)]
    burst: u64,
    /// Good ticks after each burst.
    #[arg(long, default_value_t = 150)]
    gap: u64,
    /// Stop after this long even without END_OF_RUN.
    #[arg(long, default_value_t = 10.0)]
    duration_s: f64,
    /// Where to write the JSON report.
    #[arg(long)]
    report: PathBuf,
}

/// The bad kinds, in script order.
const KINDS: [&str; 8] = [
    "nan_angle",
    "inf_rate",
    "nan_road",
    "angle_out_of_range",
    "rate_out_of_range",
    "repeated_seq",
    "old_seq",
    "future_timestamp",
];

#[derive(Debug, Serialize, Default)]
struct Report {
    /// Per kind: how many bad states were published, and the first/last tick of the burst.
    bad_published: BTreeMap<String, u64>,
    bursts: Vec<(String, u64, u64)>,
    good_published: u64,
    commands_received: u64,
    nonfinite_commands: u64,
    safe_commands_received: u64,
    /// Commands received that answer a tick of a bad burst (safe or not): the check below was exercised.
    commands_answering_bad_ticks: u64,
    /// Commands received that answer a tick of a bad burst (the law must not act on those).
    commands_answering_bad_ticks_not_safe: u64,
    end_of_run: bool,
    first_tick: u64,
}

fn now_ns() -> u64 {
    clock_gettime(ClockId::CLOCK_MONOTONIC).map_or(0, |t| t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64)
}

fn main() -> std::process::ExitCode {
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("hostile-plant: error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> Result<(), String> {
    let node = create_node("hostile_plant").map_err(|e| e.to_string())?;
    ipc_types::cleanup_dead_nodes(&node);
    let state_name = state_service_name(&args.service_prefix);
    let command_name = command_service_name(&args.service_prefix);
    let state_service = open_service::<StateSample>(&node, &state_name, args.period_ns).map_err(|e| e.to_string())?;
    let publisher = create_publisher(&state_service, &state_name).map_err(|e| e.to_string())?;
    let command_service =
        open_service::<CommandSample>(&node, &command_name, args.period_ns).map_err(|e| e.to_string())?;
    let subscriber = create_subscriber(&command_service, &command_name).map_err(|e| e.to_string())?;
    // The tests wait for this line (both services open) before starting the controller.
    eprintln!("hostile-plant: publishing on `{state_name}`");

    let period = args.period_ns;
    let period_s = period as f64 * 1e-9;
    let k0 = now_ns() / period + 1;
    let mut report = Report { first_tick: k0, ..Default::default() };
    let script_len = args.warmup + KINDS.len() as u64 * (args.burst + args.gap);
    let end_tick = k0 + (args.duration_s / period_s) as u64;
    let mut last_good_seq = k0;

    let mut k = k0;
    while k < end_tick {
        // Sleep to t_k (relative sleeps are enough for a test publisher; the controller reads at t_k + phase).
        let t_k = k * period;
        let now = now_ns();
        if now < t_k {
            std::thread::sleep(Duration::from_nanos(t_k - now));
        }
        let i = k - k0;
        let step = i;
        let mut s = StateSample {
            seq: k,
            step,
            t_sample_ns: now_ns(),
            t_s: step as f64 * period_s,
            // At rest on the reference of the default scenario (5 rad), no road motion: a plausible plant.
            theta_rad: [5.0, 5.0],
            ..Default::default()
        };
        let kind = if i >= args.warmup && i < script_len {
            let j = (i - args.warmup) / (args.burst + args.gap);
            let within = (i - args.warmup) % (args.burst + args.gap);
            (within < args.burst).then(|| KINDS[j as usize])
        } else {
            None
        };
        match kind {
            Some("nan_angle") => s.theta_rad[0] = f64::NAN,
            Some("inf_rate") => s.theta_dot_rad_s[1] = f64::INFINITY,
            Some("nan_road") => s.theta_bar_dot_rad_s[0] = f64::NAN,
            Some("angle_out_of_range") => s.theta_rad[1] = 1.0e5,
            Some("rate_out_of_range") => s.theta_dot_rad_s[0] = -1.0e5,
            Some("repeated_seq") => s.seq = last_good_seq,
            Some("old_seq") => {
                s.seq = last_good_seq.saturating_sub(100);
                s.t_sample_ns = s.t_sample_ns.saturating_sub(100 * period);
            }
            Some("future_timestamp") => s.t_sample_ns += 10_000_000_000,
            _ => {}
        }
        let sample = publisher.loan_uninit().map_err(|e| format!("loan on `{state_name}`: {e:?}"))?;
        sample.write_payload(s).send().map_err(|e| format!("send on `{state_name}`: {e:?}"))?;
        match kind {
            Some(name) => {
                *report.bad_published.entry(name.to_string()).or_default() += 1;
                match report.bursts.last_mut() {
                    Some((n, _, last)) if n == name => *last = k,
                    _ => report.bursts.push((name.to_string(), k, k)),
                }
            }
            None => {
                report.good_published += 1;
                last_good_seq = k;
            }
        }

        // Drain the commands; a command answers the tick it names in answers_seq.
        while let Ok(Some(c)) = subscriber.receive() {
            report.commands_received += 1;
            if !(c.u_v[0].is_finite() && c.u_v[1].is_finite() && c.alpha_hat.is_finite()) {
                report.nonfinite_commands += 1;
            }
            let safe = c.flags & command_flags::SAFE_COMMAND != 0;
            report.safe_commands_received += u64::from(safe);
            if report.bursts.iter().any(|(_, a, b)| (*a..=*b).contains(&c.answers_seq)) {
                report.commands_answering_bad_ticks += 1;
                report.commands_answering_bad_ticks_not_safe += u64::from(!safe);
            }
            if c.flags & command_flags::END_OF_RUN != 0 {
                report.end_of_run = true;
            }
        }
        if report.end_of_run {
            break;
        }
        k += 1;
    }
    let json = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
    std::fs::write(&args.report, json).map_err(|e| format!("cannot write {}: {e}", args.report.display()))?;
    Ok(())
}
