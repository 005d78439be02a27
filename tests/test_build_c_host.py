"""The build's C-host step: the DT_AUXILIARY edit, the entry's prelude, what the FMU declares, and
Python hosts unchanged (fmpy results bit-identical to FMUs built without the step)."""
from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from vrtcosim.fmu_build import pythonfmu_patch as pp
from vrtcosim.fmu_build.build import build_info, build_unit, validate_fmu

UNITS = ("thruster", "vehicle", "controller", "ocean")


def binary(fmu: Path) -> bytes:
    with zipfile.ZipFile(fmu) as z:
        return z.read(f"binaries/linux64/{fmu.stem}.so")


@pytest.fixture(scope="module")
def plain_fmus(tmp_path_factory):
    """The four FMUs as built before the C-host step (no DT_AUXILIARY, no prelude)."""
    out = tmp_path_factory.mktemp("plain")
    return {u: build_unit(u, out, libpython=None) for u in UNITS}


@pytest.fixture(scope="module")
def missing_lib_fmus(tmp_path_factory):
    """The four FMUs with a DT_AUXILIARY naming a library that exists nowhere."""
    out = tmp_path_factory.mktemp("py399")
    return {u: build_unit(u, out, libpython="libpython3.99.so.1.0") for u in UNITS}


# ---------------------------------------------------------------------- the ELF edit
def test_the_edit_retags_the_soname_and_verifies(plain_fmus):
    before = binary(plain_fmus["ocean"])  # exit-crash patch only
    assert pp.auxiliary_of(before) is None and b"libpythonfmu-export.so\0" in before
    name = pp.default_libpython()
    after = pp.add_auxiliary(before, name)
    assert pp.auxiliary_of(after) == name and len(after) == len(before)
    assert pp.verify_auxiliary(before, after, name) == []
    assert pp.add_auxiliary(after, name) == after  # idempotent
    with pytest.raises(ValueError, match="already has DT_AUXILIARY"):
        pp.add_auxiliary(after, "libpython3.12.so.1.0")


def test_the_verification_fails_on_what_it_checks(plain_fmus, tmp_path):
    before = binary(plain_fmus["ocean"])
    name = pp.default_libpython()
    after = pp.add_auxiliary(before, name)
    stray = bytearray(after)
    stray[0x100] ^= 0xFF  # a byte outside the entry and the string
    assert any("changed outside" in p for p in pp.verify_auxiliary(before, bytes(stray), name))
    assert any("DT_AUXILIARY is" in p for p in pp.verify_auxiliary(before, after, "libpython3.12.so.1.0"))
    assert any("DT_SONAME still present" in p for p in pp.verify_auxiliary(before, before, name))
    # exports checked against a library's definitions: against itself every export collides
    lib = tmp_path / "self.so"
    lib.write_bytes(before)
    assert any("exports" in p for p in pp.verify_auxiliary(before, after, name, libpython=str(lib)))


def test_the_edit_refuses_names_and_shared_string_bytes(plain_fmus):
    before = binary(plain_fmus["ocean"])
    for bad in ("libfoo.so", "libpython3.so", "libpython3.11.so.1.0 ", "../libpython3.11.so", "libpython2.7.so.1.0"):
        with pytest.raises(ValueError, match="not a CPython 3 shared library name"):
            pp.add_auxiliary(before, bad)
    for good in ("libpython3.11.so.1.0", "libpython3.13t.so.1.0", "libpython3.12.so", "libpython3.8d.so.1.0"):
        assert pp.check_libpython_name(good) == good
    # a DT_NEEDED pointing into the soname's bytes: overwriting them would rename that dependency
    e = pp._Elf(before)
    so = next(v for _, t, v in e.dyn if t == pp.DT_SONAME)
    needed = next(o for o, t, _ in e.dyn if t == pp.DT_NEEDED)
    shared = bytearray(before)
    struct.pack_into("<qQ", shared, needed, pp.DT_NEEDED, so + 3)
    with pytest.raises(ValueError, match="also used by"):
        pp.add_auxiliary(bytes(shared), pp.default_libpython())


def test_requirements_are_read_from_the_binary(built_fmus):
    req = pp.requirements(binary(built_fmus["vehicle"]))
    assert set(req) == {"GLIBC", "GLIBCXX", "CXXABI"}
    assert req["GLIBC"].startswith("GLIBC_2.") and req["GLIBCXX"].startswith("GLIBCXX_3.4")


# ---------------------------------------------------------------------- what the FMU declares
@pytest.mark.parametrize("unit", UNITS)
def test_the_fmu_declares_what_a_target_needs(unit, built_fmus):
    fmu = built_fmus[unit]
    name = pp.default_libpython()
    with zipfile.ZipFile(fmu) as z:
        names = set(z.namelist())
        deps = z.read("documentation/externalDependencies.txt").decode()
        index = z.read("documentation/index.html").decode()
        md = z.read("modelDescription.xml").decode()
        png = z.read("model.png")
    assert not any(n.startswith("binaries/win64") for n in names)
    assert {"documentation/licenses/license.txt", "documentation/licenses/vrtcosim-MIT.txt",
            "documentation/licenses/pythonfmu-LICENSE.txt"} <= names
    req = pp.requirements(binary(fmu))
    assert f"glibc >= {req['GLIBC'][6:]}" in deps and req["GLIBCXX"] in deps and name in deps
    assert "numpy" in deps and "PYTHONHOME=<prefix>" in deps and "LD_LIBRARY_PATH=<prefix>/lib" in deps
    from vrtcosim.fmu_build.build import slave_class

    for v in slave_class(unit).SPEC:
        assert f"<td>{v.name}</td>" in index
    readme = Path(__file__).resolve().parents[1] / "fmus" / unit / "README.md"
    if readme.is_file():
        assert "README (fmus/" in index
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert 'generationTool="vrtcosim ' in md and "PythonFMU 0.7.0" in md
    if unit == "thruster":  # the 0/1 and -1/0/+1 outputs
        for out in ("saturated", "direction"):
            assert f'name="{out}"' in md and 'variability="discrete"' in md.split(f'name="{out}"', 1)[1].split(">", 1)[0]
    info = build_info(fmu)
    assert info["libpython"] == name and pp.auxiliary_of(binary(fmu)) == name
    assert validate_fmu(fmu) == []


def test_cli_prints_the_recorded_name_and_refuses_others(tmp_path):
    def cli(*args):
        return subprocess.run([sys.executable, "-c", "import sys; from vrtcosim.cli import main; sys.exit(main())",
                               "build", *args], capture_output=True, text=True, timeout=300)

    bad = cli("--out", str(tmp_path / "bad"), "--libpython", "libfoo.so.1")
    assert bad.returncode != 0 and "libfoo.so.1" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "bad").exists()
    ok = cli("--out", str(tmp_path / "ok"), "--unit", "vehicle", "--libpython", "libpython3.12.so.1.0")
    assert ok.returncode == 0, ok.stderr
    assert "recording libpython libpython3.12.so.1.0" in ok.stdout
    fmu = tmp_path / "ok" / "Vehicle.fmu"
    assert pp.auxiliary_of(binary(fmu)) == "libpython3.12.so.1.0"
    assert "libpython3.12.so.1.0" in zipfile.ZipFile(fmu).read("documentation/externalDependencies.txt").decode()


# ---------------------------------------------------------------------- the prelude
def test_the_prelude_finds_the_running_libpython_or_does_nothing():
    from vrtcosim.fmu_build import fmu_prelude

    flags = sys.getdlopenflags()
    path = fmu_prelude.make_libpython_global()
    assert sys.getdlopenflags() == flags
    import sysconfig

    if sysconfig.get_config_var("Py_ENABLE_SHARED"):
        assert path and Path(path).name.startswith("libpython3.")
    else:
        assert path is None
    # an interpreter linked into its executable (Debian's /usr/bin/python3): nothing to do
    exe = "/usr/bin/python3"
    if Path(exe).exists():
        src = Path(fmu_prelude.__file__).read_text()
        p = subprocess.run([exe, "-c", src + "\nprint(make_libpython_global())"], capture_output=True, text=True,
                           env={"PATH": "/usr/bin:/bin"})
        assert p.returncode == 0 and p.stdout.strip() == "None", p.stdout + p.stderr


def test_an_import_failure_is_one_line():
    from vrtcosim.fmu_build.fmu_prelude import import_failure

    e = ImportError("\nIMPORTANT: PLEASE READ THIS\n...\nOriginal error was: x.so: undefined symbol: PyExc_X\n",
                    name="numpy")
    line = import_failure(e, "Ocean")
    assert "\n" not in line and "cannot import numpy (Original error was: x.so: undefined symbol: PyExc_X)" in line
    assert f"sys.prefix={sys.prefix}" in line and sys.version.split()[0] in line
    assert "libpython could not be made global" not in line


def test_a_failure_to_make_libpython_global_is_named_by_the_import_failure(monkeypatch):
    from vrtcosim.fmu_build import fmu_prelude as P

    monkeypatch.setattr(P, "LIBPYTHON_FAILURE", [])
    P.note_libpython_failure(OSError("libpython3.11.so.1.0: cannot open shared object file"))
    line = P.import_failure(ImportError("undefined symbol: PyExc_X", name="numpy"), "Ocean")
    assert "\n" not in line
    assert line.endswith("(libpython could not be made global: OSError: libpython3.11.so.1.0: cannot open shared "
                         "object file)")


MISSING_SCRIPT = r"""
import sys
from fmpy import simulate_fmu
try:  # fmpy's own logger prints '[STATUS] message'
    simulate_fmu(sys.argv[1], stop_time=0.1, fmi_type="CoSimulation", debug_logging=sys.argv[2] == "1")
except Exception as e:  # noqa: BLE001
    print(f"fmpy: {type(e).__name__}: {e}", file=sys.stderr)
    sys.exit(3)
"""


@pytest.fixture(scope="module")
def missing_module_fmu(built_fmus, tmp_path_factory):
    """The ocean FMU whose entry module also imports a module that exists nowhere."""
    src = built_fmus["ocean"]
    dst = tmp_path_factory.mktemp("missing_module") / src.name
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename.startswith("resources/") and item.filename.endswith("_entry.py"):
                text = data.decode()
                anchor = "try:\n    from "
                assert text.count(anchor) == 1, text
                data = text.replace(anchor, "try:\n    import vrtcosim_no_such_module  # noqa: F401\n    from ").encode()
            zout.writestr(item, data)
    return dst


@pytest.mark.parametrize("logging_on", [True, False], ids=["logging-on", "logging-off"])
def test_fmpy_shows_the_one_line_reason_of_a_missing_module(missing_module_fmu, logging_on):
    """In a fresh process (the FMU shares its module names with the session's ocean FMU)."""
    p = subprocess.run([sys.executable, "-c", MISSING_SCRIPT, str(missing_module_fmu), str(int(logging_on))],
                       capture_output=True, text=True, timeout=120)
    print(p.stdout + p.stderr)
    assert p.returncode == 3, p.stdout + p.stderr
    lines = p.stderr.splitlines()
    ours = [s for s in lines if s.startswith("Ocean FMU: cannot import vrtcosim_no_such_module")]
    assert len(ours) == 1, p.stderr
    assert "(No module named 'vrtcosim_no_such_module')" in ours[0] and "site-packages has vrtcosim_no_such_module" \
        in ours[0]
    assert "fmpy: Exception: Failed to instantiate model" in lines
    # with logging on, pythonfmu's C++ layer logs it as fmi2Fatal after its own line (kept: docs/interop.md)
    logged = p.stdout.splitlines()  # fmpy prints the FMU's log on stdout
    if logging_on:
        assert logged[:2] == ["[FATAL] Fatal py exception encountered: [ctor] findClass", f"ImportError({ours[0]!r})"]
    else:
        assert logged == [] and len(lines) == 2, p.stdout + p.stderr


# ---------------------------------------------------------------------- Python hosts unchanged
FMPY_SCRIPT = r"""
import hashlib, json, sys
from fmpy import simulate_fmu
cases = json.loads(sys.argv[1])
out = {}
for path, start in cases:
    r = simulate_fmu(path, stop_time=0.25, step_size=2.0 ** -9, output_interval=2.0 ** -9, start_values=start,
                     fmi_type="CoSimulation")
    out[path.rsplit("/", 1)[-1]] = [hashlib.sha256(r.tobytes()).hexdigest(), len(r)]
print(json.dumps(out))
"""
STARTS = {"vehicle": {"thrust": 0.8, "current_velocity": 0.1}, "thruster": {"voltage": 3.0},
          "controller": {"position": 0.01, "thrust": 0.2}, "ocean": {}}


def fmpy_hashes(python: str, fmus: dict) -> dict:
    cases = [(str(fmus[u]), STARTS[u]) for u in UNITS]
    p = subprocess.run([python, "-c", FMPY_SCRIPT, json.dumps(cases)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, f"{python}: {p.stderr[-1500:]}"
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_fmpy_results_are_bit_identical_to_fmus_built_without_the_step(built_fmus, plain_fmus, missing_lib_fmus):
    """Fresh processes (the FMUs share module names); the build Python, numpy of this environment."""
    ref = fmpy_hashes(sys.executable, plain_fmus)
    assert ref == fmpy_hashes(sys.executable, built_fmus)
    assert ref == fmpy_hashes(sys.executable, missing_lib_fmus)  # DT_AUXILIARY names a missing library
    assert all(n > 100 for _, n in ref.values())


def test_fmpy_results_bit_identical_on_another_minor(built_fmus, plain_fmus, missing_lib_fmus):
    """VRTCOSIM_OTHER_PYTHON: an interpreter of another minor with fmpy and numpy (.ci/run makes one)."""
    other = os.environ.get("VRTCOSIM_OTHER_PYTHON")
    if not other:
        pytest.skip("VRTCOSIM_OTHER_PYTHON not set (.ci/run sets it when it can make a venv of another Python minor)")
    v = subprocess.run([other, "-c", "import sys, fmpy, numpy; print(sys.version_info.minor)"], capture_output=True,
                       text=True)
    if v.returncode != 0:
        pytest.skip(f"{other} has no fmpy/numpy: {v.stderr.strip()[-200:]}")
    assert int(v.stdout) != sys.version_info.minor, "VRTCOSIM_OTHER_PYTHON is the build's own minor"
    ref = fmpy_hashes(other, plain_fmus)
    assert ref == fmpy_hashes(other, built_fmus)
    assert ref == fmpy_hashes(other, missing_lib_fmus)


def test_the_fmus_own_messages_are_one_line_in_a_declared_category(built_fmus):
    """A bad parameter (fmi2Error) and the discarded steps after it, as fmpy's logger receives them."""
    import fmpy

    fmu = built_fmus["thruster"]
    md = fmpy.read_model_description(str(fmu))
    declared = {c for c in md.logCategories} if md.logCategories else set()
    declared = {getattr(c, "name", c) for c in declared}
    got = []

    def logger(component, instance, status, category, message):
        got.append((status, category.decode(), message.decode()))

    fmpy.simulate_fmu(str(fmu), stop_time=0.01, start_values={"nozzle_diameter": 0.0}, debug_logging=True,
                      logger=logger)
    assert got, "nothing logged"
    for status, category, message in got:
        assert category in declared, (category, sorted(declared), message)
        assert "\n" not in message, message
    assert any(s == 3 and c == "logStatusError" and "'nozzle_diameter'" in m for s, c, m in got), got
