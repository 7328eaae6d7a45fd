"""Training the learned residual (:mod:`quadsmc.controllers.learned`) by CMA-ES on the
batched simulator (``quadsmc train``, docs/envs.md).

- **Split**: the benchmark tuning's (:mod:`quadsmc.studies.benchmark_tuning`, SPEC §15.1):
  the training runs :func:`~quadsmc.studies.benchmark_tuning.training_runs` (runs 1000 on, so
  no training run shares a draw with a benchmark run) on the training tasks
  :data:`~quadsmc.studies.benchmark_tuning.TRAIN_TASKS`, ``--quick`` length; the held-out
  tasks are never flown.
- **Batch**: a generation's whole population flies as one batch per task, candidate ``p`` on
  run ``s`` as member ``p·seeds + s`` (each network a row of the controller's weights), the
  runs set up as the benchmark sets them (:func:`quadsmc.envs.task.members`), in the compiled
  loop.
- **Cost**: the tuning's (SPEC §15.2, :func:`~quadsmc.studies.benchmark_tuning.tuning_cost`):
  per task the median of the runs' position RMSE over the task's scale (a failed run 10),
  averaged over the tasks, plus half the saturated fraction.
- **Optimizer**: CMA-ES (``cma``, Hansen's implementation) from the zero network (the base
  controller itself), step size ``sigma``, its default population unless given, seeded.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pandas as pd

from quadsmc.studies.benchmark_tuning import (
    TRAIN_SEED,
    TRAIN_SEEDS,
    TRAIN_TASKS,
    run_cost,
    task_scale,
    training_runs,
    tuning_cost,
)

__all__ = ["TrainingResult", "cma_minimize", "population_costs", "train"]


@dataclasses.dataclass
class TrainingResult:
    """What :func:`train` found: the best network, its cost, the base controller's cost
    (the zero network), the generations flown and the wall time."""

    policy: object
    cost: float
    base_cost: float
    generations: int
    evaluations: int
    wall_time: float
    history: list


def cma_minimize(costs, x0, sigma: float, *, generations: int, popsize: int | None = None,
                 seed: int = 0, budget_s: float | None = None, progress=None):
    """Minimize ``costs`` (a function of a population ``(P, n)`` returning ``(P,)``) by CMA-ES.

    Stops after ``generations`` or once ``budget_s`` seconds have passed. Returns
    ``(best x, best cost, generations done, evaluations, history of the best per
    generation)``. ``progress(g, generations, best)`` after each generation.

    Examples
    --------
    >>> x, f, *_ = cma_minimize(lambda X: ((X - 3.0) ** 2).sum(axis=1), np.zeros(2), 1.0,
    ...                         generations=80, seed=1)
    >>> np.round(x, 3).tolist()
    [3.0, 3.0]
    """
    import cma

    opts = {"seed": int(seed) + 1, "verbose": -9, "tolfun": 0, "tolx": 0, "tolfunhist": 0,
            "tolstagnation": 10**9}  # cma's seed 0 means "from the clock"
    if popsize is not None:
        opts["popsize"] = int(popsize)
    es = cma.CMAEvolutionStrategy(np.asarray(x0, float), float(sigma), opts)
    start = time.perf_counter()
    best_x, best_f, history, g = np.asarray(x0, float), np.inf, [], 0
    while g < generations:
        X = np.array(es.ask())
        f = np.asarray(costs(X), dtype=float)
        es.tell(list(X), f.tolist())
        g += 1
        i = int(np.argmin(f))
        if f[i] < best_f:
            best_x, best_f = X[i].copy(), float(f[i])
        history.append(best_f)
        if progress is not None:
            progress(g, generations, best_f)
        if budget_s is not None and time.perf_counter() - start > budget_s:
            break
    return best_x, best_f, g, es.countevals, history


def _run_table(res, seconds_after: float = 2.0) -> pd.DataFrame:
    """Per member: ``pos_rmse``, ``failed``, ``saturated_fraction`` of a
    result (the benchmark's definitions, :mod:`quadsmc.studies.benchmark_runs`)."""
    from quadsmc.studies.benchmark_runs import FAIL_BOUND

    ref = np.asarray(res.ref_written)[..., :3]
    err = res.x[:, :, :3] - (ref[None] if ref.ndim == 2 else np.moveaxis(ref, 1, 0))
    with np.errstate(invalid="ignore", over="ignore"):
        rmse = np.sqrt(np.mean(err ** 2, axis=1).sum(axis=1))
        late = res.t >= seconds_after
        peak = np.abs(err[:, late]).max(axis=(1, 2))
    failed = res.diverged | ~(peak <= FAIL_BOUND)
    return pd.DataFrame({"pos_rmse": rmse, "failed": failed,
                         "saturated_fraction": res.saturated.mean(axis=1)})


def population_costs(scenarios, base: str, Z, hidden: int, residual_scale: float,
                     seeds: int = TRAIN_SEEDS, campaign_seed: int = TRAIN_SEED) -> np.ndarray:
    """The cost (module docstring) of each network of ``Z`` (P, n) over base controller
    ``base`` on ``scenarios``, the first ``seeds`` training runs of ``campaign_seed``."""
    from quadsmc.controllers.learned import LearnedResidual, Policy
    from quadsmc.envs.task import members
    from quadsmc.simulation.loop import build_controller, simulate
    from quadsmc.studies.draws import RunNoise

    pop = Policy.from_vectors(Z, hidden, residual_scale)
    P = pop.W1.shape[0]
    runs = [r for _, r in training_runs(seeds)] * P
    costs, saturated = [], []
    for sc in scenarios:
        group = members(sc, runs, campaign_seed, noise=False)
        plant = group[0].plant
        ctrl = LearnedResidual(build_controller(sc, base), pop.repeat(seeds), f"learned-{base}")
        res = simulate(sc, ctrl, batch=len(runs), params=plant.params, plant=plant,
                       x0=np.array([m.x0 for m in group]), rng=RunNoise(campaign_seed, runs),
                       log_signals=False)
        table = _run_table(res)
        costs.append(run_cost(table, task_scale(sc)).reshape(P, seeds))
        saturated.append(table["saturated_fraction"].to_numpy(float).reshape(P, seeds))
    return np.array([tuning_cost([c[p] for c in costs], np.concatenate([s[p] for s in saturated]))
                     for p in range(P)])


def train(base: str = "pid", *, tasks=TRAIN_TASKS, seeds: int = TRAIN_SEEDS, hidden: int = 8,
          residual_scale: float = 0.1, sigma: float = 0.1, generations: int = 100,
          popsize: int | None = None, seed: int = 0, budget_s: float | None = None,
          quick: bool = True, progress=None) -> TrainingResult:
    """Train a residual network over ``base`` (module docstring).

    Raises
    ------
    ValueError
        A bad number (named), an unknown task.
    """
    from quadsmc.controllers.learned import Policy
    from quadsmc.studies.benchmark import load_task

    for name, v, lo in (("hidden", hidden, 1), ("seeds", seeds, 1), ("generations", generations, 1)):
        if not (isinstance(v, (int, np.integer)) and v >= lo):
            raise ValueError(f"{name} = {v!r}: expected an integer >= {lo}")
    for name, v in (("sigma", sigma), ("residual_scale", residual_scale)):
        if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
            raise ValueError(f"{name} = {v!r}: expected a finite number > 0")
    scenarios = [load_task(t, "quadsmc", quick=quick) for t in tasks]
    start = time.perf_counter()
    n = Policy.n_weights(hidden)

    def costs(Z):
        return population_costs(scenarios, base, Z, hidden, residual_scale, seeds)

    base_cost = float(costs(np.zeros((1, n)))[0])
    x, f, g, evals, history = cma_minimize(costs, np.zeros(n), sigma, generations=generations,
                                           popsize=popsize, seed=seed, budget_s=budget_s,
                                           progress=progress)
    if not f < base_cost:  # nothing beat the base controller: ship the zero network
        x, f = np.zeros(n), base_cost
    return TrainingResult(Policy.from_vectors(x, hidden, residual_scale), f, base_cost, g,
                          evals + 1, time.perf_counter() - start, history)
