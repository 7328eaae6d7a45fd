"""quadsmc controllers on RotorPy: conversions, sign conventions, the adapter, flights, CLI."""

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import quadsmc
from quadsmc.model.plant import quad_rhs
from quadsmc.plants.rotorpy import RotorPyController, ScenarioTrajectory, allocation_matrix, body_rates_from_euler_rates, ctbm_from_u, euler_from_quat, euler_rates_from_body_rates, quad_params_from_rotorpy, quat_from_euler, rotorpy_scenario, rotorpy_state, rotorpy_vehicle, state_from_rotorpy, RotorPy
from quadsmc.scenario.wind import make_wind

pytestmark = pytest.mark.rotorpy
pytest.importorskip("rotorpy")

from rotorpy.vehicles.multirotor import Multirotor  # noqa: E402

PAPER = "nn-bftsmc+nn-fismc"
angle = st.floats(-1.5, 1.5)
yaw = st.floats(-3.1, 3.1)
rate = st.floats(-5, 5)


@settings(max_examples=200, deadline=None)
@given(angle, angle, yaw)
def test_euler_quaternion_round_trip(phi, theta, psi):
    e = np.array([phi, theta, psi])
    assert np.allclose(euler_from_quat(quat_from_euler(e)), e, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(angle, angle, yaw)
def test_quaternion_is_zyx_body_to_world(phi, theta, psi):
    def rot(axis, a):
        return Rotation.from_rotvec(a * np.eye(3)[axis]).as_matrix()

    R = Rotation.from_quat(quat_from_euler([phi, theta, psi])).as_matrix()
    assert np.allclose(R, rot(2, psi) @ rot(1, theta) @ rot(0, phi))


@settings(max_examples=200, deadline=None)
@given(angle, angle, yaw, rate, rate, rate)
def test_euler_rate_body_rate_round_trip(phi, theta, psi, a, b, c):
    e, de = np.array([phi, theta, psi]), np.array([a, b, c])
    w = body_rates_from_euler_rates(e, de)
    assert np.allclose(euler_rates_from_body_rates(e, w), de, atol=1e-7 * (1 + np.abs(w).max()))


@settings(max_examples=50, deadline=None)
@given(angle, angle, yaw, rate, rate, rate)
def test_body_rates_are_the_attitude_kinematics(phi, theta, psi, a, b, c):
    """ω from the formula equals vee(Rᵀ Ṙ) by central differences along e(t) = e + t ė."""
    e, de, h = np.array([phi, theta, psi]), np.array([a, b, c]), 1e-6
    Rm, Rp = (Rotation.from_quat(quat_from_euler(e + s * h * de)) for s in (-1, 1))
    w_fd = (Rm.inv() * Rp).as_rotvec() / (2 * h)
    assert np.allclose(body_rates_from_euler_rates(e, de), w_fd, atol=1e-5)


def test_state_round_trip_and_yaw_unwrap():
    x = np.array([1, 2, 3, 0.2, -0.3, 3.0, 0.1, 0.2, 0.3, 0.4, -0.5, 0.6])
    st_ = rotorpy_state(x, np.zeros(4))
    assert np.allclose(state_from_rotorpy(st_), x)
    st_["q"] = quat_from_euler([0.0, 0.0, -3.1])
    assert state_from_rotorpy(st_, psi_prev=3.1)[5] == pytest.approx(2 * np.pi - 3.1)


def test_vehicle_mapping_and_allocation():
    qp = rotorpy_vehicle("hummingbird")
    p = quad_params_from_rotorpy(qp, "hummingbird")
    assert (p.m, p.Ix, p.Kp, p.Cd, p.omega_max) == (qp["mass"], qp["Ixx"], qp["k_eta"], qp["k_m"],
                                                    qp["rotor_speed_max"])
    assert p.l == pytest.approx(np.linalg.norm(qp["rotor_pos"]["r1"]))
    assert p.Kx == pytest.approx(4 * qp["k_d"] * p.hover_omega())
    assert np.allclose(allocation_matrix(qp), Multirotor(qp).f_to_TM)
    with pytest.raises(ValueError, match="vehicle = 'x500'"):
        rotorpy_vehicle("x500")


@pytest.mark.parametrize("vehicle", ["hummingbird", "crazyflie"])
def test_rotorpy_dynamics_match_our_plant(vehicle):
    """Without aerodynamics, RotorPy's accelerations equal SPEC §2's at a tilted, still state,
    for the same u1..u4: thrust and moment signs agree (z up, +u2 rolls to +φ, +u3 pitches
    to +θ and so accelerates along +x at ψ = 0, +u4 yaws to +ψ)."""
    qp = rotorpy_vehicle(vehicle)
    p = quad_params_from_rotorpy(qp, vehicle).replace(Kx=0.0, Ky=0.0, Kz=0.0)
    veh = Multirotor(qp, aero=False)
    TM_to_f = np.linalg.inv(allocation_matrix(qp))
    rng = np.random.default_rng(1)
    hover = p.m * p.g
    for _ in range(20):
        x = np.zeros(12)
        x[3:6] = rng.uniform([-0.5, -0.5, -3], [0.5, 0.5, 3])
        u = np.array([hover * rng.uniform(0.8, 1.5), *(rng.uniform(-0.05, 0.05, 3) * hover)])
        u[3] *= 0.01
        thrust, moment = ctbm_from_u(u, p.l)
        f = TM_to_f @ np.concatenate([[thrust], moment])
        assert np.all(f > 0)
        state = rotorpy_state(x, np.sqrt(f / qp["k_eta"]))
        d = veh.statedot(state, {"cmd_motor_speeds": state["rotor_speeds"]}, 0.01)
        ours = quad_rhs(0.0, x[None], u[None], np.zeros(1), np.zeros((1, 6)), p)[0]
        assert np.allclose(d["vdot"], ours[6:9], atol=1e-9)
        assert np.allclose(d["wdot"], ours[9:12], rtol=1e-9, atol=1e-9)  # φ̇ = θ̇ = ψ̇ = 0: ω̇ = η̈


def test_positive_u2_u3_u4_rotate_rotorpy_positively():
    qp = rotorpy_vehicle("hummingbird")
    p = quad_params_from_rotorpy(qp)
    veh = Multirotor(qp, control_abstraction="cmd_ctbm")
    for i in (1, 2, 3):
        u = np.array([p.m * p.g, 0, 0, 0])
        u[i] = 0.2 if i < 3 else 0.01
        thrust, moment = ctbm_from_u(u, p.l)
        state = rotorpy_state(np.zeros(12), np.full(4, float(p.hover_omega())))
        for _ in range(10):
            state = veh.step(state, {"cmd_thrust": thrust, "cmd_moment": moment}, 0.005)
        e = state_from_rotorpy(state)[3:6]
        assert e[i - 1] > 1e-3 and np.all(np.abs(np.delete(e, i - 1)) < 1e-3 * e[i - 1])


def _scenario(name, dt, duration, step):
    return quadsmc.scenario_from_dict({
        "name": "rotorpy-test", "simulation": {"duration": duration, "dt": dt},
        "initial": {"state": [0, 0, 1] + [0] * 9},
        "reference": {"x": step, "z": 1.0, "prefilter_omega": 2.0,
                      "prefilter_channels": ["x", "y"]},
        # the laws' own gains: these tests hold the findings of docs/rotorpy.md, made with them
        "controller": {"name": name, "gains": "paper"}})


def _final_error(res, seconds=1.0):
    n = int(round(seconds / (res.t[1] - res.t[0])))
    return np.abs(res.x[0, -n:, :3] - res.ref.r[-n:, :3]).max(axis=0)


@pytest.mark.parametrize("name, dt", [("pid", 0.005), (PAPER, 0.002)])
def test_hover_in_constant_wind(name, dt):
    res = quadsmc.simulate(_scenario(name, dt, 4.0, 0.0), name,
                           plant=RotorPy(wind="constant:1,0,0"))
    assert res.success
    err = np.abs(res.x[0, :, :3] - res.ref.r[:, :3]).max(axis=0)
    assert np.all(err < [0.08, 0.01, 0.03])         # measured: pid 0.056 m in x; paper 0.019 m in z
    assert np.all(_final_error(res) < 0.03)
    assert np.abs(res.x[0, -1, 4]) > 0.01            # leans into the wind: θ < 0 against +x
    assert res.x[0, -1, 4] < 0


def test_pid_settles_a_1m_step_in_wind():
    res = quadsmc.simulate(_scenario("pid", 0.005, 6.0, 1.0), "pid",
                           plant=RotorPy(wind="constant:1,0,0"))
    m = res.metrics().set_index(["channel", "metric"])["value"]
    assert res.success
    assert m["x", "settling_time"] < 3.0             # measured 2.50 s
    assert m["x", "overshoot"] < 2.0                 # measured 0.08 %
    assert np.all(_final_error(res) < 0.01)


def test_paper_cascade_step_saturates_and_does_not_settle():
    """The paper's gains ask for negative thrust (−21 N at 0.2 s) on a 1 m step; the SPEC §14.1
    allocation keeps the pitch moment and gives up thrust, so the vehicle swings ±46° in pitch
    and never settles (docs/actuators.md). What holds: no divergence, heavy
    saturation, no settling within the 4 s."""
    res = quadsmc.simulate(_scenario(PAPER, 0.002, 4.0, 1.0), PAPER,
                           plant=RotorPy(wind="constant:1,0,0"))
    assert res.success
    assert res.saturated.mean() > 0.05               # measured 0.42
    m = res.metrics().set_index(["channel", "metric"])["value"]
    assert not m["x", "settling_time"] < 4.0         # measured: never (NaN)
    # RotorPy is not the SPEC §2 model: no estimator truth (docs/estimation.md)
    assert np.all(np.isnan(res.signals["truth.F"])) and np.all(np.isnan(res.signals["truth.D"]))
    est = res.metrics().query("metric == 'est_r2'")
    assert len(est) and est["value"].isna().all()


def test_result_is_a_quadsmc_result(tmp_path):
    res = quadsmc.simulate(_scenario("pid", 0.01, 0.3, 0.0), "pid", batch=2, log_signals=True,
                           plant=RotorPy("crazyflie", "dryden:0.5,0,0,0.2,0.2,0.1"))
    native = quadsmc.simulate(rotorpy_scenario(_scenario("pid", 0.01, 0.3, 0.0), "crazyflie"),
                              "pid", batch=2)
    assert res.x.shape == native.x.shape and res.u.shape == native.u.shape
    assert set(native.signals) <= set(res.signals)
    assert res.signals["rotorpy.wind"].shape == (2, 30, 3)
    assert not np.allclose(res.signals["rotorpy.wind"][0], res.signals["rotorpy.wind"][1])
    assert res.meta["plant"]["vehicle"] == "crazyflie"
    assert set(res.metrics()["metric"]) == set(native.metrics()["metric"])
    back = quadsmc.load_results(res.save(tmp_path / "r.nc"))
    assert np.array_equal(back.x, res.x)


def test_adapter_flies_in_rotorpys_own_simulate():
    from rotorpy.estimators.nullestimator import NullEstimator
    from rotorpy.sensors.external_mocap import MotionCapture
    from rotorpy.sensors.imu import Imu
    from rotorpy.simulate import simulate
    from rotorpy.world import World

    dt = 0.01
    sc = rotorpy_scenario(_scenario("pid", dt, 2.0, 0.5), "hummingbird")
    ctrl = quadsmc.make_controller("pid", sc.nominal_params(), dt)
    qp = rotorpy_vehicle("hummingbird")
    t = np.arange(201) * dt
    traj = ScenarioTrajectory(t, sc.reference_model().sample(t, start=[0, 0, 1, 0]))
    x0 = rotorpy_state(sc.initial.state, np.full(4, float(sc.nominal_params().hover_omega())))
    out = simulate(World.empty((-5, 5, -5, 5, -5, 5)), x0,
                   Multirotor(qp, initial_state=x0, control_abstraction="cmd_ctbm"),
                   RotorPyController(ctrl, qp), traj, make_wind("none", dt), Imu(sampling_rate=100),
                   MotionCapture(sampling_rate=100), NullEstimator(), 2.0, dt, 0.25, False,
                   terminate=False)
    assert out[-2].name == "TIMEOUT"
    assert np.abs(out[1]["x"][-1] - traj.update(2.0)["x"]).max() < 0.05


def test_the_adapter_hands_a_previewing_law_the_trajectory():
    """mpc-pos+indi in RotorPy's loop, hovering 0.5 s before a 1 m step in x: given the run's
    trajectory the MPC sees the step coming and commands +x now; stepped on the flat outputs
    alone it extrapolates the hover and commands nothing."""
    dt = 0.01
    sc = quadsmc.scenario_from_dict({
        "name": "preview", "simulation": {"duration": 2.0, "dt": dt},
        "initial": {"state": [0, 0, 1] + [0] * 9}, "reference": {"x": "step(t - 1)", "z": 1.0}})
    sc = rotorpy_scenario(sc, "hummingbird")
    qp = rotorpy_vehicle("hummingbird")
    t = np.arange(201) * dt
    traj = ScenarioTrajectory(t, sc.reference_model().sample(t, start=[0, 0, 1, 0]))
    x = rotorpy_state(sc.initial.state, np.full(4, float(sc.nominal_params().hover_omega())))
    a_x = {}
    for given in (True, False):
        ctrl = quadsmc.make_controller("mpc-pos+indi", sc.nominal_params(), dt)
        adapter = (RotorPyController(ctrl, qp, trajectory=traj, t_final=2.0) if given
                   else RotorPyController(ctrl, qp))
        adapter.update(0.5, x, traj.update(0.5))
        a_x[given] = float(adapter.state.signals["pos.a_d"][0, 0])
    assert a_x[True] > 0.1 and abs(a_x[False]) < 1e-9, a_x
    with pytest.raises(ValueError, match="t_final"):
        RotorPyController(quadsmc.make_controller("mpc-pos+indi", sc.nominal_params(), dt), qp,
                          trajectory=traj)


@pytest.mark.parametrize("spec", ["gale:1", "constant:1,2", "constant:a,b,c", "sinusoid:1,1,1,-1,1,1",
                                  "dryden:0,0,0,1,1,-1", "dryden:0,0,0,1,1,1,0", "constant:nan,0,0"])
def test_bad_wind_specs_are_named(spec):
    with pytest.raises(ValueError, match=f"wind = {spec!r}"):
        make_wind(spec, 0.01)


def test_winds():
    assert np.allclose(make_wind("constant:1,2,3", 0.01).update(0, None), [1, 2, 3])
    s = make_wind("sinusoid:1,2,0,0.25,0.25,0", 0.01)
    assert np.allclose(s.update(1.0, None), [1, 2, 0])
    a, b = (make_wind("dryden:1,0,0,1,1,1", 0.01, np.random.default_rng(3)) for _ in range(2))
    wa = np.array([a.update(0, None) for _ in range(2000)])
    assert np.array_equal(wa[:5], [b.update(0, None) for _ in range(5)])
    assert abs(wa[:, 0].mean() - 1) < 1.0 and wa.std(axis=0).min() > 0


def test_cli_bad_wind_exits_2(tmp_path):
    r = subprocess.run([sys.executable, "-m", "quadsmc.cli", "simulate", "hover", "--plant",
                        "rotorpy", "--wind", "dryden:1", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "wind = 'dryden:1'" in r.stderr and "Traceback" not in r.stderr


def test_scenario_rotorpy_table_sets_vehicle_and_wind(tmp_path):
    pytest.importorskip("rotorpy")
    from quadsmc import scenario_from_dict
    sc = scenario_from_dict({"name": "rp", "simulation": {"duration": 0.2, "dt": 0.01},
                             "initial": {"state": [0, 0, 1] + [0] * 9}, "reference": {"z": 1},
                             "rotorpy": {"vehicle": "crazyflie", "wind": "constant:2,0,0"}})
    res = quadsmc.simulate(sc, "pid", plant=RotorPy(), log_signals=True)
    assert res.meta["plant"]["vehicle"] == "crazyflie"
    assert res.meta["plant"]["wind"] == "constant:2,0,0"
    assert np.allclose(res.signals["rotorpy.wind"][0, -1], [2, 0, 0])
    still = quadsmc.simulate(sc, "pid", plant=RotorPy(wind="none"), log_signals=True)
    assert np.allclose(still.signals["rotorpy.wind"][0, -1], 0)
    with pytest.raises(Exception, match="rotorpy.vehicle"):
        scenario_from_dict({"name": "rp", "simulation": {"duration": 0.2, "dt": 0.01},
                            "rotorpy": {"vehicle": "blimp"}})
