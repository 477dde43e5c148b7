//! The non-RT writer thread of both RT processes (docs/design.md section 4): it drains the fixed ring the RT
//! thread fills, records the interval logs, keeps the fault list and hands every record to the process's own
//! [`Sink`] (the controller's trace.csv and inputs.bin; the plant has none). It ends when the RT side drops its
//! end of the ring and the ring is empty.
//!
//! A failing output (a full disk) is given up, its first error kept naming it, and the ring is still drained to
//! the end, so the RT thread never sees a full ring because of the disk (a full
//! disk costs outputs, never the run).

use crate::hlog::HlogStorage;
use crate::ring::{Producer, RingBuffer};
use std::io;
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime};
use turret_telemetry::{FaultEvent, FaultLog};

/// Ring capacity in records: 4 s at 1 kHz, so a writer stall of seconds loses nothing.
pub const RING_RECORDS: usize = 4096;
/// Fault events kept at each end of the status file's list; the counters keep counting past this.
pub const MAX_FAULTS: usize = turret_telemetry::fault_log::KEEP_EACH_END;
/// How long the writer sleeps on an empty ring: two 1 kHz periods, nothing against the ring's 4 s.
pub const IDLE_SLEEP: Duration = Duration::from_millis(2);

/// The first I/O error of each output, each text led by the output's name; the run goes on without them.
#[derive(Debug, Default)]
pub struct Errors(Vec<String>);

impl Errors {
    /// Keeps `e` as `"<what>: <e>"` unless `what` already failed (its first error is the one that matters).
    pub fn note(&mut self, what: &str, e: io::Error) {
        if !self.0.iter().any(|m| m.starts_with(what)) {
            self.0.push(format!("{what}: {e}"));
        }
    }
}

/// What one process does with its records besides the interval logs and the fault list.
pub trait Sink<R>: Send {
    /// The interval-log values of one record, in the order of the [`HlogStorage`]'s metrics (None: not
    /// measured in that cycle), ns.
    type Values: IntoIterator<Item = Option<u64>>;
    /// What the sink hands back at the end (e.g. rows written), besides what the writer collects.
    type Output: Send;

    /// Writes `rec` to the process's own outputs; an output that fails is noted in `errors` and given up.
    fn write(&mut self, rec: &R, errors: &mut Errors);
    /// The record's monotonic release instant, ns, and its interval-log values; None for a record without a
    /// clock (lock-step), which the logs leave out.
    fn hlog(&self, rec: &R) -> Option<(u64, Self::Values)>;
    /// The fault event the record carries, if any.
    fn fault(&self, rec: &R) -> Option<FaultEvent>;
    /// Where the last interval of the logs ends, given the instant of the last clocked record, ns.
    fn logs_end_ns(&self, last_record_ns: u64) -> u64 {
        last_record_ns
    }
    /// Flushes the sink's outputs once the ring is drained.
    fn finish(self, errors: &mut Errors) -> Self::Output;
}

/// What the writer thread collected over a run.
#[derive(Debug)]
pub struct Written<O> {
    /// The sink's own result.
    pub out: O,
    /// The fault list (the first and latest [`MAX_FAULTS`], a `faults_dropped` marker between).
    pub faults: Vec<FaultEvent>,
    /// `faults_dropped` and `faults.<kind>` for the status.
    pub fault_counters: Vec<(String, u64)>,
    /// The first I/O error of each failed output, naming it ([`Errors`]).
    pub errors: Vec<String>,
}

/// The RT thread's end of the ring and the writer thread behind it.
#[derive(Debug)]
pub struct Writer<R, O> {
    /// Where the RT thread pushes its one fixed record per cycle (wait-free; a full ring is a lost record).
    pub producer: Producer<R>,
    thread: JoinHandle<Written<O>>,
}

impl<R, O> Writer<R, O> {
    /// Ends the ring and waits for the writer to drain it and finish the outputs.
    pub fn finish(self) -> Result<Written<O>, crate::cli::Fail> {
        drop(self.producer);
        self.thread.join().map_err(|_| crate::cli::fail(1, "the writer thread panicked"))
    }

    /// Stops the writer on a refusal before the run (whatever it wrote is kept) and returns the refusal.
    pub fn stop_with(self, refusal: crate::cli::Fail) -> crate::cli::Fail {
        let _ = self.finish();
        refusal
    }
}

/// Starts the writer thread `thread_name` over a new ring of [`RING_RECORDS`]: the interval logs of `hlogs` start
/// now (their StartTime/BaseTime), then every record goes to `sink`. Spawn it before the RT set-up, so it keeps
/// SCHED_OTHER and every CPU.
pub fn spawn<R, S>(thread_name: &str, sink: S, mut hlogs: HlogStorage) -> io::Result<Writer<R, S::Output>>
where
    R: Copy + Send + 'static,
    S: Sink<R> + 'static,
    S::Output: 'static,
{
    let (producer, mut ring) = RingBuffer::<R>::new(RING_RECORDS);
    let base_time = SystemTime::now();
    let base_mono_ns = crate::monotonic_now_ns();
    let thread = std::thread::Builder::new().name(thread_name.into()).spawn(move || {
        let mut sink = sink;
        let logs = hlogs.label();
        let mut errors = Errors::default();
        let mut faults = FaultLog::new(MAX_FAULTS);
        let mut set = match hlogs.begin(base_time, base_mono_ns) {
            Ok(s) => Some(s),
            Err(e) => {
                errors.note(&logs, e);
                None
            }
        };
        let mut last_t = base_mono_ns;
        loop {
            let mut got = false;
            while let Ok(rec) = ring.pop() {
                got = true;
                sink.write(&rec, &mut errors);
                if let Some((t_ns, values)) = sink.hlog(&rec) {
                    last_t = t_ns;
                    if let Some(s) = set.as_mut() {
                        for (i, v) in values.into_iter().enumerate() {
                            if let Some(v) = v
                                && let Err(e) = s.record(i, t_ns, v)
                            {
                                errors.note(&logs, e);
                                set = None;
                                break;
                            }
                        }
                    }
                }
                if let Some(f) = sink.fault(&rec) {
                    faults.push(f);
                }
            }
            if !got {
                if ring.is_abandoned() && ring.is_empty() {
                    break;
                }
                std::thread::sleep(IDLE_SLEEP);
            }
        }
        if let Some(s) = set
            && let Err(e) = s.finish(sink.logs_end_ns(last_t))
        {
            errors.note(&logs, e);
        }
        let out = sink.finish(&mut errors);
        if let Err(e) = hlogs.flush() {
            errors.note(&logs, e);
        }
        Written { out, fault_counters: faults.counters(), faults: faults.into_events(), errors: errors.0 }
    })?;
    Ok(Writer { producer, thread })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, Copy)]
    struct Rec {
        t_ns: u64,
        v: Option<u64>,
        fault: bool,
    }

    /// Counts what it was handed, fails its own output on the third record.
    struct Count {
        seen: u64,
        finished: bool,
    }

    impl Sink<Rec> for Count {
        type Values = [Option<u64>; 1];
        type Output = (u64, bool);
        fn write(&mut self, _: &Rec, errors: &mut Errors) {
            self.seen += 1;
            if self.seen >= 3 {
                errors.note("count.txt", io::Error::other("disk full"));
            }
        }
        fn hlog(&self, rec: &Rec) -> Option<(u64, [Option<u64>; 1])> {
            (rec.t_ns != 0).then_some((rec.t_ns, [rec.v]))
        }
        fn fault(&self, rec: &Rec) -> Option<FaultEvent> {
            rec.fault.then(|| FaultEvent { t_s: 0.0, cycle: rec.t_ns, kind: "test".into(), detail: String::new() })
        }
        fn finish(mut self, _: &mut Errors) -> (u64, bool) {
            self.finished = true;
            (self.seen, self.finished)
        }
    }

    #[test]
    fn every_record_reaches_the_sink_faults_are_kept_and_an_output_keeps_its_first_error() {
        let dir = std::env::temp_dir().join(format!("turret-rt-writer-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let hlogs = HlogStorage::create(&dir, &["m"]).unwrap();
        let mut w = spawn("test-writer", Count { seen: 0, finished: false }, hlogs).unwrap();
        let t0 = crate::monotonic_now_ns();
        for i in 0..10u64 {
            let rec = Rec { t_ns: if i % 2 == 0 { t0 + i * 1_000_000 } else { 0 }, v: Some(1_000 + i), fault: i == 4 };
            w.producer.push(rec).unwrap();
        }
        let written = w.finish().unwrap();
        assert_eq!(written.out, (10, true));
        assert_eq!(written.faults.len(), 1);
        assert_eq!(written.faults[0].cycle, t0 + 4_000_000);
        assert_eq!(written.errors, vec!["count.txt: disk full".to_string()], "one error per output");
        let log = std::fs::read_to_string(dir.join("m.hlog")).unwrap();
        assert!(log.contains("#[StartTime: ") && log.lines().any(|l| l.contains("Tag=m,")), "{log}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
