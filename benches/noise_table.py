#!/usr/bin/env python3
"""The table of docs/noise.md: ILC-PD's steady error under sensor noise.

Runs `balloon launch` (lockstep) of config/fig4-ilc-g5.toml with the
`mock-rig` driver and `control.derivative = estimated` for each noise level
and each filter setting, and prints a Markdown table of the steady error
(max |λ1d − λ1| of the balloon over periods 50–60 of a 60-period run, % of
A), marked ↑ where it is still growing (the mean error of periods 51–60
more than 1.2 times that of periods 41–50).

    cargo build --release --workspace && python3 benches/noise_table.py

Takes about two minutes on two cores; the seed is fixed, so the numbers repeat.
"""

import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BALLOON = os.path.join(ROOT, "target", "release", "balloon")

NOISE = ["0", "1e-6", "1e-5", "3e-5", "1e-4", "3e-4", "1e-3"]

SETTINGS = [
    ("paper's law", []),
    ("Q 10", ["control.q_filter=10"]),
    ("Q 5, γ 0.5", ["control.q_filter=5", "control.learning_gain=0.5"]),
    ("rate 100", ["control.rate_filter=100"]),
    ("rate 100, Q 5, γ 0.5", ["control.rate_filter=100", "control.q_filter=5", "control.learning_gain=0.5"]),
    ("rate 30, Q 5, γ 0.25", ["control.rate_filter=30", "control.q_filter=5", "control.learning_gain=0.25"]),
]


def run(noise, sets, out):
    args = [BALLOON, "launch", "--scene", "config/fig4-ilc-g5.toml", "--mode", "lockstep",
            "--instance", f"noise-table-{os.getpid()}", "--out", out]
    common = ["run.duration=3000", "metrics.steady_periods=[50, 60]", "plant.driver=mock-rig",
              "control.derivative=estimated", f"plant.noise={noise}"]
    for s in common + sets:
        args += ["--set", s]
    done = subprocess.run(args, cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"{' '.join(args)}: exit {done.returncode}\n{done.stderr}")
    with open(os.path.join(out, "summary.json")) as f:
        s = json.load(f)
    e = s["period_max_error"]
    return s["steady_max_error_pct"], sum(e[50:60]) / sum(e[40:50])


def main():
    print("| σ of λ1 | " + " | ".join(name for name, _ in SETTINGS) + " |")
    print("|---|" + "---|" * len(SETTINGS))
    with tempfile.TemporaryDirectory() as tmp:
        for noise in NOISE:
            cells = []
            for name, sets in SETTINGS:
                pct, trend = run(noise, sets, os.path.join(tmp, "run"))
                mark = " ↑" if trend > 1.2 else ""
                cells.append(f"{pct:.3g}{mark}")
            print(f"| {noise} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
