"""The benchmark's outputs: ``leaderboard.csv`` (long), ``leaderboard.md`` and a self-contained
``leaderboard.html`` (sortable tables, one figure per task of the position RMSE distribution
per controller). Takes a result object (``quadsmc.studies.benchmark.BenchmarkResult``: ``runs``,
``leaderboard``, ``score``, ``cannot``, ``wall_time``); never imports the study.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pandas as pd

from quadsmc.integrity import atomic_write
from quadsmc.report.html import _CSS, _SCRIPT, _e

__all__ = [
    "leaderboard_markdown",
    "limits_figure",
    "render_leaderboard",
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


def _wide(board: pd.DataFrame) -> pd.DataFrame:
    """One row per (task, plant, controller): median/p95 RMSE and peak, failures/runs."""
    b = board.copy()
    b["col"] = b["metric"] + " " + b["statistic"]
    w = b.pivot_table(index=["task", "plant", "controller"], columns="col", values="value",
                      aggfunc="first", sort=False).reset_index()
    cols = ["task", "plant", "controller", "pos_rmse median", "pos_rmse p95", "pos_peak median",
            "pos_peak p95", "failures count", "runs count"]
    return w[[c for c in cols if c in w.columns]]


def _md_table(header, rows) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _score_rows(score: pd.DataFrame):
    return [[r.plant, r.controller, r.relative_rmse, r.tasks_compared, r.tasks_failed]
            for r in score.itertuples()]


_SCORE_HEADER = ["plant", "controller", "relative RMSE (median over tasks)", "tasks compared",
                 "tasks failed"]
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


def leaderboard_markdown(result, *, quick: bool, seeds: int, bound: float) -> str:
    """The text of ``leaderboard.md``."""
    w = _wide(result.leaderboard)
    ref = result.score["reference"].iloc[0] if len(result.score) else "—"
    parts = ["# quadsmc benchmark — leaderboard\n",
             (f"{seeds} seed(s) per cell{', quick (5 s tasks)' if quick else ''}; "
              f"gains {getattr(result, 'gains', 'auto')}{_engine(result)}; "
              f"wall time {result.wall_time:.1f} s.\n"),
             "## Score\n", _SCORE_NOTE.format(ref=ref, bound=bound) + "\n",
             _md_table(_SCORE_HEADER, _score_rows(result.score)) + "\n",
             "## Per task\n", ("Position RMSE and peak error after 2 s (m) over the runs that "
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


def _html_table(header, rows) -> str:
    head = "".join(f'<th onclick="quadsmcSort(this)" title="sort">{_e(h)}</th>' for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_e(_fmt(c))}</td>" for c in r) + "</tr>" for r in rows)
    return (f'<div class="scroll"><table class="sortable"><thead><tr>{head}</tr></thead>'
            f"<tbody>{body}</tbody></table></div>")


def render_leaderboard(result, *, quick: bool, seeds: int, bound: float) -> str:
    """The HTML text of ``leaderboard.html``."""
    import base64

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
             _html_table(_SCORE_HEADER, _score_rows(result.score)), "</section>",
             '<section id="all"><h2>All cells</h2>',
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
    """Write ``leaderboard.csv`` (long: task, plant, controller, metric, statistic, value),
    ``leaderboard.md``, ``leaderboard.html`` and ``runs.csv`` (per run) into ``out``;
    ``bound`` is the failure bound the study used, m."""
    out = Path(out)
    files = [
        atomic_write(out / "leaderboard.csv",
                     lambda p: result.leaderboard.to_csv(p, index=False, float_format="%.17g")),
        atomic_write(out / "runs.csv",
                     lambda p: result.runs.to_csv(p, index=False, float_format="%.17g")),
        atomic_write(out / "leaderboard.md", lambda p: Path(p).write_text(
            leaderboard_markdown(result, quick=quick, seeds=seeds, bound=bound))),
        atomic_write(out / "leaderboard.html", lambda p: Path(p).write_text(
            render_leaderboard(result, quick=quick, seeds=seeds, bound=bound))),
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
