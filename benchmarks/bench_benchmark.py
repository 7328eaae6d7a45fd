"""Time of ``quadsmc benchmark``: ``--quick`` by default, against its 60 s target.

Runs the command as a user does (``quadsmc benchmark --quick --out TMP``, a fresh process:
imports, the Dask cluster's start, the cells, the leaderboard) and prints its wall time beside
the target, the CPU time of the command and all its processes (workers included), that CPU
time over the cores — what the wall time would be with the 2 cores to itself, if the work
spread evenly — and the load average before and after, since other jobs stretch the wall
time on a shared machine. ``--full`` runs all tasks × all plants × 10 seeds (hours: RotorPy);
``--plants`` / ``--seeds`` / ``--tasks`` / ``--controllers`` narrow the run, to measure the
per-run cost of one plant (docs/benchmark.md, "Time").

``--cold`` runs the command twice, first with ``NUMBA_CACHE_DIR`` at a new empty folder (a
fresh install: every kernel compiled), then again with that folder filled (warm), and prints
both.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time

#: The target for ``--quick``, s of wall time on an idle 2-core machine.
QUICK_TARGET = 60.0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="10 seeds, 20 s tasks, all plants")
    ap.add_argument("--plants", default=None)
    ap.add_argument("--tasks", default=None)
    ap.add_argument("--controllers", default=None)
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--cold", action="store_true",
                    help="first with an empty numba cache (NUMBA_CACHE_DIR), then warm")
    a = ap.parse_args(argv)
    cmd = [sys.executable, "-c", "from quadsmc.cli import main; main()", "benchmark"]
    cmd += [] if a.full else ["--quick"]
    if a.full and not a.plants:
        cmd += ["--plants", "quadsmc,hummingbird,crazyflie"]
    for flag in ("plants", "tasks", "controllers", "seeds"):
        if getattr(a, flag) is not None:
            cmd += [f"--{flag}", str(getattr(a, flag))]
    cores = os.cpu_count() or 1
    mode = "full" if a.full else "quick"
    print(f"benchmark.command: quadsmc {' '.join(cmd[3:])}")
    target = f" (target ≤ {QUICK_TARGET:.0f} s on an idle 2-core machine)" if mode == "quick" and \
        not (a.plants or a.tasks or a.controllers or a.seeds) else ""
    if not a.cold:
        _timed(cmd, f"benchmark.{mode}", target, cores, dict(os.environ))
        return
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        _timed(cmd, f"benchmark.{mode}.cold", target, cores, env)
        _timed(cmd, f"benchmark.{mode}.warm", target, cores, env)


def _timed(cmd, label, target, cores, env):
    """Run ``cmd`` once in ``env`` and print its wall time, CPU time (its processes) and load."""
    load0 = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        proc = subprocess.run([*cmd, "--out", os.path.join(out, "b")], capture_output=True,
                              text=True, check=False, env=env)
        wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd)}: exit {proc.returncode}\n{proc.stderr[-2000:]}")
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = ru.ru_utime + ru.ru_stime - before.ru_utime - before.ru_stime
    print(f"{label}.wall: {wall:.1f} s{target}")
    print(f"{label}.cpu: {cpu:.1f} s (the command and its worker processes)")
    print(f"{label}.cpu_over_cores: {cpu / cores:.1f} s ({cores} cores)")
    print(f"{label}.load_average: {load0:.2f} before, {os.getloadavg()[0]:.2f} after")


if __name__ == "__main__":
    main()
