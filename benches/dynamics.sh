#!/usr/bin/env bash
# The dynamics analysis's figures (docs/dynamics.md): the timing of the
# 141-value bifurcation diagram over G (target: at most 60 s on 2 cores), the
# diagram over the AC amplitude, and how the largest Lyapunov exponent and K
# change with the measured duration, the tolerance and the RK4 step.
# Usage: benches/dynamics.sh [OUT_DIR]   (prints Markdown tables; needs a release build)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/bench-dynamics}
bin=target/release/balloon
cargo build --release -q
mkdir -p "$out"

echo "Bifurcation over G (141 values, default transient and section):"
load=$(cut -d' ' -f1 /proc/loadavg)
TIMEFORMAT="wall %R s, CPU %U s user + %S s system on $(nproc) cores (load average before: $load)"
time "$bin" bifurcation --over passive.g=2:9:0.05 --out "$out/bifurcation-g"
echo
echo "Bifurcation over the AC amplitude at G = 5, and a zoom on the onset of chaos:"
"$bin" bifurcation --over load.v_ac=0:0.1:0.0025 --out "$out/bifurcation-vac"
"$bin" bifurcation --over load.v_ac=0.004:0.009:0.0001 --out "$out/bifurcation-vac-onset"
echo

row() { # label, then --set arguments
  local label=$1; shift
  local dir="$out/analyze-$(echo "$label" | tr -c 'A-Za-z0-9.=-' '_')"
  "$bin" analyze "$@" --out "$dir" >/dev/null 2>&1 || true
  python3 - "$dir/analysis.json" "$label" <<'PY'
import json, sys
a = json.load(open(sys.argv[1]))
g = lambda v, f: "-" if v is None else format(v, f)
c = a["classification"]
kind = c["kind"] + (f", period {c['period']}" if c["period"] else "")
kind += f", beating {c['envelope_period']:.2f}" if c["beating"] else ""
print(f"| {sys.argv[2]} | {g(a['largest_lyapunov'], '.4g')} | {g(a['lyapunov_per_period'], '.4f')} | "
      f"{g(a['zero_one_k'], '.4f')} | {kind} | {a['compression_fraction']:.4f} | {a['steps']} | {a['wall_seconds']:.2f} |")
PY
}
header() {
  echo "| scene | λ_max (1/t0) | per period | K | class | λ1 < 1 | steps | wall s |"
  echo "|---|---|---|---|---|---|---|---|"
}

echo "Fig. 2's three cases and the conservative one (defaults: 200 + 2000 periods, dopri5 rtol 1e-9):"
echo
header
for g in 3 5 8; do row "G = $g" --scene "config/fig2-g$g.toml"; done
row "G = 8, v_ac = 0, λ1(0) = 2.2" --scene config/fig2-g8.toml --set load.v_ac=0 --set initial.lambda1=2.2
echo
echo "Against the measured duration (periods after the 200 of transient):"
echo
header
for g in 5 8; do
  for periods in 250 500 1000 2000 4000; do
    row "G = $g, $periods periods" --scene "config/fig2-g$g.toml" --set "analysis.duration=$((periods * 50))"
  done
done
echo
echo "Against the tolerance and the integrator (2000 periods):"
echo
header
for g in 5 8; do
  for rtol in 1e-7 1e-8 1e-9 1e-10; do
    row "G = $g, dopri5 rtol $rtol" --scene "config/fig2-g$g.toml" --set "run.rtol=$rtol"
  done
  for tick in 0.02 0.01 0.005; do
    row "G = $g, rk4 h = $tick" --scene "config/fig2-g$g.toml" --set analysis.integrator=rk4 --set "run.tick=$tick"
  done
done
