#!/usr/bin/env bash
# The two-process loop's figures: lockstep round trip and tick rate for each
# wait strategy, realtime lateness at 1 kHz and 10 kHz for each,
# and the physical-time table (time_scale = 1) at 1, 2, 5 and 10 kHz for each.
# Usage: benches/loop.sh [OUT_DIR]   (prints Markdown tables; needs a release build)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/bench-loop}
bin=target/release/balloon
cargo build --release -q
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
for wait in spin hybrid block paced; do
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
  for wait in spin hybrid block paced; do
    "$bin" launch --scene config/fig3-pd-g5.toml --mode realtime --instance "bench-rt-$rate-$wait" \
      --set realtime.wait=$wait --set realtime.time_scale="$scale" --set run.duration="$duration" \
      --set metrics.steady_periods="[1, 1]" --out "$out/realtime-$rate-$wait" >/dev/null
    row "$out/realtime-$rate-$wait" "$rate Hz, $wait"
  done
done
echo
echo "Physical time (time_scale = 1), ILC-PD G = 5 (config/rig-realtime-g5.toml), 60 periods each;"
echo "the true steady error (max |λ1d − λ1| over periods 15–60) against lockstep at the same tick:"
echo
echo "| rate, wait | late % | missing % | longest gap | lateness p50 µs | p99 | p99.9 | max | RTT p50 µs | p99 | CPU plant | CPU controller | error % of A | lockstep % of A | ratio |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
# ILC-PD needs a whole number of ticks per period 50: N ticks per period give
# tick 50/N and a rate N/(50·t0); N = 61, 122, 304, 608 are 1.00, 2.01, 5.00, 10.01 kHz.
for n in 61 122 304 608; do
  tick=$(python3 -c "print(50/$n)")
  # At the normal scheduler, as this table was made before the rig scene
  # claimed real-time scheduling (benches/scheduling.sh measures that).
  sets=(--set run.tick="$tick" --set run.duration=3000 --set "metrics.steady_periods=[15, 60]"
    --set realtime.priority=0 --set "realtime.plant_cpus=[]" --set "realtime.controller_cpus=[]"
    --set realtime.lock_memory=false)
  "$bin" launch --scene config/rig-realtime-g5.toml --mode lockstep --instance "bench-pt-ls-$n" \
    "${sets[@]}" --out "$out/physical-$n-lockstep" >/dev/null
  for wait in spin block hybrid paced; do
    "$bin" launch --scene config/rig-realtime-g5.toml --mode realtime --instance "bench-pt-$n-$wait" \
      "${sets[@]}" --set realtime.wait=$wait --out "$out/physical-$n-$wait" >/dev/null || true
    python3 - "$out/physical-$n-$wait" "$out/physical-$n-lockstep" "$wait" <<'PY'
import json, sys
s = json.load(open(sys.argv[1] + "/summary.json"))
ls = json.load(open(sys.argv[2] + "/summary.json"))
rt, r = s["realtime"], s["ipc"]["round_trip_ns"]
l = rt["lateness_ns"]
ctl = (s.get("daemons") or {}).get("controller") or {}
us = lambda ns: f"{ns/1000:.1f}"
pct = lambda n: f"{100 * n / rt['ticks']:.2f}"
e, e0 = s["steady_max_error_pct"], ls["steady_max_error_pct"]
cols = [f"{1/rt['period_seconds']/1000:.2f} kHz, {sys.argv[3]}", pct(rt["late_commands"]), pct(rt["missing_commands"]),
        str(rt["longest_gap_ticks"]), us(l["p50"]), us(l["p99"]), us(l["p999"]), us(l["max"]), us(r["p50"]), us(r["p99"]),
        f"{rt['cpu_share']:.2f}", f"{ctl.get('cpu_share', float('nan')):.2f}", f"{e:.4f}", f"{e0:.4f}", f"{e/e0:.2f}"]
print("| " + " | ".join(cols) + " |")
PY
  done
done
