"""INDI (SPEC §14.5) against the closed form of its linearized loop."""

import numpy as np
import pytest
from scipy import signal

from quadsmc import load_scenario, simulate
from quadsmc.controllers import INDI, Track
from quadsmc.controllers.indi import lowpass_matrices
from quadsmc.scenario.disturbances import Disturbance
from quadsmc.model.plant import Actuators, NativePlant
from quadsmc.scenario.files import scenario_from_dict
from quadsmc.model.vehicles import preset

P = preset("labbadi")


def _hover_roll_disturbed(d, dt=1e-3, T=1.0, t0=0.1, omega=15.0):
    ctrl = INDI(P, dt, omega=[4.0, omega, omega, 8.0])
    st = ctrl.init(1)
    plant = NativePlant(P, Actuators("ideal"), Disturbance({"phi": f"{d}*step(t-{t0})"}), dt)
    x = np.zeros((1, 12))
    x[0, 2] = 1.0
    plant.start(x)
    z1 = Track(np.ones((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)))
    za = Track(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)))
    phi = []
    for k in range(int(round(T / dt))):
        u1, st = ctrl.thrust(k * dt, x, z1, st)
        m, st = ctrl.moments(k * dt, x, za, st)
        u = np.concatenate([u1[:, None], m], axis=1)
        x, *_ = plant.step(k * dt, k, x, u, np.ones(1, bool))
        ctrl.applied(u, u, st)
        phi.append(x[0, 3])
    return (np.arange(len(phi)) + 1) * dt, np.array(phi)


def _step_4s(lag_under_vehicle=False, controller=None):
    """step-1m cut to 4 s; optionally its 20 ms lag moved from [actuators] to [vehicle]."""
    data = load_scenario("step-1m").to_dict()
    data["include"] = []
    data["simulation"]["duration"] = 4.0
    if lag_under_vehicle:
        data["actuators"]["tau_m"] = None
        data["vehicle"]["tau_m"] = 0.02
    if controller is not None:
        data["controller"] = controller
    return scenario_from_dict(data)


def test_constant_moment_disturbance_is_rejected_with_the_filter_dynamics():
    """Linearized, ÿ = g0 u + d and u = H[u] + (ν − H[ÿ])/g0 give ÿ = ν + (1 − H)[d]: the
    error obeys ë + 2ω ė + ω² e = (1 − H)[d], so a step in d leaves a transient shaped by H
    and no steady error (a PD would keep d/ω²)."""
    d, w, wf, z = 20.0, 15.0, 50.0, 0.7
    t, phi = _hover_roll_disturbed(d, omega=w)
    num = [1.0, 2 * z * wf, 0.0]
    den = np.polymul([1.0, 2 * z * wf, wf**2], [1.0, 2 * w, w * w])
    ts = np.arange(0, 1.0, 1e-3)
    closed = np.interp(t - 0.1, ts, signal.step((num, den), T=ts)[1] * d, left=0.0)
    peak = np.abs(closed).max()
    assert np.abs(phi - closed).max() < 0.05 * peak
    assert abs(phi[-1]) < 1e-3 * d / w**2


def test_lowpass_is_exact_zoh_with_unit_dc_gain():
    Phi, Gam = lowpass_matrices(50.0, 0.7, 1e-3)
    assert np.allclose(np.linalg.solve(np.eye(2) - Phi, Gam), [1.0, 0.0], atol=1e-12)
    poles = np.roots([1, 2 * 0.7 * 50, 2500])
    assert np.allclose(np.sort_complex(np.linalg.eigvals(Phi)), np.sort_complex(np.exp(poles * 1e-3)))


def test_indi_flies_the_step_on_lagged_rotors():
    """The actuator model (τ_act = the vehicle's τ_m) keeps the increment consistent."""
    res = simulate(_step_4s(lag_under_vehicle=True), "pid-pos+indi", log_signals=False)
    assert res.status == "finished"
    assert np.abs(res.x[0, -1, :3] - res.ref.r[-1, :3]).max() < 0.02


@pytest.mark.parametrize("bad", [{"omega_f": 0.0}, {"tau_act": -1.0}])
def test_bad_gains_are_named(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        INDI(P, 1e-3, **bad)


def test_the_lag_written_under_actuators_reaches_the_actuator_model():
    """step-1m as shipped states τ_m = 20 ms under [actuators]: the controllers know it (their
    nominal vehicle), so INDI's model matches the rotors and the step is flown unsaturated
    (with τ_act = 0 it was saturated on 94 % of the steps)."""
    sc = _step_4s()
    assert sc.nominal_params().tau_m == sc.actuators.tau_m == 0.02
    res = simulate(sc, "pid-pos+indi", log_signals=False)
    assert res.status == "finished" and res.saturated.mean() < 0.02
    assert np.abs(res.x[0, -1, :3] - res.ref.r[-1, :3]).max() < 0.02
