"""B vehicles on one task, stepped in one compiled call: :class:`QuadVectorEnv`.

A native :class:`gymnasium.vector.VectorEnv` (``gymnasium.make_vec(id, num_envs=B,
vectorization_mode="vector_entry_point")``) with Gymnasium's default autoreset mode,
``NEXT_STEP``: the step after a member's episode ended resets that member (its action is
ignored; it returns the first observation of the new episode, reward 0, neither terminated
nor truncated) while the others fly on. With ``autoreset_mode="SameStep"`` a member that
ends is reset in the same step: it returns the new episode's first observation, and the
last one of the ended episode in ``info["final_obs"]`` (rows where ``info["_final_obs"]``). Member ``b`` is the single :class:`QuadEnv` seeded
``seed + b``, to the bit: the same runs in the same order, the same arithmetic.

Each member's next run is drawn from its generator one episode ahead, and the runs of the
members that have started a new episode since are set up together once a quarter of the
members (at most :data:`_AHEAD`) wait for one (:meth:`~quadsmc.envs.batch.Batch.prefetch`),
so that a reset only copies its member's rows; a member that ends again before then sets up
its run with all the waiting ones.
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

#: Most members whose next runs are set up ahead together (at most a quarter of the members):
#: one set-up costs about 0.3 ms plus a few µs per run (task.members).
_AHEAD = 256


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
        self._next = None  # each member's next run, drawn ahead from its generator
        self._lacking = set()  # members whose next run is not set up ahead
        self._needs_reset = np.zeros(self.num_envs, bool)
        self._batch_ahead = max(1, min(_AHEAD, self.num_envs // 4))

    def reset(self, *, seed=None, options=None):
        """Reset every member. ``seed``: an int (member ``b`` seeded ``seed + b``) or one per
        member; ``options={"runs": [...]}`` flies these runs (one per member)."""
        B = self.num_envs
        if seed is not None:
            seeds = [seed + b for b in range(B)] if isinstance(seed, (int, np.integer)) else list(seed)
            if len(seeds) != B:
                raise ValueError(f"seed: {len(seeds)} seeds; expected one per member ({B})")
            self._rngs = [gym.utils.seeding.np_random(int(s))[0] for s in seeds]
            self._next = None
        runs = (options or {}).get("runs")
        if runs is not None:
            runs = np.asarray(runs)
            if runs.shape != (B,) or not np.issubdtype(runs.dtype, np.integer) or \
                    not np.all((runs >= 0) & (runs < RUN_LIMIT)):
                raise ValueError(f"options['runs'] = {runs.tolist()!r}: expected {B} integers "
                                 f"in [0, {RUN_LIMIT})")
        if runs is None:
            self._start(range(B))
        else:
            self._start(range(B), runs)
        self._needs_reset[:] = False
        return self.batch.obs.astype(np.float32), self._info()

    def _start(self, bs, runs=None):
        """Reset members ``bs`` to ``runs`` (default: each member's next run, drawn from its
        generator), then set up the members' next runs ahead once enough of them lack one
        (:meth:`Batch.prefetch`); a member to reset without its run set up ahead sets it up
        with every other member lacking one."""
        bs = [int(b) for b in bs]
        if not bs:
            return
        if self._next is None:
            self._next = np.array([self._draw(b) for b in range(self.num_envs)], np.int64)
            self._lacking = set(range(self.num_envs))
        if runs is None:
            runs = self._next[bs].copy()
            for b in bs:
                self._next[b] = self._draw(b)
        runs = [int(r) for r in runs]
        batch = self.batch
        missing = [i for i, (b, r) in enumerate(zip(bs, runs)) if batch.ahead(b) != r]
        if missing:
            others = sorted(self._lacking.difference(bs))
            batch.prefetch([bs[i] for i in missing] + others,
                           [runs[i] for i in missing] + self._next[others].tolist())
            self._lacking.difference_update(others)
        batch.reset_members(bs, runs)
        self._lacking.update(bs)
        if len(self._lacking) >= self._batch_ahead:
            lacking = sorted(self._lacking)
            batch.prefetch(lacking, self._next[lacking].tolist())
            self._lacking.clear()

    def _draw(self, b):
        return int(self._rngs[b].integers(0, RUN_LIMIT))

    def step(self, actions):
        a = check_action(actions, (self.num_envs, 4), "actions")
        active = ~self._needs_reset
        term, trunc = self.batch.step(a, active)
        self._start(np.flatnonzero(self._needs_reset))
        reward = np.where(active, self.batch.reward, 0.0)
        done = term | trunc
        info = self._info()
        if self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP:
            info["final_obs"] = self.batch.obs.astype(np.float32)
            info["_final_obs"] = done
            self._start(np.flatnonzero(done))
        else:
            self._needs_reset = done
        return (self.batch.obs.astype(np.float32), reward, term, trunc, info)

    def close_extras(self, **kwargs):
        """Stop the threads the members' steps are split over."""
        self.batch.close()

    def _info(self):
        b = self.batch
        return {"run": b.runs.copy(), "_run": np.ones(self.num_envs, bool)}
