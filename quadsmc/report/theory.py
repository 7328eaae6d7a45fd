"""Theorems 2 and 3 against the runs, drawn and tabled: Fig. 8, the theory table, the
"finite-time convergence" claim (computed by :mod:`quadsmc.analysis.theory`, written by
:mod:`quadsmc.studies.theory`, which for a paper study writes

- ``DIR/<variant>/fig8.{png,svg}``: L1 (27) and L3 (41) against their bounds over time — the
  comparison envelope with b(t), the corrected uniform bound max(L(0), b/a) and the limit b/a
  (the printed (31) right-hand side L(0) − b/a is written on the panel: it is below L(0)) —
  and |S|, |ρ| normalised by their peaks on a log scale with the 10⁻³ band;
- ``DIR/theory.md`` and ``DIR/theory.csv``: the constants, bounds and checks per variant and
  theorem, the decay fits per channel, and the claim row with its rule).

Examples
--------
>>> FINITE_TIME_CLAIM.split(":")[0]
'finite-time convergence'
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from quadsmc.report.claims import FAILS, HOLDS, UNDECIDED, ClaimResult

__all__ = ["FINITE_TIME_CLAIM", "theory_table", "decay_table", "finite_time_claim", "fig8",
           "theory_markdown"]

#: The claim row's text.
FINITE_TIME_CLAIM = ("finite-time convergence: S (attitude/altitude and position surfaces) and "
                     "ρ reach their bands in finite time (Theorems 2, 3; §III)")

_SIGNALS = [("S_z", "att.S", 0), ("S_phi", "att.S", 1), ("S_theta", "att.S", 2),
            ("S_psi", "att.S", 3), ("S_x", "pos.S", 0), ("S_y", "pos.S", 1),
            ("rho_x", "pos.e", 0), ("rho_y", "pos.e", 1)]


def _fmt(v, spec=".3g"):
    if v is None:
        return "—"
    if isinstance(v, str):
        return v
    v = float(v)
    if math.isnan(v):
        return "—"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return format(v, spec)


def _md(s: str) -> str:
    return s.replace("|", "\\|")


def _rows_of(run):
    """Quantities of one LyapunovRun (member 0), as ``(name, value)``."""
    c = run.constants
    bound = run.bound()
    L = run.L[0]
    env = run.envelope()[0]
    exc = run.rate_excess()[0]
    broken = run.broken[0] if run.broken.ndim == 2 else run.broken[0].any(axis=-1)
    ok = ~broken[:-1]
    dev = np.abs(run.rate_fd[0] - run.rate_identity[0])
    scale = np.median(np.abs(run.rate_fd[0])) or 1.0
    weights = sum(v[0, -1] for k, v in run.parts.items() if k not in ("S", "rho"))
    fits = "; ".join(f"{k}: ‖·‖ = {np.linalg.norm(f.weights[0]):.3g}, R² = "
                     + ", ".join(_fmt(r, ".2f") for r in f.r2[0])
                     + ", rms ε = " + ", ".join(_fmt(e, ".3g")
                                               for e in np.sqrt(np.nanmean(f.residual[0] ** 2, 0)))
                     for k, f in run.fits.items()) or "— (estimates not the network's)"
    return [
        ("a (printed)", c.a_printed),
        ("a (corrected)", c.a_corrected),
        ("binding term of a", c.binding),
        ("1/a [s]", c.time_constant),
        ("1/a [days]", c.time_constant / 86400.0),
        ("b = sup b(t) (printed form)", float(np.nanmax(run.b_printed[0]))),
        ("b = sup b(t) (corrected)", float(run.b_sup[0])),
        ("b/a", float(bound.limit[0])),
        ("L(0)", float(L[0])),
        ("max L over the run", float(np.nanmax(L))),
        ("L at the end", float(L[-1])),
        ("share of L(end) in the weight-error terms", float(weights / L[-1]) if L[-1] else math.nan),
        ("printed bound L(0) − b/a", float(bound.printed[0])),
        ("printed bound holds at t = 0", "yes" if bound.printed[0] >= L[0] else "no"),
        ("corrected bound max(L(0), b/a)", float(bound.corrected[0])),
        ("corrected bound holds over the run", "yes" if np.nanmax(L) <= bound.corrected[0]
         * (1 + 1e-9) else "no"),
        ("implied bound on ‖S‖ = √(2 max(L(0), b/a))", math.sqrt(2 * float(bound.corrected[0]))),
        ("max ‖S‖ over the run", math.sqrt(2 * float(np.nanmax(run.parts["S"][0])))),
        ("envelope holds: share of time L ≤ envelope", float(np.mean(L <= env * (1 + 1e-9)))),
        ("largest L/envelope − 1", float(np.nanmax(L / env) - 1.0)),
        ("L̇ ≤ −aL + b(t) violated: share of steps", float(np.mean(exc > 0))),
        ("… on steps without the safety device", float(np.mean(exc[ok] > 0)) if ok.any()
         else math.nan),
        ("identity (29)/(45) vs finite difference: median |dev| / median |L̇|",
         float(np.median(dev[ok]) / scale) if ok.any() else math.nan),
        ("(29)/(45) against −aL + b(t) after the Young steps: largest excess (≤ 0 expected)",
         float(np.nanmax(run.rate_identity[0] - sum(v[0] for v in run.rate_extra.values())
                         - (-c.a_corrected * L[:-1] + run.b[0, :-1])))),
        ("safety device active (ĝ floor / tilt limit): share of steps",
         float(run.floor_fraction[0])),
        ("estimates", run.mode),
        ("ideal weights (least squares on the RBF layer)", fits),
    ]


def theory_table(analyses: dict) -> list[dict]:
    """Long rows ``variant, theorem, quantity, value`` from ``{variant: RunTheory}``."""
    rows = []
    for variant, th in analyses.items():
        for run in (th.theorem2, th.theorem3):
            if run is None:
                continue
            for name, value in _rows_of(run):
                rows.append({"variant": variant, "theorem": run.theorem, "quantity": name,
                             "value": value})
    return rows


def _fit_start(t, y):
    """Fits start at the peak of |y| (a shaped reference starts with ρ = S = 0)."""
    k = int(np.nanargmax(np.abs(y))) if np.isfinite(y).any() else 0
    return float(t[k])


def decay_table(result, *, band: float = 1e-3, alpha: float = 0.6, ratio: float = 2.0,
                signals=None):
    """Decay fits of S and ρ per channel of one run: ``[(signal, DecayFit, verdict, reason)]``.

    ``signals``: the names to fit (default all of ``S_z … rho_y`` that the run logged).
    """
    from quadsmc.analysis.theory import decay_fit, finite_time_verdict

    t = result.t[:-1]
    out = []
    for name, sig, i in _SIGNALS:
        if sig not in result.signals or (signals is not None and name not in signals):
            continue
        y = result.signals[sig][0, :, i]
        f = decay_fit(t, y, band=band, alpha=alpha, t_start=_fit_start(t, y))
        out.append((name, f, *finite_time_verdict(f, ratio)))
    return out


def finite_time_claim(decays, variant: str, ratio: float = 2.0) -> ClaimResult:
    """The claim row: holds when every channel's decay holds by the rule, fails if one fails."""
    from quadsmc.analysis.theory import FINITE_TIME_RULE

    verdicts = [v for _, _, v, _ in decays]
    failed = [f"{n}: {why}" for n, _, v, why in decays if v == FAILS]
    if not decays:
        verdict, reason = UNDECIDED, "no S or ρ signals logged"
    elif failed:
        verdict, reason = FAILS, "; ".join(failed)
    elif UNDECIDED in verdicts:
        verdict, reason = UNDECIDED, "; ".join(f"{n}: {why}" for n, _, v, why in decays
                                               if v == UNDECIDED)
    else:
        verdict, reason = HOLDS, "every channel reaches the band with a steepening log-decay"
    numbers = "; ".join(f"{n}: rate {f.rate:.3g}/s, band at {_fmt(f.t_band)} s, ratio "
                        f"{_fmt(f.rate_ratio)}, residual {f.residual:.2g}" for n, f, _, _ in decays)
    return ClaimResult("finite-time", variant, verdict, numbers, reason,
                       FINITE_TIME_RULE.format(ratio=ratio))


def fig8(result, analysis, decays, variant: str, out_dir) -> list[Path]:
    """Fig. 8 of one variant: L1 and L3 against their bounds, and the decay of S and ρ."""
    from quadsmc.report.paper_figures import _finish, _thin, _title
    from quadsmc.report.figures import _pyplot

    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(10, 11))
    for ax, run, title in ((axes[0], analysis.theorem2, "Theorem 2: $L_1$ (27), NN-FISMC"),
                           (axes[1], analysis.theorem3, "Theorem 3: $L_3$ (41), NN-BFTSMC")):
        ax.set_title(title, fontsize=10)
        if run is None:
            ax.text(0.5, 0.5, "not the paper's controller", transform=ax.transAxes, ha="center")
            continue
        t = run.t
        b = run.bound()
        ax.semilogy(*_thin(t, run.L[0]), color="k", lw=1.6, label="L along the run", zorder=5)
        for key, style in (("S", "--"), ("rho", ":")):
            if key in run.parts:
                ax.semilogy(*_thin(t, run.parts[key][0]), color="k", ls=style, lw=0.8,
                            label=f"its ½‖{'S' if key == 'S' else 'ρ'}‖² term")
        ax.semilogy(*_thin(t, run.envelope()[0]), color="#1f77b4", lw=1.0, ls="-.",
                    label="envelope e^{−at}L(0) + ∫e^{−a(t−s)}b(s)ds")
        ax.axhline(float(b.corrected[0]), color="#2ca02c", lw=1.0,
                   label="corrected bound max(L(0), b/a)")
        ax.axhline(float(b.limit[0]), color="#2ca02c", ls=":", lw=1.0, label="limit b/a")
        ax.text(0.01, 0.03, f"printed (31)/(47): L ≤ L(0) − b/a = {float(b.printed[0]):.3g}"
                f" (< L(0) = {float(run.L0[0]):.3g}: fails at t = 0);  a = {run.constants.a_corrected:.3g}"
                f"/s ({run.constants.binding}), 1/a = {run.constants.time_constant / 86400:.3g} days",
                transform=ax.transAxes, fontsize=7.5, color="0.25")
        ax.set_ylabel("L")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7.5, loc="center right")
    ax = axes[2]
    t = result.t[:-1]
    for name, f, verdict, _ in decays:
        sig, i = next((s, i) for n, s, i in _SIGNALS if n == name)
        y = np.abs(result.signals[sig][0, :, i])
        yy = np.maximum(y / np.nanmax(y), 1e-12)
        ax.semilogy(*_thin(t, yy), lw=0.7, label=f"|{name}| ({_fmt(f.rate)}/s)")
    band = decays[0][1].band if decays else 1e-3
    ax.axhline(band, color="k", ls="--", lw=0.8, label=f"band {band:g}")
    ax.set_ylim(1e-7, 2.0)
    ax.set_title("|S|, |ρ| over their peaks (finite time, measured; fitted decay rate from the "
                 "peak in brackets)", fontsize=10)
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=3, loc="lower left")
    _title(fig, "Fig. 8 — the paper's Lyapunov bounds against its own run", variant)
    fig._quadsmc_top = 1.0 - 0.6 / fig.get_figheight()
    return _finish(fig, Path(out_dir) / "fig8")


def theory_markdown(analyses, decays, claims, header: str = "", oracle=None,
                    pairing: str = "nn-bftsmc+nn-fismc") -> str:
    """``theory.md``: the theory table per theorem, the decay fits, the claim rows.

    ``analyses``: variant → RunTheory; ``decays``: variant → rows of :func:`decay_table`;
    ``oracle``: variant → ``(rows, tilt-limited shares)`` of the exact-estimate runs.
    """
    from quadsmc.analysis.theory import FINITE_TIME_RULE

    variants = list(analyses)
    lines = ["# Theorems 2 and 3 checked against the runs", ""]
    if header:
        lines += [header, ""]
    lines += [f"Computed by `quadsmc/analysis/theory.py` from the runs of `{pairing}` "
              "(docs/theory.md explains every row). Ideal weights: least squares of the logged "
              "truth (SPEC §14.3) on the controller's RBF layer over the whole run.", ""]
    notes = [f"- {v}: {n}" for v, th in analyses.items() for n in th.notes]
    if notes:
        lines += ["Notes:", "", *notes, ""]
    rows = theory_table(analyses)
    for th in ("2", "3"):
        names = list(dict.fromkeys(r["quantity"] for r in rows if r["theorem"] == th))
        if not names:
            continue
        lines += [f"## Theorem {th}", "", "| quantity | " + " | ".join(variants) + " |",
                  "|---|" + "---|" * len(variants)]
        for q in names:
            cells = [next((_fmt(r["value"]) for r in rows if r["theorem"] == th
                           and r["quantity"] == q and r["variant"] == v), "—") for v in variants]
            lines.append(f"| {_md(q)} | " + " | ".join(_md(c) for c in cells) + " |")
        lines.append("")
    lines += ["## Finite time, measured", "",
              "Each signal from the peak of its magnitude: decay rate of the log-envelope, time "
              "after which it stays below 10⁻³ of the peak, what an exponential law at the fitted "
              "rate and the finite-time law ẏ = −λ|y0|^(1−α) sig(y)^α (same initial rate, "
              "α = 0.6) would take, the ratio of the mean decay rates of the last and the first "
              "decade, and the level kept over the last 10 % of the run.", ""]
    def decay_rows(rows):
        out = ["| signal | peak | rate [1/s] | band at [s] | exponential [s] "
               "| finite-time band / zero [s] | rate ratio | residual | verdict |",
               "|---|---|---|---|---|---|---|---|---|"]
        for name, f, verdict, _ in rows:
            out.append(f"| {name} | {_fmt(f.y0)} | {_fmt(f.rate)} | {_fmt(f.t_band)} | "
                       f"{_fmt(f.t_band_exponential)} | {_fmt(f.t_band_finite)} / "
                       f"{_fmt(f.t_zero_finite)} | {_fmt(f.rate_ratio)} | {_fmt(f.residual)} "
                       f"| {verdict} |")
        return out + [""]

    for v in variants:
        lines += [f"### {v}", ""] + decay_rows(decays[v])
    if oracle:
        lines += ["### With exact estimates (ε = 0)", "",
                  "The same fits on runs where the law is handed the truth (the oracle of the "
                  "ablation, `quadsmc.studies.ablation`): NN-FISMC's oracle for the attitude surfaces, "
                  "NN-BFTSMC's for the position signals, the partner as published. Without "
                  "estimation error Ṡ = −ηS: what remains is the reaching law itself.", ""]
        for v in variants:
            rows, lim = oracle[v]
            lines += [f"#### {v}", "", "Tilt-limited steps: " + ", ".join(
                f"{law} oracle {100 * x:.1f} %" for law, x in lim.items()), ""] + decay_rows(rows)
    lines += ["## Claim", "", f"Rule: {FINITE_TIME_RULE.format(ratio=2.0)}; the claim holds in a "
              "variant when it holds for every channel of S and ρ.", "",
              "| claim | " + " | ".join(variants) + " |", "|---|" + "---|" * len(variants)]
    kinds = [("", FINITE_TIME_CLAIM)] + ([(" (ε = 0)", FINITE_TIME_CLAIM + ", exact estimates")]
                                         if oracle else [])
    for suffix, text in kinds:
        lines.append(f"| {text} | " + " | ".join(
            next((c.verdict for c in claims if c.variant == v + suffix), UNDECIDED)
            for v in variants) + " |")
    lines.append("")
    for c in claims:
        lines.append(f"- {c.variant}: **{c.verdict}** — {c.reason}")
    return "\n".join(lines) + "\n"
