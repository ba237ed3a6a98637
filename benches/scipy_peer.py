#!/usr/bin/env python3
"""A peer measured side by side: SciPy's solve_ivp (DOP853) on the scene of a
`balloon simulate` run, with the run's own tolerances.

Usage: benches/scipy_peer.py OUT_DIR   (OUT_DIR from `balloon simulate ... --out OUT_DIR`)

Reads the resolved scene and λ_eq from OUT_DIR/summary.json and the final state
from OUT_DIR/trace.csv, integrates the same equation (paper Eq. 11, written
here independently of the Rust code) over the same span, and prints one JSON
line: both wall times, their ratio, and the difference of the final states.
Exits 1 if the difference exceeds 100 × rtol × |λ1| (tolerances bound the local
error; the global one accumulates).
"""
import csv
import json
import math
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp


def main(out_dir):
    summary = json.load(open(f"{out_dir}/summary.json"))
    sc = summary["scene"]
    if sc["material"]["law"] != "gent" or not sc["passive"]["enabled"] or sc["control"]["kind"] != "none":
        sys.exit("the peer implements the open-loop Gent balloon with a layer only")
    a = sc["geometry"]["r1_over_h1"]
    G, M, rho = sc["passive"]["g"], sc["passive"]["m"], sc["passive"]["density_ratio"]
    J = sc["material"]["jlim"]
    P, vdc, vac, om = (sc["load"][k] for k in ("pressure", "v_dc", "v_ac", "omega"))
    rtol, atol = sc["run"]["rtol"], sc["run"]["atol"]
    rows = list(csv.reader(open(f"{out_dir}/trace.csv")))[1:]
    t_end = float(rows[-1][0])
    ours = np.array([float(rows[-1][1]), float(rows[-1][2])])
    l0 = sc["initial"].get("lambda1", summary["lambda_eq"])

    def f(t, y):
        l, v = y
        l2 = (1 + (l**3 - 1) / G**3) ** (1 / 3)
        k = l / (G * l2)
        phi = vdc + vac * math.sin(om * t)
        q = (k**4 / 2 - 2 * k + 1.5) / (1 / (rho * a * l * l) + l * (1 - k))
        gent = 2 * (l - l**-5) / (1 - (2 * l * l + l**-4 - 3) / J)
        layer = M * a * l * (l - l2) / (2 * l2) * (4 + (1 / l + 1 / l2) * (1 / l**2 + 1 / l2**2))
        g = gent - P * l * l - 2 * phi * phi * l**3 + layer
        return [v, -q * v * v - g / (1 + rho * a * l**3 * (1 - k))]

    started = time.perf_counter()
    sol = solve_ivp(f, (0.0, t_end), [l0, sc["initial"]["lambda1_dot"]], method="DOP853", rtol=rtol, atol=atol)
    scipy_seconds = time.perf_counter() - started
    theirs = sol.y[:, -1]
    diff = float(np.max(np.abs(theirs - ours)))
    result = {
        "t_end": t_end,
        "rtol": rtol,
        "atol": atol,
        "scipy_seconds": scipy_seconds,
        "scipy_steps": int(sol.t.size - 1),
        "scipy_rhs_evals": int(sol.nfev),
        "ours_seconds": summary["wall_seconds"],
        "ours_steps": summary["steps"],
        "speedup": scipy_seconds / summary["wall_seconds"],
        "final_difference": diff,
        "agrees": bool(diff <= 100 * rtol * abs(theirs[0])),
    }
    print(json.dumps(result))
    sys.exit(0 if result["agrees"] else 1)


if __name__ == "__main__":
    main(sys.argv[1])
