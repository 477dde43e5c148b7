//! Reading a run directory: config.toml, trace.csv, the `*.hlog` interval logs and the two status files.
//!
//! Every reader is tolerant: a bad line is recorded as a [`Problem`] naming the file and the line, and
//! the rest of the file is still used, so the report can show what is sound and exit 1.

use hdrhistogram::Histogram;
use hdrhistogram::serialization::Deserializer;
use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use turret_config::Config;
use turret_telemetry::{ProcessStatus, Summary, TRACE_HEADER, TraceRow, status_file_name};

/// The measured quantities of docs/design.md section 4: (hlog file stem = Summary.metrics key, trace column).
pub use turret_telemetry::metrics::METRICS;

/// The processes that write a status file.
pub const PROCESSES: [&str; 2] = ["controller", "plant"];

/// Something wrong in the input, with the file and (when it applies) the 1-based line.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Problem {
    pub file: String,
    pub line: Option<usize>,
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(n) => write!(f, "{} line {}: {}", self.file, n, self.message),
            None => write!(f, "{}: {}", self.file, self.message),
        }
    }
}

impl Problem {
    pub(crate) fn new(file: &str, line: Option<usize>, message: impl Into<String>) -> Self {
        Self { file: file.to_string(), line, message: message.into() }
    }
}

/// One interval of a metric: start (s since the log's start), length, count, p99 and max (ns).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IntervalPoint {
    pub t_s: f64,
    pub duration_s: f64,
    pub count: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
}

/// A metric's histogram over the whole run plus its per-interval figures.
#[derive(Debug, Clone)]
pub struct MetricData {
    pub hist: Histogram<u64>,
    pub intervals: Vec<IntervalPoint>,
    /// `hlog` (the interval log) or `trace` (rebuilt from the trace column when no log exists).
    pub origin: &'static str,
}

/// The gaps found in the trace's cycle column.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CycleGap {
    /// The file of `line`: an index into [`TraceData::files`] (0: trace.csv, or the first segment read).
    #[serde(skip)]
    pub file: usize,
    pub line: usize,
    pub after_cycle: u64,
    pub next_cycle: u64,
    /// Cycles between the two that the trace should hold: all of them, or in a trace that keeps every n-th
    /// cycle, the multiples of n.
    pub missing: u64,
}

impl CycleGap {
    /// A jump from `after` to `next` in a trace keeping every `n`-th cycle; None when nothing is missing.
    pub fn of(line: usize, after: u64, next: u64, n: u64) -> Option<CycleGap> {
        let n = n.max(1);
        // Multiples of n strictly between after and next.
        let missing = next.saturating_sub(1) / n - after / n;
        (next > after + 1 && missing > 0).then_some(CycleGap {
            file: 0,
            line,
            after_cycle: after,
            next_cycle: next,
            missing,
        })
    }

    pub fn missing(&self) -> u64 {
        self.missing
    }
}

#[derive(Debug, Clone, Default)]
pub struct TraceData {
    pub rows: Vec<TraceRow>,
    /// The trace keeps every `decimate`-th cycle (and every flagged one); 1 for a full trace.
    pub decimate: u64,
    pub gaps: Vec<CycleGap>,
    /// Rows whose cycle does not increase (duplicates or going back).
    pub disorder: u64,
    /// The files read, in order: `trace.csv`, or a rotated trace's segments (`trace-000000.csv`, ...).
    pub files: Vec<String>,
    /// Segments deleted before the first one read (`run.trace_keep_segments`): the trace starts late.
    pub dropped_segments: u64,
    /// The first cycle read, when earlier segments were deleted: the cycles before it are not in the trace.
    pub cycles_before: u64,
}

impl RunData {
    /// Whether the run wrote a trace, and every how many cycles (as [`load_run`] reads it).
    pub fn trace_choice(&self, expect: Option<&str>) -> (bool, u64) {
        trace_choice(self.config.as_ref(), expect, &self.status, self.previous_summary.as_ref())
    }
}

impl TraceData {
    pub fn missing_cycles(&self) -> u64 {
        self.gaps.iter().map(CycleGap::missing).sum()
    }

    /// The name of file `i` of the trace, for a message.
    pub fn file_name(&self, i: usize) -> &str {
        self.files.get(i).map_or("trace.csv", String::as_str)
    }

    /// The name of the last file read (where a truncated trace ends).
    pub fn last_file(&self) -> &str {
        self.files.last().map_or("trace.csv", String::as_str)
    }
}

/// Whether a problem's file is the trace (`trace.csv` or one of its segments).
pub fn is_trace_problem(p: &Problem) -> bool {
    turret_telemetry::segments::is_trace_file(&p.file)
}

/// Everything read from a run directory.
#[derive(Debug, Default)]
pub struct RunData {
    pub dir: PathBuf,
    pub config: Option<Config>,
    pub trace: Option<TraceData>,
    pub metrics: BTreeMap<String, MetricData>,
    pub status: BTreeMap<String, ProcessStatus>,
    /// A summary.json already there (the simulator's, or an earlier report's).
    pub previous_summary: Option<Summary>,
    pub problems: Vec<Problem>,
    pub notes: Vec<String>,
    /// `run`, `lockstep` or `sim`: given by the caller or inferred from the files.
    pub source: String,
}

/// Reads what is there. `expect` is the source the caller knows (`run`, `lockstep`), or None to infer it;
/// files the source requires and that are missing become problems, others notes.
pub fn load_run(dir: &Path, expect: Option<&str>) -> anyhow::Result<RunData> {
    load_run_with(dir, expect, true)
}

/// [`load_run`], with `read_trace` false leaving trace.csv to the caller (who streams it: see
/// [`stream_trace_files`] and [`RunData::trace_choice`]); the figures that would come from it are then missing.
pub fn load_run_with(dir: &Path, expect: Option<&str>, read_trace_csv: bool) -> anyhow::Result<RunData> {
    if !dir.is_dir() {
        anyhow::bail!("run directory {} does not exist or is not a directory", dir.display());
    }
    let mut run = RunData { dir: dir.to_path_buf(), ..Default::default() };

    read_config_summary_status(&mut run, dir);

    read_trace_into(&mut run, dir, expect, read_trace_csv);

    let hlogs_found = read_hlogs(&mut run, dir);

    // Which files this kind of directory must have.
    let hlog_exists = |m: &str| hlogs_found.contains(&m);
    let any_hlog = !hlogs_found.is_empty();
    let source = expect
        .map(str::to_string)
        .or_else(|| PROCESSES.iter().find_map(|p| run.status.get(*p).map(|s| s.mode.clone())))
        .or_else(|| run.previous_summary.as_ref().map(|s| s.source.clone()))
        .unwrap_or_else(|| if any_hlog { "run".into() } else { "sim".into() });
    run.source = source.clone();
    if run.source == "lockstep" {
        // Lock-step has no clocks: its interval logs hold headers only, as they should.
        let before = run.problems.len();
        run.problems.retain(|p| !(p.file.ends_with(".hlog") && p.message.starts_with("no interval histogram")));
        if run.problems.len() != before {
            run.notes
                .push("lock-step run: no clocks, so the interval logs are empty and latency does not apply".into());
        }
    }
    let source = Some(source);
    let clocked = source.as_deref() == Some("run");
    let needs_status = matches!(source.as_deref(), Some("run") | Some("lockstep"));
    // A driver in plant-emu's place (run.plant_command) need not write the plant's status file and interval logs
    // (docs/driver-contract.md): their absence is a note, and the plant's figures come from trace.csv.
    let driver = run.config.as_ref().map(|c| c.run.plant_command.trim().to_string()).filter(|c| !c.is_empty());
    if let Some(d) = &driver {
        for (file, what) in [
            (status_file_name("plant"), "counters and faults"),
            ("round_trip.hlog".to_string(), "round-trip interval log"),
            ("plant_wake_latency.hlog".to_string(), "wake-up interval log"),
        ] {
            let exists = match file.strip_suffix(".hlog") {
                Some(m) => hlog_exists(m),
                None => dir.join(&file).exists(),
            };
            if !exists {
                run.notes.push(format!("the plant side `{d}` wrote no {file} (its {what}): not required of a driver"));
            }
        }
    }
    let optional = |file: &str| {
        driver.is_some()
            && !file.strip_suffix(".hlog").map_or_else(|| dir.join(file).exists(), hlog_exists)
            && [status_file_name("plant").as_str(), "round_trip.hlog", "plant_wake_latency.hlog"].contains(&file)
    };
    if needs_status {
        for process in PROCESSES {
            if optional(&status_file_name(process)) {
                continue;
            }
            if !run.status.contains_key(process) && !run.problems.iter().any(|p| p.file == status_file_name(process)) {
                run.problems.push(Problem::new(
                    &status_file_name(process),
                    None,
                    "missing: the process did not finish writing its status (crashed or killed?)",
                ));
            }
        }
    }
    for (metric, column) in METRICS {
        if run.metrics.contains_key(metric) {
            continue;
        }
        let file = format!("{metric}.hlog");
        let had_problem = run.problems.iter().any(|p| p.file == file);
        if clocked && !had_problem && !optional(&file) {
            run.problems.push(Problem::new(&file, None, "missing"));
        }
        // Fall back on the trace column when it has values, so the figures are still shown.
        if let Some(m) = run.trace.as_ref().and_then(|t| metric_from_trace(&t.rows, column)) {
            run.notes.push(format!("{metric}: no usable {file}; figures rebuilt from trace.csv column {column}"));
            run.metrics.insert(metric.to_string(), m);
        }
    }
    if run.source == "sim" {
        run.notes.push(
            "no *-status.json and no *.hlog: an offline (simulated) run; latency, deadline and RT settings do not apply"
                .into(),
        );
    }
    Ok(run)
}

/// config.toml, summary.json and the status files, each read into `run` (or a problem or note saying why not).
fn read_config_summary_status(run: &mut RunData, dir: &Path) {
    let config_path = dir.join("config.toml");
    match std::fs::read_to_string(&config_path) {
        Ok(text) => match Config::from_toml_str(&text) {
            Ok(c) => run.config = Some(c),
            Err(e) => run.problems.push(Problem::new("config.toml", None, e.to_string())),
        },
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            run.notes.push("no config.toml: the embedded defaults are assumed (period, alpha-hat bound)".into())
        }
        Err(e) => run.problems.push(Problem::new("config.toml", None, format!("cannot read: {e}"))),
    }

    let summary_path = dir.join("summary.json");
    if let Ok(text) = std::fs::read_to_string(&summary_path) {
        match serde_json::from_str::<Summary>(&text) {
            Ok(s) => run.previous_summary = Some(s),
            Err(e) => run.notes.push(format!("summary.json is unreadable ({e}); it is rebuilt from the other files")),
        }
    }

    for process in PROCESSES {
        let name = status_file_name(process);
        match std::fs::read_to_string(dir.join(&name)) {
            Ok(text) => match serde_json::from_str::<ProcessStatus>(&text) {
                Ok(s) => {
                    run.status.insert(process.to_string(), s);
                }
                Err(e) => run.problems.push(Problem::new(&name, Some(e.line()), format!("not a process status: {e}"))),
            },
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => run.problems.push(Problem::new(&name, None, format!("cannot read: {e}"))),
        }
    }
}

/// trace.csv (or its segments) into `run` when `read_trace_csv`; a missing one is a note when the run chose
/// to write none (--no-trace), else a problem.
fn read_trace_into(run: &mut RunData, dir: &Path, expect: Option<&str>, read_trace_csv: bool) {
    let (traced, decimate) = trace_choice(run.config.as_ref(), expect, &run.status, run.previous_summary.as_ref());
    let trace_files = if read_trace_csv { trace_files_of(dir) } else { Ok(TraceFiles::default()) };
    match trace_files {
        Ok(_) if !read_trace_csv => {}
        Ok(files) => {
            let mut rows = Vec::new();
            let t = match stream_trace_files(&files, decimate, &mut run.problems, |r| rows.push(r)) {
                Ok(t) => TraceData { rows, ..t },
                Err(e) => {
                    run.problems.push(Problem::new("trace.csv", None, format!("cannot read: {e}")));
                    TraceData { rows, decimate: decimate.max(1), ..Default::default() }
                }
            };
            run.notes.extend(segment_notes(&files, &t, run.config.as_ref()));
            if decimate > 1 {
                run.notes.push(format!(
                    "trace.csv keeps one cycle in {decimate} and every flagged one: tracking and alpha-hat are \
                 figures of the kept rows"
                ));
            }
            run.trace = Some(t);
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound && !traced => run.notes.push(
            "no trace.csv: the run was made with --no-trace (run.trace = false); tracking and alpha-hat are not \
         recorded"
                .into(),
        ),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            run.problems.push(Problem::new("trace.csv", None, "missing: no per-cycle trace in this directory"))
        }
        Err(e) => run.problems.push(Problem::new("trace.csv", None, format!("cannot read: {e}"))),
    }
}

/// The interval logs (a rotated one's segments merged) into `run.metrics`; returns the metrics whose log (or a
/// segment of it) is there.
fn read_hlogs(run: &mut RunData, dir: &Path) -> Vec<&'static str> {
    let mut hlogs_dropped = 0;
    // The metrics whose log (or a segment of it) is there, listed once for the checks below.
    let mut hlogs_found: Vec<&str> = Vec::new();
    for (metric, _) in METRICS {
        let name = format!("{metric}.hlog");
        // `<metric>.hlog`, or a rotated log's segments (`<metric>-000003.hlog`, ...) read as one log.
        let files = match turret_telemetry::segments::trace_files(&dir.join(&name)) {
            Ok(Some(f)) => {
                hlogs_found.push(metric);
                f
            }
            Ok(None) => continue,
            Err(e) => {
                run.problems.push(Problem::new(&name, None, format!("cannot read: {e}")));
                continue;
            }
        };
        hlogs_dropped = hlogs_dropped.max(files.dropped_before());
        let mut merged: Option<MetricData> = None;
        for (i, path) in files.files.iter().enumerate() {
            let file = files.name(i);
            match std::fs::read(path) {
                Ok(bytes) => {
                    if let Some(m) = read_hlog(&file, metric, &bytes, &mut run.problems) {
                        match merged.as_mut() {
                            None => merged = Some(m),
                            Some(all) => {
                                if let Err(e) = all.hist.add(&m.hist) {
                                    run.problems.push(Problem::new(&file, None, format!("cannot be merged: {e:?}")));
                                }
                                all.intervals.extend(m.intervals);
                            }
                        }
                    }
                }
                Err(e) => run.problems.push(Problem::new(&file, None, format!("cannot read: {e}"))),
            }
        }
        if let Some(m) = merged {
            run.metrics.insert(metric.to_string(), m);
        }
    }
    if hlogs_dropped > 0 {
        let keep = run
            .config
            .as_ref()
            .map_or(String::new(), |c| format!(" (run.trace_keep_segments = {})", c.run.trace_keep_segments));
        let from = run.metrics.values().filter_map(|m| m.intervals.first().map(|i| i.t_s)).fold(f64::NAN, f64::min);
        run.notes.push(format!(
            "interval logs rotated: their first {hlogs_dropped} segment(s) were deleted{keep}, so the latency \
         distributions cover the run from t = {from:.0} s on (the status files still count every cycle)"
        ));
    }
    hlogs_found
}

/// Whether the directory's run wrote a trace, and every how many cycles (from its config.toml): a real run's
/// controller writes every cycle before decimation; the simulator writes one row per 1 ms of cycles.
fn trace_choice(
    config: Option<&Config>,
    expect: Option<&str>,
    status: &BTreeMap<String, ProcessStatus>,
    summary: Option<&Summary>,
) -> (bool, u64) {
    let Some(c) = config else { return (true, 1) };
    let is_sim = expect.is_none() && status.is_empty() && summary.is_none_or(|s| s.source == "sim");
    let per_row = if is_sim { crate::sim::trace_decimation(c.rt.period_ns) } else { 1 };
    (c.run.trace, c.run.trace_decimate.max(1) * per_row)
}

/// The trace files of a run directory: `trace.csv`, or a rotated trace's segments in order.
pub use turret_telemetry::segments::TraceFiles;

/// The trace of `dir`: `trace.csv` or its segments; NotFound when there is neither.
pub fn trace_files_of(dir: &Path) -> std::io::Result<TraceFiles> {
    turret_telemetry::segments::trace_files(&dir.join("trace.csv"))?.ok_or_else(|| {
        std::io::Error::new(std::io::ErrorKind::NotFound, "neither trace.csv nor trace segments (trace-*.csv)")
    })
}

/// What the report says about a rotated trace: nothing when every segment is there (it reads as one trace),
/// else which segments are gone and what the figures then cover.
fn segment_notes(files: &TraceFiles, t: &TraceData, config: Option<&Config>) -> Vec<String> {
    let mut notes = Vec::new();
    if t.dropped_segments > 0 {
        let keep =
            config.map_or(String::new(), |c| format!(" (run.trace_keep_segments = {})", c.run.trace_keep_segments));
        notes.push(format!(
            "trace rotated: its first {} segment(s) were deleted{keep}, so it starts at cycle {}: tracking and \
             alpha-hat are figures of the {} segment(s) left ({} .. {})",
            t.dropped_segments,
            t.cycles_before,
            t.files.len(),
            t.files.first().map_or("", String::as_str),
            t.last_file()
        ));
    }
    let holes = files.holes();
    if !holes.is_empty() {
        notes.push(format!(
            "trace segment(s) {} missing between the first and the last one: their cycles show as gaps",
            holes.iter().take(10).map(|i| i.to_string()).collect::<Vec<_>>().join(", ")
        ));
    }
    notes
}

/// Parses the files of a trace in order, handing each sound row to `each` (the returned data has no rows, so
/// memory stays bounded whatever the trace's length). Bad rows are skipped and named, the cycle column is
/// checked for jumps beyond the decimation (every `decimate`-th cycle is expected). A rotated trace's
/// segments read as one trace: the cycle checks run across them, each problem names its segment and line.
pub fn stream_trace_files(
    files: &TraceFiles,
    decimate: u64,
    problems: &mut Vec<Problem>,
    mut each: impl FnMut(TraceRow),
) -> std::io::Result<TraceData> {
    let mut scan = TraceScan::new(decimate);
    scan.data.dropped_segments = files.dropped_before();
    for (i, path) in files.files.iter().enumerate() {
        let f = std::fs::File::open(path)
            .map_err(|e| std::io::Error::new(e.kind(), format!("cannot open {}: {e}", path.display())))?;
        scan.file(&files.name(i), std::io::BufReader::with_capacity(1 << 16, f), problems, &mut each)?;
    }
    Ok(scan.finish(problems))
}

/// The checks of a trace read file after file.
struct TraceScan {
    data: TraceData,
    bad_rows: usize,
    good_rows: u64,
    /// Lines after a header were read (in some file).
    any_body: bool,
    prev: Option<u64>,
}

impl TraceScan {
    fn new(decimate: u64) -> TraceScan {
        TraceScan {
            data: TraceData { decimate: decimate.max(1), ..Default::default() },
            bad_rows: 0,
            good_rows: 0,
            any_body: false,
            prev: None,
        }
    }

    fn finish(mut self, problems: &mut Vec<Problem>) -> TraceData {
        let file = self.data.last_file().to_string();
        if self.bad_rows > 10 {
            problems.push(Problem::new(
                &file,
                None,
                format!("{} bad rows in all (first 10 named above)", self.bad_rows),
            ));
        }
        if self.data.disorder > 5 {
            problems.push(Problem::new(&file, None, format!("{} rows out of cycle order in all", self.data.disorder)));
        }
        if self.good_rows == 0 && self.any_body {
            problems.push(Problem::new(&file, None, "no readable row"));
        }
        std::mem::take(&mut self.data)
    }

    /// Reads one file (`trace.csv` or a segment) on from the files before it.
    fn file<R: std::io::BufRead>(
        &mut self,
        name: &str,
        mut reader: R,
        problems: &mut Vec<Problem>,
        mut each: impl FnMut(TraceRow),
    ) -> std::io::Result<()> {
        let file_index = self.data.files.len();
        self.data.files.push(name.to_string());
        let mut raw = Vec::with_capacity(512);
        let mut line_no = 0usize;
        loop {
            raw.clear();
            if reader.read_until(b'\n', &mut raw)? == 0 {
                break;
            }
            line_no += 1;
            let has_newline = raw.last() == Some(&b'\n');
            let text = String::from_utf8_lossy(&raw);
            // As str::lines: without the end of line, `\r\n` included.
            let line = text.strip_suffix('\n').unwrap_or(&text);
            let line = line.strip_suffix('\r').unwrap_or(line);
            if line_no == 1 {
                if line.trim_end() != TRACE_HEADER {
                    problems.push(Problem::new(
                        name,
                        Some(1),
                        format!("header is not the trace header `{TRACE_HEADER}`"),
                    ));
                    // Still try the rows: the columns may be right.
                }
                continue;
            }
            self.any_body = true;
            if line.trim().is_empty() {
                continue;
            }
            match TraceRow::parse_csv(line) {
                Ok(row) => {
                    let data = &mut self.data;
                    match self.prev {
                        Some(prev) if row.cycle > prev + 1 => data.gaps.extend(
                            CycleGap::of(line_no, prev, row.cycle, data.decimate)
                                .map(|g| CycleGap { file: file_index, ..g }),
                        ),
                        Some(prev) if row.cycle <= prev => {
                            data.disorder += 1;
                            if data.disorder <= 5 {
                                problems.push(Problem::new(
                                    name,
                                    Some(line_no),
                                    format!("cycle {} after cycle {prev}: cycles must increase by one", row.cycle),
                                ));
                            }
                        }
                        Some(_) => {}
                        // Earlier segments deleted: the trace starts at this cycle.
                        None if data.dropped_segments > 0 => data.cycles_before = row.cycle,
                        None => {}
                    }
                    self.prev = Some(row.cycle);
                    self.good_rows += 1;
                    each(row);
                }
                Err(e) => {
                    self.bad_rows += 1;
                    // Only the last line can lack its end of line.
                    let msg = if !has_newline {
                        format!("truncated last row (no end of line): {e}")
                    } else {
                        format!("bad row: {e}")
                    };
                    // The first few are named; the total is given once.
                    if self.bad_rows <= 10 {
                        problems.push(Problem::new(name, Some(line_no), msg));
                    }
                }
            }
        }
        if line_no == 0 {
            problems.push(Problem::new(name, None, "empty: not even the header"));
        }
        Ok(())
    }
}

/// The sigfig and range every `*.hlog` of a run uses (docs/design.md section 4); merged histograms auto-resize.
fn empty_histogram() -> Histogram<u64> {
    let mut h = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3).expect("constant, valid bounds");
    h.auto(true);
    h
}

/// Parses one interval log line by line (so a problem names its line); bad intervals are skipped.
pub fn read_hlog(file: &str, metric: &str, bytes: &[u8], problems: &mut Vec<Problem>) -> Option<MetricData> {
    let text = String::from_utf8_lossy(bytes);
    let mut merged: Option<Histogram<u64>> = None;
    let mut intervals = Vec::new();
    let mut start_time: Option<f64> = None;
    let mut base_time: Option<f64> = None;
    let mut first_ts: Option<f64> = None;
    let mut deserializer = Deserializer::new();
    let n_lines = text.lines().count();
    let mut any_interval_line = false;
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        let trimmed = line.trim_end_matches('\r');
        if trimmed.is_empty() || trimmed.starts_with("\"StartTimestamp\"") {
            continue;
        }
        let truncated = line_no == n_lines && !text.ends_with('\n');
        let is_comment = trimmed.starts_with('#');
        if is_comment && !trimmed.starts_with("#[StartTime:") && !trimmed.starts_with("#[BaseTime:") {
            if truncated {
                problems.push(Problem::new(file, Some(line_no), "truncated last line (no end of line)"));
            }
            continue;
        }
        let owned = format!("{trimmed}\n");
        let fail = |problems: &mut Vec<Problem>, what: String| {
            let what = if truncated { format!("truncated last line: {what}") } else { what };
            problems.push(Problem::new(file, Some(line_no), what));
        };
        let entry = match IntervalLogIterator::new(owned.as_bytes()).next() {
            Some(Ok(e)) => e,
            _ => {
                fail(problems, "not an interval log line (expected `Tag=..,start,length,max,HISTF...`)".into());
                continue;
            }
        };
        match entry {
            LogEntry::StartTime(d) => start_time = Some(d.as_secs_f64()),
            LogEntry::BaseTime(d) => base_time = Some(d.as_secs_f64()),
            LogEntry::Interval(iv) => {
                any_interval_line = true;
                if let Some(tag) = iv.tag()
                    && tag.as_str() != metric
                {
                    fail(problems, format!("tag `{}` is not the file's metric `{metric}`", tag.as_str()));
                    continue;
                }
                let raw = match base64_decode(iv.encoded_histogram()) {
                    Ok(b) => b,
                    Err(e) => {
                        fail(problems, format!("histogram is not valid base64: {e}"));
                        continue;
                    }
                };
                let h: Histogram<u64> = match deserializer.deserialize(&mut std::io::Cursor::new(&raw)) {
                    Ok(h) => h,
                    Err(e) => {
                        fail(problems, format!("histogram does not decode: {e:?}"));
                        continue;
                    }
                };
                let ts = iv.start_timestamp().as_secs_f64();
                // Interval start relative to the log's start (see hdrhistogram's interval_log docs).
                let t_s = match (base_time, start_time) {
                    (Some(b), Some(s)) => b + ts - s,
                    (Some(_), None) => ts,
                    (None, Some(s)) if ts > s - 365.0 * 86400.0 => ts - s,
                    (None, Some(_)) => ts,
                    (None, None) => ts - *first_ts.get_or_insert(ts),
                };
                intervals.push(IntervalPoint {
                    t_s,
                    duration_s: iv.duration().as_secs_f64(),
                    count: h.len(),
                    p99_ns: if h.is_empty() { 0 } else { h.value_at_quantile(0.99) },
                    max_ns: h.max(),
                });
                let m = merged.get_or_insert_with(empty_histogram);
                if let Err(e) = m.add(&h) {
                    fail(problems, format!("interval cannot be merged: {e:?}"));
                }
            }
        }
    }
    if !any_interval_line {
        problems.push(Problem::new(file, None, "no interval histogram in the log (empty or truncated file)"));
    }
    merged.map(|hist| MetricData { hist, intervals, origin: "hlog" })
}

fn base64_decode(s: &str) -> Result<Vec<u8>, base64::DecodeError> {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD.decode(s.trim())
}

/// A metric rebuilt from a trace column (1 s intervals on the trace's time axis), None if the column is empty.
pub fn metric_from_trace(rows: &[TraceRow], column: &str) -> Option<MetricData> {
    let get = |r: &TraceRow| match column {
        "wake_latency_ns" => r.wake_latency_ns,
        "compute_ns" => r.compute_ns,
        "response_ns" => r.response_ns,
        "state_age_ns" => r.state_age_ns,
        "round_trip_ns" => r.round_trip_ns,
        "plant_wake_ns" => r.plant_wake_ns,
        _ => None,
    };
    let mut hist = empty_histogram();
    let mut intervals = Vec::new();
    let mut cur: Option<(i64, Histogram<u64>)> = None;
    let t0 = rows.first().map_or(0.0, |r| r.t_s);
    let flush = |sec: i64, h: &Histogram<u64>, intervals: &mut Vec<IntervalPoint>| {
        if !h.is_empty() {
            intervals.push(IntervalPoint {
                t_s: sec as f64,
                duration_s: 1.0,
                count: h.len(),
                p99_ns: h.value_at_quantile(0.99),
                max_ns: h.max(),
            });
        }
    };
    for r in rows {
        let Some(v) = get(r) else { continue };
        let sec = (r.t_s - t0).floor() as i64;
        if cur.as_ref().is_some_and(|(s, _)| *s != sec) {
            let (s, h) = cur.take().expect("checked above");
            flush(s, &h, &mut intervals);
        }
        let (_, h) = cur.get_or_insert_with(|| (sec, empty_histogram()));
        // Auto-resizing histograms accept any u64 value.
        let _ = h.record(v);
        let _ = hist.record(v);
    }
    if let Some((s, h)) = cur {
        flush(s, &h, &mut intervals);
    }
    (!hist.is_empty()).then_some(MetricData { hist, intervals, origin: "trace" })
}
