"""What the compiled-loop tests share: a short scenario, a run on both loops, the comparison
of two results to the last bit, and the controllers the equality matrices fly."""

import numpy as np

import quadsmc.simulation.loop as loop
from quadsmc import load_scenario, scenario_from_dict, simulate
from quadsmc.controllers.compiled import compiled_form
from quadsmc.simulation.compiled import ENV_COMPILED


def _sc(name, duration, **parts):
    d = load_scenario(name).to_dict()
    d["simulation"]["duration"] = duration
    for part, values in parts.items():
        d.setdefault(part, {}).update(values)
    return scenario_from_dict(d)


def _both(monkeypatch, sc, controller=None, fly=simulate, **kw):
    calls = []
    real = loop.run_chunk
    monkeypatch.setattr(loop, "run_chunk", lambda *a, **k: calls.append(1) or real(*a, **k))
    progress = {"compiled": [], "python": []}
    out = {}
    for mode in ("compiled", "python"):
        monkeypatch.setenv(ENV_COMPILED, "1" if mode == "compiled" else "0")
        n = len(calls)
        out[mode] = fly(sc, controller, progress=lambda k, N, m=mode: progress[m].append(k),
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


#: The pairings and whole-vehicle laws the equality matrix flies: every registered
#: whole-vehicle law, every position half over nn-fismc, every attitude half under nn-bftsmc,
#: and the benchmark's other pairings.
def _matrix_controllers():
    from quadsmc.controllers import registered
    from quadsmc.studies.benchmark import DEFAULT_CONTROLLERS

    names = [n for n, k, _ in registered("vehicle")]
    names += [f"{n}+nn-fismc" for n, k, _ in registered("position")]
    names += [f"nn-bftsmc+{n}" for n, k, _ in registered("attitude")]
    return list(dict.fromkeys(names + list(DEFAULT_CONTROLLERS)))


def _has_form(name, sc):
    from quadsmc.simulation.loop import build_controller

    return compiled_form(build_controller(sc, name), 2) is not None


#: The modes of our plant the equality matrix flies.
MODES = {
    "ideal": lambda: _sc("paper-shaped", 0.25, uncertainty={"mode": "uniform"}),
    "rotors": lambda: _sc("paper-rotors", 0.25),
    "faults-noise-delay": lambda: _sc("hover", 0.25, actuators={"mode": "rotors"},
                                      simulation={"control_every": 2},
                                      sensors={"noise_std": [1e-3] * 12, "delay": 0.004},
                                      faults={"payload": 0.3, "payload_t": 0.1,
                                              "motor_loss": [0.2, 0, 0, 0],
                                              "motor_loss_t": 0.15, "force": [0.4, -0.2, 0.1]}),
    "multirate": lambda: _sc("paper-rotors", 0.25, controller={"cascade": {"position_every": 3}}),
}
