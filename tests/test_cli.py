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


# -- what a user sees at 80 columns -------------------------------------------------------------

def run80(*args, cwd=None):
    import os

    env = dict(os.environ, COLUMNS="80")
    return subprocess.run([sys.executable, "-m", "quadsmc.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300, env=env)


def test_help_summaries_are_whole_sentences_at_80_columns():
    r = run80("--help")
    lines = r.stdout.split("Commands:")[1].strip().splitlines()
    assert len(lines) >= 6
    for line in lines:
        assert len(line) <= 80 and line.endswith(".") and "..." not in line, line


def test_simulate_output_fits_80_columns(tmp_path):
    f = write(tmp_path, '[initial]\nstate = [0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0]\n[reference]\n'
                        'x = 1\nz = 1\n')
    r = run80("simulate", str(f), "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    for line in r.stdout.splitlines():
        assert len(line) <= 80 and "…" not in line, line
    # 0.2 s is too short to reach 90 % of the x step: "never"; y has no step: "—".
    assert "never" in r.stdout and "—" in r.stdout and "nan" not in r.stdout


def test_campaign_bar_and_tables_fit_80_columns():
    import io

    from rich.console import Console

    from quadsmc.cli import _campaign_progress

    buf = io.StringIO()
    console = Console(file=buf, width=80, force_terminal=True, color_system=None)
    with _campaign_progress(console) as bar:
        task = bar.add_task("runs", total=2000, failures=3)
        bar.update(task, completed=250.4)
        bar.refresh()
    text = buf.getvalue().replace("\r", "\n")
    shown = [ln for ln in text.splitlines() if "runs" in ln]
    assert shown, text
    line = shown[-1].strip()
    assert len(line) <= 80 and "…" not in line, line
    assert "250/2000" in line and "3 diverged" in line and "0:00:" in line


def test_prefilter_on_a_circle_warns_on_the_command_line(tmp_path):
    f = write(tmp_path, '[reference]\nx = "cos(t)"\ny = "sin(t)"\nz = 1\nprefilter_omega = 2.0\n'
                        'prefilter_channels = ["x", "y"]\n')
    r = run("simulate", str(f), "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    assert "warning: reference.x = 'cos(t)': the prefilter" in r.stderr
    assert "Traceback" not in r.stderr


def test_a_half_controller_alone_is_told_how_to_pair(tmp_path):
    f = write(tmp_path, "")
    r = run("simulate", str(f), "--controller", "fsmc", "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert "POSITION+ATTITUDE" in r.stderr and "'nn-bftsmc+fsmc'" in r.stderr
