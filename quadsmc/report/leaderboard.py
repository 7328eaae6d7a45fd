"""The benchmark's outputs: ``leaderboard.csv`` (long), ``score.csv``, ``leaderboard.md`` and a
self-contained ``leaderboard.html`` (sortable tables; a heatmap of controller × task per plant;
the scores with their 95 % intervals; one figure per task of the position RMSE distribution per
controller; with tuning, the ``auto`` and benchmark-tuned scores side by side). Takes a result
object (``quadsmc.studies.benchmark.BenchmarkResult``: ``runs``, ``leaderboard``, ``score``,
``cannot``, ``wall_time``, and ``comparison``, ``kendall``, ``tuning`` when tuned); never
imports the study.
"""

from __future__ import annotations

import io
import itertools
import math
from pathlib import Path

import numpy as np
import pandas as pd

from quadsmc.integrity import atomic_write
from quadsmc.report.html import _CSS, _SCRIPT, _e

__all__ = [
    "comparison_figure",
    "heatmap_figure",
    "leaderboard_figures",
    "leaderboard_markdown",
    "relative_cells",
    "limits_figure",
    "render_leaderboard",
    "scores_figure",
    "task_figure",
    "write_leaderboard",
    "write_limits",
]

_SORT = """
function quadsmcSort(th) {
  var table = th.closest('table'), body = table.tBodies[0];
  var i = Array.prototype.indexOf.call(th.parentNode.children, th);
  var asc = th.getAttribute('data-asc') !== '1';
  th.setAttribute('data-asc', asc ? '1' : '0');
  var rows = Array.prototype.slice.call(body.rows);
  rows.sort(function (a, b) {
    var x = a.cells[i].textContent, y = b.cells[i].textContent;
    var nx = parseFloat(x), ny = parseFloat(y);
    var c = (!isNaN(nx) && !isNaN(ny)) ? nx - ny : x.localeCompare(y);
    if (isNaN(nx) !== isNaN(ny)) { c = isNaN(nx) ? 1 : -1; }
    return asc ? c : -c;
  });
  rows.forEach(function (r) { body.appendChild(r); });
}
"""


def _fmt(v) -> str:
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, float) and not math.isfinite(v):
        return "—"
    return f"{v:.4g}" if isinstance(v, (float, np.floating)) else str(v)


def _interval(lo, hi) -> str:
    """``[lo, hi]`` to 3 significant digits; ``∞`` for an unbounded end, ``—`` when unknown."""
    def one(v):
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return None
        return "∞" if math.isinf(v) else f"{v:.3g}"

    a, b = one(lo), one(hi)
    return "—" if a is None or b is None else f"[{a}, {b}]"


_CI = "pos_rmse median 95% CI"


def _wide(board: pd.DataFrame) -> pd.DataFrame:
    """One row per (task, plant, controller): median (and its interval)/p95 RMSE and peak,
    failures/runs."""
    b = board.copy()
    b["col"] = b["metric"] + " " + b["statistic"]
    w = b.pivot_table(index=["task", "plant", "controller"], columns="col", values="value",
                      aggfunc="first", sort=False).reset_index()
    if (b["statistic"] == "ci95_low").any():  # all-NaN (one seed): the pivot drops the column
        nan = pd.Series(np.nan, index=w.index)
        w[_CI] = [_interval(lo, hi) for lo, hi in zip(w.get("pos_rmse ci95_low", nan),
                                                         w.get("pos_rmse ci95_high", nan))]
    cols = ["task", "plant", "controller", "pos_rmse median", _CI, "pos_rmse p95",
            "pos_peak median", "pos_peak p95", "failures count", "runs count"]
    return w[[c for c in cols if c in w.columns]]


def _md_table(header, rows) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _score_rows(score: pd.DataFrame):
    if "rank" not in score.columns:
        return [[r.plant, r.controller, r.relative_rmse, r.tasks_compared, r.tasks_failed]
                for r in score.itertuples()]
    return [[r.plant, r.controller, r.relative_rmse,
             _interval(r.relative_rmse_low, r.relative_rmse_high), r.tasks_compared,
             r.tasks_failed, _pvalue(r.p_vs_best), r.rank] for r in score.itertuples()]


def _pvalue(p) -> str:
    if not isinstance(p, (float, np.floating)) or math.isnan(p):
        return "—"
    return "< 0.001" if p < 1e-3 else f"{p:.3f}"


def _score_header(score: pd.DataFrame) -> list[str]:
    if "rank" not in score.columns:
        return _SCORE_HEADER
    return [*_SCORE_HEADER[:3], "95% CI", *_SCORE_HEADER[3:], "p vs best (Holm)", "rank"]


_SCORE_HEADER = ["plant", "controller", "relative RMSE (median over tasks)", "tasks compared",
                 "tasks failed"]
_UNCERTAINTY_NOTE = ("95% CI: percentile bootstrap over seeds, the same resampled seeds for every "
                     "cell (paired), {resamples} resamples; '∞' where the cell fails in more than "
                     "2.5 % of them, '—' with one seed. p vs best: two-sided Wilcoxon signed-rank "
                     "test of the log position RMSE against the first row's, paired by task and "
                     "seed (a failed run worse than any flight), Holm-corrected over the plant. "
                     "rank: controllers not significantly different at 5 % share a rank, tiered "
                     "from the best down (docs/leaderboard.md).")
_SCORE_NOTE = ("Score: per plant, the median over tasks of the controller's median position "
               "RMSE divided by the reference's ({ref}), over the tasks both flew with at most "
               "half their runs failed; 'tasks failed' counts the tasks where more than half "
               "its runs failed (diverged, or a position error above {bound} m on some axis "
               "after the first 2 s). Lower is better; the per-task tables below are the result, "
               "the score only a summary.")


def _engine(result) -> str:
    """``"; RotorPy engine NAME"`` when RotorPy's plants were flown, else empty."""
    engine = getattr(result, "rotorpy_engine", None)
    return f"; RotorPy engine {engine}" if engine else ""


def _uncertainty_note(score: pd.DataFrame) -> str:
    from quadsmc.report.statistics import RESAMPLES

    return _UNCERTAINTY_NOTE.format(resamples=RESAMPLES) if "rank" in score.columns else ""


def _side_by_side(comparison: pd.DataFrame, plant: str, split: str):
    """Header and rows of one plant's and task group's ``auto`` | benchmark-tuned table."""
    g = comparison[(comparison.plant == plant) & (comparison.split == split)]
    a = g[g.gains == "auto"].set_index("controller")
    t = g[g.gains == "benchmark-tuned"].set_index("controller")
    ctrls = list(dict.fromkeys([*t.index, *a.index]))
    header = ["controller", "auto: relative RMSE", "95% CI", "failed", "rank",
              "tuned: relative RMSE", "95% CI", "failed", "rank"]
    rows = []
    for c in ctrls:
        row = [c]
        for side in (a, t):
            if c in side.index:
                r = side.loc[c]
                row += [r.relative_rmse, _interval(r.relative_rmse_low, r.relative_rmse_high),
                        int(r.tasks_failed), int(r["rank"])]
            else:
                row += ["—"] * 4
        rows.append(row)
    return header, rows


def _tau_line(kendall: pd.DataFrame, plant: str, split: str) -> str:
    k = kendall[(kendall.plant == plant) & (kendall.split == split)]
    if not len(k) or not np.isfinite(k["tau"].iloc[0]):
        return "Kendall's τ between the two rankings: — (fewer than two controllers)."
    r = k.iloc[0]
    return (f"Kendall's τ between the two rankings: {r.tau:.2f} (p = {_pvalue(r.p)}, "
            f"{int(r.controllers)} controllers).")


_TUNING_HEADER = ["plant", "controller", "cost at auto", "cost tuned", "evaluations",
                  "wall time (s)", "gains file"]


def _tuning_rows(tuning: pd.DataFrame):
    return [[r.plant, r.controller, r.start_cost, r.cost, int(r.evaluations),
             round(float(r.wall_time_s), 1), r.file] for r in tuning.itertuples()]


def _tuning_note(result) -> str:
    s = result.tuning_setup
    return (f"Every controller tuned by the same optimizer ({s['optimizer']}), budget "
            f"({s['budget']} candidates of {s['population']} per generation), box (each tuned "
            f"gain g0·10^z, z in [−{s['box_decades']:g}, {s['box_decades']:g}], g0 its auto gain "
            f"on the plant) and cost ({s['cost']}), on the training tasks "
            f"{', '.join(s['tasks'])} at {s['seeds']} training seed(s) each (runs {s['runs']} of "
            f"campaign seed {s['seed']}, disjoint from the evaluation seeds); one gain set per "
            "controller and plant. Scores below are on the evaluation seeds: the training "
            "tasks apart from the held-out tasks "
            f"({', '.join(s['held_out']) or 'none'}).")


def leaderboard_markdown(result, *, quick: bool, seeds: int, bound: float) -> str:
    """The text of ``leaderboard.md``."""
    w = _wide(result.leaderboard)
    ref = result.score["reference"].iloc[0] if len(result.score) else "—"
    parts = ["# quadsmc benchmark — leaderboard\n",
             (f"{seeds} seed(s) per cell{', quick (5 s tasks)' if quick else ''}; "
              f"gains {getattr(result, 'gains', 'auto')}{_engine(result)}; "
              f"wall time {result.wall_time:.1f} s.\n"),
             "## Score\n", _SCORE_NOTE.format(ref=ref, bound=bound) + "\n",
             _uncertainty_note(result.score) + "\n",
             _md_table(_score_header(result.score), _score_rows(result.score)) + "\n"]
    if len(result.score):
        parts += ["![Scores with their 95% intervals](leaderboard-scores.png)\n",
                  "![Controller × task, relative RMSE](leaderboard-heatmap.png)\n"]
    comparison = getattr(result, "comparison", None)
    if comparison is not None and len(comparison):
        parts += ["## Tuned on the benchmark\n", _tuning_note(result) + "\n",
                  _md_table(_TUNING_HEADER, _tuning_rows(result.tuning)) + "\n",
                  "## Auto and benchmark-tuned, side by side\n",
                  ("Each score relative to the reference at the same gains (auto to auto, tuned "
                   "to tuned); the full tuned leaderboard is in benchmark-tuned/.\n"),
                  "![auto and benchmark-tuned scores](leaderboard-tuned.png)\n"]
        for plant, split in comparison[["plant", "split"]].drop_duplicates().itertuples(
                index=False):
            parts.append(f"### {plant}, {split}\n")
            parts.append(_md_table(*_side_by_side(comparison, plant, split)) + "\n")
            parts.append(_tau_line(result.kendall, plant, split) + "\n")
    parts += ["## Per task\n", ("Position RMSE and peak error after 2 s (m) over the runs that "
                                "did not fail; failures of runs.\n")]
    for task, g in w.groupby("task", sort=False):
        parts.append(f"### {task}\n")
        parts.append(_md_table(list(g.columns[1:]), g.iloc[:, 1:].itertuples(index=False)) + "\n")
    if result.cannot:
        parts.append("## Not flown\n")
        parts += [f"- {t} / {p} / {c}: {why}" for (t, p, c), why in result.cannot.items()]
        parts.append("")
    return "\n".join(parts)


def task_figure(runs: pd.DataFrame, task: str) -> bytes:
    """PNG of the task's position RMSE distribution per controller (one panel per plant);
    failed runs are counted in the labels, not drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = runs[runs["task"] == task]
    plants = list(dict.fromkeys(g["plant"]))
    fig, axes = plt.subplots(1, len(plants), figsize=(4.5 * len(plants) + 2, 4), squeeze=False)
    for ax, plant in zip(axes[0], plants):
        gp = g[g["plant"] == plant]
        ctrls = list(dict.fromkeys(gp["controller"]))
        data = [gp[(gp.controller == c) & ~gp.failed]["pos_rmse"].to_numpy(float) for c in ctrls]
        fails = [int(gp[gp.controller == c]["failed"].sum()) for c in ctrls]
        pos = np.arange(len(ctrls))
        for p, d in zip(pos, data):
            if d.size:
                ax.boxplot(d, positions=[p], widths=0.6, showfliers=True)
                ax.plot(np.full(d.size, p), d, ".", color="tab:blue", alpha=0.6)
        ax.set_xticks(pos, [f"{c} ({f}F)" if f else c for c, f in zip(ctrls, fails)],
                        rotation=60, ha="right", fontsize=7)
        ax.set_xlim(-0.7, len(ctrls) - 0.3)
        ax.set_yscale("log")
        ax.set_ylabel("position RMSE (m)")
        ax.set_title(f"{task} on {plant}", fontsize=9)
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def _png(fig) -> bytes:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def relative_cells(board: pd.DataFrame, score: pd.DataFrame, plant: str):
    """``(controllers, tasks, ratio, failed, flown)`` of one plant: each cell's median position
    RMSE over the reference's on the same task (NaN where either failed or was not flown),
    whether the cell failed (more than half its runs), whether it was flown; controllers in
    the score's order.

    Examples
    --------
    >>> b = pd.DataFrame({"task": "t", "plant": "p", "controller": ["r", "c"] * 3,
    ...                   "metric": ["pos_rmse"] * 2 + ["failures"] * 2 + ["runs"] * 2,
    ...                   "statistic": ["median"] * 2 + ["count"] * 4,
    ...                   "value": [2.0, 1.0, 0, 0, 3, 3]})
    >>> s = pd.DataFrame({"plant": "p", "controller": ["c", "r"], "reference": "r"})
    >>> relative_cells(b, s, "p")[2].tolist()
    [[0.5], [1.0]]
    """
    sp = score[score["plant"] == plant]
    ctrls = list(sp["controller"])
    ref = sp["reference"].iloc[0]
    g = board[board["plant"] == plant]
    tasks = list(dict.fromkeys(g["task"]))

    def grid(metric, statistic):
        v = g[(g.metric == metric) & (g.statistic == statistic)].pivot_table(
            index="controller", columns="task", values="value", aggfunc="first")
        return v.reindex(index=ctrls, columns=tasks).to_numpy(float)

    med, fails, n = grid("pos_rmse", "median"), grid("failures", "count"), grid("runs", "count")
    flown = ~np.isnan(n)
    failed = flown & (fails > n / 2)
    r = ctrls.index(ref)
    ok = flown & ~failed
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(ok & ok[r] & (med[r] > 0), med / med[r], np.nan)
    return ctrls, tasks, ratio, failed, flown


def heatmap_figure(board: pd.DataFrame, score: pd.DataFrame) -> bytes:
    """PNG: controller × task of each plant (one panel per plant), coloured by the cell's median
    position RMSE relative to the reference's on that task (log scale, green below 1); a
    failed cell is grey and marked F, a cell not flown is blank."""
    from matplotlib.colors import LogNorm

    plt = _pyplot()
    plants = list(dict.fromkeys(score["plant"]))
    cells = [relative_cells(board, score, p) for p in plants]
    width = max(len(c[1]) for c in cells) * 0.62 + 3.2
    heights = [len(c[0]) * 0.32 + 1.6 for c in cells]
    fig, axes = plt.subplots(len(plants), 1, figsize=(width, sum(heights)), squeeze=False,
                             gridspec_kw={"height_ratios": heights})
    norm = LogNorm(vmin=10 ** -1.5, vmax=10 ** 1.5)
    cmap = plt.get_cmap("RdYlGn_r").with_extremes(bad="white")
    for ax, plant, (ctrls, tasks, ratio, failed, flown) in zip(axes[:, 0], plants, cells):
        shown = np.clip(ratio, norm.vmin, norm.vmax)
        im = ax.imshow(np.ma.masked_invalid(shown), cmap=cmap, norm=norm, aspect="auto")
        for i, j in itertools.product(range(len(ctrls)), range(len(tasks))):
            if failed[i, j]:
                ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, facecolor="0.6",
                                           hatch="///", edgecolor="0.4", lw=0))
                ax.text(j, i, "F", ha="center", va="center", fontsize=8, weight="bold")
            elif np.isfinite(ratio[i, j]):
                ax.text(j, i, f"{ratio[i, j]:.2g}", ha="center", va="center", fontsize=6.5)
            elif flown[i, j]:
                ax.text(j, i, "·", ha="center", va="center", fontsize=8)
        ax.set_xticks(range(len(tasks)), tasks, rotation=45, ha="right", fontsize=7)
        ax.set_yticks(range(len(ctrls)), ctrls, fontsize=7)
        ax.set_title(f"{plant}: median position RMSE ÷ "
                     f"{score[score.plant == plant]['reference'].iloc[0]}'s", fontsize=9)
        bar = fig.colorbar(im, ax=ax, fraction=0.025, pad=0.01)
        bar.ax.yaxis.set_major_formatter(_plain())
        bar.ax.tick_params(labelsize=7)
    return _png(fig)


def _plain():
    """Tick labels of a log axis as plain numbers (0.1, 1, 10), not powers of ten."""
    from matplotlib.ticker import FuncFormatter

    return FuncFormatter(lambda v, _: f"{v:g}")


def _log_x(ax):
    from matplotlib.ticker import LogLocator, NullFormatter

    ax.set_xscale("log")
    ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 3.0, 5.0)))
    ax.xaxis.set_major_formatter(_plain())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.tick_params(axis="x", labelsize=7)


def _errorbars(ax, y, value, lo, hi, **style):
    """Points at ``value`` with their intervals; an unbounded end drawn to the axis edge."""
    value, lo, hi = (np.asarray(v, dtype=float) for v in (value, lo, hi))
    have = np.isfinite(lo) & np.isfinite(value)
    top = np.where(np.isinf(hi), np.nanmax(np.r_[value[np.isfinite(value)], 1.0]) * 30, hi)
    ax.errorbar(value[have], y[have], xerr=[value[have] - lo[have], top[have] - value[have]],
                fmt="none", capsize=2, lw=1, color=style.get("color"))
    ax.plot(value, y, linestyle="none", **style)


def scores_figure(score: pd.DataFrame) -> bytes:
    """PNG: each plant's scores (relative RMSE, log scale) with their 95 % intervals, best at
    the top, the shared rank beside each; a controller that failed tasks is drawn hollow."""
    plt = _pyplot()
    plants = list(dict.fromkeys(score["plant"]))
    n = max(len(score[score.plant == p]) for p in plants)
    fig, axes = plt.subplots(1, len(plants), figsize=(4.6 * len(plants), 0.3 * n + 1.6),
                             squeeze=False)
    for ax, plant in zip(axes[0], plants):
        sp = score[score["plant"] == plant].reset_index(drop=True)
        y = -np.arange(len(sp), dtype=float)
        have = "relative_rmse_low" in sp
        lo = sp["relative_rmse_low"] if have else sp["relative_rmse"]
        hi = sp["relative_rmse_high"] if have else sp["relative_rmse"]
        failed = sp["tasks_failed"].to_numpy() > 0
        for mask, face in ((~failed, "tab:blue"), (failed, "white")):
            _errorbars(ax, y[mask], sp["relative_rmse"][mask], lo[mask], hi[mask], marker="o",
                       color="tab:blue", markerfacecolor=face, markersize=5)
        labels = [f"{c} (#{r})" if "rank" in sp else c
                  for c, r in zip(sp["controller"], sp.get("rank", sp.index))]
        labels = [lab + (f", {k} failed" if k else "") for lab, k in zip(labels, sp["tasks_failed"])]
        ax.set_yticks(y, labels, fontsize=7)
        ax.axvline(1.0, color="0.5", lw=0.8, ls="--")
        _log_x(ax)
        ax.margins(x=0.08)
        ax.set_xlabel(f"relative RMSE (× {sp['reference'].iloc[0]}'s)", fontsize=8)
        ax.set_title(f"{plant}: score and 95% interval (#rank)", fontsize=9)
        ax.grid(True, axis="x", which="both", alpha=0.3)
    return _png(fig)


def comparison_figure(comparison: pd.DataFrame, kendall: pd.DataFrame) -> bytes:
    """PNG: per plant (rows) and task group (training tasks on their evaluation seeds,
    held-out tasks; columns) the ``auto`` and benchmark-tuned scores of every controller with
    their intervals, Kendall's τ between the two rankings in the title."""
    plt = _pyplot()
    plants = list(dict.fromkeys(comparison["plant"]))
    splits = list(dict.fromkeys(comparison["split"]))
    n = comparison.groupby(["plant", "split"])["controller"].nunique().max()
    fig, axes = plt.subplots(len(plants), len(splits), squeeze=False,
                             figsize=(4.8 * len(splits), (0.32 * n + 1.4) * len(plants)))
    styles = {"auto": dict(marker="o", color="tab:gray"),
              "benchmark-tuned": dict(marker="s", color="tab:red")}
    for (i, plant), (j, split) in itertools.product(enumerate(plants), enumerate(splits)):
        ax = axes[i, j]
        g = comparison[(comparison.plant == plant) & (comparison.split == split)]
        ctrls = list(dict.fromkeys(g[g.gains == "benchmark-tuned"]["controller"]))
        ctrls += [c for c in dict.fromkeys(g["controller"]) if c not in ctrls]
        labels = list(ctrls)
        for k, (gains, style) in enumerate(styles.items()):
            h = g[g.gains == gains].set_index("controller").reindex(ctrls)
            y = -np.arange(len(ctrls), dtype=float) + (0.15 if k == 0 else -0.15)
            _errorbars(ax, y, h["relative_rmse"], h["relative_rmse_low"],
                       h["relative_rmse_high"], markersize=4, label=gains, **style)
            short = "auto" if gains == "auto" else "tuned"
            labels = [lab + (f" ({short}: {int(f)} failed)" if f > 0 else "")
                      for lab, f in zip(labels, h["tasks_failed"].fillna(0))]
        ax.set_yticks(-np.arange(len(ctrls), dtype=float), labels, fontsize=7)
        ax.margins(x=0.08)
        _log_x(ax)
        ax.axvline(1.0, color="0.5", lw=0.8, ls="--")
        kt = kendall[(kendall.plant == plant) & (kendall.split == split)]
        tau = f", Kendall τ = {kt['tau'].iloc[0]:.2f}" if len(kt) and np.isfinite(
            kt["tau"].iloc[0]) else ""
        ax.set_title(f"{plant}, {split}{tau}", fontsize=9)
        ax.grid(True, axis="x", which="both", alpha=0.3)
        if i == 0 and j == 0:
            ax.legend(fontsize=7, loc="lower right")
    return _png(fig)


def _html_table(header, rows) -> str:
    head = "".join(f'<th onclick="quadsmcSort(this)" title="sort">{_e(h)}</th>' for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_e(_fmt(c))}</td>" for c in r) + "</tr>" for r in rows)
    return (f'<div class="scroll"><table class="sortable"><thead><tr>{head}</tr></thead>'
            f"<tbody>{body}</tbody></table></div>")


def leaderboard_figures(result) -> dict[str, bytes]:
    """The leaderboard's own figures as PNG bytes, by file name: ``leaderboard-heatmap.png``
    (:func:`heatmap_figure`), ``leaderboard-scores.png`` (:func:`scores_figure`) and, when
    tuned, ``leaderboard-tuned.png`` (:func:`comparison_figure`)."""
    if not len(result.score):
        return {}
    out = {"leaderboard-heatmap.png": heatmap_figure(result.leaderboard, result.score),
           "leaderboard-scores.png": scores_figure(result.score)}
    comparison = getattr(result, "comparison", None)
    if comparison is not None and len(comparison):
        out["leaderboard-tuned.png"] = comparison_figure(comparison, result.kendall)
    return out


_CAPTIONS = {
    "leaderboard-heatmap.png": ("Controller × task, per plant: the cell's median position RMSE "
                                "relative to the reference's on the same task (log colour "
                                "scale, green better); F: more than half the runs failed; ·: "
                                "no ratio (the reference failed or did not fly the task); "
                                "blank: not flown."),
    "leaderboard-scores.png": ("Scores with their 95% paired bootstrap intervals; #k: the shared "
                               "rank (not significantly different controllers share one); "
                               "hollow: the controller failed some tasks."),
    "leaderboard-tuned.png": ("auto (grey) and benchmark-tuned (red) scores side by side, on the "
                              "training tasks' evaluation seeds and on the held-out tasks, "
                              "Kendall's τ between the two rankings in each title."),
}


def _figure_html(name: str, png: bytes) -> str:
    import base64

    data = base64.b64encode(png).decode("ascii")
    return (f'<figure><img src="data:image/png;base64,{data}" alt="{_e(name)}">'
            f"<figcaption>{_e(_CAPTIONS[name])}</figcaption></figure>")


def render_leaderboard(result, *, quick: bool, seeds: int, bound: float,
                       figures: dict | None = None) -> str:
    """The HTML text of ``leaderboard.html`` (``figures``: :func:`leaderboard_figures`,
    drawn here when not given)."""
    import base64

    figures = leaderboard_figures(result) if figures is None else figures
    w = _wide(result.leaderboard)
    ref = result.score["reference"].iloc[0] if len(result.score) else "—"
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             "<title>quadsmc benchmark — leaderboard</title>",
             f"<style>{_CSS} th {{ cursor: pointer; }}</style></head><body>",
             "<h1>quadsmc benchmark — leaderboard</h1>",
             '<p id="img-status">images loaded: (script did not run)</p>',
             (f"<p>{seeds} seed(s) per cell{', quick (5 s tasks)' if quick else ''}; gains "
              f"{_e(getattr(result, 'gains', 'auto'))}{_e(_engine(result))}; "
              f"wall time {result.wall_time:.1f} s. "
              "Click a column header to sort.</p>"),
             '<section id="score"><h2>Score</h2>',
             f"<p>{_e(_SCORE_NOTE.format(ref=ref, bound=bound))}</p>",
             f"<p>{_e(_uncertainty_note(result.score))}</p>",
             _html_table(_score_header(result.score), _score_rows(result.score))]
    parts += [_figure_html(k, figures[k]) for k in ("leaderboard-scores.png",
                                                    "leaderboard-heatmap.png") if k in figures]
    parts.append("</section>")
    comparison = getattr(result, "comparison", None)
    if comparison is not None and len(comparison):
        parts += ['<section id="tuned"><h2>Tuned on the benchmark</h2>',
                  f"<p>{_e(_tuning_note(result))}</p>",
                  _html_table(_TUNING_HEADER, _tuning_rows(result.tuning)),
                  "<h3>auto and benchmark-tuned, side by side</h3>",
                  "<p>Each score relative to the reference at the same gains; the full tuned "
                  'leaderboard: <a href="benchmark-tuned/leaderboard.html">benchmark-tuned/'
                  "</a>.</p>"]
        if "leaderboard-tuned.png" in figures:
            parts.append(_figure_html("leaderboard-tuned.png", figures["leaderboard-tuned.png"]))
        for plant, split in comparison[["plant", "split"]].drop_duplicates().itertuples(
                index=False):
            parts.append(f"<h4>{_e(plant)}, {_e(split)}</h4>")
            parts.append(_html_table(*_side_by_side(comparison, plant, split)))
            parts.append(f"<p>{_e(_tau_line(result.kendall, plant, split))}</p>")
        parts.append("</section>")
    parts += ['<section id="all"><h2>All cells</h2>',
              _html_table(list(w.columns), w.itertuples(index=False)), "</section>"]
    for task in dict.fromkeys(w["task"]):
        png = base64.b64encode(task_figure(result.runs, task)).decode("ascii")
        parts.append(f'<section class="task" id="task-{_e(task)}"><h2>{_e(task)}</h2>'
                     f'<figure><img src="data:image/png;base64,{png}" alt="{_e(task)}">'
                     f"<figcaption>Position RMSE per run and controller (log scale); (kF): k "
                     f"failed runs, not drawn.</figcaption></figure></section>")
    if result.cannot:
        parts.append('<section id="cannot"><h2>Not flown</h2><ul>')
        parts += [f"<li>{_e(t)} / {_e(p)} / {_e(c)}: {_e(why)}</li>"
                  for (t, p, c), why in result.cannot.items()]
        parts.append("</ul></section>")
    parts.append(f"<script>{_SCRIPT}{_SORT}</script></body></html>")
    return "\n".join(parts)


def write_leaderboard(result, out, *, quick: bool, seeds: int, bound: float) -> list[Path]:
    """Write into ``out``: ``leaderboard.csv`` (long: task, plant, controller, metric,
    statistic, value), ``score.csv`` (the score with its intervals, p-values and ranks),
    ``leaderboard.md``, ``leaderboard.html``, ``runs.csv`` (per run), the figures of
    :func:`leaderboard_figures` and, when tuned, ``comparison.csv`` (``auto`` and
    benchmark-tuned scores per task group), ``kendall.csv`` and ``tuning.csv``; ``bound`` is
    the failure bound the study used, m."""
    out = Path(out)
    figures = leaderboard_figures(result)
    tables = {"leaderboard.csv": result.leaderboard, "runs.csv": result.runs,
              "score.csv": result.score}
    for name in ("comparison", "kendall", "tuning"):
        table = getattr(result, name, None)
        if table is not None and len(table):
            tables[f"{name}.csv"] = table
    files = [atomic_write(out / name, lambda p, t=t: t.to_csv(p, index=False, float_format="%.17g"))
             for name, t in tables.items()]
    files += [atomic_write(out / name, lambda p, b=b: Path(p).write_bytes(b))
              for name, b in figures.items()]
    files += [
        atomic_write(out / "leaderboard.md", lambda p: Path(p).write_text(
            leaderboard_markdown(result, quick=quick, seeds=seeds, bound=bound))),
        atomic_write(out / "leaderboard.html", lambda p: Path(p).write_text(
            render_leaderboard(result, quick=quick, seeds=seeds, bound=bound, figures=figures))),
    ]
    return files


def limits_figure(table: pd.DataFrame) -> bytes:
    """PNG: failure point per controller, one panel per disturbance kind and one row of panels
    per plant; a hatched bar at the top of the range means the whole range was survived."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = list(dict.fromkeys(table["kind"]))
    if "plant" not in table:
        table = table.assign(plant="quadsmc")
    plants = list(dict.fromkeys(table["plant"]))
    fig, axes = plt.subplots(len(plants), len(kinds), figsize=(3.2 * len(kinds), 4 * len(plants)),
                             squeeze=False)
    for row, plant in zip(axes, plants):
        for ax, kind in zip(row, kinds):
            g = table[(table["kind"] == kind) & (table["plant"] == plant)]
            pos = np.arange(len(g))
            survived = g["failure_point"].isna().to_numpy()
            h = np.where(survived, g["bracket_high"], g["failure_point"]).astype(float)
            bars = ax.bar(pos, h, color=np.where(survived, "lightgray", "tab:blue"))
            for b, s in zip(bars, survived):
                if s:
                    b.set_hatch("//")
            ax.set_xticks(pos, list(g["controller"]), rotation=70, ha="right", fontsize=7)
            ax.set_title(f"{kind} ({g['unit'].iloc[0]})" if len(g) else kind, fontsize=9)
            ax.grid(True, axis="y", alpha=0.3)
        if len(plants) > 1:
            row[0].set_ylabel(plant, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def write_limits(table: pd.DataFrame, out, *, bound: float, seeds: int) -> list[Path]:
    """``limits.csv``, ``limits.md`` (failure point per controller and kind, delay margin)
    and ``limits.png`` into ``out``."""
    out = Path(out)
    if "plant" not in table:
        table = table.assign(plant="quadsmc")
    piv = table.assign(shown=[(">" + _fmt(h)) if not math.isfinite(f) else _fmt(f)
                              for f, h in zip(table["failure_point"], table["bracket_high"])])
    wide = piv.pivot(index=["plant", "controller"], columns="kind", values="shown")
    wide = wide.reindex(pd.MultiIndex.from_frame(table[["plant", "controller"]].drop_duplicates()))
    delay = table[table["kind"] == "delay"].set_index(["plant", "controller"])["survived"]
    header = ["plant", "controller",
              *[f"{k} ({table[table.kind == k].unit.iloc[0]})" for k in wide.columns]]
    rows = [[p, c, *wide.loc[(p, c)].tolist()] for p, c in wide.index]
    text = "\n".join([
        "# quadsmc benchmark — failure points\n",
        (f"Smallest intensity at which more than half of {seeds} seeds fail (diverge, or a "
         f"position error above {bound} m on some axis after 2 s), by bisection; '>x': the "
         "whole range up to x was survived.\n"), _md_table(header, rows) + "\n",
        "Delay margin (largest measurement delay survived, s): "
        + ", ".join(f"{c} on {p} {_fmt(v)}" for (p, c), v in delay.items()) + "\n"])
    return [
        atomic_write(out / "limits.csv",
                     lambda p: table.to_csv(p, index=False, float_format="%.17g")),
        atomic_write(out / "limits.md", lambda p: Path(p).write_text(text)),
        atomic_write(out / "limits.png", lambda p: Path(p).write_bytes(limits_figure(table))),
    ]
