"""The rigid quadrotor of SPEC §2: equations (1)–(6) as corrected, rotor mixing and actuators.

State layout (SPEC §1), shape ``(B, 12)``::

    [x, y, z, φ, θ, ψ, ẋ, ẏ, ż, φ̇, θ̇, ψ̇]

Inputs ``u = [u1, u2, u3, u4]``, shape ``(B, 4)``: total thrust (N), roll and pitch force
differences (N, acting on the arm length l) and yaw moment (N·m). Disturbances ``δ``, shape
``(B, 6)``, are additive accelerations on ``[x, y, z, φ, θ, ψ]``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.extending import overload

from quadsmc.model.allocation import ALLOCATION_MODES, _allocate_row, plus_matrices
from quadsmc.model.integrators import RK4
from quadsmc.model.vehicles import QuadParams

__all__ = [
    "STATE_NAMES",
    "DISTURBANCE_CHANNELS",
    "quad_rhs",
    "rk_quad_step",
    "pack_params",
    "subsystem_terms",
    "mix",
    "unmix",
    "rotor_spin",
    "thrust_gain",
    "level_input_gains",
    "degrade",
    "Actuators",
    "ActuatorState",
    "Plant",
    "NativePlant",
    "CompiledPlant",
    "NativeRecord",
    "NativeFaults",
    "plant_step",
    "plant_signals",
]

STATE_NAMES = ("x", "y", "z", "phi", "theta", "psi",
               "vx", "vy", "vz", "p_phi", "p_theta", "p_psi")
DISTURBANCE_CHANNELS = ("x", "y", "z", "phi", "theta", "psi")


def pack_params(p: QuadParams, batch: int | None = None) -> np.ndarray:
    """:attr:`QuadParams.packed`, checked against the batch size (1 or ``batch`` members)."""
    P = p.packed
    if batch is not None and P.shape[0] not in (1, batch):
        raise ValueError(f"vehicle parameters have {P.shape[0]} members; expected 1 or batch = {batch}")
    return P


@njit(cache=True, nogil=True)
def _accelerations(phi, theta, psi, vx, vy, vz, dphi, dtheta, dpsi, u1, u2, u3, u4, omega_r,
                   d1, d2, d3, d4, d5, d6, m, l, Ix, Iy, Iz, Jr, Kx, Ky, Kz, Kphi, Ktheta,
                   Kpsi, g):
    """SPEC eq. (1)–(6), corrected (SPEC §13): the accelerations ``[ẍ, ÿ, z̈, φ̈, θ̈, ψ̈]``
    of one vehicle from its attitude, rates, inputs, Ω_r, disturbance and parameters (the
    order of :attr:`QuadParams.packed`).

    Written once for :func:`_rhs_row` and :func:`_rhs_at`, which read the state from a row
    or by index; scalars in, so no array view (and its reference count) per call.
    """
    cphi, sphi = np.cos(phi), np.sin(phi)
    cth, sth = np.cos(theta), np.sin(theta)
    cpsi, spsi = np.cos(psi), np.sin(psi)
    a = u1 / m
    return (-(Kx / m) * vx + (cphi * sth * cpsi + sphi * spsi) * a + d1,  # (6)
            -(Ky / m) * vy + (cphi * sth * spsi - sphi * cpsi) * a + d2,  # (5)
            -(Kz / m) * vz - g + cphi * cth * a + d3,  # (4)
            (((Iy - Iz) * dtheta * dpsi - Jr * omega_r * dtheta - Kphi * dphi * abs(dphi)) / Ix
             + (l / Ix) * u2 + d4),  # (1)
            (((Iz - Ix) * dphi * dpsi + Jr * omega_r * dphi - Ktheta * dtheta * abs(dtheta)) / Iy
             + (l / Iy) * u3 + d5),  # (2)
            (((Ix - Iy) * dphi * dtheta - Kpsi * dpsi * abs(dpsi)) / Iz
             + u4 / Iz + d6))  # (3)


@njit(cache=True, nogil=True)
def _rhs_row(out, x, u, omega_r, d, P):
    """SPEC eq. (1)–(6) for one vehicle: ``out = ẋ`` (12,) of ``x`` (12,), ``u`` (4,),
    ``d`` (6,), ``P`` (13,) (:func:`_accelerations`)."""
    for q in range(6):
        out[q] = x[q + 6]
    out[6], out[7], out[8], out[9], out[10], out[11] = _accelerations(
        x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11], u[0], u[1], u[2], u[3],
        omega_r, d[0], d[1], d[2], d[3], d[4], d[5], P[0], P[1], P[2], P[3], P[4], P[5], P[6],
        P[7], P[8], P[9], P[10], P[11], P[12])


@njit(cache=True, nogil=True)
def _rhs_at(out, i, x, b, u, ub, omega_r, d, db, P, pb):
    """:func:`_rhs_row` with rows by index: ``out[i] = ẋ`` of ``x[b]`` with ``u[ub]``,
    disturbance ``d[db]`` and parameters ``P[pb]`` (no views: the fast path of the batch
    kernels)."""
    for q in range(6):
        out[i, q] = x[b, q + 6]
    (out[i, 6], out[i, 7], out[i, 8], out[i, 9], out[i, 10],
     out[i, 11]) = _accelerations(
        x[b, 3], x[b, 4], x[b, 5], x[b, 6], x[b, 7], x[b, 8], x[b, 9], x[b, 10], x[b, 11],
        u[ub, 0], u[ub, 1], u[ub, 2], u[ub, 3], omega_r, d[db, 0], d[db, 1], d[db, 2],
        d[db, 3], d[db, 4], d[db, 5], P[pb, 0], P[pb, 1], P[pb, 2], P[pb, 3], P[pb, 4],
        P[pb, 5], P[pb, 6], P[pb, 7], P[pb, 8], P[pb, 9], P[pb, 10], P[pb, 11], P[pb, 12])


@njit(cache=True, nogil=True)
def _rhs_batch(x, u, omega_r, d, P):
    B = x.shape[0]
    out = np.empty_like(x)
    for b in range(B):
        _rhs_at(out, b, x, b, u, b, omega_r[b], d, b if d.shape[0] > 1 else 0, P,
                b if P.shape[0] > 1 else 0)
    return out


@njit(cache=True, nogil=True)
def _rk_batch(x, u, omega_r, d_stages, P, h, A, bw, c):
    """One explicit Runge–Kutta step of the quadrotor for every member (fused fast path).

    Stage i: ``y_i = x + Σ_j (h a_ij) k_j`` summed in j order, ``k_i = f(y_i)``; then
    ``x + Σ_i (h b_i) k_i``. Rows by index and the stage sums over whole state vectors (which
    the compiler vectorizes, each element summed in the same order).
    """
    B, n = x.shape
    s = bw.shape[0]
    Bd = d_stages.shape[1]
    d2 = d_stages.reshape(s * Bd, 6)
    out = np.empty_like(x)
    k = np.empty((s, n))
    yi = np.empty((1, n))
    hA = np.empty((s, s))
    hb = np.empty(s)
    zero = np.int64(0)  # a runtime 0: a literal would compile _rhs_at once more (docs/speed.md)
    for i in range(s):
        hb[i] = h * bw[i]
        for j in range(s):
            hA[i, j] = h * A[i, j]
    for b in range(B):
        pb = b if P.shape[0] > 1 else 0
        db = b if Bd > 1 else 0
        for i in range(s):
            for q in range(n):
                yi[0, q] = x[b, q]
            for j in range(i):
                a = hA[i, j]
                for q in range(n):
                    yi[0, q] += a * k[j, q]
            _rhs_at(k, i, yi, zero, u, b, omega_r[b], d2, i * Bd + db, P, pb)
        for q in range(n):
            out[b, q] = x[b, q]
        for i in range(s):
            a = hb[i]
            for q in range(n):
                out[b, q] += a * k[i, q]
    return out


def quad_rhs(t, x, u, omega_r, delta, p):
    """Time derivative of the state, SPEC eq. (1)–(6) with the corrections of SPEC §13.

    Parameters
    ----------
    t : float
        Time, s (the model is time-invariant; kept for the integrator's signature).
    x : ndarray, shape (B, 12)
        State.
    u : ndarray, shape (B, 4)
        Applied inputs ``[u1, u2, u3, u4]`` (N, N, N, N·m).
    omega_r : ndarray, shape (B,)
        Net rotor spin Ω_r = ω1 + ω3 − ω2 − ω4, rad/s.
    delta : ndarray, shape (B, 6) or (1, 6)
        Additive accelerations on ``[x, y, z, φ, θ, ψ]`` (m/s², rad/s²).
    p : QuadParams or ndarray
        True vehicle parameters (floats or ``(B,)`` arrays), or :func:`pack_params` of them.

    Returns
    -------
    ndarray, shape (B, 12)

    Examples
    --------
    >>> import numpy as np
    >>> from quadsmc.model.vehicles import preset
    >>> p = preset("labbadi")
    >>> x = np.zeros((1, 12)); u = np.array([[p.m * p.g, 0, 0, 0]])
    >>> float(np.abs(quad_rhs(0.0, x, u, np.zeros(1), np.zeros((1, 6)), p)).max())
    0.0
    """
    P = p if isinstance(p, np.ndarray) else p.packed
    return _rhs_batch(_c(x), _c(u), _c(omega_r), _c(delta), P)


def rk_quad_step(x, u, omega_r, d_stages, P, h, tableau):
    """Advance the quadrotor by one step of ``tableau`` holding ``u`` (SPEC §12), all members.

    The fused fast path of :func:`quadsmc.model.integrators.rk_step` applied to :func:`quad_rhs`
    (the tests check that both agree).

    Parameters
    ----------
    x : ndarray, shape (B, 12)
    u : ndarray, shape (B, 4)
    omega_r : ndarray, shape (B,)
    d_stages : ndarray, shape (s, B or 1, 6)
        Disturbances at the stage times ``t + c_i h``.
    P : ndarray, shape (B or 1, 13)
        :func:`pack_params` of the true parameters.
    h : float
    tableau : Tableau
    """
    A, bw, c = tableau.arrays()
    return _rk_batch(_c(x), _c(u), _c(omega_r), _c(d_stages), P, float(h), A, bw, c)


@njit(cache=True, nogil=True)
def thrust_gain_row(phi, theta, m):
    """g_z = cos φ cos θ / m, the input gain of the z channel (SPEC §3), one vehicle."""
    return np.cos(phi) * np.cos(theta) / m


@njit(cache=True, nogil=True)
def _thrust_gain_batch(x, m, out):
    for b in range(x.shape[0]):
        out[b] = thrust_gain_row(x[b, 3], x[b, 4], m[b if m.shape[0] > 1 else 0])


def thrust_gain(x, m):
    """g_z = cos φ cos θ / m of SPEC §3 for every member, shape ``(B,)``.

    Parameters
    ----------
    x : ndarray, shape (B, 12)
    m : float or ndarray, shape (B,)
        Mass, kg (a controller passes its nominal m0).

    Examples
    --------
    >>> import numpy as np
    >>> x = np.zeros((1, 12)); x[0, 3] = np.pi / 3
    >>> thrust_gain(x, 0.5).round(6).tolist()
    [1.0]
    """
    out = np.empty(x.shape[0])
    _thrust_gain_batch(_c(x), np.ascontiguousarray(np.atleast_1d(np.asarray(m, dtype=float))),
                       out)
    return out


def _c(a):
    """``a`` as a C-contiguous float array (no copy when it already is one)."""
    if isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(a, dtype=float)


def subsystem_terms(x, p: QuadParams, omega_r=None):
    """Drift and input gains of the subsystems (SPEC §3, (7) and (8)) from :func:`quad_rhs`.

    Evaluating the model once with zero input and zero disturbance gives the drift, so the
    equations are written only in :func:`quad_rhs`.

    Parameters
    ----------
    x : ndarray, shape (B, 12)
    p : QuadParams
        Parameters to evaluate with (the controllers pass their nominal ones).
    omega_r : ndarray, shape (B,), optional
        Net rotor spin for the gyroscopic terms, rad/s (default 0).

    Returns
    -------
    F : ndarray, shape (B, 4)
        Drift of the fully-actuated channels ``[z, φ, θ, ψ]`` (gravity included).
    g : ndarray, shape (B, 4)
        Input gains ``[cos φ cos θ / m, l/I_x, l/I_y, 1/I_z]``.
    f2 : ndarray, shape (B, 2)
        Drift of ``[x, y]``: ``−[K_x ẋ, K_y ẏ]/m``.
    """
    batch = x.shape[0]
    if omega_r is None:
        omega_r = np.zeros(batch)
    d = quad_rhs(0.0, x, np.zeros((batch, 4)), omega_r, np.zeros((1, 6)), p)
    g = np.empty((batch, 4))
    g[:, 0] = thrust_gain(x, p.m)
    g[:, 1] = p.l / p.Ix
    g[:, 2] = p.l / p.Iy
    g[:, 3] = 1.0 / p.Iz
    return d[:, 8:12], g, d[:, 6:8]


def level_input_gains(p: QuadParams, rows: int | None = None):
    """Input gains at level attitude (φ = θ = 0), ``[1/m, l/I_x, l/I_y, 1/I_z]`` (SPEC §3).

    Shape ``(4,)``, or ``(rows, 4)``, one row per parameter row, when ``rows`` is given
    (:func:`subsystem_terms` at the zero state).
    """
    g = subsystem_terms(np.zeros((1 if rows is None else rows, 12)), p)[1]
    return g[0] if rows is None else g


@njit(cache=True, nogil=True)
def _mix(w1, w2, w3, w4, Kp, Cd):
    """``u = M ω²`` for one vehicle (SPEC §2 plus configuration), from the four ω²."""
    return (Kp * (w1 + w2 + w3 + w4), Kp * (w2 - w4), Kp * (w3 - w1),
            Cd * (w2 + w4 - w1 - w3))


@njit(cache=True, nogil=True)
def _unmix(u1, u2, u3, u4, Kp, Cd):
    """``ω² = M⁻¹ u`` for one vehicle, unclipped, from the four inputs."""
    a = u1 / (4.0 * Kp)
    b2 = u2 / (2.0 * Kp)
    b3 = u3 / (2.0 * Kp)
    d = u4 / (4.0 * Cd)
    return a - b3 - d, a + b2 + d, a + b3 - d, a - b2 + d


@njit(cache=True, nogil=True)
def _mix_row(out, w2, Kp, Cd):
    """:func:`_mix` of a row ``w2`` (4,) into ``out`` (4,)."""
    out[0], out[1], out[2], out[3] = _mix(w2[0], w2[1], w2[2], w2[3], Kp, Cd)


@njit(cache=True, nogil=True)
def _unmix_row(out, u, Kp, Cd):
    """:func:`_unmix` of a row ``u`` (4,) into ``out`` (4,)."""
    out[0], out[1], out[2], out[3] = _unmix(u[0], u[1], u[2], u[3], Kp, Cd)


@njit(cache=True, nogil=True)
def _rows(kernel_mix, v, KC):
    out = np.empty_like(v)
    for b in range(v.shape[0]):
        k = KC[b if KC.shape[0] > 1 else 0]
        if kernel_mix:
            _mix_row(out[b], v[b], k[0], k[1])
        else:
            _unmix_row(out[b], v[b], k[0], k[1])
    return out


def _rotor_coeffs(p: QuadParams) -> np.ndarray:
    return np.ascontiguousarray(np.stack(np.broadcast_arrays(
        np.asarray(p.Kp, float), np.asarray(p.Cd, float)), axis=-1).reshape(-1, 2))


def mix(w2, p: QuadParams):
    """Inputs from squared rotor speeds, SPEC §2 plus configuration: ``u = M ω²``.

    Rotor 1 front (+x), 2 left (+y), 3 rear (−x), 4 right (−y); 1 and 3 spin counter-clockwise.

    Parameters
    ----------
    w2 : ndarray, shape (B, 4)
        Squared rotor speeds, rad²/s².
    p : QuadParams

    Returns
    -------
    ndarray, shape (B, 4)
    """
    return _rows(True, np.ascontiguousarray(w2, dtype=float), _rotor_coeffs(p))


def unmix(u, p: QuadParams):
    """Squared rotor speeds that produce ``u``: ``ω² = M⁻¹ u`` (SPEC §2), unclipped.

    Negative entries mean the command is physically infeasible.
    """
    return _rows(False, np.ascontiguousarray(u, dtype=float), _rotor_coeffs(p))


@njit(cache=True, nogil=True)
def _actuate(u_cmd, KC, G, M, lim, ideal, priority, omega, u_out, omega_r, infeasible, saturated,
             u_alloc, rotor_sat):
    """Actuator modes of SPEC §2 / §14.1 for every member; ``lim`` rows are (ω_min², ω_max², decay).

    ``rotors``: the allocation of :mod:`quadsmc.model.allocation` (``u_alloc``, per-rotor
    ``rotor_sat``), then the motor lag on ω; ``ideal`` is SPEC §2's exact application.
    """
    w2 = np.empty(4)
    for b in range(u_cmd.shape[0]):  # rows by index where it is hot (no views per member)
        kb = b if KC.shape[0] > 1 else 0
        Kp, Cd = KC[kb, 0], KC[kb, 1]
        w2[0], w2[1], w2[2], w2[3] = _unmix(u_cmd[b, 0], u_cmd[b, 1], u_cmd[b, 2], u_cmd[b, 3],
                                            Kp, Cd)
        big = max(abs(w2[0]), abs(w2[1]), abs(w2[2]), abs(w2[3]))
        # Relative tolerance: a hover command evaluates to tiny negative ω² by rounding only.
        infeasible[b] = min(w2[0], w2[1], w2[2], w2[3]) < -1e-9 * big
        saturated[b] = False
        if ideal:
            for i in range(4):
                omega[b, i] = np.sqrt(max(w2[i], 0.0))
                rotor_sat[b, i] = False
                u_out[b, i] = u_cmd[b, i]
                u_alloc[b, i] = u_cmd[b, i]
        else:
            lm = lim[b if lim.shape[0] > 1 else 0]
            _allocate_row(u_cmd[b], G[b if G.shape[0] > 1 else 0], M[b if M.shape[0] > 1 else 0],
                          lm[0], lm[1], priority, w2, u_alloc[b], rotor_sat[b])
            for i in range(4):
                saturated[b] = saturated[b] or rotor_sat[b, i]
                wc = np.sqrt(w2[i])
                omega[b, i] = wc + (omega[b, i] - wc) * lm[2]
                w2[i] = omega[b, i] * omega[b, i]
            u_out[b, 0], u_out[b, 1], u_out[b, 2], u_out[b, 3] = _mix(w2[0], w2[1], w2[2], w2[3],
                                                                      Kp, Cd)
        omega_r[b] = rotor_spin_row(omega[b])


@njit(cache=True, nogil=True)
def _degrade_row(u, efficiency, k, w2):
    """:func:`degrade` for one vehicle, in place on ``u`` (4,); ``k`` = ``[K_p, C_d]``."""
    _unmix_row(w2, u, k[0], k[1])
    for i in range(4):
        w2[i] = w2[i] * efficiency[i]
    _mix_row(u, w2, k[0], k[1])


@njit(cache=True, nogil=True)
def _native_step(t, x, u_cmd, omega, d, KC, G, M, lim, ideal, priority, A, bw, c, h, faults,
                 u_out, u_alloc, omega_r, infeasible, saturated, rotor_sat):
    """One step of :class:`NativePlant` for every member (compiled): actuators, faults, RK.

    ``faults`` = ``(P, P_payload, t_payload, efficiency, t_loss, acc, acc_payload)`` from
    :meth:`NativePlant.compiled`: the packed parameters before/after the payload step, the
    rotor efficiencies (empty: none lost) and the wrench accelerations (empty: none), each
    evaluated by :class:`quadsmc.model.faults.Faults`, so only the switching at ``t`` is
    here. Returns ``(x_new, P, d)``, the parameters and disturbances the step used.
    """
    P_pre, P_post, t_pay, eff, t_loss, acc_pre, acc_post = faults
    _actuate(u_cmd, KC, G, M, lim, ideal, priority, omega, u_out, omega_r, infeasible,
             saturated, u_alloc, rotor_sat)
    late = t >= t_pay
    P = P_post if late else P_pre
    if eff.shape[0] > 0 and t >= t_loss:
        _degrade_batch(u_out, eff, KC)
    if acc_pre.shape[0] > 0:
        acc = acc_post if late else acc_pre
        nb = max(d.shape[1], acc.shape[0])
        dw = np.empty((d.shape[0], nb, 6))
        for i in range(d.shape[0]):
            for b in range(nb):
                for q in range(6):
                    dw[i, b, q] = (d[i, b if d.shape[1] > 1 else 0, q]
                                   + acc[b if acc.shape[0] > 1 else 0, q])
        d = dw
    return _rk_batch(x, u_out, omega_r, d, P, h, A, bw, c), P, d


def degrade(u, efficiency, KC):
    """Applied inputs with rotor j's K_p and C_d scaled by ``efficiency[j]`` (SPEC §14.6).

    ``u = M diag(1 − η) M⁻¹ u_healthy``, M the mixing of SPEC §2 (:func:`quadsmc.model.plant.mix`);
    exact for any ``u`` since M is invertible.

    Parameters
    ----------
    u : ndarray, shape (B, 4)
        What healthy rotors would apply.
    efficiency : ndarray, shape (4,)
        ``1 − η_j``.
    KC : ndarray, shape (B|1, 2)
        ``[K_p, C_d]`` per member.

    Examples
    --------
    >>> import numpy as np
    >>> u = np.array([[4.0, 0.0, 0.0, 0.0]])
    >>> degrade(u, np.array([0.5, 1, 1, 1]), np.array([[1.0, 0.1]])).round(3).tolist()
    [[3.5, 0.0, 0.5, 0.05]]
    """
    out = np.array(u, dtype=float)
    _degrade_batch(out, np.ascontiguousarray(efficiency, dtype=float), KC)
    return out


@njit(cache=True, nogil=True)
def _degrade_batch(u, efficiency, KC):
    w2 = np.empty(4)
    for b in range(u.shape[0]):
        _degrade_row(u[b], efficiency, KC[b if KC.shape[0] > 1 else 0], w2)


@njit(cache=True, nogil=True)
def rotor_spin_row(w):
    """Net rotor spin along +z, Ω_r = ω1 + ω3 − ω2 − ω4 (SPEC §2), of one vehicle's ``w`` (4,)."""
    return w[0] + w[2] - w[1] - w[3]


@njit(cache=True, nogil=True)
def _rotor_spin_batch(w, out):
    for b in range(w.shape[0]):
        out[b] = rotor_spin_row(w[b])


def rotor_spin(w):
    """Net rotor spin along +z, Ω_r = ω1 + ω3 − ω2 − ω4 (SPEC §2), shape ``(B,)``.

    Examples
    --------
    >>> import numpy as np
    >>> rotor_spin(np.array([[400.0, 390.0, 410.0, 380.0]])).tolist()
    [40.0]
    """
    out = np.empty(np.shape(w)[0])
    _rotor_spin_batch(_c(w), out)
    return out


@dataclass
class ActuatorState:
    """Motor speeds (rad/s), shape ``(B, 4)``; only the ``rotors`` mode with lag evolves it."""

    omega: np.ndarray


@dataclass(frozen=True)
class Actuators:
    """Map commanded inputs to applied inputs (SPEC §2 actuator modes, §14.1 allocation).

    Parameters
    ----------
    mode : {"ideal", "rotors"}
        ``ideal`` applies the command exactly (the paper's assumption) and flags steps that
        need a negative ω²; ``rotors`` allocates the command to rotor speeds within
        ``[ω_min, ω_max]`` (``allocation``), applies ``M ω²`` and, with ``tau_m > 0``, a
        first-order motor lag on ω.
    omega_min, omega_max : float, optional
        Rotor speed limits, rad/s (default: the vehicle's).
    tau_m : float, optional
        Motor time constant, s (default: the vehicle's). The lag is integrated exactly over
        each plant step with the command held: ω ← ω_c + (ω − ω_c) e^(−dt/τ_m); the updated ω
        is applied during that step. The limits apply to the commanded speeds ω_c.
    allocation : {"priority", "clip"}
        ``rotors`` only: SPEC §14.1's priority allocation (roll/pitch, then thrust, then yaw;
        :mod:`quadsmc.model.allocation`) or each rotor clipped on its own.

    Examples
    --------
    >>> import numpy as np
    >>> from quadsmc.model.vehicles import preset
    >>> p = preset("labbadi")
    >>> act = Actuators("ideal")
    >>> st = act.init(p, 1)
    >>> u, info = act.apply(np.array([[p.m * p.g, 0, 0, 0]]), st, p, 1e-3)
    >>> bool(info["infeasible"][0])
    False
    """

    mode: str = "ideal"
    omega_min: float | None = None
    omega_max: float | None = None
    tau_m: float | None = None
    allocation: str = "priority"

    def __post_init__(self):
        if self.mode not in ("ideal", "rotors"):
            raise ValueError(f"actuators.mode = {self.mode!r}: expected 'ideal' or 'rotors'")
        if self.allocation not in ALLOCATION_MODES:
            raise ValueError(f"actuators.allocation = {self.allocation!r}: expected one of "
                             f"{', '.join(ALLOCATION_MODES)}")
        for name in ("omega_min", "omega_max", "tau_m"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v >= 0):
                raise ValueError(f"actuators.{name} = {v!r}: expected a finite number >= 0")
        if (self.omega_min is not None and self.omega_max is not None
                and self.omega_min >= self.omega_max):
            raise ValueError(f"actuators.omega_min = {self.omega_min!r}: expected less than "
                             f"omega_max = {self.omega_max!r}")

    def limits(self, p: QuadParams):
        lo = p.omega_min if self.omega_min is None else self.omega_min
        hi = p.omega_max if self.omega_max is None else self.omega_max
        tau = p.tau_m if self.tau_m is None else self.tau_m
        if np.any(np.asarray(lo) >= np.asarray(hi)):
            raise ValueError(f"actuators.omega_min = {lo!r}: expected less than omega_max = {hi!r}")
        return lo, hi, tau

    def init(self, p: QuadParams, batch: int) -> ActuatorState:
        """Motors start at the hover speed (zero when the vehicle has no rotor data)."""
        w0 = p.hover_omega() if p.has_rotors else 0.0
        return ActuatorState(omega=np.broadcast_to(np.asarray(w0, float)[..., None], (batch, 4)).copy())

    def apply(self, u_cmd, state: ActuatorState, p: QuadParams, dt: float):
        """Applied inputs for one plant step.

        Returns
        -------
        u : ndarray, shape (B, 4)
            Applied inputs.
        info : dict
            ``omega_r`` (B,), ``infeasible`` (B,) bool (a negative ω² was needed),
            ``saturated`` (B,) bool (``rotors``: a rotor limit was active), ``rotor_saturated``
            (B, 4) bool per rotor, ``u_alloc`` (B, 4) the allocated (limit-respecting)
            command before the motor lag, ``omega`` (B, 4) the rotor speeds applied, rad/s.
        """
        batch = u_cmd.shape[0]
        if not p.has_rotors:
            if self.mode == "rotors":
                raise ValueError(
                    f"actuators.mode = 'rotors': vehicle {p.name!r} has no rotor data (Kp, Cd); "
                    "expected mode 'ideal'")
            false = np.zeros(batch, bool)
            return u_cmd, {"omega_r": np.zeros(batch), "infeasible": false, "saturated": false,
                           "rotor_saturated": np.zeros((batch, 4), bool), "u_alloc": u_cmd,
                           "omega": state.omega}
        KC, G, M, lim = self._coefficients(p, dt)
        u_out = np.empty((batch, 4))
        u_alloc = np.empty((batch, 4))
        omega_r = np.empty(batch)
        infeasible = np.empty(batch, bool)
        saturated = np.empty(batch, bool)
        rotor_sat = np.empty((batch, 4), bool)
        _actuate(np.ascontiguousarray(u_cmd, dtype=float), KC, G, M, lim, self.mode == "ideal",
                 self.allocation == "priority", state.omega, u_out, omega_r, infeasible,
                 saturated, u_alloc, rotor_sat)
        return u_out, {"omega_r": omega_r, "infeasible": infeasible, "saturated": saturated,
                       "rotor_saturated": rotor_sat, "u_alloc": u_alloc, "omega": state.omega}

    def _coefficients(self, p: QuadParams, dt: float):
        """Rotor coefficients (B|1, 2), allocation matrices G, M (B|1, 4, 4) and limits
        (B|1, 3), computed once per (params, dt)."""
        key = (id(p), dt)
        cache = self.__dict__.get("_cache")
        if cache is None or cache[0] != key:
            lo, hi, tau = self.limits(p)
            tau = np.asarray(tau, float)
            decay = np.where(tau > 0, np.exp(-dt / np.maximum(tau, 1e-300)), 0.0)
            lim = np.stack(np.broadcast_arrays(np.asarray(lo, float) ** 2,
                                               np.asarray(hi, float) ** 2, decay), axis=-1)
            KC = _rotor_coeffs(p)
            G, M = plus_matrices(KC[:, 0], KC[:, 1])
            cache = (key, KC, G, M, np.ascontiguousarray(lim.reshape(-1, 3)), p)
            object.__setattr__(self, "_cache", cache)  # frozen dataclass: a private memo only
        return cache[1], cache[2], cache[3], cache[4]


# -- the compiled plant interface -----------------------------------------------------------

@dataclass(frozen=True)
class CompiledPlant:
    """How a plant steps inside the compiled loop (:mod:`quadsmc.simulation.compiled`),
    declared on its record's class as ``__compiled_plant__``, as a law's kernels are found
    through its gains record (:mod:`quadsmc.controllers.compiled`).

    Parameters
    ----------
    step : numba dispatcher
        ``step(plant, t, x, u_cmd, d, frozen, u_app, u_alloc, infeasible, saturated)`` →
        ``(x_new, aux)``: one plant step of every member from ``t`` holding ``u_cmd`` (B, 4),
        ``d`` the step's row of :meth:`Plant.disturbance_steps`, ``frozen`` (B,) the members
        the loop has stopped; writes the applied input ``u_app``, the allocated command
        ``u_alloc`` (B, 4) and the flags (B,). ``aux``: what :attr:`truth` needs.
    signals : numba dispatcher
        ``signals(plant, u_alloc, fsig, bsig, fc, bc)``: the plant's logged signals
        (:attr:`Plant.compiled_signals`) after a control step's plant steps, float ones from
        column ``fc`` of ``fsig``, bool ones from ``bc`` of ``bsig``.
    truth : bool
        Whether the plant is the SPEC §2 model, whose ``aux`` is ``(P, δ stages, Ω_r)`` for
        the estimator truth of SPEC §14.3 (otherwise the truth is NaN).
    """

    step: object
    signals: object
    truth: bool = False


def _compiled_plant(record_type):
    cls = getattr(record_type, "instance_class", None)
    return getattr(cls, "__compiled_plant__", None) if cls is not None else None


def plant_step(plant, t, x, u_cmd, d, frozen, u_app, u_alloc, infeasible, saturated):
    """A plant record's step (:class:`CompiledPlant`), from compiled code."""
    raise TypeError("plant_step: compiled code only")


def plant_signals(plant, u_alloc, fsig, bsig, fc, bc):
    """A plant record's logged signals (:class:`CompiledPlant`), from compiled code."""
    raise TypeError("plant_signals: compiled code only")


@overload(plant_step, inline="always")
def _plant_step(plant, t, x, u_cmd, d, frozen, u_app, u_alloc, infeasible, saturated):
    kernels = _compiled_plant(plant)
    if kernels is None:
        return None
    fn = kernels.step

    def impl(plant, t, x, u_cmd, d, frozen, u_app, u_alloc, infeasible, saturated):
        return fn(plant, t, x, u_cmd, d, frozen, u_app, u_alloc, infeasible, saturated)
    return impl


@overload(plant_signals, inline="always")
def _plant_signals(plant, u_alloc, fsig, bsig, fc, bc):
    kernels = _compiled_plant(plant)
    if kernels is None:
        return None
    fn = kernels.signals

    def impl(plant, u_alloc, fsig, bsig, fc, bc):
        fn(plant, u_alloc, fsig, bsig, fc, bc)
    return impl


class NativeFaults(NamedTuple):
    """The faults of SPEC §14.6 as :func:`_native_step` switches them: the packed parameters
    before and after the payload step (1 or B rows), its time, the rotor efficiencies
    ``1 − η`` (empty: none lost), the loss time and the wrench accelerations before and
    after the payload step (empty: no wrench), each evaluated by
    :class:`~quadsmc.model.faults.Faults`."""

    P: np.ndarray
    P_post: np.ndarray
    t_pay: float
    eff: np.ndarray
    t_loss: float
    acc: np.ndarray
    acc_post: np.ndarray

    per_member = ("P", "P_post", "acc", "acc_post")


class NativeRecord(NamedTuple):
    """:class:`NativePlant` as a compiled record: rotor coefficients ``KC`` (1|B, 2),
    allocation matrices ``G``, ``M`` (1|B, 4, 4), limits ``lim`` (1|B, 3) (SPEC §14.1),
    the actuator mode, the Runge–Kutta tableau ``A, bw, c``, the step ``h``, the faults, the
    rotor speeds ``omega`` (B, 4, advanced in place) and per-step scratch (Ω_r, the per-rotor
    saturation)."""

    KC: np.ndarray
    G: np.ndarray
    M: np.ndarray
    lim: np.ndarray
    ideal: bool
    priority: bool
    A: np.ndarray
    bw: np.ndarray
    c: np.ndarray
    h: float
    faults: NativeFaults
    omega: np.ndarray
    omega_r: np.ndarray
    rsat: np.ndarray

    per_member = ("KC", "G", "M", "lim", "omega", "omega_r", "rsat")


@njit(cache=True, nogil=True)
def _native_record_step(plant, t, x, u_cmd, d, frozen, u_app, u_alloc, infeasible, saturated):
    """:func:`_native_step` of a :class:`NativeRecord` (the loop's frozen members fly on:
    the loop restores their states)."""
    x_new, P, dj = _native_step(t, x, u_cmd, plant.omega, d, plant.KC, plant.G, plant.M,
                                plant.lim, plant.ideal, plant.priority, plant.A, plant.bw,
                                plant.c, plant.h, plant.faults, u_app, u_alloc, plant.omega_r,
                                infeasible, saturated, plant.rsat)
    return x_new, (P, dj, plant.omega_r)


@njit(cache=True, nogil=True)
def _native_record_signals(plant, u_alloc, fsig, bsig, fc, bc):
    """``rotor_speed``, ``u_alloc``, ``rotor_saturated`` (``rotors`` mode)."""
    for b in range(u_alloc.shape[0]):
        for i in range(4):
            fsig[b, fc + i] = plant.omega[b, i]
            fsig[b, fc + 4 + i] = u_alloc[b, i]
            bsig[b, bc + i] = plant.rsat[b, i]


NativeRecord.__compiled_plant__ = CompiledPlant(_native_record_step, _native_record_signals,
                                                truth=True)

#: Signals of :class:`NativePlant` in ``rotors`` mode, in its order: (name, is_bool, width).
NATIVE_SIGNALS = (("rotor_speed", False, 4), ("u_alloc", False, 4), ("rotor_saturated", True, 4))


class Plant(ABC):
    """What the simulation loop integrates between control steps (SPEC §12).

    :func:`quadsmc.simulation.loop` owns the loop (measurement, control, divergence, logging) and
    asks a plant for one step of ``dt`` at a time. :class:`NativePlant` is the SPEC §2
    model; :class:`quadsmc.plants.rotorpy.RotorPyPlant` flies RotorPy's vehicle instead.
    """

    name = "plant"

    def __init__(self):
        #: Extra per-step signals to log, refreshed by :meth:`step` (name → ``(B, …)``).
        self.signals: dict[str, np.ndarray] = {}
        #: The last step's allocated command ``(B, 4)``: what the rotor limits let through,
        #: before any motor lag (SPEC §14.1); the loop hands it to the controller's
        #: anti-windup (SPEC §14.2). ``None``: the command passed unchanged.
        self.u_allocated: np.ndarray | None = None

    @abstractmethod
    def start(self, x0: np.ndarray) -> None:
        """Reset to the initial states ``x0`` of shape ``(B, 12)``."""

    @abstractmethod
    def step(self, t: float, i: int, x: np.ndarray, u_cmd: np.ndarray, active: np.ndarray):
        """Advance from ``t`` (plant step ``i``) by one step, holding ``u_cmd``.

        Parameters
        ----------
        t : float
            Time at the start of the step, s.
        i : int
            Index of the plant step (``t = i · dt``).
        x : ndarray, shape (B, 12)
            States at ``t`` (SPEC §1 layout).
        u_cmd : ndarray, shape (B, 4)
            Commanded inputs.
        active : ndarray of bool, shape (B,)
            Members still flying (the loop freezes the others; a plant may skip them).

        Returns
        -------
        x_new : ndarray, shape (B, 12)
        u_applied : ndarray, shape (B, 4)
            What the vehicle actually received, in the same units as ``u_cmd``.
        infeasible, saturated : ndarray of bool, shape (B,)
            The command needed a negative rotor thrust / hit a rotor limit.
        """

    def metadata(self) -> dict:
        """What to record about the plant in the results."""
        return {"name": self.name}

    def compiled(self):
        """The plant as a compiled record (:class:`CompiledPlant`), or ``None`` when it can
        only step in Python (the default). Call after :meth:`start`."""
        return None

    #: The signals the compiled record logs, in :attr:`signals`' order: (name, is_bool, width).
    compiled_signals: tuple = ()

    def disturbance_steps(self, i: int, n: int):
        """What the compiled record's step reads per plant step, for steps ``i … i + n − 1``:
        an array whose first axis is the step and whose second-to-last axis holds 1 or B
        members (the native plant's stage-time disturbances, RotorPy's winds)."""
        raise NotImplementedError(f"plant {self.name!r} has no compiled form")

    def truth_inputs(self):
        """What the estimator truth (SPEC §14.3) needs from the last :meth:`step`, or ``None``.

        ``(P, omega_r, delta)``: packed true parameters (B or 1, 13), Ω_r of the applied rotor
        speeds (B,) and the disturbance at the step's start (B or 1, 6), for
        :func:`quadsmc.model.truth.estimator_truth`. ``None`` (the default) means this plant is not
        the SPEC §2 model, and the truth is logged as NaN.
        """
        return None


class NativePlant(Plant):
    """The SPEC §2 model: actuators, then one Runge–Kutta step with stage-time disturbances.

    Parameters
    ----------
    params : QuadParams
        True parameters (floats or ``(B,)`` arrays).
    actuators : Actuators
    disturbance : object with ``evaluate(times, batch) -> (T, B or 1, 6)``
        E.g. :class:`quadsmc.scenario.disturbances.Disturbance`.
    dt : float
        Plant step, s.
    tableau : Tableau
        Integration method (RK4 by default, SPEC §12).
    block : int
        Plant steps whose stage-time disturbances are evaluated in one vectorized call.
    faults : Faults, optional
        Payload, motor loss and external wrench of SPEC §14.6 (:mod:`quadsmc.model.faults`).

    Examples
    --------
    >>> from quadsmc.model.vehicles import preset
    >>> from quadsmc.scenario.disturbances import Disturbance
    >>> p = preset("labbadi")
    >>> plant = NativePlant(p, Actuators(), Disturbance(), 1e-3)
    >>> x = np.zeros((1, 12)); plant.start(x)
    >>> x1, u, inf, sat = plant.step(0.0, 0, x, np.array([[p.m * p.g, 0, 0, 0]]), np.ones(1, bool))
    >>> float(np.abs(x1).max())
    0.0
    """

    name = "quadsmc"

    def __init__(self, params: QuadParams, actuators: Actuators, disturbance, dt: float,
                 tableau=RK4, block: int = 512, faults=None):
        super().__init__()
        self.params, self.actuators, self.disturbance = params, actuators, disturbance
        self.faults = faults if faults is not None and faults.active else None
        self.dt, self.tableau, self.block = float(dt), tableau, int(block)
        self._nodes = np.unique(tableau.c)
        self._stage = [int(np.searchsorted(self._nodes, c)) for c in tableau.c]

    def start(self, x0):
        self.batch = x0.shape[0]
        self._P = pack_params(self.params, self.batch)
        self._act = self.actuators.init(self.params, self.batch)
        self._d, self._d0 = None, 0
        self._kernel = self.compiled()

    def _disturbances(self, i):
        """Stage-time disturbances of plant step ``i``, ``(s, B or 1, 6)``."""
        if self._d is None or not self._d0 <= i < self._d0 + self._d.shape[0]:
            self._d = self.stage_disturbances(self.disturbance, i, self.block, self.batch)
            self._d0 = i
        return self._d[i - self._d0]

    def stage_disturbances(self, disturbance, i: int, n: int, batch: int):
        """``disturbance`` (an object with ``evaluate``, as the plant's own) at this plant's
        Runge–Kutta stage times of plant steps ``i … i + n − 1``: ``(n, s, batch or 1, 6)``."""
        steps = np.arange(i, i + n)
        times = ((steps[:, None] + self._nodes[None, :]) * self.dt).ravel()
        d = disturbance.evaluate(times, batch)
        d = d.reshape(n, self._nodes.size, -1, 6)
        return np.ascontiguousarray(d[:, self._stage])

    def disturbance_steps(self, i: int, n: int):
        """Stage-time disturbances of plant steps ``i … i + n − 1``, ``(n, s, B or 1, 6)``,
        from the same blocks :meth:`step` evaluates."""
        parts, end = [], i + n
        while i < end:
            self._disturbances(i)
            j = min(end, self._d0 + self._d.shape[0])
            parts.append(self._d[i - self._d0:j - self._d0])
            i = j
        return parts[0] if len(parts) == 1 else np.ascontiguousarray(np.concatenate(parts))

    @property
    def compiled_signals(self):
        return NATIVE_SIGNALS if self.actuators.mode == "rotors" else ()

    def compiled(self):
        """This plant as a :class:`NativeRecord` (its rotor speeds are :attr:`_act`'s, so
        either loop advances the same arrays), or ``None`` when it cannot step compiled (a
        vehicle without rotor data). Call after :meth:`start`.

        The faults hold the parameters, efficiencies and wrench accelerations
        :class:`~quadsmc.model.faults.Faults` gives before and after its switching times.
        """
        if not self.params.has_rotors:
            return None
        act = self.actuators
        KC, G, M, lim = act._coefficients(self.params, self.dt)
        A, bw, c = self.tableau.arrays()
        P, f = self._P, self.faults
        none = np.zeros((0, 6))
        if f is None:
            faults = NativeFaults(P, P, np.inf, np.zeros(0), np.inf, none, none)
        else:
            t_pay = f.payload_t if f.payload else np.inf
            P_post = f.with_mass(P, f.payload_t)
            eff = f.efficiency(np.inf)
            acc = ((f.accelerations(P, 0.0), f.accelerations(P_post, 0.0)) if f.has_wrench
                   else (none, none))
            faults = NativeFaults(
                P, np.ascontiguousarray(P_post), float(t_pay),
                np.zeros(0) if eff is None else np.ascontiguousarray(eff, dtype=float),
                float(f.motor_loss_t), *(np.ascontiguousarray(a, dtype=float) for a in acc))
        B = self.batch
        return NativeRecord(KC, G, M, lim, act.mode == "ideal", act.allocation == "priority",
                            A, bw, c, self.dt, faults, self._act.omega, np.empty(B),
                            np.empty((B, 4), bool))

    def step(self, t, i, x, u_cmd, active):
        rec = self._kernel
        if rec is not None:
            B = self.batch
            u_app, u_alloc = np.empty((B, 4)), np.empty((B, 4))
            inf, sat = np.empty(B, bool), np.empty(B, bool)
            x_new, (P, d, omega_r) = _native_record_step(
                rec, float(t), _c(x), _c(u_cmd), self._disturbances(i), ~active, u_app,
                u_alloc, inf, sat)
            self.u_allocated = u_alloc
            if not rec.ideal:
                self.signals = {"rotor_speed": self._act.omega.copy(), "u_alloc": u_alloc,
                                "rotor_saturated": rec.rsat.copy()}
            self._last = (P, omega_r.copy(), d)
            return x_new, u_app, inf, sat
        u_app, info = self.actuators.apply(u_cmd, self._act, self.params, self.dt)
        self.u_allocated = info["u_alloc"]
        if self.actuators.mode == "rotors":
            self.signals = {"rotor_speed": info["omega"].copy(), "u_alloc": info["u_alloc"],
                            "rotor_saturated": info["rotor_saturated"]}
        d, P = self._disturbances(i), self._P
        f = self.faults
        if f is not None:  # SPEC §14.6, held over the step from its start
            P = f.with_mass(P, t)
            eff = f.efficiency(t)
            if eff is not None:
                u_app = degrade(u_app, eff, _rotor_coeffs(self.params))
            if f.has_wrench:
                d = d + f.accelerations(P, t)[None]
        x_new = rk_quad_step(x, u_app, info["omega_r"], d, P, self.dt, self.tableau)
        self._last = (P, info["omega_r"], d)
        return x_new, u_app, info["infeasible"], info["saturated"]

    def truth_inputs(self):
        P, omega_r, d = self._last
        return P, omega_r, d[0]  # tableau stage 0 is the step's start (c_1 = 0)

    def metadata(self) -> dict:
        out = {"name": self.name, "actuators": self.actuators.mode, "method": self.tableau.name}
        if self.faults is not None:
            out["faults"] = _fault_record(self.faults)
        if self.actuators.mode == "rotors":
            out["allocation"] = self.actuators.allocation
        return out


def _fault_record(f) -> dict:
    """The faults of a plant, for its metadata."""
    return {"payload": f.payload, "payload_t": f.payload_t, "motor_loss": list(f.motor_loss),
            "motor_loss_t": f.motor_loss_t, "force": f.force.tolist(), "torque": f.torque.tolist()}
