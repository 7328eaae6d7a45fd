"""Wind on the SPEC §2 plant: the drag of the air-relative velocity, as an additive disturbance.

The plant's translational drag is ``−K v / m`` (SPEC §2, (4)–(6)); in a wind ``w`` the drag
acts on the air-relative velocity, ``−K (v − w) / m``, so the wind adds

    δ_x = K_x w_x / m,   δ_y = K_y w_y / m,   δ_z = K_z w_z / m

to the scenario's disturbances, with the plant's true K and m. The wind is sampled once per
plant step (held over the step's Runge–Kutta stages), from the same specs as RotorPy's winds
(:func:`quadsmc.rotorpy_plant.make_wind`: ``constant:VX,VY,VZ`` or
``dryden:MX,MY,MZ,SX,SY,SZ[,ALT]``, the Dryden filter seeded per member).

Examples
--------
>>> import numpy as np
>>> from quadsmc.disturbances import Disturbance
>>> from quadsmc.vehicles import preset
>>> p = preset("labbadi").replace(Kx=0.25)
>>> d = WindDrag(Disturbance(), "constant:2,0,0", p, 1e-3, 10)
>>> round(float(d.evaluate(np.array([0.0]), 1)[0, 0, 0]), 4)  # 0.25 * 2 / 0.74
0.6757
"""

from __future__ import annotations

import numpy as np

from .vehicles import QuadParams

__all__ = ["WindDrag", "wind_series"]


def wind_series(spec: str, dt: float, n_steps: int, batch: int, seed: int = 0):
    """Wind velocity per plant step and member, ``(n_steps, batch, 3)`` m/s, world axes.

    Raises
    ------
    ValueError
        Naming the spec and the expected forms.
    """
    from .rotorpy_plant import _numbers, make_wind

    kind, _, body = (spec or "").strip().partition(":")
    if kind.strip().lower() == "constant":
        v = _numbers(spec, body, (3,), "constant:VX,VY,VZ (three numbers, m/s)")
        return np.broadcast_to(np.asarray(v, float), (n_steps, batch, 3))
    if kind.strip().lower() != "dryden":
        raise ValueError(f"disturbance.wind = {spec!r}: expected constant:VX,VY,VZ or "
                         "dryden:MX,MY,MZ,SX,SY,SZ[,ALT]")
    out = np.empty((n_steps, batch, 3))
    for b, child in enumerate(np.random.SeedSequence(seed).spawn(batch)):
        gust = make_wind(spec, dt, np.random.default_rng(child))
        for k in range(n_steps):
            out[k, b] = gust.update(k * dt, None)
    return out


class WindDrag:
    """``base`` plus the drag of a wind (module docstring); ``evaluate(times, batch)`` as
    :class:`quadsmc.disturbances.Disturbance`.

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
