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
import itertools
import math
import shutil
import threading
import time
import tomllib
import warnings
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from quadsmc.integrity import move_files, new_run_id, temporary
from quadsmc.scenario.files import Scenario, ScenarioError, scenario_from_dict
from quadsmc.studies.benchmark_runs import FAIL_BOUND, per_run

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
    "SPLITS",
    "compare",
    "score",
    "with_uncertainty",
]

#: Plants a task can be flown on.
PLANTS = ("quadsmc", "hummingbird", "crazyflie")
#: Every registered whole-vehicle controller but the two nonlinear MPCs and the learned
#: residual, the paper's pairings, INDI under two position laws and the position MPC over INDI
#: (the default ``--controllers``; the position MPC costs about 2.5 times pid-pos+indi's time
#: per run). ``mpc`` and ``l1-mpc`` solve a QP per member at 100 Hz on the Python loop, each
#: costing more than the laws here together (CHANGELOG.md); ``learned-pid`` has no tuning box
#: yet: name them to fly them.
DEFAULT_CONTROLLERS = ("pid", "se3", "l1-se3", "geo-a", "nn-bftsmc+nn-fismc", "nn-bftsmc+fsmc",
                       "nn-bftsmc+rise", "nn-pd-smc+nn-fismc", "abftsmc+nn-fismc",
                       "adrc-pos+adrc", "pid-pos+indi", "nn-bftsmc+indi", "mpc-pos+indi")
#: The score's reference when it is among the controllers.
REFERENCE_CONTROLLER = "se3"
#: ``--gains``: ``auto``, every controller on the vehicle-scaled rule of
#: :mod:`quadsmc.model.autogains`; ``tuned``, each on its shipped file ``quadsmc/gains/<part>.toml``
#: (the same tuner, budget and seed for every controller, docs/tuning.md) over that base;
#: ``benchmark-tuned``, each on the gains ``--tune`` found for it on each plant
#: (:mod:`quadsmc.studies.benchmark_tuning`, docs/leaderboard.md) over that base.
GAINS = ("auto", "tuned", "benchmark-tuned")
#: Campaign folders of the cells per gains.
_CELL_FOLDERS = {"auto": "cells", "tuned": "cells-tuned", "benchmark-tuned": "cells-benchmark-tuned"}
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
    gains: str = "auto"

    @property
    def name(self) -> str:
        return f"{self.task}/{self.plant}" + ("" if self.gains == "auto" else f" ({self.gains})")

    def campaigns(self, out: Path) -> list[tuple[tuple, Scenario, Path]]:
        """``(controllers, scenario, folder)`` of the cell's campaigns: one for all its
        controllers, or with tuned gains one per controller (``OUT/cells-tuned/…/<name>``,
        ``OUT/cells-benchmark-tuned/…/<name>``); every campaign draws the same seeds, so the
        comparison stays paired."""
        if not self.own:
            return [(self.controllers, self.scenario, out / "cells" / self.task / self.plant)]
        from quadsmc.studies.campaign_store import slug

        folder = out / _CELL_FOLDERS[self.gains] / self.task / self.plant
        return [((c,), self.own[c], folder / slug(c)) for c in self.controllers]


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


def _with_benchmark_gains(sc: Scenario, controller: str, plant: str, root) -> Scenario:
    """``sc`` flown by ``controller`` on the gains ``--tune`` wrote for it on ``plant``."""
    from quadsmc.studies.benchmark_tuning import TuningSetupError, benchmark_gains

    try:
        tables = benchmark_gains(root, plant, controller)
    except TuningSetupError as exc:
        raise BenchmarkError(str(exc)) from None
    upd = {"name": controller, **{k: tables[k] for k in ("gains", "position", "attitude")
                                  if isinstance(tables.get(k), dict)}}
    return sc.model_copy(update={"controller": sc.controller.model_copy(update=upd)})


def _task_key(task: str) -> str:
    return task if task in TASKS else Path(task).stem


def plan_cells(tasks: Sequence[str], plants: Sequence[str], controllers: Sequence[str], *,
               quick: bool = False, gains: str = "auto", rotorpy_engine: str = "compiled",
               tuned_gains=None) -> list[Cell]:
    """Validate every task, plant and controller and list the cells (no simulation).

    A controller that cannot fly a task (``multirate`` needs a position half) is recorded in
    :attr:`Cell.cannot` with the reason; an unknown name is an error. ``gains``: one of
    :data:`GAINS`; ``tuned_gains``: the folder of the ``benchmark-tuned`` gains files
    (``<plant>/<controller>.toml``).

    Raises
    ------
    BenchmarkError
    """
    from quadsmc.controllers.registry import ControllerSpecError
    from quadsmc.controllers.compiled import CompiledFormError, compiled_form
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
                if gains == "tuned":
                    mine = _with_tuned_gains(sc, c)
                elif gains == "benchmark-tuned":
                    mine = _with_benchmark_gains(sc, c, plant, tuned_gains)
                else:
                    mine = sc
                own[c] = mine
                try:
                    probe = mine.model_copy(update={"rotorpy": mine.rotorpy.model_copy(
                        update={"fly": False})})
                    compiled_form(build_controller(probe, c), 1)  # its contract, before any run
                except (ControllerSpecError, CompiledFormError) as exc:
                    raise BenchmarkError(f"--controllers {c!r}: {exc}") from None
                except (ValueError, TypeError) as exc:
                    cannot[c] = str(exc)
                    continue
                ok.append(c)
            cells.append(Cell(_task_key(task), plant, sc, tuple(ok), cannot,
                              {c: own[c] for c in ok} if gains != "auto" else {}, gains))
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
        :func:`score` with :func:`with_uncertainty`'s columns.
    cannot : dict
        ``(task, plant, controller) → reason`` for the cells not flown.
    wall_time : float
        s.
    files : list of Path
    gains : str
        One of :data:`GAINS`.
    rotorpy_engine : str or None
        How the RotorPy plants were stepped (``[rotorpy] engine``); ``None`` if none was flown.
    comparison, kendall, tuning : pandas.DataFrame or None
        With ``tune``: the ``auto`` and benchmark-tuned scores per plant and task group
        (:func:`compare`), Kendall's τ between their rankings, and the tuning of each
        controller and plant.
    tuning_setup : dict or None
        With ``tune``: the procedure (optimizer, budget, box, cost, tasks, seeds).
    tuned : BenchmarkResult or None
        With ``tune``: the benchmark-tuned leaderboard (written to ``out/benchmark-tuned/``).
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
    comparison: pd.DataFrame | None = None
    kendall: pd.DataFrame | None = None
    tuning: pd.DataFrame | None = None
    tuning_setup: dict | None = None
    tuned: "BenchmarkResult | None" = None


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
        # Without se3, the first name in alphabetical order: the same reference for every
        # board of the same controllers (auto and tuned), whatever order their runs came in.
        ref = reference or (REFERENCE_CONTROLLER if REFERENCE_CONTROLLER in ctrls
                            else sorted(ctrls)[0])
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


def _cube(runs: pd.DataFrame, plant: str):
    """``(tasks, controllers, R)`` of one plant: ``R[t, c, s]`` is the position RMSE of run ``s``
    of controller ``c`` on task ``t``, ``+inf`` where the run failed and NaN where the cell was
    not flown; runs are aligned by their index (the same draws for every controller)."""
    g = runs[runs["plant"] == plant]
    tasks = list(dict.fromkeys(g["task"]))
    ctrls = list(dict.fromkeys(g["controller"]))
    seeds = sorted(set(g["run"]))
    value = np.where(g["failed"].to_numpy(bool), np.inf, g["pos_rmse"].to_numpy(float))
    R = np.full((len(tasks), len(ctrls), len(seeds)), np.nan)
    ti = g["task"].map({t: i for i, t in enumerate(tasks)}).to_numpy()
    ci = g["controller"].map({c: i for i, c in enumerate(ctrls)}).to_numpy()
    si = g["run"].map({s: i for i, s in enumerate(seeds)}).to_numpy()
    R[ti, ci, si] = value
    return tasks, ctrls, R


def _resampled(R: np.ndarray, idx: np.ndarray, ref: int):
    """Cell medians and scores of the seed resamples ``idx`` (B, n) of ``R`` (:func:`_cube`),
    computed as :func:`leaderboard` and :func:`score` compute them: shapes (T, C, B), (C, B).

    A cell's median is over its runs that did not fail (``+inf`` where all did); a cell with
    more than half its runs failed is left out of the score, as is a task the reference failed.
    """
    X = R[:, :, idx]                                   # (T, C, B, n)
    flown = ~np.isnan(X[..., 0])
    fails = np.isinf(X).sum(axis=-1)
    failed = fails > idx.shape[-1] / 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-failed cells
        med = np.nanmedian(np.where(np.isinf(X), np.nan, X), axis=-1)
    med = np.where(flown & np.isnan(med), np.inf, med)
    ok = flown & ~failed
    refv = med[:, ref:ref + 1]
    valid = ok & ok[:, ref:ref + 1] & (refv > 0)
    with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # no task compared
        sc = np.nanmedian(np.where(valid, med / refv, np.nan), axis=0)
    return med, sc


def with_uncertainty(runs: pd.DataFrame, board: pd.DataFrame, table: pd.DataFrame, *,
                     seed: int = 0) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The leaderboard and score with their uncertainty (docs/leaderboard.md).

    - ``board`` gains rows ``pos_rmse ci95_low`` / ``ci95_high``: the paired percentile
      bootstrap interval (:func:`quadsmc.report.statistics.paired_bootstrap`, over seeds) of
      each cell's median; ``+inf`` as upper end when the cell's runs all fail in more than
      2.5 % of the resamples.
    - ``table`` (:func:`score`) gains ``relative_rmse_low`` / ``relative_rmse_high`` (the same
      resamples: every cell and the reference recomputed on the same seeds), ``p_vs_best``
      (two-sided Wilcoxon signed-rank test of the controller's log position RMSE against the
      best's, paired by task and seed over the tasks both flew, a failed run worse than any
      flight; Holm-corrected over the plant's controllers) and ``rank``
      (:func:`quadsmc.report.statistics.tiers`: controllers whose difference is not
      significant at 5 % share a rank).

    With one seed per cell the intervals are NaN (nothing to resample); the tests still run
    over the tasks.

    Examples
    --------
    >>> r = pd.DataFrame({"task": "t", "plant": "p", "controller": ["a"] * 3 + ["b"] * 3,
    ...                   "run": [0, 1, 2] * 2, "pos_rmse": [1., 2, 3, 2, 4, 6],
    ...                   "failed": False, "pos_peak": 0.1, "diverged": False})
    >>> lb = leaderboard(r)
    >>> _, s = with_uncertainty(r, lb, score(lb, reference="a"))
    >>> s[["controller", "relative_rmse", "rank"]].values.tolist()
    [['a', 1.0, 1], ['b', 2.0, 1]]
    """
    from quadsmc.report.statistics import paired_bootstrap, signed_rank_p, tiers

    board_rows, parts = [], []
    for plant, sp in table.groupby("plant", sort=False):
        tasks, ctrls, R = _cube(runs, plant)
        ref = ctrls.index(sp["reference"].iloc[0])
        n = R.shape[-1]
        if n >= 2:
            lo_c, hi_c = paired_bootstrap(lambda idx: _resampled(R, idx, ref)[0], n, seed=seed)
            lo_s, hi_s = paired_bootstrap(lambda idx: _resampled(R, idx, ref)[1], n, seed=seed)
        else:
            lo_c = hi_c = np.full(R.shape[:2], np.nan)
            lo_s = hi_s = np.full(len(ctrls), np.nan)
        for (ti, t), (ci, c) in itertools.product(enumerate(tasks), enumerate(ctrls)):
            if not np.isnan(R[ti, ci, 0]):
                board_rows += [(t, plant, c, "pos_rmse", "ci95_low", float(lo_c[ti, ci])),
                               (t, plant, c, "pos_rmse", "ci95_high", float(hi_c[ti, ci]))]
        with np.errstate(divide="ignore"):
            L = np.log(R)

        def p(c, anchor):
            a, b = L[:, ctrls.index(c)], L[:, ctrls.index(anchor)]
            both = ~np.isnan(a[:, 0]) & ~np.isnan(b[:, 0])
            return signed_rank_p(a[both].ravel(), b[both].ravel())

        rank, p_best = tiers(list(sp["controller"]), p)
        i = [ctrls.index(c) for c in sp["controller"]]
        parts.append(sp.assign(relative_rmse_low=lo_s[i], relative_rmse_high=hi_s[i],
                               p_vs_best=[p_best[c] for c in sp["controller"]],
                               rank=[rank[c] for c in sp["controller"]]))
    extra = pd.DataFrame(board_rows, columns=board.columns)
    board = pd.concat([board, extra], ignore_index=True) if board_rows else board
    table = pd.concat(parts, ignore_index=True) if parts else table
    return board, table


#: Task groups of the tuned comparison, as named in the leaderboard.
SPLITS = ("training tasks", "held-out tasks")


def compare(auto: pd.DataFrame, tuned: pd.DataFrame, train: Sequence[str],
            held: Sequence[str]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The ``auto`` and benchmark-tuned scores side by side, per plant and task group.

    ``auto`` and ``tuned`` are per-run tables (:attr:`BenchmarkResult.runs`) on the
    evaluation seeds. Each group's score is :func:`score` over that group's tasks only, with
    :func:`with_uncertainty`; each relative to the reference at the same gains.

    Returns
    -------
    comparison : pandas.DataFrame
        The score columns with ``split`` (one of :data:`SPLITS`) and ``gains``.
    kendall : pandas.DataFrame
        plant, split, controllers, tau, p: Kendall's τ-b between the two orders of the score
        tables (:func:`quadsmc.report.statistics.kendall_tau`), over the controllers in both.
    """
    from quadsmc.report.statistics import kendall_tau

    parts, taus = [], []
    for split, subset in zip(SPLITS, (train, held)):
        tables = {}
        for gains, runs in (("auto", auto), ("benchmark-tuned", tuned)):
            r = runs[runs["task"].isin(list(subset))]
            if not len(r):
                continue
            board = leaderboard(r)
            _, tables[gains] = with_uncertainty(r, board, score(board))
            parts.append(tables[gains].assign(split=split, gains=gains))
        if len(tables) < 2:
            continue
        for plant in dict.fromkeys(tables["auto"]["plant"]):
            a, t = (list(tables[g][tables[g].plant == plant]["controller"]) for g in tables)
            common = [c for c in a if c in t]
            tau, pv = kendall_tau([a.index(c) for c in common], [t.index(c) for c in common])
            taus.append((plant, split, len(common), tau, pv))
    comparison = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()
    return comparison, pd.DataFrame(taus, columns=["plant", "split", "controllers", "tau", "p"])


def _tuning_plan(cells, train, plants, controllers, *, budget, seeds, quick, rotorpy_engine,
                 out, resume):
    """Validate the tuning and list its problems, one per (plant, controller); no simulation."""
    from quadsmc.studies.benchmark_tuning import (
        MIN_BUDGET,
        POPULATION,
        TuningSetupError,
        _slug,
        tuning_problem,
    )

    if not (isinstance(budget, int) and budget >= MIN_BUDGET):
        raise BenchmarkError(f"--tune {budget!r}: expected an integer >= {MIN_BUDGET} (one "
                             f"generation of the optimizer's {POPULATION} candidates)")
    if not (isinstance(seeds, int) and seeds >= 1):
        raise BenchmarkError(f"--tune-seeds {seeds!r}: expected an integer >= 1")
    flies = {(c.task, c.plant): set(c.controllers) for c in cells}
    problems = []
    for plant in plants:
        for c in controllers:
            mine = [t for t in train if c in flies.get((_task_key(t), plant), ())]
            if not mine:
                raise BenchmarkError(f"--controllers {c!r} on {plant}: flies none of the "
                                     f"training tasks ({', '.join(train)}); expected at least one")
            folder = out / "tuning" / plant / _slug(c)
            if (folder / "tuning.json").exists() and not resume:
                raise BenchmarkError(f"{folder}: already holds a tuning; expected --resume to "
                                     "continue it, or another --out")
            scenarios = [load_task(t, plant, quick=quick, rotorpy_engine=rotorpy_engine)
                         for t in mine]
            try:
                problems.append(tuning_problem(c, plant, scenarios, seeds))
            except TuningSetupError as exc:
                raise BenchmarkError(str(exc)) from None
    return problems


def _split(tasks, tune_tasks, held_out):
    """Training and held-out tasks as given (names or files), checked disjoint by task name."""
    from quadsmc.studies.benchmark_tuning import TuningSetupError, split_tasks

    tasks = list(tasks)
    key = {_task_key(t): t for t in [*tasks, *(tune_tasks or ()), *(held_out or ())]}
    try:
        train, held = split_tasks([_task_key(t) for t in tasks],
                                  tune_tasks and [_task_key(t) for t in tune_tasks],
                                  None if held_out is None else [_task_key(t) for t in held_out])
    except TuningSetupError as exc:
        raise BenchmarkError(str(exc)) from None
    return tuple(key[t] for t in train), tuple(key[t] for t in held)


def _plan(cells, out, seeds, scheduler, resume):
    from quadsmc.studies.campaign import plan_campaign
    from quadsmc.studies.campaign_errors import CampaignError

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
    return plans


def _result(out, cells, tables, *, gains, plants, rotorpy_engine, t0) -> BenchmarkResult:
    runs = pd.concat(tables, ignore_index=True) if tables else pd.DataFrame(
        columns=["task", "plant", "controller", "run", "pos_rmse", "pos_peak", "diverged", "failed"])
    board = leaderboard(runs)
    sc = score(board) if len(board) else pd.DataFrame()
    if len(board):
        board, sc = with_uncertainty(runs, board, sc)
    cannot = {(c.task, c.plant, k): v for c in cells for k, v in c.cannot.items()}
    return BenchmarkResult(out=out, runs=runs, leaderboard=board, score=sc, cannot=cannot,
                           wall_time=time.perf_counter() - t0, files=[], gains=gains,
                           rotorpy_engine=rotorpy_engine if set(plants) - {"quadsmc"} else None)


def run_benchmark(out, *, tasks: Sequence[str] = TASKS, plants: Sequence[str] = ("quadsmc",),
                  controllers: Sequence[str] = DEFAULT_CONTROLLERS, seeds: int = 10,
                  quick: bool = False, scheduler: str | None = None, workers: int | None = None,
                  resume: bool = False, gains: str = "auto", rotorpy_engine: str = "compiled",
                  progress: Callable[[str, int, int], None] | None = None,
                  tune: int | None = None, tune_tasks: Sequence[str] | None = None,
                  held_out: Sequence[str] | None = None, tune_seeds: int | None = None,
                  tuned_gains=None, tune_progress: Callable | None = None,
                  command: str = "") -> BenchmarkResult:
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
        Continue the campaigns (and tunings) already in ``out``.
    gains : str
        :data:`GAINS`: ``auto`` (default), ``tuned`` (each controller's shipped tuned gains,
        one campaign per controller and cell in ``out/cells-tuned/``) or ``benchmark-tuned``
        (the gains ``tune`` wrote, from ``tuned_gains``; ``out/cells-benchmark-tuned/``).
    rotorpy_engine : {"compiled", "rotorpy"}
        How the RotorPy plants are stepped (``[rotorpy] engine``, docs/rotorpy.md).
    progress : callable, optional
        ``progress(cell, done, total)`` per finished chunk.
    tune : int, optional
        Tune every controller on every plant first, with this budget of candidates
        (:mod:`quadsmc.studies.benchmark_tuning`), then fly the leaderboard at ``auto`` and at
        the tuned gains side by side (``gains`` must be ``auto``).
    tune_tasks, held_out : sequence of str, optional
        Training tasks (default :data:`~quadsmc.studies.benchmark_tuning.TRAIN_TASKS` among
        ``tasks``) and held-out tasks (default the rest of ``tasks``); flown: both.
    tune_seeds : int, optional
        Training runs per training task (default
        :data:`~quadsmc.studies.benchmark_tuning.TRAIN_SEEDS`).
    tuned_gains : path, optional
        Folder of the gains files: written by ``tune``, read by ``gains="benchmark-tuned"``;
        default ``out/gains``; ``"shipped"``:
        :data:`~quadsmc.studies.benchmark_tuning.SHIPPED_GAINS`.
    tune_progress : callable, optional
        ``tune_progress(outcome)`` per finished tuning
        (:class:`~quadsmc.studies.benchmark_tuning.TuningOutcome`).
    command : str
        Recorded in the gains files.

    Raises
    ------
    BenchmarkError
        Bad names, a task a plant cannot fly, ``seeds < 1``, an ``out`` holding a benchmark
        without ``resume`` (as :func:`quadsmc.studies.campaign.plan_campaign` says); with
        ``tune``: a budget below the optimizer's minimum, a task both trained on and held
        out, a controller without tunable gains — all before anything is flown.
    """
    from quadsmc.studies.benchmark_tuning import (SHIPPED_GAINS, TRAIN_SEEDS, TuningSetupError,
                                                  evaluation_runs)
    from quadsmc.studies.campaign_store import chunk_path
    from quadsmc.studies.cluster import compile_once, dask_client

    if not (isinstance(seeds, int) and seeds >= 1):
        raise BenchmarkError(f"--seeds {seeds!r}: expected an integer >= 1")
    t0 = time.perf_counter()
    out = Path(out)
    tuned_gains = Path(tuned_gains) if tuned_gains is not None else out / "gains"
    if str(tuned_gains) == "shipped":
        if tune is not None:
            raise BenchmarkError("--tuned-gains shipped with --tune: the shipped gains are "
                                 "read, never written; expected another folder for --tune")
        tuned_gains = SHIPPED_GAINS
    if tune is not None and gains != "auto":
        raise BenchmarkError(f"--gains {gains} with --tune: --tune flies auto and the gains it "
                             "finds side by side; expected --gains auto")
    train = held = ()
    problems = []
    if tune is not None:
        tune_seeds = TRAIN_SEEDS if tune_seeds is None else tune_seeds
        try:
            evaluation_runs(seeds)
        except TuningSetupError as exc:
            raise BenchmarkError(str(exc)) from None
        train, held = _split(tasks, tune_tasks, held_out)
        tasks = list(dict.fromkeys([*train, *held]))
        cells = plan_cells(tasks, plants, controllers, quick=quick, rotorpy_engine=rotorpy_engine)
        problems = _tuning_plan(cells, train, plants, controllers, budget=tune, seeds=tune_seeds,
                                quick=quick, rotorpy_engine=rotorpy_engine, out=out,
                                resume=resume)
    else:
        cells = plan_cells(tasks, plants, controllers, quick=quick, gains=gains,
                           rotorpy_engine=rotorpy_engine, tuned_gains=tuned_gains)
    plans = _plan(cells, out, seeds, scheduler, resume)

    def fly(cell, plan, address):
        plan = dataclasses.replace(plan, scheduler=address)
        cb = None if progress is None else (lambda d, t, f: progress(cell.name, d, t))
        per = per_run(plan.run(progress=cb).runs)
        per.insert(0, "plant", cell.plant)
        per.insert(0, "task", cell.task)
        return per

    def pending(plans):
        return [(plan.scenario, c) for _, plan in plans for c in plan.controllers
                if any(not chunk_path(plan.out, c, k).exists() for k in range(len(plan.ranges)))]

    outcomes, tuned_cells, tuned_plans = [], [], []
    with dask_client(scheduler, workers) as (client, _):
        address = scheduler or client.scheduler.address
        # What is left to fly (all of it unless resuming): its kernels are compiled once, not
        # once per worker, before the campaigns start.
        compile_once(client, pending(plans) + [(sc, p.controller) for p in problems
                                               for sc in p.scenarios])
        # The campaigns share the cluster; run side by side so that it never idles between
        # them. The auto cells need no tuning: they fly while the optimizers wait on their
        # generations, and a plant's tuned cells as soon as its last tuning has ended.
        with ThreadPoolExecutor(max_workers=_CONCURRENT_CELLS) as pool:
            flying = [pool.submit(fly, *cp, address) for cp in plans]
            if problems:
                tuned_flying = []

                def plant_tuned(plant):
                    cells_p = plan_cells(tasks, [plant], controllers, quick=quick,
                                         gains="benchmark-tuned", rotorpy_engine=rotorpy_engine,
                                         tuned_gains=tuned_gains)
                    tuned_flying.extend((cp[0], pool.submit(fly, *cp, address))
                                        for cp in _plan(cells_p, out, seeds, scheduler, resume))

                outcomes = _tune_all(client, problems, budget=tune, out=out, root=tuned_gains,
                                     resume=resume, command=command, progress=tune_progress,
                                     plant_done=plant_tuned)
                tuned_cells = plan_cells(tasks, plants, controllers, quick=quick,
                                         gains="benchmark-tuned", rotorpy_engine=rotorpy_engine,
                                         tuned_gains=tuned_gains)
                order = {(c.task, c.plant): i for i, c in enumerate(tuned_cells)}
                # in the order of the cells (stable within a cell), as if planned all at once
                tuned_flying.sort(key=lambda cf: order[(cf[0].task, cf[0].plant)])
                flying += [f for _, f in tuned_flying]
            tables = [f.result() for f in flying]
    result = _result(out, cells, tables[:len(plans)], gains=gains, plants=plants,
                     rotorpy_engine=rotorpy_engine, t0=t0)
    if problems:
        tuned = _result(out / "benchmark-tuned", tuned_cells, tables[len(plans):],
                        gains="benchmark-tuned", plants=plants, rotorpy_engine=rotorpy_engine,
                        t0=t0)
        tuned.files = _write_staged(tuned, tuned.out, quick=quick, seeds=seeds,
                                    bound=FAIL_BOUND)
        result.comparison, result.kendall = compare(result.runs, tuned.runs,
                                                    [_task_key(t) for t in train],
                                                    [_task_key(t) for t in held])
        result.tuning = _tuning_table(outcomes, out)
        result.tuning_setup = _tuning_setup(tune, [_task_key(t) for t in train],
                                            [_task_key(t) for t in held], tune_seeds)
        result.tuned = tuned
    result.wall_time = time.perf_counter() - t0
    result.files = _write_staged(result, out, quick=quick, seeds=seeds, bound=FAIL_BOUND)
    return result


def _tune_all(client, problems, *, budget, out, root, resume, command, progress,
              plant_done=None):
    """Tune every problem at once on the cluster: one optimizer per (controller, plant) in
    its own thread, each generation one Dask task per training task (its candidates in one
    batch, :func:`~quadsmc.studies.benchmark_tuning.task_runs`). ``plant_done(plant)`` is
    called once the last tuning of a plant has ended."""
    from quadsmc.studies.benchmark_tuning import generation_costs, task_runs, tune_problem
    from quadsmc.studies.campaign_store import slug

    def evaluate(problem, Z):  # a generation: one batch of all its candidates per task
        tasks = range(len(problem.scenarios))
        futures = client.map(task_runs, [problem] * len(tasks), tasks, [Z] * len(tasks),
                             pure=False)
        return generation_costs(problem, Z, client.gather(futures))

    left = Counter(p.plant for p in problems)
    lock = threading.Lock()

    def one(problem):
        outcome = tune_problem(problem, evaluate, budget=budget, seed=0,
                               folder=out / "tuning" / problem.plant / slug(problem.controller),
                               gains_root=root, resume=resume, command=command)
        if progress is not None:
            progress(outcome)
        with lock:
            left[problem.plant] -= 1
            last = left[problem.plant] == 0
        if last and plant_done is not None:
            plant_done(problem.plant)
        return outcome

    # Every optimizer waits on its own generation; all of them in flight keep the workers
    # busy to the end (with fewer, the last tunings to start would run alone, a generation's
    # slowest task idling the other workers).
    with ThreadPoolExecutor(max_workers=max(1, len(problems))) as pool:
        return list(pool.map(one, problems))


def _write_staged(result, out, **kw):
    """:func:`write_leaderboard` into a staging folder, then moved in at once: no leaderboard
    without its runs.csv after a Ctrl-C."""
    from quadsmc.report.leaderboard import write_leaderboard

    stage = out / f".final-{new_run_id()}"
    for old in out.glob(".final-*"):
        shutil.rmtree(old, ignore_errors=True)  # left by a process killed outright
    with temporary(stage):
        made = write_leaderboard(result, stage, **kw)
        move_files(stage, out)
    return [out / Path(p).relative_to(stage) for p in made]


def _tuning_table(outcomes, out: Path) -> pd.DataFrame:
    rows = [(o.problem.plant, o.problem.controller, o.start_cost, o.cost, o.evaluations,
             o.budget, o.wall_time, str(o.file.relative_to(out) if o.file.is_relative_to(out)
                                       else o.file)) for o in outcomes]
    return pd.DataFrame(rows, columns=["plant", "controller", "start_cost", "cost",
                                       "evaluations", "budget", "wall_time_s", "file"])


def _tuning_setup(budget, train, held, seeds) -> dict:
    from quadsmc.studies.benchmark_tuning import (
        FAILED_RUN_COST,
        SATURATION_WEIGHT,
        SCALE_FLOOR,
        TRAIN_SEED,
        training_runs,
    )
    from quadsmc.studies.tuning import BOX_DECADES, POPULATION

    runs = [r for _, r in training_runs(seeds)]
    return {"optimizer": "SciPy differential evolution, best1bin, first candidate the auto gains",
            "budget": budget, "population": POPULATION, "box_decades": BOX_DECADES,
            "cost": (f"mean over tasks of the median over the task's training runs of position "
                     f"RMSE / s_task (the reference's RMS excursion, at least {SCALE_FLOOR:g} m; "
                     f"a failed run {FAILED_RUN_COST:g}), + {SATURATION_WEIGHT:g} × saturated "
                     "fraction (SPEC 15.2)"),
            "tasks": list(train), "held_out": list(held), "seeds": seeds, "seed": TRAIN_SEED,
            "runs": f"{runs[0]}-{runs[-1]}"}
