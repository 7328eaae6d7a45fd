"""Per-member gains: one gain value per batch member, so a population is one batched run.

The baselines of SPEC §9 (``fsmc``, ``rise``, ``nn-pd-smc``, ``abftsmc``, ``se3``) accept
every numeric gain either as usual (a number, or one number per channel) or with a leading
batch axis, shape ``(B, n_ch)`` (or ``(B, 1)``, shared over channels): member b then runs
with row b. :mod:`quadsmc.studies.tuning` uses this to evaluate a whole optimizer population in one
call of the batched simulator. Controllers that set ``member_gains = True`` support it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["member_gain", "check_members"]


def member_gain(value, n: int, name: str) -> np.ndarray:
    """A gain as an array of shape ``(G, n)``, G = 1 (shared) or the number of members.

    Parameters
    ----------
    value : float, sequence of n, or array of shape (G, n) or (G, 1)
    n : int
        Number of channels.
    name : str
        Gain name for the error message.

    Raises
    ------
    ValueError
        Wrong shape or non-finite entries.

    Examples
    --------
    >>> member_gain(2.0, 3, "k").tolist()
    [[2.0, 2.0, 2.0]]
    >>> member_gain([[1.0], [2.0]], 2, "k").tolist()
    [[1.0, 1.0], [2.0, 2.0]]
    """
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full((1, n), float(arr))
    elif arr.ndim == 1 and arr.shape == (n,):
        arr = arr[None, :]
    elif arr.ndim == 2 and arr.shape[1] in (1, n):
        arr = np.broadcast_to(arr, (arr.shape[0], n)).copy()
    else:
        raise ValueError(f"gain {name} = {np.asarray(value).tolist()!r}: expected a number, "
                         f"a list of {n} numbers, or one row per batch member, shape (B, {n})")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"gain {name} = {arr.tolist()!r}: expected finite numbers")
    return arr


def check_members(batch: int, gains: dict, controller: str):
    """Raise ValueError unless every ``(G, n)`` gain has G = 1 or G = ``batch``."""
    for name, arr in gains.items():
        if arr.shape[0] not in (1, batch):
            raise ValueError(f"controller {controller!r}: gain {name} has {arr.shape[0]} rows; "
                             f"expected 1 or one per batch member ({batch})")
