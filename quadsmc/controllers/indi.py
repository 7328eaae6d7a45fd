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
from quadsmc.controllers.errors import wrap_row as _wrap
from quadsmc.controllers.guards import floor, input_gain_floor
from quadsmc.model.plant import level_input_gains, subsystem_terms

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
def _indi_law(y, dy, r, dr, ddr, g0, u_eq, kp, kd, Phi, Gam, lag, hr, hu, ua, u_prev, started,
              wrap_last, u, sig):
    """SPEC §14.5 for every member and channel (compiled); filter states advanced in place.

    Per member b and channel i:

    - start (``started`` False): ``hr = [ẏ, 0]``, ``hu = [u_eq, 0]``, ``ua = u_eq``; else
      ``ua ← u_{k−1} + (ua − u_{k−1}) lag`` (the actuator model, ``lag = e^{−dt/τ}``, 0 for
      none), ``hr ← Φ hr + Γ ẏ_k`` and ``hu ← Φ hu + Γ ua``;
    - ν = ÿ_d − k_d (ẏ − ẏ_d) − k_p (y − y_d)  (yaw error wrapped when ``wrap_last``);
    - u = hu[0] + (ν − hr[1]) / g0,  hr[1] = H[ÿ], hu[0] = H[u_applied].

    Shapes: ``y, dy, g0, u_eq, u_prev, u`` (B, n); ``r, dr, ddr`` (B or 1, n); ``kp, kd`` (n,);
    ``hr, hu`` (B, n, 2); ``ua`` (B, n); ``sig`` (3, B, n): e = y − y_d, H[ÿ], H[u_applied].
    """
    B, n = y.shape
    for b in range(B):
        rb = b if r.shape[0] > 1 else 0
        for i in range(n):
            if not started:
                hr[b, i, 0], hr[b, i, 1] = dy[b, i], 0.0
                hu[b, i, 0], hu[b, i, 1] = u_eq[b, i], 0.0
                ua[b, i] = u_eq[b, i]
            else:
                ua[b, i] = u_prev[b, i] + (ua[b, i] - u_prev[b, i]) * lag
                a0, a1 = hr[b, i, 0], hr[b, i, 1]
                hr[b, i, 0] = Phi[0, 0] * a0 + Phi[0, 1] * a1 + Gam[0] * dy[b, i]
                hr[b, i, 1] = Phi[1, 0] * a0 + Phi[1, 1] * a1 + Gam[1] * dy[b, i]
                c0, c1 = hu[b, i, 0], hu[b, i, 1]
                hu[b, i, 0] = Phi[0, 0] * c0 + Phi[0, 1] * c1 + Gam[0] * ua[b, i]
                hu[b, i, 1] = Phi[1, 0] * c0 + Phi[1, 1] * c1 + Gam[1] * ua[b, i]
            e = y[b, i] - r[rb, i]
            if wrap_last and i == n - 1:
                e = _wrap(e)
            nu = ddr[rb, i] - kd[i] * (dy[b, i] - dr[rb, i]) - kp[i] * e
            u[b, i] = hu[b, i, 0] + (nu - hr[b, i, 1]) / g0[b, i]
            sig[0, b, i], sig[1, b, i], sig[2, b, i] = e, hr[b, i, 1], hu[b, i, 0]


_SIGNALS = ("e", "ddy_f", "u_f")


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
    Gains = INDIGains
    anti_windup_scheme = "applied"

    def _setup(self):
        gn, p = self.gains, self.params
        w = channel_gain(gn.omega, 4, "omega")
        self.kp, self.kd = np.ascontiguousarray(w * w), np.ascontiguousarray(2.0 * w)
        self.Phi, self.Gam = lowpass_matrices(gn.omega_f, gn.zeta_f, self.dt)
        self.g_level = level_input_gains(p)
        self.q = input_gain_floor(gn.q_factor, p)[0]
        self.lag = lag_factor(actuator_tau(p, gn.tau_act), self.dt)

    def init(self, batch: int) -> ControllerState:
        return ControllerState(z=ControllerState(), att=ControllerState(),
                               hr=np.zeros((batch, 4, 2)), hu=np.zeros((batch, 4, 2)),
                               ua=np.zeros((batch, 4)),
                               u_prev=None, started=np.zeros(4, bool), sig_buf=None)

    def applied(self, u_cmd, u_applied, state):
        """The input filter's next sample: what the actuators applied (SPEC §14.2, §14.5),
        with ``anti_windup = "applied"``; else it keeps the command."""
        if self.gains.anti_windup == "applied":
            state.u_prev = np.array(u_applied, dtype=float)

    def _law(self, t, x, ref: Track, sl: slice, sub, state):
        batch, n = x.shape[0], sl.stop - sl.start
        f = np.ascontiguousarray
        y, dy = f(x[:, 2 + sl.start:2 + sl.stop]), f(x[:, 8 + sl.start:8 + sl.stop])
        F0, g_all, _ = subsystem_terms(x, self.params)
        g0 = np.broadcast_to(self.g_level[sl], (batch, n)).copy()
        if sl.start == 0:
            g0[:, 0] = floor(g_all[:, 0], self.q)
            state.sig_buf = np.full((len(_SIGNALS), batch, 4), np.nan)
            for k, name in enumerate(_SIGNALS):
                state.signals[name] = state.sig_buf[k]
        started = bool(state.started[sl.start])
        if state.u_prev is None:
            state.u_prev = np.full((batch, 4), np.nan)
        u_eq = f(-F0[:, sl] / g0)
        hr, hu, ua = f(state.hr[:, sl]), f(state.hu[:, sl]), f(state.ua[:, sl])
        sig = np.empty((len(_SIGNALS), batch, n))
        u = np.empty((batch, n))
        _indi_law(y, dy, f(ref.r, dtype=float), f(ref.dr, dtype=float), f(ref.ddr, dtype=float),
                  g0, u_eq, self.kp[sl], self.kd[sl], self.Phi, self.Gam, self.lag, hr, hu, ua,
                  f(state.u_prev[:, sl]), started, sl.stop == 4, u, sig)
        state.hr[:, sl], state.hu[:, sl], state.ua[:, sl] = hr, hu, ua
        state.u_prev[:, sl] = u  # until the loop says what was applied (applied())
        state.sig_buf[:, :, sl] = sig
        state.started[sl] = True
        return u
