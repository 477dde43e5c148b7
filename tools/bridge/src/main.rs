//! `turret-bridge`: the Zenoh side of turret, in its own binary so the rest of the workspace does not link
//! Zenoh. `turret bridge ...` and `turret watch ...` run it.
//!
//! - `bridge`: republishes a live run on Zenoh (read-only), from the run's growing trace.csv, or with
//!   `--foxglove` serves it to the Foxglove app over the Foxglove WebSocket protocol;
//! - `watch`: connects to a bridge and shows the run in the terminal (or prints its messages as JSON lines).
//!
//! Exit codes: 0 ok, 1 failure, 2 usage.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod bridge;
mod foxglove_ws;
mod keys;
mod watch;

#[derive(Debug, Parser)]
#[command(
    name = "turret-bridge",
    version,
    about = "A turret run over Zenoh: `bridge` publishes a live run, `watch` shows it on another machine"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    Bridge(bridge::Args),
    Watch(watch::Args),
}

/// An error that is the caller's to fix: exit code 2.
#[derive(Debug)]
pub struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let (name, result) = match cli.command {
        Command::Bridge(a) => ("bridge", bridge::main(a)),
        Command::Watch(a) => ("watch", watch::main(a)),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("turret {name}: error: {e:#}");
            if e.downcast_ref::<UsageError>().is_some() { ExitCode::from(2) } else { ExitCode::FAILURE }
        }
    }
}
