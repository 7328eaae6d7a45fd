"""The arguments of :func:`quadsmc.simulate`, checked before anything is allocated.

Every mistake raises :class:`quadsmc.arguments.ArgumentError` (a ``ValueError``) naming the
argument, never a ``TypeError`` or a NumPy broadcasting error from inside the loop.

Examples
--------
>>> from quadsmc import load_scenario
>>> check_simulate(load_scenario("hover"), None, batch=2, x0=[0.0] * 12)
>>> check_simulate(load_scenario("hover"), None, batch=2, x0=[0.0] * 11)
Traceback (most recent call last):
...
quadsmc.arguments.ArgumentError: x0: shape (11,); expected 12 numbers, or (batch = 2, 12)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from quadsmc.arguments import ArgumentError, finite_array, instance, integer, optional_callable, shown

__all__ = ["check_simulate"]


def check_simulate(scenario, controller, *, batch=1, params=None, disturbance=None, x0=None,
                   reference=None, reference_written=None, rng=None, progress=None,
                   log_signals=None, plant=None, faults=None) -> None:
    """Raise :class:`~quadsmc.arguments.ArgumentError` for the first argument of
    :func:`quadsmc.simulate` it could not use (see its parameters)."""
    from quadsmc.controllers.base import VehicleController
    from quadsmc.model.faults import Faults
    from quadsmc.model.plant import Plant
    from quadsmc.model.vehicles import QuadParams
    from quadsmc.plants.base import PlantDescription
    from quadsmc.plants.choice import PLANT_NAMES
    from quadsmc.scenario.files import Scenario

    if not isinstance(scenario, Scenario):
        raise ArgumentError(f"scenario = {shown(scenario)}: expected a Scenario "
                            "(quadsmc.load_scenario or scenario_from_dict)")
    if not (controller is None or isinstance(controller, (str, VehicleController))):
        raise ArgumentError(f"controller = {shown(controller)}: expected a controller name, "
                            "a VehicleController or None")
    batch = integer("batch", batch, minimum=1)
    instance("params", params, QuadParams, "a QuadParams")
    if params is not None and params.batch_size not in (1, batch):
        raise ArgumentError(f"params: {params.batch_size} members; expected 1 or batch = "
                            f"{batch}")
    if disturbance is not None and not callable(getattr(disturbance, "evaluate", None)):
        raise ArgumentError(f"disturbance = {shown(disturbance)}: expected a Disturbance "
                            "(quadsmc.Disturbance) or None")
    if x0 is not None:
        finite_array("x0", x0, [(12,), (batch, 12)], f"12 numbers, or (batch = {batch}, 12)")
    n = scenario.simulation.n_steps + 1
    if reference is not None:
        if isinstance(reference, (str, bytes)) or not isinstance(reference, Sequence) \
                or len(reference) != 3:
            raise ArgumentError(f"reference = {shown(reference)}: expected a Track (r, dr, "
                                "ddr) of three arrays")
        shape = f"({n}, 4) or ({n}, batch = {batch}, 4) numbers"
        first = None
        for part, value in zip(("r", "dr", "ddr"), reference):
            arr = finite_array(f"reference.{part}", value, [(n, 4), (n, batch, 4)], shape)
            if first is not None and arr.shape != first:
                raise ArgumentError(f"reference.{part}: shape {arr.shape}; expected that of "
                                    f"reference.r, {first}")
            first = arr.shape
        if reference_written is not None:
            finite_array("reference_written", reference_written, [first],
                         f"the shape of reference.r, {first}")
    elif reference_written is not None:
        finite_array("reference_written", reference_written, [(n, 4), (n, batch, 4)],
                     f"({n}, 4) or ({n}, batch = {batch}, 4) numbers")
    if rng is not None:
        usable = (isinstance(rng, np.random.Generator) if params is None
                  else callable(getattr(rng, "standard_normal", None)))
        if not usable:
            raise ArgumentError(f"rng = {shown(rng)}: expected a numpy.random.Generator "
                                "(numpy.random.default_rng(seed)) or None")
    optional_callable("progress", progress, "progress(k, n)")
    if not (log_signals is None or isinstance(log_signals, bool) or (
            isinstance(log_signals, (tuple, list, set, frozenset))
            and all(isinstance(s, str) for s in log_signals))):
        raise ArgumentError(f"log_signals = {shown(log_signals)}: expected True, False, None "
                            "or a tuple of signal names")
    if not (plant is None or isinstance(plant, (Plant, PlantDescription))
            or (isinstance(plant, str) and plant in PLANT_NAMES)):
        raise ArgumentError(f"plant = {shown(plant)}: expected one of {', '.join(PLANT_NAMES)}, "
                            "a PlantDescription (quadsmc.plants.rotorpy.RotorPy), a Plant or "
                            "None")
    instance("faults", faults, Faults, "a Faults")
