"""The controller contract: every registered controller honours it; user classes plug in."""

import inspect
import sys
import textwrap

import numpy as np
import pytest

from quadsmc import load_scenario, make_controller, preset, registered, simulate
from quadsmc.controllers import (AttitudeController, ControllerSpecError, PositionController,
                                 VehicleController)

P = preset("labbadi")
KINDS = {"vehicle": VehicleController, "position": PositionController,
         "attitude": AttitudeController}


def all_vehicle_names():
    names = [n for n, k, _ in registered("vehicle")]
    pos = [n for n, k, _ in registered("position")]
    att = [n for n, k, _ in registered("attitude")]
    return names + [f"{p}+{a}" for p in pos for a in att]


@pytest.mark.parametrize("name,kind,summary", registered())
def test_registered_entries_have_a_summary_and_the_right_methods(name, kind, summary):
    assert summary, f"{name} has no one-line summary"
    ctrl = make_controller(name if kind == "vehicle" else
                           (f"{name}+pid-att" if kind == "position" else f"pid-pos+{name}"), P, 1e-3)
    assert isinstance(ctrl, VehicleController)
    step = inspect.signature(type(ctrl).step)
    assert list(step.parameters)[:5] == ["self", "t", "x", "ref", "state"]


@pytest.mark.parametrize("name", all_vehicle_names())
def test_every_pairing_steps_a_batch_and_logs_signals(name):
    ctrl = make_controller(name, P, 1e-3)
    sc = load_scenario("hover")
    ref = sc.reference_model().sample(np.array([0.0]))
    B = 3
    x = np.tile(sc.initial.state, (B, 1))
    state = ctrl.init(B)
    u, state2 = ctrl.step(0.0, x, ref, state)
    assert u.shape == (B, 4) and np.all(np.isfinite(u))
    assert state2 is state
    for key, val in state.signals.items():
        assert np.asarray(val).shape[0] == B, key


def test_unknown_names_and_wrong_kinds_are_explained():
    with pytest.raises(ControllerSpecError, match="controller.name = 'nope'"):
        make_controller("nope", P, 1e-3)
    with pytest.raises(ControllerSpecError, match="expected a position controller"):
        make_controller("pid-att+pid-att", P, 1e-3)
    with pytest.raises(ControllerSpecError, match="unknown gain 'bogus'"):
        make_controller("pid-pos+pid-att", P, 1e-3, attitude_gains={"bogus": 1})
    with pytest.raises(ControllerSpecError, match="cannot import"):
        make_controller("no_such_module_xyz:Thing", P, 1e-3)


def test_user_controller_from_module_path(tmp_path, monkeypatch):
    (tmp_path / "my_ctrl.py").write_text(textwrap.dedent('''
        import numpy as np
        from quadsmc.controllers import ControllerState, VehicleController

        class Hover(VehicleController):
            """Open-loop hover thrust: the smallest user controller."""
            name = "my-hover"
            def init(self, batch):
                return ControllerState(calls=np.zeros(batch))
            def step(self, t, x, ref, state):
                state.calls += 1
                u = np.zeros((x.shape[0], 4))
                u[:, 0] = self.params.m * self.params.g
                state.signals["calls"] = state.calls.copy()
                return u, state
    '''))
    monkeypatch.syspath_prepend(str(tmp_path))
    sc = load_scenario("hover")
    sc = sc.model_copy(update={
        "simulation": sc.simulation.model_copy(update={"duration": 0.1}),
        "initial": sc.initial.model_copy(update={"state": [0, 0, 1] + [0] * 9}),
        "controller": sc.controller.model_copy(update={"name": "my_ctrl:Hover"})})
    res = simulate(sc, log_signals=True)
    assert res.controller == "my-hover"
    assert np.allclose(res.x[0, :, :3], [0, 0, 1])  # hover thrust holds the equilibrium
    assert res.signals["calls"][0, -1] == 100
    sys.modules.pop("my_ctrl", None)


def test_user_class_of_the_wrong_kind_is_rejected(tmp_path, monkeypatch):
    (tmp_path / "bad_ctrl.py").write_text("class NotAController:\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ControllerSpecError, match="non-controller"):
        make_controller("bad_ctrl:NotAController", P, 1e-3)


def test_bad_dt_is_rejected():
    with pytest.raises(ValueError, match="dt"):
        make_controller("pid", P, 0.0)
