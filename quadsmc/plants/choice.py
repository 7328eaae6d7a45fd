"""The choice of plant: ``simulate``'s ``plant=`` resolved into a plant description.

Examples
--------
>>> from quadsmc import load_scenario
>>> describe(None, load_scenario("hover")).name
'quadsmc'
>>> describe("crazyflie", load_scenario("hover")).name
'crazyflie'
"""

from __future__ import annotations

from quadsmc.model.plant import Plant
from quadsmc.plants.base import BuiltPlant, OurModel, PlantDescription
from quadsmc.plants.rotorpy import ROTORPY_VEHICLES, RotorPy
from quadsmc.scenario.files import Scenario

__all__ = ["PLANT_NAMES", "describe"]

#: The names ``plant=`` takes: our model, then RotorPy's vehicles.
PLANT_NAMES = ("quadsmc", *ROTORPY_VEHICLES)


def describe(plant, scenario: Scenario) -> PlantDescription:
    """The description of ``plant`` for ``scenario``.

    Parameters
    ----------
    plant : None, str, PlantDescription or Plant
        ``None``: the scenario's choice, RotorPy's ``[rotorpy] vehicle`` when its
        ``[rotorpy] fly`` is set, else our model; a name of :data:`PLANT_NAMES`
        (``"quadsmc"``, or a RotorPy vehicle with the scenario's ``[rotorpy]`` wind and
        engine); a description; or a built plant.
    scenario : Scenario

    Raises
    ------
    ValueError
        An unknown plant name.
    """
    if isinstance(plant, PlantDescription):
        return plant
    if isinstance(plant, Plant):
        return BuiltPlant(plant)
    if plant is None:
        plant = scenario.rotorpy.vehicle if scenario.rotorpy.fly else "quadsmc"
    if plant == "quadsmc":
        return OurModel()
    if plant in PLANT_NAMES:
        return RotorPy(plant)
    raise ValueError(f"plant = {plant!r}: expected one of {', '.join(PLANT_NAMES)}, a "
                     "PlantDescription or a Plant")

