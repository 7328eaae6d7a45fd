"""Build hook: record the git commit the package is built from (quadsmc/_build.json).

Everything else is declared in pyproject.toml. ``pip install .`` from a clone builds the wheel
from the checkout, so the commit is known here even though the installed package is not a
git checkout; a build outside git records "not a git checkout".
"""

import json
import subprocess
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py


def _git(*args):
    try:
        out = subprocess.run(["git", *args], cwd=Path(__file__).parent, capture_output=True,
                             text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


class BuildWithCommit(build_py):
    def run(self):
        super().run()
        commit = _git("rev-parse", "HEAD")
        if commit and _git("status", "--porcelain", "--untracked-files=no"):
            commit += " (with uncommitted changes)"
        target = Path(self.build_lib) / "quadsmc" / "_build.json"
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(json.dumps({"git_commit": commit or "not a git checkout"}) + "\n")


setup(cmdclass={"build_py": BuildWithCommit})
