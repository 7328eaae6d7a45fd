"""Rotor-feasible allocation (SPEC §14.1): closed forms, priority order, limits (hypothesis),
the priorities solved as linear programs, continuity across the feasibility boundary."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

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


def test_yaw_that_brings_a_command_inside_does_not_make_the_thrust_jump():
    """Thrust and pitch alone put rotor 3 above ω_max, the commanded yaw brings it back to the
    limit exactly (w/ω_max² = 0.8 + 0.3 − 0.1). Inside, the command passes; just outside, the
    yaw is already all applied, so the offset gives way by what u3 added, b·h (closed form).
    SPEC's step 2 with the yaw left out would set the offset to 1 − 0.3: 87.5 % of u1."""
    a, b, c = G[0][0, 0], G[0][2, 2], -G[0][2, 3]
    u = np.array([[0.8 * W_MAX / a, 0.0, 0.3 * W_MAX / b, 0.1 * W_MAX / c]])
    h = 1e-6 * u[0, 2]
    inside, outside = u - [0, 0, h, 0], u + [0, 0, h, 0]
    ua_in, ua_out = allocate(inside, G, M, 0.0, W_MAX)[1], allocate(outside, G, M, 0.0, W_MAX)[1]
    assert np.allclose(ua_in, inside, rtol=1e-12, atol=1e-12)
    assert np.allclose(ua_out, u + [-b * h / a, 0.0, h, 0.0], rtol=1e-9, atol=1e-12)
    spec = _spec_step_two_without_yaw(outside[0], G[0], M[0], 0.0, W_MAX)
    assert spec[0] / u[0, 0] == pytest.approx(0.7 / 0.8, rel=1e-5)


def _x_matrices(Kp=3e-5, Cd=4e-7):
    """An X layout (rotors at 45°, yaw signs alternating), independent of plus_matrices."""
    k = Kp / np.sqrt(2.0)
    Mx = np.array([[Kp, Kp, Kp, Kp], [k, -k, -k, k], [-k, -k, k, k], [Cd, -Cd, Cd, -Cd]])
    return np.linalg.inv(Mx)[None], Mx[None]


def _priorities_by_linear_programs(u, g, w_min, w_max):
    """SPEC §14.1's priorities as three linear programs over (f, s, k) in w/w_max, with the
    yaw share k ∈ [0, 1] free in every one: the largest roll/pitch scale f ∈ [0, 1] for which
    some offset s and share k fit; the s closest to the commanded offset at that f; the
    largest k at that s. Returns w."""
    rp, yw = (g[:, 1] * u[1] + g[:, 2] * u[2]) / w_max, g[:, 3] * u[3] / w_max
    lo, hi, s0 = w_min / w_max, 1.0, g[0, 0] * u[0] / w_max

    def rows():  # lo ≤ s + f rp + k yw ≤ hi, as A x ≤ b over x = (f, s, k, e)
        A = np.column_stack([rp, np.ones(4), yw, np.zeros(4)])
        return np.vstack([A, -A]), np.concatenate([np.full(4, hi), np.full(4, -lo)])

    def solve(c, bounds, extra=None):
        A, b = rows()
        if extra is not None:
            A, b = np.vstack([A, extra[0]]), np.concatenate([b, extra[1]])
        r = linprog(c, A_ub=A, b_ub=b, bounds=bounds, method="highs")
        assert r.status == 0, r.message
        return r.x

    free, unit = (None, None), (0.0, 1.0)
    f = solve([-1, 0, 0, 0], [unit, free, unit, (0, 0)])[0]
    e_rows = (np.array([[0, 1, 0, -1], [0, -1, 0, -1]]), np.array([s0, -s0]))
    s = solve([0, 0, 0, 1], [(f, f), free, unit, (0, None)], e_rows)[1]
    k = solve([0, 0, -1, 0], [(f, f), (s, s), unit, (0, 0)])[2]
    return (s + f * rp + k * yw) * w_max


LAYOUTS = {"plus": (G, M), "x": _x_matrices(P.Kp, P.Cd)}


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(sorted(LAYOUTS)), st.tuples(st.floats(-0.5, 1.5), st.floats(-1, 1),
       st.floats(-1, 1), st.floats(-1, 1)), st.floats(0.0, 0.5))
def test_kernel_is_the_priorities_solved_as_linear_programs(layout, frac, lo_frac):
    """Commands drawn in units of what one rotor pair can do (thrust 4 K_p ω_max², roll and
    pitch K_p ω_max², yaw 2 C_d ω_max²), so that every priority step is exercised."""
    g, m = LAYOUTS[layout]
    w_min = (lo_frac * P.omega_max) ** 2
    scale = np.array([4 * P.Kp, P.Kp, P.Kp, 2 * P.Cd]) * W_MAX
    u = np.array(frac) * scale
    w = allocate(u[None], g, m, w_min, W_MAX)[0][0]
    assert np.allclose(w, _priorities_by_linear_programs(u, g[0], w_min, W_MAX),
                       rtol=0, atol=1e-6 * W_MAX)


def _boundary_command(g, base, d, w_min, w_max):
    """The command base + λ d at which the request G u first leaves [w_min, w_max]."""
    wb, wd = g @ base, g @ d
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.where(wd > 0, (w_max - wb) / wd, np.where(wd < 0, (w_min - wb) / wd, np.inf))
    return base + lam.min() * d


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(LAYOUTS)),
       st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda d: max(map(abs, d)) > 0.1),
       st.tuples(*[st.floats(-1, 1)] * 4), st.floats(0.0, 0.3), st.booleans())
def test_continuous_across_the_feasibility_boundary(layout, direction, nudge, lo_frac, at_edge):
    """A command on the boundary of the feasible set (found along a random direction from
    hover, closed form) or anywhere, moved by 10⁻⁶ of the command range: the applied squared
    speeds move by at most a few times what the request moved (the law is piecewise linear),
    never by a jump."""
    g, m = LAYOUTS[layout]
    w_min = (lo_frac * P.omega_max) ** 2
    scale = np.array([4 * P.Kp, P.Kp, P.Kp, 2 * P.Cd]) * W_MAX
    d = np.array(direction) * scale
    hover = np.array([HOVER, 0.0, 0.0, 0.0])
    u = _boundary_command(g[0], hover, d, w_min, W_MAX) if at_edge else hover + d
    du = 1e-6 * np.array(nudge) * scale
    w_a = allocate((u - du)[None], g, m, w_min, W_MAX)[0][0]
    w_b = allocate((u + du)[None], g, m, w_min, W_MAX)[0][0]
    moved = np.abs(g[0] @ (2 * du)).max()
    assert np.abs(w_b - w_a).max() <= 10 * moved + 1e-9 * W_MAX


def _spec_step_two_without_yaw(u, g, m, w_min, w_max):
    """SPEC §14.1 as written (for every command): offset fitted with the yaw part left out."""
    rp, yw = g[:, 1] * u[1] + g[:, 2] * u[2], g[:, 3] * u[3]
    if np.ptp(rp) > w_max - w_min:
        rp = rp * (w_max - w_min) / np.ptp(rp)
    s = np.clip(g[0, 0] * u[0], w_min - rp.min(), w_max - rp.max())
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(yw > 0, (w_max - s - rp) / yw, np.where(yw < 0, (w_min - s - rp) / yw,
                                                                  np.inf))
    return m @ (s + rp + max(min(1.0, room.min()), 0.0) * yw)


@settings(max_examples=300, deadline=None)
@given(cmd)
def test_thrust_error_never_above_spec_as_written_and_tilt_the_same(u):
    """Letting the commanded yaw make room first only trades yaw for thrust."""
    u = np.array(u)
    ours = allocate(u[None], G, M, 0.0, W_MAX)[1][0]
    spec = _spec_step_two_without_yaw(u, G[0], M[0], 0.0, W_MAX)
    assert abs(ours[0] - u[0]) <= abs(spec[0] - u[0]) + 1e-9 * HOVER
    assert np.allclose(ours[1:3], spec[1:3], rtol=1e-9, atol=1e-9)


def test_asymmetric_matrices_are_refused():
    bad = G.copy()
    bad[0, 0, 3] *= 2.0
    with pytest.raises(ValueError, match="G = .*symmetric quadrotor"):
        allocate(np.zeros((1, 4)), bad, M, 0.0, W_MAX)
