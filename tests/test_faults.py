"""SPEC §14.6 faults, delay and rates against closed forms, on our plant and on RotorPy's."""

import numpy as np
import pytest

from quadsmc import load_scenario, simulate
from quadsmc.controllers import VehicleController, make_controller
from quadsmc.controllers.base import ControllerState
from quadsmc.scenario.disturbances import Disturbance
from quadsmc.model.faults import DelayLine, Faults
from quadsmc.model.plant import Actuators, NativePlant, degrade, mix, quad_rhs, unmix
from quadsmc.scenario.files import ScenarioError, scenario_from_dict
from quadsmc.model.vehicles import preset

P = preset("labbadi")
HOVER = np.array([[P.m * P.g, 0.0, 0.0, 0.0]])


def _plant(faults, dt=1e-3, mode="ideal"):
    plant = NativePlant(P, Actuators(mode), Disturbance(), dt, faults=faults)
    plant.start(np.zeros((1, 12)))
    return plant


def _fly(plant, u, steps, dt=1e-3):
    x = np.zeros((1, 12))
    for i in range(steps):
        x, *_ = plant.step(i * dt, i, x, u, np.ones(1, bool))
    return x


def test_payload_step_is_a_free_fall_of_the_missing_thrust():
    """Hover thrust of m0 held; from t_f the mass is 1.3 m0: ż̇ = a − k ż with a = g/1.3 − g
    and the drag k = K_z / (1.3 m0), so ż = a (1 − e^(−kt)) / k and z = a (t − ż/a) / k."""
    plant = _plant(Faults(payload=0.3, payload_t=0.1))
    x = _fly(plant, HOVER, 100)
    assert np.abs(x).max() == 0.0                      # before t_f: exact hover
    x = _fly_from(plant, x, HOVER, 100, 300)
    a, k, t = P.g / 1.3 - P.g, P.Kz / (1.3 * P.m), 0.2
    v = a * (1 - np.exp(-k * t)) / k
    assert x[0, 8] == pytest.approx(v, rel=1e-9)
    assert x[0, 2] == pytest.approx((a * t - v) / k, rel=1e-8)


def _fly_from(plant, x, u, i0, i1, dt=1e-3):
    for i in range(i0, i1):
        x, *_ = plant.step(i * dt, i, x, u, np.ones(1, bool))
    return x


def test_motor_loss_scales_one_rotor_share():
    """η1 = 0.3 at hover: rotor 1 (front) gives 0.7 of its m g / 4 thrust and drag torque."""
    eta = np.array([0.3, 0, 0, 0])
    u = degrade(HOVER, 1 - eta, np.array([[P.Kp, P.Cd]]))
    w = P.m * P.g / (4 * P.Kp)
    expected = [P.m * P.g * (1 - 0.3 / 4), 0.0, P.Kp * w * 0.3, -P.Cd * w * (0.7 - 1)]
    assert np.allclose(u[0], expected, rtol=1e-12, atol=1e-12)
    # The rotor map is M diag(1 − η) M⁻¹ whatever the command (linear, invertible M).
    v = np.array([[3.0, 0.2, -0.1, 0.01]])
    assert np.allclose(degrade(v, 1 - eta, np.array([[P.Kp, P.Cd]])),
                       mix(unmix(v, P) * (1 - eta), P), rtol=1e-12)
    # On the plant from t_f: the first step's accelerations are those of the degraded input.
    plant = _plant(Faults(motor_loss=tuple(eta), motor_loss_t=0.0), dt=1e-6)
    x1 = _fly(plant, HOVER, 1, dt=1e-6)
    xd = quad_rhs(0.0, np.zeros((1, 12)), u, np.zeros(1), np.zeros((1, 6)), P)
    assert np.allclose(x1[0, 6:] / 1e-6, xd[0, 6:], rtol=1e-5, atol=1e-9)


def test_external_force_is_f_over_m():
    F = np.array([0.3, -0.2, 0.1])
    x = _fly(_plant(Faults(force=F)), HOVER, 50)
    assert np.allclose(x[0, 6:9], F / P.m * 0.05, rtol=1e-4)   # drag K/m·t ~ 4e-5


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_external_torque_is_tau_over_i(axis):
    """One axis at a time, from rest: the cross-coupling terms of (1)–(3) stay zero."""
    T = np.zeros(3)
    T[axis] = 0.01
    x = _fly(_plant(Faults(torque=T)), HOVER, 50)
    I = np.array([P.Ix, P.Iy, P.Iz])
    assert np.allclose(x[0, 9:12], T / I * 0.05, rtol=1e-3, atol=1e-12)


def test_delay_line_is_an_exact_shift():
    rng = np.random.default_rng(0)
    xs = rng.standard_normal((20, 2, 12))
    line = DelayLine(3, xs[0])
    seen = [line.read()]
    for x in xs[1:]:
        line.push(x)
        seen.append(line.read())
    assert all(np.array_equal(seen[k], xs[max(k - 3, 0)]) for k in range(20))


class _Recorder(VehicleController):
    """Hover thrust and a log of what it was shown."""

    name = "recorder"

    def init(self, batch):
        return ControllerState(seen=[])

    def step(self, t, x, ref, state):
        state.seen.append(x.copy())
        return np.repeat(HOVER, x.shape[0], axis=0) + 0.01 * np.sin(7 * t), state


def _short(name, **tables):
    sc = load_scenario(name)
    data = sc.to_dict()
    data["include"] = []
    for k, v in tables.items():
        data[k] = {**data[k], **v}
    return scenario_from_dict(data)


def test_measurement_delay_in_the_loop_is_an_exact_shift():
    """dt = 1 ms, control every 2 steps, delay 6 ms: the controller at t_k sees x(t_k − 6 ms)."""
    sc = _short("hover", simulation={"duration": 0.1, "dt": 1e-3, "control_every": 2},
                sensors={"delay": 0.006}, initial={"state": [0.1] + [0.0] * 11})
    ctrl = _Recorder(P, 2e-3)
    state = {}
    orig = ctrl.init

    def init(batch):
        state["s"] = orig(batch)
        return state["s"]

    ctrl.init = init
    res = simulate(sc, ctrl)
    seen = np.array(state["s"].seen)[:, 0]
    lag = 3                                      # 6 ms = 3 control steps
    assert np.array_equal(seen[:lag], np.repeat(res.x[0, :1], lag, axis=0))
    assert np.array_equal(seen[lag:], res.x[0, :-lag - 1])


def test_delay_must_be_whole_plant_steps():
    with pytest.raises(ScenarioError, match=r"sensors.delay = 0.0015: expected a whole number of plant steps"):
        _short("hover", simulation={"duration": 0.1, "dt": 1e-3}, sensors={"delay": 0.0015})


@pytest.mark.parametrize("table, match", [
    ({"motor_loss": [1.2, 0, 0, 0]}, r"faults.motor_loss.*expected 4 fractions in \[0, 1\)"),
    ({"force": [1, 2]}, r"faults.force.*expected 3 finite numbers"),
    ({"payload": -1.5}, r"faults.payload"),
])
def test_bad_fault_fields_are_named(table, match):
    with pytest.raises(ScenarioError, match=match):
        _short("hover", faults=table)


def test_multirate_holds_the_position_half():
    """position_every = 5: φ_d, θ_d (and the u_xy command) piecewise constant over 5 steps;
    the position law runs with its own step 5 dt."""
    sc = _short("step-1m", simulation={"duration": 0.5},
                controller={"name": "pid-pos+pid-att", "cascade": {"position_every": 5}})
    res = simulate(sc)
    ref = res.signals["att_ref"][0, :, :2]
    blocks = ref.reshape(-1, 5, 2)
    assert np.array_equal(blocks, np.repeat(blocks[:, :1], 5, axis=1))
    assert np.abs(np.diff(blocks[:, 0], axis=0)).max() > 0     # and it does move
    c = make_controller("pid-pos+pid-att", P, 2e-3, cascade={"position_every": 5})
    assert c.position.dt == pytest.approx(1e-2) and c.attitude.dt == pytest.approx(2e-3)


def test_multirate_needs_a_pairing():
    sc = _short("step-1m", simulation={"duration": 0.1},
                controller={"name": "se3", "cascade": {"position_every": 5}})
    with pytest.raises(ValueError, match="position_every = 5 needs a POSITION\\+ATTITUDE pairing"):
        simulate(sc)


def test_uniform_draws_are_per_member_and_seeded():
    sc = _short("hover", faults={"force": [1, 1, 1], "torque": [0.1, 0.1, 0.1], "draw": "uniform",
                                 "scale_mass": 0.5})
    a = sc.faults.faults(P, [(0, 0), (0, 1)])
    b = sc.faults.faults(P, [(0, 1)])
    assert np.array_equal(a.force[1], b.force[0]) and not np.array_equal(a.force[0], a.force[1])
    assert np.all(np.abs(a.force) <= P.m / 0.5) and np.all(np.abs(a.torque) <= 0.1)


def test_payload_hover_thrust_settles_at_the_new_weight():
    """A PID with integral action on z ends at u1 = 1.3 m0 g after the payload step."""
    sc = _short("hover", simulation={"duration": 8.0, "dt": 2e-3},
                controller={"name": "pid"}, faults={"payload": 0.3, "payload_t": 1.0})
    res = simulate(sc, log_signals=False)
    u1 = res.u[0, -500:, 0]
    assert u1.mean() == pytest.approx(1.3 * P.m * P.g, rel=2e-3)
    assert abs(res.x[0, -1, 2] - res.ref.r[-1, 2]) < 1e-2


@pytest.mark.rotorpy
def test_rotorpy_faults_act_through_the_vehicle():
    pytest.importorskip("rotorpy")
    from quadsmc.plants.rotorpy import _faulty_multirotor, rotorpy_vehicle

    qp = rotorpy_vehicle("hummingbird")
    v = _faulty_multirotor()(qp, control_abstraction="cmd_motor_speeds", aero=True)
    w = np.full(4, 500.0)
    F0, M0 = v.compute_body_wrench(np.zeros(3), w, np.zeros(3))
    v.rotor_scale = np.sqrt(np.array([0.7, 1, 1, 1]))
    v.extra_moment = np.array([0.01, 0.0, 0.0])
    F1, M1 = v.compute_body_wrench(np.zeros(3), w, np.zeros(3))
    f = qp["k_eta"] * w**2
    assert F0[2] == pytest.approx(4 * f[0]) and F1[2] == pytest.approx(3.7 * f[0])
    r1 = qp["rotor_pos"]["r1"]
    dM = np.cross(r1, [0, 0, -0.3 * f[0]]) + np.array([0, 0, -0.3 * qp["k_m"] * w[0]**2
                                                         * qp["rotor_directions"][0]])
    assert np.allclose(M1 - M0, dM + [0.01, 0, 0], atol=1e-12)


@pytest.mark.rotorpy
def test_rotorpy_payload_step_drops_the_vehicle():
    pytest.importorskip("rotorpy")
    from quadsmc.plants.rotorpy import RotorPy

    sc = _short("hover", simulation={"duration": 0.05, "dt": 0.005},
                faults={"payload": 0.3, "payload_t": 0.0}, controller={"name": "pid"})

    class Hover(_Recorder):
        def step(self, t, x, ref, state):
            return np.array([[self.params.m * self.params.g, 0.0, 0.0, 0.0]]), state

    from quadsmc.plants.rotorpy import rotorpy_scenario
    rsc = rotorpy_scenario(sc, "hummingbird")
    res = simulate(sc, Hover(rsc.nominal_params(), 0.005), plant=RotorPy("hummingbird", "none"))
    a = 9.81 / 1.3 - 9.81
    assert res.x[0, -1, 8] == pytest.approx(a * 0.05, rel=0.05)
