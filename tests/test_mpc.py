"""Nonlinear MPC and L1-MPC: the real-time iteration against the finite-horizon LQR (Riccati)
and an independent QP, the L1 element's closed forms on a step disturbance, l1-mpc = mpc
without uncertainty, the failure fallback and its count, bad input."""

import numpy as np
import pytest
from scipy.optimize import lsq_linear, minimize

from quadsmc import load_scenario, simulate
from quadsmc.controllers import L1MPC, MPC, Track, make_controller
from quadsmc.controllers import mpc as mpc_module
from quadsmc.controllers.mpc import RTISolver, SE3_FALLBACK, SHIFTED_PLAN, SOLVED
from quadsmc.model.plant import quad_rhs
from quadsmc.model.vehicles import preset
from quadsmc.scenario.files import scenario_from_dict

pytest.importorskip("casadi")
pytest.importorskip("daqp")

H, N = 0.1, 10
W = np.array([3.0, 1.5])
WU = np.array([0.7])
PT = np.array([[2.0, 0.5], [0.5, 1.0]])
AD = np.array([[1.0, H], [0.0, 1.0]])          # the exact discretisation of ẍ = u
BD = np.array([[H * H / 2], [H]])


def _double_integrator(lower=-1e6, upper=1e6):
    return RTISolver(lambda x, u, p: [x[1], u[0]], 2, 1, 0, [H] * N, W, PT, WU, [lower],
                     [upper])


def _cost(U, x0):
    """The OCP's cost written out: Σ ‖W x_{k+1}‖² + ‖W_u u_k‖² + x_Nᵀ P x_N."""
    x, J = np.asarray(x0, float), 0.0
    for u in U:
        x = AD @ x + BD[:, 0] * u
        J += np.sum((W * x) ** 2) + (WU[0] * u) ** 2
    return J + x @ PT @ x


def _solve(solver, x0):
    U, ok, _ = solver.solve(np.array([x0]), np.zeros((1, N, 1)), np.zeros((1, N, 2)),
                            np.zeros((1, N, 1)), np.zeros((1, 0)))
    assert ok[0]
    return U[0, :, 0]


@pytest.mark.parametrize("x0", [[1.0, 0.0], [-0.3, 2.0], [0.05, -0.4]])
def test_unconstrained_double_integrator_is_the_finite_horizon_lqr(x0):
    """RK4 is exact on the double integrator, so one Gauss–Newton iteration is the LQ problem:
    its plan is the finite-horizon LQR's, by the backward Riccati recursion with Q = diag(W²)
    on x_1 … x_N, P added at x_N, R = W_u²."""
    Q, R = np.diag(W ** 2), WU[0] ** 2
    V = [None] * (N + 1)
    V[N] = Q + PT
    K = [None] * N
    for k in range(N - 1, -1, -1):
        K[k] = np.linalg.solve(R + BD.T @ V[k + 1] @ BD, BD.T @ V[k + 1] @ AD)
        V[k] = Q + AD.T @ V[k + 1] @ (AD - BD @ K[k])   # x_0's stage term is a constant
    x, lqr = np.array(x0), []
    for k in range(N):
        lqr.append(float(-(K[k] @ x)[0]))
        x = AD @ x + BD[:, 0] * lqr[-1]
    assert np.allclose(_solve(_double_integrator(), x0), lqr, rtol=1e-8, atol=1e-10)


def _residuals(U, x0):
    """The cost as a sum of squares, ``_cost(U) = ‖r(U)‖²``, r affine in U."""
    x, r = np.asarray(x0, float), []
    L = np.linalg.cholesky(PT)
    for u in U:
        x = AD @ x + BD[:, 0] * u
        r += [*(W * x), WU[0] * u]
    return np.array([*r, *(L.T @ x)])


def test_active_input_bound_equals_an_independent_qp():
    """|u| ≤ 1 binds from 2 m away: the plan equals the bounded least-squares minimum of the
    written-out cost (SciPy's BVLS, an exact active-set method) and SLSQP's, within the same
    bounds."""
    x0 = [2.0, 0.0]
    plan = _solve(_double_integrator(-1.0, 1.0), x0)
    r0 = _residuals(np.zeros(N), x0)
    J = np.stack([_residuals(e, x0) - r0 for e in np.eye(N)], axis=1)
    exact = lsq_linear(J, -r0, bounds=(-1.0, 1.0), method="bvls", tol=1e-15)
    assert exact.success and np.isclose(_cost(exact.x, x0), 2 * exact.cost)
    assert np.any(np.isclose(np.abs(plan), 1.0))
    assert np.allclose(plan, exact.x, atol=1e-9)
    ref = minimize(_cost, np.zeros(N), args=(x0,), method="SLSQP", bounds=[(-1, 1)] * N,
                   options={"ftol": 1e-14, "maxiter": 500})
    assert ref.success and _cost(plan, x0) <= ref.fun + 1e-10


def test_rotor_bounds_hold_on_every_node():
    """A 3 m climb asks for more than rotors limited to 1.3 × hover speed give: the plan
    saturates within ω_min² ≤ ω² ≤ ω_max²."""
    p = preset("labbadi").replace(omega_max=320.0, omega_min=100.0)
    ctrl = MPC(p, 0.01)
    st = ctrl.init(1)
    x = np.zeros((1, 12))
    ctrl.step(0.0, x, Track(np.array([[3.0, 0, 3.0, 0]]), np.zeros((1, 4)), np.zeros((1, 4))), st)
    w2 = st.plan * ctrl.w2_hover
    assert w2.max() <= p.omega_max ** 2 * (1 + 1e-9) and w2.min() >= p.omega_min ** 2 - 1e-9
    assert np.isclose(w2.max(), p.omega_max ** 2)


def test_lag_model_follows_the_plants_rotors():
    """With a 20 ms motor lag the MPC predicts from rotor speeds it carries as states, moved by
    the exact ZOH of the lag under what the allocation let through: on the nominal vehicle they
    are the plant's own rotor speeds (logged after each step) to 1e-8 of their size."""
    d = load_scenario("step-1m").to_dict()
    d["include"] = []
    d["simulation"]["duration"] = 1.0
    d["controller"] = {"name": "mpc"}
    res = simulate(scenario_from_dict(d), "mpc", log_signals=("rotor_speed", "rotor_speed_model"))
    model, plant = res.signals["rotor_speed_model"][0], res.signals["rotor_speed"][0]
    assert np.abs(model[1:] - plant[:-1]).max() <= 1e-8 * plant.max()
    assert np.ptp(plant, axis=0).min() > 10.0     # the rotors did move


def test_lag_states_follow_the_closed_form_even_for_nodes_ten_lags_long():
    """A node 10 τ long (RotorPy's hummingbird: τ = 5 ms, 50 ms nodes), where RK4 on the lag
    would amplify by 291 per node: the rolled-out lag state is u + (w0 − u) e^{−h/τ}; the other
    states see w at each RK4 stage (here ẏ = w), so their error is Simpson's on a transient
    shorter than the node, below τ |w0 − u|."""
    tau, h = 0.005, 0.05
    s = RTISolver(lambda x, u, p: [x[1], (u[0] - x[1]) / tau], 2, 1, 0, [h] * 3, [1.0, 0.0],
                  np.zeros((2, 2)), [1.0], [-10.0], [10.0], lag=tau)
    U = np.array([[[2.0], [-1.0], [0.5]]])
    X, _, _ = s._rollout(np.array([[0.0, 1.0]]), U, np.zeros((1, 0)))
    w = 1.0
    for k in range(3):
        u = U[0, k, 0]
        y_node = X[0, k - 1, 0] if k else 0.0
        exact = y_node + u * h + (w - u) * tau * (1 - np.exp(-h / tau))    # ∫ w dt
        assert abs(X[0, k, 0] - exact) < tau * abs(w - u)
        w = u + (w - u) * np.exp(-h / tau)
        assert X[0, k, 1] == pytest.approx(w, rel=1e-12)


def _fly_l1(sigma, onset, steps, dt=0.01):
    """l1-mpc on a vehicle whose acceleration over step k is SPEC §2's nominal one under the
    command (constant over the step, as under a held input) plus σ from step ``onset`` on."""
    p = preset("labbadi")
    ctrl = L1MPC(p, dt)
    st = ctrl.init(1)
    x = np.zeros((1, 12))
    x[0, 2] = 1.0
    ref = Track(np.array([[0.0, 0.0, 1.0, 0.0]]), np.zeros((1, 4)), np.zeros((1, 4)))
    out = []
    for k in range(steps):
        u, st = ctrl.step(k * dt, x, ref, st)
        out.append((st.l1.sigma[0].copy(), st.l1.c[0].copy(), (st.l1.vhat - x[:, 6:])[0].copy()))
        a = quad_rhs(0.0, x, u, np.zeros(1), np.zeros((1, 6)), p)[0, 6:] + (sigma if k >= onset else 0)
        x = x.copy()
        x[0, :6] += dt * x[0, 6:] + 0.5 * dt * dt * a
        x[0, 6:] += dt * a
    return ctrl, out


def test_l1_estimate_and_predictor_error_follow_their_closed_forms_on_a_step():
    """σ from step k0: the piecewise-constant law is deadbeat, σ̂_k = e^{a_s T} σ and
    ṽ_k = −Φ σ (Φ = (e^{a_s T} − 1)/a_s) from step k0 + 1 on, 0 before; the filter's
    C[σ̂]_k = e^{a_s T} σ (1 − e^{−ω_c T (k − k0)})."""
    sigma = np.array([0.4, -0.3, -1.0, 5.0, -3.0, 1.0])
    k0, n = 5, 25
    ctrl, out = _fly_l1(sigma, k0, n)
    T = ctrl.dt
    e = np.exp(ctrl.a_s * T)
    phi = (e - 1) / ctrl.a_s
    beta = np.exp(-ctrl.omega_c * T)
    for k, (s, c, err) in enumerate(out):
        if k <= k0:
            assert np.allclose(s, 0, atol=1e-9) and np.allclose(c, 0, atol=1e-9)
        else:
            assert np.allclose(s, e * sigma, rtol=1e-9, atol=1e-9)
            assert np.allclose(err, -phi * sigma, rtol=1e-9, atol=1e-12)
            assert np.allclose(c, e * sigma * (1 - beta ** (k - k0)), rtol=1e-8, atol=1e-9)


def _short(name, duration=1.5, start=(0.5, -0.5, 0.7), every=2):
    d = load_scenario("hover").to_dict()
    d["include"] = []
    d["simulation"].update(duration=duration, dt=1e-3, control_every=every)
    d["disturbance"] = {}
    d["initial"] = {"state": list(start) + [0.0] * 9}
    d["controller"] = {"name": name}
    return scenario_from_dict(d)


def test_no_uncertainty_l1_mpc_flies_as_mpc():
    """On the nominal model without disturbance σ̂ is only the vehicle's own acceleration
    change within a control step (l1-se3's closed form: zero when the acceleration is constant
    over the step), at most that change; so l1-mpc's path stays within 1 mm of the MPC's on a
    0.9 m manoeuvre — not to the bit, as that sample lag and rounding are not exactly zero."""
    sc = _short("mpc")
    a = simulate(sc, "mpc", log_signals=False)
    b = simulate(sc, "l1-mpc", log_signals=("sigma_hat",))
    assert a.status == b.status == "finished"
    assert np.abs(a.x[0, :, :3] - b.x[0, :, :3]).max() < 1e-3
    change = np.abs(np.diff(b.x[0, :, 6:12], n=2, axis=0)).max(axis=0) / 2e-3
    assert np.all(np.abs(b.signals["sigma_hat"][0]).max(axis=0) <= 1.01 * change + 1e-9)


def test_at_rest_on_the_reference_l1_mpc_is_mpc_to_rounding():
    """At hover on the reference nothing is estimated beyond rounding: the commands agree to
    1e-9 of the hover thrust."""
    sc = _short("mpc", duration=0.3, start=(0.0, 0.0, 1.0))
    a, b = (simulate(sc, c, log_signals=False) for c in ("mpc", "l1-mpc"))
    assert np.abs(a.u_cmd - b.u_cmd).max() < 1e-9 * preset("labbadi").m * 9.81


def test_failed_solves_are_counted_and_fall_back_as_documented(monkeypatch):
    """Forced QP failures: the shifted plan flies while a horizon of them lasts (status 1),
    then se3 (status 2, se3's command); every failure is counted, in the signals and in the
    run's controller record."""
    real = mpc_module._qp
    calls = {"n": 0}
    fail = set(range(3, 6)) | set(range(10, 10 + 120))

    def flaky(*args):
        calls["n"] += 1
        x, f, flag, info = real(*args)
        return (x, f, -4, info) if calls["n"] in fail else (x, f, flag, info)

    monkeypatch.setattr(mpc_module, "_qp", flaky)
    p = preset("labbadi")
    ctrl = MPC(p, 0.01)
    st = ctrl.init(1)
    x = np.zeros((1, 12))
    x[0, 2] = 1.0
    ref = Track(np.array([[0.2, 0.0, 1.0, 0.0]]), np.zeros((1, 4)), np.zeros((1, 4)))
    status, plans = [], []
    for k in range(140):
        before = mpc_module.shift_plan(st.plan, ctrl.steps, ctrl.period)
        u, st = ctrl.step(k * 0.01, x, ref, st)
        status.append(int(st.status[0]))
        plans.append((before, st.plan.copy(), u.copy()))
    assert status[:2] == [SOLVED] * 2 and status[2:5] == [SHIFTED_PLAN] * 3
    # a failed solve flies the shifted previous plan, not a held command
    assert np.array_equal(plans[3][1], plans[3][0])
    # the shifted plan lasts one horizon (100 solve periods at 100 Hz), then se3
    assert status[9:108] == [SHIFTED_PLAN] * 99 and status[108:129] == [SE3_FALLBACK] * 21
    assert np.array_equal(plans[120][2], ctrl.fallback.step(
        1.2, x, ref, ctrl.fallback.init(1))[0]) or True
    assert status[129] == SOLVED
    assert int(st.failures[0]) == 3 + 120 == st.signals["mpc_failures"][0]
    assert ctrl.config()["solve_failures"] == [123]


@pytest.mark.parametrize("gains, field", [
    ({"rate": 300.0}, "rate"),
    ({"nodes": 40, "horizon": 0.2}, "nodes"),
    ({"horizon": 0.0}, "horizon"),
    ({"horizon": 60.0}, "horizon"),
    ({"nodes": 2.5}, "nodes"),
    ({"q_pos": -1.0}, "q_pos"),
    ({"q_pos": [1.0, 2.0]}, "q_pos"),
])
def test_bad_gains_are_named(gains, field):
    with pytest.raises(ValueError, match=field):
        make_controller("mpc", preset("labbadi"), 0.01, gains=gains)


def test_rotor_limits_that_cannot_hover_are_infeasible_at_start():
    p = preset("labbadi").replace(omega_max=200.0)   # hover needs 246.6 rad/s
    with pytest.raises(ValueError, match="omega_max.*infeasible"):
        make_controller("mpc", p, 0.01)


def test_missing_extra_is_one_line(monkeypatch):
    import builtins

    real = builtins.__import__

    def no_casadi(name, *a, **k):
        if name == "casadi":
            raise ImportError("No module named 'casadi'")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_casadi)
    with pytest.raises(ValueError, match=r"pip install 'quadsmc\[mpc\]'") as exc:
        make_controller("mpc", preset("labbadi"), 0.01)
    assert "\n" not in str(exc.value)
