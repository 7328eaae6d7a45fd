"""PID cascade: what practitioners fly (SPEC §9), as position and attitude halves.

Each loop inverts the nominal model and closes a PID on the error of a double integrator,
``ë = −k_d ė − k_p e − k_i ∫e``. The gains are set by pole placement from one bandwidth ω
per channel: a triple closed-loop pole at ``−ω`` gives ``k_d = 3ω, k_p = 3ω², k_i = ω³``
(characteristic polynomial ``(s + ω)³``). Inner loops are several times faster than the
outer one, as cascade design asks.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
from numba import njit

from quadsmc.model.plant import _rhs_at, level_input_gains, thrust_gain_row
from quadsmc.controllers.antiwindup import (ANTI_WINDUP_MODES, SaturationMemory, check_anti_windup,
                                            saturation_rows)
from quadsmc.controllers.compiled import CompiledLaw
from quadsmc.controllers.errors import tracking_error_row
from quadsmc.controllers.guards import floor_row, input_gain_floor
from quadsmc.controllers.base import (ChannelAttitudeController, ControllerState, Gains, PositionController,
                   channel_gain)
from quadsmc.controllers.cascade import Cascade
from quadsmc.model.autogains import _channels, _pid, _pid_position
from quadsmc.controllers.facts import register

__all__ = ["PIDPosition", "PIDAttitude", "pid_gains"]


def pid_gains(omega):
    """``(k_p, k_i, k_d)`` that place the closed-loop poles of a PID on ``ë = v`` at ``−ω`` (triple).

    Examples
    --------
    >>> kp, ki, kd = pid_gains(2.0)
    >>> float(kp), float(ki), float(kd)
    (12.0, 8.0, 6.0)
    """
    omega = np.asarray(omega, dtype=float)
    return 3.0 * omega**2, omega**3, 3.0 * omega


#: Codes of the ``anti_windup`` modes in the compiled kernels.
_AW_CODE = {"off": 0, "conditional": 1, "backcalc": 2}


@njit(cache=True, nogil=True)
def _pid_row(e, de, ie, kp, ki, kd, dt, aw, sat_dir, excess, g):
    """PID acceleration command of one channel, ``(v, ∫e next)``: the integral is advanced by
    forward Euler after use.

    Anti-windup (SPEC §14.2) on ``u = (… − k_i ∫e) / g``: ``backcalc`` (``aw`` 2) adds
    ``−g (u_applied − u_cmd) / (k_i T_t)`` to the integrand, ``T_t = sqrt(T_i T_d) = sqrt(k_d/k_i)``
    (Åström & Hägglund); ``conditional`` (1) stops it where it would deepen the saturation
    (``sat_dir · (−e) > 0``, :func:`quadsmc.controllers.antiwindup.deepens`).
    """
    v = -kd * de - kp * e - ki * ie
    if aw == 2:
        e = e - g * excess / (ki * np.sqrt(kd / ki))
    elif aw == 1 and sat_dir * (-e) > 0.0:
        e = 0.0
    return v, ie + dt * e


@njit(cache=True, nogil=True)
def _nominal_drift(x, P, out):
    """The nominal model's ẋ with zero input and disturbance (:func:`quadsmc.model.plant._rhs_at`,
    as :func:`subsystem_terms`), every member: ``out`` (B, 12); f2,0 = ``out[:, 6:8]``,
    F0 = ``out[:, 8:12]``."""
    u0 = np.zeros((1, 4))
    d0 = np.zeros((1, 6))
    zero = np.int64(0)  # a runtime 0: literal 0s would compile _rhs_at once more (docs/speed.md)
    for b in range(x.shape[0]):
        _rhs_at(out, b, x, b, u0, zero, 0.0, d0, zero, P, zero)


@njit(cache=True, nogil=True)
def _pid_position_law(x, r, dr, ddr, u1, drift, m, kp, ki, kd, dt, aw, sat_dir, excess, ie,
                      u_xy, e_sig):
    """:class:`PIDPosition` for every member (compiled): ``u_xy = (m0/u1)(M̈_d − f2,0 + v)``.

    ``r, dr, ddr`` (B or 1, ≥ 2) hold ``[x, y]`` first; ``drift`` (B, 12) is
    :func:`_nominal_drift` at ``x``, ``m`` the nominal mass; ``ie`` (B, 2) advances in
    place, ``e_sig`` (B, 2) gets ρ; ``kp, ki, kd`` (1 or B, 2), one row per member or shared.
    """
    for b in range(x.shape[0]):
        rb = b if r.shape[0] > 1 else 0
        kb = b if kp.shape[0] > 1 else 0
        g = u1[b] / m
        scale = m / u1[b]
        xb = x[b]
        for i in range(2):
            rho, drho = tracking_error_row(xb, i, r[rb, i], dr[rb, i])
            v, ie[b, i] = _pid_row(rho, drho, ie[b, i], kp[kb, i], ki[kb, i], kd[kb, i], dt,
                                   aw, sat_dir[b, i], excess[b, i], g)
            u_xy[b, i] = scale * (ddr[rb, i] - drift[b, 6 + i] + v)
            e_sig[b, i] = rho


@njit(cache=True, nogil=True)
def _pid_attitude_law(ch0, x, r, dr, ddr, drift, m, g_level, q, kp, ki, kd, dt, aw, sat_dir,
                      excess, ie, u, e_sig):
    """:class:`PIDAttitude` on the channels ``ch0 …`` of ``[z, φ, θ, ψ]`` (compiled):
    ``u = (ÿ_d − F0 + v) / g0``, g0 of z floored at ``q``.

    ``r, dr, ddr`` (B or 1, n) for those channels; F0 = ``drift[:, 8:12]``
    (:func:`_nominal_drift` at ``x``) and g0 the nominal input gains of SPEC §3
    (g_z = cos φ cos θ / m for z, ``g_level`` = :func:`level_input_gains` otherwise), errors
    by :func:`quadsmc.controllers.errors.tracking_error_row`; ``ie`` (B, n) advances
    in place; ``u`` (B, n) and the columns ``ch0 …`` of ``e_sig`` (B, 4) are written;
    ``kp, ki, kd`` (1 or B, 4), one row per member or shared.
    """
    n = u.shape[1]
    for b in range(x.shape[0]):
        rb = b if r.shape[0] > 1 else 0
        kb = b if kp.shape[0] > 1 else 0
        xb = x[b]
        for col in range(n):
            i = ch0 + col
            e, de = tracking_error_row(xb, 2 + i, r[rb, col], dr[rb, col])  # ψ wrapped
            g = floor_row(thrust_gain_row(x[b, 3], x[b, 4], m), q) if i == 0 else g_level[i]
            v, ie[b, col] = _pid_row(e, de, ie[b, col], kp[kb, i], ki[kb, i], kd[kb, i], dt,
                                     aw, sat_dir[b, i], excess[b, i], g)
            u[b, col] = (ddr[rb, col] - drift[b, 8 + i] + v) / g
            e_sig[b, i] = e


class PIDPositionRecord(NamedTuple):
    """:class:`PIDPosition`'s gains record for the compiled loop."""

    P: np.ndarray
    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    dt: float
    aw: int

    per_member = ("kp", "ki", "kd")


class PIDAttitudeRecord(NamedTuple):
    """:class:`PIDAttitude`'s gains record for the compiled loop."""

    P: np.ndarray
    g_level: np.ndarray
    q: float
    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    dt: float
    aw: int

    per_member = ("kp", "ki", "kd")


class PIDState(NamedTuple):
    """A PID half's state record: the integrals (position: x, y; attitude: z, then φ, θ, ψ),
    the saturation memory, the nominal model's ẋ at this step and the logged error."""

    ie: np.ndarray
    ie_att: np.ndarray
    sat_dir: np.ndarray
    excess: np.ndarray
    drift: np.ndarray
    e: np.ndarray


@njit(cache=True, nogil=True)
def _pid_position_step(t, x, r, dr, ddr, u1, g, s, u_xy, fsig, bsig, fc, bc):
    _nominal_drift(x, g.P, s.drift)
    _pid_position_law(x, r, dr, ddr, u1, s.drift, g.P[0, 0], g.kp, g.ki, g.kd, g.dt, g.aw,
                      s.sat_dir, s.excess, s.ie, u_xy, s.e)
    for b in range(x.shape[0]):
        fsig[b, fc] = s.e[b, 0]
        fsig[b, fc + 1] = s.e[b, 1]


@njit(cache=True, nogil=True)
def _pid_thrust(t, x, r, dr, ddr, g, s, u1, fsig, bsig, fc, bc):
    for b in range(x.shape[0]):
        for i in range(4):
            s.e[b, i] = np.nan
    _nominal_drift(x, g.P, s.drift)  # once per step: thrust and moments see the same x
    _pid_attitude_law(np.int64(0), x, r, dr, ddr, s.drift, g.P[0, 0], g.g_level, g.q, g.kp,
                      g.ki, g.kd, g.dt, g.aw, s.sat_dir, s.excess, s.ie, u1, s.e)


@njit(cache=True, nogil=True)
def _pid_moments(t, x, r, dr, ddr, g, s, u234, fsig, bsig, fc, bc):
    _pid_attitude_law(np.int64(1), x, r, dr, ddr, s.drift, g.P[0, 0], g.g_level, g.q, g.kp,
                      g.ki, g.kd, g.dt, g.aw, s.sat_dir, s.excess, s.ie_att, u234, s.e)
    for b in range(x.shape[0]):
        for i in range(4):
            fsig[b, fc + i] = s.e[b, i]


@njit(cache=True, nogil=True)
def _pid_applied(g, s, u_cmd, u_applied):
    if g.aw != 0:
        saturation_rows(u_cmd, u_applied, s.sat_dir, s.excess)


@dataclasses.dataclass(frozen=True)
class PIDPositionGains(Gains):
    """``omega``: closed-loop bandwidth of the x and y loops, rad/s (scalar or ``[ω_x, ω_y]``);
    ``anti_windup``: ``off``, ``backcalc`` (used when switched on) or ``conditional``."""

    omega: float | tuple = 1.5
    anti_windup: str = "off"

    def __post_init__(self):
        self.check_positive("omega")
        check_anti_windup(self.anti_windup, ANTI_WINDUP_MODES, "pid")


@dataclasses.dataclass(frozen=True)
class PIDAttitudeGains(Gains):
    """``omega``: bandwidths of ``[z, φ, θ, ψ]``, rad/s; ``q_factor``: floor of the z input gain;
    ``anti_windup``: ``off``, ``backcalc`` (used when switched on) or ``conditional``."""

    omega: float | tuple = (4.0, 15.0, 15.0, 8.0)
    q_factor: float = 0.1
    anti_windup: str = "off"

    def __post_init__(self):
        self.check_positive("omega", "q_factor")
        check_anti_windup(self.anti_windup, ANTI_WINDUP_MODES, "pid")


@register("pid-pos", "position")
class PIDPosition(SaturationMemory, PositionController):
    """PID on x, y with nominal drag compensation: ``u_xy = (m0/u1)(M̈_d − f2,0 + v)``."""

    name = "pid-pos"
    summary = "PID position loop, poles placed at -omega (triple), nominal drag compensated"
    auto_rule = staticmethod(_pid_position)
    tunable = ("omega",)
    Gains = PIDPositionGains
    anti_windup_scheme = "backcalc"
    compiled = CompiledLaw(step=_pid_position_step, applied=_pid_applied,
                           signals=(("e", False, 2),))

    def _setup(self):
        self.kp, self.ki, self.kd = pid_gains(channel_gain(self.gains.omega, 2, "omega"))
        self._k = tuple(np.ascontiguousarray(k[None]) for k in (self.kp, self.ki, self.kd))
        self._P = np.ascontiguousarray(self.params.packed[:1])
        self._aw = _AW_CODE[self.gains.anti_windup]

    def init(self, batch):
        return ControllerState(ie=np.zeros((batch, 2)), sat_dir=np.zeros((batch, 2)),
                               excess=np.zeros((batch, 2)))

    def compiled_records(self, state, batch):
        """The records of the compiled loop over ``state``'s arrays."""
        gains = PIDPositionRecord(self._P, *self._k, float(self.dt), self._aw)
        return gains, PIDState(state.ie, np.zeros((batch, 0)), state.sat_dir, state.excess,
                               np.empty((batch, 12)), np.empty((batch, 2)))

    def step(self, t, x, ref, u1, state):
        """``u_xy`` (B, 2) by :func:`_pid_position_law` (compiled); ρ logged as ``e``."""
        f = np.ascontiguousarray
        x = f(x, dtype=float)
        u_xy, rho, drift = (np.empty((x.shape[0], k)) for k in (2, 2, 12))
        _nominal_drift(x, self._P, drift)
        _pid_position_law(x, f(ref.r, dtype=float), f(ref.dr, dtype=float),
                          f(ref.ddr, dtype=float), f(u1, dtype=float), drift, self._P[0, 0],
                          *self._k, self.dt, self._aw, state.sat_dir,
                          state.excess, state.ie, u_xy, rho)
        state.signals["e"] = rho
        return u_xy, state


@register("pid-att", "attitude")
class PIDAttitude(SaturationMemory, ChannelAttitudeController):
    """PID on ``[z, φ, θ, ψ]`` over the nominal model: ``u = (ÿ_d − F0 + v) / g0``."""

    name = "pid-att"
    summary = "PID altitude and attitude loops over the nominal model (gravity, Coriolis, drag)"
    auto_rule = staticmethod(_channels)
    tunable = ("omega",)
    Gains = PIDAttitudeGains
    anti_windup_scheme = "backcalc"
    compiled = CompiledLaw(thrust=_pid_thrust, moments=_pid_moments, applied=_pid_applied,
                           signals=(("e", False, 4),))

    def _setup(self):
        self.kp, self.ki, self.kd = pid_gains(channel_gain(self.gains.omega, 4, "omega"))
        self._k = tuple(np.ascontiguousarray(k[None]) for k in (self.kp, self.ki, self.kd))
        self.q = input_gain_floor(self.gains.q_factor, self.params)[0]
        self._P = np.ascontiguousarray(self.params.packed[:1])
        self._g_level = np.ascontiguousarray(level_input_gains(self.params), dtype=float)
        self._aw = _AW_CODE[self.gains.anti_windup]

    def init(self, batch):
        return ControllerState(z=ControllerState(ie=np.zeros((batch, 1))),
                               att=ControllerState(ie=np.zeros((batch, 3))),
                               nominal=None, nominal_x=None, sat_dir=np.zeros((batch, 4)),
                               excess=np.zeros((batch, 4)))

    def compiled_records(self, state, batch):
        """The records of the compiled loop over ``state``'s arrays."""
        gains = PIDAttitudeRecord(self._P, self._g_level, float(self.q), *self._k,
                                  float(self.dt), self._aw)
        return gains, PIDState(state.z.ie, state.att.ie, state.sat_dir, state.excess,
                               np.empty((batch, 12)), np.full((batch, 4), np.nan))

    def _law(self, t, x, ref, sl, sub, state):
        """``u`` on the channels ``sl`` by :func:`_pid_attitude_law` (compiled); ``e`` logged."""
        sig = state.signals
        if sl.start == 0 or "e" not in sig:
            sig["e"] = np.full((x.shape[0], 4), np.nan)
        f = np.ascontiguousarray
        # thrust and moments of one cascade step see the same x: the nominal model once per
        # step (always afresh in the first phase, so an x updated in place is safe).
        if sl.start == 0 or state.nominal_x is not x:
            state.nominal = np.empty((x.shape[0], 12))
            _nominal_drift(f(x, dtype=float), self._P, state.nominal)
            state.nominal_x = x
        u = np.empty((x.shape[0], sl.stop - sl.start))
        _pid_attitude_law(sl.start, f(x, dtype=float), f(ref.r, dtype=float),
                          f(ref.dr, dtype=float), f(ref.ddr, dtype=float), state.nominal,
                          self._P[0, 0], self._g_level, float(self.q), *self._k, self.dt,
                          self._aw, state.sat_dir, state.excess, sub.ie, u,
                          sig["e"])
        return u


# A factory, not a class: it builds a plain Cascade named "pid", the object the compiled loop,
# the results and the tuner know a pairing by; its facts are attributes of the function.
@register("pid", "vehicle", "PID cascade (pid-pos over pid-att), poles placed per loop")
def _pid_cascade(params, dt, *, position=None, attitude=None, cascade=None):
    """Whole-vehicle PID: gains as ``{"position": {...}, "attitude": {...}}``."""
    every = (cascade or {}).get("position_every", 1)
    ctrl = Cascade(PIDPosition(params, dt * every, **(position or {})),
                   PIDAttitude(params, dt, **(attitude or {})), **(cascade or {}))
    ctrl.name = "pid"
    return ctrl


_pid_cascade.parts = {"position": PIDPosition, "attitude": PIDAttitude}
_pid_cascade.auto_rule = _pid
_pid_cascade.tunable = ("position.omega", "attitude.omega")
