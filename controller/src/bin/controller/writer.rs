//! The controller's sink on turret_rt's writer thread (`turret_rt::writer`): trace.csv, inputs.bin, the
//! schedule's change events, the four controller histograms and the fault records of its events.

use crate::cycle::{Event, Record, Reject};
use crate::live::{LiveTexts, Refusal};
use std::fs::File;
use turret_law::LawError;
use turret_rt::writer::{Errors, Sink};
use turret_telemetry::inputs::{ChangeText, InputsFile, RequestRecord};
use turret_telemetry::{Decimation, FaultEvent, FaultKind, TraceWriter};

/// The controller's histograms, in the order its sink hands their values over.
pub const METRICS: [&str; 4] = turret_telemetry::metrics::CONTROLLER;

/// What the controller's sink hands back at the end of a run.
#[derive(Debug, Default)]
pub struct WriterOutput {
    /// Rows handed over (the trace may keep fewer): cycles minus lost records.
    pub rows: u64,
    /// Schedule changes, all kept (they are the run's plan, not its faults).
    pub changes: Vec<FaultEvent>,
    /// Trace rows lost to a failed trace.csv (the decimation's kept ones): counted as lost records.
    pub unwritten: u64,
}

/// The texts of the run's parameter changes, for their events and inputs.bin: the schedule's sets in order,
/// and the live ones by id (added by the live thread).
#[derive(Debug, Default)]
pub struct ChangeTexts {
    pub schedule: Vec<String>,
    pub live: LiveTexts,
    /// The control period, s (a refusal's event time is its cycle's).
    pub period_s: f64,
}

/// Refusals listed as events in the status at most; all are in inputs.bin and counted in
/// `live_changes_refused` (a process flooding the service must not grow the status without bound).
pub const MAX_REFUSAL_EVENTS: usize = 1000;

pub fn fault_of(event: Event, t_s: f64, cycle: u64) -> Option<FaultEvent> {
    let (kind, detail) = match event {
        Event::None => return None,
        Event::PeerLoss => (
            FaultKind::PeerLoss,
            "no fresh state over controller.watchdog_periods on-time cycles; safe command published".into(),
        ),
        Event::PeerDeath => (FaultKind::PeerLoss, "the plant's process ended; safe command published".into()),
        Event::PeerBack => (FaultKind::PeerBack, "states arrive again; control resumed".into()),
        Event::Rejected(Reject::Law(LawError::NonFiniteCommand)) => {
            (FaultKind::NonfiniteCommand, "law output was not finite; withheld, safe command published".into())
        }
        Event::Rejected(r) => (FaultKind::RejectedState, format!("{r}; safe command held while they last")),
        Event::AlphaClamp => (FaultKind::AlphaClamp, "alpha_hat reached controller.alpha_hat_max".into()),
        Event::Overrun(n) => (FaultKind::Overrun, format!("{n} release(s) skipped after an overrun")),
        Event::ReceiveFailed(e) => (
            FaultKind::ReceiveError,
            format!("receiving states failed ({e:?}); counted in receive_errors while it lasts"),
        ),
        Event::SleepFailed(e) => (FaultKind::ClockFault, turret_rt::ticker::sleep_error_message(e)),
        Event::PlantDiverged { step } => (
            FaultKind::PlantDiverged,
            format!(
                "the plant diverged after step {step} (this, its last finite state, flagged DIVERGED): safe \
                 command published, END_OF_RUN sent, run ended"
            ),
        ),
    };
    Some(FaultEvent { t_s, cycle, kind: kind.into(), detail })
}

/// The controller's outputs besides the interval logs. A failing output is given up (its rows counted as
/// unwritten) while the ring is still drained to the end.
#[derive(Debug)]
pub struct ControllerSink {
    trace: Option<TraceWriter<File>>,
    /// With a trace, the rows it would keep once it failed are lost records.
    lost_decimation: Option<Decimation>,
    inputs: InputsFile,
    inputs_failed: bool,
    /// The texts of the schedule's and the live change sets.
    changes: ChangeTexts,
    /// Refusal events listed so far.
    refusal_events: usize,
    out: WriterOutput,
}

impl ControllerSink {
    pub fn new(trace: Option<TraceWriter<File>>, inputs: InputsFile, changes: ChangeTexts) -> Self {
        let lost_decimation = trace.as_ref().map(TraceWriter::decimation);
        Self {
            trace,
            lost_decimation,
            inputs,
            inputs_failed: false,
            changes,
            refusal_events: 0,
            out: WriterOutput::default(),
        }
    }

    /// Takes the refusals the live thread made up to cycle `upto` (all with None).
    fn take_refusals(&self, upto: Option<u64>) -> Vec<Refusal> {
        let Ok(mut log) = self.changes.live.lock() else { return Vec::new() };
        if log.refusals.is_empty() {
            return Vec::new();
        }
        let (due, later) =
            std::mem::take(&mut log.refusals).into_iter().partition(|r| upto.is_none_or(|c| r.request.cycle <= c));
        log.refusals = later;
        due
    }

    /// The refusals' events (up to [`MAX_REFUSAL_EVENTS`]).
    fn list_refusals(&mut self, refusals: Vec<Refusal>) {
        for r in refusals {
            if self.refusal_events == MAX_REFUSAL_EVENTS {
                return;
            }
            self.refusal_events += 1;
            let cycle = r.request.cycle;
            let t_s = cycle as f64 * self.changes.period_s;
            self.out.changes.push(FaultEvent { t_s, cycle, kind: FaultKind::ChangeRefused.into(), detail: r.detail });
        }
    }
}

impl Sink<Record> for ControllerSink {
    type Values = [Option<u64>; 4];
    type Output = WriterOutput;

    fn write(&mut self, rec: &Record, errors: &mut Errors) {
        // A live change's text goes before the first cycle record naming it (inputs.bin's layout).
        let live_id = rec.input.change_id;
        let live = (live_id != 0).then(|| {
            let found =
                self.changes.live.lock().ok().and_then(|t| t.sets.iter().find(|x| x.change_id == live_id).cloned());
            found.map_or_else(
                || (String::new(), "?".to_string(), "?".to_string(), None),
                |x| (x.text, x.line, x.requester, Some(RequestRecord { cycle: rec.row.cycle, ..x.request })),
            )
        });
        let change =
            live.as_ref().map(|(text, ..)| ChangeText { change_id: live_id, cycle: rec.row.cycle, text: text.clone() });
        let refusals = self.take_refusals(Some(rec.row.cycle));
        // With rotation the trace and the input record are cut at the same cycles: where the trace's bound is
        // due, or where the record's own is (then the trace is cut too).
        let own_cut = !self.inputs_failed && self.inputs.due(rec.row.t_s, change.as_ref());
        let written = self.trace.as_mut().map(|t| {
            if own_cut {
                t.start_segment()?;
            }
            t.write(&rec.row)
        });
        match written {
            Some(Err(e)) => {
                errors.note("trace.csv", e);
                let Some(t) = self.trace.take() else { unreachable!() };
                // This row and those accepted but still in the buffer are lost; the buffer is dropped
                // unwritten, so the file ends at the failure.
                self.out.unwritten += 1 + t.rows_written() - t.rows_on_file();
                t.abandon();
            }
            None if self.lost_decimation.is_some_and(|d| d.keeps(&rec.row)) => self.out.unwritten += 1,
            _ => {}
        }
        if !self.inputs_failed {
            let trace_index = self.trace.as_ref().map(|t| t.segments() - 1);
            let mut put = || -> std::io::Result<()> {
                if let Some(i) = self.inputs.cut_to(own_cut, trace_index) {
                    self.inputs.start_segment(i, rec.row.cycle)?;
                }
                for r in &refusals {
                    self.inputs.request(&r.request)?;
                }
                if let Some(c) = &change {
                    self.inputs.change(c)?;
                }
                if let Some((.., Some(request))) = &live {
                    self.inputs.request(request)?;
                }
                self.inputs.cycle(&rec.input, rec.row.t_s)
            };
            if let Err(e) = put() {
                errors.note("inputs.bin", e);
                self.inputs_failed = true;
            }
        }
        self.out.rows += 1;
        let sched = rec.input.schedule_set as usize;
        if sched != 0 {
            let text = self.changes.schedule.get(sched - 1).map_or("?", String::as_str);
            let detail = format!("schedule: {text}");
            self.out.changes.push(FaultEvent {
                t_s: rec.row.t_s,
                cycle: rec.row.cycle,
                kind: FaultKind::Change.into(),
                detail,
            });
        }
        self.list_refusals(refusals);
        if let Some((_, line, requester, _)) = live {
            self.out.changes.push(FaultEvent {
                t_s: rec.row.t_s,
                cycle: rec.row.cycle,
                kind: FaultKind::Change.into(),
                detail: format!("live (turret set, change {live_id}, requested by {requester}): {line}"),
            });
        }
    }

    fn hlog(&self, rec: &Record) -> Option<(u64, [Option<u64>; 4])> {
        let r = &rec.row;
        (rec.t_ns != 0).then_some((rec.t_ns, [r.wake_latency_ns, r.compute_ns, r.response_ns, r.state_age_ns]))
    }

    fn fault(&self, rec: &Record) -> Option<FaultEvent> {
        fault_of(rec.event, rec.row.t_s, rec.row.cycle)
    }

    /// The last interval runs to now, at most 1 s past the last record.
    fn logs_end_ns(&self, last_record_ns: u64) -> u64 {
        last_record_ns.max(turret_rt::monotonic_now_ns().min(last_record_ns + 1_000_000_000))
    }

    fn finish(mut self, errors: &mut Errors) -> WriterOutput {
        // Refusals after the last cycle record (the live thread ends after the loop, so none comes later).
        let refusals = self.take_refusals(None);
        if !self.inputs_failed {
            for r in &refusals {
                if let Err(e) = self.inputs.request(&r.request) {
                    errors.note("inputs.bin", e);
                    self.inputs_failed = true;
                    break;
                }
            }
        }
        self.list_refusals(refusals);
        if let Some(t) = self.trace.as_mut()
            && let Err(e) = t.flush()
        {
            errors.note("trace.csv", e);
        }
        if !self.inputs_failed
            && let Err(e) = self.inputs.flush()
        {
            errors.note("inputs.bin", e);
        }
        self.out
    }
}
