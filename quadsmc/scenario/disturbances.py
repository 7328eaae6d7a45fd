"""Additive disturbances on ``[x, y, z, φ, θ, ψ]`` (SPEC §2, §10), as expressions in ``t``.

A batch member may scale each channel and shift it in time (Monte Carlo amplitude and phase
draws): ``δ_i(t) = a_i · f_i(t + τ_i)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from quadsmc.scenario.expressions import parse_channels
from quadsmc.model.plant import DISTURBANCE_CHANNELS

__all__ = ["Disturbance", "DisturbanceSet"]


@dataclass(frozen=True)
class Disturbance:
    """Per-channel additive accelerations (m/s², rad/s²).

    Parameters
    ----------
    channels : dict of str to str or float
        Expressions in ``t`` for any of ``x, y, z, phi, theta, psi``; others are zero.
    scale : ndarray, shape (B, 6), optional
        Amplitude factor per member and channel (default 1).
    shift : ndarray, shape (B, 6), optional
        Time shift per member and channel, s (default 0).
    reading : str
        How this disturbance reads the paper (recorded with the results).

    Examples
    --------
    >>> d = Disturbance({"z": "5*cos(4*t)"})
    >>> d.evaluate(np.array([0.0]), 2).shape  # no per-member draws: broadcasts over the batch
    (1, 1, 6)
    """

    channels: dict = field(default_factory=dict)
    scale: np.ndarray | None = None
    shift: np.ndarray | None = None
    reading: str = ""
    exprs: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "exprs",
                           parse_channels(dict(self.channels), DISTURBANCE_CHANNELS, "disturbance"))
        for name in ("scale", "shift"):
            v = getattr(self, name)
            if v is not None:
                v = np.asarray(v, dtype=float)
                if v.ndim != 2 or v.shape[1] != 6 or not np.all(np.isfinite(v)):
                    raise ValueError(f"disturbance.{name}: shape {v.shape}; expected finite (B, 6)")
                object.__setattr__(self, name, v)

    def with_draws(self, scale=None, shift=None) -> "Disturbance":
        """The same expressions with per-member amplitude and time-shift draws."""
        return Disturbance(dict(self.channels), scale=scale, shift=shift, reading=self.reading)

    def evaluate(self, times, batch: int):
        """Disturbances at ``times`` (T,): array of shape ``(T, B, 6)`` (or ``(T, 1, 6)``
        when no member has its own draws, to broadcast)."""
        times = np.asarray(times, dtype=float)
        per_member = self.scale is not None or self.shift is not None
        B = batch if per_member else 1
        out = np.zeros((times.size, B, 6))
        for i, ch in enumerate(DISTURBANCE_CHANNELS):
            e = self.exprs.get(ch)
            if e is None:
                continue
            if self.shift is not None:
                val = e(times[:, None] + self.shift[None, :, i])
            else:
                val = np.broadcast_to(e(times)[:, None], (times.size, B))
            if self.scale is not None:
                val = val * self.scale[None, :, i]
            out[:, :, i] = val
        return out


@dataclass(frozen=True)
class DisturbanceSet:
    """One :class:`Disturbance` per batch member (members of different scenarios in one batch).

    Examples
    --------
    >>> ds = DisturbanceSet((Disturbance({"z": "1"}), Disturbance({"x": "2"})))
    >>> ds.evaluate(np.array([0.0]), 2)[0, :, :3].tolist()
    [[0.0, 0.0, 1.0], [2.0, 0.0, 0.0]]
    """

    members: tuple

    @property
    def reading(self) -> str:
        return " | ".join(m.reading for m in self.members)

    def evaluate(self, times, batch: int):
        if batch != len(self.members):
            raise ValueError(f"DisturbanceSet has {len(self.members)} members; expected batch = {batch}")
        return np.concatenate([m.evaluate(times, 1) for m in self.members], axis=1)
