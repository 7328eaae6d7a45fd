"""The repository speaks to its users: no word about how the work on it was organised.

Every text file of the tree is read (code, docs, scenarios, gains files, tests, packaging;
shipped strings are in those files), and each line that names a work session, a developer, a
helper, a version-control branch, a tracker's issue number or a path on the machine where
figures were made is listed with its file and line number.
"""

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: What is looked for, by what it would tell (case-insensitive).
WORDS = {
    "an issue number": r"\bissues?\s*[-#]?\s*\d+",
    "a work session": r"\bsessions?\b",
    "a developer": r"\bdevelopers?\b",
    "a helper": r"\bhelpers?\b",
    "a branch": (r"\b(?:this|that|my|our|your|feature|git) branch(?:es)?\b"
                 r"|\bbranch(?:es)? names?\b|\bon (?:main|master)\b"
                 r"|\b(?:main|master) [0-9a-f]{7,40}\b|\bwt-i\d+\b"),
    "a machine path": r"(?<![\w.~])/(?:work|home|tmp|root|Users)/|\b[A-Za-z]:\\Users\\",
}
PATTERN = re.compile("|".join(f"(?P<w{i}>{p})" for i, p in enumerate(WORDS.values())),
                     re.IGNORECASE)

#: Files whose remaining lines are being rewritten where they are maintained; the test does
#: not fail on them yet. Empty it as they are cleaned.
NOT_YET: set[str] = set()

#: Never part of the repository's text: generated or installed trees.
SKIP_DIRS = {".git", "__pycache__", ".pytest_cache", ".hypothesis", "build", "dist", "runs",
             ".ci-dist", ".benchmarks", "node_modules"}


def _files() -> list[Path]:
    """The tree's files: git's (tracked and new, not ignored) in a checkout, else a walk."""
    try:
        out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard",
                              "-z"], cwd=ROOT, capture_output=True, check=True, timeout=60)
        names = [n for n in out.stdout.decode().split("\0") if n]
        if names:
            return [ROOT / n for n in names if (ROOT / n).is_file()]
    except (OSError, subprocess.SubprocessError):
        pass
    return [p for p in ROOT.rglob("*") if p.is_file()
            and not any(part in SKIP_DIRS or part.startswith((".venv", "paper-out",
                                                             "benchmark-out", "actuators-out"))
                        or part.endswith(".egg-info") for part in p.relative_to(ROOT).parts)]


def _text(path: Path) -> str | None:
    data = path.read_bytes()
    if b"\0" in data[:8192]:
        return None  # binary: figures
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def offending_lines(files) -> list[str]:
    """``path:line: [what] text`` for every line that names how the work was organised."""
    here = Path(__file__).resolve()
    found = []
    for path in sorted(files):
        if path.resolve() == here:
            continue
        text = _text(path)
        if text is None:
            continue
        for number, line in enumerate(text.splitlines(), 1):
            for match in PATTERN.finditer(line):
                what = list(WORDS)[int(match.lastgroup[1:])]
                found.append(f"{path.relative_to(ROOT).as_posix()}:{number}: [{what}] "
                             f"{line.strip()[:160]}")
    return found


def test_the_patterns_find_what_they_look_for():
    lines = ["as issue 11 found", "see Issue-16's target", "in session 4", "developer K's sweep",
             "the helper used below", "commit of this branch", "on main 368e942",
             "--out /work/full-bench", "quadsmc paper --out /tmp/p", r"C:\Users\me"]
    assert all(PATTERN.search(line) for line in lines)
    clean = ["the branch states of the Oustaloup filter", "start_new_session=True",
             "/usr/bin/time -v quadsmc paper", "a leading batch axis", "tissue 3",
             "runs/paper-shaped/nn-bftsmc_nn-fismc/results.nc", "the mainstream 368e942"]
    assert not any(PATTERN.search(line) for line in clean)


def test_the_repository_names_no_session_developer_helper_branch_issue_or_machine_path():
    files = _files()
    if len(files) < 50:
        pytest.skip("the repository's files are not beside the tests")
    found = [line for line in offending_lines(files) if line.split(":", 1)[0] not in NOT_YET]
    assert not found, "\n".join(["words about how the work was organised:", *found])
