"""The ``[montecarlo]`` table of a scenario, which declares what a campaign samples: its
pydantic schema (:class:`MonteCarloConfig`, with :class:`UncertaintySampling`,
:class:`DisturbanceSampling` and :class:`InitialSampling`) and :func:`montecarlo_config`,
which validates a scenario's table; unknown keys are errors.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from quadsmc.model.plant import DISTURBANCE_CHANNELS
from quadsmc.model.vehicles import UNCERTAIN_FIELDS
from quadsmc.scenario.files import Scenario, ScenarioError, _format_validation
from quadsmc.simulation.metrics import ERROR_CHANNELS, INPUT_CHANNELS, METRIC_NAMES

__all__ = ["DEFAULT_HEADLINE", "DisturbanceSampling", "InitialSampling", "MonteCarloConfig",
           "UncertaintySampling", "montecarlo_config"]

#: Metrics plotted when ``montecarlo.headline`` is not given.
DEFAULT_HEADLINE = ("x.rmse", "y.rmse", "z.rmse", "phi.rmse", "theta.rmse", "psi.rmse",
                    "x.settling_time", "y.settling_time", "x.overshoot", "y.overshoot",
                    "u1.chattering", "u1.effort")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _check_range(lo_hi, lowest=-math.inf):
    lo, hi = lo_hi
    if not (math.isfinite(lo) and math.isfinite(hi) and lowest <= lo <= hi):
        bound = "" if lowest == -math.inf else f" and low >= {lowest}"
        raise ValueError(f"expected [low, high], finite, low <= high{bound}")
    return lo_hi


class UncertaintySampling(_Strict):
    """``[montecarlo.uncertainty]``: factor of each :data:`~quadsmc.UNCERTAIN_FIELDS`
    parameter uniform in ``[1 − Δ, 1 + Δ]`` (SPEC §10).

    ``delta`` defaults to the scenario's ``[uncertainty].delta``; ``deltas`` overrides it per
    parameter (0 keeps a parameter nominal). The scenario's fixed ``mode``/``factors`` are
    replaced by the draws.
    """

    delta: float | None = Field(None, ge=0, lt=1)
    deltas: dict[str, float] = Field(default_factory=dict)

    @field_validator("deltas")
    @classmethod
    def _known(cls, v):
        for k, d in v.items():
            if k not in UNCERTAIN_FIELDS:
                raise ValueError(f"unknown parameter {k!r}; expected one of {', '.join(UNCERTAIN_FIELDS)}")
            if not 0 <= d < 1:
                raise ValueError(f"{k} = {d}: expected a number in [0, 1)")
        return v


class DisturbanceSampling(_Strict):
    """``[montecarlo.disturbance]``: per-channel amplitude factor and time shift (s), each
    uniform in ``[low, high]``: ``δ_i(t) = a_i · f_i(t + τ_i)``.

    Keys are channels ``x, y, z, phi, theta, psi`` or ``all`` (every channel not named).
    Channels not covered keep amplitude 1 and shift 0.
    """

    scale: dict[str, tuple[float, float]] = Field(default_factory=dict)
    shift: dict[str, tuple[float, float]] = Field(default_factory=dict)

    @field_validator("scale", "shift")
    @classmethod
    def _channels(cls, v, info):
        for k, r in v.items():
            if k not in (*DISTURBANCE_CHANNELS, "all"):
                raise ValueError(f"unknown channel {k!r}; expected one of "
                                 f"{', '.join(DISTURBANCE_CHANNELS)} or all")
            try:
                _check_range(r, 0.0 if info.field_name == "scale" else -math.inf)
            except ValueError as exc:
                raise ValueError(f"{k} = {list(r)}: {exc}") from None
        return v

    @property
    def active(self) -> bool:
        return bool(self.scale or self.shift)

    def bounds(self, which: str) -> tuple[np.ndarray, np.ndarray]:
        """Low and high per channel, arrays of shape (6,)."""
        table = getattr(self, which)
        neutral = (1.0, 1.0) if which == "scale" else (0.0, 0.0)
        rows = [table.get(ch, table.get("all", neutral)) for ch in DISTURBANCE_CHANNELS]
        return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])


class InitialSampling(_Strict):
    """``[montecarlo.initial]``: perturbation of ``[initial].state`` per entry (SPEC §1 order),
    normal with ``std`` or uniform with ``half_width`` (one of them)."""

    std: list[float] | None = None
    half_width: list[float] | None = None

    @field_validator("std", "half_width")
    @classmethod
    def _twelve(cls, v):
        if v is not None and (len(v) != 12 or not all(math.isfinite(s) and s >= 0 for s in v)):
            raise ValueError("expected 12 finite numbers >= 0, in the order of the state")
        return v

    @model_validator(mode="after")
    def _one(self):
        if self.std is not None and self.half_width is not None:
            raise ValueError("std and half_width both given; expected one of them")
        return self


class MonteCarloConfig(_Strict):
    """The ``[montecarlo]`` table of a scenario. Unknown keys are errors.

    Attributes
    ----------
    runs : int, optional
        Default number of runs (``--runs`` overrides).
    seed : int, optional
        Default campaign seed (``--seed`` overrides); else ``[simulation].seed``.
    chunk : int, optional
        Default runs per chunk (``--chunk`` overrides); else
        :data:`~quadsmc.studies.campaign.DEFAULT_CHUNK`.
    headline : list of str
        ``channel.metric`` names drawn in ``plots/``.
    uncertainty, disturbance, initial
        :class:`UncertaintySampling`, :class:`DisturbanceSampling`, :class:`InitialSampling`.
    """

    runs: int | None = Field(None, ge=1)
    seed: int | None = Field(None, ge=0)
    chunk: int | None = Field(None, ge=1)
    headline: list[str] = Field(default_factory=lambda: list(DEFAULT_HEADLINE))
    uncertainty: UncertaintySampling = UncertaintySampling()
    disturbance: DisturbanceSampling = DisturbanceSampling()
    initial: InitialSampling = InitialSampling()

    @field_validator("headline")
    @classmethod
    def _metric_names(cls, v):
        channels = (*ERROR_CHANNELS, *INPUT_CHANNELS, "all")
        for name in v:
            ch, _, metric = name.partition(".")
            if ch not in channels or metric not in METRIC_NAMES:
                raise ValueError(f"{name!r}: expected 'channel.metric' with channel in "
                                 f"{', '.join(channels)} and metric in {', '.join(METRIC_NAMES)}")
        return v


class _Wrapper(_Strict):
    montecarlo: MonteCarloConfig


def montecarlo_config(scenario: Scenario) -> MonteCarloConfig:
    """Validate the scenario's ``[montecarlo]`` table.

    Raises
    ------
    ScenarioError
        Naming each bad field as ``montecarlo.<field>``, its value and what was expected.

    Examples
    --------
    >>> from quadsmc import load_scenario
    >>> sc = load_scenario("hover")
    >>> montecarlo_config(sc).initial.std is None
    True
    """
    try:
        return _Wrapper(montecarlo=scenario.montecarlo).montecarlo
    except ValidationError as exc:
        raise ScenarioError(_format_validation(exc, scenario.name)) from None
