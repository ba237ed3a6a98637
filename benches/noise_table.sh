#!/usr/bin/env bash
# docs/noise.md's tables, made by `balloon study` and `balloon tune`:
#  1. ILC-PD's steady error under sensor noise for each hand-tuned setting:
#     config/fig4-ilc-g5.toml (G = 5, Kp = 2, Kd = 8, tick 0.01) through the
#     mock rig with plant.noise = σ and λ1' estimated, 60 periods, the
#     balloon's steady error over periods 50–60 in % of A; each cell is the
#     median [90th percentile] over plant.seed = 1..20 (`study --over`);
#  2. the tuner's settings for the laser (σ = 1e-4), 3e-4 and the camera
#     (σ = 1e-3), each searched over seeds 1–8 from the best hand-tuned
#     column there, and the 90th percentile on the held-out seeds 9–28 of
#     the hand-tuned and the tuned settings.
# Usage: benches/noise_table.sh [OUT_DIR]   (prints Markdown; about 5 min on 2 cores)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/noise-table}
bin=target/release/balloon
cargo build --release -p balloon -q
rm -rf "$out"
mkdir -p "$out"

base=(--scene config/fig4-ilc-g5.toml --set run.duration=3000 --set 'metrics.steady_periods=[50, 60]'
  --set plant.driver=mock-rig --set control.derivative=estimated)
noise=0,1e-6,1e-5,3e-5,1e-4,3e-4,1e-3
names=("paper's law" "Q 10" "Q 5, γ 0.5" "rate 100" "rate 100, Q 5, γ 0.5" "rate 30, Q 5, γ 0.25")
settings=("" "control.q_filter=10" "control.q_filter=5 control.learning_gain=0.5" "control.rate_filter=100"
  "control.rate_filter=100 control.q_filter=5 control.learning_gain=0.5"
  "control.rate_filter=30 control.q_filter=5 control.learning_gain=0.25")

sets() { for s in $1; do printf -- '--set\n%s\n' "$s"; done; }

for i in "${!names[@]}"; do
  mapfile -t extra < <(sets "${settings[$i]}")
  "$bin" study "${base[@]}" "${extra[@]}" --grid "plant.noise=$noise" --grid plant.seed=1:20:1 \
    --over plant.seed --out "$out/column-$i" >"$out/column-$i.log"
done

echo "| σ of λ1 |$(printf ' %s |' "${names[@]}")"
echo "|---|$(printf -- '---|%.0s' "${names[@]}")"
IFS=, read -r -a sigmas <<<"$noise"
for row in "${!sigmas[@]}"; do
  line="| ${sigmas[$row]} |"
  for i in "${!names[@]}"; do
    # spread.csv: plant.noise,runs,diverged,best,p10,median,p90,worst
    cell=$(awk -F, -v r=$((row + 2)) 'NR == r {
      m = ($6 == "") ? "lost" : sprintf("%.3g", $6); p = ($7 == "") ? "lost" : sprintf("%.3g", $7)
      printf "%s [%s]%s", m, p, ($3 > 0 ? " (" $3 " lost)" : "") }' "$out/column-$i/spread.csv")
    line+=" $cell |"
  done
  echo "$line"
done

echo
echo "| sensor σ | hand-tuned (start) | tuned settings | p90 held out, hand-tuned | p90 held out, tuned | evaluations | wall |"
echo "|---|---|---|---|---|---|---|"
tune() { # σ, then the start's settings
  local sigma=$1; shift
  mapfile -t extra < <(sets "$*")
  local dir="$out/tune-$sigma"
  "$bin" tune "${base[@]}" --set "plant.noise=$sigma" "${extra[@]}" \
    --tune control.kp=0:20 --tune control.kd=0:20 --tune control.q_filter=1:20 \
    --tune control.learning_gain=0.05:1 --tune control.rate_filter=10:300 \
    --seeds 8 --held-out 20 --evaluations 150 --out "$dir" >"$dir.log" 2>/dev/null
  python3 - "$dir/tune.json" "$sigma" "$*" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
keys = [k["key"].split(".")[1] for k in j["knobs"]]
best = ", ".join(f"{k} {v:.3g}" for k, v in zip(keys, j["best"]["seeds"]["settings"]))
fig = lambda e: "lost" if e["objective"] is None else f"{e['objective']:.3g}"
print(f"| {sys.argv[2]} | {sys.argv[3]} | {best} | {fig(j['start']['held_out'])} | {fig(j['best']['held_out'])} | {j['evaluations']} | {j['wall_seconds']:.0f} s |")
PY
}
tune 1e-4 control.rate_filter=100 control.q_filter=5 control.learning_gain=0.5
tune 3e-4 control.rate_filter=30 control.q_filter=5 control.learning_gain=0.25
tune 1e-3 control.rate_filter=30 control.q_filter=5 control.learning_gain=0.25
