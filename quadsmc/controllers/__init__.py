"""Controllers: the contract, the cascade, the registry and the built-in laws.

Each law's module registers its classes (``@register``, :mod:`quadsmc.controllers.facts`);
importing it here is what makes its names known.
"""

from quadsmc.controllers.base import (AttitudeController, ControllerState, Gains, PositionController, Track,
                   VehicleController, channel_gain, wrap_angle)
from quadsmc.controllers.cascade import Cascade, CascadeConfig, desired_attitude, limit_tilt
from quadsmc.controllers.pid import PIDAttitude, PIDPosition, pid_gains
from quadsmc.controllers.registry import ControllerSpecError, make_controller, register, registered
from quadsmc.controllers.rbf import RBFNetwork
from quadsmc.controllers.nn_fismc import NNFISMC, NNFISMCGains
from quadsmc.controllers.nn_bftsmc import NNBFTSMC, NNBFTSMCGains, fast_terminal_phi
from quadsmc.controllers.fsmc import FSMC, FSMCGains
from quadsmc.controllers.rise import RISE, RISEGains
from quadsmc.controllers.nn_pd_smc import NNPDSMC, NNPDSMCGains
from quadsmc.controllers.abftsmc import ABFTSMC, ABFTSMCGains
from quadsmc.controllers.se3 import SE3, SE3Gains
from quadsmc.controllers.adrc import ADRC, ADRCGains, ADRCPosition, ADRCPositionGains
from quadsmc.controllers.indi import INDI, INDIGains
from quadsmc.controllers.l1_se3 import L1SE3, L1SE3Gains
from quadsmc.controllers.learned import LearnedResidual, Policy, PolicyFileError, shipped_policy
from quadsmc.controllers.mpc import MPC, MPCGains
from quadsmc.controllers.l1_mpc import L1MPC, L1MPCGains
from quadsmc.controllers.geo_a import GeoA, GeoAGains
from quadsmc.controllers.mpc_pos import MPCPosition, MPCPositionGains

__all__ = [
    "Track", "ControllerState", "Gains", "VehicleController", "PositionController",
    "AttitudeController", "channel_gain", "wrap_angle",
    "Cascade", "CascadeConfig", "desired_attitude", "limit_tilt",
    "PIDPosition", "PIDAttitude", "pid_gains",
    "make_controller", "register", "registered", "ControllerSpecError",
    "RBFNetwork", "NNFISMC", "NNFISMCGains", "NNBFTSMC", "NNBFTSMCGains", "fast_terminal_phi",
    "FSMC", "FSMCGains", "RISE", "RISEGains", "NNPDSMC", "NNPDSMCGains", "ABFTSMC",
    "ABFTSMCGains", "SE3", "SE3Gains", "ADRC", "ADRCGains", "ADRCPosition", "ADRCPositionGains",
    "INDI", "INDIGains", "L1SE3", "L1SE3Gains", "LearnedResidual", "Policy", "PolicyFileError",
    "shipped_policy", "MPC", "MPCGains", "L1MPC", "L1MPCGains", "GeoA", "GeoAGains",
    "MPCPosition", "MPCPositionGains",
]
