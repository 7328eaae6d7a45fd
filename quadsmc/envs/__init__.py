"""Gymnasium environments on the compiled simulator (docs/envs.md).

Importing this package registers, with :func:`gymnasium.register`, one environment per
benchmark task, ``quadsmc/<task>-v0`` (``gymnasium.make("quadsmc/hover-gusts-v0")``), and
``quadsmc/scenario-v0`` for any scenario file (``gymnasium.make("quadsmc/scenario-v0",
path=...)``); each has the native vector environment as its ``vector_entry_point``
(``gymnasium.make_vec(id, num_envs=B, vectorization_mode="vector_entry_point")``).

Modules: :mod:`~quadsmc.envs.task` (a task's scenario and runs), :mod:`~quadsmc.envs.spaces`
(actions, observation), :mod:`~quadsmc.envs.reward` (reward, termination),
:mod:`~quadsmc.envs.kernels` (the compiled step), :mod:`~quadsmc.envs.batch`,
:mod:`~quadsmc.envs.single` (:class:`QuadEnv`), :mod:`~quadsmc.envs.vector`
(:class:`QuadVectorEnv`).
"""

from __future__ import annotations

import gymnasium

from quadsmc.envs.single import QuadEnv
from quadsmc.envs.task import EnvSetupError
from quadsmc.envs.vector import QuadVectorEnv
from quadsmc.studies.benchmark import TASKS

__all__ = ["QuadEnv", "QuadVectorEnv", "EnvSetupError", "ENV_IDS", "env_id"]


def env_id(task: str) -> str:
    """The Gymnasium id of a benchmark task.

    Examples
    --------
    >>> env_id("step")
    'quadsmc/step-v0'
    """
    return f"quadsmc/{task}-v0"


#: Every registered id: the tasks', then the scenario file's.
ENV_IDS = tuple(env_id(t) for t in TASKS) + ("quadsmc/scenario-v0",)

for _task in TASKS:
    gymnasium.register(env_id(_task), entry_point="quadsmc.envs.single:QuadEnv",
                       vector_entry_point="quadsmc.envs.vector:QuadVectorEnv",
                       kwargs={"task": _task})
gymnasium.register("quadsmc/scenario-v0", entry_point="quadsmc.envs.single:QuadEnv",
                   vector_entry_point="quadsmc.envs.vector:QuadVectorEnv")
del _task
