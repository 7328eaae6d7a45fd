"""Estimation metrics (SPEC §14.3): how well a logged estimate follows its logged truth.

Per channel, on the samples after a warm-up (default 2 s), with the truth y and estimate ŷ:

- ``est_rmse`` = sqrt(mean (ŷ − y)²), in the quantity's unit;
- ``est_nrmse`` = est_rmse / std(y) (NaN when the truth is constant: nothing to explain);
- ``est_r2`` = 1 − Σ(ŷ − y)² / Σ(y − ȳ)²: 1 for the truth itself, 0 for its mean, negative
  for an estimate worse than the mean (NaN when the truth is constant);
- ``est_lag`` = the τ, s, of the peak cross-correlation: the largest correlation coefficient
  between ŷ(t) and y(t − τ) over their overlap, |τ| ≤ ``max_lag`` (default 1 s); positive
  when the estimate lags the truth (NaN when either signal is constant).

A member with a non-finite sample in the window (a diverged run, or a plant without truth)
gets NaN for all four. :func:`estimation_rows` finds the controller's declared estimates
(:meth:`quadsmc.controllers.base.VehicleController.estimates`, recorded by the simulator in
``meta["estimates"]``) and their truths among a result's signals; metric rows are named
``est_*`` on channels ``<quantity>.<channel>`` (``F.z``, ``g.phi``, ``D.x``, ``adrc.psi``,
``adrc_xy.y``). ``docs/estimation.md`` describes them.

Examples
--------
>>> import numpy as np
>>> t = np.arange(0, 6, 1e-2)
>>> y = np.sin(3 * t)[None]
>>> m = estimation_metrics(t, y, y)
>>> float(m["est_r2"][0]), float(m["est_rmse"][0])
(1.0, 0.0)
>>> late = np.sin(3 * (t - 0.2))[None]
>>> round(float(estimation_metrics(t, late, y)["est_lag"][0]), 2)
0.2
"""

from __future__ import annotations

import numpy as np

from quadsmc.model.truth import TRUTH_CHANNELS

__all__ = ["EST_METRIC_NAMES", "WARMUP", "estimation_metrics", "estimation_rows"]

#: The estimation metrics, in report order.
EST_METRIC_NAMES = ("est_rmse", "est_nrmse", "est_r2", "est_lag")
#: Default warm-up, s: samples before ``t[0] + WARMUP`` are not scored.
WARMUP = 2.0


def estimation_metrics(t, est, truth, *, warmup: float = WARMUP,
                       max_lag: float = 1.0) -> dict[str, np.ndarray]:
    """The four estimation metrics of one channel for every member.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times, s, increasing and evenly spaced.
    est, truth : array_like, shape (B, N)
        Estimate and truth, same unit.
    warmup : float
        Samples with ``t < t[0] + warmup`` are left out, s (default 2).
    max_lag : float
        Largest |lag| searched by ``est_lag``, s (default 1).

    Returns
    -------
    dict of str to ndarray, each of shape (B,)
        ``est_rmse``, ``est_nrmse``, ``est_r2``, ``est_lag`` (see the module docstring).

    Raises
    ------
    ValueError
        Shapes that do not match ``t``, a negative warm-up or lag, or a warm-up that leaves
        fewer than two samples.
    """
    t = np.asarray(t, dtype=float)
    est = np.asarray(est, dtype=float)
    truth = np.asarray(truth, dtype=float)
    if t.ndim != 1 or est.shape != truth.shape or est.ndim != 2 or est.shape[1] != t.size:
        raise ValueError(f"est {est.shape} and truth {truth.shape}: expected (B, N) with "
                         f"N = {t.size} samples of t")
    for name, v in (("warmup", warmup), ("max_lag", max_lag)):
        if not (np.isfinite(v) and v >= 0):
            raise ValueError(f"{name} = {v!r}: expected a finite number >= 0 s")
    k0 = int(np.searchsorted(t, t[0] + warmup - 1e-9 * max(1.0, abs(t[-1]))))
    if t.size - k0 < 2:
        raise ValueError(f"warmup = {warmup!r} s leaves {t.size - k0} samples of a "
                         f"{t[-1] - t[0]:g} s signal; expected at least 2")
    y, yh = truth[:, k0:], est[:, k0:]
    B, n = y.shape
    out = {k: np.full(B, np.nan) for k in EST_METRIC_NAMES}
    dt = (t[-1] - t[0]) / (t.size - 1)
    lag_max = min(int(round(max_lag / dt)), n - 1)
    for b in range(B):
        if not (np.all(np.isfinite(y[b])) and np.all(np.isfinite(yh[b]))):
            continue
        err = yh[b] - y[b]
        sse = float(err @ err)
        out["est_rmse"][b] = np.sqrt(sse / n)
        dy = y[b] - y[b].mean()
        sst = float(dy @ dy)
        # A constant truth (to rounding) has no variance to explain.
        if sst <= (1e-12 * max(1.0, float(np.abs(y[b]).max()))) ** 2 * n:
            continue
        out["est_nrmse"][b] = np.sqrt(sse / sst)
        out["est_r2"][b] = 1.0 - sse / sst
        if np.ptp(yh[b]) == 0:
            continue
        out["est_lag"][b] = _best_lag(yh[b] - yh[b].mean(), dy, lag_max) * dt
    return out


def _best_lag(a, c, lag_max: int) -> int:
    """The lag τ (samples, |τ| ≤ lag_max) of the largest correlation coefficient between
    ``a[k + τ]`` and ``c[k]`` over their overlap (sums from one FFT and cumulative sums)."""
    n = a.size
    size = 1 << int(np.ceil(np.log2(2 * n)))
    cross = np.fft.irfft(np.fft.rfft(a, size) * np.conj(np.fft.rfft(c, size)), size)
    ca = np.concatenate([[0.0], np.cumsum(a)])
    ca2 = np.concatenate([[0.0], np.cumsum(a * a)])
    cc = np.concatenate([[0.0], np.cumsum(c)])
    cc2 = np.concatenate([[0.0], np.cumsum(c * c)])
    lags = np.arange(-lag_max, lag_max + 1)
    # overlap: a[lo_a : lo_a + m] against c[lo_c : lo_c + m]
    m = n - np.abs(lags)
    lo_a, lo_c = np.maximum(lags, 0), np.maximum(-lags, 0)
    sa, sa2 = ca[lo_a + m] - ca[lo_a], ca2[lo_a + m] - ca2[lo_a]
    sc, sc2 = cc[lo_c + m] - cc[lo_c], cc2[lo_c + m] - cc2[lo_c]
    cov = cross[lags] - sa * sc / m
    var = np.maximum(sa2 - sa * sa / m, 0.0) * np.maximum(sc2 - sc * sc / m, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(var > 0, cov / np.sqrt(var), -np.inf)
    return int(lags[int(np.argmax(r))])


def estimation_rows(result, *, warmup: float = WARMUP) -> dict[tuple[str, str], np.ndarray]:
    """``{(channel, metric): (B,) values}`` for every estimate a result's controller declared.

    Pairs each ``truth name → signal`` of ``result.meta["estimates"]`` whose two signals were
    logged; the channel is ``<quantity>.<channel>`` (``truth.F`` on z → ``F.z``). Runs
    shorter than the warm-up give no rows.
    """
    t = result.t[:-1]
    rows: dict[tuple[str, str], np.ndarray] = {}
    if t.size < 2 or t[-1] - t[0] <= warmup:
        return rows
    for truth_name, sig_name in (result.meta.get("estimates") or {}).items():
        truth, est = result.signals.get(truth_name), result.signals.get(sig_name)
        if truth is None or est is None or truth_name not in TRUTH_CHANNELS:
            continue
        quantity = truth_name.removeprefix("truth.")
        for i, ch in enumerate(TRUTH_CHANNELS[truth_name]):
            m = estimation_metrics(t, np.ascontiguousarray(est[:, :, i]),
                                   np.ascontiguousarray(truth[:, :, i]), warmup=warmup)
            for k, v in m.items():
                rows[(f"{quantity}.{ch}", k)] = v
    return rows
