//! What a run records: per-cycle records, latency histograms and their interval logs, trace and summary.
