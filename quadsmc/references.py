"""Reference trajectories ``[x, y, z, ψ]`` with derivatives, and the prefilter of SPEC §4.

Each channel is an expression in ``t`` (:mod:`quadsmc.expressions`); its first and second
derivatives come from the same parse, symbolically. A reference is sampled once on the
control grid before a run, so the control loop only indexes arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .expressions import Expression, parse_channels

__all__ = ["REF_CHANNELS", "Track", "Reference", "prefilter"]

REF_CHANNELS = ("x", "y", "z", "psi")


class Track(NamedTuple):
    """Desired values and their first two time derivatives, each ``(B, n)`` (or broadcastable).

    For a vehicle controller ``n = 4`` in the order ``[x, y, z, ψ]``; for
    :meth:`AttitudeController.thrust` ``n = 1`` (``[z]``); for
    :meth:`AttitudeController.moments` ``n = 3`` (``[φ, θ, ψ]``).
    """

    r: np.ndarray
    dr: np.ndarray
    ddr: np.ndarray

    def select(self, idx) -> "Track":
        """The channels ``idx`` of every field."""
        return Track(self.r[..., idx], self.dr[..., idx], self.ddr[..., idx])


def prefilter(t, r, omega, y0=None):
    """Critically damped second-order prefilter ``ÿ = ω²(r − y) − 2ω ẏ`` (SPEC §4).

    Discretized exactly for a reference held constant between samples (zero-order hold), so
    the result does not depend on the sampling step beyond that hold.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Uniform sample times, s.
    r : ndarray, shape (N, n)
        Raw reference samples.
    omega : float
        Bandwidth ω_ref, rad/s.
    y0 : ndarray, shape (n,), optional
        Initial filter output (default ``r[0]``); the rate starts at zero.

    Returns
    -------
    y, dy, ddy : ndarray, shape (N, n)
        Filtered reference and its first two derivatives.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(0, 10, 1e-3); r = np.ones((t.size, 1))
    >>> y, dy, ddy = prefilter(t, r, 2.0, y0=np.zeros(1))
    >>> # step response of (s + ω)⁻² ω²: 1 − (1 + ωt) e^(−ωt)
    >>> bool(np.allclose(y[:, 0], 1 - (1 + 2 * t) * np.exp(-2 * t), atol=1e-3))
    True
    """
    if not omega > 0:
        raise ValueError(f"reference.prefilter_omega = {omega!r}: expected a bandwidth > 0 rad/s")
    h = t[1] - t[0] if t.size > 1 else 1.0
    A = np.array([[0.0, 1.0], [-omega**2, -2 * omega]])
    B = np.array([0.0, omega**2])
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2] = A, B
    from scipy.linalg import expm  # here: scipy.linalg is slow to import

    E = expm(M * h)
    Ad, Bd = E[:2, :2], E[:2, 2]
    n = r.shape[1]
    state = np.zeros((2, n))
    state[0] = r[0] if y0 is None else y0
    y = np.empty_like(r)
    dy = np.empty_like(r)
    for k in range(r.shape[0]):
        y[k], dy[k] = state
        state = Ad @ state + np.outer(Bd, r[k])
    ddy = omega**2 * (r - y) - 2 * omega * dy
    return y, dy, ddy


@dataclass(frozen=True)
class Reference:
    """Desired ``[x, y, z, ψ]`` as expressions in ``t``.

    Parameters
    ----------
    x, y, z, psi : str or float
        Expressions in ``t`` (m, m, m, rad); default 0.
    prefilter_omega : float, optional
        Bandwidth of the SPEC §4 prefilter applied to ``prefilter_channels``; ``None`` = off.
    prefilter_channels : tuple of str
        Channels the prefilter shapes (SPEC §4: the position references, x and y).

    Examples
    --------
    >>> ref = Reference(z="sin(0.8*t)")
    >>> tr = ref.sample(np.array([0.0]))
    >>> float(tr.dr[0, 2])
    0.8
    """

    x: str | float = 0.0
    y: str | float = 0.0
    z: str | float = 0.0
    psi: str | float = 0.0
    prefilter_omega: float | None = None
    prefilter_channels: tuple = ("x", "y")
    exprs: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        exprs = parse_channels({c: getattr(self, c) for c in REF_CHANNELS}, REF_CHANNELS,
                               "reference")
        object.__setattr__(self, "exprs", exprs)
        for c in self.prefilter_channels:
            if c not in REF_CHANNELS:
                raise ValueError(f"reference.prefilter_channels: {c!r}: expected some of "
                                 f"{', '.join(REF_CHANNELS)}")
        if self.prefilter_omega is not None and not self.prefilter_omega > 0:
            raise ValueError(f"reference.prefilter_omega = {self.prefilter_omega!r}: "
                             "expected a bandwidth > 0 rad/s (or leave it out)")

    def sample(self, t, start=None) -> Track:
        """Sample on the grid ``t`` (N,): a :class:`Track` of arrays of shape ``(N, 4)``.

        ``start`` gives the prefilter's initial output per channel ``[x, y, z, ψ]`` (the
        vehicle's initial position and yaw); without it the prefilter starts at the reference.
        """
        t = np.asarray(t, dtype=float)
        cols = [(e(t), e.derivative()(t), e.derivative(2)(t))
                for e in (self.exprs[c] for c in REF_CHANNELS)]
        r, dr, ddr = (np.stack([c[i] for c in cols], axis=1) for i in range(3))
        if self.prefilter_omega is not None and self.prefilter_channels:
            idx = [REF_CHANNELS.index(c) for c in self.prefilter_channels]
            y0 = None if start is None else np.asarray(start, float)[idx]
            r[:, idx], dr[:, idx], ddr[:, idx] = prefilter(t, r[:, idx], self.prefilter_omega, y0)
        return Track(r, dr, ddr)
