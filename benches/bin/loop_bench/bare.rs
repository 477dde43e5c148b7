//! (a) The bare absolute-timer loop: the controller's and the plant's RT settings and release grid, with
//! nothing in the loop body but recording the wake-up latency. Both threads run at once, as the two
//! processes of a run do.

use crate::Side;
use hdrhistogram::Histogram;
use turret_rt::setup::{RtRequest, apply};
use turret_rt::ticker::Ticker;
use turret_telemetry::RtSettings;

#[derive(Debug)]
pub struct BareResult {
    pub side: Side,
    pub wake_latency: Histogram<u64>,
    pub overrun_skips: u64,
    pub settings: RtSettings,
}

/// Runs `cycles` releases of a bare loop per side, starting on the tick `k0` of the grid.
pub fn run(sides: &[Side], period_ns: u64, k0: u64, cycles: u64) -> anyhow::Result<Vec<BareResult>> {
    let mut handles = Vec::new();
    for side in sides.iter().copied() {
        let h = std::thread::Builder::new().name(format!("bare-{}", side.name)).spawn(move || {
            let mut hist = turret_rt::hlog::new_histogram();
            let guard = apply(&RtRequest {
                cpu: side.cpu,
                priority: side.priority,
                mlockall: side.mlockall,
                cpu_dma_latency: side.cpu_dma_latency,
            });
            let mut ticker = Ticker::starting_after(k0 * period_ns + side.phase_ns - 1, period_ns, side.phase_ns);
            let end_k = k0 + cycles;
            let mut skips = 0;
            while ticker.next_k() < end_k {
                let Some(rel) = ticker.wait(turret_rt::signal::stop_requested) else { break };
                skips += rel.skipped;
                hist.saturating_record(rel.wake_latency_ns().max(1));
            }
            BareResult {
                side,
                wake_latency: hist,
                overrun_skips: skips,
                settings: turret_rt::setup::record(&guard.settings),
            }
        })?;
        handles.push(h);
    }
    handles.into_iter().map(|h| h.join().map_err(|_| anyhow::anyhow!("a bare-loop thread panicked"))).collect()
}
