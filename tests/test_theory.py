"""Tests of the Theorem 2/3 machinery (quadsmc.analysis.theory) against closed forms.

- the scalar system ẋ = −a x + d, |d| ≤ δ: L = x²/2 obeys L̇ ≤ −aL + δ²/(2a), so L ≤ max(L(0),
  δ²/(2a²)) and L → δ²/(2a²), attained by d = δ; the printed form of (31) fails at t = 0;
- the Young step of (30): at the equality case S = ε_F = ε_g u the corrected constant
  2η − 2 is tight and the printed 2η − 1 gives a false inequality;
- the paper's gains: μξ1 = 1.5e-6 s⁻¹, so 1/a1 ≈ 7.7 days; a2 = μξ3 = 1.5e-4 s⁻¹;
- least squares recovers representable weights; the weight replay is the controller's own
  update (the logged F̂, ĝ, D̂ are reproduced to rounding);
- decay fits of exponential and finite-time laws against their closed forms;
- with exact estimates (an oracle, ε = 0), L1 = ½SᵀS decays as e^{−2ηt}, S exponentially at
  η: "finite-time convergence" does not hold.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadsmc.studies.ablation import ablation_controller
from quadsmc.controllers import RBFNetwork
from quadsmc.scenario.files import load_scenario, scenario_from_dict
from quadsmc.simulation.loop import simulate
from quadsmc.analysis.theory import (TruthMissing, analyse_result, comparison_envelope, decay_fit,
                            finite_time_verdict, fit_ideal_weights, theorem2_constants,
                            theorem2_run, theorem3_constants, ultimate_bound)


def short(name="paper-shaped", duration=0.3):
    d = load_scenario(name).to_dict()
    d["simulation"]["duration"] = duration
    return scenario_from_dict(d)


# --- the scalar system ẋ = −a x + d ----------------------------------------------------------


A, DELTA, X0 = 2.0, 3.0, 4.0
T = np.linspace(0.0, 20.0, 20001)


def test_scalar_constant_disturbance_attains_the_limit():
    """d = δ: x(t) = δ/a + (x0 − δ/a) e^{−at}, so L → δ²/(2a²) = b/a exactly."""
    x = DELTA / A + (X0 - DELTA / A) * np.exp(-A * T)
    L = 0.5 * x ** 2
    b = DELTA ** 2 / (2 * A)                       # Young: x d ≤ (a/2) x² + d²/(2a)
    bound = ultimate_bound(L[0], A, b, T)
    assert bound.limit == pytest.approx(DELTA ** 2 / (2 * A ** 2))
    assert L[-1] == pytest.approx(bound.limit, rel=1e-8)
    assert np.all(L <= bound.solution + 1e-12)     # the middle term of (31) bounds L
    assert np.all(L <= bound.corrected + 1e-12)    # L ≤ max(L(0), b/a)
    assert bound.corrected == L[0]
    assert bound.printed < L[0]                    # (31)'s right-hand side fails at t = 0


def test_scalar_from_inside_the_bound_stays_below_limit():
    """From L(0) < b/a the corrected bound is b/a, and the printed L(0) − b/a is negative."""
    x0 = 0.1
    x = DELTA / A + (x0 - DELTA / A) * np.exp(-A * T)
    L = 0.5 * x ** 2
    bound = ultimate_bound(0.5 * x0 ** 2, A, DELTA ** 2 / (2 * A), T)
    assert bound.corrected == pytest.approx(bound.limit)
    assert np.all(L <= bound.corrected + 1e-12) and bound.printed < 0


def test_scalar_time_varying_disturbance_envelope():
    """d = δ sin(ωt): the comparison envelope with b(t) = d(t)²/(2a) bounds L; both bounded
    by δ²/(2a²) after the transient."""
    dt = 1e-4
    t = np.arange(0.0, 4.0, dt)
    d = DELTA * np.sin(5.0 * t)
    # exact solution of ẋ = −a x + d for d held over each step (ZOH): no integration error
    x = np.empty_like(t)
    x[0] = X0
    e = math.exp(-A * dt)
    for k in range(t.size - 1):
        x[k + 1] = e * x[k] + d[k] * (1 - e) / A
    L = 0.5 * x ** 2
    env = comparison_envelope(t, L[0], A, d ** 2 / (2 * A))
    assert np.all(L <= env * (1 + 1e-9) + 1e-15)
    assert env[-1] <= DELTA ** 2 / (2 * A ** 2) + 1e-9
    assert np.all(env <= max(L[0], DELTA ** 2 / (2 * A ** 2)) + 1e-12)


@settings(max_examples=60, deadline=None)
@given(L0=st.floats(0.0, 1e3), a=st.floats(1e-3, 1e2),
       b=st.one_of(st.just(0.0), st.floats(1e-6, 1e3)),
       w=st.floats(0.0, 1.0))
def test_comparison_solution_bounds_every_trajectory(L0, a, b, w):
    """Any L with L̇ = −aL + w·b (0 ≤ w ≤ 1, so L̇ ≤ −aL + b) stays below the comparison
    solution, which stays below max(L(0), b/a); the printed L(0) − b/a is below L(0) iff b > 0."""
    t = np.linspace(0.0, 5.0 / a, 200)
    L = (L0 - w * b / a) * np.exp(-a * t) + w * b / a          # exact solution
    bound = ultimate_bound(L0, a, b, t)
    tol = 1e-9 * (1.0 + L0 + b / a)
    assert np.all(L <= bound.solution + tol)
    assert np.all(bound.solution <= bound.corrected + tol)
    assert bound.solution[0] == pytest.approx(L0, abs=tol)
    assert (bound.printed < L0) == (b > 0)
    env = comparison_envelope(t, L0, a, np.full(t.size, b))
    np.testing.assert_allclose(env, bound.solution, rtol=1e-9, atol=tol)


def test_bound_without_rate_is_no_bound():
    b = ultimate_bound(1.0, 0.0, 1.0, T[:3])
    assert b.corrected == math.inf and np.all(np.isinf(b.solution))


# --- the constants from the paper's gains ----------------------------------------------------


def test_paper_constants():
    c2 = theorem2_constants(eta=20.0, xi1=1.5e-3, xi2=2e-3, mu=1e-3)
    assert c2.printed["2 eta_min - 1"] == 39.0 and c2.corrected["2 eta_min - 2"] == 38.0
    assert c2.a_corrected == pytest.approx(1.5e-6) and c2.binding == "mu xi1_min"
    days = c2.time_constant / 86400.0
    assert days == pytest.approx(1.0 / 1.5e-6 / 86400.0) and 7.5 < days < 8.0
    c3 = theorem3_constants(c=20.0, K=24.0, xi3=0.15, mu=1e-3)
    assert c3.a_corrected == pytest.approx(1.5e-4) and c3.binding == "mu xi3_min"
    assert c3.corrected["2 K_min - 1"] == 47.0 and c3.corrected["2 c_min"] == 40.0
    # per-channel gains: the minimum eigenvalue of the diagonal matrix
    assert theorem2_constants([20, 3, 20, 20], 1.0, 1.0, 100.0).a_corrected == 4.0


def _young_case(eta, dt=1e-5, n=20000):
    """S-dynamics at the equality case of both Young inequalities: ε_F = ε_g u = S."""
    t = np.arange(n) * dt
    S = 0.7 * np.exp(-(eta - 2.0) * t)                  # Ṡ = −ηS + ε_F + ε_g u = −(η − 2) S
    ch = np.zeros((1, n, 4))
    S4 = ch.copy()
    S4[0, :, 0] = S
    F_hat = ch.copy()
    F = S4.copy()                                       # ε_F = F − F̂ = S
    u = np.ones((1, n, 4))
    g0 = np.ones((1, n, 4))
    g_hat = np.full((1, n, 4), 2.0)                     # not the network: "given" mode
    g = g_hat + S4                                      # (g − ĝ) u = S
    return t, theorem2_run(t, S=S4, e=ch, de=ch, u=u, F=F, g=g, g0=g0, F_hat=F_hat,
                           g_hat=g_hat, net=RBFNetwork(), eta=eta, xi1=1.0, xi2=1.0,
                           mu=0.0, dt=dt)


def test_young_constant_is_two_eta_minus_two():
    eta = 20.0
    t, run = _young_case(eta)
    assert run.mode == "given"
    L, b = run.L[0], run.b[0]
    assert np.allclose(b, 2 * L)                        # ‖ε_F‖²/2 + ‖ε_g u‖²/2 = S²
    # the identity (29) and the finite difference agree
    np.testing.assert_allclose(run.rate_fd[0], run.rate_identity[0], rtol=2e-4)
    # corrected a = 2η − 2: the inequality holds with equality (tight)
    a_c = 2 * eta - 2
    excess_c = run.rate_identity[0] - (-a_c * L[:-1] + b[:-1])
    assert np.abs(excess_c).max() < 1e-12
    # printed a = 2η − 1: L̇ exceeds −aL + b by exactly L — the printed (30) is false here
    a_p = theorem2_constants(eta, 1.0, 1.0, 100.0).a_printed
    assert a_p == 2 * eta - 1
    excess_p = run.rate_identity[0] - (-a_p * L[:-1] + b[:-1])
    np.testing.assert_allclose(excess_p, L[:-1], rtol=1e-12)


# --- ideal weights and the weight replay ---------------------------------------------------


def test_ideal_fit_recovers_representable_weights():
    rng = np.random.default_rng(3)
    net = RBFNetwork()
    X = rng.uniform(-0.6, 0.6, size=(2, 400, 3, 2))
    zeta = net.activations(X.reshape(-1, 3, 2)).reshape(2, 400, 3, 5)
    W = rng.normal(size=(2, 3, 5))
    eps = 0.01 * rng.standard_normal((2, 400, 3))
    fit = fit_ideal_weights(zeta, np.einsum("bnim,bim->bni", zeta, W) + eps, rcond=1e-12)
    assert np.all(fit.rank == 5)
    # the residual is the part of ε orthogonal to the columns of ζ
    assert np.sqrt(np.mean(fit.residual ** 2)) == pytest.approx(0.01, rel=0.05)
    assert np.all(fit.r2 > 0.99)


def test_replayed_weights_reproduce_logged_estimates():
    """The network replay is the controller's own law: F̂, ĝ, D̂ to rounding, "network" mode."""
    r = simulate(short(duration=0.3), log_signals=True)
    th = analyse_result(r)
    assert th.theorem2.mode == "network" and th.theorem2.est_mismatch < 1e-10
    assert th.theorem3.mode == "network" and th.theorem3.est_mismatch < 1e-10
    # L1 along the run stays inside its comparison envelope; ĝ never floored here
    assert np.all(th.theorem2.L <= th.theorem2.envelope() * (1 + 1e-9))
    assert th.theorem2.floor_fraction[0] == 0.0
    # (29) against the finite difference of L1: the derivation holds step by step
    T2 = th.theorem2
    dev = np.abs(T2.rate_fd - T2.rate_identity)
    assert np.median(dev) < 1e-2 * np.median(np.abs(T2.rate_fd))


def test_missing_truth_is_reported():
    r = simulate(short(duration=0.02), log_signals=("att_ref", "att.S"))
    with pytest.raises(TruthMissing, match="truth"):
        analyse_result(r)


# --- decay fits -----------------------------------------------------------------------------


def test_decay_fit_exponential_closed_form():
    t = np.linspace(0.0, 2.0, 4001)
    f = decay_fit(t, -3.0 * np.exp(-12.0 * t) * np.cos(0.0 * t))
    assert f.rate == pytest.approx(12.0, rel=1e-9)
    assert f.t_band == pytest.approx(math.log(1e3) / 12.0, abs=1e-3)
    assert f.t_band_exponential == pytest.approx(math.log(1e3) / 12.0)
    assert f.t_zero_finite == pytest.approx(1.0 / (12.0 * 0.4))
    assert f.rate_ratio == pytest.approx(1.0, abs=0.02)
    assert finite_time_verdict(f)[0] == "does not hold"


def test_decay_fit_finite_time_closed_form():
    """ẏ = −k y^α: y^(1−α) = y0^(1−α) − k(1−α)t, reaching the band at a known time."""
    k, alpha, y0 = 4.0, 0.5, 1.0
    t = np.linspace(0.0, 1.0, 20001)
    y = np.clip(y0 ** (1 - alpha) - k * (1 - alpha) * t, 0.0, None) ** (1 / (1 - alpha))
    f = decay_fit(t, y, alpha=alpha)
    t_band = (1 - 1e-3 ** (1 - alpha)) * y0 ** (1 - alpha) / (k * (1 - alpha))
    assert f.t_band == pytest.approx(t_band, abs=1e-4)
    assert f.rate_ratio == pytest.approx(10 ** (2 * (1 - alpha)), rel=0.05)
    assert finite_time_verdict(f)[0] == "holds"


def test_decay_never_reaching_the_band():
    t = np.linspace(0.0, 1.0, 1001)
    f = decay_fit(t, 0.01 + np.exp(-10 * t))
    assert math.isinf(f.t_band) and f.residual == pytest.approx(0.01 / 1.01, rel=0.05)
    verdict, why = finite_time_verdict(f)
    assert verdict == "does not hold" and "never" in why


@pytest.mark.parametrize("kw", [{"band": 0.0}, {"band": 1.5}, {"alpha": 1.0}])
def test_decay_fit_bad_options(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        decay_fit(np.arange(3.0), np.ones(3), **kw)


# --- exact estimates: ε = 0 ---------------------------------------------------------------


def test_exact_estimates_give_exponential_decay_at_two_eta():
    """The oracle of the ablation hands NN-FISMC the truth: ε = 0 on z and ψ."""
    sc = short(duration=0.4)
    r = simulate(sc, ablation_controller("nn-fismc", "oracle", sc), log_signals=True)
    T2 = analyse_result(r).theorem2
    assert T2.mode == "given"
    # no weight terms in L1, so a1 = 2η − 2 = 38 (not μξ1): a tight envelope, and it holds
    assert T2.constants.a_corrected == 38.0
    assert np.all(T2.L <= T2.envelope() * (1 + 1e-6))
    # On z and ψ the oracle is exact up to the disturbance's sampling time (mid-step against
    # the truth's step start, ≈ 0.01 m/s²); on φ, θ its Ω_r is the previous step's, so the
    # gyroscopic term differs while the rotor speeds change fast: measured there, not ε = 0.
    sig = r.signals
    keep = [0, 3]
    sub = {k: sig[f"att.{k}"][..., keep] for k in ("S", "e", "de", "F_hat", "g_hat")}
    assert np.abs(sig["truth.F"][..., keep] - sub["F_hat"]).max() < 0.01
    run = theorem2_run(T2.t, S=sub["S"], e=sub["e"], de=sub["de"], u=r.u_cmd[..., keep],
                       F=sig["truth.F"][..., keep], g=sig["truth.g"][..., keep],
                       g0=np.ones_like(sub["S"]), F_hat=sub["F_hat"], g_hat=sub["g_hat"],
                       net=RBFNetwork(), eta=20.0, xi1=1.5e-3, xi2=2e-3, mu=1e-3, dt=1e-3)
    assert run.mode == "given" and run.b_sup[0] < 1e-3 * run.L0[0]
    # ε = 0: Ṡ = −ηS, so L1 = ½SᵀS = L1(0) e^{−2ηt} and S decays exponentially at η
    assert decay_fit(run.t, run.L[0]).rate == pytest.approx(40.0, rel=0.03)
    for c in range(2):
        f = decay_fit(run.t, sub["S"][0, :, c])
        assert f.rate == pytest.approx(20.0, rel=0.03)
        assert f.t_band == pytest.approx(math.log(1e3) / 20.0, rel=0.03)
        assert f.rate_ratio == pytest.approx(1.0, abs=0.1)
        assert finite_time_verdict(f)[0] == "does not hold"
    assert np.all(run.L <= run.envelope() * (1 + 1e-6))


def test_exact_disturbance_estimate_leaves_only_the_cascade_coupling():
    """NN-BFTSMC with D̂ = D (the ablation's oracle): ε_D ≈ 0, so b2 ≈ 0, and what drives L3
    is the term Theorem 3 leaves out — the attitude loop's lag behind the commanded tilt. The
    identity (45) matches the finite difference only with that term."""
    sc = short(duration=4.0)
    r = simulate(sc, ablation_controller("nn-bftsmc", "oracle", sc), log_signals=True)
    T3 = analyse_result(r).theorem3
    assert T3.mode == "given" and T3.b_sup[0] < 1e-5
    ok = ~T3.broken[0, :-1]                      # steps the tilt limit left alone
    assert ok.sum() > 100                        # (measured: tilt-limited 95 % of 4 s)
    scale = np.median(np.abs(T3.rate_fd[0, ok]))
    dev = np.median(np.abs(T3.rate_fd[0] - T3.rate_identity[0])[ok]) / scale
    dev_paper = np.median(np.abs(T3.rate_fd[0] - T3.rate_identity[0]
                                 + T3.rate_extra["coupling"][0])[ok]) / scale
    assert dev < 0.05 and dev_paper > 10 * dev   # measured 0.036 and 1.16
    # with ε_D = 0 and L3(0) = 0 (the shaped reference starts at the vehicle), Theorem 3
    # alone predicts L3 ≡ 0; the run's L3 grows: the bound fails for the cascade
    assert T3.L0[0] == 0.0 and T3.L[0].max() > 1e-3
    assert np.mean(T3.L[0] <= T3.envelope()[0] * (1 + 1e-9)) < 0.5


# --- the study outputs ------------------------------------------------------------------------


def test_write_theory_outputs(tmp_path):
    """Fig. 8, theory.md and theory.csv from short runs of the three variants."""
    import pandas as pd

    from quadsmc.studies.paper_setup import _with_controller
    from quadsmc.studies.paper_setup import study_scenarios
    from quadsmc.report.claims import PROPOSED
    from quadsmc.report.claims import VERDICTS
    from quadsmc.report.theory import FINITE_TIME_CLAIM
    from quadsmc.studies.theory import write_theory
    from quadsmc.simulation.loop import simulate_scenarios

    scs = [_with_controller(sc, PROPOSED, {}) for sc in study_scenarios(0.3)]
    for sc, r in zip(scs, simulate_scenarios(scs, log_signals=True)):
        r.save(tmp_path / sc.name / f"{PROPOSED}.nc")
    files, claims = write_theory(tmp_path, [sc.name for sc in scs])
    names = [sc.name for sc in scs]
    assert {c.variant for c in claims} == {*names, *(f"{n} (ε = 0)" for n in names)}
    assert all(c.verdict in VERDICTS and c.claim == "finite-time" for c in claims)
    for sc in scs:
        assert (tmp_path / sc.name / "fig8.png").stat().st_size > 1000
    text = (tmp_path / "theory.md").read_text()
    assert FINITE_TIME_CLAIM in text and "## Theorem 2" in text and "## Theorem 3" in text
    assert "With exact estimates (ε = 0)" in text
    table = pd.read_csv(tmp_path / "theory.csv")
    a = table[(table.quantity == "a (corrected)") & (table.theorem == "2")]["value"].astype(float)
    assert np.allclose(a, 1.5e-6)
    held = table[table.quantity == "printed bound holds at t = 0"]["value"]
    assert set(held) <= {"yes", "no"} and len(held) == 2 * len(scs)


def test_cli_theory_on_a_results_file(tmp_path):
    from click.testing import CliRunner

    from quadsmc.cli import cli

    r = simulate(short(duration=0.2), log_signals=True)
    path = r.save(tmp_path / "run" / "results.h5")
    out = CliRunner().invoke(cli, ["theory", str(path), "--out", str(tmp_path / "th")])
    assert out.exit_code == 0, out.output
    assert "finite-time convergence, paper-shaped:" in out.output
    for name in ("theory.md", "theory.csv", "fig8.png", "fig8.svg"):
        assert (tmp_path / "th" / name).stat().st_size > 0
    batch = simulate(short(duration=0.1), batch=2, log_signals=True).save(tmp_path / "b" / "results.h5")
    out = CliRunner().invoke(cli, ["theory", str(batch)])
    assert out.exit_code == 0, out.output
    assert (tmp_path / "b" / "member-1" / "fig8.png").exists()
    assert "paper-shaped #1" in (tmp_path / "b" / "theory.md").read_text()
    out = CliRunner().invoke(cli, ["theory", str(batch), "--oracle"])
    assert out.exit_code == 2 and "batch of 2" in out.output
    bad = tmp_path / "bad.h5"
    bad.write_text("not hdf5")
    out = CliRunner().invoke(cli, ["theory", str(bad)])
    assert out.exit_code == 2 and "bad.h5" in out.output and "expected" in out.output
    assert "Traceback" not in out.output


def test_diverged_run_is_analysed_up_to_the_divergence():
    import dataclasses

    r = simulate(short(duration=0.2), log_signals=True)
    k = 120
    cut = dataclasses.replace(r, diverged=np.array([True]), diverged_at=np.array([k * 1e-3]),
                              signals={n: np.where(np.arange(v.shape[1])[(None, slice(None))
                                                   + (None,) * (v.ndim - 2)] >= k, np.nan, v)
                                       for n, v in r.signals.items()})
    th = analyse_result(cut)
    assert th.theorem2.t.size == k and np.all(np.isfinite(th.theorem2.L))
    assert any("divergence" in n for n in th.notes)
    early = dataclasses.replace(cut, diverged_at=np.array([1e-3]))
    with pytest.raises(ValueError, match="diverged"):
        analyse_result(early)
