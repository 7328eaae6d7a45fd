"""Nonlinear model-predictive control of the whole vehicle by real-time iteration, ``mpc``.

The prediction model is SPEC §2, eqs. (1)–(6), on the nominal parameters (Euler-angle form,
the 12 states of SPEC §1), with Ω_r = 0 and no disturbance, as every law's nominal terms
(the gyroscopic term would need √(ω²), not smooth at a stopped rotor). Its inputs are the
four rotor speeds squared, normalised by the nominal hover speed, v_i = ω_i² / ω_h², so
u = M ω_h² v (SPEC §2 mixing); the rotor limits ω_min² ≤ ω_i² ≤ ω_max² are hard bounds of
every QP. The command handed to the loop is u = M ω_h² v, which the ``rotors`` allocation
maps back to the same ω².

**Motor lag.** With a nominal motor time constant τ_m > 0 (gain ``tau_act``, default the
vehicle's, as INDI's and ADRC's actuator model, :mod:`quadsmc.controllers.actuator_model`)
the model carries the rotors' w_i = ω_i²/ω_h² as four more states, ẇ = (v − w)/τ_m, the
lag of SPEC §2's ``rotors`` mode (which acts on ω) linearised about equal speeds
(d(ω²)/dt = 2ω ω̇ ≈ (ω_c² − ω²)/τ_m), smooth where ω → 0, integrated exactly over each node
(RK4 on it is unstable for node steps beyond 2.8 τ_m: with RotorPy's hummingbird, τ_m = 5 ms
against 50 ms nodes, every QP came out non-convex and se3 flew the whole run). Their value at each solve is not
measured: the controller moves its rotor speeds by the lag's exact zero-order hold on ω
under what the allocation let through (:meth:`MPC.applied`), from hover at the start, as the
plant starts them. Without it the MPC, planning moments the rotors deliver 20 ms late,
diverged within 0.6 s on ``paper-rotors`` even on the nominal vehicle.

**Optimal control problem (SPEC §15.4).** Over a horizon T (default 1 s) split into N nodes
of step h = T/N (default 20), inputs v_k held over each node, states propagated by one RK4
step per node (:class:`RTISolver`)::

    min  Σ_{k=1..N} ℓ(x_k, v_{k−1}) + 10 ‖x_N − x_ref,N‖²_stage
    ℓ = ‖p − p_d‖²_Q + ‖ṗ − ṗ_d‖²_R + ‖v − 1‖²_S         (v = 1: hover)
    s.t. x_{k+1} = RK4_h(x_k, v_k),  x_0 = measured (and the rotors' model),
         ω_min²/ω_h² ≤ v_k ≤ ω_max²/ω_h²

with p = [x, y, z, ψ], the reference's four channels (SPEC's "p − p_d" read with the yaw the
reference carries; the yaw error wrapped to (−π, π]), Q = 10·I, R = 1·I, S = 0.1·I and the
terminal weight 10× the stage's (gains ``q_pos``, ``q_vel``, ``s_input``, ``terminal``).
SPEC's cost names no attitude term; one is added, ``q_tilt_rate`` = 0.1 on ‖φ̇‖² + ‖θ̇‖²
(1 % of Q): without it the single Gauss–Newton step planned tilts past 50° on the benchmark's
``step`` task (1 m in x, y, z at once, 20 ms motor lag) and the vehicle diverged at 0.39 s; with
it, or with ``sqp_iterations = 2`` at twice the cost, it flies. ``q_tilt`` (0) weights
‖φ − φ_ref‖² + ‖θ − θ_ref‖² against the preview's thrust direction; ``q_tilt_rate = 0`` is
SPEC's cost exactly.
The weights are SPEC's fixed conventions, the same on every vehicle: the vehicle enters
through the input, normalised by its hover ω², and its rotor limits (``auto`` keeps them).

**Preview (SPEC §15.4).** The reference over the horizon is the scenario's: before a run
the loop hands the controller its whole sampled reference (:meth:`MPC.set_reference`), and
each solve at t reads r, ṙ, r̈ at t and at the node ends t + k h
(:mod:`quadsmc.controllers.preview`: grid samples, exact when h is a whole number of
control steps, else linear between them; the scenario's reference sampled one horizon past
the run's end, a track that ends held at its last sample). The
state references are those positions and velocities (the yaw alike), and the reference roll
and pitch (logged as ``att_ref``, costed only with ``q_tilt``) those of the thrust direction
that makes r̈ against gravity and the nominal drag (SPEC eq. (9) with ψ_ref, the tilt capped
at ``tilt_max``). A controller stepped without :meth:`MPC.set_reference` (built by hand) has
only r, ṙ, r̈ now and extrapolates them at constant acceleration:
p_ref(t+τ) = r + ṙ τ + ½ r̈ τ², ṗ_ref = ṙ + r̈ τ.

**Real-time iteration (Diehl et al. 2005).** Every 1/``rate`` s (default 100 Hz) one
Gauss–Newton SQP iteration: the previous plan shifted by the solve period (linear
interpolation between nodes, the last node held) is rolled out from the measured state,
CasADi gives the exact Jacobians of each RK4 step, the QP in the input increments is
condensed (:func:`_condense`) and solved by DAQP (Arnström et al. 2022, a dual active-set
solver for dense QPs), and the plan steps to its solution. Between solves the plan's
current input is applied (the plan holds v_0 over its first node, at least one solve
period). ``sqp_iterations`` > 1 repeats the linearisation and the QP, a full SQP.

**Failures.** A QP that DAQP does not solve (exit flag below 1: infeasible, cycling, its
iteration limit) or a non-finite linearisation is a failed solve: the shifted previous plan
is flown while it lasts (one horizon of consecutive failures), then se3 (SPEC §9,
:class:`quadsmc.controllers.se3.SE3`, on its vehicle-scaled ``auto`` gains, run alongside so
that its feedforward history is current) until a solve succeeds. Every failed solve is counted: the
signals ``mpc_status`` (0 solved, 1 shifted plan, 2 se3), ``mpc_failures`` (cumulative), and
``solve_failures`` in the controller's record of the run's metadata.

CasADi and DAQP come with the ``mpc`` extra (``pip install 'quadsmc[mpc]'``); without them
building the controller raises :class:`MissingExtraError`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numba import njit

from quadsmc.controllers.actuator_model import actuator_tau, lag_factor
from quadsmc.controllers.base import ControllerState, Gains, Track, VehicleController, channel_gain
from quadsmc.controllers.preview import Previewing, extrapolate
from quadsmc.controllers.se3 import SE3
from quadsmc.model.plant import unmix
from quadsmc.model.autogains import _fixed_weights
from quadsmc.controllers.facts import register

__all__ = ["MPC", "MPCGains", "RTISolver", "MissingExtraError", "require_mpc_extra"]

#: ``mpc_status`` codes.
SOLVED, SHIFTED_PLAN, SE3_FALLBACK = 0, 1, 2
#: Largest node count: the dense condensed QP grows as (4 N)² and its condensing as N³.
MAX_NODES = 40
#: Longest horizon, s.
MAX_HORIZON = 5.0


class MissingExtraError(ImportError, ValueError):
    """A controller needs an optional extra that is not installed (a ``ValueError`` too, so
    that the command line reports it as one ``error:`` line)."""


def require_mpc_extra():
    """Import and return ``(casadi, daqp)``, or raise :class:`MissingExtraError` in one line."""
    try:
        import casadi
        import daqp
    except ImportError as exc:
        raise MissingExtraError(f"controller 'mpc' needs CasADi and DAQP ({exc}): "
                                "pip install 'quadsmc[mpc]'") from None
    return casadi, daqp


@njit(cache=True, nogil=True)
def _condense(A, Bm, E, Eu, W2, Pt, Wu2, Gam, H, g):
    """The condensed Gauss–Newton QP of every member (compiled).

    ``x_{k+1} = F(x_k, u_k)`` with ``A[b, k] = ∂F/∂x``, ``Bm[b, k] = ∂F/∂u`` at the rolled-out
    trajectory; ``Gam[k, j] = ∂x_{k+1}/∂u_j`` (j ≤ k) by ``Γ_{j,j} = B_j``,
    ``Γ_{k,j} = A_k Γ_{k−1,j}``. With the state residuals ``E[b, k] = x_{k+1} − x_ref`` weighted
    ``Q_k = diag(W2)`` (plus ``Pt`` at the last node) and the input residuals ``Eu`` weighted
    ``diag(Wu2)``::

        H_ij = Σ_{k ≥ max(i,j)} Γ_{k,i}ᵀ Q_k Γ_{k,j} + δ_ij diag(Wu2)
        g_j  = Σ_{k ≥ j} Γ_{k,j}ᵀ Q_k E_k + Wu2 ∘ Eu_j

    Shapes: ``A`` (B, N, nx, nx), ``Bm`` (B, N, nx, nu), ``E`` (B, N, nx), ``Eu`` (B, N, nu),
    ``W2`` (nx,), ``Pt`` (nx, nx), ``Wu2`` (nu,), scratch ``Gam`` (N, N, nx, nu);
    out ``H`` (B, N nu, N nu), ``g`` (B, N nu).
    """
    nb, N, nx, nu = Bm.shape
    QG = np.empty((nx, nu))
    for b in range(nb):
        for j in range(N):
            for i in range(nx):
                for c in range(nu):
                    Gam[j, j, i, c] = Bm[b, j, i, c]
            for k in range(j + 1, N):
                for i in range(nx):
                    for c in range(nu):
                        s = 0.0
                        for q in range(nx):
                            s += A[b, k, i, q] * Gam[k - 1, j, q, c]
                        Gam[k, j, i, c] = s
        H[b, :, :] = 0.0
        g[b, :] = 0.0
        for k in range(N):
            last = k == N - 1
            # QΓ_{k,j} for every j ≤ k, then its products with Γ_{k,i}, i ≤ j, and E_k
            for j in range(k + 1):
                for i in range(nx):
                    for c in range(nu):
                        s = W2[i] * Gam[k, j, i, c]
                        if last:
                            for q in range(nx):
                                s += Pt[i, q] * Gam[k, j, q, c]
                        QG[i, c] = s
                for c in range(nu):
                    s = 0.0
                    for i in range(nx):
                        s += QG[i, c] * E[b, k, i]
                    g[b, j * nu + c] += s
                for ii in range(j + 1):
                    for a in range(nu):
                        for c in range(nu):
                            s = 0.0
                            for i in range(nx):
                                s += Gam[k, ii, i, a] * QG[i, c]
                            H[b, ii * nu + a, j * nu + c] += s
        for j in range(N):
            for c in range(nu):
                H[b, j * nu + c, j * nu + c] += Wu2[c]
                g[b, j * nu + c] += Wu2[c] * Eu[b, j, c]
            for ii in range(j):
                for a in range(nu):
                    for c in range(nu):
                        H[b, j * nu + c, ii * nu + a] = H[b, ii * nu + a, j * nu + c]


class RTISolver:
    """Gauss–Newton real-time-iteration SQP of a horizon of RK4 steps, condensed, with DAQP.

    The cost is ``Σ_k ‖W (x_{k+1} − x_ref)‖² + ‖W_u (u_k − u_ref)‖² + e_Nᵀ P e_N`` over the
    nodes k = 0 … N−1 (no time scaling).

    Parameters
    ----------
    rhs : callable
        ``rhs(x, u, p)`` on CasADi SX symbols (nx, nu, np), the continuous model ẋ.
    nx, nu, n_params : int
        Sizes of the state, input and model parameter vectors.
    steps : array_like, shape (N,)
        Node durations h_k, s.
    W : array_like, shape (nx,)
        Stage residual weights (diagonal): ``W²`` weights the squared errors.
    terminal : array_like, shape (nx, nx)
        Terminal cost matrix P (positive semidefinite): ``eᵀ P e`` on the last state.
    Wu : array_like, shape (nu,)
        Input residual weights.
    lower, upper : array_like, shape (nu,)
        Input bounds, every node.
    wrap : sequence of int
        State components whose residual is wrapped to (−π, π] (angles).
    iterations : int
        SQP iterations per :meth:`solve` (1: real-time iteration).
    max_qp_iterations : int
        DAQP's iteration limit.
    lag : float
        τ > 0: the last ``nu`` states are the inputs through a first-order lag, ẇ = (u − w)/τ,
        integrated exactly over each node (the other states by RK4, each stage seeing w at
        its time); 0: none.

    Examples
    --------
    A double integrator to the origin (the QP of one iteration is exact for a linear model):

    >>> import numpy as np
    >>> s = RTISolver(lambda x, u, p: [x[1], u[0]], 2, 1, 0, [0.1] * 10, [1.0, 1.0],
    ...               np.eye(2), [0.1], [-1.0], [1.0])
    >>> U, ok, its = s.solve(np.array([[1.0, 0.0]]), np.zeros((1, 10, 1)),
    ...                      np.zeros((1, 10, 2)), np.zeros((1, 10, 1)), np.zeros((1, 0)))
    >>> bool(ok[0]), round(float(U[0, 0, 0]), 9)   # pushes back at the bound
    (True, -1.0)
    """

    def __init__(self, rhs, nx, nu, n_params, steps, W, terminal, Wu, lower, upper, wrap=(),
                 iterations=1, max_qp_iterations=200, lag=0.0):
        cs, self._daqp = require_mpc_extra()
        self.nx, self.nu, self.n_params = int(nx), int(nu), int(n_params)
        self.h = np.ascontiguousarray(steps, dtype=float)
        self.N = self.h.size
        self.W2 = np.ascontiguousarray(np.asarray(W, float) ** 2)
        self.Pt = np.ascontiguousarray(terminal, dtype=float)
        self.Wu2 = np.ascontiguousarray(np.asarray(Wu, float) ** 2)
        self.lower = np.asarray(lower, float)
        self.upper = np.asarray(upper, float)
        self.wrap = tuple(wrap)
        self.iterations = int(iterations)
        self.max_qp_iterations = int(max_qp_iterations)
        x = cs.SX.sym("x", self.nx)
        u = cs.SX.sym("u", self.nu)
        p = cs.SX.sym("p", self.n_params)
        hk = cs.SX.sym("h")

        def f(x_):
            out = rhs(x_, u, p)
            return cs.vertcat(*out) if isinstance(out, (list, tuple)) else out

        if lag > 0:
            # the last nu states follow u through the lag exactly (an explicit step of
            # ẇ = (u − w)/τ is unstable for h > 2.8 τ): each stage sees w at its own time
            n = self.nx - self.nu

            def at(x_, frac):
                w = u + (x[n:] - u) * cs.exp(-frac * hk / lag)
                return cs.vertcat(x_[:n], w)
        else:
            def at(x_, frac):
                return x_
        k1 = f(x)
        k2 = f(at(x + hk / 2 * k1, 0.5))
        k3 = f(at(x + hk / 2 * k2, 0.5))
        k4 = f(at(x + hk * k3, 1.0))
        xn = at(x + hk / 6 * (k1 + 2 * k2 + 2 * k3 + k4), 1.0)
        step = cs.Function("rk4", [x, u, p, hk], [xn, cs.jacobian(xn, x), cs.jacobian(xn, u)])
        # the horizon unrolled into one expression graph: one call per member per iteration
        x0 = cs.SX.sym("x0", self.nx)
        U = cs.SX.sym("U", self.nu, self.N)
        xs, As, Bs, xk = [], [], [], x0
        for k in range(self.N):
            xk, Ak, Bk = step(xk, U[:, k], p, float(self.h[k]))
            xs.append(xk)
            As.append(Ak)
            Bs.append(Bk)
        self._roll = cs.Function("rollout", [x0, U, p],
                                 [cs.horzcat(*xs), cs.horzcat(*As), cs.horzcat(*Bs)],
                                 {"cse": True})
        self._mapped = {}
        self._gam = np.empty((self.N, self.N, self.nx, self.nu))

    def _rollout(self, x0, U, p):
        """States (B, N, nx) and Jacobians (B, N, nx, nx), (B, N, nx, nu) along the rollout."""
        nb, N, nx, nu = x0.shape[0], self.N, self.nx, self.nu
        f = self._mapped.get(nb)
        if f is None:
            f = self._mapped[nb] = self._roll.map(nb)
        X, A, Bm = f(x0.T, U.transpose(2, 0, 1).reshape(nu, nb * N), p.T)
        X = X.full().reshape(nx, nb, N).transpose(1, 2, 0)
        A = A.full().reshape(nx, nb, N, nx).transpose(1, 2, 0, 3)
        Bm = Bm.full().reshape(nx, nb, N, nu).transpose(1, 2, 0, 3)
        return X, np.ascontiguousarray(A), np.ascontiguousarray(Bm)

    def solve(self, x0, U, Xref, Uref, p):
        """``iterations`` Gauss–Newton SQP steps from the guess ``U``.

        Parameters
        ----------
        x0 : ndarray, shape (B, nx)
        U : ndarray, shape (B, N, nu)
            The guess (e.g. the shifted previous plan), within the bounds.
        Xref : ndarray, shape (B, N, nx)
            References of x_1 … x_N.
        Uref : ndarray, shape (B, N, nu)
        p : ndarray, shape (B, n_params)

        Returns
        -------
        U : ndarray, shape (B, N, nu)
            The new plan; a member whose solve failed keeps its guess.
        ok : ndarray of bool, shape (B,)
        iterations : ndarray of int, shape (B,)
            DAQP's iterations, summed over the SQP iterations.
        """
        daqp = self._daqp
        nb, N, nu = x0.shape[0], self.N, self.nu
        U = np.array(U, dtype=float)
        guess = U.copy()
        ok = np.ones(nb, bool)
        its = np.zeros(nb, np.int64)
        H = np.empty((nb, N * nu, N * nu))
        g = np.empty((nb, N * nu))
        lo, hi = np.tile(self.lower, N), np.tile(self.upper, N)
        sense = np.zeros(N * nu, dtype=np.int32)
        A0 = np.zeros((0, N * nu))
        for _ in range(self.iterations):
            X, A, Bm = self._rollout(np.asarray(x0, float), U, np.asarray(p, float))
            E = X - Xref
            for i in self.wrap:
                E[..., i] = (E[..., i] + np.pi) % (2 * np.pi) - np.pi
            _condense(A, Bm, np.ascontiguousarray(E), np.ascontiguousarray(U - Uref), self.W2,
                      self.Pt, self.Wu2, self._gam, H, g)
            for b in range(nb):
                if not ok[b]:
                    continue
                if not (np.all(np.isfinite(H[b])) and np.all(np.isfinite(g[b]))):
                    ok[b] = False
                    continue
                ub = U[b].ravel()
                dx, _, flag, info = _qp(daqp, H[b], g[b], A0, hi - ub, lo - ub, sense,
                                        self.max_qp_iterations)
                its[b] += info["iterations"]
                if flag < 1 or not np.all(np.isfinite(dx)):
                    ok[b] = False
                    continue
                U[b] = np.clip(ub + dx, lo, hi).reshape(N, nu)
        U[~ok] = guess[~ok]
        return U, ok, its


def _qp(daqp, H, f, A, upper, lower, sense, limit):
    """DAQP on ``min ½ xᵀHx + fᵀx, lower ≤ x ≤ upper`` (simple bounds only)."""
    return daqp.solve(H, f, A, upper, lower, sense, iter_limit=limit)


def shift_plan(U, steps, period):
    """The plan ``U`` (B, N, nu) of node durations ``steps`` advanced by ``period`` seconds:
    each node takes the plan's value at its start time plus ``period``, linearly interpolated
    between node starts, the last node held.

    Examples
    --------
    >>> import numpy as np
    >>> shift_plan(np.array([[[0.0], [1.0], [2.0]]]), [0.1, 0.1, 0.1], 0.05)[0, :, 0].round(9).tolist()
    [0.5, 1.5, 2.0]
    """
    U = np.asarray(U, float)
    starts = np.concatenate([[0.0], np.cumsum(steps)[:-1]])
    out = np.empty_like(U)
    for b in range(U.shape[0]):
        for c in range(U.shape[2]):
            out[b, :, c] = np.interp(starts + period, starts, U[b, :, c])
    return out


@njit(cache=True, nogil=True)
def _thrust_attitude(f, psi, tan_tilt, out):
    """Roll and pitch (SPEC eq. (9) with yaw ψ) of the thrust direction ``f`` (3,), its tilt
    capped at atan(tan_tilt) keeping the vertical part: ``out[0], out[1]``."""
    fz = max(f[2], 1e-6)
    fh = np.sqrt(f[0] * f[0] + f[1] * f[1])
    cap = fz * tan_tilt
    scale = cap / fh if fh > cap else 1.0
    fx, fy = f[0] * scale, f[1] * scale
    n = np.sqrt(fx * fx + fy * fy + fz * fz)
    ux, uy = fx / n, fy / n
    out[0] = np.arcsin(min(1.0, max(-1.0, ux * np.sin(psi) - uy * np.cos(psi))))
    out[1] = np.arcsin(min(1.0, max(-1.0, (ux * np.cos(psi) + uy * np.sin(psi))
                                    / np.cos(out[0]))))


@njit(cache=True, nogil=True)
def _preview(R, DR, DDR, d, drag, g, tan_tilt, X, att):
    """The state references of :class:`MPC` (compiled) from the reference at the node times:
    ``R, DR, DDR`` (B, N+1, 4) r, ṙ, r̈ of ``[x, y, z, ψ]`` now (node 0) and at the N node
    ends; out ``X`` (B, N, nx) the references of x_1 … x_N (position, velocity, the roll and
    pitch of the thrust direction, yaw and its rate), ``att`` (B, 3) the reference
    [φ, θ, ψ] now; ``d`` (B, 3) the model's extra acceleration."""
    B, N = X.shape[0], X.shape[1]
    f = np.empty(3)
    ang = np.empty(2)
    for b in range(B):
        for k in range(N + 1):
            psi = R[b, k, 3]
            for i in range(3):
                f[i] = DDR[b, k, i] + drag[i] * DR[b, k, i] - d[b, i] + (g if i == 2 else 0.0)
                if k > 0:
                    X[b, k - 1, i] = R[b, k, i]
                    X[b, k - 1, 6 + i] = DR[b, k, i]
            _thrust_attitude(f, psi, tan_tilt, ang)
            if k == 0:
                att[b, 0], att[b, 1], att[b, 2] = ang[0], ang[1], psi
            else:
                X[b, k - 1, 3], X[b, k - 1, 4], X[b, k - 1, 5] = ang[0], ang[1], psi
                X[b, k - 1, 11] = DR[b, k, 3]


@dataclasses.dataclass(frozen=True)
class MPCGains(Gains):
    """Gains of :class:`MPC`, defaults SPEC §15.4 (docs/baselines.md "## mpc").

    Parameters
    ----------
    q_pos : weight Q of the squared errors of [x, y, z, ψ] (a number or four), 1/m², 1/rad².
    q_vel : weight R of the squared errors of [ẋ, ẏ, ż, ψ̇].
    s_input : weight S of the squared normalised rotor inputs' departure from hover
        (ω²/ω_h² − 1).
    terminal : the terminal weight as a multiple of the stage's.
    q_tilt, q_tilt_rate : weights of roll and pitch against the preview's thrust direction and
        of their rates (SPEC's cost names neither; 0 and 0.1, module docstring).
    horizon : prediction horizon T, s.
    nodes : number of nodes N (node step T/N, at least the solve period).
    rate : solves per second, Hz; the solve period must be a whole number of control steps.
    sqp_iterations : Gauss–Newton SQP iterations per solve (1: real-time iteration).
    max_qp_iterations : DAQP's iteration limit per QP (reaching it is a failed solve).
    tilt_max : cap on the reference tilt, rad; also se3's, the fallback's.
    tau_act : the motor lag of the prediction model, s (default: the nominal vehicle's τ_m;
        0: no lag).
    """

    q_pos: float | tuple = 10.0
    q_vel: float | tuple = 1.0
    s_input: float = 0.1
    terminal: float = 10.0
    q_tilt: float = 0.0
    q_tilt_rate: float = 0.1
    horizon: float = 1.0
    nodes: int = 20
    rate: float = 100.0
    sqp_iterations: int = 1
    max_qp_iterations: int = 200
    tilt_max: float = float(np.deg2rad(45.0))
    tau_act: float | None = None

    def __post_init__(self):
        self.check_positive("q_pos", "q_vel", "s_input", "terminal", "rate")
        if self.tau_act is not None:
            self.check_positive("tau_act", strict=False)
        self.check_positive("q_tilt", "q_tilt_rate", strict=False)
        if not (np.isfinite(self.horizon) and 0 < self.horizon <= MAX_HORIZON):
            raise ValueError(f"gain horizon = {self.horizon!r}: expected a horizon in "
                             f"(0, {MAX_HORIZON}] s")
        for name, hi in (("nodes", MAX_NODES), ("sqp_iterations", 10),
                         ("max_qp_iterations", 100000)):
            v = getattr(self, name)
            if isinstance(v, bool) or not float(v).is_integer() or not 1 <= v <= hi:
                raise ValueError(f"gain {name} = {v!r}: expected a whole number in [1, {hi}]"
                                 + (" (the dense condensed QP grows as (4 nodes)²)"
                                    if name == "nodes" else ""))
        if not 0 < self.tilt_max < np.pi / 2:
            raise ValueError(f"gain tilt_max = {self.tilt_max!r}: expected an angle in (0, π/2) rad")


def _first(v) -> float:
    """The first member's value of a (possibly per-member) nominal parameter."""
    return float(np.ravel(np.asarray(v, float))[0])


@register("mpc", "vehicle")
class MPC(Previewing, VehicleController):
    """Nonlinear MPC of the whole vehicle by real-time iteration (module docstring).

    Parameters
    ----------
    params : QuadParams
        Nominal parameters (the prediction model, the rotor limits of the QPs).
    dt : float
        Control step, s.
    **gains
        Fields of :class:`MPCGains`.

    Raises
    ------
    MissingExtraError
        CasADi or DAQP is not installed.
    ValueError
        A rate that is not a whole number of control steps, a node step shorter than the
        solve period, a vehicle without rotor data or whose rotor limits cannot hover.

    Notes
    -----
    Logged signals: ``att_ref`` (B, 3) the reference [φ, θ, ψ] at the last solve,
    ``mpc_status`` (B,) 0 solved, 1 shifted plan, 2 se3 (of the last solve),
    ``mpc_failures`` (B,) failed solves so far, ``qp_iterations`` (B,) DAQP's iterations this
    step (0 between solves), ``v_plan`` (B, 4) the plan's normalised rotor inputs ω²/ω_h²,
    ``rotor_speed_model`` (B, 4) the lag model's rotor speeds at the step's start, rad/s.
    """

    name = "mpc"
    summary = "nonlinear MPC, rotor speeds² within limits, RTI SQP (CasADi + DAQP), 1 s horizon"
    auto_rule = staticmethod(_fixed_weights)
    tunable = ("q_pos", "q_vel", "s_input")
    Gains = MPCGains
    member_gains = False

    def _setup(self):
        require_mpc_extra()
        p, gn = self.params, self.gains
        if not p.has_rotors:
            raise ValueError(f"controller {self.name!r}: vehicle {p.name!r} has no rotor data "
                             "(vehicle.Kp, vehicle.Cd); expected a vehicle with rotors")
        self._p = {n: _first(getattr(p, n)) for n in (
            "m", "l", "Ix", "Iy", "Iz", "Kp", "Cd", "Kx", "Ky", "Kz", "Kphi", "Ktheta", "Kpsi",
            "g", "omega_min", "omega_max")}
        q = self._p
        self.every = self._solve_every(gn.rate)
        self.period = self.every * self.dt
        self.steps = np.full(int(gn.nodes), gn.horizon / int(gn.nodes))
        if self.steps[0] < self.period * (1 - 1e-9):
            raise ValueError(f"gain nodes = {gn.nodes!r}: the node step horizon/nodes = "
                             f"{self.steps[0]:.4g} s is shorter than the solve period 1/rate = "
                             f"{self.period:.4g} s; expected at most horizon·rate = "
                             f"{int(gn.horizon / self.period + 1e-9)} nodes")
        self.w2_hover = q["m"] * q["g"] / (4 * q["Kp"])
        lo = q["omega_min"] ** 2 / self.w2_hover
        hi = q["omega_max"] ** 2 / self.w2_hover
        if not np.isfinite(hi):
            raise ValueError(f"controller {self.name!r}: vehicle.omega_max = inf; expected a "
                             "finite rotor speed limit (the hard bounds of the MPC)")
        if not lo < 1.0 < hi:
            raise ValueError(
                f"controller {self.name!r}: vehicle.omega_min, omega_max = {q['omega_min']!r}, "
                f"{q['omega_max']!r} rad/s leave no hover inside the input bounds (hover needs "
                f"{np.sqrt(self.w2_hover):.4g} rad/s): the constraints are infeasible at start")
        self.v_lower, self.v_upper = lo, hi
        self._offsets = np.concatenate([[0.0], np.cumsum(self.steps)])  # now, the node ends
        self._track = None
        self._drag = np.array([q["Kx"], q["Ky"], q["Kz"]]) / q["m"]
        self.tau = actuator_tau(p, gn.tau_act)
        self.lag = lag_factor(self.tau, self.dt)
        self.nx = 16 if self.tau > 0 else 12
        W = np.zeros(self.nx)
        W[[0, 1, 2, 5]] = np.sqrt(channel_gain(gn.q_pos, 4, "q_pos"))
        W[[6, 7, 8, 11]] = np.sqrt(channel_gain(gn.q_vel, 4, "q_vel"))
        W[[3, 4]] = np.sqrt(gn.q_tilt)
        W[[9, 10]] = np.sqrt(gn.q_tilt_rate)
        self.W, self.Pt = W, np.diag(gn.terminal * W ** 2)
        self.Wu = np.full(4, np.sqrt(gn.s_input))
        self.solver = RTISolver(self._model, self.nx, 4, self.n_params, self.steps, W, self.Pt,
                                self.Wu, np.full(4, lo), np.full(4, hi), wrap=(5,),
                                iterations=gn.sqp_iterations,
                                max_qp_iterations=gn.max_qp_iterations, lag=self.tau)
        from quadsmc.controllers.gain_rule import auto_gains
        se3 = auto_gains("se3", p, self.dt, gn.tilt_max)["gains"]
        self.fallback = SE3(p, self.dt, **se3, tilt_max=gn.tilt_max)
        self._last_failures = None

    #: Model parameters (l1-mpc: the unmatched translational acceleration).
    n_params = 0

    def _solve_every(self, rate):
        every = 1.0 / (rate * self.dt)
        n = int(round(every))
        if n < 1 or abs(every - n) > 1e-6 * max(1.0, every):
            raise ValueError(f"gain rate = {rate!r} Hz: expected the control rate "
                             f"{1 / self.dt:.6g} Hz divided by a whole number (the solve "
                             "period is a whole number of control steps)")
        return n

    def _model(self, x, v, d):
        """SPEC §2 (1)–(6) on CasADi symbols, inputs v = ω²/ω_h², Ω_r = 0, plus the model
        parameters ``d`` as translational accelerations when there are any; with a motor lag
        the rotors' ω²/ω_h² are the states 12–15, lagged behind v (module docstring)."""
        import casadi as cs

        q = self._p
        w = x[12:16] if self.nx == 16 else v
        w2 = w * self.w2_hover
        u1 = q["Kp"] * (w2[0] + w2[1] + w2[2] + w2[3])
        u2 = q["Kp"] * (w2[1] - w2[3])
        u3 = q["Kp"] * (w2[2] - w2[0])
        u4 = q["Cd"] * (w2[1] + w2[3] - w2[0] - w2[2])
        cf, sf = cs.cos(x[3]), cs.sin(x[3])
        ct, st = cs.cos(x[4]), cs.sin(x[4])
        cp, sp = cs.cos(x[5]), cs.sin(x[5])
        m, a = q["m"], u1 / q["m"]
        dphi, dth, dpsi = x[9], x[10], x[11]
        extra = [d[i] for i in range(3)] if self.n_params else [0.0, 0.0, 0.0]
        return cs.vertcat(
            x[6], x[7], x[8], x[9], x[10], x[11],
            -(q["Kx"] / m) * x[6] + (cf * st * cp + sf * sp) * a + extra[0],
            -(q["Ky"] / m) * x[7] + (cf * st * sp - sf * cp) * a + extra[1],
            -(q["Kz"] / m) * x[8] - q["g"] + cf * ct * a + extra[2],
            ((q["Iy"] - q["Iz"]) * dth * dpsi - q["Kphi"] * dphi * cs.fabs(dphi)) / q["Ix"]
            + (q["l"] / q["Ix"]) * u2,
            ((q["Iz"] - q["Ix"]) * dphi * dpsi - q["Ktheta"] * dth * cs.fabs(dth)) / q["Iy"]
            + (q["l"] / q["Iy"]) * u3,
            ((q["Ix"] - q["Iy"]) * dphi * dth - q["Kpsi"] * dpsi * cs.fabs(dpsi)) / q["Iz"]
            + u4 / q["Iz"], *([(v - w) / self.tau] if self.nx == 16 else []))

    def mix(self, v):
        """``u = M ω_h² v`` (SPEC §2 mixing) of normalised rotor inputs ``v`` (B, 4)."""
        q = self._p
        w2 = np.asarray(v, float) * self.w2_hover
        return np.stack([q["Kp"] * w2.sum(axis=1), q["Kp"] * (w2[:, 1] - w2[:, 3]),
                         q["Kp"] * (w2[:, 2] - w2[:, 0]),
                         q["Cd"] * (w2[:, 1] + w2[:, 3] - w2[:, 0] - w2[:, 2])], axis=1)

    def window(self, t, ref: Track, batch: int):
        """r, ṙ, r̈ of ``[x, y, z, ψ]`` now and at the N node ends ahead of ``t``, each
        ``(B, N+1, 4)``: the run's reference when :meth:`set_reference` gave one, else
        ``ref`` (now) extrapolated at constant acceleration (module docstring)."""
        if self._track is None:
            return extrapolate(ref, self._offsets, batch)
        self._track.check_batch(batch, self.name)
        return self._track.window(t, self._offsets, batch)

    def preview(self, ref: Track, batch: int, d=None, t: float | None = None):
        """The references of x_1 … x_N (B, N, 12) and of the inputs (B, N, 4): hover, 1 on every
        rotor (module docstring), and the reference attitude [φ, θ, ψ] now (B, 3).

        ``d`` (B, 3): translational accelerations the model adds (l1-mpc's unmatched part);
        the reference thrust direction then makes r̈ − d. ``t``: the time of the step, s
        (needed with a reference from :meth:`set_reference`; without one ``ref`` is
        extrapolated).
        """
        q = self._p
        if self._track is not None and t is None:
            raise ValueError(f"controller {self.name!r}: preview with the run's reference "
                             "needs the time t; expected preview(ref, batch, d, t)")
        N = self.steps.size
        X = np.zeros((batch, N, self.nx))
        att = np.empty((batch, 3))
        _preview(*self.window(t, ref, batch),
                 np.zeros((batch, 3)) if d is None else np.ascontiguousarray(d, dtype=float),
                 self._drag, q["g"], float(np.tan(self.gains.tilt_max)), X, att)
        return X, np.ones((batch, N, 4)), att

    def init(self, batch: int) -> ControllerState:
        """A hover plan (v = 1 on every rotor, within the bounds by construction), the rotors
        at hover speed (as the plant starts them), no failures, the fallback's state."""
        st = ControllerState(
            plan=np.ones((batch, self.steps.size, 4)), k=0,
            speed=np.ones((batch, 4)), speed_cmd=np.ones((batch, 4)),
            status=np.zeros(batch, np.int64), failures=np.zeros(batch, np.int64),
            run=np.zeros(batch, np.int64), att_ref=np.zeros((batch, 3)),
            fallback=self.fallback.init(batch))
        self._last_failures = st.failures
        return st

    def config(self) -> dict:
        """Name, kind, gains and ``solve_failures``: the failed solves of each member in the
        state :meth:`init` returned last (the run's, in a run's metadata)."""
        out = super().config()
        if self._last_failures is not None:
            out["solve_failures"] = self._last_failures.tolist()
        return out

    def _params(self, x, ref, state):
        """The model parameters of this solve (B, n_params); none for the MPC."""
        return np.zeros((x.shape[0], 0))

    def _plan_step(self, t, x, ref: Track, state: ControllerState, d=None):
        """The plan's input this step ``v`` (B, 4), re-solving when a solve period starts."""
        batch = x.shape[0]
        u_se3, _ = self.fallback.step(t, x, ref, state.fallback)
        its = np.zeros(batch)
        if state.k:  # the rotors' speeds after the last step's command, exact ZOH of the lag
            state.speed = state.speed_cmd + (state.speed - state.speed_cmd) * self.lag
        if state.k % self.every == 0:
            Xref, Uref, state.att_ref = self.preview(ref, batch, d, t)
            guess = shift_plan(state.plan, self.steps, self.period) if state.k else state.plan
            x0 = np.concatenate([x, state.speed ** 2], axis=1) if self.nx == 16 else x
            U, ok, n = self.solver.solve(x0, guess, Xref, Uref, self._params(x, ref, state))
            its = n.astype(float)
            state.plan = U
            state.failures += ~ok
            state.run = np.where(ok, 0, state.run + 1)
            state.status = np.where(
                ok, SOLVED, np.where(state.run * self.period < self.gains.horizon,
                                     SHIFTED_PLAN, SE3_FALLBACK))
        state.k += 1
        v = state.plan[:, 0].copy()
        u = self.mix(v)
        back = state.status == SE3_FALLBACK
        u[back] = u_se3[back]
        sig = state.signals
        sig["att_ref"] = state.att_ref
        sig["mpc_status"] = state.status.astype(float)
        sig["mpc_failures"] = state.failures.astype(float)
        sig["qp_iterations"] = its
        sig["v_plan"] = v
        sig["rotor_speed_model"] = state.speed * np.sqrt(self.w2_hover)
        return u

    def _commanded(self, u, state):
        """Remember the rotor speeds ``u`` (B, 4) asks for, within the limits: what the lag
        model moves toward until :meth:`applied` says what the actuators let through."""
        w2 = unmix(np.asarray(u, float), self.params) / self.w2_hover
        state.speed_cmd = np.sqrt(np.clip(w2, self.v_lower, self.v_upper))

    def applied(self, u_cmd, u_applied, state):
        """The rotor speeds the allocation let through (before the lag), for the lag model."""
        self._commanded(u_applied, state)

    def step(self, t, x, ref: Track, state: ControllerState):
        """One control step: the plan's input as ``u = M ω_h² v`` (B, 4), or se3's after a
        horizon of failed solves."""
        x = np.ascontiguousarray(x, dtype=float)
        u = self._plan_step(t, x, ref, state)
        self._commanded(u, state)
        return u, state
