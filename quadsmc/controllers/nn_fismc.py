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
the order-σ GL sum, see :class:`quadsmc.controllers.fractional.FractionalPair`).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
from numba import njit

from quadsmc.controllers.fractional import (MEMORY_MODES, FractionalPair, _backward_difference,
                                            _oustaloup_step, oustaloup_records)
from quadsmc.model.plant import (_rhs_row, _unmix_row, level_input_gains, rotor_spin,
                                 rotor_spin_row, thrust_gain_row, unmix)
from quadsmc.controllers._member import check_members, member_gain
from quadsmc.controllers.antiwindup import (SaturationMemory, check_anti_windup, deepens,
                                            saturation_rows)
from quadsmc.controllers.compiled import CompiledLaw
from quadsmc.controllers.base import AttitudeController, ControllerState, Gains, Track
from quadsmc.controllers.errors import tracking_error_row, tracking_errors
from quadsmc.controllers.guards import floor_row, input_gain_floor
from quadsmc.controllers.rbf import PAPER_CENTERS, PAPER_WIDTH, RBFNetwork, rbf_activations_row, rbf_adapt_row, \
    rbf_output_row
from quadsmc.model.autogains import _nn_fismc
from quadsmc.controllers.facts import register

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
#: Per-member gains of :class:`NNFISMC`, in the row order of its packed gain array
#: (q_factor enters as the floor q = q_factor · ĝ0 per channel).
MEMBER_GAINS = ("lam", "Lam", "eta", "xi1", "xi2", "mu", "q_factor")


@njit(cache=True, nogil=True)
def _fismc_law(ch0, x, e, de, integral, derivative, ddr, G, g_level, P, omega_r, feedforward,
               V, W, centers, neg_inv_w, dt, F_ext, g_ext, use_ext, sat_dir, u, u_now, sig, fc):
    """The NN-FISMC law of SPEC §7 for every member and the channels ``ch0 …`` (compiled).

    Per member b and channel i of ``[z, φ, θ, ψ]`` (i = ch0 + column), with e, ė and the
    fractional pair ``integral`` = D^(σ−1) e, ``derivative`` = D^σ e given, X = [e, ė]:

    - S = ė + λ e + Λ D^(σ−1) e                                        (16), §13.6
    - F̂ = V̂ᵀ ζ(X), plus the nominal drift F0 when ``feedforward``      (21)
      (F0 from :func:`quadsmc.model.plant._rhs_row` with zero input and disturbance, as
      :func:`quadsmc.model.plant.subsystem_terms` does, Ω_r = ``omega_r``)
    - ĝ = max(ĝ0 + Ŵᵀ ζ(X), q), ĝ0 the nominal input gain of SPEC §3
      (cos φ cos θ / m0 for z, the constants ``g_level`` otherwise)   (22), Remark 1
    - or F̂, ĝ = ``F_ext``, ``g_ext`` when ``use_ext`` (an oracle: no floor)
    - u = [−F̂ + ÿ_d − λ ė − Λ D^σ e − η S] / ĝ                          (19)
    - V̂ ← V̂ + dt ξ1 (S ζ − μ V̂),  Ŵ ← Ŵ + dt ξ2 (S ζ u − μ Ŵ)           (26), forward Euler,
      in place; the Ŵ law uses this step's u. Conditional anti-windup (SPEC §14.2): both
      increments move u along −S, so where ``sat_dir`` (B, 4), the last step's saturation
      direction, has the sign of −S, the driving signal is zeroed (the leakage stays).

    Shapes: ``x`` (B, 12); ``e, de, integral, derivative`` (B, n); ``ddr`` (B or 1, n);
    ``G`` (B or 1, 7, 4) gains in the order :data:`MEMBER_GAINS` (q_factor row already
    multiplied by ``g_level``, i.e. q); ``P`` (1, 13) packed nominal parameters;
    ``omega_r`` (B or 1,); ``V, W`` (B, 4, m), updated in place; ``F_ext, g_ext`` (B, n).
    Outputs: ``u`` (B, n), ``u_now`` (B, 4) columns ch0 … written, and the signals in the
    order of ``_SIGNALS``, four columns each (channels ch0 … written) from column ``fc`` of
    ``sig`` (B, ·).
    """
    B, n = e.shape
    m = centers.shape[1]
    zeta = np.empty(m)
    X = np.empty(2)
    drift = np.empty(12)
    u0 = np.zeros(4)
    d0 = np.zeros(6)
    m0 = P[0, 0]
    for b in range(B):
        gb = G[b if G.shape[0] > 1 else 0]
        rb = b if ddr.shape[0] > 1 else 0
        if feedforward:
            _rhs_row(drift, x[b], u0, omega_r[b if omega_r.shape[0] > 1 else 0], d0, P[0])
        for col in range(n):
            i = ch0 + col
            lam, Lam, eta = gb[0, i], gb[1, i], gb[2, i]
            xi1, xi2, mu, q = gb[3, i], gb[4, i], gb[5, i], gb[6, i]
            ei, dei = e[b, col], de[b, col]
            S = dei + lam * ei + Lam * integral[b, col]
            X[0] = ei
            X[1] = dei
            rbf_activations_row(X, centers, neg_inv_w, zeta)
            if use_ext:
                F_hat = F_ext[b, col]
                g_hat = g_ext[b, col]
            else:
                F_hat = rbf_output_row(V[b, i], zeta)
                if feedforward:
                    F_hat += drift[8 + i]
                g0 = thrust_gain_row(x[b, 3], x[b, 4], m0) if i == 0 else g_level[i]
                g_hat = floor_row(g0 + rbf_output_row(W[b, i], zeta), q)
            ui = (ddr[rb, col] - F_hat - lam * dei - Lam * derivative[b, col] - eta * S) / g_hat
            u[b, col] = ui
            u_now[b, i] = ui
            drive = 0.0 if sat_dir[b, i] * S < 0.0 else S
            rbf_adapt_row(V[b, i], zeta, drive, xi1, mu, dt)
            rbf_adapt_row(W[b, i], zeta, drive * ui, xi2, mu, dt)
            sig[b, fc + i] = ei
            sig[b, fc + 4 + i] = dei
            sig[b, fc + 8 + i] = S
            sig[b, fc + 12 + i] = F_hat
            sig[b, fc + 16 + i] = g_hat
            sig[b, fc + 20 + i] = integral[b, col]
            sig[b, fc + 24 + i] = derivative[b, col]


class FISMCRecord(NamedTuple):
    """NN-FISMC's gains record for the compiled loop: the law's constants and the Oustaloup
    realization of D^(σ−1) (:mod:`quadsmc.controllers.fractional`)."""

    G: np.ndarray
    g_level: np.ndarray
    P: np.ndarray
    feedforward: bool
    centers: np.ndarray
    neg_inv_w: np.ndarray
    dt: float
    anti_windup: bool
    has_filter: bool
    c: np.ndarray
    rho: np.ndarray
    direct: float
    m: int
    frac_dt: float
    has_rotors: bool
    kc: np.ndarray
    no_ext: np.ndarray
    per_member = ("G",)


class FISMCState(NamedTuple):
    """NN-FISMC's state record: the weights, the fractional memory of z and of the attitude
    (branch states, integer stages, previous integral), the previous and current commands
    and the saturation memory."""

    V: np.ndarray
    W: np.ndarray
    z_s: np.ndarray
    z_int: np.ndarray
    z_prev: np.ndarray
    att_s: np.ndarray
    att_int: np.ndarray
    att_prev: np.ndarray
    u_prev: np.ndarray
    u_now: np.ndarray
    sat_dir: np.ndarray
    excess: np.ndarray


@njit(cache=True, nogil=True)
def _fismc_channels(ch0, x, rr, rdr, rddr, g, s, u, fsig, fc):
    """:meth:`NNFISMC._law` on channels ``ch0 … ch0 + n`` (n = ``u.shape[1]``): errors, the
    conditional anti-windup of the fractional input, the fractional pair, Ω_r, the law."""
    B, n = u.shape
    e = np.empty((B, n))
    de = np.empty((B, n))
    e_in = np.empty(B * n)
    aw = g.anti_windup
    for b in range(B):
        rb = b if rr.shape[0] > 1 else 0
        drb = b if rdr.shape[0] > 1 else 0
        xb = x[b]
        for col in range(n):
            i = ch0 + col
            e[b, col], de[b, col] = tracking_error_row(xb, 2 + i, rr[rb, col], rdr[drb, col])
            ev = e[b, col]  # conditional anti-windup: no input where it deepens saturation
            e_in[b * n + col] = 0.0 if aw and s.sat_dir[b, i] * (-ev) > 0.0 else ev
    integral = np.empty((B, n))
    derivative = np.empty((B, n))
    nb = g.c.shape[0] if g.has_filter else 0
    if ch0 == 0:
        fs, fi, fp = s.z_s, s.z_int, s.z_prev
    else:
        fs, fi, fp = s.att_s, s.att_int, s.att_prev
    y = integral.reshape(-1)
    _oustaloup_step(fs.reshape(B * n, nb), g.c, g.rho, g.direct, g.has_filter, g.m,
                    g.frac_dt, fi.reshape(B * n, abs(g.m)), e_in, y)
    _backward_difference(y, fp.reshape(-1), g.frac_dt, derivative.reshape(-1))
    if g.feedforward and g.has_rotors:
        omega_r = np.empty(B)
        w2 = np.empty(4)
        for b in range(B):
            _unmix_row(w2, s.u_prev[b], g.kc[0], g.kc[1])
            for j in range(4):
                w2[j] = np.sqrt(w2[j] if not w2[j] < 0.0 else 0.0)
            omega_r[b] = rotor_spin_row(w2)
    else:
        omega_r = np.zeros(1)
    _fismc_law(ch0, x, e, de, integral, derivative, rddr, g.G, g.g_level, g.P, omega_r,
               g.feedforward, s.V, s.W, g.centers, g.neg_inv_w, g.dt, g.no_ext, g.no_ext,
               np.bool_(False), s.sat_dir, u, s.u_now, fsig, fc)


@njit(cache=True, nogil=True)
def _fismc_thrust(t, x, r, dr, ddr, g, s, u1, fsig, bsig, fc, bc):
    _fismc_channels(np.int64(0), x, r, dr, ddr, g, s, u1, fsig, fc)


@njit(cache=True, nogil=True)
def _fismc_moments(t, x, r, dr, ddr, g, s, u234, fsig, bsig, fc, bc):
    _fismc_channels(np.int64(1), x, r, dr, ddr, g, s, u234, fsig, fc)
    for b in range(x.shape[0]):  # NNFISMC.moments: this command becomes the previous one
        for i in range(4):
            tmp = s.u_prev[b, i]
            s.u_prev[b, i] = s.u_now[b, i]
            s.u_now[b, i] = tmp


@njit(cache=True, nogil=True)
def _fismc_applied(g, s, u_cmd, u_applied):
    if g.anti_windup:
        saturation_rows(u_cmd, u_applied, s.sat_dir, s.excess)


@dataclasses.dataclass(frozen=True)
class NNFISMCGains(Gains):
    """Gains and options of :class:`NNFISMC` (SPEC §7); defaults are the paper's (§IV).

    The numeric gains λ, Λ, η, ξ1, ξ2, μ and q_factor are each a number, one number per
    channel ``[z, φ, θ, ψ]``, or one row per batch member, shape ``(B, 4)`` or ``(B, 1)``
    (see :mod:`quadsmc.controllers._member`): member b then runs with row b. σ and the
    memory options are shared by all members (one fractional operator serves the batch).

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
    q_factor : float or sequence of 4
        Remark 1 floor: ĝ ≥ q = q_factor · ĝ0 (default 0.1). For z the level value
        ĝ0 = 1/m0 is used, so q is a constant on every channel.
    feedforward : {"none", "nominal"}
        ``"none"`` (the paper's): F̂ is the network alone. ``"nominal"``: F̂ = F0 + V̂ᵀζ with F0
        the nominal drift (gravity, nominal Coriolis, drag and gyroscopic term, Ω_r from the
        previous step's command through the nominal mixer).
    anti_windup : {"off", "conditional"}
        SPEC §14.2: ``conditional`` stops the fractional integral's input e and the weight
        laws' drive S where they would deepen the last step's saturation (default ``off``, the
        paper's; scenarios in ``rotors`` mode and on RotorPy switch it on).
    caputo : bool
        False (default): Riemann–Liouville; True: the operators act on e − e(0) (Caputo).
    memory : {"full", "window", "oustaloup"}
        Fractional memory mode (:class:`quadsmc.controllers.fractional.FractionalOperator`); default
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
    q_factor: float | tuple = 0.1
    feedforward: str = "none"
    anti_windup: str = "off"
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
        check_anti_windup(self.anti_windup, ("off", "conditional"), "nn-fismc")
        if self.memory not in MEMORY_MODES:
            raise ValueError(f"gain memory = {self.memory!r}: expected one of "
                             f"{', '.join(MEMORY_MODES)}")
        if not isinstance(self.caputo, (bool, np.bool_)):
            raise ValueError(f"gain caputo = {self.caputo!r}: expected true or false")
        if not isinstance(self.memory_options, dict):
            raise ValueError(f"gain memory_options = {self.memory_options!r}: expected a table")


@register("nn-fismc", "attitude")
class NNFISMC(SaturationMemory, AttitudeController):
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
    The law is one compiled kernel, :func:`_fismc_law`, looping over members and channels
    (activations, estimates, guarded ĝ, control, weight updates); every numeric gain may carry
    one row per member (``member_gains = True``), so a population of gain sets is one batch.

    Estimate hook: :meth:`_estimates` returns ``None`` (use the networks) or ``(F̂, ĝ)`` for a
    channel subset; a subclass can override it (e.g. with the true plant's F and g, an oracle)
    without touching the law.

    Logged signals (each ``(B, 4)`` over ``[z, φ, θ, ψ]``): ``e``, ``de``, ``S``, ``F_hat``,
    ``g_hat`` (after the floor), ``frac_int`` = D^(σ−1) e, ``frac_der`` = D^σ e.

    Without feedforward and with F̂ starting at zero (the paper's design), gravity on the z
    channel is fought only by ηS, the fractional integral inside S and the (slow) network: the
    altitude error is not small at first. See ``docs/controllers.md``.

    Examples
    --------
    >>> import numpy as np
    >>> from quadsmc.model.vehicles import preset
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
    auto_rule = staticmethod(_nn_fismc)
    tunable = ("lam", "Lam", "eta", "xi1", "xi2")
    display_name = "NN-FISMC"
    color = "#d62728"
    Gains = NNFISMCGains
    member_gains = True
    anti_windup_scheme = "conditional"
    compiled = CompiledLaw(thrust=_fismc_thrust, moments=_fismc_moments, applied=_fismc_applied,
                           signals=tuple((n, False, 4) for n in _SIGNALS))

    def _setup(self):
        gn = self.gains
        self.g_arr = {n: member_gain(getattr(gn, n), 4, n) for n in MEMBER_GAINS}
        self.net = RBFNetwork(gn.centers, gn.widths, n_inputs=2)
        # Level input gains [1/m0, l/Ix, l/Iy, 1/Iz] from the nominal model; q = q_factor·ĝ0.
        self.g_level = level_input_gains(self.params)
        self.q = input_gain_floor(self.g_arr["q_factor"], self.params)  # (1 or B, 4)
        rows = max(v.shape[0] for v in self.g_arr.values())
        packed = {**self.g_arr, "q_factor": self.q}
        # Packed for the kernel: (1 or B, 7, 4), C order.
        self._G = np.ascontiguousarray(np.stack(
            [np.broadcast_to(packed[n], (rows, 4)) for n in MEMBER_GAINS], axis=1))
        self.feedforward = gn.feedforward == "nominal"
        self._has_rotors = self.params.has_rotors
        self._P = np.ascontiguousarray(self.params.packed[:1])
        self._zero1 = np.zeros(1)
        self._no_ext = np.zeros((1, 4))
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
        check_members(batch, self.g_arr, self.name)
        gn = self.gains
        return ControllerState(
            V=self.net.initial_weights(gn.V0, batch, 4, "V0"),
            W=self.net.initial_weights(gn.W0, batch, 4, "W0"),
            frac_z=self._make_pair(batch, 1),
            frac_att=self._make_pair(batch, 3),
            u_prev=np.zeros((batch, 4)),
            u_now=np.zeros((batch, 4)),
            sig_buf=None,
            sat_dir=np.zeros((batch, 4)),
            excess=np.zeros((batch, 4)),
        )


    def compiled_records(self, state, batch):
        """The records of the compiled loop over ``state``'s arrays; ``None`` unless the
        fractional memory is ``oustaloup`` without Caputo (the modes with a compiled kernel)."""
        z, a = oustaloup_records(state.frac_z, batch), oustaloup_records(state.frac_att, batch)
        if z is None or a is None:
            return None
        f = np.ascontiguousarray
        kc = (np.array([float(self.params.Kp), float(self.params.Cd)]) if self._has_rotors
              else np.zeros(2))
        gains = FISMCRecord(self._G, f(self.g_level), self._P, bool(self.feedforward),
                            f(self.net.centers), f(self.net._neg_inv_w), float(self.dt),
                            self.gains.anti_windup != "off", z.has_filter, z.c, z.rho,
                            z.direct, z.m, z.dt, bool(self._has_rotors), kc, self._no_ext)
        st = FISMCState(state.V, state.W, z.s, z.integer_state, z.prev, a.s, a.integer_state,
                        a.prev, state.u_prev, state.u_now, state.sat_dir, state.excess)
        return gains, st

    def config(self) -> dict:
        out = super().config()
        out["network"] = self.net.config()
        out["unused_paper_gains"] = {k: list(v) for k, v in PAPER_UNUSED_GAINS.items()}
        q = self.q[0] if self.q.shape[0] == 1 else self.q
        out["q"] = q.tolist()
        return out

    # -- estimates -------------------------------------------------------------------------
    def estimates(self) -> dict[str, str]:
        """F̂ targets the true drift F, ĝ the true input gain g (SPEC §14.3)."""
        return {"truth.F": "F_hat", "truth.g": "g_hat"}

    def _omega_r(self, state):
        """Ω_r of the previous step's command through the nominal mixer (SPEC §7), (B,)."""
        if not self._has_rotors:
            return self._zero1
        w = np.sqrt(np.maximum(unmix(state.u_prev, self.params), 0.0))
        return rotor_spin(w)

    def _estimates(self, t, x, sl, state):
        """Estimate hook: ``None`` (the default) uses the networks, eq. (21), (22).

        Parameters
        ----------
        t : float
        x : ndarray, shape (B, 12)
        sl : slice
            Channels of ``[z, φ, θ, ψ]`` (``slice(0, 1)`` or ``slice(1, 4)``).
        state : ControllerState

        Override to return other estimates ``(F̂, ĝ)``, each ``(B, n)`` for the channels ``sl``
        (an oracle in the tests); they are used as given (no floor) and the weights still adapt.
        """
        return None

    # -- the law ---------------------------------------------------------------------------
    def _law(self, t, x, ref: Track, sl: slice, frac: FractionalPair, state):
        """Eq. (16), (19), (21), (22), (26) on the channels ``sl`` (:func:`_fismc_law`);
        returns u, shape ``(B, n)``."""
        i0, i1 = sl.start, sl.stop
        batch = x.shape[0]
        e, de = tracking_errors(x, 2 + i0, ref.r, ref.dr)  # yaw wrapped (SPEC §7)
        if self.gains.anti_windup != "off":
            # Integrating e moves u along −e (through −ηΛ D^(σ−1)e and −Λ D^σ e).
            e_in = np.where(deepens(state.sat_dir[:, sl], -e), 0.0, e)
            integral, derivative = frac.step(e_in)
        else:
            integral, derivative = frac.step(e)
        ext = self._estimates(t, x, sl, state)
        F_ext, g_ext = (self._no_ext, self._no_ext) if ext is None else ext
        omega_r = self._omega_r(state) if self.feedforward else self._zero1
        sig = state.signals
        if i0 == 0 or "S" not in sig:
            buf = np.empty((batch, 4 * len(_SIGNALS)))
            for k, name in enumerate(_SIGNALS):
                sig[name] = buf[:, 4 * k:4 * k + 4]
            state.sig_buf = buf
        u = np.empty((batch, i1 - i0))
        f = np.ascontiguousarray
        _fismc_law(i0, f(x, dtype=float), e, de, integral, derivative, f(ref.ddr, dtype=float),
                   self._G, self.g_level, self._P, f(omega_r, dtype=float), self.feedforward,
                   state.V, state.W, self.net.centers, self.net._neg_inv_w, self.dt,
                   f(F_ext, dtype=float), f(g_ext, dtype=float), ext is not None,
                   state.sat_dir, u, state.u_now, state.sig_buf, 0)
        return u

    def thrust(self, t, x, ref: Track, state: ControllerState):
        """Altitude channel (SPEC §4 step 1, §7): u1, shape ``(B,)``, N."""
        u = self._law(t, x, ref, _Z, state.frac_z, state)[:, 0]
        return u, state

    def moments(self, t, x, ref: Track, state: ControllerState):
        """Attitude channels (SPEC §4 step 6, §7): ``[u2, u3, u4]``, shape ``(B, 3)``."""
        u = self._law(t, x, ref, _ATT, state.frac_att, state)
        state.u_prev, state.u_now = state.u_now, state.u_prev
        return u, state
