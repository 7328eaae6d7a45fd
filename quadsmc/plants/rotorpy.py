"""Fly quadsmc controllers on RotorPy (spencerfolk/rotorpy), an independent simulator.

RotorPy integrates a quaternion rigid body with true body-rate dynamics, first-order motor
lag and speed limits, rotor drag, induced inflow, parasitic drag and wind. This module joins
it to quadsmc in three pieces (see ``docs/rotorpy.md``):

- **Conversions.** RotorPy's state (world position and velocity, scalar-last body-to-world
  quaternion ``q``, body rates ``w``) to our 12-state (ZYX Euler angles and Euler-angle rates,
  SPEC §1) and back; our ``u = [u1, u2, u3, u4]`` to RotorPy's collective thrust and body
  moments (``cmd_ctbm``): ``thrust = u1``, ``moment = [l·u2, l·u3, u4]``. Both simulators are
  z-up with body x forward, so no sign changes are needed (``tests/test_rotorpy.py`` checks it).
- **Adapters.** :class:`RotorPyController` makes any quadsmc :class:`VehicleController` a
  RotorPy controller (``update(t, state, flat_output)``), reading its references from
  RotorPy's flat outputs; :class:`ScenarioTrajectory` is a RotorPy trajectory that returns a
  scenario's sampled references as flat outputs. Together they run in RotorPy's own
  ``simulate()``.
- **A quadsmc run on RotorPy's plant.** :class:`RotorPyPlant` is a
  :class:`~quadsmc.model.plant.Plant` (and, on the compiled engine, a compiled record the
  compiled loop steps, :class:`RotorPyRecord`); :class:`RotorPy` describes it to
  :func:`quadsmc.simulation.loop.simulate` (``plant="hummingbird"``, ``plant=RotorPy(...)``,
  or a scenario whose ``[rotorpy] fly`` is set), which builds it from the scenario (a RotorPy
  vehicle per member, a RotorPy wind, the faults) and flies it with the scenario's
  references, initial state, grid, sensor noise and controller.

The controller's nominal parameters come from the RotorPy vehicle
(:func:`quad_params_from_rotorpy`). The scenario's additive disturbances δ are *not* applied:
on RotorPy the disturbance is its wind (:func:`make_wind`).

RotorPy is imported inside functions only, so this module imports without the extra.
"""

from __future__ import annotations

import copy
import importlib
import math
from typing import NamedTuple

import numpy as np
from numba import njit

from quadsmc.controllers.base import Track, VehicleController
from quadsmc.controllers.errors import wrap_row
from quadsmc.model.allocation import Allocator, _allocate_row, allocate
from quadsmc.model.plant import CompiledPlant, Plant, _c
from quadsmc.model.vehicles import QuadParams
from quadsmc.plants.base import PlantDescription
from quadsmc.plants.rotorpy_engine import BAD_INPUT, step_members
from quadsmc.scenario.files import Scenario, scenario_from_dict
from quadsmc.scenario.wind import _DRAWS, MemberWinds, _dryden_step, _require_rotorpy, make_wind

__all__ = ["ENGINES", "ROTORPY_SIGNALS", "ROTORPY_VEHICLES", "RotorPy", "RotorPyController", "RotorPyPlant", "RotorPyRecord", "ScenarioTrajectory", "allocation_matrix", "body_rates_from_euler_rates", "ctbm_from_u", "euler_from_quat", "euler_rates_from_body_rates", "quad_params_from_rotorpy", "quat_from_euler", "rotorpy_allocation_matrices", "rotorpy_scenario", "rotorpy_state", "rotorpy_vehicle", "state_from_rotorpy", "states_from_rotorpy", "u_from_ctbm"]

#: RotorPy vehicles by name (``rotorpy.vehicles.<name>_params``).
ROTORPY_VEHICLES = ("hummingbird", "crazyflie")
#: How :class:`RotorPyPlant` steps RotorPy's vehicle (``[rotorpy] engine``): ``rotorpy``, each
#: member through RotorPy's own ``Multirotor.step``; ``compiled``, all members at once through
#: its compiled port :mod:`quadsmc.plants.rotorpy_engine` (docs/rotorpy.md, "Engines").
ENGINES = ("rotorpy", "compiled")


def rotorpy_vehicle(name: str) -> dict:
    """A copy of RotorPy's parameter dict ``quad_params`` of vehicle ``name``.

    Raises
    ------
    ValueError
        If ``name`` is not one of :data:`ROTORPY_VEHICLES`.
    """
    if name not in ROTORPY_VEHICLES:
        raise ValueError(f"vehicle = {name!r}: expected one of {', '.join(ROTORPY_VEHICLES)}")
    _require_rotorpy()
    return copy.deepcopy(importlib.import_module(f"rotorpy.vehicles.{name}_params").quad_params)


def _hover_speed(qp: dict) -> float:
    return float(np.sqrt(qp["mass"] * 9.81 / (qp["num_rotors"] * qp["k_eta"])))


def quad_params_from_rotorpy(qp: dict, name: str = "rotorpy") -> QuadParams:
    """The :class:`QuadParams` a quadsmc controller knows for a RotorPy vehicle.

    Mapping: ``m = mass``, ``I_x, I_y, I_z = Ixx, Iyy, Izz`` (products of inertia dropped),
    ``l`` = mean rotor distance from the centre, ``K_p = k_eta``, ``C_d = k_m``, ``J_r = 0``
    (RotorPy has no rotor gyroscopic term). RotorPy's rotor drag ``H = −ω k_d v`` per rotor is
    linear in airspeed; linearized at hover (``ω_h = sqrt(m g / (n k_eta))``, n rotors) it is
    our translational drag ``K_x = K_y = n k_d ω_h``, ``K_z = n k_z ω_h`` (induced inflow).
    The quadratic parasitic drag ``c_D`` has no counterpart and is left to the controller's
    robustness, as are the rotational drags (``K_φ = K_θ = K_ψ = 0``). Rotor limits and the
    motor time constant are copied.

    Examples
    --------
    >>> qp = {"mass": 0.5, "Ixx": 3.65e-3, "Iyy": 3.68e-3, "Izz": 7.03e-3, "num_rotors": 4,
    ...       "rotor_pos": {"r1": np.array([0.12, 0.12, 0.0])}, "k_eta": 5.57e-6,
    ...       "k_m": 1.36e-7, "k_d": 1.19e-4, "k_z": 2.32e-4, "rotor_speed_min": 0,
    ...       "rotor_speed_max": 1500, "tau_m": 0.005}
    >>> p = quad_params_from_rotorpy(qp, "hummingbird")
    >>> round(p.l, 4), round(float(p.hover_omega()), 1)
    (0.1697, 469.2)
    """
    n = qp["num_rotors"]
    w_h = _hover_speed(qp)
    arm = float(np.mean([np.linalg.norm(r) for r in qp["rotor_pos"].values()]))
    kxy = n * qp.get("k_d", 0.0) * w_h
    return QuadParams(
        m=qp["mass"], l=arm, Ix=qp["Ixx"], Iy=qp["Iyy"], Iz=qp["Izz"], Jr=0.0,
        Kp=qp["k_eta"], Cd=qp["k_m"], Kx=kxy, Ky=kxy, Kz=n * qp.get("k_z", 0.0) * w_h,
        g=9.81, omega_min=float(qp["rotor_speed_min"]), omega_max=float(qp["rotor_speed_max"]),
        tau_m=qp["tau_m"], name=f"rotorpy-{name}",
        source=f"rotorpy.vehicles.{name}_params, mapped by quadsmc.plants.rotorpy")


def _scaled_vehicle(qp: dict, true: QuadParams, nominal: QuadParams, member: int) -> dict:
    """RotorPy parameters of batch member ``member`` of the true plant (scenario uncertainty)."""
    def ratio(field):
        t = np.asarray(getattr(true, field), float)
        t = t[member] if t.ndim else float(t)
        n = float(getattr(nominal, field))
        return t / n if n else 1.0

    out = copy.deepcopy(qp)
    out["mass"] *= ratio("m")
    for k, f in (("Ixx", "Ix"), ("Iyy", "Iy"), ("Izz", "Iz"), ("k_d", "Kx"), ("k_z", "Kz"),
                 ("c_Dx", "Kx"), ("c_Dy", "Ky"), ("c_Dz", "Kz")):
        if k in out:
            out[k] *= ratio(f)
    return out


def rotorpy_scenario(scenario: Scenario, vehicle: str = "hummingbird", *,
                     wind: str | None = None, engine: str | None = None) -> Scenario:
    """``scenario`` as flown on RotorPy: its vehicle replaced by the RotorPy ``vehicle``
    (:func:`quad_params_from_rotorpy`) and its additive disturbances removed (RotorPy's wind
    takes their place); its actuators become ``rotors`` with the vehicle's limits (so
    anti-windup and ``auto`` gains default on); its ``[rotorpy]`` table names ``vehicle``
    (and ``wind`` and ``engine`` where given; ``fly`` is kept, so that our plant may fly
    RotorPy's vehicle too). Everything else, uncertainty included, is kept; applied twice it
    gives the same scenario.

    Build controllers for RotorPy from this scenario, so that they know RotorPy's vehicle.
    """
    p = quad_params_from_rotorpy(rotorpy_vehicle(vehicle), vehicle)
    data = scenario.to_dict()
    data["include"] = []
    data["rotorpy"] = {**data.get("rotorpy", {}), "vehicle": vehicle,
                       **({"wind": wind} if wind is not None else {}),
                       **({"engine": engine} if engine is not None else {})}
    data["vehicle"] = {"preset": None, **{k: float(getattr(p, k)) for k in (
        "m", "l", "Ix", "Iy", "Iz", "Jr", "Kp", "Cd", "Kx", "Ky", "Kz", "Kphi", "Ktheta", "Kpsi",
        "omega_min", "omega_max", "tau_m")}}
    data["disturbance"] = {"reading": "none: RotorPy wind replaces the additive disturbances"}
    # RotorPy flies real rotors (its own limits and lag): controllers are built for them.
    data["actuators"] = {**data["actuators"], "mode": "rotors", "omega_min": None,
                         "omega_max": None, "tau_m": None}
    return scenario_from_dict(data, source=f"{scenario.name} on rotorpy-{vehicle}")


# -- conversions ------------------------------------------------------------------------------
@njit(cache=True, nogil=True)
def _euler_row(q0, q1, q2, q3):
    """SciPy's ``Rotation.from_quat(q).as_euler("ZYX")`` reversed to ``(φ, θ, ψ)`` for one
    quaternion, operation by operation (so the same bits): ``from_quat`` divides by the norm
    ``sqrt(q0² + q1² + q2² + q3²)``; ``as_euler`` is Bernardes & Viollet's (2022) quaternion
    algorithm as SciPy's ``_compute_euler_from_quat`` runs it for the intrinsic sequence ZYX
    (extrinsic xyz: i, j, k = 0, 1, 2, even permutation, λ = π/2)."""
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    q0, q1, q2, q3 = q0 / n, q1 / n, q2 / n, q3 / n
    a, bb, c, d = q3 - q1, q0 + q2, q1 + q3, q2 - q0
    second = 2 * math.atan2(math.hypot(c, d), math.hypot(a, bb))
    half_sum, half_diff = math.atan2(bb, a), math.atan2(d, c)
    if abs(second) <= 1e-7:  # gimbal lock: SciPy sets the third angle to 0
        first, third = 0.0, 2 * half_sum
    elif abs(second - math.pi) <= 1e-7:
        first, third = 0.0, 2 * half_diff
    else:
        first, third = half_sum - half_diff, half_sum + half_diff
    second -= math.pi / 2
    return _in_pi(first), _in_pi(second), _in_pi(third)  # the ZYX angles ψ, θ, φ reversed


@njit(cache=True, nogil=True)
def _in_pi(v):
    """SciPy's final wrap of an Euler angle into [−π, π]."""
    if v < -math.pi:
        v += 2 * math.pi
    elif v > math.pi:
        v -= 2 * math.pi
    return v


@njit(cache=True, nogil=True)
def _euler_zyx(q, unwrap, psi_prev, out):
    """:func:`_euler_row` of every row of ``q`` (B, 4) into ``out`` (B, 3); with ``unwrap``
    ψ is unwrapped about ``psi_prev`` (:func:`quadsmc.controllers.errors.wrap_row`)."""
    for b in range(q.shape[0]):
        phi, theta, psi = _euler_row(q[b, 0], q[b, 1], q[b, 2], q[b, 3])
        out[b, 0], out[b, 1], out[b, 2] = phi, theta, psi
        if unwrap:
            out[b, 2] = psi_prev[b] + wrap_row(out[b, 2] - psi_prev[b])


def euler_from_quat(q) -> np.ndarray:
    """ZYX Euler angles ``[φ, θ, ψ]`` (SPEC §1) of scalar-last body-to-world quaternions.

    The same bits as SciPy's ``Rotation.from_quat(q).as_euler("ZYX")[..., ::-1]`` (ported to
    a compiled kernel; ``tests/test_rotorpy.py`` checks it against SciPy), without its
    gimbal-lock warning.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        ``[i, j, k, w]`` (RotorPy's and SciPy's order).

    Returns
    -------
    ndarray, shape (..., 3)
        Roll, pitch in [−π/2, π/2], yaw in (−π, π], rad.

    Examples
    --------
    >>> e = euler_from_quat(quat_from_euler([0.1, -0.2, 0.3]))
    >>> np.round(e, 12).tolist()
    [0.1, -0.2, 0.3]
    """
    q = np.asarray(q, float)
    flat = np.ascontiguousarray(q.reshape(-1, 4))
    out = np.empty((flat.shape[0], 3))
    _euler_zyx(flat, False, out[:, 0], out)
    return out.reshape(q.shape[:-1] + (3,))


def quat_from_euler(euler) -> np.ndarray:
    """Scalar-last quaternions of ``R = Rz(ψ) Ry(θ) Rx(φ)`` from ``[φ, θ, ψ]``, shape (..., 4)."""
    e = np.asarray(euler, float)
    from scipy.spatial.transform import Rotation

    q = Rotation.from_euler("ZYX", e.reshape(-1, 3)[:, ::-1]).as_quat()
    return q.reshape(e.shape[:-1] + (4,))


def body_rates_from_euler_rates(euler, deuler) -> np.ndarray:
    """Body rates ``ω = [p, q, r]`` from ZYX Euler angles and their rates, shape (..., 3).

    ``p = φ̇ − sin θ ψ̇``, ``q = cos φ θ̇ + sin φ cos θ ψ̇``, ``r = −sin φ θ̇ + cos φ cos θ ψ̇``.
    """
    e, d = np.asarray(euler, float), np.asarray(deuler, float)
    sf, cf, st, ct = np.sin(e[..., 0]), np.cos(e[..., 0]), np.sin(e[..., 1]), np.cos(e[..., 1])
    return np.stack([d[..., 0] - st * d[..., 2],
                     cf * d[..., 1] + sf * ct * d[..., 2],
                     -sf * d[..., 1] + cf * ct * d[..., 2]], axis=-1)


def euler_rates_from_body_rates(euler, w) -> np.ndarray:
    """ZYX Euler-angle rates ``[φ̇, θ̇, ψ̇]`` from body rates (the inverse kinematics), (..., 3).

    ``φ̇ = p + tan θ (sin φ q + cos φ r)``, ``θ̇ = cos φ q − sin φ r``,
    ``ψ̇ = (sin φ q + cos φ r) / cos θ``; singular at ``|θ| = π/2`` (SPEC §11 counts that as
    diverged). The rows are :func:`_euler_rates_rows`, which the RotorPy glue also uses.

    Examples
    --------
    >>> e, de = np.array([0.3, -0.4, 1.0]), np.array([0.5, 0.2, -0.7])
    >>> bool(np.allclose(euler_rates_from_body_rates(e, body_rates_from_euler_rates(e, de)), de))
    True
    """
    e, w = np.broadcast_arrays(np.asarray(euler, float), np.asarray(w, float))
    e2 = np.ascontiguousarray(e.reshape(-1, 3))
    out = np.empty_like(e2)
    _euler_rates_rows(e2, np.ascontiguousarray(w.reshape(-1, 3)), np.tan(e2[:, 1]), out)
    return out.reshape(e.shape)


@njit(cache=True, nogil=True)
def _euler_rates_row(phi, theta, p, q, r, tan_theta):
    """:func:`euler_rates_from_body_rates` of one vehicle: ``(φ̇, θ̇, ψ̇)``."""
    sf, cf, ct = math.sin(phi), math.cos(phi), math.cos(theta)
    a = sf * q + cf * r
    return p + tan_theta * a, cf * q - sf * r, a / ct


@njit(cache=True, nogil=True)
def _euler_rates_rows(e, w, tan_theta, out):
    """:func:`euler_rates_from_body_rates` row by row into ``out`` (B, 3); ``tan θ`` comes in
    from NumPy's ``tan``, the formula's own (the compiled plant takes the compiled ``tan``,
    the same bits on common CPUs, :func:`_rotorpy_outputs`)."""
    for b in range(e.shape[0]):
        out[b, 0], out[b, 1], out[b, 2] = _euler_rates_row(e[b, 0], e[b, 1], w[b, 0], w[b, 1],
                                                           w[b, 2], tan_theta[b])


def state_from_rotorpy(state: dict, psi_prev: float | None = None) -> np.ndarray:
    """Our 12-state ``[x, y, z, φ, θ, ψ, ẋ, ẏ, ż, φ̇, θ̇, ψ̇]`` from a RotorPy state dict.

    ``psi_prev`` (the previous yaw) unwraps ψ so that it stays continuous, as on our plant.
    One member of :func:`states_from_rotorpy`.
    """
    return states_from_rotorpy(_pack_state(state)[None],
                               None if psi_prev is None else [psi_prev])[0]


@njit(cache=True, nogil=True)
def _fill_states(s, e, tan_theta, out):
    """``out = [x, e, v, ė]`` from packed RotorPy states ``s`` and their Euler angles ``e``,
    ``ė`` by :func:`_euler_rates_rows`."""
    for b in range(s.shape[0]):
        for k in range(3):
            out[b, k] = s[b, k]
            out[b, 3 + k] = e[b, k]
            out[b, 6 + k] = s[b, 3 + k]
    _euler_rates_rows(e, s[:, 10:13], tan_theta, out[:, 9:12])


def states_from_rotorpy(s, psi_prev=None) -> np.ndarray:
    """Our 12-states from packed RotorPy states ``s`` (B, 16 + n): :func:`euler_from_quat` and
    :func:`euler_rates_from_body_rates` (the same operations, so the same bits), ψ unwrapped
    about ``psi_prev`` (B,) when given.

    Examples
    --------
    >>> x = np.array([[0.1, 0.2, 1.0, 0.1, -0.2, 3.0, 0.5, 0.0, 0.1, 0.3, -0.1, 0.2]])
    >>> s = _pack_state(rotorpy_state(x[0], np.zeros(4)))[None]
    >>> bool(np.allclose(states_from_rotorpy(s, x[:, 5]), x))
    True
    """
    s = np.ascontiguousarray(s, float)
    e = np.empty((s.shape[0], 3))
    unwrap = psi_prev is not None
    _euler_zyx(np.ascontiguousarray(s[:, 6:10]), unwrap,
               np.ascontiguousarray(psi_prev if unwrap else e[:, 2], float).reshape(-1), e)
    out = np.empty((s.shape[0], 12))
    _fill_states(s, e, np.tan(e[:, 1]), out)
    return out


def _pack_state(state: dict) -> np.ndarray:
    """RotorPy's ``Multirotor._pack_state`` for any number of rotors: ``[x, v, q, w, wind,
    rotor_speeds]``."""
    return np.concatenate([state[k] for k in ("x", "v", "q", "w", "wind", "rotor_speeds")])


def _unpack_state(s: np.ndarray) -> dict:
    """RotorPy's ``Multirotor._unpack_state`` (views of ``s``)."""
    return {"x": s[0:3], "v": s[3:6], "q": s[6:10], "w": s[10:13], "wind": s[13:16],
            "rotor_speeds": s[16:]}


def rotorpy_state(x, rotor_speeds, wind=(0.0, 0.0, 0.0)) -> dict:
    """A RotorPy state dict from our 12-state ``x`` and the rotor speeds (rad/s)."""
    x = np.asarray(x, float)
    return {"x": x[0:3].copy(), "v": x[6:9].copy(), "q": quat_from_euler(x[3:6]),
            "w": body_rates_from_euler_rates(x[3:6], x[9:12]),
            "wind": np.asarray(wind, float).copy(),
            "rotor_speeds": np.asarray(rotor_speeds, float).copy()}


def ctbm_from_u(u, l):
    """RotorPy's ``cmd_ctbm`` from our inputs: ``thrust = u1`` (N), ``moment = [l u2, l u3, u4]``
    (N·m, body axes), ``u`` of shape (..., 4). Returns ``(thrust (...), moment (..., 3))``."""
    u = np.asarray(u, float)
    return u[..., 0], np.stack([l * u[..., 1], l * u[..., 2], u[..., 3]], axis=-1)


def u_from_ctbm(thrust, moment, l) -> np.ndarray:
    """Our inputs ``[u1, u2, u3, u4]`` from a collective thrust and body moments, (..., 4)."""
    m = np.asarray(moment, float)
    u = np.empty(m.shape[:-1] + (4,))
    u[..., 0] = thrust
    u[..., 1:3] = m[..., 0:2] / l
    u[..., 3] = m[..., 2]
    return u


def allocation_matrix(qp: dict) -> np.ndarray:
    """RotorPy's rotor-force to thrust-and-moment map ``f_to_TM`` (4 × n), as its
    ``Multirotor`` builds it: rows thrust, ``(r_i × e_z)`` x and y, ``(k_m/k_eta)·dir_i``."""
    arms = np.stack([np.cross(r, [0.0, 0.0, 1.0])[:2] for r in qp["rotor_pos"].values()], 1)
    return np.vstack([np.ones(qp["num_rotors"]), arms,
                      qp["k_m"] / qp["k_eta"] * np.asarray(qp["rotor_directions"], float)])


# -- adapters ---------------------------------------------------------------------------------
def track_from_flat(flat: dict) -> Track:
    """Our reference ``[x, y, z, ψ]`` with two derivatives, each ``(1, 4)``, from RotorPy flat outputs."""
    def row(pos, yaw):
        return np.append(np.asarray(pos, float), float(yaw))[None]

    return Track(row(flat["x"], flat["yaw"]), row(flat["x_dot"], flat["yaw_dot"]),
                 row(flat["x_ddot"], flat.get("yaw_ddot", 0.0)))


class ScenarioTrajectory:
    """A RotorPy trajectory (``update(t) -> flat outputs``) that replays sampled references.

    Parameters
    ----------
    t : ndarray, shape (N+1,)
        The grid the references were sampled on, s.
    ref : Track
        ``[x, y, z, ψ]`` and two derivatives, arrays ``(N+1, 4)`` (``Reference.sample``).

    Between grid points the values are interpolated linearly; jerk and snap are zero.
    """

    def __init__(self, t, ref: Track):
        self.t, self.ref = np.asarray(t, float), ref

    def update(self, t):
        tt = min(float(t), self.t[-1])
        r, dr, ddr = (np.array([np.interp(tt, self.t, a[:, i]) for i in range(4)])
                      for a in self.ref)
        zero = np.zeros(3)
        return {"x": r[:3], "x_dot": dr[:3], "x_ddot": ddr[:3], "x_dddot": zero,
                "x_ddddot": zero, "yaw": r[3], "yaw_dot": dr[3], "yaw_ddot": ddr[3]}


class RotorPyController:
    """A quadsmc :class:`VehicleController` as a RotorPy controller, for one vehicle.

    Each ``update(t, state, flat_output)`` converts RotorPy's state to our 12-state, takes the
    reference from the flat outputs (:func:`track_from_flat`), steps the controller (which
    advances its own state by its ``dt``, so call once per control step) and returns the
    command as RotorPy control keys: ``cmd_thrust``, ``cmd_moment`` (for the ``cmd_ctbm``
    abstraction) and ``cmd_motor_speeds``, ``cmd_motor_thrusts`` through the rotor-feasible
    allocation of SPEC §14.1 on the vehicle's geometry (:func:`rotorpy_allocation_matrices`).

    Parameters
    ----------
    controller : VehicleController
        Built on the RotorPy vehicle's nominal parameters (:func:`rotorpy_scenario`).
    quad_params : dict
        The RotorPy vehicle's parameters (:func:`rotorpy_vehicle`).
    trajectory : RotorPy trajectory, optional
        The run's trajectory (``update(t) -> flat outputs``), for a law that previews its
        reference (SPEC §15.4, the MPCs): sampled on the controller's grid up to ``t_final``
        plus its :attr:`~VehicleController.preview_horizon` and handed to its
        ``set_reference``, as :func:`quadsmc.simulate` hands it the scenario's reference.
        Without it such a law extrapolates the flat outputs of the step.
    t_final : float, optional
        The run's length, s (with ``trajectory``).

    Attributes
    ----------
    state : ControllerState
        The controller's state; ``state.signals`` holds the last step's signals.
    """

    def __init__(self, controller: VehicleController, quad_params: dict, *, trajectory=None,
                 t_final: float | None = None):
        self.controller = controller
        ahead = controller.preview_horizon
        if trajectory is not None and ahead > 0:
            if not (t_final is not None and np.isfinite(t_final) and t_final > 0):
                raise ValueError(f"t_final = {t_final!r}: expected the run's length (s > 0) "
                                 "with trajectory, which is sampled to t_final plus the "
                                 "preview horizon")
            times = np.arange(int(np.ceil((t_final + ahead) / controller.dt - 1e-9)) + 1) \
                * controller.dt
            rows = [track_from_flat(trajectory.update(t)) for t in times]
            controller.set_reference(times, Track(*(np.concatenate([getattr(r, f) for r in rows])
                                                    for f in Track._fields)))
        self.l = float(controller.params.l)
        self.k_eta = quad_params["k_eta"]
        self._G, self._M = rotorpy_allocation_matrices(quad_params, self.l)
        self._lim = (float(quad_params["rotor_speed_min"]) ** 2,
                     float(quad_params["rotor_speed_max"]) ** 2)
        self.state = controller.init(1)
        self._psi = None

    def update(self, t, state, flat_output):
        x = state_from_rotorpy(state, self._psi)
        self._psi = x[5]
        u, self.state = self.controller.step(t, x[None], track_from_flat(flat_output), self.state)
        w2, u_alloc, _ = allocate(u, self._G, self._M, *self._lim)
        self.controller.applied(u, u_alloc, self.state)
        thrust, moment = ctbm_from_u(u_alloc[0], self.l)
        return {"cmd_thrust": float(thrust), "cmd_moment": moment,
                "cmd_motor_thrusts": self.k_eta * w2[0], "cmd_motor_speeds": np.sqrt(w2[0])}


# -- simulation -------------------------------------------------------------------------------
class RotorPy(PlantDescription):
    """RotorPy's multirotor as the plant of :func:`quadsmc.simulation.loop.simulate`
    (``plant=RotorPy("crazyflie")``, or the name alone; :mod:`quadsmc.plants.base`).

    The scenario is flown as :func:`rotorpy_scenario` makes it: RotorPy's vehicle (the one
    controllers are built for), RotorPy's wind in place of the additive disturbances, real
    rotors. The plant (:class:`RotorPyPlant`) has one vehicle per member with the scenario's
    uncertainty, a wind per member and the faults. The loop of SPEC §12 flies it as it flies
    ours: at each control step the measured state is converted to our 12-state (plus the
    scenario's sensor noise), the controller computes ``u``, and each of the
    ``control_every`` plant steps sets the wind and advances RotorPy by ``dt`` holding the
    command (``cmd_motor_speeds``, aerodynamics on, ground off, its RK45 integrator), as
    RotorPy's own ``simulate()`` does. An exception inside RotorPy's integrator counts as
    non-finite. On the compiled engine a law with a compiled form flies in the compiled loop
    (:mod:`quadsmc.simulation.compiled`), with the Python loop's bits.

    Parameters
    ----------
    vehicle : {"hummingbird", "crazyflie"}, optional
        Default: the scenario's ``[rotorpy].vehicle`` (hummingbird).
    wind : str or object, optional
        A :func:`make_wind` spec, or a RotorPy wind object (``batch = 1`` only). Default: the
        scenario's ``[rotorpy].wind`` (still air when it has none; ``"none"`` forces still air).
        Member b's gusts are seeded from ``SeedSequence(seed).spawn(B)[b]``.
    engine : {"rotorpy", "compiled"}, optional
        :data:`ENGINES`; default the scenario's ``[rotorpy].engine`` (``rotorpy``).

    Notes
    -----
    The result's ``x`` comes from RotorPy's state; ``u`` holds the thrust and moments of the
    rotors' actual (lagged, limited) speeds at the end of each step, in our inputs;
    ``infeasible``: a negative rotor force was commanded; ``saturated``: a commanded rotor
    speed was outside the limits; signals also ``rotorpy.wind`` (B, N, 3) and
    ``rotorpy.rotor_speeds`` (B, N, n). ``meta["plant"]`` records the vehicle, wind and engine.
    A ``disturbance`` given to ``simulate`` is not applied: RotorPy's wind takes its place.

    Examples
    --------
    >>> from quadsmc import load_scenario, simulate
    >>> sc = load_scenario("hover")
    >>> sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(
    ...     update={"duration": 0.05, "dt": 0.01})})
    >>> simulate(sc, "pid", plant=RotorPy(wind="constant:1,0,0")).x.shape  # doctest: +SKIP
    (1, 6, 12)
    """

    def __init__(self, vehicle: str | None = None, wind=None, engine: str | None = None):
        if vehicle is not None and vehicle not in ROTORPY_VEHICLES:
            raise ValueError(f"vehicle = {vehicle!r}: expected one of "
                             f"{', '.join(repr(v) for v in ROTORPY_VEHICLES)}")
        if engine is not None and engine not in ENGINES:
            raise ValueError(f"engine = {engine!r}: expected one of "
                             f"{', '.join(repr(e) for e in ENGINES)}")
        self.vehicle, self.wind, self.engine = vehicle, wind, engine
        self.name = vehicle or "rotorpy"

    def scenario(self, scenario: Scenario) -> Scenario:
        """:func:`rotorpy_scenario` with this description's vehicle, wind spec and engine."""
        _require_rotorpy()
        rp = scenario.rotorpy
        return rotorpy_scenario(scenario, self.vehicle or rp.vehicle,
                                wind=self.wind if isinstance(self.wind, str) else rp.wind,
                                engine=self.engine or rp.engine)

    def build(self, scenario, params, *, batch, disturbance, faults):
        rp, plan = scenario.rotorpy, scenario.plan()
        qp = rotorpy_vehicle(rp.vehicle)
        wind = rp.wind if self.wind is None or isinstance(self.wind, str) else self.wind
        if isinstance(wind, str) or wind is None:
            seeds = np.random.SeedSequence(plan.seed).spawn(batch)
            winds = [make_wind(wind, plan.dt, np.random.default_rng(s)) for s in seeds]
        elif batch == 1:
            winds = [wind]
        else:
            raise ValueError("wind: a wind object flies one vehicle; expected a spec string "
                             "for batch > 1")
        nominal = scenario.nominal_params()
        plant = RotorPyPlant(qp, rp.vehicle, [_scaled_vehicle(qp, params, nominal, b)
                                              for b in range(batch)], winds, nominal.l,
                             plan.dt, faults=faults, engine=rp.engine)
        plant.wind_spec = wind if isinstance(wind, str) or wind is None else type(wind).__name__
        return plant


def rotorpy_allocation_matrices(qp: dict, l: float):
    """``G`` (``w = G u``, squared rotor speeds from our inputs) and ``M = G⁻¹`` of a RotorPy
    vehicle, each (1, 4, 4), for :func:`quadsmc.model.allocation.allocate` (SPEC §14.1): rotor
    forces ``f = f_to_TM⁻¹ [u1, l u2, l u3, u4]`` (:func:`allocation_matrix`), ``w = f / k_eta``.
    """
    G = np.linalg.inv(allocation_matrix(qp)) @ np.diag([1.0, l, l, 1.0]) / qp["k_eta"]
    return np.ascontiguousarray(G[None]), np.ascontiguousarray(np.linalg.inv(G)[None])


# -- the plant's kernels: one step for both loops -----------------------------------------------
@njit(cache=True, nogil=True)
def _rotorpy_allocate(u_cmd, G, M, w_min, w_max, w_cmd, u_alloc, rsat, infeasible, saturated):
    """SPEC §14.1 on a RotorPy vehicle for every member (:func:`quadsmc.model.allocation.
    _allocate_row`, priority mode): the commanded rotor speeds ``w_cmd = sqrt(w²)``, the
    allocated ``u_alloc``, the per-rotor ``rsat``; ``infeasible``: a rotor's unconstrained
    request ``(G u)_i`` was negative; ``saturated``: a rotor limit was active."""
    w2 = np.empty(4)
    for b in range(u_cmd.shape[0]):
        _allocate_row(u_cmd[b], G, M, w_min, w_max, True, w2, u_alloc[b], rsat[b])
        neg = False
        for i in range(4):
            req = G[i, 0] * u_cmd[b, 0] + G[i, 1] * u_cmd[b, 1] + G[i, 2] * u_cmd[b, 2] \
                + G[i, 3] * u_cmd[b, 3]
            neg = neg or req < 0
        infeasible[b] = neg
        saturated[b] = rsat[b, 0] or rsat[b, 1] or rsat[b, 2] or rsat[b, 3]
        for i in range(4):
            w_cmd[b, i] = math.sqrt(w2[i])


@njit(cache=True, nogil=True)
def _rotorpy_outputs(S, x, ok, active, k_eta, f_to_TM, l, x_new, u_app):
    """After a plant step: our 12-states of the packed RotorPy states ``S`` (B, 20) with ψ
    unwrapped about ``x[:, 5]`` (:func:`_euler_row`, :func:`_euler_rates_row`; NaN where the
    step failed, ``x`` kept for the members not flown) into ``x_new``, and into ``u_app`` the
    inputs the rotors' actual speeds produce: ``[T, M_x/l, M_y/l, M_z] = f_to_TM (k_η ω²)``."""
    for b in range(S.shape[0]):
        if active[b] and ok[b]:
            phi, theta, psi = _euler_row(S[b, 6], S[b, 7], S[b, 8], S[b, 9])
            psi = x[b, 5] + wrap_row(psi - x[b, 5])
            for k in range(3):
                x_new[b, k] = S[b, k]
                x_new[b, 6 + k] = S[b, 3 + k]
            x_new[b, 3], x_new[b, 4], x_new[b, 5] = phi, theta, psi
            x_new[b, 9], x_new[b, 10], x_new[b, 11] = _euler_rates_row(
                phi, theta, S[b, 10], S[b, 11], S[b, 12], math.tan(theta))
        elif active[b]:
            for k in range(12):
                x_new[b, k] = np.nan
        else:
            for k in range(12):
                x_new[b, k] = x[b, k]
        tm0 = tm1 = tm2 = tm3 = 0.0
        for j in range(4):
            w = S[b, 16 + j]
            f = k_eta * (w * w)
            tm0 += f_to_TM[0, j] * f
            tm1 += f_to_TM[1, j] * f
            tm2 += f_to_TM[2, j] * f
            tm3 += f_to_TM[3, j] * f
        u_app[b, 0], u_app[b, 1], u_app[b, 2], u_app[b, 3] = tm0, tm1 / l, tm2 / l, tm3


class RotorPyRecord(NamedTuple):
    """:class:`RotorPyPlant` on the compiled engine as a compiled record
    (:class:`quadsmc.model.plant.CompiledPlant`): the packed states ``S`` (B, 20, advanced in
    place) and scratch, the vehicles (:class:`quadsmc.plants.rotorpy_engine.CompiledVehicles`),
    the faults of SPEC §14.6 before and after their switching times (mass, weight with the
    world force, the rotors' speed factor ``sqrt(1 − η)``, the body torque), the allocation
    (``G``, ``M``, squared speed limits) and what the applied input needs."""

    S: np.ndarray
    out: np.ndarray
    status: np.ndarray
    ok: np.ndarray
    active: np.ndarray
    w_cmd: np.ndarray
    rsat: np.ndarray
    coef: np.ndarray
    inertia: np.ndarray
    inv_inertia: np.ndarray
    rotor_pos: np.ndarray
    rotor_dir: np.ndarray
    mass: np.ndarray
    mass_post: np.ndarray
    weight: np.ndarray
    weight_post: np.ndarray
    t_pay: float
    scale: np.ndarray
    scale_post: np.ndarray
    t_loss: float
    moment: np.ndarray
    G: np.ndarray
    M: np.ndarray
    w_min: float
    w_max: float
    k_eta: float
    f_to_TM: np.ndarray
    l: float
    dt: float

    per_member = ("S", "out", "status", "ok", "active", "w_cmd", "rsat", "coef", "inertia",
                  "inv_inertia", "rotor_pos", "rotor_dir", "mass", "mass_post", "weight",
                  "weight_post", "scale", "scale_post", "moment")


@njit(cache=True, nogil=True)
def _rotorpy_step(p, t, x, u_cmd, wind, frozen, u_app, u_alloc, infeasible, saturated):
    """One plant step of a :class:`RotorPyRecord`, for both loops: the allocation
    (:func:`_rotorpy_allocate`), the step's wind ``wind`` (B, 3) into the states of the members
    still flying (held over the step, as RotorPy's ``simulate()`` holds it), the faults of
    ``t``, RotorPy's step (:func:`quadsmc.plants.rotorpy_engine.step_members`; where RotorPy
    would raise, the state stays) and :func:`_rotorpy_outputs`. Returns ``(x_new, 0)``."""
    B = x.shape[0]
    _rotorpy_allocate(u_cmd, p.G, p.M, p.w_min, p.w_max, p.w_cmd, u_alloc, p.rsat, infeasible,
                      saturated)
    for b in range(B):
        p.active[b] = not frozen[b]
        if p.active[b]:
            for i in range(3):
                p.S[b, 13 + i] = wind[b, i]
    late = t >= p.t_pay
    step_members(p.S, p.w_cmd, p.coef, p.mass_post if late else p.mass,
                 p.weight_post if late else p.weight, p.inertia, p.inv_inertia, p.rotor_pos,
                 p.rotor_dir, p.scale_post if t >= p.t_loss else p.scale, p.moment, p.active,
                 p.dt, p.out, p.status)
    for b in range(B):
        p.ok[b] = p.status[b] != BAD_INPUT
        if p.ok[b]:
            for i in range(p.S.shape[1]):
                p.S[b, i] = p.out[b, i]
    x_new = np.empty((B, 12))
    _rotorpy_outputs(p.S, x, p.ok, p.active, p.k_eta, p.f_to_TM, p.l, x_new, u_app)
    return x_new, 0


@njit(cache=True, nogil=True)
def _rotorpy_signals(p, u_alloc, fsig, bsig, fc, bc):
    """:data:`ROTORPY_SIGNALS` in their order: the wind (3), the rotor speeds twice (4, 4),
    the allocated command (4) as floats from ``fc``; the per-rotor saturation from ``bc``."""
    for b in range(p.S.shape[0]):
        for i in range(3):
            fsig[b, fc + i] = p.S[b, 13 + i]
        for i in range(4):
            fsig[b, fc + 3 + i] = p.S[b, 16 + i]
            fsig[b, fc + 7 + i] = p.S[b, 16 + i]
            fsig[b, fc + 11 + i] = u_alloc[b, i]
            bsig[b, bc + i] = p.rsat[b, i]


RotorPyRecord.__compiled_plant__ = CompiledPlant(_rotorpy_step, _rotorpy_signals)

#: The signals :class:`RotorPyPlant` logs, in its order: (name, is_bool, width).
ROTORPY_SIGNALS = (("rotorpy.wind", False, 3), ("rotorpy.rotor_speeds", False, 4),
                   ("rotor_speed", False, 4), ("rotor_saturated", True, 4), ("u_alloc", False, 4))


@njit(cache=True, nogil=True)
def _dryden_steps(c, mean, hist, draws, k, rows, out):
    """:func:`quadsmc.scenario.wind._dryden_step` of the gusts ``rows`` for ``out.shape[0]``
    steps in a row (within their drawn uniforms), into ``out`` (n, len(rows), 3)."""
    for s in range(out.shape[0]):
        _dryden_step(c, mean, hist, draws, k, rows, out[s])


class RotorPyPlant(Plant):
    """RotorPy's ``Multirotor`` (``cmd_motor_speeds``, aerodynamics on) as a
    :class:`~quadsmc.model.plant.Plant`.

    ``engine`` (:data:`ENGINES`): ``"rotorpy"``, each member its own ``Multirotor`` stepped by
    RotorPy; ``"compiled"``, all members in one call of the compiled port
    :mod:`quadsmc.plants.rotorpy_engine` (the same model and RK45, agreeing to rounding). The
    states are kept packed, RotorPy's way, in :attr:`states` (B, 16 + n). Each member has its
    own wind, held over each step. Commands go through the rotor-feasible allocation of
    SPEC §14.1 (:mod:`quadsmc.model.allocation`, the vehicle's own geometry,
    :func:`rotorpy_allocation_matrices`) to ``cmd_motor_speeds``; RotorPy applies its motor
    lag. The applied ``u`` is what the rotors' actual (lagged) speeds produce, in our inputs;
    :attr:`u_allocated` the allocated command. ``infeasible``: a negative rotor force was
    commanded; ``saturated``: a commanded rotor speed was outside the limits.
    Logged signals (:data:`ROTORPY_SIGNALS`): ``rotorpy.wind`` (B, 3),
    ``rotorpy.rotor_speeds`` (B, n) (also as ``rotor_speed``, the native plant's name),
    ``rotor_saturated`` (B, 4) and ``u_alloc`` (B, 4).
    An exception inside RotorPy's integrator makes the member's state non-finite, which the
    loop reports as diverged.

    On the compiled engine the plant is also a compiled record (:meth:`compiled`,
    :class:`RotorPyRecord`), stepped inside the compiled loop when the winds do not depend on
    the vehicles' positions (Dryden gusts, constant winds, none: :meth:`disturbance_steps`
    draws them ahead, a block at a time); the Python loop calls the same kernel
    (:func:`_rotorpy_step`), so both loops give the same bits.

    Faults (SPEC §14.6, :class:`quadsmc.model.faults.Faults`) act through the vehicle's parameters,
    set at the start of every step: the payload through ``mass`` (and its weight), the world
    force added to the weight, the body torque added to the moment, and the loss of rotor j
    (RotorPy's rotor order) by flying its wrench at ``ω_j·sqrt(1 − η_j)``, which scales its
    ``k_eta`` and ``k_m`` by ``1 − η_j`` exactly (its rotor drag and flapping, linear in ω, by
    ``sqrt(1 − η_j)``).
    """

    name = "rotorpy"
    compiled_signals = ROTORPY_SIGNALS

    def __init__(self, qp: dict, vehicle: str, member_params: list, winds: list, l: float,
                 dt: float, faults=None, engine: str = "rotorpy", block: int = 512):
        super().__init__()
        if engine not in ENGINES:
            raise ValueError(f"rotorpy.engine = {engine!r}: expected one of "
                             f"{', '.join(repr(e) for e in ENGINES)}")
        self.qp, self.vehicle, self.winds, self.l, self.dt = qp, vehicle, winds, l, float(dt)
        self.block = int(block)
        self._member_winds = MemberWinds(winds)
        self.member_params = member_params
        self.engine = engine
        self.faults = faults if faults is not None and faults.active else None
        if engine == "rotorpy":
            cls = _faulty_multirotor()
            self.vehicles = [cls(p, control_abstraction="cmd_motor_speeds", aero=True)
                             for p in member_params]
        else:
            from quadsmc.plants.rotorpy_engine import pack_vehicles

            self.vehicles = pack_vehicles(member_params)
        self.f_to_TM = allocation_matrix(qp)
        self.TM_to_f = np.linalg.inv(self.f_to_TM)
        self._G, self._M = rotorpy_allocation_matrices(qp, l)
        self._allocate = Allocator(self._G, self._M, float(qp["rotor_speed_min"]) ** 2,
                                   float(qp["rotor_speed_max"]) ** 2)
        self.wind_spec = None

    def start(self, x0):
        n_rot = self.qp["num_rotors"]
        #: RotorPy's packed states (``Multirotor._pack_state``), (B, 16 + n).
        self.states = np.stack([
            _pack_state(rotorpy_state(x0[b], np.full(n_rot, _hover_speed(self.member_params[b]))))
            for b in range(x0.shape[0])])
        self._w, self._w0 = np.zeros((0, x0.shape[0], 3)), 0  # the winds drawn ahead
        self._rec = self._record() if self.engine == "compiled" else None

    def _record(self) -> RotorPyRecord:
        """The compiled engine's :class:`RotorPyRecord` over :attr:`states`."""
        v, f, S = self.vehicles, self.faults, self.states
        B = S.shape[0]
        rows = lambda a: np.ascontiguousarray(a[np.minimum(np.arange(B), a.shape[0] - 1)])  # noqa: E731
        mass = np.array([p["mass"] for p in self.member_params], float)
        if f is None:  # the fault-free mass, weight, rotor factor and body moment
            mass_pre = mass_post = v.mass
            weight_pre = weight_post = v.weight(v.mass)
            scale_pre = scale_post = np.ones((B, 4))
            moment, t_pay, t_loss = np.zeros((B, 3)), np.inf, np.inf
        else:
            mass_pre, mass_post = mass * f.mass_factor(-np.inf), mass * f.mass_factor(np.inf)
            force = rows(f.force)
            weight_pre, weight_post = v.weight(mass_pre) + force, v.weight(mass_post) + force
            eff = f.efficiency(np.inf)
            scale_pre = np.ones((B, 4))
            scale_post = scale_pre if eff is None else np.ascontiguousarray(
                np.broadcast_to(np.sqrt(eff), (B, 4)))
            moment, t_pay, t_loss = rows(f.torque), float(f.payload_t), float(f.motor_loss_t)
        c = np.ascontiguousarray
        lim = self._allocate.lim[0]
        return RotorPyRecord(
            S, np.empty_like(S), np.zeros(B, np.int8), np.ones(B, bool), np.ones(B, bool),
            np.empty((B, 4)), np.zeros((B, 4), bool), v.coef, v.inertia, v.inv_inertia,
            v.rotor_pos, v.rotor_dir, c(mass_pre), c(mass_post), c(weight_pre), c(weight_post),
            t_pay, scale_pre, scale_post, t_loss, c(moment), c(self._G[0]), c(self._M[0]),
            float(lim[0]), float(lim[1]), float(self.qp["k_eta"]), c(self.f_to_TM, float),
            float(self.l), self.dt)

    def compiled(self):
        """The compiled engine's :class:`RotorPyRecord` when its winds can be drawn ahead
        (:meth:`disturbance_steps`), else ``None``. Call after :meth:`start`."""
        return self._rec if self._member_winds.kind in ("dryden", "constant") else None

    def disturbance_steps(self, i: int, n: int):
        """The winds of plant steps ``i … i + n − 1`` for every member, ``(n, B, 3)`` m/s, from
        blocks of :attr:`block` steps drawn in order (a Dryden gust's filter steps once per
        plant step, whether its member still flies or not; a frozen member's wind is unused)."""
        parts, end = [], i + n
        while i < end:
            self._winds_at(i)
            j = min(end, self._w0 + self._w.shape[0])
            parts.append(self._w[i - self._w0:j - self._w0])
            i = j
        return parts[0] if len(parts) == 1 else np.ascontiguousarray(np.concatenate(parts))

    def _winds_at(self, i):
        """Make the block of drawn winds hold step ``i`` (the next block when ``i`` is past it)."""
        if self._w0 <= i < self._w0 + self._w.shape[0]:
            return
        if i != self._w0 + self._w.shape[0]:
            raise ValueError(f"plant step {i}: the winds are drawn in order; expected step "
                             f"{self._w0 + self._w.shape[0]}")
        mw, B = self._member_winds, self.states.shape[0]
        out = np.empty((self.block, B, 3))
        if mw.kind == "constant":
            out[:] = mw._const
        else:
            rows = np.arange(B)
            s = 0
            while s < self.block:
                for b in rows[mw._k == _DRAWS]:
                    mw.winds[b].refill()
                m = min(self.block - s, int(np.min(_DRAWS - mw._k)))
                _dryden_steps(mw._c, mw._mean, mw._hist, mw._draws, mw._k, rows, out[s:s + m])
                s += m
        self._w, self._w0 = out, i

    def step(self, t, i, x, u_cmd, active):
        S = self.states
        B = S.shape[0]
        x, u_cmd = _c(x), _c(u_cmd)
        u_app, u_alloc = np.empty((B, 4)), np.empty((B, 4))
        inf, sat = np.empty(B, bool), np.empty(B, bool)
        members = np.flatnonzero(active)
        if self.engine == "compiled":
            rec = self._rec
            if self.compiled() is not None:
                self._winds_at(i)
                wind = self._w[i - self._w0]
            else:  # a wind that may read the positions: asked step by step
                wind = np.zeros((B, 3))
                if members.size:
                    wind[members] = self._member_winds.update(t, S[:, 0:3], members)
            x_new, _ = _rotorpy_step(rec, float(t), x, u_cmd, wind, ~active, u_app, u_alloc,
                                     inf, sat)
            rsat = rec.rsat.copy()
        else:
            w_cmd, rsat = np.empty((B, 4)), np.empty((B, 4), bool)
            lim = self._allocate.lim[0]
            _rotorpy_allocate(u_cmd, _c(self._G[0]), _c(self._M[0]), float(lim[0]),
                              float(lim[1]), w_cmd, u_alloc, rsat, inf, sat)
            if members.size:  # the wind is constant over a step, as in RotorPy's simulate()
                S[members, 13:16] = self._member_winds.update(t, S[:, 0:3], members)
            ok = self._step_rotorpy(t, S, w_cmd, members)
            x_new = np.empty((B, 12))
            _rotorpy_outputs(S, x, ok, np.ascontiguousarray(active), float(self.qp["k_eta"]),
                             np.ascontiguousarray(self.f_to_TM, float), float(self.l), x_new,
                             u_app)
        self.u_allocated = u_alloc
        w_rot = S[:, 16:].copy()
        self.signals = {"rotorpy.wind": S[:, 13:16].copy(),
                        "rotorpy.rotor_speeds": w_rot, "rotor_speed": w_rot,
                        "rotor_saturated": rsat, "u_alloc": u_alloc}
        return x_new, u_app, inf, sat

    def _step_rotorpy(self, t, S, w_cmd, members):
        """Each member through its own RotorPy ``Multirotor.step``; False where it raised."""
        if self.faults is not None:
            self._set_faults(t)
        ok = np.ones(S.shape[0], bool)
        for b in members:
            try:
                st = self.vehicles[b].step(_unpack_state(S[b].copy()),
                                           {"cmd_motor_speeds": w_cmd[b]}, self.dt)
                S[b] = _pack_state(st)
            except (ValueError, FloatingPointError, np.linalg.LinAlgError):
                ok[b] = False
        return ok

    def _faulted(self, t):
        """Under :attr:`faults` at ``t`` (SPEC §14.6), per member: the mass (B,), the world
        force (B, 3) and body torque (B, 3), and the rotors' ``1 − η`` (4,) or None."""
        f, B = self.faults, len(self.member_params)
        rows = lambda a: np.ascontiguousarray(a[np.minimum(np.arange(B), a.shape[0] - 1)])
        mass = np.array([p["mass"] for p in self.member_params], float) * f.mass_factor(t)
        return mass, rows(f.force), rows(f.torque), f.efficiency(t)

    def _set_faults(self, t):
        """The RotorPy vehicles' parameters at ``t`` under :attr:`faults` (:meth:`_faulted`)."""
        mass, force, torque, eff = self._faulted(t)
        for b, v in enumerate(self.vehicles):
            v.mass = mass[b]
            v.weight = np.array([0.0, 0.0, -v.mass * v.g]) + force[b]
            v.extra_moment = torque[b]
            v.rotor_scale = None if eff is None else np.sqrt(eff)

    def metadata(self) -> dict:
        return {"name": "rotorpy", "vehicle": self.vehicle, "wind": self.wind_spec,
                "engine": self.engine,
                "rotorpy_version": _version("rotorpy"),
                "quad_params": {k: np.asarray(v).tolist() if not isinstance(v, dict) else
                                {r: np.asarray(p).tolist() for r, p in v.items()}
                                for k, v in self.qp.items()}}


_FAULTY = []


def _faulty_multirotor():
    """RotorPy's ``Multirotor`` with the two hooks faults need: ``rotor_scale`` (per-rotor
    factor on the speeds its wrench is computed at) and ``extra_moment`` (body axes, N·m).
    With both unset it is RotorPy's vehicle unchanged."""
    if not _FAULTY:
        from rotorpy.vehicles.multirotor import Multirotor

        class FaultyMultirotor(Multirotor):
            rotor_scale = None
            extra_moment = None

            def compute_body_wrench(self, body_rates, rotor_speeds, body_airspeed_vector):
                if self.rotor_scale is not None:
                    rotor_speeds = rotor_speeds * self.rotor_scale
                F, M = super().compute_body_wrench(body_rates, rotor_speeds, body_airspeed_vector)
                return (F, M) if self.extra_moment is None else (F, M + self.extra_moment)

        _FAULTY.append(FaultyMultirotor)
    return _FAULTY[0]


def _version(dist: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return None
