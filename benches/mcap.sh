#!/usr/bin/env bash
# What run.mcap (output.mcap = true) costs against the CSV files alone:
#  1. in process (`balloon simulate`, config/fig4-ilc-g5.toml, 100 001 ticks,
#     every tick recorded): wall time and CPU (user + system, all threads) of
#     REPS runs each, interleaved; the CPU difference per tick is the MCAP
#     writer thread's (JSON, zstd, write), since the tick thread only copies
#     the message; and the files' sizes;
#  2. lockstep launch of the same scene: ticks per second, median of REPS;
#  3. realtime launch of config/rig-realtime-g5.toml (2001 ticks at 1.6 kHz):
#     late and missing answers, min–max over REPS runs each.
# The tick thread's own cost per record is `cargo bench -p balloon-core
# --bench recorder_tick`.
# Usage: benches/mcap.sh [OUT_DIR] [REPS]   (prints Markdown tables)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/bench-mcap}
reps=${2:-5}
bin=target/release/balloon
cargo build --release -q
mkdir -p "$out"

for ((r = 1; r <= reps; r++)); do
  for m in false true; do
    /usr/bin/time -f '{"wall": %e, "cpu": %U, "sys": %S}' -o "$out/sim-$m-$r.time" \
      "$bin" simulate --scene config/fig4-ilc-g5.toml --set output.mcap=$m --out "$out/sim-$m-$r" >/dev/null 2>&1
    "$bin" launch --scene config/fig4-ilc-g5.toml --mode lockstep --set output.mcap=$m \
      --instance "bench-mcap-ls-$m-$r-$$" --out "$out/ls-$m-$r" >/dev/null 2>&1
    "$bin" launch --scene config/rig-realtime-g5.toml --mode realtime --set output.mcap=$m \
      --instance "bench-mcap-rt-$m-$r-$$" --out "$out/rt-$m-$r" >/dev/null 2>&1
  done
done
python3 - "$out" "$reps" <<'PY'
import json, os, statistics, sys
out, reps = sys.argv[1], int(sys.argv[2])
runs = range(1, reps + 1)
load = lambda p: json.load(open(p))
print(f"In process, config/fig4-ilc-g5.toml (100 001 ticks), median of {reps} runs:")
print()
print("| output.mcap | wall s | CPU s (all threads) | CPU per tick, µs | trace.csv MB | run.mcap MB |")
print("|---|---|---|---|---|---|")
cpu = {}
for m in ["false", "true"]:
    times = [load(f"{out}/sim-{m}-{r}.time") for r in runs]
    wall = statistics.median(t["wall"] for t in times)
    cpu[m] = statistics.median(t["cpu"] + t["sys"] for t in times)
    size = lambda f: os.path.getsize(f"{out}/sim-{m}-1/{f}") / 1e6 if os.path.exists(f"{out}/sim-{m}-1/{f}") else None
    mcap = size("run.mcap")
    print(f"| {m} | {wall:.2f} | {cpu[m]:.2f} | {cpu[m] / 100001 * 1e6:.2f} | {size('trace.csv'):.1f} | {'–' if mcap is None else f'{mcap:.1f}'} |")
print()
print(f"MCAP writer: {(cpu['true'] - cpu['false']) / 100001 * 1e6:.2f} µs of CPU per message (median against median).")
print()
print(f"Two processes: lockstep ticks/s (median of {reps}) and realtime late/missing answers (min–max of {reps}):")
print()
print("| output.mcap | lockstep ticks/s | realtime late | realtime missing | realtime lateness p99 µs, median run |")
print("|---|---|---|---|---|")
for m in ["false", "true"]:
    rate = statistics.median(load(f"{out}/ls-{m}-{r}/summary.json")["ipc"]["ticks_per_second"] for r in runs)
    rt = [load(f"{out}/rt-{m}-{r}/summary.json")["realtime"] for r in runs]
    late = [x["late_commands"] for x in rt]
    missing = [x["missing_commands"] for x in rt]
    p99 = statistics.median(x["lateness_ns"]["p99"] / 1e3 for x in rt)
    print(f"| {m} | {rate:.0f} | {min(late)}–{max(late)} | {min(missing)}–{max(missing)} | {p99:.0f} |")
PY
