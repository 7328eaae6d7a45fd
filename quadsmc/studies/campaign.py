"""Monte Carlo robustness campaigns: sampling, chunking, execution on Dask, aggregation, resume.

A campaign simulates ``R`` runs of one scenario for each of several controllers and reduces
them to per-run metrics (SPEC §11) and their distribution.

- **Sampling** is declared in the scenario's ``[montecarlo]`` table (:class:`MonteCarloConfig`):
  per-parameter uncertainty factors uniform in ``[1 − Δ, 1 + Δ]`` (SPEC §10), disturbance
  amplitude and time-shift ranges per channel, initial-state perturbations; sensor noise
  comes from ``[sensors]``. Run ``i`` draws each of these from its own stream
  ``SeedSequence([seed, i, stream])``, so its numbers depend on ``(seed, i)`` only — not on
  chunking, worker count or scheduler — and every controller sees the same draws (paired
  comparison).
- **Execution**: chunks of ``C`` runs are simulated as one batch (:func:`simulate_runs`); each
  (controller, chunk) is one ``dask.distributed`` task that ships back a small table of
  per-run metrics, never trajectories. The client writes each finished chunk atomically
  under ``OUT/chunks/`` as it arrives, so a killed campaign resumes where it stopped.
- **Outputs** (:func:`run_campaign`): ``runs.csv`` (long: run, controller, channel, metric,
  value), ``summary.csv`` (:func:`summarize`), ``draws.csv`` (the sampled values per run),
  each also as ``.parquet`` beside it (:mod:`quadsmc.table_files`), ``plots/*.png`` and
  ``manifest.json``. Floats are written with 17 significant digits, so
  the files of a resumed campaign are byte-identical to an uninterrupted one.

Examples
--------
>>> from quadsmc import load_scenario
>>> sc = load_scenario("hover")
>>> d = sample_runs(sc, [0, 1], seed=3)
>>> d.x0.shape, d.scale.shape
((2, 12), (2, 6))
>>> bool(np.array_equal(sample_runs(sc, [1], seed=3).x0[0], d.x0[1]))
True
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import numbers
import os
import shutil
import time
import warnings
from dataclasses import dataclass
from collections.abc import Iterable
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from quadsmc.arguments import optional_callable, shown
from quadsmc.integrity import (IntegrityError, Ledger, before_exit, check_interrupt,
                               exit_interrupted, interrupted, move_files, new_run_id,
                               sha256_file, temporary)
from quadsmc.limits import (MAX_RUNS, MAX_TASKS, campaign_bytes, check_memory, format_size,
                     simulation_bytes)
from quadsmc.simulation.metrics import ERROR_CHANNELS, INPUT_CHANNELS, METRIC_NAMES
from quadsmc.model.plant import DISTURBANCE_CHANNELS
from quadsmc.simulation.results import METRIC_SIGNALS  # the signals the metrics read
from quadsmc._version import git_commit
from quadsmc.integrity import atomic_write
from quadsmc.scenario.files import Scenario, ScenarioError, _format_validation
from quadsmc.table_files import read_csv, write_csv, write_table
from quadsmc.model.vehicles import UNCERTAIN_FIELDS, apply_uncertainty, sample_uncertainty

__all__ = [
    "MonteCarloConfig", "CampaignError", "CampaignInterrupted", "CampaignResult", "RunDraws",
    "DEFAULT_CHUNK",
    "montecarlo_config", "run_generator", "sample_runs", "simulate_runs", "chunk_ranges",
    "quantile", "cvar", "summarize", "CampaignPlan", "plan_campaign", "run_campaign",
    "load_campaign", "compile_once",
]

#: Runs per chunk when neither ``--chunk`` nor ``montecarlo.chunk`` is given. CPU per
#: vehicle-step levels off by 125–250 members per batch (500 is no faster and needs 2.2 GB);
#: 250 keeps a 20 s, 1 kHz batch of the paper cascade at 1.3 GB peak RSS per worker and
#: splits 1000 runs evenly over 2 or 4 workers (docs/montecarlo.md, benchmarks/bench_campaign.py).
DEFAULT_CHUNK = 250

#: Independent random streams of a run, in the order of the last SeedSequence entry.
STREAMS = ("uncertainty", "disturbance", "initial", "sensors", "faults")


#: Metrics plotted when ``montecarlo.headline`` is not given.
DEFAULT_HEADLINE = ("x.rmse", "y.rmse", "z.rmse", "phi.rmse", "theta.rmse", "psi.rmse",
                    "x.settling_time", "y.settling_time", "x.overshoot", "y.overshoot",
                    "u1.chattering", "u1.effort")

_KEYS = ("run", "controller", "channel", "metric", "value")
_FORMAT = "quadsmc-montecarlo-1"
_IDENTITY = ("scenario", "seed", "runs", "chunk", "controllers")
#: Rows of :meth:`SimResult.metrics` per run, rounded up (52 today), for the memory check.
_ROWS_PER_RUN = 64
_log = logging.getLogger("quadsmc.studies.campaign")


class CampaignError(ValueError):
    """A campaign that cannot run as asked (bad options, a manifest that does not match)."""


class CampaignInterrupted(CampaignError):
    """The cluster was lost mid-campaign; the finished chunks are saved and ``--resume``
    continues (the CLI exits with status 3)."""


# -- the [montecarlo] table -------------------------------------------------------------------
class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _check_range(lo_hi, lowest=-math.inf):
    lo, hi = lo_hi
    if not (math.isfinite(lo) and math.isfinite(hi) and lowest <= lo <= hi):
        bound = "" if lowest == -math.inf else f" and low >= {lowest}"
        raise ValueError(f"expected [low, high], finite, low <= high{bound}")
    return lo_hi


class UncertaintySampling(_Strict):
    """``[montecarlo.uncertainty]``: factor of each :data:`~quadsmc.UNCERTAIN_FIELDS`
    parameter uniform in ``[1 − Δ, 1 + Δ]`` (SPEC §10).

    ``delta`` defaults to the scenario's ``[uncertainty].delta``; ``deltas`` overrides it per
    parameter (0 keeps a parameter nominal). The scenario's fixed ``mode``/``factors`` are
    replaced by the draws.
    """

    delta: float | None = Field(None, ge=0, lt=1)
    deltas: dict[str, float] = Field(default_factory=dict)

    @field_validator("deltas")
    @classmethod
    def _known(cls, v):
        for k, d in v.items():
            if k not in UNCERTAIN_FIELDS:
                raise ValueError(f"unknown parameter {k!r}; expected one of {', '.join(UNCERTAIN_FIELDS)}")
            if not 0 <= d < 1:
                raise ValueError(f"{k} = {d}: expected a number in [0, 1)")
        return v


class DisturbanceSampling(_Strict):
    """``[montecarlo.disturbance]``: per-channel amplitude factor and time shift (s), each
    uniform in ``[low, high]``: ``δ_i(t) = a_i · f_i(t + τ_i)``.

    Keys are channels ``x, y, z, phi, theta, psi`` or ``all`` (every channel not named).
    Channels not covered keep amplitude 1 and shift 0.
    """

    scale: dict[str, tuple[float, float]] = Field(default_factory=dict)
    shift: dict[str, tuple[float, float]] = Field(default_factory=dict)

    @field_validator("scale", "shift")
    @classmethod
    def _channels(cls, v, info):
        for k, r in v.items():
            if k not in (*DISTURBANCE_CHANNELS, "all"):
                raise ValueError(f"unknown channel {k!r}; expected one of "
                                 f"{', '.join(DISTURBANCE_CHANNELS)} or all")
            try:
                _check_range(r, 0.0 if info.field_name == "scale" else -math.inf)
            except ValueError as exc:
                raise ValueError(f"{k} = {list(r)}: {exc}") from None
        return v

    @property
    def active(self) -> bool:
        return bool(self.scale or self.shift)

    def bounds(self, which: str) -> tuple[np.ndarray, np.ndarray]:
        """Low and high per channel, arrays of shape (6,)."""
        table = getattr(self, which)
        neutral = (1.0, 1.0) if which == "scale" else (0.0, 0.0)
        rows = [table.get(ch, table.get("all", neutral)) for ch in DISTURBANCE_CHANNELS]
        return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])


class InitialSampling(_Strict):
    """``[montecarlo.initial]``: perturbation of ``[initial].state`` per entry (SPEC §1 order),
    normal with ``std`` or uniform with ``half_width`` (one of them)."""

    std: list[float] | None = None
    half_width: list[float] | None = None

    @field_validator("std", "half_width")
    @classmethod
    def _twelve(cls, v):
        if v is not None and (len(v) != 12 or not all(math.isfinite(s) and s >= 0 for s in v)):
            raise ValueError("expected 12 finite numbers >= 0, in the order of the state")
        return v

    @model_validator(mode="after")
    def _one(self):
        if self.std is not None and self.half_width is not None:
            raise ValueError("std and half_width both given; expected one of them")
        return self


class MonteCarloConfig(_Strict):
    """The ``[montecarlo]`` table of a scenario. Unknown keys are errors.

    Attributes
    ----------
    runs : int, optional
        Default number of runs (``--runs`` overrides).
    seed : int, optional
        Default campaign seed (``--seed`` overrides); else ``[simulation].seed``.
    chunk : int, optional
        Default runs per chunk (``--chunk`` overrides); else :data:`DEFAULT_CHUNK`.
    headline : list of str
        ``channel.metric`` names drawn in ``plots/``.
    uncertainty, disturbance, initial
        :class:`UncertaintySampling`, :class:`DisturbanceSampling`, :class:`InitialSampling`.
    """

    runs: int | None = Field(None, ge=1)
    seed: int | None = Field(None, ge=0)
    chunk: int | None = Field(None, ge=1)
    headline: list[str] = Field(default_factory=lambda: list(DEFAULT_HEADLINE))
    uncertainty: UncertaintySampling = UncertaintySampling()
    disturbance: DisturbanceSampling = DisturbanceSampling()
    initial: InitialSampling = InitialSampling()

    @field_validator("headline")
    @classmethod
    def _metric_names(cls, v):
        channels = (*ERROR_CHANNELS, *INPUT_CHANNELS, "all")
        for name in v:
            ch, _, metric = name.partition(".")
            if ch not in channels or metric not in METRIC_NAMES:
                raise ValueError(f"{name!r}: expected 'channel.metric' with channel in "
                                 f"{', '.join(channels)} and metric in {', '.join(METRIC_NAMES)}")
        return v


class _Wrapper(_Strict):
    montecarlo: MonteCarloConfig


def montecarlo_config(scenario: Scenario) -> MonteCarloConfig:
    """Validate the scenario's ``[montecarlo]`` table.

    Raises
    ------
    ScenarioError
        Naming each bad field as ``montecarlo.<field>``, its value and what was expected.

    Examples
    --------
    >>> from quadsmc import load_scenario
    >>> sc = load_scenario("hover")
    >>> montecarlo_config(sc).initial.std is None
    True
    """
    try:
        return _Wrapper(montecarlo=scenario.montecarlo).montecarlo
    except ValidationError as exc:
        raise ScenarioError(_format_validation(exc, scenario.name)) from None


# -- sampling ---------------------------------------------------------------------------------
def run_generator(seed: int, run: int, stream: str) -> np.random.Generator:
    """The random stream ``stream`` (one of :data:`STREAMS`) of run ``run``.

    Seeded by ``SeedSequence([seed, run, STREAMS.index(stream)])``: the draws of a run depend
    on ``(seed, run)`` only, and enabling one kind of draw never changes the others.
    """
    return np.random.default_rng(np.random.SeedSequence([seed, run, STREAMS.index(stream)]))


@dataclass(frozen=True)
class RunDraws:
    """The sampled values of a batch of runs.

    Attributes
    ----------
    runs : ndarray of int, shape (B,)
    factors : dict of str to ndarray (B,)
        True/nominal factor per :data:`~quadsmc.UNCERTAIN_FIELDS` parameter.
    scale : ndarray, shape (B, 6)
        Disturbance amplitude factor per channel ``[x, y, z, φ, θ, ψ]``.
    shift : ndarray, shape (B, 6)
        Disturbance time shift per channel, s.
    x0 : ndarray, shape (B, 12)
        Initial states.
    """

    runs: np.ndarray
    factors: dict
    scale: np.ndarray
    shift: np.ndarray
    x0: np.ndarray

    def to_frame(self) -> pd.DataFrame:
        """One row per run: ``run``, ``factor.<param>``, ``scale.<ch>``, ``shift.<ch>``, ``x0.<i>``."""
        from quadsmc.model.plant import STATE_NAMES

        cols = {"run": self.runs}
        cols.update({f"factor.{k}": v for k, v in self.factors.items()})
        cols.update({f"scale.{c}": self.scale[:, i] for i, c in enumerate(DISTURBANCE_CHANNELS)})
        cols.update({f"shift.{c}": self.shift[:, i] for i, c in enumerate(DISTURBANCE_CHANNELS)})
        cols.update({f"x0.{s}": self.x0[:, i] for i, s in enumerate(STATE_NAMES)})
        return pd.DataFrame(cols)


def sample_runs(scenario: Scenario, runs, *, seed: int,
                config: MonteCarloConfig | None = None) -> RunDraws:
    """Draw the uncertainty factors, disturbance amplitudes and shifts and initial states of
    some runs, each run from its own :func:`run_generator` streams.

    Parameters
    ----------
    scenario : Scenario
        Supplies ``[montecarlo]``, ``[uncertainty].delta`` and ``[initial].state``.
    runs : array_like of int
        Run indices (any order, any subset): row ``b`` holds the draws of run ``runs[b]``.
    seed : int
        Campaign seed.
    config : MonteCarloConfig, optional
        The validated ``[montecarlo]`` table (default: validated from ``scenario``).

    Returns
    -------
    RunDraws

    Notes
    -----
    Every run draws all 11 factors, 12 disturbance numbers and 12 initial-state numbers even
    when their ranges are degenerate, so the draws of one kind never depend on another.
    """
    cfg = config if config is not None else montecarlo_config(scenario)
    runs = np.asarray(runs, dtype=np.int64).reshape(-1)
    delta0 = cfg.uncertainty.delta if cfg.uncertainty.delta is not None else scenario.uncertainty.delta
    delta = {k: cfg.uncertainty.deltas.get(k, delta0) for k in UNCERTAIN_FIELDS}
    s_lo, s_hi = cfg.disturbance.bounds("scale")
    h_lo, h_hi = cfg.disturbance.bounds("shift")
    base = np.asarray(scenario.initial.state, dtype=float)
    ini = cfg.initial
    factors = {k: np.empty(runs.size) for k in UNCERTAIN_FIELDS}
    scale, shift, x0 = np.empty((runs.size, 6)), np.empty((runs.size, 6)), np.empty((runs.size, 12))
    for b, i in enumerate(runs):
        for k, f in sample_uncertainty(delta, 1, run_generator(seed, i, "uncertainty")).items():
            factors[k][b] = f[0]
        u = run_generator(seed, i, "disturbance").random(12)
        scale[b] = s_lo + (s_hi - s_lo) * u[:6]
        shift[b] = h_lo + (h_hi - h_lo) * u[6:]
        g = run_generator(seed, i, "initial")
        if ini.std is not None:
            x0[b] = base + np.asarray(ini.std) * g.standard_normal(12)
        else:
            hw = np.zeros(12) if ini.half_width is None else np.asarray(ini.half_width)
            x0[b] = base + hw * (2.0 * g.random(12) - 1.0)
    return RunDraws(runs=runs, factors=factors,
                    scale=scale, shift=shift, x0=x0)


class _RunNoise:
    """Sensor noise for a batch whose member ``b`` reads its run's own ``sensors`` stream.

    Stands in for the Generator :func:`~quadsmc.simulation.loop` draws measurement noise from
    (``standard_normal((B, 12))`` once per control step). Each member's stream is consumed in
    blocks of a fixed number of steps, so its values do not depend on the batch it is in.
    """

    _BLOCK = 256

    def __init__(self, seed: int, runs):
        self._gens = [run_generator(seed, int(i), "sensors") for i in runs]
        self._buf = None
        self._k = self._BLOCK

    def standard_normal(self, size):
        batch, n = size
        if batch != len(self._gens):
            raise ValueError(f"sensor noise for {len(self._gens)} runs; asked for batch = {batch}")
        if self._k == self._BLOCK:
            self._buf = np.stack([g.standard_normal((self._BLOCK, n)) for g in self._gens], axis=1)
            self._k = 0
        self._k += 1
        return self._buf[self._k - 1]


def simulate_runs(scenario: Scenario, controller: str, runs, *, seed: int,
                  config: MonteCarloConfig | None = None,
                  progress_topic: str | None = None) -> pd.DataFrame:
    """Simulate some runs of a campaign as one batch and reduce them to per-run metrics.

    This is the body of one campaign task. Only the signals the metrics read are logged
    (:data:`METRIC_SIGNALS`): memory is about ``B·N·56`` bytes for ``B`` runs of ``N`` steps.

    Parameters
    ----------
    scenario : Scenario
        The campaign's scenario (grid, vehicle, references, disturbances, sensors).
    controller : str
        Controller name, built with the scenario's gains (:func:`~quadsmc.simulation.loop.build_controller`).
    runs : array_like of int
        Run indices; their draws come from :func:`sample_runs`, sensor noise from each run's
        ``sensors`` stream.
    seed : int
        Campaign seed.
    config : MonteCarloConfig, optional
        The validated ``[montecarlo]`` table (default: validated from ``scenario``).
    progress_topic : str, optional
        Inside a Dask worker: log ``{"key", "done", "runs"}`` events on this topic every
        simulated second (``done``: runs' worth of simulated time), which the campaign's
        client turns into progress that moves within a chunk.

    Returns
    -------
    pandas.DataFrame
        Columns ``run, controller, channel, metric, value`` in the order of
        :meth:`SimResult.metrics`, runs ascending.

    Examples
    --------
    >>> from quadsmc import load_scenario
    >>> sc = load_scenario("hover")
    >>> sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"duration": 0.1})})
    >>> t = simulate_runs(sc, "pid", [4, 5], seed=0)
    >>> list(t.columns), sorted(set(t["run"]))
    (['run', 'controller', 'channel', 'metric', 'value'], [4, 5])
    """
    from quadsmc.simulation.loop import simulate

    cfg = config if config is not None else montecarlo_config(scenario)
    d = sample_runs(scenario, runs, seed=seed, config=cfg)
    params = apply_uncertainty(scenario.nominal_params(), d.factors)
    dist = scenario.disturbance.disturbance()
    if cfg.disturbance.active:
        dist = dist.with_draws(scale=d.scale, shift=d.shift)
    report = None
    if progress_topic is not None:
        from dask.distributed import get_worker

        worker, key, size = get_worker(), f"{controller}:{int(d.runs[0])}", int(d.runs.size)
        report = lambda k, n: worker.log_event(  # noqa: E731
            progress_topic, {"key": key, "done": size * k / n, "runs": size})
    fault_seeds = [(seed, int(r)) for r in d.runs]  # the "faults" stream of each run
    if scenario.rotorpy.fly:  # [rotorpy] fly: RotorPy's plant, the same draws
        from quadsmc.plants.rotorpy import simulate_rotorpy
        res = simulate_rotorpy(scenario, controller, batch=d.runs.size, factors=d.factors,
                               x0=d.x0, rng=_RunNoise(seed, d.runs),
                               log_signals=METRIC_SIGNALS, fault_seeds=fault_seeds,
                               progress=report)
    else:
        res = simulate(scenario, controller, batch=d.runs.size, params=params,
                       disturbance=dist, x0=d.x0, rng=_RunNoise(seed, d.runs),
                       log_signals=METRIC_SIGNALS, progress=report,
                       faults=scenario.faults.faults(scenario.nominal_params(), fault_seeds))
    # One member at a time: numpy's summation order along a (B, N) axis depends on the array's
    # layout and B, so batched metrics would differ in the last bits between chunk sizes.
    tables = []
    for b, run in enumerate(d.runs):
        t = res.member(b).metrics()
        t.insert(0, "run", run)
        tables.append(t)
    table = pd.concat(tables, ignore_index=True)
    table["controller"] = controller
    return table[list(_KEYS)]


def chunk_ranges(runs: int, chunk: int) -> list[range]:
    """Runs ``0 … runs−1`` cut into consecutive chunks of ``chunk`` (the last may be shorter).

    >>> chunk_ranges(5, 2)
    [range(0, 2), range(2, 4), range(4, 5)]
    """
    return [range(a, min(a + chunk, runs)) for a in range(0, runs, chunk)]


# -- aggregation ------------------------------------------------------------------------------
def quantile(values, q: float) -> float:
    """Linear-interpolation quantile (numpy's default) that keeps infinite values.

    ``numpy.quantile`` returns NaN between two infinite samples; here equal neighbours give
    their value, so a settling time that never happens shows as ``inf``. NaN is ignored.

    >>> quantile([1.0, 2.0, 3.0, 4.0], 0.5), quantile([1.0, np.inf, np.inf], 0.9)
    (2.5, inf)
    """
    x = np.sort(np.asarray(values, dtype=float)[~np.isnan(values)])
    if x.size == 0:
        return math.nan
    h = (x.size - 1) * q
    lo, hi = int(math.floor(h)), int(math.ceil(h))
    if x[lo] == x[hi]:
        return float(x[lo])
    return float(x[lo] + (h - lo) * (x[hi] - x[lo]))


def cvar(values, level: float = 0.95) -> float:
    """Conditional value at risk of the upper tail: the mean of the worst ``1 − level``.

    Every SPEC §11 metric is larger-is-worse, so the worst tail is the largest values: the
    mean of the ``ceil((1 − level)·n)`` largest of the ``n`` non-NaN values.

    >>> cvar(np.arange(1.0, 101.0))  # mean of 96 … 100
    98.0
    """
    x = np.sort(np.asarray(values, dtype=float)[~np.isnan(values)])
    if x.size == 0:
        return math.nan
    k = max(1, math.ceil(round((1.0 - level) * x.size, 9)))
    return float(np.mean(x[-k:]))


def summarize(runs: pd.DataFrame) -> pd.DataFrame:
    """Statistics of each controller, channel and metric over the runs.

    Columns ``controller, channel, metric, n, mean, std, p5, p50, p95, cvar95, failure_rate``.
    ``n`` counts the non-NaN values the statistics use (a diverged run's performance metrics
    are NaN); ``std`` is the sample standard deviation (ddof = 1); quantiles by :func:`quantile`;
    ``cvar95`` by :func:`cvar`; ``failure_rate`` is the controller's fraction of diverged runs
    (the same on each of its rows). Infinite values (settling never happens) are kept, so
    they show in ``mean`` and the upper quantiles. Rows keep the input's order of appearance.
    """
    div = runs[runs["metric"] == "diverged"].groupby("controller", sort=False)["value"].mean()
    rows = []
    for (ctrl, ch, metric), g in runs.groupby(["controller", "channel", "metric"], sort=False):
        v = g["value"].to_numpy(dtype=float)
        v = v[~np.isnan(v)]
        with np.errstate(invalid="ignore"):
            rows.append({"controller": ctrl, "channel": ch, "metric": metric, "n": v.size,
                         "mean": float(np.mean(v)) if v.size else math.nan,
                         "std": float(np.std(v, ddof=1)) if v.size > 1 else math.nan,
                         "p5": quantile(v, 0.05), "p50": quantile(v, 0.5),
                         "p95": quantile(v, 0.95), "cvar95": cvar(v, 0.95),
                         "failure_rate": float(div.get(ctrl, math.nan))})
    return pd.DataFrame(rows)


# -- files ------------------------------------------------------------------------------------
def _slug(name: str) -> str:
    return name.replace("+", "_").replace(":", "_").replace("/", "_")


def _chunk_path(out: Path, controller: str, k: int) -> Path:
    return out / "chunks" / _slug(controller) / f"chunk-{k:05d}.csv"




def _failures(table: pd.DataFrame) -> int:
    return int(table.loc[table["metric"] == "diverged", "value"].sum())


def _jsonable(obj):
    return json.loads(json.dumps(obj, default=str))


def _write_json(path: Path, obj) -> Path:
    return atomic_write(path, lambda p: p.write_text(json.dumps(obj, indent=2, default=str) + "\n"))


@dataclass
class CampaignResult:
    """A finished campaign: its tables, its manifest and where they are.

    Attributes
    ----------
    out : Path
        The campaign folder.
    runs : pandas.DataFrame
        Per-run metrics, columns ``run, controller, channel, metric, value``.
    summary : pandas.DataFrame
        :func:`summarize` of ``runs``.
    draws : pandas.DataFrame
        :meth:`RunDraws.to_frame` of every run.
    manifest : dict
        Scenario, seed, runs, chunking, controllers, versions, wall time.
    """

    out: Path
    runs: pd.DataFrame
    summary: pd.DataFrame
    draws: pd.DataFrame
    manifest: dict

    @property
    def failures(self) -> int:
        """Number of (run, controller) simulations that diverged."""
        return _failures(self.runs)

    @property
    def success(self) -> bool:
        """True when no run of any controller diverged."""
        return self.failures == 0

    @property
    def message(self) -> str:
        m = self.manifest
        return (f"{m['runs']} runs x {len(m['controllers'])} controller(s); "
                f"{self.failures} diverged")

    def to_pandas(self) -> pd.DataFrame:
        """The per-run metrics table."""
        return self.runs

    def plot(self, path=None, metrics=None):
        """Distribution plots of ``metrics`` (default the headline ones), one PNG each under
        ``path`` (default ``OUT/plots``); returns the written paths."""
        from quadsmc.report.distributions import plot_distributions

        heads = metrics or self.manifest.get("headline") or list(DEFAULT_HEADLINE)
        return plot_distributions(self.runs, heads, Path(path) if path else self.out / "plots",
                                  controllers=self.manifest["controllers"])


def _read_manifest(path: Path) -> dict:
    """A campaign's manifest.json as a dict, or CampaignError naming the file and the cause."""
    from quadsmc.limits import InputFileError, read_input_file

    try:
        manifest = json.loads(read_input_file(path, "manifest", limit=64 << 20))
    except (InputFileError, ValueError, RecursionError) as exc:
        raise CampaignError(f"{path}: unreadable ({exc})") from None
    if not isinstance(manifest, dict):
        raise CampaignError(f"{path}: not a quadsmc Monte Carlo manifest; expected a JSON object")
    return manifest


def load_campaign(out) -> CampaignResult:
    """Read a finished campaign folder written by :func:`run_campaign`.

    Every file the manifest lists is checked against its SHA-256 first.

    Raises
    ------
    CampaignError
        If the folder holds no finished campaign.
    quadsmc.integrity.IntegrityError
        If a file differs from its checksum in ``manifest.json`` (the message names it).
    """
    out = Path(out)
    manifest = _read_manifest(out / "manifest.json")
    if manifest.get("format") != _FORMAT or manifest.get("status") != "complete":
        raise CampaignError(f"{out}: not a finished campaign (status {manifest.get('status')!r})")
    for name, entry in manifest.get("checksums", {}).items():
        path = out / name
        if not path.is_file() or sha256_file(path) != entry["sha256"]:
            raise IntegrityError(f"{path}: {'missing' if not path.is_file() else 'checksum mismatch'}"
                                 f" (manifest.json records sha256 {entry['sha256'][:12]}…); the "
                                 "campaign folder was changed after it was written")
    return CampaignResult(out=out, runs=read_csv(out / "runs.csv"),
                          summary=read_csv(out / "summary.csv"),
                          draws=read_csv(out / "draws.csv"), manifest=manifest)


# -- execution --------------------------------------------------------------------------------
@contextlib.contextmanager
def _dask_client(scheduler: str | None, workers: int | None):
    """A client of the cluster at ``scheduler``, or of an embedded LocalCluster of
    ``workers`` single-threaded processes; yields ``(client, description)``."""
    try:
        import dask
        from dask.distributed import Client
    except ImportError:
        raise CampaignError("Monte Carlo campaigns run on dask.distributed, which is not "
                            "installed; install it with: pip install 'quadsmc[dask]'") from None
    if scheduler:
        try:
            with _quiet_distributed_logs():
                client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise CampaignError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        with _quiet_distributed_logs(), client:
            yield client, {"scheduler": scheduler, "dask_version": dask.__version__}
        return
    n = workers or os.cpu_count() or 1
    with before_exit(_stop_nannies), _embedded_cluster(n) as cluster, Client(cluster) as client:
        try:
            yield client, {"scheduler": f"LocalCluster({n} processes x 1 thread)",
                           "dask_version": dask.__version__}
        except KeyboardInterrupt:
            if interrupted():  # the cluster would close only once its workers end their chunks
                exit_interrupted()
            raise


@contextlib.contextmanager
def _embedded_cluster(n: int):
    """A LocalCluster of ``n`` single-threaded worker processes that ignore Ctrl-C."""
    from dask.distributed import LocalCluster

    _quiet_resource_tracker()
    with warnings.catch_warnings(), _workers_ignore_ctrl_c(), _quiet_distributed_logs():
        # No dashboard; the scheduler's HTTP server still takes port 8787 or says it moved.
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        # Workers ignore Ctrl-C from birth: the client stops them itself.
        try:
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.CRITICAL,
                                   preload=["quadsmc.studies.supervise"])
        except Exception:
            check_interrupt()  # a Ctrl-C during start-up can make distributed fail
            raise
    with _quiet_distributed_logs(), cluster:
        yield cluster


def _quiet_resource_tracker() -> None:
    """Start multiprocessing's resource tracker (which the spawned workers share) with its
    stderr on ``/dev/null``.

    When Ctrl-C kills the workers mid-task, the tracker finds at the end the semaphores they
    held, cleans them up and warns of each on stderr: noise after the one ``interrupted``
    line, about semaphores the run no longer needs. It still cleans them up.
    """
    from multiprocessing import resource_tracker

    if getattr(resource_tracker._resource_tracker, "_pid", None) is not None:
        return
    null, saved = os.open(os.devnull, os.O_WRONLY), os.dup(2)
    try:
        os.dup2(null, 2)
        resource_tracker.ensure_running()
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


def _stop_nannies() -> None:
    """Keep this process's Dask nannies from restarting the workers Ctrl-C is about to kill
    (a restarted worker would outlive the campaign and print its own errors)."""
    from distributed import Nanny
    from distributed.core import Status

    for nanny in list(Nanny._instances):
        nanny.status = Status.closing


#: Control steps of each flight of :func:`compile_once` (enough for a 100 Hz position loop at
#: 500 Hz to run once).
_WARM_STEPS = 10


def _warm_flight(scenario: Scenario, controller: str) -> str | None:
    """A flight of :data:`_WARM_STEPS` control steps of one member: Numba compiles (or loads
    from its cache) every kernel the campaign's own flights of ``controller`` call. The result
    is dropped; an error is returned as text, for the campaign itself to report."""
    sim = scenario.simulation
    short = scenario.model_copy(update={"simulation": sim.model_copy(
        update={"duration": _WARM_STEPS * sim.control_dt})})
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # metrics of a 20 ms flight: empty windows
            simulate_runs(short, controller, [0], seed=0)
    except Exception as exc:  # noqa: BLE001 - the campaign's own flight raises it properly
        return f"{type(exc).__name__}: {exc}"
    return None


def compile_once(client, flights) -> None:
    """Compile the kernels of ``flights`` once on the cluster instead of once per worker.

    Numba compiles a kernel in every process that first calls it; with ``cache=True`` a process
    that starts later loads the compiled code from disk (docs/speed.md). Campaigns started on a
    fresh cluster with an empty cache would have each worker compile every kernel itself, at
    the same time. This flies one short flight (:func:`_warm_flight`) per distinct
    ``(plant, controller)`` of ``flights``, those with a compiled loop
    (:func:`quadsmc.controllers.compiled.compiled_form`, the longest to compile) first, each
    handed to the next free worker, and returns when all are done: each kernel is then
    compiled once, and every other worker loads it from the cache. With a warm cache the
    flights only load what the campaigns would load anyway. A flight that fails is left to the
    campaign to report; a lost worker or cluster ends the warm-up (the campaigns report it).

    Parameters
    ----------
    client : distributed.Client
    flights : iterable of (Scenario, str)
        Scenarios and controller names about to be flown.

    Examples
    --------
    >>> compile_once(None, [])   # nothing to fly: no client needed
    """
    from dask.distributed import as_completed

    from quadsmc.controllers.compiled import compiled_form
    from quadsmc.simulation.loop import build_controller

    first: dict[tuple, tuple] = {}
    for sc, c in flights:
        first.setdefault((sc.rotorpy.fly, sc.rotorpy.vehicle, c), (sc, c))
    if not first:
        return

    def looped(sc, c):
        try:
            return compiled_form(build_controller(sc, c), 1) is not None
        except Exception:  # noqa: BLE001 - the flight itself reports it
            return False

    todo = sorted(first.values(), key=lambda f: not looped(*f))  # stable: given order otherwise
    # A queue of our own: a flight is handed out only when a worker is free, so the longest
    # compiles start first on different workers and the short ones fill in behind them.
    queue = iter(enumerate(todo))

    def submit():
        i, (sc, c) = next(queue)
        return client.submit(_warm_flight, sc, c, pure=False, key=f"quadsmc-warm-{_slug(c)}-{i}")

    workers = max(1, len(client.scheduler_info().get("workers", {})))
    flying = as_completed([submit() for _ in range(min(workers, len(todo)))])
    for fut in flying:
        if fut.status != "finished":  # a lost worker or cluster (a flight's own error is text)
            return
        with contextlib.suppress(StopIteration):
            flying.add(submit())


@contextlib.contextmanager
def _workers_ignore_ctrl_c():
    """Spawn worker processes that ignore Ctrl-C from their first instruction.

    A terminal sends Ctrl-C to the whole process group, and each Dask worker would print its
    tracebacks; the client stops them itself. A process started with SIGINT ignored keeps
    ignoring it (Python installs its handler only over the default), so the workers are
    spawned through ``/bin/sh -c "trap '' INT; exec python …"``; this process keeps its own
    handler, so no Ctrl-C meant for it is lost. A worker the nanny restarts later is covered
    by :func:`quadsmc.studies.supervise.dask_setup`. docs/reliability.md.
    """
    import multiprocessing
    import shlex
    import stat
    import tempfile
    from multiprocessing import spawn

    if not os.path.exists("/bin/sh"):
        yield
        return
    previous = spawn.get_executable()
    with tempfile.TemporaryDirectory(prefix="quadsmc-") as tmp, temporary(tmp):
        launcher = Path(tmp) / "python"
        python = shlex.quote(os.fsdecode(previous))
        launcher.write_text(f"#!/bin/sh\ntrap '' INT\nexec {python} \"$@\"\n")
        launcher.chmod(stat.S_IRWXU)
        multiprocessing.set_executable(str(launcher))
        try:
            yield
        finally:
            multiprocessing.set_executable(previous)


@contextlib.contextmanager
def _quiet_distributed_logs():
    """Silence distributed's own log while the campaign holds a client: a lost scheduler or
    worker is reported once, by :class:`CampaignInterrupted`, not as logged tracebacks."""
    loggers = [logging.getLogger(n) for n in ["distributed", "tornado", "asyncio", *(
        n for n in logging.root.manager.loggerDict if n.startswith("distributed."))]]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def _check_manifest(stored: dict, current: dict, path: Path):
    if stored.get("format") != _FORMAT:
        raise CampaignError(f"{path}: not a quadsmc Monte Carlo manifest; expected format {_FORMAT!r}")
    differ = [k for k in _IDENTITY if stored.get(k) != current[k]]
    if differ:
        shown = "; ".join(f"{k}: stored {_brief(stored.get(k))}, now {_brief(current[k])}"
                          for k in differ)
        raise CampaignError(f"--resume: {path} is a different campaign ({shown}); expected the "
                            "same scenario, seed, runs, chunk and controllers")


def _brief(v) -> str:
    s = json.dumps(v, default=str)
    return s if len(s) <= 60 else s[:57] + "..."


@dataclass(frozen=True)
class CampaignPlan:
    """A validated campaign, ready to :meth:`run`; build with :func:`plan_campaign`.

    Attributes
    ----------
    scenario : Scenario
    config : MonteCarloConfig
    controllers : tuple of str
    runs, seed, chunk : int
    out : Path
    scheduler : str or None
    workers : int or None
    stored : dict or None
        The manifest being resumed.
    plots : bool
        Draw ``plots/`` after the run (the benchmark, which draws its own figures, does not).
    """

    scenario: Scenario
    config: MonteCarloConfig
    controllers: tuple
    runs: int
    seed: int
    chunk: int
    out: Path
    scheduler: str | None
    workers: int | None
    stored: dict | None
    plots: bool = True

    @property
    def ranges(self) -> list[range]:
        return chunk_ranges(self.runs, self.chunk)

    def manifest(self) -> dict:
        """The manifest's identity and provenance (before the run adds cluster and timing)."""
        from quadsmc._version import __version__

        return _jsonable({
            "format": _FORMAT, "status": "running", "scenario": self.scenario.to_dict(),
            "seed": self.seed, "runs": self.runs, "chunk": self.chunk,
            "n_chunks": len(self.ranges), "controllers": list(self.controllers),
            "headline": self.config.headline, "quadsmc_version": __version__,
            "git_commit": git_commit(), "numpy_version": np.__version__,
        })

    def run(self, progress: Callable[[int, int, int], None] | None = None) -> CampaignResult:
        """Simulate the chunks not yet on disk, then write the tables, plots and manifest.

        ``progress(done, total, failures)`` is called every simulated second of each
        running chunk (``done`` then counts the runs' worth simulated, a float) and after
        each chunk; counts are
        simulations (run × controller).

        Raises
        ------
        CampaignError
            dask.distributed missing, or the scheduler unreachable.
        """
        out, ranges, controllers = self.out, self.ranges, list(self.controllers)
        manifest = self.manifest()
        run_id = new_run_id()
        ledger = Ledger(out / "chunks" / "ledger.jsonl")
        t0 = time.perf_counter()
        tasks = [(c, k) for c in controllers for k in range(len(ranges))]
        finished, recomputed = [], []
        for ck in tasks:
            path = _chunk_path(out, *ck)
            if not path.exists():
                continue
            why = ledger.check(path) or _chunk_problem(path, ck[0], ranges[ck[1]])
            if why is None:
                finished.append(ck)
            else:
                recomputed.append(path.relative_to(out).as_posix())
                _log.warning("%s: %s; recomputing it", path, why)
        todo = [ck for ck in tasks if ck not in finished]
        total = self.runs * len(controllers)
        done = sum(len(ranges[k]) for _, k in finished)
        failures = sum(_failures(read_csv(_chunk_path(out, *ck))) for ck in finished)
        if progress is not None:
            progress(done, total, failures)
        if todo:
            with _dask_client(self.scheduler, self.workers) as (client, cluster_info):
                manifest.update(cluster_info)
                _write_json(out / "manifest.json", manifest)
                import dask.base

                # Keys unique per campaign folder: campaigns may share one cluster at once.
                tag = dask.base.tokenize(str(out.resolve()))[:10]
                running: dict[str, float] = {}  # chunk → runs' worth simulated so far
                landed: set[str] = set()  # late events of a finished chunk are ignored
                topic = f"quadsmc-progress-{os.getpid()}-{id(self)}" if progress else None
                if topic is not None:
                    def moved(event):
                        msg = event[1]
                        if msg["key"] in landed:
                            return
                        running[msg["key"]] = msg["done"]
                        progress(done + sum(running.values()), total, failures)
                    client.subscribe_topic(topic, moved)

                def submit(c, k, again=""):
                    return client.submit(simulate_runs, self.scenario, c, list(ranges[k]),
                                         seed=self.seed, config=self.config, pure=False,
                                         progress_topic=topic,
                                         key=f"quadsmc-mc-{_slug(c)}-{k}-{tag}{again}")

                futures = {submit(c, k): (c, k) for c, k in todo}
                for c, k, table in self._collect(client, futures, len(tasks), submit):
                    ledger.append(write_csv(_chunk_path(out, c, k), table), run=run_id)
                    landed.add(f"{c}:{ranges[k][0]}")
                    running.pop(f"{c}:{ranges[k][0]}", None)
                    done += len(ranges[k])
                    failures += _failures(table)
                    if progress is not None:
                        progress(done, total, failures)
                if topic is not None:
                    client.unsubscribe_topic(topic)
        else:
            manifest.update({k: (self.stored or {}).get(k) for k in ("scheduler", "dask_version")})

        # Rows: controllers in the order given, runs ascending, each run's rows in metrics() order.
        table = pd.concat([read_csv(_chunk_path(out, *ck)) for ck in tasks], ignore_index=True)
        rank = table["controller"].map({c: j for j, c in enumerate(controllers)}).to_numpy()
        table = table.iloc[np.lexsort((table["run"].to_numpy(), rank))].reset_index(drop=True)
        draws = sample_runs(self.scenario, np.arange(self.runs), seed=self.seed,
                            config=self.config).to_frame()
        # The tables and plots are made in a hidden stage and moved in with the manifest that
        # says "complete", Ctrl-C held back for the move: no runs.csv of a campaign that
        # did not finish.
        for old in out.glob(".final-*"):
            shutil.rmtree(old, ignore_errors=True)  # left by a process killed outright
        stage = out / f".final-{run_id}"
        with temporary(stage):
            stage.mkdir()
            for name, df in (("runs", table), ("summary", summarize(table)), ("draws", draws)):
                write_table(stage / f"{name}.csv", df)  # and NAME.parquet beside it
            result = CampaignResult(out=out, runs=read_csv(stage / "runs.csv"),
                                    summary=read_csv(stage / "summary.csv"), draws=draws,
                                    manifest=manifest)
            if self.plots:
                result.plot(stage / "plots")
            made = {"/".join(p.relative_to(stage).parts): run_id
                    for p in [*(stage / f"{n}.{ext}" for n in ("runs", "summary", "draws")
                                for ext in ("csv", "parquet")),
                              *sorted((stage / "plots").glob("*.png"))]}
            checksums = {name: {"sha256": sha256_file(stage / name), "run": made[name]}
                         for name in made}
            ours = {_chunk_path(out, *ck).relative_to(out / "chunks").as_posix() for ck in tasks}
            for k, e in ledger.entries().items():
                if k in ours:
                    checksums[f"chunks/{k}"] = {"sha256": sha256_file(out / "chunks" / k),
                                                "run": e["run"]}
            manifest.update(status="complete", run=run_id, resumed_chunks=len(finished),
                            recomputed_chunks=recomputed,
                            wall_time_s=round(time.perf_counter() - t0, 3),
                            failures=result.failures,
                            files=["runs.csv", "summary.csv", "draws.csv", "runs.parquet",
                                   "summary.parquet", "draws.parquet",
                                   *(["plots/"] if self.plots else []), "chunks/"],
                            checksums={name: checksums[name] for name in sorted(checksums)})
            move_files(stage, out, last=lambda: _write_json(out / "manifest.json", manifest))
        return result

    def _collect(self, client, futures: dict, n_tasks: int, submit):
        """Yield ``(controller, chunk, table)`` as tasks finish.

        A lost cluster becomes :class:`CampaignInterrupted` at once. A chunk that killed its
        worker each time it ran (distributed's ``KilledWorker``, after
        ``distributed.scheduler.allowed-failures`` retries) is set aside and the others go
        on. Distributed also blames the chunks waiting on a worker when it dies, so once the
        others are done each such chunk is tried again alone (``submit(c, k, again)``), as
        many times; one that kills its worker again becomes :class:`CampaignInterrupted`,
        named. Either way the message says how to resume.
        """
        from distributed import KilledWorker

        from quadsmc.studies.supervise import ClusterLost, lost_cluster_errors, supervised

        lost = lost_cluster_errors()
        saved = n_tasks - len(futures)
        suspects, killers = [], []

        def stop(why):
            return CampaignInterrupted(
                f"{why}; {saved} of {n_tasks} chunks are saved in {self.out / 'chunks'}; run the "
                "same command with --resume to finish the rest")

        def results(pending: dict, blamed: list):
            for fut in supervised(client, list(pending)):
                c, k = pending.pop(fut)
                try:
                    yield c, k, fut.result()
                except KilledWorker as exc:
                    blamed.append((c, k, exc.allowed_failures))
                except lost as exc:
                    raise stop(f"lost the Dask cluster ({type(exc).__name__})") from None

        try:
            for c, k, table in results(futures, suspects):
                yield c, k, table
                saved += 1
            for c, k, _ in suspects:
                for c, k, table in results({submit(c, k, "-alone"): (c, k)}, killers):
                    yield c, k, table
                    saved += 1
        except ClusterLost as exc:
            raise stop(f"lost the Dask cluster: {exc}") from None
        if killers:
            raise stop("; ".join(
                f"chunk {k} of {c} (runs {self.ranges[k][0]}-{self.ranges[k][-1]}) killed its "
                f"worker each of the {2 * (n + 1)} times it ran ({n + 1} as "
                f"distributed.scheduler.allowed-failures = {n} allows, then {n + 1} alone; out "
                "of memory? try a smaller --chunk)" for c, k, n in killers))


def _chunk_problem(path: Path, controller: str, runs: range) -> str | None:
    """Why a chunk file that matches its checksum still cannot be used, or None."""
    try:
        t = read_csv(path)
    except (OSError, ValueError, pd.errors.ParserError, UnicodeDecodeError) as exc:
        return f"unreadable ({type(exc).__name__})"
    if list(t.columns) != list(_KEYS):
        return f"columns {list(t.columns)}; expected {list(_KEYS)}"
    if set(t["controller"].astype(str)) != {controller} or set(t["run"].tolist()) != set(runs):
        return f"holds other runs or controllers than runs {runs.start}-{runs.stop - 1} of {controller}"
    return None


def _check_size(scenario: Scenario, runs: int, chunk: int, n_ctrl: int, workers: int | None):
    """Bounds of a campaign, before anything runs: tasks, client memory, worker memory."""
    chunk = min(chunk, runs)
    tasks = math.ceil(runs / chunk) * n_ctrl
    if tasks > MAX_TASKS:
        raise CampaignError(f"--runs {runs} / --chunk {chunk} x {n_ctrl} controller(s) = "
                            f"{tasks:,} tasks; expected at most {MAX_TASKS:,}: use a larger --chunk")
    check_memory(campaign_bytes(runs, n_ctrl, _ROWS_PER_RUN),
                 f"collecting the metrics of {runs:,} runs x {n_ctrl} controller(s)",
                 "use fewer --runs or controllers")
    one = simulation_bytes(scenario.simulation.n_steps, chunk, signal_bytes=4 * 8)
    procs = workers or 1
    check_memory(one * procs, f"{procs} worker(s) each simulating a chunk of {chunk} runs x "
                 f"{scenario.simulation.n_steps:,} steps ({format_size(one)} each)",
                 "use a smaller --chunk (or fewer --workers)")


def _check_folder(out: Path):
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CampaignError(f"--out {out}: cannot create it ({exc.strerror}); expected a "
                            "writable folder") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise CampaignError(f"--out {out}: not writable; expected a writable folder")


def _whole(value) -> bool:
    """An integer, and not a bool."""
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))


def plan_campaign(scenario: Scenario, controllers, *, runs: int | None = None, out,
                  seed: int | None = None, chunk: int | None = None,
                  scheduler: str | None = None, workers: int | None = None,
                  resume: bool = False, plots: bool = True,
                  check_controllers: bool = True) -> CampaignPlan:
    """Validate a campaign's options against its scenario and its folder.

    Parameters are those of :func:`run_campaign`, and ``plots`` (:attr:`CampaignPlan.plots`)
    and ``check_controllers`` (build each controller once here, so that a bad name or gains
    fail before any worker starts; False when the caller has just done so, as the benchmark).

    Raises
    ------
    CampaignError
        Bad options; ``out`` already holds a campaign and ``resume`` is false; the manifest
        to resume names another scenario, seed, runs, chunk or controllers.
    ScenarioError
        Invalid ``[montecarlo]`` table.
    ValueError
        Unknown controller name or bad gains.
    """
    from quadsmc.simulation.loop import build_controller

    if not isinstance(scenario, Scenario):
        raise CampaignError(f"scenario = {shown(scenario)}: expected a Scenario "
                            "(quadsmc.load_scenario)")
    cfg = montecarlo_config(scenario)
    if isinstance(controllers, str):
        controllers = (controllers,)
    elif isinstance(controllers, Iterable):
        controllers = tuple(controllers)
    if not isinstance(controllers, tuple) or not all(isinstance(c, str) for c in controllers):
        raise CampaignError(f"--controller = {shown(controllers)}: expected controller names")
    runs = runs if runs is not None else cfg.runs
    if seed is None:
        seed = cfg.seed if cfg.seed is not None else scenario.simulation.seed
    if not _whole(runs) or runs < 1 or runs > MAX_RUNS:
        raise CampaignError(f"--runs = {shown(runs)}: expected an integer from 1 to "
                            f"{MAX_RUNS:,} (or montecarlo.runs)")
    if not _whole(seed) or seed < 0:
        raise CampaignError(f"--seed = {shown(seed)}: expected an integer >= 0")
    if scheduler is not None and not isinstance(scheduler, str):
        raise CampaignError(f"--scheduler = {shown(scheduler)}: expected an address, "
                            "tcp://host:port")
    if workers is not None and (not _whole(workers) or workers < 1 or scheduler):
        raise CampaignError(f"--workers = {shown(workers)}: expected an integer >= 1, and only "
                            "without --scheduler (an existing cluster has its own workers)")
    if not all(controllers) or len(set(map(_slug, controllers))) != len(controllers):
        raise CampaignError(f"--controller = {','.join(controllers)!r}: expected distinct, "
                            "non-empty names")
    if not isinstance(out, (str, os.PathLike)):
        raise CampaignError(f"--out = {shown(out)}: expected a folder path")
    for name in controllers if check_controllers else ():
        build_controller(scenario, name)  # unknown names and bad gains fail here, not on a worker
    out = Path(out)
    mpath = out / "manifest.json"
    stored = None
    if mpath.exists():
        if not resume:
            raise CampaignError(f"--out {out}: already holds a campaign (manifest.json); pass "
                                "--resume to continue it, or choose another folder")
        stored = _read_manifest(mpath)
    elif any((out / "chunks").glob("*/chunk-*.csv")):
        raise CampaignError(f"--out {out}: holds chunk files but no manifest.json, so they "
                            "cannot be checked; remove them or choose another folder")
    if chunk is None:
        chunk = cfg.chunk or (stored or {}).get("chunk") or DEFAULT_CHUNK
    if not _whole(chunk) or chunk < 1:
        raise CampaignError(f"--chunk = {shown(chunk)}: expected an integer >= 1")
    _check_size(scenario, runs, chunk, len(controllers), None if scheduler else (workers or os.cpu_count() or 1))
    _check_folder(out)
    plan = CampaignPlan(scenario=scenario, config=cfg, controllers=controllers, runs=runs,
                        seed=seed, chunk=chunk, out=out, scheduler=scheduler, workers=workers,
                        stored=stored, plots=plots)
    if stored is not None:
        _check_manifest(stored, plan.manifest(), mpath)
    return plan


def run_campaign(scenario: Scenario, controllers, *, runs: int | None = None, out,
                 seed: int | None = None, chunk: int | None = None,
                 scheduler: str | None = None, workers: int | None = None,
                 resume: bool = False,
                 progress: Callable[[int, int, int], None] | None = None) -> CampaignResult:
    """Run a Monte Carlo campaign on Dask and write its results under ``out``.

    Parameters
    ----------
    scenario : Scenario
        The scenario; its ``[montecarlo]`` table declares the sampling.
    controllers : list of str
        Controller names; every one sees the same draws for run ``i``.
    runs : int, optional
        Number of runs; default ``montecarlo.runs``.
    out : path
        Campaign folder (created).
    seed : int, optional
        Campaign seed; default ``montecarlo.seed``, else ``[simulation].seed``.
    chunk : int, optional
        Runs per task (one batch); default ``montecarlo.chunk``, else the resumed manifest's,
        else :data:`DEFAULT_CHUNK`.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:port``); default an embedded
        ``LocalCluster``.
    workers : int, optional
        Worker processes of the embedded cluster (1 thread each); default one per CPU.
    resume : bool
        Continue the campaign in ``out``: finished chunks are kept, the rest are run.
    progress : callable, optional
        ``progress(done, total, failures)`` every simulated second of each running chunk and
        after each chunk; counts are simulations
        (run × controller).

    Returns
    -------
    CampaignResult

    Raises
    ------
    CampaignError, ScenarioError, ValueError
        As :func:`plan_campaign` and :meth:`CampaignPlan.run`.
    """
    optional_callable("progress", progress, "progress(done, total, failures)")
    return plan_campaign(scenario, controllers, runs=runs, out=out, seed=seed, chunk=chunk,
                         scheduler=scheduler, workers=workers, resume=resume).run(progress)
