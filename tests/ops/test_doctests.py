"""The examples in the ops docstrings run and print what they say (shapes and small numeric cases)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest
import torch

import dofnerf.ops

#: Every module of dofnerf.ops: each must carry at least one docstring example.
OPS_MODULES = sorted(m.name for m in pkgutil.iter_modules(dofnerf.ops.__path__))


@pytest.mark.parametrize("name", OPS_MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(f"dofnerf.ops.{name}")
    result = doctest.testmod(module, extraglobs={"torch": torch}, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"dofnerf.ops.{name} has no docstring example"
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples of dofnerf.ops.{name} failed"
