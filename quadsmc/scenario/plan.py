"""A scenario's run plan: its rates, step counts, time grid and delays, resolved once.

The loop (:func:`quadsmc.simulation.loop.simulate`) and the plants read these numbers from
:meth:`Scenario.plan() <quadsmc.scenario.files.Scenario.plan>` instead of deriving them
from the ``[simulation]``, ``[sensors]`` and ``[controller.cascade]`` tables each time
(SPEC §12: the controller runs every ``control_every`` plant steps, the position half every
``position_every`` control steps, and sees the state of ``delay`` plant steps ago).

Examples
--------
>>> from quadsmc import load_scenario
>>> plan = load_scenario("hover").plan()
>>> plan.dt, plan.control_every, plan.steps, plan.times()[:3].tolist()
(0.001, 1, 10000, [0.0, 0.001, 0.002])
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["RunPlan"]


@dataclasses.dataclass(frozen=True)
class RunPlan:
    """What a scenario's run is made of in time.

    Attributes
    ----------
    dt : float
        Plant step, s.
    control_every : int
        Plant steps per control step.
    control_dt : float
        Control step ``dt · control_every``, s.
    steps : int
        Control steps ``N`` of the run.
    plant_steps : int
        Plant steps ``N · control_every``.
    delay : int
        Measurement delay τ in plant steps (``[sensors] delay``, SPEC §14.6).
    position_every : int
        Control steps per position step of a cascade (``[controller.cascade]``).
    method : str
        Integrator (``rk4``, ``heun``, ``euler``).
    seed : int
        The run's seed (``[simulation] seed``).
    divergence_bound : float
        Position error that counts as diverged, m (SPEC §11).
    """

    dt: float
    control_every: int
    control_dt: float
    steps: int
    plant_steps: int
    delay: int
    position_every: int
    method: str
    seed: int
    divergence_bound: float

    def times(self) -> np.ndarray:
        """The control grid ``t_k = k · control_dt``, ``k = 0 … N`` (N + 1,), s."""
        return np.arange(self.steps + 1) * self.control_dt

    @property
    def progress_every(self) -> int:
        """Control steps per simulated second (at least 1): how often progress is reported."""
        return max(1, int(round(1.0 / self.control_dt)))
