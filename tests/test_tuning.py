"""The fair tuning procedure (quadsmc.studies.tuning) and the shipped tuned gains."""

from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from click.testing import CliRunner

from quadsmc.cli import cli
from quadsmc.scenario.files import load_scenario, scenario_from_dict
from quadsmc.simulation.loop import build_controller, simulate
from quadsmc.studies.tuning import (BOX_DECADES, SEARCH, evaluate, read_record, tracking_cost, tune,
                            tuning_problem, write_gains)

GAINS_DIR = Path(str(resources.files("quadsmc") / "gains"))


def toml_text(data):
    """A scenario dict as TOML (TOML has no null: unset optional fields are dropped)."""
    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items() if x is not None}
        return v
    return tomli_w.dumps(clean(data))


def short(duration):
    sc = load_scenario("tuning")
    return sc.model_copy(update={"simulation": sc.simulation.model_copy(
        update={"duration": duration})})


def test_tuning_scenario_differs_from_the_paper():
    tun, paper = load_scenario("tuning"), load_scenario("paper-shaped")
    assert tun.disturbance != paper.disturbance
    assert tun.uncertainty != paper.uncertainty
    assert tun.simulation.duration < paper.simulation.duration


def test_tuner_improves_on_its_start():
    res = tune(short(1.5), "fsmc", budget=10, seed=0, population=5)
    assert res.evaluations == 10
    assert res.cost < res.start_cost
    assert np.all(np.abs(res.z) <= BOX_DECADES)
    assert res.history == sorted(res.history, reverse=True)


@pytest.mark.parametrize("name", ["abftsmc", "rise", "nn-fismc", "nn-bftsmc", "se3"])
def test_batched_population_equals_one_run_per_candidate(name):
    sc = short(0.3)
    problem = tuning_problem(name)
    Z = np.random.default_rng(0).uniform(-1, 1, size=(3, len(problem.names)))
    batched = evaluate(problem, sc, Z)
    single = np.array([evaluate(problem, sc, z[None])[0] for z in Z])
    np.testing.assert_allclose(batched, single, rtol=1e-10)


def test_gains_are_scaled_defaults():
    problem = tuning_problem("pid")
    g = problem.gains(np.array([1.0, -1.0]))
    assert g["position"]["omega"] == pytest.approx(15.0)
    assert g["attitude"]["omega"] == pytest.approx([0.4, 1.5, 1.5, 0.8])


def test_divergence_costs_more_than_any_finite_run():
    sc = short(1.0)
    res = simulate(sc, "pid-pos+pid-att", log_signals=("att_ref", "tilt_limited"))
    finite = tracking_cost(res, "vehicle")
    res.diverged[:] = True
    res.diverged_at[:] = 0.5
    assert tracking_cost(res, "vehicle")[0] >= 100 > finite[0]


def test_written_gains_can_be_included(tmp_path):
    res = tune(short(0.2), "nn-pd-smc", budget=5, population=5)
    out = write_gains(res, tmp_path / "gains.toml", "quadsmc tune tuning --controller nn-pd-smc")
    rec = read_record(out)
    assert rec["command"].startswith("quadsmc tune") and rec["cost"] == res.cost
    data = load_scenario("hover").to_dict()
    data.update(include=["gains.toml"], controller={"name": "nn-pd-smc+pid-att"})
    (tmp_path / "sc.toml").write_text(toml_text(data))
    sc = load_scenario(tmp_path / "sc.toml")
    ctrl = build_controller(sc)
    assert ctrl.position.gains.c == pytest.approx(res.gains["c"], rel=1e-4)


@pytest.mark.parametrize("name", sorted(SEARCH))
def test_shipped_gains(name):
    """Every controller ships gains from the same budget, seed and scenario; they load."""
    path = GAINS_DIR / f"{name}.toml"
    rec = read_record(path)
    ref = read_record(GAINS_DIR / "nn-fismc.toml")
    for key in ("budget", "seed", "scenario", "population", "box_decades"):
        assert rec[key] == ref[key], key
    assert rec["evaluations"] == rec["budget"]
    assert rec["cost"] <= rec["start_cost"]
    problem = tuning_problem(name)
    pairing = problem.pairing if problem.kind != "vehicle" else name
    data = {"name": "t", "include": [f"{name}.toml"], "simulation": {"duration": 0.01, "dt": 1e-3},
            "controller": {"name": pairing}}
    sc = scenario_from_dict(data, base_dir=GAINS_DIR)
    assert simulate(sc, log_signals=False).success


def test_cli_tune(tmp_path):
    data = load_scenario("tuning").to_dict()
    data["simulation"]["duration"] = 0.2
    (tmp_path / "sc.toml").write_text(toml_text(data))
    out = tmp_path / "fsmc.toml"
    r = CliRunner().invoke(cli, ["tune", str(tmp_path / "sc.toml"), "--controller", "fsmc",
                                 "--budget", "12", "--seed", "3", "--out", str(out)])
    assert r.exit_code == 0, r.output
    rec = read_record(out)
    assert rec["seed"] == 3 and rec["budget"] == 12 and "--controller fsmc" in rec["command"]


def test_cli_tune_unknown_controller():
    r = CliRunner().invoke(cli, ["tune", "tuning", "--controller", "nope"])
    assert r.exit_code == 2 and "expected one of" in r.output
