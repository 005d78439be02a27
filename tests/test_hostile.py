"""Hostile input and faults: each numbered defect and unclear case of the adversarial review.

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

import pytest

from vrtcosim.cli import main
from vrtcosim.ssp import SspError, export_ssp, load_ssp

PY = sys.executable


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


# ============================================================ 1. an SSP writes anywhere
@pytest.mark.parametrize("source, member", [
    ("{victim}", "{victim}"),                         # absolute
    ("file:../victim.txt", "../victim.txt"),          # file: URI with ..
    ("../victim.txt", "../victim.txt"),               # plain ..
])
def test_1_ssp_cannot_write_outside_its_folder(ssp, tmp_path, capsys, source, member):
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


@pytest.mark.parametrize("member, why", [
    ("a\x01b.txt", "control character"), ("dir\\x.txt", "backslash"), ("/etc/x", "absolute path"),
    ("x/../../y", "outside the archive"),
])
def test_1_hostile_member_names_refused_before_anything_is_written(ssp, tmp_path, member, why):
    bad = _rewrite(ssp, tmp_path / "bad.ssp", extra=[(member, b"x")])
    out = tmp_path / "extract"
    with pytest.raises(SspError, match=why):
        load_ssp(bad, extract_dir=out)
    assert not out.exists() or not any(out.rglob("*"))


def test_1_symlink_and_duplicate_members_refused(ssp, tmp_path):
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


def test_1_folder_ssp_pointing_outside_refused_unless_allowed(ssp, tmp_path):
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


# ============================================================ 2. extraction is bounded
def test_2_zip_bomb_refused_before_100_MB_are_read(ssp, tmp_path, capsys):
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


def test_2_lying_header_caught_while_streaming(tmp_path):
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


def test_2_limits_from_environment_and_flags(ssp, tmp_path, capsys, monkeypatch):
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


def test_2_export_refuses_hostile_component_names(built_fmus, fmu_dir, tmp_path):
    from vrtcosim.design import default_system

    s = default_system(fmu_dir)
    s.units["ocean"].name = "../../evil"
    with pytest.raises(SspError, match=r"component name '../../evil'"):
        export_ssp(s, tmp_path / "x.ssp")
    assert list(tmp_path.iterdir()) == []
