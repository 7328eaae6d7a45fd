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

The law is one compiled kernel, :func:`_rise_law`, looping over members and channels; the
Python path and the compiled simulation loop (:mod:`quadsmc.controllers.compiled`) both run it.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
from numba import njit

from quadsmc.model.plant import _rhs_row, level_input_gains, thrust_gain_row
from quadsmc.controllers._member import check_members, member_gain
from quadsmc.controllers.antiwindup import (ANTI_WINDUP_MODES, SaturationMemory, check_anti_windup,
                                            saturation_rows)
from quadsmc.controllers.compiled import CompiledLaw
from quadsmc.controllers.errors import tracking_error_row
from quadsmc.controllers.guards import floor_row, input_gain_floor
from quadsmc.controllers.base import ChannelAttitudeController, ControllerState, Gains, Track
from quadsmc.model.autogains import _rise
from quadsmc.controllers.facts import register

__all__ = ["RISE", "RISEGains"]

_SIGNALS = ("e1", "e2", "mu", "integral")
#: Per-member gains of :class:`RISE`, in the row order of its packed gain array.
MEMBER_GAINS = ("alpha1", "alpha2", "ks", "beta")
#: Codes of the ``anti_windup`` modes in the compiled kernels.
_AW_CODE = {"off": 0, "conditional": 1, "backcalc": 2}


@njit(cache=True, nogil=True)
def _rise_law(ch0, x, r, dr, ddr, G, P, g_level, q, dt, aw, sat_dir, excess, e2_0, started,
              integral, u, sig, fc):
    """The RISE law of SPEC §9 for every member and the channels ``ch0 …`` (compiled).

    Per member b and channel i of ``[z, φ, θ, ψ]`` (i = ch0 + column), with e = y − y_d
    (ψ wrapped, :func:`quadsmc.controllers.errors.tracking_error_row`):

    - e1 = −e, e2 = ė1 + α1 e1; e2(0) (``e2_0``, (B, n)) is taken at the member's first step
      (``started`` False, then True);
    - μ = (k_s + 1)(e2 − e2(0)) + ∫, with ∫ = ``integral`` (B, n) at t_k;
    - u = (μ + ÿ_d − F0) / g0, F0 the nominal drift (:func:`quadsmc.model.plant._rhs_row` with
      zero input, disturbance and Ω_r, as :func:`quadsmc.model.plant.subsystem_terms`), g0
      the nominal input gain of SPEC §3 (cos φ cos θ / m0 floored at ``q`` for z, the
      constants ``g_level`` otherwise);
    - ∫ ← ∫ + dt [(k_s + 1) α2 e2 + β sgn(e2)] (forward Euler after use, SPEC §12), with
      SPEC §14.2's anti-windup: ``aw`` 2 (backcalc) adds g0 (u_applied − u_cmd) √(α1 α2)
      (``excess`` (B, 4)) to the rate, ``aw`` 1 (conditional) zeroes it where it has the
      sign of the last saturation (``sat_dir`` (B, 4)).

    Shapes: ``x`` (B, 12); ``r, dr, ddr`` (B or 1, n); ``G`` (B or 1, 4, 4) gains in the
    order :data:`MEMBER_GAINS`; ``P`` (1, 13) packed nominal parameters. Outputs: ``u``
    (B, n) and the signals in the order of ``_SIGNALS``, four columns each (channels ch0 …
    written) from column ``fc`` of ``sig`` (B, ·).
    """
    B, n = u.shape
    drift = np.empty(12)
    u0 = np.zeros(4)
    d0 = np.zeros(6)
    m0 = P[0, 0]
    for b in range(B):
        gb = G[b if G.shape[0] > 1 else 0]
        rb = b if r.shape[0] > 1 else 0
        drb = b if dr.shape[0] > 1 else 0
        ddrb = b if ddr.shape[0] > 1 else 0
        _rhs_row(drift, x[b], u0, 0.0, d0, P[0])
        first = not started[b]
        for col in range(n):
            i = ch0 + col
            a1, a2, ks, beta = gb[0, i], gb[1, i], gb[2, i], gb[3, i]
            e, de = tracking_error_row(x[b], 2 + i, r[rb, col], dr[drb, col])
            e1, de1 = -e, -de  # RISE's convention: e1 = y_d − y
            e2 = de1 + a1 * e1
            if first:
                e2_0[b, col] = e2
            k1 = ks + 1.0
            ie = integral[b, col]
            mu = k1 * (e2 - e2_0[b, col]) + ie
            g = floor_row(thrust_gain_row(x[b, 3], x[b, 4], m0), q) if i == 0 else g_level[i]
            u[b, col] = (mu + ddr[ddrb, col] - drift[8 + i]) / g
            rate = k1 * a2 * e2 + beta * np.sign(e2)
            if aw == 2:
                rate = rate + g * excess[b, i] * np.sqrt(a1 * a2)
            elif aw == 1 and sat_dir[b, i] * rate > 0.0:
                rate = 0.0
            integral[b, col] = ie + dt * rate
            sig[b, fc + i] = e1
            sig[b, fc + 4 + i] = e2
            sig[b, fc + 8 + i] = mu
            sig[b, fc + 12 + i] = ie
        started[b] = True


class RISERecord(NamedTuple):
    """RISE's gains record for the compiled loop."""

    G: np.ndarray
    P: np.ndarray
    g_level: np.ndarray
    q: float
    dt: float
    aw: int
    per_member = ("G",)


class RISEState(NamedTuple):
    """RISE's state record: per channel group (z, attitude) e2(0), whether it is taken, and
    the integral; the saturation memory over ``[z, φ, θ, ψ]``."""

    z_e2_0: np.ndarray
    z_started: np.ndarray
    z_integral: np.ndarray
    att_e2_0: np.ndarray
    att_started: np.ndarray
    att_integral: np.ndarray
    sat_dir: np.ndarray
    excess: np.ndarray


@njit(cache=True, nogil=True)
def _rise_thrust(t, x, r, dr, ddr, g, s, u1, fsig, bsig, fc, bc):
    _rise_law(np.int64(0), x, r, dr, ddr, g.G, g.P, g.g_level, g.q, g.dt, g.aw, s.sat_dir,
              s.excess, s.z_e2_0, s.z_started, s.z_integral, u1, fsig, fc)


@njit(cache=True, nogil=True)
def _rise_moments(t, x, r, dr, ddr, g, s, u234, fsig, bsig, fc, bc):
    _rise_law(np.int64(1), x, r, dr, ddr, g.G, g.P, g.g_level, g.q, g.dt, g.aw, s.sat_dir,
              s.excess, s.att_e2_0, s.att_started, s.att_integral, u234, fsig, fc)


@njit(cache=True, nogil=True)
def _rise_applied(g, s, u_cmd, u_applied):
    if g.aw != 0:
        saturation_rows(u_cmd, u_applied, s.sat_dir, s.excess)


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


@register("rise", "attitude")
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
    The law is :func:`_rise_law` (compiled); every numeric gain may carry one row per member
    (``member_gains = True``).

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
    auto_rule = staticmethod(_rise)
    tunable = ("alpha1", "alpha2", "ks", "beta")
    display_name = "RISE"
    color = "#2ca02c"
    Gains = RISEGains
    member_gains = True
    anti_windup_scheme = "backcalc"
    compiled = CompiledLaw(thrust=_rise_thrust, moments=_rise_moments, applied=_rise_applied,
                           signals=tuple((n, False, 4) for n in _SIGNALS))

    def _setup(self):
        gn = self.gains
        self.g_arr = {n: member_gain(getattr(gn, n), 4, n) for n in MEMBER_GAINS}
        rows = max(a.shape[0] for a in self.g_arr.values())
        for n, a in self.g_arr.items():
            if a.shape[0] not in (1, rows):
                raise ValueError(f"controller {self.name!r}: gain {n} has {a.shape[0]} rows; "
                                 f"expected 1 or {rows} (one per batch member, as the others)")
        # Packed for the kernel: (1 or B, 4, 4), C order.
        self._G = np.ascontiguousarray(np.stack(
            [np.broadcast_to(self.g_arr[n], (rows, 4)) for n in MEMBER_GAINS], axis=1))
        self.q = float(input_gain_floor(gn.q_factor, self.params)[0])
        self._P = np.ascontiguousarray(self.params.packed[:1])
        self._g_level = np.ascontiguousarray(level_input_gains(self.params), dtype=float)
        self._aw = _AW_CODE[gn.anti_windup]

    def init(self, batch: int) -> ControllerState:
        """Zero integral; e2(0) is taken at the first step."""
        check_members(batch, self.g_arr, self.name)

        def group(n):
            return ControllerState(e2_0=np.zeros((batch, n)), started=np.zeros(batch, bool),
                                   integral=np.zeros((batch, n)))

        return ControllerState(z=group(1), att=group(3), sat_dir=np.zeros((batch, 4)),
                               excess=np.zeros((batch, 4)), sig_buf=None)

    def compiled_records(self, state, batch):
        """The records of the compiled loop over ``state``'s arrays."""
        gains = RISERecord(self._G, self._P, self._g_level, self.q, float(self.dt), self._aw)
        z, a = state.z, state.att
        return gains, RISEState(z.e2_0, z.started, z.integral, a.e2_0, a.started, a.integral,
                                state.sat_dir, state.excess)

    def _law(self, t, x, ref: Track, sl: slice, sub, state):
        """SPEC §9 on the channels ``sl`` by :func:`_rise_law` (compiled); returns u, shape
        ``(B, n)``."""
        batch = x.shape[0]
        sig = state.signals
        if sl.start == 0 or "mu" not in sig:
            state.sig_buf = np.full((batch, 4 * len(_SIGNALS)), np.nan)
            for k, name in enumerate(_SIGNALS):
                sig[name] = state.sig_buf[:, 4 * k:4 * k + 4]
        u = np.empty((batch, sl.stop - sl.start))
        f = np.ascontiguousarray
        _rise_law(sl.start, f(x, dtype=float), f(ref.r, dtype=float), f(ref.dr, dtype=float),
                  f(ref.ddr, dtype=float), self._G, self._P, self._g_level, self.q, self.dt,
                  self._aw, f(state.sat_dir, dtype=float), f(state.excess, dtype=float),
                  sub.e2_0, sub.started, sub.integral, u, state.sig_buf, 0)
        return u
