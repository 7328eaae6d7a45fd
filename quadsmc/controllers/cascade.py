"""The cascade of SPEC §4: altitude → position → tilt limit → desired attitude (9) → filter → attitude."""

from __future__ import annotations

import dataclasses

import numpy as np
from numba import njit

from quadsmc.controllers.guards import floor, thrust_floor
from quadsmc.controllers.base import (AttitudeController, ControllerState, Gains, PositionController, Track,
                   VehicleController)

__all__ = ["Cascade", "CascadeConfig", "desired_attitude", "limit_tilt"]


@dataclasses.dataclass(frozen=True)
class CascadeConfig(Gains):
    """Settings of the cascade (SPEC §4), recorded with the results.

    Parameters
    ----------
    tilt_max : float
        Tilt limit, rad: ``‖u_xy‖ ≤ sin(tilt_max)`` (default 45°).
    u1_min_factor : float
        The thrust the position loop divides by is floored at ``u1_min_factor · m0 · g``.
    filter_omega : float
        Natural frequency ω_n of the command filter on φ_d, θ_d, rad/s.
    filter_zeta : float
        Damping ratio ζ of the command filter.
    position_every : int
        n_p of SPEC §14.6 multi-rate control: the position half (position law, tilt limit,
        (9), command filter) runs every n_p control steps, with its own step n_p·dt, and
        holds its outputs φ_d, θ_d and their derivatives in between; the attitude
        controller (``[z, φ, θ, ψ]``, u1 included) runs every step.
    """

    tilt_max: float = float(np.deg2rad(45.0))
    u1_min_factor: float = 0.1
    filter_omega: float = 50.0
    filter_zeta: float = 1.0
    position_every: int = 1

    def __post_init__(self):
        if not 0 < self.tilt_max < np.pi / 2:
            raise ValueError(f"tilt_max = {self.tilt_max!r}: expected an angle in (0, π/2) rad")
        self.check_positive("u1_min_factor", "filter_omega", "filter_zeta")
        if not (isinstance(self.position_every, int) and self.position_every >= 1):
            raise ValueError(f"position_every = {self.position_every!r}: expected an integer >= 1")


@njit(cache=True, nogil=True)
def _limit_tilt_row(u_xy, smax):
    """SPEC §4 step 3 for one vehicle: ``u_xy[0:2]`` scaled, direction kept, to norm ≤ ``smax``
    in place; True when the limit was active. SE(3) limits its force vector with it."""
    norm = np.hypot(u_xy[0], u_xy[1])
    if norm > smax:
        u_xy[0] *= smax / norm
        u_xy[1] *= smax / norm
        return True
    return False


@njit(cache=True, nogil=True)
def _desired_attitude_row(ux, uy, psi):
    """SPEC eq. (9) for one vehicle, asin arguments clipped to [−1, 1]."""
    s, c = np.sin(psi), np.cos(psi)
    phi_d = np.arcsin(min(max(ux * s - uy * c, -1.0), 1.0))
    theta_d = np.arcsin(min(max((ux * c + uy * s) / np.cos(phi_d), -1.0), 1.0))
    return phi_d, theta_d


@njit(cache=True, nogil=True)
def _shape_commands(u_xy, psi, smax, started, cmd_f, cmd_df, wn, zeta, dt, psi_track,
                    att_r, att_dr, att_ddr, raw, limited):
    """SPEC §4 steps 3–5 for every member: tilt limit, desired attitude (9), command filter.

    Writes the inner loop's track at t_k (``att_*``, ``raw``) and then advances the filter
    state ``cmd_f, cmd_df`` by forward Euler; ``started`` False starts it at this command.
    """
    for b in range(u_xy.shape[0]):
        limited[b] = _limit_tilt_row(u_xy[b], smax)
        cmd = _desired_attitude_row(u_xy[b, 0], u_xy[b, 1], psi[b])
        pb = b if psi_track.shape[1] > 1 else 0
        for i in range(2):
            if not started:
                cmd_f[b, i] = cmd[i]
            r, dr = cmd_f[b, i], cmd_df[b, i]
            ddr = wn * wn * (cmd[i] - r) - 2.0 * zeta * wn * dr
            att_r[b, i], att_dr[b, i], att_ddr[b, i] = r, dr, ddr
            raw[b, i] = cmd[i]
            cmd_f[b, i] = r + dt * dr
            cmd_df[b, i] = dr + dt * ddr
        att_r[b, 2], att_dr[b, 2], att_ddr[b, 2] = (psi_track[0, pb], psi_track[1, pb],
                                                    psi_track[2, pb])
        raw[b, 2] = psi_track[0, pb]


def limit_tilt(u_xy, tilt_max):
    """Scale ``u_xy`` down, direction kept, to norm ``≤ sin(tilt_max)`` (SPEC §4 step 3).

    Returns ``(u_xy_limited (B, 2), limited (B,) bool)``.

    Examples
    --------
    >>> import numpy as np
    >>> u, lim = limit_tilt(np.array([[3.0, 4.0]]), np.pi / 6)
    >>> np.round(u, 3).tolist(), bool(lim[0])
    ([[0.3, 0.4]], True)
    """
    out = np.array(u_xy, dtype=float)
    smax = float(np.sin(tilt_max))
    limited = np.array([_limit_tilt_row(row, smax) for row in out], dtype=bool)
    return out, limited


def desired_attitude(u_xy, psi):
    """Desired roll and pitch from SPEC eq. (9), with the measured yaw.

    ``φ_d = asin(u_x sin ψ − u_y cos ψ)``, ``θ_d = asin((u_x cos ψ + u_y sin ψ) / cos φ_d)``.
    The asin arguments are clipped to [−1, 1]; after :func:`limit_tilt` they already are.

    Returns ``(phi_d (B,), theta_d (B,))``.

    Examples
    --------
    >>> import numpy as np
    >>> phi, theta = desired_attitude(np.array([[0.5, 0.0]]), np.array([0.0]))
    >>> float(phi[0]), round(float(theta[0]), 6)  # thrust tilted toward +x: pitch only
    (0.0, 0.523599)
    """
    u_xy = np.asarray(u_xy, dtype=float)
    psi = np.broadcast_to(np.asarray(psi, dtype=float), (u_xy.shape[0],))
    pairs = [_desired_attitude_row(u[0], u[1], p) for u, p in zip(u_xy, psi)]
    return (np.array([p[0] for p in pairs], dtype=float).reshape(-1),
            np.array([p[1] for p in pairs], dtype=float).reshape(-1))


class Cascade(VehicleController):
    """A position controller over an attitude controller, in the order of SPEC §4.

    One step: (1) ``u1`` from the attitude controller's altitude channel; (2) ``u_xy`` from the
    position controller with ``u1`` floored at ``u1_min``; (3) tilt limit; (4) φ_d, θ_d from (9)
    with the measured ψ; (5) second-order command filter
    ``ẍ_f = ω_n²(x_c − x_f) − 2ζω_n ẋ_f``, started at the first command with zero rate and
    advanced by forward Euler — the attitude loop uses its state at ``t_k``; (6) ``u2, u3, u4``.

    Parameters
    ----------
    position : PositionController
    attitude : AttitudeController
        Built with the same nominal parameters and control step.
    **config
        Fields of :class:`CascadeConfig`.

    Notes
    -----
    Logged signals: ``att_ref`` (filtered ``[φ_d, θ_d, ψ_d]``, what the inner loop tracks),
    ``att_ref_raw`` (unfiltered), ``tilt_limited``, ``u1_div`` (the floored thrust the position
    loop divides by), ``u_xy``, and the two parts' signals prefixed ``pos.`` and ``att.``.
    """

    Gains = CascadeConfig

    def __init__(self, position: PositionController, attitude: AttitudeController, **config):
        if not isinstance(position, PositionController):
            raise TypeError(f"position controller {position!r}: expected a PositionController")
        if not isinstance(attitude, AttitudeController):
            raise TypeError(f"attitude controller {attitude!r}: expected an AttitudeController")
        self.position, self.attitude = position, attitude
        self.name = f"{position.name}+{attitude.name}"
        super().__init__(attitude.params, attitude.dt, **config)
        n_p = self.gains.position_every
        if abs(position.dt - n_p * attitude.dt) > 1e-12 * attitude.dt:
            raise ValueError(f"position dt = {position.dt} and attitude dt = {attitude.dt}: "
                             f"expected position dt = position_every ({n_p}) × attitude dt")

    def _setup(self):
        p = self.params
        self.u1_min = thrust_floor(self.gains.u1_min_factor, p)
        self.smax = float(np.sin(self.gains.tilt_max))

    def init(self, batch: int) -> ControllerState:
        return ControllerState(pos=self.position.init(batch), att=self.attitude.init(batch),
                               cmd_f=None, cmd_df=np.zeros((batch, 2)), u_xy_cmd=None,
                               u_xy_lim=None, u1_div=None, k=0, held=None)

    def applied(self, u_cmd, u_applied, state):
        """SPEC §14.2, forwarded to both halves: the attitude part gets ``u`` as is; the
        position part gets its ``[u_x, u_y]`` command and what was applied of it — the
        tilt-limited value scaled by the applied over the divided-by thrust (a thrust cut by
        the rotor limits also cuts the horizontal force)."""
        self.attitude.applied(u_cmd, u_applied, state.att)
        if state.u_xy_cmd is not None and (state.k - 1) % self.gains.position_every == 0:
            ratio = (u_applied[:, 0] / state.u1_div)[:, None]
            self.position.applied(state.u_xy_cmd, state.u_xy_lim * ratio, state.pos)

    def config(self) -> dict:
        return {"name": self.name, "kind": self.kind, "cascade": self.gains.as_dict(),
                "position": self.position.config(), "attitude": self.attitude.config()}

    def estimates(self) -> dict[str, str]:
        """The parts' estimates, their signal names prefixed ``pos.`` and ``att.``."""
        out = {k: "pos." + v for k, v in self.position.estimates().items()}
        out.update({k: "att." + v for k, v in self.attitude.estimates().items()})
        return out

    def step(self, t, x, ref: Track, state: ControllerState):
        batch = x.shape[0]
        u1, _ = self.attitude.thrust(t, x, ref.select(slice(2, 3)), state.att)
        sig = state.signals
        if state.k % self.gains.position_every == 0:
            self._position_half(t, x, ref, u1, state)
        state.k += 1
        h = state.held  # held between position steps; ψ_d is the reference's, every step
        att_ref = Track(h.r.copy(), h.dr.copy(), h.ddr.copy())
        for a, b in zip(att_ref, ref):
            a[:, 2] = b[:, 3]
        u234, _ = self.attitude.moments(t, x, att_ref, state.att)
        for k, v in state.att.signals.items():
            sig["att." + k] = v
        u = np.empty((batch, 4))
        u[:, 0] = u1
        u[:, 1:] = u234
        return u, state

    def _position_half(self, t, x, ref, u1, state):
        """SPEC §4 steps 2–5 (its step ``n_p·dt``); the attitude track goes to ``state.held``."""
        cfg = self.gains
        batch = x.shape[0]
        u1_div = floor(u1, self.u1_min)
        u_xy, _ = self.position.step(t, x, ref.select(slice(0, 2)), u1_div, state.pos)
        state.u_xy_cmd = np.array(u_xy, dtype=float)
        u_xy = np.array(u_xy, dtype=float)  # limited in place below
        if state.cmd_f is None:
            state.cmd_f = np.zeros((batch, 2))
            started = False
        else:
            started = True
        att_ref = Track(np.empty((batch, 3)), np.empty((batch, 3)), np.empty((batch, 3)))
        raw = np.empty((batch, 3))
        limited = np.empty(batch, dtype=bool)
        psi_track = np.ascontiguousarray(np.stack([ref.r[:, 3], ref.dr[:, 3], ref.ddr[:, 3]]))
        _shape_commands(u_xy, np.ascontiguousarray(x[:, 5]), self.smax, started, state.cmd_f,
                        state.cmd_df, cfg.filter_omega, cfg.filter_zeta, self.position.dt,
                        psi_track, *att_ref, raw, limited)
        sig = state.signals
        sig["att_ref"] = att_ref.r
        sig["att_ref_raw"] = raw
        sig["tilt_limited"] = limited
        sig["u1_div"] = u1_div
        sig["u_xy"] = u_xy
        state.u_xy_lim, state.u1_div, state.held = u_xy, u1_div, att_ref
        for k, v in state.pos.signals.items():
            sig["pos." + k] = v
