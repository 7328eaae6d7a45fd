"""Solve time of the nonlinear MPC (``mpc``, ``l1-mpc``) per call, one vehicle, at 100 Hz.

Run ``python benchmarks/bench_mpc.py`` (about 1 min; ``--quick`` for fewer calls). Output
lines are ``name: value unit``.

The controllers fly the benchmark's ``circle-fast`` task (1 m circle at 0.5 Hz, labbadi with
rotor drag and a 20 ms motor lag, real rotors) at a 100 Hz control step, so that every call is
a solve (one real-time iteration: CasADi's rollout and exact Jacobians, the condensing, one
DAQP QP). Each call of ``step`` is timed on the Python loop of :func:`quadsmc.simulate`
in CPU time of the calling thread (``time.thread_time``: what a call costs when it has the
core, whatever else the machine runs) and in wall-clock time, the first 10 calls (CasADi's
map and Numba's first call) left out:

- ``<name>.solve_median``, ``solve_p95``: CPU time per call, median and 95th percentile, ms;
  ``solve_wall_median``, ``solve_wall_p95``: the same in wall-clock time;
- ``<name>.parts``: the same call split into the rollout with its Jacobians (CasADi), the
  condensing (Numba), the QP (DAQP) and the rest (preview, the se3 fallback run alongside,
  mixing, the lag model), CPU-time medians in ms;
- ``<name>.qp_iterations``: DAQP's iterations per QP, median and maximum;
- ``<name>.failures``: failed solves over the run;
- ``target.<name>.solve_p95``: the target of ≤ 2 ms per call at 100 Hz, on the CPU time.

Figures are wall-clock measurements on the machine at hand, CPU shared or not: rerun them.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from targets import target_line

from quadsmc.controllers import mpc as mpc_module
from quadsmc.simulation.loop import build_controller, simulate
from quadsmc.studies.benchmark import load_task

TARGET_MS = 2.0
WARMUP = 10


class _Timed:
    """CPU time of this thread (``self.times``) and wall time (``self.wall``) of a callable's
    calls, s."""

    def __init__(self, fn):
        self.fn, self.times, self.wall = fn, [], []

    def __call__(self, *args, **kwargs):
        t0, w0 = time.thread_time(), time.perf_counter()
        out = self.fn(*args, **kwargs)
        self.times.append(time.thread_time() - t0)
        self.wall.append(time.perf_counter() - w0)
        return out


def _scenario(duration):
    sc = load_task("circle-fast", "quadsmc")
    sim = sc.simulation.model_copy(update={"duration": duration, "dt": 1e-3,
                                           "control_every": 10})
    return sc.model_copy(update={"simulation": sim})


def measure(name, duration):
    """Per-call times (s) of ``name`` over one run, by part, and its signals."""
    sc = _scenario(duration)
    ctrl = build_controller(sc, name)
    step = ctrl.step = _Timed(ctrl.step)
    solver = ctrl.solver
    roll = solver._rollout = _Timed(solver._rollout)
    cond = _Timed(mpc_module._condense)
    qp = _Timed(mpc_module._qp)
    saved = mpc_module._condense, mpc_module._qp
    mpc_module._condense, mpc_module._qp = cond, qp
    try:
        res = simulate(sc, ctrl, log_signals=("qp_iterations", "mpc_failures"))
    finally:
        mpc_module._condense, mpc_module._qp = saved
    parts = {k: np.array(v.times[WARMUP:]) for k, v in
             (("call", step), ("rollout", roll), ("condense", cond), ("qp", qp))}
    parts["wall"] = np.array(step.wall[WARMUP:])
    return parts, res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 s runs instead of 10 s")
    ap.add_argument("--controllers", default="mpc,l1-mpc")
    args = ap.parse_args(argv)
    duration = 3.0 if args.quick else 10.0
    for name in args.controllers.split(","):
        parts, res = measure(name, duration)
        ms = {k: 1e3 * v for k, v in parts.items()}
        call = ms["call"]
        rest = call - ms["rollout"] - ms["condense"] - ms["qp"]
        its = res.signals["qp_iterations"][0][WARMUP:]
        print(f"{name}.calls: {call.size} calls ({res.status}, {duration:g} s at 100 Hz)")
        print(f"{name}.solve_median: {np.median(call):.3f} ms")
        print(f"{name}.solve_p95: {np.percentile(call, 95):.3f} ms")
        print(f"{name}.solve_wall_median: {np.median(ms['wall']):.3f} ms")
        print(f"{name}.solve_wall_p95: {np.percentile(ms['wall'], 95):.3f} ms")
        for part in ("rollout", "condense", "qp"):
            print(f"{name}.parts.{part}: {np.median(ms[part]):.3f} ms")
        print(f"{name}.parts.rest: {np.median(rest):.3f} ms")
        print(f"{name}.qp_iterations_median: {np.median(its):.0f} iterations")
        print(f"{name}.qp_iterations_max: {np.max(its):.0f} iterations")
        print(f"{name}.failures: {res.signals['mpc_failures'][0, -1]:.0f} solves")
        print(target_line(f"{name}.solve_p95", float(np.percentile(call, 95)), "ms", TARGET_MS,
                          at_least=False))


if __name__ == "__main__":
    main()
