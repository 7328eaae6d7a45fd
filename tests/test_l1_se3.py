"""L1-adaptive se3 (SPEC §14.7): the piecewise-constant law against its closed form, the
predictor's step against SPEC's continuous predictor, flight on the nominal model."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.integrate import solve_ivp

from quadsmc import load_scenario, simulate
from quadsmc.controllers import L1SE3, make_controller
from quadsmc.controllers.l1_se3 import _l1_law
from quadsmc.scenario.files import scenario_from_dict
from quadsmc.model.vehicles import preset

DIST = {"x": 0.5, "y": -0.3, "z": -1.0, "phi": 5.0, "theta": -3.0, "psi": 1.0}


def _hover(dist, duration=4.0, start=(0.0, 0.0, 1.0)):
    sc = load_scenario("hover")
    d = sc.to_dict()
    d["include"] = []
    d["simulation"].update(duration=duration, dt=1e-3)
    d["disturbance"] = {k: str(v) for k, v in dist.items()}
    d["initial"] = {"state": list(start) + [0.0] * 9}     # at rest (on the reference: z = 1)
    return scenario_from_dict(d)


T = 1e-3
A_S = np.array([-25.0, -25.0, -100.0, -100.0, -100.0, -100.0])  # SPEC defaults: −5 ω_c
OMEGA_C = -A_S / 5.0


def _fly_kernel(a0, sigma):
    """The kernel fed by a vehicle whose acceleration over step k is a0[k] + sigma[k]
    (constant over the step, as under a held input), told the nominal a0[k]; (σ̂, C[σ̂]) per
    step, each (N, 6)."""
    vhat, a0_prev, v_prev, sig, c = (np.zeros((1, 6)) for _ in range(5))
    v = np.zeros((1, 6))
    out_s, out_c = [], []
    for k in range(len(a0)):
        _l1_law(v, vhat, a0_prev, v_prev, sig, A_S[None], OMEGA_C[None], T, k > 0, sig, c)
        out_s.append(sig[0].copy())
        out_c.append(c[0].copy())
        a0_prev, v_prev = a0[k][None].copy(), v.copy()
        v = v + T * (a0[k] + sigma[k])
    return np.array(out_s), np.array(out_c)


accelerations = arrays(float, (60, 6), elements=st.floats(-50, 50))


@settings(max_examples=50, deadline=None)
@given(accelerations)
def test_nominal_vehicle_books_no_uncertainty_whatever_its_acceleration(a0):
    """σ = 0: σ̂ stays 0 (to rounding) for any acceleration sequence; holding v at the last
    sample instead gave e(T/Φ − 1) a0, 4.6 % of a0 on z and the attitude."""
    sig, _ = _fly_kernel(a0, np.zeros_like(a0))
    assert np.abs(sig).max() <= 1e-9 * (1.0 + np.abs(a0).max())


@settings(max_examples=50, deadline=None)
@given(accelerations, arrays(float, 6, elements=st.floats(-20, 20)), st.integers(1, 30))
def test_matched_step_is_estimated_as_exp_as_T_sigma_one_step_late(a0, sigma, onset):
    """σ switched on at step `onset`: σ̂ = 0 before and through the onset step,
    e^{a_s T} σ from the next sample on (closed form of the piecewise-constant law)."""
    steps = np.zeros_like(a0)
    steps[onset:] = sigma
    sig, _ = _fly_kernel(a0, steps)
    tol = 1e-9 * (1.0 + np.abs(a0).max() + np.abs(sigma).max())
    assert np.abs(sig[:onset + 1]).max() <= tol
    assert np.allclose(sig[onset + 1:], np.exp(A_S * T) * sigma, rtol=0, atol=tol)


def test_filtered_estimate_reaches_63_percent_in_one_time_constant():
    """C(s) = ω_c/(s + ω_c) by its exact ZOH step: 1/ω_c after σ̂ steps, C[σ̂] is 1 − 1/e of
    σ̂ (50 control steps on z and the attitude, 200 on x, y)."""
    n = 400
    sigma = np.array([1.0, -2.0, 3.0, -4.0, 5.0, -6.0])
    _, c = _fly_kernel(np.full((n, 6), 2.0), np.tile(sigma, (n, 1)))
    first = 1  # σ̂ = e^{a_s T} σ from step 1 on; the filter takes it at that step
    for i in range(6):
        k = first + round(1.0 / (OMEGA_C[i] * T)) - 1
        assert c[k, i] / (np.exp(A_S[i] * T) * sigma[i]) == pytest.approx(1 - np.exp(-1), rel=1e-9)


def test_predictor_step_is_specs_continuous_predictor_with_v_linear_over_the_step():
    """One step of the kernel's predictor against dv̂/dt = a0 + σ̂ + a_s (v̂ − v(t)) of
    SPEC §14.7 integrated numerically (scipy), v(t) the straight line between the samples."""
    rng = np.random.default_rng(3)
    v_prev, v, vhat0, a0, sig0 = (rng.normal(size=(1, 6)) for _ in range(5))
    vhat, sig, c = vhat0.copy(), sig0.copy(), np.zeros((1, 6))
    _l1_law(v, vhat, a0, v_prev, sig, A_S[None], OMEGA_C[None], T, True, sig, c)

    def rhs(t, y):
        return a0[0] + sig0[0] + A_S * (y - (v_prev[0] + (v[0] - v_prev[0]) * t / T))

    ref = solve_ivp(rhs, (0.0, T), vhat0[0], method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
    assert np.allclose(vhat[0], ref, rtol=1e-9, atol=1e-12)


def test_flying_on_the_nominal_model_books_under_one_percent_of_the_acceleration():
    """From rest 1 m below and beside the reference, no uncertainty: σ̂ is what the vehicle's
    acceleration changes within a control step (its own sample lag), under 1 % of the
    acceleration on every channel (holding v at the last sample: 4.6 % on z and the attitude)."""
    res = simulate(_hover({}, duration=3.0, start=(0.5, -0.5, 0.0)), "l1-se3", log_signals=True)
    acc = np.abs(np.diff(res.x[0, :, 6:12], axis=0) / T).max(axis=0)
    assert np.all(np.abs(res.signals["sigma_hat"][0]).max(axis=0) <= 0.01 * acc)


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
