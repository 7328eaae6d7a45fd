"""Ctrl-C at any moment of every long command: exit 130, one ``interrupted`` line, no partial
output (docs/reliability.md, "Interrupts").

Each command is run once undisturbed (its wall time ``T``), then interrupted at 22 moments
spread evenly over ``T`` — start-up, compilation (numba loading its cached kernels),
inside and between compiled chunks, campaign chunks on Dask, figures, writing — by a
SIGINT to its whole process group, as a terminal's Ctrl-C. Each asserts: status 130;
stderr ends with ``interrupted`` and holds nothing but the command's own progress lines
(no traceback, no warning); no output folder or file is left half-written; ``paper`` and
``benchmark`` end within 2 s of the key. An interrupt that arrives after the command's
work is done may let it exit 0 with its outputs complete, which is also checked; at least
20 of the moments must find it still at work.

The commands run in processes forked from a server that has imported quadsmc once (the
1.7 s of imports every command shares would otherwise dominate the test's time); the
imports themselves are interrupted in fresh processes (``test_ctrl_c_during_the_imports``).
"""

import json
import os
import random
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from quadsmc.integrity import verify_folder

MOMENTS = ENOUGH = 20

# Flights short enough that 22 interrupted runs of each command stay cheap, long enough to
# have every phase: the paper cascade's compiled loop, a Dask cluster, a process pool.
SHORT = textwrap.dedent("""\
    include = ["{paper_shaped}"]
    name = "short"
    [simulation]
    duration = 2.0
    """)
MC = textwrap.dedent("""\
    name = "mc"
    [simulation]
    duration = 0.5
    dt = 0.001
    [montecarlo.uncertainty]
    delta = 0.2
    """)

COMMANDS = {
    "simulate": ["simulate", "short.toml", "--batch", "20", "--out", "out"],
    "tune": ["tune", "mc.toml", "--controller", "pid-att", "--budget", "12", "--out",
             "out/pid-att.toml"],
    "montecarlo": ["montecarlo", "mc.toml", "--controller", "pid", "--runs", "8", "--chunk",
                   "2", "--workers", "1", "--out", "out"],
    "benchmark": ["benchmark", "--quick", "--tasks", "mc.toml", "--controllers", "pid",
                  "--seeds", "2", "--workers", "1", "--out", "out"],
    "paper": ["paper", "--quick", "--duration", "0.5", "--figures", "fig6", "--no-rotors",
              "--out", "out"],
}
#: Commands that must end within 2 s of the key (issue: "stop within 2 s").
PROMPT = ("paper", "benchmark")

SERVER = textwrap.dedent("""\
    import atexit, json, os, signal, sys, time, traceback
    import quadsmc.cli
    for line in sys.stdin:
        job = json.loads(line)
        ready, told = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.setsid()
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            os.close(ready)
            os.write(told, b"!")  # its process group exists: a key can reach it now
            os.close(told)
            os.chdir(job["cwd"])
            for fd, name in ((1, "stdout"), (2, "stderr")):
                os.dup2(os.open(name, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644), fd)
            sys.argv = ["quadsmc", *job["argv"]]
            rc = 0
            try:
                quadsmc.cli.main(job["argv"])
            except SystemExit as exc:
                rc = exc.code if isinstance(exc.code, int) else 1
            except BaseException:
                traceback.print_exc()
                rc = 1
            sys.stdout.flush()
            sys.stderr.flush()
            atexit._run_exitfuncs()  # what the interpreter does at a normal exit
            os._exit(rc)
        os.close(told)
        os.read(ready, 1)
        os.close(ready)
        t0 = time.monotonic()
        sent, status, moment = None, None, job["moment"]
        while moment is not None and time.monotonic() - t0 < moment:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:  # finished before the moment came
                break
            time.sleep(0.005)
        else:
            if moment is not None:
                os.killpg(pid, signal.SIGINT)
                sent = time.monotonic()
            status = os.waitpid(pid, 0)[1]
        end = time.monotonic()
        print(json.dumps({"rc": os.waitstatus_to_exitcode(status), "elapsed": end - t0,
                          "stop": None if sent is None else end - sent}), flush=True)
    """)


class Server:
    """Runs ``quadsmc.cli.main`` in forked children and interrupts them at a moment."""

    def __init__(self):
        self.proc = subprocess.Popen([sys.executable, "-c", SERVER], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True)

    def submit(self, argv, cwd, moment=None):
        self.cwd = Path(cwd)
        self.proc.stdin.write(json.dumps({"argv": argv, "cwd": str(cwd), "moment": moment})
                              + "\n")
        self.proc.stdin.flush()

    def result(self) -> dict:
        reply = json.loads(self.proc.stdout.readline())
        reply["stderr"] = (self.cwd / "stderr").read_text()
        reply["stdout"] = (self.cwd / "stdout").read_text()
        return reply

    def close(self):
        self.proc.stdin.close()
        self.proc.wait(timeout=60)


@pytest.fixture(scope="module")
def servers():
    """Two servers: the runs go in pairs, one per core."""
    pair = [Server(), Server()]
    yield pair
    for s in pair:
        s.close()


def _in_pairs(servers, jobs):
    """``jobs`` of ``(argv, cwd, moment)``, two at a time; their replies in order."""
    replies = []
    for i in range(0, len(jobs), 2):
        batch = list(zip(servers, jobs[i:i + 2]))
        for server, job in batch:
            server.submit(*job)
        replies += [server.result() for server, _ in batch]
    return replies


def _setup(folder: Path) -> Path:
    import quadsmc

    folder.mkdir(parents=True)
    shaped = Path(quadsmc.__file__).parent / "scenarios" / "paper-shaped.toml"
    (folder / "short.toml").write_text(SHORT.format(paper_shaped=shaped))
    (folder / "mc.toml").write_text(MC)
    return folder


def _shape(line: str) -> str:
    """A progress line with its numbers blanked (they differ from run to run)."""
    return re.sub(r"\d+(\.\d+)?", "#", line.strip())


def _leftovers(folder: Path) -> list[str]:
    """Half-written things: staging folders, temporary files of atomic writes."""
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*")
                  if ".partial-" in p.name or p.name.endswith(".tmp"))


def _complete(command: str, out: Path, reference: Path) -> bool:
    """Whether ``out`` holds the command's whole output, as the undisturbed run wrote it."""
    if command == "tune":  # one file, written atomically
        return out.is_file()
    if command == "benchmark":
        return all((out / f).is_file() for f in ("leaderboard.csv", "runs.csv"))
    if command == "montecarlo" and not (out / "runs.csv").is_file():
        return False
    checked, problems = verify_folder(out)
    return not problems and checked == verify_folder(reference)[0]


def _check_interrupted(command, reply, work, reference, reference_err):
    err = reply["stderr"]
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines and lines[-1] == "interrupted", err
    assert "Traceback" not in err and "Error" not in err and "Exception" not in err, err
    known = {_shape(ln) for ln in reference_err.splitlines() if ln.strip()}
    assert all(_shape(ln) in known for ln in lines[:-1]), (err, reference_err)
    out, target = work / "out", work / COMMANDS[command][-1]
    # Absent, or whole: a key that comes once the folder is committed leaves it complete.
    if command in ("simulate", "paper"):
        assert not out.exists() or _complete(command, out, reference), sorted(out.iterdir())
    elif command == "tune":
        assert not out.exists() or not list(out.iterdir()) or _complete(command, target,
                                                                        reference)
    else:  # a campaign keeps its finished chunks for --resume; its tables only when whole
        assert not (out / "runs.csv").exists() or _complete(command, out, reference)
    if command in PROMPT:
        assert reply["stop"] < 2.0, reply


@pytest.mark.slow
@pytest.mark.dask
@pytest.mark.parametrize("command", list(COMMANDS))
def test_ctrl_c_at_moments_spread_over_the_run(command, servers, tmp_path):
    argv = COMMANDS[command]
    refs = [_setup(tmp_path / f"reference{j}") for j in range(2)]
    firsts = _in_pairs(servers, [(argv, ref, None) for ref in refs])
    assert all(f["rc"] == 0 for f in firsts), firsts
    ref, first = refs[0], firsts[0]
    span = min(f["elapsed"] for f in firsts)  # two at once, as the interrupted runs go
    # Evenly over the first 90 % of the run; if some key still came after the work was done
    # (the machine's pace varies), more moments in its first half until 20 were at work.
    moments = [0.9 * span * (i + 0.5) / MOMENTS for i in range(MOMENTS)]
    rng = random.Random(0)
    interrupted, finished, stops = 0, 0, []
    while moments:
        batch, moments = moments[:2], moments[2:]
        works = [_setup(tmp_path / f"m{interrupted}-{j}-{m:.3f}") for j, m in enumerate(batch)]
        replies = _in_pairs(servers, [(argv, w, m) for w, m in zip(works, batch)])
        for moment, work, reply in zip(batch, works, replies):
            where = f"{command} at {moment:.2f} s of {span:.2f} s"
            assert reply["rc"] in (0, 130), (where, reply)
            assert not _leftovers(work), (where, _leftovers(work))
            if reply["rc"] == 0:  # the key came once the work was done: outputs whole
                assert _complete(command, work / argv[-1], ref / argv[-1]), where
                finished += 1
                if len(moments) < 2 * MOMENTS:
                    moments.append(rng.uniform(0.0, 0.5 * span))
                continue
            interrupted += 1
            stops.append(reply["stop"])
            _check_interrupted(command, reply, work, ref / argv[-1], first["stderr"])
        if interrupted >= ENOUGH and not moments:
            break
    assert interrupted >= ENOUGH, (command, interrupted)
    # the row of docs/reliability.md's table (shown with pytest -s)
    print(f"\n| `{command}` | {span:.1f} s | {interrupted} | {finished} | "
          f"{np.median(stops):.2f} s | {max(stops):.2f} s |")


@pytest.fixture(scope="module")
def import_time(tmp_path_factory):
    """Seconds a fresh interpreter takes to import the command line (numba, pandas, pydantic,
    scipy), the least of two tries on this machine as it is now, and the command's whole
    output when it is not interrupted."""
    times = []
    for _ in range(2):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import quadsmc.cli"], check=True)
        times.append(time.perf_counter() - t0)
    full = subprocess.run([sys.executable, "-m", "quadsmc.cli", "scenarios"], check=True,
                          capture_output=True, text=True,
                          cwd=tmp_path_factory.mktemp("imports")).stdout
    return min(times), full


@pytest.mark.parametrize("fraction", [0.2, 0.5, 0.8])
def test_ctrl_c_during_the_imports(tmp_path, fraction, import_time):
    """A fresh ``python -m quadsmc.cli`` interrupted while the package imports, at a fraction
    of the time the imports take here (a fixed moment may find a fast machine done). On a
    loaded machine the key may still come once the imports are over: then the command has
    printed the start of its listing, never anything else."""
    seconds, full = import_time
    moment = fraction * seconds
    proc = subprocess.Popen([sys.executable, "-m", "quadsmc.cli", "scenarios"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(moment)
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and err == "interrupted\n" and full.startswith(out), (err, out)
