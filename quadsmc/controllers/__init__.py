"""Controllers: the contract, the cascade, the registry and the built-in laws."""

from .base import (AttitudeController, ControllerState, Gains, PositionController, Track,
                   VehicleController, channel_gain, wrap_angle)
from .cascade import Cascade, CascadeConfig, desired_attitude, limit_tilt
from .pid import PIDAttitude, PIDPosition, pid_gains
from .registry import ControllerSpecError, make_controller, register, registered
from .rbf import RBFNetwork
from .nn_fismc import NNFISMC, NNFISMCGains
from .nn_bftsmc import NNBFTSMC, NNBFTSMCGains, fast_terminal_phi
from .fsmc import FSMC, FSMCGains
from .rise import RISE, RISEGains
from .nn_pd_smc import NNPDSMC, NNPDSMCGains
from .abftsmc import ABFTSMC, ABFTSMCGains
from .se3 import SE3, SE3Gains
from .adrc import ADRC, ADRCGains, ADRCPosition, ADRCPositionGains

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


@register("pid", "vehicle", "PID cascade (pid-pos over pid-att), poles placed per loop")
def _pid_cascade(params, dt, *, position=None, attitude=None, cascade=None):
    """Whole-vehicle PID: gains as ``{"position": {...}, "attitude": {...}}``."""
    ctrl = Cascade(PIDPosition(params, dt, **(position or {})),
                   PIDAttitude(params, dt, **(attitude or {})), **(cascade or {}))
    ctrl.name = "pid"
    return ctrl


_pid_cascade.parts = {"position": PIDPosition, "attitude": PIDAttitude}


__all__ = [
    "Track", "ControllerState", "Gains", "VehicleController", "PositionController",
    "AttitudeController", "channel_gain", "wrap_angle",
    "Cascade", "CascadeConfig", "desired_attitude", "limit_tilt",
    "PIDPosition", "PIDAttitude", "pid_gains",
    "make_controller", "register", "registered", "ControllerSpecError",
    "RBFNetwork", "NNFISMC", "NNFISMCGains", "NNBFTSMC", "NNBFTSMCGains", "fast_terminal_phi",
    "FSMC", "FSMCGains", "RISE", "RISEGains", "NNPDSMC", "NNPDSMCGains", "ABFTSMC",
    "ABFTSMCGains", "SE3", "SE3Gains", "ADRC", "ADRCGains", "ADRCPosition", "ADRCPositionGains",
]
