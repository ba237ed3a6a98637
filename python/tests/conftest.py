"""What the tests of the `balloon` package share: the repository, the CLI built
from it (scripts/test builds both), and the CLI's outputs read without the package."""

import csv
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"


def cli_path() -> Path:
    """The `balloon` binary of this checkout (BALLOON_BIN to use another)."""
    path = Path(os.environ.get("BALLOON_BIN", REPO / "target" / "release" / "balloon"))
    if not path.is_file():
        pytest.fail(f"{path}: build the CLI first (cargo build --release), or set BALLOON_BIN")
    return path


def run_cli(*args, check=True):
    """Run `balloon ARGS...`; its CompletedProcess (text)."""
    done = subprocess.run([str(cli_path()), *map(str, args)], capture_output=True, text=True)
    if check and done.returncode != 0:
        pytest.fail(f"balloon {' '.join(map(str, args))}: exit {done.returncode}\n{done.stderr}")
    return done


def cli_error(*args):
    """The one-line message the CLI refuses ARGS with (exit 2), without its `error: `."""
    done = run_cli(*args, check=False)
    assert done.returncode == 2, (done.returncode, done.stderr)
    line = done.stderr.strip().splitlines()[-1]
    assert line.startswith("error: "), line
    return line[len("error: "):]


def read_csv(path):
    """A CSV file as {column: list of cell text}, read by Python's csv module alone."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return {name: [row[i] for row in rows[1:]] for i, name in enumerate(rows[0])}


def as_floats(cells):
    return np.array([float(c) if c != "" else np.nan for c in cells])


def same_bits(a, b):
    """Equal arrays, NaN where NaN, every other element bit for bit."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


def read_json(path):
    return json.loads(Path(path).read_text())


# What differs between two runs of the same scene: how long they took.
TIMINGS = {"wall_seconds", "cpu_seconds", "ticks_per_second", "started", "finished"}


def without_timings(value):
    if isinstance(value, dict):
        return {k: without_timings(v) for k, v in value.items() if k not in TIMINGS}
    if isinstance(value, list):
        return [without_timings(v) for v in value]
    return value
