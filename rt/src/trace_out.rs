//! The trace's layout on disk from the configuration (`run.trace_decimate`, `run.trace_rotate_kib`,
//! `run.trace_rotate_s`, `run.trace_keep_segments`), the one mapping both the controller and `turret sim` use.
//! The same rotation keys bound the run's other growing files: inputs.bin and the interval logs.

use turret_config::RunConfig;
use turret_telemetry::{Decimation, TraceOptions};

/// The [`TraceOptions`] of a run's `[run]` table.
pub fn trace_options(run: &RunConfig) -> TraceOptions {
    TraceOptions {
        decimation: Decimation::every(run.trace_decimate).unwrap_or_default(),
        // Validation refuses a size whose bytes overflow.
        rotate_bytes: run.trace_rotate_kib.saturating_mul(1024),
        rotate_s: run.trace_rotate_s,
        keep_segments: run.trace_keep_segments,
    }
}

/// The interval logs' rotation: the trace's keys ([`crate::hlog::HlogRotation`]).
pub fn hlog_rotation(run: &RunConfig) -> crate::hlog::HlogRotation {
    crate::hlog::HlogRotation::of(&trace_options(run))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_one_trace_of_every_row() {
        let o = trace_options(&RunConfig::default());
        assert_eq!(o, TraceOptions::default());
        assert!(!o.rotates());
        let run = RunConfig { trace_rotate_kib: 64, trace_keep_segments: 5, trace_decimate: 3, ..Default::default() };
        let o = trace_options(&run);
        assert_eq!((o.rotate_bytes, o.keep_segments, o.decimation.n()), (65_536, 5, 3));
        assert!(o.rotates());
    }
}
