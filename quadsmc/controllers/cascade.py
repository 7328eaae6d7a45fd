"""The cascade of SPEC §4: altitude → position → tilt limit → desired attitude (9) → filter → attitude."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
from numba import njit

from quadsmc.controllers.compiled import (CompiledLaw, attitude_moments, attitude_thrust,
                                          copy_into, law_applied, position_step, records_of)
from quadsmc.controllers.guards import floor, floor_row, thrust_floor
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


class CascadeRecord(NamedTuple):
    """The cascade's gains record for the compiled loop: its settings, where its halves'
    signals start, and the halves' own gains records."""

    position_every: int
    u1_min: float
    smax: float
    filter_omega: float
    filter_zeta: float
    position_dt: float
    pos_fc: int
    pos_bc: int
    att_fc: int
    att_bc: int
    pos: tuple
    att: tuple


class CascadeState(NamedTuple):
    """The cascade's state record: the step counter k and whether the command filter has
    started (one row per member, all equal), the filter, the position half's last command,
    its limited value and the floored thrust, the held attitude track, and the halves'
    state records."""

    k: np.ndarray
    started: np.ndarray
    cmd_f: np.ndarray
    cmd_df: np.ndarray
    uxy_cmd: np.ndarray
    uxy_lim: np.ndarray
    u1_div: np.ndarray
    held_r: np.ndarray
    held_dr: np.ndarray
    held_ddr: np.ndarray
    raw: np.ndarray
    limited: np.ndarray
    pos: tuple
    att: tuple


#: Float columns of the cascade's own signals (the halves' follow).
CASCADE_COLUMNS = 9


@njit(cache=True, nogil=True)
def _cascade_step(t, x, r, dr, ddr, g, s, u, fsig, bsig, fc, bc):
    """:meth:`Cascade.step` for the compiled loop, in its floating-point order: ``thrust``
    (u1), the position half every n_p steps (floored thrust, tilt limit, (9), command filter,
    :func:`_shape_commands`), ``moments`` on the held track with the reference's ψ_d."""
    B = x.shape[0]
    Br = r.shape[0]
    rz, dz, ddz = np.empty((Br, 1)), np.empty((Br, 1)), np.empty((Br, 1))
    for b in range(Br):
        rz[b, 0], dz[b, 0], ddz[b, 0] = r[b, 2], dr[b, 2], ddr[b, 2]
    u1 = np.empty((B, 1))
    attitude_thrust(t, x, rz, dz, ddz, g.att, s.att, u1, fsig, bsig, fc + g.att_fc,
                    bc + g.att_bc)
    if s.k[0] % g.position_every == 0:
        for b in range(B):
            s.u1_div[b] = floor_row(u1[b, 0], g.u1_min)
        u_xy = np.empty((B, 2))
        rxy, dxy, ddxy = np.empty((Br, 2)), np.empty((Br, 2)), np.empty((Br, 2))
        for b in range(Br):
            for i in range(2):
                rxy[b, i], dxy[b, i], ddxy[b, i] = r[b, i], dr[b, i], ddr[b, i]
        position_step(t, x, rxy, dxy, ddxy, s.u1_div, g.pos, s.pos, u_xy, fsig, bsig,
                      fc + g.pos_fc, bc + g.pos_bc)
        copy_into(s.uxy_cmd, u_xy)
        psi = np.empty(B)
        for b in range(B):
            psi[b] = x[b, 5]
        psi_track = np.empty((3, Br))
        for b in range(Br):
            psi_track[0, b], psi_track[1, b], psi_track[2, b] = r[b, 3], dr[b, 3], ddr[b, 3]
        _shape_commands(u_xy, psi, g.smax, s.started[0], s.cmd_f, s.cmd_df, g.filter_omega,
                        g.filter_zeta, g.position_dt, psi_track, s.held_r, s.held_dr,
                        s.held_ddr, s.raw, s.limited)
        for b in range(B):
            s.started[b] = True
        copy_into(s.uxy_lim, u_xy)
    for b in range(B):
        s.k[b] += 1
    ar, adr, addr = s.held_r.copy(), s.held_dr.copy(), s.held_ddr.copy()
    for b in range(B):
        rb = b if Br > 1 else 0
        ar[b, 2], adr[b, 2], addr[b, 2] = r[rb, 3], dr[rb, 3], ddr[rb, 3]
    u234 = np.empty((B, 3))
    attitude_moments(t, x, ar, adr, addr, g.att, s.att, u234, fsig, bsig, fc + g.att_fc,
                     bc + g.att_bc)
    for b in range(B):
        u[b, 0] = u1[b, 0]
        for i in range(3):
            u[b, 1 + i] = u234[b, i]
            fsig[b, fc + i] = s.held_r[b, i]
            fsig[b, fc + 3 + i] = s.raw[b, i]
        bsig[b, bc] = s.limited[b]
        fsig[b, fc + 6] = s.u1_div[b]
        fsig[b, fc + 7] = s.uxy_lim[b, 0]
        fsig[b, fc + 8] = s.uxy_lim[b, 1]


@njit(cache=True, nogil=True)
def _cascade_applied(g, s, u_cmd, u_applied):
    """:meth:`Cascade.applied`: the attitude half gets ``u``; the position half, on the steps
    it ran, its command and the tilt-limited value scaled by applied over divided-by thrust."""
    law_applied(g.att, s.att, u_cmd, u_applied)
    if (s.k[0] - 1) % g.position_every == 0:
        B = u_cmd.shape[0]
        lim = np.empty((B, 2))
        for b in range(B):
            ratio = u_applied[b, 0] / s.u1_div[b]
            lim[b, 0] = s.uxy_lim[b, 0] * ratio
            lim[b, 1] = s.uxy_lim[b, 1] * ratio
        law_applied(g.pos, s.pos, s.uxy_cmd, lim)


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
    compiled = CompiledLaw(step=_cascade_step, applied=_cascade_applied,
                           signals=(("att_ref", False, 3), ("att_ref_raw", False, 3),
                                    ("tilt_limited", True, 0), ("u1_div", False, 0),
                                    ("u_xy", False, 2)))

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

    def compiled_records(self, state, batch):
        """The compiled records over the halves' own (``None`` unless both halves have a
        compiled form, :mod:`quadsmc.controllers.compiled`)."""
        from quadsmc.controllers.compiled import _eligible

        if not (_eligible(self.position) and _eligible(self.attitude)):
            return None
        pos = records_of(self.position, state.pos, batch)
        att = records_of(self.attitude, state.att, batch)
        if pos is None or att is None:
            return None
        pl = type(self.position).compiled
        own = type(self).compiled
        cfg = self.gains
        gains = CascadeRecord(
            int(cfg.position_every), float(self.u1_min), float(self.smax),
            float(cfg.filter_omega), float(cfg.filter_zeta), float(self.position.dt),
            own.n_float, own.n_bool, own.n_float + pl.n_float, own.n_bool + pl.n_bool,
            pos[0], att[0])
        z = np.zeros
        st = CascadeState(z(batch, np.int64), z(batch, bool), z((batch, 2)), state.cmd_df,
                          z((batch, 2)), z((batch, 2)), z(batch), z((batch, 3)), z((batch, 3)),
                          z((batch, 3)), z((batch, 3)), z(batch, bool), pos[1], att[1])
        return gains, st

    def compiled_layout(self):
        """The signals of the compiled form: the cascade's, then ``pos.``, then ``att.``."""
        own = type(self).compiled
        pl, al = type(self.position).compiled, type(self.attitude).compiled
        out = list(own.layout)
        for prefix, law, fo, bo in (("pos.", pl, own.n_float, own.n_bool),
                                    ("att.", al, own.n_float + pl.n_float,
                                     own.n_bool + pl.n_bool)):
            out += [(prefix + n, b, c + (bo if b else fo), w) for n, b, c, w in law.layout]
        return (tuple(out), own.n_float + pl.n_float + al.n_float,
                own.n_bool + pl.n_bool + al.n_bool)

    def applied(self, u_cmd, u_applied, state):
        """SPEC §14.2, forwarded to both halves: the attitude part gets ``u`` as is; the
        position part gets its ``[u_x, u_y]`` command and what was applied of it — the
        tilt-limited value scaled by the applied over the divided-by thrust (a thrust cut by
        the rotor limits also cuts the horizontal force)."""
        self.attitude.applied(u_cmd, u_applied, state.att)
        if state.u_xy_cmd is not None and (state.k - 1) % self.gains.position_every == 0:
            ratio = (u_applied[:, 0] / state.u1_div)[:, None]
            self.position.applied(state.u_xy_cmd, state.u_xy_lim * ratio, state.pos)

    @property
    def preview_horizon(self) -> float:
        return max(self.position.preview_horizon, self.attitude.preview_horizon)

    def set_reference(self, times, track):
        """The run's reference to both halves (SPEC §15.4 preview), each the channels its
        steps see: ``[x, y]`` to the position half, ``[z]`` to the attitude half (its roll
        and pitch references are the cascade's own, made step by step)."""
        whole = None if track is None else Track(*(np.asarray(a, dtype=float) for a in track))
        for half, idx in ((self.position, slice(0, 2)), (self.attitude, slice(2, 3))):
            half.set_reference(times, None if whole is None else whole.select(idx))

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
