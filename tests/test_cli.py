"""The command line: user mistakes exit 2 with one named message and no traceback."""

import subprocess
import sys

import pandas as pd
import pytest

from quadsmc import __version__


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "quadsmc.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300)


def write(tmp_path, body):
    f = tmp_path / "sc.toml"
    f.write_text('name = "x"\n[simulation]\nduration = 0.2\ndt = 0.001\n' + body)
    return f


def test_version():
    r = run("--version")
    assert r.returncode == 0 and __version__ in r.stdout


def test_controllers_lists_pid():
    r = run("controllers")
    assert r.returncode == 0
    assert any(line.startswith("pid ") for line in r.stdout.splitlines())


def test_simulate_writes_results_metrics_and_figure(tmp_path):
    f = write(tmp_path, '[initial]\nstate = [0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0]\n[reference]\nz = 1\n')
    out = tmp_path / "out"
    r = run("simulate", str(f), "--out", str(out))
    assert r.returncode == 0, r.stderr
    for name in ("results.nc", "metrics.csv", "run.png"):
        assert (out / name).stat().st_size > 0
    m = pd.read_csv(out / "metrics.csv")
    assert list(m.columns) == ["controller", "channel", "metric", "value"]
    assert {"x", "y", "z", "phi", "theta", "psi", "u1", "u4", "all"} <= set(m.channel)
    assert not list(out.glob(".*.tmp"))  # atomic writes leave no temporaries


@pytest.mark.parametrize("body,needle", [
    ('[vehicle]\npreset = "nope"\n', "vehicle.preset = 'nope'"),
    ('[vehicle]\nm = -1.0\n', "vehicle.m = -1.0"),
    ('[reference]\nz = "__import__(\'os\').system(\'echo hacked\')"\n', "reference.z"),
    ('[reference]\nz = "t.__class__"\n', "attribute"),
    ('[disturbance]\nw = "1"\n', "disturbance.w"),
    ('[controller]\nname = "nope"\n', "controller.name = 'nope'"),
    ('[controller]\nname = "pid"\n[controller.gains]\nbogus = 1\n', "bogus"),
])
def test_bad_input_exits_2_with_named_message(tmp_path, body, needle):
    r = run("simulate", str(write(tmp_path, body)), "--out", str(tmp_path / "o"))
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert needle in r.stderr
    assert "Traceback" not in r.stderr and "hacked" not in r.stdout


def test_bad_grid_exits_2(tmp_path):
    f = tmp_path / "sc.toml"
    f.write_text('name = "x"\n[simulation]\nduration = 0.2005\ndt = 0.001\n')
    r = run("simulate", str(f))
    assert r.returncode == 2 and "simulation.duration = 0.2005" in r.stderr
    f.write_text('name = "x"\n[simulation]\nduration = 1\ndt = 0\n')
    r = run("simulate", str(f))
    assert r.returncode == 2 and "simulation.dt" in r.stderr


def test_missing_scenario_exits_2(tmp_path):
    r = run("simulate", str(tmp_path / "nope.toml"))
    assert r.returncode == 2 and "no such file" in r.stderr and "Traceback" not in r.stderr


def test_unknown_controller_option_exits_2():
    r = run("simulate", "hover", "--controller", "nope+pid-att")
    assert r.returncode == 2 and "controller.position = 'nope'" in r.stderr
