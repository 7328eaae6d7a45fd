"""Controller names: the registry and :func:`make_controller`.

Names (SPEC §9, §10): a whole-vehicle controller has one name (``pid``); a pairing is written
``POSITION+ATTITUDE`` (``nn-bftsmc+nn-fismc``). Any part may also be a user class given as
``module:Class`` (importable from Python's path), a subclass of one of the three kinds of
:mod:`quadsmc.controllers.base`.
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import Callable

from quadsmc.model.vehicles import QuadParams
from quadsmc.controllers.base import AttitudeController, PositionController, VehicleController
from quadsmc.controllers.cascade import Cascade
# The registry itself lives in a module that imports nothing, so each law's module registers
# itself; its names stay importable from here.
from quadsmc.controllers.facts import _REGISTRY, _Entry, register, registered  # noqa: F401

__all__ = ["register", "registered", "make_controller", "ControllerSpecError"]


class ControllerSpecError(ValueError):
    """A controller name or gain that cannot be resolved; the message says which and why."""


def _kind_of(obj) -> str | None:
    for cls, kind in ((VehicleController, "vehicle"), (PositionController, "position"),
                      (AttitudeController, "attitude")):
        if isinstance(obj, type) and issubclass(obj, cls):
            return kind
    return None


def _resolve(name: str, want: str, field: str) -> Callable:
    if ":" in name:
        mod, _, attr = name.partition(":")
        try:
            obj = getattr(importlib.import_module(mod), attr)
        except (ImportError, AttributeError) as exc:
            raise ControllerSpecError(
                f"{field} = {name!r}: cannot import ({exc}); expected 'module:Class'") from None
        kind = _kind_of(obj)
        if kind != want:
            raise ControllerSpecError(
                f"{field} = {name!r}: is a {kind or 'non-controller'} class; expected a "
                f"{want} controller (subclass of quadsmc.controllers.{want.title()}Controller)")
        return obj
    entry = _REGISTRY.get(name)
    if entry is not None and want == "vehicle" and entry.kind in ("position", "attitude"):
        pos = ", ".join(n for n, _, _ in registered("position"))
        att = ", ".join(n for n, _, _ in registered("attitude"))
        example = f"nn-bftsmc+{name}" if entry.kind == "attitude" else f"{name}+nn-fismc"
        raise ControllerSpecError(
            f"{field} = {name!r}: is the {entry.kind} half of a cascade; expected a pairing "
            f"POSITION+ATTITUDE such as {example!r} (position: {pos}; attitude: {att}) or a "
            f"vehicle controller, one of {', '.join(n for n, _, _ in registered('vehicle'))}")
    if entry is None or entry.kind != want:
        names = ", ".join(n for n, k, _ in registered(want))
        raise ControllerSpecError(f"{field} = {name!r}: expected a {want} controller, one of "
                                  f"{names} (or module:Class)")
    return entry.factory


def vehicle_gain_names(name: str) -> frozenset:
    """Gain names a whole-vehicle controller accepts (its ``Gains`` dataclass fields).

    Empty when ``name`` is a pairing or its factory declares no ``Gains``.

    Examples
    --------
    >>> "tilt_max" in vehicle_gain_names("se3")
    True
    """
    import dataclasses

    if "+" in name:
        return frozenset()
    gains = getattr(_resolve(name.strip(), "vehicle", "controller.name"), "Gains", None)
    return (frozenset(f.name for f in dataclasses.fields(gains))
            if gains is not None and dataclasses.is_dataclass(gains) else frozenset())


def _with_anti_windup(factory, gains):
    """``gains`` with ``anti_windup`` set to the law's own scheme (SPEC §14.2) when the law has
    that option and the user gave none."""
    names = {f.name for f in dataclasses.fields(factory.Gains)} if (
        isinstance(factory, type) and dataclasses.is_dataclass(getattr(factory, "Gains", None))) else ()
    if "anti_windup" in names and "anti_windup" not in (gains or {}):
        return {**(gains or {}), "anti_windup": factory.anti_windup_scheme}
    return gains


def _build(factory, params, dt, gains, field):
    try:
        return factory(params, dt, **(gains or {}))
    except (TypeError, ValueError) as exc:
        msg = str(exc)
        raise ControllerSpecError(msg if msg.startswith(field) else f"{field}: {msg}") from None


def make_controller(name: str, params: QuadParams, dt: float, *, gains: dict | None = None,
                    position_gains: dict | None = None, attitude_gains: dict | None = None,
                    cascade: dict | None = None, anti_windup: bool = False) -> VehicleController:
    """Build a whole-vehicle controller from its name.

    Parameters
    ----------
    name : str
        ``"pid"``, ``"POSITION+ATTITUDE"`` or ``"module:Class"``.
    params : QuadParams
        The nominal parameters the controller knows (not the perturbed plant's).
    dt : float
        Control step, s.
    gains : dict, optional
        Gains of a whole-vehicle controller.
    position_gains, attitude_gains : dict, optional
        Gains of the two parts of a pairing.
    cascade : dict, optional
        :class:`~quadsmc.controllers.cascade.CascadeConfig` fields of a pairing.
    anti_windup : bool
        Switch every part that has an ``anti_windup`` option to its own scheme (SPEC §14.2)
        unless its gains name one (the default for rotors mode and RotorPy).

    Raises
    ------
    ControllerSpecError
        Unknown names, a part of the wrong kind, unknown gain names, a gain of the wrong
        type (e.g. a string for a number), ``gains`` given for a pairing.

    Examples
    --------
    >>> from quadsmc import preset
    >>> make_controller("pid-pos+pid-att", preset("labbadi"), 1e-3).name
    'pid-pos+pid-att'
    """
    if "+" in name:
        if gains:
            raise ControllerSpecError(
                f"controller.gains = {dict(gains)!r}: given for the pairing {name!r}, whose "
                "parts take [controller.position] and [controller.attitude]; expected the "
                "gains under those tables")
        pos_name, _, att_name = name.partition("+")
        pos_f = _resolve(pos_name.strip(), "position", "controller.position")
        att_f = _resolve(att_name.strip(), "attitude", "controller.attitude")
        if anti_windup:
            position_gains = _with_anti_windup(pos_f, position_gains)
            attitude_gains = _with_anti_windup(att_f, attitude_gains)
        pos = _build(pos_f, params, dt * (cascade or {}).get("position_every", 1),
                     position_gains, "controller.position")
        att = _build(att_f, params, dt, attitude_gains, "controller.attitude")
        try:
            return Cascade(pos, att, **(cascade or {}))
        except TypeError as exc:
            raise ControllerSpecError(f"controller.cascade: {exc}") from None
    if position_gains or attitude_gains:
        raise ControllerSpecError(
            f"controller.name = {name!r}: position/attitude gains given for a whole-vehicle "
            "controller; expected [controller.gains]")
    factory = _resolve(name.strip(), "vehicle", "controller.name")
    kwargs = dict(gains or {})
    if anti_windup:
        kwargs = _with_anti_windup(factory, kwargs)
        for part, cls in getattr(factory, "parts", {}).items():
            kwargs[part] = _with_anti_windup(cls, kwargs.get(part))
    if cascade:
        kwargs["cascade"] = cascade
    return _build(factory, params, dt, kwargs, "controller.gains")
