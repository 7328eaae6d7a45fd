"""Scenario files: TOML validated with pydantic into a :class:`Scenario`.

A scenario says everything a run needs: simulation grid and seed, vehicle and its
uncertainty, actuators, initial state, references, disturbances, sensors and the controller.
Unknown keys are errors. A file may ``include`` other TOML files (paths relative to it) whose
tables are merged under its own, e.g. a file of tuned gains.

Built-in scenarios ship inside the package (``quadsmc/scenarios``) and can be named without
a path: ``load_scenario("paper-shaped")``.
"""

from __future__ import annotations

import copy
import math
import os
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from quadsmc.arguments import shown
from quadsmc.scenario.disturbances import Disturbance
from quadsmc.scenario.expressions import ExpressionError
from quadsmc.model.faults import FAULT_STREAM, Faults
from quadsmc.model.plant import Actuators, DISTURBANCE_CHANNELS
from quadsmc.scenario.plan import RunPlan
from quadsmc.scenario.references import Reference
from quadsmc.model.vehicles import UNCERTAIN_FIELDS, QuadParams, apply_uncertainty, preset, sample_uncertainty

__all__ = ["Scenario", "ScenarioError", "load_scenario", "builtin_scenarios", "scenario_from_dict"]


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the field, the value and what was expected."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SimulationConfig(_Strict):
    """``[simulation]``: time grid, seed, divergence bound (SPEC §10–§12)."""

    duration: float = Field(gt=0, allow_inf_nan=False, description="run length, s")
    dt: float = Field(gt=0, allow_inf_nan=False, description="plant step, s")
    control_every: int = Field(1, ge=1, description="plant steps per control step")
    seed: int = Field(0, ge=0)
    divergence_bound: float = Field(50.0, gt=0, description="position error that counts as diverged, m")
    method: Literal["rk4", "heun", "euler"] = "rk4"

    @model_validator(mode="after")
    def _whole_steps(self):
        n = self.duration / self.control_dt
        if not math.isfinite(n):
            raise ValueError(f"simulation.duration = {self.duration}, dt = {self.dt}: "
                             f"{n} control steps; expected a finite number")
        if round(n) < 1:
            raise ValueError(
                f"simulation.duration = {self.duration}: shorter than one control step of "
                f"{self.control_dt} s; expected at least one step")
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise ValueError(
                f"simulation.duration = {self.duration}: expected a whole number of control "
                f"steps of {self.control_dt} s")
        return self

    @property
    def control_dt(self) -> float:
        """Control step, s: ``dt · control_every``."""
        return self.dt * self.control_every

    @property
    def n_steps(self) -> int:
        """Number of control steps."""
        return int(round(self.duration / self.control_dt))


class VehicleConfig(_Strict):
    """``[vehicle]``: a preset of PARAMS.md, optionally with fields overridden."""

    preset: str | None = "labbadi"
    m: float | None = None
    l: float | None = None
    Ix: float | None = None
    Iy: float | None = None
    Iz: float | None = None
    Jr: float | None = None
    Kp: float | None = None
    Cd: float | None = None
    Kx: float | None = None
    Ky: float | None = None
    Kz: float | None = None
    Kphi: float | None = None
    Ktheta: float | None = None
    Kpsi: float | None = None
    omega_min: float | None = None
    omega_max: float | None = None
    tau_m: float | None = None

    def params(self) -> QuadParams:
        overrides = {k: v for k, v in self.model_dump().items() if k != "preset" and v is not None}
        if self.preset is None:
            missing = [k for k in ("m", "l", "Ix", "Iy", "Iz") if k not in overrides]
            if missing:
                raise ValueError(f"vehicle.{missing[0]}: missing; expected a value when no preset is named")
            return QuadParams(**overrides, name="custom")
        base = preset(self.preset)
        return base.replace(**overrides) if overrides else base


class UncertaintyConfig(_Strict):
    """``[uncertainty]``: the true plant relative to the nominal one (SPEC §10).

    ``mode = "fixed"`` scales every uncertain parameter by ``1 + delta``, delta in (−1, 1)
    (negative: a lighter, less inert vehicle than the controllers assume); ``"uniform"`` draws
    each factor in ``[1 − delta, 1 + delta]`` from the scenario seed, delta in [0, 1);
    ``factors`` names factors per parameter explicitly (taking precedence).
    """

    delta: float = Field(0.0, gt=-1, lt=1)
    mode: Literal["fixed", "uniform"] = "fixed"
    factors: dict[str, float] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _uniform_width(self):
        if self.mode == "uniform" and self.delta < 0:
            raise ValueError(f"uncertainty.delta = {self.delta}: expected a half-width in [0, 1) "
                             'for mode = "uniform" (a negative delta needs mode = "fixed")')
        return self

    @field_validator("factors")
    @classmethod
    def _known(cls, v):
        for k, f in v.items():
            if k not in UNCERTAIN_FIELDS:
                raise ValueError(f"uncertainty.factors.{k}: expected one of {', '.join(UNCERTAIN_FIELDS)}")
            if not f > 0:
                raise ValueError(f"uncertainty.factors.{k} = {f}: expected a factor > 0")
        return v


class ActuatorConfig(_Strict):
    """``[actuators]``: actuator mode (SPEC §2), rotor allocation (SPEC §14.1) and the tilt
    limit (SPEC §4)."""

    mode: Literal["ideal", "rotors"] = "ideal"
    tilt_max_deg: float = Field(45.0, gt=0, lt=90)
    omega_min: float | None = Field(None, ge=0)
    omega_max: float | None = Field(None, gt=0)
    tau_m: float | None = Field(None, ge=0)
    allocation: Literal["priority", "clip"] = "priority"

    @model_validator(mode="after")
    def _ordered(self):
        if (self.omega_min is not None and self.omega_max is not None
                and self.omega_min >= self.omega_max):
            raise ValueError(f"actuators.omega_min = {self.omega_min!r}: expected less than "
                             f"actuators.omega_max = {self.omega_max!r}")
        return self

    def actuators(self) -> Actuators:
        return Actuators(self.mode, self.omega_min, self.omega_max, self.tau_m, self.allocation)


class InitialConfig(_Strict):
    """``[initial]``: the initial state ``[x, y, z, φ, θ, ψ, ẋ, ẏ, ż, φ̇, θ̇, ψ̇]`` (SPEC §1)."""

    state: list[float] = Field(default_factory=lambda: [0.0] * 12)

    @field_validator("state")
    @classmethod
    def _twelve(cls, v):
        if len(v) != 12 or not all(math.isfinite(s) for s in v):
            raise ValueError(f"initial.state = {v}: expected 12 finite numbers")
        if abs(v[3]) >= math.pi / 2 or abs(v[4]) >= math.pi / 2:
            raise ValueError(f"initial.state: roll/pitch {v[3]}, {v[4]}: expected |angle| < π/2")
        return v


class ReferenceConfig(_Strict):
    """``[reference]``: expressions in ``t`` for x, y, z (m) and ψ (rad); optional prefilter."""

    x: str | float = 0.0
    y: str | float = 0.0
    z: str | float = 0.0
    psi: str | float = 0.0
    prefilter_omega: float | None = Field(None, gt=0, description="SPEC §4 prefilter bandwidth, rad/s")
    prefilter_channels: list[Literal["x", "y", "z", "psi"]] = Field(
        default_factory=list, description="channels the prefilter shapes (named explicitly)")


class DisturbanceConfig(_Strict):
    """``[disturbance]``: additive accelerations per channel and the reading of the paper."""

    reading: str = ""
    x: str | float | None = None
    y: str | float | None = None
    z: str | float | None = None
    phi: str | float | None = None
    theta: str | float | None = None
    psi: str | float | None = None
    wind: str | None = Field(None, description="wind whose drag acts on the SPEC §2 plant "
                             "(quadsmc.scenario.wind): constant:VX,VY,VZ or dryden:MX,MY,MZ,SX,SY,SZ[,ALT]")

    @field_validator("wind")
    @classmethod
    def _wind_form(cls, v):
        kind = (v or "").strip().partition(":")[0].lower()
        if v is not None and kind not in ("constant", "dryden"):
            raise ValueError(f"disturbance.wind = {v!r}: expected constant:VX,VY,VZ or "
                             "dryden:MX,MY,MZ,SX,SY,SZ[,ALT]")
        if v is not None:
            from quadsmc.scenario.wind import wind_series
            wind_series(v, 0.01, 1, 1)  # the numbers, checked now
        return v

    def disturbance(self) -> Disturbance:
        ch = {c: getattr(self, c) for c in DISTURBANCE_CHANNELS if getattr(self, c) is not None}
        return Disturbance(ch, reading=self.reading)


class SensorConfig(_Strict):
    """``[sensors]``: white measurement noise, one standard deviation per state entry, and the
    measurement delay of SPEC §14.6 (a whole number of plant steps, checked by the scenario)."""

    noise_std: list[float] = Field(default_factory=lambda: [0.0] * 12)
    delay: float = Field(0.0, ge=0, description="measurement delay, s")

    @field_validator("noise_std")
    @classmethod
    def _twelve(cls, v):
        if len(v) != 12 or any(not (math.isfinite(s) and s >= 0) for s in v):
            raise ValueError(f"sensors.noise_std = {v}: expected 12 finite numbers >= 0")
        return v


class FaultsConfig(_Strict):
    """``[faults]``: what goes wrong on the true plant (SPEC §14.6, :mod:`quadsmc.model.faults`).

    ``force`` (world axes, N) and ``torque`` (body axes, N·m) are applied as given with
    ``draw = "fixed"``; with ``"uniform"`` each member draws each component uniformly in
    ``[−f_i, f_i]`` (a random direction, seeded per member). ``scale_mass`` (kg) and
    ``scale_inertia`` (kg·m², per axis) name the vehicle the numbers are for: a vehicle of
    mass m gets ``force · m / scale_mass`` and ``torque_i · I_i / scale_inertia_i``.
    """

    payload: float = Field(0.0, gt=-1, description="Δm: true mass × (1 + payload) from payload_t")
    payload_t: float = Field(0.0, ge=0, description="s")
    motor_loss: list[float] = Field(default_factory=lambda: [0.0] * 4,
                                    description="η_j, lost fraction of rotor j's thrust")
    motor_loss_t: float = Field(0.0, ge=0, description="s")
    force: list[float] = Field(default_factory=lambda: [0.0] * 3, description="N, world axes")
    torque: list[float] = Field(default_factory=lambda: [0.0] * 3, description="N·m, body axes")
    draw: Literal["fixed", "uniform"] = "fixed"
    scale_mass: float | None = Field(None, gt=0, description="kg")
    scale_inertia: list[float] | None = None

    @field_validator("motor_loss")
    @classmethod
    def _fractions(cls, v):
        if len(v) != 4 or not all(math.isfinite(e) and 0 <= e < 1 for e in v):
            raise ValueError(f"faults.motor_loss = {v}: expected 4 fractions in [0, 1)")
        return v

    @field_validator("force", "torque")
    @classmethod
    def _three(cls, v, info):
        if len(v) != 3 or not all(math.isfinite(e) for e in v):
            raise ValueError(f"faults.{info.field_name} = {v}: expected 3 finite numbers")
        return v

    @field_validator("scale_inertia")
    @classmethod
    def _inertia(cls, v):
        if v is not None and (len(v) != 3 or not all(math.isfinite(e) and e > 0 for e in v)):
            raise ValueError(f"faults.scale_inertia = {v}: expected 3 numbers > 0 (kg·m²)")
        return v

    def faults(self, nominal: QuadParams, seeds=()):
        """The :class:`~quadsmc.model.faults.Faults` of members drawn from ``seeds`` (one
        ``SeedSequence`` entropy per member; only read with ``draw = "uniform"``)."""
        F, T = np.array(self.force, float), np.array(self.torque, float)
        if self.scale_mass is not None:
            F = F * float(np.asarray(nominal.m).ravel()[0]) / self.scale_mass
        if self.scale_inertia is not None:
            inertia = [float(np.asarray(getattr(nominal, k)).ravel()[0]) for k in ("Ix", "Iy", "Iz")]
            T = T * np.array(inertia) / np.array(self.scale_inertia)
        if self.draw == "uniform" and (F.any() or T.any()):
            u = np.array([np.random.default_rng(np.random.SeedSequence([*np.atleast_1d(s), FAULT_STREAM]))
                          .uniform(-1.0, 1.0, 6) for s in seeds]).reshape(-1, 6)
            F, T = u[:, :3] * F, u[:, 3:] * T
        return Faults(self.payload, self.payload_t, tuple(self.motor_loss), self.motor_loss_t,
                      F, T)


class RotorPyConfig(_Strict):
    """``[rotorpy]``: the vehicle, wind and engine used when the scenario flies RotorPy's plant.

    Read when the scenario flies RotorPy's plant: ``fly = true`` (then
    :func:`quadsmc.simulate`, campaigns and the benchmark fly it there by default),
    ``simulate(..., plant="hummingbird")`` or :class:`quadsmc.plants.rotorpy.RotorPy`, and
    ``quadsmc simulate --plant rotorpy`` (docs/rotorpy.md); arguments and command-line options
    take precedence.
    """

    vehicle: Literal["hummingbird", "crazyflie"] = "hummingbird"
    wind: str | None = Field(None, description="make_wind spec, e.g. constant:1,0,0")
    fly: bool = Field(False, description="simulate, campaigns and the benchmark fly this "
                      "scenario on RotorPy's plant")
    engine: Literal["rotorpy", "compiled"] = Field(
        "rotorpy", description="how RotorPy's vehicle is stepped: rotorpy, each member through "
        "RotorPy's own Multirotor.step; compiled, all members through its compiled port "
        "(quadsmc.plants.rotorpy_engine, docs/rotorpy.md)")


class ControllerConfig(_Strict):
    """``[controller]``: a registered name (or ``module:Class``) and gain overrides.

    ``gains`` for a whole-vehicle controller; ``position`` and ``attitude`` for the two parts
    of a ``POSITION+ATTITUDE`` pairing; ``cascade`` for the SPEC §4 settings (the tilt limit
    comes from ``[actuators]``).

    ``gains`` may instead be a word: ``"auto"``, the vehicle-scaled rule of
    :mod:`quadsmc.model.autogains` (closed-loop position bandwidth ``bandwidth``, rad/s), or
    ``"paper"``, the laws' own defaults. Unset, it is ``auto`` in ``rotors`` mode (and on
    RotorPy) and ``paper`` otherwise; gain tables given explicitly override the base.
    """

    name: str = "pid"
    gains: dict[str, Any] | Literal["auto", "paper"] = Field(default_factory=dict)
    bandwidth: float | None = Field(None, gt=0, description="position loop of gains = auto, rad/s")
    position: dict[str, Any] = Field(default_factory=dict)
    attitude: dict[str, Any] = Field(default_factory=dict)
    cascade: dict[str, Any] = Field(default_factory=dict)


class Scenario(_Strict):
    """A validated scenario. Build with :func:`load_scenario` or :func:`scenario_from_dict`.

    Examples
    --------
    >>> sc = load_scenario("hover")
    >>> sc.simulation.n_steps > 0
    True
    """

    name: str
    description: str = ""
    include: list[str] = Field(default_factory=list)
    simulation: SimulationConfig
    vehicle: VehicleConfig = VehicleConfig()
    uncertainty: UncertaintyConfig = UncertaintyConfig()
    actuators: ActuatorConfig = ActuatorConfig()
    initial: InitialConfig = InitialConfig()
    reference: ReferenceConfig = ReferenceConfig()
    disturbance: DisturbanceConfig = DisturbanceConfig()
    sensors: SensorConfig = SensorConfig()
    faults: FaultsConfig = FaultsConfig()
    controller: ControllerConfig = ControllerConfig()
    rotorpy: RotorPyConfig = RotorPyConfig()
    montecarlo: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _build_parts(self):
        # Parse expressions and parameters now, so a bad file fails at load time, not mid-run.
        p = self.nominal_params()
        if self.actuators.mode == "rotors" and p.has_rotors:
            self.actuators.actuators().limits(p)
        if self.gain_mode() == "auto":
            from quadsmc.model.autogains import loop_bandwidths
            loop_bandwidths(p, self.simulation.control_dt,
                            bandwidth=self.controller.bandwidth)
        self.reference_model()
        self.disturbance.disturbance()
        self.delay_steps()
        every = self.controller.cascade.get("position_every", 1)
        if not (isinstance(every, int) and every >= 1):
            raise ValueError(f"controller.cascade.position_every = {every!r}: expected an "
                             "integer >= 1 (control steps per position step)")
        return self

    def plan(self) -> RunPlan:
        """The run plan: rates, step counts, time grid and delays
        (:class:`~quadsmc.scenario.plan.RunPlan`)."""
        sim = self.simulation
        return RunPlan(dt=sim.dt, control_every=sim.control_every, steps=sim.n_steps,
                       delay=self.delay_steps(), method=sim.method, seed=sim.seed,
                       divergence_bound=float(sim.divergence_bound))

    def delay_steps(self) -> int:
        """``[sensors] delay`` in plant steps (SPEC §14.6).

        Raises
        ------
        ValueError
            If the delay is not a whole number of plant steps.
        """
        n = self.sensors.delay / self.simulation.dt
        if abs(n - round(n)) > 1e-6 * max(1.0, n):
            raise ValueError(f"sensors.delay = {self.sensors.delay}: expected a whole number of "
                             f"plant steps of {self.simulation.dt} s")
        return int(round(n))

    # -- the parts a simulation needs -------------------------------------------------------
    def gain_mode(self) -> str:
        """``"auto"`` or ``"paper"``: the base of the controller's gains (see ControllerConfig)."""
        g = self.controller.gains
        if isinstance(g, str):
            return g
        return "auto" if self.actuators.mode == "rotors" else "paper"

    def nominal_params(self) -> QuadParams:
        """The parameters the controllers know: the vehicle's, with the rotor limits and motor
        time constant ``[actuators]`` sets in their place (what the vehicle flies with)."""
        p = self.vehicle.params()
        lo, hi, tau = self.actuators.actuators().limits(p)
        return p.replace(omega_min=lo, omega_max=hi, tau_m=tau)

    def true_params(self, batch: int = 1, rng: np.random.Generator | None = None) -> QuadParams:
        """The plant's parameters after uncertainty (SPEC §10); ``(B,)`` arrays for ``uniform``."""
        u = self.uncertainty
        nominal = self.nominal_params()
        if u.mode == "uniform" and u.delta > 0:
            rng = rng if rng is not None else np.random.default_rng(self.simulation.seed)
            factors = sample_uncertainty(u.delta, batch, rng)
        else:
            factors = {k: 1.0 + u.delta for k in UNCERTAIN_FIELDS}
        factors.update(u.factors)
        if all(np.all(np.asarray(f) == 1.0) for f in factors.values()):
            return nominal
        return apply_uncertainty(nominal, factors)

    def reference_model(self) -> Reference:
        r = self.reference
        return Reference(r.x, r.y, r.z, r.psi, prefilter_omega=r.prefilter_omega,
                         prefilter_channels=tuple(r.prefilter_channels))

    def with_controller(self, name: str) -> Scenario:
        """This scenario flown by controller ``name``, under the gains rule.

        A gain table is the gains of the law that the scenario's ``controller.name`` puts in
        its place: ``[controller.gains]`` of a whole-vehicle controller, ``[controller.position]``
        and ``[controller.attitude]`` of a pairing's two halves. ``name`` keeps every table
        whose place it flies with the same law (a table whose place the scenario's controller
        does not have goes to whichever law ``name`` flies there). A table it would drop is an
        error, never a silent fall back to the law's defaults.

        Parameters
        ----------
        name : str
            A registered name, ``POSITION+ATTITUDE`` or ``module:Class``.

        Returns
        -------
        Scenario
            ``self`` with ``controller.name = name`` and every other setting unchanged.

        Raises
        ------
        ScenarioError
            If a gain table is for a law that ``name`` does not fly in that place; the message
            names the table, its gains and the law they are for.

        Examples
        --------
        >>> sc = scenario_from_dict({"name": "s", "simulation": {"duration": 1, "dt": 0.01},
        ...     "controller": {"name": "nn-bftsmc+nn-fismc", "attitude": {"eta": 30.0}}})
        >>> sc.with_controller("pid-pos+nn-fismc").controller.attitude
        {'eta': 30.0}
        >>> sc.with_controller("se3")
        Traceback (most recent call last):
        ...
        quadsmc.scenario.files.ScenarioError: --controller se3 would drop [controller.attitude] (eta), ...
        """
        c = self.controller
        if name.strip() == c.name.strip():
            return self
        ours, theirs = _controller_places(c.name), _controller_places(name)
        dropped = []
        for place in ("gains", "position", "attitude"):
            table = getattr(c, place)
            if not isinstance(table, dict) or not table:
                continue
            owner, what = ours.get(place), f"[controller.{place}] ({', '.join(table)})"
            if theirs.get(place) is None:
                dropped.append(f"{what}, the gains of {_PLACE_WORDS[place]}, which {name} "
                               "does not have")
            elif owner not in (None, theirs[place]):
                dropped.append(f"{what}, the gains of {owner} ({_PLACE_WORDS[place]} of "
                               f"{c.name}), which {name} does not fly")
        if dropped:
            raise ScenarioError(
                f"--controller {name} would drop " + "; ".join(dropped) + ". Expected a "
                "controller that flies those laws in those places, or controller.name = "
                f"{name!r} in the scenario if the tables are its gains")
        return self.model_copy(update={"controller": c.model_copy(update={"name": name})})

    def to_dict(self) -> dict:
        return self.model_dump(mode="json")


#: The law a gain table belongs to, in words (messages of :meth:`Scenario.with_controller`).
_PLACE_WORDS = {"gains": "a whole-vehicle controller", "position": "the position half",
                "attitude": "the attitude half"}


def _controller_places(name: str) -> dict[str, str]:
    """The law a controller name flies in each gain table's place.

    Examples
    --------
    >>> _controller_places("nn-bftsmc + nn-fismc")
    {'position': 'nn-bftsmc', 'attitude': 'nn-fismc'}
    >>> _controller_places("se3")
    {'gains': 'se3'}
    """
    if "+" in name:
        position, _, attitude = name.partition("+")
        return {"position": position.strip(), "attitude": attitude.strip()}
    return {"gains": name.strip()}


def _format_validation(exc: ValidationError, source: str, included: dict | None = None) -> str:
    """One message per error: field, value (not for values from an included file), expectation."""
    lines = []
    for err in exc.errors():
        parts = tuple(str(p) for p in err["loc"] if not str(p).startswith("function-"))
        loc = ".".join(parts)
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown key; check its spelling against docs/scenarios.md"
        elif err["type"] == "missing":
            msg = "missing; expected a value"
        val = err.get("input")
        origin = _origin(parts, included or {})
        if origin is not None:  # never echo what another file holds: it may not be a scenario
            shown = f" (from include {origin!r})"
        else:
            shown = "" if err["type"] == "missing" or isinstance(val, dict) else f" = {val!r}"
        lines.append(f"{loc}{shown}: {msg}" if loc else msg)
    return f"{source}: " + "; ".join(lines)


def _origin(parts: tuple, included: dict) -> str | None:
    """The included file that set the key at ``parts`` (or a table above it), if any."""
    for n in range(len(parts), 0, -1):
        if parts[:n] in included:
            return included[parts[:n]]
    return None


def _merge(base: dict, top: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in top.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


#: Deepest nesting of tables and arrays in a scenario (the shipped ones use 3).
MAX_DEPTH = 16
#: Deepest chain of includes (a file including a file including ...).
MAX_INCLUDE_DEPTH = 8


def _depth(obj) -> int:
    """Nesting depth of dicts and lists, computed without recursion."""
    deepest, stack = 0, [(obj, 0)]
    while stack:
        node, d = stack.pop()
        if isinstance(node, dict | list):
            deepest = max(deepest, d + 1)
            stack.extend((v, d + 1) for v in (node.values() if isinstance(node, dict) else node))
    return deepest


def _parse_toml(path: Path, what: str) -> dict:
    """Parse a TOML file read by :func:`quadsmc.limits.read_input_file`, nesting bounded."""
    from quadsmc.limits import InputFileError, read_input_file

    try:
        text = read_input_file(path, what)
    except InputFileError as exc:
        raise ScenarioError(str(exc)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{what} {str(path)!r}: invalid TOML ({exc})") from None
    except RecursionError:
        raise ScenarioError(f"{what} {str(path)!r}: nested too deeply; expected at most "
                            f"{MAX_DEPTH} levels of tables and arrays") from None
    if not isinstance(data, Mapping):
        raise ScenarioError(f"{what} {str(path)!r} = {shown(data)}: expected a dict of the "
                            "scenario's tables")
    if _depth(data) > MAX_DEPTH:
        raise ScenarioError(f"{what} {str(path)!r}: nested {_depth(data)} levels deep; expected "
                            f"at most {MAX_DEPTH} levels of tables and arrays")
    return data


def _leaf_paths(data: dict, prefix: tuple = ()) -> list[tuple]:
    out = []
    for k, v in data.items():
        out.extend(_leaf_paths(v, prefix + (k,)) if isinstance(v, dict) and v else [prefix + (k,)])
    return out


def _include_list(data: dict, source: str) -> list[str]:
    inc = data.get("include", [])
    if not (isinstance(inc, list) and all(isinstance(i, str) for i in inc)):
        raise ScenarioError(f"{source}: include = {inc!r}: expected a list of file names, "
                            'e.g. include = ["gains/tuned.toml"]')
    return inc


def _resolve_includes(data: dict, source: str, base_dir: Path, chain: tuple,
                      included: dict) -> dict:
    """``data`` with its includes (and theirs) merged under it, each include once per chain.

    ``included`` collects, for each key path an include supplied, the include's name.
    """
    for inc in _include_list(data, source):
        path = (base_dir / inc).resolve()
        if path in chain:
            raise ScenarioError(f"{source}: include = {inc!r}: includes itself (through "
                                f"{' -> '.join(p.name for p in chain)}); expected no cycle")
        if len(chain) > MAX_INCLUDE_DEPTH:
            raise ScenarioError(f"{source}: include = {inc!r}: includes nested more than "
                                f"{MAX_INCLUDE_DEPTH} deep")
        sub = _parse_toml(path, f"{source}: include")
        sub = _resolve_includes(sub, f"{source}: include {inc!r}", path.parent, chain + (path,),
                                included)
        sub.pop("include", None)
        own = set(_leaf_paths(data))
        for leaf in _leaf_paths(sub):
            if leaf not in own:
                included.setdefault(leaf, inc)
        data = _merge(sub, data)
    return data


def scenario_from_dict(data: dict, source: str = "scenario", base_dir: Path | None = None) -> Scenario:
    """Validate a scenario given as a dict (the parsed TOML).

    Parameters
    ----------
    data : dict
        The scenario's tables, as TOML would give them.
    source : str
        What to call it in messages (a file name).
    base_dir : Path, optional
        Folder that ``include`` paths are relative to (default: the working directory).
        Included files may include others (relative to themselves); a cycle is an error.

    Examples
    --------
    >>> sc = scenario_from_dict({"name": "s", "simulation": {"duration": 1.0, "dt": 0.01}})
    >>> sc.simulation.n_steps
    100

    Raises
    ------
    ScenarioError
        With one message naming each bad field, its value and what was expected (values
        that come from an included file are not repeated, only the file is named).
    """
    if not isinstance(data, Mapping):
        raise ScenarioError(f"{source} = {shown(data)}: expected a dict of the scenario's "
                            "tables")
    if _depth(data) > MAX_DEPTH:
        raise ScenarioError(f"{source}: nested {_depth(data)} levels deep; expected at most "
                            f"{MAX_DEPTH} levels of tables and arrays")
    included: dict[tuple, str] = {}
    base = Path(base_dir or Path.cwd()).resolve()
    data = _resolve_includes(dict(data), source, base, (), included)
    try:
        return Scenario(**data)
    except ValidationError as exc:
        raise ScenarioError(_format_validation(exc, source, included)) from None
    except (ExpressionError, ValueError, TypeError) as exc:
        raise ScenarioError(f"{source}: {exc}") from None


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package."""
    return sorted(p.name[:-5] for p in resources.files("quadsmc").joinpath("scenarios").iterdir()
                  if p.name.endswith(".toml"))


def load_scenario(path_or_name: str | Path | dict) -> Scenario:
    """Read and validate a scenario TOML file, or a built-in scenario by name, or a dict of
    its tables (:func:`scenario_from_dict`).

    Raises
    ------
    ScenarioError
        File missing, unreadable, not a regular file or larger than
        :data:`quadsmc.limits.MAX_INPUT_BYTES`; TOML syntax or nesting; invalid content;
        an argument that is none of a path, a name or a dict.
    """
    if isinstance(path_or_name, Mapping):
        return scenario_from_dict(path_or_name)
    if not isinstance(path_or_name, (str, os.PathLike)):
        raise ScenarioError(f"scenario = {shown(path_or_name)}: expected a TOML file, the name "
                            f"of a built-in scenario ({', '.join(builtin_scenarios())}) or a "
                            "dict of its tables")
    path = Path(path_or_name)
    if not path.exists() and path.suffix == "" and str(path_or_name) in builtin_scenarios():
        path = Path(str(resources.files("quadsmc").joinpath("scenarios", f"{path_or_name}.toml")))
    if not path.exists():
        raise ScenarioError(
            f"scenario = {str(path_or_name)!r}: no such file; expected a TOML file or one of "
            f"{', '.join(builtin_scenarios())}")
    data = _parse_toml(path, "scenario")
    return scenario_from_dict(data, source=str(path), base_dir=path.parent)
