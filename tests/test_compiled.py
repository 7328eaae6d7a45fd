"""The compiled loop gives the Python loop's results to the last bit.

Each case flies a short run twice, once compiled (the default) and once on the Python path
(``QUADSMC_COMPILED=0``), and compares everything a result holds: states, inputs, flags,
every logged signal (order and dtype included), the estimator truth, divergence codes, times
and the freeze, status and message, and the progress calls.
"""

import numpy as np
import pytest

import quadsmc.simulation.loop as loop
from quadsmc import load_scenario, scenario_from_dict, simulate
from quadsmc.controllers import make_controller
from quadsmc.controllers.compiled import compiled_form
from quadsmc.controllers.nn_fismc import NNFISMC
from quadsmc.simulation.compiled import ENV_COMPILED


def _sc(name, duration, **parts):
    d = load_scenario(name).to_dict()
    d["simulation"]["duration"] = duration
    for part, values in parts.items():
        d.setdefault(part, {}).update(values)
    return scenario_from_dict(d)


def _both(monkeypatch, sc, controller=None, **kw):
    calls = []
    real = loop.run_chunk
    monkeypatch.setattr(loop, "run_chunk", lambda *a: calls.append(1) or real(*a))
    progress = {"compiled": [], "python": []}
    out = {}
    for mode in ("compiled", "python"):
        monkeypatch.setenv(ENV_COMPILED, "1" if mode == "compiled" else "0")
        n = len(calls)
        out[mode] = simulate(sc, controller, progress=lambda k, N, m=mode: progress[m].append(k),
                             **kw)
        assert (len(calls) > n) == (mode == "compiled"), "the path asked for was not taken"
    assert progress["compiled"] == progress["python"]
    return out["compiled"], out["python"]


def _assert_identical(a, b):
    for name in ("x", "u", "u_cmd", "infeasible", "saturated", "diverged", "diverged_at"):
        va, vb = getattr(a, name), getattr(b, name)
        assert va.dtype == vb.dtype and va.shape == vb.shape, name
        assert np.array_equal(va, vb, equal_nan=va.dtype.kind == "f"), name
    assert (a.status, a.message, a.diverged_reason) == (b.status, b.message, b.diverged_reason)
    assert list(a.signals) == list(b.signals)
    for name, va in a.signals.items():
        vb = b.signals[name]
        assert va.dtype == vb.dtype and va.shape == vb.shape, name
        assert np.array_equal(va, vb, equal_nan=va.dtype.kind == "f"), name


CASES = {
    # the paper cascade on the paper's scenario, three members with their own uncertainty
    "paper-shaped": (lambda: _sc("paper-shaped", 0.3, uncertainty={"mode": "uniform"}),
                     None, dict(batch=3, log_signals=True)),
    # real rotors: allocation, motor lag, anti-windup in both halves, multi-rate position
    "paper-rotors": (lambda: _sc("paper-rotors", 0.3,
                                 controller={"cascade": {"position_every": 2}}),
                     None, dict(batch=2, log_signals=True)),
    "pid-rotors": (lambda: _sc("paper-rotors", 0.3), "pid", dict(batch=2, log_signals=True)),
    # faults, sensor noise and delay, two plant steps per control step, default signals
    "pid-faults-noise": (lambda: _sc("hover", 0.3, simulation={"control_every": 2},
                                     sensors={"noise_std": [1e-3] * 12, "delay": 0.004},
                                     faults={"payload": 0.3, "payload_t": 0.1,
                                             "motor_loss": [0.2, 0, 0, 0], "motor_loss_t": 0.15,
                                             "force": [0.4, -0.2, 0.1]}),
                         None, dict(batch=2)),
    "paper-faults-noise": (lambda: _sc("paper-shaped", 0.3,
                                       sensors={"noise_std": [1e-4] * 12, "delay": 0.002},
                                       faults={"payload": 0.2, "payload_t": 0.1,
                                               "torque": [0.01, 0.0, -0.02]}),
                           None, dict(batch=1)),
    # member 1 tips over at once: it is frozen, the others fly on
    "partial": (lambda: _sc("paper-shaped", 0.2), None,
                dict(batch=3, x0=[[0.0] * 12, [0, 0, 0, 1.55, 0, 0, 0, 0, 0, 30.0, 0, 0],
                                  [0.0] * 12], log_signals=True)),
    # every member beyond the bound at the first step: the run stops
    "all-diverged": (lambda: _sc("step-1m", 0.2, simulation={"divergence_bound": 0.5}),
                     "pid", dict(batch=2, log_signals=True)),
}


@pytest.mark.parametrize("case", list(CASES))
def test_compiled_loop_is_bit_identical_to_the_python_loop(monkeypatch, case):
    make, controller, kw = CASES[case]
    a, b = _both(monkeypatch, make(), controller, **kw)
    _assert_identical(a, b)
    if case == "partial":
        assert a.status == "partial" and a.diverged.tolist() == [False, True, False]
    if case == "all-diverged":
        assert a.status == "failed"


def test_what_the_compiled_loop_does_not_know_keeps_the_python_path():
    sc = load_scenario("paper-shaped")
    p, dt = sc.nominal_params(), sc.simulation.dt
    assert compiled_form(make_controller("nn-bftsmc+nn-fismc", p, dt), 2) is not None
    assert compiled_form(make_controller("pid", p, dt), 2) is not None
    # another memory mode, another pairing, a whole-vehicle law
    full = make_controller("nn-bftsmc+nn-fismc", p, dt, attitude_gains={"memory": "full"})
    assert compiled_form(full, 2) is None
    assert compiled_form(make_controller("nn-bftsmc+fsmc", p, dt), 2) is None
    assert compiled_form(make_controller("se3", p, dt), 2) is None
    # a user's subclass (here an estimate hook) is not the shipped law
    cascade = make_controller("nn-bftsmc+nn-fismc", p, dt)

    class Oracle(NNFISMC):
        def _estimates(self, t, x, sl, state):
            return None

    cascade.attitude.__class__ = Oracle
    assert compiled_form(cascade, 2) is None


def test_per_member_references_and_disturbances_are_bit_identical(monkeypatch):
    """simulate_scenarios: one reference and disturbance per member (Track (N+1, B, 4),
    DisturbanceSet), both loops."""
    from quadsmc import simulate_scenarios

    scs = [_sc("paper-shaped", 0.2), _sc("paper-xy-strong", 0.2)]
    out = {}
    for mode in ("1", "0"):
        monkeypatch.setenv(ENV_COMPILED, mode)
        out[mode] = simulate_scenarios(scs, log_signals=True)
    for a, b in zip(out["1"], out["0"]):
        _assert_identical(a, b)
