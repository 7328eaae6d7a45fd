"""The compiled contract: how a law runs inside the compiled simulation loop.

A controller class that can run compiled declares it on the class, next to its Python
methods::

    class MyLaw(VehicleController):
        compiled = CompiledLaw(step=my_step, applied=my_applied,
                               signals=(("e", False, 3), ("limited", True, 0)))

        def compiled_records(self, state, batch):
            return MyGains(k=self.k, ...), MyState(integral=state.integral, ...)

``compiled_records`` turns the law's Python state (from ``init(batch)``) into two named
records, :class:`typing.NamedTuple` instances of NumPy arrays and numbers: the gains (read
only) and the state (advanced in place; every array in it has the batch as its leading axis).
The gains record's class names the arrays that carry one row per member in ``per_member``
(a class attribute; such an array has 1 or B rows, the others are shared). The records'
classes are the law's own: the loop finds the kernels through them, so there is no list of
supported laws anywhere.

The kernels are ``numba.njit`` functions; by the law's kind (SPEC §4):

``vehicle``
    ``step(t, x, r, dr, ddr, gains, state, u, fsig, bsig, fc, bc)``: ``r, dr, ddr`` the
    reference ``[x, y, z, ψ]`` (1 or B rows, 4), ``u`` (B, 4) written.
``position``
    ``step(t, x, r, dr, ddr, u1, gains, state, u_xy, fsig, bsig, fc, bc)``: ``r…`` the
    ``[x, y]`` reference (1 or B, 2), ``u1`` (B,) the floored thrust, ``u_xy`` (B, 2) written.
``attitude``
    ``thrust(t, x, r, dr, ddr, gains, state, u1, fsig, bsig, fc, bc)``: ``r…`` the ``[z]``
    reference (1 or B, 1), ``u1`` (B, 1) written; then
    ``moments(t, x, r, dr, ddr, gains, state, u234, fsig, bsig, fc, bc)``: ``r…`` the attitude
    track ``[φ, θ, ψ]`` (B, 3), ``u234`` (B, 3) written.

and, for every kind, ``applied(gains, state, u_cmd, u_applied)`` (SPEC §14.2; ``None`` when
the law ignores it), with ``(B, 4)`` commands, or ``(B, 2)`` ``[u_x, u_y]`` for a position
half. ``x`` is the measured state (B, 12). The law writes its signals (:attr:`CompiledLaw.signals`,
in the order the Python path logs them) into ``fsig`` (B, ·) float and ``bsig`` (B, ·) bool,
signal ``j`` at the column ``fc`` (or ``bc``) plus its own column
(:attr:`CompiledLaw.layout`).

A controller made of others supplies its form itself, by a method ``compiled_form(batch)``:
:class:`~quadsmc.controllers.stack.ControllerStack` joins its members' records
(:func:`stack_records`).

A class whose Python step is overridden by a subclass that does not declare ``compiled``
again runs on the Python loop (:func:`compiled_form` returns ``None``): the compiled form
is the law's, not its subclass's.

Examples
--------
>>> from quadsmc.controllers import make_controller
>>> from quadsmc.model.vehicles import preset
>>> form = compiled_form(make_controller("nn-bftsmc+nn-fismc", preset("labbadi"), 1e-3), 2)
>>> form.signals[:3]
(('att_ref', False, 0, 3), ('att_ref_raw', False, 3, 3), ('tilt_limited', True, 0, 0))
"""

from __future__ import annotations

import contextlib
import dataclasses

import numpy as np
from numba import njit
from numba.extending import overload

from quadsmc.controllers.base import AttitudeController, PositionController, VehicleController

__all__ = ["CompiledLaw", "CompiledForm", "compiled_form", "law_step", "position_step",
           "attitude_thrust", "attitude_moments", "law_applied", "copy_into", "slice_record", "stack_records",
           "CompiledFormError", "compile_errors", "KernelVehicleController", "KernelPositionController",
           "KernelAttitudeController"]

#: The Python methods that make a law's step; a subclass overriding one of them without
#: declaring its own compiled form runs on the Python loop.
_STEP_METHODS = {
    "vehicle": ("step", "applied"),
    "position": ("step", "applied", "_estimate"),
    "attitude": ("thrust", "moments", "_law", "applied", "_estimates"),
}


class CompiledFormError(ValueError):
    """A law's compiled form breaks the contract; the message names the law and the field."""


@dataclasses.dataclass(frozen=True)
class CompiledLaw:
    """A law's compiled form, declared on its class as ``compiled = CompiledLaw(...)``.

    Parameters
    ----------
    step : numba dispatcher, optional
        The step of a vehicle law or a position half (see the module text for signatures).
    thrust, moments : numba dispatcher, optional
        The two phases of an attitude half.
    applied : numba dispatcher, optional
        SPEC §14.2's applied input; ``None``: the law ignores it.
    signals : tuple of (name, is_bool, width)
        The logged signals in the Python path's order; ``width`` 0 marks a ``(B,)`` signal.

    Attributes
    ----------
    layout : tuple of (name, is_bool, column, width)
        The signals with their columns within the law's own float or bool block.
    n_float, n_bool : int
        The widths of those blocks.
    """

    step: object = None
    thrust: object = None
    moments: object = None
    applied: object = None
    signals: tuple = ()

    def __post_init__(self):
        out, nf, nb = [], 0, 0
        for name, is_bool, width in self.signals:
            out.append((name, bool(is_bool), nb if is_bool else nf, int(width)))
            if is_bool:
                nb += max(int(width), 1)
            else:
                nf += max(int(width), 1)
        object.__setattr__(self, "layout", tuple(out))
        object.__setattr__(self, "n_float", nf)
        object.__setattr__(self, "n_bool", nb)

    def kernels(self, kind: str) -> dict:
        """The kernels a law of ``kind`` needs, by name (missing ones are ``None``)."""
        names = ("thrust", "moments") if kind == "attitude" else ("step",)
        return {n: getattr(self, n) for n in names}


@dataclasses.dataclass
class CompiledForm:
    """A controller ready for the compiled loop: its records and its signal layout.

    Attributes
    ----------
    gains, state : NamedTuple
        The records of :meth:`compiled_records`, the state advanced in place by the loop.
    signals : tuple of (name, is_bool, column, width)
        :attr:`CompiledLaw.layout` of the controller.
    n_float, n_bool : int
        Columns of the signal blocks ``fsig``, ``bsig``.
    cache : bool
        Whether the loop may be cached on disk: True for the laws of this package (a law
        defined elsewhere compiles its loop once per process, so an edit of it is never
        hidden by a stale cache).
    """

    gains: tuple
    state: tuple
    signals: tuple
    n_float: int
    n_bool: int
    cache: bool = True


def _declaring_class(cls, attr):
    for c in cls.__mro__:
        if attr in c.__dict__:
            return c
    return None


def _eligible(ctrl) -> bool:
    """True when ``ctrl``'s class declares a compiled form that its step methods are the law of."""
    cls = type(ctrl)
    owner = _declaring_class(cls, "compiled")
    if owner is None or getattr(cls, "compiled", None) is None:
        return False
    if _declaring_class(cls, "compiled_records") is None:
        return False
    mro = cls.__mro__
    kind_methods = _STEP_METHODS.get(getattr(ctrl, "kind", ""), ())
    if any(m in vars(ctrl) for m in kind_methods):
        return False  # a method replaced on this instance
    for meth in kind_methods:
        c = _declaring_class(cls, meth)
        if c is not None and mro.index(c) < mro.index(owner):
            return False  # a subclass changed the step without saying how it compiles
    return True


def _is_record(v) -> bool:
    return isinstance(v, tuple) and hasattr(type(v), "_fields")


def _check_record(name, what, rec, batch, per_member):
    """Contract checks on one record; nested records (a cascade's halves) recursively."""
    if not _is_record(rec):
        raise CompiledFormError(f"controller {name!r}: compiled_records() {what}: got "
                                f"{type(rec).__name__}; expected a typing.NamedTuple record")
    for field, v in zip(rec._fields, rec):
        where = f"{what} field {field!r}"
        if _is_record(v):
            _check_record(name, f"{what}.{field}", v, batch, getattr(type(v), "per_member", ()))
            continue
        if isinstance(v, np.ndarray):
            if v.ndim and not v.flags.c_contiguous:
                raise CompiledFormError(f"controller {name!r}: {where}: a non-contiguous array; "
                                        "expected a C-contiguous one (np.ascontiguousarray)")
            if what.startswith("state") and (v.ndim == 0 or v.shape[0] != batch):
                raise CompiledFormError(
                    f"controller {name!r}: {where}: shape {v.shape}; expected the batch "
                    f"({batch}) as its leading axis (state arrays hold one row per member)")
            if field in per_member and (v.ndim == 0 or v.shape[0] not in (1, batch)):
                raise CompiledFormError(
                    f"controller {name!r}: {where}: shape {v.shape}; expected 1 or {batch} "
                    "rows (it is listed in per_member)")
        elif not isinstance(v, (bool, int, float, np.bool_, np.integer, np.floating)):
            raise CompiledFormError(f"controller {name!r}: {where}: {type(v).__name__}; "
                                    "expected a NumPy array, a number or a nested record")
    for field in per_member:
        if field not in rec._fields:
            raise CompiledFormError(f"controller {name!r}: {what} per_member names {field!r}, "
                                    f"which is not a field of {type(rec).__name__}")


def _bind(law: CompiledLaw, kind: str, gains_cls, name: str):
    """Tie the kernels to the gains record's class, which is how the loop finds them."""
    bound = gains_cls.__dict__.get("__compiled_law__")
    if bound is not None and bound[0] is not law:
        raise CompiledFormError(f"controller {name!r}: its gains record {gains_cls.__name__} "
                                "already serves another law; expected a record class of its own")
    for kname, fn in law.kernels(kind).items():
        if fn is None:
            raise CompiledFormError(f"controller {name!r}: compiled.{kname} is missing; a law "
                                    f"of kind {kind!r} needs {', '.join(law.kernels(kind))}")
        if not hasattr(fn, "py_func"):
            raise CompiledFormError(f"controller {name!r}: compiled.{kname} = {fn!r}; expected "
                                    "a numba.njit function")
    if law.applied is not None and not hasattr(law.applied, "py_func"):
        raise CompiledFormError(f"controller {name!r}: compiled.applied = {law.applied!r}; "
                                "expected a numba.njit function or None")
    gains_cls.__compiled_law__ = (law, kind)


def records_of(ctrl, state, batch: int):
    """``ctrl.compiled_records(state, batch)``, checked against the contract and bound to its kernels.

    Raises
    ------
    CompiledFormError
        Naming the law and the field that breaks the contract.
    """
    law, kind, name = type(ctrl).compiled, ctrl.kind, ctrl.name
    if not isinstance(law, CompiledLaw):
        raise CompiledFormError(f"controller {name!r}: compiled = {law!r}; expected a "
                                "quadsmc.controllers.compiled.CompiledLaw")
    out = ctrl.compiled_records(state, batch)
    if out is None:
        return None
    if not (isinstance(out, tuple) and len(out) == 2):
        raise CompiledFormError(f"controller {name!r}: compiled_records() returned "
                                f"{type(out).__name__}; expected (gains record, state record)")
    gains, st = out
    _check_record(name, "gains", gains, batch, getattr(type(gains), "per_member", ()))
    _check_record(name, "state", st, batch, ())
    _bind(law, kind, type(gains), name)
    return gains, st


def compiled_form(ctrl, batch: int):
    """The :class:`CompiledForm` of ``ctrl`` for ``batch`` members, or ``None`` (Python loop).

    ``None`` when the class declares no compiled form, or a subclass changed its step, or its
    ``compiled_records`` returns ``None`` (a configuration the kernels do not cover, e.g. a
    fractional memory mode without a compiled kernel).

    Raises
    ------
    CompiledFormError
        When the declared form breaks the contract (wrong record fields or shapes, a kernel
        that is not a numba function): the message names the law and the field.
    """
    own = getattr(ctrl, "compiled_form", None)
    if callable(own):  # a controller made of others (a ControllerStack) composes theirs
        return own(batch)
    if not _eligible(ctrl):
        return None
    recs = records_of(ctrl, ctrl.init(batch), batch)
    if recs is None:
        return None
    gains, st = recs
    law = type(ctrl).compiled
    layout = ctrl.compiled_layout() if hasattr(ctrl, "compiled_layout") else \
        (law.layout, law.n_float, law.n_bool)
    return CompiledForm(gains, st, *layout,
                        cache=_in_package(type(ctrl)) and _in_package_records(gains))


@contextlib.contextmanager
def compile_errors(name: str):
    """Turn Numba's failure to compile a law's kernels into one :class:`CompiledFormError`
    line naming the law (the first line of Numba's reason, without its traceback)."""
    from numba.core.errors import NumbaError

    try:
        yield
    except NumbaError as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        skip = ("-", "During", "File", "raised", "Failed in", "<source", "^")
        why = next((ln for ln in lines if not ln.startswith(skip)), type(exc).__name__)
        raise CompiledFormError(f"controller {name!r}: its compiled form does not compile: "
                                f"{why}") from None


def _in_package(cls) -> bool:
    return (cls.__module__ or "").split(".")[0] == "quadsmc"


def _in_package_records(rec) -> bool:
    if not _in_package(type(rec)):
        return False
    return all(_in_package_records(v) for v in rec if _is_record(v))


def slice_record(rec, lo: int, hi: int, batch: int, state: bool):
    """Members ``lo … hi − 1`` of a record (views): every array of a state record, and the
    ``per_member`` arrays with ``batch`` rows of a gains record; nested records likewise."""
    members = () if state else getattr(type(rec), "per_member", ())
    vals = []
    for field, v in zip(rec._fields, rec):
        if _is_record(v):
            vals.append(slice_record(v, lo, hi, batch, state))
        elif isinstance(v, np.ndarray) and (state or field in members) and v.ndim \
                and v.shape[0] == batch:
            vals.append(v[lo:hi])
        else:
            vals.append(v)
    return type(rec)(*vals)


def stack_records(recs, sizes, state: bool):
    """One record for consecutive blocks of members from records of one law, block ``i``
    of ``sizes[i]`` members from ``recs[i]``: the inverse of :func:`slice_record`.

    State arrays, and the ``per_member`` arrays of a gains record, are joined along their
    leading axis (a shared row repeated over its block); one shared by every record stays
    shared. Every other field must be the same in all records.

    Raises
    ------
    CompiledFormError
        A field that differs between the records but cannot carry one row per member
        (names the record and the field).

    Examples
    --------
    >>> from typing import NamedTuple
    >>> class G(NamedTuple):
    ...     k: np.ndarray
    ...     dt: float
    ...     per_member = ("k",)
    >>> stack_records([G(np.array([[1.0]]), 0.1), G(np.array([[2.0]]), 0.1)], [2, 1],
    ...               state=False).k.ravel().tolist()
    [1.0, 1.0, 2.0]
    """
    first = recs[0]
    members = () if state else getattr(type(first), "per_member", ())
    vals = []
    for j, field in enumerate(first._fields):
        vs = [r[j] for r in recs]
        v0 = vs[0]
        if _is_record(v0):
            vals.append(stack_records(vs, sizes, state))
        elif isinstance(v0, np.ndarray) and v0.ndim and (state or field in members):
            if not state and all(v.shape[0] == 1 and np.array_equal(v, v0) for v in vs):
                vals.append(v0)
                continue
            rows = []
            for v, n in zip(vs, sizes):
                if v.shape[0] not in (1, n) or v.shape[1:] != v0.shape[1:]:
                    raise CompiledFormError(f"{type(first).__name__}.{field}: shape {v.shape}; "
                                            f"expected 1 or {n} rows of {v0.shape[1:]}")
                rows.append(np.broadcast_to(v, (n, *v.shape[1:])))
            vals.append(np.ascontiguousarray(np.concatenate(rows)))
        elif all(_same(v, v0) for v in vs[1:]):
            vals.append(v0)
        else:
            raise CompiledFormError(f"{type(first).__name__}.{field} differs between the "
                                    "stacked controllers but is not one of its per_member "
                                    "fields; expected the same value in all of them")
    return type(first)(*vals)


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return (a.shape == b.shape and a.dtype == b.dtype
                and np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))
    return type(a) is type(b) and a == b


# -- dispatch: the kernels of a law, found through its gains record's class ----------------

def _kernel(gains_type, kname):
    cls = getattr(gains_type, "instance_class", None)
    bound = getattr(cls, "__compiled_law__", None) if cls is not None else None
    if bound is None:
        return None
    return getattr(bound[0], kname)


def law_step(t, x, r, dr, ddr, gains, state, u, fsig, bsig, fc, bc):
    """A vehicle law's step, from compiled code (the law found by its gains record)."""
    raise TypeError("law_step: compiled code only")


def position_step(t, x, r, dr, ddr, u1, gains, state, u_xy, fsig, bsig, fc, bc):
    """A position half's step, from compiled code."""
    raise TypeError("position_step: compiled code only")


def attitude_thrust(t, x, r, dr, ddr, gains, state, u1, fsig, bsig, fc, bc):
    """An attitude half's altitude phase, from compiled code."""
    raise TypeError("attitude_thrust: compiled code only")


def attitude_moments(t, x, r, dr, ddr, gains, state, u234, fsig, bsig, fc, bc):
    """An attitude half's attitude phase, from compiled code."""
    raise TypeError("attitude_moments: compiled code only")


def law_applied(gains, state, u_cmd, u_applied):
    """A law's applied input (SPEC §14.2), from compiled code; nothing if it has none."""
    raise TypeError("law_applied: compiled code only")


@overload(law_step, inline="always")
def _law_step(t, x, r, dr, ddr, gains, state, u, fsig, bsig, fc, bc):
    fn = _kernel(gains, "step")
    if fn is None:
        return None

    def impl(t, x, r, dr, ddr, gains, state, u, fsig, bsig, fc, bc):
        fn(t, x, r, dr, ddr, gains, state, u, fsig, bsig, fc, bc)
    return impl


@overload(position_step, inline="always")
def _position_step(t, x, r, dr, ddr, u1, gains, state, u_xy, fsig, bsig, fc, bc):
    fn = _kernel(gains, "step")
    if fn is None:
        return None

    def impl(t, x, r, dr, ddr, u1, gains, state, u_xy, fsig, bsig, fc, bc):
        fn(t, x, r, dr, ddr, u1, gains, state, u_xy, fsig, bsig, fc, bc)
    return impl


@overload(attitude_thrust, inline="always")
def _attitude_thrust(t, x, r, dr, ddr, gains, state, u1, fsig, bsig, fc, bc):
    fn = _kernel(gains, "thrust")
    if fn is None:
        return None

    def impl(t, x, r, dr, ddr, gains, state, u1, fsig, bsig, fc, bc):
        fn(t, x, r, dr, ddr, gains, state, u1, fsig, bsig, fc, bc)
    return impl


@overload(attitude_moments, inline="always")
def _attitude_moments(t, x, r, dr, ddr, gains, state, u234, fsig, bsig, fc, bc):
    fn = _kernel(gains, "moments")
    if fn is None:
        return None

    def impl(t, x, r, dr, ddr, gains, state, u234, fsig, bsig, fc, bc):
        fn(t, x, r, dr, ddr, gains, state, u234, fsig, bsig, fc, bc)
    return impl


@overload(law_applied, inline="always")
def _law_applied(gains, state, u_cmd, u_applied):
    cls = getattr(gains, "instance_class", None)
    bound = getattr(cls, "__compiled_law__", None) if cls is not None else None
    if bound is None:
        return None
    fn = bound[0].applied
    if fn is None:
        def impl(gains, state, u_cmd, u_applied):
            pass
    else:
        def impl(gains, state, u_cmd, u_applied):
            fn(gains, state, u_cmd, u_applied)
    return impl


@njit(cache=True, nogil=True, inline="always")
def copy_into(dst, src):
    """``dst[...] = src`` for C-contiguous arrays of one size, element by element. Numba's
    broadcasting assignment would also compile its shape-mismatch message, which is about
    3 s of a cold compile of the loop (docs/speed.md)."""
    d, s = dst.reshape(-1), src.reshape(-1)
    for i in range(d.size):
        d[i] = s[i]


# -- the Python path of a law written only as kernels --------------------------------------

def signal_blocks(law: CompiledLaw, signals: dict, batch: int):
    """The float and bool blocks ``(fsig, bsig)`` a kernel of ``law`` writes its signals
    into on the Python path, each signal of :attr:`CompiledLaw.layout` set in ``signals`` as
    a view of its columns (NaN / False until the kernel writes them)."""
    fsig = np.full((batch, law.n_float), np.nan)
    bsig = np.zeros((batch, law.n_bool), bool)
    for name, is_bool, col, width in law.layout:
        block = bsig if is_bool else fsig
        signals[name] = block[:, col:col + width] if width else block[:, col]
    return fsig, bsig


class _KernelPath:
    """Shared part of the ``Kernel*`` bases: the records of a state, built once per state,
    and the Python-side signal blocks."""

    def _records(self, state):
        recs = state.__dict__.get("_records")
        if recs is None:
            batch = state.__dict__.get("_batch")
            recs = records_of(self, state, batch)
            state._records = recs
        return recs

    def _signal_blocks(self, state, batch):
        return signal_blocks(type(self).compiled, state.signals, batch)

    def applied(self, u_cmd, u_applied, state):
        fn = type(self).compiled.applied
        if fn is not None:
            g, s = self._records(state)
            with compile_errors(self.name):
                fn(g, s, _c(u_cmd), _c(u_applied))


def _c(a):
    return np.ascontiguousarray(a, dtype=float)


def _kernel_init(self, batch):
    state = self.init_state(batch)
    state._batch = batch
    return state


class KernelVehicleController(_KernelPath, VehicleController):
    """Base for a whole-vehicle law written only as kernels: the Python path calls them.

    Subclass it, declare ``compiled`` and write ``init_state(batch)`` (the Python state) and
    ``compiled_records(state, batch)``; ``init``, ``step`` and ``applied`` come from here, so
    the law is written once and both loops give the same bits. docs/controllers.md has a
    worked example.
    """

    init = _kernel_init

    def step(self, t, x, ref, state):
        g, s = self._records(state)
        batch = x.shape[0]
        u = np.empty((batch, 4))
        fsig, bsig = self._signal_blocks(state, batch)
        with compile_errors(self.name):
            type(self).compiled.step(float(t), _c(x), _c(ref.r), _c(ref.dr), _c(ref.ddr), g, s,
                                     u, fsig, bsig, 0, 0)
        return u, state


class KernelPositionController(_KernelPath, PositionController):
    """As :class:`KernelVehicleController`, for a position half."""

    init = _kernel_init

    def step(self, t, x, ref, u1, state):
        g, s = self._records(state)
        batch = x.shape[0]
        u_xy = np.empty((batch, 2))
        fsig, bsig = self._signal_blocks(state, batch)
        with compile_errors(self.name):
            type(self).compiled.step(float(t), _c(x), _c(ref.r), _c(ref.dr), _c(ref.ddr), _c(u1),
                                     g, s, u_xy, fsig, bsig, 0, 0)
        return u_xy, state


class KernelAttitudeController(_KernelPath, AttitudeController):
    """As :class:`KernelVehicleController`, for an attitude half (``thrust``, ``moments``)."""

    init = _kernel_init

    def thrust(self, t, x, ref, state):
        g, s = self._records(state)
        batch = x.shape[0]
        u1 = np.empty((batch, 1))
        state._blocks = self._signal_blocks(state, batch)
        with compile_errors(self.name):
            type(self).compiled.thrust(float(t), _c(x), _c(ref.r), _c(ref.dr), _c(ref.ddr), g,
                                       s, u1, *state._blocks, 0, 0)
        return u1[:, 0], state

    def moments(self, t, x, ref, state):
        g, s = self._records(state)
        u234 = np.empty((x.shape[0], 3))
        with compile_errors(self.name):
            type(self).compiled.moments(float(t), _c(x), _c(ref.r), _c(ref.dr), _c(ref.ddr), g,
                                        s, u234, *state._blocks, 0, 0)
        return u234, state

