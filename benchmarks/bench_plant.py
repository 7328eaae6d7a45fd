"""Plant + PID throughput: the foundation's benchmark.

Prints vehicle-steps per second of the whole loop (plant RK4 at 1 kHz, PID cascade, logging)
for B = 1, 100, 1000 on a shortened hover (the default signals; at B = 1000 also only the
signals the metrics need, and every signal), and the wall time of the full 20 s hover at 1 kHz
(B = 1). Numba compiles the plant kernel on first use (cached afterwards); a warm-up run keeps
that out of the figures. Each figure is the best of ``--repeat`` runs. The last line states
the speed target for plant + PID at B = 1000 beside the figure.
"""

from __future__ import annotations

import argparse
import os
import time

from targets import target_line

from quadsmc import load_scenario, simulate
from quadsmc.simulation.results import METRIC_SIGNALS

#: Target: plant + PID at B = 1000 (the default signals, as the target was set on them),
#: vehicle-steps/s.
TARGET_PID_B1000 = 2e6


def _scenario(duration):
    sc = load_scenario("hover")
    return sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"duration": duration})})


def _best(fn, repeat):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=1.0, help="simulated s per throughput run")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    print(f"cores: {os.cpu_count()} (one process, NumPy and Numba single-threaded per call)")
    simulate(_scenario(0.01))  # compile and warm up
    sc = _scenario(args.duration)
    steps = sc.simulation.n_steps
    rates = {}
    for batch in (1, 100, 1000):
        wall = _best(lambda: simulate(sc, batch=batch), args.repeat)
        rates[batch] = steps * batch / wall
        print(f"plant+pid.B{batch}: {rates[batch]:.3g} vehicle-steps/s "
              "(default signals: the metrics' and the estimates')")
    # What a large batch logs when only its metrics are wanted (campaigns, tuning), and all.
    wall = _best(lambda: simulate(sc, batch=1000, log_signals=METRIC_SIGNALS), args.repeat)
    print(f"plant+pid.B1000.metrics_signals: {steps * 1000 / wall:.3g} vehicle-steps/s")
    wall = _best(lambda: simulate(sc, batch=1000, log_signals=True), args.repeat)
    every = steps * 1000 / wall
    print(f"plant+pid.B1000.all_signals: {every:.3g} vehicle-steps/s")
    full = _scenario(20.0)
    wall = _best(lambda: simulate(full), args.repeat)
    print(f"hover_20s_1kHz.B1: {wall:.2f} s wall ({full.simulation.n_steps / wall:.3g} steps/s)")
    # The target is on the figure it was set from, this benchmark's default-signal
    # line (which earlier versions labelled "all signals logged"); every signal is above.
    print(target_line("plant+pid.B1000 default signals", rates[1000], "vehicle-steps/s",
                      TARGET_PID_B1000, at_least=True))



if __name__ == "__main__":
    main()
