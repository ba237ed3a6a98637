"""simulate, read_run and analyze: the CLI's runs, bit for bit."""

import os

import pytest

import balloon
from conftest import (CONFIG, as_floats, read_csv, read_json, run_cli, same_bits,
                      without_timings)

# Fig. 4's ILC-PD at G = 5, shortened to 6 periods: learning, the clamp and the
# measured derivative all enter the trace.
SCENE = CONFIG / "fig4-ilc-g5.toml"
SHORT = ("run.duration", 300.0)


def short_scene():
    scene = balloon.Scene.load(SCENE)
    scene.update({SHORT[0]: SHORT[1], "metrics.steady_periods": [3, 6]})
    return scene


def cli_simulate(out):
    run_cli("simulate", "--scene", SCENE, "--set", f"{SHORT[0]}={SHORT[1]}",
            "--set", "metrics.steady_periods=[3,6]", "--out", out)
    return out


def assert_table_is_the_csv(table, path):
    cells = read_csv(path)
    assert table.columns == list(cells)
    for name, column in cells.items():
        if name == "safe":
            assert list(table[name]) == [c == "true" for c in column]
        else:
            assert same_bits(table[name], as_floats(column)), name


def test_simulate_is_the_clis_simulate_bit_for_bit(tmp_path):
    out = cli_simulate(tmp_path / "cli")
    run = balloon.simulate(short_scene())
    assert run.path is None
    assert run.trace.rows == 30001
    assert_table_is_the_csv(run.trace, out / "trace.csv")
    assert_table_is_the_csv(run.poincare, out / "poincare.csv")
    assert without_timings(run.summary) == without_timings(read_json(out / "summary.json"))
    assert run.summary["steady_max_error"] > 0


def test_simulate_into_a_folder_leaves_the_clis_files(tmp_path):
    run = balloon.simulate(short_scene(), out=tmp_path / "py")
    assert run.path == tmp_path / "py"
    for name in ("trace.csv", "poincare.csv", "summary.json"):
        assert (tmp_path / "py" / name).is_file(), name
    assert (tmp_path / "py" / "trace.csv").read_bytes() == (cli_simulate(tmp_path / "cli") / "trace.csv").read_bytes()


def test_read_run_reads_what_launch_wrote(tmp_path):
    out = tmp_path / "launch"
    run_cli("launch", "--scene", SCENE, "--set", f"{SHORT[0]}={SHORT[1]}",
            "--set", "metrics.steady_periods=[3,6]", "--instance", f"py-{os.getpid()}", "--out", out)
    launched = balloon.read_run(out)
    assert launched.path == out
    assert_table_is_the_csv(launched.trace, out / "trace.csv")
    # Lockstep is bit for bit the in-process run.
    simulated = balloon.simulate(short_scene())
    for name in simulated.trace.columns:
        assert same_bits(launched.trace[name], simulated.trace[name]), name
    assert launched.summary["steady_max_error"] == simulated.summary["steady_max_error"]
    with pytest.raises(FileNotFoundError, match="not a run's folder"):
        balloon.read_run(tmp_path)


def test_a_scene_for_the_daemons_only_is_refused_in_process():
    scene = balloon.Scene.default()
    scene.update({"control.kind": "pd", "plant.driver": "replay", "plant.replay": str(CONFIG / "fig3-pd-g5.toml")})
    with pytest.raises(ValueError, match="plant.driver = replay: is the plant daemon's"):
        balloon.simulate(scene)


def test_to_pandas_is_the_trace():
    pd = pytest.importorskip("pandas")
    run = balloon.simulate(short_scene())
    frame = run.to_pandas()
    assert isinstance(frame, pd.DataFrame)
    assert list(frame.columns) == run.trace.columns and len(frame) == run.trace.rows
    assert same_bits(frame["lambda1"].to_numpy(), run.trace["lambda1"])


def test_analyze_is_the_clis_analyze(tmp_path):
    # 10 periods of transient, 100 measured (the least the 0-1 test takes).
    sets = {"analysis.transient": 500.0, "analysis.duration": 5000.0}
    scene = balloon.Scene.load(CONFIG / "fig2-g5.toml")
    args = []
    for key, value in sets.items():
        scene.set(key, value)
        args += ["--set", f"{key}={value}"]
    run_cli("analyze", "--scene", CONFIG / "fig2-g5.toml", *args, "--out", tmp_path)
    found = balloon.analyze(scene)
    assert without_timings(found.figures) == without_timings(read_json(tmp_path / "analysis.json"))
    assert_table_is_the_csv(found.section, tmp_path / "poincare.csv")
    assert_table_is_the_csv(found.running, tmp_path / "lyapunov.csv")
    assert found.figures["largest_lyapunov"] is not None
