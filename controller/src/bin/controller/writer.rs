//! The non-RT writer thread: drains the ring, writes trace.csv, records the four controller histograms into
//! 1 s interval logs, and turns events into fault records.

use crate::cycle::{Event, Record, Reject};
use std::fs::File;
use std::io::BufWriter;
use std::thread::JoinHandle;
use std::time::Duration;
use turret_law::LawError;
use turret_rt::hlog::HlogStorage;
use turret_rt::ring::Consumer;
use turret_telemetry::inputs::InputsWriter;
use turret_telemetry::{FaultEvent, TraceWriter};

/// The controller's histograms, in the order `spawn` records them.
pub const METRICS: [&str; 4] = turret_telemetry::metrics::CONTROLLER;
/// Fault events kept in the status file; counters keep counting past this.
pub const MAX_FAULTS: usize = 1000;

#[derive(Debug, Default)]
pub struct WriterOutput {
    pub rows: u64,
    pub faults: Vec<FaultEvent>,
    pub error: Option<String>,
}

pub fn fault_of(event: Event, t_s: f64, cycle: u64) -> Option<FaultEvent> {
    let (kind, detail) = match event {
        Event::None => return None,
        Event::PeerLoss => {
            ("peer_loss", "no fresh state within controller.watchdog_periods; safe command published".into())
        }
        Event::PeerBack => ("peer_back", "states arrive again; control resumed".into()),
        Event::Rejected(Reject::Law(LawError::NonFiniteCommand)) => {
            ("nonfinite_command", "law output was not finite; withheld, safe command published".into())
        }
        Event::Rejected(r) => ("rejected_state", format!("{r}; safe command held while they last")),
        Event::AlphaClamp => ("alpha_clamp", "alpha_hat reached controller.alpha_hat_max".into()),
        Event::Overrun(n) => ("overrun", format!("{n} release(s) skipped after an overrun")),
        Event::ReceiveFailed(e) => {
            ("receive_error", format!("receiving states failed ({e:?}); counted in receive_errors while it lasts"))
        }
        Event::SleepFailed(e) => ("clock_fault", turret_rt::ticker::sleep_error_message(e)),
    };
    Some(FaultEvent { t_s, cycle, kind: kind.to_string(), detail })
}

pub fn spawn(
    trace: Option<TraceWriter<File>>,
    mut hlogs: HlogStorage,
    mut ring: Consumer<Record>,
    base_time: std::time::SystemTime,
    base_mono_ns: u64,
    mut inputs: InputsWriter<BufWriter<File>>,
    schedule_text: Vec<String>,
) -> std::io::Result<JoinHandle<WriterOutput>> {
    std::thread::Builder::new().name("controller-writer".into()).spawn(move || {
        let mut out = WriterOutput::default();
        let mut trace = trace;
        let result = (|| -> std::io::Result<()> {
            let mut set = hlogs.begin(base_time, base_mono_ns)?;
            let mut last_t = base_mono_ns;
            loop {
                let mut got = false;
                while let Ok(rec) = ring.pop() {
                    got = true;
                    if let Some(t) = trace.as_mut() {
                        t.write(&rec.row)?;
                    }
                    inputs.cycle(&rec.input)?;
                    // Rows handed over (the trace may keep fewer): cycles minus lost records.
                    out.rows += 1;
                    let sched = rec.input.schedule_set as usize;
                    if sched != 0 {
                        let text = schedule_text.get(sched - 1).map_or("?", String::as_str);
                        let detail = format!("schedule: {text}");
                        out.faults.push(FaultEvent {
                            t_s: rec.row.t_s,
                            cycle: rec.row.cycle,
                            kind: "change".into(),
                            detail,
                        });
                    }
                    if rec.t_ns != 0 {
                        last_t = rec.t_ns;
                        let r = &rec.row;
                        for (i, v) in
                            [r.wake_latency_ns, r.compute_ns, r.response_ns, r.state_age_ns].into_iter().enumerate()
                        {
                            if let Some(v) = v {
                                set.record(i, rec.t_ns, v)?;
                            }
                        }
                    }
                    if out.faults.len() < MAX_FAULTS
                        && let Some(f) = fault_of(rec.event, rec.row.t_s, rec.row.cycle)
                    {
                        out.faults.push(f);
                    }
                }
                if !got {
                    if ring.is_abandoned() && ring.is_empty() {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
            set.finish(last_t.max(turret_rt::monotonic_now_ns().min(last_t + 1_000_000_000)))?;
            if let Some(t) = trace.as_mut() {
                t.flush()?;
            }
            inputs.flush()?;
            hlogs.flush()
        })();
        if let Err(e) = result {
            out.error = Some(e.to_string());
        }
        out
    })
}
