"""Scenario files: the shipped ones load, bad input is rejected with named fields."""

import numpy as np
import pytest

from quadsmc.scenario.files import ScenarioError, builtin_scenarios, load_scenario, scenario_from_dict

BASE = {"name": "t", "simulation": {"duration": 1.0, "dt": 0.001}}


def with_(**sections):
    d = {k: dict(v) if isinstance(v, dict) else v for k, v in BASE.items()}
    for k, v in sections.items():
        d[k] = {**d.get(k, {}), **v} if isinstance(v, dict) else v
    return d


@pytest.mark.parametrize("name", ["hover", "paper-literal", "paper-shaped", "paper-xy-strong"])
def test_shipped_scenarios_load(name):
    assert name in builtin_scenarios()
    sc = load_scenario(name)
    assert sc.name == name
    assert sc.simulation.n_steps == round(sc.simulation.duration / sc.simulation.dt)


def test_paper_scenarios_state_their_reading():
    for name in ("paper-literal", "paper-shaped", "paper-xy-strong"):
        sc = load_scenario(name)
        assert "SPEC §10" in sc.disturbance.reading
        assert sc.uncertainty.delta == 0.4
        assert sc.simulation.duration == 20.0 and sc.simulation.dt == 0.001
    assert load_scenario("paper-shaped").reference.prefilter_omega == 2.0
    assert load_scenario("paper-literal").reference.prefilter_omega is None


def test_paper_disturbance_readings_match_spec():
    t = np.linspace(0, 20, 2001)
    d = load_scenario("paper-literal").disturbance.disturbance().evaluate(t, 1)[:, 0]
    assert np.allclose(d[:, 2], 5 * np.cos(4 * t) + 3 * (np.cos(0.5 * t) + np.sin(2 * t)))
    assert np.allclose(d[:, 0], 2 * np.cos(0.5 * t) * np.sin(0.5 * t))
    assert np.allclose(d[:, 3], 5 * np.sin(4 * t) * np.cos(3 * t))
    assert np.allclose(d[:, 5], 5 * (np.cos(5 * t) + np.sin(2 * t)))
    d2 = load_scenario("paper-xy-strong").disturbance.disturbance().evaluate(t, 1)[:, 0]
    assert np.allclose(d2[:, 0], 3 * (np.cos(0.5 * t) + np.sin(2 * t)))
    assert np.allclose(d2[:, 2], 5 * np.cos(4 * t))


def test_uncertainty_fixed_and_uniform():
    sc = scenario_from_dict(with_(uncertainty={"delta": 0.4}))
    p = sc.true_params()
    assert p.m == pytest.approx(0.74 * 1.4) and p.l == 0.2  # geometry is known
    sc = scenario_from_dict(with_(uncertainty={"delta": 0.4, "mode": "uniform"}))
    a = sc.true_params(50, np.random.default_rng(1))
    b = sc.true_params(50, np.random.default_rng(1))
    assert np.array_equal(a.m, b.m) and a.m.shape == (50,)
    assert np.all((a.m >= 0.74 * 0.6) & (a.m <= 0.74 * 1.4))


@pytest.mark.parametrize("section,value,needle", [
    ({"vehicle": {"preset": "nope"}}, None, "vehicle.preset = 'nope'"),
    ({"vehicle": {"m": -1.0}}, None, "vehicle.m = -1.0"),
    ({"simulation": {"dt": 0.0}}, None, "simulation.dt = 0.0"),
    ({"simulation": {"dt": -1e-3}}, None, "simulation.dt"),
    ({"simulation": {"duration": 1.0005}}, None, "simulation.duration = 1.0005"),
    ({"reference": {"z": "__import__('os').system('true')"}}, None, "reference.z"),
    ({"reference": {"z": "sin(t"}}, None, "reference.z"),
    ({"disturbance": {"w": "1"}}, None, "disturbance.w"),
    ({"reference": {"q": "1"}}, None, "reference.q"),
    ({"simulaton": {"dt": 1}}, None, "simulaton"),
    ({"actuators": {"mode": "magic"}}, None, "actuators.mode = 'magic'"),
    ({"initial": {"state": [0] * 11}}, None, "initial.state"),
    ({"uncertainty": {"delta": 1.5}}, None, "uncertainty.delta = 1.5"),
    ({"uncertainty": {"factors": {"g": 2.0}}}, None, "uncertainty.factors.g"),
])
def test_bad_input_names_field_and_value(section, value, needle):
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(with_(**section))
    assert needle in str(exc.value)


def test_missing_file_lists_builtins(tmp_path):
    with pytest.raises(ScenarioError, match="paper-shaped"):
        load_scenario(tmp_path / "nope.toml")


def test_invalid_toml_is_a_scenario_error(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("name = \n")
    with pytest.raises(ScenarioError, match="invalid TOML"):
        load_scenario(f)


def test_include_merges_under_the_file(tmp_path):
    (tmp_path / "gains.toml").write_text('[controller]\nname = "pid"\n[controller.gains]\nposition = {omega = 2.0}\n')
    (tmp_path / "sc.toml").write_text(
        'name = "x"\ninclude = ["gains.toml"]\n[simulation]\nduration = 1.0\ndt = 0.001\n'
        '[controller]\nname = "pid"\n')
    sc = load_scenario(tmp_path / "sc.toml")
    assert sc.controller.gains == {"position": {"omega": 2.0}}


def test_fixed_uncertainty_may_make_a_lighter_vehicle():
    from quadsmc.scenario.files import ScenarioError, scenario_from_dict

    base = {"name": "s", "simulation": {"duration": 1.0, "dt": 0.01}}
    sc = scenario_from_dict({**base, "uncertainty": {"delta": -0.3, "mode": "fixed"}})
    assert sc.true_params().m == pytest.approx(0.7 * sc.nominal_params().m)
    for bad in ({"delta": -0.3, "mode": "uniform"}, {"delta": -1.0}, {"delta": 1.0}):
        with pytest.raises(ScenarioError, match="uncertainty.delta"):
            scenario_from_dict({**base, "uncertainty": bad})
