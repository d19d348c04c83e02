"""The examples in the package's docstrings run (what ``pytest --doctest-modules`` does,
here per module so that a module whose examples fail is named)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import maglev_control

MODULES = sorted(["maglev_control"] + [
    m.name for m in pkgutil.walk_packages(maglev_control.__path__, "maglev_control.")])
FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _examples(module) -> list[doctest.DocTest]:
    finder = doctest.DocTestFinder(exclude_empty=True)
    return [t for t in finder.find(module, module.__name__) if t.examples]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    module = importlib.import_module(name)
    runner = doctest.DocTestRunner(optionflags=FLAGS)
    for test in _examples(module):
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples in {name} failed"


def test_there_are_examples_to_run():
    """Not vacuous: the public API carries examples (get_controller, Eq. 12, ...)."""
    found = {n: sum(len(t.examples) for t in _examples(importlib.import_module(n)))
             for n in MODULES}
    assert sum(found.values()) >= 5, found
    assert found["maglev_control.controllers._registry"] >= 1
    assert found["maglev_control.controllers._base"] >= 1
