//! The non-RT writer thread: drains the ring, writes trace.csv, records the four controller histograms into
//! 1 s interval logs, and turns events into fault records.

use crate::cycle::{Event, Record, Reject};
use crate::live::LiveTexts;
use std::fs::File;
use std::io::BufWriter;
use std::thread::JoinHandle;
use std::time::Duration;
use turret_law::LawError;
use turret_rt::hlog::HlogStorage;
use turret_rt::ring::Consumer;
use turret_telemetry::inputs::{ChangeText, InputsWriter};
use turret_telemetry::{FaultEvent, FaultLog, TraceWriter};

/// The controller's histograms, in the order `spawn` records them.
pub const METRICS: [&str; 4] = turret_telemetry::metrics::CONTROLLER;
/// Fault events kept at each end of the status file's list; counters keep counting past this.
pub const MAX_FAULTS: usize = turret_telemetry::fault_log::KEEP_EACH_END;

/// The interval logs as a write failure names them.
const HLOGS: &str = "the interval logs (wake_latency, compute_time, response_time, state_age .hlog)";

#[derive(Debug, Default)]
pub struct WriterOutput {
    pub rows: u64,
    /// The fault list (first and latest MAX_FAULTS, a `faults_dropped` marker between).
    pub faults: Vec<FaultEvent>,
    /// Schedule changes, all kept (they are the run's plan, not its faults).
    pub changes: Vec<FaultEvent>,
    /// `faults_dropped` and `faults.<kind>` for the status.
    pub fault_counters: Vec<(String, u64)>,
    /// The first I/O error of each failed output, naming it; the run goes on without those outputs.
    pub errors: Vec<String>,
    /// Trace rows lost to a failed trace.csv (the decimation's kept ones): counted as lost records.
    pub unwritten: u64,
}

/// The texts of the run's parameter changes, for their events and inputs.bin: the schedule's sets in order,
/// and the live ones by id (added by the live thread).
#[derive(Debug, Default)]
pub struct ChangeTexts {
    pub schedule: Vec<String>,
    pub live: LiveTexts,
}

pub fn fault_of(event: Event, t_s: f64, cycle: u64) -> Option<FaultEvent> {
    let (kind, detail) = match event {
        Event::None => return None,
        Event::PeerLoss => (
            "peer_loss",
            "no fresh state over controller.watchdog_periods on-time cycles; safe command published".into(),
        ),
        Event::PeerDeath => ("peer_loss", "the plant's process ended; safe command published".into()),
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
    changes: ChangeTexts,
) -> std::io::Result<JoinHandle<WriterOutput>> {
    let ChangeTexts { schedule: schedule_text, live: live_texts } = changes;
    std::thread::Builder::new().name("controller-writer".into()).spawn(move || {
        let mut out = WriterOutput::default();
        // With a trace, the rows it would keep once it failed are lost records.
        let lost_decimation = trace.as_ref().map(TraceWriter::decimation);
        let mut faults = FaultLog::new(MAX_FAULTS);
        let mut trace = trace;
        let mut inputs = Some(&mut inputs);
        // A failing output is given up (its rows counted as unwritten) and the ring still drained to the end,
        // so the RT thread never sees a full ring because of the disk.
        let mut errors: Vec<String> = Vec::new();
        // The first error of each output (its name leads the text).
        let mut note = |what: &str, e: std::io::Error| {
            if !errors.iter().any(|m| m.starts_with(what)) {
                errors.push(format!("{what}: {e}"));
            }
        };
        let mut set = match hlogs.begin(base_time, base_mono_ns) {
            Ok(s) => Some(s),
            Err(e) => {
                note(HLOGS, e);
                None
            }
        };
        let mut last_t = base_mono_ns;
        loop {
            let mut got = false;
            while let Ok(rec) = ring.pop() {
                got = true;
                match trace.as_mut().map(|t| t.write(&rec.row)) {
                    Some(Err(e)) => {
                        note("trace.csv", e);
                        let Some(t) = trace.take() else { unreachable!() };
                        // This row and those accepted but still in the buffer are lost; the buffer is dropped
                        // unwritten, so the file ends at the failure.
                        out.unwritten += 1 + t.rows_written() - t.rows_on_file();
                        t.abandon();
                    }
                    None if lost_decimation.is_some_and(|d| d.keeps(&rec.row)) => out.unwritten += 1,
                    _ => {}
                }
                // A live change's text goes before the first cycle record naming it (inputs.bin's layout).
                let live_id = rec.input.change_id;
                let live = (live_id != 0).then(|| {
                    let found = live_texts.lock().ok().and_then(|t| t.iter().find(|x| x.change_id == live_id).cloned());
                    found.map_or_else(|| (String::new(), "?".to_string()), |x| (x.text, x.line))
                });
                if let Some((text, _)) = &live
                    && let Some(w) = inputs.as_mut()
                    && let Err(e) =
                        w.change(&ChangeText { change_id: live_id, cycle: rec.row.cycle, text: text.clone() })
                {
                    note("inputs.bin", e);
                    inputs = None;
                }
                if let Some(w) = inputs.as_mut()
                    && let Err(e) = w.cycle(&rec.input)
                {
                    note("inputs.bin", e);
                    inputs = None;
                }
                // Rows handed over (the trace may keep fewer): cycles minus lost records.
                out.rows += 1;
                let sched = rec.input.schedule_set as usize;
                if sched != 0 {
                    let text = schedule_text.get(sched - 1).map_or("?", String::as_str);
                    let detail = format!("schedule: {text}");
                    out.changes.push(FaultEvent {
                        t_s: rec.row.t_s,
                        cycle: rec.row.cycle,
                        kind: "change".into(),
                        detail,
                    });
                }
                if let Some((_, line)) = live {
                    out.changes.push(FaultEvent {
                        t_s: rec.row.t_s,
                        cycle: rec.row.cycle,
                        kind: "change".into(),
                        detail: format!("live (turret set, change {live_id}): {line}"),
                    });
                }
                if rec.t_ns != 0 {
                    last_t = rec.t_ns;
                    let r = &rec.row;
                    if let Some(s) = set.as_mut() {
                        for (i, v) in
                            [r.wake_latency_ns, r.compute_ns, r.response_ns, r.state_age_ns].into_iter().enumerate()
                        {
                            if let Some(v) = v
                                && let Err(e) = s.record(i, rec.t_ns, v)
                            {
                                note(HLOGS, e);
                                set = None;
                                break;
                            }
                        }
                    }
                }
                if let Some(f) = fault_of(rec.event, rec.row.t_s, rec.row.cycle) {
                    faults.push(f);
                }
            }
            if !got {
                if ring.is_abandoned() && ring.is_empty() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        if let Some(s) = set
            && let Err(e) = s.finish(last_t.max(turret_rt::monotonic_now_ns().min(last_t + 1_000_000_000)))
        {
            note(HLOGS, e);
        }
        if let Some(t) = trace.as_mut()
            && let Err(e) = t.flush()
        {
            note("trace.csv", e);
        }
        if let Some(w) = inputs.as_mut()
            && let Err(e) = w.flush()
        {
            note("inputs.bin", e);
        }
        if let Err(e) = hlogs.flush() {
            note(HLOGS, e);
        }
        out.errors = errors;
        out.fault_counters = faults.counters();
        out.faults = faults.into_events();
        out
    })
}
