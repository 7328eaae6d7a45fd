"""quadsmc: robust adaptive sliding-mode control of quadrotors.

The data flow reads top-down: a :class:`Scenario` (``load_scenario``) names a vehicle
(:class:`QuadParams`), references, disturbances and a controller (``make_controller``);
:func:`simulate` runs plant and controller and returns a :class:`SimResult`, whose
``metrics()`` table and files are what the reports (``quadsmc.report``, e.g.
``plot_run``) are built from.

Examples
--------
>>> import quadsmc
>>> sc = quadsmc.load_scenario("hover")
>>> ctrl = quadsmc.make_controller("pid", sc.nominal_params(), sc.simulation.dt)
>>> ctrl.name
'pid'
"""

from quadsmc.integrity import quiet_startup_interrupts as _quiet_startup

_quiet_startup()  # first: Ctrl-C while the `quadsmc` command imports exits 130, no traceback

from quadsmc.kernel_cache import refresh as _refresh_kernel_cache  # noqa: E402

_refresh_kernel_cache()  # before any kernel loads from the disk cache: sources edited since?

from quadsmc._version import __version__ as __version__  # noqa: E402

from quadsmc.model.vehicles import *  # noqa: F401,F403
from quadsmc.model.vehicles import __all__ as _vehicles_all
from quadsmc.model.plant import Actuators, NativePlant, Plant, mix, quad_rhs, subsystem_terms, unmix
from quadsmc.scenario.expressions import Expression, ExpressionError
from quadsmc.scenario.references import PrefilterWarning, Reference, prefilter
from quadsmc.scenario.disturbances import Disturbance
from quadsmc.controllers.fractional import FractionalOperator, FractionalPair, gl_weights
from quadsmc.controllers import (AttitudeController, Cascade, ControllerState, PositionController,
                          Track, VehicleController, make_controller, register, registered)
from quadsmc.scenario.files import Scenario, ScenarioError, load_scenario, scenario_from_dict
from quadsmc.simulation.loop import simulate, simulate_scenarios
from quadsmc.simulation.results import SimResult, load_results
from quadsmc.table_files import read_table, write_table
from quadsmc.studies.campaign import run_campaign
from quadsmc.studies.campaign_store import CampaignResult, load_campaign
from quadsmc.studies.paper import run_study
from quadsmc.studies.tuning import tune
from quadsmc.plants.base import OurModel, PlantDescription
from quadsmc.plants.rotorpy import RotorPy
from quadsmc.model.allocation import allocate, plus_matrices
from quadsmc.controllers.gain_rule import auto_gains
from quadsmc.model.autogains import loop_bandwidths
from quadsmc.scenario.wind import WindDrag
from quadsmc.limits import ResourceLimitError, memory_budget
from quadsmc.integrity import IntegrityError, OutputFolder
from quadsmc.model.truth import estimator_truth
from quadsmc.studies.ablation import run_ablation
from quadsmc.model.faults import DelayLine, Faults
from quadsmc.studies.benchmark import run_benchmark
from quadsmc.studies.margins import run_limits
from quadsmc.simulation import estimation, metrics
from quadsmc.analysis import theory

__all__ = [
    *_vehicles_all,
    "Actuators", "Plant", "NativePlant", "mix", "unmix", "quad_rhs", "subsystem_terms",
    "Expression", "ExpressionError", "Reference", "PrefilterWarning", "prefilter", "Disturbance",
    "FractionalOperator", "FractionalPair", "gl_weights",
    "AttitudeController", "PositionController", "VehicleController", "Cascade",
    "ControllerState", "Track", "make_controller", "register", "registered",
    "Scenario", "ScenarioError", "load_scenario", "scenario_from_dict",
    "simulate", "simulate_scenarios", "SimResult", "load_results", "metrics", "theory",
    "write_table", "read_table",
    "run_campaign", "load_campaign", "CampaignResult", "run_study", "tune",
    "PlantDescription", "OurModel", "RotorPy",
    "ResourceLimitError", "memory_budget", "IntegrityError", "OutputFolder",
    "estimator_truth", "run_ablation", "estimation",
    "Faults", "DelayLine", "run_benchmark", "run_limits",
    "allocate", "plus_matrices", "auto_gains", "loop_bandwidths", "WindDrag",
]
