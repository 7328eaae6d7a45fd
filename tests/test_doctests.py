"""The docstring examples of every module run, against the installed package.

Collected this way (rather than with ``--doctest-modules`` on the source tree) so that the
suite tests the same ``quadsmc`` that ``pip install .`` installed, and never imports a second
copy of it from the working tree.
"""

import doctest
import importlib
import pkgutil

import pytest

import quadsmc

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
