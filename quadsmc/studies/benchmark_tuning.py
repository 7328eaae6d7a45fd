"""Tuning on the benchmark itself: every controller at its best, by one procedure.

``quadsmc benchmark --tune BUDGET`` tunes every controller the same way before it flies the
leaderboard (docs/leaderboard.md):

- **Split** (SPEC §15.1): training runs are runs ``1000 + k`` of campaign seed 0, the
  evaluation's runs ``0 … N − 1`` (:func:`training_runs`, :func:`evaluation_runs`; ``N`` at
  most :data:`TRAIN_RUN0`): a run's draws come from ``SeedSequence([campaign seed, run,
  stream])``, so no training run shares a draw with an evaluation run. Training flies the
  nine tasks of :data:`TRAIN_TASKS`; :data:`HELD_OUT_TASKS` are never seen in tuning.
- **Box**: each tuned gain is ``g0 · 10^z``, ``z ∈ [−1, 1]``, with ``g0`` the gain the
  benchmark would fly (the vehicle-scaled ``auto`` rule on that plant): the rule of
  :mod:`quadsmc.studies.tuning` (the same :data:`~quadsmc.studies.tuning.SEARCH` gains per
  law, both halves of a pairing together), centred on the benchmark's own starting point. A
  user's class names its gains in a class attribute ``tunable`` (:func:`tunable_gains`).
- **Optimizer**: the one of ``quadsmc tune``, :func:`quadsmc.studies.tuning.box_search`
  (SciPy's differential evolution, 12 candidates per generation, the first the ``auto``
  gains); the budget counts candidates, each flying every training task on every training
  seed. A generation flies as one batch per task (:func:`task_runs`).
- **Cost** (SPEC §15.2, :func:`task_scale`, :func:`run_cost`, :func:`tuning_cost`): a run
  costs its position RMSE over its task's scale ``s_τ`` (the RMS excursion of the reference as
  written about its mean, floored at :data:`SCALE_FLOOR`), a failed run (diverged, or a
  position error above the benchmark's 1 m bound after 2 s) :data:`FAILED_RUN_COST`; the
  candidate's cost is the mean over the tasks of the median over the task's training runs,
  plus :data:`SATURATION_WEIGHT` × the saturated fraction of all its training runs. The
  median keeps one unlucky draw from deciding a tuning; the scale puts a 1 m step and a
  hover on terms the user can read (a cost of 1 is an RMSE as large as the task's motion).
- **Output**: one gain set per controller and plant, written as a gains file with its tuning
  record (``DIR/gains/<plant>/<controller>.toml``, :func:`write_benchmark_gains`), which
  ``--gains benchmark-tuned`` flies. Each candidate's cost is recorded as it arrives
  (``DIR/tuning/<plant>/<controller>/evaluations.csv``): the optimizer is deterministic, so a
  resumed tuning replays the recorded generations without flying them and continues.

Examples
--------
>>> sorted(set(training_runs(3)) & set(evaluation_runs(10)))
[]
>>> tunable_gains("se3")
(('gains', 'kx'), ('gains', 'kv'), ('gains', 'kR'), ('gains', 'kOmega'))
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from quadsmc.studies.tuning import BOX_DECADES, POPULATION, SEARCH, box_search

__all__ = [
    "COST_SIGNALS",
    "FAILED_RUN_COST",
    "HELD_OUT_TASKS",
    "MIN_BUDGET",
    "SATURATION_WEIGHT",
    "SCALE_FLOOR",
    "SHIPPED_GAINS",
    "TRAIN_RUN0",
    "TRAIN_SEED",
    "TRAIN_SEEDS",
    "TRAIN_TASKS",
    "BenchmarkTuning",
    "TuningOutcome",
    "TuningSetupError",
    "benchmark_gains",
    "cost_metrics",
    "generation_costs",
    "evaluation_runs",
    "gains_path",
    "run_cost",
    "split_tasks",
    "task_runs",
    "task_scale",
    "training_runs",
    "tuning_cost",
    "tunable_gains",
    "tune_problem",
    "tuning_problem",
    "write_benchmark_gains",
]

#: Tasks no tuning or training ever flies (SPEC §15.1): a faster circle and lemniscate, a
#: rotor fault and sensor noise, none of them like a training task in what it asks.
HELD_OUT_TASKS = ("circle-fast", "lemniscate-6", "motor-loss", "noisy")
#: Tasks the tuning flies unless told otherwise: every other benchmark task.
TRAIN_TASKS = ("circle-slow", "force", "hover-gusts", "lemniscate-2", "multirate", "payload",
               "random", "step", "torque")
#: Campaign seed of the training draws (the evaluation's too: the runs differ).
TRAIN_SEED = 0
#: First training run: training run k is run ``TRAIN_RUN0 + k``; the evaluation's runs are
#: ``0 … N − 1`` with ``N`` at most this.
TRAIN_RUN0 = 1000
#: Training runs per training task.
TRAIN_SEEDS = 3
#: Smallest budget: one generation of the optimizer's population.
MIN_BUDGET = POPULATION
#: Cost of a failed run, in task scales (as an RMSE ten times the task's motion).
FAILED_RUN_COST = 10.0
#: Cost added per unit of saturated fraction (the fraction of steps the rotor allocation
#: had to change the command, SPEC §14.1).
SATURATION_WEIGHT = 0.5
#: Floor of a task's scale, m: a hover's reference does not move.
SCALE_FLOOR = 0.1
#: The benchmark-tuned gains shipped with quadsmc (``quadsmc benchmark --tune 96``, every
#: default controller on every plant), by plant: ``--tuned-gains shipped``.
SHIPPED_GAINS = Path(__file__).resolve().parent.parent / "gains" / "benchmark"


def training_runs(n: int) -> list[tuple[int, int]]:
    """The ``(campaign seed, run)`` of ``n`` training runs.

    Examples
    --------
    >>> training_runs(2)
    [(0, 1000), (0, 1001)]
    """
    return [(TRAIN_SEED, TRAIN_RUN0 + i) for i in range(int(n))]


def evaluation_runs(n: int) -> list[tuple[int, int]]:
    """The ``(campaign seed, run)`` of ``n`` evaluation runs (the benchmark's cells).

    Raises
    ------
    TuningSetupError
        ``n`` above :data:`TRAIN_RUN0` (the evaluation would fly training draws).
    """
    if int(n) > TRAIN_RUN0:
        raise TuningSetupError(f"--seeds {n}: expected at most {TRAIN_RUN0} with --tune (runs "
                               f"{TRAIN_RUN0} on are the training draws)")
    return [(0, i) for i in range(int(n))]


class TuningSetupError(ValueError):
    """Bad tuning input: a budget below the minimum, a task both trained on and held out, a
    controller without tunable gains."""


def split_tasks(tasks, tune_tasks=None, held_out=None) -> tuple[tuple, tuple]:
    """The training tasks and the held-out tasks.

    Defaults: the training tasks are :data:`TRAIN_TASKS` among ``tasks``; the held-out tasks
    are the rest of ``tasks``. Given ``held_out`` explicitly, only those are held out.

    Raises
    ------
    TuningSetupError
        A task named both for training and held out; no training task.

    Examples
    --------
    >>> split_tasks(["step", "noisy", "payload"])
    (('step', 'payload'), ('noisy',))
    >>> split_tasks(["step", "noisy"], tune_tasks=["noisy"])
    (('noisy',), ('step',))
    """
    tasks = tuple(tasks)
    tune = tuple(tune_tasks) if tune_tasks else tuple(t for t in tasks if t in TRAIN_TASKS)
    if not tune:
        raise TuningSetupError(f"--tune-tasks: none of the default training tasks "
                               f"({', '.join(TRAIN_TASKS)}) is among --tasks; expected "
                               "--tune-tasks naming at least one")
    if held_out is not None:
        held = tuple(held_out)
        both = [t for t in held if t in tune]
        if both:
            raise TuningSetupError(f"--held-out {both[0]!r}: also in --tune-tasks; a "
                                   "held-out task must not be tuned on (expected disjoint lists)")
    else:
        held = tuple(t for t in tasks if t not in tune)
    return tune, held


def _part_names(part: str, obj, label: str) -> tuple:
    """The tuned gain names of one part: :data:`SEARCH` for a registered law, the class's
    ``tunable`` attribute for a user's."""
    if part in SEARCH:
        return SEARCH[part][1]
    names = getattr(type(obj), "tunable", None)
    if not names:
        raise TuningSetupError(
            f"--controllers {label!r}: {part!r} declares no tunable gains; expected a class "
            "attribute tunable = ('gain', …) naming fields of its Gains, each tuned in "
            f"g0·10^z, z in [−{BOX_DECADES:g}, {BOX_DECADES:g}] (docs/leaderboard.md)")
    if isinstance(names, str) or not all(isinstance(n, str) for n in names):
        raise TuningSetupError(f"--controllers {label!r}: {part}.tunable = {names!r}; expected "
                               "a tuple of gain names")
    return tuple(names)


def tunable_gains(controller: str, built=None) -> tuple[tuple[str, str], ...]:
    """``(table, gain)`` of every gain tuned for ``controller``: ``table`` is the
    ``[controller]`` table it goes in (``gains`` for a whole vehicle, ``position`` and
    ``attitude`` for the halves of a pairing), ``gain`` its name there (``position.omega``
    for a nested gain of ``pid``).

    ``built``: the controller as the benchmark builds it (needed for a user's class, whose
    ``tunable`` attribute names its gains).

    Examples
    --------
    >>> tunable_gains("pid-pos+indi")
    (('position', 'omega'), ('attitude', 'omega'), ('attitude', 'omega_f'))
    """
    if "+" in controller:
        pos, att = (s.strip() for s in controller.split("+"))
        return (tuple(("position", g) for g in _part_names(pos, getattr(built, "position", None),
                                                          controller))
                + tuple(("attitude", g) for g in _part_names(att, getattr(built, "attitude", None),
                                                             controller)))
    return tuple(("gains", g) for g in _part_names(controller, built, controller))


def _center(built, table: str, gain: str, label: str):
    part = built if table == "gains" else getattr(built, table)
    head, _, leaf = gain.rpartition(".")
    if head:
        part = getattr(part, head)
    gains = getattr(part, "gains", None)
    if gains is None or not hasattr(gains, leaf):
        raise TuningSetupError(f"--controllers {label!r}: tunable gain {gain!r} is not a gain "
                               "of the law; expected names of fields of its Gains")
    value = getattr(gains, leaf)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = np.array(np.nan)
    if not (arr.size and np.all(np.isfinite(arr)) and np.all(arr != 0)):
        raise TuningSetupError(f"--controllers {label!r}: tunable gain {gain} = {value!r}; "
                               "expected non-zero finite numbers (the box is g0·10^z)")
    return arr.tolist() if arr.ndim else float(arr)


@dataclasses.dataclass(frozen=True)
class BenchmarkTuning:
    """One controller on one plant, to be tuned.

    Attributes
    ----------
    controller, plant : str
    names : tuple of (str, str)
        :func:`tunable_gains`.
    centers : tuple
        The ``auto`` value g0 of each (a number or a per-channel list).
    scenarios : tuple of Scenario
        The training tasks on this plant.
    seeds : int
        Training runs per task.
    """

    controller: str
    plant: str
    names: tuple
    centers: tuple
    scenarios: tuple
    seeds: int

    def tables(self, z) -> dict:
        """The ``[controller]`` tables of log-multipliers ``z`` (shape ``(n,)``).

        Examples
        --------
        >>> p = BenchmarkTuning("pid", "quadsmc", (("gains", "position.omega"),), ([2.0, 4.0],),
        ...                     (), 1)
        >>> p.tables([1.0])
        {'gains': {'position': {'omega': [20.0, 40.0]}}}
        """
        out: dict = {}
        for (table, gain), g0, zj in zip(self.names, self.centers, np.asarray(z, dtype=float)):
            value = (10.0 ** zj * np.asarray(g0, dtype=float)).tolist()
            head, _, leaf = gain.rpartition(".")
            t = out.setdefault(table, {})
            (t.setdefault(head, {}) if head else t)[leaf] = value
        return out

    def scenario(self, scenario, z):
        """``scenario`` flown by this controller on the gains of ``z``."""
        tables = self.tables(z)
        update = {"name": self.controller, **tables}
        return scenario.model_copy(update={"controller": scenario.controller.model_copy(
            update=update)})


def tuning_problem(controller: str, plant: str, scenarios, seeds: int = TRAIN_SEEDS
                   ) -> BenchmarkTuning:
    """The :class:`BenchmarkTuning` of ``controller`` on ``plant``'s training ``scenarios``.

    Raises
    ------
    TuningSetupError
        A controller with no tunable gains (a user's class without ``tunable``), a tunable
        gain that is not one, or is zero.
    """
    from quadsmc.simulation.loop import build_controller

    first = scenarios[0]
    probe = first.model_copy(update={"rotorpy": first.rotorpy.model_copy(update={"fly": False})})
    built = build_controller(probe, controller)
    names = tunable_gains(controller, built)
    centers = tuple(_center(built, t, g, controller) for t, g in names)
    return BenchmarkTuning(controller, plant, names, centers, tuple(scenarios), int(seeds))


def task_scale(scenario) -> float:
    """``s_τ`` of SPEC §15.2: the RMS excursion of the scenario's reference as written
    (``x, y, z`` on its control grid) about its mean, floored at :data:`SCALE_FLOOR`, m.

    Examples
    --------
    >>> from quadsmc.studies.benchmark import load_task
    >>> round(task_scale(load_task("circle-slow", "quadsmc")), 6)  # a circle of radius 1 m
    1.0
    >>> task_scale(load_task("hover-gusts", "quadsmc"))
    0.1
    """
    sim = scenario.simulation
    t = np.arange(sim.n_steps) * sim.control_dt
    r = scenario.reference_model().written(t).r[:, :3]
    excursion = float(np.sqrt(np.mean(np.sum((r - r.mean(axis=0)) ** 2, axis=1))))
    return max(excursion, SCALE_FLOOR)


def run_cost(per_run: pd.DataFrame, scale: float) -> np.ndarray:
    """``c_r`` of SPEC §15.2 for each run: position RMSE over the task's ``scale``, or
    :data:`FAILED_RUN_COST` for a failed run.

    Parameters
    ----------
    per_run : pandas.DataFrame
        Columns ``pos_rmse`` and ``failed``.
    scale : float
        The task's :func:`task_scale`, m.

    Examples
    --------
    >>> r = pd.DataFrame({"pos_rmse": [0.05, 0.5, np.nan], "failed": [False, True, False]})
    >>> run_cost(r, 0.1).tolist()
    [0.5, 10.0, 10.0]
    """
    with np.errstate(invalid="ignore"):
        flown = per_run["pos_rmse"].to_numpy(float) / float(scale)
    failed = per_run["failed"].to_numpy(bool) | ~np.isfinite(flown)
    return np.where(failed, FAILED_RUN_COST, flown)


def tuning_cost(run_costs, saturated) -> float:
    """SPEC §15.2's cost of a candidate: the mean over tasks of the median of each task's
    :func:`run_cost`, plus :data:`SATURATION_WEIGHT` × the saturated fraction over all its
    runs (runs without one, diverged before any step was logged, count as 0).

    Parameters
    ----------
    run_costs : sequence of array_like
        One array of run costs per task.
    saturated : array_like
        The saturated fraction of every run of every task.

    Examples
    --------
    >>> round(tuning_cost([[0.2, 0.4, 10.0], [1.0]], [0.0, 0.2, 0.4, 0.2]), 12)
    0.8
    """
    medians = [float(np.median(np.asarray(c, dtype=float))) for c in run_costs]
    sat = np.nan_to_num(np.asarray(saturated, dtype=float))
    return float(np.mean(medians) + SATURATION_WEIGHT * (sat.mean() if sat.size else 0.0))


#: The signals :func:`cost_metrics` reads: whether the plant has rotors (the saturated flags
#: themselves are the loop's).
COST_SIGNALS = ("rotor_saturated",)


def cost_metrics(result) -> pd.DataFrame:
    """The rows of :meth:`~quadsmc.simulation.results.SimResult.metrics` the cost reads, by
    the same functions on the same arrays (so the same bits): ``rmse`` and ``peak_after_2s``
    of x, y, z against the reference as written, ``diverged``, and ``saturated_fraction``
    when the plant has rotors.

    Examples
    --------
    >>> from quadsmc import load_scenario, simulate
    >>> sc = load_scenario("hover")
    >>> sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"duration": 3.0})})
    >>> res = simulate(sc, "pid")
    >>> full = res.metrics().set_index(["channel", "metric"])["value"]
    >>> lean = cost_metrics(res).set_index(["channel", "metric"])["value"]
    >>> bool((full[lean.index] == lean).all())
    True
    """
    from quadsmc.simulation import metrics as m

    bad = result.diverged
    rows = []
    for ch, e in result._errors("written"):
        if ch not in ("x", "y", "z"):
            break
        em = m.error_metrics(result.t, np.ascontiguousarray(e))
        rows += [(ch, k, np.where(bad, np.nan, em[k])) for k in ("rmse", "peak_after_2s")]
    if result.signals.get("rotor_saturated") is not None:
        rows.append(("all", "saturated_fraction", m.fraction(result.saturated)))
    rows.append(("all", "diverged", bad.astype(float)))
    return pd.DataFrame({"controller": result.controller, "channel": [r[0] for r in rows],
                         "metric": [r[1] for r in rows],
                         "value": np.array([r[2][0] for r in rows], dtype=float)})


def task_runs(problem: BenchmarkTuning, task: int, Z, *, stack: bool = True):
    """The run costs and saturated fractions of the candidates ``Z`` on one training task
    (a Dask task).

    The candidates fly as one batch, candidate ``i`` on the members ``i·seeds …``
    (:class:`~quadsmc.controllers.stack.ControllerStack`), each member its training run's
    draws; a law whose differing gains its compiled form cannot hold per member (or
    ``stack=False``) flies one batch per candidate. Both give the same bits
    (tests/test_benchmark_tuning.py).

    Parameters
    ----------
    problem : BenchmarkTuning
    task : int
        Index into ``problem.scenarios``.
    Z : array_like, shape (S, n)
        Log-multipliers of the candidates.
    stack : bool
        Fly the candidates as one batch when the law allows.

    Returns
    -------
    costs, saturated : ndarray, shape (S, seeds)
        :func:`run_cost` and the saturated fraction of each candidate's training runs.

    Examples
    --------
    >>> from quadsmc.studies.benchmark import load_task
    >>> sc = load_task("step", "quadsmc", quick=True)
    >>> sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(
    ...     update={"duration": 0.5})})
    >>> p = tuning_problem("pid", "quadsmc", [sc], seeds=2)
    >>> costs, sat = task_runs(p, 0, [[0.0, 0.0], [0.3, -0.2]])
    >>> costs.shape, bool(np.isfinite(costs).all())
    ((2, 2), True)
    """
    from quadsmc.controllers.compiled import CompiledFormError
    from quadsmc.controllers.stack import ControllerStack
    from quadsmc.plants.choice import describe
    from quadsmc.simulation.loop import build_controller
    from quadsmc.studies.benchmark_runs import per_run
    from quadsmc.studies.draws import simulate_runs

    Z = np.atleast_2d(np.asarray(Z, dtype=float))
    sc = problem.scenarios[task]
    runs = [r for _, r in training_runs(problem.seeds)]
    n = len(runs)
    gained = [problem.scenario(sc, z) for z in Z]
    ctrls = [build_controller(describe(None, g).scenario(g), problem.controller) for g in gained]
    flights = [([i], c) for i, c in enumerate(ctrls)]
    if stack and len(Z) > 1:
        together = ControllerStack(ctrls, [n] * len(Z))
        try:
            together.compiled_form(n * len(Z))  # the law's records join
            flights = [(list(range(len(Z))), together)]
        except CompiledFormError:
            pass
    tables = []
    for group, ctrl in flights:
        table = simulate_runs(gained[group[0]], ctrl, runs * len(group), seed=TRAIN_SEED,
                              reduce=cost_metrics, signals=COST_SIGNALS)
        rows = len(table) // (n * len(group))  # every member reports the same metrics
        # Candidates by member block: per_run groups by (controller, run).
        table["controller"] = np.repeat(np.asarray(group), n * rows)
        tables.append(table)
    table = pd.concat(tables, ignore_index=True)
    per = per_run(table)
    sat = table[(table["channel"] == "all") & (table["metric"] == "saturated_fraction")]
    sat = sat.set_index(["controller", "run"])["value"].reindex(
        pd.MultiIndex.from_frame(per[["controller", "run"]]))
    shape = (len(Z), n)
    return (run_cost(per, task_scale(sc)).reshape(shape), sat.to_numpy(float).reshape(shape))


def generation_costs(problem: BenchmarkTuning, Z, parts=None) -> np.ndarray:
    """SPEC §15.2's cost of every candidate of ``Z`` (shape ``(S, n)``), from its runs on
    every training task (``parts``: :func:`task_runs` of each task, in order; default flown
    here).

    Examples
    --------
    >>> from quadsmc.studies.benchmark import load_task
    >>> sc = load_task("step", "quadsmc", quick=True)
    >>> sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(
    ...     update={"duration": 0.5})})
    >>> p = tuning_problem("pid", "quadsmc", [sc], seeds=1)
    >>> bool(np.isfinite(generation_costs(p, [[0.0, 0.0]])).all())
    True
    """
    Z = np.atleast_2d(np.asarray(Z, dtype=float))
    if parts is None:
        parts = [task_runs(problem, j, Z) for j in range(len(problem.scenarios))]
    return np.array([tuning_cost([c[i] for c, _ in parts],
                                 np.concatenate([s[i] for _, s in parts]))
                     for i in range(len(Z))])


@dataclasses.dataclass
class TuningOutcome:
    """A finished tuning of one controller on one plant.

    Attributes
    ----------
    problem : BenchmarkTuning
    z : ndarray
    cost, start_cost : float
        Cost of the tuned gains and of the ``auto`` gains (the first candidate).
    evaluations : int
    budget, seed : int
    wall_time : float
        s (of this process: replayed generations cost nothing).
    file : Path
        The gains file written.
    """

    problem: BenchmarkTuning
    z: np.ndarray
    cost: float
    start_cost: float
    evaluations: int
    budget: int
    seed: int
    wall_time: float
    file: Path


def _slug(name: str) -> str:
    from quadsmc.studies.campaign_store import slug

    return slug(name)


def gains_path(root, plant: str, controller: str) -> Path:
    """``root/<plant>/<controller>.toml``, the gains file of one controller on one plant."""
    return Path(root) / plant / f"{_slug(controller)}.toml"


def _identity(problem: BenchmarkTuning, seed: int) -> dict:
    # Not the budget: the optimizer's first generations do not depend on how many follow, so
    # a tuning resumed with a larger budget replays the recorded ones and goes on.
    return {"controller": problem.controller, "plant": problem.plant, "seed": int(seed), "population": POPULATION, "box_decades": BOX_DECADES,
            "tasks": [sc.name for sc in problem.scenarios],
            "durations": [sc.simulation.duration for sc in problem.scenarios],
            "train_seed": TRAIN_SEED, "train_runs": [r for _, r in training_runs(problem.seeds)],
            "cost": "SPEC 15.2", "names": [f"{t}.{g}" for t, g in problem.names],
            "centers": [np.asarray(c, dtype=float).tolist() for c in problem.centers]}


class _Ledger:
    """The costs of the candidates evaluated so far, on disk (``evaluations.csv``) and by
    their exact log-multipliers, so a resumed tuning replays them."""

    def __init__(self, folder: Path, identity: dict, resume: bool):
        from quadsmc.integrity import atomic_write

        self.folder = folder
        self.path = folder / "evaluations.csv"
        self._write = atomic_write
        self.rows: list = []
        manifest = folder / "tuning.json"
        if manifest.exists():
            stored = json.loads(manifest.read_text())
            if not resume:
                raise TuningSetupError(f"{folder}: already holds a tuning; expected --resume "
                                       "to continue it, or another --out")
            if stored != identity:
                diff = sorted(k for k in identity if stored.get(k) != identity[k])
                raise TuningSetupError(f"{folder}: its tuning differs in {', '.join(diff)}; "
                                       "expected the same settings to --resume it")
            if self.path.exists():
                self.rows = pd.read_csv(self.path).values.tolist()
        else:
            folder.mkdir(parents=True, exist_ok=True)
            atomic_write(manifest, lambda p: Path(p).write_text(json.dumps(identity, indent=1)))
        self.known = {tuple(r[:-1]): r[-1] for r in self.rows}

    def add(self, Z, costs):
        self.rows += [[*map(float, z), float(c)] for z, c in zip(Z, costs)]
        self.known.update({tuple(map(float, z)): float(c) for z, c in zip(Z, costs)})
        n = len(self.rows[0]) - 1
        frame = pd.DataFrame(self.rows, columns=[f"z{j}" for j in range(n)] + ["cost"])
        self._write(self.path, lambda p: frame.to_csv(p, index=False, float_format="%.17g"))


def tune_problem(problem: BenchmarkTuning, evaluate, *, budget: int, seed: int, folder,
                 gains_root, resume: bool = False, command: str = "",
                 progress=None) -> TuningOutcome:
    """Tune one controller on one plant and write its gains file.

    Parameters
    ----------
    problem : BenchmarkTuning
    evaluate : callable
        ``evaluate(problem, Z) -> costs``: the cost of each candidate row of ``Z``
        (``(S, n)``); the benchmark maps :func:`task_runs` over its Dask cluster
        and combines them by :func:`generation_costs`.
    budget, seed : int
        Candidates (≥ :data:`MIN_BUDGET`) and the optimizer's seed.
    folder : path
        Where the evaluations are recorded (``evaluations.csv``, ``tuning.json``).
    gains_root : path
        The gains file goes to :func:`gains_path` under it.
    resume : bool
        Replay the recorded evaluations of ``folder`` and continue (also with a larger
        budget: the first generations are the same).
    command : str
        Recorded in the gains file.
    progress : callable, optional
        ``progress(evaluations, total, best)`` per generation.

    Raises
    ------
    TuningSetupError
        A budget below :data:`MIN_BUDGET`; ``folder`` holding another tuning, or one without
        ``resume``.
    """
    if not (isinstance(budget, (int, np.integer)) and budget >= MIN_BUDGET):
        raise TuningSetupError(f"--tune {budget!r}: expected at least {MIN_BUDGET} (one "
                               f"generation of the optimizer's {POPULATION} candidates)")
    ledger = _Ledger(Path(folder), _identity(problem, seed), resume)

    def cost(Z):
        Z = np.asarray(Z, dtype=float)
        todo = [i for i, z in enumerate(Z) if tuple(map(float, z)) not in ledger.known]
        if todo:
            ledger.add(Z[todo], evaluate(problem, Z[todo]))
        return np.array([ledger.known[tuple(map(float, z))] for z in Z])

    t0 = time.perf_counter()
    found = box_search(cost, len(problem.names), budget=budget, seed=seed, progress=progress)
    out = TuningOutcome(problem=problem, z=found.z, cost=found.cost, start_cost=found.start_cost,
                        evaluations=found.evaluations, budget=int(budget), seed=int(seed),
                        wall_time=time.perf_counter() - t0,
                        file=gains_path(gains_root, problem.plant, problem.controller))
    write_benchmark_gains(out, command)
    return out


def write_benchmark_gains(outcome: TuningOutcome, command: str) -> Path:
    """Write the tuned gains of ``outcome`` (full precision: they are the gains the tuning
    flew) with their tuning record (read back by :func:`quadsmc.studies.tuning.read_record`).
    """
    from quadsmc._version import __version__
    from quadsmc.integrity import atomic_write
    from quadsmc.studies.tuning import gains_file_text

    p = outcome.problem
    record = {
        "controller": p.controller, "plant": p.plant, "procedure": "benchmark",
        "command": command, "tasks": [sc.name for sc in p.scenarios],
        "train_seed": TRAIN_SEED, "train_runs": [r for _, r in training_runs(p.seeds)],
        "budget": outcome.budget,
        "seed": outcome.seed, "evaluations": outcome.evaluations, "population": POPULATION,
        "cost": outcome.cost, "start_cost": outcome.start_cost,
        "wall_time_s": round(outcome.wall_time, 1), "box_decades": BOX_DECADES,
        "log10_multipliers": {f"{t}.{g}": round(float(z), 4) for (t, g), z in zip(p.names,
                                                                                 outcome.z)},
        "quadsmc_version": __version__}
    header = [f"Gains of {p.controller} tuned on the benchmark's {p.plant} plant "
              f"(tasks {', '.join(record['tasks'])}).",
              f"Produced by: {command}" if command else "Produced by quadsmc benchmark --tune.",
              "Procedure: quadsmc.studies.benchmark_tuning, docs/leaderboard.md; flown by "
              "quadsmc benchmark --gains benchmark-tuned."]
    text = gains_file_text(header, record, p.tables(outcome.z))
    return atomic_write(outcome.file, lambda tmp: tmp.write_text(text))


def benchmark_gains(root, plant: str, controller: str) -> dict:
    """The ``[controller]`` tables of a gains file written by :func:`write_benchmark_gains`.

    Raises
    ------
    TuningSetupError
        The file is missing or unreadable.
    """
    import tomllib

    path = gains_path(root, plant, controller)
    if not path.exists():
        raise TuningSetupError(f"--gains benchmark-tuned: {path} is missing; expected the gains "
                               f"of {controller!r} on {plant} written by quadsmc benchmark "
                               "--tune (same --out, or --tuned-gains DIR)")
    try:
        tables = tomllib.loads(path.read_text()).get("controller")
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise TuningSetupError(f"--gains benchmark-tuned: {path}: cannot read ({exc})") from None
    if not isinstance(tables, dict) or not tables:
        raise TuningSetupError(f"--gains benchmark-tuned: {path}: no [controller] tables; "
                               "expected a file written by quadsmc benchmark --tune")
    return tables
