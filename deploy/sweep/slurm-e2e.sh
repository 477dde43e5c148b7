#!/usr/bin/env bash
# End to end on a real Slurm: brings up a throwaway single-node cluster (slurm-local.sh), submits a campaign
# with `turret sweep submit --slurm` (an array job and a dependent merge job), waits, checks every task's
# exit state in `scontrol show job` (before MinJobAge forgets them), checks `turret sweep status`, compares
# the merged directory byte for byte with an unsharded `turret sweep` of the same campaign, checks that
# misconfigured submissions are refused with nothing submitted and that a failing task fails loudly (status
# names it, the merge is cancelled), then stops the daemons it started and removes what it wrote.
#
#   deploy/sweep/slurm-e2e.sh [--install] [--turret PATH] [--count N] [--shards K] [--duration S] [--keep DIR]
#
# Exit 0 pass, 1 fail, 77 skipped (cannot run Slurm here: the one line says why). tests/repo/slurm.rs runs it.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
turret=$repo/target/release/turret
count=40
shards=4
duration=1.5
install=()
keep=
while [ $# -gt 0 ]; do
    case $1 in
        --install) install=(--install) ;;
        --turret) turret=$2; shift ;;
        --count) count=$2; shift ;;
        --shards) shards=$2; shift ;;
        --duration) duration=$2; shift ;;
        --keep) keep=$2; shift ;;
        *) echo "usage: $0 [--install] [--turret PATH] [--count N] [--shards K] [--duration S] [--keep DIR]" >&2; exit 2 ;;
    esac
    shift
done
say() { printf 'slurm-e2e: %s\n' "$*"; }
fail() { say "FAIL: $*"; exit 1; }
[ -x "$turret" ] || fail "no turret binary at $turret (cargo build --release -p turret-tools, or --turret)"
turret=$(cd "$(dirname "$turret")" && pwd)/$(basename "$turret")

if [ -n "$keep" ]; then
    work=$keep
    mkdir -p "$work"
else
    work=$(mktemp -d /tmp/turret-slurm-e2e.XXXXXX)
fi
# One cluster at a time on this machine (fixed ports, one node name).
exec 9>/tmp/turret-slurm-e2e.lock
flock 9

cluster=$work/cluster
set +e
env_line=$("$here/slurm-local.sh" "${install[@]}" up "$cluster")
rc=$?
set -e
if [ $rc -ne 0 ]; then
    [ -n "$keep" ] || rm -rf "$work"
    [ $rc -eq 77 ] && { echo "$env_line" | tail -1; exit 77; }
    fail "slurm-local.sh up exited $rc: $env_line"
fi
cleanup() {
    "$here/slurm-local.sh" down "$cluster" || true
    [ -n "$keep" ] || rm -rf "$work"
}
trap cleanup EXIT
eval "$env_line"
say "single-node Slurm up ($(sinfo -h -o '%P %D node(s) %c CPUs %t'))"

campaign=(--count "$count" --seed 11 --duration "$duration" --settle-s 0.75 --worst 3)
queue_empty() { [ -z "$(squeue -h -o %i)" ]; }

# Refused before anything is submitted, naming the problem (exit 2, nothing queued, no directory left).
refused() {
    local want=$1
    shift
    set +e
    err=$("$turret" sweep submit --slurm "$@" 2>&1 >/dev/null)
    rc=$?
    set -e
    [ $rc -eq 2 ] || fail "submit $* exited $rc, not 2: $err"
    case $err in *"$want"*) ;; *) fail "submit $*: the refusal does not name '$want': $err" ;; esac
    queue_empty || fail "submit $* was refused but queued a job: $(squeue -h)"
    say "ok: refused: ${err#turret: error: }"
}
refused "at most" --shards 2 "${campaign[@]}" --cpus-per-task 64 --out "$work/r1"
[ ! -e "$work/r1" ] || fail "a refused submission left $work/r1"
refused "--shards 0" --shards 0 "${campaign[@]}" --out "$work/r2"
refused "more shards than" --shards $((count + 1)) "${campaign[@]}" --out "$work/r3"
refused "no such partition" --shards 2 "${campaign[@]}" --partition nosuch --out "$work/r4"
mkdir -p "$work/r5" && touch "$work/r5/precious"
refused "not empty" --shards 2 "${campaign[@]}" --out "$work/r5"
[ -e "$work/r5/precious" ] || fail "a refused submission removed what --out held"

wait_jobs() {  # JOB... : until Slurm runs none of them (10 min at most)
    local ids
    ids=$(IFS=,; echo "$*")
    for _ in $(seq 1200); do
        [ -z "$(squeue -h -j "$ids" -o %i 2>/dev/null)" ] && return 0
        sleep 0.5
    done
    fail "jobs $ids still queued after 10 min: $(squeue -h -j "$ids")"
}
json() { python3 -c "import json,sys; print(json.load(open(sys.argv[1]))[sys.argv[2]])" "$1" "$2"; }

# The campaign, sharded on the cluster.
start=$SECONDS
(cd "$work" && "$turret" sweep submit --slurm --shards "$shards" "${campaign[@]}" --out campaign) | sed 's/^/  | /'
array=$(json "$work/campaign/submission.json" array_job_id)
merge=$(json "$work/campaign/submission.json" merge_job_id)
wait_jobs "$array" "$merge"
say "array job $array and merge job $merge left the queue after $((SECONDS - start)) s"
tasks=$(scontrol show job -o "$array")
[ "$(grep -c . <<<"$tasks")" -eq "$shards" ] || fail "expected $shards array tasks: $tasks"
while read -r line; do
    id=$(grep -o 'ArrayTaskId=[^ ]*' <<<"$line")
    st=$(grep -o 'JobState=[^ ]*' <<<"$line")
    ex=$(grep -o 'ExitCode=[^ ]*' <<<"$line")
    [ "$st $ex" = "JobState=COMPLETED ExitCode=0:0" ] || fail "task $id: $st $ex ($(cat "$work/campaign/slurm/shard-${id#*=}.out"))"
done <<<"$tasks"
mline=$(scontrol show job -o "$merge")
grep -q 'JobState=COMPLETED' <<<"$mline" && grep -q 'ExitCode=0:0' <<<"$mline" ||
    fail "merge job: $(grep -o 'JobState=[^ ]* .*ExitCode=[^ ]*' <<<"$mline") ($(cat "$work/campaign/slurm/merge.out"))"
say "ok: all $shards tasks and the merge COMPLETED with exit 0:0"
st=$("$turret" sweep status "$work/campaign") || fail "sweep status exited $?: $st"
grep -q "$shards done, 0 running, 0 pending, 0 failed; $count of $count scenarios written" <<<"$st" ||
    fail "sweep status: $st"
grep -q "merge: done" <<<"$st" || fail "sweep status: $st"
say "ok: sweep status: $(sed -n 2p <<<"$st" | sed 's/^ *//')"

# The same campaign unsharded, here: the merged directory must be it, byte for byte.
"$turret" sweep "${campaign[@]}" --jobs 2 --out "$work/whole" >"$work/whole.log" 2>&1 || fail "the unsharded run: $(tail -3 "$work/whole.log")"
for f in sweep.csv summary.json campaign.json; do
    cmp "$work/whole/$f" "$work/campaign/merged/$f" || fail "merged $f differs from the unsharded run's"
done
diff -r "$work/whole/scenarios" "$work/campaign/merged/scenarios" >/dev/null ||
    fail "merged scenarios/ differ from the unsharded run's"
diff -r "$work/whole/plots" "$work/campaign/merged/plots" >/dev/null ||
    fail "merged plots/ differ from the unsharded run's"
say "ok: merged sweep.csv, summary.json, campaign.json, scenarios/ ($(ls "$work/whole/scenarios" | wc -l) files), plots/ equal the unsharded run's byte for byte"

# A task that fails: the array's task 1 exits 3 (a wrapper in place of turret for that shard only).
cat >"$work/flaky-turret" <<EOF
#!/bin/sh
case "\$*" in *"--shard 1/"*) echo "flaky-turret: shard 1 fails on purpose" >&2; exit 3 ;; esac
exec '$turret' "\$@"
EOF
chmod +x "$work/flaky-turret"
(cd "$work" && "$turret" sweep submit --slurm --shards "$shards" "${campaign[@]}" --turret flaky-turret --out flaky) >/dev/null
array=$(json "$work/flaky/submission.json" array_job_id)
merge=$(json "$work/flaky/submission.json" merge_job_id)
wait_jobs "$array" "$merge"
scontrol show job -o "$array" | grep 'ArrayTaskId=1 ' | grep -q 'JobState=FAILED.*ExitCode=3:0' ||
    fail "task 1 of the flaky array: $(scontrol show job -o "$array" | grep 'ArrayTaskId=1 ')"
scontrol show job -o "$merge" | grep -q 'JobState=CANCELLED' ||
    fail "the merge after a failed task: $(scontrol show job -o "$merge" | grep -o 'JobState=[^ ]*')"
set +e
st=$("$turret" sweep status "$work/flaky" 2>&1)
rc=$?
set -e
[ $rc -eq 1 ] || fail "sweep status of a failed campaign exited $rc: $st"
grep -q "$((shards - 1)) done, 0 running, 0 pending, 1 failed" <<<"$st" && grep -q "failed: shard 1 (FAILED" <<<"$st" ||
    fail "sweep status of a failed campaign: $st"
[ ! -e "$work/flaky/merged/sweep.csv" ] || fail "a merge ran after a failed task"
say "ok: a failing task: FAILED 3:0, the merge CANCELLED, status exits 1 naming it: $(grep 'failed: ' <<<"$st" | sed 's/^ *//')"
say "PASS"
