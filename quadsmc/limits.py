"""Resource limits: every size is known and checked before anything is allocated.

quadsmc allocates its big arrays up front (a run logs ``N+1`` states of ``B`` vehicles), so
the size of a job is a product of numbers the user wrote: control steps × batch × logged
signals. This module turns those numbers into bytes and compares them with a **memory
budget** before the allocation, so a typo such as ``duration = 1e9`` or ``--runs 1e12`` is a
one-line message with the size and how to reduce it, not a machine swapping itself to death.

- The budget defaults to :data:`DEFAULT_FRACTION` of the machine's memory (the smaller of
  the physical memory and a cgroup limit). ``QUADSMC_MEMORY_BUDGET`` (``"8GB"``,
  ``"512MiB"``, a number of bytes) or the CLI option ``quadsmc --memory-budget SIZE``
  sets it.
- Input files (scenarios, includes, gains) are read from regular files only (no FIFO,
  device or directory: they could block or never end) and at most :data:`MAX_INPUT_BYTES`.
- Hard bounds that no budget raises: :data:`MAX_RUNS` runs of a campaign and
  :data:`MAX_TASKS` chunks (Dask tasks) per campaign.

docs/reliability.md states what is promised and how each promise is tested.

Examples
--------
>>> parse_size("1.5GiB"), parse_size("200MB"), parse_size("4096")
(1610612736, 200000000, 4096)
>>> simulation_bytes(n_steps=1000, batch=2) > 2 * 1001 * 12 * 8
True
"""

from __future__ import annotations

import math
import os
import re
import stat
from pathlib import Path

__all__ = [
    "ResourceLimitError", "InputFileError", "ENV_BUDGET", "DEFAULT_FRACTION", "MAX_INPUT_BYTES",
    "MAX_RUNS", "MAX_TASKS", "parse_size", "format_size", "machine_memory", "memory_budget",
    "check_memory", "simulation_bytes", "check_simulation", "campaign_bytes", "read_input_file",
]

#: Environment variable holding the memory budget (``quadsmc --memory-budget`` sets it).
ENV_BUDGET = "QUADSMC_MEMORY_BUDGET"
#: Default budget as a fraction of the machine's memory.
DEFAULT_FRACTION = 0.5
#: Largest scenario, include or gains file read, bytes (the shipped ones are < 4 kB).
MAX_INPUT_BYTES = 1 << 20
#: Most runs a campaign may have (10 million; a campaign's client keeps every run's metrics).
MAX_RUNS = 10_000_000
#: Most chunks (Dask tasks) a campaign may have; more is a scheduler's bookkeeping, not work.
MAX_TASKS = 100_000

#: Bytes logged per control step and vehicle: state (12), applied and commanded inputs
#: (2 × 4) as float64, infeasible and saturated flags (2 × bool).
_PER_MEMBER_STEP = 12 * 8 + 2 * 4 * 8 + 2
#: Bytes per control step shared by the batch: time and the reference track (3 × 4 floats).
_PER_STEP = 8 + 3 * 4 * 8
#: Bytes per member-step the metrics pass adds on top of the log (six error channels and
#: their working copies); measured by benchmarks/run.py memory.
_METRICS_PER_MEMBER_STEP = 6 * 8 * 2
#: Bytes of one row of a campaign's long metrics table in the client (pandas, with the
#: strings of the three label columns), times the copies made while sorting it.
_CAMPAIGN_ROW = 240 * 3

_UNITS = {"": 1, "b": 1, "k": 10**3, "kb": 10**3, "m": 10**6, "mb": 10**6, "g": 10**9,
          "gb": 10**9, "t": 10**12, "tb": 10**12, "kib": 2**10, "mib": 2**20, "gib": 2**30,
          "tib": 2**40}


class ResourceLimitError(ValueError):
    """A job larger than the memory budget or a hard bound; says the size and how to reduce it."""


class InputFileError(ValueError):
    """An input file that is not a regular file, too large, or unreadable; names the path."""


def parse_size(text: str | int | float) -> int:
    """Bytes of a size such as ``"8GB"``, ``"512MiB"``, ``"1.5g"`` or ``4096``.

    Raises
    ------
    ValueError
        Naming the text and the accepted forms.
    """
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:e[+-]?[0-9]+)?)\s*([a-z]*)\s*", str(text).lower())
    if m is None or m.group(2) not in _UNITS:
        raise ValueError(f"memory budget = {text!r}: expected a size such as 8GB, 512MiB or "
                         "a number of bytes")
    value = float(m.group(1)) * _UNITS[m.group(2)]
    if not (math.isfinite(value) and value >= 1):
        raise ValueError(f"memory budget = {text!r}: expected a size of at least 1 byte")
    return int(value)


def format_size(n: float) -> str:
    """A byte count for people: ``format_size(3 * 2**30) == '3.2 GB'``."""
    for unit, size in (("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.3g} {unit}" if n < 1e18 else f"{n:.3g} B"
    return f"{int(n)} B"


def machine_memory() -> int:
    """Memory this process may use, bytes: physical memory, or a smaller cgroup (v2/v1) limit."""
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # not POSIX: assume a small machine
        total = 4 * 2**30
    for limit in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(limit).read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            total = min(total, int(text))
    return int(total)


def memory_budget() -> int:
    """The memory budget, bytes: ``QUADSMC_MEMORY_BUDGET`` if set, else
    :data:`DEFAULT_FRACTION` of :func:`machine_memory`.

    Raises
    ------
    ValueError
        If ``QUADSMC_MEMORY_BUDGET`` is not a size.
    """
    text = os.environ.get(ENV_BUDGET, "").strip()
    if text:
        return parse_size(text)
    return int(DEFAULT_FRACTION * machine_memory())


def check_memory(nbytes: float, what: str, reduce: str) -> None:
    """Raise :class:`ResourceLimitError` when ``nbytes`` exceeds the memory budget.

    Parameters
    ----------
    nbytes : float
        The size about to be allocated.
    what : str
        What it is, e.g. ``"simulate: 20000 steps x 4 vehicles"``.
    reduce : str
        How to make it smaller, e.g. ``"shorten simulation.duration"``.
    """
    budget = memory_budget()
    if nbytes > budget:
        raise ResourceLimitError(
            f"{what} needs {format_size(nbytes)}, more than the memory budget of "
            f"{format_size(budget)}; {reduce}, or raise the budget with "
            f"--memory-budget SIZE (or {ENV_BUDGET}=SIZE)")


def simulation_bytes(n_steps: int, batch: int, signal_bytes: int = 0,
                     per_member_reference: bool = False) -> int:
    """Bytes a run of ``batch`` vehicles over ``n_steps`` control steps logs and analyses.

    Parameters
    ----------
    n_steps, batch : int
        Control steps ``N`` and vehicles ``B``.
    signal_bytes : int
        Bytes of one member's logged signals per step (0 before the controller has run).
    per_member_reference : bool
        Each member has its own reference track (``(N+1, B, 4)`` arrays).
    """
    steps = n_steps + 1
    ref = _PER_STEP * (batch if per_member_reference else 1)
    return int(steps * (batch * (_PER_MEMBER_STEP + _METRICS_PER_MEMBER_STEP + signal_bytes) + ref))


def _reduce_simulation() -> str:
    return ("shorten simulation.duration, use a larger simulation.dt or control_every, "
            "or a smaller --batch")


def check_simulation(n_steps: int, batch: int, *, signal_bytes: int = 0,
                     per_member_reference: bool = False, what: str = "the run") -> None:
    """Check a run's size (:func:`simulation_bytes`) against the memory budget.

    Raises
    ------
    ResourceLimitError
        With the steps, the batch, the size and how to reduce it.

    Examples
    --------
    >>> check_simulation(2000, 1)  # 2 s at 1 kHz: a few hundred kB
    """
    if n_steps < 1 or batch < 1:
        raise ValueError(f"{what}: {n_steps} control steps x {batch} vehicles; expected at "
                         "least one of each")
    nbytes = simulation_bytes(n_steps, batch, signal_bytes, per_member_reference)
    check_memory(nbytes, f"{what} ({_count(n_steps)} control steps x {_count(batch)} "
                         "vehicle(s))", _reduce_simulation())


def _count(n: int) -> str:
    return f"{n:,}" if n < 10**15 else f"{float(n):.3g}"


def campaign_bytes(runs: int, controllers: int, rows_per_run: int) -> int:
    """Bytes the campaign client needs for the per-run metrics of every run and controller."""
    return int(runs * controllers * rows_per_run * _CAMPAIGN_ROW)


def read_input_file(path: Path, what: str = "file", limit: int = MAX_INPUT_BYTES) -> str:
    """Text of a small input file: regular files only, at most ``limit`` bytes, UTF-8.

    Opened without blocking (a FIFO would wait for a writer forever) and checked with
    ``fstat`` on the open descriptor, so a device such as ``/dev/zero`` or a directory is
    refused before a byte is read.

    Raises
    ------
    InputFileError
        Naming the path and what is wrong with it.
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise InputFileError(f"{what} {str(path)!r}: cannot read ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise InputFileError(f"{what} {str(path)!r}: not a regular file; expected a TOML "
                                 "file (not a directory, pipe or device)")
        if st.st_size > limit:
            raise InputFileError(f"{what} {str(path)!r}: {format_size(st.st_size)}; expected at "
                                 f"most {format_size(limit)}")
        chunks, size = [], 0
        while True:  # the file may grow after fstat: read no more than the limit
            block = os.read(fd, min(1 << 16, limit + 1 - size))
            if not block:
                break
            chunks.append(block)
            size += len(block)
            if size > limit:
                raise InputFileError(f"{what} {str(path)!r}: larger than {format_size(limit)}")
    except OSError as exc:
        raise InputFileError(f"{what} {str(path)!r}: cannot read ({exc.strerror})") from None
    finally:
        os.close(fd)
    try:
        return b"".join(chunks).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(f"{what} {str(path)!r}: not UTF-8 text ({exc.reason} at byte "
                             f"{exc.start})") from None
