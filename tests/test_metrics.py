"""Tests of quadsmc.simulation.metrics (SPEC §11) against closed forms and invariants."""

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import quadsmc.simulation.metrics as qm
from quadsmc.simulation.metrics import (
    ERROR_CHANNELS,
    INPUT_CHANNELS,
    METRIC_NAMES,
    error_metrics,
    fraction,
    input_metrics,
    step_metrics,
    to_long,
)

ERROR_KEYS = ("rmse", "iae", "itae", "sse", "peak_after_2s")
STEP_KEYS = ("rise_time", "settling_time", "overshoot")
INPUT_KEYS = ("effort", "chattering", "peak_u")

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


def grid(t_end, dt, t0=0.0):
    """Uniform grid t0, t0 + dt, ..., t0 + t_end (inclusive)."""
    n = int(round(t_end / dt))
    return t0 + dt * np.arange(n + 1)


# --- public surface --------------------------------------------------------------------------


def test_all_names_exist_and_constants():
    for name in qm.__all__:
        assert hasattr(qm, name)
    assert set(ERROR_KEYS) | set(STEP_KEYS) | set(INPUT_KEYS) <= set(METRIC_NAMES)
    assert len(set(METRIC_NAMES)) == len(METRIC_NAMES) == 22
    assert ERROR_CHANNELS == ("x", "y", "z", "phi", "theta", "psi")
    assert INPUT_CHANNELS == ("u1", "u2", "u3", "u4")


# --- error metrics: closed forms -------------------------------------------------------------


@pytest.mark.parametrize("c", [0.7, -2.5])
def test_constant_error(c):
    # Trapezoid is exact for constant and linear integrands; t0 != 0 checks "t from t[0]".
    T = 3.0
    t = grid(T, 1e-2, t0=5.0)
    m = error_metrics(t, np.full((1, t.size), c))
    np.testing.assert_allclose(m["rmse"], abs(c), rtol=1e-12)
    np.testing.assert_allclose(m["iae"], abs(c) * T, rtol=1e-12)
    np.testing.assert_allclose(m["itae"], abs(c) * T**2 / 2, rtol=1e-12)
    np.testing.assert_allclose(m["sse"], abs(c), rtol=1e-12)
    np.testing.assert_allclose(m["peak_after_2s"], abs(c), rtol=1e-12)


@pytest.mark.parametrize("omega, periods", [(2 * np.pi, 3), (0.8, 2)])
def test_sine_over_whole_periods(omega, periods):
    T = periods * 2 * np.pi / omega
    dt = 1e-3
    t = np.linspace(0.0, T, int(round(T / dt)) + 1)
    h = t[1] - t[0]
    m = error_metrics(t, np.sin(omega * t)[None, :])
    # Trapezoid error bound T h² max|f''| / 12 with |f''| <= ω² between the zeros of sin, plus
    # at most ω h² / 4 for each of the 2 kinks of |sin| per period that falls between samples.
    tol = T * h**2 * omega**2 / 12 + 2 * periods * omega * h**2 / 4
    np.testing.assert_allclose(m["rmse"], 1 / np.sqrt(2), atol=tol)
    np.testing.assert_allclose(m["iae"], 2 * T / np.pi, atol=tol)


def test_exponential_decay():
    T, dt = 6.0, 1e-3
    t = grid(T, dt)
    m = error_metrics(t, np.exp(-t)[None, :])
    # Trapezoid error bound T dt² max|f''| / 12: |f''| <= 1 for e^-t, <= 2 for t e^-t.
    np.testing.assert_allclose(m["iae"], 1 - np.exp(-T), atol=T * dt**2 / 12)
    np.testing.assert_allclose(m["itae"], 1 - (1 + T) * np.exp(-T), atol=T * dt**2 / 6)
    np.testing.assert_allclose(m["rmse"], np.sqrt((1 - np.exp(-2 * T)) / (2 * T)), rtol=1e-6)
    # Final 2 s and max after 2 s of a decreasing signal.
    np.testing.assert_allclose(m["peak_after_2s"], np.exp(-2.0), rtol=1e-9)
    late = t >= T - 2.0 - 1e-9
    np.testing.assert_allclose(m["sse"], np.exp(-t[late]).mean(), rtol=1e-12)


def test_windows_include_boundary_sample():
    # e = 1 exactly on the final t_ss seconds (and 0 before): sse is 1 only if the sample at
    # t[-1] - t_ss is counted despite the roundoff in k*dt.
    dt, T = 1e-3, 20.0
    t = dt * np.arange(int(round(T / dt)) + 1)
    k0 = int(round((T - 2.0) / dt))
    e = np.zeros((1, t.size))
    e[0, k0:] = 1.0
    np.testing.assert_allclose(error_metrics(t, e)["sse"], 1.0)
    # A spike just before t_peak is ignored, one at t_peak is seen.
    e = np.zeros((2, t.size))
    e[0, 1999] = 5.0
    e[1, 2000] = 5.0
    np.testing.assert_array_equal(error_metrics(t, e)["peak_after_2s"], [0.0, 5.0])


def test_window_options_and_short_run():
    t = grid(1.0, 0.1)
    e = np.linspace(1.0, 2.0, t.size)[None, :]
    m = error_metrics(t, e, t_ss=0.0, t_peak=0.5)
    np.testing.assert_allclose(m["sse"], 2.0)
    np.testing.assert_allclose(m["peak_after_2s"], 2.0)
    assert np.isnan(error_metrics(t, e)["peak_after_2s"]).all()  # run shorter than t_peak


# --- step metrics: closed forms --------------------------------------------------------------


@pytest.mark.parametrize("t0", [0.0, 3.0])
@pytest.mark.parametrize("y0, y1", [(0.0, 1.0), (2.0, -1.0)])
def test_first_order_step(t0, y0, y1):
    tau, dt = 0.5, 1e-3
    t = grid(5.0, dt, t0=t0)
    y = y1 + (y0 - y1) * np.exp(-(t - t0) / tau)
    m = step_metrics(t, y[None, :], target=y1)
    # Linear interpolation of a crossing misplaces it by about dt² |y''| / (8 |y'|) = dt²/(8τ)
    # per crossing; dt²/τ bounds both crossings of the rise time with margin.
    tol = dt**2 / tau
    np.testing.assert_allclose(m["rise_time"], tau * np.log(9), atol=tol)
    np.testing.assert_allclose(m["settling_time"], tau * np.log(50), atol=tol)
    np.testing.assert_array_equal(m["overshoot"], 0.0)


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_second_order_overshoot(zeta, direction):
    wn, dt = 2.0, 1e-3
    t = grid(15.0, dt)
    wd = wn * np.sqrt(1 - zeta**2)
    unit = 1 - np.exp(-zeta * wn * t) / np.sqrt(1 - zeta**2) * np.sin(wd * t + np.arccos(zeta))
    initial, step = 1.0, 3.0 * direction
    m = step_metrics(t, (initial + step * unit)[None, :], target=initial + step)
    expected = 100 * np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2))
    # The sampled maximum misses the true peak by at most |y''| dt² / 8, |y''| <= 2 wn².
    np.testing.assert_allclose(m["overshoot"], expected, atol=100 * wn**2 * dt**2)
    assert np.isfinite(m["rise_time"]).all() and np.isfinite(m["settling_time"]).all()


def test_never_settles_and_never_rises():
    t = grid(10.0, 1e-2)
    y = np.stack([
        0.5 * (1 - np.exp(-t)),  # never reaches 90 %, never enters the band
        1 + 0.1 * np.sin(t),  # keeps leaving the band until the end
    ])
    m = step_metrics(t, y, target=1.0, initial=0.0)
    assert m["rise_time"][0] == np.inf
    np.testing.assert_array_equal(m["settling_time"], [np.inf, np.inf])
    np.testing.assert_allclose(m["overshoot"], [0.0, 10.0], rtol=1e-4)


def test_always_in_band():
    t = grid(1.0, 0.1)
    m = step_metrics(t, np.full((1, t.size), 1.0), target=1.0, initial=0.0)
    np.testing.assert_array_equal(m["settling_time"], 0.0)
    np.testing.assert_array_equal(m["rise_time"], 0.0)
    np.testing.assert_array_equal(m["overshoot"], 0.0)


def test_step_per_member_target_and_band():
    t = grid(4.0, 1e-3)
    tau = 0.5
    unit = 1 - np.exp(-t / tau)
    target = np.array([2.0, -1.0])
    y = target[:, None] * unit
    m = step_metrics(t, y, target=target, initial=[0.0, 0.0], band=0.05)
    np.testing.assert_allclose(m["settling_time"], tau * np.log(20), atol=1e-5)


def test_zero_step_is_nan():
    t = grid(1.0, 0.1)
    y = np.ones((2, t.size))
    m = step_metrics(t, y, target=[1.0, 2.0])
    for key in STEP_KEYS:
        assert np.isnan(m[key][0]) and not np.isnan(m[key][1])


# --- inputs and flags ------------------------------------------------------------------------


@settings(max_examples=30, deadline=None)
@given(amp=st.floats(0.1, 100.0), n=st.integers(0, 20), hold=st.integers(2, 5))
def test_square_wave_chattering(amp, n, hold):
    # n + 1 plateaus of ±amp, each held for `hold` samples: n switches of size 2 amp.
    u = amp * np.repeat((-1.0) ** np.arange(n + 1), hold)[None, :]
    m = input_metrics(np.arange(u.shape[1], dtype=float), u)
    np.testing.assert_allclose(m["chattering"], 2 * amp * n, rtol=1e-12)
    np.testing.assert_allclose(m["peak_u"], amp)


def test_constant_input_effort():
    t = grid(2.0, 1e-2)
    m = input_metrics(t, np.full((1, t.size), -3.0))
    np.testing.assert_allclose(m["effort"], 9.0 * 2.0, rtol=1e-12)
    np.testing.assert_array_equal(m["chattering"], 0.0)


def test_fraction():
    flags = np.zeros((2, 8), dtype=bool)
    flags[1, :2] = True
    np.testing.assert_array_equal(fraction(flags), [0.0, 0.25])
    with pytest.raises(ValueError, match="boolean"):
        fraction(np.zeros((2, 8)))
    with pytest.raises(ValueError, match=r"flags must have shape \(B, N\)"):
        fraction(np.zeros(8, dtype=bool))


# --- non-finite samples ----------------------------------------------------------------------


def test_nan_tail_gives_nan_for_that_member_only():
    t = grid(5.0, 1e-2)
    e = np.vstack([np.exp(-t), np.exp(-t)])
    e[1, 300:] = np.nan  # diverged at 3 s, frozen with NaN
    with np.errstate(all="raise"):
        em = error_metrics(t, e)
        sm = step_metrics(t, 1 - e, target=1.0)
        um = input_metrics(t, e)
    for m in (em, sm, um):
        for value in m.values():
            assert np.isfinite(value[0]) or value[0] == np.inf
            assert np.isnan(value[1])


# --- properties ------------------------------------------------------------------------------


@st.composite
def batches(draw, min_n=2, max_n=40):
    n = draw(st.integers(min_n, max_n))
    b = draw(st.integers(1, 4))
    steps = draw(arrays(float, n - 1, elements=st.floats(1e-3, 10.0)))
    t = draw(finite) + np.concatenate([[0.0], np.cumsum(steps)])
    x = draw(arrays(float, (b, n), elements=finite))
    return t, x


@settings(max_examples=60, deadline=None)
@given(data=batches(), target=finite, band=st.floats(1e-3, 0.5))
def test_batch_independence(data, target, band):
    t, x = data
    full = [
        error_metrics(t, x, t_ss=0.3 * (t[-1] - t[0]), t_peak=0.1),
        step_metrics(t, x, target=target, band=band),
        input_metrics(t, x),
    ]
    for i in range(x.shape[0]):
        row = x[i : i + 1]
        alone = [
            error_metrics(t, row, t_ss=0.3 * (t[-1] - t[0]), t_peak=0.1),
            step_metrics(t, row, target=target, band=band),
            input_metrics(t, row),
        ]
        for mf, ma in zip(full, alone):
            for key in mf:
                np.testing.assert_allclose(mf[key][i : i + 1], ma[key], rtol=1e-12, atol=0)


@settings(max_examples=60, deadline=None)
@given(data=batches(), k=st.floats(-100.0, 100.0).filter(lambda v: abs(v) > 1e-3))
@example(data=(np.array([0.0, 1.0]), np.array([[-1000.0, np.nextafter(-1000.0, 0.0)]])), k=3.0)
def test_amplitude_scaling(data, k):
    t, e = data
    base, scaled = error_metrics(t, e), error_metrics(t, k * e)
    for key in ERROR_KEYS:
        np.testing.assert_allclose(scaled[key], abs(k) * base[key], rtol=1e-9, atol=1e-9)
    base_u, scaled_u = input_metrics(t, e), input_metrics(t, k * e)
    # k·e is rounded to the values' own ulp, so differences of nearly equal samples are exact
    # only to about eps·|k|·max|e| each (e = [-1000, -1000 + 1 ulp], k = 3 gave 4.5e-13 vs 3.4e-13)
    np.testing.assert_allclose(scaled_u["chattering"], abs(k) * base_u["chattering"], rtol=1e-9,
                               atol=1e-12 * abs(k) * np.abs(e).max())
    np.testing.assert_allclose(scaled_u["effort"], k**2 * base_u["effort"], rtol=1e-9, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    data=batches(min_n=3),
    offset=finite,
    gain=st.floats(-10.0, 10.0).filter(lambda v: abs(v) > 1e-2),
)
def test_step_metrics_affine_invariance(data, offset, gain):
    # Mapping y -> offset + gain*y (gain < 0 flips the step direction) together with its
    # target and initial value leaves all three step metrics unchanged.
    t, y = data
    # The shift keeps samples off the exact thresholds (0.1, 0.9, 0.98, 1.02), where the
    # rounding of offset + gain*y could legitimately flip a crossing.
    y = np.cumsum(y, axis=1) / 100.0 + np.sqrt(2.0) * 1e-7
    y[:, 0] = 0.0
    m = step_metrics(t, y, target=1.0, initial=0.0)
    ma = step_metrics(t, offset + gain * y, target=offset + gain, initial=offset)
    for key in STEP_KEYS:
        np.testing.assert_allclose(ma[key], m[key], rtol=1e-6, atol=1e-6 * (t[-1] - t[0]))


# --- validation ------------------------------------------------------------------------------


def test_shape_errors_name_the_argument():
    t = grid(1.0, 0.1)
    good = np.zeros((2, t.size))
    with pytest.raises(ValueError, match=r"t must have shape \(N,\).*\(2, 11\)"):
        error_metrics(np.vstack([t, t]), good)
    with pytest.raises(ValueError, match=r"e must have shape \(B, N\) = \(B, 11\).*\(11,\)"):
        error_metrics(t, good[0])
    with pytest.raises(ValueError, match=r"y must have shape .*\(2, 10\)"):
        step_metrics(t, good[:, :10], target=1.0)
    with pytest.raises(ValueError, match=r"u must have shape"):
        input_metrics(t, good[None])
    with pytest.raises(ValueError, match=r"target must be a float or have shape \(B,\) = \(2,\)"):
        step_metrics(t, good, target=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"initial must be"):
        step_metrics(t, good, target=1.0, initial=np.zeros((2, 1)))


def test_value_errors():
    t = grid(1.0, 0.1)
    e = np.zeros((1, t.size))
    with pytest.raises(ValueError, match="strictly increasing"):
        error_metrics(t[::-1], e)
    with pytest.raises(ValueError, match="finite"):
        error_metrics(np.where(t > 0.5, np.nan, t), e)
    with pytest.raises(ValueError, match="t_ss"):
        error_metrics(t, e, t_ss=-1.0)
    with pytest.raises(ValueError, match="t_peak"):
        error_metrics(t, e, t_peak=math.inf)
    with pytest.raises(ValueError, match="band"):
        step_metrics(t, e, target=1.0, band=0.0)
    with pytest.raises(TypeError):
        error_metrics(t, e, tss=1.0)


# --- long table ------------------------------------------------------------------------------


def test_to_long():
    rows = [
        {"controller": "nn_fismc", "channel": "z", "metric": "rmse", "value": 0.1, "member": 0},
        {"controller": "fsmc", "channel": "u1", "metric": "effort", "value": 2, "member": 1},
    ]
    df = to_long(rows)
    assert list(df.columns) == ["controller", "channel", "metric", "member", "value"]
    assert df["value"].dtype == float
    assert df["member"].tolist() == [0, 1]
    empty = to_long([])
    assert list(empty.columns) == ["controller", "channel", "metric", "value"] and empty.empty
    assert isinstance(empty, pd.DataFrame)
    with pytest.raises(ValueError, match="lacks"):
        to_long([{"controller": "a", "channel": "z", "value": 1.0}])
    with pytest.raises(ValueError, match="same keys"):
        to_long([rows[0], {k: v for k, v in rows[1].items() if k != "member"}])
