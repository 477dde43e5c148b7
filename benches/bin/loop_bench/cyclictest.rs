//! (d) Debian rt-tests' `cyclictest` with the controller's settings, as the kernel's own floor
//! (`apt-get install -y rt-tests`). Its histogram (1 us buckets) becomes an HdrHistogram in ns.

use anyhow::{Context, bail};
use hdrhistogram::Histogram;
use std::path::Path;
use std::process::Command;

/// Bucket range of cyclictest's histogram, us; samples above it are overflows (counted, at its max).
pub const HIST_MAX_US: u64 = 50_000;

#[derive(Debug)]
pub struct CyclictestResult {
    pub latency: Histogram<u64>,
    pub overflows: u64,
    pub command: String,
}

pub fn args(cpu: usize, priority: u8, interval_us: u64, duration_s: u64) -> Vec<String> {
    vec![
        "-m".into(),
        "-p".into(),
        priority.to_string(),
        "-a".into(),
        cpu.to_string(),
        "-t".into(),
        "1".into(),
        "-i".into(),
        interval_us.to_string(),
        "-D".into(),
        format!("{duration_s}s"),
        "-q".into(),
        "-h".into(),
        HIST_MAX_US.to_string(),
    ]
}

pub fn run(
    cpu: usize,
    priority: u8,
    interval_us: u64,
    duration_s: u64,
    log: &Path,
) -> anyhow::Result<CyclictestResult> {
    let a = args(cpu, priority, interval_us, duration_s);
    let command = format!("cyclictest {}", a.join(" "));
    let out = Command::new("cyclictest").args(&a).output().map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            anyhow::anyhow!("cyclictest not found: install Debian's rt-tests (apt-get install -y rt-tests)")
        } else {
            anyhow::anyhow!("cannot run cyclictest: {e}")
        }
    })?;
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    std::fs::write(log, &text).with_context(|| format!("cannot write {}", log.display()))?;
    if !out.status.success() {
        bail!("`{command}` failed ({}): {}", out.status, String::from_utf8_lossy(&out.stderr).trim());
    }
    let (latency, overflows) = parse(&text).with_context(|| format!("`{command}` output (in {})", log.display()))?;
    Ok(CyclictestResult { latency, overflows, command })
}

/// Parses `-q -h` output: `NNNNNN CCCCCC` bucket lines (us, count), `# Max Latencies: M`,
/// `# Histogram Overflows: O`. Overflows are recorded at the max (they are above the buckets, at most the max).
pub fn parse(text: &str) -> anyhow::Result<(Histogram<u64>, u64)> {
    let mut h = turret_rt::hlog::new_histogram();
    let (mut max_us, mut overflows) = (None, 0u64);
    for line in text.lines() {
        let line = line.trim();
        if let Some(rest) = line.strip_prefix("# Max Latencies:") {
            max_us = Some(rest.trim().parse::<u64>().with_context(|| format!("bad max line `{line}`"))?);
        } else if let Some(rest) = line.strip_prefix("# Histogram Overflows:") {
            overflows = rest.trim().parse::<u64>().with_context(|| format!("bad overflow line `{line}`"))?;
        } else if !line.starts_with('#') && !line.is_empty() {
            let mut cols = line.split_whitespace();
            let (Some(us), Some(count)) = (cols.next(), cols.next()) else { continue };
            let (Ok(us), Ok(count)) = (us.parse::<u64>(), count.parse::<u64>()) else { continue };
            if count > 0 {
                // Bucket u holds latencies in [u, u+1) us; record mid-bucket.
                h.saturating_record_n(us * 1000 + 500, count);
            }
        }
    }
    let Some(max_us) = max_us else { bail!("no `# Max Latencies:` line (was -q -h given?)") };
    if overflows > 0 {
        h.saturating_record_n(max_us * 1000, overflows);
    }
    if h.is_empty() {
        bail!("empty histogram");
    }
    Ok((h, overflows))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_histogram_and_overflows() {
        let text = "# /dev/cpu_dma_latency set to 0us\n# Histogram\n000010 000003\n000011 000001\n000012 000000\n\
                    # Total: 000000005\n# Min Latencies: 00010\n# Avg Latencies: 00012\n# Max Latencies: 01146\n\
                    # Histogram Overflows: 00001\n# Histogram Overflow at cycle number:\n# Thread 0: 00273\n";
        let (h, o) = parse(text).unwrap();
        assert_eq!(o, 1);
        assert_eq!(h.len(), 5);
        assert!((10_000..11_000).contains(&h.value_at_quantile(0.5)));
        assert!(h.max() >= 1_145_000);
        assert!(parse("# Histogram\n").is_err());
    }
}
