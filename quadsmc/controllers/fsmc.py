"""FSMC baseline: fractional-order PD sliding mode on the nominal model (SPEC §9, paper ref. [9]).

Per channel of the fully-actuated subsystem ``[z, φ, θ, ψ]`` (SPEC §3, (7)), ``e = y − y_d``
(ψ wrapped to (−π, π])::

    S = ė + λ e + Λ D^σ e
    u = [ −F0 + ÿ_d − λ ė − Λ D^(1+σ) e − η S − k sat(S/ϕ) ] / g0

with F0, g0 the nominal drift and input gain (:func:`quadsmc.model.plant.subsystem_terms`, Ω_r = 0
as in the PID baseline) and D^(1+σ) e the backward difference of the D^σ e sequence, so that
Ṡ = −ηS − k sat(S/ϕ) holds exactly in discrete time on the nominal plant. No network and no
integral-error term: that is the paper's point of difference with NN-FISMC (SPEC §7).

Source: the fractional-order PD^σ sliding surface with a constant-plus-proportional reaching
law, the standard form of fractional sliding-mode attitude control cited by the paper as [9];
the equations are SPEC §9's (see ``docs/baselines.md``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from quadsmc.controllers.fractional import MEMORY_MODES, FractionalOperator
from quadsmc.model.plant import subsystem_terms
from quadsmc.controllers._member import check_members, member_gain
from quadsmc.controllers.guards import floored_input_gains, input_gain_floor
from quadsmc.controllers.base import ChannelAttitudeController, ControllerState, Gains, Track
from quadsmc.controllers.nn_fismc import DEFAULT_MEMORY

__all__ = ["FSMC", "FSMCGains", "sat"]

_SIGNALS = ("e", "de", "S", "frac_der")


def sat(s):
    """Saturation ``clip(s, −1, 1)``: the boundary-layer replacement of sign(s)."""
    return np.clip(s, -1.0, 1.0)


@dataclasses.dataclass(frozen=True)
class FSMCGains(Gains):
    """Gains of :class:`FSMC` (SPEC §9). Not in the paper: defaults are sensible starting
    values (the centres of the tuning boxes, :mod:`quadsmc.studies.tuning`); shipped tuned values are in
    ``quadsmc/gains/fsmc.toml``.

    Every numeric gain is a number, one number per channel ``[z, φ, θ, ψ]``, or one row per
    batch member (shape ``(B, 4)``, see :mod:`quadsmc.controllers._member`).

    Parameters
    ----------
    lam : λ, weight of e in S, 1/s.
    Lam : Λ, weight of D^σ e in S, 1/s^(1−σ).
    eta : η, proportional reaching gain, 1/s.
    k : switching gain of the reaching law, m/s² (z) or rad/s² (attitude).
    phi : ϕ > 0, boundary layer of sat(S/ϕ), units of S (ϕ → 0 is the sign law).
    sigma : σ in (0, 1), fractional order (default 0.2, the paper's σ).
    q_factor : floor of the z input gain, g0 ≥ q_factor / m0 (as in the PID baseline).
    caputo : D^σ acts on e − e(0) (default False, Riemann–Liouville). Caputo removes the
        t^(−σ) start of D^σ e but remembers e(0) as a bias −Λ e(0) t^(−σ)/Γ(1 − σ) in S that
        decays only like t^(−σ), so an initial offset leaves a slowly fading error.
    memory, memory_options : fractional memory mode (:class:`quadsmc.controllers.fractional.FractionalOperator`),
        default that of NN-FISMC.
    """

    lam: float | tuple = (4.0, 15.0, 15.0, 8.0)
    Lam: float | tuple = (2.0, 8.0, 8.0, 4.0)
    eta: float | tuple = (8.0, 30.0, 30.0, 16.0)
    k: float | tuple = (1.0, 5.0, 5.0, 2.0)
    phi: float | tuple = (0.05, 0.2, 0.2, 0.1)
    sigma: float = 0.2
    q_factor: float = 0.1
    caputo: bool = False
    memory: str = DEFAULT_MEMORY
    memory_options: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        self.check_positive("lam", "eta", "phi", "q_factor")
        self.check_positive("Lam", "k", strict=False)
        if not (isinstance(self.sigma, (int, float)) and 0.0 < self.sigma < 1.0):
            raise ValueError(f"gain sigma = {self.sigma!r}: expected a number in (0, 1)")
        if self.memory not in MEMORY_MODES:
            raise ValueError(f"gain memory = {self.memory!r}: expected one of "
                             f"{', '.join(MEMORY_MODES)}")
        if not isinstance(self.caputo, (bool, np.bool_)):
            raise ValueError(f"gain caputo = {self.caputo!r}: expected true or false")


class FSMC(ChannelAttitudeController):
    """Fractional-order PD sliding-mode controller on the nominal model, SPEC §9 ([9]).

    :meth:`thrust` runs the law on ``[z]``, :meth:`moments` on ``[φ, θ, ψ]``.

    Parameters
    ----------
    params : QuadParams
        Nominal parameters (F0, g0).
    dt : float
        Control step, s (also the fractional operator's step).
    **gains
        Fields of :class:`FSMCGains`.

    Notes
    -----
    Logged signals, each ``(B, 4)`` over ``[z, φ, θ, ψ]``: ``e``, ``de``, ``S``,
    ``frac_der`` (D^σ e).

    Examples
    --------
    >>> import numpy as np
    >>> from quadsmc.model.vehicles import preset
    >>> from quadsmc.controllers import Track
    >>> p = preset("labbadi")
    >>> ctrl = FSMC(p, 1e-3)
    >>> st = ctrl.init(1)
    >>> zero = np.zeros((1, 1))
    >>> u1, st = ctrl.thrust(0.0, np.zeros((1, 12)), Track(zero, zero, zero), st)
    >>> round(float(u1[0] / (p.m * p.g)), 6)        # hover thrust at zero error
    1.0
    """

    name = "fsmc"
    summary = "FSMC baseline [9]: fractional PD sliding surface, nominal model, sat reaching law"
    Gains = FSMCGains
    member_gains = True

    def _setup(self):
        gn = self.gains
        self.g_arr = {n: member_gain(getattr(gn, n), 4, n)
                      for n in ("lam", "Lam", "eta", "k", "phi")}
        self.q = input_gain_floor(gn.q_factor, self.params)[0]
        FractionalOperator(gn.sigma, self.dt, (1, 1), memory=gn.memory, caputo=bool(gn.caputo),
                           **gn.memory_options)  # fail at construction on bad options

    def _operator(self, batch, n):
        gn = self.gains
        return FractionalOperator(gn.sigma, self.dt, (batch, n), memory=gn.memory,
                                  caputo=bool(gn.caputo), **gn.memory_options)

    def init(self, batch: int) -> ControllerState:
        """Empty fractional memory; the first backward difference is taken as 0."""
        check_members(batch, self.g_arr, self.name)
        return ControllerState(z=ControllerState(frac=self._operator(batch, 1), prev=None),
                               att=ControllerState(frac=self._operator(batch, 3), prev=None))

    def _law(self, t, x, ref: Track, sl: slice, sub, state):
        e, de = self._errors(x, ref, sl)
        G = {n: a[:, sl] for n, a in self.g_arr.items()}
        frac = sub.frac.step(e)
        # D^(1+σ) e, so that Ṡ is exact in discrete time. At t_0 it is 0, not D^σ e_0 / dt:
        # the RL D^σ of an initial offset jumps from 0 to e_0 dt^(−σ), and differencing that
        # jump would command one step of ~Λ e_0 dt^(−1−σ).
        frac_dot = np.zeros_like(frac) if sub.prev is None else (frac - sub.prev) / self.dt
        sub.prev = frac
        S = de + G["lam"] * e + G["Lam"] * frac
        F0, g0, _ = subsystem_terms(x, self.params)
        g = floored_input_gains(g0, sl, self.q)
        u = (-F0[:, sl] + ref.ddr - G["lam"] * de - G["Lam"] * frac_dot - G["eta"] * S
             - G["k"] * sat(S / G["phi"])) / g
        self._log(state, sl, x.shape[0], **dict(zip(_SIGNALS, (e, de, S, frac))))
        return u
