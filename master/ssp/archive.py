"""The files of an SSP (zip archive, folder, bare .ssd) and resource URIs."""
from __future__ import annotations

import atexit
import json
import math
import posixpath
import shutil
import tempfile
import zipfile
from functools import lru_cache
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple
from urllib.parse import unquote, urlparse

from lxml import etree

from vrtcosim.engine.system import ALGORITHMS, Binding, Connection, Experiment, System, SystemError_, UnitDecl, suggest

from vrtcosim.ssp.xml import SSD_NAME, SspError


class _Source:
    """The files of an SSP: a zip archive, an unzipped folder, or the folder of a bare .ssd."""

    def __init__(self, path: Path):
        self.path = path
        self.zip: Optional[zipfile.ZipFile] = None
        self.dir: Optional[Path] = None
        self.ssd = SSD_NAME
        if path.is_dir():
            self.dir = path
        elif path.is_file() and path.suffix.lower() == ".ssd":
            self.dir = path.parent
            self.ssd = path.name
        elif path.is_file():
            if not zipfile.is_zipfile(path):
                raise SspError(f"{path}: not an SSP archive (not a zip file; an .ssp is a zip holding "
                               f"{SSD_NAME})")
            try:
                self.zip = zipfile.ZipFile(path)
                self.names = set(self.zip.namelist())
            except (zipfile.BadZipFile, OSError) as e:
                raise SspError(f"{path}: not a readable zip archive: {e}") from None
        else:
            raise SspError(f"{path}: no such SSP file or folder")

    def label(self, name: str) -> str:
        if self.zip is not None:
            return f"{self.path}: {name}"
        return str(self.dir / name) if self.dir is not None else name

    def exists(self, name: str) -> bool:
        if self.zip is not None:
            return name in self.names
        return (self.dir / name).is_file()

    def read(self, name: str) -> bytes:
        if self.zip is not None:
            try:
                return self.zip.read(name)
            except KeyError:
                raise SspError(f"{self.label(name)}: not in the archive") from None
            except (zipfile.BadZipFile, OSError) as e:
                raise SspError(f"{self.label(name)}: cannot be read: {e}") from None
        p = self.dir / name
        if not p.is_file():
            raise SspError(f"{p}: no such file")
        return p.read_bytes()

    def file(self, name: str, extract_dir: Optional[Path]) -> Path:
        """A filesystem path of the resource (extracted from a zip archive)."""
        if self.zip is None:
            return (self.dir / name).resolve()
        assert extract_dir is not None
        dest = extract_dir / name
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_bytes(self.read(name))
        return dest

    def close(self):
        if self.zip is not None:
            self.zip.close()



def _resolve_uri(base: str, uri: str) -> str:
    """An SSP resource URI relative to the SSD's folder -> a normalised archive name."""
    p = urlparse(uri)
    if p.scheme == "file":
        return unquote(p.path)
    if p.scheme and len(p.scheme) > 1:
        raise SspError(f"URI scheme '{p.scheme}:' is not supported")
    name = posixpath.normpath(posixpath.join(posixpath.dirname(base), unquote(uri)))
    if name.startswith("../") or name == "..":
        raise SspError(f"'{uri}' points outside the SSP")
    return name


_CLEANUP: List[Path] = []


def _cleanup():  # pragma: no cover - at interpreter exit
    for d in _CLEANUP:
        shutil.rmtree(d, ignore_errors=True)


atexit.register(_cleanup)

