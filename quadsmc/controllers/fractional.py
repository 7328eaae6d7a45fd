"""Streaming fractional-order operators: Grünwald–Letnikov and Oustaloup (SPEC §6).

One sample in, one value out, per control step, for a whole batch of vehicles and channels.
An operator of order α approximates the Riemann–Liouville differintegral D^α of the sampled
signal f(t_0), f(t_1), ... (t_k = k·dt, f = 0 before t_0); α > 0 is a derivative, α < 0 an
integral of order −α, α = 0 the identity.

Three memory modes (SPEC §6):

``full``
    Exact Grünwald–Letnikov (GL) sum over the whole history, the reference. O(k) per step.
``window``
    The GL sum truncated to the last L samples (short-memory principle). O(L) per step.
``oustaloup``
    Oustaloup's recursive approximation of s^β (β the fractional part of α) on a band
    [ω_b, ω_h], discretized per first-order section with the backward-Euler map, followed by
    exact integer-order backward differences or running sums. O(N) per step.

The NN-FISMC needs D^(σ−1) e and D^σ e with D^σ e the time derivative of D^(σ−1) e
(SPEC §7); :class:`FractionalPair` returns both, the derivative being the backward difference
of the integral, so that relation holds exactly in discrete time in every mode.

See ``docs/fractional.md`` for the definitions, accuracy figures and guidance.
"""

from __future__ import annotations

import copy as _copy
import math
import numbers

from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = [
    "MEMORY_MODES",
    "DEFAULT_WINDOW",
    "DEFAULT_OUSTALOUP_N",
    "DEFAULT_OMEGA_B",
    "default_band",
    "gl_weights",
    "oustaloup_sos",
    "FractionalOperator",
    "FractionalPair",
]

MEMORY_MODES = ("full", "window", "oustaloup")
"""Accepted values of ``memory``."""

DEFAULT_WINDOW = 1000
"""Default window length L of ``memory="window"``, samples (1 s at dt = 1 ms)."""

DEFAULT_OUSTALOUP_N = 12
"""Default Oustaloup order N (2N + 1 = 25 first-order sections, ~3 per decade)."""

DEFAULT_OMEGA_B = 1e-5
"""Default lower band edge ω_b, rad/s: far below 1/(20 s) so that 20 s runs keep memory."""

# Options accepted by each memory mode (unknown or misplaced options raise TypeError).
_MODE_OPTIONS = {"full": (), "window": ("window",), "oustaloup": ("band", "n")}


def default_band(dt):
    """Default Oustaloup band ``(DEFAULT_OMEGA_B, π/dt)``, rad/s.

    The upper edge is the Nyquist rate, the highest value allowed: Oustaloup's error near the
    top edge falls only like β·ω/ω_h, so the band is made as wide as the guard permits.

    Parameters
    ----------
    dt : float
        Sampling step, s.

    Returns
    -------
    tuple of float
        ``(omega_b, omega_h)``, rad/s.

    Examples
    --------
    >>> default_band(1e-3)
    (1e-05, 3141.592653589793)
    """
    return (DEFAULT_OMEGA_B, math.pi / _check_dt(dt))


def gl_weights(order, n):
    """First n Grünwald–Letnikov weights w_0 … w_{n−1} of order α (SPEC §6).

    ``w_0 = 1``, ``w_j = w_{j−1} (1 − (1 + α)/j)``, i.e. w_j = (−1)^j binom(α, j), the
    coefficients of (1 − z)^α.

    Parameters
    ----------
    order : float
        α; any real (α < 0 gives integral weights).
    n : int
        Number of weights, ≥ 0.

    Returns
    -------
    ndarray, shape (n,)

    Examples
    --------
    >>> gl_weights(1.0, 4).tolist()
    [1.0, -1.0, -0.0, -0.0]
    >>> gl_weights(-1.0, 3)
    array([1., 1., 1.])
    """
    alpha = _check_real("order", order)
    n = _check_int("n", n, minimum=0)
    w = np.empty(n)
    if n:
        w[0] = 1.0
        # cumprod applies the recurrence factor by factor, in the same order as the loop.
        np.cumprod(1.0 - (1.0 + alpha) / np.arange(1, n), out=w[1:])
    return w


def oustaloup_sos(order, dt, band=None, n=DEFAULT_OUSTALOUP_N):
    """Discrete Oustaloup approximation of s^α, 0 < α < 1, as first-order sections (SPEC §6).

    Continuous filter (Oustaloup), with r = ω_h/ω_b::

        s^α ≈ ω_h^α Π_{k=−N..N} (s + ω'_k)/(s + ω_k),
        ω'_k = ω_b r^((k + N + (1 − α)/2)/(2N + 1)),  ω_k = ω_b r^((k + N + (1 + α)/2)/(2N + 1)).

    Each section is discretized with the backward-Euler map s = (1 − z⁻¹)/dt, so the filter
    approximates the GL symbol ((1 − z⁻¹)/dt)^α, i.e. the ``full`` reference, rather than
    (jω)^α; the two differ by GL's own O(α·ω·dt) discretization error.

    Parameters
    ----------
    order : float
        α, strictly between 0 and 1.
    dt : float
        Sampling step, s.
    band : tuple of float, optional
        ``(omega_b, omega_h)``, rad/s, 0 < ω_b < ω_h ≤ π/dt. Default :func:`default_band`.
    n : int
        Oustaloup order N ≥ 1 (2N + 1 sections).

    Returns
    -------
    ndarray, shape (2N + 1, 6)
        Second-order-section layout of :func:`scipy.signal.sosfilt` (``[b0, b1, b2, 1, a1,
        a2]``, with b2 = a2 = 0); the gain ω_h^α is folded into the first row.

    Raises
    ------
    ValueError
        If α is not in (0, 1), or band or n is invalid (ω_h above the Nyquist rate π/dt).

    Examples
    --------
    >>> from scipy.signal import sosfreqz
    >>> sos = oustaloup_sos(0.5, 1e-3)
    >>> w, H = sosfreqz(sos, worN=[1e-3])          # ω = 1 rad/s
    >>> round(float(abs(H[0])), 3)
    1.0
    """
    alpha = _check_real("order", order)
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"order must be strictly between 0 and 1 for oustaloup_sos; got {order!r}")
    dt = _check_dt(dt)
    band = _check_band(band, dt)
    n = _check_int("n", n, minimum=1)
    num, den, gain = _oustaloup_sections(alpha, band, n, dt)
    sos = np.zeros((num.size, 6))
    sos[:, 0] = num / den
    sos[:, 1] = -1.0 / den
    sos[:, 3] = 1.0
    sos[:, 4] = -1.0 / den
    sos[0, :2] *= gain
    return sos


class FractionalOperator:
    """Streaming fractional differintegral of order α, batched over a sample shape (SPEC §6).

    The k-th call of :meth:`step` (k = 0, 1, …) takes f(t_k) and returns D^α f(t_k), with
    f = 0 before t_0. With GL::

        D^α f(t_k) ≈ dt^(−α) Σ_{j=0..k} w_j f(t_{k−j}),   w = gl_weights(α, k + 1).

    Parameters
    ----------
    order : float
        α in (−2, 2): α > 0 derivative, α < 0 integral of order −α, 0 identity.
    dt : float
        Sampling step, s (> 0).
    shape : tuple of int or int
        Shape of one sample, e.g. ``(B, 4)``: B vehicles, 4 channels, all independent.
    memory : {"full", "window", "oustaloup"}
        ``"full"`` (default): exact GL sum over the whole history, the reference. The history
        lives in a preallocated buffer that doubles when full (amortized O(1) growth); each
        step is one dot product with the reversed weights, O(k·size) time and memory.

        ``"window"``: GL sum over the last L samples only (short-memory principle), kept in a
        ring buffer; equal to ``"full"`` while k < L, O(L·size) per step. **Warning**: for
        integrals (α < 0) the weights decay slowly, |w_j| ∝ j^(−1−α), so truncation throws
        away most of the memory: the integral of a constant stops growing once k ≥ L
        (it freezes at its value at t = (L − 1)·dt), i.e. integral action on a constant error
        is lost. Derivatives of small order (|w_j| ∝ j^(−1.2) for α = 0.2) also converge
        slowly in L. Not suitable for the NN-FISMC integral term.

        ``"oustaloup"``: α = m + β with m = ⌊α⌋ and 0 ≤ β < 1; s^β is Oustaloup's filter on
        ``band`` with order ``n`` (see :func:`oustaloup_sos`), realized in parallel
        (partial-fraction) form so the 2N + 1 sections update in one vectorized operation,
        O(N·size) per step and bounded memory; s^m is exact: m backward differences
        (1 − z⁻¹)/dt for m > 0, |m| running sums dt/(1 − z⁻¹) for m < 0. So an integral
        s^(−0.8) = s^0.2 · (1/s) keeps true integral action at DC, and the order-0.2 and
        order −0.8 operators share the same s^0.2 filter: the former is the backward
        difference of the latter exactly (to rounding), as in GL. Integer orders are exact.
    caputo : bool
        If True, the operator acts on f − f(t_0): for 0 < α < 1 this is the Caputo
        derivative (SPEC §6). For α ≤ 0 it gives the integral of f − f(t_0), whose
        derivative of order 1 + α is the Caputo one (what :class:`FractionalPair` needs).
        Rejected for α ≥ 1, where Caputo's form would also need f'(t_0).
    **options
        ``window`` (int ≥ 1, ``memory="window"`` only): L, default :data:`DEFAULT_WINDOW`.

        ``band`` (``(omega_b, omega_h)``, rad/s, ``memory="oustaloup"`` only): default
        :func:`default_band` = (1e-5, π/dt). ω_h above the Nyquist rate π/dt raises
        ValueError: no discrete signal has content there.

        ``n`` (int ≥ 1, ``memory="oustaloup"`` only): Oustaloup order N, default
        :data:`DEFAULT_OUSTALOUP_N` = 12.

    Raises
    ------
    TypeError
        For an unknown option or an option of another memory mode.
    ValueError
        For an out-of-range parameter (the message names it, its value and what is expected).

    Notes
    -----
    Oustaloup defaults: for dt = 1e-3 the band (1e-5, π/dt) with N = 12 keeps the discrete
    response within about β·(ω·dt/π + 1e-5/ω) of the GL symbol, e.g. 6e-4 relative at
    10 rad/s for β = 0.2; over 20 s the order −0.8 output stays within ~1e-4 (relative to its
    peak) of ``full`` on smooth signals (``docs/fractional.md``). Larger N does not help: the
    error comes from the band edges, not from the ripple.

    The operator's state is plain NumPy arrays: ``copy.deepcopy`` (or :meth:`copy`) gives an
    independent operator that continues from the same state.

    Examples
    --------
    >>> op = FractionalOperator(-1.0, 0.5, (2,))     # running integral, exact in any mode
    >>> [op.step(np.array([1.0, 2.0])).tolist() for _ in range(3)]
    [[0.5, 1.0], [1.0, 2.0], [1.5, 3.0]]
    >>> d = FractionalOperator(0.2, 1e-3, (100, 4), memory="oustaloup")
    >>> d.step(np.zeros((100, 4))).shape
    (100, 4)
    """

    def __init__(self, order, dt, shape, memory="full", caputo=False, **options):
        self.order = _check_real("order", order)
        if not -2.0 < self.order < 2.0:
            raise ValueError(f"order must be a real number in (-2, 2); got {order!r}")
        self.dt = _check_dt(dt)
        self.shape = _check_shape(shape)
        if memory not in MEMORY_MODES:
            raise ValueError(f"memory must be one of {MEMORY_MODES}; got {memory!r}")
        self.memory = memory
        if not isinstance(caputo, (bool, np.bool_)):
            raise ValueError(f"caputo must be a bool; got {caputo!r}")
        if caputo and self.order >= 1.0:
            raise ValueError(
                f"caputo=True needs order < 1 (Caputo's form above 1 also needs f'(0)); "
                f"got order={order!r}"
            )
        self.caputo = bool(caputo)
        self.options = _check_options(memory, options, self.dt)
        size = math.prod(self.shape)
        if self.order == 0.0:
            self._kernel = _Identity()
        elif memory == "full":
            self._kernel = _FullKernel(self.order, self.dt, size)
        elif memory == "window":
            self._kernel = _WindowKernel(self.order, self.dt, size, self.options["window"])
        else:
            self._kernel = _OustaloupKernel(
                self.order, self.dt, size, self.options["band"], self.options["n"]
            )
        self.reset()

    def step(self, x):
        """Take f(t_k) and return D^α f(t_k), then advance k.

        Parameters
        ----------
        x : array_like of float, shape ``self.shape``
            The sample at t_k.

        Returns
        -------
        ndarray, shape ``self.shape``
            A new array (not a view of the operator's state).
        """
        x = np.asarray(x, dtype=float)
        if x.shape != self.shape:
            raise ValueError(f"x must have shape {self.shape}; got shape {x.shape}")
        flat = x.reshape(-1)
        if self.caputo:
            if self._x0 is None:
                self._x0 = flat.copy()
            flat = flat - self._x0
        y = self._kernel.step(flat, self.k)
        self.k += 1
        return y.reshape(self.shape)

    def reset(self):
        """Forget the history: the next :meth:`step` is t_0 again."""
        self.k = 0
        self._x0 = None
        self._kernel.reset()

    def copy(self):
        """Independent deep copy, continuing from the same state."""
        return _copy.deepcopy(self)

    @property
    def nbytes(self):
        """Bytes of state held now (history, ring buffer or filter states, and weights)."""
        return self._kernel.nbytes + (0 if self._x0 is None else self._x0.nbytes)

    def __repr__(self):
        opts = "".join(f", {k}={v!r}" for k, v in self.options.items())
        return (
            f"FractionalOperator(order={self.order!r}, dt={self.dt!r}, shape={self.shape!r}, "
            f"memory={self.memory!r}, caputo={self.caputo!r}{opts})"
        )


class FractionalPair:
    """D^(σ−1) f and D^σ f together, the second the backward difference of the first (SPEC §7).

    The NN-FISMC surface uses the integral D^(σ−1) e and its control law the derivative
    D^σ e, which must be the time derivative of that same integral for (17) to hold. This
    class runs one :class:`FractionalOperator` of order σ − 1 and returns, at each step,
    ``I_k`` and ``(I_k − I_{k−1})/dt`` (I_{−1} = 0). In ``full`` mode that derivative is the
    order-σ GL sum (to rounding); in ``oustaloup`` mode it is the Oustaloup s^σ filter output
    (to rounding); in ``window`` mode it is the difference of the truncated integral.

    Parameters
    ----------
    sigma : float
        σ, strictly between 0 and 1 (paper: 0.2).
    dt, shape, memory, caputo, **options
        As for :class:`FractionalOperator` (``caputo=True`` gives the Caputo derivative of
        order σ and the integral of f − f(t_0)).

    Examples
    --------
    >>> pair = FractionalPair(0.2, 1e-3, (1, 4), memory="oustaloup")
    >>> integral, derivative = pair.step(np.ones((1, 4)))
    >>> bool(np.allclose(derivative, integral / 1e-3))
    True
    """

    def __init__(self, sigma, dt, shape, memory="full", caputo=False, **options):
        self.sigma = _check_real("sigma", sigma)
        if not 0.0 < self.sigma < 1.0:
            raise ValueError(f"sigma must be strictly between 0 and 1; got {sigma!r}")
        self.integral = FractionalOperator(
            self.sigma - 1.0, dt, shape, memory=memory, caputo=caputo, **options
        )
        self.reset()

    @property
    def dt(self):
        """Sampling step, s."""
        return self.integral.dt

    @property
    def shape(self):
        """Shape of one sample."""
        return self.integral.shape

    @property
    def k(self):
        """Number of samples taken."""
        return self.integral.k

    @property
    def nbytes(self):
        """Bytes of state held now."""
        return self.integral.nbytes + self._prev.nbytes

    def step(self, x):
        """Take f(t_k); return ``(D^(σ−1) f(t_k), D^σ f(t_k))``, each of shape ``self.shape``."""
        value = self.integral.step(x)
        derivative = np.empty(value.shape)
        _backward_difference(value.reshape(-1), self._prev.reshape(-1), self.integral.dt,
                             derivative.reshape(-1))
        return value, derivative

    def reset(self):
        """Forget the history."""
        self.integral.reset()
        self._prev = np.zeros(self.integral.shape)

    def copy(self):
        """Independent deep copy, continuing from the same state."""
        return _copy.deepcopy(self)


# --- kernels: the per-mode state and update, on flattened samples of length `size` ---------


class _Identity:
    nbytes = 0

    def step(self, x, k):
        return x.copy()

    def reset(self):
        pass


class _FullKernel:
    """Whole history in a doubling buffer; one GEMV with the reversed, scaled weights."""

    _INITIAL_ROWS = 16

    def __init__(self, order, dt, size):
        self.order, self.scale, self.size = order, dt ** (-order), size

    def reset(self):
        self._grow(self._INITIAL_ROWS, keep=0)

    def _grow(self, rows, keep):
        hist = np.zeros((rows, self.size))
        if keep:
            hist[:keep] = self.hist[:keep]
        self.hist = hist
        # rw[rows − 1 − j] = w_j, so rw[rows − 1 − k:] pairs w_k … w_0 with f_0 … f_k.
        self.rw = gl_weights(self.order, rows)[::-1].copy()

    def step(self, x, k):
        rows = self.hist.shape[0]
        if k == rows:
            self._grow(2 * rows, keep=k)
            rows *= 2
        self.hist[k] = x
        y = self.rw[rows - 1 - k :] @ self.hist[: k + 1]
        y *= self.scale
        return y

    @property
    def nbytes(self):
        return self.hist.nbytes + self.rw.nbytes


class _WindowKernel:
    """Last L samples in a doubled ring buffer, so the window is always one contiguous slice."""

    def __init__(self, order, dt, size, window):
        self.L, self.size = window, size
        self.rw = (dt ** (-order)) * gl_weights(order, window)[::-1]

    def reset(self):
        # Rows i and i + L hold the same sample; rows i+1 … i+L are oldest … newest.
        self.buf = np.zeros((2 * self.L, self.size))

    def step(self, x, k):
        i = k % self.L
        self.buf[i] = x
        self.buf[i + self.L] = x
        return self.rw @ self.buf[i + 1 : i + 1 + self.L]

    @property
    def nbytes(self):
        return self.buf.nbytes + self.rw.nbytes


class _OustaloupKernel:
    """Oustaloup s^β in parallel form, then exact integer-order differences or sums.

    With q = z⁻¹ each backward-Euler section is g_k (1 − a_k q)/(1 − c_k q); the product is
    expanded as G (D + Σ_k ρ_k/(1 − c_k q)), so each branch state obeys
    s_k ← c_k s_k + x. Zeros and poles interlace, so all ρ_k have one sign and the
    expansion is well conditioned (no cancellation between branches).
    """

    def __init__(self, order, dt, size, band, n):
        self.dt, self.size = dt, size
        self.m = math.floor(order)
        beta = order - self.m
        self.has_filter = beta > 0.0
        if self.has_filter:
            num, den, gain = _oustaloup_sections(beta, band, n, dt)
            a = 1.0 / num
            c = 1.0 / den
            g = gain * np.prod(num / den)
            ratio_a = 1.0 - a[None, :] / c[:, None]
            ratio_c = 1.0 - c[None, :] / c[:, None]
            np.fill_diagonal(ratio_c, 1.0)
            self.rho = g * np.prod(ratio_a, axis=1) / np.prod(ratio_c, axis=1)
            self.direct = float(g * np.prod(a / c))
            self.c = c

    def reset(self):
        # Branch states, one contiguous row of 2N + 1 per sample (what the kernel walks).
        self.s = np.zeros((self.size, self.c.size)) if self.has_filter else np.zeros((0, 0))
        # Column r of sample i's row: previous input of difference stage r (m > 0) or
        # accumulator r (m < 0); one row per sample, so a member's memory is contiguous.
        self.integer_state = np.zeros((self.size, abs(self.m)))

    def step(self, x, k):
        y = np.empty(self.size)
        _oustaloup_step(self.s, self.c, self.rho, self.direct, self.has_filter, self.m,
                        self.dt, self.integer_state, x, y)
        return y

    @property
    def nbytes(self):
        total = self.s.nbytes + self.integer_state.nbytes
        if self.has_filter:
            total += self.c.nbytes + self.rho.nbytes
        return total


@njit(cache=True, nogil=True)
def _oustaloup_filter(s, c, rho, direct, x, y):
    """Parallel-form Oustaloup filter, one step for every sample (compiled).

    Per sample i and branch k: ``s_ik ← c_k s_ik + x_i``, then
    ``y_i = Σ_k ρ_k s_ik + D x_i``, the branches summed in index order, so a sample's output
    does not depend on how many samples are filtered together.
    """
    size, nb = s.shape
    for i in range(size):
        xi = x[i]
        acc = 0.0
        for k in range(nb):
            v = s[i, k] * c[k] + xi
            s[i, k] = v
            acc += rho[k] * v
        y[i] = acc + direct * xi


@njit(cache=True, nogil=True)
def _oustaloup_step(s, c, rho, direct, has_filter, m, dt, integer_state, x, y):
    """One step of :class:`_OustaloupKernel` (compiled): the s^β filter when ``has_filter``,
    then the |m| integer-order stages (differences if m > 0, sums if m < 0); ``y`` = output."""
    if has_filter:
        _oustaloup_filter(s, c, rho, direct, x, y)
    else:  # element by element: a slice assignment compiles numba's shape-error message
        for i in range(x.shape[0]):
            y[i] = x[i]
    if m != 0:
        _integer_stages(integer_state, m > 0, dt, y)


@njit(cache=True, nogil=True)
def _backward_difference(value, prev, dt, out):
    """``out = (value − prev) / dt``, then ``prev ← value`` (:class:`FractionalPair`'s D^σ as
    the backward difference of D^(σ−1)), element by element, in place."""
    for i in range(value.shape[0]):
        out[i] = (value[i] - prev[i]) / dt
        prev[i] = value[i]


@njit(cache=True, nogil=True)
def _integer_stages(state, difference, dt, y):
    """Exact integer-order stages in place on ``y``: backward differences (1 − z⁻¹)/dt when
    ``difference``, else running sums dt/(1 − z⁻¹); ``state`` (size, stages)."""
    for i in range(y.shape[0]):
        for r in range(state.shape[1]):
            if difference:
                d = (y[i] - state[i, r]) / dt
                state[i, r] = y[i]
                y[i] = d
            else:
                state[i, r] += dt * y[i]
                y[i] = state[i, r]


class OustaloupRecord(NamedTuple):
    """A :class:`FractionalOperator` or :class:`FractionalPair` in Oustaloup mode as arrays
    for compiled code: the realization (``has_filter``, ``c``, ``rho``, ``direct``, ``m``,
    ``dt``) and its memory, one row per member (``s`` branch states, ``integer_state``
    integer stages, ``prev`` a pair's previous integral, no columns for an operator)."""

    has_filter: bool
    c: np.ndarray
    rho: np.ndarray
    direct: float
    m: int
    dt: float
    s: np.ndarray
    integer_state: np.ndarray
    prev: np.ndarray


def oustaloup_records(frac, batch: int):
    """The :class:`OustaloupRecord` of ``frac``, a :class:`FractionalPair` or a
    :class:`FractionalOperator` (views of its memory, shaped ``(batch, …)``), or ``None``
    when it is not in Oustaloup mode without Caputo's correction."""
    pair = isinstance(frac, FractionalPair)
    op = frac.integral if pair else frac
    if op.memory != "oustaloup" or op.caputo or op.order == 0.0:
        return None
    k = op._kernel
    per = k.size // batch  # samples (channels) of one member
    c = k.c if k.has_filter else np.zeros(0)
    rho = k.rho if k.has_filter else np.zeros(0)
    prev = frac._prev.reshape(batch, per) if pair else np.zeros((batch, 0))
    return OustaloupRecord(bool(k.has_filter), np.ascontiguousarray(c, dtype=float),
                           np.ascontiguousarray(rho, dtype=float),
                           float(k.direct) if k.has_filter else 0.0, int(k.m), float(k.dt),
                           k.s.reshape(batch, per * k.s.shape[1]),
                           k.integer_state.reshape(batch, per * abs(k.m)), prev)


# --- validation of the arguments -----------------------------------------------------------


def _oustaloup_zpk(alpha, band, n):
    """Continuous Oustaloup zeros ω'_k, poles ω_k (rad/s, as positive numbers) and gain."""
    omega_b, omega_h = band
    k = np.arange(-n, n + 1)
    ratio = omega_h / omega_b
    zeros = omega_b * ratio ** ((k + n + (1.0 - alpha) / 2.0) / (2 * n + 1))
    poles = omega_b * ratio ** ((k + n + (1.0 + alpha) / 2.0) / (2 * n + 1))
    return zeros, poles, omega_h**alpha


def _oustaloup_sections(alpha, band, n, dt):
    """Oustaloup's sections (s + ω'_k)/(s + ω_k) by backward Euler, s = (1 − q⁻¹)/dt (SPEC §6).

    Section k becomes ``(num_k − q⁻¹)/(den_k − q⁻¹)`` with ``num_k = 1 + ω'_k dt`` and
    ``den_k = 1 + ω_k dt``; returns ``(num, den, gain)``, the gain of the continuous filter.
    """
    zeros, poles, gain = _oustaloup_zpk(alpha, band, n)
    return 1.0 + zeros * dt, 1.0 + poles * dt, gain


def _check_real(name, value):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number; got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite; got {value!r}")
    return value


def _check_int(name, value, minimum):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer >= {minimum}; got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}; got {value!r}")
    return int(value)


def _check_dt(dt):
    value = _check_real("dt", dt)
    if value <= 0.0:
        raise ValueError(f"dt must be > 0 (seconds); got {dt!r}")
    return value


def _check_shape(shape):
    if isinstance(shape, numbers.Integral) and not isinstance(shape, (bool, np.bool_)):
        shape = (shape,)
    try:
        dims = tuple(shape)
    except TypeError:
        raise ValueError(f"shape must be a tuple of non-negative ints; got {shape!r}") from None
    if not all(
        isinstance(d, numbers.Integral) and not isinstance(d, (bool, np.bool_)) and d >= 0
        for d in dims
    ):
        raise ValueError(f"shape must be a tuple of non-negative ints; got {shape!r}")
    return tuple(int(d) for d in dims)


def _check_band(band, dt):
    nyquist = math.pi / dt
    if band is None:
        return (DEFAULT_OMEGA_B, nyquist)
    try:
        omega_b, omega_h = (float(v) for v in band)
    except (TypeError, ValueError):
        raise ValueError(f"band must be a pair (omega_b, omega_h) in rad/s; got {band!r}") from None
    if not (0.0 < omega_b < omega_h <= nyquist):
        raise ValueError(
            f"band must satisfy 0 < omega_b < omega_h <= pi/dt = {nyquist:.6g} rad/s "
            f"(Nyquist rate); got {band!r}"
        )
    return (omega_b, omega_h)


def _check_options(memory, options, dt):
    allowed = _MODE_OPTIONS[memory]
    for name in options:
        if name not in allowed:
            known = sorted({o for opts in _MODE_OPTIONS.values() for o in opts})
            where = "" if name not in known else f" with memory={memory!r}"
            raise TypeError(
                f"FractionalOperator got an unexpected option {name!r}{where}; "
                f"options for memory={memory!r}: {list(allowed)}"
            )
    if memory == "window":
        return {"window": _check_int("window", options.get("window", DEFAULT_WINDOW), 1)}
    if memory == "oustaloup":
        return {
            "band": _check_band(options.get("band"), dt),
            "n": _check_int("n", options.get("n", DEFAULT_OUSTALOUP_N), 1),
        }
    return {}
