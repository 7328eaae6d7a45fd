"""RotorPy's ``Multirotor.step`` compiled and batched: the ``engine = "compiled"`` plant.

:class:`quadsmc.plants.rotorpy.RotorPyPlant` asks RotorPy 3.0.0 (``rotorpy/vehicles/
multirotor.py``, class ``Multirotor``, ``cmd_motor_speeds``, ``aero=True``,
``enable_ground=False``) for one plant step per member: ``scipy.integrate.solve_ivp`` with
RK45 and its default tolerances on a Python right-hand side. This module does the same for
every member at once in one numba kernel (:func:`step_members`):

- **The model** (:func:`_s_dot`, RotorPy's ``_s_dot_fn`` and ``compute_body_wrench``): the
  20-state ``s = [x, v, q (i, j, k, w), ω, wind, rotor speeds]``; motor lag
  ``ω̇_r = (ω_cmd − ω_r)/τ_m``; ``q̇ = ½ G(q)ᵀ ω`` with no normalisation penalty; the rotation of
  ``scipy`` ``Rotation.from_quat(q)`` (which normalises ``q``); per rotor the thrust
  ``k_η ω²`` plus translational lift ``k_h (v_a,x² + v_a,y²)``, the rotor drag
  ``H = −ω diag(k_d, k_d, k_z) v_a`` and flapping moment ``−k_flap ω (v_a × e_z)`` at the
  rotor's local airspeed ``v_a = R ᵀ(v − wind) + ω × r``; parasitic drag
  ``−|v_b| diag(c_D) v_b`` at the centre; the yaw moments ``dir · k_m ω²``; the weight; and
  Euler's equation ``ω̇ = J⁻¹ (M − ω × J ω)``. The wind is a state with zero derivative.
- **The fault hooks** of SPEC §14.6 as ``RotorPyPlant`` applies them to RotorPy's vehicle: a
  per-rotor factor on the speeds the wrench is computed at, a body moment added to the
  wrench, and the member's current mass and weight (the world force added to it).
- **The integrator** (:func:`_rk45_interval`): SciPy's ``RK45`` as ``solve_ivp`` runs it over
  ``(0, dt)`` with ``rtol = 1e-3``, ``atol = 1e-6`` and no ``first_step``:
  ``select_initial_step``, the Dormand–Prince 5(4) tableau, the RMS error norm over all 20
  components scaled by ``atol + rtol·max(|y|, |y_new|)``, ``SAFETY = 0.9``,
  ``MIN_FACTOR = 0.2``, ``MAX_FACTOR = 10``, rejected steps, the last step clipped to ``dt``,
  and ``solve_ivp``'s answer when the step size underflows (the last accepted state). The
  operations follow ``scipy/integrate/_ivp/rk.py`` and ``common.py`` in their order, with
  Python's ``min``/``max`` semantics on NaN.
- **Around it** (RotorPy's ``step``): the command clipped to ``[rotor_speed_min,
  rotor_speed_max]``, the quaternion renormalised after the step and the rotor speeds clipped.
  RotorPy's motor noise (``motor_noise_std``, drawn from NumPy's global generator) is not
  modelled: :func:`pack_vehicles` refuses a vehicle that asks for it. Ground contact is off,
  as ``RotorPyPlant`` flies it.

Agreement with RotorPy is to rounding, not bitwise: NumPy computes RotorPy's small matrix
products and SciPy's stage sums and norms through BLAS (``gemv`` with fused multiply–adds,
``ddot`` with SIMD partial sums, their order chosen per CPU), where this port sums in index
order. ``docs/rotorpy.md`` gives the measured agreement; ``tests/test_rotorpy_engine.py``
checks it against RotorPy itself.

Examples
--------
>>> import numpy as np
>>> from quadsmc.plants.rotorpy import rotorpy_vehicle
>>> veh = pack_vehicles([rotorpy_vehicle("hummingbird")])
>>> s = hover_states(veh, np.array([[0.0, 0.0, 1.0]]))
>>> out, ok = step_batch(veh, s, s[:, 16:20], 0.001)
>>> bool(ok[0]), bool(np.allclose(out[0, :3], [0.0, 0.0, 1.0], atol=1e-9))
(True, True)
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numba import njit

__all__ = ["N_STATE", "CompiledVehicles", "hover_states", "pack_vehicles", "step_batch",
           "step_members"]

#: RotorPy's packed state: x (3), v (3), q (4, scalar last), ω (3), wind (3), rotor speeds (4).
N_STATE = 20
_N_ROTORS = 4
# Per-member scalar coefficients (columns of CompiledVehicles.coef).
_TAU, _K_ETA, _K_M, _K_D, _K_Z, _K_H, _K_FLAP, _CDX, _CDY, _CDZ, _W_MIN, _W_MAX = range(12)
_N_COEF = 12

# SciPy's RK45 (scipy/integrate/_ivp/rk.py, class RK45): Dormand–Prince 5(4).
_C = np.array([0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1])
_A = np.array([
    [0, 0, 0, 0, 0],
    [1 / 5, 0, 0, 0, 0],
    [3 / 40, 9 / 40, 0, 0, 0],
    [44 / 45, -56 / 15, 32 / 9, 0, 0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656]])
_B = np.array([35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
_E = np.array([-71 / 57600, 0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])
_RTOL, _ATOL = 1e-3, 1e-6
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0
_ERROR_EXPONENT = -1 / (4 + 1)   # -1 / (error_estimator_order + 1)
_INITIAL_EXPONENT = 1 / (4 + 1)  # select_initial_step's 1 / (order + 1)
# Outcome of one member's step (step_members' `status`).
OK, FAILED_STEP, BAD_INPUT = 0, 1, 2


@dataclasses.dataclass(frozen=True)
class CompiledVehicles:
    """RotorPy vehicles' parameters packed for the kernels, one row per batch member.

    Attributes
    ----------
    coef : ndarray, shape (B, 12)
        τ_m (s), k_η (N/(rad/s)²), k_m (N·m/(rad/s)²), k_d, k_z (N/(rad·m/s)), k_h
        (N/(m/s)²), k_flap (N·m/(rad·m/s)), c_Dx, c_Dy, c_Dz (N/(m/s)²), ω_min, ω_max (rad/s).
    mass : ndarray, shape (B,)
        kg (RotorPy's ``mass``; faults change the mass flown, not this).
    inertia, inv_inertia : ndarray, shape (B, 3, 3)
        J (kg·m²) and ``numpy.linalg.inv(J)``, as ``Multirotor`` stores them.
    rotor_pos : ndarray, shape (B, 4, 3)
        Rotor hubs from the centre of mass, body axes, m (``rotor_pos`` in its dict order).
    rotor_dir : ndarray, shape (B, 4)
        ``rotor_directions`` (±1).
    g : float
        RotorPy's 9.81 m/s².
    """

    coef: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    inv_inertia: np.ndarray
    rotor_pos: np.ndarray
    rotor_dir: np.ndarray
    g: float = 9.81

    @property
    def batch(self) -> int:
        return self.mass.shape[0]

    def weight(self, mass: np.ndarray) -> np.ndarray:
        """RotorPy's ``weight = [0, 0, −m g]`` for masses ``mass`` (B,), shape (B, 3)."""
        w = np.zeros((mass.shape[0], 3))
        w[:, 2] = -mass * self.g
        return w


def pack_vehicles(params: list[dict]) -> CompiledVehicles:
    """Pack RotorPy parameter dicts (one per member, as ``Multirotor`` reads them).

    Raises
    ------
    ValueError
        A vehicle without 4 rotors (RotorPy's own state packing assumes 4), or with
        ``motor_noise_std`` nonzero: RotorPy draws that noise from NumPy's global generator,
        which a seeded, compiled run cannot reproduce (fly it with ``engine = "rotorpy"``).
    """
    rows, mass, J, Jinv, pos, dirs = [], [], [], [], [], []
    for b, qp in enumerate(params):
        if qp["num_rotors"] != _N_ROTORS or len(qp["rotor_pos"]) != _N_ROTORS:
            raise ValueError(f"rotorpy.engine = 'compiled': member {b} has "
                             f"num_rotors = {qp['num_rotors']!r}; expected 4")
        noise = float(qp.get("motor_noise_std", 0))
        if noise != 0.0:
            raise ValueError(f"rotorpy.engine = 'compiled': motor_noise_std = {noise!r} of member "
                             f"{b}; expected 0 (RotorPy draws it from NumPy's global generator; "
                             "use engine = 'rotorpy')")
        rows.append([qp["tau_m"], qp["k_eta"], qp["k_m"], qp.get("k_d", 0.0),
                     qp.get("k_z", 0.0), qp.get("k_h", 0.0), qp.get("k_flap", 0.0),
                     qp.get("c_Dx", 0.0), qp.get("c_Dy", 0.0), qp.get("c_Dz", 0.0),
                     qp["rotor_speed_min"], qp["rotor_speed_max"]])
        inertia = np.array([[qp["Ixx"], qp["Ixy"], qp["Ixz"]],
                            [qp["Ixy"], qp["Iyy"], qp["Iyz"]],
                            [qp["Ixz"], qp["Iyz"], qp["Izz"]]], float)
        mass.append(qp["mass"])
        J.append(inertia)
        Jinv.append(np.linalg.inv(inertia))
        pos.append(np.array([qp["rotor_pos"][k] for k in qp["rotor_pos"]], float))
        dirs.append(np.asarray(qp["rotor_directions"], float))
    return CompiledVehicles(np.array(rows, float), np.array(mass, float), np.array(J),
                            np.array(Jinv), np.array(pos), np.array(dirs))


def hover_states(vehicles: CompiledVehicles, position: np.ndarray) -> np.ndarray:
    """Level, still states at ``position`` (B, 3) with the rotors at hover speed, (B, 20)."""
    s = np.zeros((vehicles.batch, N_STATE))
    s[:, 0:3] = position
    s[:, 9] = 1.0
    s[:, 16:20] = np.sqrt(vehicles.mass * vehicles.g
                          / (_N_ROTORS * vehicles.coef[:, _K_ETA]))[:, None]
    return s


def step_batch(vehicles: CompiledVehicles, s: np.ndarray, cmd: np.ndarray, dt: float, *,
               wind: np.ndarray | None = None, mass: np.ndarray | None = None,
               force: np.ndarray | None = None, rotor_scale: np.ndarray | None = None,
               extra_moment: np.ndarray | None = None, active: np.ndarray | None = None):
    """RotorPy's ``Multirotor.step(state, {"cmd_motor_speeds": cmd}, dt)`` for every member.

    Parameters
    ----------
    vehicles : CompiledVehicles
    s : ndarray, shape (B, 20)
        Packed RotorPy states (``Multirotor._pack_state``).
    cmd : ndarray, shape (B, 4)
        Commanded rotor speeds, rad/s (clipped to the limits, as RotorPy does).
    dt : float
        Step, s.
    wind : ndarray, shape (B, 3), optional
        World wind over the step, m/s (default: the states' own).
    mass : ndarray, shape (B,), optional
        Mass flown, kg (a payload fault); default the vehicles'.
    force : ndarray, shape (B, 3), optional
        World force added to the weight, N (SPEC §14.6).
    rotor_scale : ndarray, shape (B, 4), optional
        Factor on the speeds the wrench is computed at (a motor loss η: ``sqrt(1 − η)``).
    extra_moment : ndarray, shape (B, 3), optional
        Body moment added to the wrench, N·m.
    active : ndarray of bool, shape (B,), optional
        Members to step; the others are returned unchanged.

    Returns
    -------
    s_new : ndarray, shape (B, 20)
    ok : ndarray of bool, shape (B,)
        False where RotorPy would have raised (a non-finite state or a zero quaternion):
        that member's ``s_new`` is NaN.
    """
    B = vehicles.batch
    s = np.ascontiguousarray(s, dtype=float).copy()
    if wind is not None:
        s[:, 13:16] = wind
    m = vehicles.mass if mass is None else np.asarray(mass, float)
    weight = vehicles.weight(m)
    if force is not None:
        weight = weight + force
    scale = np.ones((B, _N_ROTORS)) if rotor_scale is None else np.broadcast_to(
        np.asarray(rotor_scale, float), (B, _N_ROTORS))
    moment = np.zeros((B, 3)) if extra_moment is None else np.broadcast_to(
        np.asarray(extra_moment, float), (B, 3))
    act = np.ones(B, bool) if active is None else np.asarray(active, bool)
    out = s.copy()
    status = np.zeros(B, np.int8)
    step_members(s, np.ascontiguousarray(cmd, dtype=float), vehicles.coef, np.ascontiguousarray(m),
                 np.ascontiguousarray(weight), vehicles.inertia, vehicles.inv_inertia,
                 vehicles.rotor_pos, vehicles.rotor_dir, np.ascontiguousarray(scale),
                 np.ascontiguousarray(moment), act, float(dt), out, status)
    return out, status != BAD_INPUT


# -- kernels ----------------------------------------------------------------------------------
@njit(cache=True, nogil=True)
def _s_dot(s, cmd, coef, mass, weight, J, Jinv, pos, rdir, scale, moment, out):
    """RotorPy's ``Multirotor._s_dot_fn`` (``compute_body_wrench`` with ``aero=True``) into
    ``out`` (20,), for one member; ``cmd`` already clipped. Returns False for a zero
    quaternion (where ``Rotation.from_quat`` raises)."""
    # Rotation.from_quat(q).as_matrix(): q normalised, then the matrix
    qn = np.sqrt(s[6] * s[6] + s[7] * s[7] + s[8] * s[8] + s[9] * s[9])
    if qn == 0.0:
        return False
    x, y, z, w = s[6] / qn, s[7] / qn, s[8] / qn, s[9] / qn
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    R00 = x2 - y2 - z2 + w2  # R[row, column], in locals: this runs 8 times per member step
    R10 = 2 * (xy + zw)
    R20 = 2 * (xz - yw)
    R01 = 2 * (xy - zw)
    R11 = -x2 + y2 - z2 + w2
    R21 = 2 * (yz + xw)
    R02 = 2 * (xz + yw)
    R12 = 2 * (yz - xw)
    R22 = -x2 - y2 + z2 + w2

    inv_tau = 1 / coef[_TAU]
    for j in range(_N_ROTORS):
        out[16 + j] = inv_tau * (cmd[j] - s[16 + j])
    out[0], out[1], out[2] = s[3], s[4], s[5]
    # quat_dot: 0.5 * G(q).T @ ω (the unnormalised q)
    q0, q1, q2, q3 = s[6], s[7], s[8], s[9]
    p, q, r = s[10], s[11], s[12]
    out[6] = 0.5 * q3 * p + 0.5 * -q2 * q + 0.5 * q1 * r
    out[7] = 0.5 * q2 * p + 0.5 * q3 * q + 0.5 * -q0 * r
    out[8] = 0.5 * -q1 * p + 0.5 * q0 * q + 0.5 * q3 * r
    out[9] = 0.5 * -q0 * p + 0.5 * -q1 * q + 0.5 * -q2 * r
    # body airspeed R.T (v − wind)
    d0, d1, d2 = s[3] - s[13], s[4] - s[14], s[5] - s[15]
    va0 = R00 * d0 + R10 * d1 + R20 * d2
    va1 = R01 * d0 + R11 * d1 + R21 * d2
    va2 = R02 * d0 + R12 * d1 + R22 * d2

    # compute_body_wrench at the (fault-scaled) rotor speeds
    nrm = (va0 * va0 + va1 * va1 + va2 * va2) ** 0.5  # RotorPy's _norm: a power, not sqrt
    F0 = F1 = F2 = 0.0
    M0 = M1 = M2 = 0.0
    Y0 = Y1 = Y2 = 0.0  # Σ (M_yaw + M_flap)
    for j in range(_N_ROTORS):
        om = s[16 + j] * scale[j]
        rx, ry, rz = pos[j, 0], pos[j, 1], pos[j, 2]
        # local airspeed: v_a + ω × r
        l0 = va0 + (-r * ry + q * rz)
        l1 = va1 + (r * rx - p * rz)
        l2 = va2 + (-q * rx + p * ry)
        T2 = coef[_K_ETA] * (om * om) + coef[_K_H] * (l0 * l0 + l1 * l1)
        H0 = -om * (coef[_K_D] * l0)
        H1 = -om * (coef[_K_D] * l1)
        H2 = -om * (coef[_K_Z] * l2)
        f0, f1, f2 = H0, H1, T2 + H2
        F0 += f0
        F1 += f1
        F2 += f2
        # the moment of the hub force, r × f
        M0 += ry * f2 - rz * f1
        M1 += rz * f0 - rx * f2
        M2 += rx * f1 - ry * f0
        kf = -coef[_K_FLAP] * om
        Y0 += kf * l1
        Y1 += kf * -l0
        Y2 += rdir[j] * (coef[_K_M] * (om * om))
    F0 += -nrm * coef[_CDX] * va0
    F1 += -nrm * coef[_CDY] * va1
    F2 += -nrm * coef[_CDZ] * va2
    M0 = (M0 + Y0) + moment[0]
    M1 = (M1 + Y1) + moment[1]
    M2 = (M2 + Y2) + moment[2]

    # v̇ = (weight + R F) / m
    out[3] = (weight[0] + (R00 * F0 + R01 * F1 + R02 * F2)) / mass
    out[4] = (weight[1] + (R10 * F0 + R11 * F1 + R12 * F2)) / mass
    out[5] = (weight[2] + (R20 * F0 + R21 * F1 + R22 * F2)) / mass
    # ω̇ = J⁻¹ (M − ω × J ω)
    h0 = J[0, 0] * p + J[0, 1] * q + J[0, 2] * r
    h1 = J[1, 0] * p + J[1, 1] * q + J[1, 2] * r
    h2 = J[2, 0] * p + J[2, 1] * q + J[2, 2] * r
    e0 = M0 - (-r * h1 + q * h2)
    e1 = M1 - (r * h0 - p * h2)
    e2 = M2 - (-q * h0 + p * h1)
    for i in range(3):
        out[10 + i] = Jinv[i, 0] * e0 + Jinv[i, 1] * e1 + Jinv[i, 2] * e2
    out[13] = out[14] = out[15] = 0.0
    return True


@njit(cache=True, nogil=True)
def _rms_scaled(x, scale):
    """SciPy's ``norm(x / scale)``: ``‖x/scale‖₂ / sqrt(n)``."""
    acc = 0.0
    for i in range(x.shape[0]):
        v = x[i] / scale[i]
        acc += v * v
    return np.sqrt(acc) / np.sqrt(float(x.shape[0]))  # x.size ** 0.5 (exact: sqrt(20))


@njit(cache=True, nogil=True)
def _py_min(a, b):
    """Python's ``min(a, b)``: ``a`` unless ``b < a`` (so a NaN first argument stays)."""
    return b if b < a else a  # noqa: FURB136 (numba's min need not keep Python's NaN rule)


@njit(cache=True, nogil=True)
def _py_max(a, b):
    """Python's ``max(a, b)``: ``a`` unless ``b > a``."""
    return b if b > a else a  # noqa: FURB136


@njit(cache=True, nogil=True)
def _clip(x, lo, hi):
    """``numpy.clip`` of one number (a NaN stays NaN)."""
    if np.isnan(x):
        return x
    return lo if x < lo else (hi if x > hi else x)  # noqa: FURB136


@njit(cache=True, nogil=True)
def _rk45_interval(y, t_bound, cmd, coef, mass, weight, J, Jinv, pos, rdir, scale, moment, K,
                   work):
    """``solve_ivp(fun, (0, t_bound), y, method="RK45")`` in place on ``y``: SciPy's
    ``select_initial_step`` and ``RungeKutta._step_impl`` (scipy/integrate/_ivp). ``K`` is
    the (7, 20) stage store, ``work`` (6, 20) scratch. Returns :data:`OK`,
    :data:`FAILED_STEP` (step size underflow: ``y`` is the last accepted state, as
    ``sol.y[:, -1]``) or :data:`BAD_INPUT`."""
    n = y.shape[0]
    f, f1, ys, sc, err, y_new = work[0], work[1], work[2], work[3], work[4], work[5]
    if not _s_dot(y, cmd, coef, mass, weight, J, Jinv, pos, rdir, scale, moment, f):
        return BAD_INPUT
    # select_initial_step (common.py)
    interval_length = abs(t_bound - 0.0)
    for i in range(n):
        sc[i] = _ATOL + abs(y[i]) * _RTOL
    d0 = _rms_scaled(y, sc)
    d1 = _rms_scaled(f, sc)
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    h0 = _py_min(h0, interval_length)
    for i in range(n):
        ys[i] = y[i] + h0 * 1.0 * f[i]
    if not _s_dot(ys, cmd, coef, mass, weight, J, Jinv, pos, rdir, scale, moment, f1):
        return BAD_INPUT
    for i in range(n):
        err[i] = f1[i] - f[i]
    d2 = _rms_scaled(err, sc) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = _py_max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / _py_max(d1, d2)) ** _INITIAL_EXPONENT
    h_abs = _py_min(_py_min(_py_min(100 * h0, h1), interval_length), np.inf)
    if np.isnan(h_abs):
        return BAD_INPUT  # SciPy would loop for ever on a NaN step; RotorPy never returns

    t = 0.0
    while True:  # OdeSolver.step until finished
        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
        h_abs = _py_max(h_abs, min_step)
        accepted = False
        rejected = False
        while not accepted:
            if h_abs < min_step:
                return FAILED_STEP
            t_new = t + h_abs
            if t_new - t_bound > 0:
                t_new = t_bound
            h = t_new - t
            h_abs = abs(h)
            # rk_step
            for i in range(n):
                K[0, i] = f[i]
            for st in range(1, 6):
                for i in range(n):
                    acc = K[0, i] * _A[st, 0]
                    for k in range(1, st):
                        acc += K[k, i] * _A[st, k]
                    ys[i] = y[i] + acc * h
                if not _s_dot(ys, cmd, coef, mass, weight, J, Jinv, pos, rdir, scale, moment,
                              K[st]):
                    return BAD_INPUT
            for i in range(n):
                acc = K[0, i] * _B[0]
                for k in range(1, 6):
                    acc += K[k, i] * _B[k]
                y_new[i] = y[i] + h * acc
            if not _s_dot(y_new, cmd, coef, mass, weight, J, Jinv, pos, rdir, scale, moment,
                          K[6]):
                return BAD_INPUT
            for i in range(n):
                a, b = abs(y[i]), abs(y_new[i])
                m = a if np.isnan(a) else (b if np.isnan(b) or b > a else a)  # np.maximum
                sc[i] = _ATOL + m * _RTOL
                acc = K[0, i] * _E[0]
                for k in range(1, 7):
                    acc += K[k, i] * _E[k]
                err[i] = acc * h
            error_norm = _rms_scaled(err, sc)
            if error_norm < 1:
                if error_norm == 0:
                    factor = _MAX_FACTOR
                else:
                    factor = _py_min(_MAX_FACTOR, _SAFETY * error_norm ** _ERROR_EXPONENT)
                if rejected:
                    factor = _py_min(1.0, factor)
                h_abs *= factor
                accepted = True
            else:
                h_abs *= _py_max(_MIN_FACTOR, _SAFETY * error_norm ** _ERROR_EXPONENT)
                rejected = True
        t = t_new
        for i in range(n):
            y[i] = y_new[i]
            f[i] = K[6, i]
        if t - t_bound >= 0:
            return OK


@njit(cache=True, nogil=True)
def step_members(s, cmd, coef, mass, weight, J, Jinv, pos, rdir, scale, moment, active, dt,
                 out, status):
    """RotorPy's ``Multirotor.step`` (``cmd_motor_speeds``) for each active member, into
    ``out`` (B, 20) and ``status`` (B,) (:data:`OK`, :data:`FAILED_STEP`, :data:`BAD_INPUT`).

    Shapes: ``s`` (B, 20) with the step's wind already in ``s[:, 13:16]``; ``cmd`` (B, 4);
    ``coef`` (B, 12) (:class:`CompiledVehicles`); ``mass`` (B,); ``weight`` (B, 3);
    ``J``, ``Jinv`` (B, 3, 3); ``pos`` (B, 4, 3); ``rdir``, ``scale`` (B, 4); ``moment`` (B, 3);
    ``active`` (B,). A member with :data:`BAD_INPUT` gets a NaN state.
    """
    B, n = s.shape
    K = np.empty((7, n))
    work = np.empty((6, n))
    y = np.empty(n)
    c = np.empty(_N_ROTORS)
    for b in range(B):
        if not active[b]:
            out[b] = s[b]
            status[b] = OK
            continue
        bad = False
        for i in range(n):
            y[i] = s[b, i]
            if not np.isfinite(y[i]):  # solve_ivp's check_arguments raises
                bad = True
        lo, hi = coef[b, _W_MIN], coef[b, _W_MAX]
        for j in range(_N_ROTORS):
            c[j] = _clip(cmd[b, j], lo, hi)
        code = BAD_INPUT if bad else _rk45_interval(
            y, dt, c, coef[b], mass[b], weight[b], J[b], Jinv[b], pos[b], rdir[b], scale[b],
            moment[b], K, work)
        status[b] = code
        if code == BAD_INPUT:
            out[b, :] = np.nan
            continue
        qn = np.sqrt(y[6] * y[6] + y[7] * y[7] + y[8] * y[8] + y[9] * y[9])
        for i in range(6, 10):
            y[i] = y[i] / qn
        for j in range(16, 16 + _N_ROTORS):
            y[j] = _clip(y[j], lo, hi)
        out[b] = y
