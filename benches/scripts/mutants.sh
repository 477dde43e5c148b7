#!/usr/bin/env bash
# Mutation testing of the pure cores with cargo-mutants (https://mutants.rs): every mutant of the ARC law and
# its sampled step, Pi-hat, the cap, the nominal model, the LQR design, the Lyapunov/Riccati solves, the truth
# physics and RK4 is built and run against the fast test selection, the `paper-tests` package (the paper's
# formulas evaluated again, closed forms, RK4's known solution). A mutant those tests do not notice is a
# "missed" one; equivalent mutants are excluded in .cargo/mutants.toml, each with its reason.
# The peer watchdog (rt/os/src/watchdog.rs) is its own group, run against its unit tests, and so is the controller
# cycle core (controller/cycle/src/decide.rs: admission of a state, the watchdog's inputs, the command, flags,
# counters, event and replay record; latch.rs: the plant's latch), against turret-cycle's unit tests. The
# saturation-aware law, its trajectory generator and its gain estimate (arc_sat.rs, shaping.rs,
# gain_estimate.rs) are a group against turret-law's unit tests (the projection, the limits, the generator's
# bounds and end state, the learned gains).
# Not part of .ci/run: 82 min for the first five groups on the shared 2-core VM at load 3-10 (docs/testing.md,
# "Mutation testing").
#
# usage: benches/scripts/mutants.sh [--group NAME]... [--jobs N] [--out DIR] [--iterate] [-- more cargo-mutants options]
#   --group NAME one file group (repeatable; default all): law, model, physics, lqr-solve (against paper-tests),
#                watchdog (rt/os/src/watchdog.rs against turret-os's unit tests of the watchdog), cycle (the
#                cycle core's decide.rs and the plant latch against turret-cycle's unit tests, `--lib`),
#                arc-sat (arc_sat.rs, shaping.rs and gain_estimate.rs against turret-law's unit tests, `--lib`)
#   --jobs N     parallel build directories (default 2; each is a copy of the tree with its own target/)
#   --out DIR    where each group's mutants.out/ goes, as DIR/NAME/mutants.out (default target/mutants-run)
#   --iterate    only the mutants not caught by the previous run in DIR/NAME (after adding tests)
# Needs cargo-mutants: cargo install --locked cargo-mutants (27.1 was used). Exit 0: no mutant missed.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/../.." && pwd)
jobs=2
out="$root/target/mutants-run"
iterate=()
groups=()
all_groups=(law model physics lqr-solve watchdog cycle arc-sat)

usage() {
    sed -n '2,23p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'
    exit "${1:-2}"
}

while [ $# -gt 0 ]; do
    case "$1" in
    --group) groups+=("${2:?--group needs a name}"); shift 2 ;;
    --jobs) jobs=${2:?--jobs needs a number}; shift 2 ;;
    --out) out=${2:?--out needs a directory}; shift 2 ;;
    --iterate) iterate=(--iterate); shift ;;
    -h | --help) usage 0 ;;
    --) shift; break ;;
    *) echo "mutants.sh: unknown option '$1'" >&2; usage 2 ;;
    esac
done
case "$jobs" in '' | *[!0-9]* | 0) echo "mutants.sh: --jobs takes a positive whole number, not '$jobs'" >&2; exit 2 ;; esac
[ ${#groups[@]} -gt 0 ] || groups=("${all_groups[@]}")
cargo mutants --version >/dev/null 2>&1 || {
    echo "mutants.sh: cargo-mutants not found: cargo install --locked cargo-mutants" >&2
    exit 1
}

# The file groups: the files cargo-mutants mutates, and the tests each group's mutants run against.
files_of() {
    case "$1" in
    law) echo controller/law/src/arc.rs controller/law/src/lib.rs ;;
    model) echo controller/law/src/model.rs ;;
    physics) echo plant-emu/physics/src/lib.rs plant-emu/physics/src/physics.rs ;;
    lqr-solve) echo controller/law/src/lqr.rs controller/law/src/solve.rs ;;
    watchdog) echo rt/os/src/watchdog.rs ;;
    cycle) echo controller/cycle/src/decide.rs controller/cycle/src/latch.rs ;;
    arc-sat) echo controller/law/src/arc_sat.rs controller/law/src/shaping.rs controller/law/src/gain_estimate.rs ;;
    *) return 1 ;;
    esac
}
for g in "${groups[@]}"; do
    files_of "$g" >/dev/null || { echo "mutants.sh: unknown group '$g' (one of: ${all_groups[*]})" >&2; exit 2; }
done

cd "$root"
# cargo-mutants creates its output directory, not the parents: a fresh tree has no target/mutants-run yet.
mkdir -p "$out"
# cargo-mutants' baseline runs the mutated package's own tests (turret-law's, turret-physics'), not the
# selection: check the selection on the unmutated tree here, with the profile the mutants use. (The watchdog's
# and the cycle's baselines are their selections: the mutated package is the tested one.)
for g in "${groups[@]}"; do
    if [ "$g" != watchdog ] && [ "$g" != cycle ] && [ "$g" != arc-sat ]; then
        echo "mutants.sh: unmutated tree: cargo test --profile mutants -p paper-tests"
        cargo test --profile mutants -p paper-tests --quiet >/dev/null
        break
    fi
done
status=0
for g in "${groups[@]}"; do
    args=()
    for f in $(files_of "$g"); do args+=(-f "$f"); done
    if [ "$g" = watchdog ]; then
        # The watchdog is a pure state machine in turret-os: its own unit tests are the fast selection (rt's
        # other tests take the shared RT lock and iceoryx2 services).
        selection=(--test-package turret-os)
        test_args=(--lib watchdog::)
    elif [ "$g" = cycle ]; then
        # The one cycle core (turret-cycle, shared by the controller, replay and `turret sim`) and the plant's
        # latch: the crate's unit tests (no port, clock or RT lock).
        selection=(--test-package turret-cycle)
        test_args=(--lib)
    elif [ "$g" = arc-sat ]; then
        # The saturation-aware law is not the paper's: its own unit tests (turret-law's) are the selection.
        selection=(--test-package turret-law)
        test_args=(--lib)
    else
        # The paper's formulas evaluated independently, closed forms, RK4's known solution.
        selection=(--test-package paper-tests)
        test_args=()
    fi
    start=$(date +%s)
    echo "mutants.sh: group $g: ${args[*]}; load $(cut -d' ' -f1-3 /proc/loadavg)"
    # The baseline builds the copy and runs the mutated package's tests on it (they must pass) before any mutant.
    cargo mutants --profile mutants --jobs "$jobs" --baseline run "${selection[@]}" \
        --timeout 120 --build-timeout 900 --output "$out/$g" "${iterate[@]}" "${args[@]}" "$@" \
        -- "${test_args[@]}" || status=$?
    echo "mutants.sh: group $g: $(( ($(date +%s) - start) / 60 )) min, load $(cut -d' ' -f1-3 /proc/loadavg);" \
        "results in $out/$g/mutants.out (caught.txt, missed.txt, unviable.txt, timeout.txt)"
done
exit "$status"
