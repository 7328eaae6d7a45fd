"""B vehicles on one task, stepped in one compiled call: :class:`QuadVectorEnv`.

A native :class:`gymnasium.vector.VectorEnv` (``gymnasium.make_vec(id, num_envs=B,
vectorization_mode="vector_entry_point")``) with Gymnasium's default autoreset mode,
``NEXT_STEP``: the step after a member's episode ended resets that member (its action is
ignored; it returns the first observation of the new episode, reward 0, neither terminated
nor truncated) while the others fly on. With ``autoreset_mode="SameStep"`` a member that
ends is reset in the same step: it returns the new episode's first observation, and the
last one of the ended episode in ``info["final_obs"]`` (rows where ``info["_final_obs"]``). Member ``b`` is the single :class:`QuadEnv` seeded
``seed + b``, to the bit: the same runs in the same order, the same arithmetic.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from quadsmc.envs.batch import Batch
from quadsmc.envs.kernels import OBS_BOUND
from quadsmc.envs.single import RUN_LIMIT, check_action
from quadsmc.envs.task import load_env_scenario

__all__ = ["QuadVectorEnv"]


class QuadVectorEnv(VectorEnv):
    """``num_envs`` members of :class:`~quadsmc.envs.single.QuadEnv` (module docstring);
    parameters as it takes them."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs=1, task=None, path=None, *, plant="quadsmc", quick=False,
                 scenario=None, autoreset_mode=AutoresetMode.NEXT_STEP, **options):
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode = {autoreset_mode!r}: expected "
                             f"{AutoresetMode.NEXT_STEP.value!r} or "
                             f"{AutoresetMode.SAME_STEP.value!r}") from None
        if mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode = 'Disabled': expected 'NextStep' or 'SameStep' "
                             "(members reset one by one)")
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        sc = scenario if scenario is not None else load_env_scenario(task, path, plant, quick)
        self.batch = Batch(sc, num_envs, **options)
        self.scenario = sc
        self.num_envs = self.batch.num
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.single_observation_space = gym.spaces.Box(-OBS_BOUND, OBS_BOUND, (self.batch.obs_dim,),
                                                       np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._rngs = [np.random.default_rng() for _ in range(self.num_envs)]
        self._needs_reset = np.zeros(self.num_envs, bool)

    def reset(self, *, seed=None, options=None):
        """Reset every member. ``seed``: an int (member ``b`` seeded ``seed + b``) or one per
        member; ``options={"runs": [...]}`` flies these runs (one per member)."""
        B = self.num_envs
        if seed is not None:
            seeds = [seed + b for b in range(B)] if isinstance(seed, (int, np.integer)) else list(seed)
            if len(seeds) != B:
                raise ValueError(f"seed: {len(seeds)} seeds; expected one per member ({B})")
            self._rngs = [gym.utils.seeding.np_random(int(s))[0] for s in seeds]
        runs = (options or {}).get("runs")
        if runs is not None:
            runs = np.asarray(runs)
            if runs.shape != (B,) or not np.issubdtype(runs.dtype, np.integer) or \
                    not np.all((runs >= 0) & (runs < RUN_LIMIT)):
                raise ValueError(f"options['runs'] = {runs.tolist()!r}: expected {B} integers "
                                 f"in [0, {RUN_LIMIT})")
        self.batch.reset_members(range(B), runs if runs is not None else
                                 [self._draw(b) for b in range(B)])
        self._needs_reset[:] = False
        return self.batch.obs.astype(np.float32), self._info()

    def _draw(self, b):
        return int(self._rngs[b].integers(0, RUN_LIMIT))

    def step(self, actions):
        a = check_action(actions, (self.num_envs, 4), "actions")
        active = ~self._needs_reset
        term, trunc = self.batch.step(a, active)
        again = np.flatnonzero(self._needs_reset)
        self.batch.reset_members(again, [self._draw(b) for b in again])
        reward = np.where(active, self.batch.reward, 0.0)
        done = term | trunc
        info = self._info()
        if self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP:
            info["final_obs"] = self.batch.obs.astype(np.float32)
            info["_final_obs"] = done
            ended = np.flatnonzero(done)
            self.batch.reset_members(ended, [self._draw(b) for b in ended])
        else:
            self._needs_reset = done
        return (self.batch.obs.astype(np.float32), reward, term, trunc, info)

    def close_extras(self, **kwargs):
        """Stop the threads the members' steps are split over."""
        self.batch.close()

    def _info(self):
        b = self.batch
        return {"run": b.runs.copy(), "_run": np.ones(self.num_envs, bool)}
