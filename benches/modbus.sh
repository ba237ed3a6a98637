#!/usr/bin/env bash
# What the Modbus TCP link costs the loop, judged against the balloon itself
# (docs/drivers.md): the ILC-PD scene of config/rig-modbus-labjack.toml (its
# real-time scheduling: the loops at SCHED_FIFO 80) against `balloon-daq` (the
# DAQ box with the balloon behind its registers, at FIFO 90, recording its
# truth) on loopback, for each exchange (`separate`: function 16 then 3, two
# round trips; `read-write`: function 23, one), each loop rate (tick 0.5 at
# realtime.time_scale 1, 2, 4, 8: 1.6 kHz down to 206 Hz; the emulated
# balloon is slowed with the loop) and each stamp (`mid`: the middle of the
# round trip; `box`: the box's own clock, a 40 MHz counter next to AIN0 that
# runs 30 ppm fast), REPS runs each:
#  - the exchange's duration per tick, p50 and p99 (summary.json's
#    driver.request_ns: the DAC written and the sensor read back);
#  - the fraction of ticks without a new reading (late or dropped);
#  - the median of periods 10–20's worst errors, % of A: true (the box's λ1
#    at the ticks, `balloon truth`) and sensed (the run's own figure);
#  - each reading's stamp against the instant the box took it, |·| p50 and
#    max, µs;
#  - when each setpoint landed after its tick was due, p50 and p99, µs;
#  - the loop's own lateness p99 (a VM that stalls the loop stalls the box's
#    balloon with it).
# Usage: benches/modbus.sh [OUT_DIR] [REPS]   (prints a Markdown table)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/bench-modbus}
reps=${2:-3}
bin=${CARGO_TARGET_DIR:-target}/release/balloon
daq_bin=${CARGO_TARGET_DIR:-target}/release/balloon-daq
scene=config/rig-modbus-labjack.toml
cargo build --release -q
rm -rf "$out"
mkdir -p "$out"

echo "| exchange | loop | stamp | exchange p50 / p99 (µs) | ticks without a new reading | true error, periods 10–20 median (% of A) | sensed (% of A) | stamp − truth, p50 / max (µs) | setpoint lands, p50 / p99 (µs) | loop lateness p99 (µs) |"
echo "|---|---|---|---|---|---|---|---|---|---|"
for exchange in separate read-write; do
  for scale in 1 2 4 8; do
    for stamp in mid box; do
      for rep in $(seq "$reps"); do
        dir="$out/$exchange-$scale-$stamp-$rep"
        mkdir -p "$dir"
        sets=(--set "plant.modbus.exchange=\"$exchange\"" --set "realtime.time_scale=$scale")
        daq_args=()
        if [ "$stamp" = box ]; then
          sets+=(--set 'plant.modbus.clock={register = 2, hz = 40e6}')
          daq_args=(--clock-ppm 30)
        fi
        "$daq_bin" --scene "$scene" "${sets[@]}" --listen 127.0.0.1:0 --ready "$dir/ready" \
          --priority 90 --truth "$dir/box.csv" "${daq_args[@]}" &
        daq=$!
        until grep -q . "$dir/ready" 2>/dev/null; do sleep 0.05; done
        address=$(cat "$dir/ready")
        "$bin" launch --scene "$scene" "${sets[@]}" --set "plant.modbus.address=\"$address\"" \
          --instance "bench-modbus-$$" --out "$dir/run" > "$dir/out.txt" 2> "$dir/err.txt" || true
        kill -TERM "$daq"; wait "$daq" 2>/dev/null || true
        "$bin" truth --run "$dir/run" --box "$dir/box.csv" --json > "$dir/truth.json" 2> "$dir/truth.err" || true
        python3 - "$dir" "$exchange" "$scale" "$stamp" <<'EOF'
import json, sys
d, exchange, scale, stamp = sys.argv[1:]
s = json.load(open(f"{d}/run/summary.json"))
try:
    j = json.load(open(f"{d}/truth.json"))
except ValueError:
    j = None
dr = s["driver"]
r = dr.get("request_ns") or {"p50": 0, "p99": 0}
ticks = max(s["ticks"], 1)
hz = 1 / (0.5 * s["time_unit_seconds"] * float(scale))
fmt = lambda v: "–" if v is None else f"{v:.3f}"
if s.get("error") is not None:
    true = sensed = "stopped: " + s["error"].split(": ")[-1][:50]
    st = lands = "–"
else:
    true, sensed = fmt(j["true_error"]["median_10_20_pct"]), fmt(j["sensed_error"]["median_10_20_pct"])
    e, i = j["stamping"]["error"], j["input"]["delay"]
    st = f'{e["p50_abs_us"]:.1f} / {e["max_abs_us"]:.1f}'
    lands = f'{i["p50_abs_us"]:.0f} / {i["p99_abs_us"]:.0f}'
lateness = s["realtime"]["lateness_ns"]["p99"] / 1e3
print(f'| {exchange} | {hz:.0f} Hz | {stamp} | {r["p50"] / 1e3:.0f} / {r["p99"] / 1e3:.0f} | {100 * dr["dropped_readings"] / ticks:.2f} % | {true} | {sensed} | {st} | {lands} | {lateness:.0f} |')
EOF
      done
    done
  done
done
