"""INDI, incremental nonlinear dynamic inversion (Smeur, Chu & de Croon 2016; Tal & Karaman
2021), on the fully-actuated subsystem ``[z, φ, θ, ψ]``: SPEC §14.5.

Per channel, with the nominal input gain g_i,0 of SPEC §3 the only model::

    ν = ÿ_d − k_d (ẏ − ẏ_d) − k_p (y − y_d)
    u = H[u_applied] + (ν − H[ÿ]) / g_i,0

H is a second-order low-pass ω_f² / (s² + 2ζ_f ω_f s + ω_f²) applied alike to the applied
input and to the measured rate ẏ; the derivative state of the rate filter is H[ÿ], the
"filtered derivative of the measured rates". Whatever the model misses (drift, disturbance,
parameter error) is in H[ÿ] − g_i,0 H[u]: the law only adds the increment needed on top of
what the vehicle is doing now, so a constant disturbance is rejected with the filter's
dynamics and no integrator.

**Actuator model.** ÿ responds to what the rotors deliver, which with a motor lag τ_m is the
applied input through that lag; the input filter therefore takes the applied input through
the first-order model ``1/(τ s + 1)`` (τ = the gain ``tau_act``, default the nominal
vehicle's τ_m; exact ZOH, :mod:`quadsmc.controllers.actuator_model`) before H, as Smeur
et al. synchronize with their actuator model.
Without it, a 20 ms lag makes the increment inconsistent and the loop unstable at the
vehicle-scaled gains (tests/test_indi.py).

**Anti-windup (SPEC §14.2) is the law itself.** SPEC §14.5 filters the *applied* input: the
increment is then added to what the rotors delivered, so a saturated channel does not
accumulate. Fed the command instead, ``u_k = H[u_cmd] + …`` sums the unmet increments like an
integrator and winds up. The gain ``anti_windup`` says which the filter takes: ``applied``
(SPEC §14.5; switched on in ``rotors`` mode and on RotorPy) or ``off`` (the command, the
default of every law; on ideal actuators the two are the same input, bit for bit).

**Discretization.** Both filters are the exact zero-order-hold discretization of H
(:func:`lowpass_matrices`), so they are stable at any ω_f·dt. At step k the rate filter takes
the measured ẏ_k and the input filter the input applied over the last step, u_{k−1} (handed
by the loop through :meth:`INDI.applied`, SPEC §14.2): both then describe the same interval,
which is what makes the increment consistent. The input filter starts at the nominal
equilibrium input −F_0/g_0 (the hover thrust on z), the rate filter at the measured rate
with zero derivative, so the first step is plain NDI.

Examples
--------
>>> import numpy as np
>>> Phi, Gam = lowpass_matrices(50.0, 0.7, 1e-3)
>>> Phi.shape, Gam.shape
((2, 2), (2,))
>>> np.round(np.linalg.solve(np.eye(2) - Phi, Gam), 12).tolist() == [1.0, 0.0]   # DC gain 1
True
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
from numba import njit

from quadsmc.controllers.actuator_model import actuator_tau, lag_factor
from quadsmc.controllers.antiwindup import check_anti_windup
from quadsmc.controllers.base import (
    ChannelAttitudeController,
    ControllerState,
    Gains,
    Track,
    channel_gain,
)
from quadsmc.controllers.compiled import CompiledLaw, copy_into
from quadsmc.controllers.errors import wrap_row as _wrap
from quadsmc.controllers.guards import floor_row, input_gain_floor
from quadsmc.model.plant import _rhs_row, level_input_gains, pack_params, thrust_gain_row
from quadsmc.model.autogains import _channels
from quadsmc.controllers.facts import register

__all__ = ["INDI", "INDIGains", "lowpass_matrices"]


def lowpass_matrices(omega_f: float, zeta_f: float, dt: float):
    """Exact ZOH discretization of H: ``[h, ḣ]_{k+1} = Phi [h, ḣ]_k + Gam · in_k``.

    Returns ``Phi`` (2, 2) and ``Gam`` (2,); DC gain 1 (``(I − Phi)⁻¹ Gam = [1, 0]``).
    """
    from scipy.linalg import expm

    w = float(omega_f)
    M = np.zeros((3, 3))
    M[0, 1] = 1.0
    M[1, 0], M[1, 1], M[1, 2] = -w * w, -2.0 * zeta_f * w, w * w
    E = expm(M * dt)
    return np.ascontiguousarray(E[:2, :2]), np.ascontiguousarray(E[:2, 2])


@njit(cache=True, nogil=True)
def _indi_law(ch0, x, r, dr, ddr, P, g_level, q, kp, kd, Phi, Gam, lag, hr, hu, ua, u_prev,
              started, u, fsig, fc):
    """SPEC §14.5 for every member and channel ``ch0 …`` of ``[z, φ, θ, ψ]`` (compiled);
    filter states advanced in place.

    Per member b and channel i (column col = i − ch0), y = x[:, 2 + i], ẏ = x[:, 8 + i]:

    - g0 (SPEC §3): cos φ cos θ / m0 floored at ``q`` on z, ``g_level[i]`` on φ, θ, ψ;
    - start (``started[b, i]`` False): ``hr = [ẏ, 0]``, ``hu = [u_eq, 0]``, ``ua = u_eq``,
      u_eq = −F0/g0 the nominal equilibrium input (F0 the drift of
      :func:`quadsmc.model.plant._rhs_row` with zero input and disturbance, as
      :func:`quadsmc.model.plant.subsystem_terms`); else
      ``ua ← u_{k−1} + (ua − u_{k−1}) lag`` (the actuator model, ``lag = e^{−dt/τ}``, 0 for
      none; u_{k−1} = ``u_prev``), ``hr ← Φ hr + Γ ẏ_k`` and ``hu ← Φ hu + Γ ua``;
    - ν = ÿ_d − k_d (ẏ − ẏ_d) − k_p (y − y_d)  (ψ error wrapped);
    - u = hu[0] + (ν − hr[1]) / g0,  hr[1] = H[ÿ], hu[0] = H[u_applied]; ``u_prev`` ← u
      (until :func:`_indi_applied` says what was applied).

    Shapes: ``x`` (B, 12); ``r, dr, ddr`` (B or 1, n); ``P`` (B or 1, 13) packed nominal
    parameters; ``kp, kd`` (B or 1, 4), ``Phi`` (B or 1, 2, 2), ``Gam`` (B or 1, 2), one row
    per member or shared; ``hr, hu`` (B, 4, 2); ``ua, u_prev`` (B, 4); ``started``
    (B, 4) bool. Outputs: ``u`` (B, n) and the signals e = y − y_d, H[ÿ], H[u_applied], four
    columns each (channels ch0 … written) from column ``fc`` of ``fsig`` (B, ·).
    """
    B, n = u.shape
    drift = np.empty(12)
    u0 = np.zeros(4)
    d0 = np.zeros(6)
    for b in range(B):
        pb = b if P.shape[0] > 1 else 0
        rb = b if r.shape[0] > 1 else 0
        drb = b if dr.shape[0] > 1 else 0
        ddrb = b if ddr.shape[0] > 1 else 0
        gb = b if kp.shape[0] > 1 else 0
        fb = b if Phi.shape[0] > 1 else 0
        fresh = False
        for col in range(n):
            fresh = fresh or not started[b, ch0 + col]
        if fresh:
            _rhs_row(drift, x[b], u0, 0.0, d0, P[pb])
        for col in range(n):
            i = ch0 + col
            yi, dyi = x[b, 2 + i], x[b, 8 + i]
            if i == 0:
                g0 = floor_row(thrust_gain_row(x[b, 3], x[b, 4], P[pb, 0]), q)
            else:
                g0 = g_level[i]
            if not started[b, i]:
                u_eq = -drift[8 + i] / g0
                hr[b, i, 0], hr[b, i, 1] = dyi, 0.0
                hu[b, i, 0], hu[b, i, 1] = u_eq, 0.0
                ua[b, i] = u_eq
                started[b, i] = True
            else:
                ua[b, i] = u_prev[b, i] + (ua[b, i] - u_prev[b, i]) * lag
                a0, a1 = hr[b, i, 0], hr[b, i, 1]
                F, G = Phi[fb], Gam[fb]
                hr[b, i, 0] = F[0, 0] * a0 + F[0, 1] * a1 + G[0] * dyi
                hr[b, i, 1] = F[1, 0] * a0 + F[1, 1] * a1 + G[1] * dyi
                c0, c1 = hu[b, i, 0], hu[b, i, 1]
                hu[b, i, 0] = F[0, 0] * c0 + F[0, 1] * c1 + G[0] * ua[b, i]
                hu[b, i, 1] = F[1, 0] * c0 + F[1, 1] * c1 + G[1] * ua[b, i]
            e = yi - r[rb, col]
            if i == 3:
                e = _wrap(e)
            nu = ddr[ddrb, col] - kd[gb, i] * (dyi - dr[drb, col]) - kp[gb, i] * e
            ui = hu[b, i, 0] + (nu - hr[b, i, 1]) / g0
            u[b, col] = ui
            u_prev[b, i] = ui
            fsig[b, fc + i] = e
            fsig[b, fc + 4 + i] = hr[b, i, 1]
            fsig[b, fc + 8 + i] = hu[b, i, 0]


_SIGNALS = ("e", "ddy_f", "u_f")


class INDIRecord(NamedTuple):
    """:class:`INDI`'s gains record for the compiled loop (:func:`_indi_law`'s constants)."""

    P: np.ndarray
    g_level: np.ndarray
    q: float
    kp: np.ndarray
    kd: np.ndarray
    Phi: np.ndarray
    Gam: np.ndarray
    lag: float
    anti_windup: bool
    per_member = ("P", "kp", "kd", "Phi", "Gam")


class INDIState(NamedTuple):
    """:class:`INDI`'s state record: the rate and input filters, the actuator model's
    sample, the last input and whether each channel has started."""

    hr: np.ndarray
    hu: np.ndarray
    ua: np.ndarray
    u_prev: np.ndarray
    started: np.ndarray


@njit(cache=True, nogil=True)
def _indi_thrust(t, x, r, dr, ddr, g, s, u1, fsig, bsig, fc, bc):
    _indi_law(np.int64(0), x, r, dr, ddr, g.P, g.g_level, g.q, g.kp, g.kd, g.Phi, g.Gam, g.lag,
              s.hr, s.hu, s.ua, s.u_prev, s.started, u1, fsig, fc)


@njit(cache=True, nogil=True)
def _indi_moments(t, x, r, dr, ddr, g, s, u234, fsig, bsig, fc, bc):
    _indi_law(np.int64(1), x, r, dr, ddr, g.P, g.g_level, g.q, g.kp, g.kd, g.Phi, g.Gam, g.lag,
              s.hr, s.hu, s.ua, s.u_prev, s.started, u234, fsig, fc)


@njit(cache=True, nogil=True)
def _indi_applied(g, s, u_cmd, u_applied):
    """The input filter's next sample is what was applied (``anti_windup = "applied"``)."""
    if g.anti_windup:
        copy_into(s.u_prev, u_applied)


@dataclasses.dataclass(frozen=True)
class INDIGains(Gains):
    """Gains of :class:`INDI` on ``[z, φ, θ, ψ]`` (SPEC §14.5).

    Parameters
    ----------
    omega : closed-loop bandwidth per channel, rad/s: k_p = ω², k_d = 2ω (a double pole at
        −ω, the vehicle-scaled rule's placement; default the PID cascade's bandwidths).
    omega_f : natural frequency of the filter H, rad/s (SPEC default 50).
    zeta_f : damping of H (SPEC default 0.7).
    q_factor : floor of the z input gain, g_z,0 ≥ q_factor / m0 (as the other laws).
    tau_act : time constant of the actuator model, s (default: the nominal vehicle's τ_m;
        0: the applied input acts at once).
    anti_windup : ``off`` (the input filter takes the command) or ``applied`` (what the
        actuators let through, SPEC §14.5; the scheme switched on in rotors mode).
    """

    omega: float | tuple = (4.0, 15.0, 15.0, 8.0)
    omega_f: float = 50.0
    zeta_f: float = 0.7
    q_factor: float = 0.1
    tau_act: float | None = None
    anti_windup: str = "off"

    def __post_init__(self):
        self.check_positive("omega", "omega_f", "zeta_f", "q_factor")
        if self.tau_act is not None:
            self.check_positive("tau_act", strict=False)
        check_anti_windup(self.anti_windup, ("off", "applied"), "indi")


@register("indi", "attitude")
class INDI(ChannelAttitudeController):
    """INDI attitude and altitude control, SPEC §14.5; the law is the kernel :func:`_indi_law`.

    The only model is g_i,0 of SPEC §3 (cos φ cos θ / m0 floored at q_factor/m0, l/I_x,
    l/I_y, 1/I_z); the nominal drift F_0 is used once, to start the input filter at
    equilibrium. With ``anti_windup = "applied"`` :meth:`applied` feeds the input filter with
    what the actuators let through, so rotor saturation is seen by the law (no separate
    anti-windup is needed).

    Logged signals (each ``(B, 4)`` over ``[z, φ, θ, ψ]``): ``e`` (y − y_d), ``ddy_f``
    (H[ÿ]), ``u_f`` (H[u_applied]).

    Examples
    --------
    >>> import numpy as np
    >>> from quadsmc.model.vehicles import preset
    >>> p = preset("labbadi")
    >>> ctrl = INDI(p, 1e-3)
    >>> st = ctrl.init(1)
    >>> ref = Track(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)))
    >>> u1, st = ctrl.thrust(0.0, np.zeros((1, 12)), ref, st)
    >>> round(float(u1[0]) / (p.m * p.g), 9)   # at rest on the reference: hover thrust
    1.0
    """

    name = "indi"
    summary = "INDI (Smeur et al. 2016): increment on filtered acceleration and applied input"
    auto_rule = staticmethod(_channels)
    tunable = ("omega", "omega_f")
    Gains = INDIGains
    anti_windup_scheme = "applied"
    compiled = CompiledLaw(thrust=_indi_thrust, moments=_indi_moments, applied=_indi_applied,
                           signals=tuple((n, False, 4) for n in _SIGNALS))

    def _setup(self):
        gn, p = self.gains, self.params
        w = channel_gain(gn.omega, 4, "omega")
        self.kp, self.kd = np.ascontiguousarray(w * w), np.ascontiguousarray(2.0 * w)
        self.Phi, self.Gam = lowpass_matrices(gn.omega_f, gn.zeta_f, self.dt)
        self.g_level = np.ascontiguousarray(level_input_gains(p))
        self.q = input_gain_floor(gn.q_factor, p)[0]
        self.lag = lag_factor(actuator_tau(p, gn.tau_act), self.dt)
        self._P = p.packed
        self._k = tuple(np.ascontiguousarray(a[None]) for a in (self.kp, self.kd, self.Phi,
                                                                 self.Gam))

    def init(self, batch: int) -> ControllerState:
        """Filters not started (they start at the first step, at equilibrium)."""
        pack_params(self.params, batch)
        return ControllerState(z=ControllerState(), att=ControllerState(),
                               hr=np.zeros((batch, 4, 2)), hu=np.zeros((batch, 4, 2)),
                               ua=np.zeros((batch, 4)), u_prev=np.full((batch, 4), np.nan),
                               started=np.zeros((batch, 4), bool), sig_buf=None)

    def compiled_records(self, state, batch):
        """The records of the compiled loop over ``state``'s arrays."""
        gains = INDIRecord(self._P, self.g_level, float(self.q), *self._k, float(self.lag),
                           self.gains.anti_windup == "applied")
        return gains, INDIState(state.hr, state.hu, state.ua, state.u_prev, state.started)

    def applied(self, u_cmd, u_applied, state):
        """The input filter's next sample: what the actuators applied (SPEC §14.2, §14.5),
        with ``anti_windup = "applied"``; else it keeps the command."""
        if self.gains.anti_windup == "applied":
            state.u_prev[...] = u_applied

    def _law(self, t, x, ref: Track, sl: slice, sub, state):
        """:func:`_indi_law` on the channels ``sl``; the signals of ``[z, φ, θ, ψ]`` start
        afresh (NaN) with the altitude phase."""
        batch = x.shape[0]
        if sl.start == 0 or state.sig_buf is None:
            state.sig_buf = np.full((batch, 4 * len(_SIGNALS)), np.nan)
            for k, name in enumerate(_SIGNALS):
                state.signals[name] = state.sig_buf[:, 4 * k:4 * k + 4]
        u = np.empty((batch, sl.stop - sl.start))
        f = np.ascontiguousarray
        _indi_law(sl.start, f(x, dtype=float), f(ref.r, dtype=float), f(ref.dr, dtype=float),
                  f(ref.ddr, dtype=float), self._P, self.g_level, float(self.q), *self._k,
                  self.lag, state.hr, state.hu, state.ua,
                  state.u_prev, state.started, u, state.sig_buf, 0)
        return u
