"""quadsmc benchmark: tasks, bad input, the leaderboard's arithmetic, a tiny run in Chromium."""

import re
import shutil
import subprocess
import textwrap

import numpy as np
import pandas as pd
import pytest

from quadsmc.studies import benchmark as bm
from quadsmc.studies.benchmark_runs import per_run
from quadsmc.scenario.references import Reference


@pytest.mark.parametrize("task", bm.TASKS)
def test_every_task_loads_on_every_plant(task):
    for plant in ("quadsmc", "hummingbird"):
        sc = bm.load_task(task, plant, quick=True)
        assert sc.simulation.duration == bm.QUICK_DURATION
        assert sc.description.strip()
        assert sc.rotorpy.fly == (plant != "quadsmc")


def test_quick_scales_the_fault_times():
    assert bm.load_task("payload", "quadsmc").faults.payload_t == 5.0
    assert bm.load_task("payload", "quadsmc", quick=True).faults.payload_t == 1.25


def test_random_primitives_are_minimum_jerk_quintics_joined_smoothly():
    """Each segment matches position, velocity and acceleration at both ends (C² joins) and
    the goals stay within the stated ranges; the same seed gives the same motion."""
    start = [0.0, 0.0, 2.0]
    ref = bm.random_primitives(3, 20.0, start)
    assert ref == bm.random_primitives(3, 20.0, start) != bm.random_primitives(4, 20.0, start)
    r = Reference(ref["x"], ref["y"], ref["z"], 0.0)
    eps = 1e-6
    for tj in (5.0, 10.0, 15.0):
        a, b = r.sample(np.array([tj - eps])), r.sample(np.array([tj + eps]))
        for k in range(3):
            assert np.allclose(a[k][0, :3], b[k][0, :3], atol=1e-4)
    s = r.sample(np.array([0.0, 5.0, 10.0, 15.0, 20.0]))
    assert np.allclose(s[0][0, :3], start) and np.allclose(s[1][0, :3], 0)
    assert np.all(np.abs(s[0][1:, :3] - start) <= 2 + 1e-9)
    assert np.all(np.abs(s[1][1:, :3]) <= 2 + 1e-9) and np.all(np.abs(s[2][1:, :3]) <= 2 + 1e-9)


def test_score_is_the_median_ratio_with_failures_apart():
    rows = []
    for task, rm in (("a", {"se3": 1.0, "c": 0.5}), ("b", {"se3": 2.0, "c": 4.0}),
                     ("d", {"se3": 1.0, "c": 0.1})):
        for ctrl, v in rm.items():
            failed = task == "d" and ctrl == "c"
            for run in range(3):
                rows.append((task, "quadsmc", ctrl, run, v, 0.1, False, failed))
    runs = pd.DataFrame(rows, columns=["task", "plant", "controller", "run", "pos_rmse",
                                       "pos_peak", "diverged", "failed"])
    s = bm.score(bm.leaderboard(runs)).set_index("controller")
    assert s.loc["c", "relative_rmse"] == pytest.approx(np.median([0.5, 2.0]))
    assert s.loc["c", "tasks_failed"] == 1 and s.loc["c", "tasks_compared"] == 2
    assert s.loc["se3", "relative_rmse"] == 1.0


def _cli(*args):
    from click.testing import CliRunner

    from quadsmc.cli import cli

    r = CliRunner().invoke(cli, ["benchmark", *args])
    return subprocess.CompletedProcess(args, r.exit_code, r.stdout, r.stderr)


@pytest.mark.parametrize("args, match", [
    (["--tasks", "nope"], r"--tasks 'nope': unknown task; expected one of circle-fast"),
    (["--controllers", "pid,foo"], r"--controllers 'foo'.*expected a vehicle controller"),
    (["--plants", "mars"], r"--plants 'mars': unknown plant"),
    (["--seeds", "0"], r"--seeds 0: expected an integer >= 1"),
    (["--limits", "gale"], r"--limits 'gale': unknown kind; expected wind, force"),
])
def test_bad_input_exits_2_with_one_message(args, match, tmp_path):
    r = _cli("--quick", "--out", str(tmp_path / "o"), *args)
    assert r.returncode == 2, r.stderr
    assert re.search(match, r.stderr) and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_task_a_plant_cannot_fly_is_named(tmp_path):
    pytest.importorskip("rotorpy")
    task = tmp_path / "pushed.toml"
    task.write_text(textwrap.dedent("""
        name = "pushed"
        [simulation]
        duration = 1.0
        dt = 0.001
        [disturbance]
        x = "0.5"
    """))
    r = _cli("--tasks", str(task), "--plants", "hummingbird", "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert "on hummingbird: cannot be flown" in r.stderr and "additive disturbances on x" in r.stderr


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    res = bm.run_benchmark(out, tasks=["step", "multirate"], controllers=["pid", "se3"],
                           seeds=2, quick=True, workers=1)
    return res, out


def test_tiny_benchmark_writes_the_long_leaderboard(tiny):
    res, out = tiny
    lb = pd.read_csv(out / "leaderboard.csv")
    assert list(lb.columns) == ["task", "plant", "controller", "metric", "statistic", "value"]
    assert set(lb["metric"]) == {"pos_rmse", "pos_peak", "failures", "runs"}
    # multirate cannot be flown by se3 (no position half): named, not dropped silently.
    assert ("multirate", "quadsmc", "se3") in res.cannot
    assert "se3" not in set(lb[lb.task == "multirate"].controller)
    md = (out / "leaderboard.md").read_text()
    assert "## Score" in md and "### step" in md and "multirate / quadsmc / se3" in md
    # The intervals are additions: the score and its columns keep their meaning.
    sc = pd.read_csv(out / "score.csv")
    assert list(sc.columns[:6]) == ["plant", "controller", "reference", "relative_rmse",
                                    "tasks_compared", "tasks_failed"]
    assert {"relative_rmse_low", "relative_rmse_high", "p_vs_best", "rank"} <= set(sc.columns)
    assert "| 95% CI |" in md and "pos_rmse median 95% CI" in md
    assert set(lb["statistic"]) == {"median", "p95", "count", "ci95_low", "ci95_high"}
    assert (out / "leaderboard-heatmap.png").exists() and (out / "leaderboard-scores.png").exists()
    # The runs behind the table: pos_rmse is the 3-axis RMSE of the campaign's metrics.
    assert not (out / "cells" / "step" / "quadsmc" / "plots").exists()  # the leaderboard draws
    cell = pd.read_csv(out / "cells" / "step" / "quadsmc" / "runs.csv")
    x = cell.query("controller == 'pid' and run == 0 and metric == 'rmse'").set_index("channel")
    expected = np.sqrt(sum(x.loc[c, "value"] ** 2 for c in "xyz"))
    got = res.runs.query("task == 'step' and controller == 'pid' and run == 0")["pos_rmse"]
    assert float(got.iloc[0]) == pytest.approx(expected, rel=1e-12)


def test_resume_reuses_the_cells(tiny, tmp_path):
    res, out = tiny
    again = bm.run_benchmark(out, tasks=["step", "multirate"], controllers=["pid", "se3"],
                             seeds=2, quick=True, workers=1, resume=True)
    pd.testing.assert_frame_equal(again.leaderboard, res.leaderboard)
    with pytest.raises(bm.BenchmarkError, match="already holds a campaign"):
        bm.run_benchmark(out, tasks=["step"], controllers=["pid"], seeds=2, quick=True, workers=1)


@pytest.mark.browser
def test_leaderboard_html_renders_in_chromium(tiny, tmp_path):
    if CHROMIUM is None:
        pytest.skip("chromium is not on PATH")
    _, out = tiny
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
             "--disable-background-networking", f"--user-data-dir={tmp_path / 'p'}"]
    r = subprocess.run([CHROMIUM, *flags, "--dump-dom", (out / "leaderboard.html").resolve().as_uri()],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    m = re.search(r"images loaded: (\d+) of (\d+)", r.stdout)
    assert m and m.group(1) == m.group(2) == "4"  # scores, heatmap, one per task, decoded
    assert r.stdout.count('onclick="quadsmcSort(this)"') > 10


def test_tuned_gains_give_each_controller_its_file_over_the_auto_base():
    """--gains tuned: each controller's campaign scenario carries the gains of its shipped
    file (read here with tomllib, not through the study), and the built controller uses them."""
    import tomllib
    from importlib import resources

    from quadsmc.simulation.loop import build_controller

    gains = resources.files("quadsmc").joinpath("gains")
    (cell,) = bm.plan_cells(["step"], ["quadsmc"], ["se3", "nn-bftsmc+nn-fismc"], quick=True,
                            gains="tuned")
    se3 = tomllib.loads(gains.joinpath("se3.toml").read_text())["controller"]["gains"]
    att = tomllib.loads(gains.joinpath("nn-fismc.toml").read_text())["controller"]["attitude"]
    assert cell.own["se3"].controller.gains == se3
    assert cell.own["nn-bftsmc+nn-fismc"].controller.attitude == att
    built = build_controller(cell.own["se3"], "se3")
    auto = build_controller(cell.scenario, "se3")
    assert np.allclose(np.ravel(built.gains.kx), np.ravel(se3["kx"]))
    assert not np.allclose(np.ravel(auto.gains.kx), np.ravel(se3["kx"]))
    folders = [f for _, _, f in cell.campaigns(bm.Path("o"))]
    assert [f.relative_to("o/cells-tuned").parts for f in folders] == [("step", "quadsmc", "se3"),
                                              ("step", "quadsmc", "nn-bftsmc_nn-fismc")]
    with pytest.raises(bm.BenchmarkError, match="user's class"):
        bm.plan_cells(["step"], ["quadsmc"], ["mylaw:Mine"], gains="tuned")
    with pytest.raises(bm.BenchmarkError, match="--gains 'best'"):
        bm.plan_cells(["step"], ["quadsmc"], ["se3"], gains="best")


def test_a_cell_whose_runs_all_diverged_counts_them_failed():
    """Every run diverged: the metrics are NaN, the pivot drops their columns; each run is
    still a failure (it crashed before)."""
    rows = [(r, "se3", ch, m, np.nan) for r in (0, 1) for ch in "xyz"
            for m in ("rmse", "peak_after_2s")]
    rows += [(r, "se3", "all", "diverged", 1.0) for r in (0, 1)]
    table = pd.DataFrame(rows, columns=["run", "controller", "channel", "metric", "value"])
    per = per_run(table)
    assert per["failed"].all() and per["diverged"].all() and per["pos_peak"].isna().all()
