"""Controller: the controller daemon's law, stepped from Python, answers a run's
samples with the very voltages the run applied."""

import math
import sys

import numpy as np
import pytest

import balloon
from conftest import CONFIG, REPO, cli_error, same_bits

sys.path.insert(0, str(REPO / "benches" / "python"))
from pure_pd import PurePd  # noqa: E402


def sensed_rate(run):
    """The rate the controller was sent: trace.csv's λ1' after the trip to 1/s and
    back that a sensor's reading takes (core/src/units.rs), the same two roundings."""
    t0 = run.summary["time_unit_seconds"]
    return (run.trace["lambda1_dot"] / t0) * t0


def applied(run, voltages):
    """What the balloon received of commanded `voltages`: trace.csv's voltage,
    after the amplifier's trip to volts and back (core/src/units.rs)."""
    v0 = run.summary["voltage_unit_volts"]
    return (np.asarray(voltages) * v0) / v0


def replay(scene, run):
    """Answer each tick of `run`'s trace with a fresh Controller of `scene`: the commands."""
    controller = balloon.Controller(scene)
    t, lam, rate = run.trace["t"], run.trace["lambda1"], sensed_rate(run)
    commands = []
    for n in range(run.trace.rows):
        commands.append(controller.step(balloon.Sample(n, t[n], lam[n], lambda1_dot=rate[n])))
    return controller, commands


@pytest.mark.parametrize("file, duration", [("fig3-pd-g5.toml", 300.0), ("fig4-ilc-g5.toml", 500.0)])
def test_the_controller_gives_the_runs_voltages_bit_for_bit(file, duration):
    scene = balloon.Scene.load(CONFIG / file)
    scene.update({"run.duration": duration, "metrics.steady_periods": [1, 2]})
    run = balloon.simulate(scene)
    controller, commands = replay(scene, run)
    assert same_bits(applied(run, [c.voltage for c in commands]), run.trace["voltage"])
    for name in ("lambda_d", "error", "phi_pd", "phi_ilc"):
        assert same_bits([getattr(c, name) for c in commands], run.trace[name]), name
    assert not any(c.safe or c.frozen for c in commands)
    if scene["control.kind"] == "ilc-pd":
        learned = controller.learned
        assert len(learned) == 5000 and any(v != 0.0 for v in learned)
    else:
        assert controller.learned is None


def test_a_pure_python_pd_gives_the_same_voltages():
    scene = balloon.Scene.load(CONFIG / "fig3-pd-g5.toml")
    scene.update({"run.duration": 300.0, "metrics.steady_periods": [1, 2]})
    run = balloon.simulate(scene)
    law = PurePd.of(scene, balloon.Controller(scene).lambda_eq)
    t, lam, rate = run.trace["t"], run.trace["lambda1"], sensed_rate(run)
    got = [law.step(float(t[n]), float(lam[n]), float(rate[n])) for n in range(run.trace.rows)]
    assert same_bits(applied(run, got), run.trace["voltage"])


def test_the_session_rules_hold_from_python():
    scene = balloon.Scene.load(CONFIG / "fig4-ilc-g5.toml")
    controller = balloon.Controller(scene)
    lam = controller.lambda_eq
    first = controller.step(balloon.Sample(0, 0.0, lam, lambda1_dot=0.0))
    assert first.seq == 0 and not first.safe and not first.frozen and first.plan == []
    # A sample the law cannot use gets the safe voltage.
    bad = controller.step(balloon.Sample(1, 0.01, math.nan, lambda1_dot=0.0))
    assert bad.safe and bad.voltage == scene["safety.safe_voltage"]
    # A silent plant: the safe voltage; learning is frozen once it is back.
    assert controller.timeout().safe
    back = controller.step(balloon.Sample(5, 0.05, lam, lambda1_dot=0.0))
    assert back.frozen and not back.safe
    assert controller.step(balloon.Sample(6, 0.06, lam, end=True)) is None


def test_a_scene_without_an_equilibrium_is_refused(tmp_path):
    scene = balloon.Scene.load(CONFIG / "fig3-pd-g5.toml")
    scene.update({"material.law": "neo-hookean", "load.pressure": 10.0})
    expected = cli_error("simulate", "--scene", CONFIG / "fig3-pd-g5.toml", "--set", "material.law=neo-hookean",
                         "--set", "load.pressure=10.0", "--out", tmp_path)
    with pytest.raises(ValueError) as refused:
        balloon.Controller(scene)
    assert str(refused.value) == expected
