#!/usr/bin/env bash
# What a Modbus RTU serial line costs the loop (docs/drivers.md, "Modbus RTU on
# a serial line"): the ILC-PD scene of config/rig-modbus-rtu.toml against
# `balloon-daq --pty` (the box on a pseudo-terminal, pacing each frame at the
# line's baud: its bytes at 10 bits each for 8N1, and the inter-frame silence),
# at 115 200 and 1 000 000 baud, with the spec's silence (1.75 ms above
# 19 200 baud) and with 3.5 character times, for each exchange (`separate`:
# function 16 then 3; `read-write`: function 23) and each loop rate (tick 0.5
# at realtime.time_scale 32 down to 1: 51 Hz to 1.6 kHz), REPS runs each.
#
# First the arithmetic: the bytes of a tick's frames (function 16 writing 2
# registers: 13 bytes, its answer 8; function 3 reading 2: 8 and 9; function
# 23: 17 and 9) at the baud, and one silence after each frame (the box's
# before it answers, the plant's before its next request), µs a tick, and the
# highest loop rate that leaves room for it. Then, per run: the exchange's
# duration (summary.json's driver.request_ns, p50 and p99: the DAC written
# and the sensor read, the plant's silence before a request included), the
# fraction of ticks without a new reading, the median of periods 10–20's
# worst errors and the steady error of periods 15–20 (% of A, or why the run
# stopped), and the loop's own lateness p99.
# Measured on this 2-core VM (2026-12-23, two runs of REPS 1; the per-rate table and
# what it means: docs/drivers.md, "Modbus RTU on a serial line"):
# | baud | silence (µs) | exchange | bytes a tick | silences a tick | the line a tick | highest rate it allows | exchange p50 measured, first run (µs): at 51 Hz / back to back | highest rate measured with ≤ 1 % of ticks without a new reading |
# |---|---|---|---|---|---|---|---|---|
# | 115 200 | 1 750 (spec) | separate | 38: 3 299 µs | 4 × 1 750 | 10 299 µs | 97 Hz | 8 946 / 10 592–10 707 | 51 Hz (0.05 %; 103 Hz: 9.4 %) |
# | 115 200 | 1 750 (spec) | read-write | 26: 2 257 µs | 2 × 1 750 | 5 757 µs | 174 Hz | 4 248 / 5 976–6 103 | 103 Hz (0.05 %; 206 Hz: 18.9 %) |
# | 115 200 | 304 (3.5 chars) | separate | 38: 3 299 µs | 4 × 304 | 4 515 µs | 222 Hz | 4 592 / 4 854–5 063 | 206 Hz (0.25 %; 411 Hz: 50.7 %) |
# | 115 200 | 304 (3.5 chars) | read-write | 26: 2 257 µs | 2 × 304 | 2 865 µs | 349 Hz | 2 771 / 3 025–3 056 | 206 Hz (0.70 %; 411 Hz: 21.1 %) |
# | 1 000 000 | 1 750 (spec) | separate | 38: 380 µs | 4 × 1 750 | 7 380 µs | 136 Hz | 6 013 / 7 770–7 832 | 103 Hz (0.55 %; 206 Hz: 38.2 %) |
# | 1 000 000 | 1 750 (spec) | read-write | 26: 260 µs | 2 × 1 750 | 3 760 µs | 266 Hz | 2 212 / 3 908–3 973 | 206 Hz (0.30 %; 411 Hz: 39.2 %) |
# | 1 000 000 | 35 (3.5 chars) | separate | 38: 380 µs | 4 × 35 | 520 µs | 1 923 Hz | 807 / 694–845 | 823 Hz (0.75 %; 1 646 Hz: 24.8 %) |
# | 1 000 000 | 35 (3.5 chars) | read-write | 26: 260 µs | 2 × 35 | 330 µs | 3 030 Hz | 483 / 400–608 | 823 Hz (0.20–0.60 %); 1 646 Hz, the fastest loop run, at its edge (0.70 %, 5.25 %) |
# Usage: benches/modbus_rtu.sh [OUT_DIR] [REPS]   (prints Markdown tables)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/bench-modbus-rtu}
reps=${2:-1}
bin=${CARGO_TARGET_DIR:-target}/release/balloon
daq_bin=${CARGO_TARGET_DIR:-target}/release/balloon-daq
scene=config/rig-modbus-rtu.toml
cargo build --release -q
rm -rf "$out"
mkdir -p "$out"

# µs a tick on the line, and the highest rate it allows: baud, silence (s or
# "spec"), exchange.
arithmetic() {
  python3 - "$@" <<'EOF'
import sys
baud, silence, exchange = int(sys.argv[1]), sys.argv[2], sys.argv[3]
char = 10 / baud
gap = (1.75e-3 if baud > 19200 else 3.5 * char) if silence == "spec" else float(silence)
frames = [13, 8, 8, 9] if exchange == "separate" else [17, 9]
us = (sum(frames) * char + len(frames) * gap) * 1e6
spec = " (spec)" if silence == "spec" else ""
print(f"| {baud} | {gap * 1e6:.0f}{spec} | {exchange} | {' + '.join(map(str, frames))} = {sum(frames)} bytes: {sum(frames) * char * 1e6:.0f} µs | {len(frames)} × {gap * 1e6:.0f} = {len(frames) * gap * 1e6:.0f} µs | {us:.0f} µs | {1e6 / us:.0f} Hz |")
EOF
}

silences() {
  # The spec's, and 3.5 characters of 10 bits at the baud.
  echo spec
  python3 -c "print(f'{3.5 * 10 / $1:.6f}')"
}

echo "| baud | silence (µs) | exchange | bytes a tick | silences a tick | the line a tick | highest rate |"
echo "|---|---|---|---|---|---|---|"
for baud in 115200 1000000; do
  for silence in $(silences $baud); do
    for exchange in separate read-write; do
      arithmetic "$baud" "$silence" "$exchange"
    done
  done
done
echo
echo "| baud | silence (µs) | exchange | loop rate | exchange p50 (µs) | exchange p99 (µs) | ticks without a new reading | periods 10–20 median (% of A) | steady error (% of A) | loop lateness p99 (µs) |"
echo "|---|---|---|---|---|---|---|---|---|---|"
for baud in 115200 1000000; do
  for silence in $(silences $baud); do
    for exchange in separate read-write; do
      for scale in 32 16 8 4 2 1; do
        for rep in $(seq "$reps"); do
          dir="$out/$baud-$silence-$exchange-$scale-$rep"
          mkdir -p "$dir"
          sets=(--set "plant.modbus.serial.baud=$baud" --set "plant.modbus.exchange=\"$exchange\""
                --set "realtime.time_scale=$scale")
          if [ "$silence" != spec ]; then sets+=(--set "plant.modbus.serial.silence=$silence"); fi
          "$daq_bin" --scene "$scene" "${sets[@]}" --pty "$dir/line" --ready "$dir/ready" --priority 90 \
            2> "$dir/daq-err.txt" &
          daq=$!
          until grep -q . "$dir/ready" 2>/dev/null; do sleep 0.05; done
          "$bin" launch --scene "$scene" "${sets[@]}" --set "plant.modbus.serial.device=\"$dir/line\"" \
            --instance "bench-modbus-rtu-$$" --out "$dir" > "$dir/out.txt" 2> "$dir/err.txt" || true
          # A box that ended before the run did says why in daq-err.txt.
          kill "$daq" 2>/dev/null || echo "the box had ended: $(cat "$dir/daq-err.txt")" >&2
          wait "$daq" 2>/dev/null || true
          python3 - "$dir/summary.json" "$baud" "$silence" "$exchange" "$scale" <<'EOF'
import json, sys
s = json.load(open(sys.argv[1]))
d = s["driver"]
r = d.get("request_ns") or {"p50": 0, "p99": 0}
ticks = max(s["ticks"], 1)
hz = 1 / (0.5 * s["time_unit_seconds"] * float(sys.argv[5]))
a = s["amplitude"]
late = sorted(e / a * 100 for e in s["period_max_error"][9:20])
median = f"{late[len(late) // 2]:.2f}" if len(late) == 11 else "–"
err = f'{s["steady_max_error_pct"]:.2f}' if s.get("error") is None else "stopped: " + s["error"].split(": ")[-1][:60]
lateness = s["realtime"]["lateness_ns"]["p99"] / 1e3
silence = "1750 (spec)" if sys.argv[3] == "spec" else f"{float(sys.argv[3]) * 1e6:.0f}"
print(f'| {sys.argv[2]} | {silence} | {sys.argv[4]} | {hz:.0f} Hz | {r["p50"] / 1e3:.0f} | {r["p99"] / 1e3:.0f} | {100 * d["dropped_readings"] / ticks:.2f} % | {median} | {err} | {lateness:.0f} |')
EOF
        done
      done
    done
  done
done
