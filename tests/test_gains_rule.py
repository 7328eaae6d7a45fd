"""The gains rule: ``--controller NAME`` over a scenario's gain tables drops nothing silently.

A table is the gains of the law the scenario's ``controller.name`` puts in its place; NAME keeps
each table whose place it flies with the same law, and a table it would drop exits 2 naming it.
"""

import subprocess
import sys

import numpy as np
import pytest

from quadsmc.scenario.files import ScenarioError, scenario_from_dict
from quadsmc.simulation.loop import build_controller, simulate

#: NN-FISMC's attitude gains far from its defaults (gains/nn-fismc.toml, the tuned set).
NN_FISMC = {"lam": 2.2022, "Lam": 222.52, "eta": 35.898, "xi1": 0.011871, "xi2": 0.00033345}


def scenario(name, **tables):
    return scenario_from_dict({
        "name": "gains-rule", "simulation": {"duration": 0.5, "dt": 0.001},
        "initial": {"state": [0, 0, 0.8, 0.05, -0.05, 0.1, 0, 0, 0, 0, 0, 0]},
        "reference": {"z": 1.0}, "controller": {"name": name, **tables}})


def fly(sc):
    return simulate(sc, build_controller(sc), batch=1).x


def test_a_matching_table_flies_as_if_the_file_named_the_controller():
    """The file names nn-bftsmc+nn-fismc; --controller pid-pos+nn-fismc keeps NN-FISMC's
    gains: the run is the run of a file that names pid-pos+nn-fismc itself, to the bit, and
    not the run at NN-FISMC's defaults."""
    given = scenario("nn-bftsmc+nn-fismc", attitude=NN_FISMC).with_controller("pid-pos+nn-fismc")
    assert given.controller.name == "pid-pos+nn-fismc" and given.controller.attitude == NN_FISMC
    x = fly(given)
    np.testing.assert_array_equal(x, fly(scenario("pid-pos+nn-fismc", attitude=NN_FISMC)))
    assert np.abs(x - fly(scenario("pid-pos+nn-fismc"))).max() > 1e-6


def test_the_scenario_s_own_controller_is_unchanged():
    sc = scenario("nn-bftsmc+nn-fismc", attitude=NN_FISMC)
    assert sc.with_controller("nn-bftsmc+nn-fismc") is sc
    assert sc.with_controller("nn-bftsmc + nn-fismc").controller.attitude == NN_FISMC


def test_a_table_under_the_default_controller_goes_to_the_law_in_its_place():
    """A file that includes an attitude gains file but names no pairing (the default pid has
    no attitude half): the table is for whichever attitude law --controller flies."""
    sc = scenario("pid", attitude={"omega_c": [10.0, 40.0, 40.0, 20.0]})
    assert sc.with_controller("adrc-pos+adrc").controller.attitude == sc.controller.attitude


@pytest.mark.parametrize("file_name,tables,name,needles", [
    ("nn-bftsmc+nn-fismc", {"attitude": NN_FISMC}, "nn-bftsmc+fsmc",
     ["[controller.attitude] (lam, Lam, eta, xi1, xi2)", "gains of nn-fismc", "does not fly"]),
    ("nn-bftsmc+nn-fismc", {"position": {"K": 20.0}, "attitude": NN_FISMC}, "pid-pos+pid-att",
     ["[controller.position] (K)", "gains of nn-bftsmc", "[controller.attitude]"]),
    ("pid", {"attitude": {"omega": [20.0, 70.0, 70.0, 40.0]}}, "se3",
     ["[controller.attitude] (omega)", "which se3 does not have"]),
    ("se3", {"gains": {"kx": [4.0, 4.0, 4.0]}}, "l1-se3",
     ["[controller.gains] (kx)", "gains of se3"]),
    ("se3", {"gains": {"kx": [4.0, 4.0, 4.0]}}, "pid-pos+pid-att",
     ["[controller.gains] (kx)", "which pid-pos+pid-att does not have"]),
])
def test_a_table_that_would_be_dropped_is_named(file_name, tables, name, needles):
    with pytest.raises(ScenarioError) as err:
        scenario(file_name, **tables).with_controller(name)
    message = str(err.value)
    assert message.startswith(f"--controller {name} would drop ")
    for needle in needles:
        assert needle in message
    assert f"controller.name = {name!r}" in message  # how to say the tables are NAME's


def run(*args, cwd):
    return subprocess.run([sys.executable, "-m", "quadsmc.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300)


@pytest.mark.parametrize("command", ["simulate", "montecarlo"])
def test_the_command_line_exits_2_before_flying(tmp_path, command):
    """The gains file of a law included under another law's name: one ``error:`` line that
    names the table, exit 2, nothing written."""
    (tmp_path / "adrc.toml").write_text("[controller.attitude]\nomega_c = [17.0, 64.0, 64.0, 34.0]\n")
    (tmp_path / "sc.toml").write_text(
        'name = "x"\ninclude = ["adrc.toml"]\n[simulation]\nduration = 0.2\ndt = 0.001\n'
        '[controller]\nname = "nn-bftsmc+nn-fismc"\n')
    extra = ["--runs", "2"] if command == "montecarlo" else []
    r = run(command, "sc.toml", "--controller", "adrc-pos+adrc", "--out", "out", *extra,
            cwd=tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --controller adrc-pos+adrc would drop")
    assert "[controller.attitude] (omega_c)" in lines[0] and "gains of nn-fismc" in lines[0]
    assert not (tmp_path / "out").exists()
