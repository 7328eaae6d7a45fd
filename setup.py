"""Build hooks: the commit the package is built from, and the index page's description.

Everything else is declared in pyproject.toml.

- ``quadsmc/_build.json`` records the git commit. ``pip install .`` from a clone builds the
  wheel from the checkout, so the commit is known here even though the installed package is
  not a git checkout; a build outside git records "not a git checkout".
- The long description is README.md with its relative links made absolute against the
  ``Source`` address of ``[project.urls]`` when one is declared. Without one, a relative image
  is left out and a relative link keeps its text only, so that nothing on the package index
  page points at a file the index does not have.
"""

import json
import re
import subprocess
import tomllib
from pathlib import Path

HERE = Path(__file__).parent

#: ``![alt](target)`` and ``[text](target)`` whose target is not an address or an anchor.
_RELATIVE = re.compile(r"(!?)\[([^\]]*)\]\((?!https?://|mailto:|#)([^)\s]+)\)")


def package_description(readme: str, source_url: str | None) -> str:
    """``readme`` for the package index: relative links resolved or reduced to their text.

    Parameters
    ----------
    readme : str
        Markdown text.
    source_url : str or None
        Address of the repository's files at the released version (a folder URL), or None.

    Examples
    --------
    >>> package_description("![Fig](docs/a.png) see [docs/b.md](docs/b.md).", None)
    ' see docs/b.md.'
    >>> package_description("[b](docs/b.md)", "https://example.org/quadsmc/")
    '[b](https://example.org/quadsmc/docs/b.md)'
    """
    def resolve(match):
        image, text, target = match.groups()
        if source_url:
            return f"{image}[{text}]({source_url.rstrip('/')}/{target})"
        return "" if image else text

    return _RELATIVE.sub(resolve, readme)


def _source_url():
    urls = tomllib.loads((HERE / "pyproject.toml").read_text())["project"].get("urls", {})
    return urls.get("Source")


def _git(*args):
    try:
        out = subprocess.run(["git", *args], cwd=HERE, capture_output=True, text=True,
                             timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


if __name__ == "__main__":  # run by the build backend; imported by the tests
    from setuptools import setup
    from setuptools.command.build_py import build_py

    class BuildWithCommit(build_py):
        def run(self):
            super().run()
            commit = _git("rev-parse", "HEAD")
            if commit and _git("status", "--porcelain", "--untracked-files=no"):
                commit += " (with uncommitted changes)"
            target = Path(self.build_lib) / "quadsmc" / "_build.json"
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(json.dumps({"git_commit": commit or "not a git checkout"}) + "\n")

    setup(cmdclass={"build_py": BuildWithCommit},
          long_description=package_description((HERE / "README.md").read_text(encoding="utf-8"),
                                               _source_url()),
          long_description_content_type="text/markdown")
