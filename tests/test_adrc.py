"""Linear ADRC (SPEC §14.4) against linear-systems closed forms.

- the ZOH observer matrices: eigenvalues e^{−ω_o dt} (triple), steady state of a constant;
- on a double integrator ÿ = f + b0 u with a constant unknown f, the ESO error follows the
  continuous closed form e(t) = exp((A − LC) t) e(0) (its poles at −ω_o set the rate), and
  the closed loop then tracks with the double pole at −ω_c;
- the yaw channel wraps; the position half declares its estimate; per-member gains equal
  separate controllers.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from quadsmc import load_scenario, preset, simulate
from quadsmc.controllers import ADRC, ADRCPosition, Track, make_controller
from quadsmc.controllers.adrc import eso_matrices

P = preset("labbadi")
DT = 1e-3


def test_observer_matrices():
    Phi, Gam = eso_matrices(np.array([[5.0, 40.0]]), DT)
    for i, w in enumerate((5.0, 40.0)):
        ev = np.linalg.eigvals(Phi[0, i])
        # a triple eigenvalue is ill-conditioned: compare the characteristic polynomial
        np.testing.assert_allclose(np.poly(ev), np.poly([np.exp(-w * DT)] * 3), atol=1e-12)
        # constant y, zero input: the fixed point is z = [y, 0, 0]
        z = np.linalg.solve(np.eye(3) - Phi[0, i], Gam[0, i] @ [0.0, 2.5])
        np.testing.assert_allclose(z, [2.5, 0.0, 0.0], atol=1e-9)
        # constant y and a known input b0u = a: the observer attributes −a to the disturbance
        z = np.linalg.solve(np.eye(3) - Phi[0, i], Gam[0, i] @ [1.5, 2.5])
        np.testing.assert_allclose(z, [2.5, 0.0, -1.5], atol=1e-9)


def _double_integrator(ctrl, f, steps, y0=0.0, r=0.0):
    """Altitude channel of ``ctrl`` on ÿ = f + b0 u (b0 = 1/m0 at level attitude), exact ZOH."""
    st = ctrl.init(1)
    y, v = y0, 0.0
    b0 = 1.0 / P.m
    z3, ys = [], []
    ref = Track(np.array([[r]]), np.zeros((1, 1)), np.zeros((1, 1)))
    for k in range(steps):
        x = np.zeros((1, 12))
        x[0, 2], x[0, 8] = y, v
        u, st = ctrl.thrust(k * DT, x, ref, st)
        z3.append(st.signals["z3"][0, 0])
        ys.append(y)
        a = f + b0 * u[0]
        y, v = y + v * DT + 0.5 * a * DT ** 2, v + a * DT
    return np.array(z3), np.array(ys)


@pytest.mark.parametrize("wo", [20.0, 60.0])
def test_eso_converges_at_the_rate_of_its_poles(wo):
    f = -9.81 + 3.0                    # gravity plus an unknown constant push, m/s²
    ctrl = ADRC(P, DT, omega_c=[wo / 4, 10, 10, 10], omega_o=[wo, 40, 40, 40])
    n = int(12 / wo / DT)
    z3, _ = _double_integrator(ctrl, f, n)
    t = np.arange(n) * DT
    w = wo
    Abar = np.array([[-3 * w, 1, 0], [-3 * w * w, 0, 1], [-w ** 3, 0, 0]])
    e0 = np.array([0.0, 0.0, -f])      # z starts at [y0, ẏ0, 0]
    pred = np.array([(expm(Abar * tk) @ e0)[2] for tk in t])
    err = z3 - f
    # the discrete observer lags the continuous one by about one step
    assert np.abs(err - pred).max() < 0.2 * w * DT * abs(f)   # measured 0.11-0.12
    # the time to reach 1 % of |f| is the closed form's
    def settle(e):
        return t[np.nonzero(np.abs(e) > 0.01 * abs(f))[0][-1]]
    assert settle(err) == pytest.approx(settle(pred), rel=0.05, abs=2 * DT)


def test_closed_loop_follows_the_controller_poles():
    """Once z3 = f the channel is ë = −ω_c² e − 2ω_c ė: a step decays as (1 + ω_c t) e^{−ω_c t}."""
    wc = 5.0
    ctrl = ADRC(P, DT, omega_c=[wc, 10, 10, 10], omega_o=[40 * wc, 40, 40, 40])
    steps = 3000
    _, y = _double_integrator(ctrl, -9.81, steps, y0=1.0, r=0.0)
    t = np.arange(steps) * DT
    pred = (1 + wc * t) * np.exp(-wc * t)
    assert np.abs(y - pred).max() < 0.05


def test_yaw_wraps_and_batches_match_separate_runs():
    sc = load_scenario("hover")
    sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"duration": 0.5})})
    x0 = np.zeros((2, 12))
    x0[1, 5] = 2 * np.pi             # the same attitude, one turn apart
    both = simulate(sc, make_controller("adrc-pos+adrc", sc.nominal_params(), DT), batch=2, x0=x0)
    np.testing.assert_allclose(both.u[0], both.u[1], atol=1e-6)
    gains = {"omega_c": [[4, 15, 15, 8], [6, 20, 20, 10]],
             "omega_o": [[16, 60, 60, 32], [30, 90, 90, 40]]}
    batch = simulate(sc, make_controller("adrc-pos+adrc", sc.nominal_params(), DT,
                                         attitude_gains=gains), batch=2)
    for b in range(2):
        one = simulate(sc, make_controller("adrc-pos+adrc", sc.nominal_params(), DT,
                                           attitude_gains={k: v[b] for k, v in gains.items()}))
        np.testing.assert_allclose(batch.u[b], one.u[0], rtol=1e-12, atol=1e-12)


def test_estimates_declared_and_scored():
    sc = load_scenario("paper-shaped")
    sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"duration": 4.0})})
    r = simulate(sc, "adrc-pos+adrc")
    assert r.meta["estimates"] == {"truth.adrc_xy": "pos.z3", "truth.adrc": "att.z3"}
    m = r.metrics().set_index(["channel", "metric"])["value"]
    for ch in ("adrc.z", "adrc.psi", "adrc_xy.x"):
        assert np.isfinite(m[(ch, "est_r2")])
    assert m[("adrc.psi", "est_r2")] > 0.5     # ω_o = 32 rad/s against δ_ψ at 2 and 5 rad/s


@pytest.mark.parametrize("cls,gains", [(ADRC, {"omega_c": 0.0}), (ADRC, {"omega_o": [1, 2]}),
                                       (ADRCPosition, {"tilt_max": 2.0})])
def test_bad_gains(cls, gains):
    with pytest.raises(ValueError, match=next(iter(gains))):
        cls(P, DT, **gains)


@pytest.mark.parametrize("half", ["attitude", "position"])
def test_applied_input_drives_the_observer_exactly(half):
    """anti_windup = "applied" (SPEC §14.2): after ``applied()`` the observer state is the
    ZOH step z⁺ = Φ z + Γ [b0 u_applied, y] of SPEC §14.4, not the step with the command."""
    x = np.zeros((1, 12))
    x[0, :3] = [0.3, -0.2, 0.5]
    x[0, 6:9] = [0.1, 0.05, -0.2]
    if half == "attitude":
        ctrl = ADRC(P, DT, anti_windup="applied")
        st = ctrl.init(1)
        ref = Track(np.array([[2.0]]), np.zeros((1, 1)), np.zeros((1, 1)))
        u1, st = ctrl.thrust(0.0, x, ref, st)
        z0 = np.array([x[0, 2], x[0, 8], 0.0])       # the observer's start: [y, ẏ, 0]
        u = np.array([[u1[0], 0.0, 0.0, 0.0]])
        att_ref = Track(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)))
        u[0, 1:], st = ctrl.moments(0.0, x, att_ref, st)
        u_app = u.copy()
        u_app[0, 0] = 0.6 * u[0, 0]
        ctrl.applied(u, u_app, st)
        col, y = 0, x[0, 2]
        bu = u_app[0, 0] / P.m                        # b0 = cos φ cos θ / m0 = 1/m0 here
    else:
        ctrl = ADRCPosition(P, DT, anti_windup="applied")
        st = ctrl.init(1)
        ref = Track(np.array([[3.0, 0.0]]), np.zeros((1, 2)), np.zeros((1, 2)))
        u1 = np.array([P.m * P.g])
        u, st = ctrl.step(0.0, x, ref, u1, st)
        z0 = np.array([x[0, 0], x[0, 6], 0.0])
        u_app = 0.5 * u
        ctrl.applied(u, u_app, st)
        col, y = 0, x[0, 0]
        bu = u1[0] / P.m * u_app[0, 0]
    Phi, Gam = ctrl.Phi[0, col], ctrl.Gam[0, col]
    np.testing.assert_allclose(st.eso[0, col], Phi @ z0 + Gam @ [bu, y], rtol=1e-12, atol=1e-12)
