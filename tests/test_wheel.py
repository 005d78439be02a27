"""The installed product: a wheel, installed into a fresh venv, run from a folder outside the checkout.

An editable install sees every file of the tree; a wheel holds only what packaging declares.  This
builds the wheel, checks that it holds every module under master/ and fmus/ and the files the build
reads, installs it (``--no-deps``: the dependencies come from the test's environment through
``--system-site-packages``) and runs the main commands from a temporary folder.  A full install
from an index with its dependencies is a manual check (docs/architecture.md, "Releasing").
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = {"master": "vrtcosim", "fmus": "vrtcosim_fmus"}


def _run(cmd, cwd, timeout=300, env=None):
    r = subprocess.run([str(c) for c in cmd], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                       env={**os.environ, **(env or {})})
    assert r.returncode == 0, f"{' '.join(map(str, cmd))} -> {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    try:
        import setuptools
    except ImportError:  # pragma: no cover
        pytest.skip("setuptools is not installed")
    if int(setuptools.__version__.split(".")[0]) < 77:
        pytest.skip(f"setuptools {setuptools.__version__} < 77 cannot build this project without isolation "
                    "(the dev extra installs a newer one)")
    # from a copy of the sources: setuptools keeps build/lib in the tree it builds, which would carry a
    # module removed since into the next wheel
    import shutil

    src = out / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".git", "build", "dist", ".venv", "results", "*.egg-info",
                                                              "__pycache__", ".pytest_cache"))
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", out, src],
         cwd=out)
    (whl,) = out.glob("vrtcosim-*.whl")
    return whl


def expected_members():
    """Every module and package-data file the wheel must hold, from the source folders."""
    want = set()
    for folder, pkg in PACKAGES.items():
        for f in (ROOT / folder).rglob("*"):
            if "__pycache__" in f.parts or not f.is_file():
                continue
            rel = f.relative_to(ROOT / folder)
            if f.suffix == ".py" or f.name == "README.md":
                want.add(f"{pkg}/{rel.as_posix()}")
    return want


def test_the_wheel_holds_every_module_and_data_file(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    want = expected_members()
    assert want and not want - names, f"missing from the wheel: {sorted(want - names)}"
    extra = {n for n in names if not n.startswith("vrtcosim-")} - want
    assert not extra, f"unexpected files in the wheel: {sorted(extra)}"
    assert "vrtcosim/archive/__init__.py" in names and "vrtcosim_fmus/thruster/README.md" in names
    meta = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith("/METADATA"))).decode()
    for line in ("Version: 0.2.0", "License-Expression: MIT", "Requires-Python: >=3.10",
                 "Classifier: Programming Language :: Python :: 3.13"):
        assert line in meta, line
    assert any(n.endswith("/licenses/LICENSE") for n in names)


def test_twine_finds_the_wheels_metadata_fit_for_an_index(wheel):
    try:
        import twine  # noqa: F401
    except ImportError:
        pytest.skip("twine is not installed (it is in the dev extra)")
    r = _run([sys.executable, "-m", "twine", "check", "--strict", wheel], cwd=wheel.parent)
    assert "PASSED" in r.stdout, r.stdout


@pytest.fixture(scope="module")
def venv(wheel, tmp_path_factory) -> Path:
    v = tmp_path_factory.mktemp("venv") / "v"
    _run([sys.executable, "-m", "venv", "--system-site-packages", v], cwd=v.parent)
    py = v / "bin" / "python"
    _run([py, "-m", "pip", "install", "-q", "--no-deps", "--no-index", wheel], cwd=v.parent)
    return v


@pytest.mark.slow
def test_the_installed_wheel_builds_runs_exports_and_reproduces(venv, built_fmus, tmp_path):
    py, exe = venv / "bin" / "python", venv / "bin" / "vrtcosim"
    work = tmp_path / "user"
    work.mkdir()
    where = _run([py, "-c", "import vrtcosim, vrtcosim_fmus; print(vrtcosim.__file__); print(vrtcosim_fmus.__file__)"],
                 cwd=work).stdout.split()
    assert all(Path(w).resolve().is_relative_to(venv.resolve()) for w in where), where
    _run([exe, "build", "--out", "fmus"], cwd=work, timeout=600)
    _run([exe, "run", "--stop", "5", "--fmu-dir", "fmus", "--out", "run.csv"], cwd=work)
    assert len((work / "run.csv").read_text().splitlines()) > 10
    assert json.loads((work / "run.csv.json").read_text())["outcome"] == "completed"
    _run([exe, "export-ssp", "--fmu-dir", "fmus", "--out", "system.ssp"], cwd=work)
    assert zipfile.ZipFile(work / "system.ssp").namelist()
    _run([exe, "reproduce", "--quick", "--workers", "2", "--fmu-dir", "fmus", "--out", "results"], cwd=work,
         timeout=600)
    assert json.loads((work / "results" / "claims.json").read_text())["scoreboard"]
    # the FMUs a wheel install builds are those of the editable install, documentation included
    for unit, ref in built_fmus.items():
        ours = work / "fmus" / ref.name
        za, zb = zipfile.ZipFile(ours), zipfile.ZipFile(ref)
        assert sorted(za.namelist()) == sorted(zb.namelist()), unit
        ia, ib = (json.loads(z.read("resources/vrtcosim_build.json")) for z in (za, zb))
        assert ia["source_sha256"] == ib["source_sha256"], unit
        md = [z.read("modelDescription.xml").decode() for z in (za, zb)]
        # apart from the build's date and the GUID pythonfmu draws for every build (uuid1)
        strip = [re.sub(r'(generationDateAndTime|guid)="[^"]*"', "", m) for m in md]
        assert strip[0] == strip[1], unit
        docs = [z.read("documentation/index.html") for z in (za, zb)]
        assert docs[0] == docs[1] and b"README" in docs[0], unit


def test_the_wheel_imports_on_another_python_minor(wheel, tmp_path):
    """The other-minor interpreter .ci/run makes (fmpy and numpy only): the wheel imports and its CLI helps."""
    other = os.environ.get("VRTCOSIM_OTHER_PYTHON")
    if not other:
        pytest.skip("VRTCOSIM_OTHER_PYTHON not set (.ci/run sets it when it can make a venv of another Python minor)")
    target = tmp_path / "site"
    _run([other, "-m", "pip", "install", "-q", "--no-deps", "--no-index", "--target", target, wheel], cwd=tmp_path)
    env = {"PYTHONPATH": str(target)}
    r = _run([other, "-c", "import sys, vrtcosim; print(vrtcosim.__version__, len(vrtcosim.__all__), "
                           "vrtcosim.__file__, sys.version_info.minor)"], cwd=tmp_path, env=env)
    version, n, path, minor = r.stdout.split()
    assert version == "0.2.0" and int(n) >= 10 and Path(path).is_relative_to(target)
    assert int(minor) != sys.version_info.minor
    assert "reproduce" in _run([other, "-m", "vrtcosim", "--help"], cwd=tmp_path, env=env).stdout
