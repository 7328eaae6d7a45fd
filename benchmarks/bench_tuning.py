"""Cost of one generation of ``quadsmc benchmark --tune``, and the full tuning it implies.

A generation is 12 candidates × 3 training runs on each of the nine training tasks
(docs/leaderboard.md). This flies one generation of random candidates on one 20 s task
(``circle-slow``) per controller, in this process on one thread (a Dask worker's share), as
the tuning flies it — all candidates as one batch (``task_runs``) — and, with ``--alone``,
one batch per candidate (what every law did before the stack), and prints seconds per
generation-task. ``tune96.estimate`` is the sum over controllers and plants × 9 tasks × 8
generations over 2 workers: the tuning part of ``quadsmc benchmark --tune 96`` on 2 cores,
without the leaderboards it then flies.

``python benchmarks/bench_tuning.py [--plants quadsmc,crazyflie] [--controllers …] [--alone]``
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("QUADSMC_THREADS", "1")

import numpy as np  # noqa: E402

from quadsmc.studies import benchmark as bm  # noqa: E402
from quadsmc.studies import benchmark_tuning as bt  # noqa: E402

GENERATIONS_96 = 96 // 12
WORKERS = 2


def _generation(problem, Z, stack):
    bt.task_runs(problem, 0, Z[:1], stack=stack)  # compiled and warm
    t0 = time.perf_counter()
    bt.task_runs(problem, 0, Z, stack=stack)
    return time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", default=",".join(bm.PLANTS))
    ap.add_argument("--controllers", default=",".join(bm.DEFAULT_CONTROLLERS))
    ap.add_argument("--alone", action="store_true",
                    help="also fly one batch per candidate, for the speed-up of the stack")
    a = ap.parse_args(argv)
    total = 0.0
    for plant in a.plants.split(","):
        sc = bm.load_task("circle-slow", plant)
        for c in a.controllers.split(","):
            p = bt.tuning_problem(c, plant, [sc])
            Z = np.random.default_rng(0).uniform(-1, 1, (12, len(p.names)))
            Z[0] = 0.0
            s = _generation(p, Z, True)
            total += s
            print(f"generation_task.{plant}.{c}: {s:.2f} s")
            if a.alone:
                s1 = _generation(p, Z, False)
                print(f"generation_task.{plant}.{c}.alone: {s1:.2f} s")
                print(f"stack_speedup.{plant}.{c}: {s1 / s:.2f} x")
    est = total * 9 * GENERATIONS_96 / WORKERS / 60
    print(f"tune96.estimate: {est:.1f} min (tuning only, {WORKERS} workers; target ≤ 30 min "
          "with the leaderboards, all plants and default controllers)")


if __name__ == "__main__":
    main()
