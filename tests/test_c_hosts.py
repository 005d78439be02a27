"""The FMUs in C/C++ hosts with no environment (docs/interop.md, 'Running the FMUs from a C or C++ host').

Hosts: the ``ecos`` CLI (C++, from the ecospy wheel) and ``tests/c_host.c`` (a minimal C host,
compiled when a C compiler exists).  The FMUs' binary names the shared libpython as DT_AUXILIARY
and the entry module makes it global (vrtcosim.fmu_build), so

* ``env -i PATH=/usr/bin:/bin HOME=$HOME`` is enough where Debian's ``libpython3.N`` (N = the
  build's minor) and ``python3-numpy`` are installed: the embedded interpreter finds
  ``/usr/bin/python3`` on PATH, takes prefix /usr and Debian's numpy;
* a CPython in its own prefix needs only ``LD_LIBRARY_PATH=<prefix>/lib PYTHONHOME=<prefix>``.

Trajectories are compared with our master at the step 2**-9 s (exact in binary: both tools
compute the same times).  ecos's CSV prints ``%f``, 6 decimals, so the tolerance is half a unit
of the 6th decimal (plus 4 ulp for the decimal conversion).  Only outputs without direct
feedthrough are compared: ecos re-reads outputs after setting the next inputs.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vrtcosim.fmu_build.build import build_unit, slave_class
from vrtcosim.fmu_build.pythonfmu_patch import default_libpython
from vrtcosim.interop import peers

pytestmark = pytest.mark.interop

H = 2.0 ** -9
STEPS = 256
STOP = STEPS * H
UNITS = ("thruster", "vehicle", "controller", "ocean")
MINOR = sys.version_info.minor
DEBIAN_LIB = Path("/usr/lib/x86_64-linux-gnu") / default_libpython()


def tol(ref: np.ndarray) -> float:
    return 0.5e-6 * (1 + 1e-9) + 4 * np.finfo(float).eps * max(float(np.max(np.abs(ref))), 1.0)


@pytest.fixture(scope="module")
def ecos():
    ok, why = peers.available("ecos-cli")
    if not ok:
        pytest.skip(why)
    return why


@pytest.fixture(scope="module")
def debian():
    """Debian's libpython3.N and python3-numpy for the build's minor N, or skip naming N."""
    if not DEBIAN_LIB.is_file():
        pytest.skip(f"no Debian libpython3.{MINOR} here ({DEBIAN_LIB} missing; .ci/run installs libpython3.{MINOR} "
                    f"where Debian packages it)")
    p = subprocess.run(["/usr/bin/python3", "-c", "import sys, numpy; print(sys.version_info.minor, numpy.__version__)"],
                       env=peers.clean_env(), capture_output=True, text=True)
    if p.returncode != 0 or p.stdout.split()[0] != str(MINOR):
        pytest.skip(f"/usr/bin/python3 is not a Python 3.{MINOR} with numpy ({(p.stdout + p.stderr).strip()[-200:]}): "
                    f"python3-numpy for 3.{MINOR} is needed")
    return p.stdout.split()[1]


@pytest.fixture(scope="module")
def own_prefix():
    """This interpreter's base prefix, if it has a shared libpython and numpy in its own site-packages."""
    prefix = Path(sys.base_prefix)
    lib = prefix / "lib" / default_libpython()
    if not lib.is_file():
        pytest.skip(f"{prefix} has no {lib.name} (a Python built without --enable-shared)")
    exe = prefix / "bin" / f"python3.{MINOR}"
    p = subprocess.run([str(exe), "-c", "import numpy; print(numpy.__version__)"], env=peers.own_prefix_env(prefix),
                       capture_output=True, text=True)
    if p.returncode != 0:
        pytest.skip(f"numpy is not installed in {prefix}'s own site-packages (the own-prefix recipe needs it there)")
    return prefix


def non_feedthrough_outputs(unit: str):
    return [v.name for v in slave_class(unit).SPEC if v.causality == "output" and v.type == "Real" and not v.depends]


def ours_alone(unit: str, fmu: Path, outputs):
    from vrtcosim.engine.execution import simulate
    from vrtcosim.system import System

    s = System(name=f"{unit}_alone")
    s.add_unit(unit, fmu=str(fmu))
    res = simulate(s, stop=STOP, step=H, algorithm="jacobi", record=[f"{unit}.{o}" for o in outputs], interval=H,
                   handle_sigint=False)
    return np.rint(res["time"] / H).astype(np.int64), res


def run_cli(path, workdir: Path, env, parameter_set=None):
    workdir.mkdir(parents=True, exist_ok=True)
    proc, csv = peers.run_ecos_cli(path, STOP, H, workdir, parameter_set=parameter_set, env=env)
    return proc, csv


# ---------------------------------------------------------------------- each FMU, no environment
@pytest.mark.parametrize("unit", UNITS)
def test_each_fmu_runs_in_the_ecos_cli_with_no_environment(unit, built_fmus, ecos, debian, tmp_path):
    check_fmu_in_ecos_cli(unit, built_fmus[unit], peers.clean_env(), tmp_path)


@pytest.mark.parametrize("unit", UNITS)
def test_each_fmu_runs_in_the_ecos_cli_with_a_python_in_its_own_prefix(unit, built_fmus, ecos, own_prefix, tmp_path):
    check_fmu_in_ecos_cli(unit, built_fmus[unit], peers.own_prefix_env(own_prefix), tmp_path)


def check_fmu_in_ecos_cli(unit, fmu, env, tmp_path):
    outputs = non_feedthrough_outputs(unit)
    assert outputs, unit
    proc, csv = run_cli(fmu, tmp_path, env)
    assert proc.returncode == 0, f"ecos CLI on {fmu.name} exited {proc.returncode}: {(proc.stdout + proc.stderr)[-1500:]}"
    assert csv is not None
    data = peers.read_ecos_csv(csv)
    k = np.rint(data["time"] / H).astype(np.int64)
    assert k[0] == 0 and k[-1] == STEPS and len(k) == STEPS + 1
    k_ref, res = ours_alone(unit, fmu, outputs)
    assert np.array_equal(k_ref, k)
    moved = 0
    for o in outputs:
        ref = np.asarray(res[f"{unit}.{o}"])
        got = data[f"instance.{o}"]
        err = np.abs(got - ref)
        assert err.max() <= tol(ref), f"{unit}.{o}: ecos CLI differs by {err.max():.3g} at sample {int(err.argmax())}"
        moved += np.ptp(ref) > 1e-5
    assert moved or unit == "controller", f"{unit}: no output moved (a trivial match)"


# ---------------------------------------------------------------------- the exported SSP
@pytest.fixture(scope="module")
def exact_ssp(built_fmus, fmu_dir, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("c_ssp") / "exact.ssp"
    cmd = [sys.executable, "-c", "import sys; from vrtcosim.cli import main; sys.exit(main())", "export-ssp", "--out",
           str(out), "--fmu-dir", str(fmu_dir), "--algorithm", "jacobi", "--step", repr(H), "--stop", repr(STOP)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    return out


@pytest.fixture(scope="module")
def master_ssp(exact_ssp):
    rec = ["vehicle.position", "vehicle.velocity", "ocean.current_velocity", "thruster.thrust_step_average",
           "thruster.mean_thrust"]
    return rec, peers.run_vrtcosim(exact_ssp, STOP, H, rec, algorithm="jacobi")


def _check_ssp_run(proc, csv, master_ssp, what):
    assert proc.returncode == 0, f"{what}: ecos CLI exited {proc.returncode}: {(proc.stdout + proc.stderr)[-1500:]}"
    data = peers.read_ecos_csv(csv)
    k = np.rint(data["time"] / H).astype(np.int64)
    assert k[0] == 0 and k[-1] == STEPS
    rec, ours = master_ssp
    for v in rec:
        ref = ours.at(v, k)
        err = np.abs(data[v] - ref)
        assert err.max() <= tol(ref), f"{what}: {v} differs by {err.max():.3g} at sample {int(err.argmax())}"
    assert np.ptp(data["vehicle.position"]) > 1e-4 and np.ptp(data["ocean.current_velocity"]) > 1e-3


def test_exported_ssp_runs_in_the_ecos_cli_with_no_environment(exact_ssp, master_ssp, ecos, debian, tmp_path):
    pset = peers.read_ssp(exact_ssp).parameter_set_name
    assert pset == "design"
    proc, csv = run_cli(exact_ssp, tmp_path, peers.clean_env(), parameter_set=pset)
    _check_ssp_run(proc, csv, master_ssp, "env -i, Debian libpython")


def test_exported_ssp_runs_in_the_ecos_cli_with_a_python_in_its_own_prefix(exact_ssp, master_ssp, ecos, own_prefix,
                                                                           tmp_path):
    env = peers.own_prefix_env(own_prefix)
    assert set(env) == {"PATH", "HOME", "LD_LIBRARY_PATH", "PYTHONHOME"}
    proc, csv = run_cli(exact_ssp, tmp_path, env, parameter_set=peers.read_ssp(exact_ssp).parameter_set_name)
    _check_ssp_run(proc, csv, master_ssp, f"own prefix {own_prefix}")


# ---------------------------------------------------------------------- where it cannot work: the messages
@pytest.fixture(scope="module")
def c_host(tmp_path_factory):
    cc = shutil.which("cc") or shutil.which("gcc")
    if not cc:
        pytest.skip("no C compiler for tests/c_host.c")
    exe = tmp_path_factory.mktemp("c_host") / "c_host"
    p = subprocess.run([cc, "-O1", "-o", str(exe), str(Path(__file__).with_name("c_host.c")), "-ldl"],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    return exe


def run_c_host(exe, fmu: Path, workdir: Path, env, steps=10, logging_on=True):
    import zipfile

    d = workdir / fmu.stem
    with zipfile.ZipFile(fmu) as z:
        z.extractall(d)
        guid = z.read("modelDescription.xml").decode().split('guid="', 1)[1].split('"', 1)[0]
    so = d / "binaries" / "linux64" / f"{fmu.stem}.so"
    return subprocess.run([str(exe), str(so), guid, (d / "resources").as_uri(), str(steps), repr(H),
                           str(int(logging_on))], env=env, capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("unit", UNITS)
def test_each_fmu_runs_in_a_minimal_c_host_with_no_environment(unit, built_fmus, c_host, debian, tmp_path):
    p = run_c_host(c_host, built_fmus[unit], tmp_path, peers.clean_env(), steps=STEPS)
    assert p.returncode == 0 and f"ok: {STEPS} steps" in p.stdout, p.stdout + p.stderr


@pytest.fixture(scope="module")
def missing_lib_fmu(tmp_path_factory):
    """The ocean FMU whose DT_AUXILIARY names a libpython that exists nowhere."""
    return build_unit("ocean", tmp_path_factory.mktemp("fmu399"), libpython="libpython3.99.so.1.0")


def test_without_the_libpython_the_binary_does_not_load(missing_lib_fmu, c_host, ecos, tmp_path):
    """The host's own message (quoted in docs/interop.md): the C host's dlerror; ecos dies silently."""
    p = run_c_host(c_host, missing_lib_fmu, tmp_path, peers.clean_env())
    assert p.returncode == 2 and "undefined symbol: _Py_NoneStruct" in p.stderr, p.stderr
    proc, _ = run_cli(missing_lib_fmu, tmp_path / "ecos", peers.clean_env())
    assert proc.returncode != 0, (proc.returncode, proc.stderr[-500:])  # measured: SIGSEGV (-11), nothing printed


def test_without_a_standard_library_cpython_aborts_with_its_message(built_fmus, c_host, ecos, debian, tmp_path):
    env = peers.clean_env(PYTHONHOME="/nonexistent")
    p = run_c_host(c_host, built_fmus["ocean"], tmp_path, env)
    proc, _ = run_cli(built_fmus["ocean"], tmp_path / "ecos", env)
    for what, rc, text in (("c_host", p.returncode, p.stderr), ("ecos", proc.returncode, proc.stdout + proc.stderr)):
        assert rc == 1, (what, rc, text[-800:])  # CPython's exit status for a failed initialisation
        assert "Fatal Python error: init_fs_encoding" in text and "No module named 'encodings'" in text, (what, text)


@pytest.fixture(scope="module")
def prefix_without_numpy(tmp_path_factory, debian):
    """A prefix with Debian's standard library and no site-packages holding numpy."""
    root = tmp_path_factory.mktemp("nonumpy")
    lib = root / "lib" / f"python3.{MINOR}"
    lib.mkdir(parents=True)
    for f in Path(f"/usr/lib/python3.{MINOR}").iterdir():
        if f.name not in ("dist-packages", "site-packages"):
            (lib / f.name).symlink_to(f)
    return root


def test_a_failed_numpy_import_is_one_logged_line_and_a_clean_instantiation_failure(built_fmus, c_host,
                                                                                    prefix_without_numpy, tmp_path):
    p = run_c_host(c_host, built_fmus["ocean"], tmp_path, peers.clean_env(PYTHONHOME=str(prefix_without_numpy)))
    assert p.returncode == 3 and "fmi2Instantiate returned NULL" in p.stderr, p.stdout + p.stderr
    line = next(s for s in p.stderr.splitlines() if "cannot import" in s)
    assert "Ocean FMU: cannot import numpy (No module named 'numpy')" in line
    assert f"in Python 3.{MINOR}." in line and f"sys.prefix={prefix_without_numpy}" in line
    assert "fix:" in line and "PYTHONHOME" in line and "PYTHONPATH" in line


@pytest.fixture(scope="module")
def debian_stdlib():
    """Debian's libpython3.N and its standard library (numpy not needed)."""
    if not DEBIAN_LIB.is_file() or not Path(f"/usr/lib/python3.{MINOR}/encodings").is_dir():
        pytest.skip(f"no Debian libpython3.{MINOR} with its standard library here")


@pytest.fixture
def shadowed_numpy(tmp_path):
    """A folder for PYTHONPATH whose ``numpy`` raises ImportError on import."""
    d = tmp_path / "shadow"
    (d / "numpy").mkdir(parents=True)
    (d / "numpy" / "__init__.py").write_text('raise ImportError("numpy shadowed by the test")\n')
    return d


@pytest.mark.parametrize("logging_on", [True, False], ids=["logging-on", "logging-off"])
def test_a_shadowed_numpy_is_one_line_on_stderr_whether_logging_is_on_or_off(logging_on, built_fmus, c_host,
                                                                           debian_stdlib, shadowed_numpy, tmp_path):
    """The FMU writes its one-line reason to stderr itself (FMI 2.0 restricts only debug logging; hosts such as
    fmusim without --logging-on and ecos print nothing of the FMU's log).  With logging on, pythonfmu's C++ layer
    also logs it, as two lines with an empty category (docs/interop.md: kept, not patched)."""
    env = peers.clean_env(PYTHONPATH=str(shadowed_numpy))
    p = run_c_host(c_host, built_fmus["ocean"], tmp_path, env, logging_on=logging_on)
    print(p.stderr)
    assert p.returncode == 3 and "fmi2Instantiate returned NULL" in p.stderr, p.stdout + p.stderr
    ours = [s for s in p.stderr.splitlines() if s.startswith("Ocean FMU: cannot import numpy")]
    assert len(ours) == 1, p.stderr
    assert "(numpy shadowed by the test)" in ours[0] and f"in Python 3.{MINOR}." in ours[0] and "fix:" in ours[0]
    logged = [s for s in p.stderr.splitlines() if s.startswith("LOG ")]
    if logging_on:  # status 4 = fmi2Fatal; the category pythonfmu's C++ layer gives is empty
        assert logged == ["LOG [instance] status=4 category=: Fatal py exception encountered: [ctor] findClass"]
        assert f"ImportError({ours[0]!r})" in p.stderr
    else:
        assert logged == []


def test_a_shadowed_numpy_in_the_ecos_cli_is_one_line_before_its_crash(built_fmus, ecos, debian_stdlib,
                                                                        shadowed_numpy, tmp_path):
    """ecos does not print the FMU's log and then uses the NULL instance (measured: SIGSEGV); the FMU's own
    stderr line is what tells the user why."""
    env = peers.clean_env(PYTHONPATH=str(shadowed_numpy))
    proc, _ = run_cli(built_fmus["ocean"], tmp_path / "ecos", env)
    print(proc.returncode, proc.stderr[-1500:])
    assert proc.returncode != 0
    ours = [s for s in (proc.stdout + proc.stderr).splitlines() if "Ocean FMU: cannot import numpy" in s]
    assert len(ours) == 1 and "(numpy shadowed by the test)" in ours[0], proc.stdout + proc.stderr
