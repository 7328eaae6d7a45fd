"""PID cascade: what practitioners fly (SPEC §9), as position and attitude halves.

Each loop inverts the nominal model and closes a PID on the error of a double integrator,
``ë = −k_d ė − k_p e − k_i ∫e``. The gains are set by pole placement from one bandwidth ω
per channel: a triple closed-loop pole at ``−ω`` gives ``k_d = 3ω, k_p = 3ω², k_i = ω³``
(characteristic polynomial ``(s + ω)³``). Inner loops are several times faster than the
outer one, as cascade design asks.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from quadsmc.model.plant import subsystem_terms
from quadsmc.controllers.antiwindup import ANTI_WINDUP_MODES, SaturationMemory, check_anti_windup, deepens
from quadsmc.controllers.errors import tracking_errors
from quadsmc.controllers.guards import floored_input_gains, input_gain_floor
from quadsmc.controllers.base import (ChannelAttitudeController, ControllerState, Gains, PositionController,
                   channel_gain)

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


def _pid(e, de, state, kp, ki, kd, dt, aw="off", sat_dir=None, excess=None, g=None):
    """PID acceleration command; the integral is advanced by forward Euler after use.

    Anti-windup (SPEC §14.2) on ``u = (… − k_i ∫e) / g``: ``backcalc`` adds
    ``−g (u_applied − u_cmd) / (k_i T_t)`` to the integrand, ``T_t = sqrt(T_i T_d) = sqrt(k_d/k_i)``
    (Åström & Hägglund); ``conditional`` stops it where it would deepen the saturation.
    """
    v = -kd * de - kp * e - ki * state.ie
    if aw == "backcalc":
        e = e - g * excess / (ki * np.sqrt(kd / ki))
    elif aw == "conditional":
        e = np.where(deepens(sat_dir, -e), 0.0, e)
    state.ie = state.ie + dt * e
    return v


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


class PIDPosition(SaturationMemory, PositionController):
    """PID on x, y with nominal drag compensation: ``u_xy = (m0/u1)(M̈_d − f2,0 + v)``."""

    name = "pid-pos"
    summary = "PID position loop, poles placed at -omega (triple), nominal drag compensated"
    Gains = PIDPositionGains
    anti_windup_scheme = "backcalc"

    def _setup(self):
        self.kp, self.ki, self.kd = pid_gains(channel_gain(self.gains.omega, 2, "omega"))

    def init(self, batch):
        return ControllerState(ie=np.zeros((batch, 2)), sat_dir=np.zeros((batch, 2)),
                               excess=np.zeros((batch, 2)))

    def step(self, t, x, ref, u1, state):
        rho, drho = tracking_errors(x, 0, ref.r, ref.dr)
        _, _, f2 = subsystem_terms(x, self.params)
        g = (u1 / self.params.m)[:, None]
        v = _pid(rho, drho, state, self.kp, self.ki, self.kd, self.dt, self.gains.anti_windup,
                 state.sat_dir, state.excess, g)
        u_xy = (self.params.m / u1)[:, None] * (ref.ddr - f2 + v)
        state.signals["e"] = rho
        return u_xy, state


class PIDAttitude(SaturationMemory, ChannelAttitudeController):
    """PID on ``[z, φ, θ, ψ]`` over the nominal model: ``u = (ÿ_d − F0 + v) / g0``."""

    name = "pid-att"
    summary = "PID altitude and attitude loops over the nominal model (gravity, Coriolis, drag)"
    Gains = PIDAttitudeGains
    anti_windup_scheme = "backcalc"

    def _setup(self):
        self.kp, self.ki, self.kd = pid_gains(channel_gain(self.gains.omega, 4, "omega"))
        self.q = input_gain_floor(self.gains.q_factor, self.params)[0]

    def init(self, batch):
        return ControllerState(z=ControllerState(ie=np.zeros((batch, 1))),
                               att=ControllerState(ie=np.zeros((batch, 3))),
                               nominal=None, nominal_x=None, sat_dir=np.zeros((batch, 4)),
                               excess=np.zeros((batch, 4)))

    def _law(self, t, x, ref, sl, sub, state):
        # thrust and moments of one cascade step see the same x: evaluate the nominal model
        # once per step (always afresh in the first phase, so an x updated in place is safe).
        if sl.start == 0 or state.nominal_x is not x:
            state.nominal, state.nominal_x = subsystem_terms(x, self.params), x
        F0, g0, _ = state.nominal
        e, de = self._errors(x, ref, sl)
        g = floored_input_gains(g0, sl, self.q)
        v = _pid(e, de, sub, self.kp[sl], self.ki[sl], self.kd[sl], self.dt,
                 self.gains.anti_windup, state.sat_dir[:, sl], state.excess[:, sl], g)
        self._log(state, sl, x.shape[0], e=e)
        return (ref.ddr - F0[:, sl] + v) / g
