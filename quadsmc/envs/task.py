"""A task as environments fly it: its scenario, and the draws of each run.

An episode is one run of the task's Monte Carlo campaign (:mod:`quadsmc.studies.campaign`):
run ``i`` of campaign seed ``s`` draws its parameter factors, disturbance amplitudes and
shifts, initial state, sensor noise and fault directions from the streams
``SeedSequence([s, i, stream])``, exactly as the benchmark's cells do (seed 0, runs ``0 … N − 1``;
the tuning's training split flies runs 1000 on,
:func:`~quadsmc.studies.benchmark_tuning.training_runs`). So run ``i`` of an environment is
the benchmark's run ``i``, to the bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quadsmc.model.integrators import METHODS
from quadsmc.model.plant import NativePlant
from quadsmc.model.vehicles import apply_uncertainty
from quadsmc.scenario.disturbances import Disturbance, DisturbanceSet
from quadsmc.scenario.files import Scenario, load_scenario
from quadsmc.scenario.wind import MemberWinds, WindDrag, make_wind

__all__ = ["EnvSetupError", "PLANTS", "Member", "load_env_scenario", "members"]

#: Plants an environment flies: ours, or ours with a RotorPy vehicle's parameters
#: (:func:`quadsmc.plants.rotorpy.rotorpy_scenario`).
PLANTS = ("quadsmc", "hummingbird", "crazyflie")


class EnvSetupError(ValueError):
    """Bad environment input: the message names the argument, its value and what was expected."""


def load_env_scenario(task: str | None = None, path=None, plant: str = "quadsmc",
                      quick: bool = False) -> Scenario:
    """The scenario of a benchmark ``task`` (:func:`quadsmc.studies.benchmark.load_task`) or
    of the scenario file ``path`` (:func:`quadsmc.load_scenario`), on ``plant``.

    On ``hummingbird`` or ``crazyflie`` the vehicle is RotorPy's, its parameters mapped as
    :func:`~quadsmc.plants.rotorpy.quad_params_from_rotorpy` maps them, and the SPEC §2 model
    flies it (RotorPy's own engine cannot be stepped one control step at a time from a
    compiled batch); additive disturbances are dropped, as on RotorPy, the wind kept.

    Raises
    ------
    EnvSetupError
        Unknown task or plant, neither or both of ``task`` and ``path``, a file that does not load.
    """
    from quadsmc.scenario.files import ScenarioError
    from quadsmc.studies.benchmark import TASKS, BenchmarkError, load_task

    if plant not in PLANTS:
        raise EnvSetupError(f"plant = {plant!r}: unknown plant; expected one of {', '.join(PLANTS)}")
    if (task is None) == (path is None):
        raise EnvSetupError(f"task = {task!r}, path = {path!r}: expected exactly one of a "
                            f"benchmark task ({', '.join(TASKS)}) or a scenario file path")
    try:
        if task is not None:
            if task not in TASKS:
                raise EnvSetupError(f"task = {task!r}: unknown task; expected one of "
                                    f"{', '.join(TASKS)} (or path = a scenario file)")
            sc = load_task(task, "quadsmc", quick=quick)
        else:
            if not Path(path).is_file():
                raise EnvSetupError(f"path = {str(path)!r}: no such scenario file; expected a "
                                    "TOML scenario file")
            sc = load_scenario(path)
    except (ScenarioError, BenchmarkError) as exc:
        raise EnvSetupError(str(exc)) from None
    if plant != "quadsmc":
        from quadsmc.plants.rotorpy import rotorpy_scenario

        wind = sc.disturbance.wind
        sc = rotorpy_scenario(sc, plant)
        if wind:
            sc = sc.model_copy(update={"disturbance": sc.disturbance.model_copy(
                update={"wind": wind})})
    if not sc.nominal_params().has_rotors:
        raise EnvSetupError(f"scenario {sc.name!r}: vehicle {sc.nominal_params().name!r} has no "
                            "rotor data (Kp, Cd); expected a vehicle with rotors")
    return sc


class _RunWind(WindDrag):
    """:class:`~quadsmc.scenario.wind.WindDrag` of one run: the wind run ``i`` meets as
    member ``i`` of a batch of the campaign's runs (child ``i`` of ``SeedSequence(seed)``)."""

    def __init__(self, base, spec, params, dt, n_steps, seed, run):
        super().__init__(base, spec, params, dt, n_steps, seed)
        self._run = int(run)

    def _series(self, batch):
        if self._w is None:
            child = np.random.SeedSequence(self._seed, spawn_key=(self._run,))
            winds = MemberWinds([make_wind(self.spec, self.dt, np.random.default_rng(child))])
            members = np.zeros(1, np.int64)
            w = np.empty((self._n, 1, 3))
            for k in range(self._n):
                w[k] = winds.update(k * self.dt, None, members)
            p = self._p
            k = np.stack([np.broadcast_to(np.asarray(getattr(p, f), float) / np.asarray(p.m, float),
                                          (1,)) for f in ("Kx", "Ky", "Kz")], axis=-1)
            self._w = w * k[None]
        return self._w


@dataclass
class Member:
    """One run, ready to fly: the plant of the runs set up together (started at their initial
    states; this run is row ``row``) and its compiled record (:meth:`NativePlant.compiled`),
    this run's initial state, initial rotor speeds, noise stream and disturbance (its own row
    of the plant's, or ``None`` when the task has none)."""

    run: int
    plant: NativePlant
    row: int
    x0: np.ndarray
    noise: np.random.Generator | None
    record: tuple = None
    omega0: np.ndarray = None
    disturbance: object = None


def _row_disturbance(dist, j):
    """Member ``j``'s own disturbance of the batch disturbance ``dist`` (the same numbers as
    row ``j`` of ``dist``), or ``None`` when ``dist`` is empty."""
    if isinstance(dist, DisturbanceSet):
        return dist.members[j]
    if isinstance(dist, Disturbance) and not dist.exprs:
        return None
    if dist.scale is None and dist.shift is None:
        return dist  # the same for every member
    return dist.with_draws(scale=None if dist.scale is None else dist.scale[j:j + 1],
                           shift=None if dist.shift is None else dist.shift[j:j + 1])


def members(scenario: Scenario, runs, campaign_seed: int, nominal=None,
            noise: bool = True) -> list[Member]:
    """Runs ``runs`` of ``scenario``'s campaign ``campaign_seed`` (module docstring), as
    :func:`quadsmc.studies.draws.simulate_runs` sets them up for :func:`quadsmc.simulate`
    (one plant for them all); ``nominal``: the scenario's nominal parameters, if at hand;
    ``noise``: give each its sensor-noise stream."""
    from quadsmc.studies.draws import run_generator, sample_runs
    from quadsmc.studies.montecarlo_config import montecarlo_config

    runs = [int(r) for r in runs]
    plan = scenario.plan()
    cfg = montecarlo_config(scenario)
    d = sample_runs(scenario, runs, seed=campaign_seed, config=cfg)
    nominal = scenario.nominal_params() if nominal is None else nominal
    params = apply_uncertainty(nominal, d.factors)
    dist = scenario.disturbance.disturbance()
    if cfg.disturbance.active:
        dist = dist.with_draws(scale=d.scale, shift=d.shift)
    if scenario.disturbance.wind:
        dist = DisturbanceSet(tuple(
            _RunWind(dist.with_draws(scale=None if dist.scale is None else dist.scale[j:j + 1],
                                     shift=None if dist.shift is None else dist.shift[j:j + 1]),
                     scenario.disturbance.wind,
                     apply_uncertainty(nominal, {k: v[j:j + 1] for k, v in d.factors.items()}),
                     plan.dt, plan.plant_steps, plan.seed, r)
            for j, r in enumerate(runs)))
    faults = scenario.faults.faults(nominal, [(campaign_seed, r) for r in runs])
    plant = NativePlant(params, scenario.actuators.actuators(), dist, plan.dt,
                        METHODS[plan.method], faults=faults)
    x0 = np.ascontiguousarray(d.x0, dtype=float)
    plant.start(x0)
    rec = plant.compiled()
    omega = plant._act.omega
    return [Member(r, plant, j, x0[j], run_generator(campaign_seed, r, "sensors") if noise
                   else None, rec, omega[j], _row_disturbance(plant.disturbance, j))
            for j, r in enumerate(runs)]
