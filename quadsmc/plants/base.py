"""What a run flies: plant descriptions, which a scenario is flown on and which build a batch.

:func:`quadsmc.simulation.loop.simulate` names no plant. Its ``plant`` argument is resolved
(:func:`quadsmc.plants.choice.describe`) into a :class:`PlantDescription`, which says two
things: the scenario
as that plant flies it (:meth:`PlantDescription.scenario`: on RotorPy the vehicle becomes
RotorPy's and its wind replaces the additive disturbances), and how to build the
:class:`~quadsmc.model.plant.Plant` the loop steps for a batch of true parameters
(:meth:`PlantDescription.build`). :class:`OurModel` is the SPEC §2 model;
:class:`quadsmc.plants.rotorpy.RotorPy` RotorPy's multirotor. A :class:`Plant` built by hand
is flown as given.

Examples
--------
>>> from quadsmc import load_scenario
>>> sc = load_scenario("hover")
>>> OurModel().scenario(sc) is sc
True
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from quadsmc.model.integrators import METHODS
from quadsmc.model.plant import NativePlant, Plant
from quadsmc.scenario.files import Scenario

__all__ = ["PlantDescription", "OurModel", "BuiltPlant"]

class PlantDescription(ABC):
    """A plant before it is built: the scenario it flies, and the plant for a batch."""

    name = "plant"

    def scenario(self, scenario: Scenario) -> Scenario:
        """``scenario`` as this plant flies it (the vehicle controllers are built for);
        applying it twice gives the same scenario. Default: unchanged."""
        return scenario

    @abstractmethod
    def build(self, scenario: Scenario, params, *, batch: int, disturbance, faults) -> Plant:
        """The plant for ``batch`` members of true parameters ``params``.

        Parameters
        ----------
        scenario : Scenario
            As :meth:`scenario` returned it.
        params : QuadParams
            True parameters (floats or ``(B,)`` arrays).
        batch : int
        disturbance : object or None
            The additive disturbance (``None``: the scenario's).
        faults : Faults
            SPEC §14.6, drawn per member.
        """


class OurModel(PlantDescription):
    """The SPEC §2 model (:class:`~quadsmc.model.plant.NativePlant`) with the scenario's
    actuators, integrator, additive disturbances and wind drag."""

    name = "quadsmc"

    def build(self, scenario, params, *, batch, disturbance, faults):
        plan = scenario.plan()
        dist = disturbance if disturbance is not None else scenario.disturbance.disturbance()
        if scenario.disturbance.wind:
            from quadsmc.scenario.wind import WindDrag
            dist = WindDrag(dist, scenario.disturbance.wind, params, plan.dt, plan.plant_steps,
                            plan.seed)
        return NativePlant(params, scenario.actuators.actuators(), dist, plan.dt,
                           METHODS[plan.method], faults=faults)


class BuiltPlant(PlantDescription):
    """A :class:`Plant` already built: flown as given, the scenario unchanged."""

    def __init__(self, plant: Plant):
        self.plant = plant
        self.name = getattr(plant, "name", "plant")

    def build(self, scenario, params, *, batch, disturbance, faults):
        return self.plant
