"""The random draws of a campaign's runs and the simulation of a batch of them. Run ``i``
draws each kind of value from its own stream ``SeedSequence([seed, i, stream])``
(:func:`run_generator`, :data:`STREAMS`), so its numbers depend on ``(seed, i)`` only — not
on chunking, worker count or scheduler — and every controller sees the same draws (paired
comparison): :func:`sample_runs` draws the uncertainty factors, disturbances and initial
states of some runs (:class:`RunDraws`), :class:`RunNoise` their sensor noise, and
:func:`simulate_runs`, the body of one campaign task, flies them as one batch and reduces them
to per-run metrics (columns :data:`KEYS`).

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

from dataclasses import dataclass

import numpy as np
import pandas as pd

from quadsmc.model.plant import DISTURBANCE_CHANNELS
from quadsmc.model.vehicles import UNCERTAIN_FIELDS, apply_uncertainty, sample_uncertainty
from quadsmc.scenario.files import Scenario
from quadsmc.simulation.results import METRIC_SIGNALS  # the signals the metrics read
from quadsmc.studies.montecarlo_config import MonteCarloConfig, montecarlo_config
from quadsmc.studies.streams import doubles as _doubles

__all__ = ["KEYS", "STREAMS", "RunDraws", "RunNoise", "run_generator", "sample_runs",
           "simulate_runs"]

#: Independent random streams of a run, in the order of the last SeedSequence entry.
STREAMS = ("uncertainty", "disturbance", "initial", "sensors", "faults")
#: Columns of the per-run metrics table of :func:`simulate_runs` (and of runs.csv).
KEYS = ("run", "controller", "channel", "metric", "value")
#: A generator nothing is drawn from (sample_uncertainty's validation of the deltas).
_NO_DRAWS = np.random.default_rng(0)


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
    # Generator.uniform(lo, hi) is lo + (hi - lo) * random(): the streams' doubles, compiled
    # for every run at once (quadsmc.studies.streams), in the same arithmetic.
    sample_uncertainty(delta, 0, _NO_DRAWS)  # validates the deltas
    lo = np.array([1 - delta[k] for k in UNCERTAIN_FIELDS], dtype=float)
    hi = np.array([1 + delta[k] for k in UNCERTAIN_FIELDS], dtype=float)
    f = lo + (hi - lo) * _doubles(seed, runs, STREAMS.index("uncertainty"), len(UNCERTAIN_FIELDS))
    factors = {k: np.ascontiguousarray(f[:, j]) for j, k in enumerate(UNCERTAIN_FIELDS)}
    u = _doubles(seed, runs, STREAMS.index("disturbance"), 12)
    scale = s_lo + (s_hi - s_lo) * u[:, :6]
    shift = h_lo + (h_hi - h_lo) * u[:, 6:]
    if ini.std is not None:
        x0 = np.empty((runs.size, 12))
        for b, i in enumerate(runs):
            x0[b] = base + np.asarray(ini.std) * run_generator(seed, i, "initial").standard_normal(12)
    else:
        hw = np.zeros(12) if ini.half_width is None else np.asarray(ini.half_width)
        x0 = base + hw * (2.0 * _doubles(seed, runs, STREAMS.index("initial"), 12) - 1.0)
    return RunDraws(runs=runs, factors=factors,
                    scale=scale, shift=shift, x0=x0)


class RunNoise:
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
                  progress_topic: str | None = None, reduce=None,
                  signals: tuple[str, ...] = METRIC_SIGNALS) -> pd.DataFrame:
    """Simulate some runs of a campaign as one batch and reduce them to per-run metrics.

    This is the body of one campaign task. Only the signals the metrics read are logged
    (:data:`METRIC_SIGNALS`): memory is about ``B·N·56`` bytes for ``B`` runs of ``N`` steps.

    Parameters
    ----------
    scenario : Scenario
        The campaign's scenario (grid, vehicle, references, disturbances, sensors).
    controller : str or VehicleController
        Controller name, built with the scenario's gains
        (:func:`~quadsmc.simulation.loop.build_controller`), or a controller built for the
        vehicle the scenario's plant flies (e.g. a
        :class:`~quadsmc.controllers.stack.ControllerStack` of several gain sets).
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
    reduce : callable, optional
        ``reduce(result)`` of one member's :class:`~quadsmc.simulation.results.SimResult`:
        its long table (columns ``controller, channel, metric, value``), default
        :meth:`~quadsmc.simulation.results.SimResult.metrics`; a study that reads a few
        metrics computes those only.
    signals : tuple of str
        The signals logged (default :data:`METRIC_SIGNALS`, what the metrics read; fewer
        with a ``reduce`` that reads fewer).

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
    from quadsmc.plants.choice import describe
    from quadsmc.simulation.loop import simulate

    name = controller if isinstance(controller, str) else controller.name
    cfg = config if config is not None else montecarlo_config(scenario)
    d = sample_runs(scenario, runs, seed=seed, config=cfg)
    scenario = describe(None, scenario).scenario(scenario)  # the vehicle its plant flies
    params = apply_uncertainty(scenario.nominal_params(), d.factors)
    dist = scenario.disturbance.disturbance()
    if cfg.disturbance.active:
        dist = dist.with_draws(scale=d.scale, shift=d.shift)
    report = None
    if progress_topic is not None:
        from dask.distributed import get_worker

        worker, key, size = get_worker(), f"{name}:{int(d.runs[0])}", int(d.runs.size)
        report = lambda k, n: worker.log_event(  # noqa: E731
            progress_topic, {"key": key, "done": size * k / n, "runs": size})
    fault_seeds = [(seed, int(r)) for r in d.runs]  # the "faults" stream of each run
    res = simulate(scenario, controller, batch=d.runs.size, params=params, disturbance=dist,
                   x0=d.x0, rng=RunNoise(seed, d.runs), log_signals=signals,
                   progress=report,
                   faults=scenario.faults.faults(scenario.nominal_params(), fault_seeds))
    # One member at a time: numpy's summation order along a (B, N) axis depends on the array's
    # layout and B, so batched metrics would differ in the last bits between chunk sizes.
    tables = []
    for b, run in enumerate(d.runs):
        t = res.member(b).metrics() if reduce is None else reduce(res.member(b))
        t.insert(0, "run", run)
        tables.append(t)
    table = pd.concat(tables, ignore_index=True)
    table["controller"] = name
    return table[list(KEYS)]
