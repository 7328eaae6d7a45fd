"""Benchmark of the paper cascade ``nn-bftsmc+nn-fismc`` (SPEC §7, §8) in the simulator.

Run ``python benchmarks/bench_controllers.py`` (about 1 min; ``--quick`` for a shorter run).
Output lines are ``name: value unit``.

- ``batch``: paper-shaped at B = 1000 with the default fractional memory, over a shortened
  run (``--batch-seconds`` simulated, default 1 s), in vehicle-steps/s (target ≥ 5e5 on one
  core). Measured twice: logging only the signals the metrics need (``att_ref``,
  ``tilt_limited``; what a campaign does) and logging every signal. The figure for a 20 s
  run is extrapolated from the shortened one (cost per step is constant with the default
  bounded-memory operators); the line says so.
- ``single``: one 20 s / 1 kHz run of paper-shaped, B = 1, wall time (target ≤ 1 s).
- ``step``: one control step of the cascade for one vehicle, median over timeit repeats, µs;
  and the same at B = 1000.
- ``first call``: building the cascade and its first control step in a fresh interpreter,
  s: with numba's on-disk cache (``cache=True``, the usual case) and with an empty cache
  directory (a cold compile of the controllers', RBF and fractional kernels).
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

from quadsmc.controllers import Track, make_controller
from quadsmc.scenario.files import load_scenario, scenario_from_dict
from quadsmc.simulation.loop import simulate

SCENARIO = "paper-shaped"
CONTROLLER = "nn-bftsmc+nn-fismc"


def _scenario(duration):
    d = load_scenario(SCENARIO).to_dict()
    d["simulation"]["duration"] = duration
    return scenario_from_dict(d)


def bench_batch(batch, seconds):
    """Vehicle-steps per second of the paper cascade at ``batch`` vehicles."""
    sc = _scenario(seconds)
    simulate(_scenario(0.01), batch=2)  # compile the plant kernels, warm caches
    steps = sc.simulation.n_steps
    for label, log in (("metrics signals", ("att_ref", "tilt_limited")), ("all signals", True)):
        start = time.perf_counter()
        r = simulate(sc, batch=batch, log_signals=log)
        wall = time.perf_counter() - start
        rate = batch * steps / wall
        print(f"batch B={batch} {seconds:g} s simulated ({label}) wall: {wall:.2f} s")
        print(f"batch B={batch} ({label}) throughput: {rate:.3g} vehicle-steps/s")
        print(f"batch B={batch} ({label}) 20 s run, extrapolated from {seconds:g} s: "
              f"{wall * 20.0 / seconds:.1f} s")
        assert r.status in ("finished", "partial")


def bench_single(duration):
    """Wall time of one run of ``duration`` s, B = 1."""
    sc = _scenario(duration)
    simulate(_scenario(0.01))
    start = time.perf_counter()
    r = simulate(sc)
    wall = time.perf_counter() - start
    print(f"single B=1 {duration:g} s / 1 kHz run wall: {wall:.2f} s ({r.status})")
    print(f"single B=1 per step: {wall / sc.simulation.n_steps * 1e6:.0f} us")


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
    run = lambda e: float(subprocess.run(  # noqa: E731
        [sys.executable, "-c", _FIRST_CALL], env=e, check=True, capture_output=True,
        text=True).stdout.split()[-1])
    warm = run(env)
    with tempfile.TemporaryDirectory() as cache:
        cold = run({**env, "NUMBA_CACHE_DIR": cache})
    print(f"first call build + first step, numba cache warm: {warm:.2f} s")
    print(f"first call build + first step, numba cache cold (compile): {cold:.2f} s")


def main(argv=None):
    """Print the benchmark figures (``name: value unit`` lines)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs (smoke test)")
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--batch-seconds", type=float, default=1.0)
    args = ap.parse_args(argv)
    print(f"# {CONTROLLER} on {SCENARIO}, default fractional memory; "
          f"cpu count {os.cpu_count()}, OMP/MKL threads as set by the environment")
    bench_first_call()
    bench_step(1)
    bench_step(args.batch, number=20, repeat=5)
    bench_single(2.0 if args.quick else 20.0)
    bench_batch(args.batch if not args.quick else 100, 0.2 if args.quick else args.batch_seconds)


if __name__ == "__main__":
    main()
