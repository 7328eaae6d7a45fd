"""Action modes and the observation of the environments.

**Actions** are ``Box(−1, 1, (4,), float32)`` in every mode, mapped to a command
``u = [u1, u2, u3, u4]`` (SPEC §1) that the plant then allocates to its rotors
(SPEC §14.1, with their limits and lag):

``rotors``
    Commanded rotor speeds, ``ω_i = ω_min + (a_i + 1)/2 · (ω_max − ω_min)`` (the nominal
    vehicle's limits), mixed to ``u`` by the nominal ``K_p``, ``C_d`` (SPEC §2).
``rates``
    Collective thrust ``u1 = (a_0 + 1)/2 · 4 K_p ω_max²`` and body rates
    ``(p, q, r)_c = a_{1:4} · rate_max`` (default 6 rad/s), tracked by a proportional
    inner loop: the commanded body rates become Euler rates through the ZYX kinematics,
    and ``u2 = (I_x/l) k (φ̇_c − φ̇)``, ``u3 = (I_y/l) k (θ̇_c − θ̇)``, ``u4 = I_z k (ψ̇_c − ψ̇)``
    with the nominal inertia and ``k = rate_gain`` (default 20 1/s, a first-order rate
    response of 50 ms, slower than the 20 ms motor lag of the benchmark vehicle).
``residual``
    ``u = u_c + residual_scale · S ⊙ a``: the command ``u_c`` of a registered controller
    (its compiled step, on the measured state and the reference) plus the scaled action,
    before allocation; the controller's anti-windup sees the summed command and what the
    rotors let through of it (SPEC §14.2). ``S`` is :func:`input_scale`; with ``a = 0`` the
    flight is the controller's own, to the bit.

**Observation** (``float32``, measured state: delay and sensor noise as the controller
sees them), entries:

====== ==========================================================================
0–2    position error ``Rᵀ(p − p_r)`` in body axes, m (R: ZYX attitude, body to world)
3–5    velocity error ``Rᵀ(v − ṗ_r)`` in body axes, m/s
6–8    roll φ, pitch θ, yaw error ``ψ − ψ_r`` wrapped to (−π, π], rad
9–11   body rates ``p, q, r``, rad/s
12–14  reference acceleration ``Rᵀ p̈_r`` in body axes, m/s²
15–18  the previous action
19–    (``estimates=True``, residual mode) the controller's declared estimates
       (:meth:`~quadsmc.controllers.base.VehicleController.estimates`), as it logs them
====== ==========================================================================
"""

from __future__ import annotations

import numpy as np

from quadsmc.envs.kernels import RATES, RESIDUAL, ROTORS

__all__ = ["MODES", "OBS_BASE", "input_scale", "mode_code"]

#: Action modes by name.
MODES = {"rotors": ROTORS, "rates": RATES, "residual": RESIDUAL}
#: Observation entries before the previous action.
OBS_BASE = 15
#: Default bound of the commanded body rates in ``rates`` mode, rad/s.
RATE_MAX = 6.0
#: Default gain of the ``rates`` mode's inner P loop, 1/s.
RATE_GAIN = 20.0
#: Default ``residual_scale``: 20 % of the hover input (SPEC §15.5).
RESIDUAL_SCALE = 0.2


def mode_code(mode: str) -> int:
    """The kernel's code of an action mode.

    Raises
    ------
    ValueError
        An unknown mode, named with the known ones.
    """
    if mode not in MODES:
        raise ValueError(f"mode = {mode!r}: unknown action mode; expected one of {', '.join(MODES)}")
    return MODES[mode]


def input_scale(p) -> np.ndarray:
    """``S = [m₀g, m₀g/4, m₀g/4, m₀g C_d/(4 K_p)]``: hover thrust, one rotor's hover thrust
    (roll and pitch force differences) and its drag moment (yaw), of the nominal vehicle ``p``.

    Examples
    --------
    >>> from quadsmc.model.vehicles import preset
    >>> S = input_scale(preset("labbadi"))
    >>> round(float(S[0] / S[1]), 6)
    4.0
    """
    w = float(np.asarray(p.m).ravel()[0]) * float(p.g)
    return np.array([w, w / 4, w / 4, w * float(p.Cd) / (4 * float(p.Kp))])
