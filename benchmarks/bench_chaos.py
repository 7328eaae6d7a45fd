"""Chaos campaign: workers and the scheduler killed at random moments, ``--resume`` finishes it.

``quadsmc montecarlo`` of ``--runs`` short flights (default 20 000 runs of 0.1 s, chunks of 50)
on a local Dask cluster of ``--workers`` worker processes (``dask scheduler`` + ``dask worker
--nworkers N``, each worker under a nanny that restarts it), three times over:

1. **undisturbed**, on a fresh cluster: its wall time and ``runs.csv``;
2. **chaos**: the same campaign on a fresh cluster while ``--kills`` worker processes
   (default 12) are SIGKILLed at random moments (each once a random share, up to 60 %, of
   the chunks is saved, plus a random delay up to 0.2 s), then the scheduler once 70 % are:
   the command exits 3 with one ``error:`` line; then a fresh cluster and ``--resume``,
   which must exit 0 with a ``runs.csv`` byte-identical to the undisturbed one;
3. **a chunk that kills its worker every time** (a controller that SIGKILLs its process when
   it is given a batch of one run, the last chunk of ``--killer-runs``): the campaign must
   exit 3 naming that chunk after distributed's ``allowed-failures`` retries, with every
   other chunk saved.

Figures: wall times, the chaos overhead (chaos and resume over undisturbed), kills made,
chunks recomputed, exit codes and whether the bytes are identical.
``tests/test_chaos.py`` runs it small (``run_chaos``, ``run_killer``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

SCENARIO = textwrap.dedent("""\
    name = "chaos"
    [simulation]
    duration = {duration}
    dt = 0.001
    [montecarlo.uncertainty]
    delta = 0.2
    [montecarlo.initial]
    half_width = [0.1, 0.1, 0.1, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    """)

#: A controller that kills its own process when it is given a batch of one run.
KILLER = textwrap.dedent('''\
    """Hover thrust; SIGKILLs its own process when asked to fly a batch of one."""
    import os
    import signal

    import numpy as np

    from quadsmc.controllers import ControllerState, VehicleController


    class Killer(VehicleController):
        name = "killer"

        def init(self, batch):
            if batch == 1:
                os.kill(os.getpid(), signal.SIGKILL)
            return ControllerState()

        def step(self, t, x, ref, state):
            u = np.zeros((x.shape[0], 4))
            u[:, 0] = self.params.m * self.params.g
            return u, state
    ''')


class Cluster:
    """``dask scheduler`` and ``dask worker --nworkers N`` as processes of their own."""

    def __init__(self, folder: Path, workers: int, env: dict):
        self.folder, self.env = folder, env
        folder.mkdir(parents=True, exist_ok=True)
        info = folder / "scheduler.json"
        info.unlink(missing_ok=True)
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
        self.scheduler = subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_scheduler", "--port", "0", "--no-dashboard", "--scheduler-file",
             str(info)], env=env, start_new_session=True, **quiet)
        deadline = time.monotonic() + 120
        while not info.exists():
            if time.monotonic() > deadline or self.scheduler.poll() is not None:
                raise RuntimeError("the dask scheduler did not start")
            time.sleep(0.1)
        time.sleep(0.2)  # written whole
        self.address = json.loads(info.read_text())["address"]
        self.worker = subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", self.address, "--nworkers", str(workers), "--nthreads", "1",
             "--no-dashboard", "--preload", "quadsmc.studies.supervise", "--local-directory",
             str(folder / "space")], env=env, start_new_session=True, **quiet)
        self.wait_for(workers)

    def wait_for(self, n: int, timeout: float = 180.0):
        from dask.distributed import Client

        with Client(self.address, timeout="30s") as c:
            c.wait_for_workers(n, timeout=timeout)

    def worker_processes(self):
        """The worker processes (the nannies' children), not the nannies."""
        import psutil

        try:
            kids = psutil.Process(self.worker.pid).children(recursive=True)
        except psutil.NoSuchProcess:
            return []
        return [p for p in kids if "spawn_main" in " ".join(p.cmdline())]

    def kill_a_worker(self, rng: random.Random) -> bool:
        import psutil

        procs = self.worker_processes()
        if not procs:
            return False
        with contextlib.suppress(psutil.NoSuchProcess):
            rng.choice(procs).kill()
            return True
        return False

    def kill_scheduler(self):
        self.scheduler.kill()
        self.scheduler.wait()

    def close(self):
        for p in (self.worker, self.scheduler):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def _montecarlo(scenario: Path, controller: str, runs: int, chunk: int, address: str,
                out: Path, env: dict, resume: bool = False) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "quadsmc.cli", "montecarlo", str(scenario), "--controller",
           controller, "--runs", str(runs), "--chunk", str(chunk), "--scheduler", address,
           "--out", str(out), *(["--resume"] if resume else [])]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _saved(ledger: Path) -> int:
    """Chunks a campaign has saved so far (lines of its ledger)."""
    try:
        return ledger.read_bytes().count(b"\n")
    except FileNotFoundError:
        return 0


def _environment(folder: Path, extra_path: Path | None = None) -> dict:
    env = dict(os.environ)
    paths = [str(Path(__file__).resolve().parents[1])]
    if extra_path is not None:
        paths.insert(0, str(extra_path))
    env["PYTHONPATH"] = os.pathsep.join([*paths, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["DASK_TEMPORARY_DIRECTORY"] = str(folder / "dask-tmp")
    return env


def run_chaos(folder, *, runs: int = 20000, chunk: int = 50, duration: float = 0.1,
              workers: int = 4, kills: int = 12, seed: int = 0, say=print) -> dict:
    """Phases 1 and 2 of the module docstring; returns the figures as a dict."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    sc = folder / "chaos.toml"
    sc.write_text(SCENARIO.format(duration=duration))
    env = _environment(folder)
    rng = random.Random(seed)
    fig = {"runs": runs, "chunk": chunk, "workers": workers}

    cluster = Cluster(folder / "c0", workers, env)
    try:
        t0 = time.perf_counter()
        p = _montecarlo(sc, "pid", runs, chunk, cluster.address, folder / "calm", env)
        out, err = p.communicate()
        fig["calm_s"] = time.perf_counter() - t0
        if p.returncode != 0:
            raise RuntimeError(f"undisturbed campaign exited {p.returncode}: {err}")
    finally:
        cluster.close()
    say(f"undisturbed: {fig['calm_s']:.1f} s")

    cluster = Cluster(folder / "c1", workers, env)
    try:
        # Random moments while the chunks land: each kill once a random number of them (up
        # to 60 %) is saved, plus a random delay; the scheduler once 70 % are.
        n_chunks = -(-runs // chunk)
        ledger = folder / "chaos" / "chunks" / "ledger.jsonl"
        marks = sorted(rng.uniform(0.0, 0.6) * n_chunks for _ in range(kills))
        t0 = time.perf_counter()
        p = _montecarlo(sc, "pid", runs, chunk, cluster.address, folder / "chaos", env)
        made = 0

        def reach(mark, delay=0.2):
            while _saved(ledger) < mark and p.poll() is None:
                time.sleep(0.01)
            time.sleep(rng.uniform(0.0, delay))
            return p.poll() is None

        for mark in marks:
            if not reach(mark):
                break
            deadline = time.monotonic() + 30  # every worker may be restarting just then
            killed = cluster.kill_a_worker(rng)
            while not killed and time.monotonic() < deadline:
                time.sleep(0.05)
                killed = cluster.kill_a_worker(rng)
            made += killed
        scheduler_killed = reach(0.7 * n_chunks, delay=0.0)  # the last chunks may be quick
        if scheduler_killed:
            cluster.kill_scheduler()
        out, err = p.communicate()
        fig["chaos_s"] = time.perf_counter() - t0
        fig.update(worker_kills=made, scheduler_killed=scheduler_killed,
                   chaos_status=p.returncode, chaos_stderr=err.strip())
    finally:
        cluster.close()
    say(f"chaos: {made} worker(s) killed, scheduler killed {scheduler_killed}, exit "
        f"{fig['chaos_status']} after {fig['chaos_s']:.1f} s: {fig['chaos_stderr']}")

    cluster = Cluster(folder / "c2", workers, env)
    try:
        t0 = time.perf_counter()
        p = _montecarlo(sc, "pid", runs, chunk, cluster.address, folder / "chaos", env,
                        resume=True)
        out, err = p.communicate()
        fig["resume_s"] = time.perf_counter() - t0
        fig["resume_status"] = p.returncode
        if p.returncode != 0:
            raise RuntimeError(f"resumed campaign exited {p.returncode}: {err}")
    finally:
        cluster.close()
    manifest = json.loads((folder / "chaos" / "manifest.json").read_text())
    n_chunks = -(-runs // chunk)
    fig["resumed_chunks"] = manifest["resumed_chunks"]
    fig["identical"] = ((folder / "calm" / "runs.csv").read_bytes()
                        == (folder / "chaos" / "runs.csv").read_bytes())
    fig["overhead"] = (fig["chaos_s"] + fig["resume_s"]) / fig["calm_s"] - 1.0
    say(f"resume: exit {fig['resume_status']} after {fig['resume_s']:.1f} s, "
        f"{fig['resumed_chunks']} of {n_chunks} chunks kept, runs.csv identical: "
        f"{fig['identical']}")
    return fig


def run_killer(folder, *, runs: int = 41, chunk: int = 4, duration: float = 0.1,
               workers: int = 2, allowed_failures: int | None = None) -> dict:
    """Phase 3 of the module docstring: a chunk that kills its worker each time it runs."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "killer.py").write_text(KILLER)
    sc = folder / "killer.toml"
    sc.write_text(SCENARIO.format(duration=duration))
    env = _environment(folder, extra_path=folder)
    if allowed_failures is not None:
        env["DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES"] = str(allowed_failures)
    cluster = Cluster(folder / "c", workers, env)
    try:
        t0 = time.perf_counter()
        p = _montecarlo(sc, "killer:Killer", runs, chunk, cluster.address, folder / "mc", env)
        out, err = p.communicate()
        wall = time.perf_counter() - t0
    finally:
        cluster.close()
    saved = sorted(p.name for p in (folder / "mc" / "chunks").glob("*/chunk-*.csv"))
    return {"status": p.returncode, "stderr": err.strip(), "wall_s": wall, "saved": saved,
            "runs_csv": (folder / "mc" / "runs.csv").exists()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20000)
    ap.add_argument("--chunk", type=int, default=50)
    ap.add_argument("--duration", type=float, default=0.1, help="simulated s per run")
    ap.add_argument("--workers", type=int, default=4)
    ap.add_argument("--kills", type=int, default=12, help="worker processes killed")
    ap.add_argument("--killer-runs", type=int, default=41)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    print(f"{args.runs} runs x {args.duration:g} s, chunks of {args.chunk}, {args.workers} "
          f"workers on {os.cpu_count()} cores; load average {os.getloadavg()[0]:.1f}",
          flush=True)
    with tempfile.TemporaryDirectory(prefix="quadsmc-chaos-") as tmp:
        fig = run_chaos(Path(tmp) / "chaos", runs=args.runs, chunk=args.chunk,
                        duration=args.duration, workers=args.workers, kills=args.kills,
                        seed=args.seed, say=lambda s: print(s, flush=True))
        print(f"chaos.undisturbed_wall: {fig['calm_s']:.1f} s")
        print(f"chaos.worker_kills: {fig['worker_kills']} processes")
        print(f"chaos.scheduler_kills: {int(fig['scheduler_killed'])}")
        print(f"chaos.exit_status_after_scheduler_kill: {fig['chaos_status']}")
        print(f"chaos.wall_until_scheduler_lost: {fig['chaos_s']:.1f} s")
        print(f"chaos.resume_wall: {fig['resume_s']:.1f} s")
        print(f"chaos.chunks_kept_by_resume: {fig['resumed_chunks']}")
        print(f"chaos.overhead: {100 * fig['overhead']:.1f} %")
        print(f"chaos.runs_csv_identical: {int(fig['identical'])}")
        k = run_killer(Path(tmp) / "killer", runs=args.killer_runs, workers=args.workers)
        print(f"killer: exit {k['status']} after {k['wall_s']:.1f} s: {k['stderr']}")
        print(f"killer.exit_status: {k['status']}")
        print(f"killer.wall: {k['wall_s']:.1f} s")
        print(f"killer.chunks_saved: {len(k['saved'])}")
    return 0 if fig["identical"] and k["status"] == 3 else 1


if __name__ == "__main__":
    sys.exit(main())
