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
from typing import NamedTuple

import numpy as np
from numba import njit

from quadsmc.model.plant import _rhs_row
from quadsmc.controllers._member import check_members, member_gain
from quadsmc.controllers.antiwindup import SaturationMemory, check_anti_windup, saturation_rows
from quadsmc.controllers.compiled import CompiledLaw
from quadsmc.controllers.errors import tracking_error_row
from quadsmc.controllers.base import ControllerState, Gains, PositionController, Track
from quadsmc.controllers.rbf import PAPER_CENTERS, PAPER_WIDTH, RBFNetwork, rbf_activations_row, rbf_adapt_row, \
    rbf_output_row
from quadsmc.model.autogains import _backstepping
from quadsmc.controllers.facts import register

__all__ = ["NNBFTSMC", "NNBFTSMCGains", "fast_terminal_phi"]

#: Per-member gains of :class:`NNBFTSMC`, in the row order of its packed gain array.
MEMBER_GAINS = ("c", "h", "K", "xi3", "mu", "tau")
_SIGNALS = ("e", "de", "S", "Phi", "d_hat")


@njit(cache=True, nogil=True)
def _phi(rho, a, tau):
    """Φ(ρ) and Φ'(ρ) of SPEC §8 (C¹ Remark 2) for one number; see :func:`fast_terminal_phi`."""
    mag = abs(rho)
    if mag > tau:
        pow_a1 = mag ** (a - 1.0)
        return np.sign(rho) * mag * pow_a1, a * pow_a1
    r1 = (2.0 - a) * tau ** (a - 1.0)
    r2 = (a - 1.0) * tau ** (a - 2.0)
    return r1 * rho + r2 * rho * mag, r1 + 2.0 * r2 * mag


@njit(cache=True, nogil=True)
def _phi_batch(rho, a, tau, phi, dphi):
    for i in range(rho.shape[0]):
        phi[i], dphi[i] = _phi(rho[i], a, tau)


def fast_terminal_phi(rho, a, tau):
    """Nonsingular fast-terminal function Φ(ρ) and its slope Φ'(ρ), SPEC §8 (C¹ Remark 2).

    ``Φ = sig(ρ)^a`` for |ρ| > τ, ``r1 ρ + r2 sig(ρ)²`` otherwise, with
    ``r1 = (2 − a) τ^(a−1)``, ``r2 = (a − 1) τ^(a−2)`` and ``sig(ρ)^a = |ρ|^a sign(ρ)``, so
    that Φ and Φ' are continuous at |ρ| = τ and Φ' stays finite at ρ = 0. The equations are
    written once, in the compiled scalar kernel the NN-BFTSMC law also uses.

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
    flat = np.ascontiguousarray(rho).reshape(-1)
    phi, dphi = np.empty_like(flat), np.empty_like(flat)
    _phi_batch(flat, float(a), float(tau), phi, dphi)
    return phi.reshape(rho.shape), dphi.reshape(rho.shape)


@njit(cache=True, nogil=True)
def _bftsmc_law(x, r, dr, ddr, u1, G, a, P, W, centers, neg_inv_w, dt, d_ext, use_ext,
                sat_dir, u_xy, sig, fc):
    """The NN-BFTSMC law of SPEC §8 for every member and channel ``[x, y]`` (compiled).

    Per member b and channel i, with ρ = M − M_d, ρ̇ = N − Ṁ_d and X = [ρ, ρ̇]:

    - drift f2,0 of (8) from the nominal plant (:func:`quadsmc.model.plant._rhs_row` with zero input
      and disturbance, as :func:`quadsmc.model.plant.subsystem_terms` does);
    - Φ, Φ' of (35) with Remark 2 (:func:`_phi`), S = ρ̇ + cρ + hΦ(ρ) (35);
    - disturbance estimate Ŵᵀβ(X) (33), or ``d_ext`` when ``use_ext`` (an oracle);
    - u = (m0/u1) [−f2,0 − Ŵᵀβ + M̈_d − cρ̇ − hΦ'(ρ)ρ̇ − ρ − KS], (43) with the terms (45)
      implies;
    - Ŵ ← Ŵ + dt ξ3 (β S − μ Ŵ), (44) by forward Euler, in place; conditional anti-windup
      (SPEC §14.2): the increment moves u along −S, so where ``sat_dir`` (B, 2) has the sign
      of −S the drive S is zeroed (the leakage stays).

    Shapes: ``x`` (B, 12); ``r, dr, ddr`` (B or 1, 2); ``u1`` (B,); ``G`` (B or 1, 6, 2)
    gains in the order :data:`MEMBER_GAINS`; ``P`` (1, 13) packed nominal parameters;
    ``W`` (B, 2, m), updated in place; ``d_ext`` (B, 2); outputs ``u_xy`` (B, 2) and
    the signals in the order of ``_SIGNALS``, two columns each, from column ``fc`` of
    ``sig`` (B, ·).
    """
    B = x.shape[0]
    m = centers.shape[1]
    zeta = np.empty(m)
    X = np.empty(2)
    drift = np.empty(12)
    u0 = np.zeros(4)
    d0 = np.zeros(6)
    m0 = P[0, 0]
    for b in range(B):
        gb = G[b if G.shape[0] > 1 else 0]
        rb = b if r.shape[0] > 1 else 0
        _rhs_row(drift, x[b], u0, 0.0, d0, P[0])
        scale = m0 / u1[b]
        for i in range(2):
            c, h, K, xi3, mu, tau = gb[0, i], gb[1, i], gb[2, i], gb[3, i], gb[4, i], gb[5, i]
            rho, drho = tracking_error_row(x[b], i, r[rb, i], dr[b if dr.shape[0] > 1 else 0, i])
            phi, dphi = _phi(rho, a, tau)
            S = drho + c * rho + h * phi
            X[0] = rho
            X[1] = drho
            rbf_activations_row(X, centers, neg_inv_w, zeta)
            if use_ext:
                d_hat = d_ext[b, i]
            else:
                d_hat = rbf_output_row(W[b, i], zeta)
            v = (ddr[b if ddr.shape[0] > 1 else 0, i] - drift[6 + i] - d_hat - c * drho
                 - h * dphi * drho - rho - K * S)
            u_xy[b, i] = scale * v
            rbf_adapt_row(W[b, i], zeta, 0.0 if sat_dir[b, i] * S < 0.0 else S, xi3, mu, dt)
            sig[b, fc + i] = rho
            sig[b, fc + 2 + i] = drho
            sig[b, fc + 4 + i] = S
            sig[b, fc + 6 + i] = phi
            sig[b, fc + 8 + i] = d_hat


class BFTSMCRecord(NamedTuple):
    """NN-BFTSMC's gains record for the compiled loop (:func:`_bftsmc_law`'s constants)."""

    G: np.ndarray
    a: float
    P: np.ndarray
    centers: np.ndarray
    neg_inv_w: np.ndarray
    dt: float
    anti_windup: bool
    no_ext: np.ndarray
    per_member = ("G",)


class BFTSMCState(NamedTuple):
    """NN-BFTSMC's state record: the weights Ŵ and the saturation memory."""

    W: np.ndarray
    sat_dir: np.ndarray
    excess: np.ndarray


@njit(cache=True, nogil=True)
def _bftsmc_step(t, x, r, dr, ddr, u1, g, s, u_xy, fsig, bsig, fc, bc):
    _bftsmc_law(x, r, dr, ddr, u1, g.G, g.a, g.P, s.W, g.centers, g.neg_inv_w, g.dt,
                g.no_ext, np.bool_(False), s.sat_dir, u_xy, fsig, fc)


@njit(cache=True, nogil=True)
def _bftsmc_applied(g, s, u_cmd, u_applied):
    if g.anti_windup:
        saturation_rows(u_cmd, u_applied, s.sat_dir, s.excess)


@dataclasses.dataclass(frozen=True)
class NNBFTSMCGains(Gains):
    """Gains of :class:`NNBFTSMC` (SPEC §8); defaults are the paper's (§IV) and SPEC's p, q, τ.

    Every numeric gain but p and q is a number, ``[g_x, g_y]``, or one row per batch member,
    shape ``(B, 2)`` or ``(B, 1)`` (see :mod:`quadsmc.controllers._member`): member b then runs
    with row b. p and q (the exponent a = p/q) are shared by all members.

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
    tau : float or [τ_x, τ_y]
        Switching threshold τ > 0 of Remark 2, m (default 0.01).
    centers, widths
        RBF centres and widths (paper defaults).
    W0 : float or array_like
        Initial weights, broadcast to ``(B, 2, m)`` (default 0).
    anti_windup : {"off", "conditional"}
        SPEC §14.2: ``conditional`` stops the weight law's drive S where it would deepen the
        last step's saturation of ``[u_x, u_y]`` (tilt limit, thrust).
    """

    c: float | tuple = 20.0
    h: float | tuple = 2e-3
    K: float | tuple = 24.0
    xi3: float | tuple = 0.15
    mu: float | tuple = 1e-3
    p: float = 3.0
    q: float = 5.0
    tau: float | tuple = 0.01
    centers: tuple = PAPER_CENTERS
    widths: float | tuple = PAPER_WIDTH
    W0: float | tuple = 0.0
    anti_windup: str = "off"

    def __post_init__(self):
        self.check_positive("c", "K", "p", "q", "tau")
        self.check_positive("h", "xi3", "mu", strict=False)
        check_anti_windup(self.anti_windup, ("off", "conditional"), "nn-bftsmc")
        if not self.p < self.q:
            raise ValueError(f"gains p = {self.p!r}, q = {self.q!r}: expected 0 < p < q")


@register("nn-bftsmc", "position")
class NNBFTSMC(SaturationMemory, PositionController):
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
    The law is one compiled kernel, :func:`_bftsmc_law`, looping over members and channels;
    every numeric gain but p, q may carry one row per member (``member_gains = True``).

    Estimate hook: :meth:`_estimate` returns ``None`` (use the network's Ŵᵀβ(X)) or another
    disturbance estimate, shape (B, 2); override it to plug one in (an oracle in the tests).

    Logged signals (each ``(B, 2)`` over ``[x, y]``): ``e`` (ρ), ``de`` (ρ̇), ``S``,
    ``Phi``, ``d_hat`` (Ŵᵀβ, the disturbance estimate, m/s²).

    Examples
    --------
    >>> import numpy as np
    >>> from quadsmc.model.vehicles import preset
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
    auto_rule = staticmethod(_backstepping)
    tunable = ("c", "h", "K", "xi3")
    display_name = "NN-BFTSMC"
    color = "#d62728"
    Gains = NNBFTSMCGains
    member_gains = True
    anti_windup_scheme = "conditional"
    compiled = CompiledLaw(step=_bftsmc_step, applied=_bftsmc_applied,
                           signals=tuple((n, False, 2) for n in _SIGNALS))

    def _setup(self):
        gn = self.gains
        self.g_arr = {n: member_gain(getattr(gn, n), 2, n) for n in MEMBER_GAINS}
        rows = max(v.shape[0] for v in self.g_arr.values())
        # Packed for the kernel: (1 or B, 6, 2), C order.
        self._G = np.ascontiguousarray(np.stack(
            [np.broadcast_to(self.g_arr[n], (rows, 2)) for n in MEMBER_GAINS], axis=1))
        self.a = float(gn.p) / float(gn.q)
        self.net = RBFNetwork(gn.centers, gn.widths, n_inputs=2)
        self.net.initial_weights(gn.W0, 1, 2, "W0")
        self.m0 = self.params.m
        self._P = np.ascontiguousarray(self.params.packed[:1])
        self._no_ext = np.zeros((1, 2))

    def init(self, batch: int) -> ControllerState:
        """Zero (or configured) network weights."""
        check_members(batch, self.g_arr, self.name)
        return ControllerState(W=self.net.initial_weights(self.gains.W0, batch, 2, "W0"),
                               sat_dir=np.zeros((batch, 2)), excess=np.zeros((batch, 2)))


    def compiled_records(self, state, batch):
        """The records of the compiled loop over ``state``'s arrays."""
        f = np.ascontiguousarray
        gains = BFTSMCRecord(self._G, float(self.a), self._P, f(self.net.centers),
                             f(self.net._neg_inv_w), float(self.dt),
                             self.gains.anti_windup != "off", self._no_ext)
        return gains, BFTSMCState(state.W, state.sat_dir, state.excess)

    def config(self) -> dict:
        out = super().config()
        out["network"] = self.net.config()
        return out

    def estimates(self) -> dict[str, str]:
        """Ŵᵀβ targets the lumped disturbance D of SPEC §14.3."""
        return {"truth.D": "d_hat"}

    def _estimate(self, t, x, state):
        """Estimate hook: ``None`` (the default) uses the network's Ŵᵀβ(X) of eq. (33).

        Override to return another disturbance estimate, shape ``(B, 2)``, m/s² (an oracle in
        the tests); the weights still adapt.
        """
        return None

    def step(self, t, x, ref: Track, u1, state: ControllerState):
        """One control step of SPEC §8: ``u_xy`` (B, 2) from the floored thrust ``u1`` (B,).

        The law is :func:`_bftsmc_law` (compiled), which also updates the weights in place.
        """
        batch = x.shape[0]
        ext = self._estimate(t, x, state)
        u_xy = np.empty((batch, 2))
        buf = np.empty((batch, 2 * len(_SIGNALS)))
        f = np.ascontiguousarray
        _bftsmc_law(f(x, dtype=float), f(ref.r, dtype=float), f(ref.dr, dtype=float),
                    f(ref.ddr, dtype=float), f(u1, dtype=float), self._G, self.a, self._P,
                    state.W, self.net.centers, self.net._neg_inv_w, self.dt,
                    self._no_ext if ext is None else f(ext, dtype=float), ext is not None,
                    state.sat_dir, u_xy, buf, 0)
        sig = state.signals
        for k, name in enumerate(_SIGNALS):
            sig[name] = buf[:, 2 * k:2 * k + 2]
        return u_xy, state
