"""study: the CLI's results.csv, in parallel with the GIL released; Ctrl-C stops it."""

import math
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

import balloon
from conftest import CONFIG, as_floats, cli_error, read_csv, run_cli, same_bits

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
        assert same_bits(results[name], as_floats(cells[name])), name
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
    for jobs in (0, -2):
        with pytest.raises(ValueError, match=f"jobs = {jobs}: the number of threads is at least 1"):
            balloon.study(scene(), {"control.kp": [1]}, jobs=jobs)


def test_a_study_releases_the_gil():
    # Studies on one thread for at least half a second, during which a
    # Python thread that needs the GIL for every step keeps counting.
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

    # One study long enough to tell, whatever the machine's speed: 4 runs
    # timed first, then as many as take about a second.
    scene = balloon.Scene.load(SCENE)
    started = time.perf_counter()
    balloon.study(scene, {"control.kp": [1, 2, 3, 4]}, jobs=1)
    runs = max(4, math.ceil(4 * 1.0 / (time.perf_counter() - started)))
    grid = {"control.kp": [1 + i / runs for i in range(runs)]}

    started = time.perf_counter()
    counting(lambda: balloon.study(scene, grid, jobs=1))
    took = time.perf_counter() - started
    counting(lambda: time.sleep(took))
    during, alone = counts
    # Held through the study, the GIL would let the thread count only in the
    # moments before and after it: next to nothing. Released, the thread
    # counts at its own pace, half of it or more with the study on the other
    # core (the bound is loose: a busy machine shares its cores with more).
    assert during > 0.1 * alone, (during, alone, took, runs)


CTRL_C = textwrap.dedent(
    """
    import sys, balloon
    scene = balloon.Scene.load(sys.argv[1])
    scene.set("run.duration", 20000.0)  # 400 periods: a fraction of a second a run
    runs = 400
    done = 0
    def progress(now, total):
        global done
        first = now >= 1 and done == 0
        done = now  # before the line: the parent's SIGINT may come as soon as it is out
        if first:
            print("running", flush=True)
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
