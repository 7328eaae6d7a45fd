"""Reference trajectories ``[x, y, z, ψ]`` with derivatives, and the prefilter of SPEC §4.

Each channel is an expression in ``t`` (:mod:`quadsmc.scenario.expressions`); its first and second
derivatives come from the same parse, symbolically. A reference is sampled once on the
control grid before a run, so the control loop only indexes arrays.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from quadsmc.scenario.expressions import parse_channels

__all__ = ["REF_CHANNELS", "PREFILTER_TOLERANCE", "PrefilterWarning", "Track", "Reference",
           "prefilter"]

REF_CHANNELS = ("x", "y", "z", "psi")

#: A prefilter that moves a smooth reference by more than this fraction of its span warns.
PREFILTER_TOLERANCE = 0.01


class PrefilterWarning(UserWarning):
    """The prefilter moved a smooth (time-varying, jump-free) reference noticeably.

    The prefilter of SPEC §4 is meant to shape steps; applied to a trajectory it flies a
    lagged, smaller version of what was written. Metrics are taken against the written
    reference by default (docs/metrics.md), so such a run reports the difference.
    """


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
        Channels the prefilter shapes, named explicitly (the paper's shaped variant: x, y);
        a prefilter with no channel named is an error.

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
    prefilter_channels: tuple = ()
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
        if self.prefilter_omega is not None and not self.prefilter_channels:
            raise ValueError(f"reference.prefilter_omega = {self.prefilter_omega!r}: expected "
                             "reference.prefilter_channels naming the channels it shapes, "
                             'e.g. ["x", "y"]')
        if self.prefilter_channels and self.prefilter_omega is None:
            raise ValueError(f"reference.prefilter_channels = {list(self.prefilter_channels)}: "
                             "expected reference.prefilter_omega too (the bandwidth, rad/s)")

    def _smooth(self, channel: str) -> bool:
        """Time-varying and free of jumps (no ``step``/``sign``): not what a prefilter is for."""
        e = self.exprs[channel]
        return not e.is_constant and not any(w in e.text for w in ("step(", "sign("))

    def written(self, t) -> Track:
        """The reference as written, unfiltered, on the grid ``t`` (N,): arrays ``(N, 4)``.

        Examples
        --------
        >>> ref = Reference(x="2", prefilter_omega=2.0, prefilter_channels=("x",))
        >>> float(ref.written(np.array([0.0])).r[0, 0])
        2.0
        """
        t = np.asarray(t, dtype=float)
        cols = [(e(t), e.derivative()(t), e.derivative(2)(t))
                for e in (self.exprs[c] for c in REF_CHANNELS)]
        return Track(*(np.stack([c[i] for c in cols], axis=1) for i in range(3)))

    def sample(self, t, start=None) -> Track:
        """The track the controller is given on the grid ``t`` (N,): arrays of shape ``(N, 4)``.

        The written reference (:meth:`written`) with the prefilter applied to the named
        channels. ``start`` gives the prefilter's initial output per channel ``[x, y, z, ψ]``
        (the vehicle's initial position and yaw); without it the prefilter starts at the
        reference. Warns (:class:`PrefilterWarning`) when the prefilter moves a smooth
        reference by more than :data:`PREFILTER_TOLERANCE` of its span.
        """
        t = np.asarray(t, dtype=float)
        r, dr, ddr = (a.copy() for a in self.written(t))
        if self.prefilter_omega is not None and self.prefilter_channels:
            idx = [REF_CHANNELS.index(c) for c in self.prefilter_channels]
            y0 = None if start is None else np.asarray(start, float)[idx]
            raw = r[:, idx].copy()
            r[:, idx], dr[:, idx], ddr[:, idx] = prefilter(t, raw, self.prefilter_omega, y0)
            for k, (j, c) in enumerate(zip(idx, self.prefilter_channels)):
                if not self._smooth(c):
                    continue
                span = float(np.ptp(raw[:, k]))
                moved = float(np.max(np.abs(r[:, j] - raw[:, k])))
                if moved > PREFILTER_TOLERANCE * span:
                    warnings.warn(
                        f"reference.{c} = {self.exprs[c].text!r}: the prefilter "
                        f"(prefilter_omega = {self.prefilter_omega:g} rad/s) moves it by up to "
                        f"{moved:.3g} ({100 * moved / span:.0f} % of its span {span:.3g}); "
                        "the vehicle is asked to fly a lagged, smaller path. Metrics are taken "
                        "against the written reference; remove the channel from "
                        "reference.prefilter_channels to fly it as written",
                        PrefilterWarning, stacklevel=2)
        return Track(r, dr, ddr)
