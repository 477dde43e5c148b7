//! What a run records and how it is written down, shared by `controller`, `plant-emu`, `turret run`,
//! `turret sim` and `turret report`:
//! - [`TraceRow`] and [`TraceWriter`]: one `trace.csv` row per control cycle (DESIGN.md section 5);
//! - [`Summary`]: the schema of `summary.json`;
//! - [`TraceStats`]: alpha-hat range and tracking figures accumulated row by row.

pub mod summary;
pub mod trace;

pub use summary::{AlphaSummary, FaultEvent, MetricSummary, RtSettings, Summary, TrackingSummary};
pub use trace::{TRACE_HEADER, TraceRow, TraceStats, TraceWriter, flags};
