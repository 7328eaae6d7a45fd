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

``mpc-pos`` (among the default ``--controllers``) times the linear MPC's ADMM instead (the
kernel ``mpc-pos`` flies, per axis, and the generic one it is tested against), per solve on
a warm-started chain of 4000 problems at the law's defaults riding a 1 m/s² disc:
``mpc-pos.solve_axes``, ``mpc-pos.solve_generic`` (CPU µs, best of 3),
``mpc-pos.iterations`` per solve.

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


def linear(solves=4000):
    """CPU time per solve (s) of ``mpc-pos``'s per-axis ADMM kernel and the generic one, and
    the iterations per solve, on one warm-started chain of problems (module docstring)."""
    from quadsmc.controllers.mpc_pos import (MPCPositionGains, _admm, _admm_axes,
                                             double_integrator, tiny_cache)

    g = MPCPositionGains()
    h, N = g.horizon / g.steps, g.steps
    A2, B2 = double_integrator(h, 2)
    A1, B1 = double_integrator(h, 1)
    c2 = tiny_cache(A2, B2, np.diag([g.q_pos, g.q_pos, g.q_vel, g.q_vel]),
                    g.r_acc * np.eye(2), g.rho)
    c1 = tiny_cache(A1, B1, np.diag([g.q_pos, g.q_vel]), [[g.r_acc]], g.rho)
    rng = np.random.default_rng(0)
    x0s = np.cumsum(0.02 * rng.normal(size=(solves, 4)), axis=0) + [2.0, -1.0, 0.0, 0.0]
    Xr, Ur, inf, center = np.zeros((N + 1, 4)), np.zeros((N, 2)), np.full(2, np.inf), np.zeros(2)
    out = {}
    for name in ("axes", "generic"):
        Z, Y = np.zeros((N, 2)), np.zeros((N, 2))
        X, U, d, p = np.empty((N + 1, 4)), np.empty((N, 2)), np.empty((N, 2)), np.empty((N + 1, 4))
        scratch = np.empty(2), np.empty(2), np.empty(2)

        def one(x0, name=name, Z=Z, Y=Y, X=X, U=U, d=d, p=p, scratch=scratch):
            if name == "generic":
                return _admm(x0, Xr, Ur, c2.A, c2.B, c2.Q, c2.R, c2.Kinf, c2.Pinf, c2.C1,
                             c2.C2, g.rho, -inf, inf, 1.0, center, g.max_iter, g.tol, X, U, Z,
                             Y, d, p, *scratch)[0]
            return _admm_axes(x0, Xr, Ur, c1.A, c1.B, c1.Q, c1.R, c1.Kinf, c1.Pinf, c1.C1, c1.C2,
                              g.rho, -inf, inf, 1.0, center, g.max_iter, g.tol, X, U, Z, Y, d)[0]

        one(x0s[0])  # compiled
        best = np.inf
        for _ in range(3):
            Z[:], Y[:] = 0.0, 0.0
            t0 = time.thread_time()
            its = sum(one(x0) for x0 in x0s)
            best = min(best, time.thread_time() - t0)
        out[name] = (best / solves, its / solves)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 s runs instead of 10 s")
    ap.add_argument("--controllers", default="mpc,l1-mpc,mpc-pos")
    args = ap.parse_args(argv)
    duration = 3.0 if args.quick else 10.0
    for name in args.controllers.split(","):
        if name == "mpc-pos":
            t = linear()
            for kernel, (s, its) in t.items():
                print(f"mpc-pos.solve_{kernel}: {1e6 * s:.2f} us")
            print(f"mpc-pos.iterations: {t['axes'][1]:.1f} per solve")
            print(f"mpc-pos.speedup: {t['generic'][0] / t['axes'][0]:.2f} x")
            continue
        if name not in ("mpc", "l1-mpc"):
            raise SystemExit(f"--controllers {name!r}: expected mpc, l1-mpc or mpc-pos")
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
