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
that M = J α_d + Ω × JΩ is exactly Lee's moment; the gains are then independent of the mass
and inertia. b1d is built from b2c (not Lee's b3d × b1c) so that the ZYX yaw of R_d equals
ψ_d exactly, the convention of our plant and of the yaw metrics.

**Mapping onto u1..u4.** Our plant (SPEC §2, (1)–(3)) writes Euler-angle accelerations with
the inputs (l/I_x)u2, (l/I_y)u3, u4/I_z. A rigid body would take the moment M. Here the
desired body angular acceleration α_d is turned into desired Euler-angle accelerations by the
ZYX kinematics Ω = W(η)η̇, Ω̇ = Wη̈ + Ẇη̇, so η̈_d = W⁻¹(α_d − Ẇη̇), and the nominal model is
inverted through :func:`~quadsmc.plant.subsystem_terms`: u_i = (η̈_d,i − F0_i)/g0_i. On our
plant this gives Ω̇ = α_d up to the model error, i.e. Lee's closed loop; on a true rigid body
the same α_d gives M = Jα_d + Ω×JΩ, Lee's law itself. Thrust needs no mapping: R e3 is the
thrust direction of (4)–(6).

Feedforward Ω_d, Ω̇_d (optional) are backward differences of R_d and Ω_d over the control
step (the jerk of the reference is not available to the controller).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..plant import subsystem_terms
from ._member import check_members, member_gain
from .base import ControllerState, Gains, Track, VehicleController

__all__ = ["SE3", "SE3Gains", "euler_to_rotation", "rotation_to_euler", "euler_rate_matrix"]


def euler_to_rotation(phi, theta, psi):
    """R = Rz(ψ)Ry(θ)Rx(φ) (SPEC §1), shape ``(B, 3, 3)``, body → inertial.

    Examples
    --------
    >>> import numpy as np
    >>> R = euler_to_rotation(np.array([0.1]), np.array([-0.2]), np.array([0.3]))
    >>> np.allclose(R[0] @ R[0].T, np.eye(3)), np.round(rotation_to_euler(R), 6).tolist()
    (True, [[0.1, -0.2, 0.3]])
    """
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    R = np.empty(np.shape(phi) + (3, 3))
    R[..., 0, 0] = cp * ct
    R[..., 0, 1] = cp * st * sf - sp * cf
    R[..., 0, 2] = cp * st * cf + sp * sf
    R[..., 1, 0] = sp * ct
    R[..., 1, 1] = sp * st * sf + cp * cf
    R[..., 1, 2] = sp * st * cf - cp * sf
    R[..., 2, 0] = -st
    R[..., 2, 1] = ct * sf
    R[..., 2, 2] = ct * cf
    return R


def rotation_to_euler(R):
    """ZYX angles ``[φ, θ, ψ]``, shape ``(B, 3)``, of rotation matrices ``(B, 3, 3)``."""
    return np.stack([np.arctan2(R[:, 2, 1], R[:, 2, 2]),
                     -np.arcsin(np.clip(R[:, 2, 0], -1.0, 1.0)),
                     np.arctan2(R[:, 1, 0], R[:, 0, 0])], axis=1)


def euler_rate_matrix(phi, theta):
    """W(η) with body rates Ω = W η̇ for ZYX angles, shape ``(B, 3, 3)``."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    W = np.zeros(np.shape(phi) + (3, 3))
    W[..., 0, 0] = 1.0
    W[..., 0, 2] = -st
    W[..., 1, 1] = cf
    W[..., 1, 2] = sf * ct
    W[..., 2, 1] = -sf
    W[..., 2, 2] = cf * ct
    return W


def _vee(S):
    return np.stack([S[:, 2, 1], S[:, 0, 2], S[:, 1, 0]], axis=1)


def _mv(M, v):
    return np.einsum("bij,bj->bi", M, v)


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
    tilt_max : limit on the angle between F_d and e3, rad (default 45°, the cascade's). The
        scenario's ``actuators.tilt_max_deg`` reaches cascades only; set it here for se3.
    u1_min_factor : the vertical component of F_d is floored at u1_min_factor · m0 · g.
    feedforward : use Ω_d, Ω̇_d from backward differences of R_d (default True).
    """

    kx: float | tuple = (4.0, 4.0, 16.0)
    kv: float | tuple = (4.0, 4.0, 8.0)
    kR: float | tuple = (225.0, 225.0, 64.0)
    kOmega: float | tuple = (30.0, 30.0, 16.0)
    tilt_max: float = float(np.deg2rad(45.0))
    u1_min_factor: float = 0.1
    feedforward: bool = True

    def __post_init__(self):
        self.check_positive("kx", "kv", "kR", "kOmega", "u1_min_factor")
        if not 0 < self.tilt_max < np.pi / 2:
            raise ValueError(f"gain tilt_max = {self.tilt_max!r}: expected an angle in (0, π/2) rad")
        if not isinstance(self.feedforward, (bool, np.bool_)):
            raise ValueError(f"gain feedforward = {self.feedforward!r}: expected true or false")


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
    Logged signals: ``att_ref`` (B, 3) the ZYX angles [φ_d, θ_d, ψ_d] of R_d (what the
    attitude loop tracks, for the attitude metrics), ``tilt_limited`` (B,) bool, ``e`` (B, 3)
    position error, ``e_R`` (B, 3), ``e_Omega`` (B, 3), ``f`` (B,) thrust, N, ``alpha_d``
    (B, 3) the desired body angular acceleration, rad/s².

    Examples
    --------
    >>> import numpy as np
    >>> from quadsmc.vehicles import preset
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
    Gains = SE3Gains
    member_gains = True

    def _setup(self):
        gn = self.gains
        self.g_arr = {n: member_gain(getattr(gn, n), 3, n) for n in ("kx", "kv", "kR", "kOmega")}
        self.u1_min = gn.u1_min_factor * self.params.m * self.params.g
        self.tan_tilt = np.tan(gn.tilt_max)

    def init(self, batch: int) -> ControllerState:
        """No previous R_d, Ω_d (the feedforward starts at zero)."""
        check_members(batch, self.g_arr, self.name)
        return ControllerState(Rd_prev=None, Wd_prev=None)

    def step(self, t, x, ref: Track, state: ControllerState):
        G = self.g_arr
        p = self.params
        batch = x.shape[0]
        F0, g0, f2 = subsystem_terms(x, p)
        a0 = np.concatenate([f2, F0[:, :1]], axis=1)
        e_x = x[:, 0:3] - ref.r[:, 0:3]
        e_v = x[:, 6:9] - ref.dr[:, 0:3]
        F_d = p.m * (-G["kx"] * e_x - G["kv"] * e_v + ref.ddr[:, 0:3] - a0)
        # Tilt limit: vertical part floored, horizontal part scaled to ≤ tan(tilt_max)·F_z.
        F_d[:, 2] = np.maximum(F_d[:, 2], self.u1_min)
        h = np.hypot(F_d[:, 0], F_d[:, 1])
        h_max = self.tan_tilt * F_d[:, 2]
        limited = h > h_max
        F_d[:, :2] *= np.where(limited, h_max / np.where(limited, h, 1.0), 1.0)[:, None]

        b3d = F_d / np.linalg.norm(F_d, axis=1, keepdims=True)
        psi_d = np.broadcast_to(ref.r[:, 3], (batch,))
        b2c = np.stack([-np.sin(psi_d), np.cos(psi_d), np.zeros(batch)], axis=1)
        b1d = np.cross(b2c, b3d)
        b1d /= np.linalg.norm(b1d, axis=1, keepdims=True)
        Rd = np.stack([b1d, np.cross(b3d, b1d), b3d], axis=2)

        R = euler_to_rotation(x[:, 3], x[:, 4], x[:, 5])
        f = np.maximum(np.einsum("bi,bi->b", F_d, R[:, :, 2]), 0.0)

        if self.gains.feedforward and state.Rd_prev is not None:
            A = np.einsum("bji,bjk->bik", state.Rd_prev, Rd)
            Wd = _vee(0.5 * (A - np.swapaxes(A, 1, 2))) / self.dt
            dWd = (Wd - state.Wd_prev) if state.Wd_prev is not None else np.zeros_like(Wd)
            dWd /= self.dt
            state.Wd_prev = Wd
        else:
            Wd = dWd = np.zeros((batch, 3))
        state.Rd_prev = Rd

        RtRd = np.einsum("bji,bjk->bik", R, Rd)
        e_R = 0.5 * _vee(np.swapaxes(RtRd, 1, 2) - RtRd)  # ½(R_dᵀR − RᵀR_d)^∨
        deta = x[:, 9:12]
        Wm = euler_rate_matrix(x[:, 3], x[:, 4])
        Omega = _mv(Wm, deta)
        Wd_body = _mv(RtRd, Wd)
        e_W = Omega - Wd_body
        alpha = (-G["kR"] * e_R - G["kOmega"] * e_W - np.cross(Omega, Wd_body)
                 + _mv(RtRd, dWd))
        ddeta = np.linalg.solve(Wm, (alpha - self._wdot_etadot(x))[:, :, None])[:, :, 0]

        u = np.empty((batch, 4))
        u[:, 0] = f
        u[:, 1:] = (ddeta - F0[:, 1:]) / g0[:, 1:]
        sig = state.signals
        sig["att_ref"] = rotation_to_euler(Rd)
        sig["tilt_limited"] = limited
        sig["e"], sig["e_R"], sig["e_Omega"], sig["f"] = e_x, e_R, e_W, f
        sig["alpha_d"] = alpha
        return u, state

    @staticmethod
    def _wdot_etadot(x):
        """Ẇ(η, η̇) η̇: the velocity part of Ω̇ = Wη̈ + Ẇη̇, shape ``(B, 3)``."""
        phi, theta = x[:, 3], x[:, 4]
        dphi, dtheta, dpsi = x[:, 9], x[:, 10], x[:, 11]
        cf, sf = np.cos(phi), np.sin(phi)
        ct, st = np.cos(theta), np.sin(theta)
        return np.stack([
            -ct * dtheta * dpsi,
            -sf * dphi * dtheta + (cf * ct * dphi - sf * st * dtheta) * dpsi,
            -cf * dphi * dtheta + (-sf * ct * dphi - cf * st * dtheta) * dpsi,
        ], axis=1)
