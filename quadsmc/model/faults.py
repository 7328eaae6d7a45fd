"""Faults, measurement delay and external wrenches of SPEC §14.6, written once for both plants.

- **Payload**: the true mass ``m(t) = m·(1 + Δm·H(t − t_f))``; the controllers keep m0.
- **Motor loss of effectiveness**: rotor j's K_p and C_d scaled by ``(1 − η_j)`` from t_f; the
  allocation does not know. Both coefficients scale alike, so the applied input is
  ``u = M diag(1 − η) M⁻¹ u_healthy`` (:func:`quadsmc.model.plant.degrade`): what the healthy rotors would have
  given, each rotor's share scaled.
- **External force and torque**: a constant force ``F`` (world axes, N) and torque ``τ``
  (body axes, N·m); on the SPEC §2 model they are the additive accelerations
  ``δ = [F/m(t), τ_x/I_x, τ_y/I_y, τ_z/I_z]`` (the model's attitude channels take body
  torques over the inertia, as ``l u2 / I_x`` does).
- **Measurement delay**: the controller at t_k sees the (noisy) state of ``t_k − τ``, τ a whole
  number of plant steps, from a ring buffer (:class:`DelayLine`); the first τ steps see the
  initial state.

On RotorPy (:mod:`quadsmc.plants.rotorpy`) the same :class:`Faults` act through the vehicle's
parameters: the mass, per-rotor thrust and drag-torque coefficients, the world force added to
its weight and the body torque to its moment. Multi-rate control lives in the cascade
(:class:`quadsmc.controllers.CascadeConfig` ``position_every``).

Examples
--------
>>> import numpy as np
>>> f = Faults(payload=0.3, payload_t=5.0)
>>> float(f.mass_factor(4.999)), float(f.mass_factor(5.0))
(1.0, 1.3)
>>> line = DelayLine(2, np.zeros((1, 12)))
>>> for i in range(1, 4):
...     line.push(np.full((1, 12), float(i)))
>>> float(line.read()[0, 0])  # pushed 1, 2, 3: two steps back is 1
1.0
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["Faults", "DelayLine", "FAULT_STREAM"]

#: Last entry of the SeedSequence of a member's fault draws (directions of force and torque),
#: after the campaign's streams (uncertainty, disturbance, initial, sensors).
FAULT_STREAM = 4


@dataclasses.dataclass(frozen=True)
class Faults:
    """What goes wrong on the true plant (SPEC §14.6); the controllers are not told.

    Parameters
    ----------
    payload : float
        Δm, the relative mass added at ``payload_t`` (0.3: the true mass × 1.3).
    payload_t : float
        t_f of the payload step, s.
    motor_loss : array_like, shape (4,)
        η_j, the lost fraction of rotor j's thrust and drag torque from ``motor_loss_t``.
    motor_loss_t : float
        t_f of the motor loss, s.
    force : array_like, shape (3,) or (B, 3)
        Constant external force, world axes, N.
    torque : array_like, shape (3,) or (B, 3)
        Constant external torque, body axes, N·m.
    """

    payload: float = 0.0
    payload_t: float = 0.0
    motor_loss: tuple = (0.0, 0.0, 0.0, 0.0)
    motor_loss_t: float = 0.0
    force: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((1, 3)))
    torque: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((1, 3)))

    def __post_init__(self):
        eta = np.asarray(self.motor_loss, float)
        if eta.shape != (4,) or np.any(~np.isfinite(eta)) or np.any((eta < 0) | (eta >= 1)):
            raise ValueError(f"faults.motor_loss = {self.motor_loss!r}: expected 4 fractions "
                             "in [0, 1)")
        if not (np.isfinite(self.payload) and self.payload > -1):
            raise ValueError(f"faults.payload = {self.payload!r}: expected a number > -1")
        for name in ("force", "torque"):
            v = np.atleast_2d(np.asarray(getattr(self, name), float))
            if v.ndim != 2 or v.shape[1] != 3 or not np.all(np.isfinite(v)):
                raise ValueError(f"faults.{name} = {getattr(self, name)!r}: expected 3 finite "
                                 "numbers (or one row of 3 per member)")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "motor_loss", tuple(float(e) for e in eta))

    @property
    def active(self) -> bool:
        """Whether any fault is set."""
        return bool(self.payload != 0 or any(self.motor_loss) or np.any(self.force)
                    or np.any(self.torque))

    @property
    def has_wrench(self) -> bool:
        return bool(np.any(self.force) or np.any(self.torque))

    def mass_factor(self, t: float) -> float:
        """``m(t) / m``: ``1 + Δm·H(t − t_f)``."""
        return 1.0 + (self.payload if t >= self.payload_t else 0.0)

    def efficiency(self, t: float) -> np.ndarray | None:
        """``1 − η_j`` per rotor at ``t``, shape (4,); ``None`` while every rotor is healthy."""
        if t < self.motor_loss_t or not any(self.motor_loss):
            return None
        return 1.0 - np.asarray(self.motor_loss)

    def accelerations(self, P: np.ndarray, t: float) -> np.ndarray:
        """The external wrench as additive accelerations on ``[x, y, z, φ, θ, ψ]``, (B|1, 6).

        ``P`` holds the packed true parameters (B|1, 13) at ``t`` (mass already stepped).
        """
        F, T = self.force, self.torque
        m, I = P[:, 0:1], P[:, 2:5]
        return np.concatenate([F / m, T / I], axis=1)

    def with_mass(self, P: np.ndarray, t: float) -> np.ndarray:
        """Packed parameters ``P`` (B|1, 13) with the mass of ``t``."""
        k = self.mass_factor(t)
        if k == 1.0:
            return P
        out = P.copy()
        out[:, 0] *= k
        return out


class DelayLine:
    """A ring buffer of the last ``tau + 1`` plant states (SPEC §14.6 measurement delay).

    :meth:`push` after every plant step; :meth:`read` gives the state ``tau`` steps before the
    last one pushed, or the initial state while fewer than ``tau`` steps have been flown.

    Parameters
    ----------
    tau : int
        Delay in plant steps (0: no delay).
    x0 : ndarray, shape (B, 12)
        Initial state.
    """

    def __init__(self, tau: int, x0: np.ndarray):
        self.tau = int(tau)
        self._buf = np.repeat(np.asarray(x0, float)[None], self.tau + 1, axis=0)
        self._i = 0

    def push(self, x: np.ndarray) -> None:
        self._i += 1
        self._buf[self._i % (self.tau + 1)] = x

    def read(self) -> np.ndarray:
        return self._buf[max(self._i - self.tau, 0) % (self.tau + 1)].copy()
