"""Benchmark of the paper cascade ``nn-bftsmc+nn-fismc`` (SPEC §7, §8) in the simulator.

Run ``python benchmarks/bench_controllers.py`` (about 1 min; ``--quick`` for a shorter run).
Output lines are ``name: value unit``.

- ``batch``: paper-shaped at B = 1000 with the default fractional memory, over a shortened
  run (``--batch-seconds`` simulated, default 1 s), in vehicle-steps/s. Measured twice:
  logging only the signals the metrics need (:data:`~quadsmc.simulation.results.METRIC_SIGNALS`;
  what a campaign does) and logging every signal. The figure for a 20 s
  run is extrapolated from the shortened one (cost per step is constant with the default
  bounded-memory operators); the line says so.
- ``single``: one 20 s / 1 kHz run of paper-shaped, B = 1, wall time (default signals).
- ``step``: one control step of the cascade for one vehicle, median over timeit repeats, µs;
  and the same at B = 1000.
- ``first call``: building the cascade and its first control step in a fresh interpreter,
  s: with numba's on-disk cache (``cache=True``, the usual case) and with an empty cache
  directory (a cold compile of the controllers', RBF and fractional kernels); and the first
  simulated step (build, compile or load the compiled loop, run 10 ms) likewise.
- ``target.*``: the speed targets beside the figures (a 20 s paper-cascade run ≤ 0.5 s;
  B = 1000 with the metrics' signals ≥ 1e6 vehicle-steps/s).

Each timed figure is the best of ``--repeat`` runs (default 3).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import timeit

import numpy as np
from targets import target_line

from quadsmc.controllers import Track, make_controller
from quadsmc.scenario.files import load_scenario, scenario_from_dict
from quadsmc.simulation.loop import simulate
from quadsmc.simulation.results import METRIC_SIGNALS

SCENARIO = "paper-shaped"
CONTROLLER = "nn-bftsmc+nn-fismc"
#: Targets: one 20 s run at 1 kHz, s; B = 1000 with the metrics' signals, vehicle-steps/s.
TARGET_SINGLE_S, TARGET_B1000 = 0.5, 1e6


def _best(fn, repeat):
    best, out = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - start)
    return best, out


def _scenario(duration):
    d = load_scenario(SCENARIO).to_dict()
    d["simulation"]["duration"] = duration
    return scenario_from_dict(d)


def bench_batch(batch, seconds, repeat):
    """Vehicle-steps per second of the paper cascade at ``batch`` vehicles; the lean rate."""
    sc = _scenario(seconds)
    simulate(_scenario(0.01), batch=2)  # compile the plant kernels, warm caches
    steps = sc.simulation.n_steps
    rates = {}
    for label, log in (("metrics signals", METRIC_SIGNALS), ("all signals", True)):
        wall, r = _best(lambda: simulate(sc, batch=batch, log_signals=log), repeat)
        rates[label] = batch * steps / wall
        print(f"batch B={batch} {seconds:g} s simulated ({label}) wall: {wall:.2f} s")
        print(f"batch B={batch} ({label}) throughput: {rates[label]:.3g} vehicle-steps/s")
        print(f"batch B={batch} ({label}) 20 s run, extrapolated from {seconds:g} s: "
              f"{wall * 20.0 / seconds:.1f} s")
        assert r.status in ("finished", "partial")
    return rates["metrics signals"]


def bench_single(duration, repeat):
    """Wall time of one run of ``duration`` s, B = 1."""
    sc = _scenario(duration)
    simulate(_scenario(0.01))
    wall, r = _best(lambda: simulate(sc), repeat)
    print(f"single B=1 {duration:g} s / 1 kHz run wall: {wall:.2f} s ({r.status})")
    print(f"single B=1 per step: {wall / sc.simulation.n_steps * 1e6:.0f} us")
    return wall


def bench_step(batch, number=200, repeat=15):
    """Median time of one cascade control step, µs."""
    sc = load_scenario(SCENARIO)
    ctrl = make_controller(CONTROLLER, sc.nominal_params(), sc.simulation.dt)
    state = ctrl.init(batch)
    x = np.random.default_rng(0).normal(scale=0.1, size=(batch, 12))
    ref = Track(np.array([[2.0, 1.0, 0.5, 0.1]]), np.zeros((1, 4)), np.zeros((1, 4)))
    k = [0]

    def one():
        k[0] += 1
        ctrl.step(k[0] * 1e-3, x, ref, state)

    times = timeit.repeat(one, number=number, repeat=repeat)
    us = float(np.median(times)) / number * 1e6
    print(f"step B={batch} control step (median of {repeat}x{number}): {us:.1f} us")


_FIRST_RUN = """
import time
start = time.perf_counter()
from quadsmc.scenario.files import load_scenario, scenario_from_dict
from quadsmc.simulation.loop import simulate
d = load_scenario("paper-shaped").to_dict()
d["simulation"]["duration"] = 0.01
simulate(scenario_from_dict(d))
print(time.perf_counter() - start)
"""

_FIRST_CALL = """
import time, numpy as np
from quadsmc.controllers import Track, make_controller
from quadsmc.model.vehicles import preset
start = time.perf_counter()
ctrl = make_controller("nn-bftsmc+nn-fismc", preset("labbadi"), 1e-3)
ctrl.step(0.0, np.zeros((1, 12)), Track(np.zeros((1, 4)), np.zeros((1, 4)), np.zeros((1, 4))),
          ctrl.init(1))
print(time.perf_counter() - start)
"""


def bench_first_call():
    """Build + first step in a fresh interpreter, warm numba cache and cold (empty) cache."""
    env = dict(os.environ)
    run = lambda e, code: float(subprocess.run(  # noqa: E731
        [sys.executable, "-c", code], env=e, check=True, capture_output=True,
        text=True).stdout.split()[-1])
    for what, code in (("build + first step", _FIRST_CALL),
                       ("import + first 10 ms simulated", _FIRST_RUN)):
        warm = run(env, code)
        with tempfile.TemporaryDirectory() as cache:
            cold = run({**env, "NUMBA_CACHE_DIR": cache}, code)
        print(f"first call {what}, numba cache warm: {warm:.2f} s")
        print(f"first call {what}, numba cache cold (compile): {cold:.2f} s")


def main(argv=None):
    """Print the benchmark figures (``name: value unit`` lines)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs (smoke test)")
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--batch-seconds", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per figure (best kept)")
    args = ap.parse_args(argv)
    print(f"# {CONTROLLER} on {SCENARIO}, default fractional memory; "
          f"cpu count {os.cpu_count()}, OMP/MKL threads as set by the environment")
    bench_first_call()
    bench_step(1)
    bench_step(args.batch, number=20, repeat=5)
    single = bench_single(2.0 if args.quick else 20.0, args.repeat)
    batch = args.batch if not args.quick else 100
    rate = bench_batch(batch, 0.2 if args.quick else args.batch_seconds, args.repeat)
    if not args.quick:
        print(target_line("paper_cascade.single_20s_run", single, "s wall", TARGET_SINGLE_S,
                          at_least=False))
        print(target_line(f"paper_cascade.B{batch} metrics signals", rate, "vehicle-steps/s",
                          TARGET_B1000, at_least=True))



if __name__ == "__main__":
    main()
