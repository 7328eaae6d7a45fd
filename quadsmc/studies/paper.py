"""The paper's simulation study (its §IV, SPEC §10): runs, batching, outputs.

Five pairings — the attitude/altitude comparison NN-FISMC vs FSMC vs RISE under the NN-BFTSMC
outer loop, and the position comparison NN-BFTSMC vs NN-PD-SMC vs ABFTSMC over the NN-FISMC
inner loop (:data:`PAIRINGS`, the proposed pair shared by both) — each run on the three variants
:data:`VARIANTS` as *one* batch (:func:`quadsmc.simulation.loop.simulate_scenarios`, one member per
variant), the pairings spread over a process pool; the ESO baseline ``adrc-pos+adrc``
(:data:`ESTIMATION_PAIRINGS`) runs beside them for Fig. 7 and its est_* metrics, outside the
claims and headline tables. :func:`run_study` writes, per variant,
``DIR/<variant>/``: ``fig2`` … ``fig7`` and ``trajectory3d`` (PNG and SVG), ``metrics.csv``,
``metrics.md`` and one results file per pairing (``<pairing>.nc``, float32 NetCDF-4, one
control instant in 4: the metrics are computed at the full rate first); at the top, ``claims.md``
(:mod:`quadsmc.report.claims`), ``metrics.csv`` (all variants) and ``report.html``
(:mod:`quadsmc.report.html`). ``docs/paper.md`` describes the study.

A pairing whose controllers are not registered is reported as "not available" (never
replaced by another controller); the claims that need it are "not decidable".

Examples
--------
>>> [sc.name for sc in study_scenarios(duration=0.5)]
['paper-literal', 'paper-shaped', 'paper-xy-strong']
>>> study_scenarios(duration=0.5)[0].simulation.duration
0.5
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from quadsmc.integrity import check_interrupt, current_run, interrupted, stop_children, writes_folder
from quadsmc.report.claims import (
    PAIRINGS,
    PROPOSED,
    ClaimResult,
    ClaimRules,
    claims_markdown,
    evaluate_claims,
)
from quadsmc.report.tables import headline_tables, tables_markdown
from quadsmc.studies.paper_setup import (
    GAIN_MODES,
    VARIANTS,
    _with_controller,
    gain_sources,
    study_scenarios,
    tuned_gains,
    unavailable_pairings,
)

__all__ = [
    "ESTIMATION_PAIRINGS",
    "GAIN_MODES",
    "QUICK_DURATION",
    "VARIANTS",
    "StudyResult",
    "gain_sources",
    "provenance",
    "run_study",
    "study_scenarios",
    "tuned_gains",
    "unavailable_pairings",
]

#: Pairings run beside the study for Fig. 7 and the est_* metrics only (not in the claims or
#: the headline tables): the ESO baseline of SPEC §14.4.
ESTIMATION_PAIRINGS = ("adrc-pos+adrc",)
#: Run length of ``--quick``, s.
QUICK_DURATION = 4.0


def _run_pairing(pairing: str, scenarios, out_dir: Path, queue=None, full: bool = False):
    """Worker: the variants of one pairing as one batch; saves results (as
    :data:`~quadsmc.simulation.results_file.STUDY_STORAGE`: float32, one control instant in 4)
    and returns them at the full rate (they hold only the signals the metrics and figures
    read, simulate's default), from which the metrics and figures are made.

    ``full``: every signal, saved in float64 at the full rate with the reference derivatives
    (what :mod:`quadsmc.analysis.theory` replays)."""
    from quadsmc.simulation.loop import simulate_scenarios
    from quadsmc.simulation.results_file import STUDY_STORAGE

    def progress(k, n):
        if queue is not None:
            queue.put((pairing, k, n))

    t0 = time.perf_counter()
    results = simulate_scenarios(scenarios, progress=progress, log_signals=True if full else None)
    for sc, res in zip(scenarios, results):
        res.save(Path(out_dir) / sc.name / f"{pairing}.nc", **({} if full else STUDY_STORAGE))
    return results, time.perf_counter() - t0


@dataclasses.dataclass
class StudyResult:
    """What :func:`run_study` produced.

    Attributes
    ----------
    out_dir : Path
    variants : tuple of str
    results : dict
        ``(variant, pairing) → SimResult`` (signals reduced to those the figures need).
    unavailable : dict
        ``pairing → reason`` for the pairings that could not run.
    metrics : pandas.DataFrame
        Long table of every run, with a ``variant`` column.
    claims : list of ClaimResult
    gains : str
        ``"paper"`` or ``"tuned"``.
    gain_source : dict
        Controller → where its gains came from.
    duration : float
        Simulated run length, s.
    wall_time : float
        Wall time of the whole study, s (``sim_times``: per pairing, inside its worker).
    files : list of Path
    provenance : dict
        Version, commit, gains and run settings (:func:`provenance`), what the reports show.
    ablation : AblationResult or None
        With ``ablation=True``: :func:`quadsmc.studies.ablation.run_ablation` of the same gains and
        run length (``ablation.md``, ``ablation.csv``).
    theory : list of ClaimResult
        With ``theory=True``: the "finite-time convergence" claims of
        :func:`quadsmc.studies.theory.write_theory` (``theory.md``, ``theory.csv``, ``fig8``).
    """

    out_dir: Path
    variants: tuple
    results: dict
    unavailable: dict
    metrics: object
    claims: list
    gains: str
    gain_source: dict
    duration: float
    wall_time: float = math.nan
    sim_times: dict = dataclasses.field(default_factory=dict)
    files: list = dataclasses.field(default_factory=list)
    provenance: dict = dataclasses.field(default_factory=dict)
    #: The "on real actuators" section (:class:`quadsmc.studies.paper_rotors.RotorsSection`), or None.
    rotors: object = None
    ablation: object = None
    theory: list = dataclasses.field(default_factory=list)


def _figure_job(name: str, variant: str, runs: dict, out_dir: Path) -> list[Path]:
    """Worker: draw one figure of one variant."""
    from quadsmc.report.paper_figures import draw

    return draw(name, runs, variant, Path(out_dir) / variant)


@writes_folder
def run_study(out_dir="paper-out", *, quick: bool = False, duration: float | None = None,
              gains: str = "paper", workers: int = 2, rules: ClaimRules | None = None,
              progress: Callable[[str, float, float], None] | None = None,
              gains_dir: Path | None = None, figures: Sequence[str] | None = None,
              rotors: bool = False, ablation: bool = False,
              theory: bool = False) -> StudyResult:
    """Run the study of SPEC §10 and write every output.

    ``out_dir`` is written as one unit (:class:`quadsmc.integrity.OutputFolder`): the study
    runs in a hidden sibling folder and its files replace the previous run's only when all
    are written; ``run.json`` records the run and every file's SHA-256.

    Parameters
    ----------
    out_dir : path
        Output folder (created).
    quick : bool
        Shorten each run to :data:`QUICK_DURATION` (for CI).
    duration : float, optional
        Explicit run length, s (overrides ``quick``).
    gains : {"paper", "tuned", "learning"}
        See :func:`gain_sources`.
    workers : int
        Processes running the pairings in parallel (1: in this process).
    rules : ClaimRules, optional
        Claim thresholds.
    progress : callable, optional
        ``progress(task, done, total)``; tasks are the pairing names and ``"figures"``.
    gains_dir : Path, optional
        Folder of the tuned gains (default ``quadsmc/gains``).
    figures : sequence of str, optional
        Names of :data:`quadsmc.report.paper_figures.FIGURES` to draw (default all).
    rotors : bool
        Also re-run the comparisons on real actuators (``paper-rotors``, ``auto`` and
        benchmark-tuned gains;
        :func:`quadsmc.studies.paper_rotors.paper_on_rotors`), appended to ``claims.md`` and the
        report. The ideal-actuator study is the same either way.
    ablation : bool
        Also run the estimator ablation (:mod:`quadsmc.studies.ablation`) into the same folder;
        progress task ``"ablation"``.
    theory : bool
        Also check Theorems 2 and 3 on the proposed pair's runs (:mod:`quadsmc.studies.theory`)
        into the same folder; progress task ``"theory"``.

    Returns
    -------
    StudyResult

    Raises
    ------
    ValueError
        Unknown gains mode, missing tuned gains file, bad duration.
    """
    import pandas as pd

    from quadsmc.integrity import atomic_write

    t_start = time.perf_counter()
    if duration is None and quick:
        duration = QUICK_DURATION
    if duration is not None and not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"duration = {duration!r}: expected a positive number of seconds")
    unavailable = unavailable_pairings()
    if theory and PROPOSED in unavailable:
        raise ValueError(f"theory: {PROPOSED} {unavailable[PROPOSED]}; expected the paper's pair")
    extra_unavailable = unavailable_pairings(ESTIMATION_PAIRINGS)
    runnable = [p for p in (*PAIRINGS, *ESTIMATION_PAIRINGS)
                if p not in unavailable and p not in extra_unavailable]
    per_pairing, source = gain_sources(gains, runnable, gains_dir)
    base = study_scenarios(duration)
    out_dir = Path(out_dir)
    for sc in base:
        (out_dir / sc.name).mkdir(parents=True, exist_ok=True)
    jobs = {p: [_with_controller(sc, p, per_pairing[p]) for sc in base] for p in runnable}
    n_steps = base[0].simulation.n_steps
    say = progress or (lambda task, done, total: None)

    from quadsmc.report.paper_figures import FIGURES

    results: dict[tuple[str, str], object] = {}
    sim_times: dict[str, float] = {}
    files: list[Path] = []
    wanted = list(FIGURES) if figures is None else list(figures)
    for name in wanted:
        if name not in FIGURES:
            raise ValueError(f"figures: {name!r}: expected some of {', '.join(FIGURES)}")
    submitted: set[str] = set(FIGURES) - set(wanted)
    n_fig = len(wanted) * len(base)
    fig_done = 0

    def collect(pairing, payload):
        slim, secs = payload
        sim_times[pairing] = secs
        for sc, res in zip(base, slim):
            results[(sc.name, pairing)] = res
            files.append(out_dir / sc.name / f"{pairing}.nc")
        say(pairing, n_steps, n_steps)

    def ready_figures():
        """Figure jobs whose pairings have all run (or cannot), not yet started."""
        done = {p for (_, p) in results} | set(unavailable) | set(extra_unavailable)
        out = []
        for name, (_, needs) in FIGURES.items():
            if name not in submitted and set(needs) <= done:
                submitted.add(name)
                for sc in base:
                    runs = {p: results.get((sc.name, p)) for p in needs}
                    out.append((name, sc.name, runs))
        return out

    def figure_done(paths):
        nonlocal fig_done
        files.extend(paths)
        fig_done += 1
        say("figures", fig_done, n_fig)

    for p in runnable:
        say(p, 0, n_steps)
    say("figures", 0, n_fig)
    if workers <= 1 or len(runnable) <= 1:
        class _Q:
            @staticmethod
            def put(item):
                say(*item)
        for p in runnable:
            collect(p, _run_pairing(p, jobs[p], out_dir, _Q, theory and p == PROPOSED))
            for job in ready_figures():
                figure_done(_figure_job(*job, out_dir))
        for job in ready_figures():
            figure_done(_figure_job(*job, out_dir))
    else:
        import multiprocessing as mp
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
        from queue import Empty

        # fork: the workers inherit the imported package (and numba's compiled kernels).
        ctx = mp.get_context("fork")
        with ctx.Manager() as manager, ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            queue = manager.Queue()
            kinds = {pool.submit(_run_pairing, p, jobs[p], out_dir, queue,
                                 theory and p == PROPOSED): ("sim", p)
                     for p in runnable}
            for job in ready_figures():  # figures whose pairings are all unavailable
                kinds[pool.submit(_figure_job, *job, out_dir)] = ("fig", job[0])
            pending = set(kinds)
            while pending:
                finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                if interrupted():  # Ctrl-C: the pool would let its running pairings finish
                    stop_children()
                    check_interrupt()
                while True:
                    try:
                        item = queue.get_nowait()
                    except Empty:
                        break
                    say(*item)
                for fut in finished:
                    kind, key = kinds[fut]
                    if kind == "sim":
                        collect(key, fut.result())
                    else:
                        figure_done(fut.result())
                if finished:
                    for job in ready_figures():
                        f = pool.submit(_figure_job, *job, out_dir)
                        kinds[f] = ("fig", job[0])
                        pending.add(f)

    # metrics, claims, tables
    frames = []
    for sc in base:
        for p in runnable:
            m = results[(sc.name, p)].metrics()
            m.insert(0, "variant", sc.name)
            frames.append(m)
    cols = ["variant", "controller", "channel", "metric", "value"]
    metrics = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=cols)
    claims: list[ClaimResult] = []
    for sc in base:
        mv = metrics[metrics["variant"] == sc.name]
        files.append(atomic_write(out_dir / sc.name / "metrics.csv",
                                  lambda path, mv=mv: mv.to_csv(path, index=False)))
        tables = headline_tables(mv, unavailable)
        md = (f"# Headline metrics — {sc.name}\n\nEvery metric, its unit and what it is "
              "measured against: [docs/metrics.md](../../docs/metrics.md) (in the quadsmc "
              "repository).\n\n" + tables_markdown(tables))
        files.append(atomic_write(out_dir / sc.name / "metrics.md",
                                  lambda path, md=md: Path(path).write_text(md)))
        claims.extend(evaluate_claims(mv, sc.name, rules))
    files.append(atomic_write(out_dir / "metrics.csv",
                              lambda path: metrics.to_csv(path, index=False)))
    study = StudyResult(out_dir=out_dir, variants=tuple(sc.name for sc in base), results=results,
                        unavailable=unavailable, metrics=metrics, claims=claims, gains=gains,
                        gain_source=source, duration=base[0].simulation.duration,
                        sim_times=sim_times, files=files)
    study.provenance = provenance(study)
    if ablation:
        from quadsmc.studies.ablation import run_ablation, write_ablation

        study.ablation = run_ablation(duration=study.duration, gains=gains,
                                      progress=lambda k, n: say("ablation", k, n))
        files.extend(write_ablation(study.ablation, out_dir))
    if theory:
        from quadsmc.studies.theory import write_theory

        say("theory", 0, 1)
        tfiles, study.theory = write_theory(out_dir, study.variants, pairing=PROPOSED,
                                            header=_claims_header(study))
        files.extend(tfiles)
        say("theory", 1, 1)
    header = _claims_header(study)
    text = claims_markdown(claims, study.variants, header=header)
    if rotors:
        from quadsmc.studies.paper_rotors import paper_on_rotors
        study.rotors = paper_on_rotors(out_dir, runnable, duration, rules, say)
        files.extend(study.rotors.files)
        text += study.rotors.markdown
    files.append(atomic_write(out_dir / "claims.md", lambda path: Path(path).write_text(text)))
    study.wall_time = time.perf_counter() - t_start
    from quadsmc.report.html import write_report

    files.append(write_report(study, out_dir / "report.html"))
    study.wall_time = time.perf_counter() - t_start
    return study


def provenance(study: StudyResult) -> dict[str, str]:
    """Version, commit, gains and run settings of a study, for the reports."""
    from quadsmc._version import __version__, git_commit

    return {
        "quadsmc version": __version__,
        "git commit": git_commit() or "unknown",
        "run": current_run() or "not recorded",
        "gains": study.gains,
        "run length": f"{study.duration:g} s at 1 kHz"
                      + (" (--quick)" if study.duration == QUICK_DURATION else ""),
        "not available": ", ".join(f"{p} ({r})" for p, r in study.unavailable.items()) or "none",
    }


def _claims_header(study: StudyResult) -> str:
    lines = [f"- {k}: {v}" for k, v in study.provenance.items()]
    lines += [f"- gains of {c}: {s}" for c, s in study.gain_source.items()]
    return "\n".join(lines)
