"""Tests of quadsmc.controllers.fractional against closed forms, invariants and cross-checks (SPEC §6, §7)."""

import copy
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import sosfilt, sosfreqz
from scipy.special import binom, gamma

from quadsmc.controllers.fractional import (
    DEFAULT_OMEGA_B,
    FractionalOperator,
    FractionalPair,
    MEMORY_MODES,
    default_band,
    gl_weights,
    oustaloup_sos,
)


def run(op, xs):
    """Feed the samples xs[0], xs[1], ... and stack the outputs."""
    return np.array([op.step(x) for x in xs])


def closed_form_power(alpha, p, t):
    """D^α t^p = Γ(p+1)/Γ(p+1−α) t^(p−α) (SPEC §6)."""
    return gamma(p + 1) / gamma(p + 1 - alpha) * t ** (p - alpha)


def fit_sinusoid(t, y, omega):
    """Least-squares A, B of y ≈ A sin ωt + B cos ωt + C + D t (C + D t absorbs slow transients)."""
    basis = np.stack([np.sin(omega * t), np.cos(omega * t), np.ones_like(t), t], axis=1)
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    return coef[0], coef[1]


# --- gl_weights -----------------------------------------------------------------------------


@pytest.mark.parametrize("alpha", [-1.7, -0.8, -0.3, 0.2, 0.5, 1.3, 1.9])
def test_gl_weights_are_signed_binomials(alpha):
    w = gl_weights(alpha, 40)
    j = np.arange(40)
    assert w[0] == 1.0
    np.testing.assert_allclose(w, (-1.0) ** j * binom(alpha, j), rtol=1e-12, atol=1e-15)


def test_gl_weights_integer_orders():
    np.testing.assert_array_equal(gl_weights(1.0, 5), [1.0, -1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(gl_weights(-1.0, 6), np.ones(6))
    np.testing.assert_array_equal(gl_weights(2.0, 5), [1.0, -2.0, 1.0, 0.0, 0.0])
    np.testing.assert_array_equal(gl_weights(-2.0, 4), [1.0, 2.0, 3.0, 4.0])
    assert gl_weights(0.3, 0).shape == (0,)


def test_gl_weights_of_a_derivative_sum_to_zero_slowly():
    # Σ_j w_j = (1 − 1)^α = 0 for α > 0; the partial sums are binom(α − 1, n − 1)(−1)^(n−1).
    w = gl_weights(0.5, 10_000)
    assert abs(w.sum()) < 0.01
    assert w.sum() == pytest.approx(abs(binom(-0.5, 9_999)), rel=1e-9)


# --- closed forms, full mode ----------------------------------------------------------------


@pytest.mark.parametrize("alpha", [0.3, 0.5, 0.8, 1.3, 1.5, 1.7])
def test_gl_power_law_first_order_convergence(alpha):
    p = np.array([1.0, 2.0, 3.0])
    errors = []
    for n in (200, 400, 800):
        h = 1.0 / n
        t = np.arange(n + 1) * h
        op = FractionalOperator(alpha, h, (3,))
        y = run(op, t[:, None] ** p)[-1]  # value at t = 1
        errors.append(np.abs(y - closed_form_power(alpha, p, 1.0)))
    errors = np.array(errors)
    # GL's leading error is (α/2) h D^(α+1) f = (α/2) h Γ(p+1)/Γ(p−α) t^(p−α−1), in size.
    leading = alpha / 2 * (1.0 / 800) * np.abs(gamma(p + 1) / gamma(p - alpha))
    np.testing.assert_allclose(errors[-1], leading, rtol=5e-3)
    assert np.all(errors[-1] < 1e-2)
    order = np.log2(errors[:-1] / errors[1:])
    assert np.all((order > 0.9) & (order < 1.1)), order


@pytest.mark.parametrize("beta", [0.2, 0.5, 0.8, 1.0, 1.5])
def test_gl_integral_of_constant(beta):
    c, h, n = 2.5, 1e-3, 2001
    t = np.arange(n) * h
    y = run(FractionalOperator(-beta, h, ()), np.full(n, c))
    exact = c * t**beta / gamma(1 + beta)
    mask = t >= 0.1
    # First-order GL error on a constant: relative error ≈ β(1+β)/2 · h/t.
    rel = np.abs(y[mask] - exact[mask]) / exact[mask]
    assert rel.max() < beta * (1 + beta) * h / 0.1
    assert rel[-1] < 1e-3


def test_caputo_removes_the_initial_value():
    alpha, h, n = 0.6, 1e-3, 1001
    t = np.arange(n) * h
    f = 3.0 + t  # f(0) = 3
    caputo = run(FractionalOperator(alpha, h, (), caputo=True), f)
    rl = run(FractionalOperator(alpha, h, ()), f)
    assert caputo[-1] == pytest.approx(closed_form_power(alpha, 1, 1.0), rel=2e-3)
    # Riemann–Liouville keeps the constant's term 3 t^(−α)/Γ(1−α).
    assert rl[-1] - caputo[-1] == pytest.approx(3.0 / gamma(1 - alpha), rel=2e-3)


def test_order_zero_is_identity_in_every_mode():
    x = np.random.default_rng(1).standard_normal((20, 3))
    for memory in MEMORY_MODES:
        np.testing.assert_array_equal(run(FractionalOperator(0.0, 0.1, (3,), memory=memory), x), x)


# --- discrete-time identities ---------------------------------------------------------------


@pytest.mark.parametrize("memory", ["full", "oustaloup"])
def test_derivative_is_backward_difference_of_integral(memory):
    """GL order σ = Δ(GL order σ − 1)/h exactly to rounding (SPEC §6/§7)."""
    sigma, h, n = 0.2, 1e-3, 2000
    x = np.random.default_rng(2).standard_normal((n, 2, 4)).cumsum(axis=0) * 0.05
    integral = run(FractionalOperator(sigma - 1, h, (2, 4), memory=memory), x)
    derivative = run(FractionalOperator(sigma, h, (2, 4), memory=memory), x)
    difference = np.diff(integral, axis=0, prepend=0.0) / h
    scale = np.abs(derivative).max()
    assert np.abs(difference - derivative).max() < 1e-10 * scale


@pytest.mark.parametrize("memory", MEMORY_MODES)
def test_pair_returns_integral_and_its_difference(memory):
    sigma, h = 0.2, 1e-3
    x = np.random.default_rng(3).standard_normal((300, 5, 4))
    pair = FractionalPair(sigma, h, (5, 4), memory=memory)
    single = FractionalOperator(sigma - 1, h, (5, 4), memory=memory)
    previous = np.zeros((5, 4))
    for xk in x:
        integral, derivative = pair.step(xk)
        np.testing.assert_array_equal(integral, single.step(xk))
        np.testing.assert_allclose(derivative, (integral - previous) / h, rtol=0, atol=1e-12)
        previous = integral
    assert pair.k == 300


def test_pair_derivative_equals_order_sigma_operator_in_full_mode():
    sigma, h = 0.2, 1e-3
    x = np.random.default_rng(4).standard_normal((500, 3))
    pair = FractionalPair(sigma, h, (3,))
    derivative = np.array([pair.step(xk)[1] for xk in x])
    np.testing.assert_allclose(derivative, run(FractionalOperator(sigma, h, (3,)), x), atol=1e-9)


def test_pair_caputo_derivative_of_shifted_ramp():
    sigma, h, n = 0.2, 1e-3, 1001
    t = np.arange(n) * h
    pair = FractionalPair(sigma, h, (), caputo=True)
    out = [pair.step(2.0 + t_k) for t_k in t]
    assert out[-1][1] == pytest.approx(closed_form_power(sigma, 1, 1.0), rel=1e-3)
    assert out[-1][0] == pytest.approx(closed_form_power(sigma - 1, 1, 1.0), rel=1e-3)


def test_derivative_then_integral_returns_the_signal():
    # (1 − z)^α (1 − z)^(−α) = 1: exact for GL; approximate for Oustaloup.
    alpha, h, n = 0.5, 1e-3, 3000
    t = np.arange(n) * h
    x = np.stack([np.sin(2 * t) + t, np.exp(-t)], axis=1)
    full = run(FractionalOperator(-alpha, h, (2,)), run(FractionalOperator(alpha, h, (2,)), x))
    np.testing.assert_allclose(full, x, rtol=0, atol=1e-10)
    ous = FractionalOperator(-alpha, h, (2,), memory="oustaloup")
    back = run(ous, run(FractionalOperator(alpha, h, (2,), memory="oustaloup"), x))
    assert np.abs(back - x)[100:].max() < 1e-2 * np.abs(x).max()


@settings(max_examples=25, deadline=None)
@given(
    memory=st.sampled_from(MEMORY_MODES),
    order=st.sampled_from([-1.5, -0.8, -0.3, 0.2, 0.7, 1.4]),
    a=st.floats(-5, 5),
    b=st.floats(-5, 5),
    seed=st.integers(0, 2**32 - 1),
)
def test_linearity(memory, order, a, b, seed):
    rng = np.random.default_rng(seed)
    x, y = rng.standard_normal((2, 30, 3))
    options = {"window": 10} if memory == "window" else {}

    def apply(signal):
        return run(FractionalOperator(order, 0.01, (3,), memory=memory, **options), signal)

    combined = apply(a * x + b * y)
    separate = a * apply(x) + b * apply(y)
    scale = 1.0 + np.abs(a * apply(x)).max() + np.abs(b * apply(y)).max()
    assert np.abs(combined - separate).max() <= 1e-11 * scale


@pytest.mark.parametrize("memory", MEMORY_MODES)
def test_batch_of_100_equals_each_run_alone(memory):
    x = np.random.default_rng(5).standard_normal((60, 100, 4))
    options = {"window": 25} if memory == "window" else {}
    batched = run(FractionalOperator(-0.8, 1e-3, (100, 4), memory=memory, **options), x)
    for b in range(100):
        alone = run(FractionalOperator(-0.8, 1e-3, (4,), memory=memory, **options), x[:, b])
        np.testing.assert_allclose(batched[:, b], alone, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("order", [-0.8, 0.2, 1.5])
def test_window_equals_full_until_window_is_full(order):
    L = 50
    x = np.random.default_rng(6).standard_normal((80, 3))
    window = run(FractionalOperator(order, 1e-2, (3,), memory="window", window=L), x)
    full = run(FractionalOperator(order, 1e-2, (3,)), x)
    np.testing.assert_allclose(window[:L], full[:L], rtol=1e-12, atol=1e-13)
    assert np.abs(window[L:] - full[L:]).max() > 1e-6


def test_window_integral_of_constant_freezes():
    """The documented caveat: truncation removes integral action on a constant error."""
    L, h = 100, 1e-2
    y = run(FractionalOperator(-0.8, h, (), memory="window", window=L), np.ones(300))
    np.testing.assert_allclose(y[L:], y[L - 1], rtol=1e-12)
    exact_end = (299 * h) ** 0.8 / gamma(1.8)
    assert y[-1] < 0.5 * exact_end


# --- Oustaloup ------------------------------------------------------------------------------


@pytest.mark.parametrize("beta", [0.2, 0.5, 0.8])
def test_oustaloup_frequency_response(beta):
    """Stated tolerance (defaults, dt = 1 ms): |H/G − 1| ≤ 1.1 β (ω/ω_h + ω_b/ω) + 1e-4.

    G is the GL symbol ((1 − e^(−jωh))/h)^β; against (jω)^β add GL's own β ω h/2 term.
    """
    h = 1e-3
    omega_b, omega_h = default_band(h)
    sos = oustaloup_sos(beta, h)
    omega = np.logspace(math.log10(10 * omega_b), math.log10(omega_h), 400)
    _, H = sosfreqz(sos, worN=omega * h)
    edge = 1.1 * beta * (omega / omega_h + omega_b / omega) + 1e-4
    gl_symbol = ((1 - np.exp(-1j * omega * h)) / h) ** beta
    assert np.all(np.abs(H / gl_symbol - 1) <= edge)
    continuous = (1j * omega) ** beta
    assert np.all(np.abs(H / continuous - 1) <= edge + 0.55 * beta * omega * h)


def test_oustaloup_streaming_matches_section_cascade():
    """The parallel realization equals the cascade of the sections (scipy.signal.sosfilt)."""
    h = 1e-3
    x = np.random.default_rng(7).standard_normal((5000, 2))
    sos = oustaloup_sos(0.3, h, band=(1e-3, 1e3), n=8)
    cascade = sosfilt(sos, x, axis=0)
    op = FractionalOperator(0.3, h, (2,), memory="oustaloup", band=(1e-3, 1e3), n=8)
    np.testing.assert_allclose(run(op, x), cascade, rtol=0, atol=1e-10 * np.abs(cascade).max())


def test_oustaloup_defaults_track_full_over_a_20_s_run():
    """Paper setting: dt = 1 ms, 20 s, orders −0.8 and 0.2 of smooth controller-like errors."""
    h, n = 1e-3, 20_000
    t = np.arange(n) * h
    x = np.stack([np.sin(0.8 * t), np.exp(-2 * t) * np.sin(5 * t) + 0.1 * np.sin(0.5 * t)], 1)
    # Errors relative to each channel's peak; D^0.2's largest error is at the onset (t < 50 ms,
    # the high-frequency content that the band edge at π/dt cannot fully represent).
    for order, tol_all, tol_late in [(-0.8, 2e-4, 2e-4), (0.2, 2e-3, 1e-4)]:
        full = run(FractionalOperator(order, h, (2,)), x)
        ous = run(FractionalOperator(order, h, (2,), memory="oustaloup"), x)
        err = np.abs(ous - full) / np.abs(full).max(axis=0)
        assert err.max() < tol_all, order
        assert err[t >= 1.0].max() < tol_late, order


@pytest.mark.parametrize("beta", [0.2, 0.8])
def test_oustaloup_integral_of_constant_keeps_integral_action(beta):
    h, n, c = 1e-3, 20_000, 1.5
    t = np.arange(n) * h
    y = run(FractionalOperator(-beta, h, (), memory="oustaloup"), np.full(n, c))
    exact = c * t**beta / gamma(1 + beta)
    mask = t >= 1.0
    assert np.abs(y[mask] / exact[mask] - 1).max() < 1e-3


# --- steady state of a sinusoid: D^α sin ωt → ω^α sin(ωt + απ/2) ----------------------------


@pytest.mark.parametrize("memory", ["full", "oustaloup"])
@pytest.mark.parametrize("alpha", [-0.8, -0.3, 0.2, 0.5, 1.4])
def test_sinusoid_steady_state(memory, alpha):
    h, n, omega = 1e-3, 12_000, 2 * np.pi
    t = np.arange(n) * h
    y = run(FractionalOperator(alpha, h, (), memory=memory), np.sin(omega * t))
    tail = t >= t[-1] - 2.0
    a, b = fit_sinusoid(t[tail], y[tail], omega)
    # ω^α sin(ωt + απ/2) = Re(E) sin ωt + Im(E) cos ωt with E = ω^α e^(jαπ/2).
    expected = omega**alpha * np.exp(1j * alpha * np.pi / 2)
    err = abs(complex(a, b) - expected) / abs(expected)
    assert err < abs(alpha) * omega * h + 2e-3, err  # GL's own O(α ω h) error


@pytest.mark.parametrize("alpha", [0.2, 0.5, 1.4])
def test_window_sinusoid_steady_state_is_truncated_fir(alpha):
    h, L, omega = 1e-3, 1000, 2 * np.pi
    t = np.arange(4000) * h
    y = run(FractionalOperator(alpha, h, (), memory="window", window=L), np.sin(omega * t))
    a, b = fit_sinusoid(t[-2000:], y[-2000:], omega)
    fir = h ** (-alpha) * np.sum(gl_weights(alpha, L) * np.exp(-1j * omega * h * np.arange(L)))
    assert abs(complex(a, b) - fir) < 1e-9 * abs(fir)
    expected = omega**alpha * np.exp(1j * alpha * np.pi / 2)
    # Truncation error ≈ |w_L| h^(−α)/|1 − e^(−jωh)| ≈ (Lh)^(−1−α)/(|Γ(−α)| ω^(1+α)).
    bound = (L * h) ** (-1 - alpha) / (abs(gamma(-alpha)) * omega ** (1 + alpha))
    assert abs(fir - expected) / abs(expected) < 2 * bound + alpha * omega * h


# --- differint cross-check ------------------------------------------------------------------


@pytest.mark.parametrize("alpha", [-0.5, 0.3, 0.7, 1.5])
def test_matches_differint(alpha):
    df = pytest.importorskip("differint.differint")
    n, end = 200, 1.5  # differint convolves circularly: only its last value is the GL sum
    h = end / (n - 1)
    f = lambda t: t**2 + np.sin(3 * t)  # noqa: E731
    reference = df.GL(alpha, f, 0.0, end, n)[-1]
    ours = run(FractionalOperator(alpha, h, ()), f(np.arange(n) * h))[-1]
    assert ours == pytest.approx(reference, rel=1e-10)


# --- state, copies, validation --------------------------------------------------------------


@pytest.mark.parametrize("memory", MEMORY_MODES)
def test_copy_and_reset(memory):
    x = np.random.default_rng(8).standard_normal((40, 2, 3))
    options = {"window": 16} if memory == "window" else {}
    op = FractionalOperator(-0.8, 1e-3, (2, 3), memory=memory, caputo=True, **options)
    reference = run(copy.deepcopy(op), x)
    run(op, x[:20])
    for clone in (op.copy(), copy.deepcopy(op)):
        np.testing.assert_array_equal(run(clone, x[20:]), reference[20:])
        assert clone.k == 40
    assert op.k == 20  # the clones did not advance the original
    np.testing.assert_array_equal(run(op, x[20:]), reference[20:])
    op.reset()
    np.testing.assert_array_equal(run(op, x), reference)


def test_nbytes_full_grows_while_others_stay_bounded():
    sizes = {}
    for memory in MEMORY_MODES:
        options = {"window": 64} if memory == "window" else {}
        op = FractionalOperator(-0.8, 1e-3, (10, 4), memory=memory, **options)
        before = op.nbytes
        run(op, np.zeros((300, 10, 4)))
        sizes[memory] = (before, op.nbytes)
    assert sizes["full"][1] >= 300 * 40 * 8
    assert sizes["window"][0] == sizes["window"][1] == 2 * 64 * 40 * 8 + 64 * 8
    assert sizes["oustaloup"][0] == sizes["oustaloup"][1]


def test_unknown_or_misplaced_options_raise_type_error():
    with pytest.raises(TypeError, match="'windw'"):
        FractionalOperator(0.2, 1e-3, (4,), memory="window", windw=10)
    with pytest.raises(TypeError, match="'window'.*memory='oustaloup'"):
        FractionalOperator(0.2, 1e-3, (4,), memory="oustaloup", window=10)
    with pytest.raises(TypeError, match="'band'"):
        FractionalOperator(0.2, 1e-3, (4,), band=(1e-3, 1e3))


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        (dict(order=2.0), r"order .*\(-2, 2\).*2\.0"),
        (dict(order=float("nan")), "order must be finite"),
        (dict(dt=0.0), r"dt must be > 0.*0\.0"),
        (dict(shape=(2, -1)), r"shape .*\(2, -1\)"),
        (dict(memory="short"), "memory must be one of .*'short'"),
        (dict(caputo="yes"), "caputo must be a bool"),
        (dict(order=1.2, caputo=True), "caputo=True needs order < 1"),
        (dict(memory="window", window=0), "window must be an integer >= 1; got 0"),
        (dict(memory="oustaloup", n=0), "n must be an integer >= 1; got 0"),
        (dict(memory="oustaloup", band=(1e-3, 4e3)), r"omega_h <= pi/dt = 3141\.59.*4000"),
        (dict(memory="oustaloup", band=(10.0, 1.0)), "0 < omega_b < omega_h"),
    ],
)
def test_bad_values_raise_value_error(kwargs, pattern):
    args = dict(order=0.2, dt=1e-3, shape=(4,))
    args.update(kwargs)
    with pytest.raises(ValueError, match=pattern):
        FractionalOperator(**args)


def test_step_checks_the_sample_shape():
    op = FractionalOperator(0.2, 1e-3, (3, 4))
    with pytest.raises(ValueError, match=r"x must have shape \(3, 4\); got shape \(4,\)"):
        op.step(np.zeros(4))
    assert op.k == 0


def test_other_validations():
    with pytest.raises(ValueError, match="sigma must be strictly between 0 and 1; got 1.2"):
        FractionalPair(1.2, 1e-3, (4,))
    with pytest.raises(ValueError, match="order must be strictly between 0 and 1"):
        oustaloup_sos(1.2, 1e-3)
    with pytest.raises(ValueError, match="n must be an integer >= 0; got -1"):
        gl_weights(0.5, -1)
    assert default_band(1e-3) == (DEFAULT_OMEGA_B, math.pi / 1e-3)
    assert FractionalOperator(0.2, 1e-3, 4).shape == (4,)


@pytest.mark.parametrize("order", [0.2, -0.8, 1.3])
def test_oustaloup_records_are_the_operator_memory(order):
    """The records of an operator (and of a pair) are views of its memory: stepping them
    with the compiled step gives the operator's own outputs, and the operator then continues
    from the memory the records left (as the compiled loop hands it back)."""
    from quadsmc.controllers.fractional import _oustaloup_step, oustaloup_records

    rng = np.random.default_rng(2)
    B, n = 3, 2
    op = FractionalOperator(order, 1e-3, (B, n), memory="oustaloup", n=4)
    twin = op.copy()
    rec = oustaloup_records(op, B)
    assert rec.s.shape[0] == rec.integer_state.shape[0] == rec.prev.shape[0] == B
    nb = rec.c.shape[0]
    for _ in range(5):
        x = rng.normal(size=(B, n))
        y = np.empty(B * n)
        _oustaloup_step(rec.s.reshape(B * n, nb), rec.c, rec.rho, rec.direct, rec.has_filter,
                        rec.m, rec.dt, rec.integer_state.reshape(B * n, abs(rec.m)),
                        x.reshape(-1), y)
        assert np.array_equal(y.reshape(B, n), twin.step(x))
    x = rng.normal(size=(B, n))
    assert np.array_equal(op.step(x), twin.step(x))
    if order < 0:
        pair = FractionalPair(order + 1.0, 1e-3, (B, n), memory="oustaloup")
        assert oustaloup_records(pair, B).prev.shape == (B, n)


def test_oustaloup_records_only_for_oustaloup_without_caputo():
    from quadsmc.controllers.fractional import oustaloup_records

    for kw in ({"memory": "full"}, {"memory": "window"}, {"memory": "oustaloup", "caputo": True}):
        assert oustaloup_records(FractionalOperator(0.2, 1e-3, (2, 1), **kw), 2) is None
        assert oustaloup_records(FractionalPair(0.2, 1e-3, (2, 1), **kw), 2) is None
    assert oustaloup_records(FractionalOperator(0.0, 1e-3, (2, 1), memory="oustaloup"), 2) is None
