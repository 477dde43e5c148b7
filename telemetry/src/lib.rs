#![warn(missing_docs)]
//! What a run records and how it is written down, shared by `controller`, `plant-emu`, `turret run`,
//! `turret sim` and `turret report`:
//! - [`TraceRow`] and [`TraceWriter`]: one `trace.csv` row per control cycle (docs/design.md section 5);
//! - [`Summary`]: the schema of `summary.json`;
//! - [`ProcessStatus`]: what each real-time process reports about itself at exit;
//! - [`FaultKind`] and [`Counter`]: the kinds of faults and events and the status counters, each spelled once;
//! - [`metrics`]: the one list of measured quantities (hlog stems, summary keys, trace columns);
//! - [`inputs`]: `inputs.bin`, what the law consumed each cycle, for `turret replay`;
//! - [`TraceStats`]: alpha-hat range and tracking figures accumulated row by row;
//! - [`TraceTail`]: the rows of a growing trace.csv (or of its segments), for live readers;
//! - [`segments`]: where a rotated trace's segments lie and how readers list them;
//! - [`channels`]: the JSON messages and schemas of the MCAP export and the Zenoh bridge.

pub mod channels;
pub mod fault_log;
pub mod inputs;
mod json_text;
mod kinds;
pub mod metrics;
pub mod segments;
pub mod status;
pub mod summary;
pub mod trace;

pub use fault_log::FaultLog;
pub use kinds::{Counter, EventKind, FAULT_COUNTER_PREFIX, FaultKind, fault_counter};
pub use status::{
    DIVERGED_EXIT_CODE, ExitReason, ProcessStatus, SERVICE_PREFIX_FILE, run_service_prefix, status_file_name,
};
pub use summary::{AlphaSummary, EndCause, FaultEvent, MetricSummary, RtSettings, Summary, TrackingSummary};
pub use trace::{
    Decimation, TRACE_HEADER, TraceOptions, TraceRow, TraceStats, TraceTail, TraceWriter, estimated_row_bytes, flags,
    in_band_since,
};
