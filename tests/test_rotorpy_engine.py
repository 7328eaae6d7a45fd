"""The compiled RotorPy engine against RotorPy itself: one step, a closed-loop flight, a
benchmark cell, and its bad input."""

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytestmark = pytest.mark.rotorpy
pytest.importorskip("rotorpy")

from quadsmc import load_scenario, simulate  # noqa: E402
from quadsmc.plants.rotorpy import (  # noqa: E402
    ROTORPY_VEHICLES,
    _faulty_multirotor,
    _pack_state,
    _unpack_state,
    rotorpy_vehicle,
    RotorPy,
)
from quadsmc.plants.rotorpy_engine import pack_vehicles, step_batch  # noqa: E402
from quadsmc.scenario.files import ScenarioError, scenario_from_dict  # noqa: E402
from quadsmc.studies.benchmark import load_task  # noqa: E402
from quadsmc.studies.draws import simulate_runs  # noqa: E402

#: Agreement asked of one step, relative to each component (measured: ≤ 2.2e-14).
REL = 1e-10
#: Agreement asked of a 2 s closed-loop flight's positions, m (measured: 1.1e-16 m).
FLIGHT_TOL = 1e-8


def _members(vehicle, rng, batch, faults, wind):
    """``batch`` members of ``vehicle`` (each its own mass, inertia and drag), a random state
    and command each, and their faults; as (params, states, commands, fault arrays)."""
    qp = rotorpy_vehicle(vehicle)
    params, states, cmds = [], [], []
    wmax = qp["rotor_speed_max"]
    for _ in range(batch):
        p = dict(qp)
        for k in ("mass", "Ixx", "Iyy", "Izz", "k_d", "k_z", "c_Dx", "c_Dy", "c_Dz"):
            p[k] = qp[k] * rng.uniform(0.8, 1.2)
        q = rng.standard_normal(4)
        q *= rng.uniform(0.95, 1.05) / np.linalg.norm(q)  # RotorPy normalises inside
        states.append(np.concatenate([
            rng.uniform(-3, 3, 3), rng.uniform(-4, 4, 3), q, rng.uniform(-6, 6, 3),
            rng.uniform(-4, 4, 3) if wind else np.zeros(3), rng.uniform(0, wmax, 4)]))
        cmds.append(rng.uniform(-0.1 * wmax, 1.1 * wmax, 4))  # beyond the limits: clipped
        params.append(p)
    fault = {}
    if faults:
        m = np.array([p["mass"] for p in params])
        fault = {"mass": m * rng.uniform(1.0, 1.5, batch),
                 "force": rng.uniform(-1, 1, (batch, 3)) * m[:, None] * 2,
                 "extra_moment": rng.uniform(-1, 1, (batch, 3)) * qp["Ixx"] * 30,
                 "rotor_scale": np.sqrt(1 - rng.uniform(0, 0.5, (batch, 4)))}
    return params, np.array(states), np.array(cmds), fault


def _rotorpy_step(params, s, cmd, dt, fault, b):
    """Member ``b`` through RotorPy's own ``Multirotor.step``, with the plant's fault hooks."""
    v = _faulty_multirotor()(params[b], control_abstraction="cmd_motor_speeds", aero=True)
    if fault:
        v.mass = fault["mass"][b]
        v.weight = np.array([0.0, 0.0, -v.mass * v.g]) + fault["force"][b]
        v.extra_moment = fault["extra_moment"][b]
        v.rotor_scale = fault["rotor_scale"][b]
    st_ = v.step(_unpack_state(s[b].copy()), {"cmd_motor_speeds": cmd[b]}, dt)
    return _pack_state(st_)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(ROTORPY_VEHICLES), st.integers(0, 2**32 - 1), st.booleans(),
       st.booleans(), st.sampled_from([0.001, 0.002, 0.01]))
def test_one_step_agrees_with_rotorpy(vehicle, seed, faults, wind, dt):
    rng = np.random.default_rng(seed)
    params, s, cmd, fault = _members(vehicle, rng, 3, faults, wind)
    out, ok = step_batch(pack_vehicles(params), s, cmd, dt, **fault)
    assert ok.all()
    for b in range(3):
        ref = _rotorpy_step(params, s, cmd, dt, fault, b)
        d = np.abs(out[b] - ref)
        assert np.all(d <= REL * np.abs(ref)), (b, np.max(d / np.maximum(np.abs(ref), 1e-300)))


def test_a_long_step_with_rejections_agrees_with_rotorpy():
    """50 ms on the hummingbird (τ_m = 5 ms) from a hard state: SciPy takes many steps and
    rejects some (counted on solve_ivp itself); the port follows it."""
    from scipy.integrate import solve_ivp

    rng = np.random.default_rng(3)
    params, s, cmd, _ = _members("hummingbird", rng, 1, False, True)
    cmd[0] = [0.0, 1500.0, 0.0, 1500.0]
    v = _faulty_multirotor()(params[0], control_abstraction="cmd_motor_speeds", aero=True)
    sol = solve_ivp(lambda t, y: v._s_dot_fn(t, y, cmd[0]), (0.0, 0.05), s[0])
    accepted = sol.t.size - 1
    assert accepted > 3 and sol.nfev > 2 + 6 * accepted  # more stages than accepted: rejections
    out, ok = step_batch(pack_vehicles(params), s, cmd, 0.05)
    ref = _rotorpy_step(params, s, cmd, 0.05, {}, 0)
    assert ok.all() and np.all(np.abs(out[0] - ref) <= REL * np.abs(ref))


def test_inactive_members_are_untouched_and_bad_states_are_refused():
    rng = np.random.default_rng(5)
    params, s, cmd, _ = _members("crazyflie", rng, 3, False, False)
    s[2, 0] = np.nan  # solve_ivp raises on a non-finite initial state
    out, ok = step_batch(pack_vehicles(params), s, cmd, 0.002,
                         active=np.array([True, False, True]))
    assert ok.tolist() == [True, True, False]
    assert np.array_equal(out[1], s[1]) and np.isnan(out[2]).all()
    with pytest.raises(ValueError, match=r"motor_noise_std = 1\.0"):
        pack_vehicles([{**params[0], "motor_noise_std": 1.0}])


def test_se3_step_flight_is_the_same_on_both_engines():
    sc = load_scenario("step-1m")
    sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"duration": 2.0})})
    runs = {e: simulate(sc, "se3", plant=RotorPy("hummingbird", engine=e), log_signals=False)
            for e in ("rotorpy", "compiled")}
    a, b = runs["rotorpy"], runs["compiled"]
    assert a.status == b.status == "finished"
    assert np.max(np.abs(a.x[..., :3] - b.x[..., :3])) <= FLIGHT_TOL
    assert np.max(np.abs(a.x[..., 0])) > 0.5  # it flew the step
    assert a.meta["plant"]["engine"] == "rotorpy" and b.meta["plant"]["engine"] == "compiled"


def test_a_benchmark_cell_scores_the_same_on_both_engines():
    """Part of the hummingbird's `motor-loss` cell (faults, the 20 % draw, sensor noise)."""
    tables = {}
    for e in ("rotorpy", "compiled"):
        sc = load_task("motor-loss", "hummingbird", quick=True, rotorpy_engine=e)
        assert sc.rotorpy.engine == e
        sc = sc.model_copy(update={
            "simulation": sc.simulation.model_copy(update={"duration": 0.8}),
            "faults": sc.faults.model_copy(update={"motor_loss_t": 0.3})})
        tables[e] = simulate_runs(sc, "se3", [0, 1], seed=0)
    a, b = tables["rotorpy"], tables["compiled"]
    assert a[["run", "channel", "metric"]].equals(b[["run", "channel", "metric"]])
    np.testing.assert_allclose(b["value"], a["value"], rtol=1e-9, atol=1e-12)


def test_a_bad_engine_is_named():
    with pytest.raises(ScenarioError, match=r"rotorpy\.engine = 'fast'"):
        scenario_from_dict({"name": "x", "simulation": {"duration": 1.0, "dt": 0.001},
                            "rotorpy": {"engine": "fast"}})


def test_the_cli_exits_2_on_a_bad_engine(tmp_path):
    f = tmp_path / "sc.toml"
    f.write_text('name = "x"\n[simulation]\nduration = 0.2\ndt = 0.001\n[rotorpy]\n'
                 'engine = "fast"\n')
    r = subprocess.run([sys.executable, "-m", "quadsmc.cli", "simulate", str(f), "--plant",
                        "rotorpy"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "rotorpy.engine = 'fast'" in r.stderr
    assert "Traceback" not in r.stderr
