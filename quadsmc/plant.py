"""The rigid quadrotor of SPEC §2: equations (1)–(6) as corrected, rotor mixing and actuators.

State layout (SPEC §1), shape ``(B, 12)``::

    [x, y, z, φ, θ, ψ, ẋ, ẏ, ż, φ̇, θ̇, ψ̇]

Inputs ``u = [u1, u2, u3, u4]``, shape ``(B, 4)``: total thrust (N), roll and pitch force
differences (N, acting on the arm length l) and yaw moment (N·m). Disturbances ``δ``, shape
``(B, 6)``, are additive accelerations on ``[x, y, z, φ, θ, ψ]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .vehicles import QuadParams

__all__ = [
    "STATE_NAMES",
    "DISTURBANCE_CHANNELS",
    "quad_rhs",
    "subsystem_terms",
    "mix",
    "unmix",
    "rotor_spin",
    "Actuators",
    "ActuatorState",
]

STATE_NAMES = ("x", "y", "z", "phi", "theta", "psi",
               "vx", "vy", "vz", "p_phi", "p_theta", "p_psi")
DISTURBANCE_CHANNELS = ("x", "y", "z", "phi", "theta", "psi")


def quad_rhs(t, x, u, omega_r, delta, p: QuadParams):
    """Time derivative of the state, SPEC eq. (1)–(6) with the corrections of SPEC §13.

    Parameters
    ----------
    t : float
        Time, s (the model is time-invariant; kept for the integrator's signature).
    x : ndarray, shape (B, 12)
        State.
    u : ndarray, shape (B, 4)
        Applied inputs ``[u1, u2, u3, u4]`` (N, N, N, N·m).
    omega_r : ndarray, shape (B,)
        Net rotor spin Ω_r = ω1 + ω3 − ω2 − ω4, rad/s.
    delta : ndarray, shape (B, 6)
        Additive accelerations on ``[x, y, z, φ, θ, ψ]`` (m/s², rad/s²).
    p : QuadParams
        True vehicle parameters (floats or ``(B,)`` arrays).

    Returns
    -------
    ndarray, shape (B, 12)

    Examples
    --------
    >>> import numpy as np
    >>> from quadsmc.vehicles import preset
    >>> p = preset("labbadi")
    >>> x = np.zeros((1, 12)); u = np.array([[p.m * p.g, 0, 0, 0]])
    >>> float(np.abs(quad_rhs(0.0, x, u, np.zeros(1), np.zeros((1, 6)), p)).max())
    0.0
    """
    phi, theta, psi = x[:, 3], x[:, 4], x[:, 5]
    vx, vy, vz, dphi, dtheta, dpsi = (x[:, i] for i in range(6, 12))
    u1, u2, u3, u4 = u[:, 0], u[:, 1], u[:, 2], u[:, 3]
    cphi, sphi = np.cos(phi), np.sin(phi)
    cth, sth = np.cos(theta), np.sin(theta)
    cpsi, spsi = np.cos(psi), np.sin(psi)

    out = np.empty_like(x)
    out[:, 0:6] = x[:, 6:12]
    a = u1 / p.m
    out[:, 6] = -(p.Kx / p.m) * vx + (cphi * sth * cpsi + sphi * spsi) * a + delta[:, 0]  # (6)
    out[:, 7] = -(p.Ky / p.m) * vy + (cphi * sth * spsi - sphi * cpsi) * a + delta[:, 1]  # (5)
    out[:, 8] = -(p.Kz / p.m) * vz - p.g + cphi * cth * a + delta[:, 2]  # (4)
    out[:, 9] = (((p.Iy - p.Iz) * dtheta * dpsi - p.Jr * omega_r * dtheta
                  - p.Kphi * dphi * np.abs(dphi)) / p.Ix + (p.l / p.Ix) * u2 + delta[:, 3])  # (1)
    out[:, 10] = (((p.Iz - p.Ix) * dphi * dpsi + p.Jr * omega_r * dphi
                   - p.Ktheta * dtheta * np.abs(dtheta)) / p.Iy + (p.l / p.Iy) * u3
                  + delta[:, 4])  # (2)
    out[:, 11] = (((p.Ix - p.Iy) * dphi * dtheta - p.Kpsi * dpsi * np.abs(dpsi)) / p.Iz
                  + u4 / p.Iz + delta[:, 5])  # (3)
    return out


def subsystem_terms(x, p: QuadParams, omega_r=None):
    """Drift and input gains of the subsystems (SPEC §3, (7) and (8)) from :func:`quad_rhs`.

    Evaluating the model once with zero input and zero disturbance gives the drift, so the
    equations are written only in :func:`quad_rhs`.

    Parameters
    ----------
    x : ndarray, shape (B, 12)
    p : QuadParams
        Parameters to evaluate with (the controllers pass their nominal ones).
    omega_r : ndarray, shape (B,), optional
        Net rotor spin for the gyroscopic terms, rad/s (default 0).

    Returns
    -------
    F : ndarray, shape (B, 4)
        Drift of the fully-actuated channels ``[z, φ, θ, ψ]`` (gravity included).
    g : ndarray, shape (B, 4)
        Input gains ``[cos φ cos θ / m, l/I_x, l/I_y, 1/I_z]``.
    f2 : ndarray, shape (B, 2)
        Drift of ``[x, y]``: ``−[K_x ẋ, K_y ẏ]/m``.
    """
    batch = x.shape[0]
    if omega_r is None:
        omega_r = np.zeros(batch)
    d = quad_rhs(0.0, x, np.zeros((batch, 4)), omega_r, np.zeros((batch, 6)), p)
    ones = np.ones(batch)
    g = np.stack([np.cos(x[:, 3]) * np.cos(x[:, 4]) / p.m, ones * (p.l / p.Ix),
                  ones * (p.l / p.Iy), ones / p.Iz], axis=1)
    return d[:, 8:12], g, d[:, 6:8]


def mix(w2, p: QuadParams):
    """Inputs from squared rotor speeds, SPEC §2 plus configuration: ``u = M ω²``.

    Rotor 1 front (+x), 2 left (+y), 3 rear (−x), 4 right (−y); 1 and 3 spin counter-clockwise.

    Parameters
    ----------
    w2 : ndarray, shape (B, 4)
        Squared rotor speeds, rad²/s².
    p : QuadParams

    Returns
    -------
    ndarray, shape (B, 4)
    """
    w1, w2_, w3, w4 = w2[:, 0], w2[:, 1], w2[:, 2], w2[:, 3]
    Kp, Cd = p.Kp, p.Cd
    return np.stack([Kp * (w1 + w2_ + w3 + w4), Kp * (w2_ - w4), Kp * (w3 - w1),
                     Cd * (w2_ + w4 - w1 - w3)], axis=1)


def unmix(u, p: QuadParams):
    """Squared rotor speeds that produce ``u``: ``ω² = M⁻¹ u`` (SPEC §2), unclipped.

    Negative entries mean the command is physically infeasible.
    """
    Kp, Cd = p.Kp, p.Cd
    a = u[:, 0] / (4.0 * Kp)
    b2 = u[:, 1] / (2.0 * Kp)
    b3 = u[:, 2] / (2.0 * Kp)
    d = u[:, 3] / (4.0 * Cd)
    return np.stack([a - b3 - d, a + b2 + d, a + b3 - d, a - b2 + d], axis=1)


def rotor_spin(w):
    """Net rotor spin along +z, Ω_r = ω1 + ω3 − ω2 − ω4 (SPEC §2), shape ``(B,)``."""
    return w[:, 0] + w[:, 2] - w[:, 1] - w[:, 3]


@dataclass
class ActuatorState:
    """Motor speeds (rad/s), shape ``(B, 4)``; only the ``rotors`` mode with lag evolves it."""

    omega: np.ndarray


@dataclass(frozen=True)
class Actuators:
    """Map commanded inputs to applied inputs (SPEC §2 actuator modes).

    Parameters
    ----------
    mode : {"ideal", "rotors"}
        ``ideal`` applies the command exactly (the paper's assumption) and flags steps that
        need a negative ω²; ``rotors`` clips ω² to ``[ω_min², ω_max²]``, applies ``M ω²``
        and, with ``tau_m > 0``, a first-order motor lag on ω.
    omega_min, omega_max : float, optional
        Rotor speed limits, rad/s (default: the vehicle's).
    tau_m : float, optional
        Motor time constant, s (default: the vehicle's). The lag is integrated exactly over
        each plant step with the command held: ω ← ω_c + (ω − ω_c) e^(−dt/τ_m); the updated ω
        is applied during that step.

    Examples
    --------
    >>> import numpy as np
    >>> from quadsmc.vehicles import preset
    >>> p = preset("labbadi")
    >>> act = Actuators("ideal")
    >>> st = act.init(p, 1)
    >>> u, info = act.apply(np.array([[p.m * p.g, 0, 0, 0]]), st, p, 1e-3)
    >>> bool(info["infeasible"][0])
    False
    """

    mode: str = "ideal"
    omega_min: float | None = None
    omega_max: float | None = None
    tau_m: float | None = None

    def __post_init__(self):
        if self.mode not in ("ideal", "rotors"):
            raise ValueError(f"actuators.mode = {self.mode!r}: expected 'ideal' or 'rotors'")
        for name in ("omega_min", "omega_max", "tau_m"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v >= 0):
                raise ValueError(f"actuators.{name} = {v!r}: expected a finite number >= 0")

    def limits(self, p: QuadParams):
        lo = p.omega_min if self.omega_min is None else self.omega_min
        hi = p.omega_max if self.omega_max is None else self.omega_max
        tau = p.tau_m if self.tau_m is None else self.tau_m
        return lo, hi, tau

    def init(self, p: QuadParams, batch: int) -> ActuatorState:
        """Motors start at the hover speed (zero when the vehicle has no rotor data)."""
        w0 = p.hover_omega() if p.has_rotors else 0.0
        return ActuatorState(omega=np.broadcast_to(np.asarray(w0, float)[..., None], (batch, 4)).copy())

    def apply(self, u_cmd, state: ActuatorState, p: QuadParams, dt: float):
        """Applied inputs for one plant step.

        Returns
        -------
        u : ndarray, shape (B, 4)
            Applied inputs.
        info : dict
            ``omega_r`` (B,), ``infeasible`` (B,) bool (a negative ω² was needed),
            ``saturated`` (B,) bool (``rotors``: a rotor limit was active).
        """
        batch = u_cmd.shape[0]
        if not p.has_rotors:
            if self.mode == "rotors":
                raise ValueError(
                    f"actuators.mode = 'rotors': vehicle {p.name!r} has no rotor data (Kp, Cd); "
                    "expected mode 'ideal'")
            false = np.zeros(batch, bool)
            return u_cmd, {"omega_r": np.zeros(batch), "infeasible": false, "saturated": false}
        w2 = unmix(u_cmd, p)
        # Relative tolerance: a hover command evaluates to tiny negative ω² by rounding only.
        infeasible = np.any(w2 < -1e-9 * np.abs(w2).max(axis=1, keepdims=True), axis=1)
        if self.mode == "ideal":
            w = np.sqrt(np.maximum(w2, 0.0))
            state.omega = w
            return u_cmd, {"omega_r": rotor_spin(w), "infeasible": infeasible,
                           "saturated": np.zeros(batch, bool)}
        lo, hi, tau = self.limits(p)
        lo2 = np.asarray(lo, float) ** 2
        hi2 = np.asarray(hi, float) ** 2
        if np.ndim(lo2):
            lo2 = lo2[:, None]
        if np.ndim(hi2):
            hi2 = hi2[:, None]
        w2c = np.clip(w2, lo2, hi2)
        saturated = np.any(w2c != w2, axis=1)
        wc = np.sqrt(w2c)
        if np.any(np.asarray(tau) > 0):
            decay = np.exp(-dt / np.maximum(np.asarray(tau, float), 1e-300))
            if np.ndim(decay):
                decay = decay[:, None]
            state.omega = wc + (state.omega - wc) * decay
        else:
            state.omega = wc
        w = state.omega
        return mix(w * w, p), {"omega_r": rotor_spin(w), "infeasible": infeasible,
                               "saturated": saturated}
