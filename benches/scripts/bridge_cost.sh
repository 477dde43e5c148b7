#!/usr/bin/env bash
# The bridge's cost on the loop: back-to-back `turret run`s of the same length, alternately without and with
# `turret bridge --from-start` plus a `turret watch --json` subscriber receiving every cycle over loopback,
# (the watch gives up 60 s after the run: its final status can be dropped), then the controller's wake-up latency and response time percentiles of each (from summary.json).
#
# usage: benches/scripts/bridge_cost.sh [--duration S] [--pairs N] [--out DIR]
set -euo pipefail
duration=20 pairs=2 out=/tmp/bridge-cost
while [ $# -gt 0 ]; do
    case "$1" in
        --duration) duration=$2; shift 2 ;;
        --pairs) pairs=$2; shift 2 ;;
        --out) out=$2; shift 2 ;;
        *) echo "usage: $0 [--duration S] [--pairs N] [--out DIR]" >&2; exit 2 ;;
    esac
done
cd "$(dirname "$0")/../.."
turret=target/release/turret
[ -x "$turret" ] || { echo "build first: cargo build --release --workspace --bins" >&2; exit 1; }
rm -rf "$out"; mkdir -p "$out"
port=17447
for i in $(seq 1 "$pairs"); do
    for mode in without with; do
        dir="$out/$mode-$i"
        echo "== $mode bridge, run $i ($duration s)" >&2
        if [ "$mode" = with ]; then
            mkdir -p "$dir"
            "$turret" bridge --run "$dir" --from-start --listen "tcp/127.0.0.1:$port" 2>"$out/$mode-$i.bridge.log" &
            bpid=$!
            "$turret" watch --json --connect "tcp/127.0.0.1:$port" --wait-s 60 --duration $((duration + 60)) >"$out/$mode-$i.watch.jsonl" \
                2>"$out/$mode-$i.watch.log" &
            wpid=$!
        fi
        "$turret" run --duration "$duration" --no-plots --out "$dir" >/dev/null 2>"$out/$mode-$i.run.log" || true
        if [ "$mode" = with ]; then
            wait "$bpid" || true
            wait "$wpid" || true
            echo "   received $(grep -c '/loop"' "$out/$mode-$i.watch.jsonl") loop samples" >&2
        fi
    done
done
python3 - "$out" "$pairs" <<'PY'
import json, sys
out, pairs = sys.argv[1], int(sys.argv[2])
print(f"{'run':<12} {'metric':<16} {'p50 us':>8} {'p99 us':>8} {'p99.9 us':>9} {'max us':>8} {'misses':>7}")
for i in range(1, pairs + 1):
    for mode in ("without", "with"):
        s = json.load(open(f"{out}/{mode}-{i}/summary.json"))
        for m in ("wake_latency", "response_time"):
            x = s["metrics"][m]
            print(f"{mode+'-'+str(i):<12} {m:<16} {x['p50']/1e3:>8.1f} {x['p99']/1e3:>8.1f} {x['p999']/1e3:>9.1f} "
                  f"{x['max']/1e3:>8.1f} {s['deadline_misses']:>7}")
PY
