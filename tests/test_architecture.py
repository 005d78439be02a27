"""The architecture as docs/architecture.md states it: the import table, lazy imports, old import paths."""
import ast
import importlib
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOC = (ROOT / "docs" / "architecture.md").read_text()


def _between(tag: str) -> str:
    m = re.search(rf"<!-- {tag}: begin -->(.*?)<!-- {tag}: end -->", DOC, re.S)
    assert m, f"docs/architecture.md has no {tag} block"
    return m.group(1)


def import_table():
    rows = {}
    for line in _between("import-table").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 2 or cells[0] in ("package", "") or set(cells[0]) <= {"-"}:
            continue
        rows[cells[0]] = set() if cells[1] in ("—", "-", "") else {x.strip() for x in cells[1].split(",")}
    return rows


LAZY_OK = {x.strip() for x in _between("lazy-imports").replace("\n", " ").split(",") if x.strip()}
LAZY_EXEMPT = {x.strip() for x in _between("lazy-exempt").replace("\n", " ").split(",") if x.strip()}
ROOT_MODULES = {"__init__", "__main__", "_compat", "errors"}


def package_of_file(path: Path) -> str:
    rel = path.relative_to(ROOT)
    if rel.parts[0] == "fmus":
        return "fmus"
    parts = rel.parts[1:]
    if len(parts) == 1:
        return "vrtcosim" if Path(parts[0]).stem in ROOT_MODULES else Path(parts[0]).stem
    return parts[0]


def package_of_module(name: str):
    if name.split(".")[0] == "vrtcosim_fmus":
        return "fmus"
    if name == "vrtcosim" or not name.startswith("vrtcosim."):
        return "vrtcosim" if name == "vrtcosim" else None
    second = name.split(".")[1]
    return "vrtcosim" if second in ROOT_MODULES else second


def imports_of(path: Path):
    """(module, line, inside a function?, names) for every import statement of a file."""
    tree = ast.parse(path.read_text(), str(path))
    inside = set()
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            inside.update(id(n) for n in ast.walk(fn) if isinstance(n, (ast.Import, ast.ImportFrom)))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, node.lineno, id(node) in inside, ()
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: inside the same package (fmus' own copies use them)
                yield "." * node.level + (node.module or ""), node.lineno, id(node) in inside, ()
            else:
                yield node.module, node.lineno, id(node) in inside, tuple(a.name for a in node.names)


SOURCES = sorted(list((ROOT / "master").rglob("*.py")) + list((ROOT / "fmus").rglob("*.py")))


def test_the_table_names_every_package_there_is():
    table = import_table()
    pkgs = {p.name for p in (ROOT / "master").iterdir() if (p / "__init__.py").is_file()}
    assert pkgs | {"fmus", "vrtcosim"} == set(table), "docs/architecture.md's import table and master/ differ"
    flat = [p.name for p in (ROOT / "master").glob("*.py") if p.stem not in ROOT_MODULES]
    assert not flat, f"modules outside the role packages: {flat}"
    for pkg in pkgs:
        assert f"`vrtcosim.{pkg}`" in DOC, f"docs/architecture.md does not describe vrtcosim.{pkg}"


def test_every_import_is_allowed_by_the_table():
    table = import_table()
    bad = []
    for path in SOURCES:
        src = package_of_file(path)
        for mod, line, lazy, names in imports_of(path):
            where = f"{path.relative_to(ROOT)}:{line}"
            if mod.startswith("."):
                if src != "fmus":
                    bad.append(f"{where}: relative import {mod!r} (use absolute vrtcosim.* imports)")
                continue
            dst = package_of_module(mod)
            if dst is not None and dst != src:
                everywhere = dst == "vrtcosim" and (names == ("__version__",) or mod == "vrtcosim.errors")
                if not everywhere and dst not in table[src]:
                    bad.append(f"{where}: {src} imports {mod} ({dst} is not in its row)")
            exempt = str(path.relative_to(ROOT)) in LAZY_EXEMPT
            if lazy and src != "cli" and not exempt and mod.split(".")[0] not in LAZY_OK:
                bad.append(f"{where}: import of {mod} inside a function (outside cli/: only the optional packages listed)")
    assert not bad, "\n".join(bad)


def test_the_checker_sees_a_forbidden_import(tmp_path):
    """The walk above is not vacuous: an engine module importing the CLI, lazily, is caught."""
    f = ROOT / "master" / "engine" / "execution.py"
    found = [(m, lazy) for m, _, lazy, _ in imports_of(f)]
    assert ("vrtcosim.units.api", False) in found
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    from vrtcosim.cli import main\n")
    (m, _, lazy, _), = imports_of(probe)
    assert package_of_module(m) == "cli" and lazy and "cli" not in import_table()["engine"]


OLD_PATHS = re.findall(r"^\| `(vrtcosim\.[a-z_.]+)` \| `(vrtcosim\.[a-z_.]+)` \|$", DOC, re.M)


def test_old_import_paths_documented_and_working_with_a_warning():
    import subprocess

    from vrtcosim import _compat

    assert dict(OLD_PATHS) == _compat.ALIASES
    for old, new in OLD_PATHS:
        code = (f"import warnings, importlib\nwarnings.simplefilter('error')\n"
                f"try:\n    importlib.import_module({old!r})\nexcept DeprecationWarning as w:\n    print(w)\n")
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        assert f"{old} is deprecated" in r.stdout and f"import {new}" in r.stdout and "0.3" in r.stdout, r.stdout
    with pytest.warns(DeprecationWarning):
        sys.modules.pop("vrtcosim.peers", None)
        importlib.import_module("vrtcosim.peers")
    assert importlib.import_module("vrtcosim.peers") is importlib.import_module("vrtcosim.interop.peers")


def test_readme_and_docs_use_no_deprecated_path():
    from vrtcosim import _compat

    pat = re.compile(r"\b(" + "|".join(re.escape(k) for k in sorted(_compat.ALIASES, key=len, reverse=True))
                     + r")(?![\w])")
    found = []
    for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        text = p.read_text()
        if p.name == "architecture.md":  # the table of old paths itself
            text = re.sub(r"^\| `vrtcosim\.[a-z_.]+` \| `vrtcosim\.[a-z_.]+` \|$", "", text, flags=re.M)
        found += [f"{p.relative_to(ROOT)}:{text[:m.start()].count(chr(10)) + 1}: {m.group(1)}" for m in pat.finditer(text)]
    assert not found, found


@pytest.mark.parametrize("statement", sorted(set(re.findall(
    r"^\s*(from vrtcosim[\w.]* import [\w, ]+|import vrtcosim[\w.]*)", "\n".join(
        p.read_text() for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]), re.M))))
def test_every_import_shown_in_readme_and_docs_works(statement):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        exec(statement, {})


def test_docstrings_are_short_and_name_no_issue():
    long, issues = [], []
    for path in SOURCES:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef)):
                doc = ast.get_docstring(node, clean=False)
                if doc and len(doc.strip().splitlines()) > 15:
                    long.append(f"{path.relative_to(ROOT)}:{getattr(node, 'name', '<module>')} "
                                f"({len(doc.splitlines())} lines)")
        if re.search(r"\bissue\s+#?\d+", path.read_text(), re.I):
            issues.append(str(path.relative_to(ROOT)))
    assert not issues, f"references to issue numbers: {issues}"
    assert not long, "docstrings over 15 lines (derivations belong in fmus/<unit>/README.md, the rest in docs/internals.md): " + ", ".join(long)


def test_no_module_over_900_lines_and_no_class_over_400_in_master():
    """A reader can follow each: what grows past this is split by role (docs/architecture.md)."""
    big = []
    for path in sorted((ROOT / "master").rglob("*.py")):
        text = path.read_text()
        if len(text.splitlines()) > 900:
            big.append(f"{path.relative_to(ROOT)}: {len(text.splitlines())} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.ClassDef) and node.end_lineno - node.lineno + 1 > 400:
                big.append(f"{path.relative_to(ROOT)}:{node.name}: {node.end_lineno - node.lineno + 1} lines")
    assert not big, big
