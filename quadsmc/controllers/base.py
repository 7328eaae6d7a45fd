"""The controller contract: batched, explicit state, three kinds that compose.

A controller is built once from the *nominal* parameters it knows and its control step,
``Controller(params, dt, **gains)``, and is then stateless: everything that evolves during a
run (integrators, network weights, fractional memory, filters) lives in the state object that
``init(batch)`` returns. So a run is reset by calling ``init`` again, copied with
``copy.deepcopy(state)``, and reproduced exactly from the same inputs.

Three kinds (SPEC §4):

- :class:`VehicleController` — whole vehicle: ``step(t, x, ref, state) -> (u, state)`` with
  ``u = [u1, u2, u3, u4]``. The simulator only talks to this kind.
- :class:`PositionController` — the under-actuated subsystem: ``step(t, x, ref, u1, state)
  -> (u_xy, state)`` with ``u_xy = [u_x, u_y]`` of SPEC §3.
- :class:`AttitudeController` — the fully-actuated subsystem, in two phases so the cascade can
  put the position loop between them: ``thrust(t, x, ref_z, state) -> (u1, state)`` then
  ``moments(t, x, ref_att, state) -> (u234, state)``.

A position and an attitude controller are joined by :class:`quadsmc.controllers.Cascade`
into a vehicle controller; the pairing is named ``POSITION+ATTITUDE``.

All arrays carry a leading batch axis ``B``. ``step`` advances ``state`` in place and returns
it (copy it first to keep a snapshot).

Applied input (SPEC §14.2): after the plant has flown a step, the loop calls
``applied(u_cmd, u_applied, state)`` with the command and what the rotor limits let through
(before motor lag). Anti-windup reads it; the default does nothing, so a user's controller
needs no change. The cascade forwards it to both halves (:meth:`Cascade.applied`). Internal signals worth logging go into
``state.signals``, a dict of arrays of shape ``(B,)`` or ``(B, k)``, refreshed every step.
A controller that estimates a quantity of the plant declares which signal holds it with
``estimates()`` (SPEC §14.3), and every run then scores it (``est_*`` metrics).

Reference preview (SPEC §15.4): before a run the loop hands every controller the whole
sampled reference, ``set_reference(times, track)``; the default does nothing, a law that
plans over a horizon (the MPCs) keeps it (:mod:`quadsmc.controllers.preview`). The cascade
forwards it to both halves.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
import numpy as np

from quadsmc.controllers.errors import tracking_errors, wrap_angle
from quadsmc.scenario.references import Track
from quadsmc.model.vehicles import QuadParams

__all__ = [
    "Track",
    "ControllerState",
    "Gains",
    "VehicleController",
    "PositionController",
    "AttitudeController",
    "ChannelAttitudeController",
    "channel_gain",
    "wrap_angle",
]


class ControllerState:
    """Mutable attribute record of one controller's internal state for a batch.

    Attributes are arrays with a leading batch axis (or nested states / operators);
    ``signals`` maps names to the arrays logged by the simulator.
    """

    def __init__(self, **fields):
        self.signals: dict[str, np.ndarray] = {}
        self.__dict__.update(fields)

    def __repr__(self):
        keys = ", ".join(k for k in self.__dict__ if k != "signals")
        return f"ControllerState({keys})"


def channel_gain(value, n: int, name: str) -> np.ndarray:
    """A per-channel gain as an array of shape ``(n,)`` from a scalar or a sequence of ``n``.

    Raises
    ------
    ValueError
        Naming the gain, its value and the expected shape.
    """
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"gain {name} = {value!r}: expected a number or a list of {n} numbers")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"gain {name} = {value!r}: expected finite numbers")
    return arr


@dataclasses.dataclass(frozen=True)
class Gains:
    """Base of every controller's gain record (a frozen dataclass).

    Subclasses list their gains as fields with defaults. Unknown names raise ``TypeError``
    (the dataclass constructor does), and :meth:`check_positive` gives uniform messages.
    """

    def check_positive(self, *names, strict=True):
        for name in names:
            v = np.asarray(getattr(self, name), dtype=float)
            bad = ~np.isfinite(v) | ((v <= 0) if strict else (v < 0))
            if np.any(bad):
                raise ValueError(
                    f"gain {name} = {getattr(self, name)!r}: expected "
                    f"{'> 0' if strict else '>= 0'}")

    def as_dict(self) -> dict:
        return {k: (np.asarray(v).tolist() if not isinstance(v, str) else v)
                for k, v in dataclasses.asdict(self).items()}


def _has_text(value) -> bool:
    if isinstance(value, str):
        return True
    return isinstance(value, list | tuple) and any(_has_text(v) for v in value)


def _check_gain_types(controller: str, record: type, gains: dict):
    """A string where a gain takes numbers is named here, not deep in a float() call."""
    for f in dataclasses.fields(record):
        if f.name in gains and "str" not in str(f.type) and _has_text(gains[f.name]):
            raise ValueError(f"controller {controller!r}: gain {f.name} = {gains[f.name]!r}: "
                             "expected a number or a list of numbers")


class _Base(ABC):
    #: Short name used in the registry and in results.
    name: str = "custom"
    #: One line shown by ``quadsmc controllers``.
    summary: str = ""
    #: The gain record; subclasses override.
    Gains: type = Gains
    # The controller's facts (quadsmc.controllers.facts), with the defaults a user's class gets.
    #: ``gains = "auto"``: ``rule(bw) -> gains`` of :mod:`quadsmc.model.autogains`, written
    #: ``staticmethod(rule)``; None: no vehicle-scaled gains.
    auto_rule = None
    #: Gains the tuners search (fields of ``Gains``); empty: not tunable.
    tunable: tuple = ()
    #: Name in the report's tables and figures; None: the registry name.
    display_name: str | None = None
    #: Line colour in the paper's figures; None: matplotlib's colour cycle.
    color: str | None = None

    def __init__(self, params: QuadParams, dt: float, **gains):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt = {dt!r}: expected a control step > 0 s")
        self.params = params
        self.dt = float(dt)
        _check_gain_types(self.name, self.Gains, gains)
        try:
            self.gains = self.Gains(**gains)
        except TypeError as exc:
            bad = sorted(set(gains) - {f.name for f in dataclasses.fields(self.Gains)})
            known = ", ".join(f.name for f in dataclasses.fields(self.Gains))
            raise TypeError(
                f"controller {self.name!r}: unknown gain {bad[0] if bad else ''!r}; "
                f"expected some of: {known}") from exc
        self._setup()

    def _setup(self):
        """Precompute from ``self.params`` and ``self.gains`` (override)."""

    @abstractmethod
    def init(self, batch: int) -> ControllerState:
        """A fresh internal state for ``batch`` vehicles."""

    def applied(self, u_cmd: np.ndarray, u_applied: np.ndarray, state: ControllerState) -> None:
        """Learn what the actuators made of the last command (SPEC §14.2); default: nothing.

        Parameters
        ----------
        u_cmd, u_applied : ndarray, shape (B, 4), or (B, 2) for a position controller
            The last step's command and its applied (allocated, limit-respecting) value:
            ``[u1, u2, u3, u4]``, or ``[u_x, u_y]`` as the cascade hands them to its position
            part.
        state : ControllerState
            Updated in place (e.g. the saturation direction the next step's integrators
            respect).
        """

    @property
    def preview_horizon(self) -> float:
        """How far ahead of the current time the law reads the reference, s (0: it does
        not). :func:`quadsmc.simulation.loop.simulate` samples the scenario's reference that
        far past the run's end for :meth:`set_reference`."""
        return 0.0

    def set_reference(self, times, track: Track | None) -> None:
        """The run's whole sampled reference, for a law that previews it (SPEC §15.4);
        default: nothing.

        :func:`quadsmc.simulation.loop.simulate` calls it once before the run and with
        ``(None, None)`` after it, the scenario's own reference sampled
        :attr:`preview_horizon` past the run's end; a law that keeps the track samples it
        over its horizon
        (:mod:`quadsmc.controllers.preview`) and, without one, extrapolates what its step
        receives.

        Parameters
        ----------
        times : ndarray, shape (M,), or None
            The control grid t_k, s.
        track : Track or None
            r, ṙ, r̈ on it, each ``(M, C)`` or per member ``(M, B, C)``, with the channels the
            step sees (``[x, y, z, ψ]`` for a whole vehicle, ``[x, y]`` for a position half,
            ``[z]`` for an attitude half).
        """

    def config(self) -> dict:
        """What to record in results: name, kind and gains."""
        return {"name": self.name, "kind": self.kind, "gains": self.gains.as_dict()}

    def estimates(self) -> dict[str, str]:
        """The estimates this controller logs, as ``{truth name: signal name}`` (SPEC §14.3).

        A truth name is one of :data:`quadsmc.model.truth.TRUTH_SIGNALS` (``"truth.F"``,
        ``"truth.g"``, ``"truth.D"``, ``"truth.adrc"``, ``"truth.adrc_xy"``); the signal is
        one of this controller's ``state.signals`` with the same channels, e.g.
        ``{"truth.F": "F_hat"}``. The simulator records the mapping and
        :meth:`quadsmc.SimResult.metrics` scores each estimate against its truth
        (``est_rmse``, ``est_nrmse``, ``est_r2``, ``est_lag``). Default: no estimates.
        """
        return {}


class VehicleController(_Base):
    """Whole-vehicle controller: reference ``[x, y, z, ψ]`` in, ``[u1, u2, u3, u4]`` out."""

    kind = "vehicle"

    @abstractmethod
    def step(self, t: float, x: np.ndarray, ref: Track, state: ControllerState):
        """One control step.

        Parameters
        ----------
        t : float
            Time, s.
        x : ndarray, shape (B, 12)
            Measured state (SPEC §1).
        ref : Track
            Desired ``[x, y, z, ψ]`` with derivatives, each ``(B, 4)`` or ``(1, 4)``.
        state : ControllerState
            Advanced in place by ``dt``.

        Returns
        -------
        u : ndarray, shape (B, 4)
        state : ControllerState
        """


class PositionController(_Base):
    """Horizontal position controller (SPEC §3, subsystem (8)): returns ``u_xy``."""

    kind = "position"

    @abstractmethod
    def step(self, t: float, x: np.ndarray, ref: Track, u1: np.ndarray,
             state: ControllerState):
        """One control step.

        Parameters
        ----------
        t : float
        x : ndarray, shape (B, 12)
        ref : Track
            Desired ``[x, y]`` with derivatives, each ``(B, 2)`` or ``(1, 2)``.
        u1 : ndarray, shape (B,)
            This step's thrust, already floored at ``u1_min`` (SPEC §4 step 2), N.
        state : ControllerState

        Returns
        -------
        u_xy : ndarray, shape (B, 2)
            ``[u_x, u_y]`` of SPEC §3 (dimensionless; the cascade limits its norm).
        state : ControllerState
        """


class AttitudeController(_Base):
    """Altitude and attitude controller of the fully-actuated subsystem (SPEC §3, (7))."""

    kind = "attitude"

    @abstractmethod
    def thrust(self, t: float, x: np.ndarray, ref: Track, state: ControllerState):
        """Altitude channel (SPEC §4 step 1): ``ref`` is ``[z]`` (each ``(B, 1)``).

        Returns ``(u1 (B,), state)``.
        """

    @abstractmethod
    def moments(self, t: float, x: np.ndarray, ref: Track, state: ControllerState):
        """Attitude channels (SPEC §4 step 6): ``ref`` is ``[φ, θ, ψ]`` (each ``(B, 3)``).

        Returns ``(u234 (B, 3), state)``.
        """


class ChannelAttitudeController(AttitudeController):
    """An attitude controller written once as a law over a slice of ``[z, φ, θ, ψ]``.

    :meth:`thrust` runs it on ``[z]`` and :meth:`moments` on ``[φ, θ, ψ]`` (the two phases of
    SPEC §4), each with its own sub-state ``state.z`` / ``state.att``. Subclasses implement
    ``_law(t, x, ref, sl, sub, state) -> u`` of shape ``(B, len(sl))`` and may use
    :meth:`_errors` and :meth:`_log`.
    """

    Z, ATT = slice(0, 1), slice(1, 4)

    def _law(self, t, x, ref: Track, sl: slice, sub: ControllerState, state: ControllerState):
        raise NotImplementedError

    @staticmethod
    def _errors(x, ref: Track, sl: slice):
        """``e = y − y_d`` (yaw wrapped to (−π, π], SPEC §7) and ``ė``, each ``(B, len(sl))``
        (:func:`quadsmc.controllers.errors.tracking_errors`)."""
        return tracking_errors(x, 2 + sl.start, ref.r, ref.dr)

    @staticmethod
    def _log(state: ControllerState, sl: slice, batch: int, **signals):
        """Write per-channel signals into ``(B, 4)`` arrays over ``[z, φ, θ, ψ]``."""
        sig = state.signals
        for name, val in signals.items():
            if sl.start == 0 or name not in sig:
                sig[name] = np.full((batch, 4), np.nan)
            sig[name][:, sl] = val

    def thrust(self, t, x, ref: Track, state: ControllerState):
        """Altitude channel: ``u1``, shape ``(B,)``, N."""
        return self._law(t, x, ref, self.Z, state.z, state)[:, 0], state

    def moments(self, t, x, ref: Track, state: ControllerState):
        """Attitude channels: ``[u2, u3, u4]``, shape ``(B, 3)``."""
        return self._law(t, x, ref, self.ATT, state.att, state), state
