"""Per-channel performance metrics of SPEC §11, as pure batched functions over logged arrays.

Every function takes sample times ``t`` of shape ``(N,)`` and a signal of shape ``(B, N)``
(leading batch axis, time next) and returns one array of shape ``(B,)`` per metric. They know
nothing about simulations: the glue that extracts errors, step channels and inputs from a
result calls them and stacks the numbers into the long table of :func:`to_long`.

Conventions (SPEC §11):

- Integrals use the trapezoid rule on the samples (:func:`numpy.trapezoid`), and
  time inside ITAE is measured from ``t[0]``.
- Non-finite samples never raise. A member whose signal holds NaN (a diverged run frozen with
  NaN) gets NaN for every metric whose samples include it; step metrics are NaN for the whole
  member as soon as any sample of its response is non-finite.
- "Never happens" is reported as such: a settling time that does not occur is ``+inf``, never
  the run's length; so is a rise time whose 90 % level is never reached.

python-control's ``step_info`` was considered and not used: it loops over single traces,
measures levels and the band relative to the final value from zero (assuming the response starts
at 0), takes the final value from the last sample, snaps times to samples, raises when 90 % is
never reached and returns NaN for "never settles". Each metric is therefore written once here.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy import trapezoid

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "METRIC_NAMES",
    "ERROR_METRICS",
    "FILTERED_SUFFIX",
    "ERROR_CHANNELS",
    "INPUT_CHANNELS",
    "error_metrics",
    "step_metrics",
    "input_metrics",
    "fraction",
    "allocation_error",
    "to_long",
]

#: The tracking-error metrics of :func:`error_metrics`.
ERROR_METRICS = ("rmse", "iae", "itae", "sse", "peak_after_2s")

#: Suffix of the second, named error set: the same error metrics taken against the filtered
#: reference and commands the controller tracks (``rmse_filtered``, …; docs/metrics.md). The
#: unsuffixed names are taken against the reference as written and the raw attitude command.
FILTERED_SUFFIX = "_filtered"

#: Every metric name of SPEC §11 that appears in the long table, in report order.
METRIC_NAMES = (
    *ERROR_METRICS,
    *(m + FILTERED_SUFFIX for m in ERROR_METRICS),
    "rise_time",
    "settling_time",
    "overshoot",
    "effort",
    "chattering",
    "peak_u",
    "infeasible_fraction",
    "tilt_limited_fraction",
    "saturated_fraction",
    "allocation_error",
    "diverged",
    "diverged_at",
)

#: Tracking-error channels, in state order (SPEC §1).
ERROR_CHANNELS = ("x", "y", "z", "phi", "theta", "psi")

#: Input channels (SPEC §2): total thrust, roll and pitch force differences, yaw moment.
INPUT_CHANNELS = ("u1", "u2", "u3", "u4")

# Relative slack on time-window boundaries, so that float roundoff in t (e.g. k*dt) never
# drops the sample that sits exactly on a boundary.
_TIME_RTOL = 1e-9

_LONG_COLUMNS = ("controller", "channel", "metric", "value")


def _check_times(t: Any) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.shape[0] < 2:
        raise ValueError(f"t must have shape (N,) with N >= 2; got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("t must be finite")
    if not np.all(np.diff(t) > 0):
        raise ValueError("t must be strictly increasing")
    return t


def _check_signal(name: str, x: Any, n: int) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[1] != n:
        raise ValueError(
            f"{name} must have shape (B, N) = (B, {n}) to match t; got shape {x.shape}"
        )
    return x


def _check_nonneg(name: str, value: float) -> float:
    value = float(value)
    if not (np.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0; got {value!r}")
    return value


def _per_member(name: str, value: Any, batch: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(batch, float(arr))
    if arr.shape != (batch,):
        raise ValueError(
            f"{name} must be a float or have shape (B,) = ({batch},); got shape {arr.shape}"
        )
    return arr


def error_metrics(t, e, *, t_ss: float = 2.0, t_peak: float = 2.0) -> dict[str, np.ndarray]:
    """Tracking-error metrics of SPEC §11 for one channel.

    Parameters
    ----------
    t : array_like, shape (N,)
        Strictly increasing sample times, s (N >= 2).
    e : array_like, shape (B, N)
        Error samples of B members, in the channel's unit (m or rad).
    t_ss : float, optional
        Length of the final window for the steady-state error, s (default 2).
    t_peak : float, optional
        Start of the window for the late peak, measured from ``t[0]``, s (default 2).

    Returns
    -------
    dict of str to ndarray, each of shape (B,)
        ``"rmse"``: square root of the time average of e² over the whole run,
        ``sqrt(∫e² dt / (t[-1] - t[0]))``.
        ``"iae"``: ∫|e| dt, unit·s.
        ``"itae"``: ∫(t - t[0])|e| dt, unit·s².
        ``"sse"``: mean |e| over the samples with ``t >= t[-1] - t_ss``.
        ``"peak_after_2s"``: max |e| over the samples with ``t >= t[0] + t_peak``; NaN if the
        run is shorter than ``t_peak``.
        Integrals use the trapezoid rule. A NaN sample makes every metric whose samples
        include it NaN for that member.

    Raises
    ------
    ValueError
        If ``t`` is not 1-D, finite and strictly increasing, ``e`` is not ``(B, N)``, or
        ``t_ss``/``t_peak`` is negative or not finite.

    Examples
    --------
    >>> t = np.linspace(0.0, 4.0, 401)
    >>> m = error_metrics(t, np.full((1, 401), -0.5))
    >>> float(m["rmse"][0]), float(m["iae"][0]), float(m["itae"][0])
    (0.5, 2.0, 4.0)
    """
    t = _check_times(t)
    e = _check_signal("e", e, t.shape[0])
    t_ss = _check_nonneg("t_ss", t_ss)
    t_peak = _check_nonneg("t_peak", t_peak)

    duration = t[-1] - t[0]
    slack = _TIME_RTOL * duration
    abs_e = np.abs(e)
    # t is increasing, so both windows are suffixes: slices keep each row contiguous, and a
    # member's sums then do not depend on how many other members share the array.
    late = int(np.searchsorted(t, t[0] + t_peak - slack, side="left"))
    final = int(np.searchsorted(t, t[-1] - t_ss - slack, side="left"))
    if late < t.size:
        peak = np.max(abs_e[:, late:], axis=1)
    else:
        peak = np.full(e.shape[0], np.nan)
    return {
        "rmse": np.sqrt(trapezoid(e**2, t, axis=1) / duration),
        "iae": trapezoid(abs_e, t, axis=1),
        "itae": trapezoid((t - t[0]) * abs_e, t, axis=1),
        "sse": np.mean(abs_e[:, final:], axis=1),
        "peak_after_2s": peak,
    }


def _first_crossing(t: np.ndarray, r: np.ndarray, level: float) -> np.ndarray:
    """Interpolated time at which each row of ``r`` first reaches ``level`` (+inf if never)."""
    above = r >= level
    k = np.argmax(above, axis=1)
    kp = np.maximum(k - 1, 0)
    r0 = np.take_along_axis(r, kp[:, None], axis=1)[:, 0]
    r1 = np.take_along_axis(r, k[:, None], axis=1)[:, 0]
    # r0 < level <= r1 whenever k > 0, so the denominator is positive there.
    frac = np.where(k > 0, (level - r0) / np.where(k > 0, r1 - r0, 1.0), 0.0)
    crossing = t[kp] + frac * (t[k] - t[kp])
    return np.where(above.any(axis=1), crossing, np.inf)


def step_metrics(t, y, *, target, initial=None, band: float = 0.02) -> dict[str, np.ndarray]:
    """Step-response metrics of SPEC §11 (rise time, settling time, overshoot).

    The response is normalised by the step, ``r = (y - initial) / (target - initial)``, so
    that steps up and steps down are treated alike (r goes from 0 to 1 either way).

    Parameters
    ----------
    t : array_like, shape (N,)
        Strictly increasing sample times, s (N >= 2).
    y : array_like, shape (B, N)
        Response of the step channel (e.g. x or y position, m).
    target : float or array_like of shape (B,)
        Final (commanded) value of the step.
    initial : float or array_like of shape (B,), optional
        Value before the step; default ``y[:, 0]``.
    band : float, optional
        Half-width of the settling band as a fraction of ``|target - initial|`` (default 0.02).

    Returns
    -------
    dict of str to ndarray, each of shape (B,)
        ``"rise_time"``: time from first reaching 10 % to first reaching 90 % of the step, s,
        each crossing linearly interpolated between samples; +inf if 90 % is never reached.
        ``"settling_time"``: time from ``t[0]`` of the last exit from the band
        ``|y - target| <= band * |target - initial|`` (the instant after which y stays inside,
        interpolated), s; 0 if y never leaves the band, +inf if the last sample is outside
        (never settles).
        ``"overshoot"``: ``max(0, max(r) - 1) * 100``, the largest excursion beyond the target
        in the step direction as a percent of ``|target - initial|``.
        All three are NaN for a zero-size or non-finite step, and for a member whose response
        holds any non-finite sample.

    Raises
    ------
    ValueError
        If ``t`` or ``y`` has the wrong shape, ``target``/``initial`` is neither a float nor
        ``(B,)``, or ``band`` is not positive and finite.

    Examples
    --------
    >>> t = np.linspace(0.0, 3.0, 4)
    >>> m = step_metrics(t, [[0.0, 0.5, 1.0, 1.0]], target=1.0)
    >>> float(m["rise_time"][0]), float(m["settling_time"][0]), float(m["overshoot"][0])
    (1.6, 1.96, 0.0)
    """
    t = _check_times(t)
    y = _check_signal("y", y, t.shape[0])
    batch = y.shape[0]
    target = _per_member("target", target, batch)
    initial = y[:, 0] if initial is None else _per_member("initial", initial, batch)
    band = float(band)
    if not (np.isfinite(band) and band > 0):
        raise ValueError(f"band must be a finite number > 0; got {band!r}")

    step = target - initial
    valid = (step != 0) & np.isfinite(step) & np.all(np.isfinite(y), axis=1)
    # Invalid members are computed on a harmless stand-in and masked to NaN at the end; a
    # tiny step may overflow the normalized response to ±inf, which the crossings handle.
    with np.errstate(over="ignore"):
        r = np.where(
            valid[:, None],
            (y - initial[:, None]) / np.where(valid, step, 1.0)[:, None],
            0.0,
        )

    t90 = _first_crossing(t, r, 0.9)
    rise = np.full(batch, np.inf)
    np.subtract(t90, _first_crossing(t, r, 0.1), out=rise, where=np.isfinite(t90))

    outside = np.abs(r - 1.0) > band
    n = t.shape[0]
    k = n - 1 - np.argmax(outside[:, ::-1], axis=1)  # last sample outside the band
    k1 = np.minimum(k + 1, n - 1)
    r0 = np.take_along_axis(r, k[:, None], axis=1)[:, 0]
    r1 = np.take_along_axis(r, k1[:, None], axis=1)[:, 0]
    edge = np.where(r0 > 1.0, 1.0 + band, 1.0 - band)  # the band edge crossed on re-entry
    inside_next = k < n - 1  # r0 is outside and r1 inside, so r1 != r0 there
    frac = np.where(inside_next, (edge - r0) / np.where(inside_next, r1 - r0, 1.0), 0.0)
    settle = t[k] + frac * (t[k1] - t[k]) - t[0]
    settle = np.where(outside[:, -1], np.inf, settle)
    settle = np.where(outside.any(axis=1), settle, 0.0)

    with np.errstate(over="ignore"):  # a huge normalized response overshoots to inf
        overshoot = 100.0 * np.maximum(0.0, np.max(r, axis=1) - 1.0)

    return {
        "rise_time": np.where(valid, rise, np.nan),
        "settling_time": np.where(valid, settle, np.nan),
        "overshoot": np.where(valid, overshoot, np.nan),
    }


def input_metrics(t, u) -> dict[str, np.ndarray]:
    """Control-input metrics of SPEC §11 for one input channel.

    Parameters
    ----------
    t : array_like, shape (N,)
        Strictly increasing sample times, s (N >= 2).
    u : array_like, shape (B, N)
        Samples of one input (u1, u2, u3 in N; u4 in N·m).

    Returns
    -------
    dict of str to ndarray, each of shape (B,)
        ``"effort"``: ∫u² dt (trapezoid rule), unit²·s.
        ``"chattering"``: total variation Σ|u[k+1] - u[k]|, in the input's unit.
        ``"peak_u"``: max |u|.
        A NaN sample makes all three NaN for that member.

    Raises
    ------
    ValueError
        If ``t`` is not 1-D, finite and strictly increasing or ``u`` is not ``(B, N)``.

    Examples
    --------
    >>> t = np.array([0.0, 1.0, 2.0, 3.0])
    >>> m = input_metrics(t, [[1.0, -1.0, -1.0, 1.0]])
    >>> float(m["effort"][0]), float(m["chattering"][0]), float(m["peak_u"][0])
    (3.0, 4.0, 1.0)
    """
    t = _check_times(t)
    u = _check_signal("u", u, t.shape[0])
    return {
        "effort": trapezoid(u**2, t, axis=1),
        "chattering": np.sum(np.abs(np.diff(u, axis=1)), axis=1),
        "peak_u": np.max(np.abs(u), axis=1),
    }


def allocation_error(u_applied, u_cmd) -> np.ndarray:
    """RMS of ``u_applied − u_cmd`` over the run, per member (SPEC §14.1): how much of the
    command the rotor limits took away (the allocated input, before motor lag).

    Parameters
    ----------
    u_applied, u_cmd : array_like, shape (B, N)
        One input channel.

    Returns
    -------
    ndarray, shape (B,)
        In the input's unit; 0 when every command was feasible. Non-finite steps are skipped.

    Examples
    --------
    >>> import numpy as np
    >>> allocation_error(np.array([[1.0, 2.0]]), np.array([[1.0, 4.0]])).round(4).tolist()
    [1.4142]
    """
    d = np.asarray(u_applied, float) - np.asarray(u_cmd, float)
    return np.sqrt(np.nanmean(d ** 2, axis=1))


def fraction(flags) -> np.ndarray:
    """Fraction of logged steps on which a flag is set, per member (SPEC §11).

    Used for ``infeasible_fraction`` (§2) and ``tilt_limited_fraction`` (§4).

    Parameters
    ----------
    flags : array_like of bool, shape (B, N)
        One flag per member and step.

    Returns
    -------
    ndarray, shape (B,)
        Number of True entries divided by N, in [0, 1].

    Raises
    ------
    ValueError
        If ``flags`` is not a 2-D boolean array with at least one step.

    Examples
    --------
    >>> fraction([[True, False, False, False], [True, True, False, False]])
    array([0.25, 0.5 ])
    """
    flags = np.asarray(flags)
    if flags.ndim != 2 or flags.shape[1] == 0:
        raise ValueError(f"flags must have shape (B, N) with N >= 1; got shape {flags.shape}")
    if flags.dtype != bool:
        raise ValueError(f"flags must be a boolean array; got dtype {flags.dtype}")
    return np.mean(flags, axis=1)


def to_long(rows: Iterable[Mapping[str, Any]]) -> "pd.DataFrame":
    """Build the long metrics table (one row per controller, channel and metric).

    Parameters
    ----------
    rows : iterable of mapping
        Each row maps ``"controller"``, ``"channel"``, ``"metric"`` and ``"value"`` to scalars,
        plus any extra key columns (e.g. ``"member"``, ``"scenario"``). Every row must have
        the same keys.

    Returns
    -------
    pandas.DataFrame
        Columns ``controller``, ``channel``, ``metric``, then the extra keys in the order they
        first appear, then ``value`` (float). Metric and channel names are not checked against
        :data:`METRIC_NAMES`/:data:`ERROR_CHANNELS`, so the glue may add variants (e.g. the raw
        attitude-command error of SPEC §11).

    Raises
    ------
    ValueError
        If a row lacks one of the four required keys or the rows disagree on their keys.

    Examples
    --------
    >>> df = to_long([{"controller": "nn_fismc", "channel": "z", "metric": "rmse",
    ...                "value": 0.01, "member": 0}])
    >>> list(df.columns)
    ['controller', 'channel', 'metric', 'member', 'value']
    """
    import pandas as pd  # imported here: pandas costs half a second at start-up

    rows = [dict(row) for row in rows]
    if not rows:
        return pd.DataFrame(
            {c: pd.Series(dtype=float if c == "value" else object) for c in _LONG_COLUMNS}
        )
    keys = list(rows[0])
    missing = [c for c in _LONG_COLUMNS if c not in keys]
    if missing:
        raise ValueError(f"rows must have the keys {list(_LONG_COLUMNS)}; row 0 lacks {missing}")
    for i, row in enumerate(rows[1:], start=1):
        if set(row) != set(keys):
            raise ValueError(
                f"rows must all have the same keys; row {i} has {sorted(row)}, "
                f"row 0 has {sorted(keys)}"
            )
    extras = [k for k in keys if k not in _LONG_COLUMNS]
    df = pd.DataFrame.from_records(rows, columns=[*_LONG_COLUMNS[:3], *extras, "value"])
    df["value"] = df["value"].astype(float)
    return df
