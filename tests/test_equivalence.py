"""Equations written once: the shared implementations reproduce what each place
computed before, to the last bit or, where the order of operations changed, to 1e-12."""

import numpy as np

from quadsmc import load_scenario
from quadsmc.studies.draws import run_generator, sample_runs
from quadsmc.model.vehicles import UNCERTAIN_FIELDS


def test_campaign_uncertainty_draws_match_the_closed_form():
    """The campaign draws its factors through sample_uncertainty; the formula it used before,
    1 − Δ + 2Δu on the run's own stream, agrees to rounding (uniform computes lo + (hi − lo)u)."""
    sc = load_scenario("montecarlo")
    d = sample_runs(sc, range(16), seed=3)
    delta = sc.uncertainty.delta
    for b in range(16):
        u = run_generator(3, b, "uncertainty").random(len(UNCERTAIN_FIELDS))
        deltas = np.array([d_ for d_ in _deltas(sc, delta)])
        old = 1.0 - deltas + 2.0 * deltas * u
        new = np.array([d.factors[k][b] for k in UNCERTAIN_FIELDS])
        np.testing.assert_allclose(new, old, rtol=1e-12, atol=0)


def _deltas(sc, delta0):
    from quadsmc.studies.montecarlo_config import montecarlo_config

    cfg = montecarlo_config(sc)
    d0 = cfg.uncertainty.delta if cfg.uncertainty.delta is not None else delta0
    return [cfg.uncertainty.deltas.get(k, d0) for k in UNCERTAIN_FIELDS]


# -- the controllers' and the plant's equations, each written once -------------------------
import pytest  # noqa: E402

from quadsmc import make_controller, simulate  # noqa: E402
from quadsmc.controllers import Track  # noqa: E402
from quadsmc.controllers.errors import tracking_errors, wrap_angle  # noqa: E402
from quadsmc.studies.actuator_diagnosis import zero_start  # noqa: E402
from quadsmc.controllers.guards import floor, input_gain_floor, thrust_floor  # noqa: E402
from quadsmc.model.plant import (Actuators, level_input_gains, rotor_spin,  # noqa: E402
                                 thrust_gain)
from quadsmc.model.vehicles import preset  # noqa: E402
from quadsmc.simulation.compiled import ENV_COMPILED

_EDGES = np.array([0.0, -0.0, np.pi, -np.pi, 2 * np.pi, -2 * np.pi, 3 * np.pi, 1e-300,
                   np.nextafter(np.pi, 4.0), np.nextafter(-np.pi, -4.0), 1e6, np.inf, np.nan])


def test_wrap_angle_is_the_closed_form_and_lands_in_the_half_open_interval():
    a = np.concatenate([np.random.default_rng(0).normal(0.0, 10.0, 20_000), _EDGES])
    with np.errstate(invalid="ignore"):
        old = np.pi - np.mod(np.pi - a, 2 * np.pi)   # what base.wrap_angle computed
    new = wrap_angle(a)
    np.testing.assert_array_equal(new, old)
    fin = np.isfinite(a) & (np.abs(a) < 1e3)
    # (−π, π]; an input one ulp above π rounds to −π, as the closed form always did
    assert np.all((new[fin] >= -np.pi) & (new[fin] <= np.pi))
    assert np.all(new[:20_000] > -np.pi)
    turns = (a[fin] - new[fin]) / (2 * np.pi)
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-9)
    assert wrap_angle(-np.pi) == np.pi and wrap_angle(3 * np.pi / 2) == -np.pi / 2


@pytest.mark.parametrize("k0, n", [(0, 2), (0, 3), (2, 1), (3, 3), (2, 4)])
@pytest.mark.parametrize("rows", [1, 5])
def test_tracking_errors_are_the_old_differences(k0, n, rows):
    """ρ = M − M_d, ρ̇ (SPEC §8) and e, ė on [z, φ, θ, ψ] with ψ wrapped (§7), bit for bit."""
    rng = np.random.default_rng(k0 * 10 + n + rows)
    x = rng.normal(0.0, 4.0, (5, 12))
    r, dr = rng.normal(0.0, 4.0, (rows, n)), rng.normal(0.0, 4.0, (rows, n))
    e, de = tracking_errors(x, k0, r, dr)
    old_e = x[:, k0:k0 + n] - r
    if k0 + n == 6:
        old_e[:, -1] = np.pi - np.mod(np.pi - old_e[:, -1], 2 * np.pi)
    np.testing.assert_array_equal(e, old_e)
    np.testing.assert_array_equal(de, x[:, 6 + k0:6 + k0 + n] - dr)
    with pytest.raises(ValueError, match="k0 = 4"):
        tracking_errors(x, 4, np.zeros((1, 3)), np.zeros((1, 3)))


def test_thrust_gain_and_level_gains_are_the_closed_forms():
    """g_z = cos φ cos θ / m (SPEC §3), scalar or per-member mass; ĝ0 at level attitude."""
    p = preset("labbadi")
    x = np.random.default_rng(1).normal(0.0, 2.0, (1000, 12))
    m = np.linspace(0.5, 2.0, 1000)
    # cos may differ by an ulp between NumPy's and the compiled libm on some machines
    np.testing.assert_allclose(thrust_gain(x, p.m), np.cos(x[:, 3]) * np.cos(x[:, 4]) / p.m,
                               rtol=1e-15, atol=0)
    np.testing.assert_allclose(thrust_gain(x, m), np.cos(x[:, 3]) * np.cos(x[:, 4]) / m,
                               rtol=1e-15, atol=0)
    np.testing.assert_array_equal(level_input_gains(p),
                                  [1.0 / p.m, p.l / p.Ix, p.l / p.Iy, 1.0 / p.Iz])


def test_rotor_spin_is_the_closed_form_and_the_actuators_report_it():
    """Ω_r = ω1 + ω3 − ω2 − ω4 (SPEC §2), in rotor_spin and in the actuators' own report."""
    w = np.random.default_rng(2).uniform(0.0, 900.0, (50, 4))
    np.testing.assert_array_equal(rotor_spin(w), w[:, 0] + w[:, 2] - w[:, 1] - w[:, 3])
    p = preset("labbadi")
    act = Actuators(mode="rotors", tau_m=0.02)
    st = act.init(p, 50)
    u = np.column_stack([np.full(50, p.m * p.g), w[:, :3] * 1e-4])
    _, info = act.apply(u, st, p, 1e-3)
    np.testing.assert_array_equal(info["omega_r"], rotor_spin(st.omega))


def test_floors_are_np_maximum_and_q_is_q_factor_over_m0():
    v = np.concatenate([np.random.default_rng(3).normal(0.0, 1.0, 1000), _EDGES])
    np.testing.assert_array_equal(floor(v, 0.1), np.maximum(v, 0.1))
    lo = np.linspace(-1.0, 1.0, v.size)
    np.testing.assert_array_equal(floor(v, lo), np.maximum(v, lo))
    for name in ("labbadi", "crazyflie"):
        try:
            p = preset(name)
        except (KeyError, ValueError):
            continue
        # q = q_factor · ĝ0 (SPEC §7 Remark 1) against the laws' former q_factor / m0
        assert input_gain_floor(0.1, p)[0] == pytest.approx(0.1 / p.m, rel=1e-15)
        assert thrust_floor(0.1, p) == 0.1 * p.m * p.g


@pytest.mark.parametrize("name, gains", [("fsmc", {}), ("rise", {}), ("pid-att", {}),
                                         ("adrc", {}), ("indi", {}), ("nn-fismc", {})])
def test_each_law_divides_by_the_floor_when_tilted_past_it(name, gains):
    """u1 = N / max(g_z, q) with N independent of φ at rest 0.5 m below the z reference, and
    g_z = cos φ / m0: tilted to φ = 1.5 rad (cos φ < 0.1) every law's u1 is its level value
    times (1/m0)/q = 10; at φ = 0.3 it is the level value / cos φ."""
    from quadsmc.controllers.registry import _REGISTRY

    p = preset("labbadi")
    ctrl = _REGISTRY[name].factory(p, 1e-3, **gains)
    ref = Track(np.full((1, 1), 0.5), np.zeros((1, 1)), np.zeros((1, 1)))

    def u1(phi):
        x = np.zeros((1, 12))
        x[0, 3] = phi
        return ctrl.thrust(0.0, x, ref, ctrl.init(1))[0][0]

    level = u1(0.0)
    assert abs(level) > 1e-3
    assert u1(1.5) == pytest.approx(10.0 * level, rel=1e-12), name
    assert u1(0.3) == pytest.approx(level / np.cos(0.3), rel=1e-12), name


def test_se3_floors_its_vertical_force_and_limits_its_tilt_as_the_cascade_does():
    """A far horizontal target tilts R_d by exactly tilt_max; a far-below target leaves the
    level thrust at u1_min = 0.1 m0 g (SPEC §4 steps 2–3 on the force vector)."""
    p = preset("labbadi")
    ctrl = make_controller("se3", p, 1e-3, gains={"tilt_max": 0.4})
    zero = np.zeros((1, 4))
    u, st = ctrl.step(0.0, np.zeros((1, 12)), Track(np.array([[100.0, 0, 0, 0]]), zero, zero),
                      ctrl.init(1))
    assert bool(st.signals["tilt_limited"][0])
    assert st.signals["att_ref"][0, 1] == pytest.approx(0.4, rel=1e-12)
    u, st = ctrl.step(0.0, np.zeros((1, 12)), Track(np.array([[0, 0, -100.0, 0]]), zero, zero),
                      ctrl.init(1))
    assert u[0, 0] == pytest.approx(0.1 * p.m * p.g, rel=1e-12)


#: Final state x(1 s) (12) and command u_cmd (4) of member 0, computed with the code before the
#: fold (commit 6e2489e, where each of these equations was still written at every site) with
#: the laws' default gains. A change meant to alter a law's results must say so and update them.
#: paper-rotors: with the allocation's step 2 letting the commanded yaw make room for the thrust
#: (docs/actuators.md), recorded by the same pre-fold code with that allocation kernel.
_BEFORE = [
    ('paper-shaped', 'nn-bftsmc+nn-fismc', {}, [
        1.439909800398625, 0.7022056908662182, 0.7042986438067333, 0.11718303949040308,
        -0.8089823739308005, 0.24950391231567298, 1.438443037167342, 0.6953538028688558,
        0.5968295697481679, -0.17222492690428085, 0.14726506835738468,
        0.28073264236239753, 11.161681992102771, -0.018398209176309927,
        0.10075008592487754, -0.07158230964961838
    ]),
    ('paper-shaped', 'nn-pd-smc+fsmc', {}, [
        1.1082182920120998, 0.5825546037547717, 0.7047209721606523, 0.11207966050763862,
        -0.3088073208942023, 0.253339902449551, 1.5811713856413225, 0.8217599980445635,
        0.5285380705960436, 0.11581823956761328, -0.6695568271614655,
        0.31690473151097326, 8.988714707388954, -0.1635227120542453,
        0.06579250470954175, -0.06607126775820342
    ]),
    ('paper-shaped', 'abftsmc+rise', {}, [
        0.9252980653762067, 0.4768915932150284, 0.48469540554898477,
        0.13424624975601548, -0.2791505114437268, 0.2427563542622764,
        1.8996956088314674, 0.966699964263733, 0.38907706928262775, 0.08923533432041338,
        -1.4443569629472173, 0.5143756554447454, 10.028790924464182,
        -0.4289753634838286, -0.05729942845688082, -0.06596255013688754
    ]),
    ('paper-shaped', 'pid', {}, [
        1.1818837741145531, 0.635407240427638, 0.6530098807114705, 0.09206181091434469,
        -0.21197521953645326, 0.2552255400490607, 1.4903787097456607,
        0.7928841727810105, 0.4163492031977088, 0.0835058579806083, -0.5016768606080337,
        0.3879503830628837, 9.789893750983621, -0.14771929352558413,
        0.05466179330516652, -0.07294895792250504
    ]),
    ('paper-shaped', 'adrc-pos+adrc', {}, [
        1.051692284650891, 0.573262898112623, 0.48140839257843776, 0.07436904525906389,
        -0.14779046023460943, 0.26894632334591967, 1.7241975102486442,
        0.9622229380569293, 0.8352302630832888, 0.1765668074617916, -0.673914394994343,
        0.43655810442939436, 10.332903747878584, -0.17623636385364225,
        0.05076678312444097, -0.07819284728408385
    ]),
    ('paper-shaped', 'pid-pos+indi', {}, [
        1.0991022693647503, 0.5840031467598813, 0.6946065175939867, 0.1041564768484623,
        -0.24221299825115125, 0.24734959816921473, 1.6660974173719063,
        0.9026887645183322, 0.6378528256876576, 0.25684910465896543,
        -0.9124544738517218, 0.2524986799429267, 7.917635970912143,
        -0.18412377873022204, 0.001675414420444974, -0.07284065048535969
    ]),
    ('paper-shaped', 'se3', {}, [
        1.0352825858381138, 0.5526480303420671, 0.7463423481456444, 0.0801835926598594,
        -0.20233287261013866, 0.28202166223615666, 1.4620248151068527,
        0.7955460859879059, 0.19202115207698217, 0.15229213945075543,
        -0.4558855290483015, 0.4710821658296412, 8.922673592696677,
        -0.14381404769822126, 0.07194011758295513, -0.05435134361857844
    ]),
    ('paper-rotors', 'nn-bftsmc+nn-fismc', {}, [
        1.0544141289957485, 0.5265896845270417, 0.7021352723427837, -0.17475556506129852,
        0.7118790750102005, 0.24668199802914262, 0.6498778152247519, 0.3682600909066435,
        0.5460105241982784, 0.8565408440833796, 1.1510631631879893, 0.20975834346191988,
        13.77328245413325, -0.20980805190163745, 0.05148982917744652, -0.03246202187965272
    ]),
    ('paper-rotors', 'nn-bftsmc+nn-fismc', {'feedforward': 'nominal'}, [
        1.2119247537651012, 0.6100914446557159, 0.7174037484889894, 0.17641178875528365,
        -0.21416514566170772, 0.2465777171357765, -0.4141545693772828, -0.32816378222359477,
        0.6684393713149566, -4.556864149233342, 15.690572038254901, 0.2907616620796625,
        4.52735740635525, 1.1912928566004664, -3.885435181348025, -0.05372458839782897
    ]),
]


@pytest.mark.parametrize("scenario, name, attitude_gains, before", _BEFORE,
                         ids=[f"{s}-{n}{'-ff' if g else ''}" for s, n, g, _ in _BEFORE])
def test_every_affected_law_flies_as_before_the_fold(scenario, name, attitude_gains, before,
                                                    monkeypatch):
    # The Python loop: a 1 s flight costs less than compiling the pairing's whole loop, and
    # the compiled loop gives the same bits (tests/test_compiled_matrix.py).
    monkeypatch.setenv(ENV_COMPILED, "0")
    sc = load_scenario(scenario)
    sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"duration": 1.0})})
    dt = sc.simulation.dt * sc.simulation.control_every
    tilt = float(np.deg2rad(sc.actuators.tilt_max_deg))
    kw = ({"cascade": {"tilt_max": tilt}} if "+" in name or name == "pid"
          else {"gains": {"tilt_max": tilt}})
    if attitude_gains:
        kw["attitude_gains"] = attitude_gains
    if name == "se3":  # recorded before se3's feedforward moved to the reference (2026-12-16)
        kw["gains"]["feedforward"] = "feedback"
    ctrl = make_controller(name, sc.nominal_params(), dt,
                           anti_windup=sc.actuators.mode == "rotors", **kw)
    if name == "adrc-pos+adrc":  # recorded before the observer started at the nominal f0
        ctrl = zero_start(ctrl, sc.initial.state)
    res = simulate(sc, ctrl)
    now = np.concatenate([res.x[0, -1], res.u_cmd[0, -1]])
    np.testing.assert_allclose(now, before, rtol=1e-12, atol=1e-12)
