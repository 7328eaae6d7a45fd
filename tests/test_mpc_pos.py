"""Linear MPC of the position (TinyMPC's ADMM): against the finite-horizon LQR when nothing
binds, against an independent QP solver (SciPy's SLSQP) when the bound does, in flight."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from quadsmc import load_scenario, simulate
from quadsmc.controllers import make_controller
from quadsmc.controllers.mpc_pos import (admm_solve, admm_solve_axes, double_integrator,
                                         tiny_cache)
from quadsmc.model.vehicles import preset
from quadsmc.scenario.files import scenario_from_dict


def _terminal(A, B, Q, R1, n=20000):
    """P∞ of the stationary Riccati equation by plain iteration (not SciPy's solver)."""
    P = Q.copy()
    for _ in range(n):
        K = np.linalg.solve(R1 + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K)
    return P


def _condensed(A, B, Q, R, Pf, x0, Xr, Ur):
    """The MPC cost as ½UᵀHU + gᵀU + const over the stacked inputs, built by rolling the model
    out (x_k = A^k x0 + Σ A^{k−1−j} B u_j)."""
    N, nu = Ur.shape
    nx = A.shape[0]
    Su = np.zeros((N + 1, nx, N * nu))
    sx = np.zeros((N + 1, nx))
    sx[0] = x0
    for k in range(N):
        sx[k + 1] = A @ sx[k]
        Su[k + 1] = A @ Su[k]
        Su[k + 1][:, k * nu:(k + 1) * nu] += B
    H = np.kron(np.eye(N), R).astype(float)
    g = -np.kron(np.eye(N), R) @ Ur.ravel()
    for k in range(1, N + 1):
        W = Pf if k == N else Q
        H += Su[k].T @ W @ Su[k]
        g += Su[k].T @ W @ (sx[k] - Xr[k])
    return H, g


problems = st.tuples(st.floats(0.02, 0.2), st.integers(3, 12), st.floats(0.1, 20.0),
                     st.floats(0.1, 10.0), st.floats(0.05, 5.0), st.floats(0.2, 5.0),
                     st.integers(0, 2 ** 31 - 1))


@settings(max_examples=25, deadline=None)
@given(problems)
def test_unconstrained_mpc_is_the_finite_horizon_lqr(prob):
    """No bound: the converged ADMM input sequence is the finite-horizon LQR's (backward
    Riccati recursion from the terminal P∞, written here) applied along its own rollout."""
    h, N, qp, qv, r, rho, seed = prob
    A, B = double_integrator(h, 1)
    Q, R = np.diag([qp, qv]), np.array([[r]])
    x0 = np.random.default_rng(seed).normal(size=2)
    P = _terminal(A, B, Q, R + rho * np.eye(1))
    gains = []
    for _ in range(N):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K)
        gains.append(K)
    x, lqr = x0.copy(), []
    for K in reversed(gains):
        u = -K @ x
        lqr.append(u)
        x = A @ x + B @ u
    U, Z, X, it, ok = admm_solve(tiny_cache(A, B, Q, R, rho), x0, np.zeros((N + 1, 2)),
                                 np.zeros((N, 1)), max_iter=20000, tol=1e-11)
    assert ok
    assert np.allclose(U.ravel(), np.ravel(lqr), atol=1e-7 * (1 + np.abs(lqr).max()))


@settings(max_examples=25, deadline=None)
@given(problems)
def test_tracking_with_references_is_the_condensed_least_squares(prob):
    """Random state and input references, no bound: U = −H⁻¹g of the condensed problem."""
    h, N, qp, qv, r, rho, seed = prob
    rng = np.random.default_rng(seed)
    A, B = double_integrator(h, 1)
    Q, R = np.diag([qp, qv]), np.array([[r]])
    x0, Xr, Ur = rng.normal(size=2), rng.normal(size=(N + 1, 2)), rng.normal(size=(N, 1))
    H, g = _condensed(A, B, Q, R, _terminal(A, B, Q, R + rho * np.eye(1)), x0, Xr, Ur)
    exact = -np.linalg.solve(H, g)
    U, *_, ok = admm_solve(tiny_cache(A, B, Q, R, rho), x0, Xr, Ur, max_iter=20000, tol=1e-11)
    assert ok and np.allclose(U.ravel(), exact, atol=1e-7 * (1 + np.abs(exact).max()))


def _slsqp(H, g, bounds=None, cons=()):
    res = minimize(lambda u: 0.5 * u @ H @ u + g @ u, np.zeros(len(g)), jac=lambda u: H @ u + g,
                   bounds=bounds, constraints=cons, method="SLSQP",
                   options={"ftol": 1e-12, "maxiter": 1000})
    # On the disc's curved constraints SLSQP's line search can end at the optimum with
    # status 8 (it cannot improve by ftol); the KKT check below judges the point itself.
    assert res.success or res.status == 8, res.message
    return res.x


@pytest.mark.parametrize("seed", range(6))
def test_active_box_is_the_qp_solved_by_slsqp(seed):
    """A box that binds on the first inputs (a 2 m error at a 0.5 m/s² bound): the ADMM's
    slack sequence equals SLSQP's solution of the condensed QP with the same bounds."""
    rng = np.random.default_rng(seed)
    A, B = double_integrator(0.1, 1)
    Q, R, rho, N = np.diag([4.0, 1.0]), np.array([[0.5]]), 1.0, 10
    x0 = np.array([2.0, 0.0]) + 0.2 * rng.normal(size=2)
    H, g = _condensed(A, B, Q, R, _terminal(A, B, Q, R + rho * np.eye(1)), x0,
                      np.zeros((N + 1, 2)), np.zeros((N, 1)))
    ref = _slsqp(H, g, bounds=[(-0.5, 0.5)] * N)
    assert np.isclose(np.abs(ref).max(), 0.5)       # the bound is active
    U, Z, X, it, ok = admm_solve(tiny_cache(A, B, Q, R, rho), x0, np.zeros((N + 1, 2)),
                                 np.zeros((N, 1)), umin=[-0.5], umax=[0.5], max_iter=50000,
                                 tol=1e-10)
    assert ok and np.allclose(Z.ravel(), ref, atol=1e-5)
    assert np.abs(Z).max() <= 0.5


@pytest.mark.parametrize("seed", range(4))
def test_active_disc_is_the_qp_solved_by_slsqp(seed):
    """The law's constraint ‖a_k‖ ≤ a_max on the two axes at once, binding: the same QP
    by SLSQP with the quadratic inequality constraints."""
    rng = np.random.default_rng(seed)
    A, B = double_integrator(0.1, 2)
    Q, R, rho, N, amax = np.diag([4.0, 4.0, 1.0, 1.0]), 0.5 * np.eye(2), 1.0, 8, 0.6
    x0 = np.r_[rng.normal(size=2) * 2.0 + [2.0, -1.0], rng.normal(size=2) * 0.3]
    H, g = _condensed(A, B, Q, R, _terminal(A, B, Q, R + rho * np.eye(2)), x0,
                      np.zeros((N + 1, 4)), np.zeros((N, 2)))
    cons = [{"type": "ineq", "fun": (lambda u, k=k: amax ** 2 - u[2 * k] ** 2 - u[2 * k + 1] ** 2),
             "jac": (lambda u, k=k: np.eye(2 * N)[2 * k] * -2 * u[2 * k]
                     - np.eye(2 * N)[2 * k + 1] * 2 * u[2 * k + 1])} for k in range(N)]
    ref = _slsqp(H, g, cons=cons).reshape(N, 2)
    assert np.isclose(np.linalg.norm(ref, axis=1).max(), amax, rtol=1e-6)
    # KKT of the SLSQP point: the gradient of the cost is −λ_k ∇‖u_k‖² with λ_k ≥ 0.
    grad = (H @ ref.ravel() + g).reshape(N, 2)
    for k in range(N):
        if np.linalg.norm(ref[k]) > amax * (1 - 1e-6):
            lam = -grad[k] @ ref[k] / (2 * amax ** 2)
            assert lam >= -1e-6 and np.allclose(grad[k], -2 * lam * ref[k], atol=1e-5)
        else:
            assert np.allclose(grad[k], 0.0, atol=1e-5)
    U, Z, X, it, ok = admm_solve(tiny_cache(A, B, Q, R, rho), x0, np.zeros((N + 1, 4)),
                                 np.zeros((N, 2)), unorm=amax, max_iter=50000, tol=1e-10)
    assert ok and np.allclose(Z, ref, atol=1e-5)


def _caches(h, qp, qv, r, rho):
    """The full 2-axis cache (4 states, 2 inputs) and one axis's (2 states, 1 input)."""
    A2, B2 = double_integrator(h, 2)
    A1, B1 = double_integrator(h, 1)
    return (tiny_cache(A2, B2, np.diag([qp, qp, qv, qv]), r * np.eye(2), rho),
            tiny_cache(A1, B1, np.diag([qp, qv]), [[r]], rho))


@settings(max_examples=25, deadline=None)
@given(problems, st.sampled_from(["disc", "box"]))
def test_the_per_axis_kernel_is_the_generic_admm_on_both_axes(prob, bound):
    """Random references and states, a bound that binds, and a run of warm-started solves
    (each from the last one's slack and dual, as in flight): the per-axis kernel takes the
    generic kernel's iterations and returns its U, Z, X up to rounding (its cache is one
    axis's Riccati solution, not the 4×4 one's blocks)."""
    h, N, qp, qv, r, rho, seed = prob
    rng = np.random.default_rng(seed)
    full, axis = _caches(h, qp, qv, r, rho)
    x0 = np.r_[rng.normal(size=2) * 3.0, rng.normal(size=2)]
    Xr, Ur = rng.normal(size=(N + 1, 4)), rng.normal(size=(N, 2))
    free = admm_solve(full, x0, Xr, Ur, max_iter=20000, tol=1e-11)[1]
    a_max = 0.5 * np.linalg.norm(free, axis=1).max()  # binds on the largest input
    kw = ({"unorm": a_max} if bound == "disc" else
          {"umin": [-a_max, -0.7 * a_max], "umax": [0.6 * a_max, a_max]})
    Z1, Y1 = np.zeros((N, 2)), np.zeros((N, 2))
    Z2, Y2 = Z1.copy(), Y1.copy()
    for solve in range(4):
        U1, _, X1, it1, ok1 = admm_solve(full, x0, Xr, Ur, max_iter=5000, tol=1e-9, Z=Z1, Y=Y1,
                                         **kw)
        U2, _, X2, it2, ok2 = admm_solve_axes(axis, x0, Xr, Ur, max_iter=5000, tol=1e-9,
                                              Z=Z2, Y=Y2, **kw)
        assert ok1 and (it2, ok2) == (it1, ok1)
        scale = 1.0 + np.abs(U1).max() + np.abs(X1).max()
        for a, b in ((U1, U2), (Z1, Z2), (Y1, Y2), (X1, X2)):
            assert np.abs(a - b).max() <= 1e-9 * scale
        if solve == 0 and bound == "disc":
            assert np.isclose(np.linalg.norm(Z1, axis=1).max(), a_max, rtol=1e-6)
        # the next control step: the state moved, the references shifted a little
        x0 = x0 + 0.05 * rng.normal(size=4)
        Xr, Ur = Xr + 0.02 * rng.normal(size=Xr.shape), Ur + 0.02 * rng.normal(size=Ur.shape)


def test_the_cache_is_block_diagonal_per_axis():
    """The decoupling the per-axis kernel relies on: the 4×4 cache's x and y blocks are one
    axis's cache and the cross terms vanish."""
    full, axis = _caches(0.05, 5.0625, 4.5, 1.0, 3.0)
    for name in ("Q", "Kinf", "Pinf", "C1", "C2"):
        M, m = getattr(full, name), getattr(axis, name)
        rows = [0, 2] if M.shape[0] == 4 else [0]
        cols = [0, 2] if M.shape[1] == 4 else [0]
        for i in range(2):
            blk = np.ix_([j + i for j in rows], [j + i for j in cols])
            assert np.allclose(M[blk], m, rtol=1e-12, atol=1e-14), name
            other = np.ix_([j + i for j in rows], [j + 1 - i for j in cols])
            assert np.abs(M[other]).max() <= 1e-14, name
    with pytest.raises(ValueError, match="expected one axis's cache"):
        admm_solve_axes(full, np.zeros(4), np.zeros((4, 4)), np.zeros((3, 2)))


def _step(size, duration=4.0):
    d = load_scenario("hover").to_dict()
    d["include"] = []
    d["simulation"].update(duration=duration, dt=1e-3)
    d["initial"] = {"state": [-size, 0.0, 1.0] + [0.0] * 9}    # the reference holds (0, 0, 1)
    return scenario_from_dict(d)


def test_large_step_rides_the_acceleration_bound_and_converges():
    """A 6 m step with a_max = 2 m/s²: the commanded acceleration stays within its disc,
    reaches it, every solve converges within the cap, and the vehicle arrives."""
    p = preset("labbadi")
    ctrl = make_controller("mpc-pos+indi", p, 1e-3, position_gains={"a_max": 2.0})
    res = simulate(_step(6.0, 8.0), ctrl, log_signals=True)
    a = np.linalg.norm(res.signals["pos.a_d"][0], axis=1)
    assert a.max() <= 2.0 * (1 + 1e-9) and a.max() > 1.99
    assert res.signals["pos.mpc_converged"].all()
    assert abs(res.x[0, -1, 0]) < 0.05


@pytest.mark.parametrize("gains, field", [({"steps": 0}, "steps"), ({"horizon": -1.0}, "horizon"),
                                          ({"horizon": 0.01, "steps": 20}, "horizon"),
                                          ({"max_iter": 0}, "max_iter"), ({"rho": 0.0}, "rho"),
                                          ({"a_max": 0.0}, "a_max"), ({"steps": 2.5}, "steps")])
def test_senseless_horizon_or_solver_settings_are_named(gains, field):
    with pytest.raises(ValueError, match=field):
        make_controller("mpc-pos+indi", preset("labbadi"), 1e-3, position_gains=gains)


def test_a_vehicle_that_cannot_hold_its_weight_is_infeasible_at_start():
    weak = preset("labbadi")
    weak = weak.replace(omega_max=0.9 * float(np.sqrt(weak.m * weak.g / (4 * weak.Kp))))
    with pytest.raises(ValueError, match="omega_max"):
        make_controller("mpc-pos+indi", weak, 1e-3)


def test_an_empty_box_is_named():
    A, B = double_integrator(0.1, 1)
    c = tiny_cache(A, B, np.eye(2), np.eye(1), 1.0)
    with pytest.raises(ValueError, match="umin"):
        admm_solve(c, [0.0, 0.0], np.zeros((4, 2)), np.zeros((3, 1)), umin=[1.0], umax=[-1.0])


def test_constant_force_is_estimated_and_leaves_no_offset():
    """A constant acceleration d on x and y: the observer's equilibrium is d̂ = d (v = v̂
    constant needs a + d̂ = a + d), and with it the planned a' = 0 holds the reference: no
    offset, where the nominal MPC (ω_o = 0) keeps one."""
    d = load_scenario("hover").to_dict()
    d["include"] = []
    d["simulation"].update(duration=8.0, dt=1e-3)
    d["disturbance"] = {"x": "0.8", "y": "-0.5"}
    d["initial"] = {"state": [0.0, 0.0, 1.0] + [0.0] * 9}
    sc = scenario_from_dict(d)
    p = preset("labbadi")
    res = simulate(sc, make_controller("mpc-pos+indi", p, 1e-3), log_signals=True)
    assert np.allclose(res.signals["pos.d_hat"][0, -1], [0.8, -0.5], atol=1e-3)
    assert np.abs(res.x[0, -1, :2] - res.ref.r[-1, :2]).max() < 1e-3
    off = simulate(sc, make_controller("mpc-pos+indi", p, 1e-3, position_gains={"omega_d": 0.0}),
                   log_signals=False)
    assert np.abs(off.x[0, -1, :2] - off.ref.r[-1, :2]).max() > 0.05


@pytest.mark.parametrize("compiled", ["1", "0"])
def test_unconverged_solves_are_counted_in_the_runs_metadata(compiled, monkeypatch):
    """A solve that stops at ``max_iter`` is flown, not hidden: each member's count in the
    run's metadata equals the steps its ``mpc_converged`` signal marks False, on both loops."""
    from quadsmc.simulation.compiled import ENV_COMPILED

    monkeypatch.setenv(ENV_COMPILED, compiled)
    d = load_scenario("step-1m").to_dict()
    d["include"] = []
    d["simulation"].update(duration=1.0)
    sc = scenario_from_dict(d)
    ctrl = make_controller("mpc-pos+indi", sc.nominal_params(), sc.simulation.control_dt,
                           position_gains={"max_iter": 2})
    res = simulate(sc, ctrl, batch=2, log_signals=True)
    count = res.meta["controller"]["position"]["unconverged_solves"]
    marked = (~res.signals["pos.mpc_converged"]).sum(axis=1).tolist()
    assert count == marked and min(count) > 0, (count, marked)
