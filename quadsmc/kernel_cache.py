"""Numba's on-disk cache of the package's kernels, kept in step with the sources.

Numba invalidates a cached function when its own file changes, not when a function it calls
does: the compiled simulation loop inlines every law's and plant's kernels, and a law calls
kernels of other modules, so an edit of one kernel would leave every cached caller flying
the old code. :func:`refresh`, run when quadsmc is imported, fingerprints the package's
sources (each file's path, size and modification time) and, when the fingerprint differs
from the one recorded beside the cache, removes the package's cache files first: after an
edit, a checkout or an upgrade the kernels compile again, and a cached result is never that
of other code. A read-only install keeps what it has (it cannot change in place).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

__all__ = ["PACKAGE", "STAMP", "fingerprint", "refresh"]

#: The package folder.
PACKAGE = Path(__file__).resolve().parent
#: The recorded fingerprint, beside the package's own cache.
STAMP = Path("__pycache__") / "kernel-sources.stamp"


def fingerprint(root: Path = PACKAGE) -> str:
    """A hash of every ``.py`` file under ``root``: its relative path, size and mtime."""
    h = hashlib.sha1()
    for p in sorted(root.rglob("*.py")):
        try:
            st = p.stat()
        except OSError:
            continue
        h.update(f"{p.relative_to(root).as_posix()}:{st.st_size}:{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def refresh(root: Path = PACKAGE) -> bool:
    """Remove the Numba cache files under ``root`` if its sources changed since the last
    call; returns whether it removed them. Errors (a read-only install, a file another
    process removed first) are ignored: Numba then compiles, or loads what is there."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return False  # a cache kept elsewhere, e.g. a benchmark's cold start: left as it is
    stamp = root / STAMP
    now = fingerprint(root)
    try:
        if stamp.read_text() == now:
            return False
    except OSError:
        pass
    for pattern in ("*.nbi", "*.nbc"):
        for f in root.rglob(f"__pycache__/{pattern}"):
            try:
                f.unlink()
            except OSError:
                pass
    try:
        stamp.parent.mkdir(exist_ok=True)
        tmp = stamp.with_name(f"{stamp.name}.{os.getpid()}")
        tmp.write_text(now)
        os.replace(tmp, stamp)
    except OSError:
        pass
    return True
