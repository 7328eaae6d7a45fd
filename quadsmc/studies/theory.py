"""Theorems 2 and 3 checked against runs, end to end: the study step of ``quadsmc paper --theory``
and ``quadsmc theory RESULTS.nc``.

:func:`write_theory` reads the proposed pairing's results file of each variant of a paper study
(``DIR/<variant>/nn-bftsmc+nn-fismc.nc``, written by :func:`quadsmc.studies.paper.run_study`),
analyses it (:func:`quadsmc.analysis.theory.analyse_result`), optionally flies each variant again with
exact estimates (:func:`oracle_decays`, the oracles of :mod:`quadsmc.studies.ablation`), and writes
``<variant>/fig8``, ``theory.md`` and ``theory.csv`` (drawn and tabled by
:mod:`quadsmc.report.theory`). :func:`write_run_theory` does the same for one results
file. ``docs/theory.md`` describes every output.

Examples
--------
>>> sorted(ORACLE_RUNS)
['nn-bftsmc', 'nn-fismc']
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quadsmc.studies.ablation import ablation_controller
from quadsmc.report.claims import ClaimResult
from quadsmc.report.theory import decay_table, fig8, finite_time_claim, theory_markdown, \
    theory_table
from quadsmc.simulation.results import load_results
from quadsmc.integrity import atomic_write
from quadsmc.scenario.files import scenario_from_dict
from quadsmc.simulation.loop import simulate
from quadsmc.analysis.theory import analyse_result

__all__ = ["ORACLE_RUNS", "oracle_decays", "write_theory", "write_run_theory"]


#: The exact-estimate runs of :func:`oracle_decays`: the oracle of the ablation
#: (:func:`quadsmc.studies.ablation.ablation_controller`) → the signals it isolates.
ORACLE_RUNS = {"nn-fismc": ("S_z", "S_phi", "S_theta", "S_psi"),
               "nn-bftsmc": ("S_x", "S_y", "rho_x", "rho_y")}


def oracle_decays(scenario) -> tuple[list, dict]:
    """Decay fits with exact estimates (ε = 0): each NN law handed the truth, partner published.

    Returns ``(decays, tilt_limited)``: the rows of :func:`decay_table` for the attitude
    surfaces (NN-FISMC oracle) and the position signals (NN-BFTSMC oracle), and the share of
    tilt-limited steps of each run (where the position law is not applied as designed).
    """
    decays, limited = [], {}
    keep = ("att.S", "pos.S", "pos.e", "tilt_limited", "att_ref")
    for law, names in ORACLE_RUNS.items():
        res = simulate(scenario, ablation_controller(law, "oracle", scenario), log_signals=keep)
        decays += decay_table(res, signals=names)
        limited[law] = float(np.mean(res.signals["tilt_limited"]))
    return decays, limited


def write_theory(out_dir, variants, *, pairing: str = "nn-bftsmc+nn-fismc",
                 header: str = "", oracle: bool = True) -> tuple[list[Path], list[ClaimResult]]:
    """Fig. 8 per variant, ``theory.md`` and ``theory.csv`` from a paper study's results.

    Parameters
    ----------
    out_dir : path
        The study's output folder (``<variant>/<pairing>.nc`` inside).
    variants : sequence of str
    pairing : str
        The pairing analysed (the paper's).
    header : str
        Markdown put under the title (provenance).
    oracle : bool
        Also fly each variant with exact estimates (:func:`oracle_decays`) and add their decay
        fits and claim row (variant name suffixed `` (ε = 0)``).

    Returns
    -------
    files, claims : list of Path, list of ClaimResult

    Raises
    ------
    quadsmc.analysis.theory.TruthMissing
        If a results file carries no truth signals.
    """
    out_dir = Path(out_dir)
    runs = {v: (out_dir / v / f"{pairing}.nc", out_dir / v) for v in variants}
    return _write(runs, out_dir, header, oracle, pairing)


def write_run_theory(path, out_dir, *, oracle: bool = False) -> tuple[list[Path], list[ClaimResult]]:
    """``fig8``, ``theory.md`` and ``theory.csv`` in ``out_dir`` for one results file.

    For a user's own run of ``nn-bftsmc+nn-fismc`` (``quadsmc theory RESULTS.nc``), labelled by
    its scenario's name. A batch is analysed member by member (labels ``NAME #i``, figures in
    ``out_dir/member-i/``); ``oracle`` then flies the scenario's own vehicle once, not each
    member's draw, and is refused.

    Raises
    ------
    ValueError
        Not a results file, not a cascade, no logged truth (:class:`~quadsmc.analysis.theory.TruthMissing`),
        or ``oracle`` with a batch.
    """
    path, out_dir = Path(path), Path(out_dir)
    res = load_results(path)
    label = res.meta.get("scenario", {}).get("name", path.stem)
    if res.batch == 1:
        runs, loaded = {label: (path, out_dir)}, {label: res}
    else:
        if oracle:
            raise ValueError(f"--oracle: the results hold a batch of {res.batch}; expected a "
                             "single run (the oracle flies the scenario's own vehicle)")
        runs = {f"{label} #{i}": (path, out_dir / f"member-{i}") for i in range(res.batch)}
        loaded = {f"{label} #{i}": res.member(i) for i in range(res.batch)}
    return _write(runs, out_dir, f"- results: `{path}`", oracle, res.controller, loaded=loaded)


_DECAY_FIELDS = ("y0", "rate", "t_band", "t_band_exponential", "t_band_finite", "t_zero_finite",
                 "rate_ratio", "residual")


def _write(runs, out_dir, header, oracle, pairing, loaded=None):
    """Analyse ``{label: (results path, figure folder)}`` and write the outputs into ``out_dir``."""
    import pandas as pd

    analyses, decays, claims, files, oracles = {}, {}, [], [], {}
    for v, (path, fig_dir) in runs.items():
        res = (loaded or {}).get(v) or load_results(path)
        analyses[v] = analyse_result(res)
        decays[v] = decay_table(res)
        claims.append(finite_time_claim(decays[v], v))
        files += fig8(res, analyses[v], decays[v], v, fig_dir)
        if oracle:
            oracles[v] = oracle_decays(scenario_from_dict(res.meta["scenario"]))
            claims.append(finite_time_claim(oracles[v][0], v + " (ε = 0)"))
    text = theory_markdown(analyses, decays, claims, header, oracles, pairing)
    files.append(atomic_write(out_dir / "theory.md", lambda p: Path(p).write_text(text)))
    every = {**decays, **{f"{v} (ε = 0)": rows for v, (rows, _) in oracles.items()}}
    dec = pd.DataFrame([{"variant": v, "theorem": "finite-time", "quantity": f"{n}: {k}",
                         "value": getattr(f, k)} for v, rows in every.items()
                        for n, f, _, _ in rows for k in _DECAY_FIELDS])
    both = pd.concat([pd.DataFrame(theory_table(analyses)), dec], ignore_index=True)
    both["value"] = both["value"].map(lambda x: x if isinstance(x, str) else float(x))
    files.append(atomic_write(out_dir / "theory.csv", lambda p: both.to_csv(p, index=False)))
    return files, claims
