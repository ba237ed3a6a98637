#!/usr/bin/env bash
# The two-process loop's figures: lockstep round trip and tick rate for each
# wait strategy, and realtime lateness at 1 kHz and 10 kHz for each.
# Usage: benches/loop.sh [OUT_DIR]   (prints Markdown tables; needs a release build)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/bench-loop}
bin=target/release/balloon
cargo build --release --workspace -q
mkdir -p "$out"
row() { # dir label
  python3 - "$1" "$2" <<'PY'
import json, sys
s = json.load(open(sys.argv[1] + "/summary.json"))
ipc, rt = s["ipc"], s.get("realtime")
us = lambda ns: f"{ns/1000:.1f}"
r = ipc["round_trip_ns"]
cols = [sys.argv[2], us(r["p50"]), us(r["p99"]), us(r["p999"]), us(r["max"])]
if rt:
    l = rt["lateness_ns"]
    cols += [str(rt["ticks"]), str(rt["late_commands"]), str(rt["missing_commands"]),
             us(l["p50"]), us(l["p99"]), us(l["p999"]), us(l["max"]), f"{rt['cpu_share']:.2f}"]
else:
    cols += [f"{ipc['ticks_per_second']:.0f}"]
print("| " + " | ".join(cols) + " |")
PY
}
echo "Lockstep, built-in ILC-PD scene (100 000 ticks):"
echo
echo "| wait | RTT p50 µs | p99 | p99.9 | max | ticks/s |"
echo "|---|---|---|---|---|---|"
for wait in spin hybrid block; do
  "$bin" launch --instance "bench-ls-$wait" --set realtime.wait=$wait --out "$out/lockstep-$wait" >/dev/null
  row "$out/lockstep-$wait" "$wait"
done
echo
echo "Realtime, PD G = 5 (fig3-pd-g5), 5 s of ticks each:"
echo
echo "| rate, wait | RTT p50 µs | p99 | p99.9 | max | ticks | late | missing | lateness p50 µs | p99 | p99.9 | max | plant CPU |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
# time_scale = period / (tick · t0), t0 = 1.2152872 ms, tick 0.01.
for rate in 1000 10000; do
  scale=$(python3 -c "print(1/($rate*0.01*1.2152872405e-3))")
  duration=$(python3 -c "print(5*$rate*0.01)")
  for wait in spin hybrid block; do
    "$bin" launch --scene config/fig3-pd-g5.toml --mode realtime --instance "bench-rt-$rate-$wait" \
      --set realtime.wait=$wait --set realtime.time_scale="$scale" --set run.duration="$duration" \
      --set metrics.steady_periods="[1, 1]" --out "$out/realtime-$rate-$wait" >/dev/null
    row "$out/realtime-$rate-$wait" "$rate Hz, $wait"
  done
done
