"""The files of an SSP (zip archive, folder, bare .ssd), resource URIs, and safe archive extraction.

Every archive read (an SSP, an FMU) goes through :class:`SafeArchive`: each member name is checked
(no absolute path, no ``..`` leaving the archive, no control characters, no backslash or drive,
no symlink entry, no duplicate after normalisation) and the entry count, the total and per-member
uncompressed sizes and the compression ratio are bounded -- first by the declared sizes, before
anything is written, then by counting the bytes while streaming (a header can lie).  Limits:
:class:`Limits` (environment variables ``VRTCOSIM_ARCHIVE_*``, the ``run`` options ``--archive-*``).
"""
from __future__ import annotations

import atexit
import os
import posixpath
import shutil
import stat
import tempfile
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Dict, List, Optional
from urllib.parse import unquote, urlparse

from vrtcosim.ssp.xml import SSD_NAME, SspError

MiB = 1 << 20


@dataclass
class Limits:
    """Bounds on an archive read; defaults generous for real FMUs (a pythonfmu FMU is ~1 MB)."""

    max_entries: int = 10_000          #: VRTCOSIM_ARCHIVE_MAX_ENTRIES
    max_member: int = 1024 * MiB       #: VRTCOSIM_ARCHIVE_MAX_MEMBER [bytes]
    max_total: int = 4096 * MiB        #: VRTCOSIM_ARCHIVE_MAX_TOTAL [bytes]
    max_ratio: float = 200.0           #: VRTCOSIM_ARCHIVE_MAX_RATIO (uncompressed / compressed)
    ratio_floor: int = 1 * MiB         #: members smaller than this are not ratio-checked

    ENV = {"max_entries": "VRTCOSIM_ARCHIVE_MAX_ENTRIES", "max_member": "VRTCOSIM_ARCHIVE_MAX_MEMBER",
           "max_total": "VRTCOSIM_ARCHIVE_MAX_TOTAL", "max_ratio": "VRTCOSIM_ARCHIVE_MAX_RATIO"}

    @classmethod
    def from_env(cls, environ=None) -> "Limits":
        environ = os.environ if environ is None else environ
        lim = cls()
        for f in fields(cls):
            var = cls.ENV.get(f.name)
            if var and environ.get(var, "").strip():
                text = environ[var].strip()
                try:
                    value = float(text) if f.name == "max_ratio" else int(text)
                except ValueError:
                    raise SspError(f"environment variable {var}={text!r} is not a number") from None
                if not value > 0 or value != value or value == float("inf"):
                    raise SspError(f"environment variable {var}={text!r} must be a finite number > 0")
                setattr(lim, f.name, value)
        return lim


def check_member_name(name: str, archive: str) -> str:
    """The normalised member name, or SspError if it is unsafe (absolute, ``..``, control chars)."""
    where = f"{archive}: member {name!r}"
    if any(ord(c) < 32 or ord(c) == 127 for c in name):
        raise SspError(f"{where}: the name holds a control character")
    if "\\" in name:
        raise SspError(f"{where}: the name holds a backslash")
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        raise SspError(f"{where}: an absolute path")
    norm = posixpath.normpath(name)
    if norm == ".." or norm.startswith("../") or "/../" in f"/{norm}/":
        raise SspError(f"{where}: points outside the archive ('..')")
    return norm + ("/" if name.endswith("/") and norm != "." else "")


class SafeArchive:
    """A zip archive whose member names and sizes have been checked (see the module docstring)."""

    def __init__(self, path: Path, limits: Optional[Limits] = None):
        self.path = Path(path)
        self.limits = limits or Limits.from_env()
        try:
            self.zip = zipfile.ZipFile(self.path)
        except (zipfile.BadZipFile, OSError) as e:
            raise SspError(f"{self.path}: not a readable zip archive: {e}") from None
        try:
            self.members = self._check()
        except BaseException:
            self.zip.close()
            raise

    def _check(self) -> Dict[str, zipfile.ZipInfo]:
        lim, infos = self.limits, self.zip.infolist()
        if len(infos) > lim.max_entries:
            raise SspError(f"{self.path}: {len(infos)} entries, more than the limit {lim.max_entries} "
                           f"(VRTCOSIM_ARCHIVE_MAX_ENTRIES)")
        members: Dict[str, zipfile.ZipInfo] = {}
        total = 0
        for info in infos:
            name = check_member_name(info.orig_filename, str(self.path))
            if stat.S_ISLNK(info.external_attr >> 16):
                raise SspError(f"{self.path}: member {info.orig_filename!r} is a symbolic link")
            if name in members:
                raise SspError(f"{self.path}: member {info.orig_filename!r} appears twice")
            self._check_size(info, info.file_size, info.compress_size)
            total += info.file_size
            if total > lim.max_total:
                raise SspError(f"{self.path}: declared uncompressed total exceeds the limit {lim.max_total} bytes "
                               f"(VRTCOSIM_ARCHIVE_MAX_TOTAL)")
            members[name] = info
        return members

    def _check_size(self, info, size: int, compressed: int) -> None:
        lim = self.limits
        if size > lim.max_member:
            raise SspError(f"{self.path}: member {info.orig_filename!r} is larger than the limit {lim.max_member} "
                           f"bytes (VRTCOSIM_ARCHIVE_MAX_MEMBER)")
        if size > lim.ratio_floor and size > lim.max_ratio * max(compressed, 1):
            raise SspError(f"{self.path}: member {info.orig_filename!r} expands {size / max(compressed, 1):.0f}-fold, "
                           f"more than the limit {lim.max_ratio:g} (VRTCOSIM_ARCHIVE_MAX_RATIO): a zip bomb?")

    @property
    def names(self):
        return set(self.members)

    def _stream(self, name: str, sink) -> int:
        info = self.members[name]
        n = 0
        try:
            with self.zip.open(info) as f:
                while True:
                    chunk = f.read(MiB)
                    if not chunk:
                        break
                    n += len(chunk)
                    if n > info.file_size:
                        raise SspError(f"{self.path}: member {info.orig_filename!r} holds more than its declared "
                                       f"{info.file_size} bytes")
                    self._check_size(info, n, info.compress_size)
                    sink(chunk)
        except (zipfile.BadZipFile, OSError, EOFError) as e:
            raise SspError(f"{self.path}: member {info.orig_filename!r} cannot be read: {e}") from None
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
                raise SspError(f"{self.path}: member {info.orig_filename!r} points outside {dest}")
            if info.is_dir():
                target.mkdir(parents=True, exist_ok=True)
            else:
                self.extract(name, target)
        return dest

    def close(self):
        self.zip.close()


def safe_extract(archive, dest, limits: Optional[Limits] = None) -> Path:
    """Extract an archive (an FMU) to ``dest`` with every check of :class:`SafeArchive`."""
    a = SafeArchive(Path(archive), limits)
    try:
        return a.extract_all(Path(dest))
    finally:
        a.close()


class _Source:
    """The files of an SSP: a zip archive, an unzipped folder, or the folder of a bare .ssd."""

    def __init__(self, path: Path, limits: Optional[Limits] = None, allow_outside: bool = False):
        self.path = path
        self.zip: Optional[SafeArchive] = None
        self.dir: Optional[Path] = None
        self.ssd = SSD_NAME
        self.allow_outside = allow_outside
        if path.is_dir():
            self.dir = path
        elif path.is_file() and path.suffix.lower() == ".ssd":
            self.dir = path.parent
            self.ssd = path.name
        elif path.is_file():
            if not zipfile.is_zipfile(path):
                raise SspError(f"{path}: not an SSP archive (not a zip file; an .ssp is a zip holding "
                               f"{SSD_NAME})")
            self.zip = SafeArchive(path, limits)
            self.names = self.zip.names
        else:
            raise SspError(f"{path}: no such SSP file or folder")

    def label(self, name: str) -> str:
        if self.zip is not None:
            return f"{self.path}: {name}"
        return str(self.dir / name) if self.dir is not None else name

    def exists(self, name: str) -> bool:
        if self.zip is not None:
            return name in self.names
        return self._folder_path(name).is_file()

    def _folder_path(self, name: str) -> Path:
        """A file of a folder SSP; refused if it resolves outside the folder, unless allowed."""
        p = (self.dir / name)
        root = self.dir.resolve()
        real = p.resolve()
        if not self.allow_outside and real != root and root not in real.parents:
            raise SspError(f"{self.label(name)}: resolves to {str(real)!r}, outside the SSP folder {str(root)!r} "
                           f"(allow it with --allow-outside-ssp)")
        return p

    def read(self, name: str) -> bytes:
        if self.zip is not None:
            if name not in self.names:
                raise SspError(f"{self.label(name)}: not in the archive")
            return self.zip.read(name)
        p = self._folder_path(name)
        if not p.is_file():
            raise SspError(f"{p}: no such file")
        return p.read_bytes()

    def file(self, name: str, extract_dir: Optional[Path]) -> Path:
        """A filesystem path of the resource (extracted from a zip archive)."""
        if self.zip is None:
            return self._folder_path(name).resolve()
        assert extract_dir is not None
        return self.zip.extract(name, Path(extract_dir) / name)

    def close(self):
        if self.zip is not None:
            self.zip.close()


def _resolve_uri(base: str, uri: str, allow_outside: bool = False) -> str:
    """An SSP resource URI relative to the SSD's folder -> a normalised archive name.

    ``file:`` URIs are taken as relative paths (``file:x``, ``file:./x``); an absolute one, a host,
    ``..`` leaving the SSP or a control character is refused (``allow_outside``: a folder SSP's
    user accepts absolute and ``..`` paths).
    """
    if any(ord(c) < 32 or ord(c) == 127 for c in uri):
        raise SspError(f"{uri!r} holds a control character")
    p = urlparse(uri)
    if p.scheme == "file":
        if p.netloc:
            raise SspError(f"{uri!r} names a host; only relative resources are supported")
        path = unquote(p.path)
    elif p.scheme and len(p.scheme) > 1:
        raise SspError(f"URI scheme '{p.scheme}:' is not supported")
    else:
        path = unquote(uri)
    if any(ord(c) < 32 or ord(c) == 127 for c in path) or "\\" in path:
        raise SspError(f"{uri!r} holds a control character or a backslash")
    if path.startswith("/") or (len(path) > 1 and path[1] == ":"):
        if allow_outside:
            return path
        raise SspError(f"{uri!r} is an absolute path, outside the SSP")
    name = posixpath.normpath(posixpath.join(posixpath.dirname(base), path))
    if (name.startswith("../") or name == "..") and not allow_outside:
        raise SspError(f"{uri!r} points outside the SSP")
    return name


_CLEANUP: List[Path] = []


def _cleanup():  # pragma: no cover - at interpreter exit
    for d in _CLEANUP:
        shutil.rmtree(d, ignore_errors=True)


atexit.register(_cleanup)
