"""study: the CLI's results.csv, in parallel with the GIL released; Ctrl-C stops it."""

import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

import balloon
from conftest import CONFIG, as_floats, cli_error, read_csv, run_cli

SCENE = CONFIG / "fig3-pd-g5.toml"
# Short runs: 4 periods, the steady window the last two.
SETS = {"run.duration": 200.0, "metrics.steady_periods": [2, 4]}
CLI_SETS = ["--set", "run.duration=200", "--set", "metrics.steady_periods=[2,4]"]


def scene():
    s = balloon.Scene.load(SCENE)
    s.update(SETS)
    return s


def test_a_study_has_the_clis_results(tmp_path):
    grid = {"control.kind": ["pd", "ilc-pd"], "control.kp": [1, 2.5], "control.kd": "4:8:4"}
    run_cli("study", "--scene", SCENE, *CLI_SETS, "--grid", "control.kind=pd,ilc-pd",
            "--grid", "control.kp=1,2.5", "--grid", "control.kd=4:8:4", "--jobs", 2, "--out", tmp_path)
    results = balloon.study(scene(), grid, jobs=2)
    cells = read_csv(tmp_path / "results.csv")
    assert results.columns == list(cells)
    assert results.rows == 8
    assert list(results["run"]) == list(range(8))
    assert results["control.kind"] == cells["control.kind"]
    for name in ("control.kp", "control.kd", "steady_max_error", "steady_max_error_pct"):
        assert np.array_equal(results[name], as_floats(cells[name]), equal_nan=True), name
    for name in ("stable", "diverged"):
        assert list(results[name]) == [c == "true" for c in cells[name]], name
    assert list(results["ticks"]) == [int(c) for c in cells["ticks"]]
    assert results["error"] == [c or None for c in cells["error"]]
    assert results["stable"].any()


def test_progress_counts_every_run():
    seen = []
    balloon.study(scene(), {"control.kp": [1, 2, 3]}, jobs=1, progress=lambda done, total: seen.append((done, total)))
    assert seen[-1] == (3, 3)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


@pytest.mark.parametrize(
    "grid, arg",
    [
        ({"control.nope": [1, 2]}, "control.nope=1,2"),
        ({"control.kp": "3:1:1"}, "control.kp=3:1:1"),
        ({"control.kind": ["pd", "fuzzy"]}, "control.kind=pd,fuzzy"),
    ],
)
def test_a_bad_grid_is_a_value_error_with_the_clis_message(grid, arg, tmp_path):
    expected = cli_error("study", "--scene", SCENE, *CLI_SETS, "--grid", arg, "--out", tmp_path)
    with pytest.raises(ValueError) as refused:
        balloon.study(scene(), grid)
    assert str(refused.value) == expected
    with pytest.raises(ValueError, match="jobs = 0"):
        balloon.study(scene(), {"control.kp": [1]}, jobs=0)


def test_a_study_releases_the_gil():
    # 60 runs of 20 periods, one thread: seconds of work, during
    # which a Python thread that needs the GIL for every step keeps counting.
    counts = []
    stop = threading.Event()

    def count():
        n = 0
        while not stop.is_set():
            n += 1
        counts.append(n)

    def counting(work):
        stop.clear()
        thread = threading.Thread(target=count)
        thread.start()
        work()
        stop.set()
        thread.join()

    started = time.perf_counter()
    counting(lambda: balloon.study(balloon.Scene.load(SCENE), {"control.kp": np.linspace(1, 3, 60)}, jobs=1))
    took = time.perf_counter() - started
    counting(lambda: time.sleep(took))
    during, alone = counts
    assert took > 0.5, f"the study took {took:.2f} s: too short to tell"
    # Held by the study, the GIL would stop the thread for the study's whole
    # length; released, it counts at its own pace (loose bound: on a busy
    # machine the study and the thread share the cores).
    assert during > 0.25 * alone, (during, alone, took)


CTRL_C = textwrap.dedent(
    """
    import sys, balloon
    scene = balloon.Scene.load(sys.argv[1])
    scene.set("run.duration", 20000.0)  # 400 periods: a fraction of a second a run
    runs = 400
    done = 0
    def progress(now, total):
        global done
        if now >= 1 and done == 0:
            print("running", flush=True)
        done = now
    try:
        balloon.study(scene, {"control.kp": [1 + i / runs for i in range(runs)]}, jobs=2, progress=progress)
        print("not interrupted", flush=True)
    except KeyboardInterrupt:
        print("interrupted", done, runs, flush=True)
    # Still usable: another study runs to its end.
    scene.update({"run.duration": 100.0, "metrics.steady_periods": [1, 2]})
    again = balloon.study(scene, {"control.kp": [1, 2]})
    print("again", again.rows, bool(again["stable"].all()), flush=True)
    """
)


def test_ctrl_c_stops_a_study_and_leaves_python_usable():
    child = subprocess.Popen(
        [sys.executable, "-c", CTRL_C, str(SCENE)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        # Wait for the event, not for a time: the first run is done.
        assert child.stdout.readline().strip() == "running"
        child.send_signal(signal.SIGINT)
        out, err = child.communicate(timeout=300)
    finally:
        child.kill()
    lines = out.split("\n")
    assert child.returncode == 0, err
    word, done, runs = lines[0].split()
    assert word == "interrupted", out
    # Stopped after the runs in flight, long before the 400th.
    assert 1 <= int(done) < int(runs), out
    assert lines[1] == "again 2 True", out
