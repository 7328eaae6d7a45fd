"""A campaign whose workers and scheduler are killed at random moments (docs/reliability.md,
"Chaos"): ``--resume`` finishes it with a ``runs.csv`` byte-identical to an undisturbed run;
a chunk that kills its worker every time is named and every other chunk is saved.

This is ``benchmarks/bench_chaos.py`` run small: 120 runs in 30 chunks on 2 workers, 3 worker
kills and the scheduler once (the benchmark: 20 000 runs on 4 workers, 12 kills).
"""

import importlib.util
from pathlib import Path

import pytest

_SPEC = importlib.util.spec_from_file_location(
    "bench_chaos", Path(__file__).resolve().parents[1] / "benchmarks" / "bench_chaos.py")
chaos = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(chaos)


@pytest.mark.slow
@pytest.mark.dask
def test_workers_and_scheduler_killed_then_resume_gives_the_same_bytes(tmp_path):
    fig = chaos.run_chaos(tmp_path, runs=120, chunk=4, duration=0.05, workers=2, kills=3,
                          say=lambda s: None)
    assert fig["worker_kills"] == 3 and fig["scheduler_killed"], fig
    assert fig["chaos_status"] == 3, fig
    line = fig["chaos_stderr"]
    assert line.startswith("error: lost the Dask cluster") and "\n" not in line, line
    assert "--resume" in line
    assert fig["resume_status"] == 0 and fig["identical"], fig
    assert 0 < fig["resumed_chunks"] < 30, fig  # kept what the chaos run had saved


@pytest.mark.dask
def test_a_chunk_that_kills_its_worker_every_time_is_named_and_the_rest_is_saved(tmp_path):
    k = chaos.run_killer(tmp_path, runs=9, chunk=2, workers=1, allowed_failures=1)
    assert k["status"] == 3, k
    line = k["stderr"]
    assert line.count("\n") == 0 and line.startswith(
        "error: chunk 4 of killer:Killer (runs 8-8) killed its worker each of the 4 times it "
        "ran (2 as distributed.scheduler.allowed-failures = 1 allows, then 2 alone"), line
    assert "; 4 of 5 chunks are saved" in line, line
    assert "--resume" in line
    assert len(k["saved"]) == 4 and not k["runs_csv"], k
