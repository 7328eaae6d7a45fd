"""Every default controller in the compiled loop: one 20 s run, a benchmark cell, B = 1000.

``python benchmarks/bench_laws.py`` (``--controllers a,b`` for some). Per controller, on
``paper-shaped`` (our plant, ideal actuators, 1 kHz), warm, without signal logs, every core:

- ``laws.<name>.B1``: one 20 s run, B = 1, wall time, s;
- ``laws.<name>.B10``: one 20 s run, B = 10 (a benchmark cell), s;
- ``laws.<name>.B1000``: vehicle-steps per second at B = 1000 over ``--seconds`` simulated
  (default 1 s; the cost per step is constant);
- ``target.*``: the targets beside them (one run ≤ 0.1 s; B = 1000 ≥ 1.5·10⁶ vehicle-steps/s;
  the paper cascade ≥ 3·10⁶).

Each figure is the best of ``--repeat`` runs (default 3).
"""

from __future__ import annotations

import argparse
import time

from targets import target_line

import quadsmc
from quadsmc.studies.benchmark import DEFAULT_CONTROLLERS


def _scenario(seconds):
    sc = quadsmc.load_scenario("paper-shaped")
    return sc.model_copy(update={"simulation": sc.simulation.model_copy(
        update={"duration": seconds})})


def _best(fn, repeat):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", default=",".join(DEFAULT_CONTROLLERS))
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    full, short = _scenario(20.0), _scenario(a.seconds)
    steps = short.simulation.n_steps
    for name in a.controllers.split(","):
        run = lambda sc, b: quadsmc.simulate(sc, name, batch=b, log_signals=False)  # noqa: E731
        run(short, 2)  # compile (or load) the loop
        one = _best(lambda: run(full, 1), a.repeat)
        cell = _best(lambda: run(full, 10), a.repeat)
        rate = 1000 * steps / _best(lambda: run(short, 1000), a.repeat)
        print(f"laws.{name}.B1: {one:.3f} s")
        print(f"laws.{name}.B10: {cell:.3f} s")
        print(f"laws.{name}.B1000: {rate:.3g} vehicle-steps/s")
        print(target_line(f"laws.{name}.B1", one, "s", 0.1, at_least=False))
        goal = 3e6 if name == "nn-bftsmc+nn-fismc" else 1.5e6
        print(target_line(f"laws.{name}.B1000", rate, "vehicle-steps/s", goal, at_least=True))


if __name__ == "__main__":
    main()
