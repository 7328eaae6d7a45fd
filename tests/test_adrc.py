"""Linear ADRC (SPEC §14.4) against linear-systems closed forms.

- the ZOH observer matrices: eigenvalues e^{−ω_o dt} (triple), steady state of a constant;
- on a double integrator ÿ = f + b0 u with a constant unknown f, the ESO error follows the
  continuous closed form e(t) = exp((A − LC) t) e(0) (its poles at −ω_o set the rate), and
  the closed loop then tracks with the double pole at −ω_c;
- the start (§14.4b of docs/baselines.md): z3 = the nominal total disturbance (−g at hover),
  an equilibrium on the nominal model at hover, with and without the actuator model;
- the actuator model (§14.4a): its step response is 1 − e^{−t/τ} at the samples, and the
  kernel equals the SPEC §14.4 equations (plus the lag) stepped here by their own exact ZOH;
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
    e0 = np.array([0.0, 0.0, -9.81 - f])   # z starts at [y0, ẏ0, −g], the nominal model's f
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


@pytest.mark.parametrize("tau", [0.0, 0.02])
@pytest.mark.parametrize("half", ["attitude", "position"])
def test_applied_input_drives_the_observer_exactly(half, tau):
    """anti_windup = "applied" (SPEC §14.2): after ``applied()`` the observer state is the
    ZOH step z⁺ = Φ z + Γ [b0 u_applied, y] of SPEC §14.4, not the step with the command;
    with the actuator model (τ > 0) the applied input goes through its lag in the same step."""
    p = P.replace(tau_m=tau)
    x = np.zeros((1, 12))
    x[0, :3] = [0.3, -0.2, 0.5]
    x[0, 6:9] = [0.1, 0.05, -0.2]
    if half == "attitude":
        ctrl = ADRC(p, DT, anti_windup="applied")
        st = ctrl.init(1)
        ref = Track(np.array([[2.0]]), np.zeros((1, 1)), np.zeros((1, 1)))
        u1, st = ctrl.thrust(0.0, x, ref, st)
        # the observer's start: [y, ẏ, f0], f0 = −g − K_z ż/m0, the nominal drift of z
        z0 = np.array([x[0, 2], x[0, 8], -P.g - P.Kz * x[0, 8] / P.m])
        u = np.array([[u1[0], 0.0, 0.0, 0.0]])
        att_ref = Track(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)))
        u[0, 1:], st = ctrl.moments(0.0, x, att_ref, st)
        u_app = u.copy()
        u_app[0, 0] = 0.6 * u[0, 0]
        ctrl.applied(u, u_app, st)
        col, y, wo = 0, x[0, 2], 16.0
        bu = u_app[0, 0] / P.m                        # b0 = cos φ cos θ / m0 = 1/m0 here
    else:
        ctrl = ADRCPosition(p, DT, anti_windup="applied")
        st = ctrl.init(1)
        ref = Track(np.array([[3.0, 0.0]]), np.zeros((1, 2)), np.zeros((1, 2)))
        u1 = np.array([P.m * P.g])
        u, st = ctrl.step(0.0, x, ref, u1, st)
        z0 = np.array([x[0, 0], x[0, 6], -P.Kx * x[0, 6] / P.m])   # f0 = −K_x ẋ/m0
        u_app = 0.5 * u
        ctrl.applied(u, u_app, st)
        col, y, wo = 0, x[0, 0], 6.0
        bu = u1[0] / P.m * u_app[0, 0]
    if tau > 0:
        z0 = np.append(z0, -z0[2])                    # the lag at the nominal equilibrium
    Phi, Gam = _reference_eso(wo, DT, tau)
    np.testing.assert_allclose(st.eso[0, col], Phi @ z0 + Gam @ [bu, y], rtol=1e-12, atol=1e-12)


def _reference_eso(wo, dt, tau):
    """The observer of SPEC §14.4, with ȧ = (b0 u − a)/τ on its input when τ > 0, as the
    continuous system ż = A z + B [b0 u, y] discretized here by its own exact ZOH."""
    A = np.array([[-3 * wo, 1, 0], [-3 * wo ** 2, 0, 1], [-wo ** 3, 0, 0]], float)
    B = np.array([[0, 3 * wo], [1, 3 * wo ** 2], [0, wo ** 3]], float)
    if tau > 0:   # b0 u feeds a, a feeds ż2
        A = np.block([[A, np.array([[0], [1], [0]])], [np.zeros((1, 3)), -1 / tau]])
        B = np.vstack([B * [0, 1], [1 / tau, 0]])
    n = A.shape[0]
    E = expm(np.block([[A, B], [np.zeros((2, n + 2))]]) * dt)
    return E[:n, :n], E[:n, n:]


def _lagged_double_integrator(ctrl, f, tau, steps):
    """``(y, u1, z3)`` per step of ``ctrl``'s z channel on ÿ = f + a with the motor lag
    ȧ = (b0 u − a)/τ (a = b0 u for τ = 0), exact ZOH; at rest at y = 0 with a at hover (g),
    reference y = 1."""
    st = ctrl.init(1)
    ref = Track(np.array([[1.0]]), np.zeros((1, 1)), np.zeros((1, 1)))
    b0 = 1.0 / P.m
    if tau > 0:   # states [y, ẏ, a], inputs [b0 u, f]
        A = np.array([[0, 1, 0], [0, 0, 1], [0, 0, -1 / tau]])
        B = np.array([[0, 0], [0, 1], [1 / tau, 0]])
    else:         # states [y, ẏ]
        A, B = np.array([[0, 1], [0, 0]]), np.array([[0, 0], [1, 1]])
    n = A.shape[0]
    E = expm(np.block([[A, B], [np.zeros((2, n + 2))]]) * DT)
    s = np.array([0.0, 0.0, P.g][:n])
    out = []
    for k in range(steps):
        x = np.zeros((1, 12))
        x[0, 2], x[0, 8] = s[0], s[1]
        u, st = ctrl.thrust(k * DT, x, ref, st)
        out.append((s[0], u[0], st.signals["z3"][0, 0]))
        s = E[:n, :n] @ s + E[:n, n:] @ [b0 * u[0], f]
    return np.array(out)


@pytest.mark.parametrize("tau", [0.0, 0.02])
def test_observer_starts_at_the_nominal_disturbance_an_equilibrium_at_hover(tau):
    """At rest on its reference, on the nominal model (ÿ = −g + lag(b0 u)) with no
    disturbance: z3 starts at −g and stays there, u1 stays m0 g."""
    p = P.replace(tau_m=tau)
    ctrl = ADRC(p, DT)
    assert ctrl.Phi.shape[-1] == (4 if tau > 0 else 3)
    st = ctrl.init(1)
    ref = Track(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)))
    for k in range(500):
        u1, st = ctrl.thrust(k * DT, np.zeros((1, 12)), ref, st)
        assert st.signals["z3"][0, 0] == pytest.approx(-p.g, abs=1e-9)
        assert u1[0] == pytest.approx(p.m * p.g, rel=1e-9)
    if tau > 0:
        assert st.eso[0, 0, 3] == pytest.approx(p.g, abs=1e-9)   # a = b0 u at hover


def test_actuator_model_step_response_is_the_first_order_lag_at_the_samples():
    tau, wo = 0.02, 60.0
    Phi, Gam = eso_matrices(np.array([[wo]]), DT, tau)
    z = np.zeros(4)
    a = []
    for _ in range(200):           # b0 u = 1 from t = 0, y = 0
        a.append(z[3])
        z = Phi[0, 0] @ z + Gam[0, 0] @ [1.0, 0.0]
    t = np.arange(200) * DT
    np.testing.assert_allclose(a, 1 - np.exp(-t / tau), rtol=0, atol=1e-13)
    # its fixed point with y held: z = [y, 0, −b0u, b0u] (the lagged input is the input)
    zf = np.linalg.solve(np.eye(4) - Phi[0, 0], Gam[0, 0] @ [1.5, 2.5])
    np.testing.assert_allclose(zf, [2.5, 0.0, -1.5, 1.5], atol=1e-9)


@pytest.mark.parametrize("tau", [0.0, 0.02])
def test_kernel_is_the_spec_observer_with_the_lag_stepped_exactly(tau):
    """The compiled law and observer equal SPEC §14.4 (τ = 0: the three-state observer, so
    the law is the earlier one but for the start) stepped in NumPy by an independent ZOH, on
    a lagged double integrator with an unknown push (f = −g + 2)."""
    wc, wo = 5.0, 40.0
    ctrl = ADRC(P.replace(tau_m=tau), DT, omega_c=[wc, 10, 10, 10], omega_o=[wo, 40, 40, 40])
    run = _lagged_double_integrator(ctrl, -P.g + 2.0, tau, 2000)
    Phi, Gam = _reference_eso(wo, DT, tau)
    z = np.array([0.0, 0.0, -P.g] + ([P.g] if tau > 0 else []))
    for y, u, z3 in run:
        assert z3 == pytest.approx(z[2], rel=1e-10, abs=1e-10)
        ur = (wc ** 2 * (1.0 - z[0]) - 2 * wc * z[1] - z[2]) * P.m
        assert u == pytest.approx(ur, rel=1e-10, abs=1e-9)
        z = Phi @ z + Gam @ [u / P.m, y]
    # at rest on the reference after 2 s (ω_c = 5 rad/s), z3 has found the push
    assert run[-1, 0] == pytest.approx(1.0, abs=1e-3)
    assert run[-1, 2] == pytest.approx(-P.g + 2.0, abs=1e-3)


def test_actuator_model_follows_the_scenarios_motor_lag():
    """The [actuators] tau_m is part of the nominal vehicle: both halves model it by default,
    and tau_act = 0 switches the model off."""
    from quadsmc import scenario_from_dict
    from quadsmc.simulation.loop import build_controller

    def build(att):
        return build_controller(scenario_from_dict({
            "name": "lag", "simulation": {"duration": 1.0, "dt": 0.002},
            "vehicle": {"preset": "labbadi"},
            "actuators": {"mode": "rotors", "tau_m": 0.03},
            "controller": {"name": "adrc-pos+adrc", "attitude": att}}))

    c = build({})
    assert c.attitude.tau == c.position.tau == 0.03 and c.attitude.eso_dim == 4
    assert build({"tau_act": 0.0}).attitude.eso_dim == 3


def test_actuator_model_gain_is_checked():
    with pytest.raises(ValueError, match="tau_act"):
        ADRC(P, DT, tau_act=-0.01)
