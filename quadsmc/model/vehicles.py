"""Vehicle parameters: the :class:`QuadParams` record, the presets of PARAMS.md and uncertainty.

Every field may be a float (one vehicle) or an array of shape ``(B,)`` (a batch of vehicles
with different parameters, e.g. Monte Carlo draws); the plant broadcasts them against the
leading batch axis of the state.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from functools import cached_property

import numpy as np

__all__ = [
    "QuadParams",
    "PRESETS",
    "preset",
    "UNCERTAIN_FIELDS",
    "apply_uncertainty",
    "sample_uncertainty",
    "G",
]

G = 9.81
"""Gravitational acceleration, m/s² (PARAMS.md)."""

#: Column order of :attr:`QuadParams.packed`.
PACKED_COLUMNS = ("m", "l", "Ix", "Iy", "Iz", "Jr", "Kx", "Ky", "Kz", "Kphi", "Ktheta", "Kpsi", "g")

#: Parameters scaled by the parametric uncertainty Δ of SPEC §10: mass, inertias, rotor
#: inertia and the six drag coefficients. Geometry (l) and the rotor coefficients are known.
UNCERTAIN_FIELDS = ("m", "Ix", "Iy", "Iz", "Jr", "Kx", "Ky", "Kz", "Kphi", "Ktheta", "Kpsi")


@dataclass(frozen=True)
class QuadParams:
    """Physical parameters of one quadrotor (or a batch of them).

    Parameters
    ----------
    m : float or ndarray
        Mass, kg.
    l : float or ndarray
        Arm length (rotor to centre), m.
    Ix, Iy, Iz : float or ndarray
        Principal moments of inertia, kg·m².
    Jr : float or ndarray
        Rotor inertia, kg·m² (gyroscopic term of SPEC eq. (1)–(2)).
    Kp : float or ndarray
        Rotor thrust coefficient, N·s² (thrust = Kp ω²).
    Cd : float or ndarray
        Rotor drag-moment coefficient, N·m·s².
    Kx, Ky, Kz : float or ndarray
        Linear translational drag coefficients, N·s/m.
    Kphi, Ktheta, Kpsi : float or ndarray
        Quadratic rotational drag coefficients, N·m·s².
    g : float
        Gravitational acceleration, m/s².
    omega_min, omega_max : float
        Rotor speed limits, rad/s, used by the ``rotors`` actuator mode.
    tau_m : float
        Motor time constant, s (0 = no lag), ``rotors`` mode only.
    name : str
        Preset name or ``"custom"``.
    source : str
        Where the numbers come from.

    Examples
    --------
    >>> p = preset("labbadi")
    >>> round(float(p.hover_omega()), 1)
    246.6
    """

    m: float
    l: float
    Ix: float
    Iy: float
    Iz: float
    Jr: float = 0.0
    Kp: float = 0.0
    Cd: float = 0.0
    Kx: float = 0.0
    Ky: float = 0.0
    Kz: float = 0.0
    Kphi: float = 0.0
    Ktheta: float = 0.0
    Kpsi: float = 0.0
    g: float = G
    omega_min: float = 0.0
    omega_max: float = np.inf
    tau_m: float = 0.0
    name: str = "custom"
    source: str = ""

    def __post_init__(self):
        for f in fields(self):
            if f.name in ("name", "source"):
                continue
            v = np.asarray(getattr(self, f.name), dtype=float)
            if f.name == "omega_max":
                bad = np.isnan(v) | (v <= 0)
            else:
                bad = ~np.isfinite(v)
                if f.name in ("m", "l", "Ix", "Iy", "Iz", "g"):
                    bad |= v <= 0
                else:
                    bad |= v < 0
            if np.any(bad):
                expected = "> 0" if f.name in ("m", "l", "Ix", "Iy", "Iz", "g", "omega_max") else ">= 0"
                raise ValueError(
                    f"vehicle.{f.name} = {getattr(self, f.name)!r}: expected a finite number {expected}"
                )
        if np.any(np.asarray(self.omega_min) >= np.asarray(self.omega_max)):
            raise ValueError(
                f"vehicle.omega_min = {self.omega_min!r}: expected less than omega_max = {self.omega_max!r}"
            )

    @cached_property
    def has_rotors(self) -> bool:
        """True when the rotor coefficients Kp, Cd are known (needed for Ω_r and ``rotors``)."""
        return bool(np.all(np.asarray(self.Kp) > 0) and np.all(np.asarray(self.Cd) > 0))

    @cached_property
    def packed(self) -> np.ndarray:
        """The model's parameters as a float array ``(1, 13)`` or ``(B, 13)``, columns
        :data:`PACKED_COLUMNS` (what the compiled plant kernels read; computed once)."""
        cols = [np.asarray(getattr(self, k), dtype=float) for k in PACKED_COLUMNS]
        n = max(c.size for c in cols)
        return np.ascontiguousarray(np.stack([np.broadcast_to(c, (n,)) for c in cols], axis=1))

    @property
    def batch_size(self) -> int:
        """1 for one vehicle, B when any field is an array of B members."""
        return int(self.packed.shape[0])

    def hover_thrust(self):
        """Total thrust that balances gravity, N."""
        return self.m * self.g

    def hover_omega(self):
        """Rotor speed at hover, rad/s (each rotor carries a quarter of m g)."""
        return np.sqrt(self.m * self.g / (4.0 * self.Kp))

    def replace(self, **changes) -> "QuadParams":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict:
        """Plain dict of the fields (arrays converted to lists), for recording in results."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = np.asarray(v).tolist() if not isinstance(v, str) else v
        return out


_LABBADI_K = 5.567e-4

PRESETS: dict[str, QuadParams] = {
    "labbadi": QuadParams(
        m=0.74, l=0.2, Ix=0.004, Iy=0.004, Iz=0.0084, Jr=2.8385e-5, Kp=2.9842e-5, Cd=3.232e-7,
        Kx=_LABBADI_K, Ky=_LABBADI_K, Kz=_LABBADI_K,
        Kphi=_LABBADI_K, Ktheta=_LABBADI_K, Kpsi=_LABBADI_K,
        # Rotor limits are not in the source; [0, 2.5 x hover] (hover ~ 246.6 rad/s), PARAMS.md.
        omega_min=0.0, omega_max=2.5 * 246.6, tau_m=0.0,
        name="labbadi",
        source="Labbadi & Cherkaoui, ISA Trans. 2020 / IEEE TAES 2021, as reimplemented publicly "
        "(PARAMS.md); referred to by the paper as [47]",
    ),
    "bouabdallah": QuadParams(
        m=0.65, l=0.23, Ix=7.5e-3, Iy=7.5e-3, Iz=1.3e-2, Jr=6e-5, Kp=3.13e-5, Cd=7.5e-7,
        Kx=5.56e-4, Ky=5.56e-4, Kz=6.35e-4, Kphi=5.56e-4, Ktheta=5.56e-4, Kpsi=6.35e-4,
        # Hover ~ 225.6 rad/s; limits chosen as [0, 2.5 x hover].
        omega_min=0.0, omega_max=2.5 * 225.6, tau_m=0.0,
        name="bouabdallah",
        source="S. Bouabdallah, Design and control of quadrotors, EPFL thesis 2007 (OS4)",
    ),
    "xu-ozguner": QuadParams(
        m=2.0, l=0.2, Ix=1.25, Iy=1.25, Iz=2.5, Jr=0.0, Kp=0.0, Cd=0.0,
        Kx=0.01, Ky=0.01, Kz=0.01, Kphi=0.012, Ktheta=0.012, Kpsi=0.012,
        name="xu-ozguner",
        source="R. Xu and U. Ozguner, Sliding mode control of a quadrotor helicopter, CDC 2006; "
        "no rotor data: ideal actuators only, J_r = 0",
    ),
}


def preset(name: str) -> QuadParams:
    """The named preset of PARAMS.md.

    Raises
    ------
    ValueError
        If the name is unknown; the message lists the known presets.
    """
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(
            f"vehicle.preset = {name!r}: expected one of {', '.join(sorted(PRESETS))}"
        ) from None


def apply_uncertainty(nominal: QuadParams, factors) -> QuadParams:
    """The true plant: the nominal parameters scaled per field (SPEC §10).

    Parameters
    ----------
    nominal : QuadParams
        Parameters the controllers know.
    factors : float or dict[str, float | ndarray]
        One factor (1 + Δ) for every field of :data:`UNCERTAIN_FIELDS`, or a factor per field
        (scalars or arrays of shape ``(B,)``); fields not named keep their nominal value.

    Examples
    --------
    >>> p = apply_uncertainty(preset("labbadi"), 1.4)
    >>> round(float(p.m), 3)
    1.036
    """
    if not isinstance(factors, dict):
        factors = {k: factors for k in UNCERTAIN_FIELDS}
    unknown = set(factors) - set(UNCERTAIN_FIELDS)
    if unknown:
        raise ValueError(
            f"uncertainty field {sorted(unknown)[0]!r}: expected one of {', '.join(UNCERTAIN_FIELDS)}"
        )
    changes = {k: getattr(nominal, k) * np.asarray(v, dtype=float) for k, v in factors.items()}
    return nominal.replace(**changes, name=f"{nominal.name} (perturbed)")


def sample_uncertainty(delta, batch: int, rng: np.random.Generator,
                       fields_: tuple[str, ...] = UNCERTAIN_FIELDS) -> dict[str, np.ndarray]:
    """Per-parameter factors drawn uniformly in ``[1 − Δ, 1 + Δ]`` (SPEC §10).

    Parameters
    ----------
    delta : float or dict of str to float
        Δ, in [0, 1): one for every field, or one per field (fields not named: 0).
    batch : int
        Number of vehicles.
    rng : numpy.random.Generator
        The source of the draws (pass a seeded one).
    fields_ : tuple of str
        Parameters to draw (default: :data:`UNCERTAIN_FIELDS`).

    Returns
    -------
    dict of str to ndarray
        Each field's factors, shape ``(batch,)``. The draw order is fixed (fields in order,
        then batch), so a seed determines the result.

    Examples
    --------
    >>> f = sample_uncertainty(0.4, 3, np.random.default_rng(0))
    >>> bool(np.all((f["m"] >= 0.6) & (f["m"] <= 1.4)))
    True
    """
    deltas = dict(delta) if isinstance(delta, dict) else dict.fromkeys(fields_, delta)
    for k in fields_:
        d = deltas.setdefault(k, 0.0)
        if not 0 <= d < 1:
            name = "uncertainty.delta" if not isinstance(delta, dict) else f"uncertainty.deltas.{k}"
            raise ValueError(f"{name} = {d!r}: expected a number in [0, 1)")
    return {k: rng.uniform(1 - deltas[k], 1 + deltas[k], size=batch) for k in fields_}
