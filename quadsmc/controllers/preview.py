"""Reference preview for the MPCs (SPEC §15.4): the run's sampled reference over a horizon.

Before a run :func:`quadsmc.simulation.loop.simulate` hands every controller the whole
sampled reference, ``controller.set_reference(times, track)`` (a no-op unless the law wants
it; :class:`quadsmc.controllers.Cascade` forwards the channels each half sees). A law that
previews keeps it as a :class:`PreviewTrack` and, at a step at time t, reads the reference at
t + τ_j for its horizon's offsets τ_j with :func:`sample_window` (compiled; the Python path of
every law calls the same kernel):

- an offset that lands on a grid time (within 10⁻⁶ grid steps, e.g. the MPCs' node step
  0.05 s on a 0.01 s control grid) takes that sample exactly;
- one between grid times interpolates r, ṙ and r̈ linearly between the two neighbours (the
  error is below step²·max|r⃛|/8 on r, under 10⁻⁵ m for step = 0.01 s and a 1 m/s³ jerk);
- beyond the track's last sample the last sample (r, ṙ, r̈ as they are there) is held, and
  before the first, the first. ``simulate`` samples the scenario's own reference
  ``preview_horizon`` past the run's end, so only a reference given as arrays ends with the
  run.

Without a track (a controller built by hand and stepped without ``set_reference``) a
previewing law extrapolates what its step receives, r, ṙ, r̈ now, at constant acceleration,
as documented on the law.

Examples
--------
>>> import numpy as np
>>> from quadsmc.controllers.base import Track
>>> t = np.arange(5) * 0.1
>>> ref = Track(t[:, None] ** 2 * [1.0, 0.0], 2 * t[:, None] * [1.0, 0.0],
...             np.full((5, 2), [2.0, 0.0]))
>>> pt = preview_track(t, ref, channels=2, step=0.1, name="mpc-pos")
>>> r, dr, ddr = pt.window(0.1, np.array([0.0, 0.1, 0.15, 1.0]), batch=1)
>>> np.round(r[0, :, 0], 6).tolist()     # on the grid, halfway (linear), held at the end
[0.01, 0.04, 0.065, 0.16]
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from quadsmc.scenario.references import Track

__all__ = ["PreviewTrack", "Previewing", "preview_track", "sample_window", "extrapolate",
           "GRID_TOLERANCE"]

#: An offset within this many grid steps of a grid time takes that sample exactly.
GRID_TOLERANCE = 1e-6


class PreviewTrack(NamedTuple):
    """A run's sampled reference, ready for :func:`sample_window`.

    Attributes
    ----------
    t0, step : float
        The first grid time and the grid step, s.
    r, dr, ddr : ndarray, shape (1 or B, M, C)
        The reference and its two derivatives, member-major (one row shared by every member,
        or one per member), C-contiguous.
    """

    t0: float
    step: float
    r: np.ndarray
    dr: np.ndarray
    ddr: np.ndarray

    @staticmethod
    def empty(channels: int) -> "PreviewTrack":
        """No track: zero grid times (what a compiled record carries when the law
        extrapolates)."""
        z = np.zeros((1, 0, channels))
        return PreviewTrack(0.0, 1.0, z, z.copy(), z.copy())

    @property
    def members(self) -> int:
        """Rows of the track: 1 (shared) or the run's batch."""
        return self.r.shape[0]

    def check_batch(self, batch: int, name: str):
        """Raise ``ValueError`` unless the track has 1 or ``batch`` rows."""
        if self.members not in (1, batch):
            raise ValueError(f"controller {name!r}: reference track for {self.members} members "
                             f"(set_reference); expected 1 or the batch, {batch}")

    def window(self, t: float, offsets, batch: int):
        """``(r, dr, ddr)``, each ``(batch, J, C)``: the reference at ``t + offsets[j]``
        (:func:`sample_window`, member b on row b, or row 0 when the track is shared)."""
        offsets = np.ascontiguousarray(offsets, dtype=float)
        J, C = offsets.size, self.r.shape[2]
        out = [np.empty((batch, J, C)) for _ in range(3)]
        for b in range(batch):
            sample_window(self.r, self.dr, self.ddr, b if self.members > 1 else 0, self.t0,
                          self.step, float(t), offsets, out[0][b], out[1][b], out[2][b])
        return tuple(out)


def preview_track(times, track: Track | None, *, channels: int, step: float,
                  name: str) -> PreviewTrack | None:
    """Check a run's reference and make it a :class:`PreviewTrack`; ``None`` without one.

    Parameters
    ----------
    times : array_like, shape (M,), or None
        The control grid, uniform, s.
    track : Track or None
        r, ṙ, r̈ on it, each ``(M, C)`` or per member ``(M, B, C)``.
    channels : int
        C, the channels the law's step sees (4 for a whole vehicle, 2 for a position half).
    step : float
        The law's control step, s: a whole number of grid steps (the times it is stepped at
        are grid times).
    name : str
        The law's name, for messages.

    Raises
    ------
    ValueError
        Naming the argument, its value and what was expected.
    """
    if times is None and track is None:
        return None
    where = f"controller {name!r}: set_reference"
    if times is None or track is None:
        raise ValueError(f"{where}: times and track go together; expected both or neither")
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)):
        raise ValueError(f"{where}: times of shape {t.shape}; expected at least two finite "
                         "grid times, shape (M,)")
    d = np.diff(t)
    grid = float(d.mean())
    if not (grid > 0 and np.all(np.abs(d - grid) <= 1e-6 * grid)):
        raise ValueError(f"{where}: times from {t[0]:g} to {t[-1]:g} s with steps "
                         f"{d.min():g} to {d.max():g} s; expected a uniform increasing grid")
    ratio = step / grid
    if abs(ratio - round(ratio)) > GRID_TOLERANCE or round(ratio) < 1:
        raise ValueError(f"{where}: times with step {grid:g} s; expected the law's control "
                         f"step {step:g} s to be a whole number of grid steps")
    arrays = []
    for field, a in zip(("r", "dr", "ddr"), track):
        a = np.asarray(a, dtype=float)
        if a.ndim not in (2, 3) or a.shape[0] != t.size or a.shape[-1] != channels:
            raise ValueError(f"{where}: track.{field} of shape {a.shape}; expected "
                             f"({t.size}, {channels}) or ({t.size}, B, {channels}) (one row "
                             "per grid time)")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{where}: track.{field} has non-finite values; expected finite")
        a = a[:, None] if a.ndim == 2 else a
        arrays.append(np.ascontiguousarray(a.transpose(1, 0, 2)))
    if len({a.shape for a in arrays}) != 1:
        raise ValueError(f"{where}: track.r, dr, ddr of shapes "
                         f"{', '.join(str(a.shape) for a in arrays)}; expected one shape")
    return PreviewTrack(float(t[0]), grid, *arrays)


@njit(cache=True, nogil=True)
def _grid_point(t0, step, last, s):
    """``(i, w)``: time ``s`` is ``(1 − w)·t_i + w·t_{i+1}`` on the grid ``t0 + i·step``,
    ``w = 0`` within :data:`GRID_TOLERANCE` steps of a grid time, clamped to ``[0, last]``."""
    q = (s - t0) / step
    if q <= 0.0:
        return 0, 0.0
    if q >= last:
        return last, 0.0
    i = np.floor(q + 0.5)
    if abs(q - i) <= GRID_TOLERANCE:
        return int(i), 0.0
    i = np.floor(q)
    return int(i), q - i


@njit(cache=True, nogil=True)
def sample_window(r, dr, ddr, row, t0, step, t, offsets, out_r, out_dr, out_ddr):
    """The reference of track row ``row`` at ``t + offsets[j]`` into ``out_*[j]`` (module
    docstring: grid sample, linear between grid times, first and last held).

    Shapes: ``r, dr, ddr`` (rows, M, C) on the grid ``t0 + i·step``; ``offsets`` (J,);
    ``out_r, out_dr, out_ddr`` (J, C).
    """
    last = r.shape[1] - 1
    C = r.shape[2]
    for j in range(offsets.shape[0]):
        i, w = _grid_point(t0, step, last, t + offsets[j])
        for c in range(C):
            if w == 0.0:
                out_r[j, c] = r[row, i, c]
                out_dr[j, c] = dr[row, i, c]
                out_ddr[j, c] = ddr[row, i, c]
            else:
                out_r[j, c] = (1.0 - w) * r[row, i, c] + w * r[row, i + 1, c]
                out_dr[j, c] = (1.0 - w) * dr[row, i, c] + w * dr[row, i + 1, c]
                out_ddr[j, c] = (1.0 - w) * ddr[row, i, c] + w * ddr[row, i + 1, c]


def extrapolate(ref: Track, offsets, batch: int):
    """r, ṙ, r̈ at ``offsets`` (J,) s ahead, each ``(batch, J, C)``, extrapolated from
    ``ref`` (r, ṙ, r̈ now, each ``(1 or batch, C)``) at constant acceleration:
    r + ṙτ + r̈τ²/2, ṙ + r̈τ, r̈ (the preview without the run's reference).

    Examples
    --------
    >>> import numpy as np
    >>> r, dr, ddr = extrapolate(Track(np.zeros((1, 1)), np.ones((1, 1)), np.ones((1, 1))),
    ...                          [0.0, 1.0, 2.0], 1)
    >>> r[0, :, 0].tolist(), dr[0, :, 0].tolist()
    ([0.0, 1.5, 4.0], [1.0, 2.0, 3.0])
    """
    tau = np.asarray(offsets, dtype=float)[None, :, None]
    r, dr, ddr = (np.broadcast_to(np.asarray(a, float), (batch, np.shape(a)[-1]))[:, None]
                  for a in ref)
    return (np.ascontiguousarray(r + dr * tau + 0.5 * ddr * tau * tau),
            np.ascontiguousarray(dr + ddr * tau),
            np.ascontiguousarray(np.broadcast_to(ddr, (batch, tau.shape[1], ddr.shape[2]))))


class Previewing:
    """What a law that previews the run's reference over ``gains.horizon`` shares (the MPCs):
    its :attr:`preview_horizon` and a :meth:`set_reference` that keeps the track of its
    :attr:`preview_channels` channels as ``self._track``."""

    #: Channels of the reference the law's step sees (4 for a whole vehicle, 2 for ``[x, y]``).
    preview_channels = 4

    @property
    def preview_horizon(self) -> float:
        return float(self.gains.horizon)

    def set_reference(self, times, track):
        """Keep the run's reference for the preview (module docstring); ``(None, None)``
        drops it.

        Raises
        ------
        ValueError
            A grid that is not uniform or whose step does not divide the control step; a
            track not on it (:func:`preview_track`).
        """
        self._track = preview_track(times, track, channels=self.preview_channels,
                                    step=self.dt, name=self.name)
