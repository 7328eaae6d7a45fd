"""Linear MPC of the horizontal position (``mpc-pos``), solved by TinyMPC's ADMM in a kernel.

Model. Channels ``[x, y]`` of SPEC §3's subsystem (8), p̈ = (u1/m0) u_xy + f2,0, taken as a
double integrator on the vehicle's acceleration a = p̈ (the law then inverts the nominal
model less the disturbance estimate d̂ below, u_xy = (m0/u1)(a_0 − d̂ − f2,0), as pid-pos does
without d̂). Over the MPC step h = horizon/N, exactly (ZOH)::

    ξ = [p − r(t), v],   ξ_{k+1} = A ξ_k + B a_k,   A = [[I, hI], [0, I]],  B = [[h²/2 I], [hI]]

Problem, solved at every control step from the measured ξ_0::

    min  Σ_{k<N} (ξ_k − ξ̄_k)ᵀQ(ξ_k − ξ̄_k) + (a_k − ā_k)ᵀR(a_k − ā_k) + (ξ_N − ξ̄_N)ᵀP∞(ξ_N − ξ̄_N)
    s.t. ‖a_k − d̂‖ ≤ a_max                 (the tilt cone at hover thrust, see below)

Q = diag(q_pos, q_pos, q_vel, q_vel), R = r_acc I; P∞ the terminal weight of TinyMPC's cache
(below). The applied a_0 is the first input of the slack (feasible) sequence.

Preview (SPEC §15.4). Before a run the loop hands the half the scenario's reference
``[x, y]`` (:meth:`MPCPosition.set_reference`, forwarded by the cascade), and the preview
at step time t is that reference at t + τ, τ = k h, k = 0 … N
(:func:`quadsmc.controllers.preview.sample_window`, in the kernel: grid samples, exact when
h is a whole number of control steps, else linear between them; the scenario's reference
sampled one horizon past the run's end, a track that ends held at its last sample): ξ̄_k = [r(t+τ) − r(t), ṙ(t+τ)], ā_k = r̈(t+τ). The track is in the gains
record (``ref_r``, ``ref_dr``, ``ref_ddr``: one row shared or one per member). Without it (a
half built by hand and stepped alone) the half has r, ṙ, r̈ now only and extrapolates them
at constant acceleration, ξ̄_k = [ṙ τ + r̈ τ²/2, ṙ + r̈ τ], ā_k = r̈: itself a trajectory of
the model, so the unconstrained MPC is then the finite-horizon LQR on the tracking error
(what the MPC adds is the constraint over the horizon), and a reference whose acceleration
changes within the horizon is previewed wrong by about the jerk times τ²/2.

Disturbance (offset-free MPC, as in Pannocchia & Rawlings 2003; Maeder, Borrelli & Morari
2009). The double integrator has no integral action, so a constant force would leave an offset.
An observer of a constant acceleration disturbance d on each axis, from the measured velocity
and the last command a (forward Euler over the control step T)::

    v̂ ← v̂ + T (a + d̂ + 2ω_o (v − v̂)),   d̂ ← d̂ + T ω_o² (v − v̂)      (error poles at −ω_o)

and the MPC plans the vehicle's acceleration a' = a + d̂ (the model above, ā_k = r̈), with the
command a = a' − d̂ constrained: the disc ‖a' − d̂‖ ≤ a_max is centred at d̂. The estimate also
books what the attitude loop's lag withholds from the command; ω_o below the attitude loop
keeps that a transient.

Constraint. a_max = min(g tan(tilt_max), √((T_max/m0)² − g²)): the horizontal acceleration
the tilt limit allows while the thrust holds the weight, and what the rotors' full thrust
allows (T_max = 4 K_p ω_max²; the vehicle's K_p, ω_max; only the tilt term without rotor data).
A disc, not a box: the tilt limit bounds ‖u_xy‖, not each axis. The cascade's tilt limit
still clips ‖u_xy‖ ≤ sin(tilt_max) after the law; the half cannot see the cascade's setting,
hence its own ``tilt_max`` gain (45°, the cascade's and the scenarios' default).

Solver: TinyMPC (Nguyen et al., "TinyMPC: Model-predictive control on resource-constrained
microcontrollers", ICRA 2024), the ADMM of its ``admm.cpp`` with input constraints only.
Cache, once: K∞, P∞ of the stationary Riccati equation with R + ρI (SciPy's
``solve_discrete_are``), C1 = (R + ρI + BᵀP∞B)⁻¹, C2 = (A − BK∞)ᵀ. A, B, Q and R, hence the
cache, are block-diagonal over x and y with equal blocks: the kernel keeps one axis's cache
(2 states, 1 input) and runs the passes below axis by axis, the slack's projection onto the
disc alone joint over the axes. Per iteration::

    r_k = −R ā_k + ρ (y_k − z_k),  p_N = −P∞ ξ̄_N
    d_k = C1 (Bᵀ p_{k+1} + r_k),    p_k = −Q ξ̄_k + C2 p_{k+1} − K∞ᵀ r_k        (backward)
    a_k = −K∞ ξ_k − d_k,            ξ_{k+1} = A ξ_k + B a_k                       (forward)
    z_k ← Π(a_k + y_k),             y_k ← y_k + a_k − z_k                          (slack, dual)

stopped when max|a − z| and ρ max|z − z_prev| are both below ``tol``, or after ``max_iter``
iterations. Warm start: z and y of the previous control step (the problem one control step
later is nearly the same; they are not shifted, since h spans many control steps). A solve
that stops at ``max_iter`` is not a failure that holds the last command: z_0 is still a
feasible command, the signal ``mpc_converged`` records it (``mpc_iters`` the iterations),
and each member's count of such solves is ``unconverged_solves`` in the controller's record
of the run's metadata.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
import scipy.linalg
from numba import njit

from quadsmc.controllers.base import ControllerState, Gains, PositionController
from quadsmc.controllers.compiled import CompiledLaw, signal_blocks
from quadsmc.controllers.pid import _nominal_drift
from quadsmc.controllers.preview import PreviewTrack, Previewing, sample_window
from quadsmc.model.autogains import _mpc_position
from quadsmc.controllers.facts import register

__all__ = ["MPCPosition", "MPCPositionGains", "TinyCache", "tiny_cache", "admm_solve",
           "admm_solve_axes", "double_integrator", "acceleration_bound"]


class TinyCache(NamedTuple):
    """TinyMPC's precomputed Riccati cache for ``(A, B, Q, R, ρ)`` (module docstring)."""

    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    rho: float
    Kinf: np.ndarray
    Pinf: np.ndarray
    C1: np.ndarray
    C2: np.ndarray


def double_integrator(h: float, axes: int = 2):
    """``(A, B)`` of the exact ZOH step h of ``axes`` double integrators, ξ = [p, v].

    Examples
    --------
    >>> A, B = double_integrator(0.5, 1)
    >>> A.tolist(), B.ravel().tolist()
    ([[1.0, 0.5], [0.0, 1.0]], [0.125, 0.5])
    """
    eye = np.eye(axes)
    A = np.block([[eye, h * eye], [np.zeros((axes, axes)), eye]])
    B = np.vstack([0.5 * h * h * eye, h * eye])
    return A, B


def tiny_cache(A, B, Q, R, rho: float) -> TinyCache:
    """The cache of the module docstring: K∞, P∞ of the stationary Riccati equation with
    R + ρI, C1 = (R + ρI + BᵀP∞B)⁻¹, C2 = (A − BK∞)ᵀ; all C-contiguous floats."""
    f = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
    A, B, Q, R = f(A), f(B), f(Q), f(R)
    R1 = R + rho * np.eye(R.shape[0])
    P = scipy.linalg.solve_discrete_are(A, B, Q, R1)
    C1 = np.linalg.inv(R1 + B.T @ P @ B)
    K = C1 @ B.T @ P @ A
    return TinyCache(A, B, Q, R, float(rho), f(K), f(P), f(C1), f((A - B @ K).T))


@njit(cache=True, nogil=True)
def _project(w, out, umin, umax, unorm, center):
    """Π of the slack: the box [umin, umax] (per input), then the ball ‖· − center‖ ≤
    ``unorm``; exact when only one of them is finite (the wrappers allow no other case)."""
    n2 = 0.0
    for i in range(w.shape[0]):
        out[i] = min(max(w[i], umin[i]), umax[i]) - center[i]
        n2 += out[i] * out[i]
    s = unorm / np.sqrt(n2) if n2 > unorm * unorm else 1.0
    for i in range(w.shape[0]):
        out[i] = center[i] + s * out[i]


@njit(cache=True, nogil=True)
def _admm(x0, Xr, Ur, A, B, Q, R, Kinf, Pinf, C1, C2, rho, umin, umax, unorm, center, max_iter,
          tol, X, U, Z, Y, d, p, rk, tmp, zn):
    """TinyMPC's ADMM (module docstring) for one problem, warm-started from ``Z``, ``Y``.

    Shapes: ``x0`` (nx,); ``Xr`` (N+1, nx) and ``Ur`` (N, nu) the references; ``X`` (N+1, nx),
    ``U, Z, Y, d`` (N, nu), ``p`` (N+1, nx) workspace, ``Z``, ``Y`` updated in place;
    ``rk, tmp, zn`` (nu,) scratch; ``center`` (nu,) the ball's centre. Returns
    ``(iterations, converged)``.
    """
    N, nu = U.shape
    nx = x0.shape[0]
    for it in range(max_iter):
        for i in range(nx):
            s = 0.0
            for j in range(nx):
                s -= Pinf[i, j] * Xr[N, j]
            p[N, i] = s
        for k in range(N - 1, -1, -1):
            for i in range(nu):
                s = rho * (Y[k, i] - Z[k, i])
                for j in range(nu):
                    s -= R[i, j] * Ur[k, j]
                rk[i] = s
            for i in range(nu):
                s = rk[i]
                for j in range(nx):
                    s += B[j, i] * p[k + 1, j]
                tmp[i] = s
            for i in range(nu):
                s = 0.0
                for j in range(nu):
                    s += C1[i, j] * tmp[j]
                d[k, i] = s
            for i in range(nx):
                s = 0.0
                for j in range(nx):
                    s += C2[i, j] * p[k + 1, j] - Q[i, j] * Xr[k, j]
                for j in range(nu):
                    s -= Kinf[j, i] * rk[j]
                p[k, i] = s
        for i in range(nx):
            X[0, i] = x0[i]
        for k in range(N):
            for i in range(nu):
                s = -d[k, i]
                for j in range(nx):
                    s -= Kinf[i, j] * X[k, j]
                U[k, i] = s
            for i in range(nx):
                s = 0.0
                for j in range(nx):
                    s += A[i, j] * X[k, j]
                for j in range(nu):
                    s += B[i, j] * U[k, j]
                X[k + 1, i] = s
        pri = 0.0
        dua = 0.0
        for k in range(N):
            for i in range(nu):
                tmp[i] = U[k, i] + Y[k, i]
            _project(tmp, zn, umin, umax, unorm, center)
            for i in range(nu):
                pri = max(pri, abs(U[k, i] - zn[i]))
                dua = max(dua, rho * abs(zn[i] - Z[k, i]))
                Y[k, i] += U[k, i] - zn[i]
                Z[k, i] = zn[i]
        if pri < tol and dua < tol:
            return it + 1, True
    return max_iter, False


@njit(cache=True, nogil=True)
def _admm_axes(x0, Xr, Ur, A, B, Q, R, Kinf, Pinf, C1, C2, rho, umin, umax, unorm, center,
               max_iter, tol, X, U, Z, Y, d):
    """:func:`_admm` for two identical decoupled axes (x, y), axis by axis.

    The problem of :func:`_admm` with ξ = [p_x, p_y, v_x, v_y] (axis i: states i and 2 + i,
    input i) and A, B, Q, R, hence K∞, P∞, C1, C2, block-diagonal with equal blocks per
    axis: the arguments ``A … C2`` are one axis's (:func:`tiny_cache` on
    ``double_integrator(h, 1)``: 2 states, 1 input). The Riccati passes of the module
    docstring then run on scalars, the two axes side by side (independent chains), and only
    the slack's projection Π (box, then the disc about ``center``, as :func:`_project`) is
    joint. Shapes and workspace as :func:`_admm` (nx = 4, nu = 2; no ``p`` nor scratch);
    returns ``(iterations, converged)``: those of :func:`_admm` on the full problem, up to
    rounding.
    """
    N = U.shape[0]
    a00, a01, a10, a11 = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
    b0, b1 = B[0, 0], B[1, 0]
    q00, q01, q10, q11 = Q[0, 0], Q[0, 1], Q[1, 0], Q[1, 1]
    r, c1, k0, k1 = R[0, 0], C1[0, 0], Kinf[0, 0], Kinf[0, 1]
    p00, p01, p10, p11 = Pinf[0, 0], Pinf[0, 1], Pinf[1, 0], Pinf[1, 1]
    c00, c01, c10, c11 = C2[0, 0], C2[0, 1], C2[1, 0], C2[1, 1]
    lox, loy, hix, hiy, cx, cy = umin[0], umin[1], umax[0], umax[1], center[0], center[1]
    for it in range(max_iter):
        # backward: p_N = −P∞ ξ̄_N, then d_k, p_k (x: p, v of axis 0; y: of axis 1)
        ppx = -p00 * Xr[N, 0] - p01 * Xr[N, 2]
        pvx = -p10 * Xr[N, 0] - p11 * Xr[N, 2]
        ppy = -p00 * Xr[N, 1] - p01 * Xr[N, 3]
        pvy = -p10 * Xr[N, 1] - p11 * Xr[N, 3]
        for k in range(N - 1, -1, -1):
            rx = rho * (Y[k, 0] - Z[k, 0]) - r * Ur[k, 0]
            ry = rho * (Y[k, 1] - Z[k, 1]) - r * Ur[k, 1]
            d[k, 0] = c1 * (rx + b0 * ppx + b1 * pvx)
            d[k, 1] = c1 * (ry + b0 * ppy + b1 * pvy)
            ppx, pvx = (c00 * ppx + c01 * pvx - q00 * Xr[k, 0] - q01 * Xr[k, 2] - k0 * rx,
                        c10 * ppx + c11 * pvx - q10 * Xr[k, 0] - q11 * Xr[k, 2] - k1 * rx)
            ppy, pvy = (c00 * ppy + c01 * pvy - q00 * Xr[k, 1] - q01 * Xr[k, 3] - k0 * ry,
                        c10 * ppy + c11 * pvy - q10 * Xr[k, 1] - q11 * Xr[k, 3] - k1 * ry)
        # forward: a_k, ξ_{k+1}; and with a_k the slack z_k = Π(a_k + y_k) and the dual
        xp, yp, xv, yv = x0[0], x0[1], x0[2], x0[3]
        X[0, 0], X[0, 1], X[0, 2], X[0, 3] = xp, yp, xv, yv
        pri = 0.0
        dua = 0.0
        for k in range(N):
            ux = -d[k, 0] - k0 * xp - k1 * xv
            uy = -d[k, 1] - k0 * yp - k1 * yv
            U[k, 0], U[k, 1] = ux, uy
            xp, xv = a00 * xp + a01 * xv + b0 * ux, a10 * xp + a11 * xv + b1 * ux
            yp, yv = a00 * yp + a01 * yv + b0 * uy, a10 * yp + a11 * yv + b1 * uy
            X[k + 1, 0], X[k + 1, 1], X[k + 1, 2], X[k + 1, 3] = xp, yp, xv, yv
            zx = min(max(ux + Y[k, 0], lox), hix) - cx
            zy = min(max(uy + Y[k, 1], loy), hiy) - cy
            n2 = zx * zx + zy * zy
            sc = unorm / np.sqrt(n2) if n2 > unorm * unorm else 1.0
            zx = cx + sc * zx
            zy = cy + sc * zy
            pri = max(pri, abs(ux - zx), abs(uy - zy))
            dua = max(dua, rho * abs(zx - Z[k, 0]), rho * abs(zy - Z[k, 1]))
            Y[k, 0] += ux - zx
            Y[k, 1] += uy - zy
            Z[k, 0], Z[k, 1] = zx, zy
        if pri < tol and dua < tol:
            return it + 1, True
    return max_iter, False


def _check_bounds(umin, umax, unorm):
    if np.isfinite(unorm) and (np.isfinite(umin).any() or np.isfinite(umax).any()):
        raise ValueError("bounds: a box and a norm bound at once; expected one of them "
                         "(the slack's projection is exact for one)")
    if not unorm > 0:
        raise ValueError(f"bound unorm = {unorm!r}: expected a number > 0 (or inf)")
    bad = ~(umin <= umax)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"bounds: umin[{i}] = {umin[i]!r} > umax[{i}] = {umax[i]!r}; expected "
                         "umin <= umax (an empty box: no input is feasible)")


def admm_solve(cache: TinyCache, x0, Xr, Ur, *, umin=None, umax=None, unorm=np.inf,
               max_iter: int = 1000, tol: float = 1e-9, Z=None, Y=None):
    """Solve one MPC problem of the module docstring with the kernel :func:`_admm`.

    Parameters
    ----------
    cache : TinyCache
        From :func:`tiny_cache`.
    x0 : array_like, shape (nx,)
    Xr, Ur : array_like, shapes (N+1, nx), (N, nu)
        State and input references.
    umin, umax : array_like, shape (nu,), optional
        A box on every input (default unbounded).
    unorm : float
        A bound on ``‖a_k‖`` (default none); not together with a box.
    max_iter, tol
        Iteration cap and residual tolerance.
    Z, Y : ndarray, optional
        Warm start (slack and scaled dual, (N, nu)), updated in place when given.

    Returns
    -------
    U, Z : ndarray, shape (N, nu)
        The primal and the slack (feasible) inputs.
    X : ndarray, shape (N+1, nx)
    iterations : int
    converged : bool

    Examples
    --------
    >>> A, B = double_integrator(0.1, 1)
    >>> c = tiny_cache(A, B, np.eye(2), np.eye(1), 1.0)
    >>> U, Z, X, it, ok = admm_solve(c, [1.0, 0.0], np.zeros((11, 2)), np.zeros((10, 1)),
    ...                              umin=[-0.5], umax=[0.5])
    >>> ok, float(Z[0, 0])
    (True, -0.5)
    """
    f = np.ascontiguousarray
    x0, Xr, Ur = f(x0, dtype=float), f(Xr, dtype=float), f(Ur, dtype=float)
    N, nu = Ur.shape
    nx = x0.shape[0]
    umin = f(np.full(nu, -np.inf) if umin is None else umin, dtype=float)
    umax = f(np.full(nu, np.inf) if umax is None else umax, dtype=float)
    _check_bounds(umin, umax, float(unorm))
    Z = np.zeros((N, nu)) if Z is None else Z
    Y = np.zeros((N, nu)) if Y is None else Y
    X, U, d = np.empty((N + 1, nx)), np.empty((N, nu)), np.empty((N, nu))
    p = np.empty((N + 1, nx))
    c = cache
    it, ok = _admm(x0, Xr, Ur, c.A, c.B, c.Q, c.R, c.Kinf, c.Pinf, c.C1, c.C2, c.rho, umin,
                   umax, float(unorm), np.zeros(nu), int(max_iter), float(tol), X, U, Z, Y, d,
                   p, np.empty(nu), np.empty(nu), np.empty(nu))
    return U, Z.copy(), X, int(it), bool(ok)


def admm_solve_axes(cache: TinyCache, x0, Xr, Ur, *, umin=None, umax=None, unorm=np.inf,
                    max_iter: int = 1000, tol: float = 1e-9, Z=None, Y=None):
    """:func:`admm_solve` for two identical decoupled axes by the kernel :func:`_admm_axes`.

    ``cache`` is one axis's (2 states, 1 input; :func:`tiny_cache` on
    ``double_integrator(h, 1)``); ``x0`` (4,) is ξ = [p_x, p_y, v_x, v_y], ``Xr`` (N+1, 4),
    ``Ur`` (N, 2); bounds, settings and returns as :func:`admm_solve`.

    Examples
    --------
    >>> A, B = double_integrator(0.1, 1)
    >>> c = tiny_cache(A, B, np.diag([4.0, 1.0]), np.eye(1), 1.0)
    >>> U, Z, X, it, ok = admm_solve_axes(c, [3.0, -1.0, 0.0, 0.0], np.zeros((11, 4)),
    ...                                   np.zeros((10, 2)), unorm=0.5)
    >>> ok, round(float(np.hypot(*Z[0])), 12)
    (True, 0.5)
    """
    f = np.ascontiguousarray
    x0, Xr, Ur = f(x0, dtype=float), f(Xr, dtype=float), f(Ur, dtype=float)
    N = Ur.shape[0]
    if cache.A.shape != (2, 2) or cache.B.shape != (2, 1) or x0.shape != (4,) \
            or Xr.shape != (N + 1, 4) or Ur.shape != (N, 2):
        raise ValueError(f"admm_solve_axes: a cache of A {cache.A.shape}, B {cache.B.shape}, "
                         f"x0 {x0.shape}, Xr {Xr.shape}, Ur {Ur.shape}; expected one axis's "
                         f"cache (2, 2), (2, 1) and two axes: (4,), ({N + 1}, 4), ({N}, 2)")
    umin = f(np.full(2, -np.inf) if umin is None else umin, dtype=float)
    umax = f(np.full(2, np.inf) if umax is None else umax, dtype=float)
    _check_bounds(umin, umax, float(unorm))
    Z = np.zeros((N, 2)) if Z is None else Z
    Y = np.zeros((N, 2)) if Y is None else Y
    X, U, d = np.empty((N + 1, 4)), np.empty((N, 2)), np.empty((N, 2))
    c = cache
    it, ok = _admm_axes(x0, Xr, Ur, c.A, c.B, c.Q, c.R, c.Kinf, c.Pinf, c.C1, c.C2, c.rho,
                        umin, umax, float(unorm), np.zeros(2), int(max_iter), float(tol), X,
                        U, Z, Y, d)
    return U, Z.copy(), X, int(it), bool(ok)


def acceleration_bound(p, tilt_max: float) -> float:
    """a_max of the module docstring for the nominal vehicle ``p``, m/s².

    Raises
    ------
    ValueError
        The rotors cannot hold the vehicle's weight (no acceleration is feasible at start).

    Examples
    --------
    >>> from quadsmc.model.vehicles import preset
    >>> round(acceleration_bound(preset("labbadi"), np.deg2rad(45.0)), 3)   # tilt-limited
    9.81
    """
    first = lambda name: float(np.asarray(getattr(p, name), float).ravel()[0])  # noqa: E731
    g = first("g")
    a = g * np.tan(tilt_max)
    if p.has_rotors and np.isfinite(first("omega_max")):
        t_max = 4 * first("Kp") * first("omega_max") ** 2 / first("m")
        if t_max <= g:
            raise ValueError(f"mpc-pos: vehicle {p.name!r} has thrust-to-weight {t_max / g:.2f} "
                             "(vehicle.omega_max); expected > 1: no horizontal acceleration "
                             "is feasible while holding the weight")
        a = min(a, np.sqrt(t_max ** 2 - g ** 2))
    return float(a)


class MPCRecord(NamedTuple):
    """:class:`MPCPosition`'s gains record: one axis's cache (:func:`_admm_axes`), the bounds
    and the solver settings.

    ``Q, Kinf, Pinf, C1, C2`` depend on the weights and carry a leading axis of members
    (one row shared, or one per member); ``A, B, R`` and ρ do not."""

    P: np.ndarray
    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    Kinf: np.ndarray
    Pinf: np.ndarray
    C1: np.ndarray
    C2: np.ndarray
    rho: float
    umin: np.ndarray
    umax: np.ndarray
    unorm: float
    max_iter: int
    tol: float
    h: float
    l1: float
    l2: float
    dt: float
    offsets: np.ndarray
    ref_t0: float
    ref_step: float
    ref_r: np.ndarray
    ref_dr: np.ndarray
    ref_ddr: np.ndarray

    #: The weights' cache and the run's reference, shared (1 row) or one row per member
    #: (candidates of a tuning differ in q_pos, q_vel); 0 grid times: no reference.
    per_member = ("Q", "Kinf", "Pinf", "C1", "C2", "ref_r", "ref_dr", "ref_ddr")


class MPCState(NamedTuple):
    """:class:`MPCPosition`'s state record: the warm start (Z, Y), the references and the
    solver's workspace per member, the nominal drift, the logged error, iterations and
    convergence."""

    Z: np.ndarray
    Y: np.ndarray
    Xr: np.ndarray
    Ur: np.ndarray
    X: np.ndarray
    U: np.ndarray
    d: np.ndarray
    drift: np.ndarray
    e: np.ndarray
    iters: np.ndarray
    converged: np.ndarray
    unconverged: np.ndarray
    vhat: np.ndarray
    dhat: np.ndarray
    a_prev: np.ndarray
    started: np.ndarray
    window: np.ndarray


@njit(cache=True, nogil=True)
def _observer(v, s, l1, l2, dt, b):
    """The disturbance observer of the module docstring, one member, in place: started at
    v̂ = v, d̂ = 0; then the error v − v̂ drives v̂ (with the last command a_prev and d̂) and d̂."""
    for i in range(2):
        if s.started[b]:
            err = v[i] - s.vhat[b, i]
            s.vhat[b, i] += dt * (s.a_prev[b, i] + s.dhat[b, i] + l1 * err)
            s.dhat[b, i] += dt * l2 * err
        else:
            s.vhat[b, i] = v[i]
            s.dhat[b, i] = 0.0
    s.started[b] = True


@njit(cache=True, nogil=True)
def _mpc_step(t, x, r, dr, ddr, u1, g, s, u_xy, fsig, bsig, fc, bc):
    """One step of :class:`MPCPosition` for every member (module docstring): the observer,
    the preview (the run's reference in ``g.ref_*``, else constant reference acceleration),
    the ADMM from the warm start on the disc
    centred at d̂, a = z_0 − d̂ and u_xy = (m0/u1)(a − f2,0); signals ``e``, ``a_d`` (the
    command a), ``d_hat`` (2 each), ``mpc_iters``, then ``mpc_converged``."""
    _nominal_drift(x, g.P, s.drift)
    m = g.P[0, 0]
    N = s.Ur.shape[1]
    x0 = np.empty(4)
    v = np.empty(2)
    for b in range(x.shape[0]):
        rb = b if r.shape[0] > 1 else 0
        drb = b if dr.shape[0] > 1 else 0
        ddrb = b if ddr.shape[0] > 1 else 0
        for i in range(2):
            x0[i] = x[b, i] - r[rb, i]
            x0[2 + i] = x[b, 6 + i]
            v[i] = x[b, 6 + i]
            s.e[b, i] = x0[i]
        if g.l2 > 0.0:
            _observer(v, s, g.l1, g.l2, g.dt, b)
        Xr, Ur = s.Xr[b], s.Ur[b]
        if g.ref_r.shape[1] > 0:  # the run's reference at t + k h
            w = s.window[b]
            sample_window(g.ref_r, g.ref_dr, g.ref_ddr, b if g.ref_r.shape[0] > 1 else 0,
                          g.ref_t0, g.ref_step, t, g.offsets, w[0], w[1], w[2])
            for k in range(N + 1):
                for i in range(2):
                    Xr[k, i] = w[0, k, i] - r[rb, i]
                    Xr[k, 2 + i] = w[1, k, i]
                    if k < N:
                        Ur[k, i] = w[2, k, i]
        else:  # r, ṙ, r̈ now, extrapolated at constant acceleration
            for k in range(N + 1):
                tau = k * g.h
                for i in range(2):
                    Xr[k, i] = dr[drb, i] * tau + 0.5 * ddr[ddrb, i] * tau * tau
                    Xr[k, 2 + i] = dr[drb, i] + ddr[ddrb, i] * tau
                    if k < N:
                        Ur[k, i] = ddr[ddrb, i]
        cb = b if g.Q.shape[0] > 1 else 0  # the member's weights
        it, ok = _admm_axes(x0, Xr, Ur, g.A, g.B, g.Q[cb], g.R, g.Kinf[cb], g.Pinf[cb],
                            g.C1[cb], g.C2[cb], g.rho, g.umin, g.umax, g.unorm, s.dhat[b],
                            g.max_iter, g.tol, s.X[b], s.U[b], s.Z[b], s.Y[b], s.d[b])
        s.iters[b] = it
        s.converged[b] = ok
        if not ok:
            s.unconverged[b] += 1
        scale = m / u1[b]
        for i in range(2):
            a = s.Z[b, 0, i] - s.dhat[b, i]
            s.a_prev[b, i] = a
            u_xy[b, i] = scale * (a - s.drift[b, 6 + i])
            fsig[b, fc + i] = s.e[b, i]
            fsig[b, fc + 2 + i] = a
            fsig[b, fc + 4 + i] = s.dhat[b, i]
        fsig[b, fc + 6] = it
        bsig[b, bc] = ok


@dataclasses.dataclass(frozen=True)
class MPCPositionGains(Gains):
    """Weights, horizon and solver settings of :class:`MPCPosition`.

    Defaults: the weights of the ``auto`` rule at ω = 1.5 rad/s (q_pos = ω⁴, q_vel = 2ω²,
    r_acc = 1, the continuous LQR's double pole at −ω); ρ = 3 took the fewest iterations on a
    6 m step riding a 2 m/s² bound (mean 5.7, cold start 62; ρ = 1: 6.3 and 137; ρ = 10:
    12.3 and 46), and the cap of 100 covers that cold start.

    Parameters
    ----------
    q_pos, q_vel : weights of the position (1/s⁴ relative to r_acc) and velocity error (1/s²).
    r_acc : weight of the acceleration (its scale; 1).
    horizon : prediction horizon, s.
    steps : N, the horizon's steps (h = horizon / N).
    rho : ADMM penalty ρ.
    max_iter : iteration cap per solve.
    tol : residual tolerance (primal m/s², dual ρ·m/s²).
    tilt_max : the tilt limit the acceleration bound is derived from, rad (module docstring).
    a_max : the bound ‖a‖ ≤ a_max, m/s²; unset: from the vehicle and ``tilt_max``.
    omega_d : bandwidth ω_o of the disturbance observer, rad/s (``auto``: 4 ω_pos, ADRC's
        observer-to-loop ratio); 0 switches it off (d̂ = 0, the nominal MPC).
    """

    q_pos: float = 5.0625
    q_vel: float = 4.5
    r_acc: float = 1.0
    horizon: float = 1.0
    steps: int = 20
    rho: float = 3.0
    max_iter: int = 100
    tol: float = 1e-4
    tilt_max: float = float(np.deg2rad(45.0))
    a_max: float | None = None
    omega_d: float = 6.0

    def __post_init__(self):
        self.check_positive("q_pos", "q_vel", "r_acc", "horizon", "rho", "tol")
        self.check_positive("omega_d", strict=False)
        for name in ("steps", "max_iter"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"gain {name} = {v!r}: expected an integer >= 1")
        if not 0 < self.tilt_max < np.pi / 2:
            raise ValueError(f"gain tilt_max = {self.tilt_max!r}: expected an angle in (0, π/2) rad")
        if self.a_max is not None and not (np.isscalar(self.a_max) and np.isfinite(self.a_max)
                                           and self.a_max > 0):
            raise ValueError(f"gain a_max = {self.a_max!r}: expected a number > 0 (m/s²) or "
                             "unset (the vehicle's)")


@register("mpc-pos", "position")
class MPCPosition(Previewing, PositionController):
    """Linear MPC on ``[x, y]`` (module docstring), TinyMPC's ADMM in a compiled kernel.

    Logged signals: ``e`` (B, 2) position error, ``a_d`` (B, 2) the commanded acceleration
    z_0 − d̂, ``d_hat`` (B, 2) the disturbance estimate, ``mpc_iters`` (B,) ADMM iterations of
    the solve, ``mpc_converged`` (B,) bool.
    """

    name = "mpc-pos"
    preview_channels = 2  # [x, y]
    summary = "linear MPC of x, y (double integrator, 1 s horizon), TinyMPC's ADMM, tilt cone"
    auto_rule = staticmethod(_mpc_position)
    tunable = ("q_pos", "q_vel")
    Gains = MPCPositionGains
    compiled = CompiledLaw(step=_mpc_step, signals=(
        ("e", False, 2), ("a_d", False, 2), ("d_hat", False, 2), ("mpc_iters", False, 0),
        ("mpc_converged", True, 0)))

    def _setup(self):
        gn = self.gains
        self.h = gn.horizon / gn.steps
        if self.h < self.dt:
            raise ValueError(f"gain horizon = {gn.horizon!r} over steps = {gn.steps}: an MPC step "
                             f"h = {self.h:g} s below the control step {self.dt:g} s; expected "
                             "horizon/steps >= the control step")
        A, B = double_integrator(self.h, 1)  # one axis: x and y are the same and decoupled
        self.cache = tiny_cache(A, B, np.diag([gn.q_pos, gn.q_vel]), [[gn.r_acc]], gn.rho)
        self.a_max = (float(gn.a_max) if gn.a_max is not None
                      else acceleration_bound(self.params, gn.tilt_max))
        self._P = np.ascontiguousarray(self.params.packed[:1])
        self._offsets = np.arange(gn.steps + 1) * self.h
        self._track = None
        self._last_unconverged = None

    def init(self, batch):
        """A cold start: zero slack and dual sequences; ``window`` (B, 3, N+1, 2) will hold
        the last step's preview of the run's reference (r, ṙ, r̈ at t + k h)."""
        N = self.gains.steps
        st = ControllerState(Z=np.zeros((batch, N, 2)), Y=np.zeros((batch, N, 2)),
                             vhat=np.zeros((batch, 2)), dhat=np.zeros((batch, 2)),
                             a_prev=np.zeros((batch, 2)), started=np.zeros(batch, np.bool_),
                             unconverged=np.zeros(batch, np.int64),
                             window=np.zeros((batch, 3, N + 1, 2)))
        self._last_unconverged = st.unconverged
        return st

    def config(self) -> dict:
        """Name, kind, gains and ``unconverged_solves``: the solves of each member that
        stopped at ``max_iter`` in the state :meth:`init` returned last (the run's, in a
        run's metadata)."""
        out = super().config()
        if self._last_unconverged is not None:
            out["unconverged_solves"] = self._last_unconverged.tolist()
        return out

    def compiled_records(self, state, batch):
        """The records of the compiled loop over ``state``'s arrays."""
        c, gn, N = self.cache, self.gains, self.gains.steps
        track = self._track if self._track is not None else PreviewTrack.empty(2)
        track.check_batch(batch, self.name)
        one = lambda a: a[None]  # noqa: E731  (one controller: one row of the cache)
        gains = MPCRecord(self._P, c.A, c.B, one(c.Q), c.R, one(c.Kinf), one(c.Pinf),
                          one(c.C1), one(c.C2), c.rho,
                          np.full(2, -np.inf), np.full(2, np.inf), self.a_max, int(gn.max_iter),
                          float(gn.tol), float(self.h), 2.0 * gn.omega_d, gn.omega_d ** 2,
                          float(self.dt), self._offsets, *track)
        e = np.empty
        return gains, MPCState(state.Z, state.Y, e((batch, N + 1, 4)), e((batch, N, 2)),
                               e((batch, N + 1, 4)), e((batch, N, 2)), e((batch, N, 2)),
                               e((batch, 12)),
                               e((batch, 2)), np.zeros(batch, np.int64),
                               np.zeros(batch, np.bool_), state.unconverged, state.vhat,
                               state.dhat, state.a_prev, state.started, state.window)

    def step(self, t, x, ref, u1, state):
        """``u_xy`` (B, 2) by :func:`_mpc_step` (compiled)."""
        f = np.ascontiguousarray
        batch = x.shape[0]
        g, s = self.compiled_records(state, batch)
        u_xy = np.empty((batch, 2))
        fsig, bsig = signal_blocks(type(self).compiled, state.signals, batch)
        _mpc_step(float(t), f(x, dtype=float), f(ref.r, dtype=float), f(ref.dr, dtype=float),
                  f(ref.ddr, dtype=float), f(u1, dtype=float), g, s, u_xy, fsig, bsig, 0, 0)
        return u_xy, state
