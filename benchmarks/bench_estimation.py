"""Cost of logging the estimator truth (SPEC §14.3) and of the est_* metrics.

Prints, for the paper pair on a shortened paper-shaped at B = 1 and 100, the wall time with
every signal logged (the truth included) against every controller signal but no truth, and
the time of ``SimResult.metrics()`` with and without the est_* rows.
"""

from __future__ import annotations

import argparse
import time

from quadsmc import load_scenario, simulate
from quadsmc.model.truth import TRUTH_SIGNALS


def _best(fn, repeat):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=4.0, help="simulated s per run")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    sc = load_scenario("paper-shaped")
    sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(
        update={"duration": args.duration})})
    names = tuple(k for k in simulate(sc).signals if k not in TRUTH_SIGNALS)  # also warms up
    for batch in (1, 100):
        with_truth = _best(lambda: simulate(sc, batch=batch), args.repeat)
        without = _best(lambda: simulate(sc, batch=batch, log_signals=names), args.repeat)
        print(f"truth.B{batch}: {with_truth:.2f} s with the truth, {without:.2f} s without "
              f"({100 * (with_truth / without - 1):+.1f} %)")
    res = simulate(sc)
    bare = simulate(sc, log_signals=names)
    print(f"metrics.B1: {_best(res.metrics, args.repeat) * 1e3:.0f} ms with est_*, "
          f"{_best(bare.metrics, args.repeat) * 1e3:.0f} ms without")


if __name__ == "__main__":
    main()
