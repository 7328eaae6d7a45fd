"""``gains = "auto"`` by name: each controller's vehicle-scaled gains (docs/actuators.md).

The rule is :mod:`quadsmc.model.autogains`: the bandwidths the vehicle allows, and each law's
gains from them. Which of its functions a controller takes is a fact of its class
(``auto_rule``, :mod:`quadsmc.controllers.facts`); this module finds the classes a name
stands for and applies their rules.
"""

from __future__ import annotations

import numpy as np

from quadsmc.model.autogains import loop_bandwidths
from quadsmc.model.vehicles import QuadParams
from quadsmc.controllers.facts import FactTable
from quadsmc.controllers.registry import ControllerSpecError, _resolve

__all__ = ["auto_gains", "AUTO_RULES"]

#: ``name → (kind, rule)`` of every registered controller that declares an ``auto_rule``: a
#: read-only view of the classes' facts.
AUTO_RULES = FactTable(lambda f: None if f.auto_rule is None else (f.kind, f.auto_rule))


def _rule(name: str, kind: str):
    """The ``auto_rule`` of part ``name`` when it is a ``kind`` controller, else None."""
    name = name.strip()
    if ":" in name:
        try:
            factory = _resolve(name, kind, "controller")
        except ControllerSpecError:
            return None  # building the controller reports the name, with this same error
        return getattr(factory, "auto_rule", None)
    entry = AUTO_RULES.get(name)
    return entry[1] if entry is not None and entry[0] == kind else None


def auto_gains(name: str, p: QuadParams, dt_c: float, tilt_max: float = float(np.deg2rad(45.0)),
               bandwidth: float | None = None) -> dict:
    """``make_controller`` keyword arguments with the vehicle-scaled gains of controller ``name``.

    Parameters
    ----------
    name : str
        A registered vehicle controller, a ``POSITION+ATTITUDE`` pairing, or ``module:Class``
        (either as a part).
    p, dt_c, tilt_max, bandwidth
        As :func:`~quadsmc.model.autogains.loop_bandwidths`.

    Returns
    -------
    dict
        ``{"gains": …}`` or ``{"position_gains": …, "attitude_gains": …}``; a part whose class
        declares no ``auto_rule`` (a user's class, by default) gets none.

    Raises
    ------
    ValueError
        The vehicle has no rotor data or limits, or ``bandwidth`` ≤ 0 (from
        :func:`~quadsmc.model.autogains.loop_bandwidths`).

    Examples
    --------
    >>> from quadsmc.model.vehicles import preset
    >>> g = auto_gains("nn-bftsmc+nn-fismc", preset("labbadi"), 1e-3)
    >>> sorted(g), round(g["position_gains"]["c"], 2), round(g["position_gains"]["K"], 2)
    (['attitude_gains', 'position_gains'], 1.21, 3.21)
    """
    bw = loop_bandwidths(p, dt_c, tilt_max, bandwidth)
    if "+" in name:
        pos, _, att = name.partition("+")
        out = {"position_gains": {}, "attitude_gains": {}}
        for key, part, kind in (("position_gains", pos, "position"),
                                ("attitude_gains", att, "attitude")):
            rule = _rule(part, kind)
            if rule is not None:
                out[key] = rule(bw)
        return out
    rule = _rule(name, "vehicle")
    return {"gains": rule(bw) if rule is not None else {}}
