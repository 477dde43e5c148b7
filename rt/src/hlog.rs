//! HdrHistogram interval logs (docs/design.md section 4): one metric per file, V2 + DEFLATE, 1 s intervals, tag =
//! metric name, values in ns, bounds 1 ns .. 10 s, 3 significant digits, StartTime/BaseTime headers.
//! Written by the non-RT writer thread from ring records, so the RT thread never touches a histogram.

use hdrhistogram::Histogram;
use hdrhistogram::serialization::V2DeflateSerializer;
use hdrhistogram::serialization::interval_log::{IntervalLogWriter, IntervalLogWriterBuilder, Tag};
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

/// Files and serializers the interval writers borrow.
pub struct HlogStorage {
    names: Vec<&'static str>,
    files: Vec<BufWriter<File>>,
    serializers: Vec<V2DeflateSerializer>,
}

impl std::fmt::Debug for HlogStorage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HlogStorage").field("names", &self.names).finish()
    }
}

impl HlogStorage {
    /// Creates `<dir>/<name>.hlog` for every metric name.
    pub fn create(dir: &Path, names: &[&'static str]) -> io::Result<Self> {
        let mut files = Vec::new();
        for n in names {
            let path = dir.join(format!("{n}.hlog"));
            let f = File::create(&path).map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", path.display())))?;
            files.push(BufWriter::new(f));
        }
        Ok(Self {
            names: names.to_vec(),
            files,
            serializers: names.iter().map(|_| V2DeflateSerializer::new()).collect(),
        })
    }

    /// Starts the logs; `base_mono_ns` is the CLOCK_MONOTONIC instant that corresponds to `base_time`.
    pub fn begin(&mut self, base_time: SystemTime, base_mono_ns: u64) -> io::Result<HlogSet<'_>> {
        let mut builder = IntervalLogWriterBuilder::new();
        builder.with_start_time(base_time).with_base_time(base_time);
        let mut writers = Vec::new();
        for (i, (f, s)) in self.files.iter_mut().zip(self.serializers.iter_mut()).enumerate() {
            builder.add_comment(&format!("turret-arc {} (ns)", self.names[i]));
            let w = builder.begin_log_with(f, s)?;
            writers.push(w);
            builder = IntervalLogWriterBuilder::new();
            builder.with_start_time(base_time).with_base_time(base_time);
        }
        let histograms = self.names.iter().map(|_| new_histogram()).collect();
        Ok(HlogSet { names: self.names.clone(), writers, histograms, base_mono_ns, interval_start_ns: base_mono_ns })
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
    names: Vec<&'static str>,
    writers: Vec<IntervalLogWriter<'a, 'a, BufWriter<File>, V2DeflateSerializer>>,
    histograms: Vec<Histogram<u64>>,
    base_mono_ns: u64,
    interval_start_ns: u64,
}

impl std::fmt::Debug for HlogSet<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HlogSet")
            .field("names", &self.names)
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
        for i in 0..self.writers.len() {
            if self.histograms[i].is_empty() {
                continue;
            }
            self.writers[i]
                .write_histogram(&self.histograms[i], start, Duration::from_nanos(duration_ns), Tag::new(self.names[i]))
                .map_err(|e| io::Error::other(format!("{}.hlog: {e:?}", self.names[i])))?;
            self.histograms[i].reset();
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
