//! `turret export RUN --mcap FILE`: a run directory as one MCAP file (chunked, zstd) that Foxglove and
//! PlotJuggler open with named fields: the channels of `turret_telemetry::channels`, one JSON message per
//! cycle on `/loop`, `/timing` and `/plant`, the faults of both processes on `/events`, their final counters
//! on `/status`, and the configuration as MCAP metadata. Log times are on the run's grid (k T, ns).
//!
//! [`McapSink`] is also what `turret run --mcap` writes during a run, from the growing trace.

use crate::report::load::{self, Problem};
use anyhow::Context as _;
use std::collections::BTreeMap;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};
use std::time::Instant;
use turret_config::Config;
use turret_telemetry::channels::{CHANNELS, EventMsg, LoopMsg, PlantMsg, ProfileSample, StatusMsg, TimingMsg, schema};
use turret_telemetry::{Counter, FaultEvent, ProcessStatus, TraceRow};

#[derive(Debug, clap::Args)]
#[command(
    about = "Write a run directory as one MCAP file for Foxglove and PlotJuggler",
    after_help = "Reads RUN_DIR (config.toml, trace.csv or its rotated segments trace-*.csv, \
                  controller-status.json, plant-status.json) and writes FILE: channels /loop (errors, measured \
                  angles, references, commands, alpha-hat, flags), \
                  /timing (wake, compute, response, state age, round trip, plant wake; ns), /plant (the plant's \
                  state as received), one JSON message per cycle each, /events (faults of both processes) and \
                  /status (final counters), each with a JSON Schema; the configuration as metadata `config`. \
                  Chunked, zstd-compressed; log times on the run's grid.\n\n\
                  A missing trace.csv writes nothing; a bad line or a corrupt status file is named with file and \
                  line, what is sound is still exported, and the exit code is 1."
)]
pub struct Args {
    /// Run directory (written by `turret run` or `turret sim`).
    #[arg(value_name = "RUN_DIR")]
    pub run_dir: PathBuf,
    /// The MCAP file to write (replaced if it exists).
    #[arg(long, value_name = "FILE")]
    pub mcap: PathBuf,
}

/// The files export reads; problems with other files (the interval logs) are the report's business.
fn concerns_export(p: &Problem) -> bool {
    load::is_trace_problem(p) || p.file == "config.toml" || p.file.ends_with("-status.json")
}

/// Cycles per batch handed from the encoder to the writer: big enough that a hand-off costs nothing next to
/// encoding it, small enough that the queue (below) stays a few MB.
const BATCH_ROWS: usize = 2048;
/// Batches in flight between the two threads; the encoder blocks when the writer is this far behind.
const QUEUE_BATCHES: usize = 4;

pub fn main(args: Args) -> anyhow::Result<()> {
    let t0 = Instant::now();
    // trace.csv is streamed below, not read whole (a 1-hour trace is over 1 GB as rows).
    let mut run = load::load_run_with(&args.run_dir, None, false)?;
    let (_, decimate) = run.trace_choice(None);
    let trace_path = args.run_dir.join("trace.csv");
    // A rotated trace is exported from all the segments left, in order.
    let files = match load::trace_files_of(&args.run_dir) {
        Ok(f) => f,
        Err(e) => {
            let what = if e.kind() == std::io::ErrorKind::NotFound {
                "missing: no per-cycle trace in this directory".to_string()
            } else {
                format!("cannot read: {e}")
            };
            run.problems.push(Problem::new("trace.csv", None, what));
            for p in run.problems.iter().filter(|p| concerns_export(p)) {
                eprintln!("turret export: {}/{p}", args.run_dir.display());
            }
            anyhow::bail!("{}: no readable trace.csv, nothing exported", args.run_dir.display());
        }
    };
    let config = run.config.clone().unwrap_or_default();
    let mut sink = McapSink::create(&args.mcap, &config, Some(&run.source))?;
    let encoder = Encoder::new(&config);
    let events = events_of(&run.status);
    // Two threads, so both cores work: this one parses trace.csv and encodes the JSON messages, the writer
    // compresses the chunks (zstd, most of the time) and writes them. Messages keep their order: one queue.
    let (tx, rx) = std::sync::mpsc::sync_channel::<Batch>(QUEUE_BATCHES);
    let (encoded, written) = std::thread::scope(|scope| {
        let writer = scope.spawn(move || -> anyhow::Result<McapSink> {
            for batch in rx {
                sink.write_batch(&batch)?;
            }
            Ok(sink)
        });
        let encoded = encode_trace(&files, decimate, &encoder, events, tx);
        (encoded, writer.join().expect("the MCAP writer thread does not panic"))
    });
    // A writer error ends the queue, which the encoder sees as a send error: the writer's is the cause.
    let mut sink = written?;
    let (trace, last, rows) = encoded.with_context(|| format!("cannot read {}", trace_path.display()))?;
    run.problems.extend(trace);
    let problems: Vec<&Problem> = run.problems.iter().filter(|p| concerns_export(p)).collect();
    sink.set_last(last.as_ref(), last.map_or(0, |r| encoder.log_time_ns(r.t_s)));
    sink.status(&final_status(&run.status, last.as_ref(), config.run.cycles(config.rt.period_ns)))?;
    let written = sink.finish()?;
    let bytes = std::fs::metadata(&args.mcap).map(|m| m.len()).unwrap_or(0);
    eprintln!(
        "turret export: {} cycles, {} messages on {} channels -> {} ({:.1} MB) in {:.2} s",
        rows,
        written,
        CHANNELS.len(),
        args.mcap.display(),
        bytes as f64 / 1e6,
        t0.elapsed().as_secs_f64()
    );
    if !problems.is_empty() {
        for p in &problems {
            eprintln!("turret export: {}/{p}", args.run_dir.display());
        }
        anyhow::bail!(
            "{} problem(s) in the run's files (named above); what was sound is in {}",
            problems.len(),
            args.mcap.display()
        );
    }
    Ok(())
}

/// What the encoder thread found: trace.csv's problems, its last sound row, the number of sound rows.
type Encoded = (Vec<Problem>, Option<TraceRow>, u64);

/// Streams trace.csv into batches on `tx`; events go out in time order, each just before the first cycle at or
/// after its time, the rest after the last cycle.
fn encode_trace(
    files: &load::TraceFiles,
    decimate: u64,
    encoder: &Encoder,
    events: Vec<EventMsg>,
    tx: std::sync::mpsc::SyncSender<Batch>,
) -> std::io::Result<Encoded> {
    let mut problems = Vec::new();
    let mut pending = events.into_iter().peekable();
    let mut batch = Batch::with_rows(BATCH_ROWS);
    let mut last = None;
    let mut rows = 0u64;
    // Once the writer has failed (its error is reported), the rest is only read through.
    let mut writer_gone = false;
    load::stream_trace_files(files, decimate, &mut problems, |row| {
        while let Some(e) = pending.next_if(|e| e.t_s <= row.t_s) {
            encoder.event(&e, &mut batch);
        }
        encoder.row(&row, &mut batch);
        last = Some(row);
        rows += 1;
        if batch.len() >= 3 * BATCH_ROWS && !writer_gone {
            let full = std::mem::replace(&mut batch, Batch::with_rows(BATCH_ROWS));
            writer_gone = tx.send(full).is_err();
        }
        if writer_gone {
            batch.clear();
        }
    })?;
    for e in pending {
        encoder.event(&e, &mut batch);
    }
    if !writer_gone {
        let _ = tx.send(batch);
    }
    Ok((problems, last, rows))
}

/// Encoded messages in order: their channel index (into [`CHANNELS`]), log time and JSON text.
#[derive(Debug, Default)]
pub struct Batch {
    heads: Vec<(usize, u64, usize)>,
    data: Vec<u8>,
}

impl Batch {
    fn with_rows(rows: usize) -> Self {
        Self { heads: Vec::with_capacity(3 * rows + 8), data: Vec::with_capacity(rows * 1024) }
    }

    fn len(&self) -> usize {
        self.heads.len()
    }

    fn clear(&mut self) {
        self.heads.clear();
        self.data.clear();
    }

    /// Ends the message written to `data` since the previous one.
    fn end(&mut self, channel: usize, log_ns: u64) {
        self.heads.push((channel, log_ns, self.data.len()));
    }

    /// The messages as (channel, log time, text).
    fn iter(&self) -> impl Iterator<Item = (usize, u64, &[u8])> + '_ {
        let mut start = 0;
        self.heads.iter().map(move |&(c, t, end)| {
            let text = &self.data[start..end];
            start = end;
            (c, t, text)
        })
    }
}

/// Turns trace rows and events into the channels' JSON messages; needs only the configuration, so it runs on
/// any thread.
#[derive(Debug, Clone)]
pub struct Encoder {
    config: Config,
    period_ns: u64,
}

impl Encoder {
    pub fn new(config: &Config) -> Self {
        Self { config: config.clone(), period_ns: config.rt.period_ns.max(1) }
    }

    /// The grid instant k T nearest to model time `t_s`, ns.
    fn log_time_ns(&self, t_s: f64) -> u64 {
        turret_telemetry::channels::grid_log_time_ns(t_s, self.period_ns)
    }

    /// One cycle: a message on /loop, /timing and /plant.
    fn row(&self, r: &TraceRow, out: &mut Batch) {
        let sc = &self.config.scenario;
        let (d1, d2) = (sc.reference1.eval(r.t_s), sc.reference2.eval(r.t_s));
        let (b1, b2) = (sc.road1.eval3(r.t_s), sc.road2.eval3(r.t_s));
        let p = ProfileSample {
            theta_d_rad: [d1.theta_d_rad, d2.theta_d_rad],
            theta_d_dot_rad_s: [d1.theta_d_dot_rad_s, d2.theta_d_dot_rad_s],
            theta_bar_rad: [b1[0], b2[0]],
            theta_bar_dot_rad_s: [b1[1], b2[1]],
        };
        let log_ns = self.log_time_ns(r.t_s);
        // The per-cycle messages as JSON text written directly (serde_json's text, without its per-field calls).
        LoopMsg::from_row(r, Some(p.theta_d_rad)).write_json(&mut out.data);
        out.end(0, log_ns);
        TimingMsg::from_row(r).write_json(&mut out.data);
        out.end(1, log_ns);
        PlantMsg::from_row(r, &p).write_json(&mut out.data);
        out.end(2, log_ns);
    }

    fn event(&self, e: &EventMsg, out: &mut Batch) {
        serde_json::to_writer(&mut out.data, e).expect("an event serializes to a Vec");
        out.end(3, self.log_time_ns(e.t_s));
    }
}

/// The end-of-run status message: the processes' own counters, the trace's last cycle.
pub fn final_status(status: &BTreeMap<String, ProcessStatus>, last: Option<&TraceRow>, total: u64) -> StatusMsg {
    let c = status.get("controller");
    let counter = |name: Counter| c.map_or(0, |s| s.counter(name));
    StatusMsg {
        t_s: last.map_or(0.0, |r| r.t_s),
        cycles: c.map_or(last.map_or(0, |r| r.cycle + 1), |s| s.cycles),
        total_cycles: total,
        deadline_misses: counter(Counter::DeadlineMisses),
        safe_commands: counter(Counter::SafeCommands),
        rejected_states: counter(Counter::RejectedStates),
        alpha_hat: last.map(|r| r.alpha_hat),
        wake_p50_ns: None,
        wake_p99_ns: None,
        wake_max_ns: None,
        counters: status.iter().map(|(p, s)| (p.clone(), s.counters.clone())).collect(),
        state: if status.is_empty() {
            "no status files".into()
        } else {
            status.iter().map(|(p, s)| format!("{p}: {}", s.exit)).collect::<Vec<_>>().join(", ")
        },
    }
}

/// An MCAP file being written: the five channels with their schemas, messages appended in time order.
pub struct McapSink {
    writer: mcap::Writer<BufWriter<std::fs::File>>,
    path: PathBuf,
    /// Channel ids in the order of [`CHANNELS`].
    ids: [u16; 5],
    encoder: Encoder,
    sequence: u32,
    messages: u64,
    last_log_ns: u64,
    last_row: Option<TraceRow>,
    batch: Batch,
}

impl std::fmt::Debug for McapSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapSink").field("path", &self.path).field("messages", &self.messages).finish()
    }
}

impl McapSink {
    /// Creates `path` with the channels and the configuration as metadata `config`.
    pub fn create(path: &Path, config: &Config, source: Option<&str>) -> anyhow::Result<Self> {
        let file = std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        // zstd level 1, in the writer's thread: on these JSON messages level 1 is 1.7x faster than the default 3
        // and no larger (27 vs 29 MB for 120 k cycles); zstd's own workers only add hand-offs (1 MiB chunks are
        // one zstd job each). `turret export` encodes on another thread instead.
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            .compression_threads(0)
            .profile("")
            .library(concat!("turret-arc ", env!("CARGO_PKG_VERSION")));
        let mut writer = options
            .create(BufWriter::with_capacity(1 << 20, file))
            .with_context(|| format!("cannot start the MCAP file {}", path.display()))?;
        let mut ids = [0u16; 5];
        for (i, channel) in CHANNELS.iter().enumerate() {
            let (name, schema) = schema(channel).expect("every channel has a schema");
            let schema_id = writer.add_schema(name, "jsonschema", schema.as_bytes())?;
            ids[i] = writer.add_channel(schema_id, &format!("/{channel}"), "json", &BTreeMap::new())?;
        }
        let mut metadata = BTreeMap::new();
        metadata.insert("toml".to_string(), config.to_toml_string());
        writer.write_metadata(&mcap::records::Metadata { name: "config".into(), metadata })?;
        let mut run = BTreeMap::new();
        run.insert("source".to_string(), source.unwrap_or("run").to_string());
        run.insert("period_ns".to_string(), config.rt.period_ns.to_string());
        writer.write_metadata(&mcap::records::Metadata { name: "run".into(), metadata: run })?;
        Ok(Self {
            writer,
            path: path.to_path_buf(),
            ids,
            encoder: Encoder::new(config),
            sequence: 0,
            messages: 0,
            last_log_ns: 0,
            last_row: None,
            batch: Batch::with_rows(1),
        })
    }

    /// Writes the batch's messages in their order.
    pub fn write_batch(&mut self, batch: &Batch) -> anyhow::Result<()> {
        for (channel, log_ns, text) in batch.iter() {
            let header = mcap::records::MessageHeader {
                channel_id: self.ids[channel],
                sequence: self.sequence,
                log_time: log_ns,
                publish_time: log_ns,
            };
            self.sequence = self.sequence.wrapping_add(1);
            self.writer
                .write_to_known_channel(&header, text)
                .with_context(|| format!("cannot write to {}", self.path.display()))?;
            self.messages += 1;
            self.last_log_ns = self.last_log_ns.max(log_ns);
        }
        Ok(())
    }

    /// Writes what is in `self.batch`, then empties it.
    fn flush_own(&mut self) -> anyhow::Result<()> {
        let batch = std::mem::take(&mut self.batch);
        let done = self.write_batch(&batch);
        self.batch = batch;
        self.batch.clear();
        done
    }

    /// One cycle: a message on /loop, /timing and /plant.
    pub fn row(&mut self, r: &TraceRow) -> anyhow::Result<()> {
        self.last_row = Some(*r);
        self.encoder.row(r, &mut self.batch);
        self.flush_own()
    }

    /// The last cycle written.
    pub fn last_row(&self) -> Option<&TraceRow> {
        self.last_row.as_ref()
    }

    /// Records the last cycle of rows written through [`McapSink::write_batch`].
    fn set_last(&mut self, row: Option<&TraceRow>, log_ns: u64) {
        self.last_row = row.copied();
        self.last_log_ns = self.last_log_ns.max(log_ns);
    }

    pub fn event(&mut self, e: &EventMsg) -> anyhow::Result<()> {
        self.encoder.event(e, &mut self.batch);
        self.flush_own()
    }

    /// Logged at its own time, or after the last message when it has none.
    pub fn status(&mut self, s: &StatusMsg) -> anyhow::Result<()> {
        let log_ns = self.encoder.log_time_ns(s.t_s).max(self.last_log_ns);
        serde_json::to_writer(&mut self.batch.data, s)?;
        self.batch.end(4, log_ns);
        self.flush_own()
    }

    /// Writes the summary and index; returns the number of messages.
    pub fn finish(mut self) -> anyhow::Result<u64> {
        self.writer.finish().with_context(|| format!("cannot finish {}", self.path.display()))?;
        let mut inner = self.writer.into_inner();
        inner.flush().with_context(|| format!("cannot write {}", self.path.display()))?;
        Ok(self.messages)
    }
}

/// The fault records of both status files as events, in time order.
pub fn events_of(status: &BTreeMap<String, ProcessStatus>) -> Vec<EventMsg> {
    let mut events: Vec<EventMsg> = status
        .iter()
        .flat_map(|(p, s)| s.faults.iter().map(move |f: &FaultEvent| EventMsg::from_fault(p, f)))
        .collect();
    events.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    events
}
