"""The paper's guarantees computed from a run: Theorems 2 and 3, their bounds, and finite time.

The paper proves (its §III, eqs. (27)–(32) and (41)–(47)) that the Lyapunov functions

    L1 = ½ SᵀS + ½ Ṽᵀ ξ1⁻¹ Ṽ + ½ W̃ᵀ ξ2⁻¹ W̃                (27)  attitude/altitude, [z, φ, θ, ψ]
    L3 = ½ ρᵀρ + ½ SᵀS + ½ W̃*ᵀ ξ3⁻¹ W̃*                    (41)  position, [x, y]

obey L̇ ≤ −a L + b and are therefore ultimately bounded. This module computes, from a run's
gains and logged signals, every quantity in those statements, in the form the paper prints and
in the form that follows from its own steps (``docs/theory.md`` has the derivation):

- the constants a1, a2 (:func:`theorem2_constants`, :func:`theorem3_constants`): printed
  a1 = min{2η_min − 1, μξ1,min, μξ2,min}; the two Young inequalities of (30) give 2η_min − 2.
  a2 = min{2c_min, 2K_min − 1, μξ3,min} follows as printed (one Young inequality);
- b1(t) = μ‖V‖²/2 + μ‖W‖²/2 + ‖ε_F‖²/2 + ‖ε_g u‖²/2 and b2(t) = μ‖W*‖²/2 + ‖ε_D‖²/2 (the
  printed b2 drops the μ that (46) carries); the paper's constants b are their suprema;
- the ideal weights V, W, W* as the least-squares fit of the logged truth on the RBF layer of
  the controller (:func:`fit_ideal_weights`), ε_F, ε_g, ε_D the residuals of that fit;
- the bounds (:func:`ultimate_bound`): the printed (31) ``L ≤ (L(0) − b/a) e^{−at} + b/a ≤
  L(0) − b/a`` — the right-hand inequality does not follow, at t = 0 the middle term is L(0) —
  and the corrected ``L ≤ max(L(0), b/a)``, ``L → b/a``; and the comparison-lemma envelope
  with the time-varying b(t) (:func:`comparison_envelope`), the sharpest bound the proof gives;
- the Lyapunov functions along the trajectory (:func:`theorem2_run`, :func:`theorem3_run`),
  with the estimated weights V̂, Ŵ, Ŵ* rebuilt from the logged S, e, ė, u by the controller's
  own update law (:meth:`quadsmc.controllers.RBFNetwork.adapt`; checked against the logged F̂,
  ĝ, D̂), and the derivative identities (29) and (45) checked against the finite difference;
- finite time, measured (:func:`decay_fit`): the decay rate of |S(t)| and |ρ(t)| on a log
  scale, the time to 10⁻³ of the initial value, against what an exponential and a finite-time
  law would give, and a verdict by a stated rule (:func:`finite_time_verdict`).

Everything here works on plain arrays, a leading batch axis ``B`` and ``N`` control steps; the
truth signals are those of SPEC §14.3 (``truth.F``, ``truth.g`` (B, N, 4) and ``truth.D``
(B, N, 2)). :func:`analyse_result` takes them from a :class:`~quadsmc.SimResult`.

Examples
--------
>>> c = theorem2_constants(eta=20.0, xi1=1.5e-3, xi2=2e-3, mu=1e-3)   # the paper's gains
>>> c.a_printed, c.a_corrected                                         # μ ξ1 bounds both
(1.5e-06, 1.5e-06)
>>> round(1.0 / c.a_corrected / 86400.0, 2)                            # time constant, days
7.72
>>> bound = ultimate_bound(L0=1.0, a=2.0, b=4.0, t=np.array([0.0, 1e9]))
>>> bound.solution.tolist(), bound.printed, bound.corrected, bound.limit
([1.0, 2.0], -1.0, 2.0, 2.0)
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["Constants", "theorem2_constants", "theorem3_constants", "Bound", "ultimate_bound",
           "comparison_envelope", "IdealFit", "fit_ideal_weights", "weight_history",
           "LyapunovRun", "theorem2_run", "theorem3_run", "DecayFit", "decay_fit",
           "finite_time_verdict", "FINITE_TIME_RULE", "analyse_result", "TruthMissing",
           "RunTheory"]

#: The rule of the "finite-time convergence" claim (see :func:`finite_time_verdict`).
FINITE_TIME_RULE = ("holds when |y| reaches 10⁻³ of its initial value and its log-decay "
                    "steepens: the mean decay rate over the last decade before the band is at "
                    "least {ratio:g} times that over the first decade (an exponential law gives "
                    "1, a finite-time law |y|^α, α < 1, gives 10^(2(1−α)) over those decades)")


# --- constants ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Constants:
    """The rate constant a of a theorem, as printed and as it follows from the proof.

    Attributes
    ----------
    theorem : str
        ``"2"`` (NN-FISMC, a1) or ``"3"`` (NN-BFTSMC, a2).
    a_printed, a_corrected : float
        The minimum over the printed and the corrected candidates, 1/s.
    printed, corrected : dict
        Each candidate of the minimum by name, 1/s.
    """

    theorem: str
    a_printed: float
    a_corrected: float
    printed: dict
    corrected: dict

    @property
    def time_constant(self) -> float:
        """1/a of the corrected constant, s (inf when a ≤ 0: no bound)."""
        return 1.0 / self.a_corrected if self.a_corrected > 0 else math.inf

    @property
    def binding(self) -> str:
        """Name of the candidate that sets the corrected a."""
        return min(self.corrected, key=self.corrected.get)


def _min(v) -> float:
    return float(np.min(np.asarray(v, dtype=float)))


def theorem2_constants(eta, xi1, xi2, mu) -> Constants:
    """a1 of Theorem 2, eq. (30): printed ``min{2η_min − 1, μξ1,min, μξ2,min}``, corrected 2η_min − 2.

    From (29), L̇1 = −SᵀηS + μṼᵀV̂ + μW̃ᵀŴ + Sᵀε_F + Sᵀε_g u. The two Young inequalities
    Sᵀε_F ≤ ‖S‖²/2 + ‖ε_F‖²/2 and Sᵀε_g u ≤ ‖S‖²/2 + ‖ε_g u‖²/2 take ‖S‖² twice, leaving
    −(η_min − 1)‖S‖² = −(2η_min − 2)·½‖S‖²; μṼᵀV̂ ≤ μ‖V‖²/2 − μ‖Ṽ‖²/2 ≤ μ‖V‖²/2 −
    μξ1,min·½Ṽᵀξ1⁻¹Ṽ, likewise for W̃. Hence L̇1 ≤ −a1 L1 + b1 with the corrected a1.

    Parameters
    ----------
    eta, xi1, xi2, mu : float or array_like
        The NN-FISMC gains η, ξ1, ξ2, μ (SPEC §7), one number or one per channel. μ enters as
        min over channels of μ_i ξ_i.

    Returns
    -------
    Constants

    Examples
    --------
    >>> theorem2_constants(20.0, 1.5e-3, 2e-3, 1e-3).corrected["2 eta_min - 2"]
    38.0
    """
    eta, xi1, xi2, mu = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (eta, xi1, xi2, mu))
    mx1, mx2 = _min(mu * xi1), _min(mu * xi2)
    printed = {"2 eta_min - 1": 2 * _min(eta) - 1, "mu xi1_min": mx1, "mu xi2_min": mx2}
    corrected = {"2 eta_min - 2": 2 * _min(eta) - 2, "mu xi1_min": mx1, "mu xi2_min": mx2}
    return Constants("2", min(printed.values()), min(corrected.values()), printed, corrected)


def theorem3_constants(c, K, xi3, mu) -> Constants:
    """a2 of Theorem 3, eq. (46): ``min{2c_min, 2K_min − 1, μξ3,min}`` (printed and corrected agree).

    From (45) with the −ρ term of the law (SPEC §8), L̇3 = −ρᵀcρ − hρᵀΦ(ρ) − SᵀKS + Sᵀε_D +
    μW̃*ᵀŴ*; ρΦ(ρ) ≥ 0, one Young inequality on Sᵀε_D leaves −(2K_min − 1)·½‖S‖². The paper
    writes 2λ2,min for the ρ term; λ2 is the surface gain c of (35).

    Examples
    --------
    >>> c = theorem3_constants(20.0, 24.0, 0.15, 1e-3)
    >>> round(c.a_corrected, 6), c.binding
    (0.00015, 'mu xi3_min')
    """
    c, K, xi3, mu = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (c, K, xi3, mu))
    cand = {"2 c_min": 2 * _min(c), "2 K_min - 1": 2 * _min(K) - 1, "mu xi3_min": _min(mu * xi3)}
    return Constants("3", min(cand.values()), min(cand.values()), dict(cand), dict(cand))


def _without_weights(c: Constants) -> Constants:
    """The constants when the estimates are not the networks': no weight-error terms in L."""
    keep = lambda d: {k: v for k, v in d.items() if not k.startswith("mu xi")}  # noqa: E731
    p, q = keep(c.printed), keep(c.corrected)
    return Constants(c.theorem, min(p.values()), min(q.values()), p, q)


# --- bounds -------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Bound:
    """The bounds that L̇ ≤ −aL + b (a > 0, constant b ≥ 0) gives, printed and corrected.

    Attributes
    ----------
    solution : ndarray
        ``(L(0) − b/a) e^{−at} + b/a``, the solution of the comparison equation: the middle
        term of (31), a valid bound at every t.
    printed : float or ndarray
        ``L(0) − b/a``, the right-hand side of (31) and the bound of (32)/(47) squared/2.
        It is below L(0) whenever b > 0, so it fails at t = 0.
    corrected : float or ndarray
        ``max(L(0), b/a)``: the uniform bound that follows from (30).
    limit : float or ndarray
        ``b/a``, the ultimate bound (lim sup of L).
    """

    solution: np.ndarray
    printed: float
    corrected: float
    limit: float


def ultimate_bound(L0, a, b, t) -> Bound:
    """The bounds of eq. (31)/(47) from L(0), a and a constant b, printed and corrected.

    Parameters
    ----------
    L0 : float or ndarray, shape (B,)
        L at t = 0.
    a : float
        Rate constant, 1/s; a ≤ 0 gives no bound (every value inf).
    b : float or ndarray, shape (B,)
        Constant (supremum) b ≥ 0.
    t : ndarray, shape (N,)
        Times since the start, s.

    Returns
    -------
    Bound
        ``solution`` of shape ``(B, N)`` (or ``(N,)`` for scalar inputs).

    Examples
    --------
    >>> b = ultimate_bound(L0=5.0, a=1.0, b=1.0, t=np.array([0.0, 1.0]))
    >>> [round(float(v), 4) for v in b.solution], b.printed, b.corrected
    ([5.0, 2.4715], 4.0, 5.0)
    """
    L0 = np.asarray(L0, dtype=float)
    b = np.asarray(b, dtype=float)
    t = np.asarray(t, dtype=float)
    if not a > 0:
        inf = np.full(np.broadcast(L0, b).shape, np.inf)
        return Bound(np.full(inf.shape + t.shape, np.inf), inf, inf, inf)
    lim = b / a
    sol = (L0 - lim)[..., None] * np.exp(-a * t) + lim[..., None]
    plain = (lambda v: float(v)) if lim.ndim == 0 else (lambda v: v)  # noqa: E731
    return Bound(sol, plain(L0 - lim), plain(np.maximum(L0, lim)), plain(lim))


def comparison_envelope(t, L0, a, b) -> np.ndarray:
    """The comparison-lemma bound of L̇ ≤ −aL + b(t): ``L(t) ≤ e^{−at}L(0) + ∫₀ᵗ e^{−a(t−s)} b(s) ds``.

    ``b`` is held constant over each step (as the logged signals are), so the recursion
    ``y_{k+1} = e^{−a dt} y_k + b_k (1 − e^{−a dt})/a`` is exact for that b.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times, s.
    L0 : float or ndarray, shape (B,)
    a : float
        1/s; any real value (a ≤ 0 gives a growing envelope, a = 0 the integral of b).
    b : ndarray, shape (B, N) or (N,)
        b(t_k), held over [t_k, t_{k+1}).

    Returns
    -------
    ndarray, shape of ``b``
        The envelope at each t_k (its first value is L(0)).

    Examples
    --------
    >>> comparison_envelope(np.array([0.0, 1.0, 2.0]), 0.0, 0.0, np.array([1.0, 1.0, 1.0])).tolist()
    [0.0, 1.0, 2.0]
    """
    t = np.asarray(t, dtype=float)
    b = np.asarray(b, dtype=float)
    dt = np.diff(t)
    decay = np.exp(-a * dt)
    gain = dt if a == 0 else -np.expm1(-a * dt) / a
    out = np.empty(b.shape)
    y = np.broadcast_to(np.asarray(L0, dtype=float), b.shape[:-1]).astype(float)
    out[..., 0] = y
    for k in range(1, t.size):
        y = decay[k - 1] * y + gain[k - 1] * b[..., k - 1]
        out[..., k] = y
    return out


# --- ideal weights ----------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class IdealFit:
    """The least-squares ideal weights of one network and what they leave.

    Attributes
    ----------
    weights : ndarray, shape (B, n, m)
        Per member and channel, the minimum-norm least-squares solution of
        ``target ≈ weightsᵀ ζ`` over the run (singular directions below ``rcond`` times the
        largest singular value are not fitted).
    residual : ndarray, shape (B, N, n)
        ε = target − weightsᵀζ, the approximation error of (14)/(23)/(24)/(34).
    r2 : ndarray, shape (B, n)
        Share of the target's variance the fit explains (NaN for a constant target).
    rank : ndarray, shape (B, n)
        Numerical rank of ζ used.
    cond : ndarray, shape (B, n)
        Condition number of ζ (largest over smallest singular value).
    """

    weights: np.ndarray
    residual: np.ndarray
    r2: np.ndarray
    rank: np.ndarray
    cond: np.ndarray


def fit_ideal_weights(zeta, target, rcond: float = 1e-3) -> IdealFit:
    """Ideal weights as the least-squares fit of a logged truth on the RBF layer (SPEC §5, (14)).

    The proofs need one constant weight vector per channel with a bounded residual; any
    constant choice gives a valid instance of the theorems. This one minimises the residual's
    sum of squares over the run (and, among minimisers, the norm, which keeps μ‖V‖²/2 small).

    Parameters
    ----------
    zeta : ndarray, shape (B, N, n, m)
        RBF activations along the run (:meth:`~quadsmc.controllers.RBFNetwork.activations`
        of the controller's own inputs, centres and widths).
    target : ndarray, shape (B, N, n)
        What the network should represent (F, g − ĝ0 or D of SPEC §14.3).
    rcond : float
        Relative cut-off of small singular values (default 10⁻³). The paper's inputs give a
        poorly conditioned ζ (cond. 10³–10⁷: the errors stay near one centre); the directions
        below the cut-off lower the residual by under 1 % on the paper study but multiply
        ‖V‖ by ~100, and with it μ‖V‖²/2 and the ½Ṽᵀξ⁻¹Ṽ term (``docs/theory.md``).

    Returns
    -------
    IdealFit

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> zeta = rng.random((1, 50, 1, 3))
    >>> fit = fit_ideal_weights(zeta, zeta @ np.array([1.0, -2.0, 0.5]))
    >>> np.round(fit.weights[0, 0], 6).tolist(), bool(np.abs(fit.residual).max() < 1e-9)
    ([1.0, -2.0, 0.5], True)
    """
    zeta = np.asarray(zeta, dtype=float)
    target = np.asarray(target, dtype=float)
    if zeta.ndim != 4 or target.shape != zeta.shape[:3]:
        raise ValueError(f"zeta {zeta.shape}, target {target.shape}: expected (B, N, n, m) "
                         "and (B, N, n)")
    B, N, n, m = zeta.shape
    w = np.zeros((B, n, m))
    rank = np.zeros((B, n), dtype=int)
    cond = np.full((B, n), np.nan)
    for b in range(B):
        for i in range(n):
            A, y = zeta[b, :, i], target[b, :, i]
            ok = np.isfinite(y) & np.all(np.isfinite(A), axis=1)
            if not ok.any():
                continue
            sol, _, rk, sv = np.linalg.lstsq(A[ok], y[ok], rcond=rcond)
            w[b, i], rank[b, i] = sol, rk
            cond[b, i] = sv[0] / sv[-1] if sv[-1] > 0 else np.inf
    resid = target - np.einsum("bnim,bim->bni", zeta, w)
    var = np.nanvar(target, axis=1)
    # A (numerically) constant target has no variance to explain: R² is NaN there.
    varies = var > 1e-12 * np.nanmean(target ** 2, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        r2 = np.where(varies, 1.0 - np.nanmean(resid ** 2, axis=1) / var, np.nan)
    return IdealFit(w, resid, r2, rank, cond)


def weight_history(net, X, signal, gain, mu, dt, W0) -> np.ndarray:
    """The estimated weights along a run, rebuilt from logged signals by the controller's law.

    Replays ``dŴ/dt = ξ (s ζ(X) − μ Ŵ)`` (SPEC §5, §7, §8) with
    :meth:`~quadsmc.controllers.RBFNetwork.adapt`, the update the controllers run: the
    weights used at step k are those before step k's update, as in the controllers' kernels.

    Parameters
    ----------
    net : RBFNetwork
        The controller's network (centres and widths).
    X : ndarray, shape (B, N, n, d)
        Network inputs per step (``[e, ė]`` per channel).
    signal : ndarray, shape (B, N, n)
        s of the law: S (V̂ of (26), Ŵ* of (44)) or S·u (Ŵ of (26)).
    gain, mu : float or array_like
        ξ and μ as the controller takes them (number, ``(n,)`` or ``(B, n)``).
    dt : float
        Control step, s.
    W0 : ndarray, shape (B, n, m)
        Initial weights.

    Returns
    -------
    ndarray, shape (B, N, n, m)
        Ŵ_k used at step k.
    """
    X = np.asarray(X, dtype=float)
    B, N, n, _ = X.shape
    W = np.array(W0, dtype=float, copy=True)
    out = np.empty((B, N, n, net.n_nodes))
    sig = np.asarray(signal, dtype=float)
    for k in range(N):
        out[:, k] = W
        zeta = net.activations(np.ascontiguousarray(X[:, k]))
        net.adapt(W, np.ascontiguousarray(sig[:, k]), zeta, gain, mu, dt)
    return out


# --- the Lyapunov functions along a run ------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class LyapunovRun:
    """One theorem evaluated along a run.

    Attributes
    ----------
    theorem : str
        ``"2"`` (L1 of (27)) or ``"3"`` (L3 of (41)).
    t : ndarray, shape (N,)
    L : ndarray, shape (B, N)
        The Lyapunov function along the run.
    parts : dict of str to ndarray (B, N)
        Its terms (``"S"``, ``"rho"``, ``"V"``, ``"W"``).
    b : ndarray, shape (B, N)
        b(t) of (30)/(46) (corrected: with μ in b2).
    b_printed : ndarray, shape (B, N)
        b(t) as printed (equal to ``b`` for Theorem 2; without μ on ‖W*‖² for Theorem 3).
    constants : Constants
    mode : str
        ``"network"`` when the logged estimates are the networks' (the paper's case) or
        ``"given"`` (another estimate, e.g. an oracle: the weight terms are dropped, and with
        them the μξ candidates of a; the Young inequalities act on the whole estimate error).
    fits : dict of str to IdealFit
        The ideal-weight fits (empty in ``"given"`` mode).
    est_mismatch : float
        Largest |logged estimate − rebuilt network output| over the run (the check that the
        rebuilt weights are the controller's).
    rate_fd : ndarray, shape (B, N−1)
        Finite-difference L̇.
    rate_identity : ndarray, shape (B, N−1)
        L̇ from the identity (29) / (45) at each step.
    floor_fraction : ndarray, shape (B,)
        Share of steps where the theory's premise is broken by a safety device (ĝ floored at
        q for Theorem 2, the tilt limit for Theorem 3).
    rate_extra : dict of str to ndarray (B, N−1)
        Terms of ``rate_identity`` that are not in the paper's identity (``"coupling"``).
    broken : ndarray of bool, shape (B, N, n) or (B, N), optional
        The steps (and channels) behind ``floor_fraction``.
    """

    theorem: str
    t: np.ndarray
    L: np.ndarray
    parts: dict
    b: np.ndarray
    b_printed: np.ndarray
    constants: Constants
    mode: str
    fits: dict
    est_mismatch: float
    rate_fd: np.ndarray
    rate_identity: np.ndarray
    floor_fraction: np.ndarray
    rate_extra: dict = dataclasses.field(default_factory=dict)
    broken: np.ndarray | None = None

    @property
    def L0(self) -> np.ndarray:
        return self.L[:, 0]

    @property
    def b_sup(self) -> np.ndarray:
        """The constant b of the paper: sup over the run of b(t), (B,)."""
        return np.nanmax(self.b, axis=1)

    def bound(self) -> Bound:
        """The constant-b bounds of (31)/(47) with the corrected a."""
        return ultimate_bound(self.L0, self.constants.a_corrected, self.b_sup, self.t - self.t[0])

    def printed_bound(self) -> Bound:
        """The same with the printed a and b."""
        return ultimate_bound(self.L0, self.constants.a_printed, np.nanmax(self.b_printed, axis=1),
                              self.t - self.t[0])

    def envelope(self) -> np.ndarray:
        """Comparison-lemma envelope with the corrected a and the time-varying b(t), (B, N)."""
        return comparison_envelope(self.t, self.L0, self.constants.a_corrected, self.b)

    def rate_excess(self) -> np.ndarray:
        """``L̇_fd − (−aL + b)`` per step (B, N−1): positive where L̇ ≤ −aL + b(t) fails."""
        a = self.constants.a_corrected
        return self.rate_fd - (-a * self.L[:, :-1] + self.b[:, :-1])


def _half_sq(v, axis=-1):
    return 0.5 * np.nansum(np.asarray(v) ** 2, axis=axis)


def _weighted(Wt, xi):
    """½ Σ_i W̃_iᵀ W̃_i / ξ_i over channels, (B, N): ``Wt`` (B, N, n, m), ``xi`` (n,) or (B, n)."""
    xi = np.asarray(xi, dtype=float)
    xi = np.broadcast_to(xi if xi.ndim == 2 else xi[None], (Wt.shape[0], Wt.shape[2]))
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(xi > 0, 1.0 / xi, 0.0)
    return 0.5 * np.einsum("bkim,bi->bk", Wt ** 2, inv)


def _per_channel(v, B, n):
    v = np.asarray(v, dtype=float)
    return np.broadcast_to(v if v.ndim == 2 else np.broadcast_to(v, (n,))[None], (B, n))


def _check_same(name, arr, shape):
    if np.shape(arr) != shape:
        raise ValueError(f"{name}: shape {np.shape(arr)}; expected {shape}")


def theorem2_run(t, *, S, e, de, u, F, g, g0, F_hat, g_hat, net, eta, xi1, xi2, mu, dt,
                 V0=0.0, W0=0.0, rcond: float = 1e-3, tol: float = 1e-6) -> LyapunovRun:
    """L1 of (27) along a run of NN-FISMC (SPEC §7), with a1, b1(t) and the identity (29).

    The ideal weights are the least-squares fits of F on ζ(X) (V) and of g − ĝ0 on ζ(X) (W),
    ĝ = ĝ0 + Ŵᵀζ being the controller's estimate (SPEC §7); ε_F, ε_g their residuals. V̂, Ŵ
    are rebuilt by :func:`weight_history`; if the logged F̂, ĝ are not the rebuilt network
    outputs (relative mismatch above ``tol``: an oracle or another estimator), the run is
    analysed in ``"given"`` mode, L1 = ½SᵀS and b1(t) = ‖F − F̂‖²/2 + ‖(g − ĝ)u‖²/2.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Control times of the logged steps, s.
    S, e, de, u, F, g, g0, F_hat, g_hat : ndarray, shape (B, N, 4)
        Logged surface, error, error rate, commanded input per channel ``[z, φ, θ, ψ]``, the
        truth F, g (SPEC §14.3), the nominal input gain ĝ0 (SPEC §3) and the logged estimates.
    net : RBFNetwork
        The controller's network.
    eta, xi1, xi2, mu : float or array_like
        The controller's gains (number, ``(4,)`` or ``(B, 4)``).
    dt : float
        Control step, s.
    V0, W0 : float or array_like
        Initial weights, broadcast to ``(B, 4, m)``.
    rcond : float
        Of :func:`fit_ideal_weights`.
    tol : float
        Relative tolerance of the estimate reconstruction check.

    Returns
    -------
    LyapunovRun
    """
    S = np.asarray(S, dtype=float)
    B, N, n = S.shape
    for name, arr in (("e", e), ("de", de), ("u", u), ("F", F), ("g", g), ("g0", g0),
                      ("F_hat", F_hat), ("g_hat", g_hat)):
        _check_same(name, arr, S.shape)
    u, F, g, g0 = (np.asarray(a, dtype=float) for a in (u, F, g, g0))
    F_hat, g_hat = np.asarray(F_hat, dtype=float), np.asarray(g_hat, dtype=float)
    X = np.stack([np.asarray(e, dtype=float), np.asarray(de, dtype=float)], axis=-1)
    zeta = net.activations(X.reshape(B * N, n, 2)).reshape(B, N, n, net.n_nodes)
    Vh = weight_history(net, X, S, xi1, mu, dt, net.initial_weights(V0, B, n, "V0"))
    Wh = weight_history(net, X, S * u, xi2, mu, dt, net.initial_weights(W0, B, n, "W0"))
    F_net = np.einsum("bkim,bkim->bki", Vh, zeta)
    g_net = g0 + np.einsum("bkim,bkim->bki", Wh, zeta)
    scale = max(np.nanmax(np.abs(F_hat)), np.nanmax(np.abs(g_hat)), 1.0)
    floored = g_hat > g_net * (1 + 1e-12) + 1e-15
    ok = ~floored
    mismatch = float(max(np.nanmax(np.abs(F_hat - F_net)),
                         np.nanmax(np.where(ok, np.abs(g_hat - g_net), 0.0))))
    network = mismatch <= tol * scale
    consts = theorem2_constants(eta, xi1, xi2, mu)
    eta_b = _per_channel(eta, B, n)
    mu_b = _per_channel(mu, B, n)
    parts = {"S": _half_sq(S)}
    rate_S = -np.einsum("bki,bi->bk", S ** 2, eta_b)
    if network:
        fit_V = fit_ideal_weights(zeta, F, rcond)
        fit_W = fit_ideal_weights(zeta, g - g0, rcond)
        Vt = fit_V.weights[:, None] - Vh
        Wt = fit_W.weights[:, None] - Wh
        parts["V"] = _weighted(Vt, xi1)
        parts["W"] = _weighted(Wt, xi2)
        eps_F, eps_gu = fit_V.residual, fit_W.residual * u
        b = (0.5 * np.einsum("bim,bi->b", fit_V.weights ** 2, mu_b)[:, None]
             + 0.5 * np.einsum("bim,bi->b", fit_W.weights ** 2, mu_b)[:, None]
             + _half_sq(eps_F) + _half_sq(eps_gu))
        # (29): L̇1 = −SᵀηS + μṼᵀV̂ + μW̃ᵀŴ + Sᵀε_F + Sᵀε_g u
        rate = (rate_S + np.einsum("bkim,bkim,bi->bk", Vt, Vh, mu_b)
                + np.einsum("bkim,bkim,bi->bk", Wt, Wh, mu_b)
                + np.sum(S * eps_F, axis=-1) + np.sum(S * eps_gu, axis=-1))
        fits = {"V": fit_V, "W": fit_W}
    else:
        consts = _without_weights(consts)
        err_F, err_gu = F - F_hat, (g - g_hat) * u
        b = _half_sq(err_F) + _half_sq(err_gu)
        rate = rate_S + np.sum(S * err_F, axis=-1) + np.sum(S * err_gu, axis=-1)
        fits = {}
    L = sum(parts.values())
    return LyapunovRun("2", np.asarray(t, dtype=float), L, parts, b, b, consts,
                       "network" if network else "given", fits, mismatch,
                       np.diff(L, axis=1) / dt, rate[:, :-1],
                       floored.reshape(B, -1).mean(axis=1), {}, floored)


def theorem3_run(t, *, rho, drho, S, Phi, D, d_hat, net, c, h, K, xi3, mu, dt, W0=0.0,
                 limited=None, coupling=None, rcond: float = 1e-3,
                 tol: float = 1e-6) -> LyapunovRun:
    """L3 of (41) along a run of NN-BFTSMC (SPEC §8), with a2, b2(t) and the identity (45).

    The ideal weights W* are the least-squares fit of the truth D (SPEC §14.3) on β(X),
    X = [ρ, ρ̇]; ε_D the residual. Ŵ* is rebuilt by :func:`weight_history`; a logged D̂ that
    is not the rebuilt network output puts the run in ``"given"`` mode (L3 = ½ρᵀρ + ½SᵀS,
    b2(t) = ‖D − D̂‖²/2).

    Parameters
    ----------
    t : ndarray, shape (N,)
    rho, drho, S, Phi, D, d_hat : ndarray, shape (B, N, 2)
        Logged ρ, ρ̇, S, Φ(ρ), the truth D and the estimate D̂ per channel ``[x, y]``.
    net : RBFNetwork
    c, h, K, xi3, mu : float or array_like
        The controller's gains (number, ``(2,)`` or ``(B, 2)``).
    dt : float
    W0 : float or array_like
        Initial weights.
    limited : ndarray of bool, shape (B, N), optional
        Steps where the tilt limit changed the command (the law (43) was not applied).
    coupling : ndarray, shape (B, N, 2), optional
        The acceleration the law did not command and D does not contain, (u1/m0) u_xy(x)
        − (u1,div/m0) u_xy,cmd: the attitude loop's lag behind the commanded tilt and the u1
        floor (SPEC §4). Theorem 3 treats the position subsystem alone, so this term is not
        in (45); when given, ``rate_identity`` includes Sᵀ·coupling and ``parts_rate``
        records it, so the identity can be checked step by step.
    rcond, tol : float
        As in :func:`theorem2_run`.

    Returns
    -------
    LyapunovRun
        ``b_printed`` is b2 as printed, ``‖W*‖²/2 + ‖ε_D‖²/2``.
    """
    S = np.asarray(S, dtype=float)
    B, N, n = S.shape
    for name, arr in (("rho", rho), ("drho", drho), ("Phi", Phi), ("D", D), ("d_hat", d_hat)):
        _check_same(name, arr, S.shape)
    rho, drho, Phi, D, d_hat = (np.asarray(a, dtype=float) for a in (rho, drho, Phi, D, d_hat))
    X = np.stack([rho, drho], axis=-1)
    zeta = net.activations(X.reshape(B * N, n, 2)).reshape(B, N, n, net.n_nodes)
    Wh = weight_history(net, X, S, xi3, mu, dt, net.initial_weights(W0, B, n, "W0"))
    d_net = np.einsum("bkim,bkim->bki", Wh, zeta)
    mismatch = float(np.nanmax(np.abs(d_hat - d_net)))
    network = mismatch <= tol * max(np.nanmax(np.abs(d_hat)), 1.0)
    consts = theorem3_constants(c, K, xi3, mu)
    c_b, h_b, K_b, mu_b = (_per_channel(v, B, n) for v in (c, h, K, mu))
    parts = {"rho": _half_sq(rho), "S": _half_sq(S)}
    # (45) with the −ρ term of the law: L̇3 = −ρᵀcρ − hρᵀΦ − SᵀKS + Sᵀε_D + μW̃*ᵀŴ*
    rate = (-np.einsum("bki,bi->bk", rho ** 2, c_b) - np.einsum("bki,bi->bk", rho * Phi, h_b)
            - np.einsum("bki,bi->bk", S ** 2, K_b))
    if network:
        fit = fit_ideal_weights(zeta, D, rcond)
        Wt = fit.weights[:, None] - Wh
        parts["W"] = _weighted(Wt, xi3)
        eps = fit.residual
        w2 = 0.5 * np.einsum("bim,bi->b", fit.weights ** 2, mu_b)[:, None]
        b = w2 + _half_sq(eps)
        b_printed = 0.5 * np.sum(fit.weights ** 2, axis=(1, 2))[:, None] + _half_sq(eps)
        rate = rate + np.sum(S * eps, axis=-1) + np.einsum("bkim,bkim,bi->bk", Wt, Wh, mu_b)
        fits = {"W*": fit}
    else:
        consts = _without_weights(consts)
        err = D - d_hat
        b = b_printed = _half_sq(err)
        rate = rate + np.sum(S * err, axis=-1)
        fits = {}
    extra = {}
    if coupling is not None:
        _check_same("coupling", coupling, S.shape)
        extra["coupling"] = np.sum(S * np.asarray(coupling, dtype=float), axis=-1)
        rate = rate + extra["coupling"]
    L = sum(parts.values())
    broken = np.zeros((B, N), bool) if limited is None else np.asarray(limited, dtype=bool)
    lim = broken.reshape(B, -1).mean(axis=1)
    return LyapunovRun("3", np.asarray(t, dtype=float), L, parts, b, b_printed, consts,
                       "network" if network else "given", fits, mismatch,
                       np.diff(L, axis=1) / dt, rate[:, :-1], lim,
                       {k: v[:, :-1] for k, v in extra.items()}, broken)


# --- finite time ------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class DecayFit:
    """How a signal decays: measured against exponential and finite-time laws.

    Attributes
    ----------
    y0 : float
        |y| at the start of the fit, in the signal's unit.
    rate : float
        Decay rate λ of the straight-line fit of log|y| (its envelope) from the start to the
        band, or, if the band is never reached, to twice the level |y| keeps over the last
        10 % of the run (the resolved part of the decay; NaN if that is under 3 samples), 1/s.
    t_band : float
        Time (from the start) after which |y| stays below ``band``·|y0|, s (inf: never).
    t_band_exponential : float
        ln(1/band)/λ, what an exponential law with the fitted rate takes, s.
    t_band_finite : float
        What the finite-time law ẏ = −λ|y0|^(1−α) sig(y)^α (same initial rate, exponent α)
        takes to the band, s.
    t_zero_finite : float
        When that law reaches zero exactly, 1/(λ(1−α)), s (an exponential law never does).
    rate_ratio : float
        Mean decay rate over the last decade before the band over that of the first decade.
    floor : float
        min |y| / |y0| reached over the run.
    residual : float
        max |y| / |y0| over the last 10 % of the run: the level the signal is ultimately
        bounded by (the measured counterpart of an ultimate bound).
    alpha : float
        The finite-time exponent compared with.
    band : float
    """

    y0: float
    rate: float
    t_band: float
    t_band_exponential: float
    t_band_finite: float
    t_zero_finite: float
    rate_ratio: float
    floor: float
    residual: float
    alpha: float
    band: float


def decay_fit(t, y, *, band: float = 1e-3, alpha: float = 0.6, t_start: float | None = None
              ) -> DecayFit:
    """Fit the decay of |y(t)| on a log scale (finite time, measured).

    The fit uses the smallest non-increasing envelope of |y| (its running maximum from the
    end), so that zero crossings of an oscillating signal do not count as convergence: the
    time to a level is the time after which |y| stays below it.

    Parameters
    ----------
    t : ndarray, shape (N,)
    y : ndarray, shape (N,)
        A scalar signal, e.g. one channel of S or ρ.
    band : float
        The band as a fraction of |y0| (default 10⁻³).
    alpha : float
        Exponent 0 < α < 1 of the finite-time law compared with (default 0.6 = p/q of SPEC §8).
    t_start : float, optional
        Start of the fit (default the first sample); y0 = |y(t_start)|.

    Returns
    -------
    DecayFit

    Examples
    --------
    >>> t = np.linspace(0.0, 1.0, 1001)
    >>> f = decay_fit(t, 2.0 * np.exp(-20.0 * t))
    >>> round(f.rate, 6), round(f.t_band, 3), round(f.rate_ratio, 1)
    (20.0, 0.346, 1.0)
    """
    if not 0 < band < 1:
        raise ValueError(f"band = {band!r}: expected a fraction in (0, 1)")
    if not 0 < alpha < 1:
        raise ValueError(f"alpha = {alpha!r}: expected an exponent in (0, 1)")
    t = np.asarray(t, dtype=float)
    y = np.abs(np.asarray(y, dtype=float))
    k0 = 0 if t_start is None else int(np.searchsorted(t, t_start))
    t, y = t[k0:] - t[k0], y[k0:]
    y0 = float(y[0]) if y.size else math.nan
    nan = math.nan
    if not (y0 > 0 and np.isfinite(y0)) or not np.all(np.isfinite(y)):
        return DecayFit(y0, nan, nan, nan, nan, nan, nan, nan, nan, alpha, band)
    env = np.maximum.accumulate(y[::-1])[::-1]
    a = np.log10(np.maximum(env, np.finfo(float).tiny) / y0)

    def stays_below(level):
        """First time after which log10(|y|/y0) ≤ level for good (inf: never)."""
        above = np.flatnonzero(a > level)
        if above.size == 0:
            return 0.0
        return math.inf if above[-1] == a.size - 1 else float(t[above[-1] + 1])

    lb = math.log10(band)
    t_band = stays_below(lb)
    residual = float(a[int(0.9 * a.size):].max())
    # Without the band, the resolved decay ends where |y| stays within twice its final level.
    t_end = t_band if np.isfinite(t_band) else stays_below(min(residual + math.log10(2), 0.0))
    end = int(np.searchsorted(t, t_end, side="right"))
    rate = (-float(np.polyfit(t[:end], a[:end] * math.log(10), 1)[0]) if end >= 3
            and a[end - 1] < a[0] else nan)
    span_first = stays_below(-1.0)
    span_last = t_band - stays_below(lb + 1.0)
    ratio = span_first / span_last if span_last > 0 and np.isfinite(t_band) else nan
    if rate > 0 and np.isfinite(rate):
        t_exp = math.log(1.0 / band) / rate
        t_zero = 1.0 / (rate * (1.0 - alpha))
        t_fin = (1.0 - band ** (1.0 - alpha)) * t_zero
    else:
        t_exp = t_zero = t_fin = math.inf if np.isfinite(rate) else nan
    return DecayFit(y0, rate, t_band, t_exp, t_fin, t_zero, float(ratio),
                    float(np.min(y) / y0), float(10.0 ** residual), alpha, band)


def finite_time_verdict(fit: DecayFit, ratio: float = 2.0) -> tuple[str, str]:
    """Verdict on "finite-time convergence" of one decay by :data:`FINITE_TIME_RULE`.

    Returns ``(verdict, reason)``, the verdict one of ``"holds"``, ``"does not hold"``,
    ``"not decidable"`` (as in :mod:`quadsmc.report.claims`).

    Examples
    --------
    >>> t = np.linspace(0.0, 1.0, 2001)
    >>> finite_time_verdict(decay_fit(t, np.exp(-20 * t)))[0]
    'does not hold'
    >>> ft = np.clip(1.0 - 5.0 * t, 0.0, None) ** 2          # ẏ = −10 √y: reaches 0 at 0.2 s
    >>> finite_time_verdict(decay_fit(t, ft))[0]
    'holds'
    """
    if not np.isfinite(fit.y0) or fit.y0 <= 0:
        return "not decidable", "no initial value to decay from"
    if math.isinf(fit.t_band):
        return ("does not hold", f"|y| never stays below {fit.band:g}·|y0| (it keeps "
                f"{fit.residual:.2g}·|y0| over the last 10 % of the run)")
    if not np.isfinite(fit.rate_ratio):
        return "not decidable", "the first or last decade is not resolved by the samples"
    if fit.rate_ratio >= ratio:
        return "holds", f"log-decay steepens {fit.rate_ratio:.3g}× (≥ {ratio:g})"
    return ("does not hold", f"the log-decay does not steepen (rate ratio {fit.rate_ratio:.3g} "
            f"< {ratio:g}; fitted rate {fit.rate:.3g}/s, band at {fit.t_band:.3g} s)")


# --- from a SimResult -------------------------------------------------------------------


class TruthMissing(ValueError):
    """A run has no logged truth (SPEC §14.3), so the ideal weights cannot be fitted."""


@dataclasses.dataclass(frozen=True)
class RunTheory:
    """Theorems 2 and 3 along one run (either may be ``None`` if its controller is not the paper's)."""

    theorem2: LyapunovRun | None
    theorem3: LyapunovRun | None
    notes: tuple


def _truncate(result, k: int):
    """The first ``k`` control steps of a result (arrays sliced, nothing copied)."""
    return dataclasses.replace(
        result, t=result.t[:k + 1], x=result.x[:, :k + 1], u=result.u[:, :k],
        u_cmd=result.u_cmd[:, :k], signals={n: v[:, :k] for n, v in result.signals.items()},
        infeasible=result.infeasible[:, :k], saturated=result.saturated[:, :k])


def analyse_result(result) -> RunTheory:
    """Theorems 2 and 3 along the run of a :class:`~quadsmc.SimResult` of ``nn-bftsmc+nn-fismc``.

    Reads the controller's gains and network from ``result.meta["controller"]``, the nominal
    parameters from ``result.meta["nominal_params"]``, and the signals ``att.S, att.e, att.de,
    att.F_hat, att.g_hat, pos.e, pos.de, pos.S, pos.Phi, pos.d_hat, tilt_limited`` and the
    truth ``truth.F, truth.g, truth.D`` (SPEC §14.3).

    Raises
    ------
    TruthMissing
        If the truth signals are not in the result.
    ValueError
        If the controller is not a cascade, or a needed signal is missing.
    """
    from quadsmc.controllers.rbf import RBFNetwork
    from quadsmc.model.plant import quad_rhs, subsystem_terms
    from quadsmc.model.vehicles import QuadParams

    notes = []
    dt = float(result.t[1] - result.t[0])
    if np.any(result.diverged):
        # A diverged member is frozen and its signals stop meaning anything: the whole batch
        # is analysed up to the first divergence.
        k = int(np.floor(np.nanmin(result.diverged_at) / dt))
        if k < 2:
            raise ValueError(f"run of {result.controller!r}: diverged at "
                             f"t = {np.nanmin(result.diverged_at):.3g} s; nothing to analyse")
        notes.append(f"analysed up to the first divergence, t = {k * dt:.3g} s")
        result = _truncate(result, k)
    sig = result.signals
    cfg = result.meta.get("controller", {})
    if cfg.get("kind") != "vehicle" or "attitude" not in cfg:
        raise ValueError(f"controller {result.controller!r}: expected a position+attitude cascade")
    t = result.t[:-1]
    att, pos = cfg["attitude"], cfg["position"]
    nominal = QuadParams(**result.meta["nominal_params"])
    th2 = th3 = None

    def need(*names):
        missing = [n for n in names if n not in sig]
        if any(n.startswith("truth.") for n in missing):
            raise TruthMissing(f"run of {result.controller!r}: no logged truth "
                               f"({', '.join(missing)}); the truth of SPEC §14.3 is needed "
                               "for the ideal weights")
        if missing:
            raise ValueError(f"run of {result.controller!r}: signals {', '.join(missing)} missing; "
                             "expected a run that logged them (simulate(..., log_signals=True), "
                             "quadsmc simulate --all-signals)")

    if att.get("name") == "nn-fismc":
        need("att.S", "att.e", "att.de", "att.F_hat", "att.g_hat", "truth.F", "truth.g")
        gn = att["gains"]
        if gn.get("feedforward", "none") != "none":
            notes.append("NN-FISMC with feedforward: the network is not the whole F̂; "
                         "Theorem 2 analysed on the logged estimates")
        net = RBFNetwork(att["network"]["centers"], att["network"]["widths"])
        x = result.x[:, :-1]
        B, N = x.shape[:2]
        _, g0, _ = subsystem_terms(np.ascontiguousarray(x.reshape(B * N, 12)), nominal)
        th2 = theorem2_run(t, S=sig["att.S"], e=sig["att.e"], de=sig["att.de"],
                           u=result.u_cmd, F=sig["truth.F"], g=sig["truth.g"],
                           g0=g0.reshape(B, N, 4), F_hat=sig["att.F_hat"], g_hat=sig["att.g_hat"],
                           net=net, eta=gn["eta"], xi1=gn["xi1"], xi2=gn["xi2"], mu=gn["mu"],
                           dt=dt, V0=gn.get("V0", 0.0), W0=gn.get("W0", 0.0))
    else:
        notes.append(f"attitude law {att.get('name')!r}: Theorem 2 is about NN-FISMC only")
    if pos.get("name") == "nn-bftsmc":
        need("pos.e", "pos.de", "pos.S", "pos.Phi", "pos.d_hat", "truth.D")
        gn = pos["gains"]
        net = RBFNetwork(pos["network"]["centers"], pos["network"]["widths"])
        coupling = None
        if "u_xy" in sig and "u1_div" in sig:
            # (u1/m0) u_xy(x) from the nominal model with the applied input, minus f2,0.
            x = np.ascontiguousarray(result.x[:, :-1].reshape(-1, 12))
            B, N = result.x.shape[0], result.t.size - 1
            u_app = np.ascontiguousarray(np.nan_to_num(result.u).reshape(-1, 4))
            acc = quad_rhs(0.0, x, u_app, np.zeros(len(x)), np.zeros((1, 6)), nominal)[:, 6:8]
            acc = (acc - subsystem_terms(x, nominal)[2]).reshape(B, N, 2)
            coupling = acc - sig["u1_div"][..., None] / nominal.m * sig["u_xy"]
        th3 = theorem3_run(t, rho=sig["pos.e"], drho=sig["pos.de"], S=sig["pos.S"],
                           Phi=sig["pos.Phi"], D=sig["truth.D"], d_hat=sig["pos.d_hat"], net=net,
                           c=gn["c"], h=gn["h"], K=gn["K"], xi3=gn["xi3"], mu=gn["mu"], dt=dt,
                           W0=gn.get("W0", 0.0), limited=sig.get("tilt_limited"),
                           coupling=coupling)
    else:
        notes.append(f"position law {pos.get('name')!r}: Theorem 3 is about NN-BFTSMC only")
    return RunTheory(th2, th3, tuple(notes))
