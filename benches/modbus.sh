#!/usr/bin/env bash
# What the Modbus TCP link costs the loop (docs/drivers.md): the ILC-PD scene
# of config/rig-modbus-labjack.toml against `balloon-daq` (the DAQ box with
# the balloon behind its registers, plant/src/daq_emulator.rs) on loopback,
# for each exchange (`separate`: function 16
# then 3, two round trips; `read-write`: function 23, one) and each loop rate
# (tick 0.5 at realtime.time_scale 1, 2, 4, 8: 1.6 kHz down to 206 Hz; the
# emulated balloon is slowed with the loop), REPS runs each:
#  - the exchange's duration per tick, p50 and p99 (summary.json's
#    driver.request_ns: the DAC written and the sensor read back), which at
#    the slowest rate is the loopback round trip on an idle box;
#  - the fraction of ticks without a new reading (late or dropped);
#  - the median of periods 10–20's worst errors and the steady error of
#    periods 15–20, % of A (or why the run stopped);
#  - the loop's own lateness p99 (a VM that stalls the loop stalls the box's
#    balloon with it).
# The highest rate with at most 1 % of the ticks without a new reading is
# the one a rig can sustain on this machine.
# Usage: benches/modbus.sh [OUT_DIR] [REPS]   (prints a Markdown table)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/bench-modbus}
reps=${2:-3}
bin=${CARGO_TARGET_DIR:-target}/release/balloon
daq_bin=${CARGO_TARGET_DIR:-target}/release/balloon-daq
scene=config/rig-modbus-labjack.toml
cargo build --release --workspace -q
rm -rf "$out"
mkdir -p "$out"

echo "| exchange | time_scale | loop rate | exchange p50 (µs) | exchange p99 (µs) | ticks without a new reading | periods 10–20 median (% of A) | steady error (% of A) | loop lateness p99 (µs) |"
echo "|---|---|---|---|---|---|---|---|---|"
for exchange in separate read-write; do
  for scale in 1 2 4 8; do
    for rep in $(seq "$reps"); do
      dir="$out/$exchange-$scale-$rep"
      mkdir -p "$dir"
      sets=(--set "plant.modbus.exchange=\"$exchange\"" --set "realtime.time_scale=$scale")
      "$daq_bin" --scene "$scene" "${sets[@]}" --listen 127.0.0.1:0 --ready "$dir/ready" &
      daq=$!
      until grep -q . "$dir/ready" 2>/dev/null; do sleep 0.05; done
      address=$(cat "$dir/ready")
      "$bin" launch --scene "$scene" "${sets[@]}" --set "plant.modbus.address=\"$address\"" \
        --instance "bench-modbus-$$" --out "$dir" > "$dir/out.txt" 2> "$dir/err.txt" || true
      kill "$daq"; wait "$daq" 2>/dev/null || true
      python3 - "$dir/summary.json" "$exchange" "$scale" <<'EOF'
import json, sys
s = json.load(open(sys.argv[1]))
d = s["driver"]
r = d.get("request_ns") or {"p50": 0, "p99": 0}
ticks = max(s["ticks"], 1)
hz = 1 / (0.5 * s["time_unit_seconds"] * float(sys.argv[3]))
a = s["amplitude"]
late = sorted(e / a * 100 for e in s["period_max_error"][9:20])
median = f"{late[len(late) // 2]:.2f}" if len(late) == 11 else "–"
err = f'{s["steady_max_error_pct"]:.2f}' if s.get("error") is None else "stopped: " + s["error"].split(": ")[-1][:60]
lateness = s["realtime"]["lateness_ns"]["p99"] / 1e3
print(f'| {sys.argv[2]} | {sys.argv[3]} | {hz:.0f} Hz | {r["p50"] / 1e3:.0f} | {r["p99"] / 1e3:.0f} | {100 * d["dropped_readings"] / ticks:.2f} % | {median} | {err} | {lateness:.0f} |')
EOF
    done
  done
done
