"""Checks of the arguments a user passes to quadsmc's functions, before any work.

A user's mistake in a call (``simulate(sc, batch=2.5)``, ``x0`` of the wrong shape, a string
where a callable belongs) raises :class:`ArgumentError`, a ``ValueError`` whose one-line
message names the argument, the value and what was expected — the same form as the
command line's ``error:`` lines — instead of a ``TypeError`` or a NumPy error from deep
inside the loop (docs/reliability.md).

Examples
--------
>>> integer("batch", 3, minimum=1)
3
>>> integer("batch", 2.5, minimum=1)
Traceback (most recent call last):
...
quadsmc.arguments.ArgumentError: batch = 2.5: expected an integer >= 1
"""

from __future__ import annotations

import numbers

import numpy as np

__all__ = ["ArgumentError", "integer", "optional_callable", "instance", "finite_array",
           "shown"]


class ArgumentError(ValueError):
    """A function called with an argument it cannot use; the message names it."""


def shown(value, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters (a huge array must not flood a message)."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def integer(name: str, value, minimum: int | None = None, maximum: int | None = None,
            hint: str = "") -> int:
    """``value`` as an ``int`` if it is an integer (not a bool) within the bounds."""
    ok = isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))
    ok = ok and (minimum is None or value >= minimum) and (maximum is None or value <= maximum)
    if not ok:
        if minimum is not None and maximum is not None:
            bound = f" from {minimum:,} to {maximum:,}"
        elif minimum is not None:
            bound = f" >= {minimum}"
        else:
            bound = ""
        raise ArgumentError(f"{name} = {shown(value)}: expected an integer{bound}{hint}")
    return int(value)


def optional_callable(name: str, value, signature: str):
    """``value`` if it is None or callable."""
    if value is not None and not callable(value):
        raise ArgumentError(f"{name} = {shown(value)}: expected a callable {signature} or None")
    return value


def instance(name: str, value, kinds, what: str):
    """``value`` if it is None or an instance of ``kinds``."""
    if value is not None and not isinstance(value, kinds):
        raise ArgumentError(f"{name} = {shown(value)}: expected {what} or None")
    return value


def finite_array(name: str, value, shapes, what: str) -> np.ndarray:
    """``value`` as a float array whose shape is one of ``shapes`` (``None`` in a shape
    matches any length), every entry finite."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ArgumentError(f"{name} = {shown(value)}: expected {what}") from None
    fits = any(arr.ndim == len(s) and all(n is None or n == m for n, m in zip(s, arr.shape))
               for s in shapes)
    if not fits:
        raise ArgumentError(f"{name}: shape {arr.shape}; expected {what}")
    if not np.all(np.isfinite(arr)):
        raise ArgumentError(f"{name}: non-finite entries; expected {what}, all finite")
    return arr
