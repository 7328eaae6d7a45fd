"""NN-PD-SMC baseline: PD sliding surface with an RBF disturbance estimate (SPEC §9, ref. [37]).

Channels ``[x, y]`` of the under-actuated subsystem (SPEC §3, (8)), ρ = M − M_d::

    s     = ρ̇ + c ρ
    u_xy  = (m0/u1) [ −f2,0 − Ŵᵀβ(X) + M̈_d − c ρ̇ − K s ]
    dŴ/dt = ξ (β(X) s − μ Ŵ)

with X_i = [ρ_i, ρ̇_i] and β the shared RBF layer of SPEC §5
(:class:`~quadsmc.controllers.rbf.RBFNetwork`), updated as in SPEC §8. With an exact estimate
ṡ = −K s: the NN-BFTSMC of SPEC §8 without the fast-terminal term and the backstepping −ρ.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from quadsmc.model.plant import subsystem_terms
from quadsmc.controllers._member import check_members, member_gain
from quadsmc.controllers.antiwindup import SaturationMemory, check_anti_windup, deepens
from quadsmc.controllers.errors import tracking_errors
from quadsmc.controllers.base import ControllerState, Gains, PositionController, Track
from quadsmc.controllers.rbf import PAPER_CENTERS, PAPER_WIDTH, RBFNetwork

__all__ = ["NNPDSMC", "NNPDSMCGains"]


@dataclasses.dataclass(frozen=True)
class NNPDSMCGains(Gains):
    """Gains of :class:`NNPDSMC` (SPEC §9). Not in the paper: defaults are starting values (the
    centres of the tuning boxes), c and K as for ABFTSMC, ξ and μ NN-BFTSMC's (SPEC §8).
    Shipped tuned values are in ``quadsmc/gains/nn-pd-smc.toml``.

    Each numeric gain is a number, ``[g_x, g_y]``, or one row per batch member ``(B, 2)``.

    Parameters
    ----------
    c : surface gain, 1/s.
    K : reaching gain on s, 1/s.
    xi : adaptation gain ξ ≥ 0 of the network.
    mu : σ-modification μ ≥ 0.
    centers, widths : RBF centres and widths (paper defaults, SPEC §5).
    anti_windup : ``off`` or ``conditional`` (SPEC §14.2): the weight law's drive s stops
        where it would deepen the last step's saturation of ``[u_x, u_y]``.
    """

    c: float | tuple = 3.0
    K: float | tuple = 4.0
    xi: float | tuple = 0.15
    mu: float | tuple = 1e-3
    centers: tuple = PAPER_CENTERS
    widths: float | tuple = PAPER_WIDTH
    anti_windup: str = "off"

    def __post_init__(self):
        self.check_positive("c", "K")
        self.check_positive("xi", "mu", strict=False)
        check_anti_windup(self.anti_windup, ("off", "conditional"), "nn-pd-smc")


class NNPDSMC(SaturationMemory, PositionController):
    """PD sliding-mode position controller with an RBF disturbance estimator, SPEC §9 ([37]).

    Parameters
    ----------
    params : QuadParams
        Nominal parameters (m0, f2,0).
    dt : float
        Control step, s.
    **gains
        Fields of :class:`NNPDSMCGains`.

    Notes
    -----
    Logged signals, each ``(B, 2)`` over ``[x, y]``: ``e`` (ρ), ``de`` (ρ̇), ``S`` (s),
    ``d_hat`` (Ŵᵀβ, m/s²).

    Examples
    --------
    >>> import numpy as np
    >>> from quadsmc.model.vehicles import preset
    >>> from quadsmc.controllers import Track
    >>> p = preset("labbadi")
    >>> ctrl = NNPDSMC(p, 1e-3)
    >>> st = ctrl.init(1)
    >>> ref = Track(np.array([[0.1, 0.0]]), np.zeros((1, 2)), np.zeros((1, 2)))
    >>> u_xy, st = ctrl.step(0.0, np.zeros((1, 12)), ref, np.array([p.m * p.g]), st)
    >>> bool(u_xy[0, 0] > 0)
    True
    """

    name = "nn-pd-smc"
    summary = "NN-PD-SMC baseline [37]: PD sliding surface, RBF disturbance estimate"
    Gains = NNPDSMCGains
    member_gains = True
    anti_windup_scheme = "conditional"

    def _setup(self):
        gn = self.gains
        self.g_arr = {n: member_gain(getattr(gn, n), 2, n) for n in ("c", "K", "xi", "mu")}
        self.net = RBFNetwork(gn.centers, gn.widths, n_inputs=2)

    def init(self, batch: int) -> ControllerState:
        """Zero network weights."""
        check_members(batch, self.g_arr, self.name)
        return ControllerState(W=self.net.zeros(batch, 2), sat_dir=np.zeros((batch, 2)),
                               excess=np.zeros((batch, 2)))


    def config(self) -> dict:
        out = super().config()
        out["network"] = self.net.config()
        return out

    def estimates(self) -> dict[str, str]:
        """Ŵᵀβ targets the lumped disturbance D of SPEC §14.3."""
        return {"truth.D": "d_hat"}

    def _estimate(self, t, x, state):
        """Estimate hook: ``None`` (the default) uses the network's Ŵᵀβ(X); override to
        return another disturbance estimate, shape ``(B, 2)``, m/s² (the weights still adapt)."""
        return None

    def step(self, t, x, ref: Track, u1, state: ControllerState):
        """``u_xy`` (B, 2) from the floored thrust ``u1`` (B,)."""
        G = self.g_arr
        rho, drho = tracking_errors(x, 0, ref.r, ref.dr)  # ρ, ρ̇ (SPEC §8)
        _, _, f2 = subsystem_terms(x, self.params)
        s = drho + G["c"] * rho
        zeta = self.net.activations(np.stack((rho, drho), axis=-1))
        ext = self._estimate(t, x, state)
        d_hat = self.net.output(state.W, zeta) if ext is None else np.asarray(ext, dtype=float)
        v = ref.ddr - f2 - d_hat - G["c"] * drho - G["K"] * s
        u_xy = (self.params.m / np.asarray(u1))[:, None] * v
        # The weight increment moves u along −s: conditional anti-windup zeroes its drive.
        drive = np.where(deepens(state.sat_dir, -s), 0.0, s) if self.gains.anti_windup != "off" else s
        self.net.adapt(state.W, drive, zeta, G["xi"], G["mu"], self.dt)
        sig = state.signals
        sig["e"], sig["de"], sig["S"], sig["d_hat"] = rho, drho, s, d_hat
        return u_xy, state
