"""Time of ``quadsmc benchmark`` (issue 13): ``--quick`` by default, the full run with ``--full``.

Prints the wall time, the CPU time of the worker processes (children, counted after the
cluster has shut down) and that CPU time over the worker count — the wall time the run would
take with the cores to itself — and the load average, since on a shared machine the wall
time stretches. ``--plants`` / ``--seeds`` / ``--tasks`` / ``--controllers`` narrow the run
(e.g. one RotorPy cell, to extrapolate the full RotorPy part).
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time


def main(argv=None):
    from quadsmc.studies.benchmark import DEFAULT_CONTROLLERS, PLANTS, TASKS, run_benchmark

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="10 seeds, 20 s tasks, all plants")
    ap.add_argument("--plants", default=None)
    ap.add_argument("--tasks", default=None)
    ap.add_argument("--controllers", default=None)
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    a = ap.parse_args(argv)
    split = lambda s, d: tuple(s.split(",")) if s else d  # noqa: E731
    quick = not a.full
    plants = split(a.plants, ("quadsmc",) if quick else PLANTS)
    seeds = a.seeds or (1 if quick else 10)
    tasks, ctrls = split(a.tasks, TASKS), split(a.controllers, DEFAULT_CONTROLLERS)
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        res = run_benchmark(out, tasks=tasks, plants=plants, controllers=ctrls, seeds=seeds,
                            quick=quick, workers=a.workers)
        wall = time.perf_counter() - t0
    cpu = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = cpu.ru_utime + cpu.ru_stime
    sims = len(res.runs)
    print(f"benchmark.mode: {'quick' if quick else 'full'} ({len(tasks)} tasks, {len(ctrls)} "
          f"controllers, {len(plants)} plants, {seeds} seeds: {sims} runs)")
    print(f"benchmark.wall: {wall:.1f} s")
    print(f"benchmark.worker_cpu: {cpu:.1f} s")
    print(f"benchmark.wall_if_idle: {cpu / a.workers:.1f} s ({a.workers} workers)")
    print(f"benchmark.load_average: {load0:.1f} at start, {os.getloadavg()[0]:.1f} at end")


if __name__ == "__main__":
    main()
