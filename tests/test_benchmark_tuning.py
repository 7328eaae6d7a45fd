"""Tuning on the benchmark (quadsmc.studies.benchmark_tuning), the leaderboard's uncertainty
and the tuned comparison: the split, the box rule on a toy law with a known optimum, resume,
bad input, and one tiny tuned benchmark end to end."""

import json
import re
import subprocess
import textwrap
import tomllib

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadsmc.controllers.stack import ControllerStack
from quadsmc.plants.choice import describe
from quadsmc.simulation.loop import build_controller
from quadsmc.studies import benchmark as bm
from quadsmc.studies import benchmark_tuning as bt
from quadsmc.studies.draws import run_generator
from quadsmc.studies.tuning import BOX_DECADES, POPULATION, read_record


# -- the split -----------------------------------------------------------------------------
@given(st.integers(1, 400), st.integers(1, 400))
def test_the_split_never_shares_a_seed(n_train, n_eval):
    train, evaluation = bt.training_runs(n_train), bt.evaluation_runs(n_eval)
    assert not set(train) & set(evaluation)
    # The draws themselves: every stream of a training run differs from the evaluation runs'.
    i, j = n_train - 1, n_eval - 1
    for stream in ("uncertainty", "disturbance", "sensors", "faults"):
        a = run_generator(*train[i], stream).random(4)
        b = run_generator(*evaluation[j], stream).random(4)
        assert not np.array_equal(a, b)


def test_the_split_of_tasks():
    # SPEC §15.1: four held-out tasks, the other nine train.
    assert set(bt.HELD_OUT_TASKS) == {"circle-fast", "lemniscate-6", "motor-loss", "noisy"}
    assert set(bt.TRAIN_TASKS) == set(bm.TASKS) - set(bt.HELD_OUT_TASKS) and len(bt.TRAIN_TASKS) == 9
    assert bt.split_tasks(bm.TASKS) == (tuple(sorted(bt.TRAIN_TASKS)), tuple(sorted(bt.HELD_OUT_TASKS)))
    assert [r for _, r in bt.training_runs(3)] == [1000, 1001, 1002]
    assert bt.evaluation_runs(1000)[-1] == (0, 999)
    with pytest.raises(bt.TuningSetupError, match="--seeds 1001: expected at most 1000"):
        bt.evaluation_runs(1001)
    assert bt.split_tasks(["step", "noisy"], held_out=["noisy"]) == (("step",), ("noisy",))
    with pytest.raises(bt.TuningSetupError, match="--held-out 'step': also in --tune-tasks"):
        bt.split_tasks(["step"], tune_tasks=["step"], held_out=["step", "noisy"])
    with pytest.raises(bt.TuningSetupError, match="none of the default training tasks"):
        bt.split_tasks(["noisy", "motor-loss"])


# -- the box rule and the optimizer on a toy law --------------------------------------------
def test_a_toy_law_is_tuned_to_its_known_optimum(tmp_path):
    """A law whose cost is closed-form in its gains: log-distance of (k1, k2) to their best
    values (3 g0₁ and g0₂ / 5, both inside the one-decade box). The procedure — box around the
    defaults, DE, ledger, gains file — lands within 5 % of them."""
    g0 = (2.0, [1.0, 4.0])
    best = (6.0, [0.2, 0.8])
    problem = bt.BenchmarkTuning("toy", "quadsmc", (("gains", "k1"), ("gains", "k2")), g0, (), 1)
    calls = []

    def evaluate(p, Z):
        calls.append(len(Z))
        out = []
        for z in Z:
            t = p.tables(z)["gains"]
            out.append((np.log10(t["k1"] / best[0])) ** 2
                       + (np.log10(t["k2"][0] / best[1][0])) ** 2)
        return np.array(out)

    r = bt.tune_problem(problem, evaluate, budget=20 * POPULATION, seed=3, folder=tmp_path / "t",
                        gains_root=tmp_path / "g", command="test")
    gains = tomllib.loads(r.file.read_text())["controller"]["gains"]
    assert gains["k1"] == pytest.approx(best[0], rel=0.05)
    assert gains["k2"] == pytest.approx(best[1], rel=0.05)
    assert np.all(np.abs(r.z) <= BOX_DECADES)
    assert r.cost <= r.start_cost and r.evaluations == 20 * POPULATION == sum(calls)
    rec = read_record(r.file)
    assert rec["controller"] == "toy" and rec["plant"] == "quadsmc" and rec["budget"] == 240
    # Resumed: every candidate comes from the ledger, nothing is evaluated again, same result;
    # a larger budget replays those and evaluates only the new generations.
    again = bt.tune_problem(problem, evaluate, budget=20 * POPULATION, seed=3,
                            folder=tmp_path / "t", gains_root=tmp_path / "g", resume=True)
    assert sum(calls) == 240 and np.array_equal(again.z, r.z)
    bt.tune_problem(problem, evaluate, budget=22 * POPULATION, seed=3, folder=tmp_path / "t",
                    gains_root=tmp_path / "g", resume=True)
    assert sum(calls) == 240 + 2 * POPULATION
    with pytest.raises(bt.TuningSetupError, match="already holds a tuning"):
        bt.tune_problem(problem, evaluate, budget=12, seed=3, folder=tmp_path / "t",
                        gains_root=tmp_path / "g")
    with pytest.raises(bt.TuningSetupError, match="differs in seed"):
        bt.tune_problem(problem, evaluate, budget=12, seed=4, folder=tmp_path / "t",
                        gains_root=tmp_path / "g", resume=True)
    with pytest.raises(bt.TuningSetupError, match="expected at least 12"):
        bt.tune_problem(problem, evaluate, budget=11, seed=3, folder=tmp_path / "u",
                        gains_root=tmp_path / "g")


def test_the_box_is_centred_on_the_benchmark_auto_gains():
    """g0 is what the benchmark flies (the auto rule on the plant), read here from the built
    controller, and z = ±1 scales every channel by ten with its ratios kept."""
    sc = bm.load_task("step", "quadsmc", quick=True)
    p = bt.tuning_problem("pid-pos+indi", "quadsmc", [sc], seeds=1)
    built = build_controller(sc, "pid-pos+indi")
    assert p.names == (("position", "omega"), ("attitude", "omega"), ("attitude", "omega_f"))
    assert np.allclose(p.centers[1], np.ravel(built.attitude.gains.omega))
    tables = p.tables([1.0, -1.0, 0.0])
    assert np.allclose(tables["attitude"]["omega"], np.ravel(built.attitude.gains.omega) / 10)
    assert np.allclose(tables["position"]["omega"], np.ravel(built.position.gains.omega) * 10)
    flown = build_controller(p.scenario(sc, [1.0, -1.0, 0.0]), "pid-pos+indi")
    assert np.allclose(np.ravel(flown.attitude.gains.omega), np.ravel(built.attitude.gains.omega) / 10)


def test_the_cost_is_spec_15_2():
    """c_r = RMSE / s_τ, 10 for a failed run (NaN RMSE included); the candidate's cost the mean
    over tasks of the per-task median plus 0.5 × the saturated fraction of all runs."""
    r = pd.DataFrame({"pos_rmse": [0.9, 0.01, np.nan, 0.3], "failed": [False, False, False, True]})
    assert bt.run_cost(r, 0.5).tolist() == pytest.approx([1.8, 0.02, 10.0, 10.0])
    # A median: one unlucky draw of three does not move a task's cost.
    assert bt.tuning_cost([[0.1, 0.2, 10.0]], [0.0] * 3) == pytest.approx(0.2)
    assert bt.tuning_cost([[0.1, 0.3], [2.0]], [0.0, 1.0, np.nan]) == pytest.approx(
        (0.2 + 2.0) / 2 + bt.SATURATION_WEIGHT / 3)
    assert bt.FAILED_RUN_COST == 10.0 and bt.SATURATION_WEIGHT == 0.5


@pytest.mark.parametrize("task, scale", [
    ("circle-slow", 1.0),  # radius 1 about its centre, whole turns in 20 s
    ("circle-fast", 1.0),
    ("hover-gusts", bt.SCALE_FLOOR),  # a reference that does not move
    ("step", bt.SCALE_FLOOR),
    # x = sin ωt, y = ½ sin 2ωt over 20 s: RMS √(½ + ⅛) up to the part period
    ("lemniscate-6", np.sqrt(0.625)),
])
def test_the_task_scale_is_the_reference_rms_excursion(task, scale):
    assert bt.task_scale(bm.load_task(task, "quadsmc")) == pytest.approx(scale, rel=0.02)


# -- the uncertainty of the leaderboard ------------------------------------------------------
def _runs(rng, tasks=3, ctrls=("se3", "a", "b"), seeds=6, fail=0.15):
    rows = []
    for t in range(tasks):
        for k, c in enumerate(ctrls):
            for s in range(seeds):
                failed = bool(rng.random() < fail) and c != "se3"
                rows.append((f"t{t}", "p", c, s, float(rng.lognormal(-k * 0.3, 0.3)),
                             0.1, False, failed))
    return pd.DataFrame(rows, columns=["task", "plant", "controller", "run", "pos_rmse",
                                       "pos_peak", "diverged", "failed"])


@settings(max_examples=25)
@given(st.integers(0, 10_000))
def test_resampling_the_identity_reproduces_the_score(seed):
    """The vectorized computation the intervals resample, fed the original seeds, gives the
    leaderboard's medians and the score exactly."""
    runs = _runs(np.random.default_rng(seed))
    board = bm.leaderboard(runs)
    sc = bm.score(board).set_index("controller")
    tasks, ctrls, R = bm._cube(runs, "p")
    med, s = bm._resampled(R, np.arange(R.shape[-1])[None], ctrls.index("se3"))
    for c in ctrls:
        want = sc.loc[c, "relative_rmse"]
        assert (np.isnan(want) and np.isnan(s[ctrls.index(c), 0])) or \
            s[ctrls.index(c), 0] == pytest.approx(want, rel=1e-12)
    m = board[(board.metric == "pos_rmse") & (board.statistic == "median")]
    for r in m.itertuples():
        got = med[tasks.index(r.task), ctrls.index(r.controller), 0]
        assert (np.isnan(r.value) and np.isinf(got)) or got == pytest.approx(r.value)


def test_intervals_contain_the_estimates_and_ranks_follow_the_tests():
    runs = _runs(np.random.default_rng(5), seeds=12, fail=0.0)
    board = bm.leaderboard(runs)
    b2, sc = bm.with_uncertainty(runs, board, bm.score(board))
    assert len(b2) == len(board) + 2 * 9
    assert np.all(sc["relative_rmse_low"] <= sc["relative_rmse"] + 1e-12)
    assert np.all(sc["relative_rmse"] <= sc["relative_rmse_high"] + 1e-12)
    # b is 0.74× a per run in distribution, a 0.74× se3: 36 pairs each, clear differences.
    assert list(sc["controller"]) == ["b", "a", "se3"] and list(sc["rank"]) == [1, 2, 3]
    # The same runs relabelled: a controller identical to the best shares its rank.
    twin = runs[runs.controller == "b"].assign(controller="b2")
    both = pd.concat([runs, twin], ignore_index=True)
    board = bm.leaderboard(both)
    _, sc = bm.with_uncertainty(both, board, bm.score(board))
    assert sc.set_index("controller").loc[["b", "b2"], "rank"].tolist() == [1, 1]


# -- bad input --------------------------------------------------------------------------------
def _cli(*args, env=None):
    from click.testing import CliRunner

    from quadsmc.cli import cli

    r = CliRunner().invoke(cli, ["benchmark", *args], env=env)
    return subprocess.CompletedProcess(args, r.exit_code, r.stdout, r.stderr)


@pytest.mark.parametrize("args, match", [
    (["--tune", "11"], r"--tune 11: expected an integer >= 12 \(one generation"),
    (["--tune", "12", "--tune-tasks", "step", "--held-out", "noisy,step"],
     r"--held-out 'step': also in --tune-tasks"),
    (["--tune-seeds", "2"], r"given without --tune"),
    (["--tune", "12", "--tune-seeds", "0"], r"--tune-seeds 0: expected an integer >= 1"),
    (["--tune", "12", "--gains", "tuned"], r"--gains tuned with --tune"),
    (["--gains", "benchmark-tuned", "--tasks", "step"], r"pid.toml is missing"),
    (["--tune", "12", "--seeds", "1001"], r"--seeds 1001: expected at most 1000 with --tune"),
    (["--tune", "12", "--tuned-gains", "shipped"], r"the shipped gains are read, never written"),
])
def test_bad_tuning_input_exits_2_with_one_line(args, match, tmp_path):
    r = _cli("--quick", "--out", str(tmp_path / "o"), "--controllers", "pid", *args)
    assert r.returncode == 2, r.stderr
    assert re.search(match, r.stderr) and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()  # before anything ran


def test_a_user_law_without_a_tunable_box_is_refused(tmp_path, monkeypatch):
    (tmp_path / "boxless.py").write_text(textwrap.dedent("""
        from quadsmc.controllers import VehicleController, make_controller

        class Mine(VehicleController):
            name = "mine"

            def _setup(self):
                self.inner = make_controller("pid", self.params, self.dt)

            def init(self, batch):
                return self.inner.init(batch)

            def step(self, t, x, ref, state):
                return self.inner.step(t, x, ref, state)
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    r = _cli("--quick", "--tasks", "step", "--out", str(tmp_path / "o"), "--tune", "12",
             "--controllers", "boxless:Mine,se3")
    assert r.returncode == 2
    assert "'boxless:Mine' declares no tunable gains; expected a class attribute tunable" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "o").exists()


# -- a tiny tuned benchmark --------------------------------------------------------------------
@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    out = tmp_path_factory.mktemp("tuned")
    res = bm.run_benchmark(out, tasks=["step", "circle-slow"], controllers=["pid", "se3"],
                           seeds=2, quick=True, workers=1, tune=12, tune_tasks=["step"],
                           tune_seeds=1)
    return res, out


@pytest.mark.slow
def test_a_tiny_tuned_benchmark_writes_both_leaderboards(tuned):
    res, out = tuned
    for f in ("leaderboard.md", "leaderboard.html", "score.csv", "comparison.csv",
              "kendall.csv", "tuning.csv", "leaderboard-tuned.png",
              "benchmark-tuned/leaderboard.md", "gains/quadsmc/pid.toml",
              "gains/quadsmc/se3.toml", "tuning/quadsmc/se3/evaluations.csv"):
        assert (out / f).exists(), f
    comp = pd.read_csv(out / "comparison.csv")
    assert set(comp["split"]) == set(bm.SPLITS) and set(comp["gains"]) == {"auto",
                                                                           "benchmark-tuned"}
    assert set(comp[comp.split == "training tasks"]["tasks_compared"]) == {1}
    assert len(pd.read_csv(out / "kendall.csv")) == 2
    # Training flew run 1000 only; the cells the evaluation runs 0, 1 (their manifests).
    ident = json.loads((out / "tuning/quadsmc/se3/tuning.json").read_text())
    assert ident["train_runs"] == [1000] and ident["tasks"] == ["step"]
    man = json.loads((out / "cells/step/quadsmc/manifest.json").read_text())
    assert man["seed"] == 0
    # The tuned cells fly the file's gains, and --gains benchmark-tuned reuses them.
    file = tomllib.loads((out / "gains/quadsmc/se3.toml").read_text())["controller"]["gains"]
    (cell,) = bm.plan_cells(["step"], ["quadsmc"], ["se3"], quick=True, gains="benchmark-tuned",
                            tuned_gains=out / "gains")
    assert cell.own["se3"].controller.gains == file
    md = (out / "leaderboard.md").read_text()
    assert "## Auto and benchmark-tuned, side by side" in md and "Kendall's τ" in md
    assert "### quadsmc, held-out tasks" in md and "95% CI" in md


@pytest.mark.parametrize("controller, plant", [("pid-pos+indi", "quadsmc"),
                                               ("nn-bftsmc+nn-fismc", "quadsmc"),
                                               ("geo-a", "crazyflie"),
                                               ("mpc-pos+indi", "quadsmc")])
def test_a_generation_flown_as_one_batch_costs_what_each_candidate_costs_alone(controller,
                                                                                 plant):
    sc = bm.load_task("random", plant, quick=True)
    sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"duration": 2.5})})
    p = bt.tuning_problem(controller, plant, [sc], seeds=2)
    Z = np.random.default_rng(3).uniform(-1, 1, (3, len(p.names)))
    Z[0] = 0.0
    ctrls = [build_controller(describe(None, g).scenario(g), controller)
             for g in (p.scenario(sc, z) for z in Z)]
    ControllerStack(ctrls, [2] * 3).compiled_form(6)  # joins: the generation flies as one batch
    stacked = bt.task_runs(p, 0, Z)
    alone = bt.task_runs(p, 0, Z, stack=False)
    for a, b in zip(stacked, alone):
        assert a.shape == (3, 2)
        assert np.array_equal(a, b)
    assert len(set(stacked[0][:, 0])) == 3  # the candidates differ: their gains were flown


def test_the_shipped_gains_fly_every_default_controller_on_every_plant(tmp_path):
    """``--tuned-gains shipped``: one file per default controller and plant, each read as
    the benchmark reads it, with its tuning record."""
    for plant in bm.PLANTS:
        for c in bm.DEFAULT_CONTROLLERS:
            tables = bt.benchmark_gains(bt.SHIPPED_GAINS, plant, c)
            rec = read_record(bt.gains_path(bt.SHIPPED_GAINS, plant, c))
            assert rec["controller"] == c and rec["plant"] == plant and rec["budget"] == 96
            assert rec["cost"] <= rec["start_cost"]
            assert set(tables) & {"gains", "position", "attitude"}
    r = _cli("--quick", "--out", str(tmp_path / "o"), "--controllers", "pid", "--tasks", "step",
             "--gains", "benchmark-tuned", "--tuned-gains", "shipped")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "o" / "leaderboard.md").exists()
