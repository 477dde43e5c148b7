#!/usr/bin/env bash
# The Foxglove bridge's cost on the loop (docs/telemetry-foxglove.md): PASSES times in turn, DURATION s
# `turret run`s without a bridge, with `turret bridge --foxglove` and no client, with the reference client
# (client.mjs) subscribed to every channel at the default 100 Hz, and at --rate-hz 1000; then the controller's
# wake-up, response and round-trip p99 from each summary.json, the bridge's and the client's CPU seconds.
#
# usage: flock /tmp/turret-rt.lock tests/foxglove/cost.sh [DURATION] [PASSES] [OUT]
#        (the RT lock: no test's pair may run meanwhile; needs `npm ci --prefix tests/foxglove`)
set -euo pipefail
duration=${1:-15} passes=${2:-2} out=${3:-/tmp/fox-cost}
cd "$(dirname "$0")/../.."
turret=target/release/turret
[ -x "$turret" ] || { echo "build first: cargo build --release --workspace --bins" >&2; exit 1; }
[ -x /usr/bin/time ] || { echo "needs /usr/bin/time (Debian package time)" >&2; exit 1; }
[ ! -e "$out" ] || { echo "$out exists: pass another OUT" >&2; exit 2; }
mkdir -p "$out"
for i in $(seq 1 "$passes"); do
  for mode in none bridge client client1k; do
    dir="$out/$mode-$i"; mkdir -p "$dir"
    pids=()
    case $mode in
      # Port 0: the server's own free port, which it prints.
      bridge|client) /usr/bin/time -o "$dir.bridge.time" -f "%U %S" "$turret" bridge --run "$dir" --foxglove 127.0.0.1:0 2>"$dir.bridge.log" & pids+=($!) ;;
      client1k) /usr/bin/time -o "$dir.bridge.time" -f "%U %S" "$turret" bridge --run "$dir" --foxglove 127.0.0.1:0 --rate-hz 1000 2>"$dir.bridge.log" & pids+=($!) ;;
    esac
    echo "$mode-$i load $(cut -d' ' -f1-3 /proc/loadavg)" >>"$out/load.txt"
    "$turret" run --duration "$duration" --no-plots --out "$dir" >/dev/null 2>"$dir.run.log" & rpid=$!
    case $mode in
      client|client1k)
        for _ in $(seq 300); do grep -q "ws://" "$dir.bridge.log" && break; sleep 0.1; done
        url=$(grep -o 'ws://[0-9.]*:[0-9]*' "$dir.bridge.log") || { echo "$mode-$i: the bridge printed no URL" >&2; exit 1; }
        /usr/bin/time -o "$dir.client.time" -f "%U %S" node tests/foxglove/client.mjs subscribe "$url" $((duration + 60)) >"$dir.client.jsonl" 2>&1 & pids+=($!) ;;
    esac
    wait "$rpid" || true
    for p in "${pids[@]}"; do wait "$p" || true; done
    echo "$mode-$i end load $(cut -d' ' -f1-3 /proc/loadavg)" >>"$out/load.txt"
  done
done
python3 - "$out" "$passes" <<'PY'
import json, sys, os
out, passes = sys.argv[1], int(sys.argv[2])
load = dict(l.split(" load ") for l in open(f"{out}/load.txt").read().splitlines() if " end " not in l)
print("run          wake p50  wake p99  resp p99  rtt p99  misses lost peer_loss  msgs  bridge_cpu client_cpu  load")
def cpu(path):
    return f"{sum(map(float, open(path).read().split()[-2:])):.2f}" if os.path.exists(path) else "-"
for i in range(1, passes + 1):
    for mode in ("none", "bridge", "client", "client1k"):
        d = f"{out}/{mode}-{i}"
        s = json.load(open(f"{d}/summary.json"))
        m = s["metrics"]
        f = lambda k, q: m[k][q] / 1e3
        pl = sum(1 for x in s["faults"] if x["kind"] == "peer_loss")
        msgs = sum(1 for _ in open(f"{d}.client.jsonl")) if os.path.exists(f"{d}.client.jsonl") else "-"
        print(f"{mode+'-'+str(i):<12} {f('wake_latency','p50'):8.1f} {f('wake_latency','p99'):9.1f} {f('response_time','p99'):9.1f} {f('round_trip','p99'):8.1f} {s['deadline_misses']:7} {s['lost_records']:4} {pl:9} {msgs!s:>6}  {cpu(d+'.bridge.time'):>10} {cpu(d+'.client.time'):>10}  {load[mode+'-'+str(i)]}")
PY
