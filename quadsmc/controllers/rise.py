"""RISE baseline: robust integral of the sign of the error (SPEC §9, paper ref. [37]).

Source: B. Xian, D. M. Dawson, M. S. de Queiroz, J. Chen, "A continuous asymptotic tracking
control strategy for uncertain nonlinear systems", IEEE Trans. Automatic Control 49(7),
2004, pp. 1206–1211 (the control law μ(t)), as SPEC §9 restates it: for a channel
ÿ = F + g u with nominal F0, g0 and
``e1 = y_d − y`` (ψ wrapped), ``e2 = ė1 + α1 e1``::

    μ(t) = (k_s + 1) e2(t) − (k_s + 1) e2(0) + ∫₀ᵗ [ (k_s + 1) α2 e2(τ) + β sgn(e2(τ)) ] dτ
    u    = ( μ + ÿ_d − F0 ) / g0

so that ë1 = −μ + (F0 − F) + (g0 − g)u: μ is a continuous control whose derivative contains
β sgn(e2), which rejects a disturbance with bounded derivatives asymptotically. The integral is
advanced by forward Euler after use (SPEC §12): μ_k uses ∫₀^{t_k}. Ω_r = 0 in F0 as in the PID
baseline.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from quadsmc.model.plant import subsystem_terms
from quadsmc.controllers._member import check_members, member_gain
from quadsmc.controllers.antiwindup import ANTI_WINDUP_MODES, SaturationMemory, check_anti_windup, deepens
from quadsmc.controllers.guards import floored_input_gains, input_gain_floor
from quadsmc.controllers.base import ChannelAttitudeController, ControllerState, Gains, Track

__all__ = ["RISE", "RISEGains"]

_SIGNALS = ("e1", "e2", "mu", "integral")


@dataclasses.dataclass(frozen=True)
class RISEGains(Gains):
    """Gains of :class:`RISE` (SPEC §9). Not in the paper: defaults are starting values (the
    centres of the tuning boxes); shipped tuned values are in ``quadsmc/gains/rise.toml``.

    Each is a number, one per channel ``[z, φ, θ, ψ]``, or one row per batch member ``(B, 4)``.

    Parameters
    ----------
    alpha1 : α1 > 0, weight of e1 in e2, 1/s.
    alpha2 : α2 > 0, integral gain on e2, 1/s.
    ks : k_s > 0, the linear gain (k_s + 1) on e2, 1/s.
    beta : β ≥ 0, gain of the integrated sign, m/s³ (z) or rad/s³ (attitude).
    q_factor : floor of the z input gain, g0 ≥ q_factor / m0.
    anti_windup : ``off``, ``backcalc`` or ``conditional`` (SPEC §14.2). ``backcalc`` (the
        scheme used when switched on: the integral enters u linearly through 1/g0) adds
        ``g0 (u_applied − u_cmd) / T_t`` to the integral's rate, ``T_t = 1/sqrt(α1 α2)`` (the
        geometric mean of the e2 filter and integral time constants); ``conditional`` stops
        the integrand where it would deepen the saturation.
    """

    alpha1: float | tuple = (2.0, 8.0, 8.0, 4.0)
    alpha2: float | tuple = (1.0, 4.0, 4.0, 2.0)
    ks: float | tuple = (8.0, 30.0, 30.0, 16.0)
    beta: float | tuple = (1.0, 5.0, 5.0, 2.0)
    q_factor: float = 0.1
    anti_windup: str = "off"

    def __post_init__(self):
        check_anti_windup(self.anti_windup, ANTI_WINDUP_MODES, "rise")
        self.check_positive("alpha1", "alpha2", "ks", "q_factor")
        self.check_positive("beta", strict=False)


class RISE(SaturationMemory, ChannelAttitudeController):
    """Robust integral of the sign of the error on ``[z, φ, θ, ψ]`` (Xian et al. 2004), SPEC §9.

    Parameters
    ----------
    params : QuadParams
        Nominal parameters (F0, g0).
    dt : float
        Control step, s.
    **gains
        Fields of :class:`RISEGains`.

    Notes
    -----
    Logged signals, each ``(B, 4)`` over ``[z, φ, θ, ψ]``: ``e1`` (y_d − y), ``e2``, ``mu``
    and ``integral`` (the ∫₀^{t_k} term of μ).

    Examples
    --------
    >>> import numpy as np
    >>> from quadsmc.model.vehicles import preset
    >>> from quadsmc.controllers import Track
    >>> p = preset("labbadi")
    >>> ctrl = RISE(p, 1e-3)
    >>> st = ctrl.init(1)
    >>> zero = np.zeros((1, 1))
    >>> u1, st = ctrl.thrust(0.0, np.zeros((1, 12)), Track(zero, zero, zero), st)
    >>> round(float(u1[0] / (p.m * p.g)), 6)
    1.0
    """

    name = "rise"
    summary = "RISE baseline [37] (Xian et al. 2004): robust integral of the sign of the error"
    Gains = RISEGains
    member_gains = True
    anti_windup_scheme = "backcalc"

    def _setup(self):
        gn = self.gains
        self.g_arr = {n: member_gain(getattr(gn, n), 4, n)
                      for n in ("alpha1", "alpha2", "ks", "beta")}
        self.q = input_gain_floor(gn.q_factor, self.params)[0]

    def init(self, batch: int) -> ControllerState:
        """Zero integral; e2(0) is taken at the first step."""
        check_members(batch, self.g_arr, self.name)
        return ControllerState(
            z=ControllerState(e2_0=None, integral=np.zeros((batch, 1))),
            att=ControllerState(e2_0=None, integral=np.zeros((batch, 3))),
            sat_dir=np.zeros((batch, 4)), excess=np.zeros((batch, 4)))


    def _law(self, t, x, ref: Track, sl: slice, sub, state):
        e, de = self._errors(x, ref, sl)
        e1, de1 = -e, -de  # RISE's convention: e1 = y_d − y
        G = {n: a[:, sl] for n, a in self.g_arr.items()}
        e2 = de1 + G["alpha1"] * e1
        if sub.e2_0 is None:
            sub.e2_0 = e2.copy()
        k1 = G["ks"] + 1.0
        integral = sub.integral
        mu = k1 * (e2 - sub.e2_0) + integral
        F0, g0, _ = subsystem_terms(x, self.params)
        g = floored_input_gains(g0, sl, self.q)
        u = (mu + ref.ddr - F0[:, sl]) / g
        rate = k1 * G["alpha2"] * e2 + G["beta"] * np.sign(e2)
        aw = self.gains.anti_windup
        if aw == "backcalc":
            rate = rate + g * state.excess[:, sl] * np.sqrt(G["alpha1"] * G["alpha2"])
        elif aw == "conditional":
            rate = np.where(deepens(state.sat_dir[:, sl], rate), 0.0, rate)
        sub.integral = integral + self.dt * rate
        self._log(state, sl, x.shape[0], **dict(zip(_SIGNALS, (e1, e2, mu, integral))))
        return u
