"""Results: a numpy structured array, a CSV written as the run goes, a provenance sidecar.

More: docs/internals.md, section ``vrtcosim.engine.recording``.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import stat
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, Iterable, List, Optional, Sequence

import numpy as np

from vrtcosim.engine.provenance import git_revision, jsonable  # noqa: F401 - re-exported
from vrtcosim.errors import VrtcosimError


class OutputError(VrtcosimError, OSError, ValueError):
    """An output that cannot be written safely (locked, an input, a symlink, a device, a write error)."""


def check_output(path, inputs: Iterable = (), what: str = "--out") -> Path:
    """Refuse an output path that is a symlink, an existing non-regular file, or one of ``inputs``."""
    path = Path(path)
    if path.is_symlink():
        raise OutputError(f"{what} {str(path)!r} is a symbolic link; refusing to write through it")
    if path.exists() and not stat.S_ISREG(path.stat().st_mode):
        raise OutputError(f"{what} {str(path)!r} exists and is not a regular file; refusing to replace it")
    for i in inputs:
        if i is None:
            continue
        try:
            same = path.exists() and Path(i).exists() and os.path.samefile(path, i)
        except OSError:
            same = False
        if same:
            raise OutputError(f"{what} {str(path)!r} is an input of this run ({str(i)!r}); refusing to overwrite it")
    return path


def check_column(name: str) -> str:
    """Refuse a CSV column name (from a foreign FMU) that would break the CSV or act as a spreadsheet formula."""
    bad = [c for c in name if c in ',"\r\n' or ord(c) < 32]
    parts = [name] + name.split(".")[1:2]
    if bad or not name or any(p[:1] in "=+-@" for p in parts if p):
        raise ValueError(f"variable name {name!r} cannot be a CSV column (no ',', quotes or control characters, "
                         f"no leading '=', '+', '-', '@')")
    return name


def _holder(path: Path) -> str:
    """'pid N' of the run writing ``path`` (from its sidecar), or 'another process'."""
    try:
        pid = json.loads(sidecar_path(path).read_text(encoding="utf-8")).get("pid")
        return f"pid {int(pid)}" if pid else "another process"
    except (OSError, ValueError, TypeError, AttributeError):
        return "another process"


def _lock(fd: int, path: Path, holder) -> None:
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
        if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            os.close(fd)
            raise OutputError(f"{str(path)!r} is being written by {holder()}") from None
        raise


@contextlib.contextmanager
def lock_folder(folder, what: str = "--out"):
    """Hold an output folder for one writer (a ``.vrtcosim.lock`` file under ``flock``)."""
    folder = Path(folder)
    if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
        raise OutputError(f"{what} {str(folder)!r} is not a folder (or is a symbolic link)")
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    lock = folder / ".vrtcosim.lock"
    fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)

    def holder():
        try:
            return f"pid {int(lock.read_text().strip())}"
        except (OSError, ValueError):
            return "another process"

    _lock(fd, folder, holder)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield folder
    finally:
        with contextlib.suppress(OSError):
            lock.unlink()
        os.close(fd)
        if created:
            with contextlib.suppress(OSError):
                folder.rmdir()  # refused before writing anything: leave no empty folder behind


@contextlib.contextmanager
def replace_at_end(path, mode: str = "wb"):
    """A file object for ``path`` that replaces it only when the block succeeds (mkstemp + rename)."""
    path = check_output(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    try:
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def sidecar_path(csv_path) -> Path:
    return Path(str(csv_path) + ".json")


def _fmt(x) -> str:
    if isinstance(x, float):
        return repr(x)
    if isinstance(x, bool):
        return "1" if x else "0"
    return repr(float(x))


class CsvWriter:
    """Appends rows to a CSV as they come; flushes regularly."""

    def __init__(self, path, columns: Sequence[str], flush_rows: int = 500, flush_s: float = 1.0):
        for col in columns:
            check_column(col)
        self.path = check_output(path)
        if self.path.parent and not self.path.parent.exists():
            self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        _lock(fd, self.path, lambda: _holder(self.path))
        os.ftruncate(fd, 0)
        self._f = os.fdopen(fd, "w", newline="\n", encoding="utf-8")
        self._guard(lambda: (self._f.write(",".join(columns) + "\n"), self._f.flush()))
        self.flush_rows = flush_rows
        self.flush_s = flush_s
        self._pending: List[str] = []
        self._last = time.monotonic()
        self.rows = 0

    def add(self, rows) -> None:
        """Queue rows (sequences of numbers); written when enough are queued or enough time passed."""
        for r in rows:
            self._pending.append(",".join(map(_fmt, r)))
        if len(self._pending) >= self.flush_rows or time.monotonic() - self._last >= self.flush_s:
            self.flush()

    def _guard(self, fn):
        try:
            return fn()
        except OSError as e:
            err = OutputError(f"cannot write {str(self.path)!r}: {e.strerror or e}")
            err.errno = e.errno
            raise err from None

    def flush(self) -> None:
        if self._pending:
            text = "\n".join(self._pending) + "\n"
            self._guard(lambda: (self._f.write(text), self._f.flush()))
            self.rows += len(self._pending)
            self._pending.clear()
        try:
            os.fsync(self._f.fileno())
        except OSError:
            pass
        self._last = time.monotonic()

    def close(self) -> None:
        """Flush and release the file (the lock goes with it), even when the flush fails."""
        if self._f is not None and not self._f.closed:
            try:
                self.flush()
            finally:
                self._pending.clear()
                with contextlib.suppress(OSError):
                    self._f.close()


def to_structured(columns: Sequence[str], rows: Sequence[Sequence[float]]) -> np.ndarray:
    """Rows -> structured array with one float64 field per column (first ``time``)."""
    dtype = np.dtype([(c, np.float64) for c in columns])
    if not rows:
        return np.zeros(0, dtype=dtype)
    flat = np.asarray(rows, dtype=np.float64).reshape(len(rows), len(columns))
    out = np.empty(len(rows), dtype=dtype)
    for i, c in enumerate(columns):
        out[c] = flat[:, i]
    return out


def read_csv(path) -> np.ndarray:
    """A results CSV -> structured array (exact: the values were written with repr)."""
    path = Path(path)
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip()
        if not header:
            raise ValueError(f"'{path}' is empty (no header line)")
        cols = header.split(",")
        rows = []
        for n, line in enumerate(f, start=2):
            line = line.strip()
            if not line:
                continue
            parts = line.split(",")
            if len(parts) != len(cols):
                raise ValueError(f"'{path}' line {n}: {len(parts)} values for {len(cols)} columns")
            try:
                rows.append([float(p) for p in parts])
            except ValueError:
                raise ValueError(f"'{path}' line {n}: not a number in {line[:60]!r}") from None
    return to_structured(cols, rows)


class Sidecar:
    """A run's JSON sidecar: created at a reserved size, then rewritten in place (no new disk space)."""

    def __init__(self, path, reserve: int = 1 << 16):
        self.path = check_output(path, what="sidecar")
        self.reserve = reserve
        self._f = None

    def write(self, data: Dict[str, Any]) -> None:
        text = (json.dumps(jsonable(data), indent=2, sort_keys=False) + "\n").encode()
        if self._f is None:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_TRUNC, 0o644)
            self._f = os.fdopen(fd, "r+b")
            self.size = max(self.reserve, 2 * len(text))
            self._f.write(b" " * self.size)  # reserve the space now, while there is some
        if len(text) > self.size:  # pragma: no cover - more than twice the first write
            self.size = len(text)
        self._f.seek(0)
        self._f.write(text + b" " * (self.size - len(text)))
        self._f.flush()
        with contextlib.suppress(OSError):
            os.fsync(self._f.fileno())

    def close(self) -> None:
        if self._f is not None:
            with contextlib.suppress(OSError):
                self._f.close()
            self._f = None


def read_sidecar(csv_path) -> Optional[Dict[str, Any]]:
    p = sidecar_path(csv_path)
    if not p.exists():
        return None
    with open(p, encoding="utf-8") as f:
        return json.load(f)
