#!/usr/bin/env bash
# Mutation testing of the pure cores with cargo-mutants (https://mutants.rs): every mutant of the ARC law and
# its sampled step, Pi-hat, the cap, the nominal model, the LQR design, the Lyapunov/Riccati solves, the truth
# physics and RK4 is built and run against the fast test selection, the `paper-tests` package (the paper's
# formulas evaluated again, closed forms, RK4's known solution). A mutant those tests do not notice is a
# "missed" one; equivalent mutants are excluded in .cargo/mutants.toml, each with its reason.
# Not part of .ci/run: about an hour on the 2-core VM (README, "Mutation testing").
#
# usage: benches/scripts/mutants.sh [--jobs N] [--out DIR] [--iterate] [-- more cargo-mutants options]
#   --jobs N     parallel build directories (default 2; each is a copy of the tree with its own target/)
#   --out DIR    where mutants.out/ goes (default target/mutants-run)
#   --iterate    only the mutants not caught by the previous run in DIR (after adding tests)
# Needs cargo-mutants: cargo install --locked cargo-mutants (27.1 was used). Exit 0: no mutant missed.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/../.." && pwd)
jobs=2
out="$root/target/mutants-run"
iterate=()

usage() {
    sed -n '2,13p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'
    exit "${1:-2}"
}

while [ $# -gt 0 ]; do
    case "$1" in
    --jobs) jobs=${2:?--jobs needs a number}; shift 2 ;;
    --out) out=${2:?--out needs a directory}; shift 2 ;;
    --iterate) iterate=(--iterate); shift ;;
    -h | --help) usage 0 ;;
    --) shift; break ;;
    *) echo "mutants.sh: unknown option '$1'" >&2; usage 2 ;;
    esac
done
case "$jobs" in '' | *[!0-9]* | 0) echo "mutants.sh: --jobs takes a positive whole number, not '$jobs'" >&2; exit 2 ;; esac
cargo mutants --version >/dev/null 2>&1 || {
    echo "mutants.sh: cargo-mutants not found: cargo install --locked cargo-mutants" >&2
    exit 1
}

# The pure cores: the files cargo-mutants mutates.
files=(
    controller/law/src/arc.rs
    controller/law/src/lib.rs
    controller/law/src/model.rs
    controller/law/src/lqr.rs
    controller/law/src/solve.rs
    plant-emu/physics/src/lib.rs
    plant-emu/physics/src/physics.rs
)

cd "$root"
# cargo-mutants' baseline would run the mutated packages' own tests, not the selection: check the selection
# on the unmutated tree here instead, with the profile the mutants use.
echo "mutants.sh: unmutated tree: cargo test --profile mutants -p paper-tests"
cargo test --profile mutants -p paper-tests --quiet >/dev/null

args=()
for f in "${files[@]}"; do args+=(-f "$f"); done
start=$(date +%s)
status=0
cargo mutants --profile mutants --jobs "$jobs" --baseline skip --test-package paper-tests \
    --timeout 120 --build-timeout 900 --output "$out" "${iterate[@]}" "${args[@]}" "$@" || status=$?
echo "mutants.sh: $(( ($(date +%s) - start) / 60 )) min; results in $out/mutants.out (caught.txt, missed.txt, unviable.txt, timeout.txt)"
exit "$status"
