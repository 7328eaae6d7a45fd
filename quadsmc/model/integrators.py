"""Explicit Runge–Kutta methods written as Butcher tableaux (SPEC §12).

A method is data (:class:`Tableau`); :func:`rk_step` is a pure function that advances a batch
of states by one fixed step. Stage inputs that are known in advance (disturbances sampled at
the stage times) are passed per stage, so the right-hand side never evaluates expressions.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["Tableau", "RK4", "EULER", "HEUN", "METHODS", "rk_step"]


@dataclass(frozen=True)
class Tableau:
    """Butcher tableau of an explicit Runge–Kutta method.

    Parameters
    ----------
    A : tuple of tuples
        Strictly lower-triangular stage coefficients, ``(s, s)``.
    b : tuple
        Weights, ``(s,)``; they sum to 1.
    c : tuple
        Nodes, ``(s,)``; row sums of ``A``.
    order : int
        Order of accuracy.
    name : str
        Method name.
    """

    A: tuple
    b: tuple
    c: tuple
    order: int
    name: str

    @property
    def n_stages(self) -> int:
        return len(self.b)

    def arrays(self):
        """``(A, b, c)`` as float arrays, for compiled kernels (built once)."""
        return self._arrays

    @cached_property
    def _arrays(self):
        return (np.array(self.A, dtype=float), np.array(self.b, dtype=float),
                np.array(self.c, dtype=float))


RK4 = Tableau(
    A=((0, 0, 0, 0), (0.5, 0, 0, 0), (0, 0.5, 0, 0), (0, 0, 1, 0)),
    b=(1 / 6, 1 / 3, 1 / 3, 1 / 6),
    c=(0, 0.5, 0.5, 1),
    order=4,
    name="rk4",
)
"""Classical fourth-order Runge–Kutta, the plant integrator of SPEC §12."""

HEUN = Tableau(A=((0, 0), (1, 0)), b=(0.5, 0.5), c=(0, 1), order=2, name="heun")
EULER = Tableau(A=((0,),), b=(1,), c=(0,), order=1, name="euler")

METHODS = {m.name: m for m in (RK4, HEUN, EULER)}


def rk_step(fun, t, y, h, tableau=RK4, stage_args=None):
    """Advance ``y`` by one step of an explicit Runge–Kutta method.

    Parameters
    ----------
    fun : callable
        ``fun(t, y, *args) -> dy/dt`` with ``y`` of shape ``(B, n)``.
    t : float
        Time at the start of the step, s.
    y : ndarray, shape (B, n)
        State at ``t``.
    h : float
        Step, s.
    tableau : Tableau
        The method.
    stage_args : sequence of tuples, optional
        ``stage_args[i]`` is passed as extra arguments to ``fun`` at stage ``i`` (time
        ``t + c[i] h``); by default no extra arguments.

    Returns
    -------
    ndarray, shape (B, n)
        State at ``t + h``.

    Examples
    --------
    >>> import numpy as np
    >>> y1 = rk_step(lambda t, y: -y, 0.0, np.ones((1, 1)), 0.1)
    >>> float(abs(y1[0, 0] - np.exp(-0.1))) < 1e-7
    True
    """
    k = []
    for i in range(tableau.n_stages):
        yi = y
        for j, a in enumerate(tableau.A[i][:i]):
            if a:
                yi = yi + (h * a) * k[j]
        args = stage_args[i] if stage_args is not None else ()
        k.append(fun(t + tableau.c[i] * h, yi, *args))
    out = y
    for bi, ki in zip(tableau.b, k):
        if bi:
            out = out + (h * bi) * ki
    return out
