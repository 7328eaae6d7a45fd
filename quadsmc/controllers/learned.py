"""A learned residual over a registered controller: ``u = u_base + s ⊙ π(features)``.

The policy ``π`` is a small multilayer perceptron, ``tanh(W₂ᵀ tanh(W₁ᵀ f + b₁) + b₂)``, whose
outputs in (−1, 1) are scaled per input by ``s = residual_scale · S``
(:func:`residual_scale_vector`, ``S = [m₀g, m₀g/4, m₀g/4, m₀g C_d/(4K_p)]``) and added to
the base controller's command before allocation. Its features ``f`` are what the
environments observe (docs/envs.md), divided by fixed scales: the position and velocity
errors in body axes, roll, pitch, the wrapped yaw error, the body rates and the reference
acceleration in body axes. The base law's anti-windup sees the summed command and what the
rotors let through of it (SPEC §14.2). With ``W₂ = 0`` and ``b₂ = 0`` the output is exactly
zero and the flight is the base controller's, to the bit.

``learned-pid`` is this residual over ``pid`` with the weights shipped in
``quadsmc/gains/learned/learned-pid.npz`` (trained by ``quadsmc train``,
:mod:`quadsmc.studies.training`); each array may carry one row per batch member, so a
population of policies flies as one batch.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from importlib import resources
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba import njit

from quadsmc.controllers.base import ControllerState, VehicleController
from quadsmc.controllers.compiled import CompiledLaw, law_applied, law_step, records_of
from quadsmc.controllers.facts import register
from quadsmc.controllers.pid import _pid_cascade

__all__ = ["FEATURES", "FEATURE_SCALE", "Policy", "PolicyFileError", "LearnedResidual",
           "policy_features", "residual_scale_vector", "shipped_policy", "SHIPPED"]

#: The policy's inputs, in order.
FEATURES = ("ex_b", "ey_b", "ez_b", "evx_b", "evy_b", "evz_b", "phi", "theta", "epsi",
            "p", "q", "r", "ax_b", "ay_b", "az_b")
#: What each feature is divided by before the network: m, m/s, rad, rad/s, m/s².
FEATURE_SCALE = np.array([1.0] * 3 + [2.0] * 3 + [0.5] * 3 + [2.0] * 3 + [5.0] * 3)
#: The shipped policy files, by controller name.
SHIPPED = {"learned-pid": "learned-pid.npz"}
_ARRAYS = ("W1", "b1", "W2", "b2")


class PolicyFileError(ValueError):
    """A policy file that cannot be used: the message names the file and what is wrong."""


@njit(cache=True, nogil=True)
def policy_features(x, b, r, dr, ddr, rb, out):
    """The features of member ``b`` (module docstring, unscaled) into ``out`` (15,): its
    measured state ``x[b]`` against the reference row ``rb`` of ``r, dr, ddr`` (·, 4)."""
    phi, theta, psi = x[b, 3], x[b, 4], x[b, 5]
    cf, sf, ct, st, cp, sp = (np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta),
                              np.cos(psi), np.sin(psi))
    # columns of R = R_z(ψ) R_y(θ) R_x(φ), body to world: R^T e is e in body axes
    R = ((ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp),
         (ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp),
         (-st, sf * ct, cf * ct))
    for i in range(3):
        ep, ev, ea = 0.0, 0.0, 0.0
        for j in range(3):
            ep += R[j][i] * (x[b, j] - r[rb, j])
            ev += R[j][i] * (x[b, 6 + j] - dr[rb, j])
            ea += R[j][i] * ddr[rb, j]
        out[i], out[3 + i], out[12 + i] = ep, ev, ea
    dpsi = psi - r[rb, 3]
    out[6], out[7], out[8] = phi, theta, np.arctan2(np.sin(dpsi), np.cos(dpsi))
    dphi, dtheta, dps = x[b, 9], x[b, 10], x[b, 11]
    out[9] = dphi - st * dps
    out[10] = cf * dtheta + sf * ct * dps
    out[11] = -sf * dtheta + cf * ct * dps


@njit(cache=True, nogil=True)
def _mlp_add(x, r, dr, ddr, W1, b1, W2, b2, fscale, scale, u):
    """``u[b] += scale ⊙ π(f_b)`` for every member (module docstring); weights with 1 or B
    rows."""
    B = x.shape[0]
    H = W1.shape[2]
    f = np.empty(15)
    h = np.empty(H)
    for b in range(B):
        rb = b if r.shape[0] > 1 else 0
        wb = b if W1.shape[0] > 1 else 0
        policy_features(x, b, r, dr, ddr, rb, f)
        for i in range(15):
            f[i] = f[i] / fscale[i]
        for j in range(H):
            a = b1[wb, j]
            for i in range(15):
                a += W1[wb, i, j] * f[i]
            h[j] = np.tanh(a)
        for o in range(4):
            a = b2[wb, o]
            for j in range(H):
                a += W2[wb, j, o] * h[j]
            u[b, o] += scale[o] * np.tanh(a)


class LearnedGains(NamedTuple):
    base: tuple
    W1: np.ndarray
    b1: np.ndarray
    W2: np.ndarray
    b2: np.ndarray
    fscale: np.ndarray
    scale: np.ndarray

    per_member = ("W1", "b1", "W2", "b2")


class LearnedState(NamedTuple):
    base: tuple


@njit(cache=True, nogil=True)
def _learned_step(t, x, r, dr, ddr, g, s, u, fsig, bsig, fc, bc):
    law_step(t, x, r, dr, ddr, g.base, s.base, u, fsig, bsig, fc, bc)
    _mlp_add(x, r, dr, ddr, g.W1, g.b1, g.W2, g.b2, g.fscale, g.scale, u)


@njit(cache=True, nogil=True)
def _learned_applied(g, s, u_cmd, u_applied):
    law_applied(g.base, s.base, u_cmd, u_applied)


def residual_scale_vector(p, residual_scale: float) -> np.ndarray:
    """``residual_scale · [m₀g, m₀g/4, m₀g/4, m₀g C_d/(4K_p)]`` of the nominal vehicle ``p``."""
    w = float(np.asarray(p.m).ravel()[0]) * float(p.g)
    return residual_scale * np.array([w, w / 4, w / 4, w * float(p.Cd) / (4 * float(p.Kp))])


class Policy(NamedTuple):
    """The network's weights (each with a leading axis of 1 or B rows) and its output scale.

    ``W1`` (·, 15, H), ``b1`` (·, H), ``W2`` (·, H, 4), ``b2`` (·, 4); ``residual_scale``: the
    fraction of the input scales ``S`` the outputs reach. ``meta``: how it was made.
    """

    W1: np.ndarray
    b1: np.ndarray
    W2: np.ndarray
    b2: np.ndarray
    residual_scale: float = 0.1
    meta: dict = {}

    @classmethod
    def zeros(cls, hidden: int = 8, residual_scale: float = 0.1) -> "Policy":
        """The policy whose output is exactly zero (the base controller)."""
        return cls(np.zeros((1, 15, hidden)), np.zeros((1, hidden)), np.zeros((1, hidden, 4)),
                   np.zeros((1, 4)), residual_scale)

    @property
    def hidden(self) -> int:
        return int(self.W1.shape[-1])

    @staticmethod
    def n_weights(hidden: int) -> int:
        """Number of weights of one network with ``hidden`` units."""
        return 15 * hidden + hidden + 4 * hidden + 4

    @classmethod
    def from_vectors(cls, z, hidden: int, residual_scale: float = 0.1) -> "Policy":
        """A batch of policies, one per row of ``z`` (P, :meth:`n_weights`), packed as
        ``W1, b1, W2, b2`` flattened in order."""
        z = np.atleast_2d(np.asarray(z, dtype=float))
        n = cls.n_weights(hidden)
        if z.shape[1] != n:
            raise ValueError(f"weights: {z.shape[1]} per policy; expected {n} for {hidden} "
                             "hidden units")
        P, o = z.shape[0], 0
        parts = []
        for shape in ((15, hidden), (hidden,), (hidden, 4), (4,)):
            size = int(np.prod(shape))
            parts.append(np.ascontiguousarray(z[:, o:o + size].reshape(P, *shape)))
            o += size
        return cls(*parts, residual_scale)

    def vector(self) -> np.ndarray:
        """The first policy's weights as one vector (:meth:`from_vectors`' packing)."""
        return np.concatenate([a[0].ravel() for a in (self.W1, self.b1, self.W2, self.b2)])

    def repeat(self, n: int) -> "Policy":
        """Each policy ``n`` times in a row (a population flown on ``n`` runs each)."""
        return self._replace(**{k: np.ascontiguousarray(np.repeat(getattr(self, k), n, axis=0))
                                for k in _ARRAYS})

    def checksum(self) -> str:
        """SHA-256 of the weights (float64, little-endian, in the order W1, b1, W2, b2) and
        the residual scale."""
        h = hashlib.sha256()
        for k in _ARRAYS:
            h.update(np.ascontiguousarray(getattr(self, k)[0], dtype="<f8").tobytes())
        h.update(np.float64(self.residual_scale).astype("<f8").tobytes())
        return h.hexdigest()

    def save(self, path, **meta) -> Path:
        """Write the first policy to ``path`` (``.npz``) with ``meta`` and its checksum."""
        from quadsmc.integrity import temporary

        path = Path(path)
        info = {**meta, "sha256": self.checksum(), "features": list(FEATURES),
                "hidden": self.hidden}
        with temporary(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **{k: getattr(self, k)[0] for k in _ARRAYS},
                         residual_scale=np.float64(self.residual_scale),
                         meta=np.array(json.dumps(info, sort_keys=True)))
        return path

    @classmethod
    def load(cls, path) -> "Policy":
        """Read a policy file written by :meth:`save`.

        Raises
        ------
        PolicyFileError
            Missing or unreadable file, a missing array, a wrong shape, non-finite weights,
            or a checksum that does not match (a damaged file).
        """
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: np.asarray(data[k], dtype=float) for k in (*_ARRAYS, "residual_scale")}
                meta = json.loads(str(data["meta"]))
        except FileNotFoundError:
            raise PolicyFileError(f"policy file {str(path)!r}: no such file") from None
        except KeyError as exc:
            raise PolicyFileError(f"policy file {str(path)!r}: no array {exc}; expected "
                                  f"{', '.join(_ARRAYS)}, residual_scale and meta") from None
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise PolicyFileError(f"policy file {str(path)!r}: cannot read it ({exc}); "
                                  "expected a .npz written by quadsmc train") from None
        W1 = arrays["W1"]
        H = W1.shape[1] if W1.ndim == 2 else -1
        want = {"W1": (15, H), "b1": (H,), "W2": (H, 4), "b2": (4,), "residual_scale": ()}
        for k, shape in want.items():
            if H < 1 or arrays[k].shape != shape:
                raise PolicyFileError(f"policy file {str(path)!r}: {k} has shape "
                                      f"{arrays[k].shape}; expected {shape} (15 features, "
                                      "H hidden units, 4 outputs)")
            if not np.all(np.isfinite(arrays[k])):
                raise PolicyFileError(f"policy file {str(path)!r}: {k} has non-finite entries")
        pol = cls(*(np.ascontiguousarray(arrays[k][None]) for k in _ARRAYS),
                  float(arrays["residual_scale"]), meta)
        if meta.get("sha256") != pol.checksum():
            raise PolicyFileError(f"policy file {str(path)!r}: checksum {pol.checksum()[:12]}… "
                                  f"does not match the recorded {str(meta.get('sha256'))[:12]}…; "
                                  "the file is damaged (expected the weights it was written with)")
        return pol


def shipped_policy(name: str = "learned-pid") -> Policy:
    """The policy shipped for ``name`` (:data:`SHIPPED`)."""
    return Policy.load(resources.files("quadsmc").joinpath("gains", "learned", SHIPPED[name]))


class LearnedResidual(VehicleController):
    """``base``'s command plus the policy's residual (module docstring).

    Parameters
    ----------
    base : VehicleController
        A controller with a compiled form (its kernels run inside this one's).
    policy : Policy
    name : str
    """

    compiled = CompiledLaw(step=_learned_step, applied=_learned_applied)

    def __init__(self, base: VehicleController, policy: Policy, name: str = "learned"):
        self.base, self.policy, self.name = base, policy, name
        self.params, self.dt = base.params, base.dt
        self.gains = getattr(base, "gains", None)
        self.scale = residual_scale_vector(base.params, policy.residual_scale)

    def init(self, batch: int) -> ControllerState:
        state = ControllerState()
        state.base = self.base.init(batch)
        state.batch = batch
        state.signals = state.base.signals
        return state

    def _base_records(self, state):
        recs = state.__dict__.get("_base_records")
        if recs is None:
            recs = records_of(self.base, state.base, state.batch)
            if recs is None:
                raise ValueError(f"controller {self.name!r}: its base {self.base.name!r} has no "
                                 "compiled form for this configuration")
            state._base_records = recs
        return recs

    def compiled_records(self, state, batch):
        g, s = self._base_records(state)
        p = self.policy
        return (LearnedGains(g, p.W1, p.b1, p.W2, p.b2, FEATURE_SCALE, self.scale),
                LearnedState(s))

    def compiled_layout(self):
        base = self.base
        if hasattr(base, "compiled_layout"):
            return base.compiled_layout()
        law = type(base).compiled
        return law.layout, law.n_float, law.n_bool

    def step(self, t, x, ref, state):
        u, state.base = self.base.step(t, x, ref, state.base)
        u = np.ascontiguousarray(u, dtype=float)
        p = self.policy
        c = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        _mlp_add(c(x), c(ref.r), c(ref.dr), c(ref.ddr), p.W1, p.b1, p.W2, p.b2, FEATURE_SCALE,
                 self.scale, u)
        state.signals = state.base.signals
        return u, state

    def applied(self, u_cmd, u_applied, state):
        self.base.applied(u_cmd, u_applied, state.base)

    @property
    def preview_horizon(self) -> float:
        return self.base.preview_horizon

    def set_reference(self, times, track):
        """The run's reference to the base (SPEC §15.4 preview)."""
        self.base.set_reference(times, track)

    def estimates(self) -> dict[str, str]:
        return self.base.estimates()

    def config(self) -> dict:
        return {"name": self.name, "kind": self.kind, "base": self.base.config(),
                "policy": {"hidden": self.policy.hidden,
                           "residual_scale": self.policy.residual_scale,
                           **self.policy.meta}}


@register("learned-pid", "vehicle", "pid plus a small MLP residual trained by CMA-ES")
def _learned_pid(params, dt, *, position=None, attitude=None, cascade=None, policy=None):
    """``pid`` (gains as its) plus the residual of ``policy`` (a :class:`Policy` or a policy
    file; default the shipped one, :data:`SHIPPED`)."""
    base = _pid_cascade(params, dt, position=position, attitude=attitude, cascade=cascade)
    if policy is None:
        policy = shipped_policy("learned-pid")
    elif not isinstance(policy, Policy):
        policy = Policy.load(policy)
    return LearnedResidual(base, policy, "learned-pid")


_learned_pid.parts = _pid_cascade.parts
_learned_pid.auto_rule = _pid_cascade.auto_rule  # the residual's base is pid, on pid's gains
_learned_pid.tunable = ()  # the tuners do not search a learned policy's base
