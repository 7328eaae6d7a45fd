"""Several controllers of one law flown as one batch, each over its own block of members.

A tuner's generation is a set of gain sets of one law; flown one gain set per batch, each
run pays the loop's fixed costs for a few members. :class:`ControllerStack` puts them in one
batch: member block ``i`` (``sizes[i]`` consecutive members) is flown by ``controllers[i]``.
On the compiled loop the members' records are joined (:func:`~quadsmc.controllers.compiled
.stack_records`), which needs the gains that differ to be ``per_member`` fields of the law's
gains record; on the Python loop each controller steps its own rows. Members are
independent, so each block's results are the bits it would give flown alone
(tests/test_stack.py).

Examples
--------
>>> from quadsmc.controllers import make_controller
>>> from quadsmc.model.vehicles import preset
>>> p = preset("labbadi")
>>> stack = ControllerStack([make_controller("se3", p, 1e-3, gains={"kx": k}) for k in (4, 8)],
...                         [2, 3])
>>> stack.batch, stack.blocks
(5, [(0, 2), (2, 5)])
"""

from __future__ import annotations

import numpy as np

from quadsmc.controllers.base import ControllerState, Track, VehicleController

__all__ = ["ControllerStack"]


class ControllerStack(VehicleController):
    """Controllers of one law, ``controllers[i]`` flying ``sizes[i]`` consecutive members.

    Parameters
    ----------
    controllers : sequence of VehicleController
        One law (the same class and registered name), the same nominal parameters and
        control step.
    sizes : sequence of int
        Members per controller (≥ 1 each); the batch is their sum.

    Raises
    ------
    ValueError
        Controllers of different laws, steps or nominal parameters, or bad sizes.
    """

    def __init__(self, controllers, sizes):
        controllers, sizes = list(controllers), [int(n) for n in sizes]
        if not controllers or len(sizes) != len(controllers) or min(sizes) < 1:
            raise ValueError(f"sizes = {sizes!r}: expected one count ≥ 1 per controller "
                             f"({len(controllers)})")
        first = controllers[0]
        for c in controllers[1:]:
            if type(c) is not type(first) or c.name != first.name:
                raise ValueError(f"controller {c.name!r}: expected the stack's law {first.name!r}")
            if c.dt != first.dt or not np.array_equal(c.params.packed, first.params.packed):
                raise ValueError(f"controller {c.name!r}: expected the control step and nominal "
                                 "parameters of the stack's first controller")
        self.controllers, self.sizes = controllers, sizes
        self.name, self.params, self.dt = first.name, first.params, first.dt
        self.gains = first.gains
        ends = np.cumsum(sizes)
        self.blocks = [(int(e - n), int(e)) for e, n in zip(ends, sizes)]
        self.batch = int(ends[-1])
        self._flown = None  # the last compiled form's joined state and the members' own

    def _check(self, batch):
        if batch != self.batch:
            raise ValueError(f"batch = {batch}: expected the stack's {self.batch} members "
                             f"({' + '.join(map(str, self.sizes))})")

    def init(self, batch: int) -> ControllerState:
        self._check(batch)
        self._flown = None  # a run on the Python loop: the controllers keep their own states
        return ControllerState(parts=[c.init(n) for c, n in zip(self.controllers, self.sizes)])

    @staticmethod
    def _rows(a, lo, hi):
        return a[lo:hi] if a.shape[0] > 1 else a

    def step(self, t, x, ref: Track, state):
        self._check(x.shape[0])
        u = np.empty((self.batch, 4))
        for c, (lo, hi), part in zip(self.controllers, self.blocks, state.parts):
            r = Track(*(self._rows(a, lo, hi) for a in ref))
            u[lo:hi], _ = c.step(t, x[lo:hi], r, part)
        state.signals = _joined([p.signals for p in state.parts], self.sizes)
        return u, state

    def applied(self, u_cmd, u_applied, state):
        for c, (lo, hi), part in zip(self.controllers, self.blocks, state.parts):
            c.applied(u_cmd[lo:hi], u_applied[lo:hi], part)

    @property
    def preview_horizon(self) -> float:
        return max(c.preview_horizon for c in self.controllers)

    def set_reference(self, times, track):
        """The run's reference to every controller, each its members' rows of a per-member
        track."""
        for c, (lo, hi) in zip(self.controllers, self.blocks):
            part = track
            if track is not None and np.ndim(track[0]) == 3:
                part = Track(*(np.asarray(a)[:, lo:hi] for a in track))
            c.set_reference(times, part)

    def compiled_form(self, batch: int):
        """The members' compiled forms joined into one (``None``: the Python loop, when a
        member has none).

        Raises
        ------
        CompiledFormError
            A gain that differs between the controllers is not a ``per_member`` field of the
            law's gains record (:func:`~quadsmc.controllers.compiled.stack_records`).
        """
        from quadsmc.controllers.compiled import CompiledForm, compiled_form, stack_records

        self._check(batch)
        forms = [compiled_form(c, n) for c, n in zip(self.controllers, self.sizes)]
        if any(f is None for f in forms):
            return None
        f0 = forms[0]
        state = stack_records([f.state for f in forms], self.sizes, state=True)
        self._flown = (state, [f.state for f in forms])
        return CompiledForm(stack_records([f.gains for f in forms], self.sizes, state=False),
                            state, f0.signals, f0.n_float, f0.n_bool,
                            cache=all(f.cache for f in forms))

    def estimates(self) -> dict[str, str]:
        return self.controllers[0].estimates()

    def config(self) -> dict:
        """Name, kind, sizes and each controller's config, after its members' state of the
        compiled run is copied back into its own (what a config reports from its state, e.g.
        mpc-pos's ``unconverged_solves``, is then its block's)."""
        if self._flown is not None:
            from quadsmc.controllers.compiled import slice_record

            state, parts = self._flown
            for part, (lo, hi) in zip(parts, self.blocks):
                _copy_back(slice_record(state, lo, hi, self.batch, state=True), part)
        return {"name": self.name, "kind": self.kind, "sizes": list(self.sizes),
                "controllers": [c.config() for c in self.controllers]}


def _copy_back(src, dst):
    """The arrays of state record ``src`` into those of ``dst`` (same fields), nested records
    likewise; an array of another shape (a shared row) or read-only is left as it is."""
    for a, b in zip(src, dst):
        if isinstance(b, tuple) and hasattr(b, "_fields"):
            _copy_back(a, b)
        elif isinstance(b, np.ndarray) and a is not b and a.shape == b.shape \
                and b.flags.writeable:
            np.copyto(b, a)


def _joined(signals, sizes) -> dict:
    """The controllers' signals over the whole batch (a name some lack is left out)."""
    names = set(signals[0]).intersection(*signals[1:])
    out = {}
    for name in (n for n in signals[0] if n in names):
        parts = [np.broadcast_to(np.asarray(s[name]), (n, *np.shape(s[name])[1:]))
                 for s, n in zip(signals, sizes)]
        out[name] = np.concatenate(parts)
    return out
