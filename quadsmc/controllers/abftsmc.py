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
"""

from __future__ import annotations

import dataclasses

import numpy as np

from quadsmc.model.plant import subsystem_terms
from quadsmc.controllers._member import check_members, member_gain
from quadsmc.controllers.antiwindup import SaturationMemory, check_anti_windup, deepens
from quadsmc.controllers.errors import tracking_errors
from quadsmc.controllers.base import ControllerState, Gains, PositionController, Track
from quadsmc.controllers.fsmc import sat
from quadsmc.controllers.nn_bftsmc import fast_terminal_phi

__all__ = ["ABFTSMC", "ABFTSMCGains"]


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
    Gains = ABFTSMCGains
    member_gains = True
    anti_windup_scheme = "conditional"

    def _setup(self):
        gn = self.gains
        self.g_arr = {n: member_gain(getattr(gn, n), 2, n)
                      for n in ("c", "h", "K", "gamma_D", "mu", "phi", "D0")}
        self.a = float(gn.p) / float(gn.q)
        self.tau = float(gn.tau)

    def init(self, batch: int) -> ControllerState:
        """D̂ = D0."""
        check_members(batch, self.g_arr, self.name)
        return ControllerState(D_hat=np.broadcast_to(self.g_arr["D0"], (batch, 2)).copy(),
                               sat_dir=np.zeros((batch, 2)), excess=np.zeros((batch, 2)))


    def step(self, t, x, ref: Track, u1, state: ControllerState):
        """``u_xy`` (B, 2) from the floored thrust ``u1`` (B,)."""
        G = self.g_arr
        rho, drho = tracking_errors(x, 0, ref.r, ref.dr)  # ρ, ρ̇ (SPEC §8)
        _, _, f2 = subsystem_terms(x, self.params)
        phi, dphi = fast_terminal_phi(rho, self.a, self.tau)
        S = drho + G["c"] * rho + G["h"] * phi
        D = state.D_hat
        v = (ref.ddr - f2 - G["c"] * drho - G["h"] * dphi * drho - rho - G["K"] * S
             - D * sat(S / G["phi"]))
        u_xy = (self.params.m / np.asarray(u1))[:, None] * v
        absS = np.abs(S)
        if self.gains.anti_windup != "off":
            # D̂ growing moves u along −sat(S/ϕ): stop the growth where that deepens saturation.
            absS = np.where(deepens(state.sat_dir, -S), 0.0, absS)
        state.D_hat = np.maximum(D + self.dt * G["gamma_D"] * (absS - G["mu"] * D), 0.0)
        sig = state.signals
        sig["e"], sig["de"], sig["S"], sig["Phi"], sig["D_hat"] = rho, drho, S, phi, D
        return u_xy, state
