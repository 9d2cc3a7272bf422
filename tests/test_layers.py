"""The folder layout is the import graph: forward <- datasets <- calib <- reports, bench <- cli.

Each subpackage may import only the layers below it. Imports are read from the
source files (relative ones resolved against the installed names), so an import
inside a function counts too; the physics layer's stronger contract, numpy and
scipy alone, is checked in a fresh interpreter in tests/forward.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {
    "forward": "forward",
    "datasets": "datasets",
    "calib": "calib",
    "reports": "reports",
    "bench": "bench",
    "cli": "cli",
}
# the top-level modules of src/evertcal: boundary utilities every layer may use
# (atomic: file writes; jsonout: strict JSON; sampling: the sampler's defaults, shared by
# the library and the command line), and the public helpers on top (testing builds runs,
# so it sits above calib)
UTILITIES = {"atomic", "jsonout", "sampling", "__init__", "__version__"}
ALLOWED = {
    "forward": set(),
    "datasets": {"forward"},
    "calib": {"forward", "datasets"},
    "reports": {"forward", "datasets", "calib"},
    "bench": {"forward", "datasets", "calib", "reports", "testing"},
    "cli": {"forward", "datasets", "calib", "reports", "bench", "testing"},
    "testing": {"forward", "datasets", "calib"},
    "__main__": {"cli"},  # python -m evertcal: the command line
}


def _targets(path: Path, package: str) -> set[str]:
    """The evertcal layers a source file imports (first component below ``evertcal``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    module = path.stem if package == "" else package
    out = set()
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                # relative: from the file's package, up level - 1 packages
                base = ["evertcal", *([package] if package else [])]
                base = base[: len(base) - (node.level - 1)]
                full = ".".join([*base, *([node.module] if node.module else [])])
                if node.module is None:  # from .. import x
                    names = [f"{full}.{a.name}" for a in node.names]
                else:
                    names = [full]
            else:
                names = [node.module or ""]
        for name in names:
            parts = name.split(".")
            if parts[0] == "evertcal" and len(parts) > 1:
                out.add(parts[1])
    out.discard(module)
    return out


def _files():
    for layer, folder in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            yield layer, path
    for path in sorted((ROOT / "src" / "evertcal").glob("*.py")):
        yield path.stem, path


@pytest.mark.parametrize(("layer", "path"), list(_files()), ids=lambda v: str(v))
def test_each_file_imports_only_the_layers_below_it(layer, path):
    if layer in UTILITIES:
        allowed = set()
        package = ""
    else:
        allowed = ALLOWED[layer]
        package = layer if layer in FOLDERS else ""
    got = _targets(path, package) - UTILITIES
    if layer in UTILITIES:
        got -= UTILITIES
    assert got <= allowed, f"{path.relative_to(ROOT)} imports {sorted(got - allowed)}"


def test_the_check_sees_a_forbidden_import(tmp_path):
    bad = tmp_path / "x.py"
    bad.write_text("from ..calib import fit\nimport evertcal.reports.html\n")
    assert _targets(bad, "datasets") == {"calib", "reports"}


# Modules whose physics must stay apart from the model's: they import no evertcal module
# but each other (the misspecified worlds; a test in tests/datasets also loads them with
# the forward and calibration layers made unimportable).
STANDALONE = {"world_beam", "worlds"}


@pytest.mark.parametrize("name", sorted(STANDALONE))
def test_the_worlds_import_no_evertcal_layer(name):
    path = ROOT / "datasets" / f"{name}.py"
    got = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.level:
            # from . import x / from .x import y: only the sibling modules of STANDALONE
            names = [node.module] if node.module else [a.name for a in node.names]
            got |= {"." * node.level + n for n in names}
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("evertcal"):
            got.add(node.module)
        elif isinstance(node, ast.Import):
            got |= {a.name for a in node.names if a.name.startswith("evertcal")}
    assert got <= {f".{m}" for m in STANDALONE}, f"{path.name} imports {sorted(got)}"
