//! `turret`: launch a real-time run, simulate offline, report on a run, print the configuration.
//!
//! Exit codes follow clap: 0 success, 1 failure, 2 usage (bad arguments or a refused configuration).

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[macro_use]
mod out;
mod config_cmd;
mod driver_check;
mod estimate;
mod export;
mod plot;
mod replay;
mod report;
mod run;
mod rundir;
mod set;
mod sim;
mod sweep;
mod zenoh_cmd;

/// An error that is the caller's to fix (bad argument, refused configuration): exit code 2.
#[derive(Debug)]
pub struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

#[derive(Debug, Parser)]
#[command(
    name = "turret",
    version,
    about = "Adaptive robust control (ARC) of a marching turret-barrel: real-time runs, offline simulation, latency reports",
    long_about = "Adaptive robust control (ARC) of a marching turret-barrel, after the paper \
                  \"Adaptive Robust Control for Pointing Tracking of Marching Turret-Barrel Systems: Coupling, \
                  Nonlinearity and Uncertainty\".\n\n\
                  `turret run` launches the real-time controller and plant-emu processes on the two cores and \
                  reports on the run; `turret sim` closes the loop offline and reproduces the paper's figures; \
                  `turret report` reads a run directory; `turret replay` recomputes a run's commands bit for \
                  bit; `turret export` writes it as MCAP; `turret bridge` and `turret watch` show a live run \
                  on other machines over Zenoh; `turret config` prints the effective configuration."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    #[command(
        about = "Launch controller and plant-emu as real-time processes, collect their outputs, print the report"
    )]
    Run(run::Args),
    #[command(about = "Offline closed loop (ARC, paper-exact ARC or LQR), sampled or continuous; the paper's figures")]
    Sim(sim::Args),
    #[command(about = "Latency and tracking report of a run directory (text, JSON, plots)")]
    Report(report::Args),
    #[command(about = "Recompute a run's commands from its config and input record and compare them bit for bit")]
    Replay(replay::Args),
    #[command(about = "Change targets and gains of a running controller live (answers with the cycle it took effect)")]
    Set(set::Args),
    #[command(about = "Monte Carlo robustness campaign over drawn scenarios (and `merge` of its shards)")]
    Sweep(sweep::Args),
    #[command(about = "Write a run directory as one MCAP file (Foxglove, PlotJuggler)")]
    Export(export::Args),
    #[command(
        about = "Republish a live run on Zenoh, read-only (runs turret-bridge; `turret bridge --help`)",
        disable_help_flag = true
    )]
    Bridge(zenoh_cmd::Args),
    #[command(
        about = "Show a bridged run from any machine: status, e1, e2, alpha-hat, latency (`turret watch --help`)",
        disable_help_flag = true
    )]
    Watch(zenoh_cmd::Args),
    /// Print the effective configuration (embedded defaults overlaid with FILE), as TOML.
    Config(config_cmd::Args),
    #[command(about = "Check a running driver (plant-emu or your own) against the driver contract, clause by clause")]
    DriverCheck(driver_check::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(a) => run::main(a),
        Command::Sim(a) => sim::main(a),
        Command::Report(a) => report::main(a),
        Command::Replay(a) => replay::main(a),
        Command::Set(a) => set::main(a),
        Command::Sweep(a) => sweep::main(a),
        Command::Config(a) => config_cmd::main(a),
        Command::DriverCheck(a) => driver_check::main(a),
        Command::Export(a) => export::main(a),
        Command::Bridge(a) => zenoh_cmd::exec("bridge", a),
        Command::Watch(a) => zenoh_cmd::exec("watch", a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            errln!("turret: error: {e:#}");
            if e.downcast_ref::<UsageError>().is_some() { ExitCode::from(2) } else { ExitCode::FAILURE }
        }
    }
}
