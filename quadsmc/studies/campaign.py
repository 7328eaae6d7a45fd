"""Monte Carlo robustness campaigns: sampling, chunking, execution on Dask, aggregation, resume.

A campaign simulates ``R`` runs of one scenario for each of several controllers and reduces
them to per-run metrics (SPEC §11) and their distribution.

- **Sampling** is declared in the scenario's ``[montecarlo]`` table
  (:mod:`quadsmc.studies.montecarlo_config`): per-parameter uncertainty factors uniform in
  ``[1 − Δ, 1 + Δ]`` (SPEC §10), disturbance amplitude and time-shift ranges per channel,
  initial-state perturbations; sensor noise comes from ``[sensors]``. Run ``i`` draws each of
  these from its own stream ``SeedSequence([seed, i, stream])`` (:mod:`quadsmc.studies.draws`),
  so its numbers depend on ``(seed, i)`` only — not on chunking, worker count or scheduler —
  and every controller sees the same draws (paired comparison).
- **Execution**: chunks of ``C`` runs are simulated as one batch
  (:func:`~quadsmc.studies.draws.simulate_runs`); each (controller, chunk) is one
  ``dask.distributed`` task (:mod:`quadsmc.studies.cluster`) that ships back a small table of
  per-run metrics, never trajectories. The client writes each finished chunk atomically
  under ``OUT/chunks/`` as it arrives (:mod:`quadsmc.studies.campaign_store`), so a killed
  campaign resumes where it stopped.
- **Outputs** (:func:`run_campaign`): ``runs.csv`` (long: run, controller, channel, metric,
  value), ``summary.csv`` (:mod:`quadsmc.studies.campaign_statistics`), ``draws.csv`` (the
  sampled values per run), each also as ``.parquet`` beside it (:mod:`quadsmc.table_files`),
  ``plots/*.png`` and ``manifest.json``. Floats are written with 17 significant digits, so
  the files of a resumed campaign are byte-identical to an uninterrupted one.

This module plans and runs a campaign (:func:`plan_campaign`, :class:`CampaignPlan`,
:func:`run_campaign`) and re-exports the public names of the modules above.
"""

from __future__ import annotations

import logging
import math
import numbers
import os
import shutil
import time
from dataclasses import dataclass
from collections.abc import Iterable
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from quadsmc.arguments import optional_callable, shown
from quadsmc.integrity import Ledger, move_files, new_run_id, sha256_file, temporary
from quadsmc.limits import (MAX_RUNS, MAX_TASKS, campaign_bytes, check_memory, format_size,
                     simulation_bytes)
from quadsmc._version import git_commit
from quadsmc.scenario.files import Scenario
from quadsmc.table_files import read_csv, write_csv, write_table
from quadsmc.studies.campaign_errors import CampaignError, CampaignInterrupted
from quadsmc.studies.montecarlo_config import MonteCarloConfig, montecarlo_config
from quadsmc.studies.draws import KEYS, RunDraws, run_generator, sample_runs, simulate_runs
from quadsmc.studies.campaign_statistics import cvar, quantile, summarize
from quadsmc.studies.campaign_store import (FORMAT, CampaignResult, check_manifest, chunk_path,
                                            count_failures, jsonable, load_campaign,
                                            read_manifest, slug, write_json)
from quadsmc.studies.cluster import compile_once, dask_client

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
#: Rows of :meth:`SimResult.metrics` per run, rounded up (52 today), for the memory check.
_ROWS_PER_RUN = 64
_log = logging.getLogger("quadsmc.studies.campaign")


def chunk_ranges(runs: int, chunk: int) -> list[range]:
    """Runs ``0 … runs−1`` cut into consecutive chunks of ``chunk`` (the last may be shorter).

    >>> chunk_ranges(5, 2)
    [range(0, 2), range(2, 4), range(4, 5)]
    """
    return [range(a, min(a + chunk, runs)) for a in range(0, runs, chunk)]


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

        return jsonable({
            "format": FORMAT, "status": "running", "scenario": self.scenario.to_dict(),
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
            path = chunk_path(out, *ck)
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
        failures = sum(count_failures(read_csv(chunk_path(out, *ck))) for ck in finished)
        if progress is not None:
            progress(done, total, failures)
        if todo:
            with dask_client(self.scheduler, self.workers) as (client, cluster_info):
                manifest.update(cluster_info)
                write_json(out / "manifest.json", manifest)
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
                                         key=f"quadsmc-mc-{slug(c)}-{k}-{tag}{again}")

                futures = {submit(c, k): (c, k) for c, k in todo}
                for c, k, table in self._collect(client, futures, len(tasks), submit):
                    ledger.append(write_csv(chunk_path(out, c, k), table), run=run_id)
                    landed.add(f"{c}:{ranges[k][0]}")
                    running.pop(f"{c}:{ranges[k][0]}", None)
                    done += len(ranges[k])
                    failures += count_failures(table)
                    if progress is not None:
                        progress(done, total, failures)
                if topic is not None:
                    client.unsubscribe_topic(topic)
        else:
            manifest.update({k: (self.stored or {}).get(k) for k in ("scheduler", "dask_version")})

        # Rows: controllers in the order given, runs ascending, each run's rows in metrics() order.
        table = pd.concat([read_csv(chunk_path(out, *ck)) for ck in tasks], ignore_index=True)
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
            ours = {chunk_path(out, *ck).relative_to(out / "chunks").as_posix() for ck in tasks}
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
            move_files(stage, out, last=lambda: write_json(out / "manifest.json", manifest))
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
    if list(t.columns) != list(KEYS):
        return f"columns {list(t.columns)}; expected {list(KEYS)}"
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
    if not all(controllers) or len(set(map(slug, controllers))) != len(controllers):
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
        stored = read_manifest(mpath)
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
        check_manifest(stored, plan.manifest(), mpath)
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
