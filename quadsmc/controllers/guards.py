"""The laws' safety floors, written once: ĝ ≥ q (SPEC §7 Remark 1) and u1 ≥ u1_min (SPEC §4).

- :func:`input_gain_floor`: q = q_factor · ĝ0 with ĝ0 the level input gains of SPEC §3
  (1/m0 for z), Remark 1's default q = 0.1 · ĝ0; every law that divides by an input gain
  (NN-FISMC, FSMC, RISE, PID, ADRC, INDI) floors it there.
- :func:`thrust_floor`: u1_min = u1_min_factor · m0 · g of SPEC §4 step 2, the thrust the
  position loop divides by (the cascade) and the floor of F_d's vertical part (SE(3)).
- :func:`floor_row` / :func:`floor`: v floored at lo, NaN kept (as ``np.maximum``), for both.

The tilt limit that goes with the u1 floor is :func:`quadsmc.controllers.cascade.limit_tilt`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from quadsmc.model.plant import level_input_gains

__all__ = ["floor", "floored_input_gains", "input_gain_floor", "thrust_floor"]


@njit(cache=True, nogil=True)
def floor_row(v, lo):
    """``v`` floored at ``lo``, one number; a NaN ``v`` stays NaN (as ``np.maximum``)."""
    return lo if v < lo else v


@njit(cache=True, nogil=True)
def _floor_batch(v, lo, out):
    for i in range(v.shape[0]):
        out[i] = floor_row(v[i], lo[i if lo.shape[0] > 1 else 0])


@njit(cache=True, nogil=True)
def _floor_column0(g, q):
    for b in range(g.shape[0]):
        g[b, 0] = floor_row(g[b, 0], q)


def floor(v, lo):
    """``v`` floored at ``lo`` (broadcast to ``v``'s shape), NaN kept: ĝ ≥ q, u1 ≥ u1_min.

    Examples
    --------
    >>> import numpy as np
    >>> floor(np.array([0.5, -1.0, np.nan]), 0.0).tolist()
    [0.5, 0.0, nan]
    """
    v = np.ascontiguousarray(v, dtype=float)
    out = np.empty(v.shape)
    lo = np.asarray(lo, dtype=float)
    lo = lo.reshape(1) if lo.ndim == 0 else np.ascontiguousarray(np.broadcast_to(lo, v.shape))
    _floor_batch(v.reshape(-1), lo.reshape(-1), out.reshape(-1))
    return out


def input_gain_floor(q_factor, params):
    """Remark 1's floor q = q_factor · ĝ0 per channel ``[z, φ, θ, ψ]`` (SPEC §7, §3).

    ĝ0 are the nominal input gains at level attitude, ``[1/m0, l/I_x, l/I_y, 1/I_z]``
    (:func:`quadsmc.model.plant.level_input_gains`); ``q_factor`` is a number, one per
    channel or one row per member, and the result has its shape broadcast with ``(4,)``.

    Examples
    --------
    >>> from quadsmc.model.vehicles import preset
    >>> p = preset("labbadi")
    >>> bool(abs(input_gain_floor(0.1, p)[0] - 0.1 / p.m) < 1e-15)
    True
    """
    return np.asarray(q_factor, dtype=float) * level_input_gains(params)


def floored_input_gains(g0, sl, q):
    """The nominal input gains ``g0[:, sl]`` of the channels ``sl`` of ``[z, φ, θ, ψ]``, with
    g_z floored at ``q`` (Remark 1; the constant l/I_x, l/I_y, 1/I_z need none).

    Examples
    --------
    >>> import numpy as np
    >>> floored_input_gains(np.array([[0.01, 2.0, 2.0, 5.0]]), slice(0, 1), 0.1).tolist()
    [[0.1]]
    """
    g = g0[:, sl]
    if sl.start == 0:
        g = np.array(g)
        if np.ndim(q) == 0:
            _floor_column0(g, float(q))
        else:
            g[:, 0] = floor(g[:, 0], q)
    return g


def thrust_floor(u1_min_factor, params):
    """u1_min = u1_min_factor · m0 · g (SPEC §4 step 2), N.

    Examples
    --------
    >>> from quadsmc.model.vehicles import preset
    >>> p = preset("labbadi")
    >>> bool(thrust_floor(0.1, p) == 0.1 * p.m * p.g)
    True
    """
    return u1_min_factor * params.m * params.g
