//! `controller-status.json` and `plant-status.json`: what each real-time process reports about itself at
//! exit. `turret report` merges both with `trace.csv` and the `*.hlog` files into `summary.json`.

use crate::{FaultEvent, RtSettings};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// File name of a process' status in a run directory.
pub fn status_file_name(process: &str) -> String {
    format!("{process}-status.json")
}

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
    pub faults: Vec<FaultEvent>,
    /// Why the process stopped: `completed`, `signal SIGTERM`, `peer lost`, `error: ...`.
    pub exit: String,
}

impl ProcessStatus {
    pub fn counter(&self, name: &str) -> u64 {
        self.counters.get(name).copied().unwrap_or(0)
    }
}
