"""What one benchmark run came to: its position RMSE, peak error and whether it failed.

Shared by the leaderboard (:mod:`quadsmc.studies.benchmark`) and the tuning on the benchmark
(:mod:`quadsmc.studies.benchmark_tuning`), so that both judge a run by the same rule.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["FAIL_BOUND", "per_run"]

#: A run whose position error exceeds this on some axis after its first 2 s has failed, m.
FAIL_BOUND = 1.0


def per_run(table: pd.DataFrame) -> pd.DataFrame:
    """Per-run position metrics from a campaign's long runs table
    (:func:`quadsmc.studies.draws.simulate_runs`).

    Columns: controller, run, ``pos_rmse`` (√(rmse_x² + rmse_y² + rmse_z²), m), ``pos_peak``
    (the largest axis ``peak_after_2s``, m), ``diverged`` and ``failed`` (diverged, or
    ``pos_peak`` above :data:`FAIL_BOUND`; a run whose metrics are NaN has failed).

    Examples
    --------
    >>> rows = [(0, "c", ch, m, v) for ch in "xyz" for m, v in (("rmse", 0.1), ("peak_after_2s", 2.0))]
    >>> t = pd.DataFrame(rows + [(0, "c", "all", "diverged", 0.0)],
    ...                  columns=["run", "controller", "channel", "metric", "value"])
    >>> r = per_run(t)
    >>> round(float(r.pos_rmse[0]), 4), bool(r.failed[0])
    (0.1732, True)
    """
    wide = table.pivot_table(index=["controller", "run"], columns=["channel", "metric"],
                             values="value", aggfunc="first")

    def col(ch, m):  # a metric NaN in every run (all diverged) has no column after the pivot
        return (wide[(ch, m)].astype(float) if (ch, m) in wide.columns
                else pd.Series(np.nan, index=wide.index))

    rmse = np.sqrt(sum(col(c, "rmse") ** 2 for c in "xyz"))
    peak = np.maximum.reduce([col(c, "peak_after_2s").to_numpy() for c in "xyz"])
    div = table[table["metric"] == "diverged"].groupby(["controller", "run"])["value"].max()
    out = pd.DataFrame({"pos_rmse": rmse, "pos_peak": peak}).join(div.rename("diverged"))
    out["diverged"] = out["diverged"].fillna(0).astype(bool)
    out["failed"] = out["diverged"] | ~(out["pos_peak"] <= FAIL_BOUND)
    return out.reset_index()
