#!/usr/bin/env bash
# The coupled RK4 run (10 M steps, G = 8) of the project's own code path
# (core/examples/rk4_coupled.rs: Rk4 through the Integrator trait on
# Balloon<Gent, InertialLayer>) against the same arithmetic in plain C
# (benches/rk4_c/coupled.c, gcc -O3 and gcc -O3 -march=native). Each binary
# runs RUNS times (default 7) and the minimum counts: user-space cycles where
# `perf stat` can count them, else the CPU time `perf stat` measures
# (task-clock: unlike wall time it does not count the time the process waits
# for a core on a busy machine), else wall time. It checks that every build
# prints the C program's final state (to 1e-12 of the state's size) and
# prints a Markdown table with the ratio to C (docs/build-profile.md).
#
# Usage: benches/rk4_vs_c.sh [--options] [RUNS]
#   without --options: the release profile as Cargo.toml (and .cargo/) has it
#   --options: each profile option of docs/build-profile.md, with debug,
#              codegen-units, lto, panic and RUSTFLAGS given explicitly (so
#              Cargo.toml's profile and .cargo/config.toml's flags do not
#              enter), each built in its own target directory under
#              $CARGO_TARGET_DIR/rk4-vs-c/
set -euo pipefail
cd "$(dirname "$0")/.."
target=${CARGO_TARGET_DIR:-target}
out="$target/rk4-vs-c"
runs=7
options=false
for arg; do
  case $arg in
    --options) options=true ;;
    *) runs=$arg ;;
  esac
done
mkdir -p "$out/c"

# The counter: cycles:u, task-clock or wall time.
if ! command -v perf >/dev/null; then
  event=wall
elif perf stat -x, -e cycles:u true 2>&1 >/dev/null | grep -q '^[0-9]'; then
  event=cycles:u
elif perf stat -x, -e task-clock true 2>&1 >/dev/null | grep -q '^[0-9]'; then
  event=task-clock
else
  event=wall
fi
case $event in
  cycles:u) unit="M cycles (user)" ;;
  task-clock) unit="CPU ms" ;;
  wall) unit="wall ms" ;;
esac

# measure BIN: run it $runs times; print "MIN FINAL_STATE".
measure() {
  local best="" v state
  for _ in $(seq "$runs"); do
    if [ "$event" = wall ]; then
      local t0 t1
      t0=$(date +%s%N)
      state=$("$1" </dev/null)
      t1=$(date +%s%N)
      v=$(((t1 - t0) / 1000000))
    else
      state=$(perf stat -x, -e "$event" -o "$out/perf.csv" -- "$1" </dev/null)
      v=$(awk -F, -v e="$event" '$3 == e { print $1 }' "$out/perf.csv")
      [ "$event" = cycles:u ] && v=$(awk -v c="$v" 'BEGIN { printf "%.0f", c / 1e6 }')
      v=${v%%.*}
    fi
    if [ -z "$best" ] || [ "$v" -lt "$best" ]; then best=$v; fi
  done
  echo "$best $state"
}

gcc -O3 -ffp-contract=off -o "$out/c/o3" benches/rk4_c/coupled.c -lm
gcc -O3 -march=native -ffp-contract=off -o "$out/c/native" benches/rk4_c/coupled.c -lm
read -r c_o3 c_l c_v < <(measure "$out/c/o3")
read -r c_native _ _ < <(measure "$out/c/native")

# row LABEL BIN: one line of the table for a Rust build.
row() {
  local t l v
  read -r t l v < <(measure "$2")
  python3 - "$1" "$t" "$c_o3" "$c_native" "$l" "$v" "$c_l" "$c_v" <<'PY'
import sys
label, t, c_o3, c_native = sys.argv[1], *map(int, sys.argv[2:5])
x, c = list(map(float, sys.argv[5:7])), list(map(float, sys.argv[7:9]))
diff = max(abs(a - b) for a, b in zip(x, c)) / max(abs(b) for b in c)
same = "same bits" if x == c else f"{diff:.1e}"
print(f"| {label} | {t} | {t / c_o3:.2f} | {t / c_native:.2f} | {same} |")
if diff > 1e-12:
    sys.exit(f"{label}: final state {x} is not the C program's {c}")
PY
}

# build DIR [VAR=VALUE...]: the example under those settings; prints its path.
build() {
  local dir=$1
  shift
  env "$@" CARGO_TARGET_DIR="$dir" cargo build --release -q -p balloon-core --example rk4_coupled </dev/null >&2
  echo "$dir/release/examples/rk4_coupled"
}

echo "Coupled RK4, 10 M steps, G = 8: $unit, minimum of $runs runs ($(nproc) cores, load average $(cut -d' ' -f1-3 /proc/loadavg))"
echo
echo "| build | $unit | ratio to gcc -O3 | ratio to gcc -O3 -march=native | final state vs C |"
echo "|---|---|---|---|---|"
echo "| gcc -O3 | $c_o3 | 1.00 | $(awk -v a="$c_o3" -v b="$c_native" 'BEGIN { printf "%.2f", a / b }') | (reference) |"
echo "| gcc -O3 -march=native | $c_native | $(awk -v a="$c_native" -v b="$c_o3" 'BEGIN { printf "%.2f", a / b }') | 1.00 | same source |"
if ! $options; then
  bin=$(build "$target")
  row "cargo build --release (as configured)" "$bin"
  exit 0
fi
# Every option on top of the settings before issue 12 (debug = 1,
# codegen-units = 4, thin-local LTO, unwinding, the x86-64 baseline CPU).
base=(CARGO_PROFILE_RELEASE_DEBUG=1 CARGO_PROFILE_RELEASE_CODEGEN_UNITS=4
  CARGO_PROFILE_RELEASE_LTO=false CARGO_PROFILE_RELEASE_PANIC=unwind RUSTFLAGS=)
while IFS='|' read -r label dir settings; do
  IFS=';' read -ra vars <<<"$settings"
  bin=$(build "$out/$dir" "${base[@]}" "${vars[@]}")
  row "$label" "$bin"
done <<'EOF'
debug = 1, codegen-units = 4 (before)|before|
codegen-units = 1|cgu1|CARGO_PROFILE_RELEASE_CODEGEN_UNITS=1
lto = "thin"|thin|CARGO_PROFILE_RELEASE_LTO=thin
lto = "fat"|fat|CARGO_PROFILE_RELEASE_LTO=fat
panic = "abort"|abort|CARGO_PROFILE_RELEASE_PANIC=abort
target-cpu=native|native|RUSTFLAGS=-Ctarget-cpu=native
-C no-vectorize-slp|noslp|RUSTFLAGS=-Cno-vectorize-slp
-C no-vectorize-slp, codegen-units = 1|noslp-cgu1|RUSTFLAGS=-Cno-vectorize-slp;CARGO_PROFILE_RELEASE_CODEGEN_UNITS=1
-C no-vectorize-slp, target-cpu=native|noslp-native|RUSTFLAGS=-Cno-vectorize-slp -Ctarget-cpu=native
EOF
