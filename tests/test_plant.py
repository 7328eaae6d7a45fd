"""The plant against closed forms, equilibria, symmetries and the integrator's order."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadsmc.model.integrators import METHODS, RK4, rk_step
from quadsmc.model.plant import Actuators, mix, quad_rhs, rotor_spin, subsystem_terms, unmix
from quadsmc.model.vehicles import PRESETS, QuadParams, apply_uncertainty, preset

P = preset("labbadi")


def integrate(p, x0, u, T, h, delta=None, omega_r=0.0, tableau=RK4):
    x = np.array(x0, float).reshape(1, 12)
    u = np.asarray(u, float).reshape(1, 4)
    d = np.zeros((1, 6)) if delta is None else np.asarray(delta, float).reshape(1, 6)
    om = np.full(1, omega_r)
    f = lambda t, y: quad_rhs(t, y, u, om, d, p)  # noqa: E731
    for k in range(int(round(T / h))):
        x = rk_step(f, k * h, x, h, tableau)
    return x[0]


def test_tableau_invariants():
    for tab in METHODS.values():
        A = np.array(tab.A, float)
        assert np.isclose(sum(tab.b), 1.0)
        assert np.allclose(A.sum(axis=1), tab.c)
        assert np.allclose(np.triu(A), 0.0)


def test_free_fall_matches_closed_form():
    p = P.replace(Kz=0.0)
    T = 1.5
    x = integrate(p, np.zeros(12), [0, 0, 0, 0], T, 1e-2)
    assert x[2] == pytest.approx(-0.5 * p.g * T**2, rel=1e-12)
    assert x[8] == pytest.approx(-p.g * T, rel=1e-12)


def test_free_fall_with_linear_drag():
    p = P.replace(Kz=0.3)
    k, T = p.Kz / p.m, 2.0
    x = integrate(p, np.zeros(12), [0, 0, 0, 0], T, 1e-3)
    vt = p.g / k  # terminal speed
    assert x[8] == pytest.approx(-vt * (1 - np.exp(-k * T)), rel=1e-9)
    assert x[2] == pytest.approx(-vt * T + vt / k * (1 - np.exp(-k * T)), rel=1e-9)


def test_horizontal_drag_decay():
    p = P.replace(Kx=0.2, Ky=0.1)
    x0 = np.zeros(12)
    x0[6], x0[7] = 3.0, -2.0
    T = 1.0
    x = integrate(p, x0, [0, 0, 0, 0], T, 1e-3)
    assert x[6] == pytest.approx(3.0 * np.exp(-p.Kx / p.m * T), rel=1e-10)
    assert x[7] == pytest.approx(-2.0 * np.exp(-p.Ky / p.m * T), rel=1e-10)
    assert x[0] == pytest.approx(3.0 * p.m / p.Kx * (1 - np.exp(-p.Kx / p.m * T)), rel=1e-10)


def test_rotational_quadratic_drag_decay():
    # φ̈ = −K φ̇|φ̇|/I  ⇒  φ̇(t) = w0 / (1 + K w0 t / I)
    p = P.replace(Kphi=0.01)
    x0 = np.zeros(12)
    x0[9] = 4.0
    x = integrate(p, x0, [0, 0, 0, 0], 0.5, 1e-4)
    a = p.Kphi / p.Ix
    assert x[9] == pytest.approx(4.0 / (1 + a * 4.0 * 0.5), rel=1e-8)


@pytest.mark.parametrize("name", ["labbadi", "bouabdallah", "xu-ozguner"])
def test_hover_is_an_equilibrium(name):
    p = PRESETS[name]
    x = np.zeros((3, 12))
    x[:, 0:3] = np.random.default_rng(0).normal(size=(3, 3))
    x[:, 5] = [0.0, 1.0, -2.0]  # yaw does not matter at hover
    u = np.tile([p.m * p.g, 0, 0, 0], (3, 1))
    assert np.abs(quad_rhs(0, x, u, np.zeros(3), np.zeros((3, 6)), p)).max() < 1e-12


def test_rk4_is_fourth_order():
    rng = np.random.default_rng(1)
    x0 = np.concatenate([rng.normal(size=3), rng.normal(scale=0.2, size=3),
                         rng.normal(size=3), rng.normal(scale=0.5, size=3)])
    u = [P.m * P.g * 1.1, 0.01, -0.02, 0.001]
    T = 0.4
    # φ̇|φ̇| is only C¹ where a rate crosses zero, which caps the order there: smooth model here.
    p = P.replace(Kphi=0.0, Ktheta=0.0, Kpsi=0.0)
    ref = integrate(p, x0, u, T, 1e-4, omega_r=50.0)
    errs = [np.abs(integrate(p, x0, u, T, h, omega_r=50.0) - ref).max() for h in (0.04, 0.02, 0.01)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.7), orders
    heun = [np.abs(integrate(p, x0, u, T, h, omega_r=50.0, tableau=METHODS["heun"]) - ref).max()
            for h in (0.02, 0.01)]
    assert 1.7 < np.log2(heun[0] / heun[1]) < 2.3


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=4, max_size=4))
def test_mixer_round_trip(u):
    u = np.array([u])
    assert np.allclose(mix(unmix(u, P), P), u, atol=1e-12)


def test_mixer_signs_and_geometry():
    w2 = np.diag([1.0, 1.0, 1.0, 1.0]) * 1e4  # one rotor at a time
    u = mix(w2, P)
    # rotor 2 (left, +y) lifts the left side: positive roll moment; rotor 4 the opposite
    assert u[1, 1] > 0 and u[3, 1] < 0 and u[0, 1] == 0 and u[2, 1] == 0
    # rotor 3 (rear, −x) lifts the rear: positive pitch moment about +y; rotor 1 the opposite
    assert u[2, 2] > 0 and u[0, 2] < 0
    # CCW rotors 1 and 3 push the body clockwise (negative yaw), CW rotors 2 and 4 the reverse
    assert u[0, 3] < 0 and u[2, 3] < 0 and u[1, 3] > 0 and u[3, 3] > 0
    assert rotor_spin(np.array([[1.0, 0, 0, 0]]))[0] == 1.0  # CCW spin is +z
    assert rotor_spin(np.array([[0, 1.0, 0, 0]]))[0] == -1.0


@pytest.mark.parametrize("axis,idx", [(1, 9), (2, 10), (3, 11)])
def test_positive_moment_gives_positive_angular_acceleration(axis, idx):
    u = np.zeros((1, 4))
    u[0, 0] = P.m * P.g
    u[0, axis] = 0.01
    d = quad_rhs(0, np.zeros((1, 12)), u, np.zeros(1), np.zeros((1, 6)), P)
    assert d[0, idx] > 0
    assert np.count_nonzero(np.abs(d[0, 9:]) > 1e-15) == 1


def test_positive_pitch_accelerates_forward_and_roll_to_minus_y():
    x = np.zeros((2, 12))
    x[0, 4] = 0.1  # pitch
    x[1, 3] = 0.1  # roll
    u = np.tile([P.m * P.g, 0, 0, 0], (2, 1))
    d = quad_rhs(0, x, u, np.zeros(2), np.zeros((2, 6)), P)
    assert d[0, 6] > 0 and abs(d[0, 7]) < 1e-15
    assert d[1, 7] < 0 and abs(d[1, 6]) < 1e-15


finite = st.floats(-2, 2, allow_nan=False)


@settings(max_examples=100, deadline=None)
@given(st.lists(finite, min_size=12, max_size=12), st.lists(finite, min_size=4, max_size=4),
       st.lists(finite, min_size=6, max_size=6), st.floats(-300, 300))
def test_mirror_symmetry_through_xz_plane(x, u, d, om):
    """Reflecting y → −y maps solutions to solutions: (y, φ, ψ) flip, u2, u4, Ω_r flip."""
    x, u, d = np.array([x]), np.array([u]), np.array([d])
    u[0, 0] = abs(u[0, 0]) * 10
    S = np.diag([1, -1, 1, -1, 1, -1, 1, -1, 1, -1, 1, -1.0])
    Su = np.diag([1, -1, 1, -1.0])
    Sd = np.diag([1, -1, 1, -1, 1, -1.0])
    p = P.replace(Jr=1e-3)
    lhs = quad_rhs(0, x @ S, u @ Su, -np.array([om]), d @ Sd, p)
    rhs = quad_rhs(0, x, u, np.array([om]), d, p) @ S
    assert np.allclose(lhs, rhs, atol=1e-9)


def test_subsystem_terms_reassemble_the_model():
    rng = np.random.default_rng(2)
    x = rng.normal(scale=0.3, size=(5, 12))
    u = rng.normal(size=(5, 4))
    om = rng.normal(scale=100, size=5)
    F, g, f2 = subsystem_terms(x, P, om)
    d = quad_rhs(0, x, u, om, np.zeros((5, 6)), P)
    assert np.allclose(d[:, 8:12], F + g * u)
    uxy = np.stack([np.cos(x[:, 3]) * np.sin(x[:, 4]) * np.cos(x[:, 5]) + np.sin(x[:, 3]) * np.sin(x[:, 5]),
                    np.cos(x[:, 3]) * np.sin(x[:, 4]) * np.sin(x[:, 5]) - np.sin(x[:, 3]) * np.cos(x[:, 5])], 1)
    assert np.allclose(d[:, 6:8], f2 + uxy * (u[:, :1] / P.m))


def test_batched_parameters_equal_separate_runs():
    f = apply_uncertainty(P, {"m": np.array([0.8, 1.0, 1.3]), "Ix": np.array([1.2, 1.0, 0.7])})
    rng = np.random.default_rng(3)
    x, u = rng.normal(size=(3, 12)), rng.normal(size=(3, 4))
    om, d = rng.normal(size=3), rng.normal(size=(3, 6))
    batched = quad_rhs(0, x, u, om, d, f)
    for b in range(3):
        pb = P.replace(m=float(f.m[b]), Ix=float(f.Ix[b]))
        assert np.allclose(batched[b], quad_rhs(0, x[b:b + 1], u[b:b + 1], om[b:b + 1], d[b:b + 1], pb)[0])


def test_actuators_ideal_flags_infeasible_commands():
    act = Actuators("ideal")
    st_ = act.init(P, 2)
    u = np.array([[P.m * P.g, 0, 0, 0], [P.m * P.g, 10.0, 0, 0]])  # the second needs ω4² < 0
    ua, info = act.apply(u, st_, P, 1e-3)
    assert np.array_equal(ua, u)
    assert info["infeasible"].tolist() == [False, True]
    assert info["omega_r"][0] == pytest.approx(0.0, abs=1e-9)


def test_actuators_rotors_clip_and_lag():
    act = Actuators("rotors", omega_max=300.0, tau_m=0.05)
    st_ = act.init(P, 1)
    w_hover = P.hover_omega()
    u = mix(np.full((1, 4), 400.0**2), P)  # asks for more than the limit
    ua, info = act.apply(u, st_, P, 1e-3)
    expected = 300 + (w_hover - 300) * np.exp(-1e-3 / 0.05)
    assert np.allclose(st_.omega, expected)
    assert info["saturated"][0]
    assert np.allclose(ua, mix(st_.omega**2, P))


def test_rotors_mode_needs_rotor_data():
    act = Actuators("rotors")
    p = preset("xu-ozguner")
    with pytest.raises(ValueError, match="no rotor data"):
        act.apply(np.zeros((1, 4)), act.init(p, 1), p, 1e-3)


@pytest.mark.parametrize("field,value", [("m", -1.0), ("Ix", 0.0), ("Kx", -0.1), ("l", np.nan)])
def test_bad_parameters_are_named(field, value):
    with pytest.raises(ValueError, match=f"vehicle.{field}"):
        P.replace(**{field: value})


def test_unknown_preset_lists_known():
    with pytest.raises(ValueError, match="labbadi"):
        preset("nope")


def test_hover_speed_matches_params_md():
    assert P.hover_omega() == pytest.approx(246.6, abs=0.1)
    assert isinstance(P, QuadParams)


def test_fused_rk_kernel_equals_generic_rk_step():
    from quadsmc.model.plant import rk_quad_step

    rng = np.random.default_rng(4)
    B = 7
    x = rng.normal(scale=0.5, size=(B, 12))
    u = rng.normal(size=(B, 4))
    om = rng.normal(scale=100, size=B)
    d = rng.normal(size=(4, B, 6))
    p = apply_uncertainty(P, {"m": rng.uniform(0.7, 1.3, B)})
    for tab in METHODS.values():
        stages = [(u, om, d[i]) for i in range(tab.n_stages)]
        ref = rk_step(lambda t, y, uu, oo, dd: quad_rhs(t, y, uu, oo, dd, p), 0.0, x, 1e-2, tab, stages)
        fast = rk_quad_step(x, u, om, d[:tab.n_stages], p.packed, 1e-2, tab)
        assert np.allclose(fast, ref, rtol=1e-13, atol=1e-13)
