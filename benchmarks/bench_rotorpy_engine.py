"""RotorPy's plant under its two engines: CPU per simulated second per run.

Flies a benchmark cell's scenario on RotorPy's hummingbird as the benchmark does
(``load_task(TASK, "hummingbird")``, Dryden gusts, sensor noise and the 20 % parameter draw of
the campaign; 1 kHz plant, 500 Hz control) with ``se3``, under ``engine = "rotorpy"`` (each
member through RotorPy's own ``Multirotor.step``) and ``engine = "compiled"``
(:mod:`quadsmc.plants.rotorpy_engine`), at B = 1 and B = 10 members. Prints the CPU time of
this process per simulated second per run (the controller's Python loop included) and the
ratio. The numba kernels are compiled and warm before any timing.

Run: ``python benchmarks/run.py rotorpy_engine`` or
``python benchmarks/bench_rotorpy_engine.py [--task hover-gusts] [--duration 1]``.
"""

from __future__ import annotations

import argparse
import os
import time

from quadsmc.studies.benchmark import load_task
from quadsmc.studies.draws import simulate_runs

CONTROLLER = "se3"


def _cpu_per_sim_second(task: str, engine: str, batch: int, duration: float) -> float:
    sc = load_task(task, "hummingbird", rotorpy_engine=engine)
    sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(
        update={"duration": duration})})
    t0 = time.process_time()
    simulate_runs(sc, CONTROLLER, list(range(batch)), seed=0)
    return (time.process_time() - t0) / (duration * batch)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="hover-gusts", help="benchmark task (its wind and noise)")
    ap.add_argument("--duration", type=float, default=1.0, help="simulated s per timed run")
    a = ap.parse_args(argv)
    print(f"load average: {os.getloadavg()[0]:.2f} (CPU time: not stretched by the load, "
          "but the shared caches are)")
    for engine in ("rotorpy", "compiled"):  # compile and warm up
        _cpu_per_sim_second(a.task, engine, 2, 0.02)
    cost = {}
    for batch in (1, 10):
        for engine in ("rotorpy", "compiled"):
            cost[engine, batch] = c = _cpu_per_sim_second(a.task, engine, batch, a.duration)
            print(f"rotorpy_{engine}.B{batch}: {c:.4g} s CPU per simulated s per run "
                  f"({a.task}, {CONTROLLER})")
        print(f"speedup.B{batch}: {cost['rotorpy', batch] / cost['compiled', batch]:.3g} x")
    # The RotorPy half of the full benchmark: 2 vehicles x 1410 runs x 20 s, 10 members a batch.
    print(f"full_benchmark_rotorpy_part.compiled: "
          f"{2 * 1410 * 20 * cost['compiled', 10]:.4g} s CPU (estimate from B10)")


if __name__ == "__main__":
    main()
