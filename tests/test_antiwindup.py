"""Anti-windup (SPEC §14.2): windup without it, none with it; each law's integrator respects
the saturation direction; the option is validated and off by default."""

import importlib

import numpy as np
import pytest

import quadsmc
from quadsmc.controllers import Track, make_controller
from quadsmc.controllers.antiwindup import saturation_direction
from quadsmc.model.vehicles import preset

P = preset("labbadi")


def _climb(name, attitude_aw, duration=5.0):
    """A 3 m climb on rotors with thrust-to-weight 1.3: the thrust saturates for seconds
    (the laws' own gains, not the vehicle-scaled ones that would ask for less)."""
    ctrl = {"name": name, "gains": "paper", "attitude": {"anti_windup": attitude_aw}}
    sc = quadsmc.scenario_from_dict({
        "name": "climb", "simulation": {"duration": duration, "dt": 0.002},
        "vehicle": {"preset": "labbadi", "omega_max": 1.15 * 246.6},
        "actuators": {"mode": "rotors"}, "reference": {"z": "3"}, "controller": ctrl})
    return quadsmc.simulate(sc)


@pytest.mark.parametrize("name, scheme", [("pid-pos+pid-att", "backcalc"),
                                          ("pid-pos+nn-fismc", "conditional")])
def test_windup_without_and_none_with(name, scheme):
    off, on = _climb(name, "off"), _climb(name, scheme)
    assert off.success and on.success
    # measured: pid peak 6.49 m (off) vs 3.10 m (on); nn-fismc 6.10 m vs 3.47 m
    assert off.x[0, :, 2].max() > 5.0           # overshoot of > 2 m: the integrator wound up
    assert on.x[0, :, 2].max() < 3.6
    assert abs(on.x[0, -1, 2] - 3.0) < 0.1      # and it is back on the target by 5 s


def _position_step(name, aw, sat):
    ctrl = make_controller(name, P, 1e-3, position_gains={"anti_windup": aw})
    pos = ctrl.position
    st = pos.init(1)
    ref = Track(np.array([[1.0, 0.0]]), np.zeros((1, 2)), np.zeros((1, 2)))
    x = np.zeros((1, 12))
    u1 = np.array([P.m * P.g])
    for _ in range(200):
        u, st = pos.step(0.0, x, ref, u1, st)
        if sat:  # only half of the commanded horizontal force was applied
            pos.applied(u, 0.5 * u, st)
    return st


@pytest.mark.parametrize("name, field", [("nn-bftsmc+nn-fismc", "W"), ("nn-pd-smc+nn-fismc", "W"),
                                         ("abftsmc+nn-fismc", "D_hat"), ("pid-pos+pid-att", "ie")])
def test_position_integrators_stop_deepening(name, field):
    scheme = ControllerCls(name).anti_windup_scheme
    free = np.abs(getattr(_position_step(name, "off", True), field)).sum()
    held = np.abs(getattr(_position_step(name, scheme, True), field)).sum()
    unsat = np.abs(getattr(_position_step(name, scheme, False), field)).sum()
    # conditional: the drive stops (leakage only); back-calculation: the integral settles
    # where e balances the correction (measured 13 % of the free integral for the PID)
    assert free > 0 and held < (0.05 if scheme == "conditional" else 0.25) * free
    assert unsat == pytest.approx(free)      # not saturated: anti-windup changes nothing


def ControllerCls(name):
    ctrl = make_controller(name, P, 1e-3)
    return type(ctrl.position)


def test_rise_integral_back_calculated():
    ctrl = make_controller("pid-pos+rise", P, 1e-3, attitude_gains={"anti_windup": "backcalc"})
    att = ctrl.attitude
    st = att.init(1)
    ref = Track(np.array([[1.0]]), np.zeros((1, 1)), np.zeros((1, 1)))
    for _ in range(2000):   # 2 s, a few back-calculation time constants T_t = 0.71 s
        u1, st = att.thrust(0.0, np.zeros((1, 12)), ref, st)
        u = np.array([[u1[0], 0, 0, 0]])
        att.applied(u, np.array([[P.m * P.g, 0, 0, 0]]), st)  # thrust stuck at hover
    ref_free = make_controller("pid-pos+rise", P, 1e-3).attitude
    sf = ref_free.init(1)
    for _ in range(2000):
        _, sf = ref_free.thrust(0.0, np.zeros((1, 12)), ref, sf)
    assert abs(st.z.integral[0, 0]) < 0.5 * abs(sf.z.integral[0, 0])


def test_saturation_threshold_is_spec_relative():
    d = saturation_direction(np.array([[1e6, 1.0, -2.0]]), np.array([[1e6 - 1e-4, 1.0, -1.0]]))
    assert d.tolist() == [[0.0, 0.0, -1.0]]


def test_off_by_default_on_in_rotors_mode():
    sc = quadsmc.load_scenario("paper-shaped")
    build_controller = importlib.import_module("quadsmc.simulation.loop").build_controller
    c = build_controller(sc)
    assert c.position.gains.anti_windup == "off" and c.attitude.gains.anti_windup == "off"
    rot = sc.model_copy(update={"actuators": sc.actuators.model_copy(update={"mode": "rotors"})})
    c = build_controller(rot)
    assert c.position.gains.anti_windup == "conditional"
    assert c.attitude.gains.anti_windup == "conditional"


@pytest.mark.parametrize("name, value", [("nn-fismc", "backcalc"), ("rise", "always")])
def test_unknown_scheme_names_the_gain(name, value):
    with pytest.raises(ValueError, match="anti_windup"):
        make_controller(f"pid-pos+{name}", P, 1e-3, attitude_gains={"anti_windup": value})


def _climb_fast(name, aw, gains=None):
    """The 3 m climb at thrust-to-weight 1.3 for the laws whose internal model takes the
    input (ADRC's observer, INDI's input filter, L1's predictor): ``gains`` are those of the
    part that has the option (the attitude half of a pairing, or l1-se3 itself)."""
    table = "gains" if "+" not in name else "attitude"
    ctrl = {"name": name, "gains": "paper", table: {**(gains or {}), "anti_windup": aw}}
    sc = quadsmc.scenario_from_dict({
        "name": "climb", "simulation": {"duration": 5.0, "dt": 0.002},
        "vehicle": {"preset": "labbadi", "omega_max": 1.15 * 246.6},
        "actuators": {"mode": "rotors"}, "reference": {"z": "3"}, "controller": ctrl})
    return quadsmc.simulate(sc, log_signals=False)


# l1-se3 with se3's z loop at 6 rad/s (kx = ω², kv = 2ω): its default 4 rad/s saturates too
# briefly to wind the adaptive loop up.
@pytest.mark.parametrize("name, gains", [("adrc-pos+adrc", None), ("pid-pos+indi", None),
                                         ("l1-se3", {"kx": [4, 4, 36], "kv": [4, 4, 12]})])
def test_input_driven_laws_wind_up_on_the_command_not_on_the_applied_input(name, gains):
    off, on = _climb_fast(name, "off", gains), _climb_fast(name, "applied", gains)
    assert off.success and on.success
    # measured: adrc peak 5.17 m, ends at -2.60 m (off) vs 3.00 / 3.00 (applied); indi 5.79,
    # ends at -10.3 m vs 3.00 / 3.00; l1-se3 3.45 vs 3.00
    assert off.x[0, :, 2].max() > 3.3
    assert on.x[0, :, 2].max() < 3.05
    assert abs(on.x[0, -1, 2] - 3.0) < 0.02


@pytest.mark.parametrize("name, part", [("adrc-pos+adrc", "attitude"), ("pid-pos+indi", "attitude"),
                                        ("l1-se3", "gains")])
def test_applied_input_changes_nothing_on_ideal_actuators(name, part):
    """On ideal actuators the applied input is the command: both settings fly the same run,
    bit for bit (the paper reproduction is unchanged)."""
    runs = []
    for aw in ("off", "applied"):
        sc = quadsmc.scenario_from_dict({
            "name": "ideal", "simulation": {"duration": 1.0, "dt": 0.002},
            "vehicle": {"preset": "labbadi"}, "reference": {"x": "1", "z": "1 + 0.2*sin(t)"},
            "controller": {"name": name, part: {"anti_windup": aw}}})
        runs.append(quadsmc.simulate(sc, log_signals=False))
    assert np.array_equal(runs[0].x, runs[1].x) and np.array_equal(runs[0].u, runs[1].u)


def test_input_driven_laws_switch_on_in_rotors_mode():
    build_controller = importlib.import_module("quadsmc.simulation.loop").build_controller
    for name in ("adrc-pos+adrc", "pid-pos+indi", "l1-se3"):
        sc = quadsmc.load_scenario("paper-shaped")
        sc = sc.model_copy(update={"controller": sc.controller.model_copy(update={"name": name})})
        parts = lambda c: [c] if "+" not in name else [c.attitude] + (
            [c.position] if name.startswith("adrc") else [])
        assert all(p.gains.anti_windup == "off" for p in parts(build_controller(sc)))
        rot = sc.model_copy(update={"actuators": sc.actuators.model_copy(update={"mode": "rotors"})})
        assert all(p.gains.anti_windup == "applied" for p in parts(build_controller(rot)))
