"""No module imports another module's private name (``_x``) in the packages whose modules are modules.

A name another module needs is public in its own module (and re-exported explicitly where its
package's ``__init__`` lists it); the check walks every import (module level and in functions).
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: the packages this holds for (the others follow as their modules are reworked)
PACKAGES = ("design", "units", "fmu_build", "ssp", "archive", "files")


def _private_imports(path: Path):
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and (node.module.startswith("vrtcosim") or node.level):
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    yield f"{path.relative_to(ROOT)}:{node.lineno}: {alias.name} from {node.module or '.'}"
        elif isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            base = node.value
            if isinstance(base, ast.Name) and base.id in _module_aliases(tree):
                yield f"{path.relative_to(ROOT)}:{node.lineno}: {base.id}.{node.attr}"


def _module_aliases(tree) -> set:
    """Names bound to one of the project's modules by ``import vrtcosim.x as y`` / ``from vrtcosim import x``."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.asname or a.name for a in node.names if a.name.startswith("vrtcosim")}
    return out


def test_no_private_name_is_imported_across_modules():
    found = [hit for pkg in PACKAGES for f in sorted((ROOT / "master" / pkg).rglob("*.py"))
             for hit in _private_imports(f)]
    assert not found, "private names used across modules:\n" + "\n".join(found)


def test_the_check_finds_a_private_import(tmp_path):
    f = ROOT / "master" / "design" / "_probe_privacy.py"
    try:
        f.write_text("from vrtcosim.design.quantities import _q\nimport vrtcosim.files as vf\nvf._x\n")
        hits = list(_private_imports(f))
    finally:
        f.unlink()
    assert len(hits) == 2 and "_q from vrtcosim.design.quantities" in hits[0] and "vf._x" in hits[1]
