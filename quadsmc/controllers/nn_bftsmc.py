"""NN-BFTSMC: the paper's horizontal position controller, SPEC §8, eq. (33)–(45).

Channels ``[x, y]`` of the under-actuated subsystem (SPEC §3, (8)), ρ = M − M_d::

    S     = ρ̇ + c ρ + h Φ(ρ)                                    (35) with Remark 2, C¹ form
    u_xy  = (m0/u1) [ −f2,0 − Ŵᵀβ(X) + M̈_d − c ρ̇ − h Φ'(ρ) ρ̇ − ρ − K S ]      (43) restored
    dŴ/dt = ξ3 (β(X) S − μ Ŵ)                                                 (44)

with X_i = [ρ_i, ρ̇_i] and β the RBF layer of SPEC §5. With an exact disturbance estimate the
closed loop is ρ̇ = S − cρ − hΦ(ρ), Ṡ = −ρ − KS, so L3 = ½ρᵀρ + ½SᵀS has
L̇3 = −cρᵀρ − hρᵀΦ(ρ) − KSᵀS ≤ 0 (ρΦ(ρ) ≥ 0).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..plant import subsystem_terms
from .base import ControllerState, Gains, PositionController, Track, channel_gain
from .rbf import PAPER_CENTERS, PAPER_WIDTH, RBFNetwork

__all__ = ["NNBFTSMC", "NNBFTSMCGains", "fast_terminal_phi"]


def fast_terminal_phi(rho, a, tau):
    """Nonsingular fast-terminal function Φ(ρ) and its slope Φ'(ρ), SPEC §8 (C¹ Remark 2).

    ``Φ = sig(ρ)^a`` for |ρ| > τ, ``r1 ρ + r2 sig(ρ)²`` otherwise, with
    ``r1 = (2 − a) τ^(a−1)``, ``r2 = (a − 1) τ^(a−2)`` and ``sig(ρ)^a = |ρ|^a sign(ρ)``, so
    that Φ and Φ' are continuous at |ρ| = τ and Φ' stays finite at ρ = 0.

    Parameters
    ----------
    rho : array_like
        Tracking error ρ, m.
    a : float
        Exponent p/q, 0 < a < 1.
    tau : float
        Switching threshold τ > 0, m.

    Returns
    -------
    phi, dphi : ndarray
        Φ(ρ) and dΦ/dρ, same shape as ``rho``.

    Examples
    --------
    >>> phi, dphi = fast_terminal_phi([0.0, 0.01, 1.0, -1.0], 0.6, 0.01)
    >>> [round(float(v), 6) for v in phi]
    [0.0, 0.063096, 1.0, -1.0]
    >>> [round(float(v), 4) for v in dphi]
    [8.8334, 3.7857, 0.6, 0.6]
    """
    rho = np.asarray(rho, dtype=float)
    if not 0.0 < a < 1.0:
        raise ValueError(f"a = {a!r}: expected p/q in (0, 1)")
    if not tau > 0.0:
        raise ValueError(f"tau = {tau!r}: expected a threshold > 0")
    mag = np.abs(rho)
    r1 = (2.0 - a) * tau ** (a - 1.0)
    r2 = (a - 1.0) * tau ** (a - 2.0)
    big = mag > tau
    m_big = np.maximum(mag, tau)          # keeps the unused branch finite (no 0**negative)
    pow_a1 = m_big ** (a - 1.0)
    phi = np.where(big, np.sign(rho) * m_big * pow_a1, r1 * rho + r2 * rho * mag)
    dphi = np.where(big, a * pow_a1, r1 + 2.0 * r2 * mag)
    return phi, dphi


@dataclasses.dataclass(frozen=True)
class NNBFTSMCGains(Gains):
    """Gains of :class:`NNBFTSMC` (SPEC §8); defaults are the paper's (§IV) and SPEC's p, q, τ.

    Parameters
    ----------
    c : float or [c_x, c_y]
        Linear surface gain, 1/s (paper 20).
    h : float or [h_x, h_y]
        Weight of the fast-terminal term Φ in S (paper 2e-3).
    K : float or [K_x, K_y]
        Reaching gain on S, 1/s (paper 24).
    xi3 : float or [ξ_x, ξ_y]
        Adaptation gain ξ3 ≥ 0 of the disturbance network (paper 0.15).
    mu : float or [μ_x, μ_y]
        σ-modification μ ≥ 0 (paper 0.001).
    p, q : float
        Exponent a = p/q of Φ, 0 < p < q (the paper gives none; default 3/5).
    tau : float
        Switching threshold τ of Remark 2, m (default 0.01).
    centers, widths
        RBF centres and widths (paper defaults).
    W0 : float or array_like
        Initial weights, broadcast to ``(B, 2, m)`` (default 0).
    """

    c: float | tuple = 20.0
    h: float | tuple = 2e-3
    K: float | tuple = 24.0
    xi3: float | tuple = 0.15
    mu: float | tuple = 1e-3
    p: float = 3.0
    q: float = 5.0
    tau: float = 0.01
    centers: tuple = PAPER_CENTERS
    widths: float | tuple = PAPER_WIDTH
    W0: float | tuple = 0.0

    def __post_init__(self):
        self.check_positive("c", "K", "p", "q", "tau")
        self.check_positive("h", "xi3", "mu", strict=False)
        if not self.p < self.q:
            raise ValueError(f"gains p = {self.p!r}, q = {self.q!r}: expected 0 < p < q")


class NNBFTSMC(PositionController):
    """Backstepping fast-terminal SMC with an RBF disturbance estimator, SPEC §8 (paper §III-C).

    Implements SPEC §8: surface (35) in the C¹ form of Remark 2, the backstepping law (43)
    with the −ρ and −KS terms that (45) implies, and the update (44) by forward Euler.

    Parameters
    ----------
    params : QuadParams
        Nominal parameters (m0 and the nominal drag f2,0).
    dt : float
        Control step, s.
    **gains
        Fields of :class:`NNBFTSMCGains`.

    Notes
    -----
    Estimate hook: :meth:`_estimate` returns the disturbance estimate Ŵᵀβ(X), shape (B, 2);
    override it to plug in another (an oracle in the tests).

    Logged signals (each ``(B, 2)`` over ``[x, y]``): ``e`` (ρ), ``de`` (ρ̇), ``S``,
    ``Phi``, ``d_hat`` (Ŵᵀβ, the disturbance estimate, m/s²).

    Examples
    --------
    >>> import numpy as np
    >>> from quadsmc.vehicles import preset
    >>> from quadsmc.controllers import Track
    >>> p = preset("labbadi")
    >>> ctrl = NNBFTSMC(p, 1e-3)
    >>> st = ctrl.init(1)
    >>> ref = Track(np.array([[0.1, 0.0]]), np.zeros((1, 2)), np.zeros((1, 2)))
    >>> u_xy, st = ctrl.step(0.0, np.zeros((1, 12)), ref, np.array([p.m * p.g]), st)
    >>> u_xy.shape, bool(u_xy[0, 0] > 0)
    ((1, 2), True)
    """

    name = "nn-bftsmc"
    summary = "NN-BFTSMC (paper): backstepping fast-terminal SMC, RBF disturbance estimate"
    Gains = NNBFTSMCGains

    def _setup(self):
        gn = self.gains
        self.c = channel_gain(gn.c, 2, "c")
        self.h = channel_gain(gn.h, 2, "h")
        self.K = channel_gain(gn.K, 2, "K")
        self.xi3 = channel_gain(gn.xi3, 2, "xi3")
        self.mu = channel_gain(gn.mu, 2, "mu")
        self.a = float(gn.p) / float(gn.q)
        self.tau = float(gn.tau)
        self.net = RBFNetwork(gn.centers, gn.widths, n_inputs=2)
        self.net.initial_weights(gn.W0, 1, 2, "W0")
        self.m0 = self.params.m

    def init(self, batch: int) -> ControllerState:
        """Zero (or configured) network weights."""
        return ControllerState(W=self.net.initial_weights(self.gains.W0, batch, 2, "W0"))

    def config(self) -> dict:
        out = super().config()
        out["network"] = self.net.config()
        return out

    def _estimate(self, t, x, zeta, state):
        """Disturbance estimate Ŵᵀβ(X), shape ``(B, 2)``, m/s² (eq. (33)). Override for an oracle."""
        return self.net.output(state.W, zeta)

    def step(self, t, x, ref: Track, u1, state: ControllerState):
        """One control step of SPEC §8: ``u_xy`` (B, 2) from the floored thrust ``u1`` (B,)."""
        rho = x[:, 0:2] - ref.r
        drho = x[:, 6:8] - ref.dr
        _, _, f2 = subsystem_terms(x, self.params)
        phi, dphi = fast_terminal_phi(rho, self.a, self.tau)
        c, h = self.c, self.h
        S = drho + c * rho + h * phi
        zeta = self.net.activations(np.stack((rho, drho), axis=-1))
        d_hat = self._estimate(t, x, zeta, state)
        v = ref.ddr - f2 - d_hat - c * drho - h * dphi * drho - rho - self.K * S
        u_xy = (self.m0 / np.asarray(u1))[:, None] * v
        self.net.adapt(state.W, S, zeta, self.xi3, self.mu, self.dt)
        sig = state.signals
        sig["e"], sig["de"], sig["S"], sig["Phi"], sig["d_hat"] = rho, drho, S, phi, d_hat
        return u_xy, state
