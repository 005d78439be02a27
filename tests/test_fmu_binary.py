"""An FMU's shared library is checked before dlopen: a truncated or foreign binary is a message naming
the FMU and its member, the sidecar says failed (before: SIGBUS, no message, the sidecar left running)."""
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from vrtcosim.archive import ArchiveError, check_elf


def _so(built_fmus, tmp_path) -> Path:
    with zipfile.ZipFile(built_fmus["ocean"]) as z:
        name = next(n for n in z.namelist() if n.startswith("binaries/") and n.endswith(".so"))
        p = tmp_path / "Ocean.so"
        p.write_bytes(z.read(name))
    return p


def test_a_good_binary_passes(built_fmus, tmp_path):
    assert check_elf(_so(built_fmus, tmp_path))


@pytest.mark.parametrize("edit, msg", [
    (lambda b: b[: len(b) // 3], "is truncated"),
    (lambda b: b[:40], "is not an ELF shared library|is truncated"),
    (lambda b: b"MZ" + b[2:], "no ELF header"),
    (lambda b: b[:4] + bytes([1]) + b[5:], "is a 32-bit binary; this process is 64-bit"),
    (lambda b: b[:18] + bytes([40, 0]) + b[20:], "is built for another architecture \\(ELF machine 40"),
    (lambda b: b[:16] + bytes([2, 0]) + b[18:], "is not a shared object \\(ELF type 2\\)"),
])
def test_a_broken_or_foreign_binary_is_named(built_fmus, tmp_path, edit, msg):
    p = _so(built_fmus, tmp_path)
    p.write_bytes(edit(p.read_bytes()))
    with pytest.raises(ArchiveError, match=msg):
        check_elf(p)


def test_a_truncated_fmu_binary_is_a_message_not_a_signal(built_fmus, tmp_path):
    d = tmp_path / "fmus"
    d.mkdir()
    for p in built_fmus.values():
        shutil.copy(p, d / p.name)
    with zipfile.ZipFile(built_fmus["ocean"]) as zin, zipfile.ZipFile(d / "Ocean.fmu", "w") as zout:
        for i in zin.infolist():
            data = zin.read(i)
            zout.writestr(i, data[: len(data) // 3] if i.filename.endswith(".so") else data)
    csv = tmp_path / "r.csv"
    r = subprocess.run([sys.executable, "-m", "vrtcosim", "run", "--fmu-dir", str(d), "--stop", "0.1", "--out",
                        str(csv)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "unit 'ocean': load failed: Ocean.fmu: binaries/linux64/Ocean.so is truncated" \
        in r.stderr, (r.returncode, r.stderr)
    side = json.loads(Path(str(csv) + ".json").read_text())
    assert side["outcome"] == "failed" and "is truncated" in side["message"] and side["rows"] == 0
