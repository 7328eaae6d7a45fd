"""Uncertainty of a leaderboard: paired bootstrap intervals, Holm's step-down correction,
paired signed-rank tiers and Kendall's τ between two rankings.

Every function takes plain arrays; the benchmark's use of them is in
:mod:`quadsmc.studies.benchmark` (``score_uncertainty``) and docs/leaderboard.md.

- **Paired bootstrap** (:func:`paired_bootstrap`): the seeds of a benchmark are its
  independent units, and every controller flies the same seeds (the same draws), so a
  resample draws *seed indices* with replacement and every cell of the table is recomputed
  on the same indices — the SciPy :func:`scipy.stats.bootstrap` percentile interval of a
  statistic written as a function of those indices.
- **Holm** (:func:`holm`): step-down family-wise correction of m p-values.
- **Tiers** (:func:`tiers`): the best entry and every entry not significantly different
  from it (Holm-corrected paired tests against it) share rank 1; the rest are tiered again
  from their own best, so entries whose difference is not significant share a rank.
- **Kendall's τ** (:func:`kendall_tau`): τ-b between two rankings of the same entries.

Examples
--------
>>> holm([0.01, 0.04, 0.03]).round(3).tolist()
[0.03, 0.06, 0.06]
>>> kendall_tau([1, 2, 3, 4], [1, 2, 4, 3])[0]
0.6666666666666669
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence

import numpy as np

__all__ = ["LEVEL", "RESAMPLES", "holm", "kendall_tau", "median_interval", "paired_bootstrap",
           "signed_rank_p", "tiers"]

#: Confidence level of every interval.
LEVEL = 0.95
#: Bootstrap resamples of every interval (the percentile's Monte Carlo error at 2.5 % is
#: about √(0.025·0.975/R) ≈ 0.002 in probability).
RESAMPLES = 4999


def paired_bootstrap(statistic: Callable[[np.ndarray], np.ndarray], n: int, *,
                     level: float = LEVEL, resamples: int = RESAMPLES,
                     seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Percentile bootstrap interval of a statistic of ``n`` paired seeds.

    ``statistic(idx)`` receives resampled seed indices, an integer array of shape ``(R, n)``
    (each row one resample, drawn with replacement from ``0 … n−1``), and returns the
    statistic of each resample with the resample axis **last**: shape ``(…, R)``. Writing
    every quantity of a table as a function of the same indices keeps the comparison paired:
    one resample draws the same seeds for every controller and task.

    Parameters
    ----------
    statistic : callable
        ``idx (R, n) -> array (…, R)``.
    n : int
        Seeds (≥ 2).
    level : float
        Confidence level.
    resamples : int
        Bootstrap resamples.
    seed : int
        Seeds the resampling (the interval is reproducible).

    Returns
    -------
    low, high : ndarray, shape (…)
        The interval of each entry of the statistic; NaN where the statistic is NaN in the
        resamples that decide it.

    Raises
    ------
    ValueError
        ``n < 2``: a single seed has no spread to resample.

    Notes
    -----
    The percentile method, not BCa: the BCa acceleration comes from a jackknife, and the
    jackknife of a median of 10 seeds takes only two or three values, so it is unstable at the
    seed counts a benchmark affords; the percentile interval is also invariant under the
    log and ratio transforms the scores are read in.

    Examples
    --------
    >>> x = np.array([3.0, 1.0, 2.0, 5.0, 4.0])
    >>> lo, hi = paired_bootstrap(lambda idx: np.median(x[idx], axis=-1), 5, resamples=999)
    >>> bool(x.min() <= lo <= np.median(x) <= hi <= x.max())
    True
    """
    from scipy.stats import bootstrap

    if not (isinstance(n, (int, np.integer)) and n >= 2):
        raise ValueError(f"n = {n!r}: a bootstrap interval needs at least 2 seeds")

    def stat(idx, axis=-1):
        idx = np.moveaxis(np.asarray(idx), axis, -1).astype(np.intp)
        return statistic(idx.reshape(-1, n))

    with warnings.catch_warnings():
        # All-NaN slices (a cell that failed in a resample) and degenerate distributions
        # (a reference's ratio, always 1) are expected, and come back as NaN or a point.
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.filterwarnings("ignore", message=".*degenerate.*")
        res = bootstrap((np.arange(n),), stat, vectorized=True, n_resamples=int(resamples),
                        confidence_level=level, method="percentile", rng=int(seed),
                        batch=500)
    return np.asarray(res.confidence_interval.low), np.asarray(res.confidence_interval.high)


def median_interval(values, *, level: float = LEVEL, resamples: int = RESAMPLES,
                    seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the median of ``values`` (one sample).

    Examples
    --------
    >>> lo, hi = median_interval([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7], resamples=999)
    >>> 0.1 <= lo < 0.4 < hi <= 0.7
    True
    """
    x = np.asarray(values, dtype=float)
    lo, hi = paired_bootstrap(lambda idx: np.median(x[idx], axis=-1), x.size, level=level,
                              resamples=resamples, seed=seed)
    return float(lo), float(hi)


def holm(pvalues: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjusted p-values (family-wise error control).

    Sorted ascending, ``p̃_(i) = max_{j ≤ i} min(1, (m − j + 1) · p_(j))``; an adjusted
    p-value below α rejects at family-wise level α. NaN entries are left NaN and do not
    count in m.

    Examples
    --------
    >>> holm([0.04, 0.001, 0.5]).tolist()
    [0.08, 0.003, 0.5]
    """
    p = np.asarray(pvalues, dtype=float)
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(np.isfinite(p))
    m = ok.size
    if m:
        order = ok[np.argsort(p[ok], kind="stable")]
        scaled = np.minimum(1.0, (m - np.arange(m)) * p[order])
        out[order] = np.maximum.accumulate(scaled)
    return out


def signed_rank_p(a, b) -> float:
    """Two-sided Wilcoxon signed-rank p-value of paired samples ``a`` and ``b``.

    ``+inf`` stands for a failed run: it is worse than any finite value, and two failures are
    a tie (difference 0, dropped as Wilcoxon's zero method does). All differences zero (or
    fewer than one non-zero pair): p = 1, no evidence of a difference.

    Examples
    --------
    >>> signed_rank_p([1, 2, 3, 4, 5, 6, 7, 8], [2, 3, 4, 5, 6, 7, 8, 9]) < 0.01
    True
    >>> signed_rank_p([1.0, np.inf], [1.0, np.inf])
    1.0
    """
    from scipy.stats import wilcoxon

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    fa, fb = ~np.isfinite(a), ~np.isfinite(b)
    with np.errstate(invalid="ignore"):
        d = np.where(fa | fb, 0.0, a - b)
    # A failure outranks every finite difference: a magnitude above all of them keeps the
    # ranks the test uses (it reads only ranks and signs).
    big = 2.0 * (np.abs(d).max() if d.size else 0.0) + 1.0
    d = np.where(fa & ~fb, big, np.where(fb & ~fa, -big, d))
    if np.count_nonzero(d) < 1:
        return 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # small samples: SciPy notes the exact/normal switch
        return float(wilcoxon(d, zero_method="wilcox", alternative="two-sided").pvalue)


def tiers(order: Sequence, pvalue: Callable[[object, object], float], *,
          alpha: float = 1 - LEVEL) -> tuple[dict, dict]:
    """Shared ranks from paired tests against the best.

    ``order`` lists the entries best first (by their point scores). The first entry is the
    anchor; every remaining entry is tested against it (``pvalue(entry, anchor)``), the
    p-values Holm-corrected together (:func:`holm`); the anchor and the entries that follow
    it with an adjusted p-value ≥ ``alpha`` form a tier, which ends at the first entry
    significantly different from the anchor (so ranks never decrease down ``order``). The
    tier is removed and the rest tiered the same way from their own best. An entry's rank is
    one more than the number of entries in better tiers (competition ranking: 1, 1, 1, 4, …).

    Returns
    -------
    rank : dict
        Entry → rank.
    p_best : dict
        Entry → its Holm-adjusted p-value against the overall best (the first family);
        NaN for the best itself.

    Examples
    --------
    >>> p = {("b", "a"): 0.5, ("c", "a"): 0.001, ("d", "a"): 0.001, ("d", "c"): 0.9}
    >>> rank, _ = tiers("abcd", lambda x, y: p[(x, y)])
    >>> rank
    {'a': 1, 'b': 1, 'c': 3, 'd': 3}
    """
    left = list(order)
    rank: dict = {}
    p_best: dict = {}
    while left:
        anchor, rest = left[0], left[1:]
        adj = holm([pvalue(e, anchor) for e in rest])
        if not p_best:
            p_best = {anchor: math.nan, **dict(zip(rest, adj.tolist()))}
        differs = [p < alpha for p in adj] + [True]
        tier = [anchor] + rest[:differs.index(True)]
        for e in tier:
            rank[e] = len(order) - len(left) + 1
        left = [e for e in left if e not in tier]
    return {e: rank[e] for e in order}, p_best


def kendall_tau(rank_a: Sequence[float], rank_b: Sequence[float]) -> tuple[float, float]:
    """Kendall's τ-b between two rankings of the same entries, and its two-sided p-value.

    1: the same order, −1: reversed; ties (shared ranks) are handled by τ-b. Fewer than two
    entries, or a ranking that ties everything: NaN.

    Examples
    --------
    >>> kendall_tau([1, 2, 3], [3, 2, 1])[0]
    -1.0
    """
    from scipy.stats import kendalltau

    a, b = np.asarray(rank_a, dtype=float), np.asarray(rank_b, dtype=float)
    if a.size < 2 or np.unique(a).size < 2 or np.unique(b).size < 2:
        return math.nan, math.nan
    res = kendalltau(a, b, variant="b")
    return float(res.statistic), float(res.pvalue)
