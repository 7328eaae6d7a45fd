"""The reward and the termination of the environments (SPEC §15.5).

Per control step of length ``dt_c``, after the plant has moved, with the true state (not the
measured one) and the reference at the new step::

    r = −(w_pos ‖p − p_d‖ + w_vel ‖v − v_d‖ + w_rate ‖ω‖ + w_smooth ‖a − a_prev‖
          + w_effort · E − alive) · dt_c  −  crash · [terminated]

SPEC §15.5 fixes the defaults: ``w_pos`` 1, ``w_vel`` 0.1, ``w_rate`` 0.05 (ω the body
rates), ``w_smooth`` 0.01 (``a`` the normalized action), ``crash`` 10 once on termination,
and no other term (``alive`` 0, ``effort`` 0). ``E = ¼ Σ_i ((u_i − ū_i) / S_i)²`` is the
applied input's distance from hover ``ū = (m₀g, 0, 0, 0)`` in the input scales ``S`` of
:func:`quadsmc.envs.spaces.input_scale`, and ``alive`` a bonus per second flown: two
optional terms beside SPEC's, off by default.

An episode **terminates** when the member diverges (SPEC §11: a non-finite state or
input, ``|φ|`` or ``|θ|`` beyond π/2, or a position error beyond the bound — the task's
``divergence_bound``, or the environment's ``position_bound`` when that is smaller); it is
**truncated** at the task's duration (``N`` control steps).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit

__all__ = ["RewardWeights", "reward_rows"]


@dataclasses.dataclass(frozen=True)
class RewardWeights:
    """The weights of the reward (module docstring); all finite and >= 0."""

    pos: float = 1.0
    vel: float = 0.1
    rate: float = 0.05
    smooth: float = 0.01
    crash: float = 10.0
    alive: float = 0.0
    effort: float = 0.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool)
                    and math.isfinite(v) and v >= 0):
                raise ValueError(f"reward.{f.name} = {v!r}: expected a finite number >= 0")

    @classmethod
    def of(cls, value) -> "RewardWeights":
        """Weights from ``None`` (the defaults), a mapping of some of them, or weights.

        Raises
        ------
        ValueError
            An unknown weight name, or a bad value, named.
        """
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if not isinstance(value, dict):
            raise ValueError(f"reward = {value!r}: expected a dict of weights "
                             f"({', '.join(f.name for f in dataclasses.fields(cls))})")
        names = {f.name for f in dataclasses.fields(cls)}
        bad = sorted(set(value) - names)
        if bad:
            raise ValueError(f"reward.{bad[0]}: unknown weight; expected some of "
                             f"{', '.join(sorted(names))}")
        return cls(**value)

    def array(self) -> np.ndarray:
        return np.array([self.alive, self.pos, self.vel, self.effort, self.smooth, self.crash,
                         self.rate])


@njit(cache=True, nogil=True)
def reward_rows(active, x, k, ref_r, ref_dr, u_app, action, prev, code, scale, u_hover, w,
                dt, out):
    """The reward of every active member into ``out`` (module docstring); ``w`` is
    :meth:`RewardWeights.array`, ``code`` the divergence code (0: none), ``dt`` the control
    step. The body rates are ``ω = W(φ, θ) η̇`` of the Euler rates (SPEC §2)."""
    for b in range(x.shape[0]):
        if not active[b]:
            continue
        kb = k[b]
        ep, ev = 0.0, 0.0
        for i in range(3):
            ep += (x[b, i] - ref_r[kb, i]) ** 2
            ev += (x[b, 6 + i] - ref_dr[kb, i]) ** 2
        phi, theta = x[b, 3], x[b, 4]
        dphi, dtheta, dpsi = x[b, 9], x[b, 10], x[b, 11]
        wp = dphi - dpsi * np.sin(theta)
        wq = dtheta * np.cos(phi) + dpsi * np.cos(theta) * np.sin(phi)
        wr = -dtheta * np.sin(phi) + dpsi * np.cos(theta) * np.cos(phi)
        effort = 0.0
        for i in range(4):
            effort += ((u_app[b, i] - u_hover[i]) / scale[i]) ** 2
        smooth = 0.0
        for i in range(action.shape[1]):
            smooth += (action[b, i] - prev[b, i]) ** 2
        cost = (w[1] * np.sqrt(ep) + w[2] * np.sqrt(ev)
                + w[6] * np.sqrt(wp * wp + wq * wq + wr * wr) + w[4] * np.sqrt(smooth)
                + w[3] * effort / 4.0 - w[0])
        r = -cost * dt
        if code[b] > 0:
            r -= w[5]
        out[b] = r if np.isfinite(r) else -w[5]
