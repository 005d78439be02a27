"""Hostile input and faults, by component: SSP import and export, archive extraction, parameter files,
FMU folders, CLI values, outputs and recording, process exits and signals, the rig emulator, the hardware unit.

Every case asserts the exit code, the message naming the thing at fault, and what is on disk.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from vrtcosim.cli import main
from vrtcosim.ssp import SspError, export_ssp, load_ssp

PY = sys.executable
pytestmark = pytest.mark.filterwarnings("ignore:real-time overrun")


def cli(capsys, *argv) -> tuple:
    """(exit code, stderr) of ``vrtcosim argv`` in-process."""
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    return rc, err


@pytest.fixture(scope="module")
def ssp(built_fmus, fmu_dir, tmp_path_factory):
    from vrtcosim.design import default_system

    return export_ssp(default_system(fmu_dir), tmp_path_factory.mktemp("hostile_ssp") / "system.ssp")


def _rewrite(src: Path, dst: Path, ssd_edit=None, extra=()):
    """A copy of an SSP with its SSD edited and extra (name, bytes) members added."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "SystemStructure.ssd" and ssd_edit:
                data = ssd_edit(data)
            zout.writestr(info, data)
        for name, data in extra:
            zout.writestr(zipfile.ZipInfo(name), data)
    return dst


# ============================================================ helpers for runs and rigs
def rc_of(capsys, *argv) -> tuple:
    """(exit code, stderr) of ``vrtcosim argv`` in-process; argparse errors (SystemExit) included."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:
        rc = e.code
    return rc, capsys.readouterr().err


VRT = [PY, "-c", "import sys; from vrtcosim.cli import main; sys.exit(main())"]


def wait_for(cond, timeout=60.0, proc=None, what="condition"):
    """Poll ``cond()`` (a state on disk or in a log, never a sleep standing in for one)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"process ended (rc {proc.returncode}) before {what}: {proc.stderr.read()}")
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def rig_log(rig) -> str:
    """The rig's log so far, read without moving the file offset it writes at."""
    return os.pread(rig._err.fileno(), 1 << 20, 0).decode(errors="replace")


def csv_rows(csv: Path) -> int:
    return max(0, len(csv.read_text().splitlines()) - 1) if csv.exists() else 0


MS5 = 5_000_000  # 200 Hz


# ============================================================ SSP import
@pytest.mark.parametrize("source, member", [
    ("{victim}", "{victim}"),                         # absolute
    ("file:../victim.txt", "../victim.txt"),          # file: URI with ..
    ("../victim.txt", "../victim.txt"),               # plain ..
])
def test_ssp_cannot_write_outside_its_folder(ssp, tmp_path, capsys, source, member):
    work = tmp_path / "work"
    work.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    source, member = source.format(victim=victim), member.format(victim=victim)
    bad = _rewrite(ssp, work / "bad.ssp",
                   lambda d: d.replace(b'source="resources/Vehicle.fmu"', f'source="{source}"'.encode()),
                   extra=[(member, b"owned")])
    rc, err = cli(capsys, "run", bad, "--stop", "0.1", "--out", work / "r.csv", "--quiet")
    assert rc != 0
    assert "bad.ssp" in err and repr(member) in err or repr(source) in err, err
    assert victim.read_text() == "precious\n"
    assert not (work / "r.csv").exists()


def test_folder_ssp_pointing_outside_refused_unless_allowed(ssp, tmp_path):
    folder = tmp_path / "unzipped"
    with zipfile.ZipFile(ssp) as z:
        z.extractall(folder)
    (tmp_path / "Vehicle.fmu").write_bytes((folder / "resources" / "Vehicle.fmu").read_bytes())
    ssd = folder / "SystemStructure.ssd"
    ssd.write_bytes(ssd.read_bytes().replace(b'source="resources/Vehicle.fmu"', b'source="../Vehicle.fmu"'))
    with pytest.raises(SspError, match="'../Vehicle.fmu' points outside the SSP"):
        load_ssp(folder)
    s = load_ssp(folder, allow_outside=True)
    assert Path(s.units["vehicle"].source).resolve() == (tmp_path / "Vehicle.fmu").resolve()


def test_folder_ssp_runs_and_is_not_reported_missing(ssp, tmp_path, capsys):
    folder = tmp_path / "unzipped"
    with zipfile.ZipFile(ssp) as z:
        z.extractall(folder)
    csv = tmp_path / "r.csv"
    rc, err = rc_of(capsys, "run", folder, "--stop", "0.05", "--out", csv, "--quiet")
    assert rc == 0 and "not found" not in err and csv_rows(csv) >= 5, err


def test_untrusted_text_is_quoted(ssp, tmp_path):
    evil = "Vehicle\u202e.fmu"  # a right-to-left override: printed raw it would reorder the line
    bad = _rewrite(ssp, tmp_path / "evil.ssp",
                   lambda d: d.replace(b'source="resources/Vehicle.fmu"', f'source="{evil}"'.encode()))
    with pytest.raises(SspError) as e:
        load_ssp(bad)
    assert repr(evil) in str(e.value) and "\u202e" not in str(e.value)


# ============================================================ SSP export
def test_export_refuses_hostile_component_names(built_fmus, fmu_dir, tmp_path):
    from vrtcosim.design import default_system

    s = default_system(fmu_dir)
    s.units["ocean"].name = "../../evil"
    with pytest.raises(SspError, match=r"component name '../../evil'"):
        export_ssp(s, tmp_path / "x.ssp")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args, msg", [
    (["--stop", "-1"], "stop -1.0 s is shorter than one step"),
    (["--step", "0"], "--step '0' must be a finite number > 0"),
    (["--stop", "5", "--step", "0.003"], "not on the step grid"),
])
def test_export_ssp_error_exits_non_zero_and_writes_nothing(built_fmus, fmu_dir, tmp_path, capsys, args, msg):
    out = tmp_path / "s.ssp"
    rc, err = rc_of(capsys, "export-ssp", "--fmu-dir", fmu_dir, "--out", out, *args)
    assert rc == 2 and msg in err, err
    assert not out.exists() and list(tmp_path.iterdir()) == []


# ============================================================ archive extraction
@pytest.mark.parametrize("member, why", [
    ("a\x01b.txt", "control character"), ("dir\\x.txt", "backslash"), ("/etc/x", "absolute path"),
    ("x/../../y", "outside the archive"),
])
def test_hostile_member_names_refused_before_anything_is_written(ssp, tmp_path, member, why):
    bad = _rewrite(ssp, tmp_path / "bad.ssp", extra=[(member, b"x")])
    out = tmp_path / "extract"
    with pytest.raises(SspError, match=why):
        load_ssp(bad, extract_dir=out)
    assert not out.exists() or not any(out.rglob("*"))


def test_symlink_and_duplicate_members_refused(ssp, tmp_path):
    link = zipfile.ZipInfo("resources/link")
    link.external_attr = (0o120777 << 16)
    dup = tmp_path / "dup.ssp"
    with zipfile.ZipFile(ssp) as zin, zipfile.ZipFile(dup, "w") as zout:
        for info in zin.infolist():
            zout.writestr(info, zin.read(info))
        with pytest.warns(UserWarning):
            zout.writestr("resources/Vehicle.fmu", b"not the checked one")
    with pytest.raises(SspError, match="'resources/Vehicle.fmu' appears twice"):
        load_ssp(dup)
    sym = tmp_path / "sym.ssp"
    with zipfile.ZipFile(ssp) as zin, zipfile.ZipFile(sym, "w") as zout:
        for info in zin.infolist():
            zout.writestr(info, zin.read(info))
        zout.writestr(link, "/etc/passwd")
    with pytest.raises(SspError, match="'resources/link' is a symbolic link"):
        load_ssp(sym)


def test_zip_bomb_refused_before_100_MB_are_read(ssp, tmp_path, capsys):
    import resource

    bomb = tmp_path / "bomb.ssp"
    with zipfile.ZipFile(ssp) as zin, zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            if info.filename != "resources/Vehicle.fmu":
                zout.writestr(info, zin.read(info))
        info = zipfile.ZipInfo("resources/Vehicle.fmu")
        info.compress_type = zipfile.ZIP_DEFLATED
        with zout.open(info, "w", force_zip64=True) as f:
            zero = bytes(1 << 20)
            for _ in range(256):  # 256 MiB of zeros, ~250 kB compressed
                f.write(zero)
    assert bomb.stat().st_size < 2 << 20
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    rc, err = cli(capsys, "run", bomb, "--out", tmp_path / "r.csv", "--quiet")
    assert rc != 0 and "'resources/Vehicle.fmu' expands" in err and "VRTCOSIM_ARCHIVE_MAX_RATIO" in err, err
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0 < 100 * 1024  # kB
    assert not (tmp_path / "r.csv").exists()


def test_lying_header_caught_while_streaming(tmp_path):
    from vrtcosim.ssp.archive import Limits, SafeArchive

    z = tmp_path / "lie.zip"
    with zipfile.ZipFile(z, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr("a.bin", bytes(4096))
    raw = bytearray(z.read_bytes())
    # declare 16 bytes instead of 4096 (local header and central directory): zipfile reads what is declared
    raw = raw.replace((4096).to_bytes(4, "little") * 2, (16).to_bytes(4, "little") * 2)
    z.write_bytes(bytes(raw))
    a = SafeArchive(z, Limits())
    try:
        with pytest.raises(SspError, match="'a.bin'"):
            a.extract("a.bin", tmp_path / "out" / "a.bin")
    finally:
        a.close()
    assert not (tmp_path / "out" / "a.bin").exists()


def test_limits_from_environment_and_flags(ssp, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("VRTCOSIM_ARCHIVE_MAX_ENTRIES", "3")
    with pytest.raises(SspError, match="more than the limit 3 .VRTCOSIM_ARCHIVE_MAX_ENTRIES"):
        load_ssp(ssp)
    monkeypatch.setenv("VRTCOSIM_ARCHIVE_MAX_ENTRIES", "many")
    rc, err = cli(capsys, "run", ssp, "--out", tmp_path / "r.csv", "--quiet")
    assert rc != 0 and "VRTCOSIM_ARCHIVE_MAX_ENTRIES='many' is not a number" in err
    monkeypatch.delenv("VRTCOSIM_ARCHIVE_MAX_ENTRIES")
    rc, err = cli(capsys, "run", ssp, "--archive-max-member", "1000", "--out", tmp_path / "r.csv", "--quiet")
    assert rc != 0 and "larger than the limit 1000 bytes" in err, err
    assert not (tmp_path / "r.csv").exists()


# ============================================================ parameter files and values
SSV_G = """<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
  xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0" name="rig">
  <ssv:Parameters>
    <ssv:Parameter name="vehicle.mass"><ssv:Real value="12000" unit="g"/></ssv:Parameter>
  </ssv:Parameters>
  <ssv:Units><ssc:Unit name="g"><ssc:BaseUnit kg="1" factor="0.001"/></ssc:Unit></ssv:Units>
</ssv:ParameterSet>
"""


def test_params_unit_is_checked_as_ssp_import_does(built_fmus, fmu_dir, tmp_path, capsys):
    from vrtcosim.ssp import write_ssv

    ssv = tmp_path / "rig.ssv"
    ssv.write_text(SSV_G)
    csv = tmp_path / "r.csv"
    rc, err = rc_of(capsys, "run", "--params", ssv, "--fmu-dir", fmu_dir, "--stop", "0.1", "--out", csv)
    assert rc != 0 and "rig.ssv" in err and "'vehicle.mass' = 12000.0 has unit 'g'" in err and "'kg'" in err, err
    assert not csv.exists()
    ok = write_ssv(tmp_path / "ok.ssv", {"vehicle.mass": (12.0, "kg"), "K_MC": (5.0, "Hz/V")})
    assert rc_of(capsys, "run", "--params", ok, "--fmu-dir", fmu_dir, "--stop", "0.1", "--out", csv, "--quiet")[0] == 0


def test_parameter_twice_in_an_ssv_refused(built_fmus, fmu_dir, tmp_path, capsys):
    ssv = tmp_path / "twice.ssv"
    ssv.write_text(SSV_G.replace('<ssv:Real value="12000" unit="g"/>', '<ssv:Real value="12"/>')
                   .replace("</ssv:Parameters>", '<ssv:Parameter name="vehicle.mass"><ssv:Real value="13"/>'
                                                 '</ssv:Parameter></ssv:Parameters>'))
    rc, err = rc_of(capsys, "run", "--params", ssv, "--fmu-dir", fmu_dir, "--stop", "0.1", "--out", tmp_path / "r.csv")
    assert rc != 0 and "twice.ssv line 6: parameter 'vehicle.mass' is given twice" in err, err


@pytest.mark.parametrize("seed", ["4294967297", "2147483648"])
def test_integer_outside_the_fmi_range_refused(built_fmus, fmu_dir, tmp_path, capsys, seed):
    csv = tmp_path / "r.csv"
    rc, err = rc_of(capsys, "run", "--set", f"ocean.seed={seed}", "--fmu-dir", fmu_dir, "--stop", "0.1", "--out", csv)
    assert rc != 0 and f"'ocean.seed' = {seed} is outside the FMI 2.0 Integer range" in err, err
    assert not csv.exists() and not Path(str(csv) + ".json").exists()


# ============================================================ FMU folders
def test_corrupt_fmu_in_fmu_dir_is_named_as_corrupt(built_fmus, fmu_dir, tmp_path, capsys):
    import shutil

    d = tmp_path / "fmus"
    shutil.copytree(fmu_dir, d)
    (d / "Vehicle.fmu").write_bytes(b"garbage")
    rc, err = rc_of(capsys, "run", "--fmu-dir", d, "--stop", "0.05", "--out", tmp_path / "r.csv", "--quiet")
    assert "Vehicle.fmu': it is not a readable FMU (not a zip archive)" in err and "source changed" not in err, err
    assert rc == 0 and zipfile.is_zipfile(d / "Vehicle.fmu")


# ============================================================ CLI values
@pytest.mark.parametrize("args, msg", [
    (["--step", "nan"], "--step 'nan' must be a finite number > 0"),
    (["--stop", "1e300"], "--stop '1e300' must be a finite time"),
    (["--stop", "nan"], "--stop 'nan' must be a finite time"),
    (["--interval", "0"], "--interval '0' must be a finite number > 0"),
    (["--rtf", "inf"], "--rtf 'inf' must be a finite number > 0"),
    (["--record", ","], "--record ',' selects nothing"),
    (["--archive-max-ratio", "0"], "--archive-max-ratio 0.0 must be > 0"),
])
def test_numeric_options_named(built_fmus, fmu_dir, tmp_path, capsys, args, msg):
    csv = tmp_path / "r.csv"
    rc, err = rc_of(capsys, "run", "--fmu-dir", fmu_dir, "--stop", "0.1", "--out", csv, *args)
    assert rc != 0 and msg in err and "Traceback" not in err and "Overflow" not in err, err
    assert not csv.exists()


def test_infinite_hello_timeout_and_bad_timeout_refused(built_fmus, fmu_dir, tmp_path, capsys):
    t0 = time.monotonic()
    rc, err = rc_of(capsys, "run", "--real-time", "--swap", "thruster=udp://127.0.0.1:9?hello_timeout=inf",
                    "--fmu-dir", fmu_dir, "--stop", "0.1", "--out", tmp_path / "r.csv")
    assert rc != 0 and "hello_timeout (hello_timeout_s) = inf must be a finite number > 0" in err, err
    assert time.monotonic() - t0 < 30 and not (tmp_path / "r.csv").exists()
    for bad in ("nan", "0", "-1", "inf"):
        rc, err = rc_of(capsys, "run", "--timeout", bad, "--out", tmp_path / "r.csv")
        assert rc == 2 and f"--timeout {bad!r}" in err, err


def test_unknown_rig_url_option_refused(built_fmus, fmu_dir, tmp_path, capsys):
    rc, err, csv = _run_swapped(capsys, fmu_dir, tmp_path, "udp://127.0.0.1:9?dealine=0.001")
    assert rc != 0 and "unknown option 'dealine' (did you mean: deadline?)" in err, err
    assert not csv.exists()


def test_freqresp_zero_points_refused_leaving_nothing(tmp_path, capsys):
    out = tmp_path / "fr"
    rc, err = rc_of(capsys, "freqresp", "--points", "0", "--out", out)
    assert rc == 2 and "--points 0 must be a whole number >= 2" in err and not out.exists(), err
    rc, err = rc_of(capsys, "freqresp", "--omega-min", "0", "--out", out)
    assert rc == 2 and "--omega-min: '0' must be > 0" in err and not out.exists(), err


@pytest.mark.parametrize("args, msg", [(["--step", "0"], "--step '0'"), (["--step", "nan"], "--step 'nan'"),
                                       (["--count", "0"], "--count 0 must be >= 1"),
                                       (["--count", "-1"], "--count -1 must be >= 1"),
                                       (["--timeout", "nan"], "--timeout 'nan'")])
def test_rig_ping_options_validated(capsys, args, msg):
    rc, err = rc_of(capsys, "rig-ping", "udp://127.0.0.1:9", *args)
    assert rc == 2 and msg in err and "hold_steps" not in err and "convert" not in err, err


# ============================================================ outputs and recording
def test_second_run_on_the_same_out_is_refused(built_fmus, fmu_dir, tmp_path, capsys):
    from vrtcosim.engine.recording import read_csv, read_sidecar

    csv = tmp_path / "r.csv"
    p = subprocess.Popen(VRT + ["run", "--fmu-dir", str(fmu_dir), "--stop", "10000", "--out", str(csv), "--quiet"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: csv_rows(csv) >= 3, proc=p, what="rows on disk")
        rc, err = rc_of(capsys, "run", "--fmu-dir", fmu_dir, "--stop", "0.1", "--out", csv, "--quiet")
        assert rc != 0 and f"'{csv}' is being written by pid {p.pid}" in err, err
        p.send_signal(signal.SIGINT)
        p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    side, data = read_sidecar(csv), read_csv(csv)
    assert side["pid"] == p.pid and side["outcome"] == "interrupted" and side["rows"] == len(data)
    assert np.all(np.diff(data["time"]) > 0)  # one run's rows, not two interleaved


def test_output_folder_is_locked(tmp_path):
    from vrtcosim.engine.recording import OutputError, lock_folder

    with lock_folder(tmp_path / "res"):
        with pytest.raises(OutputError, match=rf"'{tmp_path / 'res'}' is being written by pid {os.getpid()}"):
            with lock_folder(tmp_path / "res"):
                pass
    assert not (tmp_path / "res").exists()  # created by the lock, left empty: removed again
    (tmp_path / "kept").mkdir()
    with lock_folder(tmp_path / "kept"):
        (tmp_path / "kept" / "a.csv").write_text("x\n")
    assert [p.name for p in (tmp_path / "kept").iterdir()] == ["a.csv"]  # no lock file left behind


def test_out_equal_to_an_input_is_refused(built_fmus, fmu_dir, ssp, tmp_path, capsys):
    from vrtcosim.ssp import write_ssv

    sys_file = tmp_path / "system.ssp"
    sys_file.write_bytes(ssp.read_bytes())
    before = sys_file.read_bytes()
    rc, err = rc_of(capsys, "run", sys_file, "--stop", "0.1", "--out", sys_file)
    assert rc != 0 and f"--out '{sys_file}' is an input of this run" in err, err
    assert sys_file.read_bytes() == before
    ssv = write_ssv(tmp_path / "p.ssv", {"K_MC": 5.0})
    before = ssv.read_bytes()
    rc, err = rc_of(capsys, "run", "--params", ssv, "--fmu-dir", fmu_dir, "--stop", "0.1", "--out", ssv)
    assert rc != 0 and "is an input of this run" in err and ssv.read_bytes() == before


def test_export_does_not_replace_a_device_or_follow_a_symlink(built_fmus, fmu_dir, tmp_path, capsys):
    import stat

    rc, err = rc_of(capsys, "export-ssp", "--fmu-dir", fmu_dir, "--out", "/dev/null")
    assert rc != 0 and "--out '/dev/null' exists and is not a regular file" in err, err
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    link = tmp_path / "x.ssp"
    link.symlink_to(victim)
    rc, err = rc_of(capsys, "export-ssp", "--fmu-dir", fmu_dir, "--out", link)
    assert rc != 0 and "is a symbolic link" in err and victim.read_text() == "precious\n"
    ok = tmp_path / "ok.ssp"
    assert rc_of(capsys, "export-ssp", "--fmu-dir", fmu_dir, "--out", ok)[0] == 0
    assert zipfile.is_zipfile(ok) and [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_write_error_ends_the_run_naming_the_file_with_a_true_sidecar(built_fmus, fmu_dir, tmp_path):
    import errno

    from vrtcosim.design import default_system
    from vrtcosim.engine.execution import Execution
    from vrtcosim.engine.recording import OutputError, read_csv, read_sidecar

    def full(buf):  # the disk fills in the middle of a block of rows: half a row reaches it
        os.write(ex.writer._f.fd, bytes(buf[: len(buf) // 2 + 7]))
        raise OSError(errno.ENOSPC, "No space left on device")

    def fill_disk(ex, t_end):
        if t_end >= 300_000_000 and ex.writer._f._write is not full:
            ex.writer.flush()
            ex.writer._f._write = full
            ex.writer.flush_rows = 3
        return False

    csv = tmp_path / "r.csv"
    ex = Execution(default_system(fmu_dir, stop=1.0), output=csv, callbacks=[fill_disk])
    with pytest.raises(OutputError, match=r"cannot write '.*r\.csv': No space left on device"):
        ex.run()
    ex.close()
    side = read_sidecar(csv)
    assert side["outcome"] == "failed" and "No space left on device" in side["message"]
    assert str(csv) in side["message"]
    data = read_csv(csv)  # the project's own reader takes it: the file ends on a whole row
    assert 0.29 <= data["time"][-1] <= 0.31 and np.all(np.diff(data["time"]) > 0)
    assert csv.read_bytes().endswith(b"\n") and side["rows"] == len(data)  # the sidecar counts the rows on disk


def test_failure_before_the_first_record_point_keeps_t0(tmp_path):
    from vrtcosim.engine.execution import Execution
    from vrtcosim.engine.recording import read_csv, read_sidecar
    from vrtcosim.system import System
    from vrtcosim.units.api import UnitError
    from vrtcosim.units.python import PythonUnit
    from vrtcosim_fmus.common.glue import real_output

    class Early:
        def __init__(self, p):
            pass

        def initialize(self, t0, inputs):
            self.t = t0

        def step(self, t, h, inputs):
            if t >= 0.002:
                raise RuntimeError("boom at 2 ms")
            self.t = t + h

        def outputs(self, inputs):
            return {"y": self.t}

    s = System("early")
    s.add_unit("ramp", factory=lambda name="ramp", **kw: PythonUnit(name, [real_output("y", "N", "t")], Early))
    csv = tmp_path / "r.csv"
    ex = Execution(s, stop=1.0, step=1e-3, interval=0.01, output=csv)
    with pytest.raises(UnitError, match="boom at 2 ms"):
        ex.run()
    ex.close()
    data, side = read_csv(csv), read_sidecar(csv)
    assert list(data["time"]) == [0.0] and side["rows"] == 1 and side["outcome"] == "failed"


@pytest.mark.parametrize("var", ["=HYPERLINK(1)", "a,b", "x\ny", "@cmd"])
def test_foreign_csv_headers_validated(tmp_path, var):
    from vrtcosim.engine.execution import Execution
    from vrtcosim.system import System
    from vrtcosim.units.python import PythonUnit
    from vrtcosim_fmus.common.glue import real_output

    class Const:
        def __init__(self, p):
            pass

        def initialize(self, t0, inputs):
            pass

        def step(self, t, h, inputs):
            pass

        def outputs(self, inputs):
            return {var: 1.0}

    s = System("foreign")
    s.add_unit("u", factory=lambda name="u", **kw: PythonUnit(name, [real_output(var, "1", "x")], Const))
    csv = tmp_path / "r.csv"
    ex = Execution(s, stop=0.01, step=1e-3, output=csv)
    with pytest.raises(ValueError, match="cannot be a CSV column"):
        ex.run()
    ex.close()
    assert not csv.exists()


# ============================================================ process exits and signals
def _hybrid(rig_url, csv, fmu_dir, stop="30"):
    return subprocess.Popen(VRT + ["run", "--real-time", "--swap", f"thruster={rig_url}", "--stop", stop,
                                   "--step", "0.005", "--fmu-dir", str(fmu_dir), "--out", str(csv), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("sig, rc", [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_sigterm_and_sighup_are_safe_exits(built_fmus, fmu_dir, tmp_path, sig, rc):
    from vrtcosim.engine.recording import read_csv, read_sidecar
    from vrtcosim.hil.rig import RigProcess

    csv = tmp_path / "r.csv"
    with RigProcess("--unit", "thruster", "--watchdog", "0.5") as rig:
        p = _hybrid(rig.url, csv, fmu_dir)
        try:
            wait_for(lambda: csv_rows(csv) >= 3, proc=p, what="rows on disk")
            p.send_signal(sig)
            out, err = p.communicate(timeout=30)
        finally:
            if p.poll() is None:
                p.kill()
        log = rig.stop()
    assert p.returncode == rc, err
    assert f"terminated by {signal.Signals(sig).name}" in err and "every unit in its safe state" in err
    assert "SAFE received" in log and "STOP received" in log and "watchdog:" not in log
    side = read_sidecar(csv)
    data = read_csv(csv)
    assert side["outcome"] == "terminated" and side["rows"] == len(data) >= 3
    assert side["cleanup_errors"] == [] and data["time"][-1] == side["time_reached"]


def test_sigkill_leaves_the_rig_to_its_watchdog(built_fmus, fmu_dir, tmp_path):
    from vrtcosim.hil.rig import RigProcess

    csv = tmp_path / "r.csv"
    with RigProcess("--unit", "thruster", "--watchdog", "0.2") as rig:
        p = _hybrid(rig.url, csv, fmu_dir)
        try:
            wait_for(lambda: csv_rows(csv) >= 3, proc=p, what="rows on disk")
            p.kill()
            t_kill = time.monotonic()
            p.wait(10)
            wait_for(lambda: "watchdog: no valid COMMAND" in rig_log(rig), timeout=5, what="the rig's watchdog")
            elapsed = time.monotonic() - t_kill
        finally:
            if p.poll() is None:
                p.kill()
        log = rig.stop()
    import re

    assert "safe state (voltage = 0)" in log
    gap = float(re.search(r"last valid COMMAND ([0-9.]+) s ago", log).group(1))
    assert 0.2 <= gap <= 0.2 + 0.05, gap  # the rig's own clock: safe within its watchdog time
    assert elapsed <= 0.2 + 1.0, elapsed  # seen from here: plus process start-up, polling, a loaded machine
    assert json.loads(Path(str(csv) + ".json").read_text())["outcome"] == "running"  # no chance to say more


DRIVER = r'''
import os, signal, sys
from vrtcosim.design import default_system
from vrtcosim.engine.execution import Execution, Terminated
phase = sys.argv[3]
def hook(name):
    if name == phase:
        os.kill(os.getpid(), signal.SIGTERM)
ex = Execution(default_system(sys.argv[1], stop=1.0), output=sys.argv[2], phase_hook=hook)
try:
    ex.run()
except Terminated as e:
    print("terminated:", e, file=sys.stderr)
    sys.exit(143)
finally:
    ex.close()
'''


@pytest.mark.parametrize("phase", ["initialize", "loop"])
def test_sigterm_at_a_named_start_up_phase(built_fmus, fmu_dir, tmp_path, phase):
    from vrtcosim.engine.recording import read_csv, read_sidecar

    drv = tmp_path / "drv.py"
    drv.write_text(DRIVER)
    csv = tmp_path / "r.csv"
    r = subprocess.run([PY, str(drv), str(fmu_dir), str(csv), phase], capture_output=True, text=True, timeout=60)
    assert r.returncode == 143, r.stderr
    assert "terminated by SIGTERM" in r.stderr
    side, data = read_sidecar(csv), read_csv(csv)
    assert side["outcome"] == "terminated" and side["rows"] == len(data)
    if phase == "loop":  # the t=0 row was recorded: it is on disk
        assert len(data) >= 1 and data["time"][0] == 0.0


# ============================================================ the rig emulator
SPOOFER = r'''
import socket, sys, time
from vrtcosim.hil.protocol import COMMAND, STOP, ValuesCodec, encode, json_frame
host, port = sys.argv[1].split("//")[1].split(":")
token, seconds = int(sys.argv[2]), float(sys.argv[3])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
bad = [ValuesCodec(1, token=t) for t in (0, token)]   # a guessed token, and the session's (sniffed)
end, k = time.monotonic() + seconds, 0
print("spoofing", flush=True)
while time.monotonic() < end:
    for c in bad:
        s.sendto(c.encode(COMMAND, [6.0], k, k * 5_000_000, 5_000_000, 0), (host, int(port)))
    s.sendto(encode(json_frame(STOP, {"reason": "spoof"}, token=token)), (host, int(port)))
    k += 1
    time.sleep(0.002)
'''


def _thruster_unit(url, **kw):
    from vrtcosim.hil.protocol import Channel, ChannelMap
    from vrtcosim.hil.unit import HardwareUnit, spec_variables

    cmap = ChannelMap("thruster", [Channel("voltage", "V", 0.0)],
                      [Channel("mean_thrust", "N", range=(-20.0, 20.0))])
    u = HardwareUnit("thruster", url, cmap, variables=spec_variables("thruster"), hello_timeout_s=5.0,
                     deadline_s=0.05, **kw)
    u.setup({}, 0, None)
    u.bind(["voltage"], ["mean_thrust"])
    return u


def _drive(u, steps, volts=1.0, k0=0, hook=None):
    from vrtcosim.engine.pacing import Pacer

    pacer = Pacer(gc_off=False)
    pacer.start(k0 * MS5)
    out = []
    try:
        for k in range(k0, k0 + steps):
            pacer.wait(k * MS5)
            if hook:
                hook(k)
            u.set_inputs([volts])
            u.step(k * MS5, MS5)
            out.append(u.get_outputs()[0])
    finally:
        pacer.stop()
    return out


def test_spoofed_commands_and_stop_are_refused(tmp_path):
    from vrtcosim.hil.protocol import COMMAND
    from vrtcosim.hil.rig import RigProcess

    spoof = tmp_path / "spoof.py"
    spoof.write_text(SPOOFER)
    with RigProcess("--unit", "thruster", "--watchdog", "0.5") as rig:
        u = _thruster_unit(rig.url)
        sp = subprocess.Popen([PY, str(spoof), rig.url, str(u._token), "1.2"], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
        try:
            assert sp.stdout.readline().strip() == "spoofing"
            jumped = []

            def jump(k):  # the session's own peer and token, but a sequence number far ahead
                if k == 100:
                    u._link.send(u._codec.encode(COMMAND, [6.0], k + 1000, k * MS5, MS5, 0))
                    jumped.append(k)

            thrust = _drive(u, 200, volts=1.0, hook=jump)  # 1 s at 200 Hz
        finally:
            sp.wait(10)
        u.free()
        log = rig.stop()
    assert jumped and sp.returncode == 0
    # 1 V -> f = 4 Hz, T_ss = 0.98 N * (4/20)^2 = 0.039 N; the spoofer's 6 V would give 1.4 N
    assert max(thrust) < 0.05, max(thrust)
    assert "refused COMMAND" in log and ": peer" in log, log
    assert "STOP received after 200 commands" in log  # the spoofed STOPs did not end the session
    stats = log.splitlines()[-1]
    assert "'peer': " in stats and "'sequence': 1" in stats, stats


def test_a_second_master_is_refused_while_a_session_runs(tmp_path):
    from vrtcosim.hil.rig import RigProcess
    from vrtcosim.units.api import UnitError

    with RigProcess("--unit", "thruster", "--watchdog", "0.5") as rig:
        u = _thruster_unit(rig.url)
        _drive(u, 10)
        with pytest.raises(UnitError, match="in a session with another master"):
            _thruster_unit(rig.url)
        _drive(u, 10, k0=10)
        u.free()
        log = rig.stop()
    assert "refused HELLO" in log and "busy" in log


def test_a_v1_peer_is_refused_naming_both_versions():
    import socket

    from vrtcosim.hil.protocol import HELLO, decode, encode, json_frame
    from vrtcosim.hil.rig import RigProcess

    with RigProcess("--unit", "thruster") as rig:
        host, port = rig.url.split("//")[1].split(":")
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(5)
        s.sendto(encode(json_frame(HELLO, {"protocol": 1}, seq=5), version=1), (host, int(port)))
        fr = decode(s.recv(65536))
        log = rig.stop()
    assert fr.version == 1 and "protocol version 1, this rig version 2" in fr.json()["message"]
    assert "refused HELLO seq 5" in log and "version" in log


def test_hmac_key_required_off_loopback_and_checked(tmp_path, capsys):
    from vrtcosim.hil.rig import RigProcess
    from vrtcosim.units.api import UnitError

    rc, err = rc_of(capsys, "rig", "--listen", "udp://0.0.0.0:0")
    assert rc == 2 and "'udp://0.0.0.0:0' is not a loopback address: a shared key is required" in err
    key = tmp_path / "key"
    key.write_bytes(b"0123456789abcdef0123")
    with RigProcess("--unit", "thruster", "--key-file", str(key)) as rig:
        with pytest.raises(UnitError, match="no valid authentication tag"):
            _thruster_unit(rig.url)  # no key
        u = _thruster_unit(f"{rig.url}?key_file={key}")
        assert max(_drive(u, 20)) < 0.05
        u.free()
        log = rig.stop()
    assert "refused HELLO" in log and "tag" in log and "STOP received after 20 commands" in log


FLOOD = r'''
import os, socket, sys, time
host, port = sys.argv[1].split("//")[1].split(":")
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
t0 = time.monotonic()
end, n, rate = t0 + float(sys.argv[2]), 0, float(sys.argv[3])
junk = [b"\xa5\x5a\x02" + os.urandom(60), os.urandom(64), b"\xa5\x5a" * 40]
print("flooding", flush=True)
while time.monotonic() < end:
    if n > rate * (time.monotonic() - t0):  # a bounded flood: faster than any rig could drain is the OS's to stop
        time.sleep(0.0005)
        continue
    for j in junk:
        s.sendto(j, (host, int(port)))
        n += 1
print(n, flush=True)
'''


#: datagrams/s of the garbage flood: ~10x the session's own 200 frames/s and more than a real rig's link
#: sees; a local flood faster than the rig drains its UDP buffer drops frames in the kernel (docs/security.md)
FLOOD_RATE = 20_000


def test_a_garbage_flood_does_not_starve_the_rig(tmp_path):
    from vrtcosim.hil.rig import RigProcess

    flood = tmp_path / "flood.py"
    flood.write_text(FLOOD)
    with RigProcess("--unit", "thruster", "--watchdog", "0.5") as rig:
        u = _thruster_unit(rig.url)
        fl = subprocess.Popen([PY, str(flood), rig.url, "1.2", str(FLOOD_RATE)], stdout=subprocess.PIPE, text=True)
        try:
            assert fl.stdout.readline().strip() == "flooding"
            thrust = _drive(u, 200, volts=5.0)  # 1 s at 200 Hz while the flood runs
        finally:
            sent = int(fl.communicate(timeout=10)[0].strip())
        st = dict(u.stats)
        u.free()
        log = rig.stop()
    garbage = int(log.split("garbage ")[1].split(",")[0])
    assert sent > 1000 and garbage > 1000, (sent, garbage)
    assert st["received"] >= 150 and "watchdog:" not in log, (st, log[-500:])  # the session kept being served
    assert 0.5 < thrust[-1] < 1.0  # 5 V: settling towards T_ss = 0.98 N


def test_hello_size_and_depth_bounded():
    from vrtcosim.hil.protocol import HELLO, MAX_HELLO, Frame, ProtocolError

    deep = b"[" * 50 + b"]" * 50
    with pytest.raises(ProtocolError, match="nested deeper than 8"):
        Frame(HELLO, payload=deep).json()
    with pytest.raises(ProtocolError, match=f"exceeds {MAX_HELLO}"):
        Frame(HELLO, payload=b'{"a": "' + b"x" * MAX_HELLO + b'"}').json()


@pytest.mark.parametrize("option, value, why", [
    ("--noise", "nan", ">= 0"),
    ("--sample-rate", "inf", "> 0"), ("--latency", "-1", ">= 0"), ("--jitter", "-0.5", ">= 0"),
    ("--drift", "nan", "a finite number"),
])
def test_rig_numeric_options_are_checked_by_name(capsys, option, value, why):
    with pytest.raises(SystemExit) as e:
        main(["rig", option, value])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"{option} {value!r}" in err and why in err


# ============================================================ the hardware unit (the master's side of a rig)
class FakeRig:
    """A scripted rig on loopback UDP (a thread): answers HELLO and each COMMAND as told.

    ``value(k)``: the MEASUREMENT of COMMAND k; ``ack``: changes to the HELLO_ACK; ``twice``: every
    MEASUREMENT sent twice; ``v1``: an old firmware that answers every frame with a v1 ERROR.
    """

    def __init__(self, value=lambda k: 0.0, ack=None, twice=False, v1=False):
        import socket
        import threading

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.url = f"udp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.value, self.ack, self.twice, self.v1 = value, ack or {}, twice, v1
        self.token = 12345
        self.running = True
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _frame(self, fn, *a, **kw):
        if "token" in fn.__code__.co_varnames:
            kw["token"] = self.token
        return fn(*a, **kw)

    def _serve(self):
        import socket

        from vrtcosim.hil import protocol as P

        while self.running:
            try:
                data, addr = self.sock.recvfrom(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            if self.v1:
                err = P.json_frame(P.ERROR, {"message": "bad frame"})
                self.sock.sendto(P.encode(err, version=1) if "version" in P.encode.__code__.co_varnames
                                 else P.encode(err), addr)
                continue
            try:
                fr = P.decode(data)
            except P.ProtocolError:
                continue
            if fr.type == P.HELLO:
                d = fr.json()
                ack = {"protocol": P.VERSION, "rig": "fake", "channels": d["channels"],
                       "initial": [0.0] * len(d["channels"]["outputs"]), "watchdog_s": 0.5}
                ack.update(self.ack)
                self.sock.sendto(P.encode(self._frame(P.json_frame, P.HELLO_ACK, ack, seq=fr.seq)), addr)
            elif fr.type in (P.COMMAND, P.SAFE):
                v = self.value(fr.seq) if fr.type == P.COMMAND else 0.0
                flags = P.FLAG_SAFE if fr.type == P.SAFE else 0
                out = P.encode(self._frame(P.values_frame, P.MEASUREMENT, [v], fr.seq, fr.t_ns, fr.h_ns, 0,
                                           flags=flags))
                for _ in range(2 if self.twice else 1):
                    self.sock.sendto(out, addr)

    def close(self):
        self.running = False
        self.thread.join(2)
        self.sock.close()


def _run_swapped(capsys, fmu_dir, tmp_path, url, *extra):
    csv = tmp_path / "r.csv"
    rc, err = rc_of(capsys, "run", "--real-time", "--swap", f"thruster={url}", "--stop", "0.5", "--step", "0.005",
                    "--fmu-dir", fmu_dir, "--out", csv, "--quiet", *extra)
    return rc, err, csv


@pytest.mark.parametrize("bad", [float("nan"), 1e300])
def test_absurd_rig_reading_names_the_hardware_channel(built_fmus, fmu_dir, tmp_path, capsys, bad):
    from vrtcosim.engine.recording import read_csv, read_sidecar

    rig = FakeRig(value=lambda k: bad if k >= 20 else 0.01)
    try:
        rc, err, csv = _run_swapped(capsys, fmu_dir, tmp_path, rig.url)
    finally:
        rig.close()
    assert rc == 1 and f"hardware channel 'thrust_step_average' measured {bad!r} N" in err, err
    assert "vehicle" not in err.splitlines()[0]
    side = read_sidecar(csv)
    assert side["outcome"] == "failed" and side["rows"] == len(read_csv(csv)) >= 1


def test_hello_ack_initial_values_are_range_checked(built_fmus, fmu_dir, tmp_path, capsys):
    from vrtcosim.engine.recording import read_sidecar

    rig = FakeRig(ack={"initial": [1e300]})
    try:
        rc, err, csv = _run_swapped(capsys, fmu_dir, tmp_path, rig.url)
    finally:
        rig.close()
    assert rc == 1 and "initial value of hardware channel 'thrust_step_average' is 1e+300 N, outside its range" in err
    side = read_sidecar(csv)
    assert side["outcome"] == "failed" and "1e+300" in side["message"]  # not a "completed" run of garbage


def test_a_deadline_shorter_than_the_measured_round_trip_is_refused_before_the_first_step(
        built_fmus, fmu_dir, tmp_path, capsys):
    from vrtcosim.engine.recording import read_sidecar

    rig = FakeRig(value=lambda k: 0.01)
    try:
        rc, err, csv = _run_swapped(capsys, fmu_dir, tmp_path, rig.url + "?deadline=0.000001")
    finally:
        rig.close()
    assert rc == 1 and "the rig's round trip is" in err and "no shorter than the deadline 0.001 ms" in err, err
    assert "Use a longer --step, a longer deadline (?deadline= in the rig URL) or --priority" in err
    side = read_sidecar(csv)
    hw = side["units"]["thruster"]
    from vrtcosim.hil.unit import HardwareUnit

    assert side["outcome"] == "failed" and hw["frames"]["sent"] == 0, hw
    assert len(hw["hello_rtt_s"]) == HardwareUnit.RTT_PROBES, hw


def test_with_a_key_an_unauthenticated_error_does_not_end_the_hello():
    import socket
    import threading

    from vrtcosim.hil.protocol import ERROR, Channel, ChannelMap, decode, encode, json_frame
    from vrtcosim.hil.unit import HardwareUnit, spec_variables
    from vrtcosim.units.api import UnitError

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(3)

    def spoof():  # answers the HELLO with an ERROR carrying no tag: anyone on the path could send it
        try:
            data, addr = sock.recvfrom(65536)
            sock.sendto(encode(json_frame(ERROR, {"message": "go away"}, seq=decode(data).seq)), addr)
        except OSError:
            pass

    t = threading.Thread(target=spoof, daemon=True)
    t.start()
    cmap = ChannelMap("thruster", [Channel("voltage", "V", 0.0)], [Channel("mean_thrust", "N")])
    u = HardwareUnit("thruster", f"udp://127.0.0.1:{sock.getsockname()[1]}", cmap,
                     variables=spec_variables("thruster"), hello_timeout_s=0.5, key=b"k" * 32)
    try:
        with pytest.raises(UnitError, match=r"no answer from the rig .* within 0.5 s \(an ERROR without a valid "
                                            r"tag said: go away\)"):
            u.setup({}, 0, None)
        assert u.stats["rejected"] >= 1
    finally:
        t.join(3)
        sock.close()
        u.free()


def test_sequence_numbers_wrap_on_the_master():
    rig = FakeRig(value=lambda k: 0.01)
    try:
        u = _thruster_unit(rig.url)
        u._seq = 2**32 - 3  # 49.7 days at 1 kHz, compressed
        out = _drive(u, 6)
        st = dict(u.stats)
        u.free()
    finally:
        rig.close()
    assert out == [0.01] * 6 and st["received"] == 6 and st["missed"] == 0 and u._seq == 3, st


def test_with_a_key_an_unauthenticated_safe_confirmation_is_not_one():
    from vrtcosim.hil.protocol import FLAG_SAFE, MEASUREMENT, decode, encode, values_frame

    rig = FakeRig()
    try:
        u = _thruster_unit(rig.url)
        forged = decode(encode(values_frame(MEASUREMENT, [0.0], u._seq, 0, 0, 0, flags=FLAG_SAFE, token=u._token)))

        class Link:  # the session's token, no tag: anyone on the path could send it
            def send(self, data):
                pass

            def recv(self, timeout):
                return forged

        real, u._link, u.key = u._link, Link(), b"k" * 32
        u.safe_state()
        st = dict(u.stats)
        u._link, u.key = real, None
        u.free()
    finally:
        rig.close()
    assert st["safe_acked"] == 0 and st["safe_sent"] == 3, st


def test_protocol_mismatch_is_named(built_fmus, fmu_dir, tmp_path, capsys):
    rig = FakeRig(v1=True)
    try:
        rc, err, csv = _run_swapped(capsys, fmu_dir, tmp_path, rig.url)
    finally:
        rig.close()
    assert rc == 1 and "speaks protocol version 1; this master speaks version 2" in err, err
    rig = FakeRig(ack={"protocol": 3})
    try:
        rc, err, csv = _run_swapped(capsys, fmu_dir, tmp_path, rig.url)
    finally:
        rig.close()
    assert rc == 1 and "claims protocol version 3; this master speaks version 2" in err, err


def test_duplicated_measurements_are_not_negative_losses(built_fmus, fmu_dir, tmp_path, capsys):
    from vrtcosim.engine.recording import read_sidecar

    rig = FakeRig(value=lambda k: 0.01, twice=True)
    try:
        rc, err, csv = _run_swapped(capsys, fmu_dir, tmp_path, rig.url)
    finally:
        rig.close()
    frames = read_sidecar(csv)["units"]["thruster"]["frames"]
    # every COMMAND answered twice: the second copies are duplicates, never "late" ones or negative losses
    assert rc == 0 and frames["lost"] >= 0 and frames["late"] <= frames["missed"] and frames["duplicate"] > 50, frames


def test_degraded_link_is_visible_in_the_summary(built_fmus, fmu_dir, tmp_path, capsys):
    from vrtcosim.hil.rig import RigProcess

    with RigProcess("--unit", "thruster", "--drop", "0.3", "--seed", "3", "--watchdog", "1") as rig:
        csv = tmp_path / "r.csv"
        rc = main(["run", "--real-time", "--swap", f"thruster={rig.url}?hold=50", "--stop", "1", "--step", "0.005",
                   "--fmu-dir", str(fmu_dir), "--out", str(csv)])
        out = capsys.readouterr().out
        rig.stop()
    assert rc == 0 and "vrtcosim run: degraded link: thruster: " in out and " missed" in out, out
