#!/usr/bin/env bash
# The build's cost on a clean target (docs/build-profile.md, "Build time"):
# for each COMMIT, a clone of it built with an empty target directory, first
# as the README's first command does (`cargo build --release`, the default
# members: all but the Python package), then as the test command does after
# it (`cargo test --release --no-run`), each timed (wall, CPU user + system) and with `--timings`. It
# prints one line per build and the crates the test build compiled that the
# release build had compiled already (none, if the two resolve features
# alike). Run the commits one after the other on a machine doing nothing
# else: this machine's speed varies from day to day, so only figures of one
# run compare.
# Usage: benches/build_time.sh OUT_DIR COMMIT...   (e.g. 9cf6fba HEAD)
set -euo pipefail
cd "$(dirname "$0")/.."
out=$(realpath -m "$1"); shift
mkdir -p "$out"
for commit in "$@"; do
  rev=$(git rev-parse --short "$commit")
  src="$out/src-$rev"
  rm -rf "$src" "$out/target-$rev"
  git clone -q --no-checkout . "$src"
  git -C "$src" checkout -q "$rev"
  export CARGO_TARGET_DIR="$out/target-$rev"
  for step in release test; do
    # The README's commands: `--workspace` before the Python package made
    # the workspace's default members everything but it.
    members=(); grep -q '^default-members' "$src/Cargo.toml" || members=(--workspace)
    if [ $step = release ]; then cmd=(cargo build --release "${members[@]}" --timings)
    else cmd=(cargo test --release "${members[@]}" --no-run --timings); fi
    (cd "$src" && /usr/bin/time -f "%e %U %S" -o "$out/$rev.$step.time" "${cmd[@]}" > "$out/$rev.$step.log" 2>&1)
    cp "$CARGO_TARGET_DIR"/cargo-timings/cargo-timing.html "$out/$rev.$step.timing.html"
    read -r wall user sys < "$out/$rev.$step.time"
    printf '%s %-7s wall %6.0f s  CPU %6.0f s\n' "$rev" "$step" "$wall" "$(echo "$user + $sys" | bc)"
  done
  again=$(grep -o 'Compiling [^ ]*' "$out/$rev.test.log" | cut -d' ' -f2 | sort \
    | comm -12 - <(grep -o 'Compiling [^ ]*' "$out/$rev.release.log" | cut -d' ' -f2 | sort) \
    | grep -v '^balloon' | tr '\n' ' ')
  echo "$rev test build compiled again: ${again:-nothing}"
done
