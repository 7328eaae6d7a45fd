"""Vehicle-scaled gains (``gains = "auto"``): one rule for every controller (docs/actuators.md).

Step 1 — what the vehicle allows. From the nominal parameters the controller knows (mass m,
arm l, inertia I, rotor coefficients K_p, C_d, rotor limits, motor time constant τ_m), the
control step dt_c and the tilt limit:

- attitude bandwidth ω_att = min(1/(2 τ_m), 1/(10 dt_c), sqrt(½ α_max / θ_ref)), where
  α_max = 2 l K_p Δ / I_x is the roll acceleration a differential Δ = min(w_max − w_h,
  w_h − w_min) around hover gives (w in ω², w_h at hover) and θ_ref = 0.35 rad (20°): the
  motor lag costs at most 27° of phase at the crossover, the control rate 10 samples per
  rise, and a 20° attitude step uses at most half the rotors' differential authority;
- position bandwidth ω_pos = min(chosen bandwidth, ω_att / 4, sqrt(½ g tan(tilt_max) / 1 m)):
  the time-scale separation of at least 4 between the loops, and a 1 m step asking at most
  half the horizontal acceleration the tilt limit allows;
- altitude ω_z = min(2 ω_pos, ω_att / 2, sqrt(½ (T/W − 1) g / 1 m)) with T/W = 4 K_p w_max / (m g);
- yaw ω_ψ = min(ω_att / 2, sqrt(½ α_ψ / 0.5 rad)), α_ψ = 4 C_d Δ / I_z.

Step 2 — the same placement for every law: each channel's error dynamics get a double pole at
−ω of its loop (a triple pole for the PID, whose integrator is a third state):

- PD-like laws (SE3 per unit mass/inertia): k_p = ω², k_d = 2ω;
- FSMC, S = ė + λe + Λ D^σ e and Ṡ = −ηS: λ = η = ω, the fractional weight Λ = 0.1 ω^(1−σ)
  (a tenth of the proportional term at ω);
- NN-FISMC, S = ė + λe + Λ D^(σ−1) e and Ṡ = −ηS: the fractional integral is a third state;
  in the integer-order loop (σ → 0, Λ' = Λ ω^σ the integral weight with Λ's weight at ω,
  |Λ (jω)^(σ−1)| = Λ'/ω) (s + η)(s² + λs + Λ') = (s + ω)² (s + ω/4), the double pole and
  the integral pole at ω_att/4, which the separation keeps at or above ω_pos (RISE's
  integral pole too): η = ω, λ = 1.25ω, Λ = ω^(2−σ)/4. The earlier λ = η = ω,
  Λ = 0.1 ω^(2−σ) put the poles at −ω, −0.887ω, −0.113ω, the last below the position loop
  (−0.78 rad/s on the crazyflie against ω_pos = 1.74) and a slow tail of tilt error; the
  PID's triple pole (λ = 2ω, Λ = ω^(2−σ)) diverged on our plant's raw 1 m step
  (docs/actuators.md). Its proportional gain ηλ + Λ' is 1.5ω², so a 20° error asks 75 % of
  the authority the cap sizes at half (the earlier mapping 55 %);
  NN-FISMC also gets the nominal drift as feedforward (the model-based baselines all use it);
- PD surface of NN-PD-SMC (ρ̈ + (c + K) ρ̇ + cK ρ = 0): c = K = ω_pos;
- backstepping laws NN-BFTSMC and ABFTSMC, whose −ρ term adds 1 to the stiffness
  (ρ̈ + (c + K) ρ̇ + (1 + cK) ρ = 0): c = ω_pos − 1, K = ω_pos + 1 (c floored at 0.1 ω_pos
  below 1.11 rad/s, K = 2ω_pos − c); the earlier c = K = ω_pos left ζ = ω/√(ω² + 1) = 0.91
  at 2.21 rad/s and a 2.6 % overshoot on the raw 1 m step (docs/actuators.md);
- RISE: α1 = α2 = ω/3, k_s + 1 = 9ω/4: its linear closed loop s³ + k s² + k(α1 + α2) s +
  k α1 α2 is then (s + ω)² (s + ω/4), the double pole at −ω with the fastest integral pole
  real α1, α2 allow (an earlier mapping, α1 = ω, k = 2ω, α2 = ω/2, put the poles at −0.43ω
  and −0.78ω ± 1.31jω, and its higher crossover left 5° of phase margin to the crazyflie's
  72 ms motor lag: docs/actuators.md);
- PID: ω of each loop (triple pole, :func:`quadsmc.controllers.pid_gains`);
- ADRC (Gao's bandwidth parameterization): ω_c = ω of the loop, observer ω_o = 4 ω_c.
- INDI: ω of each channel (k_p = ω², k_d = 2ω on the incremental double integrator);
- L1-SE3: se3's gains; the L1 filters keep their defaults (SPEC §14.7).
- MPC, L1-MPC: SPEC §15.4's weights, fixed for comparability; the vehicle enters through
  the law's input (rotor speeds squared normalised by hover) and its rotor bounds
  (:mod:`quadsmc.controllers.mpc`). The L1 filters keep their defaults.
- geo-a: se3's gains, adaptation rates Γ = ω²/2 and weights c = ω/2 per channel (the
  adaptive pole near −ω/4); its projection bounds from the vehicle's tilt limit, thrust margin
  and rotor authority (:mod:`quadsmc.controllers.geo_a`).
- mpc-pos: q_pos = ω⁴, q_vel = 2ω² (r_acc = 1), the continuous LQR of the double integrator
  with the double pole at −ω, its disturbance observer at 4ω (ADRC's ratio); horizon and
  solver settings keep their defaults.

Each controller's class names its step-2 function (``auto_rule``, docs/controllers.md), and
:func:`quadsmc.controllers.gain_rule.auto_gains` applies it by name. Gains the rule does not
name (robust/switching terms, adaptation rates, boundary layers) keep the law's defaults. The rule needs rotor data: a vehicle without K_p, C_d or a finite ω_max
raises ``ValueError`` naming the field.

Examples
--------
>>> from quadsmc.model.vehicles import preset
>>> bw = loop_bandwidths(preset("labbadi").replace(tau_m=0.02), 1e-3)
>>> round(bw.att, 2), round(bw.pos, 2), bw.att >= 4 * bw.pos
(16.1, 2.21, True)
"""

from __future__ import annotations

import dataclasses

import numpy as np

from quadsmc.model.vehicles import QuadParams

__all__ = ["LoopBandwidths", "loop_bandwidths", "GAIN_MODES"]

#: Values of ``[controller] gains`` when it is a word: ``auto`` (this rule) or ``paper``
#: (the law's own defaults: the paper's for its pair, the shipped ones for the baselines).
GAIN_MODES = ("auto", "paper")

_THETA_REF = 0.35     # rad, the attitude step the authority limit is sized for
_PSI_REF = 0.5        # rad, the yaw step
_STEP = 1.0           # m, the position step
_SEPARATION = 4.0     # attitude loop at least 4x the position loop
_DEFAULT_BANDWIDTH = 2.5  # rad/s, position loop when the scenario names none


@dataclasses.dataclass(frozen=True)
class LoopBandwidths:
    """Closed-loop bandwidths (rad/s) of the rule and the limit that set each (``why``)."""

    pos: float
    z: float
    att: float
    psi: float
    why: dict

    def channels(self) -> list[float]:
        """``[ω_z, ω_att, ω_att, ω_ψ]`` over the attitude channels ``[z, φ, θ, ψ]``."""
        return [self.z, self.att, self.att, self.psi]


def _scalar(p: QuadParams, name: str) -> float:
    v = np.asarray(getattr(p, name), float)
    return float(v.ravel()[0])


def loop_bandwidths(p: QuadParams, dt_c: float, tilt_max: float = float(np.deg2rad(45.0)),
                    bandwidth: float | None = None) -> LoopBandwidths:
    """Step 1 of the rule (module docstring): the loops' bandwidths for vehicle ``p``.

    Parameters
    ----------
    p : QuadParams
        Nominal parameters, with rotor data.
    dt_c : float
        Control step, s.
    tilt_max : float
        Tilt limit, rad.
    bandwidth : float, optional
        The chosen position bandwidth, rad/s (default 2.5); lowered when the vehicle cannot.

    Raises
    ------
    ValueError
        The vehicle has no rotor data or limits (names the field), or ``bandwidth`` ≤ 0.
    """
    if not p.has_rotors:
        raise ValueError(f"controller.gains = 'auto': vehicle {p.name!r} has no rotor data "
                         "(vehicle.Kp, vehicle.Cd); expected a vehicle with rotor limits")
    if not np.isfinite(_scalar(p, "omega_max")):
        raise ValueError(f"controller.gains = 'auto': vehicle.omega_max = inf for {p.name!r}; "
                         "expected a finite rotor speed limit")
    if bandwidth is not None and not (np.isfinite(bandwidth) and bandwidth > 0):
        raise ValueError(f"controller.bandwidth = {bandwidth!r}: expected a number > 0 (rad/s)")
    m, g, l = _scalar(p, "m"), _scalar(p, "g"), _scalar(p, "l")
    Kp, Cd = _scalar(p, "Kp"), _scalar(p, "Cd")
    w_min, w_max = _scalar(p, "omega_min") ** 2, _scalar(p, "omega_max") ** 2
    w_h = m * g / (4 * Kp)
    delta = max(min(w_max - w_h, w_h - w_min), 0.0)
    tw = 4 * Kp * w_max / (m * g)
    if tw <= 1.0:
        raise ValueError(f"controller.gains = 'auto': vehicle {p.name!r} has thrust-to-weight "
                         f"{tw:.2f}; expected > 1 (vehicle.omega_max)")
    alpha = 2 * l * Kp * delta / _scalar(p, "Ix")
    alpha_psi = 4 * Cd * delta / _scalar(p, "Iz")
    tau = _scalar(p, "tau_m")
    att_caps = {"motor lag 1/(2 tau_m)": 1 / (2 * tau) if tau > 0 else np.inf,
                "control rate 1/(10 dt_c)": 1 / (10 * dt_c),
                "rotor authority": np.sqrt(0.5 * alpha / _THETA_REF)}
    att_why = min(att_caps, key=att_caps.get)
    att = att_caps[att_why]
    pos_caps = {"chosen bandwidth": _DEFAULT_BANDWIDTH if bandwidth is None else float(bandwidth),
                "separation att/4": att / _SEPARATION,
                "tilt limit": np.sqrt(0.5 * g * np.tan(tilt_max) / _STEP)}
    pos_why = min(pos_caps, key=pos_caps.get)
    pos = pos_caps[pos_why]
    z_caps = {"2x position": 2 * pos, "att/2": att / 2,
              "thrust margin": np.sqrt(0.5 * (tw - 1) * g / _STEP)}
    z_why = min(z_caps, key=z_caps.get)
    psi_caps = {"att/2": att / 2, "yaw authority": np.sqrt(0.5 * alpha_psi / _PSI_REF)}
    psi_why = min(psi_caps, key=psi_caps.get)
    return LoopBandwidths(pos=float(pos), z=float(z_caps[z_why]), att=float(att),
                          psi=float(psi_caps[psi_why]),
                          why={"pos": pos_why, "z": z_why, "att": att_why, "psi": psi_why})


def _fractional_weight(omega, exponent):
    return [0.1 * w ** exponent for w in omega]


def _nn_fismc(bw, sigma=0.2):
    """NN-FISMC: (s + ω)² (s + ω/4) in the integer-order loop (module docstring)."""
    w = bw.channels()
    return {"lam": [1.25 * x for x in w], "eta": w, "Lam": [0.25 * x ** (2 - sigma) for x in w],
            "feedforward": "nominal"}


def _fsmc(bw, sigma=0.2):
    w = bw.channels()
    return {"lam": w, "eta": w, "Lam": _fractional_weight(w, 1 - sigma)}


def _rise(bw):
    """RISE's closed loop is ``s³ + k s² + k(α1 + α2) s + k α1 α2`` (k = k_s + 1, ideal
    cancellation): a double pole at −ω and the integral's pole at −rω needs real α1, α2,
    i.e. r ≤ 1/4; r = 1/4 (the fastest integral action) gives α1 = α2 = ω/3, k = 9ω/4."""
    w = bw.channels()
    return {"alpha1": [x / 3 for x in w], "ks": [max(2.25 * x - 1, 0.1) for x in w],
            "alpha2": [x / 3 for x in w]}


def _se3(bw):
    kx = [bw.pos ** 2, bw.pos ** 2, bw.z ** 2]
    kR = [bw.att ** 2, bw.att ** 2, bw.psi ** 2]
    return {"kx": kx, "kv": [2 * np.sqrt(k) for k in kx], "kR": kR,
            "kOmega": [2 * np.sqrt(k) for k in kR]}


def _geo_a(bw):
    """geo-a: se3's gains; per axis Γ = ω²/2 and c = ω/2 put the loop
    e⃛ + 2ω ë + (ω² + Γ) ė + Γ c e = 0 at −0.23ω and −0.89ω ± 0.56jω (c < ω, the paper's
    condition); the bounds come from the vehicle in the law itself."""
    out = _se3(bw)
    out.update({"gamma_x": [k / 2 for k in out["kx"]], "c1": [np.sqrt(k) / 2 for k in out["kx"]],
                "gamma_R": [k / 2 for k in out["kR"]], "c2": [np.sqrt(k) / 2 for k in out["kR"]]})
    return out


def _surface(bw):
    """NN-PD-SMC: ρ̈ + (c + K) ρ̇ + cK ρ = 0, a double pole at −ω for c = K = ω."""
    return {"c": bw.pos, "K": bw.pos}


def _backstepping(bw):
    """NN-BFTSMC, ABFTSMC: the backstepping's −ρ term (SPEC §8) makes the linear loop
    ρ̈ + (c + K) ρ̇ + (1 + cK) ρ = 0; c + K = 2ω and 1 + cK = ω² give the double pole at −ω:
    c = ω − 1, K = ω + 1 (the surface takes the slower root, the reaching law the faster).
    Below ω = 1.11 rad/s that would leave c ≤ 0.1 ω; c is floored there and K = 2ω − c."""
    c = max(bw.pos - 1.0, 0.1 * bw.pos)
    return {"c": c, "K": 2.0 * bw.pos - c}


def _adrc(w):
    """ADRC's bandwidth parametrization (SPEC §14.4): controller at ω, observer at 4ω."""
    w = np.atleast_1d(np.asarray(w, float))
    out = {"omega_c": w.tolist(), "omega_o": (4 * w).tolist()}
    return {k: v[0] if len(v) == 1 else v for k, v in out.items()}


def _pid_position(bw):
    """PID position half: ω_pos on x and y (triple pole, :func:`quadsmc.controllers.pid_gains`)."""
    return {"omega": bw.pos}


def _channels(bw):
    """PID attitude half and INDI: ω of each channel of ``[z, φ, θ, ψ]``."""
    return {"omega": bw.channels()}


def _pid(bw):
    """Whole-vehicle PID (and the base of learned-pid): each half's rule."""
    return {"position": _pid_position(bw), "attitude": _channels(bw)}


def _adrc_attitude(bw):
    return _adrc(bw.channels())


def _adrc_position(bw):
    return _adrc(bw.pos)


def _fixed_weights(bw):
    """MPC, L1-MPC: SPEC §15.4's weights, fixed for comparability (no gain from ``bw``)."""
    return {}


def _mpc_position(bw):
    """mpc-pos: the LQR weights of the double integrator's double pole at −ω, observer at 4ω."""
    return {"q_pos": bw.pos ** 4, "q_vel": 2 * bw.pos ** 2, "omega_d": 4 * bw.pos}
