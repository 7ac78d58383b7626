"""The examples in the evaluation modules' docstrings run and give what they show."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "treeskel.evaluate",
    "treeskel.evaluate.graphs",
    "treeskel.evaluate.points",
    "treeskel.evaluate.skeleton",
    "treeskel.evaluate.report",
    "treeskel.evaluate.loading",
    "treeskel.evaluate.params",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
    assert result.attempted > 0
