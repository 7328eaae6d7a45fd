"""The robust-control benchmark: standard tasks × controllers × plants × seeds, one leaderboard.

- **Tasks** are scenario files in ``quadsmc/scenarios/benchmark/`` (also ``scenarios/benchmark/``
  in the repository; :data:`TASKS`), each with a description of what it stresses
  (``docs/benchmark.md``). A path to any other scenario file is a task too.
- **Plants**: ``quadsmc`` (ours, ``rotors`` mode with motor lag) and RotorPy's ``hummingbird``
  and ``crazyflie`` (``[rotorpy] fly``; the scenario's vehicle is replaced by RotorPy's).
- **Cells**: each (task, plant) is one Monte Carlo campaign of :mod:`quadsmc.studies.campaign` over
  the controllers that can fly it, ``seeds`` runs each (a 20 % uniform parameter draw,
  sensor noise, wind gusts and fault directions from each run's streams), in
  ``OUT/cells/<task>/<plant>/`` — resumable and deterministic as every campaign is, on one
  Dask cluster for the whole benchmark (``scheduler``: an existing one).
- **Leaderboard** (:func:`leaderboard`): per (task, plant, controller) the position RMSE
  (``pos_rmse``, √(rmse_x² + rmse_y² + rmse_z²), m) and the peak position error after 2 s
  (``pos_peak``, the largest of the three axes' ``peak_after_2s``, m) — their median and p95
  over the runs that did not fail — and ``failures``: runs that diverged (SPEC §11) or whose
  ``pos_peak`` exceeds :data:`FAIL_BOUND`.
- **Score** (:func:`score`): per controller and plant, the median over tasks of its median
  position RMSE divided by the reference controller's (``se3`` when it is in the table, else
  the first), over the tasks both flew with at most half their runs failed; the number of
  tasks it failed (more than half the runs) and could not fly are counted beside it. It
  never replaces the per-task tables.

Examples
--------
>>> sorted(TASKS)[:3]
['circle-fast', 'circle-slow', 'force']
>>> sc = load_task("step", "quadsmc", quick=True)
>>> sc.simulation.duration
5.0
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import time
import tomllib
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from quadsmc.integrity import move_files, new_run_id, temporary
from quadsmc.scenario.files import Scenario, ScenarioError, scenario_from_dict

__all__ = [
    "DEFAULT_CONTROLLERS",
    "FAIL_BOUND",
    "GAINS",
    "PLANTS",
    "QUICK_DURATION",
    "REFERENCE_CONTROLLER",
    "TASKS",
    "BenchmarkError",
    "BenchmarkResult",
    "leaderboard",
    "load_task",
    "plan_cells",
    "random_primitives",
    "run_benchmark",
    "score",
]

#: Plants a task can be flown on.
PLANTS = ("quadsmc", "hummingbird", "crazyflie")
#: Every registered whole-vehicle controller, the paper's pairings and INDI under two
#: position laws (the default ``--controllers``).
DEFAULT_CONTROLLERS = ("pid", "se3", "l1-se3", "nn-bftsmc+nn-fismc", "nn-bftsmc+fsmc",
                       "nn-bftsmc+rise", "nn-pd-smc+nn-fismc", "abftsmc+nn-fismc",
                       "adrc-pos+adrc", "pid-pos+indi", "nn-bftsmc+indi")
#: The score's reference when it is among the controllers.
REFERENCE_CONTROLLER = "se3"
#: A run whose position error exceeds this on some axis after its first 2 s has failed, m.
FAIL_BOUND = 1.0
#: ``--gains``: ``auto``, every controller on the vehicle-scaled rule of
#: :mod:`quadsmc.model.autogains`; ``tuned``, each on its shipped file ``quadsmc/gains/<part>.toml``
#: (the same tuner, budget and seed for every controller, docs/tuning.md) over that base.
GAINS = ("auto", "tuned")
#: Task length with ``quick``, s (fault times scaled alike).
QUICK_DURATION = 5.0
_CONCURRENT_CELLS = 4   # campaigns in flight at once on the shared cluster
_RANDOM_SEGMENT = 5.0   # s per random primitive
_RANDOM_RANGE = 2.0     # ± per axis: position (m, around the start), velocity, acceleration


def _task_dir():
    return resources.files("quadsmc").joinpath("scenarios", "benchmark")


#: The shipped tasks, by name.
TASKS = tuple(sorted(p.name[:-5] for p in _task_dir().iterdir() if p.name.endswith(".toml")))


class BenchmarkError(ValueError):
    """Bad benchmark input: the message names the task, plant or controller and why."""


def random_primitives(seed: int, duration: float, start, segment: float = _RANDOM_SEGMENT,
                      spread: float = _RANDOM_RANGE) -> dict[str, str]:
    """Seeded minimum-jerk motion primitives as reference expressions for x, y, z.

    Every ``segment`` seconds a new goal (position ``start ± spread`` per axis, velocity and
    acceleration each uniform in ``±spread``) is joined to the last by the quintic that
    matches position, velocity and acceleration at both ends (the minimum-jerk curve between
    two such states); the first starts at rest at ``start``. Returned as piecewise
    expressions of :mod:`quadsmc.scenario.expressions` (``step`` windows), so the derivatives are exact.

    Examples
    --------
    >>> r = random_primitives(0, 10.0, [0.0, 0.0, 2.0])
    >>> sorted(r)
    ['x', 'y', 'z']
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7]))
    n = max(1, math.ceil(duration / segment - 1e-9))
    T = segment
    A = np.array([[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 2, 0, 0, 0],
                  [1, T, T**2, T**3, T**4, T**5], [0, 1, 2 * T, 3 * T**2, 4 * T**3, 5 * T**4],
                  [0, 0, 2, 6 * T, 12 * T**2, 20 * T**3]], float)
    out = {}
    for axis, p0 in zip("xyz", start):
        state = np.array([float(p0), 0.0, 0.0])
        terms = []
        for k in range(n):
            goal = np.array([float(p0), 0.0, 0.0]) + rng.uniform(-spread, spread, 3)
            c = np.linalg.solve(A, np.concatenate([state, goal]))
            t0, s = k * T, f"(t-{k * T:.17g})"
            poly = "+".join(f"({ci:.17g})*{s}**{i}" for i, ci in enumerate(c))
            window = f"step(t-{t0:.17g})" + (f"-step(t-{t0 + T:.17g})" if k < n - 1 else "")
            terms.append(f"({poly})*({window})")
            state = goal
        out[axis] = "+".join(terms)
    return out


def _read(task: str) -> tuple[dict, str]:
    if task in TASKS:
        path = _task_dir().joinpath(f"{task}.toml")
        return tomllib.loads(path.read_text()), f"task {task!r}"
    p = Path(task)
    if p.suffix == ".toml" and p.exists():
        try:
            return tomllib.loads(p.read_text()), f"task {str(p)!r}"
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise BenchmarkError(f"--tasks {task}: cannot read ({exc})") from None
    raise BenchmarkError(f"--tasks {task!r}: unknown task; expected one of {', '.join(TASKS)} "
                         "or a scenario file (.toml)")


def load_task(task: str, plant: str, *, quick: bool = False,
              rotorpy_engine: str = "compiled") -> Scenario:
    """The scenario of ``task`` as flown on ``plant``.

    ``quick`` shortens it to :data:`QUICK_DURATION` with its fault times scaled alike. The
    ``random`` task gets its references from :func:`random_primitives` (seeded by
    ``[simulation] seed``). On a RotorPy plant ``[rotorpy] vehicle`` is set, ``fly`` on and
    ``engine`` = ``rotorpy_engine`` (the benchmark flies RotorPy's compiled port,
    docs/rotorpy.md "Engines").

    Raises
    ------
    BenchmarkError
        Unknown task or plant; a task the plant cannot fly (names which and why).
    """
    if plant not in PLANTS:
        raise BenchmarkError(f"--plants {plant!r}: unknown plant; expected one of {', '.join(PLANTS)}")
    data, what = _read(task)
    data = dict(data)
    data.pop("include", None)
    sim = dict(data.get("simulation", {}))
    if quick and sim.get("duration", QUICK_DURATION) > QUICK_DURATION:
        k = QUICK_DURATION / sim["duration"]
        sim["duration"] = QUICK_DURATION
        faults = dict(data.get("faults", {}))
        for key in ("payload_t", "motor_loss_t"):
            if key in faults:
                faults[key] = faults[key] * k
        if faults:
            data["faults"] = faults
    data["simulation"] = sim
    if data.get("name") == "random":
        start = (data.get("initial", {}).get("state") or [0.0] * 12)[:3]
        data["reference"] = {**data.get("reference", {}),
                             **random_primitives(sim.get("seed", 0), sim["duration"], start)}
    if plant != "quadsmc":
        additive = [c for c in ("x", "y", "z", "phi", "theta", "psi")
                    if data.get("disturbance", {}).get(c) is not None]
        if additive:
            raise BenchmarkError(
                f"{what} on {plant}: cannot be flown — its additive disturbances on "
                f"{', '.join(additive)} act on the SPEC §2 model only (RotorPy's disturbance is "
                "its wind: use [disturbance] wind and [rotorpy] wind)")
        data["rotorpy"] = {**data.get("rotorpy", {}), "vehicle": plant, "fly": True,
                           "engine": rotorpy_engine}
    try:
        return scenario_from_dict(data, source=what)
    except ScenarioError as exc:
        raise BenchmarkError(str(exc)) from None


@dataclasses.dataclass(frozen=True)
class Cell:
    """One (task, plant): its scenario, the controllers that fly it and why the others cannot;
    with tuned gains, ``own`` gives each controller its scenario (its gains in ``[controller]``)."""

    task: str
    plant: str
    scenario: Scenario
    controllers: tuple
    cannot: dict
    own: dict = dataclasses.field(default_factory=dict)

    @property
    def name(self) -> str:
        return f"{self.task}/{self.plant}"

    def campaigns(self, out: Path) -> list[tuple[tuple, Scenario, Path]]:
        """``(controllers, scenario, folder)`` of the cell's campaigns: one for all its
        controllers, or with tuned gains one per controller (``OUT/cells-tuned/…/<name>``);
        every campaign draws the same seeds, so the comparison stays paired."""
        if not self.own:
            return [(self.controllers, self.scenario, out / "cells" / self.task / self.plant)]
        from quadsmc.studies.campaign import _slug

        return [((c,), self.own[c], out / "cells-tuned" / self.task / self.plant / _slug(c))
                for c in self.controllers]


def _with_tuned_gains(sc: Scenario, controller: str) -> Scenario:
    """``sc`` flown by ``controller`` on its tuned gains (:data:`GAINS`)."""
    from quadsmc.studies.paper_setup import tuned_gains

    if ":" in controller:
        raise BenchmarkError(f"--gains tuned: {controller!r} is a user's class, which has no "
                             "tuned gains file; expected registered names (or fly it with "
                             "--gains auto)")
    try:
        if "+" in controller:
            pos, att = controller.split("+")
            upd = {"gains": {}, "position": tuned_gains(pos, "position")[0],
                   "attitude": tuned_gains(att, "attitude")[0]}
        else:
            upd = {"gains": tuned_gains(controller, "gains")[0], "position": {}, "attitude": {}}
    except ValueError as exc:
        raise BenchmarkError(str(exc)) from None
    return sc.model_copy(update={"controller": sc.controller.model_copy(
        update={"name": controller, **upd})})


def _task_key(task: str) -> str:
    return task if task in TASKS else Path(task).stem


def plan_cells(tasks: Sequence[str], plants: Sequence[str], controllers: Sequence[str], *,
               quick: bool = False, gains: str = "auto",
               rotorpy_engine: str = "compiled") -> list[Cell]:
    """Validate every task, plant and controller and list the cells (no simulation).

    A controller that cannot fly a task (``multirate`` needs a position half) is recorded in
    :attr:`Cell.cannot` with the reason; an unknown name is an error. ``gains``: one of
    :data:`GAINS`.

    Raises
    ------
    BenchmarkError
    """
    from quadsmc.controllers.registry import ControllerSpecError
    from quadsmc.simulation.loop import build_controller

    if gains not in GAINS:
        raise BenchmarkError(f"--gains {gains!r}: expected one of {', '.join(GAINS)}")
    if not tasks or not plants or not controllers:
        raise BenchmarkError("--tasks, --plants and --controllers: expected at least one name each")
    for c in controllers:
        if c.count("+") > 1 or not c.strip():
            raise BenchmarkError(f"--controllers {c!r}: expected a name, POSITION+ATTITUDE or "
                                 "module:Class")
    cells = []
    for task in tasks:
        for plant in plants:
            sc = load_task(task, plant, quick=quick, rotorpy_engine=rotorpy_engine)
            ok, cannot, own = [], {}, {}
            for c in controllers:
                mine = own[c] = _with_tuned_gains(sc, c) if gains == "tuned" else sc
                try:
                    probe = mine.model_copy(update={"rotorpy": mine.rotorpy.model_copy(
                        update={"fly": False})})
                    build_controller(probe, c)
                except ControllerSpecError as exc:
                    raise BenchmarkError(f"--controllers {c!r}: {exc}") from None
                except (ValueError, TypeError) as exc:
                    cannot[c] = str(exc)
                    continue
                ok.append(c)
            cells.append(Cell(_task_key(task), plant, sc, tuple(ok), cannot,
                              {c: own[c] for c in ok} if gains == "tuned" else {}))
    return cells


@dataclasses.dataclass
class BenchmarkResult:
    """What :func:`run_benchmark` wrote and measured.

    Attributes
    ----------
    out : Path
    runs : pandas.DataFrame
        Per run: task, plant, controller, run, pos_rmse, pos_peak, diverged, failed.
    leaderboard : pandas.DataFrame
        Long: task, plant, controller, metric, statistic, value.
    score : pandas.DataFrame
    cannot : dict
        ``(task, plant, controller) → reason`` for the cells not flown.
    wall_time : float
        s.
    files : list of Path
    gains : str
        One of :data:`GAINS`.
    rotorpy_engine : str or None
        How the RotorPy plants were stepped (``[rotorpy] engine``); ``None`` if none was flown.
    """

    out: Path
    runs: pd.DataFrame
    leaderboard: pd.DataFrame
    score: pd.DataFrame
    cannot: dict
    wall_time: float
    files: list
    gains: str = "auto"
    rotorpy_engine: str | None = None


def _per_run(table: pd.DataFrame) -> pd.DataFrame:
    """Per-run position metrics from a campaign's long runs table."""
    wide = table.pivot_table(index=["controller", "run"], columns=["channel", "metric"],
                             values="value", aggfunc="first")

    def col(ch, m):  # a metric NaN in every run (all diverged) has no column after the pivot
        return (wide[(ch, m)].astype(float) if (ch, m) in wide.columns
                else pd.Series(np.nan, index=wide.index))

    rmse = np.sqrt(sum(col(c, "rmse") ** 2 for c in "xyz"))
    peak = np.maximum.reduce([col(c, "peak_after_2s").to_numpy() for c in "xyz"])
    div = table[table["metric"] == "diverged"].groupby(["controller", "run"])["value"].max()
    out = pd.DataFrame({"pos_rmse": rmse, "pos_peak": peak}).join(div.rename("diverged"))
    out["diverged"] = out["diverged"].fillna(0).astype(bool)
    out["failed"] = out["diverged"] | ~(out["pos_peak"] <= FAIL_BOUND)
    return out.reset_index()


def leaderboard(runs: pd.DataFrame) -> pd.DataFrame:
    """The long leaderboard of per-run results: (task, plant, controller, metric, statistic,
    value) with ``pos_rmse`` and ``pos_peak`` median and p95 over the runs that did not fail,
    and ``failures`` (count) and ``runs`` (count).

    Examples
    --------
    >>> r = pd.DataFrame({"task": "t", "plant": "p", "controller": "c", "run": [0, 1],
    ...                   "pos_rmse": [0.1, 0.3], "pos_peak": [0.2, 5.0],
    ...                   "diverged": [False, False], "failed": [False, True]})
    >>> lb = leaderboard(r)
    >>> float(lb.query("metric == 'pos_rmse' and statistic == 'median'").value.iloc[0])
    0.1
    >>> int(lb.query("metric == 'failures'").value.iloc[0])
    1
    """
    rows = []
    for (task, plant, ctrl), g in runs.groupby(["task", "plant", "controller"], sort=False):
        ok = g[~g["failed"]]
        for metric in ("pos_rmse", "pos_peak"):
            v = ok[metric].to_numpy(float)
            for stat, f in (("median", np.median), ("p95", lambda a: np.quantile(a, 0.95))):
                rows.append((task, plant, ctrl, metric, stat, float(f(v)) if v.size else math.nan))
        rows.append((task, plant, ctrl, "failures", "count", int(g["failed"].sum())))
        rows.append((task, plant, ctrl, "runs", "count", len(g)))
    return pd.DataFrame(rows, columns=["task", "plant", "controller", "metric", "statistic", "value"])


def score(board: pd.DataFrame, reference: str | None = None) -> pd.DataFrame:
    """The documented aggregate per (plant, controller) (module docstring).

    Columns: plant, controller, reference, relative_rmse (median over tasks of the ratio of
    median position RMSEs), tasks_compared, tasks_failed (more than half the runs failed),
    sorted by plant then relative_rmse.
    """
    med = board[(board.metric == "pos_rmse") & (board.statistic == "median")]
    fails = board[board.metric == "failures"].set_index(["task", "plant", "controller"])["value"]
    n = board[board.metric == "runs"].set_index(["task", "plant", "controller"])["value"]
    failed = (fails > n / 2)
    rows = []
    for plant, g in med.groupby("plant", sort=False):
        ctrls = list(dict.fromkeys(g["controller"]))
        ref = reference or (REFERENCE_CONTROLLER if REFERENCE_CONTROLLER in ctrls else ctrls[0])
        refv = g[g.controller == ref].set_index("task")["value"]
        for c in ctrls:
            mine = g[g.controller == c].set_index("task")["value"]
            ratios = [mine[t] / refv[t] for t in mine.index
                      if t in refv.index and not failed.get((t, plant, c), False)
                      and not failed.get((t, plant, ref), False) and refv[t] > 0]
            rows.append((plant, c, ref, float(np.median(ratios)) if ratios else math.nan,
                         len(ratios), int(sum(failed.get((t, plant, c), False) for t in mine.index))))
    out = pd.DataFrame(rows, columns=["plant", "controller", "reference", "relative_rmse",
                                      "tasks_compared", "tasks_failed"])
    return out.sort_values(["plant", "tasks_failed", "relative_rmse"], kind="stable",
                           ignore_index=True)


def run_benchmark(out, *, tasks: Sequence[str] = TASKS, plants: Sequence[str] = ("quadsmc",),
                  controllers: Sequence[str] = DEFAULT_CONTROLLERS, seeds: int = 10,
                  quick: bool = False, scheduler: str | None = None, workers: int | None = None,
                  resume: bool = False, gains: str = "auto", rotorpy_engine: str = "compiled",
                  progress: Callable[[str, int, int], None] | None = None) -> BenchmarkResult:
    """Fly the benchmark and write ``leaderboard.csv``, ``leaderboard.md``, ``leaderboard.html``.

    Parameters
    ----------
    out : path
        Output folder; the campaigns go in ``out/cells/<task>/<plant>/``.
    tasks, plants, controllers : sequence of str
        Names (:data:`TASKS` or scenario files, :data:`PLANTS`, registered names, pairings or
        ``module:Class``).
    seeds : int
        Runs per (task, plant, controller).
    quick : bool
        Tasks shortened to :data:`QUICK_DURATION`.
    scheduler : str, optional
        Address of a running Dask scheduler; default an embedded LocalCluster of ``workers``.
    resume : bool
        Continue the campaigns already in ``out``.
    gains : str
        :data:`GAINS`: ``auto`` (default) or ``tuned`` (each controller's shipped tuned
        gains, one campaign per controller and cell in ``out/cells-tuned/``).
    rotorpy_engine : {"compiled", "rotorpy"}
        How the RotorPy plants are stepped (``[rotorpy] engine``, docs/rotorpy.md).
    progress : callable, optional
        ``progress(cell, done, total)`` per finished chunk.

    Raises
    ------
    BenchmarkError
        Bad names, a task a plant cannot fly, ``seeds < 1``, an ``out`` holding a benchmark
        without ``resume`` (as :func:`quadsmc.studies.campaign.plan_campaign` says).
    """
    from quadsmc.report.leaderboard import write_leaderboard
    from quadsmc.studies.campaign import (
        CampaignError,
        _chunk_path,
        _dask_client,
        compile_once,
        plan_campaign,
    )

    if not (isinstance(seeds, int) and seeds >= 1):
        raise BenchmarkError(f"--seeds {seeds!r}: expected an integer >= 1")
    t0 = time.perf_counter()
    out = Path(out)
    cells = plan_cells(tasks, plants, controllers, quick=quick, gains=gains,
                       rotorpy_engine=rotorpy_engine)
    plans = []
    for cell in cells:
        for ctrls, sc, folder in cell.campaigns(out) if cell.controllers else ():
            try:
                plans.append((cell, plan_campaign(sc, ctrls, runs=seeds, out=folder, seed=0,
                                                  chunk=seeds, scheduler=scheduler or "-",
                                                  resume=resume, plots=False,
                                                  check_controllers=False)))  # plan_cells did
            except CampaignError as exc:
                raise BenchmarkError(f"{cell.name}: {exc}") from None
    def fly(cell, plan, address):
        plan = dataclasses.replace(plan, scheduler=address)
        cb = None if progress is None else (lambda d, t, f: progress(cell.name, d, t))
        per = _per_run(plan.run(progress=cb).runs)
        per.insert(0, "plant", cell.plant)
        per.insert(0, "task", cell.task)
        return per

    # What is left to fly (all of it unless resuming): its kernels are compiled once, not once
    # per worker, before the campaigns start.
    pending = [(plan.scenario, c) for _, plan in plans for c in plan.controllers
               if any(not _chunk_path(plan.out, c, k).exists() for k in range(len(plan.ranges)))]
    with _dask_client(scheduler, workers) as (client, _):
        address = scheduler or client.scheduler.address
        compile_once(client, pending)
        # The campaigns share the cluster; run side by side so that it never idles between them.
        with ThreadPoolExecutor(max_workers=_CONCURRENT_CELLS) as pool:
            tables = list(pool.map(lambda cp: fly(*cp, address), plans))
    runs = pd.concat(tables, ignore_index=True) if tables else pd.DataFrame(
        columns=["task", "plant", "controller", "run", "pos_rmse", "pos_peak", "diverged", "failed"])
    board = leaderboard(runs)
    sc = score(board) if len(board) else pd.DataFrame()
    cannot = {(c.task, c.plant, k): v for c in cells for k, v in c.cannot.items()}
    result = BenchmarkResult(out=out, runs=runs, leaderboard=board, score=sc, cannot=cannot,
                             wall_time=time.perf_counter() - t0, files=[], gains=gains,
                             rotorpy_engine=rotorpy_engine if set(plants) - {"quadsmc"} else None)
    # Staged, then moved in at once: no leaderboard without its runs.csv after a Ctrl-C.
    stage = out / f".final-{new_run_id()}"
    for old in out.glob(".final-*"):
        shutil.rmtree(old, ignore_errors=True)  # left by a process killed outright
    with temporary(stage):
        made = write_leaderboard(result, stage, quick=quick, seeds=seeds, bound=FAIL_BOUND)
        move_files(stage, out)
    result.files = [out / Path(p).relative_to(stage) for p in made]
    return result
