"""Reading untrusted zip archives (FMUs, SSPs) safely.

Each member name is checked (no absolute path, no ``..`` leaving the archive, no control
characters, no backslash or drive, no symlink entry, no duplicate after normalisation) and the
entry count, the total and per-member uncompressed sizes and the compression ratio are bounded --
first by the declared sizes, before anything is written, then by counting the bytes while
streaming (a header can lie).  Limits: :class:`Limits` (environment variables
``VRTCOSIM_ARCHIVE_*``, the ``run`` options ``--archive-*``).
"""
from __future__ import annotations

import os
import posixpath
import stat
import tempfile
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Dict, List, Optional

from vrtcosim.errors import VrtcosimError
from vrtcosim.files import InputError, check_input


class ArchiveError(VrtcosimError, ValueError):
    """An archive that is unreadable or unsafe to extract (one line naming the file and member)."""


MiB = 1 << 20


@dataclass
class Limits:
    """Bounds on an archive read; defaults generous for real FMUs (a pythonfmu FMU is ~1 MB)."""

    max_entries: int = 10_000          #: VRTCOSIM_ARCHIVE_MAX_ENTRIES
    max_member: int = 1024 * MiB       #: VRTCOSIM_ARCHIVE_MAX_MEMBER [bytes]
    max_total: int = 4096 * MiB        #: VRTCOSIM_ARCHIVE_MAX_TOTAL [bytes]
    max_ratio: float = 200.0           #: VRTCOSIM_ARCHIVE_MAX_RATIO (uncompressed / compressed)
    ratio_floor: int = 1 * MiB         #: members (and archives, in all) smaller than this are not ratio-checked

    ENV = {"max_entries": "VRTCOSIM_ARCHIVE_MAX_ENTRIES", "max_member": "VRTCOSIM_ARCHIVE_MAX_MEMBER",
           "max_total": "VRTCOSIM_ARCHIVE_MAX_TOTAL", "max_ratio": "VRTCOSIM_ARCHIVE_MAX_RATIO"}

    @classmethod
    def from_env(cls, environ=None, error: type = None) -> "Limits":
        error = error or ArchiveError
        environ = os.environ if environ is None else environ
        lim = cls()
        for f in fields(cls):
            var = cls.ENV.get(f.name)
            if var and environ.get(var, "").strip():
                text = environ[var].strip()
                try:
                    value = float(text) if f.name == "max_ratio" else int(text)
                except ValueError:
                    raise error(f"environment variable {var}={text!r} is not a number") from None
                if not value > 0 or value != value or value == float("inf"):
                    raise error(f"environment variable {var}={text!r} must be a finite number > 0")
                setattr(lim, f.name, value)
        return lim


def check_member_name(name: str, archive: str, error: type = None) -> str:
    """The normalised member name, or ``error`` if it is unsafe (absolute, ``..``, control chars)."""
    error = error or ArchiveError
    where = f"{archive}: member {name!r}"
    if any(ord(c) < 32 or ord(c) == 127 for c in name):
        raise error(f"{where}: the name holds a control character")
    if "\\" in name:
        raise error(f"{where}: the name holds a backslash")
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        raise error(f"{where}: an absolute path")
    norm = posixpath.normpath(name)
    if norm == ".." or norm.startswith("../") or "/../" in f"/{norm}/":
        raise error(f"{where}: points outside the archive ('..')")
    return norm + ("/" if name.endswith("/") and norm != "." else "")


class SafeArchive:
    """A zip archive whose member names and sizes have been checked (see the module docstring)."""

    error: type = None  # the exception raised (default ArchiveError; SSP import raises SspError)

    def __init__(self, path: Path, limits: Optional[Limits] = None):
        self.path = Path(path)
        self.error = type(self).error or ArchiveError
        self.limits = limits or Limits.from_env(error=self.error)
        self._streamed = 0
        try:
            check_input(self.path, what="archive")  # a regular file: a FIFO or a device is a message, not a hang
        except InputError as e:
            raise self.error(str(e)) from None
        try:
            self.zip = zipfile.ZipFile(self.path)
        except (zipfile.BadZipFile, OSError) as e:
            raise self.error(f"{self.path}: not a readable zip archive: {e}") from None
        try:
            self.members = self._check()
        except BaseException:
            self.zip.close()
            raise

    def _check(self) -> Dict[str, zipfile.ZipInfo]:
        lim, infos = self.limits, self.zip.infolist()
        if len(infos) > lim.max_entries:
            raise self.error(f"{self.path}: {len(infos)} entries, more than the limit {lim.max_entries} "
                           f"(VRTCOSIM_ARCHIVE_MAX_ENTRIES)")
        members: Dict[str, zipfile.ZipInfo] = {}
        total = 0
        for info in infos:
            name = check_member_name(info.orig_filename, str(self.path), self.error)
            if stat.S_ISLNK(info.external_attr >> 16):
                raise self.error(f"{self.path}: member {info.orig_filename!r} is a symbolic link")
            if name in members:
                raise self.error(f"{self.path}: member {info.orig_filename!r} appears twice")
            self._check_size(info, info.file_size, info.compress_size)
            total += info.file_size
            if total > lim.max_total:
                raise self.error(f"{self.path}: declared uncompressed total exceeds the limit {lim.max_total} bytes "
                               f"(VRTCOSIM_ARCHIVE_MAX_TOTAL)")
            members[name] = info
        packed = sum(i.compress_size for i in infos)
        if total > lim.ratio_floor and total > lim.max_ratio * max(packed, 1):
            raise self.error(f"{self.path}: its {len(infos)} members expand {total / max(packed, 1):.0f}-fold in all "
                             f"({total} bytes from {packed}), more than the limit {lim.max_ratio:g} "
                             f"(VRTCOSIM_ARCHIVE_MAX_RATIO): a zip bomb?")
        self._packed = packed
        return members

    def _check_size(self, info, size: int, compressed: int) -> None:
        lim = self.limits
        if size > lim.max_member:
            raise self.error(f"{self.path}: member {info.orig_filename!r} is larger than the limit {lim.max_member} "
                           f"bytes (VRTCOSIM_ARCHIVE_MAX_MEMBER)")
        if size > lim.ratio_floor and size > lim.max_ratio * max(compressed, 1):
            raise self.error(f"{self.path}: member {info.orig_filename!r} expands {size / max(compressed, 1):.0f}-fold, "
                           f"more than the limit {lim.max_ratio:g} (VRTCOSIM_ARCHIVE_MAX_RATIO): a zip bomb?")

    @property
    def names(self):
        return set(self.members)

    def _stream(self, name: str, sink) -> int:
        info = self.members[name]
        n = 0
        lim = self.limits
        try:
            with self.zip.open(info) as f:
                while True:
                    chunk = f.read(MiB)
                    if not chunk:
                        break
                    n += len(chunk)
                    if n > info.file_size:
                        raise self.error(f"{self.path}: member {info.orig_filename!r} holds more than its declared "
                                       f"{info.file_size} bytes")
                    self._check_size(info, n, info.compress_size)
                    self._streamed += len(chunk)  # archive-wide, over every member read (a header can lie)
                    if self._streamed > lim.max_total or (self._streamed > lim.ratio_floor
                                                          and self._streamed > lim.max_ratio * max(self._packed, 1)):
                        raise self.error(f"{self.path}: the members read so far hold {self._streamed} bytes, more "
                                         f"than the limits allow (VRTCOSIM_ARCHIVE_MAX_TOTAL, _MAX_RATIO)")
                    sink(chunk)
        except (zipfile.BadZipFile, OSError, EOFError) as e:
            raise self.error(f"{self.path}: member {info.orig_filename!r} cannot be read: {e}") from None
        return n

    def read(self, name: str) -> bytes:
        parts: List[bytes] = []
        self._stream(name, parts.append)
        return b"".join(parts)

    def extract(self, name: str, dest: Path) -> Path:
        """Stream one checked member to ``dest`` (a new file; removed again if the member is refused)."""
        dest.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=dest.parent, prefix=".part-")
        try:
            with os.fdopen(fd, "wb") as out:
                self._stream(name, out.write)
            os.replace(tmp, dest)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return dest

    def extract_all(self, dest: Path) -> Path:
        """Every member under ``dest`` (all names were checked to stay inside it)."""
        dest = Path(dest)
        root = dest.resolve()
        for name, info in self.members.items():
            target = (dest / name)
            if not str(target.resolve()).startswith(str(root) + os.sep) and target.resolve() != root:
                raise self.error(f"{self.path}: member {info.orig_filename!r} points outside {dest}")
            if info.is_dir():
                target.mkdir(parents=True, exist_ok=True)
            else:
                self.extract(name, target)
        return dest

    def close(self):
        self.zip.close()


def safe_extract(archive, dest, limits: Optional[Limits] = None, cls: type = None) -> Path:
    """Extract an archive (an FMU) to ``dest`` with every check of :class:`SafeArchive`."""
    a = (cls or SafeArchive)(Path(archive), limits)
    try:
        return a.extract_all(Path(dest))
    finally:
        a.close()
