"""The installed version of quadsmc (a foundation module: every layer may import it)."""

from pathlib import Path
import subprocess
from importlib.metadata import PackageNotFoundError, version as _version

__all__ = ["__version__", "git_commit"]

try:
    __version__ = _version("quadsmc")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0+unknown"


def git_commit() -> str | None:
    """The commit quadsmc runs from: live from its checkout, else recorded at build time.

    A source checkout (editable install, or run from the clone) answers with ``git rev-parse
    HEAD``. An installed copy (``pip install .``) answers with the commit the build recorded
    in ``quadsmc/_build.json`` (``setup.py``), or ``"not a git checkout"`` when it was built
    from something else; ``None`` when neither is known.
    """
    here = Path(__file__).resolve().parent
    if (here.parent / ".git").exists():  # the package sits in a checkout (in a linked checkout .git is a file)
        try:
            out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                                 text=True, timeout=5)
        except (OSError, subprocess.SubprocessError):
            out = None
        if out is not None and out.returncode == 0 and out.stdout.strip():
            return out.stdout.strip()
    try:
        import json

        return json.loads((here / "_build.json").read_text()).get("git_commit")
    except (OSError, ValueError):
        return None
