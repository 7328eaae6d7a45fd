"""Adaptive geometric control (Goodarzi, Lee & Lee 2015): the estimates against the constant
disturbances they must converge to, the projection against its ball, se3 when switched off."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from quadsmc import load_scenario, simulate
from quadsmc.controllers import make_controller
from quadsmc.controllers.geo_a import project_ball
from quadsmc.controllers.se3 import euler_rate_matrix
from quadsmc.model.vehicles import preset
from quadsmc.scenario.files import scenario_from_dict

# Faster than the defaults so that the adaptive pole (−0.23 ω) settles within the run:
# ω = 4 on x, y, z, ω = 15 on the attitude, the auto rule's Γ = ω²/2, c = ω/2.
FAST = {"kx": 16.0, "kv": 8.0, "gamma_x": 8.0, "c1": 2.0,
        "kR": 225.0, "kOmega": 30.0, "gamma_R": 112.5, "c2": 7.5}


def _hover(dist, duration, gains):
    d = load_scenario("hover").to_dict()
    d["include"] = []
    d["simulation"].update(duration=duration, dt=1e-3)
    d["disturbance"] = {k: str(v) for k, v in dist.items()}
    d["initial"] = {"state": [0.0, 0.0, 1.0] + [0.0] * 9}
    d["controller"] = {"name": "geo-a", "gains": gains}
    return scenario_from_dict(d)


def test_constant_disturbance_is_estimated_and_the_position_error_vanishes():
    """Constant accelerations d on x, y, z and on the Euler angles: θ̂_x → d (the law's
    equilibrium F_d = −m0 (a0 + θ̂_x) at e = 0 is exactly the disturbed hover), θ̂_R → the
    body-frame W(η) d_η at the held attitude, and e_x → 0 (se3 alone keeps d/k_x)."""
    d_pos = np.array([0.8, -0.5, -1.0])
    d_att = np.array([4.0, -3.0, 1.0])
    dist = dict(zip(("x", "y", "z", "phi", "theta", "psi"), [*d_pos, *d_att]))
    res = simulate(_hover(dist, 16.0, FAST), log_signals=True)
    sig = res.signals
    assert np.allclose(sig["theta_x"][0, -1], d_pos, atol=2e-3)
    eta = res.x[0, -1, 3:6]
    W = euler_rate_matrix(eta[0], eta[1])
    assert np.allclose(sig["theta_R"][0, -1], W @ d_att, atol=2e-2)
    err = res.x[0, -1, :3] - res.ref.r[-1, :3]
    assert np.abs(err).max() < 1e-3
    se3_gains = {k: FAST[k] for k in ("kx", "kv", "kR", "kOmega")}
    se3 = simulate(_hover(dist, 16.0, FAST), make_controller("se3", preset("labbadi"), 1e-3,
                                                             gains=se3_gains), log_signals=False)
    se3_err = se3.x[0, -1, :3] - se3.ref.r[-1, :3]
    assert np.abs(se3_err).max() > 100 * np.abs(err).max()


def test_projection_keeps_the_estimate_in_its_ball_in_flight():
    """A disturbance three times the bound: θ̂_x stays in ‖θ̂_x‖ ≤ B_x at every step and
    ends on the boundary in the disturbance's direction (the bound is what it can learn)."""
    gains = {**FAST, "bound_x": 0.5}
    d = np.array([1.2, 0.0, -0.9])
    res = simulate(_hover(dict(zip("xyz", d)), 12.0, gains), log_signals=True)
    th = res.signals["theta_x"][0]
    assert np.linalg.norm(th, axis=1).max() <= 0.5 * (1 + 1e-12)
    assert np.allclose(th[-1], 0.5 * d / np.linalg.norm(d), atol=5e-3)
    assert res.signals["proj_x"][0, -1]


@settings(max_examples=60, deadline=None)
@given(arrays(float, (40, 3), elements=st.floats(-1e3, 1e3)),
       arrays(float, 3, elements=st.floats(0.0, 50.0)), st.floats(1e-3, 10.0),
       st.floats(1e-4, 0.05))
def test_projection_stays_in_the_ball_and_is_the_euler_step_inside(drives, gamma, bound, dt):
    """Over random drives, rates, bounds and steps: ‖θ̂‖ ≤ B after every step; a step that
    starts and ends inside the ball is θ̂ + T Γ y, untouched."""
    th = np.zeros((1, 3))
    for y in drives:
        before = th.copy()
        th, acted = project_ball(th, y[None], gamma, bound, dt)
        assert np.linalg.norm(th) <= bound * (1 + 1e-12)
        free = before[0] + dt * (gamma * y)
        if np.linalg.norm(before) < bound and np.linalg.norm(free) <= bound:
            assert not acted[0]
            assert np.array_equal(th[0], free)


def test_on_the_boundary_an_inward_drive_is_unprojected_and_an_outward_one_is_tangent():
    """Proj_B(y) = y when θ̂ᵀy ≤ 0; otherwise y less its component along θ̂ (then the
    radial scaling of the discrete step: ‖θ̂‖ = B exactly)."""
    th0 = np.array([[0.0, 2.0, 0.0]])
    inward, acted = project_ball(th0, [[1.0, -1.0, 0.5]], [1.0, 1.0, 1.0], 2.0, 0.1)
    assert np.allclose(inward, [[0.1, 1.9, 0.05]]) and not acted[0]
    out, acted = project_ball(th0, [[1.0, 3.0, 0.0]], [1.0, 1.0, 1.0], 2.0, 0.1)
    tangent = np.array([0.1, 2.0, 0.0])
    assert acted[0] and np.allclose(out[0], 2.0 * tangent / np.linalg.norm(tangent))


def test_no_adaptation_is_se3_bit_for_bit():
    """Γ = 0: the estimates stay 0 and geo-a's commands are se3's, to the bit."""
    d = load_scenario("paper-rotors").to_dict()
    d["simulation"]["duration"] = 2.0
    sc = scenario_from_dict(d)
    dt_c = sc.simulation.dt * sc.simulation.control_every
    gains = {"gamma_x": 0.0, "gamma_R": 0.0}
    a = simulate(sc, make_controller("geo-a", sc.nominal_params(), dt_c, gains=gains),
                 log_signals=False)
    b = simulate(sc, make_controller("se3", sc.nominal_params(), dt_c), log_signals=False)
    assert np.array_equal(a.u_cmd, b.u_cmd)


@pytest.mark.parametrize("field, value", [("gamma_x", -1.0), ("c2", [1.0, -2.0, 1.0]),
                                          ("bound_x", 0.0), ("bound_R", "big")])
def test_bad_adaptation_gains_are_named(field, value):
    with pytest.raises(ValueError, match=field):
        make_controller("geo-a", preset("labbadi"), 1e-3, gains={field: value})
