"""Wind on the SPEC §2 plant: the drag of the air-relative velocity, as an additive disturbance.

The plant's translational drag is ``−K v / m`` (SPEC §2, (4)–(6)); in a wind ``w`` the drag
acts on the air-relative velocity, ``−K (v − w) / m``, so the wind adds

    δ_x = K_x w_x / m,   δ_y = K_y w_y / m,   δ_z = K_z w_z / m

to the scenario's disturbances, with the plant's true K and m. The wind is sampled once per
plant step (held over the step's Runge–Kutta stages), from the same specs as RotorPy's winds
(:func:`quadsmc.plants.rotorpy.make_wind`: ``constant:VX,VY,VZ`` or
``dryden:MX,MY,MZ,SX,SY,SZ[,ALT]``, the Dryden filter seeded per member).

Examples
--------
>>> import numpy as np
>>> from quadsmc.scenario.disturbances import Disturbance
>>> from quadsmc.model.vehicles import preset
>>> p = preset("labbadi").replace(Kx=0.25)
>>> d = WindDrag(Disturbance(), "constant:2,0,0", p, 1e-3, 10)
>>> round(float(d.evaluate(np.array([0.0]), 1)[0, 0, 0]), 4)  # 0.25 * 2 / 0.74
0.6757
"""

from __future__ import annotations

import numpy as np
from numba import njit

from quadsmc.model.vehicles import QuadParams

__all__ = ["DrydenGust", "MemberWinds", "WindDrag", "make_wind", "wind_series"]


def wind_series(spec: str, dt: float, n_steps: int, batch: int, seed: int = 0):
    """Wind velocity per plant step and member, ``(n_steps, batch, 3)`` m/s, world axes.

    Raises
    ------
    ValueError
        Naming the spec and the expected forms.
    """
    kind, _, body = (spec or "").strip().partition(":")
    if kind.strip().lower() == "constant":
        v = _numbers(spec, body, (3,), "constant:VX,VY,VZ (three numbers, m/s)")
        return np.broadcast_to(np.asarray(v, float), (n_steps, batch, 3))
    if kind.strip().lower() != "dryden":
        raise ValueError(f"disturbance.wind = {spec!r}: expected constant:VX,VY,VZ or "
                         "dryden:MX,MY,MZ,SX,SY,SZ[,ALT]")
    out = np.empty((n_steps, batch, 3))
    winds = MemberWinds([make_wind(spec, dt, np.random.default_rng(child))
                         for child in np.random.SeedSequence(seed).spawn(batch)])
    members = np.arange(batch)
    for k in range(n_steps):
        out[k] = winds.update(k * dt, None, members)
    return out


class WindDrag:
    """``base`` plus the drag of a wind (module docstring); ``evaluate(times, batch)`` as
    :class:`quadsmc.scenario.disturbances.Disturbance`.

    Parameters
    ----------
    base : Disturbance or DisturbanceSet
    spec : str
        Wind spec (``constant:…`` or ``dryden:…``).
    params : QuadParams
        True plant parameters (K_x, K_y, K_z, m; floats or ``(B,)`` arrays).
    dt : float
        Plant step, s.
    n_steps : int
        Plant steps to cover.
    seed : int
        Seeds the Dryden filters (one child seed per member, as RotorPy's winds are seeded).
    """

    def __init__(self, base, spec: str, params: QuadParams, dt: float, n_steps: int,
                 seed: int = 0):
        self.base, self.spec, self.dt = base, spec, float(dt)
        self.reading = f"{getattr(base, 'reading', '')} + drag of wind {spec}".strip(" +")
        self._p, self._n, self._seed = params, int(n_steps) + 1, int(seed)
        self._w = None

    def _series(self, batch):
        if self._w is None or self._w.shape[1] != batch:
            w = wind_series(self.spec, self.dt, self._n, batch, self._seed)
            p = self._p
            k = np.stack([np.broadcast_to(np.asarray(getattr(p, f), float) / np.asarray(p.m, float),
                                          (batch,)) for f in ("Kx", "Ky", "Kz")], axis=-1)
            self._w = w * k[None]
        return self._w

    def evaluate(self, times, batch: int):
        times = np.asarray(times, float)
        d = self.base.evaluate(times, batch)
        acc = self._series(batch)
        idx = np.clip(np.floor(times / self.dt + 1e-9).astype(int), 0, acc.shape[0] - 1)
        out = np.array(np.broadcast_to(d, (times.size, batch, 6)))
        out[:, :, :3] += acc[idx]
        return out


def _require_rotorpy():
    try:
        import rotorpy  # noqa: F401
    except ImportError:
        raise ImportError("the RotorPy plant needs RotorPy: pip install 'quadsmc[rotorpy]'") from None


# -- wind -------------------------------------------------------------------------------------
class DrydenGust:
    """Dryden turbulence around a mean wind, RotorPy's discrete filter with a seeded generator.

    The equations are those of ``rotorpy.wind.dryden_utils`` (Tustin-discretized Dryden
    filters, length scales from the altitude, one filter step per ``update``), which cannot be
    imported without torch and draws from the global ``np.random``; this port takes a
    :class:`numpy.random.Generator` instead.

    Parameters
    ----------
    dt : float
        Time between calls (the plant step), s.
    mean, sigma : array_like, shape (3,)
        Mean wind and turbulence intensity per world axis, m/s.
    altitude : float
        Operating altitude that sets the length scales, m.
    rng : numpy.random.Generator
    """

    def __init__(self, dt, mean, sigma, altitude, rng):
        self.dt, self.rng = float(dt), rng
        self.mean = np.asarray(mean, float)
        lz = 3.281 * altitude
        lx = lz / (0.177 + 0.000823 * lz) ** 1.2
        lengths = np.array([lx, lx, lz]) / 3.281
        V = 1.0
        b, c = 2 * np.sqrt(3) * lengths / V, 2 * lengths / V
        alpha = np.asarray(sigma, float) * np.sqrt(2 * lengths / np.pi / V)
        beta, delta, gamma = alpha * b, 2 * c, c * c
        h = self.dt
        c = np.broadcast_arrays(1 + 2 * delta / h + 4 * gamma / h**2, 2 - 8 * gamma / h**2,
                                1 - 2 * delta / h + 4 * gamma / h**2, alpha + 2 * beta / h,
                                2 * alpha, alpha - 2 * beta / h)
        self._c = np.ascontiguousarray(np.stack(c, axis=-1)[None])  # (1, 3, 6): C1 … C6 per axis
        self._mean = self.mean[None].copy()
        self._hist = np.zeros((1, 3, 4))  # per axis: the last two inputs, the last two outputs
        # The generator's uniforms, drawn _DRAWS steps at a time (the same stream as one draw
        # of 3 per step); _k: the next unused row, _DRAWS when empty.
        self._draws = np.empty((1, _DRAWS, 3))
        self._k = np.full(1, _DRAWS)

    def refill(self):
        """Draw the next :data:`_DRAWS` steps' uniforms, if the last are used up."""
        if self._k[0] == _DRAWS:
            self._draws[0] = self.rng.uniform(-1.0, 1.0, (_DRAWS, 3))
            self._k[0] = 0

    def update(self, t, position):
        """Wind velocity in world axes, m/s (one filter step; ``t``, ``position`` unused)."""
        self.refill()
        out = np.empty((1, 3))
        _dryden_step(self._c, self._mean, self._hist, self._draws, self._k, _ROW0, out)
        return out[0]


#: Filter steps of uniforms a :class:`DrydenGust` draws at a time.
_DRAWS = 256
_ROW0 = np.zeros(1, np.int64)


@njit(cache=True, nogil=True)
def _dryden_step(c, mean, hist, draws, k, rows, out):
    """One Dryden filter step of the gusts ``rows`` (:class:`DrydenGust`, RotorPy's
    difference equation ``y = (C4 u + C5 u₁ + C6 u₂ − C2 y₁ − C3 y₂) / C1`` per axis), their
    wind ``mean + y`` into ``out[r]``."""
    for r in range(rows.size):
        b = rows[r]
        u = draws[b, k[b]]
        k[b] += 1
        for i in range(3):
            h = hist[b, i]
            y = (c[b, i, 3] * u[i] + c[b, i, 4] * h[0] + c[b, i, 5] * h[1]
                 - c[b, i, 1] * h[2] - c[b, i, 2] * h[3]) / c[b, i, 0]
            h[1], h[0], h[3], h[2] = h[0], u[i], h[2], y
            out[r, i] = mean[b, i] + y


class MemberWinds:
    """The winds of a batch's members, updated together: ``update(t, positions, members)``.

    When every member's wind is a :class:`DrydenGust`, one compiled call steps the members'
    filters (their states become rows of shared arrays, so each gust's own ``update`` still
    agrees); when every one is constant (RotorPy's ``ConstantWind``, ``NoWind``), their
    values are read once. Otherwise each member's ``update`` is called. The arithmetic per
    member is the same in every case, so the winds are the same bits.

    Examples
    --------
    >>> g = [DrydenGust(0.01, [1.0, 0, 0], [0.5] * 3, 2.0, np.random.default_rng(s)) for s in (0, 1)]
    >>> solo = DrydenGust(0.01, [1.0, 0, 0], [0.5] * 3, 2.0, np.random.default_rng(1))
    >>> w = MemberWinds(g).update(0.0, np.zeros((2, 3)), np.arange(2))
    >>> bool(np.array_equal(w[1], solo.update(0.0, None)))
    True
    """

    def __init__(self, winds):
        self.winds = list(winds)
        self.kind = "each"
        if self.winds and all(isinstance(w, DrydenGust) for w in self.winds):
            self.kind = "dryden"
            for name in ("_c", "_mean", "_hist", "_draws", "_k"):
                shared = np.ascontiguousarray(np.concatenate([getattr(w, name) for w in self.winds]))
                setattr(self, name, shared)
                for b, w in enumerate(self.winds):
                    setattr(w, name, shared[b:b + 1])
        elif self.winds and all(type(w).__name__ in ("ConstantWind", "NoWind")
                                for w in self.winds):
            self.kind = "constant"
            self._const = np.array([w.update(0.0, None) for w in self.winds], float)

    def update(self, t, positions, members):
        """The winds of ``members`` (indices, ascending) at ``t``, ``(len(members), 3)`` m/s;
        ``positions`` (B, 3), world frame."""
        members = np.asarray(members, np.int64)
        if self.kind == "constant":
            return self._const[members]
        if self.kind == "dryden":
            for b in members[self._k[members] == _DRAWS]:
                self.winds[b].refill()
            out = np.empty((members.size, 3))
            _dryden_step(self._c, self._mean, self._hist, self._draws, self._k, members, out)
            return out
        positions = np.array(positions, float)  # a wind object may keep what it is given
        return np.array([self.winds[b].update(t, positions[b]) for b in members], float)


def _numbers(spec, body, n_allowed, what):
    try:
        vals = [float(s) for s in body.split(",")]
    except ValueError:
        vals = None
    if vals is None or len(vals) not in n_allowed or not all(np.isfinite(vals)):
        raise ValueError(f"wind = {spec!r}: expected {what}")
    return vals


def make_wind(spec: str | None, dt: float, rng: np.random.Generator | None = None):
    """A RotorPy wind object (``update(t, position) -> (3,)`` m/s, world axes) from a spec.

    Specs (numbers comma-separated, m/s, Hz, s, m):

    - ``none``: no wind (also ``None`` or ``""``);
    - ``constant:VX,VY,VZ``: RotorPy's ``ConstantWind``;
    - ``sinusoid:AX,AY,AZ,FX,FY,FZ[,PX,PY,PZ]``: RotorPy's ``SinusoidWind``,
      ``w_i = A_i sin(2π F_i (t + P_i))`` (amplitudes m/s, frequencies Hz ≥ 0, phases s);
    - ``dryden:MX,MY,MZ,SX,SY,SZ[,ALT]``: :class:`DrydenGust`, mean wind M and intensity
      S ≥ 0 per axis, altitude ALT > 0 (default 2 m), drawn from ``rng`` (default: seed 0,
      so a run without one is still reproducible).

    Raises
    ------
    ValueError
        Naming the spec and the expected form.

    Examples
    --------
    >>> make_wind("constant:1,0,0", 0.01).update(0.0, None).tolist()  # doctest: +SKIP
    [1.0, 0.0, 0.0]
    >>> make_wind("gale:3", 0.01)
    Traceback (most recent call last):
    ...
    ValueError: wind = 'gale:3': expected none, constant:VX,VY,VZ, sinusoid:AX,AY,AZ,FX,FY,FZ[,PX,PY,PZ] or dryden:MX,MY,MZ,SX,SY,SZ[,ALT]
    """
    forms = ("none, constant:VX,VY,VZ, sinusoid:AX,AY,AZ,FX,FY,FZ[,PX,PY,PZ] or "
             "dryden:MX,MY,MZ,SX,SY,SZ[,ALT]")
    kind, _, body = (spec or "none").strip().partition(":")
    kind = kind.strip().lower()
    if kind == "none" and not body:
        _require_rotorpy()
        from rotorpy.wind.default_winds import NoWind
        return NoWind()
    if kind == "constant":
        v = _numbers(spec, body, (3,), "constant:VX,VY,VZ (three numbers, m/s)")
        _require_rotorpy()
        from rotorpy.wind.default_winds import ConstantWind
        return ConstantWind(*v)
    if kind == "sinusoid":
        v = _numbers(spec, body, (6, 9), "sinusoid:AX,AY,AZ,FX,FY,FZ[,PX,PY,PZ] "
                     "(amplitudes m/s, frequencies Hz, phases s)")
        if min(v[3:6]) < 0:
            raise ValueError(f"wind = {spec!r}: expected frequencies FX,FY,FZ >= 0 Hz")
        _require_rotorpy()
        from rotorpy.wind.default_winds import SinusoidWind
        return SinusoidWind(np.array(v[0:3]), np.array(v[3:6]), np.array(v[6:9] or [0.0] * 3))
    if kind == "dryden":
        v = _numbers(spec, body, (6, 7), "dryden:MX,MY,MZ,SX,SY,SZ[,ALT] (mean and intensity "
                     "m/s, altitude m)")
        alt = v[6] if len(v) == 7 else 2.0
        if min(v[3:6]) < 0 or alt <= 0:
            raise ValueError(f"wind = {spec!r}: expected intensities SX,SY,SZ >= 0 and ALT > 0")
        return DrydenGust(dt, v[0:3], v[3:6], alt, rng if rng is not None else np.random.default_rng(0))
    raise ValueError(f"wind = {spec!r}: expected {forms}")
