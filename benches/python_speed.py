#!/usr/bin/env python3
"""docs/python.md's speed table: the `balloon` package against the CLI and
against plain Python, each pair measured side by side in this one run.

1. The controller's law, per sample: a Python loop of `Controller.step`
   (the Rust session) and of `PurePd.step` (benches/python/pure_pd.py, the
   same PD law in plain Python, checked bit for bit against it by
   python/tests/test_controller.py) over the 100 000 samples of a Fig. 3 run;
   beside them, what a tick of the whole loop costs the CLI in one process
   (`balloon simulate`) and over iceoryx2 (`balloon launch`, lockstep).
2. A study: the same grid run by `balloon.study` and by `balloon study`.

Usage: benches/python_speed.py [--repeat N]   (the interpreter with the
wheel installed, e.g. target/python/bin/python after scripts/test; about 2 min)
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import balloon

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benches" / "python"))
from pure_pd import PurePd  # noqa: E402

BIN = REPO / "target" / "release" / "balloon"
PD = REPO / "config" / "fig3-pd-g5.toml"
GRID = {"control.kind": ["pd", "ilc-pd"], "control.kp": [1, 2, 3, 4, 5], "control.kd": [4, 6, 8, 10, 12]}


def best(repeat, work):
    """The least wall time of `repeat` calls of `work`, and its last result."""
    times, result = [], None
    for _ in range(repeat):
        started = time.perf_counter()
        result = work()
        times.append(time.perf_counter() - started)
    return min(times), result


def cli(*args):
    return subprocess.run([str(BIN), *map(str, args)], check=True, capture_output=True, text=True)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    repeat = parser.parse_args().repeat

    scene = balloon.Scene.load(PD)
    run = balloon.simulate(scene)
    t0 = run.summary["time_unit_seconds"]
    t, lam = run.trace["t"].tolist(), run.trace["lambda1"].tolist()
    rate = ((run.trace["lambda1_dot"] / t0) * t0).tolist()  # as a sensor's reading arrives (core/src/units.rs)
    n = len(t)
    lambda_eq = balloon.Controller(scene).lambda_eq

    def rust_law():
        c = balloon.Controller(scene)
        return [c.step(balloon.Sample(k, t[k], lam[k], lambda1_dot=rate[k])).voltage for k in range(n)]

    def pure_law():
        law = PurePd.of(scene, lambda_eq)
        return [law.step(t[k], lam[k], rate[k]) for k in range(n)]

    rust_s, rust_v = best(repeat, rust_law)
    pure_s, pure_v = best(repeat, pure_law)
    v0 = run.summary["voltage_unit_volts"]
    received = [(v * v0) / v0 for v in rust_v]  # the amplifier's trip to volts and back, as the trace has it
    assert rust_v == pure_v and received == run.trace["voltage"].tolist(), "the two laws and the run disagree"

    with tempfile.TemporaryDirectory() as tmp:
        sim_s, _ = best(repeat, lambda: cli("simulate", "--scene", PD, "--out", Path(tmp) / "sim"))
        sim_loop = json.loads((Path(tmp) / "sim" / "summary.json").read_text())["wall_seconds"]
        cli("launch", "--scene", PD, "--instance", "python-speed", "--out", Path(tmp) / "launch")
        launch_loop = json.loads((Path(tmp) / "launch" / "summary.json").read_text())["wall_seconds"]

        args = [a for key, values in GRID.items() for a in ("--grid", f"{key}={','.join(map(str, values))}")]
        runs = 1
        for values in GRID.values():
            runs *= len(values)
        outs = iter(range(repeat))
        cli_study_s, _ = best(repeat, lambda: cli("study", "--scene", PD, *args, "--out", Path(tmp) / f"study{next(outs)}"))
        py_study_s, results = best(repeat, lambda: balloon.study(scene, GRID))

    us = lambda s: 1e6 * s / n  # noqa: E731
    print(f"# {n} samples of {PD.name}; best of {repeat}; {time.strftime('%Y-%m-%d %H:%M')} UTC")
    print()
    print("| per sample or tick | µs |")
    print("|---|---|")
    print(f"| Python loop of `balloon.Controller.step` (the Rust law) | {us(rust_s):.2f} |")
    print(f"| Python loop of `PurePd.step` (plain Python) | {us(pure_s):.2f} |")
    print(f"| `balloon simulate`: a tick of the whole loop in one process (summary's wall) | {us(sim_loop):.3f} |")
    print(f"| `balloon simulate`: the command, start to exit | {us(sim_s):.3f} |")
    print(f"| `balloon launch`, lockstep: a tick over iceoryx2 (summary's wall) | {us(launch_loop):.2f} |")
    print()
    print(f"| study of {runs} runs ({PD.name}, {' × '.join(GRID)}) | s | runs/s |")
    print("|---|---|---|")
    print(f"| `balloon study` (the command, start to exit) | {cli_study_s:.2f} | {runs / cli_study_s:.0f} |")
    print(f"| `balloon.study` from Python | {py_study_s:.2f} | {runs / py_study_s:.0f} |")
    assert results.rows == runs


if __name__ == "__main__":
    main()
