"""L1-adaptive augmentation of the nonlinear MPC (L1-MPC), SPEC §14.7, registered as ``l1-mpc``.

The baseline is :class:`quadsmc.controllers.mpc.MPC` unchanged; the L1 element is l1-se3's
(:mod:`quadsmc.controllers.l1_se3`), its kernels called here, not copied: per channel of
``[x, y, z, φ, θ, ψ]`` the state predictor driven by the nominal acceleration under the
applied input, the piecewise-constant adaptation law and the low-pass C(s) = ω_c/(s + ω_c)
(:func:`quadsmc.controllers.l1_se3._l1_law`), run every control step. Its filtered estimate
c = C[σ̂_a] (accelerations) is split as in Wu et al. "L1Quad" (2023), whose matched
uncertainty is what the thrust along the body z axis b3 = R e3 and the moments can cancel:

    u1 ← u1 − m0 (b3 · c_xyz)                           matched: thrust along b3
    u_i ← u_i − c_i / g0_i,  i = φ, θ, ψ                 the moments (as l1-se3)
    d = c_xyz − (b3 · c_xyz) b3                          unmatched: into the MPC's model

The unmatched part, which no input of this instant cancels, enters the prediction model of the
next solve as a constant translational acceleration over the horizon (and the reference
thrust direction makes r̈ − d), so that the MPC tilts against it; L1Quad (and
AdaptiveQuadBench's port of it on the geometric controller) estimates it and leaves it
uncompensated. The compensation acts at the control rate, between the MPC's solves. Anti-windup (SPEC §14.2) as l1-se3: with ``anti_windup = "applied"`` (rotors mode,
RotorPy) the predictor takes the applied input.

With no uncertainty the estimate is the nominal model's own acceleration change within a
control step (l1-se3's module docstring), so l1-mpc flies as the MPC up to that.

Examples
--------
>>> import numpy as np
>>> from quadsmc.model.vehicles import preset
>>> from quadsmc.controllers import Track
>>> p = preset("labbadi")
>>> ctrl = L1MPC(p, 0.01)
>>> st = ctrl.init(1)
>>> hover = np.zeros((1, 12))
>>> ref = Track(np.zeros((1, 4)), np.zeros((1, 4)), np.zeros((1, 4)))
>>> u, st = ctrl.step(0.0, hover, ref, st)
>>> np.round(u / (p.m * p.g), 6).tolist()    # nothing learnt yet: the MPC's hover
[[1.0, 0.0, 0.0, 0.0]]
"""

from __future__ import annotations

import dataclasses

import numpy as np

from quadsmc.controllers.base import ControllerState, Track, channel_gain
from quadsmc.controllers.l1_se3 import _l1_law, _nominal_acceleration, check_l1_gains
from quadsmc.controllers.mpc import MPC, MPCGains
from quadsmc.model.plant import level_input_gains
from quadsmc.model.autogains import _fixed_weights
from quadsmc.controllers.facts import register

__all__ = ["L1MPC", "L1MPCGains"]


@dataclasses.dataclass(frozen=True)
class L1MPCGains(MPCGains):
    """Gains of :class:`L1MPC`: the MPC's (:class:`~quadsmc.controllers.mpc.MPCGains`) and
    l1-se3's L1 filters (:class:`~quadsmc.controllers.l1_se3.L1SE3Gains`, SPEC §14.7).

    Parameters
    ----------
    omega_l1 : cut-off ω_c of C(s) per channel ``[x, y, z, φ, θ, ψ]``, rad/s.
    predictor : a_s / ω_c, the predictor pole relative to the filter (< 0).
    anti_windup : ``off`` (the predictor takes the command) or ``applied``.
    """

    omega_l1: float | tuple = (5.0, 5.0, 20.0, 20.0, 20.0, 20.0)
    predictor: float = -5.0
    anti_windup: str = "off"

    def __post_init__(self):
        super().__post_init__()
        check_l1_gains(self, "l1-mpc")


@register("l1-mpc", "vehicle")
class L1MPC(MPC):
    """The MPC (SPEC is silent; docs/baselines.md) with L1 adaptation (SPEC §14.7).

    Logged signals: the MPC's, plus ``sigma_hat`` (B, 6) σ̂_a and ``sigma_f`` (B, 6) C[σ̂_a]
    over ``[x, y, z, φ, θ, ψ]`` (m/s², rad/s²), as l1-se3.
    """

    name = "l1-mpc"
    summary = "mpc with L1-adaptive augmentation (Wu et al. 2023, L1Quad's matched split)"
    auto_rule = staticmethod(_fixed_weights)
    tunable = ("q_pos", "q_vel", "s_input", "omega_l1")
    Gains = L1MPCGains
    anti_windup_scheme = "applied"
    n_params = 3

    def _setup(self):
        super()._setup()
        gn = self.gains
        self.omega_c = np.ascontiguousarray(channel_gain(gn.omega_l1, 6, "omega_l1"))
        self.a_s = np.ascontiguousarray(gn.predictor * self.omega_c)
        self._g_att = np.ascontiguousarray(level_input_gains(self.params)[1:], dtype=float)
        self._P = np.ascontiguousarray(np.atleast_2d(self.params.packed)[:1], dtype=float)

    def init(self, batch: int) -> ControllerState:
        st = super().init(batch)
        z = np.zeros((batch, 6))
        st.l1 = ControllerState(vhat=z.copy(), a0=z.copy(), x=np.zeros((batch, 12)),
                                v=z.copy(), sigma=z.copy(), c=z.copy(),
                                started=np.zeros(batch, bool), d=np.zeros((batch, 3)))
        return st

    def _params(self, x, ref, state):
        return state.l1.d

    def applied(self, u_cmd, u_applied, state):
        """The predictor's input over the last step: the nominal acceleration under what the
        actuators applied (SPEC §14.2), with ``anti_windup = "applied"``; the MPC's lag model
        too."""
        super().applied(u_cmd, u_applied, state)
        if self.gains.anti_windup == "applied":
            _nominal_acceleration(state.l1.x, np.ascontiguousarray(u_applied, dtype=float),
                                  self._P, state.l1.a0)

    def step(self, t, x, ref: Track, state: ControllerState):
        """L1 law on the measured rates, then the MPC's input with the matched compensation
        and the unmatched estimate in the model (module docstring); ``u`` (B, 4)."""
        x = np.ascontiguousarray(x, dtype=float)
        l1 = state.l1
        v = np.ascontiguousarray(x[:, 6:12])
        _l1_law(v, l1.vhat, l1.a0, l1.v, l1.sigma, self.a_s[None], self.omega_c[None], self.dt,
                bool(l1.started[0]), l1.sigma, l1.c)
        phi, theta, psi = x[:, 3], x[:, 4], x[:, 5]
        b3 = np.stack([np.cos(phi) * np.sin(theta) * np.cos(psi) + np.sin(phi) * np.sin(psi),
                       np.cos(phi) * np.sin(theta) * np.sin(psi) - np.sin(phi) * np.cos(psi),
                       np.cos(phi) * np.cos(theta)], axis=1)
        c = l1.c
        along = np.sum(b3 * c[:, :3], axis=1)
        l1.d[:] = c[:, :3] - along[:, None] * b3
        u = self._plan_step(t, x, ref, state, l1.d)
        u[:, 0] -= self._p["m"] * along
        u[:, 1:] -= c[:, 3:] / self._g_att
        l1.x[:] = x
        l1.v[:] = v
        l1.started[:] = True
        self._commanded(u, state)
        _nominal_acceleration(x, np.ascontiguousarray(u), self._P, l1.a0)
        state.signals["sigma_hat"] = l1.sigma.copy()
        state.signals["sigma_f"] = c.copy()
        return u, state
