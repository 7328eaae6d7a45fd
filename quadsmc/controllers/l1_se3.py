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

import numpy as np
from numba import njit

from quadsmc.model.plant import quad_rhs, subsystem_terms
from quadsmc.controllers.antiwindup import check_anti_windup
from quadsmc.controllers.base import ControllerState, Track, channel_gain
from quadsmc.controllers.se3 import SE3, SE3Gains

__all__ = ["L1SE3", "L1SE3Gains"]


@njit(cache=True, nogil=True)
def _l1_law(v, vhat, a0_prev, v_prev, sig_prev, a_s, omega_c, T, started, sigma, c):
    """SPEC §14.7 predictor, adaptation law and filter for every member and channel (compiled).

    Per member b and channel i: when ``started``, advance the predictor from the previous
    step, ``v̂ ← e v̂ + Φ (a0_prev + σ̂_prev − a_s v_prev) + (1 − Φ/T)(v − v_prev)``
    (e = e^{a_s T}, Φ = (e − 1)/a_s: the exact step with v linear between the samples); else
    start it at the measured v. Then σ̂ = −(e/Φ)(v̂ − v) and
    ``c ← c + (1 − e^{−ω_c T}) (σ̂ − c)``.

    Shapes: ``v, vhat, a0_prev, v_prev, sig_prev, sigma, c`` (B, 6); ``a_s, omega_c`` (6,).
    """
    B, n = v.shape
    for i in range(n):
        ea = np.exp(a_s[i] * T)
        phi = (ea - 1.0) / a_s[i]
        gain = -ea / phi
        ramp = 1.0 - phi / T
        ec = 1.0 - np.exp(-omega_c[i] * T)
        for b in range(B):
            if started:
                vhat[b, i] = ea * vhat[b, i] + phi * (
                    a0_prev[b, i] + sig_prev[b, i] - a_s[i] * v_prev[b, i]) + ramp * (
                    v[b, i] - v_prev[b, i])
            else:
                vhat[b, i] = v[b, i]
            sigma[b, i] = gain * (vhat[b, i] - v[b, i])
            c[b, i] += ec * (sigma[b, i] - c[b, i])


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
        self.check_positive("omega_l1")
        if not (np.isfinite(self.predictor) and self.predictor < 0):
            raise ValueError(f"gain predictor = {self.predictor!r}: expected a number < 0")
        check_anti_windup(self.anti_windup, ("off", "applied"), "l1-se3")


class L1SE3(SE3):
    """se3 (SPEC §9) augmented by L1 adaptation on all six channels (SPEC §14.7).

    The baseline is :class:`SE3` unchanged; the augmentation is the kernel :func:`_l1_law`
    and the two compensations of the module docstring. Logged signals: se3's, plus
    ``sigma_hat`` (B, 6) σ̂_a and ``sigma_f`` (B, 6) C[σ̂_a], over ``[x, y, z, φ, θ, ψ]``
    (m/s², rad/s²).
    """

    name = "l1-se3"
    summary = "se3 with L1-adaptive augmentation (Wu et al. 2023): predictor, fast law, low-pass"
    Gains = L1SE3Gains
    member_gains = False
    anti_windup_scheme = "applied"

    def _setup(self):
        super()._setup()
        gn = self.gains
        self.omega_c = np.ascontiguousarray(channel_gain(gn.omega_l1, 6, "omega_l1"))
        self.a_s = np.ascontiguousarray(gn.predictor * self.omega_c)

    def init(self, batch: int) -> ControllerState:
        st = super().init(batch)
        z = np.zeros((batch, 6))
        st.l1 = ControllerState(vhat=z.copy(), a0=z.copy(), v=z.copy(), sigma=z.copy(),
                                c=z.copy(), x=None, started=False)
        return st

    def applied(self, u_cmd, u_applied, state):
        """The predictor's input over the last step: the nominal acceleration under what the
        actuators applied (SPEC §14.2), with ``anti_windup = "applied"``."""
        if self.gains.anti_windup == "applied":
            self._predict_input(state.l1.x, u_applied, state.l1)

    def _predict_input(self, x, u, l1):
        a = quad_rhs(0.0, x, u, np.zeros(x.shape[0]), np.zeros((1, 6)), self.params)
        l1.a0 = np.ascontiguousarray(a[:, 6:12])

    def step(self, t, x, ref: Track, state: ControllerState):
        """se3 on the compensated reference, minus C[σ̂] on the moments; ``u`` (B, 4)."""
        l1 = state.l1
        v = np.ascontiguousarray(x[:, 6:12], dtype=float)
        _l1_law(v, l1.vhat, l1.a0, l1.v, l1.sigma, self.a_s, self.omega_c, self.dt,
                l1.started, l1.sigma, l1.c)
        batch = x.shape[0]
        ddr = np.array(np.broadcast_to(ref.ddr, (batch, 4)), dtype=float)
        ddr[:, :3] -= l1.c[:, :3]
        u, state = super().step(t, x, Track(ref.r, ref.dr, ddr), state, ddr_ff=ref.ddr)
        _, g0, _ = subsystem_terms(x, self.params)
        u[:, 1:] -= l1.c[:, 3:] / g0[:, 1:]
        l1.x, l1.v, l1.started = np.array(x, dtype=float), v.copy(), True
        self._predict_input(l1.x, u, l1)  # until the loop says what was applied
        state.signals["sigma_hat"] = l1.sigma.copy()
        state.signals["sigma_f"] = l1.c.copy()
        return u, state
