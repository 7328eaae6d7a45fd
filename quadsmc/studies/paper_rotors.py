"""The "on real actuators" section of ``quadsmc paper``: the paper's comparisons on rotors.

:func:`paper_on_rotors` re-runs the paper's pairings on ``paper-rotors`` (rotors, 20 ms
motor lag, anti-windup on) at ``auto`` gains and at the benchmark-tuned gains of
:data:`BENCHMARK_GAINS` (the variants of :data:`ROTORS_VARIANTS`), judges the paper's claims
by the same rules, and returns a :class:`RotorsSection` whose Markdown ``quadsmc paper``
appends to ``claims.md``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from quadsmc.studies.actuators import _shorten
from quadsmc.studies.benchmark_tuning import SHIPPED_GAINS

__all__ = ["BENCHMARK_GAINS", "ROTORS_VARIANTS", "RotorsSection", "paper_on_rotors"]

#: The benchmark-tuned gains ``quadsmc paper`` flies on ``paper-rotors`` beside ``auto``
#: (``<plant>/<pairing>.toml``, written by ``quadsmc benchmark --tune``; docs/paper.md).
BENCHMARK_GAINS = SHIPPED_GAINS
#: The variants of the real-actuator section: ``auto`` gains, and the benchmark-tuned ones.
ROTORS_VARIANTS = {"paper-rotors": "auto", "paper-rotors-tuned": "benchmark-tuned"}


@dataclasses.dataclass
class RotorsSection:
    """The "on real actuators" part of ``quadsmc paper``.

    Attributes
    ----------
    variants : tuple of str
        The keys of :data:`ROTORS_VARIANTS` flown: ``paper-rotors`` (``auto`` gains) and
        ``paper-rotors-tuned`` (the benchmark-tuned gains), as columns of the claims.
    metrics : pandas.DataFrame
        Long table with a ``variant`` column.
    claims : list of ClaimResult
        The paper's claims re-evaluated by the same rules, per variant.
    markdown : str
        The section appended to ``claims.md``.
    files : list of Path
    """

    variants: tuple
    metrics: object
    claims: list
    markdown: str
    files: list


def paper_on_rotors(out_dir, pairings, duration: float | None = None, rules=None,
                    progress=None, tuned_gains=BENCHMARK_GAINS) -> RotorsSection:
    """The paper's comparisons re-run on ``paper-rotors`` (anti-windup on) at ``auto`` gains
    and at the benchmark-tuned gains, the claims re-evaluated by the same rules; writes
    ``OUT/paper-rotors/`` and ``OUT/paper-rotors-tuned/`` (one results file per pairing,
    ``metrics.csv``, ``metrics.md``).

    Parameters
    ----------
    out_dir : path
    pairings : sequence of str
    duration : float, optional
        Shorten the runs (as ``quadsmc paper --quick``).
    rules : ClaimRules, optional
    progress : callable, optional
        ``progress(task, done, total)``.
    tuned_gains : path or None
        Folder of the benchmark-tuned gains files (``quadsmc/<pairing>.toml``, the ``quadsmc``
        plant: ``paper-rotors`` is its vehicle preset); a pairing without a file is not flown
        tuned (and said so). ``None``: ``auto`` only.
    """
    import importlib

    import pandas as pd

    from quadsmc.report.tables import headline_tables, tables_markdown
    from quadsmc.report.claims import claims_markdown, evaluate_claims
    from quadsmc.integrity import atomic_write
    from quadsmc.scenario.files import load_scenario
    from quadsmc.simulation.results_file import STUDY_STORAGE
    from quadsmc.studies.benchmark_tuning import benchmark_gains, gains_path

    sim = importlib.import_module("quadsmc.simulation.loop")
    base = _shorten(load_scenario("paper-rotors"), duration)
    n = base.simulation.n_steps
    frames, files, claims, variants, missing = [], [], [], [], []
    for variant, gains in ROTORS_VARIANTS.items():
        flown = list(pairings)
        if gains == "benchmark-tuned":
            if tuned_gains is None:
                continue
            missing = [p for p in flown if not gains_path(tuned_gains, "quadsmc", p).exists()]
            flown = [p for p in flown if p not in missing]
            if not flown:
                continue
        folder = Path(out_dir) / variant
        folder.mkdir(parents=True, exist_ok=True)
        part = []
        for p in flown:
            upd = {"name": p, "gains": "auto", "position": {}, "attitude": {}}
            if gains == "benchmark-tuned":
                tables = benchmark_gains(tuned_gains, "quadsmc", p)
                upd.update({k: tables[k] for k in ("gains", "position", "attitude")
                            if isinstance(tables.get(k), dict)})
            sc = base.model_copy(update={"name": variant, "controller":
                                         base.controller.model_copy(update=upd)})
            task = f"{p} on rotors" + (" (tuned)" if gains != "auto" else "")
            if progress is not None:
                progress(task, 0, n)
            res = sim.simulate(sc)
            files.append(res.save(folder / f"{p}.nc", **STUDY_STORAGE))  # metrics: full rate
            m = res.metrics()
            m.insert(0, "variant", variant)
            part.append(m)
            if progress is not None:
                progress(task, n, n)
        metrics = pd.concat(part, ignore_index=True)
        claims += evaluate_claims(metrics, variant, rules)
        files.append(atomic_write(folder / "metrics.csv",
                                  lambda path: metrics.to_csv(path, index=False)))
        files.append(atomic_write(folder / "metrics.md", lambda path: Path(path).write_text(
            f"# Headline metrics — {variant}\n\n" + tables_markdown(headline_tables(metrics)))))
        frames.append(metrics)
        variants.append(variant)
    metrics = pd.concat(frames, ignore_index=True)
    div = metrics[(metrics["channel"] == "all") & (metrics["metric"] == "diverged")]
    sat = metrics[(metrics["channel"] == "all") & (metrics["metric"] == "saturated_fraction")]
    flights = "; ".join(f"{v}: " + ", ".join(
        f"{r.controller} {'diverged' if r.value else 'flew'}" for r in div.itertuples()
        if r.variant == v) for v in variants)
    sats = "; ".join(f"{v}: " + ", ".join(
        f"{r.controller} {100 * r.value:.2f} %" for r in sat.itertuples() if r.variant == v)
        for v in variants)
    body = claims_markdown(claims, tuple(variants)).split("## Summary across variants", 1)[1]
    tuned_note = ""
    if "paper-rotors-tuned" in variants:
        tuned_note = (" `paper-rotors-tuned` flies each pairing on the gains the benchmark's "
                      "tuning found for it on the `quadsmc` plant (`quadsmc benchmark --tune`, "
                      "the same optimizer, budget and cost for every law, on training tasks and "
                      "seeds the paper's scenario is not among; docs/leaderboard.md)"
                      + (f"; without a tuned file, not flown tuned: {', '.join(missing)}"
                         if missing else "") + ".")
    text = "\n".join([
        "", "# On real actuators", "",
        f"The same comparisons on `paper-rotors` ({base.simulation.duration:g} s): paper-shaped "
        "on rotors with a 20 ms motor lag and the paper's disturbances scaled to the rotors, "
        "anti-windup on (docs/actuators.md). `paper-rotors` flies every controller with the "
        "vehicle-scaled `auto` gains." + tuned_note + " The claims are judged by the same "
        "rules as above.", "",
        f"Flights: {flights}.", "", f"Steps saturated: {sats}.", "",
        "## Summary" + body, "## Headline metrics", "",
        *(f"### {v}\n\n" + tables_markdown(headline_tables(metrics[metrics.variant == v]))
          for v in variants)])
    return RotorsSection(tuple(variants), metrics, claims, text, files)
