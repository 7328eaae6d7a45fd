"""The docstring examples of every module run, and so do README.md's, against the installed
package.

Collected this way (rather than with ``--doctest-modules`` on the source tree) so that the
suite tests the same ``quadsmc`` that ``pip install .`` installed, and never imports a second
copy of it from the working tree.
"""

import doctest
import importlib
import pkgutil
from pathlib import Path

import pytest

import quadsmc

README = Path(__file__).resolve().parents[1] / "README.md"

MODULES = sorted(m.name for m in pkgutil.walk_packages(quadsmc.__path__, "quadsmc."))
OPTIONS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def test_every_module_is_listed():
    assert {"quadsmc.simulation.loop", "quadsmc.model.plant", "quadsmc.controllers.nn_fismc"} <= set(MODULES)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder()
    runner = doctest.DocTestRunner(optionflags=OPTIONS)
    tests = [t for t in finder.find(module, name) if t.examples]
    for test in tests:
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} docstring example(s) failed in {name}"


@pytest.mark.skipif(not README.exists(), reason="README.md is not beside the tests")
def test_readme_examples():
    """The front page's controller written from scratch flies as printed."""
    result = doctest.testfile(str(README), module_relative=False, optionflags=OPTIONS)
    assert result.attempted >= 5 and result.failed == 0


@pytest.mark.skipif(not README.exists(), reason="README.md is not beside the tests")
def test_readme_is_a_front_page():
    """At most 150 lines, the two quickstart commands as CI runs the second, and a controller
    from scratch in at most 20 doctest lines."""
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 150
    assert "```bash\npip install . && quadsmc paper\npip install \".[test]\" && pytest\n```" in text
    example = [line for line in text.splitlines() if line.startswith((">>> ", "... "))]
    assert example and any("VehicleController" in line for line in example)
    block = text[text.index("```python"):]
    block = block[:block.index("\n```", 1)]
    assert len([line for line in block.splitlines()[1:] if line.strip()]) <= 20
