"""The examples in the learning core's docstrings run and print what they say."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import richpref.learning

MODULES = sorted(
    f"richpref.learning.{info.name}" for info in pkgutil.iter_modules(richpref.learning.__path__)
)


@pytest.mark.parametrize("name", MODULES)
def test_doctests(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"


def test_every_public_objective_has_an_example():
    from richpref.learning import ACQUISITIONS

    finder = doctest.DocTestFinder(recurse=False)
    for name, cls in ACQUISITIONS.items():
        examples = sum(len(test.examples) for test in finder.find(cls))
        assert examples >= 2, f"{name} ({cls.__name__}) has no runnable example"
