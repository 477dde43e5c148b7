//! (b) A real run of the system: plant-emu first, then controller, on one output directory with a unique
//! service prefix, as `turret run` does; then its interval logs (merged over the run) and status files.

use anyhow::{Context, bail};
use hdrhistogram::Histogram;
use hdrhistogram::serialization::Deserializer;
use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use turret_telemetry::{ProcessStatus, status_file_name};

/// hlog stems of the contract (docs/design.md section 4), controller's then plant's.
pub const METRICS: [&str; 6] = turret_telemetry::metrics::NAMES;

#[derive(Debug)]
pub struct SystemResult {
    pub dir: PathBuf,
    pub metrics: BTreeMap<&'static str, Result<Histogram<u64>, String>>,
    pub controller: Result<ProcessStatus, String>,
    pub plant: Result<ProcessStatus, String>,
    pub controller_exit: Option<ExitStatus>,
    pub plant_exit: Option<ExitStatus>,
}

/// Where `controller` and `plant-emu` are: next to this executable (cargo puts a workspace's binaries in one
/// directory), as `turret run` finds them.
pub fn binaries() -> anyhow::Result<(PathBuf, PathBuf)> {
    let exe = std::env::current_exe().context("cannot locate the loop-bench executable")?;
    let dir = exe.parent().context("the loop-bench executable has no parent directory")?;
    let find = |name: &str| -> anyhow::Result<PathBuf> {
        let p = dir.join(name);
        if p.is_file() {
            Ok(p)
        } else {
            bail!(
                "`{name}` not found next to loop-bench in {}: build with cargo build --release --workspace --bins",
                dir.display()
            )
        }
    };
    Ok((find("controller")?, find("plant-emu")?))
}

fn spawn(bin: &Path, config: &Path, dir: &Path, prefix: &str, duration_s: u64) -> std::io::Result<Child> {
    Command::new(bin)
        .arg("--config")
        .arg(config)
        .arg("--out")
        .arg(dir)
        .arg("--service-prefix")
        .arg(prefix)
        .arg("--duration-s")
        .arg(duration_s.to_string())
        .stdin(Stdio::null())
        .spawn()
}

fn wait_until(child: &mut Child, deadline: Instant) -> Option<ExitStatus> {
    loop {
        match child.try_wait() {
            Ok(Some(st)) => return Some(st),
            Ok(None) if Instant::now() < deadline && !turret_rt::signal::stop_requested() => {
                std::thread::sleep(Duration::from_millis(20))
            }
            _ => return None,
        }
    }
}

/// SIGTERM, 5 s grace, then SIGKILL.
fn stop(child: &mut Child) -> Option<ExitStatus> {
    if let Ok(Some(st)) = child.try_wait() {
        return Some(st);
    }
    let _ = kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM);
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        match child.try_wait() {
            Ok(Some(st)) => return Some(st),
            Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(20)),
            _ => {
                let _ = child.kill();
                return child.wait().ok();
            }
        }
    }
}

/// Runs the pair for `duration_s` with the effective config already written to `config`.
pub fn run(config: &Path, dir: &Path, prefix: &str, duration_s: u64) -> anyhow::Result<SystemResult> {
    let (controller_bin, plant_bin) = binaries()?;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut plant = spawn(&plant_bin, config, dir, prefix, duration_s)
        .with_context(|| format!("cannot start {}", plant_bin.display()))?;
    let mut controller = match spawn(&controller_bin, config, dir, prefix, duration_s) {
        Ok(c) => c,
        Err(e) => {
            stop(&mut plant);
            return Err(e).with_context(|| format!("cannot start {}", controller_bin.display()));
        }
    };
    // Connection (5 s at most), the run, and the flush.
    let deadline = Instant::now() + Duration::from_secs(duration_s + 20);
    let controller_exit = wait_until(&mut controller, deadline).or_else(|| stop(&mut controller));
    // The plant stops on END_OF_RUN within a period or two.
    let plant_exit = wait_until(&mut plant, Instant::now() + Duration::from_secs(3)).or_else(|| stop(&mut plant));

    let metrics = METRICS.iter().map(|m| (*m, read_hlog(&dir.join(format!("{m}.hlog"))))).collect();
    Ok(SystemResult {
        dir: dir.to_path_buf(),
        metrics,
        controller: read_status(dir, "controller"),
        plant: read_status(dir, "plant"),
        controller_exit,
        plant_exit,
    })
}

fn read_status(dir: &Path, process: &str) -> Result<ProcessStatus, String> {
    let path = dir.join(status_file_name(process));
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

/// All intervals of one interval log, added up.
pub fn read_hlog(path: &Path) -> Result<Histogram<u64>, String> {
    use base64::Engine as _;
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut total = turret_rt::hlog::new_histogram();
    let mut de = Deserializer::new();
    let mut intervals = 0;
    for entry in IntervalLogIterator::new(&bytes) {
        let entry = entry.map_err(|e| format!("{}: unreadable interval log ({e:?})", path.display()))?;
        if let LogEntry::Interval(iv) = entry {
            let raw = base64::engine::general_purpose::STANDARD
                .decode(iv.encoded_histogram().trim())
                .map_err(|e| format!("{}: interval is not base64 ({e})", path.display()))?;
            let h: Histogram<u64> =
                de.deserialize(&mut &raw[..]).map_err(|e| format!("{}: bad histogram ({e:?})", path.display()))?;
            total.add(&h).map_err(|e| format!("{}: interval out of bounds ({e:?})", path.display()))?;
            intervals += 1;
        }
    }
    if intervals == 0 {
        return Err(format!("{}: no interval in the log", path.display()));
    }
    Ok(total)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::SystemTime;

    #[test]
    fn reads_back_what_the_rt_writer_wrote() {
        let dir = std::env::temp_dir().join(format!("loop-bench-hlog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut storage = turret_rt::hlog::HlogStorage::create(&dir, &["round_trip"]).unwrap();
        {
            let mut set = storage.begin(SystemTime::now(), 0).unwrap();
            for i in 0..2500u64 {
                set.record(0, i * 1_000_000, 500_000 + i).unwrap();
            }
            set.finish(2_500_000_000).unwrap();
        }
        storage.flush().unwrap();
        let h = read_hlog(&dir.join("round_trip.hlog")).unwrap();
        assert_eq!(h.len(), 2500);
        assert!(h.min() >= 499_000 && h.max() <= 503_500, "{} {}", h.min(), h.max());
        assert!(read_hlog(&dir.join("missing.hlog")).is_err());
        std::fs::write(dir.join("empty.hlog"), "#[StartTime: 0.0]\n").unwrap();
        assert!(read_hlog(&dir.join("empty.hlog")).unwrap_err().contains("no interval"));
        std::fs::remove_dir_all(&dir).ok();
    }
}
