"""The git commit is recorded at build time, so a non-editable install knows it."""

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _wheel(src: Path, out: Path) -> Path:
    # Built as `pip install .` builds: in an isolated environment from pyproject's build-system.
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", str(src), "-w",
                    str(out)], check=True, capture_output=True, text=True)
    return next(out.glob("quadsmc-*.whl"))


def _head() -> str:
    return subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True, check=True).stdout.strip()


@pytest.mark.slow
def test_installed_wheel_reports_the_commit_it_was_built_from(tmp_path):
    if not (ROOT / ".git").exists():
        pytest.skip("the tests do not run from a git checkout")
    wheel = _wheel(ROOT, tmp_path / "dist")
    recorded = json.loads(zipfile.ZipFile(wheel).read("quadsmc/_build.json"))["git_commit"]
    assert recorded.startswith(_head())
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                    str(site), str(wheel)], check=True, capture_output=True)
    env = dict(os.environ, PYTHONPATH=str(site))
    out = subprocess.run([sys.executable, "-c", "import quadsmc, quadsmc.simulation.results as r; "
                          "print(quadsmc.__file__); print(r.git_commit())"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, check=True)
    where, commit = out.stdout.splitlines()
    assert where.startswith(str(site))  # the installed copy, not the checkout
    assert commit == recorded


@pytest.mark.slow
def test_a_build_outside_git_says_so(tmp_path):
    if not (ROOT / ".git").exists():
        pytest.skip("the tests do not run from a git checkout")
    src = tmp_path / "src"
    src.mkdir()
    archive = subprocess.run(["git", "archive", "HEAD"], cwd=ROOT, capture_output=True,
                             check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
    wheel = _wheel(src, tmp_path / "dist")
    info = json.loads(zipfile.ZipFile(wheel).read("quadsmc/_build.json"))
    assert info == {"git_commit": "not a git checkout"}


def _setup_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("quadsmc_build_hooks", ROOT / "setup.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # not __main__: defines the hooks, builds nothing
    return module


@pytest.mark.skipif(not (ROOT / "setup.py").exists(), reason="no source tree beside the tests")
def test_the_index_page_links_only_what_the_index_can_show():
    """The package index has README.md's text but not its files: every image and link of the
    long description is an address, or (without a declared Source address) plain text."""
    import re

    hooks = _setup_module()
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    targets = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
    assert any(not t.startswith("http") for t in targets.findall(readme))  # the case exists
    for url in (None, "https://example.org/quadsmc/blob/v0.1.0"):
        text = hooks.package_description(readme, url)
        assert all(t.startswith(("https://", "http://", "#")) for t in targets.findall(text))
        assert ("docs/img/fig4-paper-shaped.png" in text) == (url is not None)
    plain = hooks.package_description(readme, None)
    assert "[CITATION.cff](" not in plain and "CITATION.cff" in plain  # the text is kept
    assert "pip install . && quadsmc paper" in plain
