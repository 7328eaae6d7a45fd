"""Statistics of a campaign's per-run metrics: the quantile that keeps infinite values
(:func:`quantile`), the conditional value at risk of the upper tail (:func:`cvar`), and the
summary per controller, channel and metric that ``summary.csv`` holds (:func:`summarize`).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

__all__ = ["cvar", "quantile", "summarize"]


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
