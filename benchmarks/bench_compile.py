"""Cold compile work of ``quadsmc benchmark --quick``: compile time per kernel, specialisations
and compile CPU.

In a fresh process with an empty ``NUMBA_CACHE_DIR``, flies one short warm-up flight
(:func:`quadsmc.studies.cluster.warm_flight`) per ``--quick`` task and controller (or only
``--controllers``), then prints the process's CPU time; the compile time of every quadsmc
dispatcher, exclusive of the dispatchers it compiled inside it (Numba's ``numba:compile``
events), the largest first; and, for every quadsmc dispatcher compiled more than once, its
number of specialisations (docs/speed.md, "One specialisation per kernel"). One process does
all of it, so the CPU figure is the compile work without a cluster.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile


def _inner(controllers):
    import time
    import warnings

    from numba.core.registry import CPUDispatcher

    from quadsmc.studies.benchmark import DEFAULT_CONTROLLERS, TASKS, plan_cells
    from quadsmc.studies.cluster import warm_flight

    from numba.core import event

    chosen = controllers or DEFAULT_CONTROLLERS
    t0 = time.perf_counter()
    with warnings.catch_warnings(), event.install_recorder("numba:compile") as rec:
        warnings.simplefilter("ignore")
        for cell in plan_cells(TASKS, ("quadsmc",), chosen, quick=True):
            for c in cell.controllers:
                err = warm_flight(cell.scenario, c)
                if err:
                    print(f"# {cell.task} {c}: {err}")
    print(f"compile.flights.wall: {time.perf_counter() - t0:.1f} s")
    print(f"compile.flights.cpu: {time.process_time():.1f} s")
    for name, secs in _exclusive_times(rec.buffer)[:25]:
        print(f"compile.kernel.{name}: {secs:.2f} s")
    for name, mod in sorted(sys.modules.items()):
        if not name.startswith("quadsmc"):
            continue
        for k, v in vars(mod).items():
            if isinstance(v, CPUDispatcher) and v.py_func.__module__ == name \
                    and len(v.overloads) > 1:
                print(f"compile.specialisations.{name}.{k}: {len(v.overloads)}")


def _exclusive_times(buffer):
    """``[(dispatcher, seconds)]`` of compile time exclusive of nested compiles, summed over a
    dispatcher's specialisations, the largest first (quadsmc's dispatchers only)."""
    stack, total = [], {}
    for ts, ev in buffer:
        disp = ev.data.get("dispatcher")
        name = f"{disp.py_func.__module__}.{disp.py_func.__qualname__}" if disp is not None \
            else "?"
        if ev.is_start:
            stack.append([name, ts, 0.0])
        elif stack:
            nm, start, nested = stack.pop()
            span = ts - start
            total[nm] = total.get(nm, 0.0) + span - nested
            if stack:
                stack[-1][2] += span
    return sorted(((k, v) for k, v in total.items() if k.startswith("quadsmc")),
                  key=lambda kv: -kv[1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", default=None, help="comma-separated; default all")
    ap.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    controllers = tuple(a.controllers.split(",")) if a.controllers else None
    if a.inner:
        _inner(controllers)
        return
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
        cmd = [sys.executable, __file__, "--inner"]
        cmd += ["--controllers", a.controllers] if a.controllers else []
        out = subprocess.run(cmd, env={**os.environ, "NUMBA_CACHE_DIR": cache},
                             capture_output=True, text=True, check=True)
    print(out.stdout, end="")


if __name__ == "__main__":
    main()
