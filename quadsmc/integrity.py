"""Checksums and output folders written as one unit.

Every file quadsmc writes for later use carries a SHA-256 of its bytes, whatever its format:

- a results file (:meth:`quadsmc.SimResult.save`) gets a sidecar ``<file>.sha256`` in the
  format of ``sha256sum`` (so ``sha256sum -c results.nc.sha256`` checks it by hand);
- an output folder (``quadsmc simulate --out``, ``quadsmc paper --out``) gets ``run.json``:
  the run that made it (an id, the command, the times, the version) and every file with its
  size, SHA-256 and the run that wrote it;
- a Monte Carlo campaign records each chunk in an append-only ledger and every file in
  ``manifest.json`` (:mod:`quadsmc.studies.campaign`).

:class:`OutputFolder` makes a folder one unit: the run writes into a hidden sibling
``.NAME.partial-RUN-PID``; only when it is whole are its files moved into ``NAME`` (the files of
the previous run that the new one does not replace are removed first, files quadsmc did not
write are left alone), ``run.json`` written last. Ctrl-C is held back during that move, and
``.quadsmc-incomplete`` marks the folder while it happens, so an interrupt leaves either
the old run or the new one, never a mix. docs/reliability.md describes the promises.

Examples
--------
>>> import tempfile
>>> root = Path(tempfile.mkdtemp())
>>> with OutputFolder(root / "out") as stage:
...     _ = (stage / "a.txt").write_text("hello")
>>> sorted(p.name for p in (root / "out").iterdir())
['a.txt', 'run.json']
>>> verify_file(root / "out" / "a.txt")
True
"""

from __future__ import annotations

import _thread
import contextlib
import datetime as _dt
import glob
import hashlib
import json
import os
import re
import secrets
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

__all__ = ["IntegrityError", "OutputFolderError", "RECORD", "INCOMPLETE", "sha256_file",
           "write_checksum", "read_checksum", "verify_file", "new_run_id", "current_run",
           "OutputFolder", "folder_record", "deferred_interrupts", "check_writable",
           "writes_folder", "Ledger", "quiet_startup_interrupts", "catch_interrupts",
           "interrupted", "check_interrupt", "Interrupted", "exit_interrupted", "stop_children",
           "GRACE_S", "exiting", "before_exit", "temporary", "move_files", "verify_folder", "abort_open_folders"]

#: The record of an output folder: which run made it and every file's checksum.
RECORD = "run.json"
#: Present while an output folder's files are being moved into place.
INCOMPLETE = ".quadsmc-incomplete"
_FORMAT = "quadsmc-output-1"
_SIDECAR = ".sha256"
_open_folders: list["OutputFolder"] = []


class IntegrityError(ValueError):
    """A file whose bytes do not match its recorded checksum (or a folder left incomplete)."""


class OutputFolderError(ValueError):
    """An output folder that cannot be written (not a folder, read-only, ...); names it."""


def sha256_file(path) -> str:
    """Hex SHA-256 of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def new_run_id() -> str:
    """An id for one invocation: UTC time and 6 random hex digits, e.g. ``20260101T120000Z-3fa2c1``."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    return f"{stamp}-{secrets.token_hex(3)}"


def current_run() -> str | None:
    """Id of the :class:`OutputFolder` being written in this process, if any."""
    return _open_folders[-1].run if _open_folders else None


def abort_open_folders() -> None:
    """Remove the staging folder of every :class:`OutputFolder` still open in this process
    (what the CLI does on Ctrl-C, whichever line it interrupted)."""
    for folder in list(_open_folders):
        folder.abort()


def write_checksum(path) -> Path:
    """Write ``<path>.sha256`` (``sha256sum`` format) next to ``path``; returns the sidecar."""
    from quadsmc.integrity import atomic_write

    path = Path(path)
    line = f"{sha256_file(path)}  {path.name}\n"
    return atomic_write(path.with_name(path.name + _SIDECAR), lambda p: p.write_text(line))


def read_checksum(path) -> str | None:
    """The SHA-256 recorded for ``path``: its sidecar, else its folder's ``run.json``; or None."""
    path = Path(path)
    side = path.with_name(path.name + _SIDECAR)
    if side.is_file():
        m = re.match(r"\s*([0-9a-f]{64})\b", side.read_text(errors="replace"))
        if m is None:
            raise IntegrityError(f"{side}: not a SHA-256 line; expected '<64 hex digits>  "
                                 f"{path.name}'")
        return m.group(1)
    for folder in path.parents:
        record = folder / RECORD
        if record.is_file():
            entry = folder_record(folder).get("files", {}).get(path.relative_to(folder).as_posix())
            return entry["sha256"] if entry else None
    return None


def verify_file(path) -> bool:
    """Check a file against its recorded SHA-256.

    Returns
    -------
    bool
        True when a checksum was recorded and matches; False when none was recorded.

    Raises
    ------
    IntegrityError
        The bytes differ from the checksum, or the folder holding the file is marked
        incomplete (an interrupted move); the message names the path.
    """
    path = Path(path)
    for folder in path.parents:
        if (folder / INCOMPLETE).exists():
            raise IntegrityError(f"{path}: its folder {folder} is marked incomplete (a run was "
                                 "interrupted while writing it); run it again")
        if (folder / RECORD).exists():
            break
    expected = read_checksum(path)
    if expected is None:
        return False
    actual = sha256_file(path)
    if actual != expected:
        raise IntegrityError(f"{path}: checksum mismatch (recorded sha256 {expected[:12]}…, "
                             f"file has {actual[:12]}…): the file was changed or damaged "
                             "after it was written; refusing to use it")
    return True


def folder_record(folder) -> dict:
    """The ``run.json`` of an output folder ({} when it has none).

    Raises
    ------
    IntegrityError
        ``run.json`` exists but is not a quadsmc record.
    """
    path = Path(folder) / RECORD
    if not path.exists():
        return {}
    try:
        rec = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise IntegrityError(f"{path}: unreadable ({exc})") from None
    if not isinstance(rec, dict) or rec.get("format") != _FORMAT:
        raise IntegrityError(f"{path}: not a quadsmc output record; expected format {_FORMAT!r}")
    return rec


@contextlib.contextmanager
def deferred_interrupts():
    """Hold back SIGINT (Ctrl-C) inside the block; one that arrived is raised at its end.

    Under :func:`catch_interrupts` the block also holds off the forced exit until it ends.
    """
    if signal.getsignal(signal.SIGINT) is _on_sigint:
        _held[0] += 1
        try:
            yield
        finally:
            _held[0] -= 1
        check_interrupt()
        return
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda *a: caught.append(a))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught:
            raise KeyboardInterrupt


def move_files(stage, final, last=None) -> list[Path]:
    """Move every file under ``stage`` to the same place under ``final`` with Ctrl-C held back
    (:func:`deferred_interrupts`), then call ``last()`` (still held: e.g. the record that says
    the files are complete) and remove ``stage``. Returns the moved files' new paths.

    For outputs that join a folder holding other files (a campaign's chunks), where
    :class:`OutputFolder` would replace the whole folder.
    """
    stage, final = Path(stage), Path(final)
    names = _files(stage)
    with deferred_interrupts():
        for name in names:
            (final / name).parent.mkdir(parents=True, exist_ok=True)
            os.replace(stage / name, final / name)
        if last is not None:
            last()
    shutil.rmtree(stage, ignore_errors=True)
    return [final / name for name in names]


def _remove_stale_stages(final: Path) -> None:
    """Remove staging siblings of ``final`` left by a process that no longer exists (killed
    with SIGKILL, or the machine died); a live process's stage is left alone."""
    pattern = re.compile(rf"\.{re.escape(final.name)}\.partial-.+-(\d+)")
    for p in final.parent.glob(f".{final.name}.partial-*"):
        m = pattern.fullmatch(p.name)
        if m is None or not p.is_dir():
            continue
        try:
            os.kill(int(m.group(1)), 0)
        except ProcessLookupError:
            shutil.rmtree(p, ignore_errors=True)
        except (PermissionError, OverflowError):  # another user's live process, or nonsense
            continue


def _files(root: Path) -> list[str]:
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())


class OutputFolder:
    """An output folder written as one unit (see the module docstring).

    Parameters
    ----------
    final : path
        The folder the user named (created if missing).
    command : str, optional
        What made it, for ``run.json`` (default: the process's command line).

    Attributes
    ----------
    run : str
        This run's id (:func:`new_run_id`), recorded in ``run.json`` for every file.
    stage : Path
        The hidden sibling the run writes into; valid between :meth:`open` and
        :meth:`commit`.

    Raises
    ------
    OutputFolderError
        From :meth:`open`, before any work: ``final`` is a file, is under a file, or is not
        writable.
    """

    def __init__(self, final, command: str | None = None):
        self.final = Path(os.path.abspath(final))
        self.command = command if command is not None else " ".join(
            [Path(sys.argv[0]).name, *sys.argv[1:]])
        self.run = new_run_id()
        self.stage: Path | None = None
        self.started = None

    def open(self) -> Path:
        """Create the staging folder and check that ``final`` can be written; returns the stage."""
        if exiting():
            raise Interrupted
        final = self.final
        where = f"--out {final}"
        if final.exists() and not final.is_dir():
            raise OutputFolderError(f"{where}: is a file; expected a folder")
        for up in final.parents:
            if up.exists():
                if not up.is_dir():
                    raise OutputFolderError(f"{where}: {up} is a file; expected a folder path")
                break
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
            _remove_stale_stages(final)
            self.stage = final.parent / f".{final.name}.partial-{self.run}-{os.getpid()}"
            _open_folders.append(self)  # first: abort_open_folders() can always find it
            self.stage.mkdir()
        except OSError as exc:
            self._close()
            raise OutputFolderError(f"{where}: cannot create it ({exc.strerror}); expected a "
                                    "writable folder") from None
        if final.exists() and not os.access(final, os.W_OK | os.X_OK):
            self.abort()
            raise OutputFolderError(f"{where}: not writable; expected a writable folder")
        self.started = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        return self.stage

    def commit(self) -> Path:
        """Move the staged files into ``final`` and write ``run.json``; returns ``final``."""
        from quadsmc._version import __version__
        from quadsmc._version import git_commit
        from quadsmc.integrity import atomic_write

        stage, final = self.stage, self.final
        if interrupted():  # never publish a run that Ctrl-C stopped
            self.abort()
            raise Interrupted
        new = _files(stage)
        files = {f: {"sha256": sha256_file(stage / f), "size": (stage / f).stat().st_size,
                     "run": self.run} for f in new}
        record = {"format": _FORMAT, "run": self.run, "command": self.command,
                  "started": self.started,
                  "finished": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                  "quadsmc_version": __version__, "git_commit": git_commit(), "files": files}
        with deferred_interrupts():
            final.mkdir(parents=True, exist_ok=True)
            (final / INCOMPLETE).write_text(self.run + "\n")
            try:
                old = set(folder_record(final).get("files", {}))
            except IntegrityError:
                old = set()
            (final / RECORD).unlink(missing_ok=True)
            for f in old - set(new):
                (final / f).unlink(missing_ok=True)
            for f in new:
                (final / f).parent.mkdir(parents=True, exist_ok=True)
                os.replace(stage / f, final / f)
            atomic_write(final / RECORD,
                         lambda p: p.write_text(json.dumps(record, indent=2) + "\n"))
            (final / INCOMPLETE).unlink()
            shutil.rmtree(stage, ignore_errors=True)
            self._close()
        return final

    def abort(self):
        """Remove the staging folder; ``final`` is left as it was.

        The main thread may still be writing into the stage when an interrupt's watchdog
        aborts it, so the stage is moved aside (one atomic rename: new files can no longer
        land in the stage) and removed until it is gone. Two threads may abort the same
        folder at once (the main thread leaving the command, the watchdog ending the
        process): each removes every stage moved aside, so the one that ends the process
        never leaves the other's removal half done."""
        stage = self.stage
        for attempt in range(100) if stage is not None else ():
            gone = stage.with_name(f"{stage.name}.aborted-{attempt}")
            try:
                os.rename(stage, gone)
            except FileNotFoundError:
                break
            except OSError:
                gone = stage
            shutil.rmtree(gone, ignore_errors=True)
            if not os.path.lexists(stage):
                break
            time.sleep(0.005)
        if stage is not None:
            for aside in stage.parent.glob(glob.escape(stage.name) + ".aborted-*"):
                shutil.rmtree(aside, ignore_errors=True)
        self._close()

    def _close(self):
        if self in _open_folders:
            _open_folders.remove(self)

    def __enter__(self) -> Path:
        return self.open() if self.stage is None else self.stage

    def __exit__(self, kind, exc, tb):
        if kind is None:
            self.commit()
        else:
            self.abort()
        return False


def check_writable(final) -> None:
    """Raise :class:`OutputFolderError` now if ``final`` could not be written as an output folder.

    Creates and removes the staging sibling, so a read-only ``--out`` or one under a file is
    reported before a long run instead of after it.
    """
    folder = OutputFolder(final)
    folder.open()
    folder.abort()


def writes_folder(fn):
    """Decorator: ``fn(out_dir, ...)`` writes into an :class:`OutputFolder` staging sibling.

    The result's ``out_dir`` and ``files`` attributes are mapped back onto the final folder.
    """
    import functools
    import inspect

    sig = inspect.signature(fn)

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        bound = sig.bind(*args, **kwargs)
        bound.apply_defaults()
        folder = OutputFolder(bound.arguments["out_dir"])
        with folder as stage:
            bound.arguments["out_dir"] = stage
            result = fn(*bound.args, **bound.kwargs)
        result.out_dir = folder.final
        result.files = [folder.final / Path(p).relative_to(stage) for p in result.files]
        return result

    return wrapper


# -- Ctrl-C -------------------------------------------------------------------------------------
#: Seconds from the first Ctrl-C to the forced exit, when no safe point was reached before.
GRACE_S = 0.5


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, raised by :func:`check_interrupt` at a safe point of a long computation."""


_seen_interrupts: list[float] = []  # when each Ctrl-C came (monotonic s)
_handler = {"pid": None, "grace": GRACE_S}  # the process that installed the handler
_held = [0]  # blocks of deferred_interrupts() running (an output folder's commit)
_exit_lock = threading.Lock()
_temporary: set[str] = set()  # atomic_write's files not yet renamed into place
_before_exit: list = []  # callables run first by exit_interrupted (before_exit())


def _on_sigint(signum, frame):
    """The handler of :func:`catch_interrupts`: note the interrupt, never raise."""
    if os.getpid() != _handler["pid"] or exiting():
        return  # a forked worker (its parent stops it), or the process is already ending
    _seen_interrupts.append(time.monotonic())
    if len(_seen_interrupts) == 1:
        # A low-level thread: threading's own locks may be held by the interrupted code.
        _thread.start_new_thread(_watchdog, (_handler["grace"],))
    elif not _held[0]:
        exit_interrupted()  # a second Ctrl-C: now


def _watchdog(grace):
    time.sleep(grace)
    exit_interrupted()


def catch_interrupts(grace: float = GRACE_S) -> None:
    """Make Ctrl-C stop this process at a safe point, never inside arbitrary code.

    The handler raises nothing: a KeyboardInterrupt raised wherever the main thread happens to
    be can land inside a library that does not expect it (numba unpickling a compiled kernel
    turns it into a ``SystemError``; llvmlite's callbacks swallow it). It notes the interrupt;
    long computations call :func:`check_interrupt` at their safe points (between compiled
    chunks of at most one simulated second, between runs and campaign chunks), which raises
    :class:`Interrupted`. When no safe point comes within ``grace`` seconds (an import, a
    compilation, a cluster starting), or at a second Ctrl-C, :func:`exit_interrupted` ends the
    process. A no-op outside the main thread.
    """
    if threading.current_thread() is threading.main_thread():
        _handler.update(pid=os.getpid(), grace=grace)
        signal.signal(signal.SIGINT, _on_sigint)


def interrupted() -> bool:
    """True once a Ctrl-C was seen by the :func:`catch_interrupts` handler."""
    return bool(_seen_interrupts)


def check_interrupt() -> None:
    """A safe point: raise :class:`Interrupted` if Ctrl-C was pressed (:func:`catch_interrupts`).

    Cheap (one list test), callable from any thread; a no-op in a process that did not
    install the handler.
    """
    if _seen_interrupts:
        raise Interrupted


def stop_children(timeout: float = 0.5) -> None:
    """Kill (SIGKILL) every live :mod:`multiprocessing` child of this process (pool workers, a
    manager, the workers of an embedded Dask cluster) and reap them, waiting at most
    ``timeout`` seconds in all."""
    import multiprocessing

    children = multiprocessing.active_children()
    for p in children:
        with contextlib.suppress(Exception):
            p.kill()
    deadline = time.monotonic() + timeout
    for p in children:
        with contextlib.suppress(Exception):
            p.join(timeout=max(0.0, deadline - time.monotonic()))


@contextlib.contextmanager
def temporary(path):
    """Inside the block, :func:`exit_interrupted` removes ``path`` (a file or a folder)."""
    path = os.fspath(path)
    _temporary.add(path)
    try:
        yield path
    finally:
        _temporary.discard(path)


@contextlib.contextmanager
def before_exit(fn):
    """Inside the block, :func:`exit_interrupted` calls ``fn()`` before it kills the child
    processes (e.g. to keep a cluster's nannies from restarting the workers it kills)."""
    _before_exit.append(fn)
    try:
        yield
    finally:
        _before_exit.remove(fn)


def exiting() -> bool:
    """True once :func:`exit_interrupted` has begun: nothing new may be written."""
    return _exit_lock.locked()


def exit_interrupted(status: int = 130, blank_written: bool = False) -> None:
    """End the process as interrupted: ``interrupted`` on stderr, no partial output, status 130.

    Waits for a commit in progress (:func:`deferred_interrupts`), kills the child processes,
    releases what multiprocessing registered, removes every open :class:`OutputFolder`'s stage
    and :func:`atomic_write`'s unfinished files (which refuse to start from then on), then
    ``os._exit``: no library's teardown runs (it could take a late signal, or wait for the
    children it just lost). Whichever thread comes first exits; a later call from the main
    thread waits for it. ``blank_written``: a blank line already closed a terminal's ``^C``
    echo (click writes one when KeyboardInterrupt leaves a command).
    """
    if not _exit_lock.acquire(blocking=False):
        if threading.current_thread() is threading.main_thread():
            while True:  # the other thread is ending the process
                time.sleep(1.0)
        return
    while _held[0]:
        time.sleep(0.01)
    forced = threading.current_thread() is not threading.main_thread() or not blank_written
    with contextlib.suppress(OSError):
        os.write(2, (b"\n" if forced and os.isatty(2) else b"") + b"interrupted\n")
        # The last line: whatever the main thread still prints while the process ends (an
        # error from a file it was writing when its stage was removed) goes nowhere.
        quiet = os.open(os.devnull, os.O_WRONLY)
        os.dup2(quiet, 1)
        os.dup2(quiet, 2)
    for fn in list(_before_exit):
        with contextlib.suppress(Exception):
            fn()
    stop_children()
    # multiprocessing's own exit hook releases its semaphores (else the resource tracker
    # warns of leaks); bounded, in case a queue's feeder thread is stuck on a dead reader.
    from multiprocessing import util

    done = threading.Event()

    def release():
        with contextlib.suppress(Exception):
            util._exit_function()
        done.set()

    _thread.start_new_thread(release, ())
    done.wait(0.5)
    # Last, so that the main thread (still running when a watchdog exits) has no time to
    # write anything after it.
    abort_open_folders()
    for tmp in list(_temporary):
        if os.path.isdir(tmp):
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
    os._exit(status)


def _exit_at_startup(*_):
    os.write(2, b"interrupted\n")
    os._exit(130)


def _is_quadsmc_command() -> bool:
    """True when this process is the ``quadsmc`` script or ``python -m quadsmc.cli``."""
    main = getattr(sys.modules.get("__main__"), "__file__", None) or ""
    if Path(main).name in ("quadsmc", "quadsmc.exe"):
        return True
    argv = list(getattr(sys, "orig_argv", []))
    return any(a == "-m" and argv[i + 1:i + 2] == ["quadsmc.cli"] for i, a in enumerate(argv))


def quiet_startup_interrupts() -> None:
    """When this process is the ``quadsmc`` command, make Ctrl-C during its imports exit
    130 with "interrupted" instead of a traceback; :func:`quadsmc.cli.main` installs
    :func:`catch_interrupts` once it runs. A no-op for any other program importing quadsmc."""
    if (_is_quadsmc_command() and threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
        signal.signal(signal.SIGINT, _exit_at_startup)


class Ledger:
    """An append-only record of finished files: one JSON line each, ``{"file", "sha256",
    "size", "run"}`` (paths relative to the ledger's folder).

    Appending a line is one ``write`` of a complete line followed by ``fsync``; a line cut
    by a crash is ignored when read, so its file counts as unrecorded (and is redone).

    Examples
    --------
    >>> import tempfile
    >>> root = Path(tempfile.mkdtemp())
    >>> _ = (root / "c.csv").write_text("a,b\\n1,2\\n")
    >>> led = Ledger(root / "ledger.jsonl")
    >>> led.append(root / "c.csv", run="r1")["size"]
    8
    >>> led.check(root / "c.csv") is None
    True
    >>> _ = (root / "c.csv").write_text("a,b\\n1,")
    >>> led.check(root / "c.csv")[:17]
    'checksum mismatch'
    """

    def __init__(self, path):
        self.path = Path(path)
        self._entries: dict[str, dict] | None = None

    def entries(self) -> dict[str, dict]:
        """The last entry recorded per file (read once, then kept up to date)."""
        if self._entries is None:
            self._entries = {}
            try:
                lines = self.path.read_text(errors="replace").splitlines()
            except FileNotFoundError:
                lines = []
            for line in lines:
                try:
                    e = json.loads(line)
                    self._entries[str(e["file"])] = e
                except (json.JSONDecodeError, KeyError, TypeError):
                    continue  # a line cut by an interrupt: its file is simply unrecorded
        return self._entries

    def _key(self, file) -> str:
        return Path(file).resolve().relative_to(self.path.parent.resolve()).as_posix()

    def append(self, file, run: str) -> dict:
        """Record ``file``'s checksum (computed now) as written by ``run``."""
        entry = {"file": self._key(file), "sha256": sha256_file(file),
                 "size": Path(file).stat().st_size, "run": run}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        try:
            os.write(fd, (json.dumps(entry) + "\n").encode())
            os.fsync(fd)
        finally:
            os.close(fd)
        self.entries()[entry["file"]] = entry
        return entry

    def check(self, file) -> str | None:
        """None when ``file`` matches its recorded checksum, else why not."""
        entry = self.entries().get(self._key(file))
        if entry is None:
            return "no checksum recorded (interrupted before it was recorded)"
        try:
            actual = sha256_file(file)
        except OSError as exc:
            return f"unreadable ({exc.strerror})"
        if actual != entry.get("sha256"):
            return (f"checksum mismatch (recorded {str(entry.get('sha256'))[:12]}…, file has "
                    f"{actual[:12]}…)")
        return None


def verify_folder(folder) -> tuple[int, list[str]]:
    """Check the files an output folder (``run.json``) or a campaign (``manifest.json``) lists.

    Returns
    -------
    checked : int
        Number of files listed.
    problems : list of str
        One line per file that is missing or differs (empty when all match).

    Raises
    ------
    IntegrityError
        The folder has neither record, or it is marked incomplete.
    """
    folder = Path(folder)
    if (folder / INCOMPLETE).exists():
        raise IntegrityError(f"{folder}: marked incomplete (a run was interrupted while "
                             "writing it); run it again")
    if (folder / RECORD).exists():
        files = folder_record(folder).get("files", {})
    elif (folder / "manifest.json").is_file():
        try:
            files = json.loads((folder / "manifest.json").read_text()).get("checksums", {})
        except (OSError, ValueError, AttributeError) as exc:
            raise IntegrityError(f"{folder}/manifest.json: unreadable ({exc})") from None
    else:
        raise IntegrityError(f"{folder}: no {RECORD} or manifest.json; expected a folder "
                             "written by quadsmc")
    problems = []
    for name, entry in sorted(files.items()):
        path = folder / name
        if not path.is_file():
            problems.append(f"{name}: missing")
        elif sha256_file(path) != entry.get("sha256"):
            problems.append(f"{name}: checksum mismatch (changed or damaged)")
    return len(files), problems


# mkstemp creates files readable by the owner only; results get the permissions a plain
# open() would give them. The umask can only be read by setting it, so it is read once here.
_UMASK = os.umask(0o022)


os.umask(_UMASK)


def atomic_write(path: Path, write) -> Path:
    """Call ``write(tmp_path)`` then rename onto ``path`` (same folder, so the rename is atomic)."""
    path = Path(path)
    if exiting():  # the process is ending on Ctrl-C: it would leave the file behind
        raise Interrupted
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    with temporary(tmp):  # an interrupt's forced exit removes it
        try:
            write(Path(tmp))
            os.chmod(tmp, 0o666 & ~_UMASK)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
    return path
