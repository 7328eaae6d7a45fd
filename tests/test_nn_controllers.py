"""Tests of the paper's controllers (SPEC §5, §7, §8) against independent truths.

- oracle estimates (the true plant's F, g and disturbance) make Ṡ = −ηS exact up to
  discretization, and make the backstepping function L3 of (41) decrease;
- Φ of Remark 2 is C¹ and Φ' is its derivative (hypothesis);
- an RBF network driven by the §5 gradient law learns a function it can represent;
- the D^σ e the controller uses is the order-σ GL sum of the logged error;
- safety floors (ĝ ≥ q, u1 ≥ u1_min, tilt ≤ tilt_max), nominal convergence, the default
  fractional memory against ``full`` (SPEC §6: every metric within 1 %), reproducibility and
  independence of batch members.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadsmc.controllers import (NNBFTSMC, NNFISMC, Cascade, ControllerSpecError, RBFNetwork,
                                 Track, fast_terminal_phi, make_controller, registered)
from quadsmc.controllers.nn_fismc import DEFAULT_MEMORY
from quadsmc.controllers.fractional import FractionalOperator
from quadsmc.model.plant import rotor_spin, subsystem_terms, unmix
from quadsmc.scenario.files import load_scenario, scenario_from_dict
from quadsmc.simulation.loop import simulate
from quadsmc.model.vehicles import UNCERTAIN_FIELDS, preset, sample_uncertainty

DT = 1e-3
TILT = float(np.deg2rad(45.0))


def scenario(name="paper-shaped", duration=None, **changes):
    """A built-in scenario with a shorter duration and top-level table changes."""
    d = load_scenario(name).to_dict()
    if duration is not None:
        d["simulation"]["duration"] = duration
    for key, val in changes.items():
        d[key] = val if not isinstance(val, dict) else {**d.get(key, {}), **val}
    return scenario_from_dict(d)


def nominal_scenario(duration):
    """paper-shaped with Δ = 0 and no disturbance."""
    d = load_scenario("paper-shaped").to_dict()
    d["simulation"]["duration"] = duration
    d["uncertainty"]["delta"] = 0.0
    d["disturbance"] = {}
    return scenario_from_dict(d)


# --- oracles -------------------------------------------------------------------------------


class OracleFISMC(NNFISMC):
    """NN-FISMC with the true plant's F (disturbance included) and g in place of F̂, ĝ.

    Ω_r comes from the previous command through the (exactly known) mixer, and the disturbance
    is taken at mid-step (the plant averages it over the step), so the residual is O(dt²).
    """

    def __init__(self, params, dt, *, true_params, disturbance, **gains):
        self.true_params, self.disturbance = true_params, disturbance
        super().__init__(params, dt, **gains)

    def _estimates(self, t, x, sl, state):
        w = np.sqrt(np.maximum(unmix(state.u_prev, self.true_params), 0.0))
        F, g, _ = subsystem_terms(x, self.true_params, rotor_spin(w))
        d = self.disturbance.evaluate(np.array([t + 0.5 * self.dt]), x.shape[0])[0]
        return (F + d[:, 2:6])[:, sl], g[:, sl]


class OracleBFTSMC(NNBFTSMC):
    """NN-BFTSMC whose disturbance estimate is the exact lumped term of the test harness."""

    def __init__(self, params, dt, *, lumped, **gains):
        self.lumped = lumped
        super().__init__(params, dt, **gains)

    def _estimate(self, t, x, state):
        return self.lumped(t, x)


# --- registration and configuration -----------------------------------------------------


def test_registered_and_paired():
    names = {(n, k) for n, k, _ in registered()}
    assert ("nn-fismc", "attitude") in names and ("nn-bftsmc", "position") in names
    ctrl = make_controller("nn-bftsmc+nn-fismc", preset("labbadi"), DT)
    assert isinstance(ctrl, Cascade) and ctrl.name == "nn-bftsmc+nn-fismc"
    cfg = ctrl.config()
    att = cfg["attitude"]["gains"]
    assert (att["lam"], att["Lam"], att["eta"], att["sigma"]) == (20.0, 24.0, 20.0, 0.2)
    assert (att["xi1"], att["xi2"], att["mu"], att["memory"]) == (1.5e-3, 2e-3, 1e-3, DEFAULT_MEMORY)
    assert cfg["attitude"]["unused_paper_gains"] == {"c": [2, 2, 2.5, 6], "K": [4.5, 4.5, 4.5, 6]}
    pos = cfg["position"]["gains"]
    assert (pos["c"], pos["h"], pos["K"], pos["xi3"], pos["mu"]) == (20.0, 2e-3, 24.0, 0.15, 1e-3)
    assert (pos["p"], pos["q"], pos["tau"]) == (3.0, 5.0, 0.01)


@pytest.mark.parametrize("gains", [{"lamda": 1.0}, {"memory_options": {"windw": 10}}])
def test_unknown_options_raise(gains):
    with pytest.raises((TypeError, ControllerSpecError)):
        make_controller("nn-bftsmc+nn-fismc", preset("labbadi"), DT, attitude_gains=gains)


@pytest.mark.parametrize("gains", [{"sigma": 1.2}, {"feedforward": "full"}, {"memory": "short"},
                                   {"eta": [1, 2]}, {"q_factor": 0.0}])
def test_bad_gains_raise(gains):
    with pytest.raises(ValueError):
        NNFISMC(preset("labbadi"), DT, **gains)


# --- the RBF network ------------------------------------------------------------------------


def test_rbf_activations_closed_form():
    net = RBFNetwork()
    assert net.centers.shape == (2, 5) and np.allclose(net.centers[0], net.centers[1])
    X = np.array([[[0.3, -0.1], [0.0, 0.0]]])
    zeta = net.activations(X)
    a = np.array([-0.5, -0.25, 0.0, 0.25, 0.5])
    expected = np.exp(-((0.3 - a) ** 2 + (-0.1 - a) ** 2) / 1.0)
    assert np.allclose(zeta[0, 0], expected, rtol=0, atol=1e-15)
    # general-d path agrees with the 2-D fast path
    net3 = RBFNetwork(np.vstack([net.centers, np.zeros(5)]), widths=[1, 2, 3, 4, 5], n_inputs=3)
    X3 = np.concatenate([X, np.zeros((1, 2, 1))], axis=-1)
    w = np.array([1, 2, 3, 4, 5.0])
    d2 = ((X[0, :, None, :] - net.centers.T[None]) ** 2).sum(-1)
    assert np.allclose(net3.activations(X3)[0], np.exp(-d2 / w), atol=1e-15)


def _learn(net, steps, gain=40.0, dt=1e-2, seed=3):
    """Drive V̂ by dV̂/dt = ξ(Sζ − μV̂), μ = 0, S = V*ᵀζ − V̂ᵀζ, X uniform in [−1.5, 1.5]²."""
    rng = np.random.default_rng(seed)
    V_true = rng.uniform(-2, 2, size=(8, 2, net.n_nodes))
    V = net.zeros(8, 2)
    errs = []
    for _ in range(steps):
        zeta = net.activations(rng.uniform(-1.5, 1.5, size=(8, 2, 2)))
        err = net.output(V_true, zeta) - net.output(V, zeta)
        net.adapt(V, err, zeta, gain, 0.0, dt)
        errs.append(np.abs(err).max())
    return V, V_true, np.array(errs)


def test_rbf_learns_representable_target():
    """The §5 gradient law with the error as S converges on a target V*ᵀζ it can represent."""
    net = RBFNetwork(np.array([[-1, 1, 0, -1, 1.0], [-1, -1, 0, 1, 1.0]]), widths=0.5)
    V, V_true, errs = _learn(net, 3000)
    assert errs[-500:].max() < 1e-9 and np.abs(V - V_true).max() < 1e-9
    # The paper's layer (5 centres on the diagonal, γ = 1) is badly conditioned: the output
    # error still falls, but the weights are not identifiable in any practical time.
    V, V_true, errs = _learn(RBFNetwork(), 4000)
    assert errs[-500:].max() < 0.3 * errs[:500].max()


# --- fast-terminal function ----------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(rho=st.floats(-3, 3), p=st.integers(1, 8), dq=st.integers(1, 8),
       tau=st.floats(1e-3, 0.5))
def test_phi_is_c1_and_slope_is_derivative(rho, p, dq, tau):
    a = p / (p + dq)
    # continuity of Φ and Φ' at |ρ| = τ (both sides)
    for s in (1.0, -1.0):
        lo, dlo = fast_terminal_phi(s * tau * (1 - 1e-9), a, tau)
        hi, dhi = fast_terminal_phi(s * tau * (1 + 1e-9), a, tau)
        assert abs(lo - hi) <= 1e-6 * tau ** a
        assert abs(dlo - dhi) <= 1e-6 * a * tau ** (a - 1)
        assert np.isclose(hi, s * tau ** a, rtol=1e-6)
    # Φ' against a central difference away from the switch (where Φ'' jumps)
    h = 1e-6 * max(tau, abs(rho))
    if abs(abs(rho) - tau) > 10 * h:
        phi_p, _ = fast_terminal_phi(rho + h, a, tau)
        phi_m, _ = fast_terminal_phi(rho - h, a, tau)
        _, dphi = fast_terminal_phi(rho, a, tau)
        assert np.isclose((phi_p - phi_m) / (2 * h), dphi, rtol=1e-5, atol=1e-8)
    # odd, sign preserving, finite
    phi, dphi = fast_terminal_phi(np.array([rho, -rho]), a, tau)
    assert phi[0] == -phi[1] and rho * phi[0] >= 0 and np.all(np.isfinite(dphi))


# --- fractional terms ----------------------------------------------------------------------


def test_fractional_derivative_is_gl_sum_of_logged_error():
    """D^σ e used by (19) equals a direct order-σ GL operator on the logged e (full memory)."""
    sc = scenario(duration=0.5, controller={"attitude": {"memory": "full"}})
    r = simulate(sc, log_signals=True)
    e = r.signals["att.e"][0]
    direct_int = FractionalOperator(-0.8, DT, (4,), memory="full")
    direct_der = FractionalOperator(0.2, DT, (4,), memory="full")
    I = np.array([direct_int.step(v) for v in e])
    D = np.array([direct_der.step(v) for v in e])
    assert np.allclose(r.signals["att.frac_int"][0], I, rtol=1e-12, atol=1e-15)
    scale = np.abs(D).max()
    assert np.abs(r.signals["att.frac_der"][0] - D).max() <= 1e-9 * scale


def test_caputo_acts_on_error_minus_initial():
    ctrl = NNFISMC(preset("labbadi"), DT, caputo=True, memory="full")
    st_ = ctrl.init(1)
    x = np.zeros((1, 12))
    ref = Track(np.array([[0.3]]), np.zeros((1, 1)), np.zeros((1, 1)))
    for _ in range(5):  # constant error: Caputo integral of e − e(0) stays 0
        ctrl.thrust(0.0, x, ref, st_)
        assert st_.signals["frac_int"][0, 0] == 0.0 and st_.signals["frac_der"][0, 0] == 0.0


# --- sharp checks of the laws' algebra with oracle estimates -----------------------------


def test_oracle_fismc_sliding_variable_decays_at_eta():
    """With F̂, ĝ exact, Ṡ = −ηS: S_k = S_0 (1 − η dt)^k up to the ZOH/filter discretization."""
    sc = scenario(duration=0.4)
    nominal, true = sc.nominal_params(), sc.true_params()
    att = OracleFISMC(nominal, DT, true_params=true, disturbance=sc.disturbance.disturbance())
    r = simulate(sc, Cascade(NNBFTSMC(nominal, DT), att, tilt_max=TILT), log_signals=True)
    S = r.signals["att.S"][0]
    k = np.arange(S.shape[0])[:, None]
    pred = S[0] * (1 - att.g_arr["eta"][0] * DT) ** k
    dev = np.abs(S - pred).max(axis=0)
    # measured: z 0.5 %, psi 0.6 % of |S_0|; phi/theta 3 %, from the Euler-advanced command
    # filter (its position lags its rate by dt²/2·φ̈_f) and the attitude transient.
    assert abs(S[0, 0]) > 0.5 and abs(S[0, 3]) > 0.2
    assert dev[0] < 0.02 * abs(S[0, 0]) and dev[3] < 0.02 * abs(S[0, 3])
    assert max(dev[1], dev[2]) < 0.06 * np.abs(S[0, 1:3]).max()
    t = r.t[:-1]
    m = t < 0.25
    for c in (0, 3):
        rate = -np.polyfit(t[m], np.log(np.abs(S[m, c])), 1)[0]
        assert rate == pytest.approx(20.0, rel=0.02)


def test_nominal_feedforward_alone_decays_at_eta():
    """feedforward="nominal" with zero weights is an oracle on the nominal, undisturbed plant."""
    sc = nominal_scenario(0.3)
    sc = scenario_from_dict({**sc.to_dict(), "controller": {
        "name": "nn-bftsmc+nn-fismc",
        "attitude": {"feedforward": "nominal", "xi1": 0.0, "xi2": 0.0}}})
    r = simulate(sc, log_signals=True)
    S = r.signals["att.S"][0]
    pred = S[0] * (1 - 20 * DT) ** np.arange(S.shape[0])[:, None]
    dev = np.abs(S - pred).max(axis=0)
    assert dev[0] < 0.02 * abs(S[0, 0]) and dev[3] < 0.02 * abs(S[0, 3])


def test_oracle_bftsmc_lyapunov_decreases():
    """Position subsystem (8) alone, u_xy applied directly, exact lumped disturbance estimate:
    L3 = ½ρᵀρ + ½SᵀS decreases (SPEC §8, (41), (45))."""
    nominal = preset("labbadi")
    K_true = 1.4 * nominal.Kx
    m = nominal.m
    u1 = np.full(3, m * nominal.g)

    def delta(t):
        return np.array([2 * np.cos(0.5 * t) * np.sin(0.5 * t), 3 * (np.cos(0.5 * t) + np.sin(2 * t))])

    def accel(t, N, u_xy):
        return -K_true * N / m + (u1 / m)[:, None] * u_xy + delta(t)

    def lumped(t, x):  # true minus nominal model, at mid-step
        return (-(K_true - nominal.Kx) * x[:, 6:8] / m + delta(t + 0.5 * DT))

    ctrl = OracleBFTSMC(nominal, DT, lumped=lumped)
    st_ = ctrl.init(3)
    M = np.array([[0.0, 0.0], [2.5, -1.0], [0.004, -0.003]])   # last: inside the |ρ| ≤ τ band
    N = np.zeros((3, 2))
    ref = Track(np.array([[0.0, 0.0]]), np.zeros((1, 2)), np.zeros((1, 2)))
    M[0] = [-2.0, -1.0]
    L = []
    for k in range(3000):
        t = k * DT
        x = np.zeros((3, 12))
        x[:, 0:2], x[:, 6:8] = M, N
        u_xy, st_ = ctrl.step(t, x, ref, u1, st_)
        rho, S = st_.signals["e"], st_.signals["S"]
        L.append(0.5 * (rho ** 2).sum(1) + 0.5 * (S ** 2).sum(1))
        # RK4 on M̈ = accel, u held
        def f(tt, y):
            return np.concatenate([y[:, 2:], accel(tt, y[:, 2:], u_xy)], axis=1)
        y = np.concatenate([M, N], axis=1)
        k1 = f(t, y); k2 = f(t + DT / 2, y + DT / 2 * k1)
        k3 = f(t + DT / 2, y + DT / 2 * k2); k4 = f(t + DT, y + DT * k3)
        y = y + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        M, N = y[:, :2], y[:, 2:]
    L = np.array(L)
    inc = np.diff(L, axis=0)
    assert np.all(inc <= 1e-12 + 1e-9 * L[:-1]), inc.max()
    assert np.all(L[-1] < 1e-6 * L[0])


# --- safety floors ------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(W0=st.floats(-500, 500), x=st.lists(st.floats(-1.2, 1.2), min_size=12, max_size=12))
def test_g_hat_never_below_q(W0, x):
    ctrl = NNFISMC(preset("labbadi"), DT, W0=W0)
    st_ = ctrl.init(1)
    xs = np.array([x])
    ref_z = Track(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)))
    ref_a = Track(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)))
    for _ in range(3):
        ctrl.thrust(0.0, xs, ref_z, st_)
        ctrl.moments(0.0, xs, ref_a, st_)
        assert np.all(st_.signals["g_hat"] >= ctrl.q)
        assert np.all(np.isfinite(st_.signals["S"]))


def test_floors_on_the_literal_scenario():
    """ĝ ≥ q, u1 used by the position loop ≥ u1_min, ‖u_xy‖ ≤ sin(tilt_max) on paper-literal."""
    sc = scenario("paper-literal", duration=3.0)
    r = simulate(sc, log_signals=True)
    ctrl = make_controller("nn-bftsmc+nn-fismc", sc.nominal_params(), DT)
    assert np.all(r.signals["att.g_hat"] >= ctrl.attitude.q)
    assert np.all(r.signals["u1_div"] >= ctrl.u1_min)
    assert np.all(np.hypot(*np.moveaxis(r.signals["u_xy"], -1, 0)) <= np.sin(TILT) + 1e-12)
    assert r.signals["tilt_limited"].mean() > 0.3  # the literal steps do hit the limit


# --- closed-loop behaviour ---------------------------------------------------------------


def test_nominal_plant_converges():
    """Δ = 0, no disturbance, paper-shaped: every error near zero after 8 s.

    Measured max |e| over 8–10 s: x 6.4e-5, y 3.3e-5, z 6.0e-4 (gravity is held by the
    fractional integral, which converges slowly), φ 7.2e-5, θ 1.1e-4, ψ 1.7e-6 (rad, m).
    """
    r = simulate(nominal_scenario(10.0))
    assert r.success
    late = r.t >= 8.0
    bounds = {"x": 5e-4, "y": 5e-4, "z": 3e-3, "phi": 1e-3, "theta": 1e-3, "psi": 1e-4}
    for ch, e in r.errors().items():
        assert np.abs(e[0, late]).max() < bounds[ch], ch


@pytest.mark.slow
def test_default_memory_within_one_percent_of_full():
    """SPEC §6: every metric of paper-shaped (20 s) with the default memory within 1 % of full.

    Relative test |a − b| ≤ 0.01·max(|a|, |b|) + 1e-9: the absolute floor 1e-9 only matters
    for metrics that are exactly 0 in both (e.g. a fraction of steps); measured worst
    relative difference 7e-4 (tilt-limited fraction), error metrics ≤ 5e-4. About 15 s.
    """
    tables = {}
    for mem in (DEFAULT_MEMORY, "full"):
        sc = scenario(controller={"attitude": {"memory": mem}})
        r = simulate(sc)
        assert r.success
        tables[mem] = r.metrics().set_index(["channel", "metric"])["value"]
    a, b = tables[DEFAULT_MEMORY], tables["full"]
    assert list(a.index) == list(b.index)
    for key in a.index:
        va, vb = a[key], b[key]
        if np.isnan(va) or np.isnan(vb):   # e.g. diverged_at of a run that did not diverge
            assert np.isnan(va) and np.isnan(vb), key
            continue
        assert abs(va - vb) <= 0.01 * max(abs(va), abs(vb)) + 1e-9, (key, va, vb)


def test_same_seed_bit_identical():
    sc = scenario(duration=0.5, uncertainty={"mode": "uniform"})
    r1, r2 = simulate(sc, batch=3, log_signals=True), simulate(sc, batch=3, log_signals=True)
    assert np.array_equal(r1.x, r2.x) and np.array_equal(r1.u, r2.u)
    for k in r1.signals:
        assert np.array_equal(r1.signals[k], r2.signals[k], equal_nan=True), k


def test_batch_members_independent():
    """Member k of a batch of 100 with different plants equals a single run of that plant.

    Not bit-identical: NumPy's vectorized transcendental functions round differently from the
    short-array path (measured: differences ~1e-11 relative after 2 s); 1e-9 is far below any
    coupling between members, which would show at the size of the signals themselves.
    """
    sc = scenario(duration=2.0)
    nominal = sc.nominal_params()
    factors = sample_uncertainty(0.4, 100, np.random.default_rng(7))
    from quadsmc.model.vehicles import apply_uncertainty
    batched = apply_uncertainty(nominal, factors)
    rb = simulate(sc, batch=100, params=batched, log_signals=True)
    assert rb.success
    for k in (0, 37, 99):
        single = apply_uncertainty(nominal, {f: float(factors[f][k]) for f in UNCERTAIN_FIELDS})
        rs = simulate(sc, batch=1, params=single, log_signals=True)
        np.testing.assert_allclose(rb.x[k], rs.x[0], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(rb.signals["att.S"][k], rs.signals["att.S"][0],
                                   rtol=1e-9, atol=1e-9)


def test_state_is_deep_copyable_and_resumes_identically():
    ctrl = make_controller("nn-bftsmc+nn-fismc", preset("labbadi"), DT)
    st_ = ctrl.init(2)
    rng = np.random.default_rng(0)
    x = rng.normal(scale=0.1, size=(2, 12))
    ref = Track(np.array([[2.0, 1.0, 0.5, 0.1]]), np.zeros((1, 4)), np.zeros((1, 4)))
    for k in range(10):
        ctrl.step(k * DT, x, ref, st_)
    snap = copy.deepcopy(st_)
    u_a = [ctrl.step((10 + k) * DT, x, ref, st_)[0] for k in range(5)]
    u_b = [ctrl.step((10 + k) * DT, x, ref, snap)[0] for k in range(5)]
    assert all(np.array_equal(a, b) for a, b in zip(u_a, u_b))


# --- per-member gains ---------------------------------------------------------------------

MEMBER_ATT = {"lam": [[15.0], [20.0], [26.0]], "Lam": [[24.0], [18.0], [30.0]],
              "eta": [[20.0, 22.0, 22.0, 18.0], [12.0, 25.0, 25.0, 20.0], [28.0, 15.0, 18.0, 24.0]],
              "xi1": [[1.5e-3], [0.0], [4e-3]], "xi2": [[2e-3], [5e-3], [0.0]],
              "mu": [[1e-3], [1e-2], [0.0]], "q_factor": [[0.1], [0.3], [0.05]]}
MEMBER_POS = {"c": [[20.0], [12.0], [30.0]], "h": [[2e-3], [0.1], [0.0]],
              "K": [[24.0, 20.0], [16.0, 16.0], [30.0, 35.0]], "xi3": [[0.15], [0.5], [0.0]],
              "mu": [[1e-3], [0.0], [1e-2]], "tau": [[0.01], [0.05], [0.002]]}


def _row(gains, b):
    return {k: v[b] if len(v[b]) > 1 else v[b][0] for k, v in gains.items()}


def test_member_gains_equal_single_runs():
    """A batch of 3 members with different gains equals three single runs with those gains."""
    sc = scenario(duration=1.0)
    nominal, true = sc.nominal_params(), sc.true_params()
    both = make_controller("nn-bftsmc+nn-fismc", nominal, DT, attitude_gains=MEMBER_ATT,
                           position_gains=MEMBER_POS, cascade={"tilt_max": TILT})
    assert both.attitude.member_gains and both.position.member_gains
    rb = simulate(sc, both, batch=3, params=true, log_signals=True)
    assert rb.success
    for b in range(3):
        one = make_controller("nn-bftsmc+nn-fismc", nominal, DT,
                              attitude_gains=_row(MEMBER_ATT, b),
                              position_gains=_row(MEMBER_POS, b), cascade={"tilt_max": TILT})
        rs = simulate(sc, one, batch=1, params=true, log_signals=True)
        np.testing.assert_allclose(rb.x[b], rs.x[0], rtol=1e-9, atol=1e-9)
        for k in ("att.S", "att.g_hat", "att.F_hat", "pos.S", "pos.d_hat"):
            np.testing.assert_allclose(rb.signals[k][b], rs.signals[k][0], rtol=1e-9,
                                       atol=1e-9, err_msg=k)
    # the members really differ
    assert np.abs(rb.x[0] - rb.x[1]).max() > 1e-3


def test_member_gain_rows_must_match_batch():
    ctrl = NNFISMC(preset("labbadi"), DT, eta=[[1.0], [2.0]])
    ctrl.init(2)
    with pytest.raises(ValueError, match="rows"):
        ctrl.init(3)
    with pytest.raises(ValueError, match="rows"):
        NNBFTSMC(preset("labbadi"), DT, K=[[1.0, 2.0]] * 4).init(2)
    with pytest.raises(ValueError):
        NNBFTSMC(preset("labbadi"), DT, tau=[[0.01], [0.0]])


def test_nominal_terms_come_from_the_plant():
    """Zero weights: ĝ is the nominal g of subsystem_terms (floored at q) and, with
    feedforward="nominal", F̂ is its drift F0; the position loop uses its f2."""
    p = preset("labbadi")
    x = np.random.default_rng(5).normal(scale=0.4, size=(4, 12))
    ctrl = NNFISMC(p, DT, feedforward="nominal")
    st_ = ctrl.init(4)
    zero1 = Track(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)))
    zero3 = Track(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)))
    ctrl.thrust(0.0, x, zero1, st_)
    ctrl.moments(0.0, x, zero3, st_)
    F0, g0, f2 = subsystem_terms(x, p)   # u_prev = 0 at the first step, so Ω_r = 0
    np.testing.assert_allclose(st_.signals["F_hat"], F0, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(st_.signals["g_hat"], np.maximum(g0, ctrl.q), rtol=1e-14)
    pos = NNBFTSMC(p, DT, c=1.0, h=0.0, K=1.0)
    st_ = pos.init(4)
    u1 = np.full(4, p.m * p.g)
    zero2 = Track(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)))
    u_xy, _ = pos.step(0.0, x, zero2, u1, st_)
    rho, drho = x[:, 0:2], x[:, 6:8]
    S = drho + rho
    expected = (p.m / u1)[:, None] * (-f2 - drho - rho - S)
    np.testing.assert_allclose(u_xy, expected, rtol=1e-12, atol=1e-14)
