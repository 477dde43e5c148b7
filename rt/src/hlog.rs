//! HdrHistogram interval logs (docs/design.md section 4): one metric per file, V2 + DEFLATE, 1 s intervals, tag =
//! metric name, values in ns, bounds 1 ns .. 10 s, 3 significant digits, StartTime/BaseTime headers.
//! Written by the non-RT writer thread from ring records, so the RT thread never touches a histogram.

use hdrhistogram::Histogram;
use hdrhistogram::serialization::V2DeflateSerializer;
use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;
use std::time::{Duration, SystemTime};

/// The lowest value a histogram tells apart, ns.
pub const LOWEST_NS: u64 = 1;
/// The highest value a histogram holds, ns (10 s; larger values saturate to it).
pub const HIGHEST_NS: u64 = 10_000_000_000;
/// Significant decimal digits kept per value.
pub const SIGFIG: u8 = 3;
/// Length of one interval of the logs, ns (1 s).
pub const INTERVAL_NS: u64 = 1_000_000_000;

/// A histogram with the contract's bounds.
pub fn new_histogram() -> Histogram<u64> {
    // The bounds are constants that hdrhistogram accepts.
    Histogram::new_with_bounds(LOWEST_NS, HIGHEST_NS, SIGFIG).expect("valid constant histogram bounds")
}

/// When the logs are cut into segments (`run.trace_rotate_kib`, `run.trace_rotate_s`, `run.trace_keep_segments`,
/// the trace's keys): every log of the set together, before one would grow past `rotate_bytes` or with the first
/// interval of each `rotate_s` span of the log's own time; only the newest `keep_segments` kept.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HlogRotation {
    /// Bytes per segment file, 0: no size bound.
    pub rotate_bytes: u64,
    /// Seconds of log time per segment, 0: no time bound.
    pub rotate_s: f64,
    /// Segments kept of each log, 0: all.
    pub keep_segments: u64,
}

impl HlogRotation {
    /// The trace's rotation keys, applied to the logs.
    pub fn of(opts: &turret_telemetry::TraceOptions) -> Self {
        HlogRotation { rotate_bytes: opts.rotate_bytes, rotate_s: opts.rotate_s, keep_segments: opts.keep_segments }
    }

    fn rotates(&self) -> bool {
        self.rotate_bytes > 0 || self.rotate_s > 0.0
    }
}

/// The log files (`<dir>/<name>.hlog`, or with rotation their segments `<name>-000000.hlog`, ...) and their
/// serializers. Every segment is a whole interval log: its own headers (StartTime and BaseTime the run's start,
/// so interval timestamps run on across segments), then whole interval lines.
pub struct HlogStorage {
    dir: std::path::PathBuf,
    names: Vec<&'static str>,
    files: Vec<BufWriter<File>>,
    /// Bytes written to each current file.
    bytes: Vec<u64>,
    serializers: Vec<V2DeflateSerializer>,
    rotation: Option<HlogRotation>,
    /// The current segment's index and how many intervals it holds.
    index: u64,
    intervals_in_segment: u64,
    /// The `rotate_s` span of the current segment.
    span: Option<u64>,
    base_time: SystemTime,
}

impl std::fmt::Debug for HlogStorage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HlogStorage").field("names", &self.names).field("index", &self.index).finish()
    }
}

fn create_file(path: &Path) -> io::Result<BufWriter<File>> {
    let f = File::create(path).map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", path.display())))?;
    Ok(BufWriter::new(f))
}

impl HlogStorage {
    /// Creates `<dir>/<name>.hlog` for every metric name.
    pub fn create(dir: &Path, names: &[&'static str]) -> io::Result<Self> {
        Self::create_rotated(dir, names, HlogRotation::default())
    }

    /// As [`create`](Self::create), cut into segments as `rotation` asks (none when it sets no bound). Earlier
    /// logs of these names there, in either layout, are removed first.
    pub fn create_rotated(dir: &Path, names: &[&'static str], rotation: HlogRotation) -> io::Result<Self> {
        let rotation = rotation.rotates().then_some(rotation);
        let mut files = Vec::new();
        for n in names {
            let path = dir.join(format!("{n}.hlog"));
            turret_telemetry::segments::remove_trace(&path)?;
            let path = if rotation.is_some() { turret_telemetry::segments::segment_path(&path, 0) } else { path };
            files.push(create_file(&path)?);
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            names: names.to_vec(),
            bytes: vec![0; files.len()],
            files,
            serializers: names.iter().map(|_| V2DeflateSerializer::new()).collect(),
            rotation,
            index: 0,
            intervals_in_segment: 0,
            span: None,
            base_time: SystemTime::UNIX_EPOCH,
        })
    }

    /// Starts the logs; `base_mono_ns` is the CLOCK_MONOTONIC instant that corresponds to `base_time`.
    pub fn begin(&mut self, base_time: SystemTime, base_mono_ns: u64) -> io::Result<HlogSet<'_>> {
        self.base_time = base_time;
        for i in 0..self.files.len() {
            self.write_headers(i)?;
        }
        let histograms = self.names.iter().map(|_| new_histogram()).collect();
        Ok(HlogSet { storage: self, histograms, base_mono_ns, interval_start_ns: base_mono_ns })
    }

    fn write_headers(&mut self, i: usize) -> io::Result<()> {
        let mut text = Vec::new();
        let mut builder = IntervalLogWriterBuilder::new();
        builder.add_comment(&format!("turret-arc {} (ns)", self.names[i]));
        if self.rotation.is_some() {
            builder.add_comment(&format!("segment {} of the run's log", self.index));
        }
        builder.with_start_time(self.base_time).with_base_time(self.base_time);
        builder.begin_log_with(&mut text, &mut self.serializers[i])?;
        self.files[i].write_all(&text)?;
        self.bytes[i] = text.len() as u64;
        Ok(())
    }

    /// Closes every current segment (flushed whole), starts the next and deletes the ones that fall out of the
    /// `keep_segments` newest.
    fn rotate(&mut self) -> io::Result<()> {
        let Some(rot) = self.rotation else { return Ok(()) };
        let (previous, next) = (self.index, self.index + 1);
        for i in 0..self.files.len() {
            self.files[i].flush()?;
            let path = turret_telemetry::segments::segment_path(&self.log_path(i), next);
            // The old segment was flushed above: dropping its writer only closes the file.
            drop(std::mem::replace(&mut self.files[i], create_file(&path)?));
        }
        self.index = next;
        self.intervals_in_segment = 0;
        for i in 0..self.files.len() {
            self.write_headers(i)?;
            turret_telemetry::segments::delete_beyond_keep(&self.log_path(i), previous, next, rot.keep_segments)?;
        }
        Ok(())
    }

    /// Where log `i` would be unrotated (`<dir>/<name>.hlog`); its segments are named after it.
    fn log_path(&self, i: usize) -> std::path::PathBuf {
        self.dir.join(format!("{}.hlog", self.names[i]))
    }

    /// The logs as a write failure names them: "the interval logs (round_trip, plant_wake_latency .hlog)".
    pub fn label(&self) -> String {
        format!("the interval logs ({} .hlog)", self.names.join(", "))
    }

    /// Flushes every log file.
    pub fn flush(&mut self) -> io::Result<()> {
        for f in &mut self.files {
            f.flush()?;
        }
        Ok(())
    }
}

/// The running interval logs: one current-interval histogram per metric.
pub struct HlogSet<'a> {
    storage: &'a mut HlogStorage,
    histograms: Vec<Histogram<u64>>,
    base_mono_ns: u64,
    interval_start_ns: u64,
}

impl std::fmt::Debug for HlogSet<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HlogSet")
            .field("names", &self.storage.names)
            .field("interval_start_ns", &self.interval_start_ns)
            .finish()
    }
}

impl HlogSet<'_> {
    /// Closes every interval that ended before `t_ns` (monotonic) and writes it out.
    pub fn advance_to(&mut self, t_ns: u64) -> io::Result<()> {
        while t_ns >= self.interval_start_ns + INTERVAL_NS {
            self.write_interval(INTERVAL_NS)?;
            self.interval_start_ns += INTERVAL_NS;
        }
        Ok(())
    }

    /// Records `value_ns` of metric `index` observed at monotonic time `t_ns`.
    pub fn record(&mut self, index: usize, t_ns: u64, value_ns: u64) -> io::Result<()> {
        self.advance_to(t_ns)?;
        if let Some(h) = self.histograms.get_mut(index) {
            h.saturating_record(value_ns);
        }
        Ok(())
    }

    /// Writes the last (partial) interval ending at `end_ns`.
    pub fn finish(mut self, end_ns: u64) -> io::Result<()> {
        self.advance_to(end_ns)?;
        let d = end_ns.saturating_sub(self.interval_start_ns).max(1);
        self.write_interval(d)
    }

    fn write_interval(&mut self, duration_ns: u64) -> io::Result<()> {
        let start = Duration::from_nanos(self.interval_start_ns.saturating_sub(self.base_mono_ns));
        let st = &mut *self.storage;
        // Each metric's line first, so a segment is cut before the line that would overfill it.
        let mut lines: Vec<Option<Vec<u8>>> = Vec::with_capacity(st.names.len());
        for i in 0..st.names.len() {
            if self.histograms[i].is_empty() {
                lines.push(None);
                continue;
            }
            let mut line = Vec::new();
            // A builder without headers writes nothing but the interval line.
            IntervalLogWriterBuilder::new()
                .begin_log_with(&mut line, &mut st.serializers[i])?
                .write_histogram(&self.histograms[i], start, Duration::from_nanos(duration_ns), Tag::new(st.names[i]))
                .map_err(|e| io::Error::other(format!("{}.hlog: {e:?}", st.names[i])))?;
            self.histograms[i].reset();
            lines.push(Some(line));
        }
        if lines.iter().all(Option::is_none) {
            return Ok(());
        }
        if let Some(rot) = st.rotation {
            let span = (rot.rotate_s > 0.0).then(|| (start.as_secs_f64() / rot.rotate_s).floor() as u64);
            let too_big = rot.rotate_bytes > 0
                && lines
                    .iter()
                    .zip(&st.bytes)
                    .any(|(l, b)| l.as_ref().is_some_and(|l| b + l.len() as u64 > rot.rotate_bytes));
            let new_span = st.span.is_some() && span != st.span;
            if st.intervals_in_segment > 0 && (too_big || new_span) {
                st.rotate()?;
            }
            st.span = span;
            st.intervals_in_segment += 1;
        }
        for (i, line) in lines.iter().enumerate() {
            if let Some(l) = line {
                st.files[i].write_all(l).map_err(|e| io::Error::new(e.kind(), format!("{}.hlog: {e}", st.names[i])))?;
                st.bytes[i] += l.len() as u64;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hdrhistogram::serialization::Deserializer;
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};

    #[test]
    fn intervals_round_trip_through_the_log() {
        let dir = std::env::temp_dir().join(format!("turret-rt-hlog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut storage = HlogStorage::create(&dir, &["wake_latency", "compute_time"]).unwrap();
        {
            let mut set = storage.begin(SystemTime::now(), 1_000).unwrap();
            for i in 0..2500u64 {
                let t = 1_000 + i * 1_000_000; // 2.5 s of 1 kHz samples
                set.record(0, t, 20_000 + i).unwrap();
                set.record(1, t, 300).unwrap();
            }
            set.finish(1_000 + 2_500_000_000).unwrap();
        }
        storage.flush().unwrap();
        let text = std::fs::read(dir.join("wake_latency.hlog")).unwrap();
        let s = String::from_utf8_lossy(&text);
        assert!(s.contains("#[StartTime: ") && s.contains("#[BaseTime: "), "{s}");
        let mut counts = Vec::new();
        let mut de = Deserializer::new();
        for e in IntervalLogIterator::new(&text) {
            if let Ok(LogEntry::Interval(h)) = e {
                assert_eq!(h.tag().map(|t| t.as_str()), Some("wake_latency"));
                let bytes = base64_decode(h.encoded_histogram());
                let hist: Histogram<u64> = de.deserialize(&mut &bytes[..]).unwrap();
                counts.push(hist.len());
            }
        }
        assert_eq!(counts, vec![1000, 1000, 500]);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn rotated_logs_are_whole_logs_the_oldest_deleted() {
        let dir = std::env::temp_dir().join(format!("turret-rt-hlog-rot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("m.hlog"), "an earlier run's").unwrap();
        let rot = HlogRotation { rotate_bytes: 0, rotate_s: 1.0, keep_segments: 2 };
        let mut storage = HlogStorage::create_rotated(&dir, &["m"], rot).unwrap();
        {
            let mut set = storage.begin(SystemTime::now(), 0).unwrap();
            for i in 0..4500u64 {
                set.record(0, i * 1_000_000, 1_000 + i).unwrap();
            }
            set.finish(4_500_000_000).unwrap();
        }
        storage.flush().unwrap();
        let mut names: Vec<String> =
            std::fs::read_dir(&dir).unwrap().flatten().map(|e| e.file_name().into_string().unwrap()).collect();
        names.sort();
        // One segment per second (5 intervals), the newest 2 kept, the earlier run's m.hlog gone.
        assert_eq!(names, ["m-000003.hlog", "m-000004.hlog"]);
        let mut counts = Vec::new();
        let mut de = Deserializer::new();
        for n in &names {
            let text = std::fs::read(dir.join(n)).unwrap();
            let s = String::from_utf8_lossy(&text);
            assert!(s.contains("#[StartTime: ") && s.contains("#[BaseTime: "), "{n}: {s}");
            for e in IntervalLogIterator::new(&text) {
                if let Ok(LogEntry::Interval(h)) = e {
                    let bytes = base64_decode(h.encoded_histogram());
                    let hist: Histogram<u64> = de.deserialize(&mut &bytes[..]).unwrap();
                    counts.push((h.start_timestamp().as_secs(), hist.len()));
                }
            }
        }
        // Timestamps run on across segments (the run's BaseTime in each).
        assert_eq!(counts, vec![(3, 1000), (4, 500)]);
        std::fs::remove_dir_all(&dir).ok();
    }

    fn base64_decode(s: &str) -> Vec<u8> {
        const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        let mut out = Vec::new();
        let (mut acc, mut bits) = (0u32, 0);
        for c in s.bytes() {
            let Some(v) = T.iter().position(|&x| x == c) else { continue };
            acc = (acc << 6) | v as u32;
            bits += 6;
            if bits >= 8 {
                bits -= 8;
                out.push((acc >> bits) as u8);
            }
        }
        out
    }
}
