"""Reliability: bounded, fault-tolerant, honest on failure.

Each test reproduces one failure a hostile or careless user found (the issue's list) and
checks what quadsmc now promises instead (docs/reliability.md): sizes checked against a
memory budget before allocation, input files bounded, checksummed results and resumable
campaigns that verify their chunks, output folders written as one unit, exit status 2 with a
named message for a user's mistake, 130 for Ctrl-C, and never a traceback.
"""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import tomli_w
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from quadsmc import load_results, load_scenario, scenario_from_dict, simulate
from quadsmc.cli import cli
from quadsmc.integrity import (INCOMPLETE, RECORD, IntegrityError, Ledger, OutputFolder,
                               OutputFolderError, verify_file)
from quadsmc.limits import (ENV_BUDGET, ResourceLimitError, check_simulation, format_size,
                            parse_size,
                            read_input_file, simulation_bytes)
from quadsmc.scenario.files import ScenarioError

BASE = 'name = "x"\n[simulation]\nduration = 0.05\ndt = 0.001\n'


def run_cli(*args, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "quadsmc.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, **(env or {})})


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def write(tmp_path, body, name="sc.toml"):
    f = tmp_path / name
    f.write_text(body)
    return f


def assert_user_error(res, *needles):
    """Exit 2, one ``error:`` line naming what is wrong, no traceback."""
    out = res.output if hasattr(res, "output") else res.stderr
    assert res.exit_code == 2 if hasattr(res, "exit_code") else res.returncode == 2, out
    assert "Traceback" not in out and out.lower().count("error:") == 1, out
    for n in needles:
        assert n in out, (n, out)


# -- 1. sizes known and checked before allocation --------------------------------------------
@pytest.mark.parametrize("body,needles", [
    ("duration = 1e9", ["1,000,000,000,000 control steps", "needs", "memory budget",
                        "shorten simulation.duration"]),
    ("dt = 1e-300", ["control steps", "needs"]),
    ("duration = inf", ["simulation.duration", "finite"]),
    ("duration = nan", ["simulation.duration", "finite"]),
    ("duration = 1e-12", ["shorter than one control step"]),
])
def test_grid_mistakes_exit_2_before_allocating(tmp_path, body, needles):
    key = body.split()[0]
    text = "\n".join(body if line.startswith(key + " ") else line for line in BASE.splitlines())
    res = invoke("simulate", write(tmp_path, text), "--out", tmp_path / "o")
    assert_user_error(res, *needles)
    assert not (tmp_path / "o").exists()


def test_huge_batch_exits_2_with_size_and_remedy(tmp_path):
    res = invoke("simulate", write(tmp_path, BASE), "--batch", 10**12, "--out", tmp_path / "o")
    assert_user_error(res, "1,000,000,000,000 vehicle(s)", "PB", "smaller --batch",
                      "--memory-budget")


def test_low_budget_refuses_what_fits_a_higher_one(tmp_path, monkeypatch):
    f = write(tmp_path, BASE)
    monkeypatch.setenv(ENV_BUDGET, "100kB")
    assert_user_error(invoke("simulate", f, "--batch", 50, "--out", tmp_path / "o"),
                      f"needs {format_size(simulation_bytes(50, 50))}",
                      "more than the memory budget of 100 kB")
    res = invoke("--memory-budget", "1GB", "simulate", f, "--batch", 50, "--out", tmp_path / "o")
    assert res.exit_code == 0, res.output
    assert_user_error(invoke("--memory-budget", "lots", "simulate", f), "memory budget = 'lots'")


def test_budget_counts_the_signals_a_controller_logs(monkeypatch):
    """Between the logs without signals and with them: refused at the first step."""
    sc = load_scenario("hover")
    sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"duration": 2.0})})
    n = sc.simulation.n_steps
    bare = simulation_bytes(n, 4)
    monkeypatch.setenv(ENV_BUDGET, str(bare + 100))
    check_simulation(n, 4)  # the arrays known up front fit
    with pytest.raises(ResourceLimitError, match="needs"):
        simulate(sc, "nn-bftsmc+nn-fismc", batch=4)
    simulate(sc, "nn-bftsmc+nn-fismc", batch=4, log_signals=False)  # nothing more logged


def test_estimate_covers_the_arrays_a_run_really_holds():
    """The estimate against the bytes NumPy allocated (``nbytes``), for two controllers."""
    sc = load_scenario("hover")
    sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"duration": 0.5})})
    for name in ("pid", "nn-bftsmc+nn-fismc"):
        res = simulate(sc, name, batch=3)
        held = sum(a.nbytes for a in (res.t, res.x, res.u, res.u_cmd, res.infeasible,
                                      res.saturated, *res.ref, *res.signals.values()))
        per_step = sum(v[0, 0].nbytes for v in res.signals.values())
        estimate = simulation_bytes(sc.simulation.n_steps, 3, signal_bytes=per_step)
        assert held <= estimate <= 3 * held, (name, held, estimate)


def test_size_parsing():
    assert parse_size("2GiB") == 2 * 2**30 and parse_size("1.5 MB") == 1_500_000
    for bad in ("", "-1GB", "1XB", "inf"):
        with pytest.raises(ValueError, match="memory budget"):
            parse_size(bad)


# -- input files: regular, capped, includes --------------------------------------------------
def test_devices_fifos_and_directories_are_refused_without_reading(tmp_path):
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)  # opening it for reading would block until a writer came
    for path in ("/dev/zero", fifo, tmp_path):
        assert_user_error(invoke("simulate", path), "not a regular file")
    inc = write(tmp_path, 'include = ["/dev/zero"]\n' + BASE, "inc.toml")
    assert_user_error(invoke("simulate", inc), "not a regular file")


def test_oversized_file_is_refused(tmp_path):
    big = write(tmp_path, BASE + "# " + "x" * (1 << 20) + "\n")
    assert_user_error(invoke("simulate", big), "expected at most 1.05 MB")
    with pytest.raises(ValueError, match="larger than|at most"):
        read_input_file(big, limit=1000)


def test_deep_toml_is_an_error_not_a_recursion_crash(tmp_path):
    deep = write(tmp_path, "a = " + "[" * 3000 + "]" * 3000 + "\n")
    assert_user_error(invoke("simulate", deep), "nested")
    v = 1.0
    for _ in range(38):
        v = [v]
    with pytest.raises(ScenarioError, match="nested 40 levels"):  # scenario, montecarlo, 38
        scenario_from_dict({"name": "x", "montecarlo": {"a": v}})


def test_includes_list_only_nested_resolved_cycles_refused(tmp_path):
    write(tmp_path, BASE.replace('name = "x"\n', ""), "grid.toml")
    write(tmp_path, 'include = ["grid.toml"]\n[reference]\nz = "1"\n', "mid.toml")
    top = write(tmp_path, 'name = "top"\ninclude = ["mid.toml"]\n')
    sc = load_scenario(top)  # a nested include is merged, not dropped
    assert sc.simulation.duration == 0.05 and sc.reference.z == "1"
    write(tmp_path, 'include = "grid.toml"\n' + 'name = "s"\n', "str.toml")
    assert_user_error(invoke("simulate", tmp_path / "str.toml"), "expected a list of file names")
    write(tmp_path, 'include = ["b.toml"]\n', "a.toml")
    write(tmp_path, 'include = ["a.toml"]\n', "b.toml")
    write(tmp_path, 'name = "c"\ninclude = ["a.toml"]\n', "c.toml")
    assert_user_error(invoke("simulate", tmp_path / "c.toml"), "includes itself")


def test_an_included_files_values_are_never_echoed(tmp_path):
    write(tmp_path, 'password = "hunter2"\n[simulation]\ntoken = "s3cret"\n', "secrets.toml")
    f = write(tmp_path, 'name = "x"\ninclude = ["secrets.toml"]\n' + BASE.replace('name = "x"\n', ""))
    res = invoke("simulate", f)
    assert_user_error(res, "password (from include 'secrets.toml')", "simulation.token")
    assert "hunter2" not in res.output and "s3cret" not in res.output


# -- gains -----------------------------------------------------------------------------------
def test_gains_table_on_a_pairing_is_an_error(tmp_path):
    f = write(tmp_path, BASE + '[controller]\nname = "pid-pos+pid-att"\n[controller.gains]\nkp = 1\n')
    assert_user_error(invoke("simulate", f), "controller.gains",
                      "[controller.position] and [controller.attitude]")


def test_string_gain_names_the_field(tmp_path):
    f = write(tmp_path, BASE + '[controller]\nname = "pid-pos+pid-att"\n'
              '[controller.attitude]\nomega = "fast"\n')
    assert_user_error(invoke("simulate", f), "controller.attitude", "gain omega = 'fast'",
                      "expected a number")


# -- 2. checksums: results files -------------------------------------------------------------
@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    sc = scenario_from_dict({"name": "s", "simulation": {"duration": 0.05, "dt": 0.001}})
    path = tmp_path_factory.mktemp("res") / "r.nc"
    simulate(sc).save(path)
    return path


def test_flipped_bit_is_refused_with_the_path(saved, tmp_path):
    bad = tmp_path / "r.nc"
    data = bytearray(saved.read_bytes())
    data[len(data) // 2] ^= 0x01
    bad.write_bytes(bytes(data))
    (tmp_path / "r.nc.sha256").write_text((saved.parent / "r.nc.sha256").read_text())
    with pytest.raises(IntegrityError, match=f"{bad}: checksum mismatch"):
        load_results(bad)
    assert load_results(saved).x.shape == (1, 51, 12)  # the intact original loads


@pytest.mark.parametrize("content", [b"", b"not hdf5 at all", b"\x89HDF\r\n\x1a\n" + b"\0" * 64])
def test_unreadable_results_name_the_path(tmp_path, content):
    f = tmp_path / "junk.nc"
    f.write_bytes(content)
    with pytest.raises(ValueError, match=f"results file '{f}'"):
        load_results(f)
    with pytest.raises(ValueError, match="no such file"):
        load_results(tmp_path / "missing.nc")


def test_results_file_missing_a_dataset_names_the_path(saved, tmp_path):
    import h5py

    f = tmp_path / "cut.nc"
    f.write_bytes(saved.read_bytes())
    with h5py.File(f, "a") as h:
        del h["phi"]
    with pytest.raises(ValueError, match=f"results file '{f}': unreadable"):
        load_results(f)  # no sidecar next to the copy: read unchecked, and fails by name


# -- 3. output folders as one unit -----------------------------------------------------------
def test_interrupted_run_leaves_the_previous_folder_whole(tmp_path):
    out = tmp_path / "out"
    with OutputFolder(out) as stage:
        (stage / "metrics.csv").write_text("old")
        (stage / "only-old.txt").write_text("old")
    (out / "mine.txt").write_text("the user's")  # not quadsmc's: never touched
    old_run = json.loads((out / RECORD).read_text())["run"]
    with pytest.raises(KeyboardInterrupt):
        with OutputFolder(out) as stage:
            (stage / "metrics.csv").write_text("new")
            raise KeyboardInterrupt
    assert (out / "metrics.csv").read_text() == "old"
    assert not [p for p in tmp_path.iterdir() if "partial" in p.name]
    folder = OutputFolder(out)
    with folder as stage:
        (stage / "metrics.csv").write_text("new")
    rec = json.loads((out / RECORD).read_text())
    assert rec["run"] == folder.run != old_run
    assert set(rec["files"]) == {"metrics.csv"}
    assert {e["run"] for e in rec["files"].values()} == {folder.run}
    assert not (out / "only-old.txt").exists() and (out / "mine.txt").exists()
    assert verify_file(out / "metrics.csv") and not (out / INCOMPLETE).exists()
    (out / "metrics.csv").write_text("edited")
    with pytest.raises(IntegrityError, match="checksum mismatch"):
        verify_file(out / "metrics.csv")


def test_a_killed_runs_stage_is_removed_by_the_next_run(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()  # a pid now free
    stale = tmp_path / f".out.partial-20260101T000000Z-abcdef-{dead}"
    live = tmp_path / f".out.partial-20260101T000000Z-abcdef-{os.getpid()}"
    for d in (stale, live):
        d.mkdir()
        (d / "results.h5").write_text("half")
    with OutputFolder(tmp_path / "out") as stage:
        (stage / "a").write_text("x")
    assert not stale.exists() and live.exists()

def test_an_abort_removes_the_stage_another_thread_moved_aside(tmp_path):
    """Ctrl-C: the main thread leaves the command and aborts its folder (moves the stage
    aside, then removes it) while the watchdog aborts it too and ends the process. The
    watchdog's abort must not find the stage gone and stop there: the process may end before
    the main thread's removal is done."""
    folder = OutputFolder(tmp_path / "out")
    stage = folder.open()
    (stage / "sub").mkdir()
    (stage / "sub" / "results.nc").write_text("half")
    os.rename(stage, stage.with_name(stage.name + ".aborted-0"))  # the main thread, cut short
    folder.abort()
    assert list(tmp_path.iterdir()) == []



def test_unwritable_out_is_refused_before_the_run(tmp_path):
    afile = write(tmp_path, "x", "afile")
    sc = write(tmp_path, BASE)
    for out in (afile, afile / "sub"):
        assert_user_error(invoke("simulate", sc, "--out", out), "--out")
        assert_user_error(invoke("paper", "--quick", "--out", out), "--out")
    assert_user_error(invoke("montecarlo", write(tmp_path, MC, "mc.toml"), "--controller", "pid",
                             "--runs", 2, "--out", afile / "sub"), "--out")
    assert_user_error(invoke("tune", sc, "--controller", "pid-att", "--out", afile / "g.toml"),
                      f"{afile}: is a file")
    with pytest.raises(OutputFolderError):
        OutputFolder(afile / "sub").open()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_out_is_refused_before_the_run(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert_user_error(invoke("simulate", write(tmp_path, BASE), "--out", ro / "o"), "--out")
    finally:
        ro.chmod(0o700)


def test_simulate_output_records_its_run(tmp_path):
    out = tmp_path / "o"
    res = invoke("simulate", write(tmp_path, BASE), "--out", out)
    assert res.exit_code == 0, res.output
    rec = json.loads((out / RECORD).read_text())
    assert set(rec["files"]) == {"results.nc", "results.nc.sha256", "metrics.csv", "run.png"}
    assert rec["run"] in res.output
    assert verify_file(out / "results.nc")
    res = invoke("verify", out)
    assert res.exit_code == 0 and "4 files match" in res.output, res.output
    with open(out / "metrics.csv", "a") as f:
        f.write("1")
    assert_user_error(invoke("verify", out), "1 of 4 files fail their checksum")


# -- 5. Ctrl-C -------------------------------------------------------------------------------
def _interrupt_when(cmd, ready, cwd):
    # A terminal's Ctrl-C reaches a program whose SIGINT is live; a test runner started in the
    # background of a non-interactive shell (``pytest &``) ignores SIGINT, and a child inherits
    # that, so the child gets the default disposition back, as a shell in the foreground gives.
    proc = subprocess.Popen([sys.executable, "-m", "quadsmc.cli", *cmd], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while not ready():
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal does: the whole process group
    out, err = proc.communicate(timeout=120)
    return proc.returncode, err


def test_ctrl_c_on_simulate_exits_130_and_leaves_nothing(tmp_path):
    f = write(tmp_path, BASE.replace("0.05", "60"))
    rc, err = _interrupt_when(["simulate", str(f), "--out", "o"],
                              lambda: any(".o.partial-" in p.name for p in tmp_path.iterdir()),
                              tmp_path)
    assert rc == 130 and "interrupted" in err and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()
    assert not [p for p in tmp_path.iterdir() if "partial" in p.name]


@pytest.mark.dask
def test_ctrl_c_on_montecarlo_is_one_line_and_stops_the_workers(tmp_path):
    """Once the embedded cluster runs (its manifest is written), Ctrl-C to the process group."""
    write(tmp_path, MC.replace("0.05", "5"), "mc.toml")
    rc, err = _interrupt_when(["montecarlo", "mc.toml", "--controller", "pid", "--runs", "4",
                               "--chunk", "1", "--workers", "2", "--out", "mc"],
                              lambda: (tmp_path / "mc" / "manifest.json").exists(), tmp_path)
    assert rc == 130 and err.strip() == "interrupted", err  # no worker tracebacks
    assert not (tmp_path / "mc" / "runs.csv").exists()


def test_a_ctrl_c_after_the_last_safe_point_stops_publication(tmp_path, monkeypatch):
    """The handler only notes a Ctrl-C; one noted after the run's last safe point still
    keeps its output folder from being published."""
    from quadsmc import integrity

    monkeypatch.setattr(integrity, "_seen_interrupts", [0.0])
    with pytest.raises(KeyboardInterrupt):
        with OutputFolder(tmp_path / "o") as stage:
            (stage / "results.nc").write_text("made after the interrupt")
    assert not (tmp_path / "o").exists() and not list(tmp_path.iterdir())


# -- 2 + 4 + 7. campaigns: damaged chunks, lost workers --------------------------------------
MC = ('name = "mc"\n[simulation]\nduration = 0.05\ndt = 0.001\n'
      "[montecarlo.uncertainty]\ndelta = 0.2\n")


@pytest.fixture
def threaded_cluster():
    """One in-process worker thread: cheaper to start than worker processes."""
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster:
        yield cluster.scheduler_address


@pytest.mark.dask
@pytest.mark.filterwarnings("ignore:Port .* is already in use")
def test_resume_recomputes_damaged_chunks_and_says_so(tmp_path, caplog, threaded_cluster):
    def _mc(sc, out, *extra):
        return invoke("montecarlo", sc, "--controller", "pid", "--runs", 6, "--chunk", 2,
                      "--scheduler", threaded_cluster, "--out", out, *extra)

    sc = write(tmp_path, MC)
    out = tmp_path / "mc"
    assert _mc(sc, out).exit_code == 0
    reference = (out / "runs.csv").read_bytes()
    chunks = sorted((out / "chunks" / "pid").glob("chunk-*.csv"))
    half = chunks[0].read_bytes()
    chunks[0].write_bytes(half[:len(half) // 2])  # cut in half
    chunks[1].write_text("2,pid,,,\n")  # garbage
    chunks[2].write_bytes(b"")  # empty
    res = _mc(sc, out, "--resume")
    assert res.exit_code == 0, res.output
    said = caplog.text
    assert said.count("checksum mismatch") == 3 and said.count("recomputing it") == 3
    assert (out / "runs.csv").read_bytes() == reference  # all 6 runs, bit for bit
    m = json.loads((out / "manifest.json").read_text())
    assert len(m["recomputed_chunks"]) == 3 and m["resumed_chunks"] == 0
    assert m["checksums"]["runs.csv"]["run"] == m["run"]
    from quadsmc import load_campaign

    assert len(load_campaign(out).runs) == len(load_campaign(out).runs.drop_duplicates())
    (out / "summary.csv").write_text("controller,channel\n")
    with pytest.raises(IntegrityError, match="summary.csv: checksum mismatch"):
        load_campaign(out)


def test_chunk_ledger_ignores_a_cut_line(tmp_path):
    f = write(tmp_path, "a\n1\n", "c.csv")
    led = Ledger(tmp_path / "ledger.jsonl")
    led.append(f, run="r")
    with open(tmp_path / "ledger.jsonl", "a") as h:
        h.write('{"file": "d.csv", "sha2')  # an interrupted append
    fresh = Ledger(tmp_path / "ledger.jsonl")
    assert fresh.check(f) is None and "no checksum" in fresh.check(write(tmp_path, "", "d.csv"))


@pytest.mark.parametrize("args,needle", [
    (["--runs", "99999999999999999999"], "expected an integer from 1 to 10,000,000"),
    (["--runs", "1000000", "--chunk", "1"], "tasks; expected at most 100,000"),
    (["--runs", "9000000", "--chunk", "1000"], "collecting the metrics of 9,000,000 runs"),
])
def test_campaign_bounds_exit_2_before_any_work(tmp_path, args, needle):
    sc = write(tmp_path, MC)
    res = invoke("montecarlo", sc, "--controller", "pid", "--out", tmp_path / "mc", *args)
    assert_user_error(res, needle)
    assert not (tmp_path / "mc" / "manifest.json").exists()


def test_campaign_chunk_memory_is_checked_per_worker(tmp_path, monkeypatch):
    monkeypatch.setenv(ENV_BUDGET, "20MB")
    res = invoke("montecarlo", write(tmp_path, MC.replace("0.05", "10")), "--controller", "pid",
                 "--runs", 400, "--chunk", 200, "--workers", 2, "--out", tmp_path / "mc")
    assert_user_error(res, "2 worker(s) each simulating a chunk of 200 runs", "smaller --chunk")


@pytest.mark.dask
@pytest.mark.filterwarnings("ignore:Port .* is already in use")
def test_a_finished_chunk_leaves_the_workers_memory_once_collected():
    """A future the client still holds pins its result on a worker: over a long campaign
    every chunk's metrics would stay there until the end (a soak measured +18 MB per 100
    chunks per worker). supervised() must hold none of those it has yielded."""
    import time

    from dask.distributed import Client, LocalCluster

    from quadsmc.studies.supervise import supervised

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        futures = [client.submit(bytes, 10_000, pure=False) for _ in range(30)]
        client.gather(futures)  # every result now on the worker
        stream = supervised(client, futures)
        del futures
        held = []
        for k, fut in enumerate(stream):
            fut.result()
            del fut
            if k == 24:
                time.sleep(0.5)  # the releases reach the scheduler, then the worker
                held = list(client.run(lambda dask_worker: len(dask_worker.data)).values())
    assert held and max(held) <= 6, held  # 5 still to yield, none of the 25 done


@pytest.mark.dask
@pytest.mark.filterwarnings("ignore:Port .* is already in use")
def test_the_embedded_clusters_workers_keep_no_profile_history():
    """Dask's statistical profiler keeps 1 000 one-second cycles of stack samples per worker:
    memory that grows with a campaign's wall time (a soak: about 15 MB per worker in its first
    4 minutes). The workers of the cluster a campaign starts, restarted ones included, run
    without it."""
    from quadsmc.studies.cluster import dask_client

    def profiler(dask_worker):
        return sorted(k for k in dask_worker.periodic_callbacks if "profile" in k), \
            len(dask_worker.profile_history)

    with dask_client(None, 1) as (client, _):
        time.sleep(2.5)  # more than two profile cycles
        first = list(client.run(profiler).values())
        client.restart()
        again = list(client.run(profiler).values())
    assert first == [([], 0)] and again == [([], 0)], (first, again)


@pytest.mark.dask
@pytest.mark.filterwarnings("ignore:Port .* is already in use")
def test_the_embedded_clusters_workers_reuse_their_heap_for_the_loops_arrays():
    """Dask trims a worker's heap at 64 KiB, so glibc maps every array above 128 KiB afresh
    and the kernel faults in and zeroes its pages at each use. The embedded cluster's
    workers, restarted ones too, reuse freed memory: a 4 MiB array made and dropped 20 times
    costs page faults once, not 20 times (counted by the kernel, getrusage)."""
    from quadsmc.studies.cluster import dask_client

    def faults(dask_worker):
        import resource

        import numpy as np

        np.ones(1 << 19)  # the first one may fault its pages in
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        for _ in range(20):
            np.ones(1 << 19)  # 4 MiB, touched
        return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

    with dask_client(None, 1) as (client, _):
        first = list(client.run(faults).values())[0]
        client.restart()
        again = list(client.run(faults).values())[0]
    pages = 20 * (4 << 20) // 4096
    assert first < pages / 10 and again < pages / 10, (first, again, pages)


@pytest.mark.dask
@pytest.mark.filterwarnings("ignore:Port .* is already in use")
def test_every_worker_gone_is_reported_after_the_stated_wait(tmp_path, monkeypatch):
    """An external scheduler with no worker: the campaign stops after the stated wait."""
    from dask.distributed import LocalCluster

    monkeypatch.setenv("QUADSMC_WORKER_PATIENCE", "2")
    with LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster:
        res = invoke("montecarlo", write(tmp_path, MC), "--controller", "pid", "--runs", 2,
                     "--scheduler", cluster.scheduler_address, "--out", tmp_path / "mc")
    assert res.exit_code == 3, res.output
    assert "no Dask worker connected for 2 s" in res.output and "--resume" in res.output
    assert "Traceback" not in res.output


@pytest.mark.dask
@pytest.mark.filterwarnings("ignore:Port .* is already in use")
def test_a_scheduler_lost_mid_campaign_is_one_line_and_exit_3(tmp_path):
    """The scheduler goes away once the campaign's task is queued on it."""
    import threading

    from dask.distributed import LocalCluster

    cluster = LocalCluster(n_workers=0, processes=False, dashboard_address=None)

    def kill_when_queued():
        deadline = time.monotonic() + 120
        while not cluster.scheduler.tasks and time.monotonic() < deadline:
            time.sleep(0.05)
        cluster.close()

    killer = threading.Thread(target=kill_when_queued)
    killer.start()
    try:
        res = invoke("montecarlo", write(tmp_path, MC), "--controller", "pid", "--runs", 2,
                     "--scheduler", cluster.scheduler_address, "--out", tmp_path / "mc")
    finally:
        killer.join()
        cluster.close()
    assert res.exit_code == 3, res.output
    assert "lost the Dask cluster" in res.output and "0 of 1 chunks are saved" in res.output
    assert "--resume" in res.output and "Traceback" not in res.output


# -- random mutations of valid scenarios: exit 0, 1 (diverged) or 2, never a traceback ------
_VALID = {"name": "fuzz", "simulation": {"duration": 0.02, "dt": 0.001, "seed": 0},
          "initial": {"state": [0, 0, 1] + [0] * 9}, "reference": {"z": "1", "x": "0.1"},
          "disturbance": {"z": "0.1*sin(t)"}, "controller": {"name": "pid"},
          "uncertainty": {"delta": 0.1}, "actuators": {"mode": "ideal"}}
_PATHS = [("name",), ("include",), ("simulation", "duration"), ("simulation", "dt"),
          ("simulation", "control_every"), ("simulation", "seed"), ("simulation", "method"),
          ("simulation", "divergence_bound"), ("vehicle", "preset"), ("vehicle", "m"),
          ("initial", "state"), ("reference", "z"), ("reference", "prefilter_omega"),
          ("disturbance", "x"), ("sensors", "noise_std"), ("controller", "name"),
          ("controller", "gains"), ("controller", "attitude"), ("uncertainty", "delta"),
          ("uncertainty", "mode"), ("uncertainty", "factors"), ("actuators", "mode"),
          ("actuators", "tilt_max_deg"), ("montecarlo", "runs"), ("bogus",),
          ("simulation", "bogus")]
_scalars = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                     st.integers(-10**30, 10**30), st.booleans(), st.text(max_size=8),
                     st.sampled_from(["sin(t)", "t**t**t", "1/0", "__import__('os')", "rotors",
                                      "pid-pos+pid-att", "nn-bftsmc+nn-fismc", "euler",
                                      "/dev/zero", "labbadi", "uniform"]))
_values = st.recursive(_scalars, lambda v: st.lists(v, max_size=13) | st.dictionaries(
    st.sampled_from(["kp", "omega", "m", "x", "a"]), v, max_size=3), max_leaves=14)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutations=st.lists(st.tuples(st.sampled_from(_PATHS), st.one_of(st.none(), _values)),
                          min_size=1, max_size=4))
def test_mutated_scenarios_exit_0_1_or_2_never_a_traceback(tmp_path, monkeypatch, mutations):
    monkeypatch.setenv(ENV_BUDGET, "4MB")  # what a mutation may ask for stays small and fast
    data = json.loads(json.dumps(_VALID))
    for path, value in mutations:
        table = data
        for key in path[:-1]:
            table = table.setdefault(key, {}) if isinstance(table.get(key, {}), dict) else {}
        if value is None:
            table.pop(path[-1], None)
        else:
            table[path[-1]] = value
    f = tmp_path / "fuzz.toml"
    f.write_text(tomli_w.dumps(data))
    res = CliRunner().invoke(cli, ["simulate", str(f), "--out", str(tmp_path / "o")])
    assert res.exit_code in (0, 1, 2), (data, res.output)
    assert res.exception is None or isinstance(res.exception, SystemExit), (data, res.exc_info)
    assert "Traceback" not in res.output
    if res.exit_code == 2:
        assert res.output.startswith("error: ") and res.output.count("\n") == 1, res.output
