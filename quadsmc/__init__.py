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

from .integrity import quiet_startup_interrupts as _quiet_startup

_quiet_startup()  # first: Ctrl-C while the `quadsmc` command imports exits 130, no traceback

from ._version import __version__ as __version__  # noqa: E402

from .vehicles import *  # noqa: F401,F403
from .vehicles import __all__ as _vehicles_all
from .plant import Actuators, NativePlant, Plant, mix, quad_rhs, subsystem_terms, unmix
from .expressions import Expression, ExpressionError
from .references import PrefilterWarning, Reference, prefilter
from .disturbances import Disturbance
from .fractional import FractionalOperator, FractionalPair, gl_weights
from .controllers import (AttitudeController, Cascade, ControllerState, PositionController,
                          Track, VehicleController, make_controller, register, registered)
from .scenario import Scenario, ScenarioError, load_scenario, scenario_from_dict
from .simulate import simulate, simulate_scenarios
from .results import SimResult, load_results
from .table_files import read_table, write_table
from .campaign import CampaignResult, load_campaign, run_campaign
from .paper import run_study
from .tuning import tune
from .rotorpy_plant import simulate_rotorpy
from .allocation import allocate, plus_matrices
from .autogains import auto_gains, loop_bandwidths
from .winddrag import WindDrag
from .limits import ResourceLimitError, memory_budget
from .integrity import IntegrityError, OutputFolder
from .truth import estimator_truth
from .ablation import run_ablation
from .faults import DelayLine, Faults
from .benchmark import run_benchmark
from .margins import run_limits
from . import estimation, metrics, theory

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
    "run_campaign", "load_campaign", "CampaignResult", "run_study", "tune", "simulate_rotorpy",
    "ResourceLimitError", "memory_budget", "IntegrityError", "OutputFolder",
    "estimator_truth", "run_ablation", "estimation",
    "Faults", "DelayLine", "run_benchmark", "run_limits",
    "allocate", "plus_matrices", "auto_gains", "loop_bandwidths", "WindDrag",
]
