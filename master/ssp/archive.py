"""The files of an SSP (zip archive, folder, bare .ssd) and its resource URIs.

Every archive goes through :mod:`vrtcosim.archive` (checked names, bounded sizes), raising
:class:`~vrtcosim.ssp.xml.SspError` here.
"""
from __future__ import annotations

import atexit
import posixpath
import shutil
import zipfile
from pathlib import Path
from typing import List, Optional
from urllib.parse import unquote, urlparse

from vrtcosim.archive import Limits  # noqa: F401 - re-exported
from vrtcosim.archive import SafeArchive as _SafeArchive
from vrtcosim.archive import safe_extract as _safe_extract
from vrtcosim.files import check_input, read_input
from vrtcosim.ssp.xml import SSD_NAME, SspError


class SafeArchive(_SafeArchive):
    """:class:`vrtcosim.archive.SafeArchive` raising :class:`SspError`."""

    error = SspError


def safe_extract(archive, dest, limits=None):
    return _safe_extract(archive, dest, limits, SafeArchive)


class SspSource:
    """The files of an SSP: a zip archive, an unzipped folder, or the folder of a bare .ssd."""

    def __init__(self, path: Path, limits: Optional[Limits] = None, allow_outside: bool = False):
        self.path = path
        self.zip: Optional[SafeArchive] = None
        self.dir: Optional[Path] = None
        self.ssd = SSD_NAME
        self.allow_outside = allow_outside
        self.limits = limits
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
        elif path.exists():
            check_input(path, what="SSP", error=SspError)  # a FIFO or a device: named as what it is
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
        if not p.exists():
            raise SspError(f"{p}: no such file")
        lim = self.limits or Limits.from_env(error=SspError)
        return read_input(p, what="SSP file", max_bytes=lim.max_member, error=SspError)

    def file(self, name: str, extract_dir: Optional[Path]) -> Path:
        """A filesystem path of the resource (extracted from a zip archive)."""
        if self.zip is None:
            return self._folder_path(name).resolve()
        assert extract_dir is not None
        return self.zip.extract(name, Path(extract_dir) / name)

    def close(self):
        if self.zip is not None:
            self.zip.close()


def resolve_uri(base: str, uri: str, allow_outside: bool = False) -> str:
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


CLEANUP: List[Path] = []


def _cleanup():  # pragma: no cover - at interpreter exit
    for d in CLEANUP:
        shutil.rmtree(d, ignore_errors=True)


atexit.register(_cleanup)
