"""A scenario's run plan: its rates, step counts, time grid and delays, resolved once.

The loop (:func:`quadsmc.simulation.loop.simulate`) and the plants read these numbers from
:meth:`Scenario.plan() <quadsmc.scenario.files.Scenario.plan>` instead of deriving them
from the ``[simulation]`` and ``[sensors]`` tables each time (SPEC §12: the controller runs
every ``control_every`` plant steps and sees the state of ``delay`` plant steps ago).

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
    steps : int
        Control steps ``N`` of the run.
    delay : int
        Measurement delay τ in plant steps (``[sensors] delay``, SPEC §14.6).
    method : str
        Integrator (``rk4``, ``heun``, ``euler``).
    seed : int
        The run's seed (``[simulation] seed``).
    divergence_bound : float
        Position error that counts as diverged, m (SPEC §11).
    """

    dt: float
    control_every: int
    steps: int
    delay: int
    method: str
    seed: int
    divergence_bound: float

    @property
    def control_dt(self) -> float:
        """Control step ``dt · control_every``, s."""
        return self.dt * self.control_every

    @property
    def plant_steps(self) -> int:
        """Plant steps of the run, ``N · control_every``."""
        return self.steps * self.control_every

    def times(self) -> np.ndarray:
        """The control grid ``t_k = k · control_dt``, ``k = 0 … N`` (N + 1,), s."""
        return np.arange(self.steps + 1) * self.control_dt

    @property
    def progress_every(self) -> int:
        """Control steps per simulated second (at least 1): how often progress is reported."""
        return max(1, int(round(1.0 / self.control_dt)))
