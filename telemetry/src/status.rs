//! `controller-status.json` and `plant-status.json`: what each real-time process reports about itself at
//! exit. `turret report` merges both with `trace.csv` and the `*.hlog` files into `summary.json`.

use crate::{FaultEvent, RtSettings};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// File name of a process' status in a run directory.
pub fn status_file_name(process: &str) -> String {
    format!("{process}-status.json")
}

/// The file in a run directory naming the run's own service prefix (`turret run` writes it: it makes the
/// configured prefix unique per run).
pub const SERVICE_PREFIX_FILE: &str = "service-prefix";

/// The service prefix of the run in `dir`: DIR/service-prefix, or `configured` (its configuration's
/// `rt.service_prefix`) for a run started otherwise, without that file. An empty or unreadable file is an
/// error naming it.
pub fn run_service_prefix(dir: &std::path::Path, configured: &str) -> Result<String, String> {
    let path = dir.join(SERVICE_PREFIX_FILE);
    match std::fs::read_to_string(&path) {
        Ok(text) if !text.trim().is_empty() => Ok(text.trim().to_string()),
        Ok(_) => Err(format!("{} is empty: it should name the run's service prefix", path.display())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(configured.to_string()),
        Err(e) => Err(format!("cannot read {}: {e}", path.display())),
    }
}

/// `<process>-status.json`: what one RT process reports about itself at exit (docs/design.md section 4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ProcessStatus {
    /// `controller` or `plant`.
    pub process: String,
    /// `run` (clocked) or `lockstep`.
    pub mode: String,
    /// RT settings actually in force.
    pub rt: RtSettings,
    /// Cycles executed by this process (controller: commands computed; plant: periods integrated).
    pub cycles: u64,
    /// Named counters, e.g. `deadline_misses`, `stale_inputs`, `lost_records`, `rejected_states`,
    /// `safe_commands`, `alpha_clamps`, `overrun_skips`, `peer_losses`.
    pub counters: BTreeMap<String, u64>,
    /// Its faults and events, in order (the first and latest of each end when there were many).
    pub faults: Vec<FaultEvent>,
    /// Why the process stopped: an [`ExitReason`] in its text form (`completed`, `signal SIGTERM`, `peer lost`,
    /// `max duration`, `plant diverged`, `error: ...`); [`ProcessStatus::exit_reason`] reads it back.
    pub exit: String,
}

impl ProcessStatus {
    /// The value of counter `name` (a [`crate::Counter`], or the text of one a foreign driver writes), 0 when
    /// the process does not report it.
    pub fn counter(&self, name: impl AsRef<str>) -> u64 {
        self.counters.get(name.as_ref()).copied().unwrap_or(0)
    }

    /// Why the process stopped, read back from [`exit`](Self::exit); None for a text no process writes.
    pub fn exit_reason(&self) -> Option<ExitReason> {
        ExitReason::parse(&self.exit)
    }
}

/// Why a real-time process stopped. Its text form (Display, [`parse`](Self::parse)) is the `exit` of the
/// status file, the contract `turret run`, `turret report` and the tests read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ExitReason {
    /// Ran to its end (the controller: all cycles; the plant: the controller's END_OF_RUN).
    Completed,
    /// Stopped by SIGINT/SIGTERM; the signal's name (e.g. `SIGTERM`).
    Signal(String),
    /// The peer stopped answering (controller.on_peer_loss = "exit", or lock-step silence).
    PeerLost,
    /// The plant reached its wall-time limit (--max-duration-s).
    MaxDuration,
    /// The plant's integration diverged and the run ended in the safe state (exit code 4 of both processes):
    /// the plant published its last finite state flagged DIVERGED, the controller answered with its safe
    /// command and END_OF_RUN (docs/faults.md).
    PlantDiverged,
    /// A failure, in words (e.g. why writing the outputs failed).
    Error(String),
}

/// The exit code of a controller or plant-emu whose run ended on the plant's divergence
/// ([`ExitReason::PlantDiverged`]): distinct from 0 (completed), 1 (failure), 2 (refusal), 3 (peer loss).
pub const DIVERGED_EXIT_CODE: u8 = 4;

impl ExitReason {
    /// The reason written as `text`; None for a text no process writes.
    pub fn parse(text: &str) -> Option<ExitReason> {
        Some(match text {
            "completed" => ExitReason::Completed,
            "peer lost" => ExitReason::PeerLost,
            "max duration" => ExitReason::MaxDuration,
            "plant diverged" => ExitReason::PlantDiverged,
            _ => {
                if let Some(sig) = text.strip_prefix("signal ") {
                    ExitReason::Signal(sig.to_string())
                } else {
                    ExitReason::Error(text.strip_prefix("error: ")?.to_string())
                }
            }
        })
    }
}

impl std::fmt::Display for ExitReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ExitReason::Completed => f.write_str("completed"),
            ExitReason::Signal(name) => write!(f, "signal {name}"),
            ExitReason::PeerLost => f.write_str("peer lost"),
            ExitReason::MaxDuration => f.write_str("max duration"),
            ExitReason::PlantDiverged => f.write_str("plant diverged"),
            ExitReason::Error(e) => write!(f, "error: {e}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_reasons_read_back_from_their_text() {
        for r in [
            ExitReason::Completed,
            ExitReason::Signal("SIGTERM".into()),
            ExitReason::PeerLost,
            ExitReason::MaxDuration,
            ExitReason::PlantDiverged,
            ExitReason::Error("cannot write trace.csv".into()),
        ] {
            assert_eq!(ExitReason::parse(&r.to_string()), Some(r));
        }
        assert_eq!(ExitReason::PlantDiverged.to_string(), "plant diverged");
        assert_eq!(ExitReason::parse("exploded"), None);
    }
}
