#!/usr/bin/env bash
# What the plant's telemetry costs the loop: lockstep ticks per second of the
# built-in ILC-PD scene (100 000 ticks, hybrid waits) with telemetry off
# (ipc.telemetry = false) and on with 0, 1 and 8 readers attached
# (examples/telemetry_reader.rs, each reading every message), REPS runs of
# each, interleaved; the cost per tick is the median tick time against the
# median with telemetry off. Then the realtime rig scene
# (config/rig-realtime-g5.toml, 1.6 kHz) read by 0, 1 and 8 readers: late and
# missing answers over REPS runs each (the spread is the VM's, not the telemetry's).
# Usage: benches/telemetry.sh [OUT_DIR] [REPS]   (prints Markdown tables)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/bench-telemetry}
reps=${2:-7}
bin=target/release/balloon
reader=target/release/examples/telemetry_reader
cargo build --release -q
cargo build --release --example telemetry_reader -q
mkdir -p "$out"

# launch LABEL READERS DIR ARGS...: one launch with READERS readers attached.
launch() {
  local label=$1 readers=$2 dir=$3
  shift 3
  local instance="bench-tm-$label-$$"
  local pids=()
  for ((i = 0; i < readers; i++)); do
    "$reader" "$instance" >"$dir.reader$i.json" &
    pids+=($!)
  done
  "$bin" launch --instance "$instance" --out "$dir" "$@" >/dev/null 2>"$dir.log"
  for pid in "${pids[@]}"; do wait "$pid"; done
}

for ((r = 1; r <= reps; r++)); do
  launch "off-$r" 0 "$out/lockstep-off-$r" --set ipc.telemetry=false
  for k in 0 1 8; do
    launch "r$k-$r" "$k" "$out/lockstep-r$k-$r"
  done
done
python3 - "$out" "$reps" <<'PY'
import glob, json, statistics, sys
out, reps = sys.argv[1], int(sys.argv[2])
rate = lambda d: json.load(open(d + "/summary.json"))["ipc"]["ticks_per_second"]
med = {}
print("Lockstep, built-in ILC-PD scene (100 001 ticks, hybrid), median of", reps, "runs:")
print()
print("| telemetry | ticks/s median | min | max | ns per tick | cost per tick, ns | records read per reader |")
print("|---|---|---|---|---|---|---|")
for label in ["off", "r0", "r1", "r8"]:
    rates = [rate(f"{out}/lockstep-{label}-{r}") for r in range(1, reps + 1)]
    m = statistics.median(rates)
    med[label] = m
    read = []
    for f in glob.glob(f"{out}/lockstep-{label}-*.reader*.json"):
        read.append(json.load(open(f))["records"])
    reads = f"{min(read)}–{max(read)}" if read else "–"
    name = {"off": "off", "r0": "on, 0 readers", "r1": "on, 1 reader", "r8": "on, 8 readers"}[label]
    cost = "–" if label == "off" else f"{1e9 / m - 1e9 / med['off']:.0f}"
    print(f"| {name} | {m:.0f} | {min(rates):.0f} | {max(rates):.0f} | {1e9 / m:.0f} | {cost} | {reads} |")
PY
echo
for ((r = 1; r <= reps; r++)); do
  for k in 0 1 8; do
    launch "rt$k-$r" "$k" "$out/realtime-r$k-$r" --scene config/rig-realtime-g5.toml
  done
done
python3 - "$out" "$reps" <<'PY'
import json, sys
out, reps = sys.argv[1], int(sys.argv[2])
print("Realtime, config/rig-realtime-g5.toml (2001 ticks at 1.6 kHz), over", reps, "runs each:")
print()
print("| readers | late answers min–max | missing min–max | lateness p99 µs, median run | plant CPU |")
print("|---|---|---|---|---|")
for k in [0, 1, 8]:
    s = [json.load(open(f"{out}/realtime-r{k}-{r}/summary.json")) for r in range(1, reps + 1)]
    rt = [x["realtime"] for x in s]
    late = [x["late_commands"] for x in rt]
    missing = [x["missing_commands"] for x in rt]
    p99 = sorted(x["lateness_ns"]["p99"] for x in rt)[len(rt) // 2] / 1000
    cpu = sorted(x["cpu_share"] for x in rt)[len(rt) // 2]
    print(f"| {k} | {min(late)}–{max(late)} | {min(missing)}–{max(missing)} | {p99:.1f} | {cpu:.2f} |")
PY
