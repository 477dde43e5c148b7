#!/usr/bin/env python3
"""Independent reader for turret's *.hlog files: PyPI's `hdrhistogram` package (HistogramLogReader).

Reads every interval of an HdrHistogram interval log (V2 + DEFLATE, base64), sums them, and prints one JSON
object: intervals, count, min, max, the percentiles turret reports, and the recorded buckets as
[highest equivalent value, count] pairs. The Rust test tests/report/hlog_python.rs compares this with what
`turret report` and the hdrhistogram crate computed.

Percentiles follow this package's convention (target count = round(p * N)); the Rust crate uses ceil(p * N),
so the two agree exactly whenever p * N is a whole number.

Usage: check_hlog.py FILE.hlog   (exit 1 with a message if the file cannot be read)
"""
import json
import sys

try:
    from hdrh.histogram import HdrHistogram
    from hdrh.log import HistogramLogReader
except ImportError as e:  # the caller must see this as a failure, not a skip
    print(f"check_hlog.py: the `hdrhistogram` package is missing ({e}): pip install hdrhistogram", file=sys.stderr)
    sys.exit(3)


def main():
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    path = sys.argv[1]
    # Same range and precision as turret's logs: 1 ns .. 10 s, 3 significant digits.
    total = HdrHistogram(1, 10_000_000_000, 3)
    reader = HistogramLogReader(path, total)
    intervals = 0
    tags = set()
    while True:
        h = reader.get_next_interval_histogram()
        if h is None:
            break
        intervals += 1
        if h.get_tag():
            tags.add(h.get_tag())
        total.add(h)
    reader.close()
    if intervals == 0:
        print(f"check_hlog.py: {path}: no interval histogram could be read", file=sys.stderr)
        return 1
    pct = {"p50": 50.0, "p90": 90.0, "p99": 99.0, "p999": 99.9, "p9999": 99.99}
    out = {
        "intervals": intervals,
        "tags": sorted(tags),
        "count": total.get_total_count(),
        "min": total.get_min_value(),
        "max": total.get_max_value(),
        **{k: total.get_value_at_percentile(p) for k, p in pct.items()},
        "buckets": [[it.value_iterated_to, it.count_at_value_iterated_to] for it in total.get_recorded_iterator()],
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
