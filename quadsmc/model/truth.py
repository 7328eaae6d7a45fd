"""The truth an estimator is scored against (SPEC §14.3), from the true plant of SPEC §2–§3.

Per control step k, from the true state x_k, the applied input u_k, the true parameters, the
disturbance δ(t_k) and Ω_r of the applied rotor speeds, :func:`estimator_truth` evaluates the
model :func:`quadsmc.model.plant._accelerations` (never a second copy of it) and returns:

================  ============  ===========================================================
name              shape         what it is (SPEC §14.3)
================  ============  ===========================================================
``truth.F``       (B, 4)        F_i on ``[z, φ, θ, ψ]``: all of (1)–(4) but the input term,
                                the disturbance included (what NN-FISMC's F̂ targets)
``truth.g``       (B, 4)        g_i, the true input gain of §3 (what ĝ targets)
``truth.D``       (B, 2)        D on ``[x, y]`` = (f2 − f2,0) + (g2 − g2,0) u_xy + δ2, with
                                g2,0 = u1/m0: the part of Ṅ the nominal model misses (what
                                the Ŵᵀβ of NN-BFTSMC and NN-PD-SMC targets)
``truth.adrc``    (B, 4)        ÿ − b0 u on ``[z, φ, θ, ψ]``, b0 = g_i,0 (nominal §3 gain):
                                the total disturbance an ESO's z3 targets (SPEC §14.4)
``truth.adrc_xy`` (B, 2)        ÿ − b0 u_xy on ``[x, y]``, b0 = u1/m0 (= D + f2,0)
================  ============  ===========================================================

u_xy is that of the true attitude (SPEC §3), u1 the applied thrust. Each quantity is a
difference of model evaluations: F = ẍ_true(u = 0) (the input term is linear in u), D = the
true minus the nominal ẍ, ÿ with the applied input and the disturbance, so the model is
written once in :mod:`quadsmc.model.plant`.

A plant that cannot say what these are (RotorPy: its dynamics are not this model, see
``docs/estimation.md``) gets NaN truth.

Examples
--------
>>> import numpy as np
>>> from quadsmc.model.vehicles import preset
>>> p = preset("labbadi")
>>> x = np.zeros((1, 12)); u = np.array([[p.m * p.g, 0.0, 0.0, 0.0]])
>>> tr = estimator_truth(x, u, np.zeros(1), np.zeros((1, 6)), p.packed, p.packed)
>>> round(float(tr["truth.F"][0, 0]), 3), round(float(tr["truth.g"][0, 0] * p.m), 3)
(-9.81, 1.0)
>>> float(np.abs(tr["truth.D"]).max())
0.0
"""

from __future__ import annotations

import numpy as np
from numba import njit

from quadsmc.model.plant import _rhs_at

__all__ = ["TRUTH_SIGNALS", "TRUTH_CHANNELS", "estimator_truth", "TruthLog"]

#: Truth signal names, in the order :func:`estimator_truth` returns them.
TRUTH_SIGNALS = ("truth.F", "truth.g", "truth.D", "truth.adrc", "truth.adrc_xy")

#: Channels of each truth signal.
TRUTH_CHANNELS = {
    "truth.F": ("z", "phi", "theta", "psi"),
    "truth.g": ("z", "phi", "theta", "psi"),
    "truth.D": ("x", "y"),
    "truth.adrc": ("z", "phi", "theta", "psi"),
    "truth.adrc_xy": ("x", "y"),
}


@njit(cache=True, nogil=True)
def _truth_rows(x, u, omega_r, d, P, P0, F, g, D, f, fxy):
    """SPEC §14.3 for every member (compiled); outputs written in place.

    Four :func:`quadsmc.model.plant._rhs_at` evaluations per member, true and nominal model, each
    with no input and with a unit input. (1)–(6) are affine in u, and each acceleration sees
    one input (z, φ, θ, ψ: u1…u4; x, y: u1), so the difference of the two is that input's
    gain and ÿ with the applied input is drift + gain · u.

    Shapes: ``x`` (B, 12); ``u`` (B, 4) applied; ``omega_r`` (B,); ``d`` (B or 1, 6);
    ``P`` (B or 1, 13) true and ``P0`` (1, 13) nominal packed parameters.
    """
    B = x.shape[0]
    zero_u = np.zeros((1, 4))
    unit_u = np.ones((1, 4))
    zero_d = np.zeros((1, 6))
    row = np.arange(4)  # runtime row indices: literals would compile _rhs_at once per call
    ev = np.empty((4, 12))   # rows: true no input (F_i on [z, φ, θ, ψ], f2 + δ2 on [x, y]),
    drift, unit, nom0, nom1 = ev[0], ev[1], ev[2], ev[3]  # true unit input, nominal no input
    for b in range(B):       # and no disturbance (f2,0), nominal unit input (g_i,0 = b0)
        pb = b if P.shape[0] > 1 else 0
        db = b if d.shape[0] > 1 else 0
        _rhs_at(ev, row[0], x, b, zero_u, row[0], omega_r[b], d, db, P, pb)
        _rhs_at(ev, row[1], x, b, unit_u, row[0], omega_r[b], d, db, P, pb)
        _rhs_at(ev, row[2], x, b, zero_u, row[0], 0.0, zero_d, row[0], P0, row[0])
        _rhs_at(ev, row[3], x, b, unit_u, row[0], 0.0, zero_d, row[0], P0, row[0])
        for i in range(4):
            gi = unit[8 + i] - drift[8 + i]
            F[b, i] = drift[8 + i]
            g[b, i] = gi
            # ÿ − b0 u = F + g u − g0 u
            f[b, i] = drift[8 + i] + (gi - (nom1[8 + i] - nom0[8 + i])) * u[b, i]
        u1 = u[b, 0]
        for i in range(2):
            accel = drift[6 + i] + (unit[6 + i] - drift[6 + i]) * u1     # the plant's Ṅ
            nominal_input = (nom1[6 + i] - nom0[6 + i]) * u1              # g2,0 u_xy
            D[b, i] = accel - nom0[6 + i] - nominal_input
            fxy[b, i] = accel - nominal_input


def estimator_truth(x, u, omega_r, delta, P, P0) -> dict[str, np.ndarray]:
    """The truth of SPEC §14.3 at one control step, for every member.

    Parameters
    ----------
    x : ndarray, shape (B, 12)
        True state at the step (not the measured one).
    u : ndarray, shape (B, 4)
        Applied input of the step (what the plant received).
    omega_r : ndarray, shape (B,)
        Ω_r of the applied rotor speeds, rad/s.
    delta : ndarray, shape (B or 1, 6)
        Disturbance at the step on ``[x, y, z, φ, θ, ψ]``.
    P : ndarray, shape (B or 1, 13)
        Packed true parameters (:attr:`QuadParams.packed`).
    P0 : ndarray, shape (1, 13)
        Packed nominal parameters (what the controller knows: m0, f2,0, g_i,0).

    Returns
    -------
    dict
        :data:`TRUTH_SIGNALS` → arrays (see the module table).
    """
    c = np.ascontiguousarray
    x = c(x, dtype=float)
    B = x.shape[0]
    out = [np.empty((B, 4)), np.empty((B, 4)), np.empty((B, 2)), np.empty((B, 4)),
           np.empty((B, 2))]
    _truth_rows(x, c(u, dtype=float), c(np.broadcast_to(omega_r, (B,)), dtype=float),
                c(delta, dtype=float), c(P, dtype=float), c(np.atleast_2d(P0)[:1], dtype=float),
                *out)
    return dict(zip(TRUTH_SIGNALS, out))


class TruthLog:
    """The truth of every control step, written by the kernel straight into its log arrays.

    What :func:`quadsmc.simulation.loop` keeps: arrays ``(N, B, k)`` (time-major, as the other
    signals), NaN where a step's truth is unknown (a plant that is not the SPEC §2 model).

    Parameters
    ----------
    n_steps, batch : int
    P0 : ndarray, shape (1, 13)
        Packed nominal parameters of the controller.
    fill : bool
        Start the logs at NaN (default); ``False`` leaves them unset for a caller that writes
        every step it reaches and fills the rest.
    """

    #: Bytes the log takes per member and step (every truth signal, float64).
    STEP_BYTES = 8 * sum(len(c) for c in TRUTH_CHANNELS.values())

    def __init__(self, n_steps: int, batch: int, P0, fill: bool = True):
        make = (lambda shape: np.full(shape, np.nan)) if fill else np.empty
        self.signals = {name: make((n_steps, batch, len(TRUTH_CHANNELS[name])))
                        for name in TRUTH_SIGNALS}
        self._out = list(self.signals.values())
        self._P0 = np.ascontiguousarray(np.atleast_2d(P0)[:1], dtype=float)

    def record(self, k: int, x, u, inputs) -> None:
        """Step k's truth from the true state ``x``, the applied ``u`` and
        ``inputs = plant.truth_inputs()`` (``None``: left NaN)."""
        if inputs is None:
            return
        P, omega_r, delta = inputs
        _truth_rows(x, u, omega_r, delta, P, self._P0, *(a[k] for a in self._out))
