"""Tracking errors of the outputs, written once: e = y − y_d, ė = ẏ − ẏ_d, the yaw wrapped.

Every law builds its errors here, the compiled kernels through the row functions and the
NumPy laws through :func:`tracking_errors`:

- the position error ρ = M − M_d, ρ̇ = N − Ṁ_d of SPEC §8 (and §9's position baselines,
  the SE(3) law's e_x, e_v): state coordinates 0, 1 (2 with z);
- the error e = y − y_d, ė of SPEC §7 on ``[z, φ, θ, ψ]``: state coordinates 2 … 5.

Coordinate k of the state of SPEC §1 has its rate at k + 6; the yaw error (k = 5) is wrapped
to (−π, π] (SPEC §7), so a yaw reference that crosses ±π does not command a full turn.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["PSI", "wrap_angle", "tracking_errors"]

#: State coordinate of the yaw ψ (SPEC §1), the one whose error wraps.
PSI = 5


@njit(cache=True, nogil=True)
def wrap_row(a):
    """``a`` wrapped to (−π, π]: π − mod(π − a, 2π) (SPEC §7's yaw error), one number."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


@njit(cache=True, nogil=True)
def tracking_error_row(x, k, r, dr):
    """``(e, ė)`` of state coordinate ``k`` of the row ``x`` (12,) against ``r``, ``dr``.

    e = x[k] − r (wrapped when k is ψ, SPEC §7), ė = x[k + 6] − dr (SPEC §7, §8).
    """
    e = x[k] - r
    if k == PSI:
        e = wrap_row(e)
    return e, x[k + 6] - dr


@njit(cache=True, nogil=True)
def _errors_batch(x, k0, r, dr, e, de):
    for b in range(x.shape[0]):
        rb = b if r.shape[0] > 1 else 0
        drb = b if dr.shape[0] > 1 else 0
        for i in range(e.shape[1]):
            e[b, i], de[b, i] = tracking_error_row(x[b], k0 + i, r[rb, i], dr[drb, i])


@njit(cache=True, nogil=True)
def _wrap_batch(a, out):
    for i in range(a.shape[0]):
        out[i] = wrap_row(a[i])


def wrap_angle(a):
    """Wrap an angle to (−π, π] (yaw error, SPEC §7); any shape.

    Examples
    --------
    >>> import numpy as np
    >>> wrap_angle(np.array([np.pi, -np.pi, 3 * np.pi / 2])).round(6).tolist()
    [3.141593, 3.141593, -1.570796]
    """
    arr = np.asarray(a, dtype=float)
    out = np.empty(arr.size)
    _wrap_batch(np.ascontiguousarray(arr).reshape(-1), out)
    return out.reshape(arr.shape) if arr.ndim else out[0]


def tracking_errors(x, k0, r, dr):
    """Errors of the state coordinates ``k0 … k0 + n − 1`` against a reference (SPEC §7, §8).

    Parameters
    ----------
    x : ndarray, shape (B, 12)
        State (SPEC §1).
    k0 : int
        First state coordinate: 0 for ρ of ``[x, y]`` (SPEC §8), 2 for ``[z, φ, θ, ψ]`` (§7).
    r, dr : ndarray, shape (B or 1, n)
        Reference and its rate.

    Returns
    -------
    e, de : ndarray, shape (B, n)
        ``x[:, k] − r`` (ψ wrapped to (−π, π]) and ``x[:, k + 6] − dr``.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.zeros((1, 12)); x[0, 5] = 3.0
    >>> e, de = tracking_errors(x, 4, np.array([[0.0, -3.0]]), np.zeros((1, 2)))
    >>> e.round(4).tolist()          # 3 − (−3) = 6 rad wraps to 6 − 2π
    [[0.0, -0.2832]]
    """
    f = np.ascontiguousarray
    r, dr = f(r, dtype=float), f(dr, dtype=float)
    n = r.shape[-1]
    if not (0 <= k0 and k0 + n <= 6):
        raise ValueError(f"k0 = {k0}, {n} channels: expected state coordinates within 0 … 5")
    e = np.empty((x.shape[0], n))
    de = np.empty((x.shape[0], n))
    _errors_batch(f(x, dtype=float), int(k0), r.reshape(-1, n), dr.reshape(-1, n), e, de)
    return e, de
