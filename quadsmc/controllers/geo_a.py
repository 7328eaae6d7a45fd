"""Geometric adaptive tracking on SE(3) (Goodarzi, Lee & Lee 2015), registered as ``geo-a``.

Source: F. A. Goodarzi, D. Lee, T. Lee, "Geometric adaptive tracking control of a quadrotor
unmanned aerial vehicle on SE(3) for agile maneuvers", J. Dyn. Sys., Meas., Control 137(9),
091007, 2015. Their plant carries a translational and a rotational disturbance, W_x θ_x and
W_R θ_R; here W_x = W_R = I and both are written per unit mass and inertia, as accelerations
(θ_x in m/s² of p̈, θ_R in rad/s² of Ω̇), so that the rates need not know m and J, as se3's
gains (:mod:`quadsmc.controllers.se3`)::

    p̈ = a0 + (f/m) R e3 + θ_x                  Ω̇ = (the se3 mapping of α_d) + θ_R

The law is se3's (Lee et al. 2010, the module above) with the estimates subtracted where the
disturbances enter, F_d = m0 (−k_x e_x − k_v e_v + p̈_d − a0 − θ̂_x) and α_d − θ̂_R (the
latter through se3's Euler-rate mapping, u_{2..4} −= (W⁻¹ θ̂_R)/g0), and the estimates follow
their Lyapunov-based laws with the projection of Goodarzi et al.::

    θ̂̇_x = Γ_x Proj_{B_x}(e_v + c1 e_x)          θ̂̇_R = Γ_R Proj_{B_R}(e_Ω + c2 e_R)
    Proj_B(y) = y − θ̂θ̂ᵀ y / ‖θ̂‖²   when ‖θ̂‖ ≥ B and θ̂ᵀ y > 0,   y otherwise

(e_x = p − p_d, e_v = v − v_d, e_R, e_Ω as in se3). Per axis, near the equilibrium, with
k_x = ω², k_v = 2ω, the loop e⃛ + k_v ë + (k_x + γ) ė + γ c1 e = 0 under a constant
disturbance; the paper asks c1 < min(√k_x, 4 k_x k_v / (k_v² + 4 k_x)) = ω.

Discrete form, per control step T: the control uses the estimate of the step before; then
θ̂ ← θ̂ + T Γ Proj(y), and θ̂ is scaled back onto the ball ‖θ̂‖ ≤ B when the Euler step left
it, so that the bound holds at every sample (the continuous projection only keeps it in the
limit T → 0). The paper projects θ̂_x only; θ̂_R is bounded here as well, by the rotors'
angular-acceleration authority, so that rotor saturation cannot wind it up.

Bounds from the vehicle (``bound_x``, ``bound_R`` unset): B_x = min(g tan(tilt_max),
(T/W − 1) g), the disturbance acceleration the tilt limit and the thrust margin can still
reject; B_R = 2 l K_p Δ / I_x, the roll acceleration of the rotors' differential around hover
(:mod:`quadsmc.model.autogains`). A vehicle without rotor data: B_x = g tan(tilt_max),
B_R = 0.35 k_R (the attitude feedback's own demand at a 20° error).

Examples
--------
>>> import numpy as np
>>> from quadsmc.model.vehicles import preset
>>> from quadsmc.controllers import Track
>>> p = preset("labbadi")
>>> ctrl = GeoA(p, 1e-3)
>>> st = ctrl.init(1)
>>> ref = Track(np.zeros((1, 4)), np.zeros((1, 4)), np.zeros((1, 4)))
>>> u, st = ctrl.step(0.0, np.zeros((1, 12)), ref, st)
>>> np.round(u / (p.m * p.g), 6).tolist()   # nothing estimated yet: se3's hover
[[1.0, 0.0, 0.0, 0.0]]
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
from numba import njit

from quadsmc.controllers.base import ControllerState, Track, channel_gain
from quadsmc.controllers.compiled import CompiledLaw, signal_blocks
from quadsmc.controllers.errors import tracking_error_row
from quadsmc.controllers.se3 import (_N_FLOAT, SE3, SE3Gains, _rate_matrix_row, _se3_law,
                                     _solve3_row)
from quadsmc.model.autogains import _geo_a
from quadsmc.controllers.facts import register

__all__ = ["GeoA", "GeoAGains", "project_ball", "vehicle_bounds"]

#: The attitude error the no-rotor-data bound B_R is sized for, rad (20°).
_THETA_REF = 0.35


@njit(cache=True, nogil=True, error_model="numpy")
def _project_row(theta, y, gamma, bound, dt):
    """One step of θ̂̇ = Γ Proj_B(y) for a 3-vector, in place: the increment Γ y loses its
    outward normal component on the boundary, then θ̂ is scaled back onto ‖θ̂‖ ≤ B. Returns
    True when the projection acted."""
    n2 = theta[0] * theta[0] + theta[1] * theta[1] + theta[2] * theta[2]
    step0 = gamma[0] * y[0]
    step1 = gamma[1] * y[1]
    step2 = gamma[2] * y[2]
    acted = False
    if n2 >= bound * bound:
        out = theta[0] * step0 + theta[1] * step1 + theta[2] * step2
        if out > 0.0:
            step0 -= theta[0] * out / n2
            step1 -= theta[1] * out / n2
            step2 -= theta[2] * out / n2
            acted = True
    theta[0] += dt * step0
    theta[1] += dt * step1
    theta[2] += dt * step2
    n = np.sqrt(theta[0] * theta[0] + theta[1] * theta[1] + theta[2] * theta[2])
    if n > bound:
        for i in range(3):
            theta[i] *= bound / n
        acted = True
    return acted


@njit(cache=True, nogil=True)
def _project_batch(theta, y, gamma, bound, dt, acted):
    for b in range(theta.shape[0]):
        acted[b] = _project_row(theta[b], y[b], gamma, bound, dt)


def project_ball(theta, y, gamma, bound, dt):
    """One discrete step of the projected adaptation θ̂̇ = Γ Proj_B(y), Goodarzi et al. 2015.

    Parameters
    ----------
    theta, y : array_like, shape (B, 3)
        Estimates before the step, and the adaptation drive (e.g. e_v + c1 e_x).
    gamma : array_like, shape (3,)
        Per-axis rates Γ.
    bound : float
        Radius B of the ball the estimate is kept in.
    dt : float
        Step, s.

    Returns
    -------
    theta : ndarray, shape (B, 3)
        The estimates after the step, each of norm ≤ ``bound``.
    acted : ndarray of bool, shape (B,)
        Where the projection changed the step.

    Examples
    --------
    >>> th, acted = project_ball([[1.0, 0.0, 0.0]], [[5.0, 1.0, 0.0]], [1.0, 1.0, 1.0], 1.0, 0.1)
    >>> np.round(th, 6).tolist(), acted.tolist()   # the radial part of the step is removed
    ([[0.995037, 0.099504, 0.0]], [True])
    """
    th = np.array(np.atleast_2d(theta), dtype=float, order="C")
    yy = np.ascontiguousarray(np.broadcast_to(np.asarray(y, float), th.shape))
    acted = np.empty(th.shape[0], dtype=np.bool_)
    _project_batch(th, yy, np.ascontiguousarray(gamma, dtype=float), float(bound), float(dt),
                   acted)
    return th, acted


class GeoARecord(NamedTuple):
    """:class:`GeoA`'s gains record: se3's constants and the adaptation's."""

    G: np.ndarray
    P: np.ndarray
    g_in: np.ndarray
    u1_min: np.ndarray
    tan_tilt: float
    dt: float
    feedforward: int
    gamma_x: np.ndarray
    gamma_R: np.ndarray
    c1: np.ndarray
    c2: np.ndarray
    bound_x: float
    bound_R: float
    per_member = ("G", "P", "g_in", "u1_min", "gamma_x", "gamma_R")


class GeoAState(NamedTuple):
    """:class:`GeoA`'s state record: se3's, then θ̂_x, θ̂_R and whether each projection acted
    at the last step."""

    Rd_prev: np.ndarray
    Wd_prev: np.ndarray
    history: np.ndarray
    theta_x: np.ndarray
    theta_R: np.ndarray
    proj_x: np.ndarray
    proj_R: np.ndarray


@njit(cache=True, nogil=True, error_model="numpy")
def _geo_a_step(t, x, r, dr, ddr, g, s, u, fsig, bsig, fc, bc):
    """One step of :class:`GeoA` (module docstring): se3 (:func:`_se3_law`) on p̈_d − θ̂_x
    (its feedforward attitude from the uncompensated p̈_d), the moments less
    (W⁻¹θ̂_R)/g0, then both projected updates with this step's errors; θ̂_x, θ̂_R after
    se3's signals, the projection flags after ``tilt_limited``."""
    B = x.shape[0]
    ddr_c = np.empty((B, 4))
    for b in range(B):
        rb = b if ddr.shape[0] > 1 else 0
        for i in range(4):
            ddr_c[b, i] = ddr[rb, i] - s.theta_x[b, i] if i < 3 else ddr[rb, i]
    _se3_law(x, r, dr, ddr_c, ddr, g.G, g.P, g.g_in, g.u1_min, g.tan_tilt, g.dt,
             g.feedforward, s.history, s.Rd_prev, s.Wd_prev, u, fsig, bsig, fc, bc)
    W = np.empty((3, 3))
    LU = np.empty((3, 3))
    comp = np.empty(3)
    y = np.empty(3)
    for b in range(B):
        xb = x[b]
        gi = g.g_in[b if g.g_in.shape[0] > 1 else 0]
        _rate_matrix_row(W, xb[3], xb[4])
        _solve3_row(comp, W, s.theta_R[b], LU)
        for i in range(3):
            u[b, 1 + i] -= comp[i] / gi[1 + i]
            fsig[b, fc + _N_FLOAT + i] = s.theta_x[b, i]
            fsig[b, fc + _N_FLOAT + 3 + i] = s.theta_R[b, i]
        rb = b if r.shape[0] > 1 else 0
        drb = b if dr.shape[0] > 1 else 0
        for i in range(3):
            ex, ev = tracking_error_row(xb, i, r[rb, i], dr[drb, i])
            y[i] = ev + g.c1[i] * ex
        s.proj_x[b] = _project_row(s.theta_x[b], y, g.gamma_x[b if g.gamma_x.shape[0] > 1
                                                             else 0], g.bound_x, g.dt)
        for i in range(3):
            y[i] = fsig[b, fc + 9 + i] + g.c2[i] * fsig[b, fc + 6 + i]  # e_Ω + c2 e_R
        s.proj_R[b] = _project_row(s.theta_R[b], y, g.gamma_R[b if g.gamma_R.shape[0] > 1
                                                             else 0], g.bound_R, g.dt)
        bsig[b, bc + 1] = s.proj_x[b]
        bsig[b, bc + 2] = s.proj_R[b]


@dataclasses.dataclass(frozen=True)
class GeoAGains(SE3Gains):
    """Gains of :class:`GeoA`: those of se3 (:class:`SE3Gains`) plus the adaptation.

    Defaults: se3's, with Γ = k/2 and c = √k/2 of se3's default k_x and k_R (the ``auto``
    rule's placement, :mod:`quadsmc.model.autogains`).

    Parameters
    ----------
    gamma_x : adaptation rates Γ_x of θ̂_x per axis ``[x, y, z]``, 1/s² (0 switches it off).
    gamma_R : adaptation rates Γ_R of θ̂_R per body axis, 1/s² (0 switches it off).
    c1 : weight of e_x in θ̂_x's drive e_v + c1 e_x, 1/s, per axis.
    c2 : weight of e_R in θ̂_R's drive e_Ω + c2 e_R, 1/s, per body axis.
    bound_x : radius B_x of θ̂_x's ball, m/s²; unset: from the vehicle (module docstring).
    bound_R : radius B_R of θ̂_R's ball, rad/s²; unset: from the vehicle.
    """

    gamma_x: float | tuple = (2.0, 2.0, 8.0)
    gamma_R: float | tuple = (112.5, 112.5, 32.0)
    c1: float | tuple = (1.0, 1.0, 2.0)
    c2: float | tuple = (7.5, 7.5, 4.0)
    bound_x: float | None = None
    bound_R: float | None = None

    def __post_init__(self):
        super().__post_init__()
        self.check_positive("gamma_x", "gamma_R", "c1", "c2", strict=False)
        for name in ("bound_x", "bound_R"):
            v = getattr(self, name)
            if v is not None and not (np.isscalar(v) and np.isfinite(v) and v > 0):
                raise ValueError(f"gain {name} = {v!r}: expected a number > 0 or unset "
                                 "(the vehicle's)")


def vehicle_bounds(p, tilt_max: float, kR) -> tuple[float, float]:
    """``(B_x, B_R)`` of the module docstring for the nominal vehicle ``p``.

    Examples
    --------
    >>> from quadsmc.model.vehicles import preset
    >>> bx, bR = vehicle_bounds(preset("labbadi"), np.deg2rad(45.0), 225.0)
    >>> round(bx, 3), round(bR, 1)   # the tilt limit binds before the thrust margin
    (9.81, 181.5)
    """
    first = lambda name: float(np.asarray(getattr(p, name), float).ravel()[0])  # noqa: E731
    g = first("g")
    tilt = g * np.tan(tilt_max)
    if not (p.has_rotors and np.isfinite(first("omega_max"))):
        return float(tilt), float(_THETA_REF * np.min(kR))
    m, Kp = first("m"), first("Kp")
    w_min, w_max = first("omega_min") ** 2, first("omega_max") ** 2
    w_h = m * g / (4 * Kp)
    delta = max(min(w_max - w_h, w_h - w_min), 0.0)
    margin = (4 * Kp * w_max / (m * g) - 1.0) * g
    return float(min(tilt, margin)), float(2 * first("l") * Kp * delta / first("Ix"))


@register("geo-a", "vehicle")
class GeoA(SE3):
    """se3 (Lee et al. 2010) with Goodarzi, Lee & Lee's (2015) adaptive disturbance
    estimates θ̂_x, θ̂_R and their projection bounds, whole vehicle.

    Parameters
    ----------
    params : QuadParams
        Nominal parameters.
    dt : float
        Control step, s.
    **gains
        Fields of :class:`GeoAGains`.

    Notes
    -----
    The law is the kernel :func:`_geo_a_step` (se3's kernel plus the adaptation), on the
    Python path and in the compiled loop alike. Logged signals: se3's, plus ``theta_x``
    (B, 3) θ̂_x, m/s², ``theta_R`` (B, 3) θ̂_R, rad/s², both as used at that step, and
    ``proj_x``, ``proj_R`` (B,) bool, where the projection acted in the update.
    """

    name = "geo-a"
    summary = "adaptive geometric SE(3) (Goodarzi, Lee & Lee 2015): disturbance estimates, projection"
    auto_rule = staticmethod(_geo_a)
    tunable = ("kx", "kv", "kR", "kOmega", "gamma_x", "gamma_R")
    Gains = GeoAGains
    member_gains = False
    compiled = CompiledLaw(step=_geo_a_step, signals=(
        *SE3.compiled.signals, ("theta_x", False, 3), ("theta_R", False, 3),
        ("proj_x", True, 0), ("proj_R", True, 0)))

    def _setup(self):
        super()._setup()
        gn = self.gains
        f = np.ascontiguousarray
        self._gamma_x = f(channel_gain(gn.gamma_x, 3, "gamma_x"))
        self._gamma_R = f(channel_gain(gn.gamma_R, 3, "gamma_R"))
        self._c1 = f(channel_gain(gn.c1, 3, "c1"))
        self._c2 = f(channel_gain(gn.c2, 3, "c2"))
        bx, bR = vehicle_bounds(self.params, gn.tilt_max, self.g_arr["kR"])
        self.bound_x = float(gn.bound_x) if gn.bound_x is not None else bx
        self.bound_R = float(gn.bound_R) if gn.bound_R is not None else bR
        if not (self.bound_x > 0 and self.bound_R > 0):
            raise ValueError(f"geo-a bounds from vehicle {self.params.name!r}: bound_x = "
                             f"{self.bound_x:g}, bound_R = {self.bound_R:g}; expected > 0 "
                             "(set gains bound_x, bound_R)")

    def init(self, batch: int) -> ControllerState:
        """se3's state and zero estimates."""
        st = super().init(batch)
        st.adapt = ControllerState(theta_x=np.zeros((batch, 3)), theta_R=np.zeros((batch, 3)),
                                   proj_x=np.zeros(batch, np.bool_),
                                   proj_R=np.zeros(batch, np.bool_))
        return st

    def compiled_records(self, state, batch):
        """The records of the compiled loop over ``state``'s arrays."""
        se3_gains, se3_state = super().compiled_records(state, batch)
        a = state.adapt
        gains = GeoARecord(*se3_gains, self._gamma_x[None], self._gamma_R[None], self._c1,
                           self._c2, self.bound_x, self.bound_R)
        return gains, GeoAState(*se3_state, a.theta_x, a.theta_R, a.proj_x, a.proj_R)

    def step(self, t, x, ref: Track, state: ControllerState):
        """se3 on the compensated reference and moments, then the adaptation
        (:func:`_geo_a_step`); ``u`` (B, 4)."""
        batch = x.shape[0]
        f = np.ascontiguousarray
        g, s = self.compiled_records(state, batch)
        u = np.empty((batch, 4))
        fsig, bsig = signal_blocks(type(self).compiled, state.signals, batch)
        _geo_a_step(float(t), f(x, dtype=float), f(ref.r, dtype=float), f(ref.dr, dtype=float),
                    f(ref.ddr, dtype=float), g, s, u, fsig, bsig, 0, 0)
        return u, state
