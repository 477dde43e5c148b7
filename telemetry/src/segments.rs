//! Where a run's growing files lie on disk: one `trace.csv` (`inputs.bin`, `wake_latency.hlog`, ...), or
//! (with rotation, `run.trace_rotate_kib` / `run.trace_rotate_s`) segments `trace-000000.csv`,
//! `trace-000001.csv`, ... beside where `trace.csv` would be, each a whole file of its kind (header, then whole
//! rows or records), in cycle order by their index. With `run.trace_keep_segments` = K the writer deletes the
//! oldest beyond K, so the first one left may have an index above 0. Every reader (report, export, replay, the
//! live tails) lists them through [`trace_files`] (any of these paths, not only the trace's).

use std::io;
use std::path::{Path, PathBuf};

/// The stem of `trace.csv` (or of another path: `inputs.bin`, `wake_latency.hlog`), for its segments' names.
fn stem_of(trace_path: &Path) -> &str {
    trace_path.file_stem().and_then(|s| s.to_str()).unwrap_or("trace")
}

/// The extension of `trace.csv` (`csv`; `bin`, `hlog` for the other growing files).
fn ext_of(trace_path: &Path) -> &str {
    trace_path.extension().and_then(|s| s.to_str()).unwrap_or("csv")
}

/// The file name of segment `index` of the file at `trace_path` (`trace.csv` -> `trace-000042.csv`,
/// `inputs.bin` -> `inputs-000042.bin`).
pub fn segment_name(trace_path: &Path, index: u64) -> String {
    format!("{}-{index:06}.{}", stem_of(trace_path), ext_of(trace_path))
}

/// The path of segment `index`, beside `trace_path`.
pub fn segment_path(trace_path: &Path, index: u64) -> PathBuf {
    trace_path.with_file_name(segment_name(trace_path, index))
}

/// Deletes the segments of the file at `trace_path` that fall out of the `keep` newest (0: keep all) as
/// segment `new` starts after segment `previous`: every one kept up to `previous` and no longer (indices may
/// jump). One already gone is not an error; another failure names the file.
pub fn delete_beyond_keep(trace_path: &Path, previous: u64, new: u64, keep: u64) -> io::Result<()> {
    if keep == 0 {
        return Ok(());
    }
    for old in (previous + 1).saturating_sub(keep)..(new + 1).saturating_sub(keep) {
        let old = segment_path(trace_path, old);
        match std::fs::remove_file(&old) {
            Err(e) if e.kind() != io::ErrorKind::NotFound => {
                return Err(io::Error::new(e.kind(), format!("cannot remove {}: {e}", old.display())));
            }
            _ => {}
        }
    }
    Ok(())
}

/// The index of a segment of the trace at `trace_path`, if `name` is one (`trace-<digits>.csv`).
pub fn segment_index(trace_path: &Path, name: &str) -> Option<u64> {
    let digits = name
        .strip_prefix(stem_of(trace_path))?
        .strip_prefix('-')?
        .strip_suffix(ext_of(trace_path))?
        .strip_suffix('.')?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

/// Whether `name` is `trace.csv` or one of its segments: a run file (`--overwrite` replaces it).
pub fn is_trace_file(name: &str) -> bool {
    let trace = Path::new("trace.csv");
    name == "trace.csv" || segment_index(trace, name).is_some()
}

/// Whether `name` is `inputs.bin` or one of its segments (`inputs-000003.bin`): a run file too.
pub fn is_inputs_file(name: &str) -> bool {
    name == "inputs.bin" || segment_index(Path::new("inputs.bin"), name).is_some()
}

/// The files of one trace, in order.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TraceFiles {
    /// Paths in cycle order (one: `trace.csv`, unrotated).
    pub files: Vec<PathBuf>,
    /// Segment index of each file (None: the unrotated `trace.csv`).
    pub indices: Vec<Option<u64>>,
}

impl TraceFiles {
    /// Whether the trace is cut into segments (`trace-NNNNNN.csv`) rather than one `trace.csv`.
    pub fn rotated(&self) -> bool {
        self.indices.first().is_some_and(Option::is_some)
    }

    /// Segments missing before the first one left (deleted by `run.trace_keep_segments`).
    pub fn dropped_before(&self) -> u64 {
        self.indices.first().copied().flatten().unwrap_or(0)
    }

    /// Segment indices missing between the first and the last one found (deleted by hand?).
    pub fn holes(&self) -> Vec<u64> {
        let idx: Vec<u64> = self.indices.iter().copied().flatten().collect();
        idx.windows(2).flat_map(|w| w[0] + 1..w[1]).collect()
    }

    /// The name a reader gives a file in its messages (`trace.csv`, `trace-000003.csv`).
    pub fn name(&self, i: usize) -> String {
        self.files[i].file_name().map_or_else(|| "trace.csv".to_string(), |n| n.to_string_lossy().into_owned())
    }
}

/// The segments of the trace at `trace_path`, sorted by index (empty when there are none).
pub fn segments(trace_path: &Path) -> io::Result<Vec<(u64, PathBuf)>> {
    let dir = match trace_path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e),
    };
    let mut found = Vec::new();
    for e in entries {
        let e = e?;
        if let Some(i) = e.file_name().to_str().and_then(|n| segment_index(trace_path, n)) {
            found.push((i, e.path()));
        }
    }
    found.sort();
    Ok(found)
}

/// The files of the trace at `trace_path` (`.../trace.csv`): that file if it exists, else its segments; None
/// when there is neither (no trace).
pub fn trace_files(trace_path: &Path) -> io::Result<Option<TraceFiles>> {
    if trace_path.is_file() {
        return Ok(Some(TraceFiles { files: vec![trace_path.to_path_buf()], indices: vec![None] }));
    }
    let segs = segments(trace_path)?;
    if segs.is_empty() {
        return Ok(None);
    }
    let (indices, files) = segs.into_iter().map(|(i, p)| (Some(i), p)).unzip();
    Ok(Some(TraceFiles { files, indices }))
}

/// Removes `trace_path` and its segments (a new trace replaces an earlier run's, whatever its layout).
pub fn remove_trace(trace_path: &Path) -> io::Result<()> {
    let mut paths: Vec<PathBuf> = segments(trace_path)?.into_iter().map(|(_, p)| p).collect();
    paths.push(trace_path.to_path_buf());
    for p in paths {
        match std::fs::remove_file(&p) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(io::Error::new(e.kind(), format!("cannot remove {}: {e}", p.display()))),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back_and_nothing_else_parses() {
        let t = Path::new("/r/trace.csv");
        assert_eq!(segment_name(t, 42), "trace-000042.csv");
        assert_eq!(segment_path(t, 3), Path::new("/r/trace-000003.csv"));
        assert_eq!(segment_index(t, "trace-000042.csv"), Some(42));
        assert_eq!(segment_index(t, "trace-1234567.csv"), Some(1_234_567));
        for not in ["trace.csv", "trace-.csv", "trace-12a.csv", "trace-12.csv.tmp", "other-000001.csv", "trace-+1.csv"]
        {
            assert_eq!(segment_index(t, not), None, "{not}");
        }
        assert!(is_trace_file("trace.csv") && is_trace_file("trace-000000.csv") && !is_trace_file("trace.svg"));
        assert!(is_inputs_file("inputs.bin") && is_inputs_file("inputs-000007.bin") && !is_inputs_file("inputs-7.csv"));
        let h = Path::new("/r/wake_latency.hlog");
        assert_eq!(segment_name(h, 3), "wake_latency-000003.hlog");
        assert_eq!(segment_index(h, "wake_latency-000003.hlog"), Some(3));
        assert_eq!(segment_index(h, "wake_latency-000003.csv"), None);
    }

    #[test]
    fn lists_the_single_file_or_the_segments_in_index_order() {
        let dir = std::env::temp_dir().join(format!("turret-segments-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let t = dir.join("trace.csv");
        assert_eq!(trace_files(&t).unwrap(), None);
        for i in [10, 2, 3] {
            std::fs::write(segment_path(&t, i), "x").unwrap();
        }
        let f = trace_files(&t).unwrap().unwrap();
        assert_eq!(f.indices, [Some(2), Some(3), Some(10)]);
        assert!(f.rotated());
        assert_eq!((f.dropped_before(), f.holes()), (2, vec![4, 5, 6, 7, 8, 9]));
        assert_eq!(f.name(2), "trace-000010.csv");
        std::fs::write(&t, "x").unwrap();
        let f = trace_files(&t).unwrap().unwrap();
        assert_eq!((f.files.clone(), f.rotated()), (vec![t.clone()], false));
        remove_trace(&t).unwrap();
        assert_eq!(trace_files(&t).unwrap(), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
