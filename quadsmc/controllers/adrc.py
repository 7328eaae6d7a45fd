"""Linear ADRC (Gao 2003) with Han's extended state observer, SPEC §14.4.

Per channel, the plant is taken as ÿ = f + b0 u with b0 the nominal input gain (g_i,0 of
SPEC §3 on ``[z, φ, θ, ψ]``; u1/m0 on ``[x, y]``) and f the *total disturbance*, everything
else. An extended state observer (bandwidth ω_o, triple pole at −ω_o) estimates
z = [y, ẏ, f] from the measured output y alone, and the control cancels z3 and closes a PD
with a double pole at −ω_c::

    ż1 = z2 + 3ω_o (y − z1)
    ż2 = z3 + b0 u + 3ω_o² (y − z1)
    ż3 = ω_o³ (y − z1)
    u  = [ ω_c² (r − z1) + 2ω_c (ṙ − z2) + r̈ − z3 ] / b0

**Discretization: exact zero-order hold.** Between control steps the observer is the linear
system ż = Ā z + B̄ [b0 u, y] with Ā = A − L C; with b0 u and y held over the step,
``z_{k+1} = Φ z_k + Γ [b0 u_k, y_k]``, ``Φ = e^{Ā dt}``, ``Γ = ∫₀^dt e^{Ā s} ds B̄``, computed
once per gain set (:func:`eso_matrices`). So the observer's own poles are exactly e^{−ω_o dt}
at any ω_o dt (forward Euler would leave the unit circle at ω_o dt ≥ 2). u_k is computed from
z_k (the estimate before y_k is used), then the observer advances with u_k and y_k.

**What the observer knows of the nominal vehicle (§14.4a, §14.4b of ``docs/baselines.md``:
gaps SPEC §14.4 leaves).** The observer is a model of the channel, so it takes what the
nominal model knows:

- (§14.4a) *the actuator model.* With a nominal motor lag τ_m > 0 (the gain ``tau_act``,
  default the nominal vehicle's τ_m, :mod:`quadsmc.controllers.actuator_model`) the vehicle
  answers b0 u through ``1/(τ s + 1)``, so the observer does too: a fourth state a with
  ``ȧ = (b0 u − a)/τ`` and ``ż2 = z3 + a + 3ω_o² (y − z1)``, discretized with the other
  three by the same exact ZOH (the lag block is INDI's ``λ = e^{−dt/τ}``). Without it the
  lag's transient is booked as total disturbance, which at the crazyflie's 72 ms against
  ω_o = 27.6 rad/s makes the attitude loop diverge (``docs/actuators.md``). τ = 0 is the
  three-state observer of SPEC §14.4, unchanged.
- (§14.4b) *the start.* At t = 0 the observer is at the measured state and the nominal
  model's total disturbance, z = [y0, ẏ0, f0] with f0 = F_0(x0) the nominal drift of SPEC §3
  (hover: z3 = −g on z; on x, y f0 = f2,0 = −K ẋ0/m0), and a = −f0, the nominal
  equilibrium input b0 u_eq (INDI starts its input filter the same way). Started at f = 0
  the z law asks for no thrust at t = 0 and the rotors saturate until z3 has converged.

**Anti-windup (SPEC §14.2): the observer sees the applied input.** With the gain
``anti_windup = "applied"`` (switched on in ``rotors`` mode and on RotorPy) the observer's
input b0 u is what the rotor limits let through, not the command — the standard ADRC practice
(Gao 2003; Herbst 2013): fed the command, the ESO books the unapplied part of it as total
disturbance, z3 then asks for still more input, and the loop winds up like an integrator.
The kernel advances z with the command; :meth:`ADRC.applied` adds the exact ZOH difference
``Γ[:, 0] b0 (u_applied − u_used)``, so the result is the observer driven by u_applied — with
the actuator model too, since its lag state is in the same linear step (``off``, the default,
changes nothing: on ideal actuators the applied input is the command).

Choices SPEC leaves open (``docs/baselines.md``): the yaw innovation and error are wrapped
to (−π, π]; the z channel's b0 = cos φ cos θ / m0 is floored at q_factor/m0 as the other
laws do; the position half's observer sees its command after the cascade's tilt limit
(its own ``tilt_max``, default the cascade's 45°), since that is what can act.

The ``adrc`` and ``pyadrc`` packages on PyPI were considered: both are one Python object per
single-input loop stepped from Python (``adrc`` also pulls in python-control), with no batch
axis and no compiled path; the law here is one compiled kernel over members and channels like
the other laws, with per-member gains for the batched tuner.

Examples
--------
>>> import numpy as np
>>> Phi, Gam = eso_matrices(np.array([[10.0]]), 1e-3)
>>> Phi.shape, Gam.shape
((1, 1, 3, 3), (1, 1, 3, 2))
>>> bool(np.allclose(np.linalg.eigvals(Phi[0, 0]), np.exp(-10.0 * 1e-3), atol=1e-4))
True
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
from numba import njit

from quadsmc.controllers._member import check_members, member_gain
from quadsmc.controllers.actuator_model import actuator_tau
from quadsmc.controllers.antiwindup import check_anti_windup
from quadsmc.controllers.base import (
    ChannelAttitudeController,
    ControllerState,
    Gains,
    PositionController,
    Track,
)
from quadsmc.controllers.cascade import _limit_tilt_row
from quadsmc.controllers.compiled import CompiledLaw
from quadsmc.controllers.errors import wrap_row as _wrap
from quadsmc.controllers.guards import floor_row, input_gain_floor
from quadsmc.model.plant import _rhs_row, level_input_gains, pack_params, thrust_gain_row
from quadsmc.model.autogains import _adrc_attitude, _adrc_position
from quadsmc.controllers.facts import register

__all__ = ["ADRC", "ADRCGains", "ADRCPosition", "ADRCPositionGains", "eso_matrices"]


def eso_matrices(omega_o, dt: float, tau: float = 0.0):
    """Exact ZOH discretization of the SPEC §14.4 observer for each (row, channel) of ω_o,
    with the actuator model ``1/(τ s + 1)`` on its input b0 u when τ > 0 (§14.4a).

    Parameters
    ----------
    omega_o : ndarray, shape (G, n)
        Observer bandwidths, rad/s.
    dt : float
        Control step, s.
    tau : float
        Time constant of the actuator model, s; 0: b0 u enters ż2 at once (three states).

    Returns
    -------
    Phi : ndarray, shape (G, n, m, m)
    Gam : ndarray, shape (G, n, m, 2)
        ``z_{k+1} = Phi z_k + Gam [b0 u_k, y_k]``; m = 3 (``[z1, z2, z3]``) for τ = 0, else
        m = 4 (``[z1, z2, z3, a]``, a = the lagged b0 u, ȧ = (b0 u − a)/τ).
    """
    from scipy.linalg import expm

    omega_o = np.asarray(omega_o, dtype=float)
    G, n = omega_o.shape
    m = 4 if tau > 0 else 3
    Phi = np.empty((G, n, m, m))
    Gam = np.empty((G, n, m, 2))
    for g in range(G):
        for i in range(n):
            w = omega_o[g, i]
            L = np.array([3 * w, 3 * w * w, w ** 3])
            M = np.zeros((m + 2, m + 2))
            M[0, 1] = M[1, 2] = 1.0
            M[:3, 0] -= L                 # Ā = A − L C, C = [1, 0, 0]
            M[:3, m + 1] = L              # input y through L
            M[1, 3] = 1.0                 # column 3 (b0 u, or a when lagged) enters ż2
            if m == 4:                    # ȧ = (b0 u − a)/τ
                M[3, 3], M[3, 4] = -1.0 / tau, 1.0 / tau
            E = expm(M * dt)
            Phi[g, i], Gam[g, i] = E[:m, :m], E[:m, m:]
    return np.ascontiguousarray(Phi), np.ascontiguousarray(Gam)


@njit(cache=True, nogil=True)
def _adrc_law(ch0, pos, x, r, dr, ddr, u1, P, g_level, q, wc, Phi, Gam, smax, z, started, b0,
              u_used, u, fsig, fc):
    """SPEC §14.4 for every member and channel ``ch0 …`` (compiled); z advanced in place.

    The channels are ``[z, φ, θ, ψ]`` (attitude half) or, with ``pos``, ``[x, y]``. Per member
    b and channel i (column col = i − ch0), with y, ẏ the measured output and rate:

    - b0 (SPEC §3): cos φ cos θ / m0 floored at ``q`` on z, ``g_level[i]`` on φ, θ, ψ;
      u1/m0 on x, y (``u1`` (B,) the floored thrust); kept in ``b0`` (B, 4|2);
    - start (``started[b, i]`` False), §14.4b: z = [y, ẏ, f0], f0 the nominal model's total
      disturbance (the drift of :func:`quadsmc.model.plant._rhs_row` with zero input and
      disturbance, as :func:`quadsmc.model.plant.subsystem_terms`: F0 on ``[z, φ, θ, ψ]``,
      f2,0 on ``[x, y]``), and with the actuator model a = −f0 (the nominal equilibrium b0 u);
    - u = [ω_c² (r − z1) + 2ω_c (ṙ − z2) + r̈ − z3] / b0 (ψ: r − z1 wrapped);
    - the observer sees v = b0 u, after the tilt limit ‖u_xy‖ ≤ ``smax`` when ``smax > 0``
      (``u_used`` (B, 4|2) keeps that u, for :func:`_adrc_rebase`);
    - z ← Φ z + Γ [v, z1 + (y − z1)] (the innovation y − z1 wrapped like the error).

    Shapes: ``x`` (B, 12); ``r, dr, ddr`` (B or 1, n); ``P`` (B or 1, 13) packed nominal
    parameters; ``wc`` (G, 4|2) gains over all channels; ``Phi`` (G, 4|2, m, m), ``Gam``
    (G, 4|2, m, 2); ``z`` (B, 4|2, m), m = 3, or 4 with the actuator model; ``started``
    (B, 4|2) bool. Outputs: ``u`` (B, n) and the signals e = y − r, z1, z2, z3 (z at t_k,
    before the update), 4|2 columns each (channels ch0 … written) from column ``fc`` of
    ``fsig`` (B, ·).
    """
    B, n = u.shape
    m = z.shape[2]
    nch = wc.shape[1]
    last = nch - 1
    out0 = 0 if pos else 2   # y of channel i is x[:, out0 + i], ẏ is x[:, out0 + 6 + i]
    v = np.empty(n)
    zk = np.empty(m)
    drift = np.empty(12)
    u0 = np.zeros(4)
    d0 = np.zeros(6)
    for b in range(B):
        g = b if wc.shape[0] > 1 else 0
        pb = b if P.shape[0] > 1 else 0
        rb = b if r.shape[0] > 1 else 0
        drb = b if dr.shape[0] > 1 else 0
        ddrb = b if ddr.shape[0] > 1 else 0
        m0 = P[pb, 0]
        fresh = False
        for col in range(n):
            fresh = fresh or not started[b, ch0 + col]
        if fresh:
            _rhs_row(drift, x[b], u0, 0.0, d0, P[pb])
        for col in range(n):
            i = ch0 + col
            yi, dyi = x[b, out0 + i], x[b, out0 + 6 + i]
            if pos:
                bi = u1[b] / m0
            elif i == 0:
                bi = floor_row(thrust_gain_row(x[b, 3], x[b, 4], m0), q)
            else:
                bi = g_level[i]
            b0[b, i] = bi
            if not started[b, i]:
                f0 = drift[6 + out0 + i]
                z[b, i, 0] = yi
                z[b, i, 1] = dyi
                z[b, i, 2] = f0
                if m == 4:
                    z[b, i, 3] = -f0
                started[b, i] = True
            w = wc[g, i]
            err = r[rb, col] - z[b, i, 0]
            e_y = yi - r[rb, col]
            if not pos and i == last:
                err = _wrap(err)
                e_y = _wrap(e_y)
            ui = (w * w * err + 2.0 * w * (dr[drb, col] - z[b, i, 1]) + ddr[ddrb, col]
                  - z[b, i, 2]) / bi
            u[b, col] = ui
            v[col] = ui
            fsig[b, fc + i] = e_y
            fsig[b, fc + nch + i] = z[b, i, 0]
            fsig[b, fc + 2 * nch + i] = z[b, i, 1]
            fsig[b, fc + 3 * nch + i] = z[b, i, 2]
        if smax > 0.0:
            _limit_tilt_row(v, smax)
        for col in range(n):
            i = ch0 + col
            u_used[b, i] = v[col]
            for k in range(m):
                zk[k] = z[b, i, k]
            innov = x[b, out0 + i] - zk[0]
            if not pos and i == last:
                innov = _wrap(innov)
            yk = zk[0] + innov
            bu = b0[b, i] * v[col]
            Pm, Gm = Phi[g, i], Gam[g, i]
            for k in range(m):
                acc = Pm[k, 0] * zk[0]
                for j in range(1, m):
                    acc += Pm[k, j] * zk[j]
                z[b, i, k] = acc + Gm[k, 0] * bu + Gm[k, 1] * yk


@njit(cache=True, nogil=True)
def _adrc_rebase(Gam, z, b0, u_used, u_applied):
    """The last observer step re-based on the applied input (SPEC §14.2, exact: the ZOH step
    is linear in b0 u): ``z ← z + Γ[:, 0] b0 (u_applied − u_used)`` for every member and
    channel of ``z`` (B, 4|2, m)."""
    B, nch, m = z.shape
    for b in range(B):
        g = b if Gam.shape[0] > 1 else 0
        for i in range(nch):
            dv = b0[b, i] * (u_applied[b, i] - u_used[b, i])
            for k in range(m):
                z[b, i, k] += Gam[g, i, k, 0] * dv


_SIGNALS = ("e", "z1", "z2", "z3")


#: Values of the ``anti_windup`` gain of both ADRC halves (SPEC §14.2).
_AW = ("off", "applied")


class ADRCRecord(NamedTuple):
    """:class:`ADRC`'s gains record for the compiled loop (:func:`_adrc_law`'s constants)."""

    P: np.ndarray
    g_level: np.ndarray
    q: float
    wc: np.ndarray
    Phi: np.ndarray
    Gam: np.ndarray
    anti_windup: bool
    no_u1: np.ndarray
    per_member = ("P", "wc", "Phi", "Gam")


class ADRCPositionRecord(NamedTuple):
    """:class:`ADRCPosition`'s gains record for the compiled loop."""

    P: np.ndarray
    wc: np.ndarray
    Phi: np.ndarray
    Gam: np.ndarray
    smax: float
    anti_windup: bool
    no_g_level: np.ndarray
    per_member = ("P", "wc", "Phi", "Gam")


class ADRCState(NamedTuple):
    """An ADRC half's state record: the observer, whether it has started, and b0 and the
    input it was fed at the last step."""

    eso: np.ndarray
    started: np.ndarray
    b0: np.ndarray
    u_used: np.ndarray


@njit(cache=True, nogil=True)
def _adrc_thrust(t, x, r, dr, ddr, g, s, u1, fsig, bsig, fc, bc):
    _adrc_law(np.int64(0), False, x, r, dr, ddr, g.no_u1, g.P, g.g_level, g.q, g.wc, g.Phi,
              g.Gam, 0.0, s.eso, s.started, s.b0, s.u_used, u1, fsig, fc)


@njit(cache=True, nogil=True)
def _adrc_moments(t, x, r, dr, ddr, g, s, u234, fsig, bsig, fc, bc):
    _adrc_law(np.int64(1), False, x, r, dr, ddr, g.no_u1, g.P, g.g_level, g.q, g.wc, g.Phi,
              g.Gam, 0.0, s.eso, s.started, s.b0, s.u_used, u234, fsig, fc)


@njit(cache=True, nogil=True)
def _adrc_position_step(t, x, r, dr, ddr, u1, g, s, u_xy, fsig, bsig, fc, bc):
    _adrc_law(np.int64(0), True, x, r, dr, ddr, u1, g.P, g.no_g_level, 0.0, g.wc, g.Phi,
              g.Gam, g.smax, s.eso, s.started, s.b0, s.u_used, u_xy, fsig, fc)


@njit(cache=True, nogil=True)
def _adrc_applied(g, s, u_cmd, u_applied):
    if g.anti_windup:
        _adrc_rebase(g.Gam, s.eso, s.b0, s.u_used, u_applied)


def _check_tau(gains):
    if gains.tau_act is not None:
        gains.check_positive("tau_act", strict=False)


class _ADRCMixin:
    """Gains, observer matrices, state and the applied input shared by both halves."""

    member_gains = True
    n_ch = 4
    anti_windup_scheme = "applied"

    def applied(self, u_cmd, u_applied, state):
        """With ``anti_windup = "applied"``: re-base the last observer step on the applied
        input, ``z ← z + Γ[:, 0] b0 (u_applied − u_used)`` (:func:`_adrc_rebase`). ``u_used``
        is what the kernel fed the observer (the command; on x, y after the observer's own
        tilt limit)."""
        if self.gains.anti_windup == "off":
            return
        _adrc_rebase(self.Gam, state.eso, state.b0, state.u_used,
                     np.ascontiguousarray(u_applied, dtype=float))

    def _setup_adrc(self):
        gn = self.gains
        n = self.n_ch
        self.g_arr = {k: member_gain(getattr(gn, k), n, k) for k in ("omega_c", "omega_o")}
        self.wc = np.ascontiguousarray(self.g_arr["omega_c"])
        self.tau = actuator_tau(self.params, gn.tau_act)
        self.Phi, self.Gam = eso_matrices(self.g_arr["omega_o"], self.dt, self.tau)
        self.eso_dim = self.Phi.shape[2]   # 3, or 4 with the actuator model
        rows = max(self.wc.shape[0], self.Phi.shape[0])
        if self.wc.shape[0] != rows:
            self.wc = np.ascontiguousarray(np.broadcast_to(self.wc, (rows, n)))
        if self.Phi.shape[0] != rows:
            m = self.eso_dim
            self.Phi = np.ascontiguousarray(np.broadcast_to(self.Phi, (rows, n, m, m)))
            self.Gam = np.ascontiguousarray(np.broadcast_to(self.Gam, (rows, n, m, 2)))
        self._P = self.params.packed

    def init(self, batch: int) -> ControllerState:
        """The observer not started (it starts at the first step, §14.4b)."""
        check_members(batch, self.g_arr, self.name)
        pack_params(self.params, batch)
        n = self.n_ch
        return ControllerState(eso=np.zeros((batch, n, self.eso_dim)),
                               started=np.zeros((batch, n), bool), b0=np.zeros((batch, n)),
                               u_used=np.zeros((batch, n)))

    def _state_record(self, state):
        return ADRCState(state.eso, state.started, state.b0, state.u_used)


@dataclasses.dataclass(frozen=True)
class ADRCGains(Gains):
    """Gains of :class:`ADRC` on ``[z, φ, θ, ψ]`` (SPEC §14.4).

    Defaults from the bandwidth rule: ω_c the PID cascade's bandwidths (``docs/baselines.md``)
    and ω_o = 4 ω_c (SPEC §14.4). Each is a number, one per channel, or one row per member.

    Parameters
    ----------
    omega_c : controller bandwidth, rad/s (double closed-loop pole at −ω_c).
    omega_o : observer bandwidth, rad/s (triple observer pole at −ω_o).
    q_factor : floor of the z input gain, b0_z ≥ q_factor / m0.
    tau_act : time constant of the observer's actuator model (§14.4a), s (default: the
        nominal vehicle's τ_m; 0: b0 u acts at once).
    anti_windup : ``off`` or ``applied`` (SPEC §14.2): the observer is driven by the applied
        input instead of the command.
    """

    omega_c: float | tuple = (4.0, 15.0, 15.0, 8.0)
    omega_o: float | tuple = (16.0, 60.0, 60.0, 32.0)
    q_factor: float = 0.1
    tau_act: float | None = None
    anti_windup: str = "off"

    def __post_init__(self):
        self.check_positive("omega_c", "omega_o", "q_factor")
        _check_tau(self)
        check_anti_windup(self.anti_windup, _AW, "adrc")


@register("adrc", "attitude")
class ADRC(_ADRCMixin, ChannelAttitudeController):
    """Linear ADRC on the fully-actuated subsystem ``[z, φ, θ, ψ]``, SPEC §14.4.

    The law and observer are the compiled kernel :func:`_adrc_law` (see the module docstring
    for the equations and the exact ZOH discretization), on the Python path and in the
    compiled loop (:attr:`compiled`) alike. b0 = g_i,0 of SPEC §3 from the nominal
    parameters: cos φ cos θ / m0 (floored at q_factor/m0), l/I_x, l/I_y, 1/I_z.

    Logged signals (each ``(B, 4)`` over ``[z, φ, θ, ψ]``): ``e`` (y − r), ``z1``, ``z2``,
    ``z3`` (the total-disturbance estimate, declared against ``truth.adrc``).

    Examples
    --------
    >>> import numpy as np
    >>> from quadsmc.model.vehicles import preset
    >>> from quadsmc.controllers import Track
    >>> p = preset("labbadi")
    >>> ctrl = ADRC(p, 1e-3)
    >>> st = ctrl.init(1)
    >>> ref = Track(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)))
    >>> u1, st = ctrl.thrust(0.0, np.zeros((1, 12)), ref, st)
    >>> round(float(u1[0]) / (p.m * p.g), 9)   # z3 starts at −g (§14.4b): hover thrust
    1.0
    """

    name = "adrc"
    summary = "linear ADRC (Gao 2003): extended state observer cancels the total disturbance"
    auto_rule = staticmethod(_adrc_attitude)
    tunable = ("omega_c", "omega_o")
    Gains = ADRCGains
    compiled = CompiledLaw(thrust=_adrc_thrust, moments=_adrc_moments, applied=_adrc_applied,
                           signals=tuple((n, False, 4) for n in _SIGNALS))

    def _setup(self):
        self._setup_adrc()
        p = self.params
        self.g_level = np.ascontiguousarray(level_input_gains(p))
        self.q = input_gain_floor(self.gains.q_factor, p)[0]
        self._no_u1 = np.zeros(1)   # the attitude half has no thrust input

    def init(self, batch: int) -> ControllerState:
        """The observer not started, and the phases' sub-states and signal buffer."""
        st = super().init(batch)
        st.z, st.att, st.sig_buf = ControllerState(), ControllerState(), None
        return st

    def compiled_records(self, state, batch):
        """The records of the compiled loop over ``state``'s arrays."""
        gains = ADRCRecord(self._P, self.g_level, float(self.q), self.wc, self.Phi, self.Gam,
                           self.gains.anti_windup != "off", self._no_u1)
        return gains, self._state_record(state)

    def estimates(self) -> dict[str, str]:
        """z3 targets the total disturbance ÿ − b0 u (SPEC §14.3)."""
        return {"truth.adrc": "z3"}

    def _law(self, t, x, ref: Track, sl: slice, sub, state):
        """:func:`_adrc_law` on the channels ``sl``; the signals of ``[z, φ, θ, ψ]`` start
        afresh (NaN) with the altitude phase."""
        batch = x.shape[0]
        if sl.start == 0 or state.sig_buf is None:
            state.sig_buf = np.full((batch, 4 * len(_SIGNALS)), np.nan)
            for k, name in enumerate(_SIGNALS):
                state.signals[name] = state.sig_buf[:, 4 * k:4 * k + 4]
        u = np.empty((batch, sl.stop - sl.start))
        f = np.ascontiguousarray
        _adrc_law(sl.start, False, f(x, dtype=float), f(ref.r, dtype=float),
                  f(ref.dr, dtype=float), f(ref.ddr, dtype=float), self._no_u1, self._P,
                  self.g_level, float(self.q), self.wc, self.Phi, self.Gam, 0.0, state.eso,
                  state.started, state.b0, state.u_used, u, state.sig_buf, 0)
        return u


@dataclasses.dataclass(frozen=True)
class ADRCPositionGains(Gains):
    """Gains of :class:`ADRCPosition` on ``[x, y]`` (SPEC §14.4).

    Parameters
    ----------
    omega_c : controller bandwidth, rad/s (default 1.5, the PID position loop's).
    omega_o : observer bandwidth, rad/s (default 4 ω_c).
    tilt_max : tilt limit the observer applies to its command, rad (the cascade's default).
    tau_act : time constant of the observer's actuator model (§14.4a), s (default: the
        nominal vehicle's τ_m, the lag of the thrust that u_xy scales; 0: none).
    anti_windup : ``off`` or ``applied`` (SPEC §14.2): the observer is driven by the applied
        ``[u_x, u_y]`` the cascade hands back (tilt-limited, scaled by the applied thrust).
    """

    omega_c: float | tuple = 1.5
    omega_o: float | tuple = 6.0
    tilt_max: float = float(np.deg2rad(45.0))
    tau_act: float | None = None
    anti_windup: str = "off"

    def __post_init__(self):
        self.check_positive("omega_c", "omega_o")
        _check_tau(self)
        if not 0 < self.tilt_max < np.pi / 2:
            raise ValueError(f"gain tilt_max = {self.tilt_max!r}: expected an angle in (0, π/2) rad")
        check_anti_windup(self.anti_windup, _AW, "adrc-pos")


@register("adrc-pos", "position")
class ADRCPosition(_ADRCMixin, PositionController):
    """Linear ADRC on the horizontal position ``[x, y]``, SPEC §14.4, b0 = u1/m0.

    Logged signals (each ``(B, 2)``): ``e``, ``z1``, ``z2``, ``z3`` (declared against
    ``truth.adrc_xy``).

    Examples
    --------
    >>> import numpy as np
    >>> from quadsmc.model.vehicles import preset
    >>> from quadsmc.controllers import Track
    >>> p = preset("labbadi")
    >>> ctrl = ADRCPosition(p, 1e-3)
    >>> st = ctrl.init(1)
    >>> ref = Track(np.array([[1.0, 0.0]]), np.zeros((1, 2)), np.zeros((1, 2)))
    >>> u, st = ctrl.step(0.0, np.zeros((1, 12)), ref, np.array([p.m * p.g]), st)
    >>> round(float(u[0, 0]), 4)   # ω_c² · 1 m / g
    0.2294
    """

    name = "adrc-pos"
    summary = "linear ADRC (Gao 2003) on x, y: extended state observer, b0 = u1/m0"
    auto_rule = staticmethod(_adrc_position)
    tunable = ("omega_c", "omega_o")
    Gains = ADRCPositionGains
    n_ch = 2
    compiled = CompiledLaw(step=_adrc_position_step, applied=_adrc_applied,
                           signals=tuple((n, False, 2) for n in _SIGNALS))

    def _setup(self):
        self._setup_adrc()
        self.smax = float(np.sin(self.gains.tilt_max))
        self._no_g_level = np.zeros(2)   # b0 = u1/m0 on x, y

    def compiled_records(self, state, batch):
        """The records of the compiled loop over ``state``'s arrays."""
        gains = ADRCPositionRecord(self._P, self.wc, self.Phi, self.Gam, self.smax,
                                   self.gains.anti_windup != "off", self._no_g_level)
        return gains, self._state_record(state)

    def estimates(self) -> dict[str, str]:
        """z3 targets the total disturbance ÿ − (u1/m0) u_xy (SPEC §14.3)."""
        return {"truth.adrc_xy": "z3"}

    def step(self, t, x, ref: Track, u1, state: ControllerState):
        """``u_xy`` (B, 2) from the floored thrust ``u1`` (B,) (:func:`_adrc_law`)."""
        batch = x.shape[0]
        buf = np.empty((batch, 2 * len(_SIGNALS)))
        u = np.empty((batch, 2))
        f = np.ascontiguousarray
        _adrc_law(0, True, f(x, dtype=float), f(ref.r, dtype=float), f(ref.dr, dtype=float),
                  f(ref.ddr, dtype=float), f(u1, dtype=float), self._P, self._no_g_level, 0.0,
                  self.wc, self.Phi, self.Gam, self.smax, state.eso, state.started, state.b0,
                  state.u_used, u, buf, 0)
        for k, name in enumerate(_SIGNALS):
            state.signals[name] = buf[:, 2 * k:2 * k + 2]
        return u, state
