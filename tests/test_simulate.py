"""The simulation loop: PID flies, divergence is caught per member, runs are reproducible."""

import copy
import warnings

import numpy as np
import pytest

from quadsmc import (Disturbance, apply_uncertainty, load_results, load_scenario, make_controller,
                     scenario_from_dict, simulate)
from quadsmc.scenario.references import prefilter

HOVER = load_scenario("hover")


def short(sc, duration, **sim):
    return sc.model_copy(update={"simulation": sc.simulation.model_copy(
        update={"duration": duration, **sim})})


def test_pid_holds_hover_within_1cm():
    res = simulate(HOVER)
    assert res.success
    late = res.t >= 5.0
    err = np.linalg.norm(res.x[0, late, 0:3] - res.ref.r[late, 0:3], axis=1)
    assert err.max() < 0.01


def test_pid_rejects_constant_disturbance_without_steady_error():
    sc = scenario_from_dict({"name": "d", "simulation": {"duration": 12.0, "dt": 0.002},
                             "initial": {"state": [0, 0, 1] + [0] * 9},
                             "reference": {"z": 1}, "disturbance": {"x": 0.5, "z": -1.0}})
    res = simulate(sc)
    late = res.t >= 10.0
    assert np.abs(res.x[0, late, 0]).max() < 5e-3  # the integral removes the offset
    assert np.abs(res.x[0, late, 2] - 1).max() < 5e-3


def test_results_round_trip(tmp_path):
    res = simulate(short(HOVER, 0.2))
    path = res.save(tmp_path / "r.nc")
    back = load_results(path)
    for name in ("t", "x", "u", "u_cmd", "infeasible", "diverged"):
        assert np.array_equal(getattr(back, name), getattr(res, name))
    assert back.meta["scenario"]["name"] == "hover"
    assert back.meta["quadsmc_version"]
    assert set(back.signals) == set(res.signals)
    assert back.metrics().equals(res.metrics())


def test_same_seed_is_bit_identical_and_noise_depends_on_seed():
    sc = short(HOVER, 0.5)
    sc = sc.model_copy(update={"sensors": sc.sensors.model_copy(update={"noise_std": [1e-3] * 12})})
    a, b = simulate(sc), simulate(sc)
    assert np.array_equal(a.x, b.x)
    c = simulate(sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"seed": 1})}))
    assert not np.array_equal(a.x, c.x)


def test_batch_members_are_independent():
    sc = short(HOVER, 0.5)
    rng = np.random.default_rng(0)
    B = 20
    factors = {"m": rng.uniform(0.8, 1.2, B), "Ix": rng.uniform(0.8, 1.2, B)}
    params = apply_uncertainty(sc.nominal_params(), factors)
    x0 = np.tile(sc.initial.state, (B, 1)) + rng.normal(scale=0.05, size=(B, 12))
    batch = simulate(sc, batch=B, params=params, x0=x0)
    for k in (0, 7, 19):
        pk = apply_uncertainty(sc.nominal_params(), {n: float(v[k]) for n, v in factors.items()})
        alone = simulate(sc, params=pk, x0=x0[k])
        assert np.array_equal(alone.x[0], batch.x[k])


def test_divergence_freezes_only_the_bad_member():
    sc = short(HOVER, 1.0)
    d = Disturbance({"phi": "1"}, scale=np.array([[0, 0, 0, 0, 0, 0], [0, 0, 0, 5e4, 0, 0.0]]))
    res = simulate(sc, batch=2, disturbance=d)
    assert res.diverged.tolist() == [False, True]
    assert res.status == "partial"
    assert 0 < res.diverged_at[1] < 1.0 and np.isnan(res.diverged_at[0])
    assert "pi/2" in res.diverged_reason[1]
    k = int(np.searchsorted(res.t, res.diverged_at[1]))
    assert np.all(res.x[1, k + 1:] == res.x[1, -1])  # frozen
    m = res.metrics()
    dv = m[(m.metric == "diverged")].set_index("member")["value"]
    assert dv.tolist() == [0.0, 1.0]
    rm = m[(m.metric == "rmse") & (m.channel == "x")].set_index("member")["value"]
    assert np.isfinite(rm[0]) and np.isnan(rm[1])


@pytest.mark.parametrize("compiled", ["1", "0"])
def test_a_diverged_members_logs_do_not_depend_on_its_batch(monkeypatch, compiled):
    """After its divergence a member's inputs, signals and saturation read as they do when it
    flies alone (where the loop stops): so a run's metrics never depend on its batch-mates."""
    from quadsmc.simulation.compiled import ENV_COMPILED

    monkeypatch.setenv(ENV_COMPILED, compiled)
    sc = short(load_scenario("paper-rotors"), 1.0)
    bad = np.array([[0, 0, 0, 5e4, 0, 0.0]])
    both = simulate(sc, batch=2, log_signals=True, disturbance=Disturbance(
        {"phi": "1"}, scale=np.vstack([np.zeros((1, 6)), bad])))
    alone = simulate(sc, batch=1, log_signals=True,
                     disturbance=Disturbance({"phi": "1"}, scale=bad))
    assert both.diverged.tolist() == [False, True] and alone.status == "failed"
    for name in ("u", "u_cmd", "infeasible", "saturated"):
        a, b = getattr(alone, name)[0], getattr(both, name)[1]
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), name
    for name, a in alone.signals.items():
        assert np.array_equal(a[0], both.signals[name][1], equal_nan=a.dtype.kind == "f"), name
    m1, m2 = alone.metrics(), both.member(1).metrics()
    assert np.array_equal(m1["value"], m2["value"], equal_nan=True)


@pytest.mark.parametrize("threads", [1, 2])
def test_members_diverging_at_different_times_read_as_flown_alone(monkeypatch, threads):
    """Members diverging in different chunks, amid members that fly on (the compiled loop
    stops flying each after the chunk it diverged in), and a batch whose members all diverge
    at different times: every member's state, inputs, signals and metrics are the bits it
    gives alone and on the Python loop, and an all-diverged batch stops where the last did."""
    from quadsmc.simulation.compiled import ENV_COMPILED

    sc = short(load_scenario("paper-rotors"), 3.0)
    # Roll kicks that tip members 1 and 3 over early, member 4 late; 0 and 2 fly through.
    kick = np.zeros((5, 6))
    kick[[1, 3, 4], 3] = [5e4, 2e4, 0.0]
    dist = lambda scale: Disturbance({"phi": "step(t - 0.3)", "theta": "step(t - 2.2)"},  # noqa: E731
                                     scale=scale)
    kick[4, 4] = 5e4
    runs = {}
    for loop in ("1", "0"):
        monkeypatch.setenv(ENV_COMPILED, loop)
        runs[loop] = simulate(sc, batch=5, log_signals=True, disturbance=dist(kick),
                              threads=threads)
    res = runs["1"]
    assert res.diverged.tolist() == [False, True, False, True, True]
    assert res.diverged_at[1] < 1.0 and res.diverged_at[3] < 1.0 and res.diverged_at[4] > 2.0
    monkeypatch.setenv(ENV_COMPILED, "1")
    for b in range(5):
        alone = simulate(sc, batch=1, log_signals=True, disturbance=dist(kick[b:b + 1]))
        for other in (alone, runs["0"].member(b)):
            me = res.member(b)
            for name in ("x", "u", "u_cmd", "infeasible", "saturated"):
                a, c = getattr(other, name), getattr(me, name)
                assert np.array_equal(a, c, equal_nan=a.dtype.kind == "f"), (b, name)
            for name, a in other.signals.items():
                assert np.array_equal(a, me.signals[name], equal_nan=a.dtype.kind == "f"), \
                    (b, name)
            assert np.array_equal(other.metrics()["value"], me.metrics()["value"],
                                  equal_nan=True), b
    # every member diverged: mid-run, and (2.4 s) the last one in the run's last chunk
    for length in (3.0, 2.4):
        s2 = short(load_scenario("paper-rotors"), length)
        monkeypatch.setenv(ENV_COMPILED, "1")
        every = simulate(s2, batch=3, log_signals=True, disturbance=dist(kick[[1, 3, 4]]),
                         threads=threads)
        monkeypatch.setenv(ENV_COMPILED, "0")
        python = simulate(s2, batch=3, log_signals=True, disturbance=dist(kick[[1, 3, 4]]))
        assert every.status == python.status == "failed", (length, every.status)
        for name in ("x", "u", "u_cmd", "infeasible", "saturated"):
            a, c = getattr(python, name), getattr(every, name)
            assert np.array_equal(a, c, equal_nan=a.dtype.kind == "f"), (length, name)


def test_position_bound_divergence():
    sc = scenario_from_dict({"name": "p", "simulation": {"duration": 2.0, "dt": 0.001,
                                                         "divergence_bound": 0.5},
                             "initial": {"state": [0, 0, 1] + [0] * 9}, "reference": {"z": 1},
                             "disturbance": {"x": "20"}})
    res = simulate(sc)
    assert res.diverged[0] and "bound" in res.diverged_reason[0]
    assert res.status == "failed"


def test_ideal_actuators_report_infeasible_commands():
    sc = scenario_from_dict({"name": "i", "simulation": {"duration": 1.0, "dt": 0.001},
                             "initial": {"state": [0, 0, 1] + [0] * 9},
                             "reference": {"z": 1, "psi": "3*sin(20*t)"}})
    res = simulate(sc)
    frac = res.metrics().query("metric == 'infeasible_fraction'")["value"].iloc[0]
    assert 0 < frac <= 1


@pytest.mark.parametrize("gains", ["paper", "auto"])
def test_rotors_mode_saturates_and_still_flies(gains):
    """With the PID's default gains the recovery saturates the rotors; the vehicle-scaled
    gains (the rotors-mode default) stay within them. Both fly."""
    sc = HOVER.model_copy(update={
        "actuators": HOVER.actuators.model_copy(update={"mode": "rotors", "tau_m": 0.02}),
        "controller": HOVER.controller.model_copy(update={"gains": gains})})
    res = simulate(short(sc, 5.0))
    assert res.saturated.any() == (gains == "paper")
    assert res.success
    assert np.abs(res.x[0, -1, 0:3] - res.ref.r[-1, 0:3]).max() < 0.05


def test_controller_state_copy_reproduces_the_rest_of_a_run():
    sc = short(HOVER, 0.3)
    ctrl = make_controller("pid", sc.nominal_params(), sc.simulation.dt)
    state = ctrl.init(1)
    x = np.array([sc.initial.state])
    ref = sc.reference_model().sample(np.array([0.0]))
    for k in range(10):
        ctrl.step(k * 1e-3, x, ref, state)
    snap = copy.deepcopy(state)
    u1, _ = ctrl.step(0.01, x, ref, state)
    u2, _ = ctrl.step(0.01, x, ref, snap)
    assert np.array_equal(u1, u2)


def test_prefilter_matches_closed_form_step_response():
    t = np.arange(0, 5, 1e-3)
    y, dy, ddy = prefilter(t, np.full((t.size, 1), 2.0), 3.0, y0=np.zeros(1))
    w = 3.0
    assert np.allclose(y[:, 0], 2 * (1 - (1 + w * t) * np.exp(-w * t)), atol=1e-12)
    assert np.allclose(dy[:, 0], 2 * w**2 * t * np.exp(-w * t), atol=1e-10)
    assert np.allclose(ddy[:, 0], 2 * w**2 * (1 - w * t) * np.exp(-w * t), atol=1e-9)


def test_reference_derivatives_are_symbolic():
    sc = load_scenario("paper-literal")
    t = np.linspace(0, 20, 101)
    tr = sc.reference_model().sample(t)
    assert np.allclose(tr.dr[:, 2], 0.8 * np.cos(0.8 * t))
    assert np.allclose(tr.ddr[:, 3], -0.125 * np.sin(0.5 * t))
    assert np.all(tr.dr[:, 0] == 0)


def test_control_every_runs_controller_slower():
    sc = short(HOVER, 2.0, dt=0.001, control_every=4)
    res = simulate(sc)
    assert res.x.shape[1] == 501
    assert res.success


@pytest.mark.parametrize("bad", [0, -3])
def test_bad_batch(bad):
    with pytest.raises(ValueError, match="batch"):
        simulate(HOVER, batch=bad)


def test_scenarios_in_one_batch_equal_separate_runs():
    from quadsmc.simulation.loop import simulate_scenarios

    base = short(HOVER, 0.5)
    other = base.model_copy(update={
        "name": "other",
        "reference": base.reference.model_copy(update={"x": "0.3*sin(t)", "prefilter_omega": 3.0,
                                                      "prefilter_channels": ["x", "y"]}),
        "disturbance": base.disturbance.model_copy(update={"z": "cos(3*t)"}),
        "uncertainty": base.uncertainty.model_copy(update={"delta": 0.2}),
    })
    from quadsmc.scenario.references import PrefilterWarning

    with pytest.warns(PrefilterWarning, match="reference.x = '0.3"):  # a smooth x, prefiltered
        together = simulate_scenarios([base, other])
    for sc, res in zip((base, other), together):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PrefilterWarning)
            alone = simulate(sc)
        assert np.array_equal(alone.x, res.x)
        assert np.array_equal(alone.u, res.u)
        assert res.meta["scenario"]["name"] == sc.name
        assert res.metrics().equals(alone.metrics())


def test_log_signals_subset():
    res = simulate(short(HOVER, 0.05), log_signals=("att_ref", "tilt_limited"))
    assert set(res.signals) == {"att_ref", "tilt_limited"}
    assert not simulate(short(HOVER, 0.05), log_signals=False).signals


def test_metrics_of_a_member_do_not_depend_on_the_batch():
    sc = short(HOVER, 1.0)
    rng = np.random.default_rng(5)
    B = 9
    x0 = np.tile(sc.initial.state, (B, 1)) + rng.normal(scale=0.05, size=(B, 12))
    batch = simulate(sc, batch=B, x0=x0).metrics()
    alone = simulate(sc, x0=x0[4]).metrics()
    mine = batch[batch.member == 4].drop(columns="member").reset_index(drop=True)
    assert np.array_equal(mine["value"].to_numpy(), alone["value"].to_numpy(), equal_nan=True)


def test_written_files_get_ordinary_permissions(tmp_path):
    import os
    import stat

    path = simulate(short(HOVER, 0.01)).save(tmp_path / "r.nc")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask
