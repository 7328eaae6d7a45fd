"""Baselines of SPEC §9 (FSMC, RISE, NN-PD-SMC, ABFTSMC, SE(3)) and the PID cascade."""

import numpy as np
import pytest

from quadsmc.controllers import (ABFTSMC, RISE, SE3, PIDAttitude, Track, make_controller,
                                 pid_gains, registered)
from quadsmc.controllers.fractional import FractionalOperator
from quadsmc.controllers.se3 import euler_rate_matrix, euler_to_rotation, rotation_to_euler
from quadsmc.model.integrators import METHODS
from quadsmc.model.plant import quad_rhs, rk_quad_step, subsystem_terms
from quadsmc.scenario.files import load_scenario, scenario_from_dict
from quadsmc.simulation.compiled import ENV_COMPILED
from quadsmc.simulation.loop import simulate
from quadsmc.model.vehicles import preset

P = preset("labbadi")
DT = 1e-3


def hover_scenario(duration, state):
    data = load_scenario("hover").to_dict()
    data["simulation"]["duration"] = duration
    data["initial"]["state"] = list(state)
    return scenario_from_dict(data)


OFFSET = [0.5, -0.5, 0.5, np.deg2rad(10), -np.deg2rad(10), np.deg2rad(10)] + [0.0] * 6


@pytest.mark.parametrize("name", ["pid", "se3", "pid-pos+fsmc", "pid-pos+rise",
                                  "nn-pd-smc+pid-att", "abftsmc+pid-att", "geo-a",
                                  "mpc-pos+pid-att"])
def test_hover_from_offset(name, monkeypatch):
    """0.5 m and 10° off the hover point on the nominal plant: back within 2 cm and 0.5°."""
    monkeypatch.setenv(ENV_COMPILED, "0")  # as test_every_pairing_hovers
    res = simulate(hover_scenario(6.0, OFFSET), name, log_signals=("att_ref",))
    assert res.success
    err = res.errors()
    for ch in ("x", "y", "z"):
        assert abs(err[ch][0, -1]) < 0.02, (ch, err[ch][0, -1])
    for i in (3, 4, 5):
        assert abs(res.x[0, -1, i]) < np.deg2rad(0.5)


PAIRINGS = [f"{p}+{a}" for p in ("pid-pos", "nn-bftsmc", "nn-pd-smc", "abftsmc", "adrc-pos",
                                  "mpc-pos")
            for a in ("pid-att", "nn-fismc", "fsmc", "rise", "adrc", "indi")]


def test_pairings_cover_every_half():
    halves = {n for n, k, _ in registered() if k in ("position", "attitude")}
    assert halves == {h for p in PAIRINGS for h in p.split("+")}


@pytest.mark.parametrize("name", PAIRINGS)
def test_every_pairing_hovers(name, monkeypatch):
    # The Python loop: compiling each pairing's whole loop costs more than this flight, and
    # the compiled loop is the same bits (tests/test_compiled.py).
    monkeypatch.setenv(ENV_COMPILED, "0")
    res = simulate(hover_scenario(0.5, OFFSET), name, log_signals=False)
    assert res.success
    assert np.all(np.isfinite(res.u))


def test_rise_integral_closed_form():
    """μ(t) − (k_s+1)(e2(t) − e2(0)) equals ∫₀ᵗ[(k_s+1)α2 e2 + β sgn e2] for e1 = a sin ωt."""
    a, w, a1, a2, ks, beta = 0.3, 2.0, 3.0, 1.5, 5.0, 0.7
    ctrl = RISE(P, DT, alpha1=a1, alpha2=a2, ks=ks, beta=beta)
    st = ctrl.init(1)
    zero = np.zeros((1, 1))
    T = 2.0
    n = int(round(T / DT))
    mus = np.empty(n)
    for k in range(n):
        t = k * DT
        x = np.zeros((1, 12))
        x[0, 2], x[0, 8] = -a * np.sin(w * t), -a * w * np.cos(w * t)  # y_d = 0: e1 = a sin ωt
        ctrl.thrust(t, x, Track(zero, zero, zero), st)
        mus[k] = st.signals["mu"][0, 0]
    t = np.arange(n) * DT
    e2 = a * w * np.cos(w * t) + a1 * a * np.sin(w * t)
    # ∫ e2 = a sin ωt + a1 a (1 − cos ωt)/ω; ∫ sgn(e2) from the zero crossings of e2.
    int_e2 = a * np.sin(w * t) + a1 * a * (1 - np.cos(w * t)) / w
    t0 = (np.pi - np.arctan2(w, a1)) / w  # first zero of e2 = A sin(ωt + atan2(ω, α1))
    int_sgn = np.where(t < t0, t, 2 * t0 - t)
    assert t[-1] < t0 + np.pi / w  # one sign change only over [0, T]
    closed = (ks + 1) * (e2 - e2[0]) + (ks + 1) * a2 * int_e2 + beta * int_sgn
    assert np.max(np.abs(mus - closed)) < 5e-3 * np.max(np.abs(closed))


def _random_steps(rng, batch, steps):
    """Random states and ``[z, φ, θ, ψ]`` references (ψ errors past ±π included)."""
    for k in range(steps):
        x = rng.normal(scale=0.4, size=(batch, 12))
        x[:, 5] = rng.uniform(-3.0, 3.0, batch)
        r, dr, ddr = (rng.normal(scale=0.5, size=(batch, 4)) for _ in range(3))
        r[:, 3] = rng.uniform(-3.0, 3.0, batch)
        yield k * DT, x, r, dr, ddr


def _spec_errors(x, r, dr):
    """e = y − y_d on [z, φ, θ, ψ] (ψ wrapped to (−π, π]) and ė, written out here."""
    e = x[:, 2:6] - r
    e[:, 3] = np.pi - np.mod(np.pi - e[:, 3], 2.0 * np.pi)
    return e, x[:, 8:12] - dr


def _both_phases(ctrl, st, t, x, r, dr, ddr):
    u1, _ = ctrl.thrust(t, x, Track(r[:, :1], dr[:, :1], ddr[:, :1]), st)
    u234, _ = ctrl.moments(t, x, Track(r[:, 1:], dr[:, 1:], ddr[:, 1:]), st)
    return np.c_[u1, u234]


def _nominal_g(x):
    F0, g0, _ = subsystem_terms(x, P)
    g0[:, 0] = np.maximum(g0[:, 0], 0.1 / P.m)  # q = 0.1 ĝ0 on z (Remark 1)
    return F0, g0


@pytest.mark.parametrize("memory", ["oustaloup", "full"])
def test_fsmc_is_spec9_written_out(memory):
    """FSMC against SPEC §9 in NumPy, three members with their own gains, four steps:
    S = ė + λe + ΛD^σe, u = [−F0 + ÿ_d − λė − ΛD^(1+σ)e − ηS − k sat(S/ϕ)] / g0 with
    D^(1+σ)e = 0 at the first step, the backward difference of D^σ e after."""
    rng = np.random.default_rng(7)
    B = 3
    gains = {"lam": rng.uniform(1, 10, (B, 4)), "Lam": rng.uniform(0, 5, (B, 4)),
             "eta": rng.uniform(1, 20, (B, 4)), "k": rng.uniform(0, 3, (B, 1)),
             "phi": rng.uniform(0.05, 0.5, (B, 4))}
    ctrl = make_controller("pid-pos+fsmc", P, DT, attitude_gains={**gains, "memory": memory})
    ctrl = ctrl.attitude
    st = ctrl.init(B)
    ops = (FractionalOperator(0.2, DT, (B, 1), memory=memory),
           FractionalOperator(0.2, DT, (B, 3), memory=memory))
    prev = None
    for t, x, r, dr, ddr in _random_steps(rng, B, 4):
        u = _both_phases(ctrl, st, t, x, r, dr, ddr)
        e, de = _spec_errors(x, r, dr)
        frac = np.c_[ops[0].step(e[:, :1]), ops[1].step(e[:, 1:])]
        frac_dot = np.zeros((B, 4)) if prev is None else (frac - prev) / DT
        prev = frac
        S = de + gains["lam"] * e + gains["Lam"] * frac
        F0, g0 = _nominal_g(x)
        want = (-F0 + ddr - gains["lam"] * de - gains["Lam"] * frac_dot - gains["eta"] * S
                - gains["k"] * np.clip(S / gains["phi"], -1.0, 1.0)) / g0
        np.testing.assert_allclose(u, want, rtol=1e-10, atol=1e-9)
        for name, v in (("e", e), ("de", de), ("S", S), ("frac_der", frac)):
            np.testing.assert_allclose(st.signals[name], v, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("anti_windup", ["off", "backcalc", "conditional"])
def test_rise_is_spec9_written_out(anti_windup):
    """RISE against SPEC §9 and §14.2 in NumPy, three members with their own gains, the
    thrust and moments held at half their command after each step: e1 = y_d − y,
    e2 = ė1 + α1 e1, μ = (k_s + 1)(e2 − e2(0)) + ∫, u = (μ + ÿ_d − F0) / g0,
    ∫ ← ∫ + dt [(k_s + 1) α2 e2 + β sgn e2 (+ g0 (u_applied − u_cmd) √(α1 α2) with
    back-calculation; 0 where it has the last saturation's sign with conditional)]."""
    rng = np.random.default_rng(8)
    B = 3
    gains = {"alpha1": rng.uniform(1, 8, (B, 4)), "alpha2": rng.uniform(0.5, 4, (B, 4)),
             "ks": rng.uniform(5, 30, (B, 1)), "beta": rng.uniform(0, 5, (B, 4))}
    ctrl = make_controller("pid-pos+rise", P, DT,
                           attitude_gains={**gains, "anti_windup": anti_windup}).attitude
    st = ctrl.init(B)
    integral = np.zeros((B, 4))
    e2_0 = sat_dir = excess = None
    k1 = gains["ks"] + 1.0
    for t, x, r, dr, ddr in _random_steps(rng, B, 4):
        u = _both_phases(ctrl, st, t, x, r, dr, ddr)
        e, de = _spec_errors(x, r, dr)
        e1, e2 = -e, -de - gains["alpha1"] * e
        e2_0 = e2 if e2_0 is None else e2_0
        mu = k1 * (e2 - e2_0) + integral
        F0, g0 = _nominal_g(x)
        np.testing.assert_allclose(u, (mu + ddr - F0) / g0, rtol=1e-10, atol=1e-9)
        for name, v in (("e1", e1), ("e2", e2), ("mu", mu), ("integral", integral)):
            np.testing.assert_allclose(st.signals[name], v, rtol=1e-10, atol=1e-12)
        rate = k1 * gains["alpha2"] * e2 + gains["beta"] * np.sign(e2)
        if anti_windup == "backcalc" and excess is not None:
            rate = rate + g0 * excess * np.sqrt(gains["alpha1"] * gains["alpha2"])
        if anti_windup == "conditional" and sat_dir is not None:
            rate = np.where(sat_dir * rate > 0, 0.0, rate)
        integral = integral + DT * rate
        u_applied = 0.5 * u
        ctrl.applied(u, u_applied, st)
        sat_dir, excess = np.sign(u - u_applied), u_applied - u
    np.testing.assert_allclose(st.z.integral, integral[:, :1], rtol=1e-10, atol=1e-12)


def test_abftsmc_bound_non_decreasing_without_leakage():
    ctrl = ABFTSMC(P, DT, mu=0.0, gamma_D=3.0)
    st = ctrl.init(8)
    rng = np.random.default_rng(1)
    ref = Track(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)))
    prev = st.D_hat.copy()
    for k in range(300):
        x = rng.normal(scale=0.5, size=(8, 12))
        ctrl.step(k * DT, x, ref, np.full(8, P.m * P.g), st)
        assert np.all(st.D_hat >= prev)
        prev = st.D_hat.copy()
    assert np.all(prev > 0)


def test_abftsmc_leakage_lets_the_bound_decay():
    ctrl = ABFTSMC(P, DT, mu=5.0, gamma_D=1.0, D0=2.0)
    st = ctrl.init(1)
    ref = Track(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)))
    ctrl.step(0.0, np.zeros((1, 12)), ref, np.array([P.m * P.g]), st)
    assert np.all(st.D_hat < 2.0)


def _random_position_step(seed, batch=5):
    """Random states, references, thrusts and saturation memory for one position step."""
    rng = np.random.default_rng(seed)
    x = rng.normal(scale=0.4, size=(batch, 12))
    ref = Track(rng.normal(size=(batch, 2)), rng.normal(size=(batch, 2)),
                rng.normal(size=(batch, 2)))
    u1 = rng.uniform(0.5, 1.5, batch) * P.m * P.g
    sat_dir = rng.integers(-1, 2, size=(batch, 2)).astype(float)
    return rng, x, ref, u1, sat_dir


@pytest.mark.parametrize("seed", range(4))
def test_nn_pd_smc_step_is_spec_9(seed):
    """One step against SPEC §9 written out here in NumPy: s = ρ̇ + cρ, u = (m0/u1)[−f2,0 − Ŵᵀβ
    + M̈_d − cρ̇ − Ks], Ŵ ← Ŵ + dt ξ (β s − μ Ŵ) with the drive zeroed where it deepens the
    saturation; per-member gains, random weights and saturation memory."""
    from quadsmc.controllers.nn_pd_smc import NNPDSMC

    rng, x, ref, u1, sat_dir = _random_position_step(seed)
    c, K = rng.uniform(1, 5, (5, 2)), rng.uniform(1, 5, (5, 1))
    xi, mu = 0.7, [1e-3, 0.2]
    ctrl = NNPDSMC(P, DT, c=c, K=K, xi=xi, mu=mu, anti_windup="conditional")
    st = ctrl.init(5)
    st.W[...] = rng.normal(size=st.W.shape)
    st.sat_dir = sat_dir
    W0 = st.W.copy()
    u, st = ctrl.step(0.0, x, ref, u1, st)

    rho, drho = x[:, :2] - ref.r, x[:, 6:8] - ref.dr
    s = drho + c * rho
    centers = np.array([-0.5, -0.25, 0.0, 0.25, 0.5])  # the paper's, width 1 (SPEC §5)
    beta = np.exp(-((rho[..., None] - centers) ** 2 + (drho[..., None] - centers) ** 2))
    d_hat = np.sum(W0 * beta, axis=-1)
    f2 = -np.array([P.Kx, P.Ky]) * x[:, 6:8] / P.m
    want = (P.m / u1)[:, None] * (ref.ddr - f2 - d_hat - c * drho - K * s)
    drive = np.where(sat_dir * s < 0, 0.0, s)
    W1 = W0 + DT * xi * (beta * drive[..., None] - np.asarray(mu)[:, None] * W0)
    np.testing.assert_allclose(u, want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(st.W, W1, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(st.signals["d_hat"], d_hat, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(st.signals["S"], st.signals["de"] + c * st.signals["e"])


@pytest.mark.parametrize("seed", range(4))
def test_abftsmc_step_is_spec_9(seed):
    """One step against SPEC §9 written out here in NumPy: S = ρ̇ + cρ + hΦ(ρ) with Φ of
    SPEC §8 (C¹ Remark 2), u = (m0/u1)[−f2,0 + M̈_d − cρ̇ − hΦ'ρ̇ − ρ − KS − D̂ sat(S/ϕ)],
    D̂ ← max(D̂ + dt γ_D (|S| − μD̂), 0) with the drive zeroed where it deepens the saturation."""
    rng, x, ref, u1, sat_dir = _random_position_step(seed)
    x[0, 0] = ref.r[0, 0] + 0.004      # one error inside the threshold τ of Remark 2
    c, h, K = rng.uniform(1, 5, (5, 2)), 0.3, [2.0, 3.0]
    gamma, mu, width = rng.uniform(0, 2, (5, 1)), 0.4, rng.uniform(0.05, 1.0, (5, 2))
    ctrl = ABFTSMC(P, DT, c=c, h=h, K=K, gamma_D=gamma, mu=mu, phi=width, D0=1.5,
                   anti_windup="conditional")
    st = ctrl.init(5)
    st.sat_dir = sat_dir
    u, st = ctrl.step(0.0, x, ref, u1, st)

    a, tau = 3.0 / 5.0, 0.01
    rho, drho = x[:, :2] - ref.r, x[:, 6:8] - ref.dr
    r1, r2 = (2 - a) * tau ** (a - 1), (a - 1) * tau ** (a - 2)
    out = np.abs(rho) > tau
    phi = np.where(out, np.sign(rho) * np.abs(rho) ** a, r1 * rho + r2 * rho * np.abs(rho))
    dphi = np.where(out, a * np.abs(rho) ** (a - 1), r1 + 2 * r2 * np.abs(rho))
    S = drho + c * rho + h * phi
    f2 = -np.array([P.Kx, P.Ky]) * x[:, 6:8] / P.m
    want = (P.m / u1)[:, None] * (ref.ddr - f2 - c * drho - h * dphi * drho - rho
                                  - np.asarray(K) * S - 1.5 * np.clip(S / width, -1, 1))
    drive = np.where(sat_dir * S < 0, 0.0, np.abs(S))
    D1 = np.maximum(1.5 + DT * gamma * (drive - mu * 1.5), 0.0)
    np.testing.assert_allclose(u, want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(st.D_hat, D1, rtol=1e-12, atol=0)
    np.testing.assert_allclose(st.signals["Phi"], phi, rtol=1e-12, atol=1e-15)
    assert np.all(st.signals["D_hat"] == 1.5)      # the bound used this step, before the update


def test_an_estimate_hook_replaces_the_network_and_keeps_the_python_loop():
    """NN-PD-SMC with Ŵᵀβ replaced by a given estimate: u moves by −(m0/u1) times it, the
    weights still adapt, and a subclass with the hook does not fly the compiled loop."""
    from quadsmc.controllers.compiled import compiled_form
    from quadsmc.controllers.nn_pd_smc import NNPDSMC

    class Given(NNPDSMC):
        def _estimate(self, t, x, state):
            return np.full((x.shape[0], 2), 0.25)

    _, x, ref, u1, _ = _random_position_step(7)
    plain, given = NNPDSMC(P, DT), Given(P, DT)
    sp, sg = plain.init(5), given.init(5)
    up, sp = plain.step(0.0, x, ref, u1, sp)
    ug, sg = given.step(0.0, x, ref, u1, sg)
    np.testing.assert_allclose(ug - up, np.repeat(-(P.m / u1)[:, None] * 0.25, 2, axis=1),
                               rtol=1e-9, atol=1e-15)
    assert np.all(sg.signals["d_hat"] == 0.25)
    np.testing.assert_array_equal(sg.W, sp.W)        # zero weights: Ŵᵀβ = 0 either way
    assert compiled_form(plain, 5) is not None and compiled_form(given, 5) is None
    cascade = make_controller("nn-pd-smc+nn-fismc", P, DT)
    assert compiled_form(cascade, 2) is not None
    cascade.position.__class__ = Given
    assert compiled_form(cascade, 2) is None


def test_se3_recovers_from_60_degree_tilt():
    state = [0.0, 0.0, 1.0, np.deg2rad(60), 0.0, 0.0] + [0.0] * 6
    res = simulate(hover_scenario(4.0, state), "se3", log_signals=("att_ref", "tilt_limited"))
    assert res.success
    assert res.signals["att_ref"].shape == (1, 4000, 3)
    assert res.signals["tilt_limited"].dtype == bool
    assert np.abs(res.x[0, -1, 3:6]).max() < np.deg2rad(0.5)
    assert np.linalg.norm(res.x[0, -1, 0:3] - [0, 0, 1]) < 0.05


def test_rotation_convention_matches_the_plant():
    """R e3 of R = Rz Ry Rx is the thrust direction of SPEC (4)–(6); Euler round trip."""
    rng = np.random.default_rng(0)
    eta = rng.uniform(-1.2, 1.2, size=(20, 3))
    R = euler_to_rotation(eta[:, 0], eta[:, 1], eta[:, 2])
    x = np.zeros((20, 12))
    x[:, 3:6] = eta
    u = np.zeros((20, 4))
    u[:, 0] = P.m  # unit acceleration along the thrust axis
    acc = quad_rhs(0.0, x, u, np.zeros(20), np.zeros((20, 6)), P.replace(g=1e-12))[:, 6:9]
    np.testing.assert_allclose(acc, R[:, :, 2], atol=1e-9)
    np.testing.assert_allclose(rotation_to_euler(R), eta, atol=1e-12)


def test_se3_mapping_gives_lee_angular_acceleration():
    """On the nominal plant, the body angular acceleration Wη̈ + Ẇη̇ equals the law's α_d."""
    rng = np.random.default_rng(2)
    ctrl = SE3(P, DT)
    st = ctrl.init(10)
    x = np.zeros((10, 12))
    x[:, 0:3] = rng.normal(scale=0.5, size=(10, 3))
    x[:, 3:6] = rng.uniform(-0.6, 0.6, size=(10, 3))
    x[:, 6:12] = rng.normal(scale=0.5, size=(10, 6))
    ref = Track(np.zeros((1, 4)), np.zeros((1, 4)), np.zeros((1, 4)))
    u, st = ctrl.step(0.0, x, ref, st)
    ddeta = quad_rhs(0.0, x, u, np.zeros(10), np.zeros((10, 6)), P)[:, 9:12]
    W = euler_rate_matrix(x[:, 3], x[:, 4])
    omega_dot = np.einsum("bij,bj->bi", W, ddeta) + SE3._wdot_etadot(x)
    np.testing.assert_allclose(omega_dot, st.signals["alpha_d"], rtol=1e-9, atol=1e-9)


def test_se3_hover_command_is_hover_thrust():
    ctrl = SE3(P, DT)
    u, st = ctrl.step(0.0, np.zeros((1, 12)), Track(np.zeros((1, 4)), np.zeros((1, 4)),
                                                   np.zeros((1, 4))), ctrl.init(1))
    np.testing.assert_allclose(u[0], [P.m * P.g, 0, 0, 0], atol=1e-12)


@pytest.mark.parametrize("channel", [0, 1, 2, 3])
def test_pid_linearization_has_designed_poles(channel):
    """Closed loop of one attitude channel (y, ẏ, ∫e) linearized around hover by finite
    differences of the one-step map: the poles are the design triple −ω."""
    dt = 1e-4
    ctrl = PIDAttitude(P, dt)
    omega = np.asarray(ctrl.gains.omega)[channel]
    tab = METHODS["rk4"]
    zero1, zero3 = np.zeros((1, 1)), np.zeros((1, 3))
    ref_z = Track(np.ones((1, 1)), zero1, zero1)
    ref_att = Track(zero3, zero3, zero3)
    idx, ie_slot = 2 + channel, (0 if channel == 0 else channel - 1)

    def step_map(v):
        x = np.zeros((1, 12))
        x[0, 2] = 1.0
        x[0, idx] += v[0]
        x[0, idx + 6] = v[1]
        st = ctrl.init(1)
        sub = st.z if channel == 0 else st.att
        sub.ie[0, ie_slot] = v[2]
        u = np.empty((1, 4))
        u[:, 0], _ = ctrl.thrust(0.0, x, ref_z, st)
        u[:, 1:], _ = ctrl.moments(0.0, x, ref_att, st)
        d = np.zeros((len(tab.c), 1, 6))
        xn = rk_quad_step(x, u, np.zeros(1), d, P.packed, dt, tab)
        return np.array([xn[0, idx] - (1.0 if channel == 0 else 0.0), xn[0, idx + 6],
                         sub.ie[0, ie_slot]])

    h = 1e-6
    base = step_map(np.zeros(3))
    A = np.column_stack([(step_map(h * np.eye(3)[j]) - base) / h for j in range(3)])
    poles = np.log(np.linalg.eigvals(A).astype(complex)) / dt
    # A triple pole moves like (perturbation)^(1/3): compare the characteristic polynomial,
    # up to the O(ω·dt) of the discrete loop (Euler integral, zero-order hold).
    np.testing.assert_allclose(np.real(np.poly(poles)), np.poly([-omega] * 3),
                               rtol=4 * omega * dt)
    assert np.all(np.abs(poles + omega) < 0.15 * omega)
    kp, ki, kd = pid_gains(omega)
    assert (kp, ki, kd) == (3 * omega**2, omega**3, 3 * omega)


def test_per_member_gains_equal_separate_controllers():
    rng = np.random.default_rng(3)
    x = rng.normal(scale=0.3, size=(2, 12))
    ref = Track(np.full((1, 1), 0.2), np.zeros((1, 1)), np.zeros((1, 1)))
    both = make_controller("pid-pos+fsmc", P, DT, attitude_gains={"lam": [[3.0], [9.0]]})
    st = both.attitude.init(2)
    u_both, _ = both.attitude.thrust(0.0, x, ref, st)
    for b, lam in enumerate((3.0, 9.0)):
        one = make_controller("pid-pos+fsmc", P, DT, attitude_gains={"lam": lam}).attitude
        u_one, _ = one.thrust(0.0, x[b:b + 1], ref, one.init(1))
        np.testing.assert_allclose(u_both[b], u_one[0], rtol=1e-12)


def test_member_gain_rows_must_match_batch():
    ctrl = make_controller("pid-pos+rise", P, DT, attitude_gains={"beta": [[1.0], [2.0]]})
    with pytest.raises(ValueError, match="rows"):
        ctrl.init(3)


def test_nominal_terms_come_from_the_plant():
    """FSMC at zero error and rest commands exactly the nominal hover input."""
    x = np.zeros((1, 12))
    F0, g0, _ = subsystem_terms(x, P)
    ctrl = make_controller("pid-pos+fsmc", P, DT)
    u, _ = ctrl.step(0.0, x, Track(np.zeros((1, 4)), np.zeros((1, 4)), np.zeros((1, 4))),
                     ctrl.init(1))
    np.testing.assert_allclose(u[0], np.r_[-F0[0, 0] / g0[0, 0], 0, 0, 0], atol=1e-12)


def test_se3_per_member_gains_equal_separate_controllers():
    """A batch with one gain row per member flies each member as its own controller would."""
    rng = np.random.default_rng(4)
    x0 = np.zeros((3, 12))
    x0[:, 0:3] = rng.normal(scale=0.5, size=(3, 3)) + [0, 0, 1]
    x0[:, 3:6] = rng.uniform(-0.5, 0.5, size=(3, 3))
    x0[:, 6:12] = rng.normal(scale=0.3, size=(3, 6))
    rows = {"kx": [[4, 4, 16], [2, 3, 9], [6, 6, 20]], "kR": [[225, 225, 64], [100, 150, 40],
                                                          [300, 300, 90]]}
    sc = hover_scenario(0.3, OFFSET)
    both = simulate(sc, make_controller("se3", P, DT, gains=rows), batch=3, x0=x0, log_signals=True)
    for b in range(3):
        one = simulate(sc, make_controller("se3", P, DT, gains={k: v[b] for k, v in rows.items()}),
                       x0=x0[b], log_signals=True)
        np.testing.assert_allclose(both.u[b], one.u[0], rtol=1e-12, atol=1e-12)
        for name in ("att_ref", "e_R", "e_Omega", "f", "alpha_d", "tilt_limited"):
            np.testing.assert_array_equal(both.signals[name][b], one.signals[name][0])


def test_se3_feedforward_rate_from_yaw_reference():
    """At R = R_d with zero rates and a yaw reference ψ_d = ω t, Ω_d = sin(ω dt)/dt about z
    from the second step on (0 on the first): e_Ω = −Ω_d. Signals of earlier steps stay."""
    w, dt = 0.8, 1e-2
    ctrl = SE3(P, dt)
    st = ctrl.init(1)
    zero = np.zeros((1, 4))
    logged = []
    for k in range(4):
        x = np.zeros((1, 12))
        x[0, 5] = w * k * dt
        ref = Track(np.array([[0.0, 0.0, 0.0, w * k * dt]]), zero, zero)
        u, st = ctrl.step(k * dt, x, ref, st)
        logged.append(st.signals["e_Omega"])
    np.testing.assert_allclose(logged[0], 0.0, atol=1e-12)
    for e_W in logged[1:]:
        np.testing.assert_allclose(e_W[0], [0.0, 0.0, -np.sin(w * dt) / dt], atol=1e-9)
    assert len({id(a) for a in logged}) == 4


def test_se3_takes_the_scenarios_tilt_limit():
    from quadsmc.simulation.loop import build_controller

    sc = hover_scenario(0.1, OFFSET)
    sc = sc.model_copy(update={"actuators": sc.actuators.model_copy(update={"tilt_max_deg": 20.0})})
    assert build_controller(sc, "se3").gains.tilt_max == pytest.approx(np.deg2rad(20.0))
    ctrl = sc.controller.model_copy(update={"name": "se3", "gains": {"tilt_max": 0.5}})
    own = sc.model_copy(update={"controller": ctrl})
    assert build_controller(own).gains.tilt_max == 0.5  # the scenario's gains win
