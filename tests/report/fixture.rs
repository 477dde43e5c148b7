//! Synthetic run directories with known values for the `turret report` tests (the other modules of this
//! binary), written the way the RT binaries write them: TraceWriter, hdrhistogram interval logs (V2 + DEFLATE,
//! 1 s intervals, tag = metric), ProcessStatus JSON, config.toml.

use hdrhistogram::Histogram;
use hdrhistogram::serialization::V2DeflateSerializer;
use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, SystemTime, UNIX_EPOCH};
use turret_config::Config;
use turret_telemetry::{FaultEvent, ProcessStatus, RtSettings, TraceRow, TraceWriter, flags};

pub const CYCLES: u64 = 2000;
pub const PERIOD_NS: u64 = 1_000_000;
/// Cycles whose response exceeds the period (deadline misses), with their response.
pub const MISSES: [(u64, u64); 2] = [(700, 1_310_000), (1500, 1_200_000)];
pub const STALE: [u64; 3] = [10, 11, 12];

/// The turret binary: target/release or target/debug, whichever is newer.
pub fn turret() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root").to_path_buf();
    let target = std::env::var_os("CARGO_TARGET_DIR").map(PathBuf::from).unwrap_or_else(|| root.join("target"));
    let target = if target.is_absolute() { target } else { root.join(target) };
    let candidates: Vec<PathBuf> =
        ["release", "debug"].iter().map(|p| target.join(p).join("turret")).filter(|p| p.is_file()).collect();
    candidates
        .into_iter()
        .max_by_key(|p| std::fs::metadata(p).and_then(|m| m.modified()).unwrap_or(UNIX_EPOCH))
        .unwrap_or_else(|| {
            panic!("no turret binary under {}: build it with `cargo build --release -p turret-tools`", target.display())
        })
}

#[derive(Debug)]
pub struct Out {
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
}

pub fn turret_report(args: &[&str]) -> Out {
    let o = Command::new(turret()).arg("report").args(args).output().expect("spawn turret");
    Out {
        code: o.status.code(),
        stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
    }
}

/// A fresh directory under the temp dir (removed by the caller's [`Dir`] guard).
#[derive(Debug)]
pub struct Dir(pub PathBuf);

impl Dir {
    pub fn new(name: &str) -> Dir {
        let t = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos());
        let p = std::env::temp_dir().join("turret-report-tests").join(format!("{name}-{}-{t}", std::process::id()));
        std::fs::create_dir_all(&p).expect("create test dir");
        Dir(p)
    }
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("test files kept in {}", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Writes `intervals` (one Vec of values per 1 s interval) as DIR/<metric>.hlog; returns the merged histogram.
pub fn write_hlog(dir: &Path, metric: &str, intervals: &[Vec<u64>]) -> Histogram<u64> {
    let mut merged = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3).unwrap();
    let mut buf = Vec::new();
    let start = UNIX_EPOCH + Duration::from_secs(1_750_000_000);
    {
        let mut ser = V2DeflateSerializer::new();
        let mut w = IntervalLogWriterBuilder::new()
            .add_comment(&format!("turret test fixture: {metric}, ns"))
            .with_start_time(start)
            .with_base_time(start)
            .begin_log_with(&mut buf, &mut ser)
            .unwrap();
        for (i, values) in intervals.iter().enumerate() {
            let mut h = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3).unwrap();
            for &v in values {
                h.record(v).unwrap();
            }
            merged.add(&h).unwrap();
            w.write_histogram(&h, Duration::from_secs(i as u64), Duration::from_secs(1), Tag::new(metric)).unwrap();
        }
    }
    std::fs::write(dir.join(format!("{metric}.hlog")), buf).unwrap();
    merged
}

pub fn response_ns(cycle: u64) -> u64 {
    MISSES.iter().find(|(c, _)| *c == cycle).map_or(500_000 + (cycle % 100) * 100, |(_, r)| *r)
}

pub fn trace_row(k: u64) -> TraceRow {
    let t = k as f64 * 1e-3;
    let mut flags_k = flags::GAIN_CAPPED;
    if MISSES.iter().any(|(c, _)| *c == k) {
        flags_k |= flags::DEADLINE_MISS;
    }
    if STALE.contains(&k) {
        flags_k |= flags::STALE_INPUT;
    }
    TraceRow {
        t_s: t,
        x: [0.5 * (-5.0 * t).exp(), 0.0, -0.2 * (-5.0 * t).exp(), 0.0],
        theta_hat_rad: [1.0 - 0.5 * (-5.0 * t).exp(), 0.2],
        u_v: [100.0 * (-t).exp(), -50.0],
        alpha_hat: 10.0 * t,
        cycle: k,
        flags: flags_k,
        wake_latency_ns: Some(1 + k % 1000),
        compute_ns: Some(3000),
        response_ns: Some(response_ns(k)),
        state_age_ns: Some(500_000),
        round_trip_ns: Some(510_000),
        plant_wake_ns: Some(20_000),
        ..Default::default()
    }
}

/// A complete synthetic `turret run` directory; returns the merged histograms written per metric.
pub fn synthetic_run(dir: &Path, wake_scale: u64) -> BTreeMap<String, Histogram<u64>> {
    let mut config = Config::default();
    config.run.duration_s = CYCLES as f64 * PERIOD_NS as f64 * 1e-9;
    std::fs::write(dir.join("config.toml"), config.to_toml_string()).unwrap();

    let mut w = TraceWriter::new(std::fs::File::create(dir.join("trace.csv")).unwrap()).unwrap();
    for k in 0..CYCLES {
        w.write(&trace_row(k)).unwrap();
    }
    w.flush().unwrap();

    let mut hists = BTreeMap::new();
    // wake_latency: 1..=1000 ns in the first second, 1001..=2000 in the second; all below 2048 ns, where a
    // 3-digit HdrHistogram is exact, so the percentiles are known exactly.
    let first: Vec<u64> = (1..=1000).map(|v| v * wake_scale).collect();
    let second: Vec<u64> = (1001..=2000).map(|v| v * wake_scale).collect();
    hists.insert("wake_latency".to_string(), write_hlog(dir, "wake_latency", &[first, second]));
    let per_second = |f: &dyn Fn(u64) -> u64| -> Vec<Vec<u64>> {
        (0..2).map(|s| (s * 1000..(s + 1) * 1000).map(f).collect()).collect()
    };
    for (metric, f) in [
        ("compute_time", &(|_k: u64| 3000u64) as &dyn Fn(u64) -> u64),
        ("response_time", &response_ns),
        ("state_age", &|_k| 500_000),
        ("round_trip", &|_k| 510_000),
        ("plant_wake_latency", &|_k| 20_000),
    ] {
        hists.insert(metric.to_string(), write_hlog(dir, metric, &per_second(f)));
    }

    let rt_ctrl = RtSettings {
        policy: "SCHED_FIFO".into(),
        priority: 80,
        cpu: Some(1),
        mlockall: true,
        cpu_dma_latency: false,
        failures: vec!["cpu_dma_latency: cannot open /dev/cpu_dma_latency (EACCES)".into()],
        preempt_model: "voluntary".into(),
        preempt_source: "boot log (Dynamic Preempt)".into(),
    };
    let controller = ProcessStatus {
        process: "controller".into(),
        mode: "run".into(),
        rt: rt_ctrl,
        cycles: CYCLES,
        counters: [("deadline_misses", 2u64), ("stale_inputs", 3), ("lost_records", 0)]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
        faults: vec![FaultEvent { t_s: 0.7, cycle: 700, kind: "overrun".into(), detail: "1.31 ms".into() }],
        exit: "completed".into(),
    };
    let plant = ProcessStatus {
        process: "plant".into(),
        mode: "run".into(),
        rt: RtSettings {
            policy: "SCHED_FIFO".into(),
            priority: 70,
            cpu: Some(0),
            mlockall: true,
            ..Default::default()
        },
        cycles: CYCLES + 1,
        counters: [("deadline_misses", 2u64)].into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
        faults: vec![],
        exit: "completed".into(),
    };
    for s in [controller, plant] {
        let name = format!("{}-status.json", s.process);
        std::fs::write(dir.join(name), serde_json::to_string_pretty(&s).unwrap()).unwrap();
    }
    hists
}

pub fn read_json(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("not JSON ({e}):\n{text}"))
}
