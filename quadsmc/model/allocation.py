"""Rotor-feasible allocation, SPEC §14.1: roll/pitch first, thrust second, yaw last.

A command ``u = [u1, u2, u3, u4]`` maps to squared rotor speeds ``w = G u`` (``G = M⁻¹``, the
inverse of the mixer). With a symmetric vehicle the thrust column of ``G`` is uniform, so ``w``
splits into a common offset (thrust), a roll/pitch part and a yaw part::

    w_T  = G[:, 0] u1            (the same value on every rotor)
    w_rp = G[:, 1] u2 + G[:, 2] u3
    w_y  = G[:, 3] u4

and the limits ``w_min ≤ w_i ≤ w_max`` are met by, in this order (Faessler, Falanga &
Scaramuzza, RA-L 2017, §IV; PX4's sequential desaturation, ``ControlAllocationSequentialDesaturation``,
which also moves along the columns of the allocation matrix):

1. scaling ``u2, u3`` by one factor when the spread of ``w_rp`` exceeds ``w_max − w_min``
   (the direction of the tilt moment is kept). No yaw narrows that spread: rotors opposite
   each other carry the same yaw and opposite roll/pitch parts;
2. the common offset ``s`` closest to the commanded ``G[0, 0] u1`` for which some share
   ``k ∈ [0, 1]`` of the yaw part keeps ``w_min ≤ s + w_rp,i + k w_y,i ≤ w_max`` for every
   rotor;
3. the largest such ``k`` at that ``s``.

The applied squared speeds are ``w = s + w_rp + k w_y`` and the applied inputs ``M w``. A
feasible command passes unchanged (``k = 1`` at the commanded offset), and ``w`` is a
continuous, piecewise-linear function of ``u``. The same kernel serves the SPEC §2 plant
(plus configuration, :func:`plus_matrices`) and RotorPy's vehicles (any symmetric layout,
given its matrices: a uniform thrust column, a yaw column of one magnitude, two rotors of
each sign).

**Step 2 reads SPEC §14.1 differently.** SPEC fits the offset with the yaw part left out
(``w_min ≤ s + w_rp,i ≤ w_max``). Where the commanded yaw is what keeps a rotor inside its
band, that lowers or raises the thrust of a feasible command for nothing (by over half on
some); and skipping the steps for feasible commands, so that they pass, makes the thrust
jump where the yaw moment brings a command back inside (12.5 % of u1 for a 10⁻⁶ change of
u3 in the closed-form case of the tests). No continuous law passes feasible commands and
agrees with SPEC's step 2 on every infeasible one. Here the commanded yaw may make room for
the thrust first, which is SPEC's own priority (yaw is given up before thrust): roll/pitch
are SPEC's, the thrust error is never larger than with SPEC's step 2, and only yaw is
traded for thrust.

Examples
--------
>>> import numpy as np
>>> from quadsmc.model.vehicles import preset
>>> p = preset("labbadi")
>>> G, M = plus_matrices(p.Kp, p.Cd)
>>> w, u, sat = allocate(np.array([[p.m * p.g, 0.0, 0.0, 0.0]]), G, M, 0.0, p.omega_max ** 2)
>>> bool(np.allclose(u[0], [p.m * p.g, 0, 0, 0])), bool(sat.any())
(True, False)
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["ALLOCATION_MODES", "Allocator", "allocate", "plus_matrices"]

#: ``priority``: SPEC §14.1 (default); ``clip``: each rotor clipped on its own (SPEC §2's
#: original ``rotors`` mode, kept for the diagnosis ablation of docs/actuators.md).
ALLOCATION_MODES = ("priority", "clip")


@njit(cache=True, nogil=True)
def _allocate_row(u, G, M, w_min, w_max, priority, w, u_out, sat):
    """SPEC §14.1 for one vehicle: fill ``w`` (4,), ``u_out = M w`` (4,) and ``sat`` (4,) bool.

    ``sat[i]``: rotor i's unconstrained request ``(G u)_i`` lay outside ``[w_min, w_max]``.
    A request within the limits is the priorities' answer already and is returned as it is
    (bit for bit). ``priority`` False clips each rotor on its own instead (SPEC §2's
    original mode).
    """
    n = 4
    rp = np.empty(n)
    yw = np.empty(n)
    for i in range(n):
        req = G[i, 0] * u[0] + G[i, 1] * u[1] + G[i, 2] * u[2] + G[i, 3] * u[3]
        sat[i] = req < w_min or req > w_max
        w[i] = req
        rp[i] = G[i, 1] * u[1] + G[i, 2] * u[2]
        yw[i] = G[i, 3] * u[3]
    if not priority:
        for i in range(n):
            w[i] = min(max(w[i], w_min), w_max)
    elif sat[0] or sat[1] or sat[2] or sat[3]:
        # 1. roll/pitch: fit the spread into the band, direction kept
        lo, hi = rp[0], rp[0]
        for i in range(1, n):
            lo = min(lo, rp[i])
            hi = max(hi, rp[i])
        band = w_max - w_min
        if hi - lo > band:
            f = band / (hi - lo)
            for i in range(n):
                rp[i] *= f
        # 2, 3 in the yaw offset t = k·Y, +t on the rotors with a positive yaw column and −t
        # on the others (one magnitude, symmetric vehicle): the limits bound s + t to
        # [pl, ph] and s − t to [nl, nh], and yaw may be given up (|t| < |Y|) to keep thrust.
        pl, ph, nl, nh, Y = -np.inf, np.inf, -np.inf, np.inf, 0.0
        for i in range(n):
            if G[i, 3] > 0.0:
                pl, ph = max(pl, w_min - rp[i]), min(ph, w_max - rp[i])
                Y += 0.25 * yw[i]
            else:
                nl, nh = max(nl, w_min - rp[i]), min(nh, w_max - rp[i])
                Y -= 0.25 * yw[i]
        t0 = max(min(0.0, Y), 0.5 * (pl - nh))  # the t for which some s is feasible
        t1 = min(max(0.0, Y), 0.5 * (ph - nl))  # (0 among them, after step 1)
        # 2. thrust: the common offset closest to the commanded one that some yaw share in
        # [0, 1] makes feasible; the bounds of that set are the peaks of min(ph − t, nh + t)
        # and max(pl − t, nl + t) over [t0, t1]
        tp = min(max(0.5 * (ph - nh), t0), t1)
        tv = min(max(0.5 * (pl - nl), t0), t1)
        s = min(max(G[0, 0] * u[0], max(pl - tv, nl + tv)), min(ph - tp, nh + tp))
        # 3. yaw: the largest feasible share at that offset
        t = min(max(Y, max(t0, pl - s, s - nh)), min(t1, ph - s, s - nl))
        for i in range(n):
            wi = s + rp[i] + (t if G[i, 3] > 0.0 else -t)
            w[i] = min(max(wi, w_min), w_max)  # rounding only
    for j in range(n):
        acc = 0.0
        for i in range(n):
            acc += M[j, i] * w[i]
        u_out[j] = acc


@njit(cache=True, nogil=True)
def _allocate_batch(u, G, M, lim, priority, w, u_out, sat):
    """:func:`_allocate_row` for every member; ``G, M`` (B or 1, 4, 4), ``lim`` (B or 1, 2)."""
    for b in range(u.shape[0]):
        g = G[b if G.shape[0] > 1 else 0]
        m = M[b if M.shape[0] > 1 else 0]
        lm = lim[b if lim.shape[0] > 1 else 0]
        _allocate_row(u[b], g, m, lm[0], lm[1], priority, w[b], u_out[b], sat[b])


def plus_matrices(Kp, Cd):
    """``G = M⁻¹`` and the mixer ``M`` of SPEC §2's plus configuration, each ``(B or 1, 4, 4)``.

    Rows of ``G`` are rotors 1..4 (front, left, rear, right), columns ``u1..u4``; with
    ``a = 1/(4K_p)``, ``b = 1/(2K_p)``, ``c = 1/(4C_d)`` (SPEC §14.1).
    """
    Kp, Cd = (np.atleast_1d(np.asarray(v, float)) for v in np.broadcast_arrays(Kp, Cd))
    a, b, c = 1.0 / (4 * Kp), 1.0 / (2 * Kp), 1.0 / (4 * Cd)
    z = np.zeros_like(a)
    G = np.stack([np.stack([a, z, -b, -c], -1), np.stack([a, b, z, c], -1),
                  np.stack([a, z, b, -c], -1), np.stack([a, -b, z, c], -1)], -2)
    M = np.stack([np.stack([Kp, Kp, Kp, Kp], -1), np.stack([z, Kp, z, -Kp], -1),
                  np.stack([-Kp, z, Kp, z], -1), np.stack([-Cd, Cd, -Cd, Cd], -1)], -2)
    return np.ascontiguousarray(G), np.ascontiguousarray(M)


def allocate(u, G, M, w_min, w_max, mode: str = "priority"):
    """Rotor-feasible squared speeds and the inputs they produce (SPEC §14.1), all members.

    Parameters
    ----------
    u : ndarray, shape (B, 4)
        Commanded inputs ``[u1, u2, u3, u4]`` (N, N, N, N·m).
    G, M : ndarray, shape (B or 1, 4, 4) or (4, 4)
        ``w = G u`` (rows rotors) and the mixer ``u = M w``; ``G``'s first column uniform.
    w_min, w_max : float or ndarray of shape (B,)
        Squared rotor speed limits, rad²/s².
    mode : {"priority", "clip"}
        SPEC §14.1's priority allocation, or each rotor clipped on its own.

    Returns
    -------
    w : ndarray, shape (B, 4)
        Applied squared rotor speeds, within ``[w_min, w_max]``.
    u_applied : ndarray, shape (B, 4)
        ``M w``.
    saturated : ndarray of bool, shape (B, 4)
        Rotor i's unconstrained request ``(G u)_i`` was outside the limits.

    Raises
    ------
    ValueError
        Unknown ``mode``, or ``w_min ≥ w_max``.
    """
    return Allocator(G, M, w_min, w_max, mode)(u)


class Allocator:
    """:func:`allocate` with its matrices, limits and mode checked and packed once; calling
    it with ``u`` (B, 4) returns ``(w, u_applied, saturated)`` as :func:`allocate` does (for
    a plant that allocates every step).

    Examples
    --------
    >>> from quadsmc.model.vehicles import preset
    >>> p = preset("labbadi")
    >>> alloc = Allocator(*plus_matrices(p.Kp, p.Cd), 0.0, p.omega_max ** 2)
    >>> u = np.array([[p.m * p.g, 0.1, 0.0, 0.0]])
    >>> all(np.array_equal(a, b) for a, b in zip(alloc(u), allocate(u, *plus_matrices(
    ...     p.Kp, p.Cd), 0.0, p.omega_max ** 2)))
    True
    """

    def __init__(self, G, M, w_min, w_max, mode: str = "priority"):
        if mode not in ALLOCATION_MODES:
            raise ValueError(f"actuators.allocation = {mode!r}: expected one of "
                             f"{', '.join(ALLOCATION_MODES)}")
        self.G = np.ascontiguousarray(np.asarray(G, float).reshape(-1, 4, 4))
        self.M = np.ascontiguousarray(np.asarray(M, float).reshape(-1, 4, 4))
        self.lim = np.ascontiguousarray(np.stack(np.broadcast_arrays(
            np.asarray(w_min, float), np.asarray(w_max, float)), -1).reshape(-1, 2))
        if np.any(self.lim[:, 0] >= self.lim[:, 1]):
            raise ValueError(f"w_min = {w_min!r}: expected less than w_max = {w_max!r}")
        self.priority = mode == "priority"
        thrust, yaw = self.G[:, :, 0], self.G[:, :, 3]
        if self.priority and not (
                np.allclose(thrust, thrust[:, :1], rtol=1e-9, atol=0.0)
                and np.allclose(np.abs(yaw), np.abs(yaw[:, :1]), rtol=1e-9, atol=0.0)
                and np.all(np.sum(yaw > 0, axis=1) == 2) and np.all(np.sum(yaw < 0, axis=1) == 2)):
            raise ValueError(f"G = {self.G.tolist()!r}: expected a symmetric quadrotor's inverse "
                             "mixer (uniform thrust column; yaw column of one magnitude, two "
                             "rotors of each sign)")

    def __call__(self, u):
        u = np.ascontiguousarray(np.atleast_2d(u), dtype=float)
        B = u.shape[0]
        w, u_out, sat = np.empty((B, 4)), np.empty((B, 4)), np.empty((B, 4), bool)
        _allocate_batch(u, self.G, self.M, self.lim, self.priority, w, u_out, sat)
        return w, u_out, sat
