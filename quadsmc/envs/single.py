"""One vehicle on one task: :class:`QuadEnv`, a :class:`gymnasium.Env`.

Each episode is one run of the task's campaign (:mod:`quadsmc.envs.task`): ``reset(seed=s)``
seeds the environment's generator, from which the run index is drawn; ``options={"run": i}``
flies run ``i`` itself (the benchmark's run ``i`` with ``campaign_seed = 0``). Spaces:
:mod:`quadsmc.envs.spaces`; reward and termination: :mod:`quadsmc.envs.reward`.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from quadsmc.envs.kernels import OBS_BOUND

from quadsmc.envs.batch import Batch
from quadsmc.envs.task import load_env_scenario

__all__ = ["QuadEnv", "check_action", "RUN_LIMIT"]

#: Run indices drawn by a reset are below this.
RUN_LIMIT = 2**31 - 1


def check_action(action, shape, what="action") -> np.ndarray:
    """``action`` as a float array of ``shape`` in [−1, 1].

    Raises
    ------
    ValueError
        Naming the action, its shape or the first entry outside the space.
    """
    try:
        a = np.asarray(action, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} = {action!r}: expected numbers in [-1, 1], shape {shape}") from None
    if a.shape != shape:
        raise ValueError(f"{what}: shape {a.shape}; expected {shape} (the action space)")
    if not np.abs(a).max(initial=0.0) <= 1.0 + 1e-6:  # also NaN
        idx = tuple(int(i) for i in np.argwhere(~(np.abs(a) <= 1.0 + 1e-6))[0])
        raise ValueError(f"{what}{list(idx)} = {float(a[idx])!r}: outside the action space "
                         "Box(-1, 1); expected a finite number in [-1, 1]")
    return np.clip(a, -1.0, 1.0, out=np.empty(a.shape))


def _run_option(options):
    run = (options or {}).get("run")
    if run is not None and not (isinstance(run, (int, np.integer)) and 0 <= run < RUN_LIMIT):
        raise ValueError(f"options['run'] = {run!r}: expected an integer in [0, {RUN_LIMIT})")
    return run


class QuadEnv(gym.Env):
    """A quadrotor flying a benchmark task or a scenario file (module docstring).

    Parameters
    ----------
    task : str, optional
        A benchmark task (``quadsmc/scenarios/benchmark/<task>.toml``).
    path : str or Path, optional
        Any scenario file instead.
    plant : str
        ``quadsmc``, or ``hummingbird``/``crazyflie``: our plant with that RotorPy vehicle's
        parameters (:func:`quadsmc.envs.task.load_env_scenario`).
    quick : bool
        The task shortened as ``quadsmc benchmark --quick`` shortens it (5 s).
    mode, controller, residual_scale, rate_gain, rate_max, estimates, reward,
    position_bound, campaign_seed
        As :class:`quadsmc.envs.batch.Batch`.
    scenario : Scenario, optional
        A loaded scenario instead of ``task``/``path``.
    """

    metadata = {"render_modes": []}

    def __init__(self, task=None, path=None, *, plant="quadsmc", quick=False, scenario=None,
                 **options):
        sc = scenario if scenario is not None else load_env_scenario(task, path, plant, quick)
        self.batch = Batch(sc, 1, **options)
        self.scenario = sc
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.observation_space = gym.spaces.Box(-OBS_BOUND, OBS_BOUND, (self.batch.obs_dim,),
                                                np.float32)
        self._done = True
        self._active = np.ones(1, bool)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        run = _run_option(options)
        if run is None:
            run = int(self.np_random.integers(0, RUN_LIMIT))
        self.batch.reset_members([0], [run])
        self._done = False
        return self.batch.obs[0].astype(np.float32), self._info()

    def step(self, action):
        if self._done:
            raise RuntimeError("step() after the episode ended: call reset() first")
        a = check_action(action, (4,))
        term, trunc = self.batch.step(a[None], self._active)
        self._done = bool(term[0] or trunc[0])
        return (self.batch.obs[0].astype(np.float32), float(self.batch.reward[0]),
                bool(term[0]), bool(trunc[0]), self._info())

    def _info(self):
        b = self.batch
        return {"run": int(b.runs[0]), "t": float(b.t[b.k[0]]), "divergence": int(b.code[0])}

    @property
    def state(self) -> np.ndarray:
        """The true state (SPEC §1 layout), a copy."""
        return self.batch.x[0].copy()
