"""No module of ``master/`` imports another module's private name (``_x``), nor reaches one as an attribute.

A name another module needs is public in its own module (and re-exported explicitly where its
package's ``__init__`` lists it); the check walks every import (module level and in functions) and
every ``name._x`` where ``name`` was imported from the project.  A package's ``__init__`` may import
its own private submodules (``from vrtcosim import _compat``).
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MASTER = ROOT / "master"


def _package_of(path: Path) -> str:
    """The dotted package an ``__init__.py`` is (``vrtcosim``, ``vrtcosim.cli``); '' for another module."""
    if path.name != "__init__.py":
        return ""
    rel = path.parent.relative_to(MASTER)
    return ".".join(("vrtcosim",) + rel.parts)


def _private_imports(path: Path):
    tree = ast.parse(path.read_text(), str(path))
    own = _package_of(path)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and (node.module.startswith("vrtcosim") or node.level):
            for alias in node.names:
                if node.module == own and (MASTER.joinpath(*own.split(".")[1:], alias.name + ".py")).is_file():
                    continue  # a package's own private submodule
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    yield f"{path.relative_to(ROOT)}:{node.lineno}: {alias.name} from {node.module or '.'}"
        elif isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            base = node.value
            if isinstance(base, ast.Name) and base.id in _module_aliases(tree):
                yield f"{path.relative_to(ROOT)}:{node.lineno}: {base.id}.{node.attr}"


def _module_aliases(tree) -> set:
    """Names bound to something of the project's (a module, a class, a function) by ``import vrtcosim.x as y``
    or ``from vrtcosim.x import y``."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.asname or a.name for a in node.names if a.name.startswith("vrtcosim")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("vrtcosim"):
            out |= {a.asname or a.name for a in node.names}
    return out


def test_no_private_name_is_imported_across_modules():
    files = sorted(MASTER.rglob("*.py"))
    assert len(files) > 80 and any(f.parent.name == "cli" for f in files)  # the whole of master/
    found = [hit for f in files for hit in _private_imports(f)]
    assert not found, "private names used across modules:\n" + "\n".join(found)


def test_the_check_finds_a_private_import(tmp_path):
    f = ROOT / "master" / "design" / "_probe_privacy.py"
    try:
        f.write_text("from vrtcosim.design.quantities import _q\nimport vrtcosim.files as vf\nvf._x\n"
                     "from vrtcosim.experiments import explore as ex\nex._y\nfrom vrtcosim import _compat\n")
        hits = list(_private_imports(f))
    finally:
        f.unlink()
    assert len(hits) == 4, hits
    assert "_q from vrtcosim.design.quantities" in hits[0] and "vf._x" in hits[2] and "ex._y" in hits[3]
    assert "_compat from vrtcosim" in hits[1]  # only the package itself may import its private submodule
