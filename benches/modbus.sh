#!/usr/bin/env bash
# What the Modbus TCP link costs the loop (docs/drivers.md): the ILC-PD scene
# of config/rig-modbus-labjack.toml against the pymodbus DAQ of
# tests/modbus_daq.py on loopback, for each exchange (`separate`: function 16
# then 3, two round trips; `read-write`: function 23, one) and each loop rate
# (tick 0.5 at realtime.time_scale 1, 2, 4, 8: 1.6 kHz down to 206 Hz; the
# emulated balloon is slowed with the loop), REPS runs each:
#  - the exchange's duration per tick, p50 and p99 (summary.json's
#    driver.request_ns: the DAC written and the sensor read back), which at
#    the slowest rate is the loopback round trip on an idle box;
#  - the fraction of ticks without a new reading (late or dropped);
#  - the steady error of periods 15–20, % of A (or why the run stopped).
# The highest rate with at most 1 % of the ticks without a new reading is
# the one a rig can sustain on this machine.
# Usage: benches/modbus.sh [OUT_DIR] [REPS]   (prints a Markdown table)
# Needs pymodbus (tests/python-requirements.txt); BALLOON_PYTHON, else
# target/python/bin/python as scripts/test makes it.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/bench-modbus}
reps=${2:-3}
python=${BALLOON_PYTHON:-target/python/bin/python}
bin=${CARGO_TARGET_DIR:-target}/release/balloon
scene=config/rig-modbus-labjack.toml
cargo build --release --workspace -q
rm -rf "$out"
mkdir -p "$out"

echo "| exchange | time_scale | loop rate | exchange p50 (µs) | exchange p99 (µs) | ticks without a new reading | steady error (% of A) |"
echo "|---|---|---|---|---|---|---|"
for exchange in separate read-write; do
  for scale in 1 2 4 8; do
    for rep in $(seq "$reps"); do
      dir="$out/$exchange-$scale-$rep"
      mkdir -p "$dir"
      port=$((20000 + RANDOM % 20000))
      sets=(--set "plant.modbus.address=\"127.0.0.1:$port\"" --set "plant.modbus.exchange=\"$exchange\""
        --set "realtime.time_scale=$scale")
      "$bin" scene --scene "$scene" "${sets[@]}" > "$dir/daq-scene.toml"
      "$python" tests/modbus_daq.py --scene "$dir/daq-scene.toml" --port "$port" --ready "$dir/ready" &
      daq=$!
      while [ ! -e "$dir/ready" ]; do sleep 0.05; done
      "$bin" launch --scene "$scene" "${sets[@]}" --instance "bench-modbus-$$" --out "$dir" > "$dir/out.txt" 2> "$dir/err.txt" || true
      kill "$daq"; wait "$daq" 2>/dev/null || true
      "$python" - "$dir/summary.json" "$exchange" "$scale" <<'EOF'
import json, sys
s = json.load(open(sys.argv[1]))
d = s["driver"]
r = d.get("request_ns") or {"p50": 0, "p99": 0}
ticks = max(s["ticks"], 1)
hz = 1 / (0.5 * s["time_unit_seconds"] * float(sys.argv[3]))
err = f'{s["steady_max_error_pct"]:.2f}' if s.get("error") is None else "stopped: " + s["error"].split(": ")[-1][:60]
print(f'| {sys.argv[2]} | {sys.argv[3]} | {hz:.0f} Hz | {r["p50"] / 1e3:.0f} | {r["p99"] / 1e3:.0f} | {100 * d["dropped_readings"] / ticks:.2f} % | {err} |')
EOF
    done
  done
done
