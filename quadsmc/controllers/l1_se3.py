"""L1-adaptive augmentation of the SE(3) controller (Wu et al. 2023, "L1Quad"; Hovakimyan &
Cao 2010), SPEC §14.7, registered as ``l1-se3``.

Per channel i of ``[x, y, z, φ, θ, ψ]`` the plant is taken as ÿ = F0 + g0 (u + σ), with
F0, g0 the nominal model of SPEC §3 and σ the matched uncertainty. Writing σ_a = g0 σ (the
uncertainty as an acceleration, so that one predictor serves every channel) and
``a0 = F0 + g0 u`` the nominal acceleration under the applied input (one evaluation of the
SPEC §2 model, :func:`quadsmc.model.plant.quad_rhs`, with the nominal parameters), per control step
T::

    dv̂/dt = a0 + σ̂_a + a_s (v̂ − v)                                  state predictor
    σ̂_a,k = − a_s e^{a_s T} / (e^{a_s T} − 1) · (v̂ − v)_k            piecewise-constant law
    c     = C(s)[σ̂_a],  C(s) = ω_c / (s + ω_c)                        low-pass
    φ, θ, ψ:  u_i = u_b,i − c_i / g0_i                                 (the se3 moments)
    x, y, z:  p̈_d ← p̈_d − c                                           (se3's F_d = m0(… + p̈_d …))

so on x, y, z the compensation enters se3's desired force, i.e. its virtual input
(u_xy with g2,0 = u1/m0, and u1), which is SPEC §14.7's u − C[σ̂] in acceleration units.
se3's feedforward attitude is built from the uncompensated p̈_d: differencing C[σ̂] twice
over the control step made l1-se3 diverge at the jerk jumps of the ``random`` task.
The predictor is advanced exactly over T with its input held (a0 and σ̂_a, with the input
the loop says was applied, :meth:`L1SE3.applied`, gain ``anti_windup = "applied"``) and the
measured v taken linear between its samples, i.e. the vehicle's acceleration constant over
the step, as it is under a held input (e = e^{a_s T}, Φ = (e − 1)/a_s)::

    v̂_k = e v̂_{k−1} + Φ (a0_{k−1} + σ̂_a,{k−1} − a_s v_{k−1}) + (1 − Φ/T)(v_k − v_{k−1})

and the filter by its exact ZOH step; both are the kernel :func:`_l1_law`. The error
ṽ = v̂ − v then follows SPEC's ṽ̇ = a_s ṽ + σ̂_a − σ_a exactly, ṽ_k = e ṽ_{k−1} +
Φ (σ̂_a,{k−1} − σ_a); the law cancels e ṽ_{k−1}, so ṽ_k = −Φ σ_a and σ̂_a,k = e σ_a (the
uncertainty one step late, which is what "piecewise-constant adaptation" means), and zero for
a vehicle on the nominal model whatever its acceleration (exactly when it is constant over
the step; what it changes within the step is the sample's own lag). Predictor and law are
σ̂_a,k = e ((v_k − v_{k−1})/T − a0_{k−1}), the measured mean acceleration of the last step less
the nominal one. SPEC §14.7 leaves the predictor's discretisation open: holding v at v_{k−1}
(a zero-order hold on the measurement) puts Φ for T in that difference and books e (T/Φ − 1)
≈ −a_s T/2 of the vehicle's own acceleration as uncertainty (at SPEC's defaults 4.6 % on z
and the attitude, 1.2 % on x, y); a forward-Euler predictor (AdaptiveQuadBench's L1Quad) has
no such term either, but is not deadbeat with SPEC's gain.

**Anti-windup (SPEC §14.2).** Fed the command, the predictor expects the acceleration of
input the rotors did not deliver; σ̂ books the shortfall as uncertainty, the compensation
−C[σ̂] asks for more, and the adaptive loop winds up. With ``anti_windup = "applied"`` (on in
``rotors`` mode and on RotorPy) the predictor takes the applied input, as L1 theory's
u(t) is the plant's input; ``off`` (default) keeps the command, the same input on ideal
actuators, bit for bit.

Examples
--------
>>> import numpy as np
>>> from quadsmc.model.vehicles import preset
>>> from quadsmc.controllers import Track
>>> p = preset("labbadi")
>>> ctrl = L1SE3(p, 1e-3)
>>> st = ctrl.init(1)
>>> ref = Track(np.zeros((1, 4)), np.zeros((1, 4)), np.zeros((1, 4)))
>>> u, st = ctrl.step(0.0, np.zeros((1, 12)), ref, st)
>>> np.round(u / (p.m * p.g), 6).tolist()   # nothing learnt yet: se3's hover
[[1.0, 0.0, 0.0, 0.0]]
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
from numba import njit

from quadsmc.model.plant import _rhs_row, level_input_gains
from quadsmc.controllers.antiwindup import check_anti_windup
from quadsmc.controllers.base import ControllerState, Track, channel_gain
from quadsmc.controllers.compiled import CompiledLaw, signal_blocks
from quadsmc.controllers.se3 import _N_FLOAT, SE3, SE3Gains, _se3_law
from quadsmc.model.autogains import _se3
from quadsmc.controllers.facts import register

__all__ = ["L1SE3", "L1SE3Gains", "check_l1_gains"]


@njit(cache=True, nogil=True)
def _l1_law(v, vhat, a0_prev, v_prev, sig_prev, a_s, omega_c, T, started, sigma, c):
    """SPEC §14.7 predictor, adaptation law and filter for every member and channel (compiled).

    Per member b and channel i: when ``started``, advance the predictor from the previous
    step, ``v̂ ← e v̂ + Φ (a0_prev + σ̂_prev − a_s v_prev) + (1 − Φ/T)(v − v_prev)``
    (e = e^{a_s T}, Φ = (e − 1)/a_s: the exact step with v linear between the samples); else
    start it at the measured v. Then σ̂ = −(e/Φ)(v̂ − v) and
    ``c ← c + (1 − e^{−ω_c T}) (σ̂ − c)``.

    Shapes: ``v, vhat, a0_prev, v_prev, sig_prev, sigma, c`` (B, 6); ``a_s, omega_c``
    (1 or B, 6), one row per member or shared.
    """
    B, n = v.shape
    rows = a_s.shape[0]
    for i in range(n):
        for b in range(B):
            gb = b if rows > 1 else 0
            if b == 0 or rows > 1:  # the filter's constants, once per row
                ea = np.exp(a_s[gb, i] * T)
                phi = (ea - 1.0) / a_s[gb, i]
                gain = -ea / phi
                ramp = 1.0 - phi / T
                ec = 1.0 - np.exp(-omega_c[gb, i] * T)
            if started:
                vhat[b, i] = ea * vhat[b, i] + phi * (
                    a0_prev[b, i] + sig_prev[b, i] - a_s[gb, i] * v_prev[b, i]) + ramp * (
                    v[b, i] - v_prev[b, i])
            else:
                vhat[b, i] = v[b, i]
            sigma[b, i] = gain * (vhat[b, i] - v[b, i])
            c[b, i] += ec * (sigma[b, i] - c[b, i])


class L1SE3Record(NamedTuple):
    """:class:`L1SE3`'s gains record: se3's constants and the L1 filters'."""

    G: np.ndarray
    P: np.ndarray
    g_in: np.ndarray
    u1_min: np.ndarray
    tan_tilt: float
    dt: float
    feedforward: int
    a_s: np.ndarray
    omega_c: np.ndarray
    g_att: np.ndarray
    applied_input: bool
    per_member = ("G", "P", "g_in", "u1_min", "a_s", "omega_c")


class L1SE3State(NamedTuple):
    """:class:`L1SE3`'s state record: se3's, then the predictor v̂, the nominal acceleration
    a0 it is driven by, the previous measured state and rates, σ̂, C[σ̂] and whether the
    predictor has started."""

    Rd_prev: np.ndarray
    Wd_prev: np.ndarray
    history: np.ndarray
    vhat: np.ndarray
    a0: np.ndarray
    x_prev: np.ndarray
    v_prev: np.ndarray
    sigma: np.ndarray
    c: np.ndarray
    started: np.ndarray


@njit(cache=True, nogil=True)
def _nominal_acceleration(x, u, P, a0):
    """The nominal model's ``[ẍ, ÿ, z̈, φ̈, θ̈, ψ̈]`` at ``x`` under ``u`` (no Ω_r, no
    disturbance), the predictor's input: ``a0`` (B, 6)."""
    out = np.empty(12)
    d0 = np.zeros(6)
    for b in range(x.shape[0]):
        _rhs_row(out, x[b], u[b], 0.0, d0, P[0])
        for i in range(6):
            a0[b, i] = out[6 + i]


@njit(cache=True, nogil=True)
def _l1_step(t, x, r, dr, ddr, g, s, u, fsig, bsig, fc, bc):
    """One step of :class:`L1SE3`: the L1 law (:func:`_l1_law`) on the measured rates, se3
    (:func:`quadsmc.controllers.se3._se3_law`) on the reference acceleration less C[σ̂] on
    x, y, z (its feedforward attitude from the uncompensated one), the moments less
    C[σ̂]/g0 on φ, θ, ψ; the predictor's input at this command until the loop says what was
    applied; σ̂ and C[σ̂] into the signals after se3's."""
    B = x.shape[0]
    v = np.empty((B, 6))
    for b in range(B):
        for i in range(6):
            v[b, i] = x[b, 6 + i]
    _l1_law(v, s.vhat, s.a0, s.v_prev, s.sigma, g.a_s, g.omega_c, g.dt, s.started[0],
            s.sigma, s.c)
    Br = ddr.shape[0]
    ddr_c = np.empty((B, 4))
    for b in range(B):
        rb = b if Br > 1 else 0
        for i in range(4):
            ddr_c[b, i] = ddr[rb, i] - s.c[b, i] if i < 3 else ddr[rb, i]
    _se3_law(x, r, dr, ddr_c, ddr, g.G, g.P, g.g_in, g.u1_min, g.tan_tilt, g.dt,
             g.feedforward, s.history, s.Rd_prev, s.Wd_prev, u, fsig, bsig, fc, bc)
    for b in range(B):
        for i in range(3):
            u[b, 1 + i] -= s.c[b, 3 + i] / g.g_att[i]
        for i in range(12):
            s.x_prev[b, i] = x[b, i]
        for i in range(6):
            s.v_prev[b, i] = v[b, i]
            fsig[b, fc + _N_FLOAT + i] = s.sigma[b, i]
            fsig[b, fc + _N_FLOAT + 6 + i] = s.c[b, i]
        s.started[b] = True
    _nominal_acceleration(x, u, g.P, s.a0)


@njit(cache=True, nogil=True)
def _l1_applied(g, s, u_cmd, u_applied):
    if g.applied_input:
        _nominal_acceleration(s.x_prev, u_applied, g.P, s.a0)


@dataclasses.dataclass(frozen=True)
class L1SE3Gains(SE3Gains):
    """Gains of :class:`L1SE3`: those of se3 (:class:`SE3Gains`) plus the L1 filters.

    Parameters
    ----------
    omega_l1 : cut-off ω_c of C(s) per channel ``[x, y, z, φ, θ, ψ]``, rad/s (SPEC §14.7
        defaults: 5 on x, y; 20 on z and the attitude).
    predictor : a_s / ω_c, the predictor pole relative to the filter (SPEC default −5).
    anti_windup : ``off`` (the predictor takes the command) or ``applied`` (what the actuators
        let through; the scheme switched on in rotors mode).
    """

    omega_l1: float | tuple = (5.0, 5.0, 20.0, 20.0, 20.0, 20.0)
    predictor: float = -5.0
    anti_windup: str = "off"

    def __post_init__(self):
        super().__post_init__()
        check_l1_gains(self, "l1-se3")


def check_l1_gains(gains, law: str) -> None:
    """Check the L1 element's gains of SPEC §14.7 (``omega_l1``, ``predictor``,
    ``anti_windup``) of any law that carries them; ``law`` names it in the message."""
    gains.check_positive("omega_l1")
    if not (np.isfinite(gains.predictor) and gains.predictor < 0):
        raise ValueError(f"gain predictor = {gains.predictor!r}: expected a number < 0")
    check_anti_windup(gains.anti_windup, ("off", "applied"), law)


@register("l1-se3", "vehicle")
class L1SE3(SE3):
    """se3 (SPEC §9) augmented by L1 adaptation on all six channels (SPEC §14.7).

    The baseline is :class:`SE3` unchanged; the augmentation is the kernel :func:`_l1_law`
    and the two compensations of the module docstring. Logged signals: se3's, plus
    ``sigma_hat`` (B, 6) σ̂_a and ``sigma_f`` (B, 6) C[σ̂_a], over ``[x, y, z, φ, θ, ψ]``
    (m/s², rad/s²).
    """

    name = "l1-se3"
    summary = "se3 with L1-adaptive augmentation (Wu et al. 2023): predictor, fast law, low-pass"
    auto_rule = staticmethod(_se3)
    tunable = ("kx", "kv", "kR", "kOmega", "omega_l1")
    Gains = L1SE3Gains
    member_gains = False
    anti_windup_scheme = "applied"
    compiled = CompiledLaw(step=_l1_step, applied=_l1_applied, signals=(
        *SE3.compiled.signals, ("sigma_hat", False, 6), ("sigma_f", False, 6)))

    def _setup(self):
        super()._setup()
        gn = self.gains
        self.omega_c = np.ascontiguousarray(channel_gain(gn.omega_l1, 6, "omega_l1"))
        self.a_s = np.ascontiguousarray(gn.predictor * self.omega_c)
        # [l/Ix, l/Iy, 1/Iz]: the nominal input gains of φ, θ, ψ (constant, SPEC §3)
        self._g_att = np.ascontiguousarray(level_input_gains(self.params)[1:], dtype=float)

    def init(self, batch: int) -> ControllerState:
        st = super().init(batch)
        z = np.zeros((batch, 6))
        st.l1 = ControllerState(vhat=z.copy(), a0=z.copy(), x=np.zeros((batch, 12)),
                                v=z.copy(), sigma=z.copy(), c=z.copy(),
                                started=np.zeros(batch, bool))
        return st

    def compiled_records(self, state, batch):
        """The records of the compiled loop over ``state``'s arrays."""
        se3_gains, se3_state = super().compiled_records(state, batch)
        l1 = state.l1
        gains = L1SE3Record(*se3_gains, self.a_s[None], self.omega_c[None], self._g_att,
                            self.gains.anti_windup == "applied")
        return gains, L1SE3State(*se3_state, l1.vhat, l1.a0, l1.x, l1.v, l1.sigma, l1.c,
                                 l1.started)

    def applied(self, u_cmd, u_applied, state):
        """The predictor's input over the last step: the nominal acceleration under what the
        actuators applied (SPEC §14.2), with ``anti_windup = "applied"``."""
        g, s = self.compiled_records(state, u_cmd.shape[0])
        _l1_applied(g, s, np.ascontiguousarray(u_cmd, dtype=float),
                    np.ascontiguousarray(u_applied, dtype=float))

    def step(self, t, x, ref: Track, state: ControllerState):
        """se3 on the compensated reference, minus C[σ̂] on the moments (:func:`_l1_step`);
        ``u`` (B, 4)."""
        batch = x.shape[0]
        f = np.ascontiguousarray
        g, s = self.compiled_records(state, batch)
        u = np.empty((batch, 4))
        fsig, bsig = signal_blocks(type(self).compiled, state.signals, batch)
        _l1_step(float(t), f(x, dtype=float), f(ref.r, dtype=float), f(ref.dr, dtype=float),
                 f(ref.ddr, dtype=float), g, s, u, fsig, bsig, 0, 0)
        return u, state
