"""The leaderboard's statistics (quadsmc.report.statistics) against closed forms, hand-worked
examples and independent small implementations."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.stats import binom

from quadsmc.report.statistics import (holm, kendall_tau, median_interval, paired_bootstrap,
                                       signed_rank_p, tiers)


def test_bootstrap_median_interval_is_the_binomial_closed_form():
    """For odd n the bootstrap median is an order statistic, and P(median* ≤ x_(k)) =
    P(Bin(n, k/n) ≥ (n+1)/2) exactly; the percentile interval's ends are the order
    statistics where that distribution crosses 2.5 % and 97.5 %."""
    n = 11
    x = np.sort(np.random.default_rng(4).lognormal(size=n))
    cdf = np.array([binom.sf((n + 1) // 2 - 1, n, k / n) for k in range(1, n + 1)])
    # No crossing near a boundary (the Monte Carlo error of 20 000 resamples is ~0.001).
    assert np.min(np.abs(cdf - 0.025)) > 0.005 and np.min(np.abs(cdf - 0.975)) > 0.005
    lo_k = int(np.argmax(cdf >= 0.025))
    hi_k = int(np.argmax(cdf >= 0.975))
    lo, hi = median_interval(np.random.default_rng(9).permutation(x), resamples=20000)
    assert (lo, hi) == (x[lo_k], x[hi_k])


def test_bootstrap_median_interval_covers_the_true_median_95_percent():
    """Exponential draws (median ln 2), 20 per sample: the 95 % interval covers ln 2 in about
    95 % of 300 samples (binomial 99 % band for 0.95: 0.91–0.98; percentile intervals of a
    median at n = 20 run slightly short, about 0.93)."""
    rng = np.random.default_rng(0)
    covered = 0
    for i in range(300):
        x = rng.exponential(size=20)
        lo, hi = median_interval(x, resamples=999, seed=i)
        covered += lo <= math.log(2) <= hi
    assert 0.88 <= covered / 300 <= 0.99


def test_paired_resamples_draw_the_same_seeds_for_every_series():
    """y = 2x run by run: paired resamples give the ratio of medians exactly 2 in every
    resample (unpaired ones would spread it)."""
    x = np.random.default_rng(1).lognormal(size=10)
    y = 2 * x
    lo, hi = paired_bootstrap(lambda idx: np.median(y[idx], -1) / np.median(x[idx], -1), 10,
                              resamples=999)
    assert lo == pytest.approx(2.0) and hi == pytest.approx(2.0)
    lo, hi = paired_bootstrap(lambda idx: np.stack([np.median(x[idx], -1),
                                                    np.median(y[idx], -1)]), 10, resamples=999)
    assert hi[1] == pytest.approx(2 * hi[0]) and lo[1] == pytest.approx(2 * lo[0])


def test_a_single_seed_has_no_interval():
    with pytest.raises(ValueError, match="at least 2 seeds"):
        paired_bootstrap(lambda idx: idx.mean(-1), 1)


def test_holm_on_known_p_values():
    # Sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1: 0.02, 0.03, 0.06, 0.04 → monotone 0.06.
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5]) == pytest.approx([0.5])
    assert holm([0.3, 0.4]) == pytest.approx([0.6, 0.6])
    out = holm([0.01, math.nan, 0.02])
    assert math.isnan(out[1]) and out[[0, 2]] == pytest.approx([0.02, 0.02])


@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=12), st.floats(0.001, 0.2))
def test_holm_rejects_what_the_step_down_procedure_rejects(p, alpha):
    """Holm's procedure as written: sort, reject p_(i) while p_(i) ≤ α/(m − i + 1), stop at
    the first that is not. The adjusted p-values reject the same set at α."""
    m = len(p)
    rejected = set()
    for i, j in enumerate(np.argsort(p, kind="stable")):
        if p[j] <= alpha / (m - i):
            rejected.add(int(j))
        else:
            break
    adj = holm(p)
    assert {j for j in range(m) if adj[j] <= alpha} == rejected
    assert np.all(adj >= np.asarray(p) - 1e-15) and np.all(adj <= np.minimum(1, m * np.asarray(p)) + 1e-15)


def test_kendall_tau_on_hand_rankings():
    # 4 entries, 6 pairs; swapping 1↔2 and 3↔4 makes 2 discordant: (4 − 2)/6.
    assert kendall_tau([1, 2, 3, 4], [2, 1, 4, 3])[0] == pytest.approx(1 / 3)
    assert kendall_tau([1, 2, 3], [1, 2, 3])[0] == pytest.approx(1.0)
    assert kendall_tau([1, 2, 3, 4, 5], [5, 4, 3, 2, 1])[0] == pytest.approx(-1.0)
    assert math.isnan(kendall_tau([1], [1])[0])


def test_kendall_tau_b_with_ties_by_its_formula():
    a, b = [1, 1, 2, 3, 4], [1, 2, 2, 4, 3]
    nc = nd = ta = tb = 0
    for i, j in itertools.combinations(range(5), 2):
        da, db = np.sign(a[i] - a[j]), np.sign(b[i] - b[j])
        if da == 0 and db == 0:
            continue
        if da == 0:
            ta += 1
        elif db == 0:
            tb += 1
        elif da == db:
            nc += 1
        else:
            nd += 1
    expected = (nc - nd) / math.sqrt((nc + nd + ta) * (nc + nd + tb))
    assert kendall_tau(a, b)[0] == pytest.approx(expected)


def test_signed_rank_treats_a_failure_as_worse_than_any_flight():
    a = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0])
    # b is better on every run but one, where a failed: still a clear difference...
    worse = np.r_[a[:7], np.inf]
    assert signed_rank_p(worse, a - 0.5) < 0.05
    # ...and a failure matched by a failure is a tie.
    assert signed_rank_p([np.inf, np.inf], [np.inf, np.inf]) == 1.0
    # Exact two-sided p of 8 pairs all the same sign: 2 / 2^8.
    assert signed_rank_p(a + 1, a) == pytest.approx(2 / 256)


def test_tiers_share_a_rank_when_not_significant():
    p = {("b", "a"): 0.20, ("c", "a"): 0.001, ("d", "a"): 0.002, ("e", "a"): 0.001,
         ("d", "c"): 0.5, ("e", "c"): 0.001}
    rank, p_best = tiers("abcde", lambda x, y: p[(x, y)])
    assert rank == {"a": 1, "b": 1, "c": 3, "d": 3, "e": 5}
    # The first family is Holm over b, c, d, e against a.
    assert p_best["b"] == pytest.approx(0.20) and p_best["c"] == pytest.approx(0.004)
    assert math.isnan(p_best["a"])
    # Tiers are contiguous in the score order: c differs from a, so d (not significantly
    # different from a, but listed after c) starts no earlier than c's tier.
    p = {("b", "a"): 0.5, ("c", "a"): 0.001, ("d", "a"): 0.4, ("d", "c"): 0.3}
    rank, _ = tiers("abcd", lambda x, y: p[(x, y)])
    assert rank == {"a": 1, "b": 1, "c": 3, "d": 3}
    assert list(rank.values()) == sorted(rank.values())


@given(st.integers(1, 9), st.data())
def test_tier_ranks_never_decrease_and_the_best_ranks_first(n, data):
    names = [f"c{i}" for i in range(n)]
    p = {(a, b): data.draw(st.floats(0, 1)) for a in names for b in names if a != b}
    rank, p_best = tiers(names, lambda a, b: p[(a, b)])
    values = [rank[c] for c in names]
    assert values[0] == 1 and values == sorted(values)
    # A rank is one more than the number of entries ranked strictly better.
    assert all(rank[c] == 1 + sum(r < rank[c] for r in values) for c in names)
