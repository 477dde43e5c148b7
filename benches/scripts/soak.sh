#!/usr/bin/env bash
# Soak: one long real-time run (`turret run --duration 3600` by default) with the resident memory of both
# processes sampled from /proc/<pid>/status (VmRSS, VmHWM) at the start, every --interval seconds, and at
# the end, into the run directory:
#   <out>/rss.csv          t_s,process,pid,vm_rss_kb,vm_hwm_kb (every sample)
#   <out>/rss-summary.txt  first and last sample per process and the growth between them
# The run's own report (report.txt, summary.json: cycles, deadline misses and their causes, alpha-hat range)
# is written by turret run as usual.
#
# usage: benches/scripts/soak.sh [--duration S] [--interval S] [--out DIR] [-- more `turret run` options]
# Build first: cargo build --release --workspace --bins
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/../.." && pwd)
turret=${TURRET:-$root/target/release/turret}
duration=3600
interval=60
out=""

usage() {
    sed -n '2,12p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'
    exit "${1:-2}"
}

while [ $# -gt 0 ]; do
    case "$1" in
    --duration) duration=${2:?--duration needs seconds}; shift 2 ;;
    --interval) interval=${2:?--interval needs seconds}; shift 2 ;;
    --out) out=${2:?--out needs a directory}; shift 2 ;;
    -h | --help) usage 0 ;;
    --) shift; break ;;
    *) echo "soak.sh: unknown option '$1'" >&2; usage 2 ;;
    esac
done
for v in "$duration" "$interval"; do
    case "$v" in '' | *[!0-9]*) echo "soak.sh: --duration and --interval take whole seconds, not '$v'" >&2; exit 2 ;; esac
done
[ "$interval" -ge 1 ] || { echo "soak.sh: --interval must be at least 1 s" >&2; exit 2; }
[ -x "$turret" ] || { echo "soak.sh: $turret not found: cargo build --release --workspace --bins" >&2; exit 1; }
[ -n "$out" ] || out="$root/runs/soak-$(date -u +%Y%m%dT%H%M%SZ)"
mkdir -p "$out"
csv="$out/rss.csv"
echo "t_s,process,pid,vm_rss_kb,vm_hwm_kb" >"$csv"

# Never alongside another real-time pair (the RT tests, loop-bench): the machine has two cores.
lock=/tmp/turret-rt.lock
exec 9>>"$lock"
if ! flock -n 9; then
    echo "soak.sh: waiting for $lock (another real-time run holds it)" >&2
    flock 9
fi

echo "soak.sh: turret run --duration $duration --out $out $*" >&2
"$turret" run --duration "$duration" --out "$out" "$@" &
turret_pid=$!
t0=$(date +%s)

# Forward Ctrl-C / SIGTERM to turret run (it stops both processes cleanly and still writes the report).
trap 'kill -TERM "$turret_pid" 2>/dev/null || true' INT TERM

# The children of turret run, by name ("plant-emu" / "controller").
child_pid() {
    local name=$1 pid
    for pid in $(pgrep -P "$turret_pid" 2>/dev/null || true); do
        if [ "$(cat "/proc/$pid/comm" 2>/dev/null)" = "$name" ]; then
            echo "$pid"
            return 0
        fi
    done
    return 1
}

status_kb() { # pid field -> kB value
    awk -v f="$2:" '$1 == f { print $2 }' "/proc/$1/status" 2>/dev/null
}

sample() {
    local t name pid rss hwm
    t=$(($(date +%s) - t0))
    for name in plant-emu controller; do
        pid=$(child_pid "$name") || continue
        rss=$(status_kb "$pid" VmRSS)
        hwm=$(status_kb "$pid" VmHWM)
        [ -n "$rss" ] && echo "$t,$name,$pid,$rss,${hwm:-}" >>"$csv"
    done
}

# First sample once both run and the controller has started its cycles (trace.csv has rows), at most 15 s.
for _ in $(seq 1 150); do
    if child_pid controller >/dev/null && child_pid plant-emu >/dev/null && [ -s "$out/trace.csv" ] &&
        [ "$(head -c 4096 "$out/trace.csv" | wc -l)" -ge 2 ]; then
        break
    fi
    kill -0 "$turret_pid" 2>/dev/null || break
    sleep 0.1
done
sleep 1
sample
# Then every $interval s, and every second in the last 5 s of the run so the last sample is close to the end.
next=$(($(date +%s) + interval))
while kill -0 "$turret_pid" 2>/dev/null; do
    now=$(date +%s)
    left=$((t0 + duration - now))
    if [ "$now" -ge "$next" ] || { [ "$left" -le 5 ] && [ "$left" -ge -30 ]; }; then
        sample
        next=$((now + interval))
    fi
    sleep 1
done
set +e
wait "$turret_pid"
rc=$?
set -e

{
    echo "resident memory of the soak run in $out ($duration s, sampled every $interval s; kB from /proc/<pid>/status)"
    for name in plant-emu controller; do
        awk -F, -v n="$name" '
            $2 == n {
                count++
                if (count == 1) { t0 = $1; r0 = $4 }
                if (count == 2) { t2 = $1; r2 = $4 }
                t1 = $1; r1 = $4; h1 = $5
            }
            END {
                if (!count) { printf "%-10s no sample (the process never ran?)\n", n; exit }
                printf "%-10s start %d kB at %d s, end %d kB at %d s, growth %+d kB (%d samples, peak VmHWM %s kB)\n",
                       n, r0, t0, r1, t1, r1 - r0, count, h1
                # The first interval flush of the writer thread (DEFLATE buffers) lands after the first sample.
                if (count > 2) printf "%-10s after warm-up: %d kB at %d s -> %d kB at %d s, growth %+d kB\n",
                       n, r2, t2, r1, t1, r1 - r2
            }' "$csv"
    done
    echo "turret run exit code: $rc"
} | tee "$out/rss-summary.txt" >&2
exit "$rc"
