"""Failure points and delay margins: how much of each disturbance a controller takes.

For a controller and a disturbance kind (:data:`KINDS`: wind speed, external force, external
torque, rotor efficiency loss, payload ratio, parameter error, measurement delay) the
**failure point** is the smallest intensity at which more than half the seeds fail — diverge
(SPEC §11) or leave the benchmark's position bound after the first 2 s
(:data:`quadsmc.studies.benchmark.FAIL_BOUND`) — found by bisection on ``[0, high]`` (assuming failure
is monotone in the intensity; ``> high`` when the top of the range is survived). The **delay
margin** is the largest measurement delay survived: the lower end of the delay bracket.

Each evaluation flies the ``hover`` base (the benchmark vehicle hovering at 1 m, a 20 %
uniform parameter draw per seed) from a start offset of :data:`START_OFFSET` (10 cm on each
axis and 0.1 rad of yaw off the reference), with one kind set to the intensity, all seeds as one batch,
on our plant or on RotorPy's (a base with ``[rotorpy] fly``: the same kinds act there through
its wind and the SPEC §14.6 faults; :class:`quadsmc.plants.rotorpy.RotorPy`). Per kind:

==============  ============================================  ==========  ===========
kind            what the intensity sets                        unit        range
==============  ============================================  ==========  ===========
``wind``        Dryden gusts, mean w along x, σ = w/2 per axis  m/s         0 – 20
``force``       constant world force along x, per 0.5 kg        N           0 – 10
``torque``      constant body torque about x, per hummingbird   N·m         0 – 1
``motor_loss``  η of rotor 1 from t = 1 s                       fraction    0 – 0.95
``payload``     Δm from t = 1 s                                 ratio       0 – 6
``param``       uncertainty half-width δ (uniform per seed)     fraction    0 – 0.95
``delay``       measurement delay                               s           0 – 0.2
==============  ============================================  ==========  ===========

Examples
--------
>>> sorted(KINDS)[:3]
['delay', 'force', 'motor_loss']
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from quadsmc.scenario.files import Scenario, scenario_from_dict

__all__ = ["KINDS", "START_OFFSET", "fails", "failure_point", "limit_scenario", "limits_study", "run_limits"]

#: kind → (unit, high end of the bisection range).
KINDS = {"wind": ("m/s", 20.0), "force": ("N", 10.0), "torque": ("N·m", 1.0),
         "motor_loss": ("fraction", 0.95), "payload": ("ratio", 6.0), "param": ("fraction", 0.95),
         "delay": ("s", 0.2)}
_BASE_DURATION = 8.0
_FAULT_T = 1.0
#: Added to the base's initial state (x, y, z, φ, θ, ψ, velocities, rates): a hover from rest at
#: its reference excites no lateral or yaw mode, so an unstable one (a long delay) would grow
#: only from rounding and the verdict would depend on the plant's summation order.
START_OFFSET = (0.1, -0.1, -0.1, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def limit_scenario(base: Scenario, kind: str, intensity: float, duration: float) -> Scenario:
    """``base`` with disturbance ``kind`` at ``intensity`` (module docstring), ``duration`` s."""
    if kind not in KINDS:
        raise ValueError(f"kind = {kind!r}: expected one of {', '.join(KINDS)}")
    d = base.to_dict()
    d["include"] = []
    d["initial"] = {**d["initial"], "state": [float(a) + b for a, b in
                                              zip(d["initial"]["state"], START_OFFSET)]}
    d["simulation"]["duration"] = duration
    d["uncertainty"] = {"delta": 0.2, "mode": "uniform"}
    d["faults"] = {}
    d["disturbance"] = {k: v for k, v in d["disturbance"].items() if k != "wind"}
    x = float(intensity)
    if kind == "wind" and x > 0:
        spec = f"dryden:{x:.6g},0,0,{x / 2:.6g},{x / 2:.6g},{x / 2:.6g},1"
        d["disturbance"] = {**d["disturbance"], "wind": spec}
        d["rotorpy"] = {**d["rotorpy"], "wind": spec}
    elif kind == "force":
        d["faults"] = {"force": [x, 0.0, 0.0], "scale_mass": 0.5}
    elif kind == "torque":
        d["faults"] = {"torque": [x, 0.0, 0.0], "scale_inertia": [3.65e-3, 3.68e-3, 7.03e-3]}
    elif kind == "motor_loss":
        d["faults"] = {"motor_loss": [x, 0.0, 0.0, 0.0], "motor_loss_t": _FAULT_T}
    elif kind == "payload":
        d["faults"] = {"payload": x, "payload_t": _FAULT_T}
    elif kind == "param":
        d["uncertainty"] = {"delta": x, "mode": "uniform"}
    elif kind == "delay":
        dt = d["simulation"]["dt"]
        d["sensors"] = {**d["sensors"], "delay": round(x / dt) * dt}
    return scenario_from_dict(d, source=f"limits {kind} = {x:.4g}")


def fails(scenario: Scenario, controller: str, seeds: int, bound: float) -> bool:
    """Whether more than half of ``seeds`` runs fail (diverge, or exceed ``bound`` on some axis
    after the first 2 s), flown as one batch (on RotorPy when ``[rotorpy] fly``)."""
    from quadsmc.simulation.loop import simulate

    rng = np.random.default_rng(scenario.simulation.seed)
    res = simulate(scenario, controller, batch=seeds, log_signals=False, rng=rng)
    late = res.t >= 2.0
    err = np.abs(res.x[:, late, :3] - res.ref.r[None, late, :3])
    peak = np.where(np.isfinite(err), err, np.inf).max(axis=(1, 2))
    failed = res.diverged | ~(peak <= bound)
    return bool(failed.sum() > seeds / 2)


def failure_point(base: Scenario, controller: str, kind: str, *, seeds: int, bound: float,
                  iterations: int = 6, duration: float = _BASE_DURATION) -> dict:
    """Bisection of the failure point of ``controller`` for ``kind``.

    Returns a dict: controller, kind, unit, failure_point (``nan`` when ``high`` is survived),
    survived (the largest intensity seen to survive), bracket_high, evaluations.
    """
    unit, high = KINDS[kind]
    n = 0

    def bad(x):
        nonlocal n
        n += 1
        return fails(limit_scenario(base, kind, x, duration), controller, seeds, bound)

    lo, hi = 0.0, high
    if bad(0.0):
        return dict(controller=controller, kind=kind, unit=unit, failure_point=0.0,
                    survived=math.nan, bracket_high=0.0, evaluations=n)
    if not bad(hi):
        return dict(controller=controller, kind=kind, unit=unit, failure_point=math.nan,
                    survived=hi, bracket_high=hi, evaluations=n)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if bad(mid) else (mid, hi)
    return dict(controller=controller, kind=kind, unit=unit, failure_point=hi, survived=lo,
                bracket_high=hi, evaluations=n)


def run_limits(base: Scenario, controllers, kinds=tuple(KINDS), *, seeds: int, bound: float,
               client=None, iterations: int = 6, duration: float = _BASE_DURATION) -> pd.DataFrame:
    """:func:`failure_point` for every (controller, kind); the delay margin is the
    ``survived`` of kind ``delay``.

    Parameters
    ----------
    base : Scenario
        The task the disturbances are added to (its own faults and wind are cleared).
    controllers : sequence of str
    kinds : sequence of str
        Names of :data:`KINDS`.
    seeds : int
        Runs per evaluation (one batch).
    bound : float
        Position error after 2 s that counts as failed, m.
    client : dask.distributed.Client, optional
        One task per (controller, kind) on it; default: here, one after the other.
    iterations : int
        Bisection steps after the two ends.
    duration : float
        Flight length, s.

    Returns
    -------
    pandas.DataFrame
        One row per (controller, kind): the dicts of :func:`failure_point`.
    """
    jobs = [(c, k) for c in controllers for k in kinds]
    kw = dict(seeds=seeds, bound=bound, iterations=iterations, duration=duration)
    if client is None:
        rows = [failure_point(base, c, k, **kw) for c, k in jobs]
    else:
        futs = [client.submit(failure_point, base, c, k, pure=False, **kw) for c, k in jobs]
        rows = client.gather(futs)
    return pd.DataFrame(rows)


def limits_study(out, controllers, kinds=tuple(KINDS), *, seeds: int = 10, quick: bool = False,
                 scheduler: str | None = None, workers: int | None = None,
                 plants=("quadsmc",), rotorpy_engine: str = "compiled") -> pd.DataFrame:
    """``quadsmc benchmark --limits``: :func:`run_limits` on the benchmark vehicle (``quick``:
    3 bisection steps of 5 s flights) on a Dask cluster, per plant of
    :data:`quadsmc.studies.benchmark.PLANTS` (a ``plant`` column first); writes ``limits.csv``,
    ``limits.md`` and ``limits.png`` into ``out``; ``rotorpy_engine`` steps the RotorPy plants
    (``[rotorpy] engine``, as in :func:`quadsmc.studies.benchmark.run_benchmark`)."""
    from quadsmc.report.leaderboard import write_limits
    from quadsmc.studies.benchmark import (
        FAIL_BOUND,
        BenchmarkError,
        load_task,
        plan_cells,
    )
    from quadsmc.studies.cluster import dask_client

    bad = [k for k in kinds if k not in KINDS]
    if bad:
        raise BenchmarkError(f"--limits {bad[0]!r}: unknown kind; expected {', '.join(KINDS)}")
    plan_cells(["payload"], plants, controllers, quick=quick)  # names checked here
    kw = {"seeds": seeds, "bound": FAIL_BOUND, "iterations": 3 if quick else 6,
          "duration": 5.0 if quick else _BASE_DURATION}
    tables = []
    with dask_client(scheduler, workers) as (client, _):
        for plant in plants:
            t = run_limits(load_task("payload", plant, rotorpy_engine=rotorpy_engine), controllers, kinds, client=client, **kw)
            t.insert(0, "plant", plant)
            tables.append(t)
    table = pd.concat(tables, ignore_index=True)
    write_limits(table, out, bound=FAIL_BOUND, seeds=seeds)
    return table
