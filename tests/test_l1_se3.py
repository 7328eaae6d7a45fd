"""L1-adaptive se3 (SPEC §14.7): the piecewise-constant law against its closed form."""

import numpy as np
import pytest

from quadsmc import load_scenario, simulate
from quadsmc.controllers import L1SE3, make_controller
from quadsmc.scenario.files import scenario_from_dict
from quadsmc.model.vehicles import preset

DIST = {"x": 0.5, "y": -0.3, "z": -1.0, "phi": 5.0, "theta": -3.0, "psi": 1.0}


def _hover(dist, duration=4.0):
    sc = load_scenario("hover")
    d = sc.to_dict()
    d["include"] = []
    d["simulation"].update(duration=duration, dt=1e-3)
    d["disturbance"] = {k: str(v) for k, v in dist.items()}
    d["initial"] = {"state": [0.0, 0.0, 1.0] + [0.0] * 9}     # at rest on the reference
    return scenario_from_dict(d)


def test_sigma_hat_converges_to_the_constant_matched_uncertainty():
    """With v̇ = a0 + σ and the exact predictor step, ṽ_{k+1} = e ṽ_k + Φ (σ̂_k − σ),
    Φ = (e − 1)/a_s, e = e^{a_s T}; the law σ̂_k = −Φ⁻¹ e ṽ_k makes ṽ → −Φσ, hence
    σ̂ → e^{a_s T} σ: the uncertainty, lagged by one predictor step (the factor → 1 as T → 0)."""
    res = simulate(_hover(DIST), "l1-se3", log_signals=True)
    ctrl = L1SE3(preset("labbadi"), 1e-3)
    expected = np.exp(ctrl.a_s * 1e-3) * np.array(list(DIST.values()))
    sigma = res.signals["sigma_hat"][0, -200:].mean(axis=0)
    # The attitude the vehicle holds against x, y tilts the z and yaw channels by O(1e-3).
    assert np.allclose(sigma, expected, rtol=1e-2, atol=1e-3)
    assert np.allclose(res.signals["sigma_f"][0, -1], sigma, rtol=1e-2, atol=1e-3)


def test_augmentation_removes_most_of_se3s_steady_error():
    """se3 (a PD) leaves σ/k_p; L1 leaves (1 − e^{a_s T}) of it (steady state: 8 s, as the
    feedforward attitude does not follow the compensation, docs/benchmark.md)."""
    sc = _hover({"x": 0.5}, duration=8.0)
    base, l1 = (simulate(sc, c, log_signals=False) for c in ("se3", "l1-se3"))
    e_b = abs(base.x[0, -1, 0] - base.ref.r[-1, 0])
    e_l1 = abs(l1.x[0, -1, 0] - l1.ref.r[-1, 0])
    factor = 1 - np.exp(-25.0 * 1e-3)
    assert e_l1 == pytest.approx(factor * e_b, rel=0.01)


def test_no_uncertainty_is_se3():
    """At rest on the reference with no uncertainty, σ̂ stays 0 and l1-se3 flies as se3."""
    sc = _hover({}, duration=0.5)
    a, b = (simulate(sc, c, log_signals=False) for c in ("se3", "l1-se3"))
    assert np.abs(a.x - b.x).max() < 1e-12


def test_bad_l1_gains_are_named():
    with pytest.raises(ValueError, match="predictor"):
        make_controller("l1-se3", preset("labbadi"), 1e-3, gains={"predictor": 1.0})
