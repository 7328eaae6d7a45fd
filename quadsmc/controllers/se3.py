"""Geometric tracking control on SE(3) (Lee, Leok, McClamroch 2010), mapped onto our plant.

Source: T. Lee, M. Leok, N. H. McClamroch, "Geometric tracking control of a quadrotor UAV on
SE(3)", 49th IEEE Conference on Decision and Control, 2010, pp. 5420–5425, the thrust and moment of their tracking controller
(their z axis points down; here z is up, SPEC §1). With R = Rz(ψ)Ry(θ)Rx(φ) the rotation of
the current ZYX Euler angles, e_x = p − p_d, e_v = v − v_d::

    F_d = m0 ( −k_x e_x − k_v e_v + p̈_d − a0 )        a0 = nominal drift [f2,0; F0_z]
    f   = F_d · R e3                                     (u1; a0 carries −g e3 and drag)
    b3d = F_d/‖F_d‖,  b1d ∝ b2c × b3d,  b2c = [−sin ψ_d, cos ψ_d, 0],  b2d = b3d × b1d
    e_R = ½ (R_dᵀR − RᵀR_d)^∨,  e_Ω = Ω − RᵀR_d Ω_d
    α_d = −k_R e_R − k_Ω e_Ω − (Ω^ RᵀR_d Ω_d − RᵀR_d Ω̇_d)

k_x, k_v are Lee's gains divided by m, and k_R, k_Ω Lee's divided by J (per body axis), so
the gains do not depend on the mass and inertia; Lee's moment would be M = J α_d + Ω × JΩ.
b1d is built from b2c (not Lee's b3d × b1c) so that the ZYX yaw of R_d equals
ψ_d exactly, the convention of our plant and of the yaw metrics.

**Mapping onto u1..u4: an Euler-rate mapping, not Lee's moment.** Our plant (SPEC §2,
(1)–(3)) writes Euler-angle accelerations with the inputs (l/I_x)u2, (l/I_y)u3, u4/I_z. The
desired body angular acceleration α_d is turned into desired Euler-angle accelerations by the
ZYX kinematics Ω = W(η)η̇, Ω̇ = Wη̈ + Ẇη̇, so η̈_d = W⁻¹(α_d − Ẇη̇), and the nominal model is
inverted through :func:`~quadsmc.model.plant.subsystem_terms`: u_i = (η̈_d,i − F0_i)/g0_i. On this
plant that gives Ω̇ = α_d up to the model error, i.e. Lee's closed loop. The applied moment
(l u2, l u3, u4) is *not* Lee's M = Jα_d + Ω×JΩ: the two agree near hover and part with the
tilt, because (1)–(3) are not rigid-body dynamics away from it. Measured on the labbadi vehicle
(6 s runs, paper steps from rest and a recovery from 57° of roll): |(l u2, l u3, u4) − M| is
below 0.04 N·m (median 3 % of |M|) under 5° of tilt, up to 0.06 N·m (median 10–17 %) at 5–20°,
and up to 0.7–1.9 N·m (median 30–40 %) above 20°. On a true rigid body (RotorPy) se3
therefore flies this mapping, not Lee's law. Thrust needs no mapping: R e3 is the thrust
direction of (4)–(6).

Feedforward Ω_d, Ω̇_d (optional) are backward differences over the control step of the
reference's own desired attitude R_d,ff, built as R_d from F_ff = m0 (p̈_d − a0(v_d)) (no
feedback, drift at the reference velocity), and of its Ω_d (the jerk of the reference is not
available to the controller). Differencing the R_d of the feedback instead would difference
the measurement noise twice: with 0.05 m/s of velocity noise Ω̇_d had a standard deviation of
~1.4·10⁴ rad/s² at a 2 ms step and se3 diverged (docs/baselines.md).

The law is one compiled kernel, :func:`_se3_law`, looping over members; the kinematics
(R, W, Ẇη̇, the ZYX angles of R_d) are compiled row functions that the public functions
:func:`euler_to_rotation`, :func:`rotation_to_euler` and :func:`euler_rate_matrix` wrap.
Divisions follow NumPy (inf/NaN, no exception), as the NumPy law this replaced did.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
from numba import njit

from quadsmc.model.plant import _rhs_row, level_input_gains, pack_params
from quadsmc.controllers._member import check_members, member_gain
from quadsmc.controllers.base import ControllerState, Gains, Track, VehicleController
from quadsmc.controllers.cascade import _limit_tilt_row
from quadsmc.controllers.compiled import CompiledLaw
from quadsmc.controllers.errors import tracking_error_row
from quadsmc.controllers.guards import floor_row, thrust_floor
from quadsmc.model.autogains import _se3
from quadsmc.controllers.facts import register

__all__ = ["SE3", "SE3Gains", "euler_to_rotation", "rotation_to_euler", "euler_rate_matrix"]

#: Per-member gains of :class:`SE3`, in the row order of its packed gain array.
MEMBER_GAINS = ("kx", "kv", "kR", "kOmega")
#: Float signals of :class:`SE3`, each ``(B, 3)``, in the order of the kernel's columns.
_SIGNALS = ("att_ref", "e", "e_R", "e_Omega", "alpha_d")
#: Columns of the float signals: the five above, then the thrust ``f``.
_N_FLOAT = 3 * len(_SIGNALS) + 1
#: The ``feedforward`` gain's values, as the kernel's codes.
FEEDFORWARD = {"off": 0, "reference": 1, "feedback": 2}
_FF_OFF, _FF_REFERENCE, _FF_FEEDBACK = 0, 1, 2


# -- row functions (compiled): the kinematics, written once --------------------------------
@njit(cache=True, nogil=True)
def _rotation_row(R, phi, theta, psi):
    """``R = Rz(ψ)Ry(θ)Rx(φ)`` (SPEC §1), body → inertial, into the 3×3 ``R``."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    R[0, 0] = cp * ct
    R[0, 1] = cp * st * sf - sp * cf
    R[0, 2] = cp * st * cf + sp * sf
    R[1, 0] = sp * ct
    R[1, 1] = sp * st * sf + cp * cf
    R[1, 2] = sp * st * cf - cp * sf
    R[2, 0] = -st
    R[2, 1] = ct * sf
    R[2, 2] = ct * cf


@njit(cache=True, nogil=True)
def _euler_row(out, R):
    """ZYX angles ``[φ, θ, ψ]`` of the 3×3 rotation ``R`` into ``out`` (3,)."""
    out[0] = np.arctan2(R[2, 1], R[2, 2])
    out[1] = -np.arcsin(min(max(R[2, 0], -1.0), 1.0))
    out[2] = np.arctan2(R[1, 0], R[0, 0])


@njit(cache=True, nogil=True)
def _rate_matrix_row(W, phi, theta):
    """``W(η)`` with body rates Ω = W η̇ for ZYX angles, into the 3×3 ``W``."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    W[0, 0] = 1.0
    W[0, 1] = 0.0
    W[0, 2] = -st
    W[1, 0] = 0.0
    W[1, 1] = cf
    W[1, 2] = sf * ct
    W[2, 0] = 0.0
    W[2, 1] = -sf
    W[2, 2] = cf * ct


@njit(cache=True, nogil=True)
def _wdot_etadot_row(out, x):
    """``Ẇ(η, η̇) η̇``, the velocity part of Ω̇ = Wη̈ + Ẇη̇, of the state row ``x`` (12,)."""
    phi, theta = x[3], x[4]
    dphi, dtheta, dpsi = x[9], x[10], x[11]
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    out[0] = -ct * dtheta * dpsi
    out[1] = -sf * dphi * dtheta + (cf * ct * dphi - sf * st * dtheta) * dpsi
    out[2] = -cf * dphi * dtheta + (-sf * ct * dphi - cf * st * dtheta) * dpsi


@njit(cache=True, nogil=True)
def _cross_row(out, a, b):
    """``out = a × b`` for 3-vectors."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True, nogil=True, error_model="numpy")
def _normalize_row(v):
    """``v ← v / ‖v‖`` in place."""
    n = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    for i in range(3):
        v[i] /= n


@njit(cache=True, nogil=True, error_model="numpy")
def _desired_rotation_row(Rd, F, psi_d, b1, b2, b3, b2c):
    """``R_d = [b1d b2d b3d]`` of the force ``F`` (3,) and yaw ``ψ_d``: b3d = F/‖F‖,
    b1d ∝ b2c × b3d, b2d = b3d × b1d (``b1, b2, b3, b2c`` 3-vector scratch)."""
    n = np.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2])
    for i in range(3):
        b3[i] = F[i] / n
    b2c[0] = -np.sin(psi_d)
    b2c[1] = np.cos(psi_d)
    b2c[2] = 0.0
    _cross_row(b1, b2c, b3)
    _normalize_row(b1)
    _cross_row(b2, b3, b1)
    for i in range(3):
        Rd[i, 0] = b1[i]
        Rd[i, 1] = b2[i]
        Rd[i, 2] = b3[i]


@njit(cache=True, nogil=True, error_model="numpy")
def _solve3_row(out, A, rhs, LU):
    """``out = A⁻¹ rhs`` for a 3×3 ``A`` by Gaussian elimination with partial pivoting
    (``LU`` a 3×3 scratch array)."""
    for i in range(3):
        out[i] = rhs[i]
        for j in range(3):
            LU[i, j] = A[i, j]
    for k in range(3):
        p = k
        for i in range(k + 1, 3):
            if abs(LU[i, k]) > abs(LU[p, k]):
                p = i
        if p != k:
            for j in range(3):
                LU[k, j], LU[p, j] = LU[p, j], LU[k, j]
            out[k], out[p] = out[p], out[k]
        for i in range(k + 1, 3):
            f = LU[i, k] / LU[k, k]
            for j in range(k + 1, 3):
                LU[i, j] -= f * LU[k, j]
            out[i] -= f * out[k]
    for k in range(2, -1, -1):
        s = out[k]
        for j in range(k + 1, 3):
            s -= LU[k, j] * out[j]
        out[k] = s / LU[k, k]


@njit(cache=True, nogil=True)
def _rotation_batch(phi, theta, psi, out):
    for b in range(phi.shape[0]):
        _rotation_row(out[b], phi[b], theta[b], psi[b])


@njit(cache=True, nogil=True)
def _euler_batch(R, out):
    for b in range(R.shape[0]):
        _euler_row(out[b], R[b])


@njit(cache=True, nogil=True)
def _rate_matrix_batch(phi, theta, out):
    for b in range(phi.shape[0]):
        _rate_matrix_row(out[b], phi[b], theta[b])


@njit(cache=True, nogil=True)
def _wdot_etadot_batch(x, out):
    for b in range(x.shape[0]):
        _wdot_etadot_row(out[b], x[b])


def _angles(*arrays):
    """Broadcast angle arrays and flatten them to C-contiguous 1-D float arrays."""
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in arrays))
    return arrs[0].shape, [np.ascontiguousarray(a).reshape(-1) for a in arrs]


def euler_to_rotation(phi, theta, psi):
    """R = Rz(ψ)Ry(θ)Rx(φ) (SPEC §1), shape ``(B, 3, 3)``, body → inertial.

    Any common shape of the angles works: the result has that shape plus ``(3, 3)``.

    Examples
    --------
    >>> import numpy as np
    >>> R = euler_to_rotation(np.array([0.1]), np.array([-0.2]), np.array([0.3]))
    >>> np.allclose(R[0] @ R[0].T, np.eye(3)), np.round(rotation_to_euler(R), 6).tolist()
    (True, [[0.1, -0.2, 0.3]])
    """
    shape, (f, t, p) = _angles(phi, theta, psi)
    out = np.empty((f.size, 3, 3))
    _rotation_batch(f, t, p, out)
    return out.reshape(shape + (3, 3))


def rotation_to_euler(R):
    """ZYX angles ``[φ, θ, ψ]``, shape ``(B, 3)``, of rotation matrices ``(B, 3, 3)``."""
    R = np.asarray(R, dtype=float)
    Rc = np.ascontiguousarray(R).reshape(-1, 3, 3)
    out = np.empty((Rc.shape[0], 3))
    _euler_batch(Rc, out)
    return out.reshape(R.shape[:-2] + (3,))


def euler_rate_matrix(phi, theta):
    """W(η) with body rates Ω = W η̇ for ZYX angles, shape ``(B, 3, 3)``."""
    shape, (f, t) = _angles(phi, theta)
    out = np.empty((f.size, 3, 3))
    _rate_matrix_batch(f, t, out)
    return out.reshape(shape + (3, 3))


# -- the law (compiled) ---------------------------------------------------------------------
@njit(cache=True, nogil=True, error_model="numpy")
def _se3_law(x, r, dr, ddr, ddr_ff, G, P, g_in, u1_min, tan_tilt, dt, feedforward, history,
             Rd_prev, Wd_prev, u, fsig, bsig, fc, bc):
    """The SE(3) law of the module docstring for every member (compiled).

    Per member b (gain row, parameter row and reference row b, or 0 when shared):

    - drift from :func:`quadsmc.model.plant._rhs_row` with zero input, disturbance and rotor spin,
      as :func:`quadsmc.model.plant.subsystem_terms` does: a0 = ẍ, ÿ, z̈ drift, F0 = η̈ drift
    - F_d = m0 (−k_x e_x − k_v e_v + p̈_d − a0), vertical part floored at ``u1_min``,
      horizontal part scaled to ≤ tan(tilt_max) F_z (``tilt_limited``)
    - b3d, b1d ∝ b2c × b3d, b2d = b3d × b1d, R_d = [b1d b2d b3d]; f = max(F_d · R e3, 0)
    - feedforward (``feedforward`` a code of :data:`FEEDFORWARD`; ``history[b]`` previous
      R_d,ff / Ω_d available: 0, 1 or 2, counted up here): R_d,ff as R_d from
      F_ff = m0 (p̈_ff − a0(v_d)),
      p̈_ff = ``ddr_ff``, a0 at the reference velocity ("reference"), or R_d itself ("feedback");
      Ω_d = (½(A − Aᵀ))^∨/dt with A = R_d,ff,prevᵀ R_d,ff, Ω̇_d = (Ω_d − Ω_d,prev)/dt
    - e_R = ½(R_dᵀR − RᵀR_d)^∨, e_Ω = Ω − RᵀR_d Ω_d, Ω = W η̇
    - α_d = −k_R e_R − k_Ω e_Ω − Ω × RᵀR_d Ω_d + RᵀR_d Ω̇_d
    - η̈_d = W⁻¹(α_d − Ẇη̇), u_{2..4} = (η̈_d − F0) / g0

    Shapes: ``x`` (B, 12); ``r, dr, ddr`` (B or 1, 4); ``G`` (B or 1, 4, 3) gains in the
    order :data:`MEMBER_GAINS`; ``ddr_ff`` like ``ddr``; ``P`` (B or 1, 13) packed nominal parameters; ``g_in``
    (B or 1, 4) nominal input gains; ``u1_min`` (B or 1,); ``Rd_prev`` (B, 3, 3),
    ``Wd_prev`` (B, 3) and ``history`` (B,) int, updated in place. Outputs: ``u`` (B, 4) and
    the signals of :attr:`SE3.compiled` (:data:`_SIGNALS`, three columns each, then ``f``)
    from column ``fc`` of ``fsig`` (B, ·), ``tilt_limited`` at column ``bc`` of ``bsig``.
    """
    B = x.shape[0]
    drift = np.empty(12)
    drift_ff = np.empty(12)
    xr = np.empty(12)
    F_ff = np.empty(3)
    Rd_ff = np.empty((3, 3))
    u0 = np.zeros(4)
    d0 = np.zeros(6)
    F = np.empty(3)
    b1 = np.empty(3)
    b2 = np.empty(3)
    b3 = np.empty(3)
    b2c = np.empty(3)
    R = np.empty((3, 3))
    Rd = np.empty((3, 3))
    M = np.empty((3, 3))
    W = np.empty((3, 3))
    LU = np.empty((3, 3))
    Wd = np.zeros(3)
    dWd = np.zeros(3)
    Om = np.empty(3)
    Wdb = np.empty(3)
    cr = np.empty(3)
    rhs = np.empty(3)
    wde = np.empty(3)
    dde = np.empty(3)
    ang = np.empty(3)
    for b in range(B):
        gb = G[b if G.shape[0] > 1 else 0]
        Pb = P[b if P.shape[0] > 1 else 0]
        gi = g_in[b if g_in.shape[0] > 1 else 0]
        rb = b if r.shape[0] > 1 else 0
        drb = b if dr.shape[0] > 1 else 0
        ddrb = b if ddr.shape[0] > 1 else 0
        ffb = b if ddr_ff.shape[0] > 1 else 0
        xb = x[b]
        _rhs_row(drift, xb, u0, 0.0, d0, Pb)
        m0 = Pb[0]
        u1m = u1_min[b if u1_min.shape[0] > 1 else 0]
        for i in range(3):
            ex, ev = tracking_error_row(xb, i, r[rb, i], dr[drb, i])
            fsig[b, fc + 3 + i] = ex
            F[i] = m0 * (-gb[0, i] * ex - gb[1, i] * ev + ddr[ddrb, i] - drift[6 + i])
        # Tilt limit: vertical part floored, horizontal part scaled to ≤ tan(tilt_max)·F_z
        # (the cascade's u1 floor and tilt limit, SPEC §4 steps 2–3, on the force vector).
        F[2] = floor_row(F[2], u1m)
        bsig[b, bc] = _limit_tilt_row(F, tan_tilt * F[2])
        psi_d = r[rb, 3]
        _desired_rotation_row(Rd, F, psi_d, b1, b2, b3, b2c)

        if feedforward == _FF_FEEDBACK:  # the R_d of the feedback, as before (noise and all)
            for i in range(3):
                for k in range(3):
                    Rd_ff[i, k] = Rd[i, k]
        elif feedforward == _FF_REFERENCE:
            # The reference's own attitude: no measured state in it but the (noise-free at
            # u = 0) attitude terms of the drift, so its differences carry no sensor noise.
            for i in range(12):
                xr[i] = xb[i]
            for i in range(3):
                xr[6 + i] = dr[drb, i]
            _rhs_row(drift_ff, xr, u0, 0.0, d0, Pb)
            for i in range(3):
                F_ff[i] = m0 * (ddr_ff[ffb, i] - drift_ff[6 + i])
            F_ff[2] = floor_row(F_ff[2], u1m)
            _limit_tilt_row(F_ff, tan_tilt * F_ff[2])
            _desired_rotation_row(Rd_ff, F_ff, psi_d, b1, b2, b3, b2c)

        _rotation_row(R, xb[3], xb[4], xb[5])
        f = F[0] * R[0, 2] + F[1] * R[1, 2] + F[2] * R[2, 2]
        if f < 0.0:
            f = 0.0

        hist = history[b]
        if feedforward != _FF_OFF and hist >= 1:
            A = Rd_prev[b]
            for i in range(3):
                for k in range(3):
                    M[i, k] = (A[0, i] * Rd_ff[0, k] + A[1, i] * Rd_ff[1, k]
                               + A[2, i] * Rd_ff[2, k])
            Wd[0] = 0.5 * (M[2, 1] - M[1, 2]) / dt
            Wd[1] = 0.5 * (M[0, 2] - M[2, 0]) / dt
            Wd[2] = 0.5 * (M[1, 0] - M[0, 1]) / dt
            for i in range(3):
                dWd[i] = (Wd[i] - Wd_prev[b, i]) / dt if hist >= 2 else 0.0
                Wd_prev[b, i] = Wd[i]
        if feedforward != _FF_OFF:
            for i in range(3):
                for k in range(3):
                    Rd_prev[b, i, k] = Rd_ff[i, k]
            history[b] = min(hist + 1, 2)

        # M = RᵀR_d
        for i in range(3):
            for k in range(3):
                M[i, k] = R[0, i] * Rd[0, k] + R[1, i] * Rd[1, k] + R[2, i] * Rd[2, k]
        _rate_matrix_row(W, xb[3], xb[4])
        for i in range(3):
            Om[i] = W[i, 0] * xb[9] + W[i, 1] * xb[10] + W[i, 2] * xb[11]
            Wdb[i] = M[i, 0] * Wd[0] + M[i, 1] * Wd[1] + M[i, 2] * Wd[2]
        _cross_row(cr, Om, Wdb)
        _wdot_etadot_row(wde, xb)
        for i in range(3):
            j, k = (i + 1) % 3, (i + 2) % 3
            e_R = 0.5 * (M[j, k] - M[k, j])  # ½(R_dᵀR − RᵀR_d)^∨
            e_W = Om[i] - Wdb[i]
            alpha = (-gb[2, i] * e_R - gb[3, i] * e_W - cr[i]
                     + (M[i, 0] * dWd[0] + M[i, 1] * dWd[1] + M[i, 2] * dWd[2]))
            rhs[i] = alpha - wde[i]
            fsig[b, fc + 6 + i] = e_R
            fsig[b, fc + 9 + i] = e_W
            fsig[b, fc + 12 + i] = alpha
        _solve3_row(dde, W, rhs, LU)

        u[b, 0] = f
        for i in range(3):
            u[b, 1 + i] = (dde[i] - drift[9 + i]) / gi[1 + i]
        fsig[b, fc + 15] = f
        _euler_row(ang, Rd)
        for i in range(3):
            fsig[b, fc + i] = ang[i]


class SE3Record(NamedTuple):
    """:class:`SE3`'s gains record for the compiled loop (:func:`_se3_law`'s constants)."""

    G: np.ndarray
    P: np.ndarray
    g_in: np.ndarray
    u1_min: np.ndarray
    tan_tilt: float
    dt: float
    feedforward: int
    per_member = ("G", "P", "g_in", "u1_min")


class SE3State(NamedTuple):
    """:class:`SE3`'s state record: the previous R_d,ff and Ω_d and how many are set."""

    Rd_prev: np.ndarray
    Wd_prev: np.ndarray
    history: np.ndarray


@njit(cache=True, nogil=True)
def _se3_step(t, x, r, dr, ddr, g, s, u, fsig, bsig, fc, bc):
    _se3_law(x, r, dr, ddr, ddr, g.G, g.P, g.g_in, g.u1_min, g.tan_tilt, g.dt, g.feedforward,
             s.history, s.Rd_prev, s.Wd_prev, u, fsig, bsig, fc, bc)


@dataclasses.dataclass(frozen=True)
class SE3Gains(Gains):
    """Gains of :class:`SE3`. Not in the paper: defaults are starting values (the centres of
    the tuning boxes); shipped tuned values in ``quadsmc/gains/se3.toml``.

    ``kx``, ``kv`` are numbers or ``[x, y, z]``; ``kR``, ``kOmega`` numbers or per body axis;
    each may also be one row per batch member, shape ``(B, 3)``.

    Parameters
    ----------
    kx : position gain per unit mass, 1/s².
    kv : velocity gain per unit mass, 1/s.
    kR : attitude gain per unit inertia, 1/s².
    kOmega : angular-rate gain per unit inertia, 1/s.
    tilt_max : limit on the angle between F_d and e3, rad (default 45°). Built from a scenario
        (:func:`quadsmc.simulation.loop.build_controller`), it is the scenario's
        ``actuators.tilt_max_deg`` unless the scenario's gains set it.
    u1_min_factor : the vertical component of F_d is floored at u1_min_factor · m0 · g.
    feedforward : Ω_d, Ω̇_d from backward differences of the reference's desired attitude
        R_d,ff (``"reference"``, default; ``true`` means it too), of the feedback's R_d
        (``"feedback"``, what se3 did before 2026-12-16: it differences the measurement noise
        twice), or none (``"off"``, ``false``).
    """

    kx: float | tuple = (4.0, 4.0, 16.0)
    kv: float | tuple = (4.0, 4.0, 8.0)
    kR: float | tuple = (225.0, 225.0, 64.0)
    kOmega: float | tuple = (30.0, 30.0, 16.0)
    tilt_max: float = float(np.deg2rad(45.0))
    u1_min_factor: float = 0.1
    feedforward: bool | str = "reference"

    def __post_init__(self):
        self.check_positive("kx", "kv", "kR", "kOmega", "u1_min_factor")
        if not 0 < self.tilt_max < np.pi / 2:
            raise ValueError(f"gain tilt_max = {self.tilt_max!r}: expected an angle in (0, π/2) rad")
        if isinstance(self.feedforward, (bool, np.bool_)):
            object.__setattr__(self, "feedforward", "reference" if self.feedforward else "off")
        if self.feedforward not in FEEDFORWARD:
            raise ValueError(f"gain feedforward = {self.feedforward!r}: expected one of "
                             f"{', '.join(map(repr, FEEDFORWARD))}, true or false")


@register("se3", "vehicle")
class SE3(VehicleController):
    """Geometric SE(3) tracking controller (Lee, Leok, McClamroch 2010), whole vehicle.

    Parameters
    ----------
    params : QuadParams
        Nominal parameters (m0, drift and input gains through ``subsystem_terms``).
    dt : float
        Control step, s.
    **gains
        Fields of :class:`SE3Gains`.

    Notes
    -----
    The law runs in the compiled kernel :func:`_se3_law`, on the Python path (:meth:`step`)
    and in the compiled loop (:attr:`compiled`) alike; the state holds the previous R_d,ff
    ``(B, 3, 3)`` and Ω_d ``(B, 3)`` and ``history`` ``(B,)``, how many of them are set
    (0, 1 or 2), all updated in place.

    Logged signals: ``att_ref`` (B, 3) the ZYX angles [φ_d, θ_d, ψ_d] of R_d (what the
    attitude loop tracks, for the attitude metrics), ``tilt_limited`` (B,) bool, ``e`` (B, 3)
    position error, ``e_R`` (B, 3), ``e_Omega`` (B, 3), ``f`` (B,) thrust, N, ``alpha_d``
    (B, 3) the desired body angular acceleration, rad/s².

    Examples
    --------
    >>> import numpy as np
    >>> from quadsmc.model.vehicles import preset
    >>> from quadsmc.controllers import Track
    >>> p = preset("labbadi")
    >>> ctrl = SE3(p, 1e-3)
    >>> st = ctrl.init(1)
    >>> u, st = ctrl.step(0.0, np.zeros((1, 12)), Track(np.zeros((1, 4)), np.zeros((1, 4)),
    ...                                                 np.zeros((1, 4))), st)
    >>> np.round(u / (p.m * p.g), 6).tolist()
    [[1.0, 0.0, 0.0, 0.0]]
    """

    name = "se3"
    summary = "geometric SE(3) tracking (Lee, Leok, McClamroch 2010), Euler-rate mapping"
    auto_rule = staticmethod(_se3)
    tunable = ("kx", "kv", "kR", "kOmega")
    Gains = SE3Gains
    member_gains = True
    compiled = CompiledLaw(step=_se3_step, signals=(
        *((n, False, 3) for n in _SIGNALS), ("tilt_limited", True, 0), ("f", False, 0)))

    def _setup(self):
        gn = self.gains
        p = self.params
        self.g_arr = {n: member_gain(getattr(gn, n), 3, n) for n in MEMBER_GAINS}
        self.u1_min = thrust_floor(gn.u1_min_factor, p)
        self.tan_tilt = np.tan(gn.tilt_max)
        rows = max(v.shape[0] for v in self.g_arr.values())
        # Packed for the kernel: (1 or B, 4, 3), C order.
        self._G = np.ascontiguousarray(np.stack(
            [np.broadcast_to(self.g_arr[n], (rows, 3)) for n in MEMBER_GAINS], axis=1))
        self._P = p.packed
        # Nominal input gains [cos φ cos θ / m0, l/Ix, l/Iy, 1/Iz] (only the constant three
        # are used), one row per parameter row.
        self._g_in = np.ascontiguousarray(level_input_gains(p, self._P.shape[0]))
        self._u1_min = np.ascontiguousarray(np.atleast_1d(np.asarray(self.u1_min, float)))

    def init(self, batch: int) -> ControllerState:
        """No previous R_d, Ω_d (the feedforward starts at zero): ``history`` = 0 of them."""
        check_members(batch, self.g_arr, self.name)
        pack_params(self.params, batch)
        return ControllerState(Rd_prev=np.zeros((batch, 3, 3)), Wd_prev=np.zeros((batch, 3)),
                               history=np.zeros(batch, np.int64))

    def compiled_records(self, state, batch):
        """The records of the compiled loop over ``state``'s arrays."""
        gains = SE3Record(self._G, self._P, self._g_in, self._u1_min, float(self.tan_tilt),
                          float(self.dt), FEEDFORWARD[self.gains.feedforward])
        return gains, SE3State(state.Rd_prev, state.Wd_prev, state.history)

    def step(self, t, x, ref: Track, state: ControllerState, *, ddr_ff=None):
        """One control step of the law (:func:`_se3_law`); returns u, shape ``(B, 4)``.

        ``ddr_ff`` (default ``ref.ddr``): the reference acceleration the feedforward attitude
        R_d,ff is built from (l1-se3 passes the one before its compensation).
        """
        batch = x.shape[0]
        f = np.ascontiguousarray
        u = np.empty((batch, 4))
        fsig = np.empty((batch, _N_FLOAT))
        bsig = np.empty((batch, 1), dtype=np.bool_)
        _se3_law(f(x, dtype=float), f(ref.r, dtype=float), f(ref.dr, dtype=float),
                 f(ref.ddr, dtype=float), f(ref.ddr if ddr_ff is None else ddr_ff, dtype=float),
                 self._G, self._P, self._g_in, self._u1_min, self.tan_tilt, self.dt,
                 FEEDFORWARD[self.gains.feedforward], state.history, state.Rd_prev,
                 state.Wd_prev, u, fsig, bsig, 0, 0)
        sig = state.signals
        for k, name in enumerate(_SIGNALS):
            sig[name] = fsig[:, 3 * k:3 * k + 3]
        sig["tilt_limited"] = bsig[:, 0]
        sig["f"] = fsig[:, _N_FLOAT - 1]
        return u, state

    @staticmethod
    def _wdot_etadot(x):
        """Ẇ(η, η̇) η̇: the velocity part of Ω̇ = Wη̈ + Ẇη̇, shape ``(B, 3)``."""
        x = np.ascontiguousarray(x, dtype=float)
        out = np.empty((x.shape[0], 3))
        _wdot_etadot_batch(x, out)
        return out
