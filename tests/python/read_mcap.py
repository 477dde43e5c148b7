"""Reads a turret MCAP file with PyPI's `mcap` package (independent of the Rust writer) and compares it with
the run's trace.csv: per-topic message counts, every /loop and /timing value against its trace row (same
cycle), log times on the grid k*T, encodings and compression. Prints one JSON object.

usage: read_mcap.py FILE.mcap RUN_DIR/trace.csv PERIOD_NS
"""
import json
import sys

from mcap.reader import make_reader

mcap_path, trace_path, period_ns = sys.argv[1], sys.argv[2], int(sys.argv[3])

rows = {}
with open(trace_path) as f:
    header = f.readline().strip().split(",")
    for line in f:
        cols = line.rstrip("\n").split(",")
        if len(cols) != len(header):
            continue
        row = dict(zip(header, cols))
        rows[int(row["cycle"])] = row

LOOP = {"e1_rad": "e1", "e1dot_rad_s": "e1dot", "e2_rad": "e2", "e2dot_rad_s": "e2dot",
        "theta_hat1_rad": "theta_hat1", "theta_hat2_rad": "theta_hat2", "u_m_v": "u_m", "u_c_v": "u_c",
        "alpha_hat": "alpha_hat", "t_s": "t"}
TIMING = ["wake_latency_ns", "compute_ns", "response_ns", "state_age_ns", "round_trip_ns", "plant_wake_ns"]

counts, mismatches, off_grid = {}, [], 0
encodings, events = {}, []
with open(mcap_path, "rb") as f:
    reader = make_reader(f)
    summary = reader.get_summary()
    compression = sorted({ci.compression for ci in summary.chunk_indexes})
    metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    for schema, channel, message in reader.iter_messages():
        topic = channel.topic
        counts[topic] = counts.get(topic, 0) + 1
        encodings[topic] = [schema.name, schema.encoding, channel.message_encoding]
        msg = json.loads(message.data)
        if topic in ("/loop", "/timing", "/plant"):
            row = rows.get(msg["cycle"])
            if row is None:
                mismatches.append(f"{topic} cycle {msg['cycle']}: not in the trace")
                continue
            k = round(float(row["t"]) * 1e9 / period_ns)
            if message.log_time != k * period_ns:
                off_grid += 1
        if topic == "/loop":
            for field, col in LOOP.items():
                if msg[field] != float(row[col]):
                    mismatches.append(f"/loop cycle {msg['cycle']} {field}: {msg[field]!r} != {row[col]!r}")
            if msg["flags"] != int(row["flags"]):
                mismatches.append(f"/loop cycle {msg['cycle']} flags")
        elif topic == "/timing":
            for field in TIMING:
                # An absent value is an absent key (the channel's schema has one type per field).
                want = int(row[field]) if row[field] != "" else None
                if msg.get(field) != want:
                    mismatches.append(f"/timing cycle {msg['cycle']} {field}: {msg[field]!r} != {want!r}")
        elif topic == "/events":
            events.append(msg["kind"])

print(json.dumps({
    "counts": counts,
    "trace_rows": len(rows),
    "mismatches": len(mismatches),
    "first_mismatches": mismatches[:10],
    "off_grid": off_grid,
    "encodings": encodings,
    "compression": compression,
    "metadata": sorted(metadata),
    "config_toml_has_rt": "[rt]" in metadata.get("config", {}).get("toml", ""),
    "events": events,
}))
