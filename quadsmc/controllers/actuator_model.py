"""The nominal actuator model of the laws whose internal model takes the input (INDI's input
filter, ADRC's extended state observer): a first-order motor lag ``1/(τ s + 1)``.

With a motor lag the vehicle answers what the rotors deliver, the input through that lag, not
the input itself; a law that predicts the vehicle from its input (INDI's increment, ADRC's
b0 u) must see the same lag or it books the lag's transient as disturbance. τ is the gain
``tau_act`` of those laws, by default the nominal vehicle's τ_m (the ``[actuators] tau_m``
the controllers know, ``Actuators.limits``); τ = 0 is no lag.

Exact zero-order hold: with the input u held over a control step dt, the lag's output a
moves as ``a_{k+1} = u_k + (a_k − u_k) λ``, ``λ = e^{−dt/τ}`` (:func:`lag_factor`; λ = 0 for
τ = 0, the identity ``a_{k+1} = u_k``). INDI applies this step to its input filter's sample;
ADRC carries a as a fourth observer state in its own ZOH step
(:func:`quadsmc.controllers.adrc.eso_matrices`), whose lag block is this same λ.

Examples
--------
>>> from quadsmc.model.vehicles import preset
>>> tau = actuator_tau(preset("labbadi").replace(tau_m=0.02), None)
>>> tau, round(lag_factor(tau, 0.002), 6)
(0.02, 0.904837)
>>> lag_factor(0.0, 0.002)
0.0
"""

from __future__ import annotations

import numpy as np

__all__ = ["actuator_tau", "lag_factor"]


def actuator_tau(params, tau_act: float | None) -> float:
    """τ of the actuator model: the gain ``tau_act``, or the nominal vehicle's τ_m when it is
    ``None`` (the laws' default), s."""
    return float(np.asarray(params.tau_m if tau_act is None else tau_act).ravel()[0])


def lag_factor(tau: float, dt: float) -> float:
    """λ = e^{−dt/τ} of the exact ZOH step ``a_{k+1} = u_k + (a_k − u_k) λ``; 0 for τ = 0."""
    return float(np.exp(-dt / tau)) if tau > 0 else 0.0
