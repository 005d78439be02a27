"""Archive bounds that cannot be sidestepped: the ratio applies to the archive as a whole, not only to
members over 1 MiB, and a FIFO named as an archive is a message, not a hang."""
import os
import zipfile

import pytest

from vrtcosim.archive import ArchiveError, Limits, MiB, SafeArchive, safe_extract


def _many_small(path, n=64):
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for i in range(n):
            z.writestr(f"resources/m{i:04d}.bin", b"\0" * (MiB - 1))  # each just under the 1 MiB floor
    return path


def test_many_members_just_under_the_floor_are_refused_in_all(tmp_path):
    a = _many_small(tmp_path / "bomb.ssp")
    assert a.stat().st_size < 1 * MiB  # 64 MiB of zeros in well under 1 MiB
    out = tmp_path / "x"
    with pytest.raises(ArchiveError, match=r"bomb\.ssp: its 64 members expand \d+-fold in all .* more than the limit "
                                           r"200 \(VRTCOSIM_ARCHIVE_MAX_RATIO\): a zip bomb\?"):
        safe_extract(a, out)
    assert not out.exists() or not any(out.rglob("*"))  # refused before a byte was written


def test_the_streamed_total_is_bounded_too(tmp_path):
    a = _many_small(tmp_path / "b.ssp", n=4)
    lim = Limits(max_ratio=1e9, max_total=10 * MiB)
    s = SafeArchive(a, lim)  # declared total 4 MiB: passes; then the bytes are counted across members
    try:
        s.limits = Limits(max_ratio=1e9, max_total=2 * MiB)
        with pytest.raises(ArchiveError, match="the members read so far hold .* more than the limits allow"):
            for name in sorted(s.names):
                s.read(name)
    finally:
        s.close()


def test_a_fifo_named_as_an_archive_is_a_message(tmp_path):
    f = tmp_path / "s.ssp"
    os.mkfifo(f)
    with pytest.raises(ArchiveError, match=r"archive '.*s\.ssp' is a FIFO, not a regular file"):
        SafeArchive(f)
