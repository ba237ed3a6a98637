#!/usr/bin/env bash
# The long fault campaign (docs/campaign.md): random faults of every kind
# against real launches of the rig's scene, the invariants after every run.
# At about 10 s a run, 360 runs take an hour. Needs root (the disk-full
# faults mount a tmpfs) and Debian's stress-ng (the CPU load).
# Usage: benches/campaign.sh [SEED] [RUNS] [OUT_DIR] [more campaign arguments]
#   prints a line per run and the table; OUT_DIR/runs.jsonl has a JSON line
#   per run, OUT_DIR/summary.md the table, OUT_DIR/run-K-… what a failed run left.
#   Replay one run: target/release/examples/campaign --seed SEED --only K
set -euo pipefail
cd "$(dirname "$0")/.."
seed=${1:-28}
runs=${2:-360}
out=${3:-out/campaign-$seed}
shift $(( $# < 3 ? $# : 3 ))
cargo build --release -q
cargo build --release --example campaign -q
exec target/release/examples/campaign --seed "$seed" --runs "$runs" --out "$out" "$@"
