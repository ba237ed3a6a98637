#!/usr/bin/env bash
# The loop's deadlines on a busy machine, with and without real-time
# scheduling (issue 29): config/rig-realtime-g5.toml at 1.6 and 8 kHz, 6000
# and 30 000 ticks (3.7 s each), on an idle machine and under stress-ng on
# every CPU (--cpu), memory pressure (--vm) and disk I/O (--hdd), at
#   normal: the normal scheduler, no pinning, memory not locked, hybrid waits (before issue 29);
#   fifo:   the same at realtime.priority = 80;
#   rig:    the rig scene's keys (FIFO 80, plant on CPU 1, controller on CPU 0, memory locked,
#           paced waits);
#   rig+hybrid: the same with hybrid waits (1.6 kHz, idle and --cpu);
#   rig+poll: the same with realtime.cpu_idle = "poll" (1.6 kHz, idle and --cpu).
# The true steady error (periods 50–60, the model's exact state against the
# reference) is set against lockstep's at the same tick.
# Usage: benches/scheduling.sh [OUT_DIR]   (root or CAP_SYS_NICE; 2 CPUs or more; prints a Markdown table)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/bench-scheduling}
bin=target/release/balloon
cargo build --release -q
mkdir -p "$out"
normal=(--set realtime.priority=0 --set "realtime.plant_cpus=[]" --set "realtime.controller_cpus=[]" --set realtime.lock_memory=false
  --set 'realtime.wait="hybrid"')
fifo=(--set realtime.priority=80 --set "realtime.plant_cpus=[]" --set "realtime.controller_cpus=[]" --set realtime.lock_memory=false
  --set 'realtime.wait="hybrid"')
rig=()
poll=(--set 'realtime.cpu_idle="poll"')
hybrid=(--set 'realtime.wait="hybrid"')
declare -A ticks=([1.6]=0.5 [8]=0.1)
declare -A substeps=([1.6]=1 [8]=2)
declare -A loads=([idle]="" [cpu]="--cpu 0" [vm]="--vm 2 --vm-bytes 25%" [hdd]="--hdd 2")
row() { # dir lockstep-dir label
  python3 - "$@" <<'PY'
import json, sys
s = json.load(open(sys.argv[1] + "/summary.json"))
ls = json.load(open(sys.argv[2] + "/summary.json"))
rt, r = s["realtime"], s["ipc"]["round_trip_ns"]
l = rt["lateness_ns"]
ctl = (s.get("daemons") or {}).get("controller") or {}
g = s.get("scheduling") or {}
us = lambda ns: f"{ns/1000:.1f}" if ns < 1e6 else f"{ns/1e6:.1f} ms"
pct = lambda n: f"{100 * n / max(rt['ticks'], 1):.2f}"
e, e0 = s.get("steady_max_error_pct"), ls["steady_max_error_pct"]
faults = g.get("minor_faults", 0) + g.get("major_faults", 0)
cols = [sys.argv[3], pct(rt["late_commands"]), pct(rt["missing_commands"]),
        us(l["p99"]), us(l["p999"]), us(l["max"]), us(r["p50"]), us(r["p99"]),
        f"{rt['cpu_share']:.2f} / {ctl.get('cpu_share', float('nan')):.2f}", str(faults),
        f"{e / e0:.2f}" if e is not None and s["exit_code"] == 0 else f"exit {s['exit_code']}"]
print("| " + " | ".join(cols) + " |")
PY
}
echo "| rate, load, scheduling | late % | missing % | lateness p99 µs | p99.9 | max | RTT p50 µs | p99 | CPU plant / controller | plant loop faults | error ÷ lockstep |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
for rate in 1.6 8; do
  sets=(--set run.tick="${ticks[$rate]}" --set run.substeps="${substeps[$rate]}" --set run.duration=3000
        --set "metrics.steady_periods=[50, 60]")
  "$bin" launch --scene config/rig-realtime-g5.toml --mode lockstep --instance "bench-sched-ls" \
    "${sets[@]}" "${normal[@]}" --out "$out/$rate-lockstep" >/dev/null
  for load in idle cpu vm hdd; do
    schedules=(normal fifo rig)
    [ "$rate" = 1.6 ] && [ "$load" != vm ] && [ "$load" != hdd ] && schedules+=(rig+hybrid rig+poll)
    for sched in "${schedules[@]}"; do
      case $sched in
        normal) keys=("${normal[@]}") ;;
        fifo) keys=("${fifo[@]}") ;;
        rig) keys=("${rig[@]}") ;;
        rig+hybrid) keys=("${hybrid[@]}") ;;
        rig+poll) keys=("${poll[@]}") ;;
      esac
      stress=""
      if [ -n "${loads[$load]}" ]; then
        # shellcheck disable=SC2086
        stress-ng ${loads[$load]} --timeout 60s --quiet & stress=$!
        sleep 2
      fi
      dir="$out/$rate-$load-$sched"
      "$bin" launch --scene config/rig-realtime-g5.toml --instance "bench-sched" \
        "${sets[@]}" "${keys[@]}" --out "$dir" >/dev/null 2>"$dir.log" || true
      if [ -n "$stress" ]; then kill "$stress" 2>/dev/null; wait "$stress" 2>/dev/null || true; fi
      row "$dir" "$out/$rate-lockstep" "$rate kHz, $load, $sched"
    done
  done
done
