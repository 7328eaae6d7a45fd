"""Rotor-feasible allocation (SPEC §14.1): closed forms, priority order, limits (hypothesis)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadsmc.model.allocation import allocate, plus_matrices
from quadsmc.model.vehicles import preset

P = preset("labbadi")
G, M = plus_matrices(P.Kp, P.Cd)
W_MAX = P.omega_max ** 2
HOVER = P.m * P.g


def test_matrices_are_inverse_and_match_spec_mixer():
    from quadsmc.model.plant import mix, unmix
    assert np.allclose(M[0] @ G[0], np.eye(4))
    w = np.array([[1e4, 2e4, 3e4, 4e4]])
    assert np.allclose(M[0] @ w[0], mix(w, P)[0])
    assert np.allclose(G[0] @ mix(w, P)[0], unmix(mix(w, P), P)[0])


def test_feasible_command_is_unchanged():
    u = np.array([[HOVER, 0.3, -0.2, 0.01]])
    w, ua, sat = allocate(u, G, M, 0.0, W_MAX)
    assert np.allclose(ua, u, rtol=1e-12, atol=1e-12) and not sat.any()


def test_yaw_is_given_up_first_thrust_and_tilt_kept():
    """A yaw moment beyond what hover leaves: thrust and roll/pitch exact, yaw cut to the
    closed-form largest feasible fraction (all four rotors at a limit pair)."""
    u4_max = 4 * P.Cd * HOVER / (4 * P.Kp)  # ω² of rotors 1, 3 reaches 0 at this yaw
    u = np.array([[HOVER, 0.0, 0.0, 3 * u4_max]])
    _, ua, sat = allocate(u, G, M, 0.0, W_MAX)
    assert ua[0, 0] == pytest.approx(HOVER) and abs(ua[0, 1]) < 1e-12 and abs(ua[0, 2]) < 1e-12
    assert ua[0, 3] == pytest.approx(u4_max)
    assert sat[0].tolist() == [True, False, True, False]


def test_thrust_is_given_up_before_tilt():
    """Negative thrust with a roll moment: roll kept exactly, thrust raised to the least
    that keeps every rotor at or above ω_min (closed form: the low rotor sits at 0)."""
    u2 = 2.0
    u = np.array([[-5.0, u2, 0.0, 0.0]])
    w, ua, _ = allocate(u, G, M, 0.0, W_MAX)
    assert ua[0, 1] == pytest.approx(u2)
    # rotor 4 (right) at 0, rotor 2 at u2/Kp, rotors 1, 3 at the offset u2/(2Kp)
    assert ua[0, 0] == pytest.approx(2 * u2) and w[0, 3] == pytest.approx(0.0, abs=1e-6)


def test_tilt_too_big_is_scaled_with_direction_kept():
    u = np.array([[HOVER, 50.0, 30.0, 0.0]])
    _, ua, sat = allocate(u, G, M, 0.0, W_MAX)
    assert sat.any()
    assert ua[0, 2] / ua[0, 1] == pytest.approx(30.0 / 50.0)
    assert ua[0, 1] < 50.0


def test_clip_mode_is_the_old_per_rotor_clip():
    u = np.array([[-5.0, 2.0, 0.0, 0.0]])
    w, ua, _ = allocate(u, G, M, 0.0, W_MAX, mode="clip")
    assert np.array_equal(w, np.clip(G[0] @ u[0], 0.0, W_MAX)[None])


@pytest.mark.parametrize("kw, field", [({"mode": "best"}, "allocation"),
                                       ({"w_min": 5.0, "w_max": 1.0}, "w_min")])
def test_bad_input_names_the_field(kw, field):
    args = dict(w_min=0.0, w_max=W_MAX, mode="priority") | kw
    with pytest.raises(ValueError, match=field):
        allocate(np.zeros((1, 4)), G, M, args["w_min"], args["w_max"], args["mode"])


cmd = st.tuples(st.floats(-20, 60), st.floats(-30, 30), st.floats(-30, 30), st.floats(-2, 2))


@settings(max_examples=300, deadline=None)
@given(cmd, st.floats(0.0, 0.5))
def test_always_within_limits_and_priorities_kept_when_feasible(u, lo_frac):
    u = np.array([u])
    w_min = (lo_frac * P.omega_max) ** 2
    w, ua, sat = allocate(u, G, M, w_min, W_MAX)
    tol = 1e-9 * W_MAX
    assert np.all(w >= w_min - tol) and np.all(w <= W_MAX + tol)
    assert np.allclose(ua[0], M[0] @ w[0])
    req = G[0] @ u[0]
    rp = req - G[0][:, 0] * u[0, 0] - G[0][:, 3] * u[0, 3]
    rp_fits = rp.max() - rp.min() <= W_MAX - w_min
    if rp_fits:  # roll/pitch kept whenever they fit
        assert np.allclose(ua[0, 1:3], u[0, 1:3], rtol=1e-9, atol=1e-9)
        s = G[0][0, 0] * u[0, 0]
        if w_min - rp.min() <= s <= W_MAX - rp.max():  # thrust kept whenever it fits with them
            assert ua[0, 0] == pytest.approx(u[0, 0], rel=1e-9, abs=1e-9)
    if not sat.any():
        assert np.allclose(ua[0], u[0], rtol=1e-9, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(cmd, st.floats(1.0, 3.0))
def test_yaw_monotone_in_demand(u, factor):
    """More yaw demanded never yields less |yaw| applied (same thrust and tilt)."""
    u = np.array([u])
    u2 = u.copy()
    u2[0, 3] *= factor
    a = allocate(u, G, M, 0.0, W_MAX)[1]
    b = allocate(u2, G, M, 0.0, W_MAX)[1]
    assert abs(b[0, 3]) >= abs(a[0, 3]) - 1e-9 * (1 + abs(a[0, 3]))
