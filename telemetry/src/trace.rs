//! `trace.csv`: one row per control cycle. The first ten columns are the contract of docs/design.md
//! section 5 (`t,e1,e1dot,e2,e2dot,theta_hat1,theta_hat2,u_m,u_c,alpha_hat`); then the cycle index,
//! its flags and the timing columns, empty where a source has no clock (offline sim, lock-step); last the
//! reference the law tracked (theta_d, theta_d', theta_d'' per axis: the trajectory generator's output when
//! reference shaping is on, else the configured reference), appended so the columns before keep their places.
//!
//! Floats are written with Rust's shortest round-trip formatting, so equal values give equal text and a
//! lock-step trace can be compared with the simulator's byte for byte.

use crate::{AlphaSummary, TrackingSummary};
use std::io::{self, Write};
use std::num::NonZeroU64;

/// Per-cycle flag bits (the `flags` column), defined with the other signals in `turret-signals`.
pub use turret_signals::flags;

/// The header line of trace.csv: the columns of [`TraceRow`] in order (docs/design.md section 5), units in the
/// timing columns' names.
pub const TRACE_HEADER: &str = "t,e1,e1dot,e2,e2dot,theta_hat1,theta_hat2,u_m,u_c,alpha_hat,cycle,flags,\
wake_latency_ns,compute_ns,response_ns,state_age_ns,round_trip_ns,plant_wake_ns,\
theta_d1,theta_d1dot,theta_d1ddot,theta_d2,theta_d2dot,theta_d2ddot";

/// Columns of [`TRACE_HEADER`].
const TRACE_COLUMNS: usize = 24;

/// Columns of a trace written before the reference columns existed (still read, reference 0).
const TRACE_COLUMNS_BEFORE_REFERENCE: usize = 18;

/// One control cycle. `Copy` and pointer-free so the RT thread can hand it through a fixed ring.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TraceRow {
    /// Model time of the state the command answers, s.
    pub t_s: f64,
    /// x = [e1, e1', e2, e2'].
    pub x: [f64; 4],
    /// Measured base-space angles theta_hat = theta + theta_bar (turret, barrel), rad.
    pub theta_hat_rad: [f64; 2],
    /// Applied voltages [u_m, u_c].
    pub u_v: [f64; 2],
    /// The adaptive gain alpha-hat after the cycle (dimensionless).
    pub alpha_hat: f64,
    /// Controller cycle index k.
    pub cycle: u64,
    /// Per-cycle [`flags`] bits.
    pub flags: u32,
    /// The controller's wake-up latency, ns (None without a clock, as are the timing columns below).
    pub wake_latency_ns: Option<u64>,
    /// One law update, ns.
    pub compute_ns: Option<u64>,
    /// Command publish - t_k, ns.
    pub response_ns: Option<u64>,
    /// Age of the state at use, ns.
    pub state_age_ns: Option<u64>,
    /// State sampled -> its command received, as the plant saw it, ns.
    pub round_trip_ns: Option<u64>,
    /// The plant's wake-up latency of the tick that sampled the state, ns.
    pub plant_wake_ns: Option<u64>,
    /// The reference the law tracked, theta_d of [turret, barrel], rad.
    pub theta_d_rad: [f64; 2],
    /// Its rate theta_d', rad/s.
    pub theta_d_dot_rad_s: [f64; 2],
    /// Its acceleration theta_d'', rad/s^2.
    pub theta_d_ddot_rad_s2: [f64; 2],
}

impl TraceRow {
    /// Writes the row as one CSV line (no allocation beyond the writer's own buffer).
    pub fn write_csv<W: Write>(&self, w: &mut W) -> io::Result<()> {
        let [e1, e1dot, e2, e2dot] = self.x;
        write!(
            w,
            "{},{},{},{},{},{},{},{},{},{},{},{}",
            self.t_s,
            e1,
            e1dot,
            e2,
            e2dot,
            self.theta_hat_rad[0],
            self.theta_hat_rad[1],
            self.u_v[0],
            self.u_v[1],
            self.alpha_hat,
            self.cycle,
            self.flags
        )?;
        for v in [
            self.wake_latency_ns,
            self.compute_ns,
            self.response_ns,
            self.state_age_ns,
            self.round_trip_ns,
            self.plant_wake_ns,
        ] {
            match v {
                Some(ns) => write!(w, ",{ns}")?,
                None => w.write_all(b",")?,
            }
        }
        for i in 0..2 {
            write!(w, ",{},{},{}", self.theta_d_rad[i], self.theta_d_dot_rad_s[i], self.theta_d_ddot_rad_s2[i])?;
        }
        w.write_all(b"\n")
    }

    /// Parses one line written by [`TraceRow::write_csv`]; the error names the column.
    pub fn parse_csv(line: &str) -> Result<TraceRow, String> {
        // No allocation unless the line is bad: an export parses millions of these.
        const N: usize = TRACE_COLUMNS;
        let mut cols = [""; N];
        let mut n = 0;
        for c in line.trim_end().split(',') {
            if n < N {
                cols[n] = c;
            }
            n += 1;
        }
        if n != N && n != TRACE_COLUMNS_BEFORE_REFERENCE {
            return Err(format!("expected {N} columns, found {n}"));
        }
        let name = |i: usize| TRACE_HEADER.split(',').nth(i).unwrap_or("?");
        let f = |i: usize| -> Result<f64, String> {
            cols[i].parse::<f64>().map_err(|_| format!("column `{}`: not a number: {:?}", name(i), cols[i]))
        };
        let u = |i: usize| -> Result<u64, String> {
            cols[i].parse::<u64>().map_err(|_| format!("column `{}`: not an integer: {:?}", name(i), cols[i]))
        };
        let o =
            |i: usize| -> Result<Option<u64>, String> { if cols[i].is_empty() { Ok(None) } else { u(i).map(Some) } };
        Ok(TraceRow {
            t_s: f(0)?,
            x: [f(1)?, f(2)?, f(3)?, f(4)?],
            theta_hat_rad: [f(5)?, f(6)?],
            u_v: [f(7)?, f(8)?],
            alpha_hat: f(9)?,
            cycle: u(10)?,
            flags: u32::try_from(u(11)?).map_err(|_| "column `flags`: out of range".to_string())?,
            wake_latency_ns: o(12)?,
            compute_ns: o(13)?,
            response_ns: o(14)?,
            state_age_ns: o(15)?,
            round_trip_ns: o(16)?,
            plant_wake_ns: o(17)?,
            theta_d_rad: if n == N { [f(18)?, f(21)?] } else { [0.0; 2] },
            theta_d_dot_rad_s: if n == N { [f(19)?, f(22)?] } else { [0.0; 2] },
            theta_d_ddot_rad_s2: if n == N { [f(20)?, f(23)?] } else { [0.0; 2] },
        })
    }
}

/// Which rows reach `trace.csv`: every `n`-th cycle (`cycle % n == 0`) and every row carrying an event
/// flag ([`flags::EVENTS`]), so a decimated trace still shows every miss, stale input and safe command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decimation {
    every: NonZeroU64,
}

impl Decimation {
    /// Every row.
    pub const ALL: Decimation = Decimation { every: NonZeroU64::MIN };

    /// Every `n`-th row (plus flagged ones); None for 0.
    pub fn every(n: u64) -> Option<Decimation> {
        NonZeroU64::new(n).map(|every| Decimation { every })
    }

    /// Every how many cycles a row is kept.
    pub fn n(&self) -> u64 {
        self.every.get()
    }

    /// Whether `row` is kept: its cycle is a multiple of n, or it carries an event flag.
    pub fn keeps(&self, row: &TraceRow) -> bool {
        row.cycle.is_multiple_of(self.every.get()) || row.flags & flags::EVENTS != 0
    }
}

impl Default for Decimation {
    fn default() -> Self {
        Decimation::ALL
    }
}

/// How the trace goes to disk: which rows ([`Decimation`]), and whether it is cut into segments (a size or a
/// model-time bound per segment) with only the newest K kept, so that a long deployment is bounded on disk
/// (`run.trace_decimate`, `run.trace_rotate_kib`, `run.trace_rotate_s`, `run.trace_keep_segments`). The
/// default is one `trace.csv` of every row.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TraceOptions {
    /// Which rows are written (every N-th, every flagged one).
    pub decimation: Decimation,
    /// A new segment starts before one would grow past this many bytes (header included); 0: no size bound.
    pub rotate_bytes: u64,
    /// A new segment starts with the first row of each such span of model time (`t_s`), s; 0: no time bound.
    pub rotate_s: f64,
    /// Only the newest this many segments are kept, older ones deleted as new ones start; 0: all kept.
    pub keep_segments: u64,
}

impl TraceOptions {
    /// Whether the trace is written as segments (`trace-000000.csv`, ...) instead of one `trace.csv`.
    pub fn rotates(&self) -> bool {
        self.rotate_bytes > 0 || self.rotate_s > 0.0
    }
}

/// Where the segments go and when the next one starts.
#[derive(Debug)]
struct Rotation<W> {
    /// The trace's `trace.csv` path: segments are named after it.
    trace_path: std::path::PathBuf,
    opts: TraceOptions,
    open: fn(&std::path::Path) -> io::Result<W>,
    index: u64,
    rows_in_segment: u64,
    /// The `rotate_s` span of the current segment's rows.
    span: Option<i64>,
}

impl<W> Rotation<W> {
    fn span_of(&self, row: &TraceRow) -> Option<i64> {
        // Model time, not the cycle index: a sampled run faster than 1 kHz and the continuous simulator number
        // their rows differently, their t_s is the same clock. Saturating cast: a NaN time stays in its span.
        (self.opts.rotate_s > 0.0).then(|| (row.t_s / self.opts.rotate_s).floor() as i64)
    }

    /// Whether `row` (`line_len` bytes) starts a new segment. A segment always holds at least one row.
    fn due(&self, row: &TraceRow, segment_bytes: u64, line_len: u64) -> bool {
        let too_big = self.opts.rotate_bytes > 0 && segment_bytes + line_len > self.opts.rotate_bytes;
        let new_span = self.span.is_some() && self.span_of(row) != self.span;
        self.rows_in_segment > 0 && (too_big || new_span)
    }
}

/// Counts the bytes its writer accepted, i.e. what reached the file.
#[derive(Debug)]
struct Counting<W> {
    inner: W,
    bytes: u64,
}

impl<W: Write> Write for Counting<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.bytes += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

/// Buffered `trace.csv` writer (header first), optionally decimated. It knows which rows reached the file
/// ([`rows_on_file`](Self::rows_on_file)), so after a write failure the rows lost with its buffer can be counted.
#[derive(Debug)]
pub struct TraceWriter<W: Write> {
    out: io::BufWriter<Counting<W>>,
    decimation: Decimation,
    rows_seen: u64,
    rows_written: u64,
    /// Bytes handed to `out` so far (the header included).
    bytes_written: u64,
    /// End offsets of the rows still (partly) in the buffer, oldest first: at most a buffer's worth.
    pending_ends: std::collections::VecDeque<u64>,
    line: Vec<u8>,
    rotation: Option<Rotation<W>>,
}

impl TraceWriter<std::fs::File> {
    /// The trace of a run at `trace_path` (`<run dir>/trace.csv`) as `opts` asks: that one file, or its
    /// segments beside it (`trace-000000.csv`, ..., see [`crate::segments`]). An earlier trace there, in
    /// either layout, is removed first, so the files found afterwards are this run's only.
    pub fn create(trace_path: &std::path::Path, opts: TraceOptions) -> io::Result<Self> {
        crate::segments::remove_trace(trace_path)?;
        let open = |p: &std::path::Path| {
            std::fs::File::create(p)
                .map_err(|e| io::Error::new(e.kind(), format!("cannot create {}: {e}", p.display())))
        };
        if !opts.rotates() {
            return Self::with_decimation(open(trace_path)?, opts.decimation);
        }
        let first = crate::segments::segment_path(trace_path, 0);
        let mut w = Self::with_decimation(open(&first)?, opts.decimation)?;
        w.rotation = Some(Rotation {
            trace_path: trace_path.to_path_buf(),
            opts,
            open,
            index: 0,
            rows_in_segment: 0,
            span: None,
        });
        Ok(w)
    }
}

impl<W: Write> TraceWriter<W> {
    /// A writer that keeps every row.
    pub fn new(inner: W) -> io::Result<Self> {
        Self::with_decimation(inner, Decimation::ALL)
    }

    /// A writer that keeps the rows `decimation` keeps.
    pub fn with_decimation(inner: W, decimation: Decimation) -> io::Result<Self> {
        let mut out = io::BufWriter::with_capacity(1 << 16, Counting { inner, bytes: 0 });
        writeln!(out, "{TRACE_HEADER}")?;
        Ok(Self {
            out,
            decimation,
            rows_seen: 0,
            rows_written: 0,
            bytes_written: TRACE_HEADER.len() as u64 + 1,
            pending_ends: std::collections::VecDeque::new(),
            line: Vec::with_capacity(512),
            rotation: None,
        })
    }

    /// Writes the row if the decimation keeps it; returns whether it did. With rotation, the row may first
    /// close the current segment (written out whole) and start the next one; an error there leaves the rows
    /// on file counted as before ([`rows_on_file`](Self::rows_on_file)), this row not written.
    pub fn write(&mut self, row: &TraceRow) -> io::Result<bool> {
        self.rows_seen += 1;
        if !self.decimation.keeps(row) {
            return Ok(false);
        }
        self.line.clear();
        row.write_csv(&mut self.line)?;
        if self.rotation.as_ref().is_some_and(|r| r.due(row, self.bytes_written, self.line.len() as u64)) {
            self.rotate()?;
        }
        if let Some(r) = self.rotation.as_mut() {
            r.rows_in_segment += 1;
            r.span = r.span_of(row);
        }
        self.out.write_all(&self.line)?;
        self.rows_written += 1;
        self.bytes_written += self.line.len() as u64;
        self.pending_ends.push_back(self.bytes_written);
        let on_file = self.out.get_ref().bytes;
        while self.pending_ends.front().is_some_and(|&end| end <= on_file) {
            self.pending_ends.pop_front();
        }
        Ok(true)
    }

    /// Writes out the buffered rows.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Starts the next segment now (a rotated trace only; else nothing), so the next row is its first: the
    /// controller cuts the trace where its input record's own bound is due, to keep both cut alike.
    pub fn start_segment(&mut self) -> io::Result<()> {
        if self.rotation.is_some() { self.rotate() } else { Ok(()) }
    }

    /// Closes the current segment (flushed whole) and starts the next, deleting the one that falls out of
    /// the `keep_segments` newest.
    fn rotate(&mut self) -> io::Result<()> {
        self.out.flush()?;
        let Some(r) = self.rotation.as_mut() else { return Ok(()) };
        // Everything accepted is on file now: the new segment's byte count starts afresh.
        self.pending_ends.clear();
        let next = r.index + 1;
        let inner = (r.open)(&crate::segments::segment_path(&r.trace_path, next))?;
        let mut out = io::BufWriter::with_capacity(1 << 16, Counting { inner, bytes: 0 });
        writeln!(out, "{TRACE_HEADER}")?;
        // The old segment was flushed above: dropping its writer only closes the file.
        drop(std::mem::replace(&mut self.out, out));
        self.bytes_written = TRACE_HEADER.len() as u64 + 1;
        let previous = std::mem::replace(&mut r.index, next);
        r.rows_in_segment = 0;
        crate::segments::delete_beyond_keep(&r.trace_path, previous, next, r.opts.keep_segments)
    }

    /// Segments started so far (1 without rotation: the one file).
    pub fn segments(&self) -> u64 {
        self.rotation.as_ref().map_or(1, |r| r.index + 1)
    }

    /// Drops the writer without writing out its buffer (after a write failure, so the file ends where it
    /// failed and a full disk is not hit again).
    pub fn abandon(self) {
        let _ = self.out.into_parts();
    }

    /// The decimation the writer applies.
    pub fn decimation(&self) -> Decimation {
        self.decimation
    }

    /// Rows offered to [`TraceWriter::write`].
    pub fn rows_seen(&self) -> u64 {
        self.rows_seen
    }

    /// Rows accepted (without the header); some may still be in the buffer.
    pub fn rows_written(&self) -> u64 {
        self.rows_written
    }

    /// Rows whole in the file now (the rest of [`rows_written`](Self::rows_written) is in the buffer).
    pub fn rows_on_file(&self) -> u64 {
        let on_file = self.out.get_ref().bytes;
        self.rows_written - self.pending_ends.iter().filter(|&&end| end > on_file).count() as u64
    }
}

#[cfg(test)]
mod writer_tests {
    use super::*;

    /// Accepts `room` bytes, then fails as a full disk does.
    struct SmallDisk {
        data: Vec<u8>,
        room: usize,
    }

    impl Write for SmallDisk {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            let n = buf.len().min(self.room - self.data.len());
            if n == 0 {
                return Err(io::Error::from_raw_os_error(28));
            }
            self.data.extend_from_slice(&buf[..n]);
            Ok(n)
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn after_a_write_failure_it_knows_the_rows_whole_on_file() {
        let mut w = TraceWriter::new(SmallDisk { data: Vec::new(), room: 200_000 }).unwrap();
        let mut row = TraceRow::default();
        let mut failed = false;
        for k in 0..10_000u64 {
            row.cycle = k;
            if w.write(&row).is_err() {
                failed = true;
                break;
            }
        }
        assert!(failed, "the small disk never filled");
        let on_file = w.rows_on_file();
        let (counting, _) = w.out.into_parts();
        let text = String::from_utf8(counting.inner.data).unwrap();
        let whole = text.matches('\n').count() as u64 - 1;
        assert_eq!(on_file, whole, "rows_on_file disagrees with the file");
        assert!(on_file > 0 && on_file < 10_000);
    }

    fn temp_dir(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("turret-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn row(k: u64) -> TraceRow {
        TraceRow {
            t_s: k as f64 * 1e-3,
            cycle: k,
            alpha_hat: k as f64 * 0.5,
            x: [1.0 / (k + 1) as f64; 4],
            ..Default::default()
        }
    }

    /// The rows of each file, in the order given; asserts each starts with the header and ends with a whole row.
    fn rows_of(files: &[std::path::PathBuf]) -> Vec<Vec<TraceRow>> {
        files
            .iter()
            .map(|f| {
                let text = std::fs::read_to_string(f).unwrap();
                assert!(text.starts_with(&format!("{TRACE_HEADER}\n")), "{}: no header", f.display());
                assert!(text.ends_with('\n'), "{}: ends inside a row", f.display());
                text.lines().skip(1).map(|l| TraceRow::parse_csv(l).unwrap()).collect()
            })
            .collect()
    }

    #[test]
    fn rotation_by_size_cuts_whole_rows_under_the_bound_and_loses_none() {
        let dir = temp_dir("rotate-size");
        let path = dir.join("trace.csv");
        let opts = TraceOptions { rotate_bytes: 4096, ..Default::default() };
        let mut w = TraceWriter::create(&path, opts).unwrap();
        for k in 0..1000 {
            w.write(&row(k)).unwrap();
        }
        w.flush().unwrap();
        assert!(!path.exists(), "a rotated trace writes segments only");
        let files = crate::segments::trace_files(&path).unwrap().unwrap();
        assert_eq!(files.indices.len() as u64, w.segments());
        assert!(files.files.len() > 10, "{} segments", files.files.len());
        for f in &files.files {
            assert!(std::fs::metadata(f).unwrap().len() <= 4096, "{} over the bound", f.display());
        }
        let all: Vec<TraceRow> = rows_of(&files.files).concat();
        assert_eq!(all, (0..1000).map(row).collect::<Vec<_>>());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn rotation_by_model_time_starts_a_segment_per_span() {
        let dir = temp_dir("rotate-time");
        let path = dir.join("trace.csv");
        let mut w = TraceWriter::create(&path, TraceOptions { rotate_s: 0.25, ..Default::default() }).unwrap();
        // 1 s at 1 ms, starting at t = 0.1 s.
        for k in 100..1100 {
            w.write(&row(k)).unwrap();
        }
        w.flush().unwrap();
        let files = crate::segments::trace_files(&path).unwrap().unwrap();
        let segs = rows_of(&files.files);
        // [0.1, 0.25), [0.25, 0.5), ..., [1.0, 1.1).
        assert_eq!(segs.iter().map(Vec::len).collect::<Vec<_>>(), [150, 250, 250, 250, 100]);
        for seg in &segs {
            let span = (seg[0].t_s / 0.25).floor();
            assert!(seg.iter().all(|r| (r.t_s / 0.25).floor() == span));
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn keep_last_k_deletes_the_oldest_and_decimation_keeps_every_flagged_row() {
        let dir = temp_dir("rotate-keep");
        let path = dir.join("trace.csv");
        // An earlier run's files there are replaced, whatever their layout.
        std::fs::write(&path, "old").unwrap();
        std::fs::write(crate::segments::segment_path(&path, 7), "old").unwrap();
        let opts = TraceOptions {
            decimation: Decimation::every(10).unwrap(),
            rotate_bytes: 2048,
            keep_segments: 3,
            ..Default::default()
        };
        let mut w = TraceWriter::create(&path, opts).unwrap();
        let flagged = |k: u64| k % 37 == 5;
        for k in 0..5000 {
            let flags = if flagged(k) { flags::DEADLINE_MISS } else { 0 };
            w.write(&TraceRow { flags, ..row(k) }).unwrap();
        }
        w.flush().unwrap();
        assert!(!path.exists());
        let files = crate::segments::trace_files(&path).unwrap().unwrap();
        let last = w.segments() - 1;
        assert!(last > 5, "only {} segments", last + 1);
        assert_eq!(files.indices, [Some(last - 2), Some(last - 1), Some(last)]);
        assert_eq!(files.dropped_before(), last - 2);
        let kept: Vec<TraceRow> = rows_of(&files.files).concat();
        let from = kept[0].cycle;
        let want: Vec<u64> = (from..5000).filter(|&k| k % 10 == 0 || flagged(k)).collect();
        assert_eq!(kept.iter().map(|r| r.cycle).collect::<Vec<_>>(), want);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn without_rotation_it_is_one_trace_csv_as_before() {
        let dir = temp_dir("rotate-none");
        let path = dir.join("trace.csv");
        std::fs::write(crate::segments::segment_path(&path, 0), "stale").unwrap();
        let mut w = TraceWriter::create(&path, TraceOptions::default()).unwrap();
        let mut plain = TraceWriter::new(Vec::new()).unwrap();
        for k in 0..3000 {
            w.write(&row(k)).unwrap();
            plain.write(&row(k)).unwrap();
        }
        w.flush().unwrap();
        assert_eq!(crate::segments::segments(&path).unwrap(), vec![], "stale segments left");
        let plain = plain.out.into_inner().unwrap().inner;
        assert_eq!(std::fs::read(&path).unwrap(), plain);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

/// Bytes of one `trace.csv` row, for estimates before a run. Measured on this project's traces: 1 kHz ARC
/// rows of a real run average 222 bytes (3.6 M rows, 0.8 GB), simulator rows (empty timing columns) 192
/// (`turret sim --duration 5`); the estimate rounds up by ~10 %.
pub const fn estimated_row_bytes(timed: bool) -> u64 {
    // The six reference columns: ~12 bytes for a set-point (`,5,0,0`), ~120 for a generated reference.
    if timed { 305 } else { 270 }
}

/// Follows a growing `trace.csv` (the writer thread flushes it in blocks, not lines): each [`TraceTail::poll`]
/// returns the rows completed since the last call. Readers of a live run (`turret run`'s status line, the
/// bridge) use it, so watching a run costs the RT loop nothing. A rotated trace is followed segment by
/// segment: the writer finishes one (whole rows) before it starts the next, so once the next exists the
/// current one is read to its end and left. A segment deleted (`run.trace_keep_segments`) before it was read
/// is skipped.
#[derive(Debug)]
pub struct TraceTail {
    /// The trace's `trace.csv` path.
    path: std::path::PathBuf,
    /// The segment followed (None: `trace.csv` itself, or not decided until a file appears).
    segment: Option<u64>,
    /// Whether `trace.csv` or a segment has been found (the layout is then fixed).
    found: bool,
    offset: u64,
    /// Bytes after the last complete line.
    partial: Vec<u8>,
    header_seen: bool,
    bad_rows: u64,
}

impl TraceTail {
    /// Reads from the start of the trace (its first segment left, when rotated).
    pub fn new(path: impl Into<std::path::PathBuf>) -> Self {
        Self {
            path: path.into(),
            segment: None,
            found: false,
            offset: 0,
            partial: Vec::new(),
            header_seen: false,
            bad_rows: 0,
        }
    }

    /// Skips the complete lines the trace holds now: only rows completed later are returned.
    pub fn from_end(path: impl Into<std::path::PathBuf>) -> io::Result<Self> {
        use std::io::{Read as _, Seek as _, SeekFrom};
        let mut tail = Self::new(path);
        let file = if tail.path.is_file() {
            tail.path.clone()
        } else {
            match crate::segments::segments(&tail.path)?.pop() {
                Some((i, p)) => {
                    tail.segment = Some(i);
                    p
                }
                None => return Ok(tail),
            }
        };
        let mut f = match std::fs::File::open(&file) {
            Ok(f) => f,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Self::new(tail.path)),
            Err(e) => return Err(e),
        };
        tail.found = true;
        let len = f.metadata()?.len();
        // The last line end lies within the last block the writer flushed (64 KiB; rows are ~200 bytes).
        let from = len.saturating_sub(1 << 17);
        f.seek(SeekFrom::Start(from))?;
        let mut block = Vec::new();
        f.read_to_end(&mut block)?;
        if let Some(i) = block.iter().rposition(|&b| b == b'\n') {
            tail.offset = from + i as u64 + 1;
            tail.header_seen = true;
        }
        Ok(tail)
    }

    /// Lines that did not parse as trace rows so far.
    pub fn bad_rows(&self) -> u64 {
        self.bad_rows
    }

    /// The file followed now; None while there is none.
    fn current(&mut self) -> io::Result<Option<std::path::PathBuf>> {
        if !self.found {
            if self.path.is_file() {
                self.found = true;
            } else if let Some((i, _)) = crate::segments::segments(&self.path)?.first() {
                (self.found, self.segment) = (true, Some(*i));
            } else {
                return Ok(None);
            }
        }
        Ok(Some(match self.segment {
            Some(i) => crate::segments::segment_path(&self.path, i),
            None => self.path.clone(),
        }))
    }

    /// Appends the rows completed since the last call to `out`; Ok(0) when nothing new (or no file yet).
    pub fn poll(&mut self, out: &mut Vec<TraceRow>) -> io::Result<usize> {
        let before = out.len();
        while let Some(file) = self.current()? {
            self.read(&file, out)?;
            let Some(cur) = self.segment else { break };
            let Some((next, _)) = crate::segments::segments(&self.path)?.into_iter().find(|(i, _)| *i > cur) else {
                break;
            };
            // The next segment exists, so this one was complete when it was started: read what is left of it.
            self.read(&file, out)?;
            if self.partial.iter().any(|b| !b.is_ascii_whitespace()) {
                self.bad_rows += 1;
            }
            (self.segment, self.offset, self.header_seen) = (Some(next), 0, false);
            self.partial.clear();
        }
        Ok(out.len() - before)
    }

    /// Reads `file` on from the offset, parsing its complete lines; a missing file (a deleted segment) reads as
    /// empty.
    fn read(&mut self, file: &std::path::Path, out: &mut Vec<TraceRow>) -> io::Result<()> {
        use std::io::{Read as _, Seek as _, SeekFrom};
        let mut f = match std::fs::File::open(file) {
            Ok(f) => f,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
            Err(e) => return Err(e),
        };
        f.seek(SeekFrom::Start(self.offset))?;
        let start = self.partial.len();
        let n = f.read_to_end(&mut self.partial)?;
        self.offset += n as u64;
        let Some(last_nl) = self.partial[start..].iter().rposition(|&b| b == b'\n').map(|i| i + start) else {
            return Ok(());
        };
        for line in self.partial[..last_nl].split(|&b| b == b'\n') {
            let Ok(line) = std::str::from_utf8(line) else {
                self.bad_rows += 1;
                continue;
            };
            if line.starts_with('#') || line.trim().is_empty() {
                continue;
            }
            if !self.header_seen {
                self.header_seen = true;
                if line.starts_with("t,") {
                    continue;
                }
            }
            match TraceRow::parse_csv(line) {
                Ok(row) => out.push(row),
                Err(_) => self.bad_rows += 1,
            }
        }
        self.partial.drain(..=last_nl);
        Ok(())
    }
}

/// From when on a run stayed inside a band to its end, given the last sample's time outside it and the last
/// sample's: the last excursion's time, 0 if never outside, `None` if it ended outside (or had no rows).
pub fn in_band_since(last_outside_s: Option<f64>, last_t_s: Option<f64>) -> Option<f64> {
    match (last_outside_s, last_t_s) {
        (None, Some(_)) => Some(0.0),
        (Some(t_out), Some(t_end)) if t_out < t_end => Some(t_out),
        _ => None,
    }
}

/// alpha-hat range and tracking figures, accumulated row by row (S_e_i = integral of |e_i| dt).
#[derive(Debug, Clone)]
pub struct TraceStats {
    rows: u64,
    alpha_min: f64,
    alpha_max: f64,
    alpha_final: f64,
    /// Rows flagged ALPHA_CLAMPED, and the time of the first.
    alpha_clamped: u64,
    first_clamped_s: Option<f64>,
    e_initial: [f64; 2],
    e_final: [f64; 2],
    s_e: [f64; 2],
    last_t: Option<f64>,
    /// Last time |e_i| was outside its settling band.
    last_outside: [Option<f64>; 2],
}

impl Default for TraceStats {
    fn default() -> Self {
        Self {
            rows: 0,
            alpha_min: f64::INFINITY,
            alpha_max: f64::NEG_INFINITY,
            alpha_final: f64::NAN,
            alpha_clamped: 0,
            first_clamped_s: None,
            e_initial: [0.0; 2],
            e_final: [f64::NAN; 2],
            s_e: [0.0; 2],
            last_t: None,
            last_outside: [None; 2],
        }
    }
}

impl TraceStats {
    /// Settling band of axis i: 2 % of the initial error, at least 1 mrad.
    pub fn settling_band_rad(&self, axis: usize) -> f64 {
        (0.02 * self.e_initial[axis].abs()).max(1e-3)
    }

    /// Accounts one row.
    pub fn push(&mut self, row: &TraceRow) {
        let e = [row.x[0], row.x[2]];
        if self.rows == 0 {
            self.e_initial = e;
        }
        if let Some(prev_t) = self.last_t {
            // Rectangle rule on the 1 ms grid: the error held over [t_{k-1}, t_k).
            let dt = row.t_s - prev_t;
            for (i, s) in self.s_e.iter_mut().enumerate() {
                *s += self.e_final[i].abs() * dt;
            }
        }
        for (i, &ei) in e.iter().enumerate() {
            if ei.abs() > self.settling_band_rad(i) || !ei.is_finite() {
                self.last_outside[i] = Some(row.t_s);
            }
        }
        self.alpha_min = self.alpha_min.min(row.alpha_hat);
        self.alpha_max = self.alpha_max.max(row.alpha_hat);
        self.alpha_final = row.alpha_hat;
        if row.flags & crate::flags::ALPHA_CLAMPED != 0 {
            self.alpha_clamped += 1;
            self.first_clamped_s.get_or_insert(row.t_s);
        }
        self.e_final = e;
        self.last_t = Some(row.t_s);
        self.rows += 1;
    }

    /// Rows accounted.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// alpha-hat's range and final value, and whether it stayed within `bound`.
    pub fn alpha(&self, bound: f64) -> AlphaSummary {
        AlphaSummary {
            min: self.alpha_min,
            max: self.alpha_max,
            final_value: self.alpha_final,
            bound,
            within_bound: self.alpha_max <= bound && self.alpha_min >= 0.0,
            clamped_cycles: self.alpha_clamped,
            first_clamped_s: self.first_clamped_s,
        }
    }

    /// The last row's time, s (`None` before the first).
    pub fn last_t_s(&self) -> Option<f64> {
        self.last_t
    }

    /// The tracking figures of the rows so far.
    pub fn tracking(&self) -> TrackingSummary {
        let settling = |i: usize| in_band_since(self.last_outside[i], self.last_t);
        TrackingSummary {
            e1_final: self.e_final[0],
            e2_final: self.e_final[1],
            s_e1: self.s_e[0],
            s_e2: self.s_e[1],
            settling_e1_s: settling(0),
            settling_e2_s: settling(1),
            settling_band_rad: [self.settling_band_rad(0), self.settling_band_rad(1)],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_round_trip_is_exact() {
        let row = TraceRow {
            t_s: 0.001,
            x: [5.0, -0.1, 1.0 / 3.0, 1e-300],
            theta_hat_rad: [10.0, 9.999],
            u_v: [-1234.5678, 0.0],
            alpha_hat: 115.4,
            cycle: 1,
            flags: flags::GAIN_CAPPED | flags::STALE_INPUT,
            wake_latency_ns: Some(21_000),
            compute_ns: None,
            response_ns: Some(510_000),
            state_age_ns: Some(500_100),
            round_trip_ns: None,
            plant_wake_ns: Some(18_000),
            theta_d_rad: [9.5, -0.25],
            theta_d_dot_rad_s: [-0.5, 1e-9],
            theta_d_ddot_rad_s2: [-2.0, 0.0],
        };
        let mut buf = Vec::new();
        row.write_csv(&mut buf).unwrap();
        let line = String::from_utf8(buf).unwrap();
        assert_eq!(TraceRow::parse_csv(&line).unwrap(), row);
        assert_eq!(line.split(',').count(), TRACE_HEADER.split(',').count());
    }

    #[test]
    fn parse_names_the_bad_column() {
        let e = TraceRow::parse_csv("0,1,2,3,4,5,6,7,8,x,0,0,,,,,,").unwrap_err();
        assert!(e.contains("alpha_hat"), "{e}");
        assert_eq!(TRACE_COLUMNS, TRACE_HEADER.split(',').count());
        // 18 columns (a trace from before the reference columns) and 24 are read; any other count is refused.
        for bad in ["0,1,2", "0,1,2,3,4,5,6,7,8,9,0,0,,,,,,,", "0,1,2,3,4,5,6,7,8,9,0,0,,,,,,,1,2,3,4,5,6,7"] {
            let e = TraceRow::parse_csv(bad).unwrap_err();
            assert!(e.contains("expected 24 columns"), "{bad}: {e}");
        }
        let e = TraceRow::parse_csv("0,1,2,3,4,5,6,7,8,9,0,0,,,,,,-5").unwrap_err();
        assert!(e.contains("plant_wake_ns"), "{e}");
    }

    #[test]
    fn decimation_keeps_every_nth_and_every_flagged_row() {
        let mut w = TraceWriter::with_decimation(Vec::new(), Decimation::every(10).unwrap()).unwrap();
        for cycle in 0..100u64 {
            let flags = match cycle {
                13 => flags::DEADLINE_MISS,
                27 => flags::SAFE_COMMAND | flags::GAIN_CAPPED,
                // Regimes, not events: dropped like any other row off the grid.
                41 => flags::GAIN_CAPPED | flags::SATURATED,
                _ => 0,
            };
            w.write(&TraceRow { cycle, flags, ..Default::default() }).unwrap();
        }
        assert_eq!((w.rows_seen(), w.rows_written()), (100, 12));
        w.flush().unwrap();
        let text = String::from_utf8(w.out.into_inner().unwrap().inner).unwrap();
        let cycles: Vec<u64> = text.lines().skip(1).map(|l| TraceRow::parse_csv(l).unwrap().cycle).collect();
        assert_eq!(cycles, [0, 10, 13, 20, 27, 30, 40, 50, 60, 70, 80, 90]);
        assert_eq!(Decimation::every(0), None);
        assert!((0..5).all(|c| Decimation::ALL.keeps(&TraceRow { cycle: c, ..Default::default() })));
    }

    #[test]
    fn stats_integrate_and_settle() {
        let mut s = TraceStats::default();
        for k in 0..=1000u64 {
            let t = k as f64 * 1e-3;
            let e = if t < 0.5 { 5.0 } else { 0.0 };
            s.push(&TraceRow { t_s: t, x: [e, 0.0, -e, 0.0], alpha_hat: t, ..Default::default() });
        }
        let tr = s.tracking();
        assert!((tr.s_e1 - 2.5).abs() < 1e-9, "{}", tr.s_e1);
        assert!((tr.s_e2 - 2.5).abs() < 1e-9);
        assert_eq!(tr.settling_e1_s, Some(0.499));
        let a = s.alpha(10.0);
        assert_eq!((a.min, a.max, a.final_value), (0.0, 1.0, 1.0));
        assert!(a.within_bound);
    }

    #[test]
    fn tail_returns_each_completed_row_once() {
        let dir = std::env::temp_dir().join(format!("turret-tail-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("trace.csv");
        let row = |k: u64| TraceRow { t_s: k as f64 * 1e-3, cycle: k, alpha_hat: k as f64, ..Default::default() };
        let line = |k: u64| {
            let mut b = Vec::new();
            row(k).write_csv(&mut b).unwrap();
            b
        };
        let mut tail = TraceTail::new(&path);
        let mut got = Vec::new();
        assert_eq!(tail.poll(&mut got).unwrap(), 0, "no file yet");
        let mut text = format!("{TRACE_HEADER}\n").into_bytes();
        text.extend(line(0));
        let l1 = line(1);
        text.extend(&l1[..5]);
        std::fs::write(&path, &text).unwrap();
        assert_eq!(tail.poll(&mut got).unwrap(), 1);
        // A late joiner starts after the last complete line.
        let mut late = TraceTail::from_end(&path).unwrap();
        text.extend(&l1[5..]);
        text.extend(line(2));
        std::fs::write(&path, &text).unwrap();
        assert_eq!(tail.poll(&mut got).unwrap(), 2);
        assert_eq!(got, vec![row(0), row(1), row(2)]);
        let mut late_rows = Vec::new();
        late.poll(&mut late_rows).unwrap();
        assert_eq!(late_rows, vec![row(1), row(2)]);
        std::fs::write(&path, [text.clone(), b"garbage\n".to_vec()].concat()).unwrap();
        assert_eq!(tail.poll(&mut got).unwrap(), 0);
        assert_eq!(tail.bad_rows(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn tail_follows_segments_as_they_are_written_and_deleted() {
        let dir = std::env::temp_dir().join(format!("turret-tail-seg-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("trace.csv");
        let row = |k: u64| TraceRow { t_s: k as f64 * 1e-3, cycle: k, ..Default::default() };
        let opts = TraceOptions { rotate_bytes: 1024, keep_segments: 2, ..Default::default() };
        let mut w = TraceWriter::create(&path, opts).unwrap();
        let mut tail = TraceTail::new(&path);
        let mut got = Vec::new();
        for k in 0..200 {
            w.write(&row(k)).unwrap();
            if k % 3 == 0 {
                w.flush().unwrap();
                tail.poll(&mut got).unwrap();
            }
        }
        w.flush().unwrap();
        tail.poll(&mut got).unwrap();
        assert!(w.segments() > 5);
        assert!(got == (0..200).map(row).collect::<Vec<_>>(), "polled often enough, every row once: {}", got.len());
        assert_eq!(tail.bad_rows(), 0);
        // A late joiner from the end of the newest segment gets only what comes after.
        let mut late = TraceTail::from_end(&path).unwrap();
        for k in 200..205 {
            w.write(&row(k)).unwrap();
        }
        w.flush().unwrap();
        let mut a = Vec::new();
        late.poll(&mut a).unwrap();
        let cycles = |v: &[TraceRow]| v.iter().map(|r| r.cycle).collect::<Vec<_>>();
        assert_eq!(cycles(&a), (200..205).collect::<Vec<_>>());
        // One that lags behind the deletions sees the rows of the segments left.
        let mut lagging = TraceTail::new(&path);
        for k in 205..400 {
            w.write(&row(k)).unwrap();
        }
        w.flush().unwrap();
        let mut b = Vec::new();
        lagging.poll(&mut b).unwrap();
        let first_left = crate::segments::trace_files(&path).unwrap().unwrap().files[0].clone();
        let first_cycle =
            TraceRow::parse_csv(std::fs::read_to_string(first_left).unwrap().lines().nth(1).unwrap()).unwrap().cycle;
        assert!(first_cycle > 205, "nothing deleted: {first_cycle}");
        assert_eq!(cycles(&b), (first_cycle..400).collect::<Vec<_>>());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
