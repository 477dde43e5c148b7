//! Percentiles of one latency distribution and the printed table.

use hdrhistogram::Histogram;
use std::fmt::Write as _;

/// p50 / p99 / p99.9 / max of one metric, ns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stat {
    pub n: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
}

impl Stat {
    /// None for an empty histogram (a part that recorded nothing has no percentiles).
    pub fn of(h: &Histogram<u64>) -> Option<Stat> {
        if h.is_empty() {
            return None;
        }
        Some(Stat {
            n: h.len(),
            p50_ns: h.value_at_quantile(0.5),
            p99_ns: h.value_at_quantile(0.99),
            p999_ns: h.value_at_quantile(0.999),
            max_ns: h.max(),
        })
    }

    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "n": self.n, "p50_ns": self.p50_ns, "p99_ns": self.p99_ns, "p999_ns": self.p999_ns, "max_ns": self.max_ns,
        })
    }
}

/// One line of the table: a part, a metric, and its percentiles or why there are none.
#[derive(Debug, Clone)]
pub struct Row {
    pub part: String,
    pub metric: String,
    pub stat: Result<Stat, String>,
}

impl Row {
    pub fn new(part: &str, metric: &str, h: &Histogram<u64>) -> Row {
        Row {
            part: part.to_string(),
            metric: metric.to_string(),
            stat: Stat::of(h).ok_or_else(|| "no samples".to_string()),
        }
    }

    pub fn missing(part: &str, metric: &str, why: impl Into<String>) -> Row {
        Row { part: part.to_string(), metric: metric.to_string(), stat: Err(why.into()) }
    }
}

fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1000.0)
}

pub fn table(rows: &[Row]) -> String {
    let pw = rows.iter().map(|r| r.part.len()).max().unwrap_or(4).max(4);
    let mw = rows.iter().map(|r| r.metric.len()).max().unwrap_or(6).max(6);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:pw$}  {:mw$}  {:>8}  {:>9}  {:>9}  {:>9}  {:>9}",
        "part", "metric", "n", "p50 us", "p99 us", "p99.9 us", "max us"
    );
    for r in rows {
        match &r.stat {
            Ok(st) => {
                let _ = writeln!(
                    s,
                    "{:pw$}  {:mw$}  {:>8}  {:>9}  {:>9}  {:>9}  {:>9}",
                    r.part,
                    r.metric,
                    st.n,
                    us(st.p50_ns),
                    us(st.p99_ns),
                    us(st.p999_ns),
                    us(st.max_ns)
                );
            }
            Err(why) => {
                let _ = writeln!(s, "{:pw$}  {:mw$}  unavailable: {why}", r.part, r.metric);
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_known_distribution() {
        let mut h = turret_rt::hlog::new_histogram();
        for v in 1..=1000u64 {
            h.record(v * 1000).unwrap();
        }
        let s = Stat::of(&h).unwrap();
        assert_eq!(s.n, 1000);
        // 3 significant digits: within 0.1 %.
        assert!((s.p50_ns as f64 - 500_000.0).abs() <= 500.0, "{s:?}");
        assert!((s.p99_ns as f64 - 990_000.0).abs() <= 1000.0, "{s:?}");
        assert!((s.max_ns as f64 - 1_000_000.0).abs() <= 1000.0, "{s:?}");
        assert!(Stat::of(&turret_rt::hlog::new_histogram()).is_none());
    }

    #[test]
    fn table_names_missing_parts() {
        let rows = vec![Row::missing("(b) system", "round_trip", "plant-emu not built")];
        let t = table(&rows);
        assert!(t.contains("unavailable: plant-emu not built"), "{t}");
    }
}
