"""Distribution plots of Monte Carlo campaigns: one figure per metric, controllers side by side.

Each figure draws, per controller, a violin of the finite per-run values with a box plot
over it (box: quartiles; whiskers: 5th and 95th percentiles; diamond: mean). Runs whose value
is NaN (diverged) or infinite (a settling time that never happens) cannot be drawn; their
counts are printed under the controller's name, so a controller never looks better by
losing its worst runs silently.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quadsmc.report.figures import _pyplot, save_figure

__all__ = ["plot_metric", "plot_distributions"]

_UNITS = {
    "rmse": "", "iae": "·s", "itae": "·s²", "sse": "", "peak_after_2s": "",
    "rise_time": "s", "settling_time": "s", "overshoot": "%", "diverged_at": "s",
}


def _label(channel: str, metric: str) -> str:
    if metric in ("rise_time", "settling_time", "overshoot", "diverged_at"):
        return f"{channel} {metric} [{_UNITS[metric]}]"
    if channel in ("x", "y", "z"):
        unit = "m"
    elif channel in ("phi", "theta", "psi"):
        unit = "rad"
    elif channel == "u4":
        unit = "N·m"
    elif channel.startswith("u"):
        unit = "N"
    else:
        return f"{metric}"
    if metric == "effort":
        return f"{channel} effort [{unit}²·s]"
    return f"{channel} {metric} [{unit}{_UNITS.get(metric, '')}]"


def plot_metric(runs, channel: str, metric: str, controllers=None, ax=None):
    """Distribution of one metric over the runs, one violin and box per controller.

    Parameters
    ----------
    runs : pandas.DataFrame
        Long per-run table with columns ``run, controller, channel, metric, value``.
    channel, metric : str
        The metric to draw (e.g. ``"z"``, ``"rmse"``).
    controllers : list of str, optional
        Controllers in drawing order; default their order of appearance.
    ax : matplotlib Axes, optional
        Axes to draw on; default a new figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _pyplot()
    sel = runs[(runs["channel"] == channel) & (runs["metric"] == metric)]
    names = list(controllers) if controllers is not None else list(dict.fromkeys(sel["controller"]))
    if ax is None:
        fig, ax = plt.subplots(figsize=(1.6 + 1.5 * len(names), 4.0))
    else:
        fig = ax.figure
    data, labels = [], []
    for name in names:
        v = sel.loc[sel["controller"] == name, "value"].to_numpy(dtype=float)
        finite = v[np.isfinite(v)]
        data.append(finite)
        notes = [f"n={finite.size}"]
        if np.isnan(v).any():
            notes.append(f"{int(np.isnan(v).sum())} diverged")
        if np.isinf(v).any():
            notes.append(f"{int(np.isinf(v).sum())} never")
        labels.append(f"{name}\n" + ", ".join(notes))
    pos = np.arange(1, len(names) + 1)
    drawn = [i for i, d in enumerate(data) if d.size > 1 and np.ptp(d) > 0]
    if drawn:
        parts = ax.violinplot([data[i] for i in drawn], positions=pos[drawn], showextrema=False,
                              widths=0.8)
        for body in parts["bodies"]:
            body.set_alpha(0.3)
    nonempty = [i for i, d in enumerate(data) if d.size]
    if nonempty:
        ax.boxplot([data[i] for i in nonempty], positions=pos[nonempty], whis=(5, 95),
                   widths=0.25, showmeans=True, showfliers=True,
                   meanprops={"marker": "D", "markersize": 4},
                   flierprops={"markersize": 2, "alpha": 0.5})
    ax.set_xticks(pos, labels, fontsize=8)
    ax.set_xlim(0.4, len(names) + 0.6)
    ax.set_ylabel(_label(channel, metric))
    ax.set_title(f"{channel}.{metric} over {sel['run'].nunique()} runs", fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    return fig


def plot_distributions(runs, metrics, out_dir, controllers=None, formats=("png",)) -> list[Path]:
    """One figure per ``channel.metric`` name in ``metrics``, written to ``out_dir``.

    Files are named ``<channel>_<metric>.<format>`` and written atomically. Metrics absent
    from ``runs`` (e.g. step metrics of a scenario without steps) are skipped.

    Returns
    -------
    list of Path
        The written files.
    """
    plt = _pyplot()
    out_dir = Path(out_dir)
    written = []
    for name in metrics:
        channel, _, metric = name.partition(".")
        if not ((runs["channel"] == channel) & (runs["metric"] == metric)).any():
            continue
        fig = plot_metric(runs, channel, metric, controllers=controllers)
        written += save_figure(fig, out_dir / f"{channel}_{metric}", formats=formats)
        plt.close(fig)
    return written
