#!/usr/bin/env bash
# docs/figures/foxglove-live.png, end to end: a live `turret run`, served by `turret bridge --foxglove`, shown
# in the Lichtblick web app (the open-source fork of Foxglove Studio, built by build-app.sh) in Debian's
# headless Chromium driven by playwright-core (shoot.mjs), with docs/foxglove-layout.json imported through the
# app's own Layouts tab. Not part of .ci/run: the app build takes minutes (build-app.sh).
#
# Writes OUT/foxglove-live.png and OUT/foxglove-live-alerts.png (the app's Alerts tab: what it says about the
# connection and the channels), and the logs of the run, the bridge and the browser into OUT/logs.
# Needs: the release binaries (cargo build --release --workspace --bins), DEST/www (build-app.sh),
# deploy/foxglove/node_modules (npm ci --prefix deploy/foxglove), /usr/bin/chromium (apt-get install chromium).
# usage: deploy/foxglove/screenshot.sh [RUN_SECONDS]   (default 60; DEST=target/foxglove, OUT=DEST/shot)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
DEST=${DEST:-$repo/target/foxglove}
OUT=${OUT:-$DEST/shot}
DURATION=${1:-60}
HTTP_PORT=${HTTP_PORT:-8080}
WS_PORT=${WS_PORT:-8765}
bin=$repo/target/release
RUN=$OUT/run-$(date -u +%Y%m%dT%H%M%SZ)
mkdir -p "$OUT/logs"

test -x "$bin/turret" || { echo "no $bin/turret: cargo build --release --workspace --bins" >&2; exit 1; }
test -f "$DEST/www/index.html" || { echo "no built app in $DEST/www: deploy/foxglove/build-app.sh" >&2; exit 1; }
test -d "$here/node_modules/playwright-core" || { echo "npm ci --prefix deploy/foxglove first" >&2; exit 1; }
cp "$repo/docs/foxglove-layout.json" "$DEST/www/foxglove-layout.json"
for port in "$HTTP_PORT" "$WS_PORT"; do
  if ss -ltn | grep -q "127.0.0.1:$port "; then echo "port $port is in use" >&2; exit 1; fi
done

PIDS=()
cleanup() {
  # only what this script started, by pid
  for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done
  if [ -n "${RUN_PID:-}" ] && kill -0 "$RUN_PID" 2>/dev/null; then
    kill -INT "$RUN_PID" 2>/dev/null || true   # turret forwards SIGINT; both processes stop cleanly
    wait "$RUN_PID" 2>/dev/null || true
  fi
}
trap cleanup EXIT

# the app as static files, the run, its bridge
PY=$(python3 -c 'import sys; print(sys.executable)')
(cd "$DEST/www" && exec "$PY" -m http.server "$HTTP_PORT" --bind 127.0.0.1) > "$OUT/logs/http.log" 2>&1 &
PIDS+=($!)
"$bin/turret" run --duration "$DURATION" --out "$RUN" > "$OUT/logs/run.log" 2>&1 &
RUN_PID=$!
"$bin/turret" bridge --run "$RUN" --foxglove "127.0.0.1:$WS_PORT" > "$OUT/logs/bridge.log" 2>&1 &
PIDS+=($!)
for _ in $(seq 1 60); do
  grep -q "Foxglove WebSocket ws://" "$OUT/logs/bridge.log" 2>/dev/null && break
  kill -0 "$RUN_PID" 2>/dev/null || { echo "turret run ended early:"; cat "$OUT/logs/run.log"; exit 1; }
  sleep 1
done
sleep 8   # some model time on the clock before the shot

APP="http://127.0.0.1:$HTTP_PORT"
node "$here/shoot.mjs" "$APP" "ws://127.0.0.1:$WS_PORT" "$APP/foxglove-layout.json" "$OUT/foxglove-live" 12 \
  > "$OUT/logs/shoot.log" 2>&1
grep -h "Player alert\|wrote" "$OUT/logs/shoot.log" | cut -c1-220 || true
wait "$RUN_PID" && echo "turret run: exit 0" || echo "turret run: exit $?"
RUN_PID=
tail -2 "$OUT/logs/run.log"
echo "screenshot: $OUT/foxglove-live.png; logs in $OUT/logs; run in $RUN"
