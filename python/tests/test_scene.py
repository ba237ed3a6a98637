"""Scene: loaded, set and written out as the CLI does, refused with its messages."""

import copy
import pickle

import pytest

import balloon
from conftest import CONFIG, cli_error, run_cli


def test_the_default_scene_is_the_clis_built_in_one():
    shown = run_cli("scene").stdout
    assert balloon.Scene.from_toml(shown) == balloon.Scene.default()


def test_a_file_reads_as_the_cli_writes_it_out():
    path = CONFIG / "fig4-ilc-g5.toml"
    scene = balloon.Scene.load(path)
    assert scene.to_toml() == run_cli("scene", "--scene", path).stdout
    assert balloon.Scene.from_toml(scene.to_toml()) == scene
    assert scene.get("control.kind") == "ilc-pd"
    assert scene["passive.g"] == 5.0
    assert scene.get("passive")["m"] == 0.11


def test_set_is_the_clis_set():
    path = CONFIG / "fig3-pd-g5.toml"
    scene = balloon.Scene.load(path)
    scene.set("passive.g", 6.5)
    scene["control.kp"] = 3
    scene.set("material.law", "neo-hookean")
    scene.set("metrics.steady_periods", [5, 10])
    shown = run_cli(
        "scene", "--scene", path,
        "--set", "passive.g=6.5", "--set", "control.kp=3",
        "--set", "material.law=neo-hookean", "--set", "metrics.steady_periods=[5,10]",
    ).stdout
    assert scene.to_toml() == shown
    assert scene.get("passive.g") == 6.5 and scene.get("control.kp") == 3.0


@pytest.mark.parametrize(
    "key, value, arg",
    [
        ("passive.nope", 1, "passive.nope=1"),
        ("passive.g", 0.5, "passive.g=0.5"),
        ("passive.g", "soft", "passive.g=soft"),
        ("material.law", "rubber", "material.law=rubber"),
        ("run.tick", -0.01, "run.tick=-0.01"),
        ("control.kind", "fuzzy", "control.kind=fuzzy"),
        ("run.duration", 300.0, "run.duration=300.0"),
        ("passive", 3, "passive=3"),
    ],
)
def test_a_refused_value_is_a_value_error_with_the_clis_message(key, value, arg):
    path = CONFIG / "fig3-pd-g5.toml"
    expected = cli_error("scene", "--scene", path, "--set", arg)
    scene = balloon.Scene.load(path)
    with pytest.raises(ValueError) as refused:
        scene.set(key, value)
    assert str(refused.value) == expected
    assert scene == balloon.Scene.load(path), "a refused value leaves the scene as it was"


def test_a_scene_the_cli_refuses_is_refused_with_its_message(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[passive]\ng = 5.0\nq = 1\n")
    with pytest.raises(ValueError) as refused:
        balloon.Scene.load(bad)
    assert str(refused.value) == cli_error("scene", "--scene", bad)
    with pytest.raises(OSError, match="cannot read scene"):
        balloon.Scene.load(tmp_path / "missing.toml")


def test_update_sets_keys_together_as_several_sets_do():
    path = CONFIG / "fig3-pd-g5.toml"
    scene = balloon.Scene.load(path)
    # Alone, the shorter run would not hold the steady window of periods 10-20.
    with pytest.raises(ValueError, match="metrics.steady_periods"):
        scene.set("run.duration", 300.0)
    scene.update({"run.duration": 300.0, "metrics.steady_periods": [3, 6]})
    shown = run_cli("scene", "--scene", path, "--set", "run.duration=300.0", "--set", "metrics.steady_periods=[3,6]")
    assert scene.to_toml() == shown.stdout


def test_values_python_has_that_toml_has_not_are_refused_by_type():
    scene = balloon.Scene.default()
    with pytest.raises(TypeError, match="a scene value is"):
        scene.set("passive.g", None)
    with pytest.raises(KeyError, match="no key `passive.nope`"):
        scene.get("passive.nope")


def test_numpy_scalars_are_numbers():
    np = pytest.importorskip("numpy")
    scene = balloon.Scene.default()
    scene.set("passive.g", np.float64(4.5))
    scene.set("output.decimate", np.int64(3))
    assert scene["passive.g"] == 4.5 and scene["output.decimate"] == 3


def test_a_scene_copies_and_pickles_as_itself():
    scene = balloon.Scene.load(CONFIG / "fig4-ilc-g5.toml")
    for other in (scene.copy(), copy.copy(scene), copy.deepcopy(scene), pickle.loads(pickle.dumps(scene))):
        assert other == scene
        other.set("passive.g", 7.0)
        assert other != scene
