"""Monte Carlo campaigns: draws per (seed, run), chunk-independent results, summary statistics,
validation of [montecarlo], and campaigns on real Dask clusters (embedded, external, killed and
resumed) that agree to the last bit."""

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from importlib import resources

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from quadsmc import registered, scenario_from_dict
from quadsmc.studies.campaign import chunk_ranges
from quadsmc.studies.campaign_statistics import cvar, quantile, summarize
from quadsmc.studies.draws import sample_runs, simulate_runs
from quadsmc.studies.montecarlo_config import montecarlo_config
from quadsmc.cli import cli
from quadsmc.scenario.files import ScenarioError

PAPER = str(resources.files("quadsmc").joinpath("scenarios", "paper-shaped.toml"))
CASCADE = "nn-bftsmc+nn-fismc"
CONTROLLERS = ["pid"] + ([CASCADE] if CASCADE.split("+")[0] in {r[0] for r in registered()} else [])

MONTECARLO = """
[montecarlo.uncertainty]
deltas = { Jr = 0.1 }
[montecarlo.disturbance]
scale = { all = [0.5, 1.5], psi = [0.9, 1.1] }
shift = { all = [0.0, 3.0] }
[montecarlo.initial]
std = [0.1, 0.1, 0.1, 0.02, 0.02, 0.02, 0, 0, 0, 0, 0, 0]
"""


def write_scenario(path, duration=0.5, extra=MONTECARLO):
    path.write_text(f'name = "mc-test"\ninclude = ["{PAPER}"]\n[simulation]\n'
                    f"duration = {duration}\n[sensors]\nnoise_std = [1e-3, 1e-3, 1e-3, 1e-4, "
                    f"1e-4, 1e-4, 0, 0, 0, 0, 0, 0]\n{extra}")
    return path


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    return write_scenario(tmp_path_factory.mktemp("sc") / "mc.toml")


@pytest.fixture(scope="module")
def scenario(scenario_file):
    from quadsmc import load_scenario

    return load_scenario(scenario_file)


# -- sampling -------------------------------------------------------------------------------
def test_draws_of_a_run_do_not_depend_on_chunking(scenario):
    whole = sample_runs(scenario, range(20), seed=7)
    for size in (1, 3, 7, 20):
        parts = [sample_runs(scenario, r, seed=7) for r in chunk_ranges(20, size)]
        for field in ("scale", "shift", "x0"):
            assert np.array_equal(np.concatenate([getattr(p, field) for p in parts]),
                                  getattr(whole, field))
        for k, v in whole.factors.items():
            assert np.array_equal(np.concatenate([p.factors[k] for p in parts]), v)
    alone = sample_runs(scenario, [13], seed=7)
    assert np.array_equal(alone.x0[0], whole.x0[13])
    assert not np.array_equal(sample_runs(scenario, [13], seed=8).x0[0], whole.x0[13])


def test_draws_respect_the_declared_ranges(scenario):
    d = sample_runs(scenario, range(400), seed=0)
    assert 0.6 <= d.factors["m"].min() and d.factors["m"].max() <= 1.4  # [uncertainty].delta
    assert d.factors["m"].max() > 1.35 and d.factors["m"].min() < 0.65
    assert np.all(np.abs(d.factors["Jr"] - 1) <= 0.1)  # montecarlo.uncertainty.deltas
    assert np.all((d.scale[:, :5] >= 0.5) & (d.scale[:, :5] <= 1.5))
    assert np.all(np.abs(d.scale[:, 5] - 1) <= 0.1)
    assert np.all((d.shift >= 0) & (d.shift <= 3))
    assert np.all(d.x0[:, 6:] == 0)
    assert abs(d.x0[:, 0].std() - 0.1) < 0.015


def test_one_kind_of_draw_never_shifts_another(scenario):
    bare = scenario.model_copy(update={"montecarlo": {}})
    a, b = sample_runs(scenario, range(5), seed=1), sample_runs(bare, range(5), seed=1)
    assert np.array_equal(a.factors["m"], b.factors["m"])  # disturbance/initial draws differ
    assert np.all(b.scale == 1) and np.all(b.shift == 0)
    assert np.array_equal(b.x0, np.zeros((5, 12)))


def test_chunk_sizes_1_7_16_give_identical_per_run_metrics(scenario):
    sc = scenario.model_copy(update={"simulation": scenario.simulation.model_copy(
        update={"duration": 0.25})})
    for name in CONTROLLERS:
        whole = simulate_runs(sc, name, range(16), seed=3)
        assert sorted(set(whole["run"])) == list(range(16))
        for size in (1, 7):
            parts = pd.concat([simulate_runs(sc, name, r, seed=3)
                               for r in chunk_ranges(16, size)], ignore_index=True)
            pd.testing.assert_frame_equal(parts, whole, check_exact=True)


# -- statistics -----------------------------------------------------------------------------
def synthetic():
    rows = []
    for run in range(20):
        for ctrl, value in (("a", float(run + 1)), ("b", 2.0 * (run + 1))):
            diverged = ctrl == "b" and run in (0, 1)
            rows.append((run, ctrl, "z", "rmse", math.nan if diverged else value))
            rows.append((run, ctrl, "x", "settling_time", math.inf if run >= 18 else 1.0))
            rows.append((run, ctrl, "all", "diverged", float(diverged)))
    return pd.DataFrame(rows, columns=["run", "controller", "channel", "metric", "value"])


def test_summary_against_hand_computed_numbers():
    s = summarize(synthetic()).set_index(["controller", "channel", "metric"])
    a = s.loc[("a", "z", "rmse")]
    assert a["n"] == 20 and a["mean"] == 10.5
    assert a["std"] == pytest.approx(math.sqrt(35.0))  # sample std of 1..20
    assert a["p5"] == pytest.approx(1.95)  # h = 19·0.05 = 0.95: 1 + 0.95·(2 − 1)
    assert a["p50"] == pytest.approx(10.5) and a["p95"] == pytest.approx(19.05)
    assert a["cvar95"] == 20.0  # ceil(0.05·20) = 1 worst value
    assert a["failure_rate"] == 0.0
    b = s.loc[("b", "z", "rmse")]  # runs 0 and 1 diverged: 18 values 6, 8, …, 40
    assert b["n"] == 18 and b["mean"] == 23.0 and b["cvar95"] == 40.0
    assert b["failure_rate"] == 0.1
    st = s.loc[("a", "x", "settling_time")]  # two runs never settle
    assert st["mean"] == math.inf and st["p50"] == 1.0 and st["p95"] == math.inf
    assert s.loc[("b", "all", "diverged"), "mean"] == 0.1


def test_cvar_and_quantile():
    x = np.arange(1.0, 101.0)
    assert cvar(x) == 98.0  # mean of the 5 largest
    assert cvar(np.arange(1.0, 41.0)) == 39.5  # ceil(2) = 2 worst
    assert cvar(np.arange(1.0, 42.0)) == 40.0  # ceil(2.05) = 3 worst: 39, 40, 41
    assert cvar([3.0, math.nan, 1.0]) == 3.0
    assert quantile(x, 0.05) == pytest.approx(np.quantile(x, 0.05))
    assert quantile([1.0, math.inf, math.inf], 0.9) == math.inf
    assert math.isnan(quantile([math.nan], 0.5))


# -- validation -----------------------------------------------------------------------------
@pytest.mark.parametrize("extra, field", [
    ("[montecarlo]\nrunz = 3\n", "montecarlo.runz"),
    ("[montecarlo.disturbance]\nscale = { z = [2.0, 1.0] }\n", "montecarlo.disturbance.scale"),
    ("[montecarlo.disturbance]\nshift = { w = [0.0, 1.0] }\n", "montecarlo.disturbance.shift"),
    ("[montecarlo.initial]\nstd = [0.1, 0.1]\n", "montecarlo.initial.std"),
    ("[montecarlo.uncertainty]\ndeltas = { q = 0.1 }\n", "montecarlo.uncertainty.deltas"),
    ("[montecarlo.uncertainty]\ndelta = 1.5\n", "montecarlo.uncertainty.delta"),
    ("[montecarlo]\nheadline = [\"z.rmsee\"]\n", "montecarlo.headline"),
    ("[montecarlo]\nruns = 0\n", "montecarlo.runs"),
])
def test_bad_montecarlo_table_exits_2_naming_the_field(tmp_path, extra, field):
    path = write_scenario(tmp_path / "bad.toml", extra=extra)
    res = CliRunner().invoke(cli, ["montecarlo", str(path), "--controller", "pid",
                                   "--runs", "2", "--out", str(tmp_path / "out")])
    assert res.exit_code == 2, res.output
    assert field in res.output
    assert not (tmp_path / "out").exists()


def test_bad_options_exit_2(scenario_file, tmp_path):
    for args, expect in ((["--controller", "nope"], "nope"), (["--runs", "0"], "--runs"),
                         (["--chunk", "0"], "--chunk"), (["--controller", "pid,pid"], "distinct"),
                         (["--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], "--workers")):
        res = CliRunner().invoke(cli, ["montecarlo", str(scenario_file), "--runs", "2",
                                       "--out", str(tmp_path / "o"), *args])
        assert res.exit_code == 2 and expect in res.output, (args, res.output)


def test_stale_chunks_without_manifest_are_refused(scenario_file, tmp_path):
    stale = tmp_path / "o" / "chunks" / "pid" / "chunk-00000.csv"
    stale.parent.mkdir(parents=True)
    stale.write_text("run,controller,channel,metric,value\n")
    res = CliRunner().invoke(cli, ["montecarlo", str(scenario_file), "--controller", "pid",
                                   "--runs", "2", "--out", str(tmp_path / "o"), "--resume"])
    assert res.exit_code == 2 and "no manifest.json" in res.output


def test_config_errors_name_the_scenario(scenario):
    bad = scenario.model_copy(update={"montecarlo": {"initial": {"std": [0.0] * 12,
                                                                 "half_width": [0.0] * 12}}})
    with pytest.raises(ScenarioError, match=r"mc-test: montecarlo\.initial.*one of them"):
        montecarlo_config(bad)


# -- campaigns on Dask ----------------------------------------------------------------------
def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc):
    """End a process we started, and its children (it leads its own process group)."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.fixture(scope="module")
def scheduler():
    """A real ``dask scheduler`` with two single-threaded ``dask worker`` processes."""
    from dask.distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    procs = [subprocess.Popen(["dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], **quiet)]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen(["dask", "worker", address, "--nworkers", "1",
                                           "--nthreads", "1", "--no-dashboard"], **quiet))
        deadline = time.monotonic() + 60
        while True:
            try:
                with Client(address, timeout="5s") as c:
                    c.wait_for_workers(2, timeout=max(1.0, deadline - time.monotonic()))
                    break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        yield address
    finally:
        for p in reversed(procs):
            _stop(p)


RUNS = "8"


def _campaign(scenario_file, out, *args):
    res = CliRunner().invoke(cli, ["montecarlo", str(scenario_file), "--controller",
                                   ",".join(CONTROLLERS), "--runs", RUNS, "--seed", "11",
                                   "--out", str(out), *args])
    assert res.exit_code == 0, res.output + repr(res.exception)
    return out


@pytest.fixture(scope="module")
def local_run(scenario_file, tmp_path_factory):
    """The reference: an embedded LocalCluster of 2 processes, chunks of 4."""
    return _campaign(scenario_file, tmp_path_factory.mktemp("local") / "out",
                     "--workers", "2", "--chunk", "4")


@pytest.mark.dask
def test_local_cluster_campaign_writes_every_output(local_run):
    runs = pd.read_csv(local_run / "runs.csv")
    assert list(runs.columns) == ["run", "controller", "channel", "metric", "value"]
    assert sorted(set(runs["run"])) == list(range(int(RUNS)))
    assert list(dict.fromkeys(runs["controller"])) == CONTROLLERS
    summary = pd.read_csv(local_run / "summary.csv")
    assert {"mean", "std", "p5", "p50", "p95", "cvar95", "failure_rate"} <= set(summary.columns)
    assert len(pd.read_csv(local_run / "draws.csv")) == int(RUNS)
    assert (local_run / "plots" / "z_rmse.png").stat().st_size > 1000
    m = json.loads((local_run / "manifest.json").read_text())
    assert m["status"] == "complete" and m["chunk"] == 4 and m["n_chunks"] == 2
    assert m["controllers"] == CONTROLLERS and m["seed"] == 11 and m["dask_version"]
    assert m["scenario"]["name"] == "mc-test" and m["wall_time_s"] > 0


@pytest.mark.dask
def test_external_scheduler_gives_the_same_bits(scheduler, scenario_file, local_run, tmp_path):
    out = _campaign(scenario_file, tmp_path / "ext", "--scheduler", scheduler, "--chunk", "3")
    assert json.loads((out / "manifest.json").read_text())["scheduler"] == scheduler
    for name in ("runs.csv", "summary.csv", "draws.csv"):
        assert (out / name).read_bytes() == (local_run / name).read_bytes(), name


@pytest.mark.dask
def test_killed_campaign_resumes_to_identical_files(scenario_file, local_run, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "quadsmc.cli", "montecarlo", str(scenario_file),
           "--controller", ",".join(CONTROLLERS), "--runs", RUNS, "--seed", "11",
           "--out", str(out), "--workers", "1", "--chunk", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        while not list(out.glob("chunks/*/chunk-*.csv")):
            assert proc.poll() is None and time.monotonic() < deadline, "no chunk landed"
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)  # the campaign and its cluster, mid-way
        proc.wait()
    finally:
        _stop(proc)
    landed = len(list(out.glob("chunks/*/chunk-*.csv")))
    assert 1 <= landed < int(RUNS) * len(CONTROLLERS)
    assert not (out / "runs.csv").exists()
    # A chunk counts as done once its ledger line is whole; the kill may fall between its file
    # landing and that line (the chunk is then recomputed), so trust the ledger, not the files.
    ledger = out / "chunks" / "ledger.jsonl"
    recorded = sum(1 for line in ledger.read_text().splitlines(keepends=True)
                   if line.endswith("\n")) if ledger.exists() else 0
    res = CliRunner().invoke(cli, ["montecarlo", str(scenario_file), "--controller",
                                   ",".join(CONTROLLERS), "--runs", RUNS, "--seed", "11",
                                   "--out", str(out), "--workers", "1", "--resume"])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "manifest.json").read_text())
    assert m["chunk"] == 1 and m["resumed_chunks"] >= recorded
    for name in ("runs.csv", "summary.csv", "draws.csv"):
        assert (out / name).read_bytes() == (local_run / name).read_bytes(), name


@pytest.mark.dask
def test_resume_checks_the_manifest(scenario_file, local_run):
    base = ["montecarlo", str(scenario_file), "--controller", ",".join(CONTROLLERS),
            "--runs", RUNS, "--out", str(local_run)]
    res = CliRunner().invoke(cli, base + ["--seed", "11"])
    assert res.exit_code == 2 and "--resume" in res.output
    res = CliRunner().invoke(cli, base + ["--seed", "12", "--resume"])
    assert res.exit_code == 2 and "seed: stored 11, now 12" in res.output
    res = CliRunner().invoke(cli, base + ["--seed", "11", "--resume", "--chunk", "2"])
    assert res.exit_code == 2 and "chunk" in res.output
    before = (local_run / "runs.csv").read_bytes()
    res = CliRunner().invoke(cli, base + ["--seed", "11", "--resume"])  # nothing left to run
    assert res.exit_code == 0, res.output
    assert (local_run / "runs.csv").read_bytes() == before


@pytest.mark.dask
def test_tables_are_written_as_parquet_beside_csv_with_their_dtypes(local_run):
    for name in ("runs", "summary", "draws"):
        csv = pd.read_csv(local_run / f"{name}.csv")
        pq = pd.read_parquet(local_run / f"{name}.parquet")
        assert list(pq.columns) == list(csv.columns)
        assert len(pq) == len(csv)
    runs = pd.read_parquet(local_run / "runs.parquet")
    assert runs["run"].dtype.kind == "i" and runs["value"].dtype == np.float64
    csv = pd.read_csv(local_run / "runs.csv", keep_default_na=False, na_values=[""],
                      **({} if int(pd.__version__.split(".")[0]) >= 3
                         else {"float_precision": "round_trip"}))
    np.testing.assert_array_equal(runs["value"].to_numpy(), csv["value"].to_numpy())


@pytest.mark.dask
def test_progress_moves_within_a_chunk(tmp_path):
    """Workers report every simulated second, so the count moves before a chunk lands."""
    from quadsmc import load_scenario
    from quadsmc.studies.campaign import run_campaign

    scenario = load_scenario(write_scenario(tmp_path / "sc.toml", duration=2.5))
    seen = []
    run_campaign(scenario, ["pid"], runs=2, chunk=2, workers=1, seed=3, out=tmp_path / "p",
                 progress=lambda done, total, failures: seen.append((done, total)))
    assert seen[0] == (0, 2) and seen[-1] == (2, 2)
    inside = [d for d, _ in seen if 0 < d < 2]
    assert inside and inside == sorted(inside)  # moved, and never backwards


@pytest.mark.dask
@pytest.mark.filterwarnings("ignore:Port .* is already in use")
def test_compile_once_flies_each_controller_once_compiled_loops_first_and_changes_nothing():
    from dask.distributed import Client, LocalCluster, get_task_stream

    from quadsmc import load_scenario
    from quadsmc.studies.cluster import compile_once

    d = load_scenario("hover").to_dict()
    d["simulation"]["duration"] = 0.1
    sc = scenario_from_dict(d)
    # the paper's pair with full fractional memory flies the Python loop, pid the compiled one
    slow = "nn-bftsmc+nn-fismc"
    d["controller"] = {"name": slow, "attitude": {"memory": "full"}}
    sc_slow = scenario_from_dict(d)
    scs = {slow: sc_slow, "pid": sc}
    before = {c: simulate_runs(scs[c], c, [0, 1], seed=2) for c in (slow, "pid")}
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster, Client(cluster) as client, \
            get_task_stream(client) as stream:
        compile_once(client, [(sc_slow, slow), (sc, "pid"), (sc_slow, slow), (sc, "pid")])
    tasks = sorted(stream.data, key=lambda t: min(s["start"] for s in t["startstops"]))
    flown = [t["key"].removeprefix("quadsmc-warm-").rsplit("-", 1)[0] for t in tasks]
    # one flight per controller; pid has a compiled loop (controllers.compiled), so it goes first
    assert flown == ["pid", slow.replace("+", "_")]
    for c, table in before.items():   # a warm flight leaves no state behind: same bits after it
        pd.testing.assert_frame_equal(simulate_runs(scs[c], c, [0, 1], seed=2), table,
                                      check_exact=True)
