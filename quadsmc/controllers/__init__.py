"""Controllers: the contract, the cascade, the registry and the built-in laws."""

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

register("pid-pos", "position")(PIDPosition)
register("pid-att", "attitude")(PIDAttitude)
register("nn-fismc", "attitude")(NNFISMC)
register("nn-bftsmc", "position")(NNBFTSMC)
register("fsmc", "attitude")(FSMC)
register("rise", "attitude")(RISE)
register("nn-pd-smc", "position")(NNPDSMC)
register("abftsmc", "position")(ABFTSMC)
register("se3", "vehicle")(SE3)
register("adrc", "attitude")(ADRC)
register("adrc-pos", "position")(ADRCPosition)
register("indi", "attitude")(INDI)
register("l1-se3", "vehicle")(L1SE3)
register("mpc", "vehicle")(MPC)
register("l1-mpc", "vehicle")(L1MPC)
register("geo-a", "vehicle")(GeoA)
register("mpc-pos", "position")(MPCPosition)


@register("pid", "vehicle", "PID cascade (pid-pos over pid-att), poles placed per loop")
def _pid_cascade(params, dt, *, position=None, attitude=None, cascade=None):
    """Whole-vehicle PID: gains as ``{"position": {...}, "attitude": {...}}``."""
    every = (cascade or {}).get("position_every", 1)
    ctrl = Cascade(PIDPosition(params, dt * every, **(position or {})),
                   PIDAttitude(params, dt, **(attitude or {})), **(cascade or {}))
    ctrl.name = "pid"
    return ctrl


_pid_cascade.parts = {"position": PIDPosition, "attitude": PIDAttitude}


@register("learned-pid", "vehicle", "pid plus a small MLP residual trained by CMA-ES")
def _learned_pid(params, dt, *, position=None, attitude=None, cascade=None, policy=None):
    """``pid`` (gains as its) plus the residual of ``policy`` (a :class:`Policy` or a policy
    file; default the shipped one, :mod:`quadsmc.controllers.learned`)."""
    base = _pid_cascade(params, dt, position=position, attitude=attitude, cascade=cascade)
    if policy is None:
        policy = shipped_policy("learned-pid")
    elif not isinstance(policy, Policy):
        policy = Policy.load(policy)
    return LearnedResidual(base, policy, "learned-pid")


_learned_pid.parts = _pid_cascade.parts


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
