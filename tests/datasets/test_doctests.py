"""The Examples sections of the datasets modules run and give what they show."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "schema",
    "loader",
    "intervals",
    "seed",
    "synthetic",
    "sweep_sim",
    "bundled",
    "errors",
]


@pytest.mark.parametrize("name", MODULES)
def test_doctests(name):
    module = importlib.import_module(f"evertcal.datasets.{name}")
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0


@pytest.mark.parametrize("name", MODULES)
def test_module_has_docstring_and_all(name):
    module = importlib.import_module(f"evertcal.datasets.{name}")
    assert module.__doc__ and module.__doc__.strip()
    for public in module.__all__:
        obj = getattr(module, public)
        if callable(obj):
            assert obj.__doc__, f"{name}.{public} has no docstring"


def test_datasets_imports_only_its_allowed_dependencies():
    # forward <- datasets <- calib: numpy, scipy, pandas, xarray, pint and evertcal.forward only
    # (checked on the source, so imports inside functions count too)
    import ast
    import sys
    from pathlib import Path

    import evertcal.datasets

    allowed = {"numpy", "scipy", "pandas", "xarray", "pint"} | set(sys.stdlib_module_names)
    for path in Path(evertcal.datasets.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            else:
                continue
            for name in names:
                ok = name.split(".")[0] in allowed or name.startswith("evertcal.forward")
                assert ok, f"{path.name} imports {name}"
