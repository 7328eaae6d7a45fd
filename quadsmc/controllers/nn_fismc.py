"""NN-FISMC: the paper's altitude and attitude controller, SPEC §7, eq. (16)–(26).

Per channel of the fully-actuated subsystem ``[z, φ, θ, ψ]`` (SPEC §3, (7)), with the error
``e = y − y_d`` (ψ wrapped to (−π, π])::

    S    = ė + λ e + Λ D^(σ−1) e                                   (16, as interpreted, §13.6)
    u    = [ −F̂ + ÿ_d − λ ė − Λ D^σ e − η S ] / ĝ                  (19)
    F̂    = V̂ᵀ ζ(X)                                                 (21)
    ĝ    = max(ĝ0 + Ŵᵀ ζ(X), q)                                    (22) + Remark 1
    dV̂/dt = ξ1 (S ζ(X) − μ V̂),   dŴ/dt = ξ2 (S ζ(X) u − μ Ŵ)       (26)

with X_i = [e_i, ė_i] and ζ the RBF layer of SPEC §5 (:class:`~quadsmc.controllers.rbf.RBFNetwork`).
D^(σ−1) e is the fractional integral of order 1 − σ and D^σ e its backward difference, so that
D^σ e is exactly the discrete time derivative of the term in S (SPEC §7; with GL memory this is
the order-σ GL sum, see :class:`quadsmc.fractional.FractionalPair`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..fractional import MEMORY_MODES, FractionalPair
from ..plant import rotor_spin, subsystem_terms, unmix
from .base import AttitudeController, ControllerState, Gains, Track, channel_gain, wrap_angle
from .rbf import PAPER_CENTERS, PAPER_WIDTH, RBFNetwork

__all__ = ["NNFISMC", "NNFISMCGains", "FEEDFORWARD_MODES", "DEFAULT_MEMORY",
           "PAPER_UNUSED_GAINS"]

#: Accepted values of ``feedforward``.
FEEDFORWARD_MODES = ("none", "nominal")

#: Default fractional memory mode: the bounded-cost Oustaloup realization, which stays within
#: 1 % of ``full`` on every metric of the paper scenario (tests/test_nn_controllers.py).
DEFAULT_MEMORY = "oustaloup"

#: Gains the paper lists with the NN-FISMC (§IV) that no NN-FISMC equation uses (SPEC §7).
#: Recorded in the controller's configuration, never used.
PAPER_UNUSED_GAINS = {"c": (2.0, 2.0, 2.5, 6.0), "K": (4.5, 4.5, 4.5, 6.0)}

_CHANNELS = ("z", "phi", "theta", "psi")
_Z = slice(0, 1)
_ATT = slice(1, 4)
_SIGNALS = ("e", "de", "S", "F_hat", "g_hat", "frac_int", "frac_der")


@dataclasses.dataclass(frozen=True)
class NNFISMCGains(Gains):
    """Gains and options of :class:`NNFISMC` (SPEC §7); defaults are the paper's (§IV).

    Parameters
    ----------
    lam : float or sequence of 4
        λ, weight of e in S, 1/s (paper 20 on every channel).
    Lam : float or sequence of 4
        Λ, weight of the fractional integral D^(σ−1) e in S, 1/s^σ (paper 24).
    eta : float or sequence of 4
        η, reaching-law gain: Ṡ = −η S with exact estimates, 1/s (paper 20).
    sigma : float
        σ in (0, 1), fractional order (paper 0.2).
    xi1, xi2 : float or sequence of 4
        Adaptation gains ξ1 (F̂ network) and ξ2 (ĝ network), ≥ 0 (paper 1.5e-3, 2e-3).
    mu : float or sequence of 4
        σ-modification (leakage) μ ≥ 0 of both laws (paper 0.001).
    q_factor : float
        Remark 1 floor: ĝ ≥ q = q_factor · ĝ0 (default 0.1). For z the level value
        ĝ0 = 1/m0 is used, so q is a constant on every channel.
    feedforward : {"none", "nominal"}
        ``"none"`` (the paper's): F̂ is the network alone. ``"nominal"``: F̂ = F0 + V̂ᵀζ with F0
        the nominal drift (gravity, nominal Coriolis, drag and gyroscopic term, Ω_r from the
        previous step's command through the nominal mixer).
    caputo : bool
        False (default): Riemann–Liouville; True: the operators act on e − e(0) (Caputo).
    memory : {"full", "window", "oustaloup"}
        Fractional memory mode (:class:`quadsmc.fractional.FractionalOperator`); default
        :data:`DEFAULT_MEMORY`.
    memory_options : dict
        Options of that mode (``window``; ``band``, ``n``).
    centers, widths
        RBF centres and widths (:class:`~quadsmc.controllers.rbf.RBFNetwork`), paper defaults.
    V0, W0 : float or array_like
        Initial weights of the F̂ and ĝ networks, broadcast to ``(B, 4, m)`` (default 0).
    """

    lam: float | tuple = 20.0
    Lam: float | tuple = 24.0
    eta: float | tuple = 20.0
    sigma: float = 0.2
    xi1: float | tuple = 1.5e-3
    xi2: float | tuple = 2e-3
    mu: float | tuple = 1e-3
    q_factor: float = 0.1
    feedforward: str = "none"
    caputo: bool = False
    memory: str = DEFAULT_MEMORY
    memory_options: dict = dataclasses.field(default_factory=dict)
    centers: tuple = PAPER_CENTERS
    widths: float | tuple = PAPER_WIDTH
    V0: float | tuple = 0.0
    W0: float | tuple = 0.0

    def __post_init__(self):
        self.check_positive("lam", "Lam", "eta", "q_factor")
        self.check_positive("xi1", "xi2", "mu", strict=False)
        if not (isinstance(self.sigma, (int, float)) and 0.0 < self.sigma < 1.0):
            raise ValueError(f"gain sigma = {self.sigma!r}: expected a number in (0, 1)")
        if self.feedforward not in FEEDFORWARD_MODES:
            raise ValueError(f"gain feedforward = {self.feedforward!r}: expected one of "
                             f"{', '.join(FEEDFORWARD_MODES)}")
        if self.memory not in MEMORY_MODES:
            raise ValueError(f"gain memory = {self.memory!r}: expected one of "
                             f"{', '.join(MEMORY_MODES)}")
        if not isinstance(self.caputo, (bool, np.bool_)):
            raise ValueError(f"gain caputo = {self.caputo!r}: expected true or false")
        if not isinstance(self.memory_options, dict):
            raise ValueError(f"gain memory_options = {self.memory_options!r}: expected a table")


class NNFISMC(AttitudeController):
    """RBF-network fractional integral sliding-mode controller, SPEC §7 (paper §III-B).

    Implements SPEC §7, eq. (16), (19), (21), (22) with Remark 1, and (26), on the channels
    ``[z, φ, θ, ψ]``: :meth:`thrust` runs the law on ``[z]`` and returns u1, :meth:`moments`
    on ``[φ, θ, ψ]`` and returns ``[u2, u3, u4]``; both call the same vectorized per-channel
    law. Weights, fractional memory and the previous command live in the state.

    Parameters
    ----------
    params : QuadParams
        Nominal parameters (ĝ0, the floor q and, with ``feedforward="nominal"``, F0).
    dt : float
        Control step, s; also the fractional operators' step and the Euler step of (26).
    **gains
        Fields of :class:`NNFISMCGains`.

    Notes
    -----
    Estimate hook: :meth:`_estimates` returns ``(F̂, ĝ)`` for a channel subset; a subclass
    can override it (e.g. with the true plant's F and g, an oracle) without touching the law.

    Logged signals (each ``(B, 4)`` over ``[z, φ, θ, ψ]``): ``e``, ``de``, ``S``, ``F_hat``,
    ``g_hat`` (after the floor), ``frac_int`` = D^(σ−1) e, ``frac_der`` = D^σ e.

    Without feedforward and with F̂ starting at zero (the paper's design), gravity on the z
    channel is fought only by ηS, the fractional integral inside S and the (slow) network: the
    altitude error is not small at first. See ``docs/controllers.md``.

    Examples
    --------
    >>> import numpy as np
    >>> from quadsmc.vehicles import preset
    >>> from quadsmc.controllers import Track
    >>> ctrl = NNFISMC(preset("labbadi"), 1e-3)
    >>> st = ctrl.init(2)
    >>> x = np.zeros((2, 12))
    >>> u1, st = ctrl.thrust(0.0, x, Track(np.full((1, 1), 0.1), np.zeros((1, 1)),
    ...                                    np.zeros((1, 1))), st)
    >>> u1.shape, bool(u1[0] > 0)
    ((2,), True)
    """

    name = "nn-fismc"
    summary = "NN-FISMC (paper): RBF-estimated F and g, fractional integral sliding surface"
    Gains = NNFISMCGains

    def _setup(self):
        gn = self.gains
        self.lam = channel_gain(gn.lam, 4, "lam")
        self.Lam = channel_gain(gn.Lam, 4, "Lam")
        self.eta = channel_gain(gn.eta, 4, "eta")
        self.xi1 = channel_gain(gn.xi1, 4, "xi1")
        self.xi2 = channel_gain(gn.xi2, 4, "xi2")
        self.mu = channel_gain(gn.mu, 4, "mu")
        self.net = RBFNetwork(gn.centers, gn.widths, n_inputs=2)
        # Level input gains [1/m0, l/Ix, l/Iy, 1/Iz] from the nominal model; q = q_factor·ĝ0.
        _, g_level, _ = subsystem_terms(np.zeros((1, 12)), self.params)
        self.g_level = g_level[0]
        self.q = gn.q_factor * self.g_level
        self.feedforward = gn.feedforward == "nominal"
        self._has_rotors = self.params.has_rotors
        # Fail at construction, not mid-run, on bad memory options (TypeError names them).
        self._make_pair(1)
        self.net.initial_weights(gn.V0, 1, 4, "V0")
        self.net.initial_weights(gn.W0, 1, 4, "W0")

    def _make_pair(self, batch, n=4):
        gn = self.gains
        return FractionalPair(gn.sigma, self.dt, (batch, n), memory=gn.memory,
                              caputo=bool(gn.caputo), **gn.memory_options)

    def init(self, batch: int) -> ControllerState:
        """Zero (or configured) weights, empty fractional memory, zero previous command."""
        gn = self.gains
        return ControllerState(
            V=self.net.initial_weights(gn.V0, batch, 4, "V0"),
            W=self.net.initial_weights(gn.W0, batch, 4, "W0"),
            frac_z=self._make_pair(batch, 1),
            frac_att=self._make_pair(batch, 3),
            u_prev=np.zeros((batch, 4)),
            u_now=np.zeros((batch, 4)),
            terms=None,
        )

    def config(self) -> dict:
        out = super().config()
        out["network"] = self.net.config()
        out["unused_paper_gains"] = {k: list(v) for k, v in PAPER_UNUSED_GAINS.items()}
        out["q"] = self.q.tolist()
        return out

    # -- nominal model and estimates -----------------------------------------------------
    def _omega_r(self, state):
        """Ω_r of the previous step's command through the nominal mixer (SPEC §7)."""
        if not self._has_rotors:
            return None
        w = np.sqrt(np.maximum(unmix(state.u_prev, self.params), 0.0))
        return rotor_spin(w)

    def _nominal(self, t, x, state):
        """Nominal ``(F0, ĝ0)``, each ``(B, 4)``, from :func:`subsystem_terms`; cached per step."""
        cached = state.terms
        if cached is not None and cached[0] == t and cached[1] is x:
            return cached[2], cached[3]
        omega_r = self._omega_r(state) if self.feedforward else None
        F0, g0, _ = subsystem_terms(x, self.params, omega_r)
        state.terms = (t, x, F0, g0)
        return F0, g0

    def _estimates(self, t, x, sl, zeta, state):
        """``(F̂, ĝ)`` of eq. (21), (22) for the channels ``sl``, each ``(B, n)``.

        Parameters
        ----------
        t : float
        x : ndarray, shape (B, 12)
        sl : slice
            Channels of ``[z, φ, θ, ψ]`` (``slice(0, 1)`` or ``slice(1, 4)``).
        zeta : ndarray, shape (B, n, m)
            ζ(X) of these channels.
        state : ControllerState

        Override to plug in other estimates (an oracle in the tests).
        """
        F0, g0 = self._nominal(t, x, state)
        F_hat = self.net.output(state.V[:, sl], zeta)
        if self.feedforward:
            F_hat += F0[:, sl]
        g_hat = g0[:, sl] + self.net.output(state.W[:, sl], zeta)
        np.maximum(g_hat, self.q[sl], out=g_hat)
        return F_hat, g_hat

    # -- the law ---------------------------------------------------------------------------
    def _law(self, t, x, ref: Track, sl: slice, frac: FractionalPair, state):
        """Eq. (16), (19), (26) on the channels ``sl``; returns u, shape ``(B, n)``."""
        i0, i1 = sl.start, sl.stop
        e = x[:, 2 + i0:2 + i1] - ref.r
        if i1 == 4:  # yaw error wraps (SPEC §7)
            e[:, -1] = wrap_angle(e[:, -1])
        de = x[:, 8 + i0:8 + i1] - ref.dr
        integral, derivative = frac.step(e)
        lam, Lam = self.lam[sl], self.Lam[sl]
        S = de + lam * e + Lam * integral
        X = np.stack((e, de), axis=-1)
        zeta = self.net.activations(X)
        F_hat, g_hat = self._estimates(t, x, sl, zeta, state)
        u = (ref.ddr - F_hat - lam * de - Lam * derivative - self.eta[sl] * S) / g_hat
        # (26), forward Euler; the Ŵ law uses this step's u. V, W slices are views.
        self.net.adapt(state.V[:, sl], S, zeta, self.xi1[sl], self.mu[sl], self.dt)
        self.net.adapt(state.W[:, sl], S * u, zeta, self.xi2[sl], self.mu[sl], self.dt)
        sig = state.signals
        if sl.start == 0 or "S" not in sig:
            batch = x.shape[0]
            for name in _SIGNALS:
                sig[name] = np.empty((batch, 4))
        for name, val in zip(_SIGNALS, (e, de, S, F_hat, g_hat, integral, derivative)):
            sig[name][:, sl] = val
        return u

    def thrust(self, t, x, ref: Track, state: ControllerState):
        """Altitude channel (SPEC §4 step 1, §7): u1, shape ``(B,)``, N."""
        u = self._law(t, x, ref, _Z, state.frac_z, state)[:, 0]
        state.u_now[:, 0] = u
        return u, state

    def moments(self, t, x, ref: Track, state: ControllerState):
        """Attitude channels (SPEC §4 step 6, §7): ``[u2, u3, u4]``, shape ``(B, 3)``."""
        u = self._law(t, x, ref, _ATT, state.frac_att, state)
        state.u_now[:, 1:] = u
        state.u_prev, state.u_now = state.u_now, state.u_prev
        state.terms = None
        return u, state
