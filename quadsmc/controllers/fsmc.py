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

The law is one compiled kernel, :func:`_fsmc_law`, looping over members and channels; the
Python path and the compiled simulation loop (:mod:`quadsmc.controllers.compiled`, with the
fractional memory ``oustaloup`` without Caputo) both run it.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
from numba import njit

from quadsmc.controllers.fractional import (MEMORY_MODES, FractionalOperator, _oustaloup_step,
                                            oustaloup_records)
from quadsmc.model.plant import _rhs_row, level_input_gains, thrust_gain_row
from quadsmc.controllers._member import check_members, member_gain
from quadsmc.controllers.compiled import CompiledLaw
from quadsmc.controllers.errors import tracking_error_row
from quadsmc.controllers.guards import floor_row, input_gain_floor
from quadsmc.controllers.base import ChannelAttitudeController, ControllerState, Gains, Track
from quadsmc.controllers.nn_fismc import DEFAULT_MEMORY
from quadsmc.model.autogains import _fsmc
from quadsmc.controllers.facts import register

__all__ = ["FSMC", "FSMCGains", "sat"]

_SIGNALS = ("e", "de", "S", "frac_der")
#: Per-member gains of :class:`FSMC`, in the row order of its packed gain array.
MEMBER_GAINS = ("lam", "Lam", "eta", "k", "phi")


def sat(s):
    """Saturation ``clip(s, −1, 1)``: the boundary-layer replacement of sign(s)."""
    return np.clip(s, -1.0, 1.0)


@njit(cache=True, nogil=True)
def _sat_row(s):
    """:func:`sat` of one number (a NaN stays NaN, as ``np.clip``)."""
    return 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)


@njit(cache=True, nogil=True)
def _fsmc_law(ch0, x, e, de, frac, ddr, G, P, g_level, q, dt, prev, started, u, sig, fc):
    """The FSMC law of SPEC §9 for every member and the channels ``ch0 …`` (compiled).

    Per member b and channel i of ``[z, φ, θ, ψ]`` (i = ch0 + column), with e, ė and
    ``frac`` = D^σ e given:

    - D^(1+σ) e = (D^σ e − D^σ e_prev) / dt, the backward difference of the D^σ e sequence,
      0 at the member's first step (``started`` False): the RL D^σ of an initial offset jumps
      from 0 to e_0 dt^(−σ), and differencing that jump would command one step of
      ~Λ e_0 dt^(−1−σ); ``prev`` (B, n) then takes D^σ e, ``started`` becomes True;
    - S = ė + λ e + Λ D^σ e;
    - u = [−F0 + ÿ_d − λ ė − Λ D^(1+σ) e − η S − k sat(S/ϕ)] / g0, F0 the nominal drift
      (:func:`quadsmc.model.plant._rhs_row` with zero input, disturbance and Ω_r, as
      :func:`quadsmc.model.plant.subsystem_terms`), g0 the nominal input gain of SPEC §3
      (cos φ cos θ / m0 floored at ``q`` for z, the constants ``g_level`` otherwise).

    Shapes: ``x`` (B, 12); ``e, de, frac`` (B, n); ``ddr`` (B or 1, n); ``G`` (B or 1, 5, 4)
    gains in the order :data:`MEMBER_GAINS`; ``P`` (1, 13) packed nominal parameters;
    ``started`` (B,). Outputs: ``u`` (B, n) and the signals in the order of ``_SIGNALS``,
    four columns each (channels ch0 … written) from column ``fc`` of ``sig`` (B, ·).
    """
    B, n = e.shape
    drift = np.empty(12)
    u0 = np.zeros(4)
    d0 = np.zeros(6)
    m0 = P[0, 0]
    for b in range(B):
        gb = G[b if G.shape[0] > 1 else 0]
        rb = b if ddr.shape[0] > 1 else 0
        _rhs_row(drift, x[b], u0, 0.0, d0, P[0])
        first = not started[b]
        for col in range(n):
            i = ch0 + col
            lam, Lam, eta, k, phi = gb[0, i], gb[1, i], gb[2, i], gb[3, i], gb[4, i]
            ei, dei, fi = e[b, col], de[b, col], frac[b, col]
            frac_dot = 0.0 if first else (fi - prev[b, col]) / dt
            prev[b, col] = fi
            S = dei + lam * ei + Lam * fi
            g = floor_row(thrust_gain_row(x[b, 3], x[b, 4], m0), q) if i == 0 else g_level[i]
            u[b, col] = (-drift[8 + i] + ddr[rb, col] - lam * dei - Lam * frac_dot - eta * S
                         - k * _sat_row(S / phi)) / g
            sig[b, fc + i] = ei
            sig[b, fc + 4 + i] = dei
            sig[b, fc + 8 + i] = S
            sig[b, fc + 12 + i] = fi
        started[b] = True


class FSMCRecord(NamedTuple):
    """FSMC's gains record for the compiled loop: the law's constants and the Oustaloup
    realization of D^σ (:mod:`quadsmc.controllers.fractional`)."""

    G: np.ndarray
    P: np.ndarray
    g_level: np.ndarray
    q: float
    dt: float
    has_filter: bool
    c: np.ndarray
    rho: np.ndarray
    direct: float
    m: int
    frac_dt: float
    per_member = ("G",)


class FSMCState(NamedTuple):
    """FSMC's state record: per channel group (z, attitude) the Oustaloup memory (branch
    states, integer stages), the previous D^σ e and whether the first step is done."""

    z_s: np.ndarray
    z_int: np.ndarray
    z_prev: np.ndarray
    z_started: np.ndarray
    att_s: np.ndarray
    att_int: np.ndarray
    att_prev: np.ndarray
    att_started: np.ndarray


@njit(cache=True, nogil=True)
def _fsmc_channels(ch0, x, rr, rdr, rddr, g, s, u, fsig, fc):
    """:meth:`FSMC._law` on channels ``ch0 … ch0 + n`` (n = ``u.shape[1]``) with Oustaloup
    memory: the errors, D^σ e, then :func:`_fsmc_law`."""
    B, n = u.shape
    e = np.empty((B, n))
    de = np.empty((B, n))
    for b in range(B):
        rb = b if rr.shape[0] > 1 else 0
        drb = b if rdr.shape[0] > 1 else 0
        for col in range(n):
            e[b, col], de[b, col] = tracking_error_row(x[b], 2 + ch0 + col, rr[rb, col],
                                                       rdr[drb, col])
    if ch0 == 0:
        fs, fi, fp, started = s.z_s, s.z_int, s.z_prev, s.z_started
    else:
        fs, fi, fp, started = s.att_s, s.att_int, s.att_prev, s.att_started
    frac = np.empty((B, n))
    nb = g.c.shape[0] if g.has_filter else 0
    _oustaloup_step(fs.reshape(B * n, nb), g.c, g.rho, g.direct, g.has_filter, g.m, g.frac_dt,
                    fi.reshape(B * n, abs(g.m)), e.reshape(-1), frac.reshape(-1))
    _fsmc_law(ch0, x, e, de, frac, rddr, g.G, g.P, g.g_level, g.q, g.dt, fp, started, u,
              fsig, fc)


@njit(cache=True, nogil=True)
def _fsmc_thrust(t, x, r, dr, ddr, g, s, u1, fsig, bsig, fc, bc):
    _fsmc_channels(np.int64(0), x, r, dr, ddr, g, s, u1, fsig, fc)


@njit(cache=True, nogil=True)
def _fsmc_moments(t, x, r, dr, ddr, g, s, u234, fsig, bsig, fc, bc):
    _fsmc_channels(np.int64(1), x, r, dr, ddr, g, s, u234, fsig, fc)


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


@register("fsmc", "attitude")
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
    The law is :func:`_fsmc_law` (compiled); every numeric gain may carry one row per member
    (``member_gains = True``). D^σ e comes from the fractional operator of the state (any
    memory mode on the Python path; the compiled loop covers ``oustaloup`` without Caputo).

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
    auto_rule = staticmethod(_fsmc)
    tunable = ("lam", "Lam", "eta", "k")
    display_name = "FSMC"
    color = "#1f77b4"
    Gains = FSMCGains
    member_gains = True
    compiled = CompiledLaw(thrust=_fsmc_thrust, moments=_fsmc_moments,
                           signals=tuple((n, False, 4) for n in _SIGNALS))

    def _setup(self):
        gn = self.gains
        self.g_arr = {n: member_gain(getattr(gn, n), 4, n) for n in MEMBER_GAINS}
        rows = max(a.shape[0] for a in self.g_arr.values())
        for n, a in self.g_arr.items():
            if a.shape[0] not in (1, rows):
                raise ValueError(f"controller {self.name!r}: gain {n} has {a.shape[0]} rows; "
                                 f"expected 1 or {rows} (one per batch member, as the others)")
        # Packed for the kernel: (1 or B, 5, 4), C order.
        self._G = np.ascontiguousarray(np.stack(
            [np.broadcast_to(self.g_arr[n], (rows, 4)) for n in MEMBER_GAINS], axis=1))
        self.q = float(input_gain_floor(gn.q_factor, self.params)[0])
        self._P = np.ascontiguousarray(self.params.packed[:1])
        self._g_level = np.ascontiguousarray(level_input_gains(self.params), dtype=float)
        FractionalOperator(gn.sigma, self.dt, (1, 1), memory=gn.memory, caputo=bool(gn.caputo),
                           **gn.memory_options)  # fail at construction on bad options

    def _operator(self, batch, n):
        gn = self.gains
        return FractionalOperator(gn.sigma, self.dt, (batch, n), memory=gn.memory,
                                  caputo=bool(gn.caputo), **gn.memory_options)

    def init(self, batch: int) -> ControllerState:
        """Empty fractional memory; the first backward difference is taken as 0."""
        check_members(batch, self.g_arr, self.name)
        return ControllerState(
            z=ControllerState(frac=self._operator(batch, 1), prev=np.zeros((batch, 1)),
                              started=np.zeros(batch, bool)),
            att=ControllerState(frac=self._operator(batch, 3), prev=np.zeros((batch, 3)),
                                started=np.zeros(batch, bool)),
            sig_buf=None)

    def compiled_records(self, state, batch):
        """The records of the compiled loop over ``state``'s arrays; ``None`` unless the
        fractional memory is ``oustaloup`` without Caputo (the mode with a compiled kernel)."""
        z, a = oustaloup_records(state.z.frac, batch), oustaloup_records(state.att.frac, batch)
        if z is None or a is None:
            return None
        gains = FSMCRecord(self._G, self._P, self._g_level, self.q, float(self.dt),
                           z.has_filter, z.c, z.rho, z.direct, z.m, z.dt)
        st = FSMCState(z.s, z.integer_state, state.z.prev, state.z.started, a.s,
                       a.integer_state, state.att.prev, state.att.started)
        return gains, st

    def _law(self, t, x, ref: Track, sl: slice, sub, state):
        """SPEC §9 on the channels ``sl`` by :func:`_fsmc_law` (compiled); returns u, shape
        ``(B, n)``."""
        batch = x.shape[0]
        e, de = self._errors(x, ref, sl)
        frac = sub.frac.step(e)
        sig = state.signals
        if sl.start == 0 or "S" not in sig:
            state.sig_buf = np.full((batch, 4 * len(_SIGNALS)), np.nan)
            for k, name in enumerate(_SIGNALS):
                sig[name] = state.sig_buf[:, 4 * k:4 * k + 4]
        u = np.empty((batch, sl.stop - sl.start))
        f = np.ascontiguousarray
        _fsmc_law(sl.start, f(x, dtype=float), e, de, frac, f(ref.ddr, dtype=float), self._G,
                  self._P, self._g_level, self.q, self.dt, sub.prev, sub.started, u,
                  state.sig_buf, 0)
        return u
