"""NN-PD-SMC baseline: PD sliding surface with an RBF disturbance estimate (SPEC §9, ref. [37]).

Channels ``[x, y]`` of the under-actuated subsystem (SPEC §3, (8)), ρ = M − M_d::

    s     = ρ̇ + c ρ
    u_xy  = (m0/u1) [ −f2,0 − Ŵᵀβ(X) + M̈_d − c ρ̇ − K s ]
    dŴ/dt = ξ (β(X) s − μ Ŵ)

with X_i = [ρ_i, ρ̇_i] and β the shared RBF layer of SPEC §5
(:class:`~quadsmc.controllers.rbf.RBFNetwork`), updated as in SPEC §8. With an exact estimate
ṡ = −K s: the NN-BFTSMC of SPEC §8 without the fast-terminal term and the backstepping −ρ.

The law is written once, as the compiled kernel :func:`_pdsmc_law`; the Python step and the
compiled simulation loop (:mod:`quadsmc.controllers.compiled`) both call it.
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
from quadsmc.controllers.rbf import (PAPER_CENTERS, PAPER_WIDTH, RBFNetwork,
                                     rbf_activations_row, rbf_adapt_row, rbf_output_row)
from quadsmc.model.autogains import _surface
from quadsmc.controllers.facts import register

__all__ = ["NNPDSMC", "NNPDSMCGains"]

#: Per-member gains of :class:`NNPDSMC`, in the row order of its packed gain array.
MEMBER_GAINS = ("c", "K", "xi", "mu")
_SIGNALS = ("e", "de", "S", "d_hat")


@njit(cache=True, nogil=True)
def _pdsmc_law(x, r, dr, ddr, u1, G, P, W, centers, neg_inv_w, dt, d_ext, use_ext,
               sat_dir, u_xy, sig, fc):
    """The NN-PD-SMC law of SPEC §9 for every member and channel ``[x, y]`` (compiled).

    Per member b and channel i, with ρ = M − M_d, ρ̇ = N − Ṁ_d and X = [ρ, ρ̇]:

    - drift f2,0 of SPEC (8) from the nominal plant (:func:`quadsmc.model.plant._rhs_row`
      with zero input and disturbance, as :func:`quadsmc.model.plant.subsystem_terms` does);
    - s = ρ̇ + cρ;
    - disturbance estimate Ŵᵀβ(X) (SPEC §5, (14)), or ``d_ext`` when ``use_ext``;
    - u = (m0/u1) [−f2,0 − Ŵᵀβ + M̈_d − cρ̇ − Ks];
    - Ŵ ← Ŵ + dt ξ (β s − μ Ŵ), the update of SPEC §8 by forward Euler, in place;
      conditional anti-windup (SPEC §14.2): the increment moves u along −s, so where
      ``sat_dir`` has the sign of −s the drive s is zeroed (the leakage stays).

    Shapes: ``x`` (B, 12); ``r, dr, ddr`` (B or 1, 2); ``u1`` (B,); ``G`` (B or 1, 4, 2)
    gains in the order :data:`MEMBER_GAINS`; ``P`` (1, 13) packed nominal parameters;
    ``W`` (B, 2, m), updated in place; ``d_ext`` (B, 2); ``sat_dir`` (B, 2); outputs ``u_xy``
    (B, 2) and the signals in the order of ``_SIGNALS``, two columns each, from column ``fc``
    of ``sig`` (B, ·).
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
        _rhs_row(drift, x[b], u0, 0.0, d0, P[0])
        scale = m0 / u1[b]
        for i in range(2):
            c, K, xi, mu = gb[0, i], gb[1, i], gb[2, i], gb[3, i]
            rho, drho = tracking_error_row(x[b], i, r[b if r.shape[0] > 1 else 0, i],
                                           dr[b if dr.shape[0] > 1 else 0, i])
            s = drho + c * rho
            X[0] = rho
            X[1] = drho
            rbf_activations_row(X, centers, neg_inv_w, zeta)
            if use_ext:
                d_hat = d_ext[b, i]
            else:
                d_hat = rbf_output_row(W[b, i], zeta)
            v = ddr[b if ddr.shape[0] > 1 else 0, i] - drift[6 + i] - d_hat - c * drho - K * s
            u_xy[b, i] = scale * v
            rbf_adapt_row(W[b, i], zeta, 0.0 if sat_dir[b, i] * s < 0.0 else s, xi, mu, dt)
            sig[b, fc + i] = rho
            sig[b, fc + 2 + i] = drho
            sig[b, fc + 4 + i] = s
            sig[b, fc + 6 + i] = d_hat


def _member_rows(ext, batch):
    """An estimate hook's ``(B, 2)`` value as the kernel's C-contiguous float array."""
    try:
        return np.ascontiguousarray(np.broadcast_to(np.asarray(ext, dtype=float), (batch, 2)))
    except ValueError:
        raise ValueError(f"_estimate returned shape {np.shape(ext)}; expected ({batch}, 2), "
                         "m/s²") from None


class PDSMCRecord(NamedTuple):
    """NN-PD-SMC's gains record for the compiled loop (:func:`_pdsmc_law`'s constants)."""

    G: np.ndarray
    P: np.ndarray
    centers: np.ndarray
    neg_inv_w: np.ndarray
    dt: float
    anti_windup: bool
    no_ext: np.ndarray
    per_member = ("G",)


class PDSMCState(NamedTuple):
    """NN-PD-SMC's state record: the weights Ŵ and the saturation memory."""

    W: np.ndarray
    sat_dir: np.ndarray
    excess: np.ndarray


@njit(cache=True, nogil=True)
def _pdsmc_step(t, x, r, dr, ddr, u1, g, s, u_xy, fsig, bsig, fc, bc):
    _pdsmc_law(x, r, dr, ddr, u1, g.G, g.P, s.W, g.centers, g.neg_inv_w, g.dt, g.no_ext,
               np.bool_(False), s.sat_dir, u_xy, fsig, fc)


@njit(cache=True, nogil=True)
def _pdsmc_applied(g, s, u_cmd, u_applied):
    if g.anti_windup:
        saturation_rows(u_cmd, u_applied, s.sat_dir, s.excess)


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


@register("nn-pd-smc", "position")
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
    The law is one compiled kernel, :func:`_pdsmc_law`, looping over members and channels.
    Estimate hook: :meth:`_estimate` (a subclass that overrides it flies the Python loop).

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
    auto_rule = staticmethod(_surface)
    tunable = ("c", "K", "xi")
    display_name = "NN-PD-SMC"
    color = "#9467bd"
    Gains = NNPDSMCGains
    member_gains = True
    anti_windup_scheme = "conditional"
    compiled = CompiledLaw(step=_pdsmc_step, applied=_pdsmc_applied,
                           signals=tuple((n, False, 2) for n in _SIGNALS))

    def _setup(self):
        gn = self.gains
        self.g_arr = {n: member_gain(getattr(gn, n), 2, n) for n in MEMBER_GAINS}
        rows = max(v.shape[0] for v in self.g_arr.values())
        # Packed for the kernel: (1 or B, 4, 2), C order.
        self._G = np.ascontiguousarray(np.stack(
            [np.broadcast_to(self.g_arr[n], (rows, 2)) for n in MEMBER_GAINS], axis=1))
        self.net = RBFNetwork(gn.centers, gn.widths, n_inputs=2)
        self._P = np.ascontiguousarray(self.params.packed[:1])
        self._no_ext = np.zeros((1, 2))

    def init(self, batch: int) -> ControllerState:
        """Zero network weights."""
        check_members(batch, self.g_arr, self.name)
        return ControllerState(W=self.net.zeros(batch, 2), sat_dir=np.zeros((batch, 2)),
                               excess=np.zeros((batch, 2)))

    def compiled_records(self, state, batch):
        """The records of the compiled loop over ``state``'s arrays."""
        f = np.ascontiguousarray
        gains = PDSMCRecord(self._G, self._P, f(self.net.centers), f(self.net._neg_inv_w),
                            float(self.dt), self.gains.anti_windup != "off", self._no_ext)
        return gains, PDSMCState(state.W, state.sat_dir, state.excess)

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
        """``u_xy`` (B, 2) from the floored thrust ``u1`` (B,), SPEC §9.

        The law is :func:`_pdsmc_law` (compiled), which also updates the weights in place.
        """
        batch = x.shape[0]
        ext = self._estimate(t, x, state)
        u_xy = np.empty((batch, 2))
        buf = np.empty((batch, 2 * len(_SIGNALS)))
        f = np.ascontiguousarray
        _pdsmc_law(f(x, dtype=float), f(ref.r, dtype=float), f(ref.dr, dtype=float),
                   f(ref.ddr, dtype=float), f(u1, dtype=float), self._G, self._P, state.W,
                   self.net.centers, self.net._neg_inv_w, self.dt,
                   self._no_ext if ext is None else _member_rows(ext, batch), ext is not None,
                   state.sat_dir, u_xy, buf, 0)
        sig = state.signals
        for k, name in enumerate(_SIGNALS):
            sig[name] = buf[:, 2 * k:2 * k + 2]
        return u_xy, state
