"""Anti-windup of SPEC §14.2: integrating elements that respect the applied input.

A channel is saturated at a step when its applied input differs from its command by more than
``1e-9 · max(1, |u_cmd|)``; its *direction* is ``sign(u_cmd − u_applied)`` (+1: the law asked
for more than it got). The loop hands each controller the applied input after every step
(:meth:`quadsmc.controllers.base.VehicleController.applied`); the next step's integrators then

- ``conditional`` — stop integrating when the increment would move the command further in the
  saturated direction (:func:`deepens`): used for the estimators and the fractional integral
  (NN-FISMC's D^(σ−1)e input, the RBF weight laws, ABFTSMC's bound), where a correction toward
  the applied input would bias what they estimate;
- ``backcalc`` — add ``(u_applied − u_cmd) / (T_t · ∂u/∂I)`` to the integrator's rate
  (Åström & Hägglund), for plain integrals that enter u linearly with a known gain (the PID
  integrators, the RISE integral);
- ``applied`` — for laws whose internal model takes the input (ADRC's extended-state
  observer, INDI's input filter, L1's state predictor): that model is driven by the applied
  input instead of the command; they have no separate integrator to hold (their own modules).

``off`` (default of every controller, the paper's reproduction) changes nothing; scenarios in
``rotors`` mode and on RotorPy switch each controller to its own scheme (its class attribute
``anti_windup_scheme``). FSMC and SE3 integrate nothing, so they have no such option.

Examples
--------
>>> import numpy as np
>>> d = saturation_direction(np.array([[10.0, 1.0]]), np.array([[8.0, 1.0]]))
>>> d.tolist()
[[1.0, 0.0]]
>>> deepens(d, np.array([[1.0, -1.0]])).tolist()
[[True, False]]
"""

from __future__ import annotations

import numpy as np

__all__ = ["ANTI_WINDUP_MODES", "saturation_direction", "deepens", "check_anti_windup",
           "SaturationMemory"]

#: Values of a controller's ``anti_windup`` gain.
ANTI_WINDUP_MODES = ("off", "conditional", "backcalc")


def saturation_direction(u_cmd, u_applied) -> np.ndarray:
    """``sign(u_cmd − u_applied)`` where the channel is saturated (SPEC §14.2), else 0.

    Parameters
    ----------
    u_cmd, u_applied : ndarray, shape (B, n)

    Returns
    -------
    ndarray, shape (B, n), entries in {−1, 0, +1}
    """
    u_cmd = np.asarray(u_cmd, float)
    diff = u_cmd - np.asarray(u_applied, float)
    sat = np.abs(diff) > 1e-9 * np.maximum(1.0, np.abs(u_cmd))
    return np.where(sat, np.sign(diff), 0.0)


def deepens(direction, effect) -> np.ndarray:
    """True where an increment whose effect on u has sign ``effect`` deepens the saturation.

    Parameters
    ----------
    direction : ndarray, shape (B, n)
        From :func:`saturation_direction`.
    effect : ndarray, shape (B, n)
        Any number with the sign of the increment's effect on the command.
    """
    return direction * effect > 0.0


def check_anti_windup(value, allowed, controller: str):
    """Raise ``ValueError`` naming the gain when ``value`` is not one of ``allowed``."""
    if value not in allowed:
        raise ValueError(f"gain anti_windup = {value!r}: expected one of {', '.join(allowed)} "
                         f"for controller {controller!r}")


class SaturationMemory:
    """Controller mixin: :meth:`applied` keeps, when the ``anti_windup`` gain is not ``off``,
    the saturation direction ``state.sat_dir`` and ``state.excess = u_applied − u_cmd`` (zero
    on unsaturated channels) for the next step's integrators. ``init`` must create both."""

    def applied(self, u_cmd, u_applied, state):
        if self.gains.anti_windup != "off":
            state.sat_dir = saturation_direction(u_cmd, u_applied)
            state.excess = np.where(state.sat_dir != 0.0, np.asarray(u_applied) - u_cmd, 0.0)
