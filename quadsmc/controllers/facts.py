"""The controller registry and each controller's facts, declared on its class.

A controller's facts live next to its code. Its registry name and kind are given by the
``@register(name, kind)`` decorator on its class (or factory) in its own module; the rest are
attributes of that class (or factory function), with the defaults of
:mod:`quadsmc.controllers.base` that a user's class inherits:

``auto_rule``
    Its ``gains = "auto"``: a function of the loop bandwidths
    (:class:`~quadsmc.model.autogains.LoopBandwidths`) that returns its gains, one of the
    rules of :mod:`quadsmc.model.autogains`, written ``auto_rule = staticmethod(rule)``.
    Default ``None``: no vehicle-scaled gains (the law's own defaults).
``tunable``
    The gains the tuners search (:mod:`quadsmc.studies.tuning`,
    :mod:`quadsmc.studies.benchmark_tuning`), names of fields of its ``Gains``
    (``"position.omega"`` for a part's gain). Default ``()``: not tunable.
``display_name``
    Its name in the report's tables and figures (``"NN-FISMC"``). Default ``None``: the
    registry name. A ``module:Class`` is shown by that name: the report never imports code a
    results file names.
``color``
    Its line colour in the paper's figures. Default ``None``: matplotlib's colour cycle.

Facts are class attributes, so a subclass inherits its parent's; every built-in declares its
``auto_rule`` and ``tunable`` itself (``tests/test_controller_facts.py``). The tables the
tuner, the report and the figures read (``SEARCH``, ``DISPLAY``, ``COLORS``, ``AUTO_RULES``)
are :class:`FactTable` views of the registry, not tables of their own.

This module imports nothing of quadsmc, so a law's module registers itself without an import
circle; :mod:`quadsmc.controllers.registry` builds controllers from the names.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

__all__ = ["register", "registered", "Facts", "facts_of", "controller_facts", "FactTable"]

_KINDS = ("vehicle", "position", "attitude")


@dataclass(frozen=True)
class _Entry:
    name: str
    kind: str
    summary: str
    factory: Callable


_REGISTRY: dict[str, _Entry] = {}


def register(name: str, kind: str, summary: str = ""):
    """Class or factory decorator: make a controller available under ``name``.

    Parameters
    ----------
    name : str
        Registry name (what scenarios and the CLI use).
    kind : {"vehicle", "position", "attitude"}
        Which contract it implements (:mod:`quadsmc.controllers.base`); a class's own
        ``kind`` must agree.
    summary : str
        One line for ``quadsmc controllers`` (default: the class's ``summary``).

    Raises
    ------
    ValueError
        An unknown kind, or a class whose ``kind`` is another.

    Examples
    --------
    >>> from quadsmc.controllers import PIDAttitude
    >>> _ = register("my-att", "attitude")(PIDAttitude)
    >>> ("my-att", "attitude") in [(n, k) for n, k, _ in registered()]
    True
    >>> del _REGISTRY["my-att"]

    A factory is called as ``factory(params, dt, **gains)``.
    """
    if kind not in _KINDS:
        raise ValueError(f"kind = {kind!r}: expected 'vehicle', 'position' or 'attitude'")

    def deco(obj):
        own = getattr(obj, "kind", kind) if isinstance(obj, type) else kind
        if own != kind:
            raise ValueError(f"register({name!r}, {kind!r}): {obj.__name__} implements the "
                             f"{own} contract; expected kind = {own!r}")
        _REGISTRY[name] = _Entry(name, kind, summary or getattr(obj, "summary", ""), obj)
        return obj

    return deco


def registered(kind: str | None = None) -> list[tuple[str, str, str]]:
    """``(name, kind, summary)`` of the registered controllers, sorted by kind then name."""
    return sorted(((e.name, e.kind, e.summary) for e in _REGISTRY.values()
                   if kind is None or e.kind == kind), key=lambda r: (r[1], r[0]))


@dataclass(frozen=True)
class Facts:
    """What one controller declares (module docstring), its defaults filled in.

    Attributes
    ----------
    name : str
        The name it is known by (registry name or ``module:Class``).
    kind : {"vehicle", "position", "attitude"}
    auto_rule : callable or None
        ``auto_rule(bw) -> dict`` of gains, ``bw`` a
        :class:`~quadsmc.model.autogains.LoopBandwidths`.
    tunable : tuple of str
        As declared (checked by the tuners, which name the class in their errors).
    display_name : str
    color : str or None
    """

    name: str
    kind: str
    auto_rule: Callable | None
    tunable: tuple
    display_name: str
    color: str | None


def facts_of(factory, name: str, kind: str) -> Facts:
    """The :class:`Facts` a controller class or factory declares, known as ``name``."""
    return Facts(name=name, kind=kind, auto_rule=getattr(factory, "auto_rule", None),
                 tunable=getattr(factory, "tunable", ()),
                 display_name=getattr(factory, "display_name", None) or name,
                 color=getattr(factory, "color", None))


def controller_facts(name: str) -> Facts:
    """The :class:`Facts` of the registered controller ``name``.

    Raises
    ------
    KeyError
        ``name`` is not registered.

    Examples
    --------
    >>> f = controller_facts("nn-fismc")
    >>> f.kind, f.display_name, f.tunable
    ('attitude', 'NN-FISMC', ('lam', 'Lam', 'eta', 'xi1', 'xi2'))
    """
    entry = _REGISTRY[name]
    return facts_of(entry.factory, entry.name, entry.kind)


class FactTable(Mapping):
    """A read-only view ``name → value`` over the registered controllers.

    ``read(facts)`` gives a controller's value from its :class:`Facts`, or ``None`` when it
    declares none (then its name is not a key). The view is live: a controller registered
    later is in it. It iterates in :func:`registered` order.

    Parameters
    ----------
    read : callable
        ``read(Facts) -> value or None``.

    Examples
    --------
    >>> colors = FactTable(lambda f: f.color)
    >>> colors["fsmc"], "se3" in colors
    ('#1f77b4', False)
    """

    def __init__(self, read: Callable[[Facts], object]):
        self._read = read

    def _value(self, name):
        entry = _REGISTRY.get(name) if isinstance(name, str) else None
        return None if entry is None else self._read(facts_of(entry.factory, entry.name,
                                                              entry.kind))

    def __getitem__(self, name):
        value = self._value(name)
        if value is None:
            raise KeyError(name)
        return value

    def __iter__(self):
        return iter([n for n, _, _ in registered() if self._value(n) is not None])

    def __len__(self):
        return len(list(iter(self)))

    def __repr__(self):
        return f"FactTable({dict(self.items())!r})"
