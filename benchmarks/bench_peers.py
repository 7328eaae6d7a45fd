"""Throughput beside a peer simulator: vehicle-steps per second at B = 1 … 5·10⁴.

Ours: :func:`quadsmc.simulate` of ``paper-shaped`` (our plant at 1 kHz, ideal actuators) with
the paper's cascade and with ``pid``, warm (kernels compiled), without signal logs, every
core (``QUADSMC_THREADS`` unset). The peer, where it is importable: crazyflow's ``Sim`` (JAX
on this CPU, its Mellinger state controller, one drone per world, its first-principles
dynamics by RK4 at 1 kHz as ours, both control loops at 1 kHz), warm (its ``step(n)``, a jitted scan of n steps). Each
figure is B × steps / wall time of the fastest of three repeats; a ratio > 1 means we are
ahead. Installs nothing: docs/speed.md says how to set up the peer's environment. A peer that
is not importable is named in a ``#`` line and left out.
"""

from __future__ import annotations

import argparse
import os
import time

# crazyflow (through array-api-compat) refuses a SciPy imported without the array API switched
# on, and quadsmc imports SciPy first; NumPy inputs are unaffected by the switch.
os.environ.setdefault("SCIPY_ARRAY_API", "1")

import numpy as np

SIZES = (1, 10, 1000, 10_000, 50_000)
#: Vehicle-steps each measurement aims at (at least 100 steps, at most 20 000).
WORK = 2_000_000


def _steps(batch: int) -> int:
    return int(min(20_000, max(100, WORK // batch)))


def ours(controller: str, batch: int) -> float:
    import quadsmc

    sc = quadsmc.load_scenario("paper-shaped")
    n = _steps(batch)
    sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(
        update={"duration": n * sc.simulation.dt * sc.simulation.control_every})})
    quadsmc.simulate(sc, controller, batch=batch, log_signals=False)  # compiled, warm
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        quadsmc.simulate(sc, controller, batch=batch, log_signals=False)
        best = min(best, time.perf_counter() - t0)
    return batch * n / best


def crazyflow(batch: int) -> float | None:
    try:
        from crazyflow.sim import Sim
    except ImportError:
        return None
    # as ours: RK4, the controllers at 1 kHz (crazyflow's defaults: Euler, state 100 Hz,
    # attitude 500 Hz)
    sim = Sim(n_worlds=batch, n_drones=1, control="state", integrator="rk4", freq=1000,
              state_freq=1000, attitude_freq=1000, device="cpu")
    sim.reset()
    # crazyflow 0.4's full state command: x, y, z, v, a, the xyzw quaternion (its yaw), rates
    cmd = np.zeros((batch, 1, 16))
    cmd[..., 2] = 1.0
    cmd[..., 12] = 1.0
    n = _steps(batch)
    sim.state_control(cmd)
    sim.step(n)  # jit
    best = np.inf
    for _ in range(3):
        sim.reset()
        t0 = time.perf_counter()
        sim.state_control(cmd)
        sim.step(n)
        np.asarray(sim.data.states.pos)  # wait for JAX's asynchronous dispatch
        best = min(best, time.perf_counter() - t0)
    return batch * n / best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)),
                    help="comma-separated batch sizes (default %(default)s)")
    a = ap.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",")]
    peer_ok = True
    for B in sizes:
        paper = ours("nn-bftsmc+nn-fismc", B)
        pid = ours("pid", B)
        print(f"peers.quadsmc.paper.B{B}: {paper:.3g} vehicle-steps/s")
        print(f"peers.quadsmc.pid.B{B}: {pid:.3g} vehicle-steps/s")
        if not peer_ok:
            continue
        try:
            cf = crazyflow(B)
        except Exception as exc:  # noqa: BLE001 - a peer's API or install problem, named
            print(f"# crazyflow at B = {B}: {type(exc).__name__}: {exc}")
            peer_ok = False
            continue
        if cf is None:
            print("# crazyflow: not importable (docs/speed.md, 'Peers')")
            peer_ok = False
            continue
        print(f"peers.crazyflow.B{B}: {cf:.3g} vehicle-steps/s")
        print(f"peers.ratio.paper_over_crazyflow.B{B}: {paper / cf:.3g}")
        print(f"peers.ratio.pid_over_crazyflow.B{B}: {pid / cf:.3g}")


if __name__ == "__main__":
    main()
