//! The live one-line status of `turret run`, read off the growing `trace.csv` (written by the controller's
//! non-RT thread), so watching a run costs the RT loop nothing.

use hdrhistogram::Histogram;
use std::io::{IsTerminal as _, Write as _};
use std::path::PathBuf;
use turret_telemetry::{TraceRow, TraceTail, flags};

#[derive(Debug)]
pub struct LiveStatus {
    tail: TraceTail,
    /// Rows read by the last update, for whoever records them too (`turret run --mcap`).
    pub new_rows: Vec<TraceRow>,
    total_cycles: u64,
    rows: u64,
    misses: u64,
    safe: u64,
    rejected: u64,
    wake_ns: Option<Histogram<u64>>,
    alpha_hat: f64,
    last_t_s: f64,
    tty: bool,
    printed_inline: bool,
    /// --no-trace: nothing to read, only the elapsed time to show.
    traced: bool,
    started: std::time::Instant,
}

impl LiveStatus {
    pub fn new(path: PathBuf, total_cycles: u64, traced: bool) -> Self {
        Self {
            tail: TraceTail::new(path),
            new_rows: Vec::new(),
            total_cycles,
            rows: 0,
            misses: 0,
            safe: 0,
            rejected: 0,
            wake_ns: Histogram::new_with_bounds(1, 10_000_000_000, 3).ok(),
            alpha_hat: f64::NAN,
            last_t_s: 0.0,
            tty: std::io::stderr().is_terminal(),
            printed_inline: false,
            traced,
            started: std::time::Instant::now(),
        }
    }

    /// Reads what was appended since the last call (into `new_rows`) and prints one status line.
    pub fn update(&mut self) {
        if !self.traced {
            let line =
                format!("turret: {:.0} s elapsed (--no-trace: no live figures)", self.started.elapsed().as_secs_f64());
            self.emit(&line);
            return;
        }
        self.new_rows.clear();
        let mut rows = std::mem::take(&mut self.new_rows);
        if self.tail.poll(&mut rows).is_err() {
            self.new_rows = rows;
            return;
        }
        for row in &rows {
            self.push(row);
        }
        self.new_rows = rows;
        if self.rows > 0 {
            self.print();
        }
    }

    fn push(&mut self, row: &TraceRow) {
        // A decimated trace skips cycles, but keeps every flagged one: count cycles by their index.
        self.rows = row.cycle + 1;
        self.misses += u64::from(row.flags & flags::DEADLINE_MISS != 0);
        self.safe += u64::from(row.flags & flags::SAFE_COMMAND != 0);
        self.rejected += u64::from(row.flags & flags::REJECTED_STATE != 0);
        if let (Some(h), Some(ns)) = (self.wake_ns.as_mut(), row.wake_latency_ns) {
            let _ = h.record(ns.clamp(1, 10_000_000_000));
        }
        self.alpha_hat = row.alpha_hat;
        self.last_t_s = row.t_s;
    }

    fn print(&mut self) {
        let p99 = match &self.wake_ns {
            Some(h) if !h.is_empty() => format!("{:.1} us", h.value_at_quantile(0.99) as f64 / 1e3),
            _ => "-".into(),
        };
        let mut line = format!(
            "turret: t {:.1} s  cycles {}/{}  misses {}  wake p99 {}  alpha-hat {:.4}",
            self.last_t_s, self.rows, self.total_cycles, self.misses, p99, self.alpha_hat
        );
        if self.safe > 0 || self.rejected > 0 {
            line.push_str(&format!("  safe {}  rejected {}", self.safe, self.rejected));
        }
        self.emit(&line);
    }

    fn emit(&mut self, line: &str) {
        let mut err = std::io::stderr().lock();
        if self.tty {
            let _ = write!(err, "\r\x1b[2K{line}");
            self.printed_inline = true;
        } else {
            let _ = writeln!(err, "{line}");
        }
        let _ = err.flush();
    }

    /// Ends the status line so the next message starts on a fresh line.
    pub fn finish(&mut self) {
        if self.printed_inline {
            errln!();
            self.printed_inline = false;
        }
    }
}
