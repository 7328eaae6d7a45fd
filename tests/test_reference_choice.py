"""Metrics against what the user wrote; the prefiltered/filtered errors as a named second set."""

import dataclasses
import warnings

import numpy as np
import pytest

from quadsmc import load_scenario, simulate
from quadsmc.simulation.metrics import ERROR_METRICS, FILTERED_SUFFIX
from quadsmc.scenario.references import PrefilterWarning, Reference
from quadsmc.scenario.files import ScenarioError, scenario_from_dict


def _circle(duration=12.0, omega=2.0):
    return scenario_from_dict({
        "name": "circle", "simulation": {"duration": duration, "dt": 0.01},
        "initial": {"state": [1, 0, 1] + [0] * 9},
        "reference": {"x": "cos(t)", "y": "sin(t)", "z": 1, "prefilter_omega": omega,
                      "prefilter_channels": ["x", "y"]},
        "controller": {"name": "pid"}})


def test_prefiltered_circle_warns_and_is_measured_against_the_written_circle():
    """A vehicle flying the prefiltered circle exactly is ~0.82 m off the circle written.

    The prefilter ω²/(s + ω)² at ω = 2 rad/s has, at 1 rad/s, H = 4/(3 + 4j); its exact
    zero-order-hold discretization adds the hold's half-step delay e^(−j·dt/2). A path that
    follows it exactly is off the written circle by |1 − H e^(−j·dt/2)| (0.8285 m at
    dt = 0.01 s; 0.8246 m continuous) in steady state, and on the filtered path (error 0).
    """
    with pytest.warns(PrefilterWarning) as caught:
        res = simulate(_circle())
    assert {str(w.message).split(" =")[0] for w in caught} == {"reference.x", "reference.y"}
    x = res.x.copy()
    x[0, :, 0:3] = res.ref.r[:, 0:3]
    flown = dataclasses.replace(res, x=x)
    late = res.t >= 8.0
    e = flown.errors()
    dist = np.hypot(e["x"][0, late], e["y"][0, late])
    assert dist == pytest.approx(abs(1 - 4 / (3 + 4j) * np.exp(-0.005j)), rel=1e-5)
    ef = flown.errors(against="filtered")
    assert np.abs(ef["x"]).max() == 0 and np.abs(ef["y"]).max() == 0
    assert np.array_equal(e["z"], ef["z"])  # z is not prefiltered: both sets agree

    m = flown.metrics().set_index(["channel", "metric"])["value"]
    assert m[("x", "rmse")] > 0.5
    assert m[("x", "rmse" + FILTERED_SUFFIX)] == 0.0
    for name in ERROR_METRICS:
        assert ("theta", name + FILTERED_SUFFIX) in m.index


def test_prefilter_applies_only_to_the_named_channels_and_a_step_does_not_warn():
    ref = Reference(x="2", z="sin(0.8*t)", prefilter_omega=2.0, prefilter_channels=("x",))
    t = np.arange(0, 5, 0.01)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tr = ref.sample(t, start=[0, 0, 0, 0])
    assert np.array_equal(tr.r[:, 2], np.sin(0.8 * t))  # z as written
    assert tr.r[0, 0] == 0.0 and tr.r[-1, 0] == pytest.approx(2.0, abs=2e-3)
    assert np.array_equal(ref.written(t).r[:, 0], np.full(t.size, 2.0))


def test_a_slow_smooth_reference_through_a_fast_prefilter_does_not_warn():
    # 0.05 rad/s through 20 rad/s: lag ≈ 2·0.05/20 rad, far below 1 % of the span.
    ref = Reference(x="sin(0.05*t)", prefilter_omega=20.0, prefilter_channels=("x",))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ref.sample(np.arange(0, 60, 0.01), start=[0, 0, 0, 0])


@pytest.mark.parametrize("table, field", [
    ({"prefilter_omega": 2.0}, "prefilter_channels"),
    ({"prefilter_channels": ["x"]}, "prefilter_omega"),
    ({"prefilter_omega": 2.0, "prefilter_channels": ["w"]}, "prefilter_channels"),
])
def test_prefilter_settings_are_checked(table, field):
    with pytest.raises(ScenarioError, match=field):
        scenario_from_dict({"name": "s", "simulation": {"duration": 1.0, "dt": 0.01},
                            "reference": {"x": "1", **table}})


def test_attitude_errors_against_raw_and_filtered_commands():
    """Written: φ − φ_d of (9) (att_ref_raw); filtered: φ − the command filter's output."""
    sc = load_scenario("paper-shaped")
    sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"duration": 0.5})})
    res = simulate(sc)
    raw, filt = res.signals["att_ref_raw"], res.signals["att_ref"]
    assert not np.allclose(raw, filt)  # the filter lags the raw command
    e, ef = res.errors(), res.errors(against="filtered")
    np.testing.assert_array_equal(e["phi"][0, :-1], res.x[0, :-1, 3] - raw[0, :, 0])
    np.testing.assert_array_equal(ef["theta"][0, :-1], res.x[0, :-1, 4] - filt[0, :, 1])
    with pytest.raises(ValueError, match="against"):
        res.errors(against="raw")
