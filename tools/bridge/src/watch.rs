//! `turret watch --connect ENDPOINT`: a bridge's run in the terminal - the status line, e1, e2 and
//! alpha-hat over the last second (last value, range, a sparkline), the last second's wake-up latency
//! percentiles and the latest events. `--json` prints every received message as one JSON line instead.

use crate::UsageError;
use crate::keys::{chunk_of, session_config};
use std::collections::VecDeque;
use std::io::{IsTerminal as _, Write as _};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use turret_telemetry::channels::{EventMsg, LoopMsg, StatusMsg};
use zenoh::Wait as _;

#[derive(Debug, clap::Args)]
#[command(
    about = "Show a bridged run live: status line, e1, e2, alpha-hat, last-second latency percentiles, events",
    after_help = "Connects as a Zenoh client to a `turret bridge` (on this machine or another) and subscribes to \
                  turret/<prefix>/{status,loop,events}. Redraws the view 4 times a second; Ctrl-C ends it. Exit 1 \
                  if the bridge cannot be reached, or nothing arrives within --wait-s (at the start, or since the last \
                  message: a bridge gone without its final status)."
)]
pub struct Args {
    /// The bridge's endpoint, e.g. tcp/192.168.1.20:7447 (repeatable).
    #[arg(long, value_name = "ENDPOINT", default_value = "tcp/127.0.0.1:7447")]
    pub connect: Vec<String>,
    /// Key prefix of the run (its service prefix); default: any run the bridge publishes.
    #[arg(long, value_name = "NAME")]
    pub key_prefix: Option<String>,
    /// A Zenoh JSON5 configuration (TLS certificates, ...); --connect overrides its connect endpoints.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Print each received message as one JSON line `{"key": ..., "value": ...}` instead of the view.
    #[arg(long)]
    pub json: bool,
    /// Stop after this many seconds (default: until the run ends or Ctrl-C).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Give up if no message arrives within this many seconds (at the start, or after the last one).
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    pub wait_s: f64,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        return Err(UsageError(format!("--duration {d}: must be a positive number of seconds")).into());
    }
    let config = session_config(args.zenoh_config.as_deref(), "client", &[], &args.connect)?;
    // The bridge may be starting: retry the connection for --wait-s.
    let t_connect = Instant::now();
    let session = loop {
        match zenoh::open(config.clone()).wait() {
            Ok(s) => break s,
            Err(e) if t_connect.elapsed().as_secs_f64() >= args.wait_s => {
                anyhow::bail!("cannot reach a bridge at {} within {} s: {e}", args.connect.join(", "), args.wait_s)
            }
            Err(_) => std::thread::sleep(Duration::from_millis(200)),
        }
    };
    let prefix = args.key_prefix.as_deref().map_or_else(|| "*".to_string(), chunk_of);
    let key = format!("turret/{prefix}/**");
    let sub = session.declare_subscriber(&key).wait().map_err(|e| anyhow::anyhow!("cannot subscribe to {key}: {e}"))?;
    let started = Instant::now();
    let mut view = View::default();
    let mut last_draw = Instant::now();
    let tty = std::io::stdout().is_terminal();
    let mut out = std::io::stdout().lock();
    let mut got_any = false;
    let mut last_sample = Instant::now();
    loop {
        if args.duration.is_some_and(|d| started.elapsed().as_secs_f64() >= d) {
            break;
        }
        if !got_any && started.elapsed().as_secs_f64() > args.wait_s {
            anyhow::bail!(
                "nothing on {key} from {} within {} s: is the bridge running?",
                args.connect.join(", "),
                args.wait_s
            );
        }
        // The bridge publishes its status 10 times a second while the run goes on: this long a silence means it is
        // gone (killed, or its final status was lost), and waiting on would be forever.
        if got_any && last_sample.elapsed().as_secs_f64() > args.wait_s {
            out.flush()?;
            anyhow::bail!(
                "nothing on {key} from {} for {} s: the bridge has gone without a final status; the run's end was \
                 not seen",
                args.connect.join(", "),
                args.wait_s
            );
        }
        let sample = sub.recv_timeout(Duration::from_millis(50)).map_err(|e| anyhow::anyhow!("{e}"))?;
        if let Some(sample) = sample {
            got_any = true;
            last_sample = Instant::now();
            let k = sample.key_expr().as_str().to_string();
            let payload = sample.payload().to_bytes();
            let value: serde_json::Value = match serde_json::from_slice(&payload) {
                Ok(v) => v,
                Err(e) => {
                    eprintln!("turret watch: {k}: not JSON ({e}); skipped");
                    continue;
                }
            };
            if args.json {
                let line = serde_json::json!({"key": k, "value": value});
                writeln!(out, "{line}")?;
            }
            let ended = view.take(&k, value);
            if ended {
                if !args.json {
                    view.draw(&mut out, tty)?;
                }
                break;
            }
        }
        if !args.json && last_draw.elapsed() >= Duration::from_millis(250) && got_any {
            last_draw = Instant::now();
            view.draw(&mut out, tty)?;
        }
    }
    out.flush()?;
    drop(sub);
    let _ = session.close().wait();
    Ok(())
}

/// What the view keeps: the newest status, the last second of loop samples, the last events.
#[derive(Debug, Default)]
struct View {
    status: Option<StatusMsg>,
    /// (t_s, e1, e2, alpha-hat) over the last second of model time.
    window: VecDeque<(f64, f64, f64, f64)>,
    events: VecDeque<EventMsg>,
    event_count: u64,
    redraws: u64,
}

impl View {
    /// Returns true when the run has ended (a final status).
    fn take(&mut self, key: &str, value: serde_json::Value) -> bool {
        if key.ends_with("/loop") {
            if let Ok(m) = serde_json::from_value::<LoopMsg>(value) {
                self.window.push_back((m.t_s, m.e1_rad, m.e2_rad, m.alpha_hat));
                while self.window.front().is_some_and(|w| w.0 <= m.t_s - 1.0) {
                    self.window.pop_front();
                }
            }
        } else if key.ends_with("/status") {
            if let Ok(s) = serde_json::from_value::<StatusMsg>(value) {
                let ended = s.state != "running";
                self.status = Some(s);
                return ended;
            }
        } else if key.ends_with("/events")
            && let Ok(e) = serde_json::from_value::<EventMsg>(value)
        {
            self.event_count += 1;
            self.events.push_back(e);
            if self.events.len() > 5 {
                self.events.pop_front();
            }
        }
        false
    }

    fn draw(&mut self, out: &mut impl std::io::Write, tty: bool) -> std::io::Result<()> {
        self.redraws += 1;
        let mut text = String::new();
        let us = |v: Option<u64>| v.map_or("-".to_string(), |ns| format!("{:.1} us", ns as f64 / 1e3));
        match &self.status {
            Some(s) => {
                text.push_str(&format!(
                    "turret: t {:.1} s  cycles {}/{}  misses {}  wake p99 {}  alpha-hat {}  [{}]\n",
                    s.t_s,
                    s.cycles,
                    s.total_cycles,
                    s.deadline_misses,
                    us(s.wake_p99_ns),
                    s.alpha_hat.map_or("-".to_string(), |a| format!("{a:.4}")),
                    s.state
                ));
                text.push_str(&format!(
                    "wake-up latency, last second: p50 {}  p99 {}  max {}\n",
                    us(s.wake_p50_ns),
                    us(s.wake_p99_ns),
                    us(s.wake_max_ns)
                ));
            }
            None => text.push_str("turret: waiting for the bridge's status\n"),
        }
        for (name, pick) in [("e1 (rad)", 1usize), ("e2 (rad)", 2), ("alpha-hat", 3)] {
            let vals: Vec<f64> = self.window.iter().map(|w| [w.0, w.1, w.2, w.3][pick]).collect();
            match (vals.last(), range(&vals)) {
                (Some(last), Some((lo, hi))) => text
                    .push_str(&format!("{name:<10} {last:>12.5}   [{lo:.5} .. {hi:.5}]  {}\n", sparkline(&vals, 40))),
                _ => text.push_str(&format!("{name:<10} -\n")),
            }
        }
        text.push_str(&format!("events: {}\n", self.event_count));
        for e in &self.events {
            text.push_str(&format!("  t {:.3} s  {} {}: {}\n", e.t_s, e.process, e.kind, e.detail));
        }
        if tty {
            // Clear and redraw in place.
            write!(out, "\x1b[H\x1b[2J{text}")?;
        } else {
            writeln!(out, "{text}--")?;
        }
        out.flush()
    }
}

fn range(v: &[f64]) -> Option<(f64, f64)> {
    let finite = v.iter().copied().filter(|x| x.is_finite());
    finite.fold(None, |acc, x| Some(acc.map_or((x, x), |(lo, hi): (f64, f64)| (lo.min(x), hi.max(x)))))
}

/// The values (decimated to `width` points) as block characters between their min and max.
fn sparkline(v: &[f64], width: usize) -> String {
    const BARS: [char; 8] = ['▁', '▂', '▃', '▄', '▅', '▆', '▇', '█'];
    let Some((lo, hi)) = range(v) else { return String::new() };
    let n = v.len().min(width).max(1);
    (0..n)
        .map(|i| {
            let x = v[i * v.len() / n];
            if !x.is_finite() {
                return ' ';
            }
            let f = if hi > lo { (x - lo) / (hi - lo) } else { 0.5 };
            BARS[((f * 7.0).round() as usize).min(7)]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sparkline_spans_min_to_max() {
        assert_eq!(sparkline(&[0.0, 1.0], 2), "▁█");
        assert_eq!(sparkline(&[], 10), "");
        assert_eq!(range(&[f64::NAN, 2.0, -1.0]), Some((-1.0, 2.0)));
    }

    #[test]
    fn a_final_status_ends_the_view() {
        let mut v = View::default();
        let running = serde_json::to_value(StatusMsg { state: "running".into(), ..Default::default() }).unwrap();
        assert!(!v.take("turret/p/status", running));
        let done =
            serde_json::to_value(StatusMsg { state: "controller: completed".into(), ..Default::default() }).unwrap();
        assert!(v.take("turret/p/status", done));
        let mut buf = Vec::new();
        v.draw(&mut buf, false).unwrap();
        assert!(String::from_utf8(buf).unwrap().contains("controller: completed"));
    }
}
