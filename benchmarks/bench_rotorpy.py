"""Simulation speed: RotorPy's own ``simulate()`` with its SE3 controller against quadsmc's
simulator with quadsmc's ``se3`` (``pid`` until ``se3`` is registered) on our plant, and
quadsmc's ``se3`` on RotorPy's vehicle through the compiled engine.

The same two 10 s flights at 100 Hz on RotorPy's hummingbird (quadsmc flies the mapped
parameters of :func:`quadsmc.plants.rotorpy.quad_params_from_rotorpy`): hover at 1 m and a
1 m-radius circle at 0.2 Hz. Printed as simulated steps per second and their ratio, plus
quadsmc's batched throughput at B = 1000 (vehicle-steps per second), on our plant and on
RotorPy's compiled engine (:class:`quadsmc.plants.rotorpy.RotorPyPlant`, ``engine =
"compiled"``, in the compiled loop), with the cost of a run on RotorPy's plant relative to
ours. The last line is ``speedup_vs_rotorpy: X``, the single-vehicle ratio over both flights.

Run: ``python benchmarks/bench_rotorpy.py [--repeat N] [--batch B]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import quadsmc
from quadsmc.plants.rotorpy import RotorPy, rotorpy_scenario, rotorpy_vehicle
from quadsmc.simulation.loop import build_controller

DURATION, DT = 10.0, 0.01
RADIUS, FREQ = 1.0, 0.2  # circle: m, Hz


def _rotorpy_flight(kind: str) -> float:
    """Wall time per step of RotorPy's ``simulate()`` for one flight, s (its clock adds
    ``t_step`` repeatedly, so it may take one step more than ``DURATION / DT``)."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.estimators.nullestimator import NullEstimator
    from rotorpy.sensors.external_mocap import MotionCapture
    from rotorpy.sensors.imu import Imu
    from rotorpy.simulate import simulate
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    from rotorpy.trajectories.hover_traj import HoverTraj
    from rotorpy.vehicles.multirotor import Multirotor
    from rotorpy.wind.default_winds import NoWind
    from rotorpy.world import World

    qp = rotorpy_vehicle("hummingbird")
    if kind == "hover":
        traj, x0 = HoverTraj(x0=np.array([0.0, 0.0, 1.0])), [0.0, 0.0, 1.0]
    else:
        traj = ThreeDCircularTraj(center=np.array([0.0, 0.0, 1.0]),
                                  radius=np.array([RADIUS, RADIUS, 0.0]),
                                  freq=np.array([FREQ, FREQ, 0.0]))
        x0 = [RADIUS, 0.0, 1.0]
    w_h = np.sqrt(qp["mass"] * 9.81 / (4 * qp["k_eta"]))
    state = {"x": np.array(x0), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]),
             "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.full(4, w_h)}
    rate = 1 / DT
    t0 = time.perf_counter()
    out = simulate(World.empty((-5, 5, -5, 5, -5, 5)), state,
                   Multirotor(qp, initial_state=state, control_abstraction="cmd_motor_speeds"),
                   SE3Control(qp), traj, NoWind(), Imu(sampling_rate=rate),
                   MotionCapture(sampling_rate=rate), NullEstimator(), DURATION, DT, 0.25,
                   use_mocap=False, terminate=False)
    return (time.perf_counter() - t0) / (out[0].size - 1)


def _scenario(kind: str):
    w = 2 * np.pi * FREQ
    ref = ({"x": 0.0, "y": 0.0, "z": 1.0} if kind == "hover" else
           {"x": f"{RADIUS} * cos({w} * t)", "y": f"{RADIUS} * sin({w} * t)", "z": 1.0})
    x0 = [0.0 if kind == "hover" else RADIUS, 0.0, 1.0] + [0.0] * 9
    sc = quadsmc.scenario_from_dict({"name": f"bench-{kind}",
                                     "simulation": {"duration": DURATION, "dt": DT},
                                     "initial": {"state": x0}, "reference": ref})
    return rotorpy_scenario(sc, "hummingbird")


def _quadsmc_flight(kind: str, controller: str, batch: int = 1,
                    plant: str = "quadsmc") -> tuple[float, bool]:
    """Wall time per step of quadsmc's ``simulate()`` for one flight, s, and its success, on
    our plant or (``plant = "rotorpy"``) on RotorPy's compiled engine, still air."""
    sc = _scenario(kind)
    ctrl = build_controller(sc, controller)
    t0 = time.perf_counter()
    if plant == "quadsmc":
        res = quadsmc.simulate(sc, ctrl, batch=batch)
    else:
        res = quadsmc.simulate(sc, ctrl, batch=batch, log_signals=False,
                               plant=RotorPy("hummingbird", "none", "compiled"))
    return (time.perf_counter() - t0) / (res.t.size - 1), res.success


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="best of N timings (default 3)")
    ap.add_argument("--batch", type=int, default=1000, help="batched run size (default 1000)")
    args = ap.parse_args(argv)

    names = [n for n, _, _ in quadsmc.registered("vehicle")]
    controller = "se3" if "se3" in names else "pid"
    note = "" if controller == "se3" else " (se3 not registered yet: pid instead)"
    n = round(DURATION / DT)
    print(f"{DURATION:g} s at {1 / DT:g} Hz = {n} steps per flight; hummingbird; "
          f"RotorPy SE3Control vs quadsmc {controller}{note}; best of {args.repeat}")
    for plant in ("quadsmc", "rotorpy"):  # compile and warm up
        _quadsmc_flight("hover", controller, plant=plant)
    total_rp = total_q = total_qr = 0.0
    for kind in ("hover", "circle"):
        t_rp = min(_rotorpy_flight(kind) for _ in range(args.repeat))
        runs = [_quadsmc_flight(kind, controller) for _ in range(args.repeat)]
        t_q = min(t for t, _ in runs)
        t_qr = min(_quadsmc_flight(kind, controller, plant="rotorpy")[0]
                   for _ in range(args.repeat))
        total_rp += t_rp
        total_q += t_q
        total_qr += t_qr
        print(f"{kind:<7} rotorpy {1 / t_rp:>10.0f} steps/s   quadsmc {1 / t_q:>10.0f} steps/s   "
              f"ratio {t_rp / t_q:6.1f}x   (quadsmc flight {'ok' if runs[0][1] else 'DIVERGED'})"
              f"   quadsmc on rotorpy's plant {1 / t_qr:>10.0f} steps/s")
    for plant in ("quadsmc", "rotorpy"):
        t_b, ok = _quadsmc_flight("circle", controller, batch=args.batch, plant=plant)
        print(f"batched circle B={args.batch}, {plant} plant: {args.batch / t_b:.3g} vehicle-steps/s "
              f"({t_b * n:.2f} s{'' if ok else ', some members diverged'}; "
              f"{args.batch / t_b / (2 / total_rp):.0f}x RotorPy's single-vehicle rate)")
    print(f"rotorpy_plant_cost_vs_ours: {total_qr / total_q:.2f}")
    print(f"speedup_vs_rotorpy: {total_rp / total_q:.1f}")


if __name__ == "__main__":
    main()
