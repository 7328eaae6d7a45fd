"""ABFTSMC baseline: adaptive backstepping fast-terminal SMC (SPEC §9, paper ref. [48]).

Channels ``[x, y]`` (SPEC §3, (8)), ρ = M − M_d; the surface and backstepping law of SPEC §8
with the network replaced by an adaptive estimate D̂ of the disturbance bound (the paper:
"replacing the adaptation mechanism of ABFTSMC with RBFNN results in the proposed
NN-BFTSMC")::

    S     = ρ̇ + c ρ + h Φ(ρ)                                       (SPEC §8, C¹ Remark 2)
    u_xy  = (m0/u1) [ −f2,0 + M̈_d − c ρ̇ − h Φ'(ρ) ρ̇ − ρ − K S − D̂ sat(S/ϕ) ]
    dD̂/dt = γ_D (|S| − μ D̂)

Φ, Φ' are :func:`~quadsmc.controllers.nn_bftsmc.fast_terminal_phi`. With μ = 0, D̂ never
decreases (the classical adaptive-bound law); μ > 0 is the σ-modification that keeps it
bounded under persistent |S| (forward Euler, D̂ floored at 0).

The law is written once, as the compiled kernel :func:`_abftsmc_law`; the Python step and
the compiled simulation loop (:mod:`quadsmc.controllers.compiled`) both call it.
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
from quadsmc.controllers.nn_bftsmc import _phi
from quadsmc.model.autogains import _backstepping
from quadsmc.controllers.facts import register

__all__ = ["ABFTSMC", "ABFTSMCGains"]

#: Per-member gains of :class:`ABFTSMC` in the law, in the row order of its packed gain array
#: (D0 only sets the initial state).
MEMBER_GAINS = ("c", "h", "K", "gamma_D", "mu", "phi")
_SIGNALS = ("e", "de", "S", "Phi", "D_hat")


@njit(cache=True, nogil=True)
def _abftsmc_law(x, r, dr, ddr, u1, G, a, tau, P, D_hat, dt, sat_dir, u_xy, sig, fc):
    """The ABFTSMC law of SPEC §9 for every member and channel ``[x, y]`` (compiled).

    Per member b and channel i, with ρ = M − M_d and ρ̇ = N − Ṁ_d:

    - drift f2,0 of SPEC (8) from the nominal plant (:func:`quadsmc.model.plant._rhs_row`
      with zero input and disturbance, as :func:`quadsmc.model.plant.subsystem_terms` does);
    - Φ, Φ' of SPEC §8 (C¹ Remark 2, :func:`~quadsmc.controllers.nn_bftsmc.fast_terminal_phi`),
      S = ρ̇ + cρ + hΦ(ρ);
    - u = (m0/u1) [−f2,0 + M̈_d − cρ̇ − hΦ'(ρ)ρ̇ − ρ − KS − D̂ sat(S/ϕ)], sat = clip to [−1, 1];
    - D̂ ← max(D̂ + dt γ_D (|S| − μ D̂), 0), forward Euler, in place; conditional anti-windup
      (SPEC §14.2): D̂ growing moves u along −sat(S/ϕ), so where ``sat_dir`` has the sign of
      −S the drive |S| is zeroed (the leakage stays).

    Shapes: ``x`` (B, 12); ``r, dr, ddr`` (B or 1, 2); ``u1`` (B,); ``G`` (B or 1, 6, 2)
    gains in the order :data:`MEMBER_GAINS`; ``P`` (1, 13) packed nominal parameters;
    ``D_hat`` (B, 2), updated in place; ``sat_dir`` (B, 2); outputs ``u_xy`` (B, 2) and the
    signals in the order of ``_SIGNALS`` (D_hat the bound used this step), two columns each,
    from column ``fc`` of ``sig`` (B, ·).
    """
    B = x.shape[0]
    drift = np.empty(12)
    u0 = np.zeros(4)
    d0 = np.zeros(6)
    m0 = P[0, 0]
    for b in range(B):
        gb = G[b if G.shape[0] > 1 else 0]
        _rhs_row(drift, x[b], u0, 0.0, d0, P[0])
        scale = m0 / u1[b]
        for i in range(2):
            c, h, K, gamma, mu, width = gb[0, i], gb[1, i], gb[2, i], gb[3, i], gb[4, i], gb[5, i]
            rho, drho = tracking_error_row(x[b], i, r[b if r.shape[0] > 1 else 0, i],
                                           dr[b if dr.shape[0] > 1 else 0, i])
            phi, dphi = _phi(rho, a, tau)
            S = drho + c * rho + h * phi
            D = D_hat[b, i]
            q = S / width
            sat = -1.0 if q < -1.0 else (1.0 if q > 1.0 else q)
            v = (ddr[b if ddr.shape[0] > 1 else 0, i] - drift[6 + i] - c * drho
                 - h * dphi * drho - rho - K * S - D * sat)
            u_xy[b, i] = scale * v
            drive = 0.0 if sat_dir[b, i] * S < 0.0 else abs(S)
            Dn = D + dt * gamma * (drive - mu * D)
            D_hat[b, i] = 0.0 if Dn < 0.0 else Dn
            sig[b, fc + i] = rho
            sig[b, fc + 2 + i] = drho
            sig[b, fc + 4 + i] = S
            sig[b, fc + 6 + i] = phi
            sig[b, fc + 8 + i] = D


class ABFTSMCRecord(NamedTuple):
    """ABFTSMC's gains record for the compiled loop (:func:`_abftsmc_law`'s constants)."""

    G: np.ndarray
    a: float
    tau: float
    P: np.ndarray
    dt: float
    anti_windup: bool
    per_member = ("G",)


class ABFTSMCState(NamedTuple):
    """ABFTSMC's state record: the bound estimate D̂ and the saturation memory."""

    D_hat: np.ndarray
    sat_dir: np.ndarray
    excess: np.ndarray


@njit(cache=True, nogil=True)
def _abftsmc_step(t, x, r, dr, ddr, u1, g, s, u_xy, fsig, bsig, fc, bc):
    _abftsmc_law(x, r, dr, ddr, u1, g.G, g.a, g.tau, g.P, s.D_hat, g.dt, s.sat_dir, u_xy,
                 fsig, fc)


@njit(cache=True, nogil=True)
def _abftsmc_applied(g, s, u_cmd, u_applied):
    if g.anti_windup:
        saturation_rows(u_cmd, u_applied, s.sat_dir, s.excess)


@dataclasses.dataclass(frozen=True)
class ABFTSMCGains(Gains):
    """Gains of :class:`ABFTSMC` (SPEC §9). Not in the paper: defaults are starting values (the
    centres of the tuning boxes) with the outer loop (c, K ≈ 3–4 rad/s) several times slower
    than the inner one; h, p, q, τ are NN-BFTSMC's (SPEC §8). With NN-BFTSMC's c = 20, K = 24
    the adaptive bound winds up while the tilt limit is active from a 0.5 m offset and the
    loop limit-cycles. Shipped tuned values in ``quadsmc/gains/abftsmc.toml``.

    Each numeric gain except p, q, τ is a number, ``[g_x, g_y]`` or one row per member ``(B, 2)``.

    Parameters
    ----------
    c : linear surface gain, 1/s.
    h : weight of the fast-terminal term Φ in S.
    K : reaching gain on S, 1/s.
    gamma_D : γ_D ≥ 0, adaptation rate of D̂, 1/s² per (m/s).
    mu : leakage μ ≥ 0 of D̂ (0: D̂ non-decreasing).
    phi : ϕ > 0, boundary layer of sat(S/ϕ), m/s.
    D0 : initial bound estimate D̂(0) ≥ 0, m/s².
    p, q, tau : exponent a = p/q and threshold τ of Φ (SPEC §8 defaults 3, 5, 0.01 m).
    anti_windup : ``off`` or ``conditional`` (SPEC §14.2): D̂ stops growing where its growth
        would deepen the last step's saturation of ``[u_x, u_y]``.
    """

    c: float | tuple = 3.0
    h: float | tuple = 2e-3
    K: float | tuple = 4.0
    gamma_D: float | tuple = 0.5
    mu: float | tuple = 1e-3
    phi: float | tuple = 0.1
    D0: float | tuple = 0.0
    p: float = 3.0
    q: float = 5.0
    tau: float = 0.01
    anti_windup: str = "off"

    def __post_init__(self):
        check_anti_windup(self.anti_windup, ("off", "conditional"), "abftsmc")
        self.check_positive("c", "K", "phi", "p", "q", "tau")
        self.check_positive("h", "gamma_D", "mu", "D0", strict=False)
        if not self.p < self.q:
            raise ValueError(f"gains p = {self.p!r}, q = {self.q!r}: expected 0 < p < q")


@register("abftsmc", "position")
class ABFTSMC(SaturationMemory, PositionController):
    """Adaptive backstepping fast-terminal sliding-mode position controller, SPEC §9 ([48]).

    Parameters
    ----------
    params : QuadParams
        Nominal parameters (m0, f2,0).
    dt : float
        Control step, s.
    **gains
        Fields of :class:`ABFTSMCGains`.

    Notes
    -----
    The law is one compiled kernel, :func:`_abftsmc_law`, looping over members and channels.

    Logged signals, each ``(B, 2)`` over ``[x, y]``: ``e`` (ρ), ``de`` (ρ̇), ``S``, ``Phi``,
    ``D_hat`` (the bound estimate used this step, m/s²).

    Examples
    --------
    >>> import numpy as np
    >>> from quadsmc.model.vehicles import preset
    >>> from quadsmc.controllers import Track
    >>> p = preset("labbadi")
    >>> ctrl = ABFTSMC(p, 1e-3)
    >>> st = ctrl.init(1)
    >>> ref = Track(np.array([[0.1, 0.0]]), np.zeros((1, 2)), np.zeros((1, 2)))
    >>> u_xy, st = ctrl.step(0.0, np.zeros((1, 12)), ref, np.array([p.m * p.g]), st)
    >>> bool(u_xy[0, 0] > 0), bool(st.D_hat[0, 0] > 0)
    (True, True)
    """

    name = "abftsmc"
    summary = "ABFTSMC baseline [48]: backstepping fast-terminal SMC, adaptive bound estimate"
    auto_rule = staticmethod(_backstepping)
    tunable = ("c", "h", "K", "gamma_D")
    display_name = "ABFTSMC"
    color = "#ff7f0e"
    Gains = ABFTSMCGains
    member_gains = True
    anti_windup_scheme = "conditional"
    compiled = CompiledLaw(step=_abftsmc_step, applied=_abftsmc_applied,
                           signals=tuple((n, False, 2) for n in _SIGNALS))

    def _setup(self):
        gn = self.gains
        self.g_arr = {n: member_gain(getattr(gn, n), 2, n) for n in MEMBER_GAINS + ("D0",)}
        rows = max(self.g_arr[n].shape[0] for n in MEMBER_GAINS)
        # Packed for the kernel: (1 or B, 6, 2), C order.
        self._G = np.ascontiguousarray(np.stack(
            [np.broadcast_to(self.g_arr[n], (rows, 2)) for n in MEMBER_GAINS], axis=1))
        self.a = float(gn.p) / float(gn.q)
        self.tau = float(gn.tau)
        self._P = np.ascontiguousarray(self.params.packed[:1])

    def init(self, batch: int) -> ControllerState:
        """D̂ = D0."""
        check_members(batch, self.g_arr, self.name)
        return ControllerState(D_hat=np.broadcast_to(self.g_arr["D0"], (batch, 2)).copy(),
                               sat_dir=np.zeros((batch, 2)), excess=np.zeros((batch, 2)))

    def compiled_records(self, state, batch):
        """The records of the compiled loop over ``state``'s arrays."""
        gains = ABFTSMCRecord(self._G, self.a, self.tau, self._P, float(self.dt),
                              self.gains.anti_windup != "off")
        return gains, ABFTSMCState(state.D_hat, state.sat_dir, state.excess)

    def step(self, t, x, ref: Track, u1, state: ControllerState):
        """``u_xy`` (B, 2) from the floored thrust ``u1`` (B,), SPEC §9.

        The law is :func:`_abftsmc_law` (compiled), which also updates D̂ in place.
        """
        batch = x.shape[0]
        u_xy = np.empty((batch, 2))
        buf = np.empty((batch, 2 * len(_SIGNALS)))
        f = np.ascontiguousarray
        _abftsmc_law(f(x, dtype=float), f(ref.r, dtype=float), f(ref.dr, dtype=float),
                     f(ref.ddr, dtype=float), f(u1, dtype=float), self._G, self.a, self.tau,
                     self._P, state.D_hat, self.dt, state.sat_dir, u_xy, buf, 0)
        sig = state.signals
        for k, name in enumerate(_SIGNALS):
            sig[name] = buf[:, 2 * k:2 * k + 2]
        return u_xy, state
