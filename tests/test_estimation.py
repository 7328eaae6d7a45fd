"""Estimator truth (SPEC §14.3) and the estimation metrics, against closed forms.

- ``est_*`` on synthetic signals: R² = 1 for the truth, 0 for its mean, 1 − c²/var for a
  constant offset c; the lag of a shifted copy; NaN where undefined;
- the truth against the equations of SPEC §2–§3 written out here, and against the plant's own
  accelerations (finite differences of the logged states);
- the declared estimates reach metrics.csv, for built-in and user controllers.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadsmc import load_scenario, preset, simulate
from quadsmc.controllers import PIDAttitude, PIDPosition, Cascade
from quadsmc.simulation.estimation import estimation_metrics
from quadsmc.model.truth import TRUTH_SIGNALS, estimator_truth
from quadsmc.model.vehicles import apply_uncertainty

T = np.arange(0.0, 8.0, 1e-3)


def short(name="paper-shaped", duration=3.0):
    sc = load_scenario(name)
    return sc.model_copy(update={"simulation": sc.simulation.model_copy(
        update={"duration": duration})})


# --- metrics on synthetic signals ----------------------------------------------------------

@settings(max_examples=25, deadline=None)
@given(a=st.floats(0.1, 10), w=st.floats(0.5, 20), c=st.floats(-5, 5), off=st.floats(-3, 3))
def test_r2_closed_forms(a, w, c, off):
    y = (c + a * np.sin(w * T))[None]
    k0 = int(np.searchsorted(T, 2.0 - 1e-12))
    var = np.var(y[0, k0:])
    truth = estimation_metrics(T, y, y)
    mean = estimation_metrics(T, np.full_like(y, y[0, k0:].mean()), y)
    shifted = estimation_metrics(T, y + off, y)
    assert truth["est_r2"][0] == 1.0 and truth["est_rmse"][0] == 0.0
    assert abs(mean["est_r2"][0]) < 1e-9
    assert mean["est_nrmse"][0] == pytest.approx(1.0, rel=1e-9)
    assert shifted["est_rmse"][0] == pytest.approx(abs(off), rel=1e-9, abs=1e-12)
    assert shifted["est_r2"][0] == pytest.approx(1 - off ** 2 / var, rel=1e-7, abs=1e-9)
    assert shifted["est_nrmse"][0] == pytest.approx(abs(off) / np.sqrt(var), rel=1e-7, abs=1e-9)


@pytest.mark.parametrize("lag", [0.0, 0.05, 0.31, -0.2])
def test_lag_of_a_shifted_copy(lag):
    y = np.sin(2.3 * T) + 0.5 * np.cos(7.1 * T)
    est = np.sin(2.3 * (T - lag)) + 0.5 * np.cos(7.1 * (T - lag))
    m = estimation_metrics(T, est[None], y[None])
    assert m["est_lag"][0] == pytest.approx(lag, abs=1.5e-3)


def test_undefined_and_nonfinite_give_nan():
    const = np.full((1, T.size), 3.0)
    m = estimation_metrics(T, const + 0.1, const)
    assert m["est_rmse"][0] == pytest.approx(0.1)
    assert np.isnan(m["est_r2"][0]) and np.isnan(m["est_nrmse"][0]) and np.isnan(m["est_lag"][0])
    y = np.sin(T)[None].repeat(2, 0)
    y_nan = y.copy()
    y_nan[1, -1] = np.nan
    m = estimation_metrics(T, y, y_nan)
    assert m["est_r2"][0] == 1.0 and all(np.isnan(m[k][1]) for k in m)
    # before the warm-up, nothing counts
    est = y.copy()
    est[:, :1000] = 50.0
    assert estimation_metrics(T, est, y)["est_r2"][0] == 1.0


@pytest.mark.parametrize("kw", [{"warmup": 9.0}, {"warmup": -1.0}, {"max_lag": np.nan}])
def test_bad_arguments_raise(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        estimation_metrics(T, np.zeros((1, T.size)), np.zeros((1, T.size)), **kw)


# --- the truth ------------------------------------------------------------------------------

def test_truth_against_the_equations_written_out():
    rng = np.random.default_rng(3)
    nominal = preset("labbadi")
    true = apply_uncertainty(nominal, {k: 1.4 for k in ("m", "Ix", "Iy", "Iz", "Jr", "Kx", "Ky",
                                                        "Kz", "Kphi", "Ktheta", "Kpsi")})
    x = rng.normal(0, 0.4, (5, 12))
    u = np.abs(rng.normal(1.0, 0.3, (5, 4))) * [nominal.m * nominal.g, 0.3, 0.3, 0.05]
    wr = rng.normal(0, 50, 5)
    d = rng.normal(0, 2, (5, 6))
    tr = estimator_truth(x, u, wr, d, true.packed, nominal.packed)
    p, q = true, nominal
    phi, th, psi = x[:, 3], x[:, 4], x[:, 5]
    dphi, dth, dpsi = x[:, 9], x[:, 10], x[:, 11]
    F = np.stack([
        -p.Kz / p.m * x[:, 8] - p.g + d[:, 2],
        ((p.Iy - p.Iz) * dth * dpsi - p.Jr * wr * dth - p.Kphi * dphi * abs(dphi)) / p.Ix + d[:, 3],
        ((p.Iz - p.Ix) * dphi * dpsi + p.Jr * wr * dphi - p.Ktheta * dth * abs(dth)) / p.Iy + d[:, 4],
        ((p.Ix - p.Iy) * dphi * dth - p.Kpsi * dpsi * abs(dpsi)) / p.Iz + d[:, 5]], axis=1)
    cc = np.cos(phi) * np.cos(th)
    g = np.stack([cc / p.m, np.full(5, p.l / p.Ix), np.full(5, p.l / p.Iy), np.full(5, 1 / p.Iz)], 1)
    uxy = np.stack([np.cos(phi) * np.sin(th) * np.cos(psi) + np.sin(phi) * np.sin(psi),
                    np.cos(phi) * np.sin(th) * np.sin(psi) - np.sin(phi) * np.cos(psi)], 1)
    f2 = -np.array([p.Kx, p.Ky]) * x[:, 6:8] / p.m
    f20 = -np.array([q.Kx, q.Ky]) * x[:, 6:8] / q.m
    D = (f2 - f20) + (u[:, :1] / p.m - u[:, :1] / q.m) * uxy + d[:, :2]
    g0 = np.stack([cc / q.m, np.full(5, q.l / q.Ix), np.full(5, q.l / q.Iy), np.full(5, 1 / q.Iz)], 1)
    np.testing.assert_allclose(tr["truth.F"], F, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tr["truth.g"], g, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tr["truth.D"], D, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tr["truth.adrc"], F + (g - g0) * u, rtol=1e-12, atol=1e-11)
    np.testing.assert_allclose(tr["truth.adrc_xy"], D + f20, rtol=1e-12, atol=1e-12)


def test_truth_is_the_plants_acceleration():
    """ÿ from finite differences of the logged states equals F + g u of the logged truth
    (and the position accelerations f2,0 + g2,0 u_xy + D) to O(dt)."""
    sc = short(duration=1.0)
    r = simulate(sc, "nn-bftsmc+nn-fismc", log_signals=True)
    dt = sc.simulation.dt
    acc = (r.x[0, 1:, 6:12] - r.x[0, :-1, 6:12]) / dt      # forward difference: ÿ at t_k + dt/2
    F, g = r.signals["truth.F"][0], r.signals["truth.g"][0]
    ydd = F + g * r.u[0]
    scale = np.abs(acc).max(axis=0)
    err = np.abs(acc[:, 2:] - ydd)[:-1]   # the drift changes within a step: O(dt) · rate
    assert np.all(err.max(axis=0) < 0.05 * scale[2:])
    assert np.median(err, axis=0).max() < 0.01 * scale[2:].max()
    adrc = r.signals["truth.adrc_xy"][0]
    nominal = sc.nominal_params()
    uxy_gain = r.u[0, :, :1] / nominal.m
    phi, th, psi = r.x[0, :-1, 3], r.x[0, :-1, 4], r.x[0, :-1, 5]
    uxy = np.stack([np.cos(phi) * np.sin(th) * np.cos(psi) + np.sin(phi) * np.sin(psi),
                    np.cos(phi) * np.sin(th) * np.sin(psi) - np.sin(phi) * np.cos(psi)], 1)
    err_xy = np.abs(acc[:, :2] - (adrc + uxy_gain * uxy))
    assert np.median(err_xy) < 0.01 * np.abs(acc[:, :2]).max()


def test_declared_estimates_reach_the_metrics():
    r = simulate(short(), "nn-bftsmc+nn-fismc", log_signals=True)
    assert r.meta["estimates"] == {"truth.D": "pos.d_hat", "truth.F": "att.F_hat",
                                   "truth.g": "att.g_hat"}
    for name in TRUTH_SIGNALS:
        assert r.signals[name].shape[:2] == (1, r.t.size - 1)
    m = r.metrics()
    est = m[m.metric.str.startswith("est_")]
    assert set(est.metric) == {"est_rmse", "est_nrmse", "est_r2", "est_lag"}
    assert {"F.z", "F.psi", "g.z", "g.phi", "D.x", "D.y"} <= set(est.channel)
    # the SPEC §11 rows come first, unchanged in order
    assert list(m.metric[: len(m) - len(est)]) == list(
        simulate(short(), "nn-bftsmc+nn-fismc", log_signals=("att_ref", "tilt_limited"))
        .metrics().metric)


class _Oracle(PIDAttitude):
    """A user attitude controller declaring an 'estimate' that is the plant's truth."""

    def estimates(self):
        return {"truth.g": "g_copy"}


def test_a_user_controller_gets_the_metrics():
    sc = short(duration=2.5)
    nominal = sc.nominal_params()
    ctrl = Cascade(PIDPosition(nominal, 1e-3), _Oracle(nominal, 1e-3))
    true = sc.true_params()

    # the user's estimate: cos φ cos θ / m on z from the measured state, the constants else
    orig = ctrl.step

    def step(t, x, ref, state):
        u, state = orig(t, x, ref, state)
        cc = np.cos(x[:, 3]) * np.cos(x[:, 4])
        state.att.signals["g_copy"] = np.stack(
            [cc / true.m, np.full(x.shape[0], true.l / true.Ix),
             np.full(x.shape[0], true.l / true.Iy), np.full(x.shape[0], 1 / true.Iz)], 1)
        state.signals["att.g_copy"] = state.att.signals["g_copy"]
        return u, state

    ctrl.step = step
    r = simulate(sc, ctrl)
    m = r.metrics().set_index(["channel", "metric"])["value"]
    assert m[("g.z", "est_r2")] == pytest.approx(1.0, abs=1e-9)
    assert m[("g.phi", "est_rmse")] == pytest.approx(0.0, abs=1e-9)


def test_no_truth_without_signals():
    r = simulate(short(duration=0.2), "nn-bftsmc+nn-fismc", log_signals=False)
    assert not any(k.startswith("truth.") for k in r.signals)
