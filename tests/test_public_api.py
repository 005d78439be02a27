"""The public face: ``import vrtcosim`` gives the names a script needs, lazily; one base class for every error."""
import importlib
import inspect
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import pytest

import vrtcosim

ROOT = Path(__file__).resolve().parent.parent
HEAVY = ("scipy", "matplotlib", "dask", "distributed", "control")

MODULES_AFTER = """
import io, contextlib, sys
argv = {argv!r}
if argv is not None:
    from vrtcosim.cli import main
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            main(argv)
        except SystemExit:
            pass
else:
    import vrtcosim
print(" ".join(sorted({{m.split(".")[0] for m in sys.modules}})))
"""


def _top_modules(argv):
    r = subprocess.run([sys.executable, "-c", MODULES_AFTER.format(argv=argv)], capture_output=True, text=True,
                       cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return set(r.stdout.split())


def test_import_vrtcosim_loads_nothing_heavy():
    mods = _top_modules(None)
    assert not mods & {*HEAVY, "numpy", "fmpy", "lxml"}, mods
    loaded = subprocess.run([sys.executable, "-c", "import sys, vrtcosim; print(sorted(m for m in sys.modules "
                             "if m.startswith('vrtcosim')))"], capture_output=True, text=True).stdout
    assert loaded.strip() == "['vrtcosim', 'vrtcosim._compat', 'vrtcosim.errors']", loaded


@pytest.mark.parametrize("argv", [["--help"], ["run", "--help"]])
def test_the_console_scripts_help_imports_no_heavy_package(argv):
    mods = _top_modules(argv)
    assert not mods & set(HEAVY), sorted(mods & set(HEAVY))
    assert "vrtcosim" in mods  # the probe ran the CLI


def test_every_public_name_resolves_and_is_listed():
    for name in vrtcosim.__all__:
        assert getattr(vrtcosim, name) is not None, name
    assert set(vrtcosim.__all__) <= set(dir(vrtcosim))
    assert vrtcosim.simulate.__module__ == "vrtcosim.engine.execution"
    assert vrtcosim.build_fmus.__name__ == "build_all"
    assert set(vrtcosim._PUBLIC) | {"__version__", "VrtcosimError"} == set(vrtcosim.__all__)
    with pytest.raises(AttributeError, match="no attribute 'nonexistent'"):
        vrtcosim.nonexistent  # noqa: B018


def _all_modules():
    names = []
    for pkg in (vrtcosim,):
        for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            if m.name.endswith("__main__") or m.name == "vrtcosim.fmu_build.fmu_prelude":
                continue
            names.append(m.name)
    return names


def test_every_error_class_of_the_project_derives_from_the_base():
    """Walks every module: an error class added later without the base fails here.

    Interruptions (Ctrl-C, SIGTERM: ``KeyboardInterrupt`` subclasses) are not errors and stay out of
    ``except Exception``; they are not counted.
    """
    found = []
    for name in _all_modules():
        mod = importlib.import_module(name)
        for _, cls in inspect.getmembers(mod, inspect.isclass):
            if issubclass(cls, Exception) and cls.__module__ == name:
                found.append(cls)
    assert len(found) >= 15, [c.__name__ for c in found]
    bad = [f"{c.__module__}.{c.__name__}" for c in found if not issubclass(c, vrtcosim.VrtcosimError)]
    assert not bad, f"errors without vrtcosim.VrtcosimError as a base: {bad}"


def test_errors_keep_their_builtin_bases_and_one_clause_catches_them():
    from vrtcosim.hil.transport import LinkError
    from vrtcosim.system import SystemError_

    assert issubclass(vrtcosim.DesignError, ValueError) and issubclass(LinkError, ConnectionError)
    assert SystemError_ is vrtcosim.SystemDefinitionError
    with pytest.raises(vrtcosim.VrtcosimError, match="wind_speed"):
        vrtcosim.Design(wind_speed=float("nan")).check()


def test_the_readme_python_example_uses_only_public_names():
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    assert blocks
    for code in blocks:
        imports = re.findall(r"^\s*(?:from|import) ([\w.]+)", code, re.M)
        assert imports and set(imports) == {"vrtcosim"}, imports
        used = set(re.findall(r"\bvc\.(\w+)", code))
        assert used and used <= set(vrtcosim.__all__), used - set(vrtcosim.__all__)


def test_a_runs_sidecar_records_cpu_and_blas_kernel(built_fmus, tmp_path):
    import json

    fmu_dir = next(iter(built_fmus.values())).parent
    out = tmp_path / "r.csv"
    res = vrtcosim.simulate(vrtcosim.default_system(fmu_dir), stop=0.05, step=0.01, output=out)
    assert isinstance(res, vrtcosim.Result) and res.variables and res.dtype.names[0] == "time"
    side = json.loads(out.with_name("r.csv.json").read_text())
    plat = side["platform"]
    assert plat["cpu"] and plat["machine"] and plat["numpy"]
    assert set(plat["blas"]) == {"library", "version", "kernel"}
    try:
        import threadpoolctl  # noqa: F401
    except ImportError:
        assert plat["blas"]["kernel"] == "unknown"
    else:
        assert plat["blas"]["kernel"] not in ("", None, "unknown")
