"""Every law and pairing on RotorPy's compiled engine: the compiled loop = the Python loop
to the last bit."""

import numpy as np
import pytest

import quadsmc.simulation.loop as loop
from quadsmc.simulation.compiled import ENV_COMPILED

from compiled_cases import _assert_identical, _both, _has_form, _matrix_controllers, _sc


def _rotorpy_sc(name, duration, vehicle, wind, **parts):
    return _sc(name, duration, rotorpy={"fly": True, "engine": "compiled", "vehicle": vehicle,
                                        "wind": wind}, **parts)


#: RotorPy has its own motor lag and limits, so its "ideal" is its plain vehicle; Dryden
#: gusts, a constant wind and still air are the winds the compiled loop draws ahead.
ROTORPY_MODES = {
    "plain": lambda: _rotorpy_sc("paper-shaped", 0.15, "hummingbird",
                                 "dryden:1,0,0,0.5,0.5,0.5", uncertainty={"mode": "uniform"}),
    "faults-noise-delay": lambda: _rotorpy_sc(
        "hover", 0.15, "hummingbird", "constant:1,-0.5,0", simulation={"control_every": 2},
        sensors={"noise_std": [1e-3] * 12, "delay": 0.004},
        faults={"payload": 0.3, "payload_t": 0.05, "motor_loss": [0.2, 0, 0, 0],
                "motor_loss_t": 0.08, "force": [0.4, -0.2, 0.1], "torque": [0.002, 0, -0.001]}),
    "multirate": lambda: _rotorpy_sc("paper-rotors", 0.15, "crazyflie", None,
                                     controller={"cascade": {"position_every": 3}}),
}


def _fly_rotorpy(sc, controller, **kw):
    from quadsmc.plants.rotorpy import RotorPy

    return loop.simulate(sc, controller, plant=RotorPy(), **kw)


@pytest.mark.rotorpy
@pytest.mark.parametrize("mode", list(ROTORPY_MODES))
@pytest.mark.parametrize("controller", _matrix_controllers())
def test_every_law_on_rotorpy_compiled_equals_python(monkeypatch, controller, mode):
    pytest.importorskip("rotorpy")
    from quadsmc.plants.rotorpy import rotorpy_scenario

    sc = ROTORPY_MODES[mode]()
    if mode == "multirate" and "+" not in controller and controller != "pid":
        pytest.skip("a whole-vehicle law has no position half to run slower")
    if not _has_form(controller, rotorpy_scenario(sc, sc.rotorpy.vehicle)):
        pytest.skip(f"{controller} has no compiled form (it flies the Python loop)")
    a, b = _both(monkeypatch, sc, controller, fly=_fly_rotorpy, batch=2, log_signals=True)
    _assert_identical(a, b)
    assert a.meta["plant"]["engine"] == "compiled"


@pytest.mark.rotorpy
def test_rotorpy_the_same_bits_at_any_number_of_threads_and_a_member_frozen(monkeypatch):
    """Four members, one tipped over at the start (frozen, its wind and rotors held), on
    1, 2 and 4 threads and on the Python loop."""
    pytest.importorskip("rotorpy")
    sc = ROTORPY_MODES["faults-noise-delay"]()
    x0 = [[0, 0, 1] + [0.0] * 9] * 4
    x0[2] = [0, 0, 1, 1.5, 0, 0, 0, 0, 0, 40.0, 0, 0]
    kw = dict(batch=4, x0=x0, log_signals=True)
    runs = [_fly_rotorpy(sc, "nn-bftsmc+nn-fismc", threads=n, **kw) for n in (1, 2, 4)]
    monkeypatch.setenv(ENV_COMPILED, "0")
    runs.append(_fly_rotorpy(sc, "nn-bftsmc+nn-fismc", **kw))
    assert runs[0].status == "partial" and runs[0].diverged.tolist() == [False, False, True, False]
    for other in runs[1:]:
        _assert_identical(runs[0], other)


@pytest.mark.rotorpy
def test_a_wind_that_reads_positions_keeps_the_python_loop(monkeypatch):
    """A wind object's ``update(t, position)`` may read the position: such a run is not
    drawn ahead, and flies the Python loop (the compiled plant's kernel, step by step)."""
    pytest.importorskip("rotorpy")
    from quadsmc.plants.rotorpy import RotorPy

    class Shear:  # wind growing with height, 1 (m/s)/m
        def update(self, t, position):
            return np.array([position[2], 0.0, 0.0])

    calls = []
    real = loop.run_chunk
    monkeypatch.setattr(loop, "run_chunk", lambda *a, **k: calls.append(1) or real(*a, **k))
    res = loop.simulate(ROTORPY_MODES["plain"](), "pid", plant=RotorPy(wind=Shear()),
                        log_signals=True)
    assert not calls and res.success
    np.testing.assert_array_equal(res.signals["rotorpy.wind"][0, :, 0], res.x[0, :-1, 2])


