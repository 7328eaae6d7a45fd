"""The Python API keeps the command line's promises (docs/reliability.md, "The Python API").

``quadsmc.simulate``, ``load_scenario`` (on files and on dicts) and the campaign API either
return a result or raise a ``ValueError`` — ScenarioError, ArgumentError, CampaignError,
ResourceLimitError, ControllerSpecError — raised by quadsmc itself with one line that names
what is wrong: never a TypeError, KeyError, NumPy or numba error from inside. For the same
mistake the message is the command line's ``error:`` line, word for word. Hypothesis mutates
scenario dicts and keyword arguments at random.
"""

import json
import traceback
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import quadsmc
from quadsmc import load_scenario, scenario_from_dict, simulate
from quadsmc.cli import cli
from quadsmc.limits import ENV_BUDGET
from quadsmc.studies.campaign import plan_campaign

PACKAGE = Path(quadsmc.__file__).parent

VALID = {"name": "fuzz", "simulation": {"duration": 0.02, "dt": 0.001, "seed": 0},
         "initial": {"state": [0, 0, 1] + [0] * 9}, "reference": {"z": "1", "x": "0.1"},
         "disturbance": {"z": "0.1*sin(t)"}, "controller": {"name": "pid"},
         "uncertainty": {"delta": 0.1}, "actuators": {"mode": "ideal"}}
PATHS = [("name",), ("include",), ("simulation",), ("simulation", "duration"),
         ("simulation", "dt"), ("simulation", "control_every"), ("simulation", "seed"),
         ("simulation", "method"), ("vehicle", "preset"), ("vehicle", "m"), ("vehicle", "Ix"),
         ("initial", "state"), ("reference", "z"), ("reference", "prefilter_omega"),
         ("disturbance", "x"), ("sensors", "noise_std"), ("sensors", "delay"),
         ("controller", "name"), ("controller", "gains"), ("controller", "attitude"),
         ("controller", "position"), ("uncertainty", "delta"), ("uncertainty", "mode"),
         ("uncertainty", "factors"), ("actuators", "mode"), ("actuators", "tilt_max_deg"),
         ("faults",), ("montecarlo", "runs"), ("bogus",), ("simulation", "bogus")]
SCALARS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**30, 10**30),
    st.booleans(), st.text(max_size=8),
    st.sampled_from(["sin(t)", "t**t**t", "1/0", "__import__('os')", "rotors", "pid-pos+pid-att",
                     "nn-bftsmc+nn-fismc", "se3", "euler", "labbadi", "uniform", "crazyflie",
                     "no_such_module:Thing"]))
TOML_VALUES = st.recursive(SCALARS, lambda v: st.lists(v, max_size=13) | st.dictionaries(
    st.sampled_from(["kp", "omega", "m", "x", "a", "delta"]), v, max_size=3), max_leaves=14)
# What only a Python caller can write: None, tuples, arrays, sets, bytes, objects, other keys.
PY_VALUES = st.one_of(TOML_VALUES, st.none(), st.just(object()), st.binary(max_size=4),
                      st.tuples(st.floats(), st.floats()), st.sets(st.integers(0, 3)),
                      st.builds(np.zeros, st.integers(0, 13)),
                      st.dictionaries(st.integers(0, 3), st.integers(), max_size=2))


def apply_mutations(data, mutations):
    """Set or delete, in place, the ``(path, value, delete)`` entries of ``mutations``."""
    for path, value, delete in mutations:
        table = data
        for key in path[:-1]:
            table = table.setdefault(key, {}) if isinstance(table.get(key, {}), dict) else {}
        if delete:
            table.pop(path[-1], None)
        else:
            table[path[-1]] = value
    return data


def mutate(data, mutations):
    return apply_mutations(json.loads(json.dumps(data)), mutations)


def assert_raised_by_quadsmc(exc: BaseException):
    """A ValueError raised in quadsmc's own code, one line, not from a library's inside."""
    assert isinstance(exc, ValueError), (type(exc), exc)
    where = Path(traceback.extract_tb(exc.__traceback__)[-1].filename)
    assert PACKAGE in where.parents, (where, exc)
    assert str(exc) and "\n" not in str(exc), str(exc)


def api_outcome(run):
    """``("result", value)`` or ``("error", message)``; anything else fails the test."""
    try:
        return "result", run()
    except Exception as exc:  # noqa: BLE001 - the point: which exceptions come out
        assert_raised_by_quadsmc(exc)
        return "error", str(exc)


@settings(max_examples=60, deadline=None)
@given(mutations=st.lists(st.tuples(st.sampled_from(PATHS), PY_VALUES, st.booleans()),
                          min_size=1, max_size=4))
def test_scenario_dicts_give_a_scenario_or_one_scenario_error(mutations):
    # values json cannot copy: set them in place, on a copy of VALID
    data = apply_mutations(mutate(VALID, []), mutations)
    kind, value = api_outcome(lambda: load_scenario(data))
    if kind == "result":
        assert value.name and value.simulation.n_steps >= 1


@pytest.mark.parametrize("bad", [3, None, ["name"], b"x.toml", 2.5])
def test_load_scenario_names_what_it_was_given(bad):
    kind, message = api_outcome(lambda: load_scenario(bad))
    assert kind == "error" and message.startswith("scenario = "), message


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutations=st.lists(st.tuples(st.sampled_from(PATHS), TOML_VALUES, st.booleans()),
                          min_size=1, max_size=4))
def test_the_api_says_what_the_command_line_says(tmp_path, monkeypatch, mutations):
    """The same scenario file through ``load_scenario`` + ``simulate`` (+ ``metrics``, as the
    command writes them) and through ``quadsmc simulate``: a result where the command
    exits 0 or 1 (1 exactly when a member diverged), else the command's ``error:`` line."""
    monkeypatch.setenv(ENV_BUDGET, "4MB")  # what a mutation may ask for stays small and fast
    f = tmp_path / "fuzz.toml"
    f.write_text(tomli_w.dumps(mutate(VALID, mutations)))

    def api():
        res = simulate(load_scenario(f))
        res.metrics()
        return res

    kind, value = api_outcome(api)
    cli_res = CliRunner().invoke(cli, ["simulate", str(f), "--out", str(tmp_path / "o")])
    assert cli_res.exception is None or isinstance(cli_res.exception, SystemExit), \
        cli_res.exc_info
    errors = [ln for ln in cli_res.output.splitlines() if ln.startswith("error: ")]
    if kind == "error":
        assert cli_res.exit_code == 2 and errors == [f"error: {value}"], (value, cli_res.output)
    else:
        assert cli_res.exit_code == (0 if value.success else 1), cli_res.output


# -- keyword arguments of simulate -----------------------------------------------------------
def _tiny():
    return scenario_from_dict(VALID)


ARGUMENTS = {
    "controller": st.sampled_from([None, "pid", "pid-pos+pid-att", "nope", 3, object(), b"pid",
                                   ["pid"]]),
    "batch": st.one_of(st.integers(-2, 3), st.sampled_from([2.5, "2", True, None, np.int64(2),
                                                            10**30, float("nan")])),
    "x0": st.one_of(st.none(), st.lists(st.floats(-10, 10), min_size=10, max_size=13),
                    st.sampled_from([[0, 0, 1] + [0] * 9, [[0, 0, 1] + [0] * 9] * 2, "x0",
                                     [float("nan")] * 12, [[0] * 12] * 3, ["a"] * 12, 5,
                                     np.zeros((1, 1, 12))])),
    "rng": st.sampled_from([None, np.random.default_rng(1), 3, "seed", object()]),
    "progress": st.sampled_from([None, print, 3, "bar"]),
    "log_signals": st.sampled_from([None, True, False, ("u1",), ["S"], "u1", 3, [1, 2],
                                    ("nope",)]),
    "params": st.sampled_from([None, "labbadi", 3]),
    "reference": st.sampled_from([None, "ref", (np.zeros((21, 4)),) * 3, (np.zeros((21, 4)),),
                                  (np.zeros((20, 4)),) * 3, (np.full((21, 4), np.nan),) * 3,
                                  (np.zeros((21, 2, 4)),) * 3]),
    "reference_written": st.sampled_from([None, np.zeros((21, 4)), np.zeros((3, 4)), "w"]),
    "disturbance": st.sampled_from([None, "z", 3]),
    "plant": st.sampled_from([None, "rotorpy", 3]),
    "faults": st.sampled_from([None, "motor", {}]),
}


@settings(max_examples=80, deadline=None)
@given(kwargs=st.fixed_dictionaries({}, optional=ARGUMENTS))
def test_keyword_arguments_give_a_result_or_one_named_error(kwargs):
    controller = kwargs.pop("controller", None)
    kind, value = api_outcome(lambda: simulate(_tiny(), controller, **kwargs))
    if kind == "error":
        named = [k for k in ("controller", *kwargs) if value.startswith(k)]
        assert named or "controller" in value, (kwargs, value)
    else:
        assert value.x.shape[1] == _tiny().simulation.n_steps + 1


def test_params_of_another_batch_are_refused_before_the_run():
    sc = _tiny()
    params = sc.model_copy(update={"uncertainty": sc.uncertainty.model_copy(
        update={"mode": "uniform"})}).true_params(3)
    kind, message = api_outcome(lambda: simulate(sc, batch=2, params=params))
    assert kind == "error" and message == "params: 3 members; expected 1 or batch = 2", message


# -- the campaign API ------------------------------------------------------------------------
CAMPAIGN = {
    "controllers": st.sampled_from([["pid"], "pid", ("pid", "pid"), [""], [3], 3, None, ["nope"]]),
    "runs": st.one_of(st.integers(-1, 4), st.sampled_from([2.5, "4", None, True, 10**30])),
    "seed": st.one_of(st.integers(-2, 2), st.sampled_from([1.5, "0", True])),
    "chunk": st.one_of(st.integers(-1, 3), st.sampled_from([0.5, "2", False])),
    "workers": st.one_of(st.integers(-1, 2), st.sampled_from([1.0, "2"])),
    "scheduler": st.sampled_from([None, 3, "tcp://127.0.0.1:1"]),
}


@settings(max_examples=80, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kwargs=st.fixed_dictionaries({}, optional=CAMPAIGN))
def test_campaign_options_give_a_plan_or_the_command_lines_message(tmp_path, kwargs):
    """``plan_campaign`` checks every option before a worker starts; an integer option the
    command line also takes gets the command's message, word for word."""
    out = tmp_path / f"mc{abs(hash(repr(kwargs)))}"
    controllers = kwargs.pop("controllers", ["pid"])
    kind, value = api_outcome(lambda: plan_campaign(_tiny(), controllers, out=out,
                                                    **{"runs": 2, **kwargs}))
    if kind == "result":
        assert value.runs >= 1 and value.chunk >= 1
        return
    assert value.startswith(("--", "controller", "scenario")), value
    options = {k: v for k, v in kwargs.items()
               if type(v) is int and k in ("runs", "seed", "chunk", "workers")}
    if len(options) == len(kwargs) and isinstance(controllers, list) and all(
            isinstance(c, str) and c and "," not in c for c in controllers) and len(
            set(controllers)) == len(controllers):
        f = tmp_path / "mc.toml"
        f.write_text(tomli_w.dumps(VALID))
        args = ["montecarlo", str(f), "--controller", ",".join(controllers), "--out", str(out),
                *[a for k, v in {"runs": 2, **options}.items() for a in (f"--{k}", str(v))]]
        res = CliRunner().invoke(cli, args)
        assert res.exit_code == 2 and res.output == f"error: {value}\n", (value, res.output)


def test_run_campaign_refuses_a_progress_that_is_not_callable(tmp_path):
    kind, message = api_outcome(lambda: quadsmc.run_campaign(
        _tiny(), ["pid"], runs=2, out=tmp_path / "mc", progress="bar"))
    assert kind == "error" and message.startswith("progress = 'bar'"), message
    assert not (tmp_path / "mc").exists()
