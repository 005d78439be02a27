"""Results: a numpy structured array, a CSV written as the run goes, a provenance sidecar.

More: docs/internals.md, section ``vrtcosim.engine.recording``.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import stat
import time
import unicodedata
from pathlib import Path
from typing import Any, Dict, Iterable, List, Optional, Sequence

import numpy as np

from vrtcosim.engine.provenance import git_revision, jsonable  # noqa: F401 - re-exported
from vrtcosim.files import (  # noqa: F401 - re-exported: the one safe writer lives in vrtcosim.files
    OutputError,
    StreamFile,
    check_output,
    lock_folder,
    open_input,
    output_folder,
    read_text,
    replace_at_end,
)


def check_run_output(path, inputs: Iterable = (), what: str = "--out") -> Path:
    """A run's CSV and its sidecar ``<csv>.json``: neither an input of the run nor the other's file."""
    path = check_output(path, inputs, what)
    side = sidecar_path(path)
    check_output(side, inputs, "sidecar", outputs=[(path, what)])
    return path


def check_column(name: str) -> str:
    """Refuse a CSV column name (from a foreign FMU) that would break the CSV or act as a spreadsheet formula."""
    bad = [c for c in name if c in ',"\r\n' or ord(c) < 32
           or unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp") or (unicodedata.category(c) == "Zs" and c != " ")]
    parts = [name] + name.split(".")[1:2]
    if bad or not name or any(p[:1] in "=+-@" for p in parts if p):
        raise ValueError(f"variable name {name!r} cannot be a CSV column (no ',', quotes, control or invisible "
                         f"formatting characters such as bidi controls or no-break spaces, no leading '=', '+', '-', "
                         f"'@')")
    return name


def _holder(path: Path) -> str:
    """'pid N' of the run writing ``path`` (from its sidecar), or 'another process'."""
    try:
        pid = json.loads(sidecar_path(path).read_text(encoding="utf-8")).get("pid")
        return f"pid {int(pid)}" if pid else "another process"
    except (OSError, ValueError, TypeError, AttributeError):
        return "another process"


def sidecar_path(csv_path) -> Path:
    return Path(str(csv_path) + ".json")


def _fmt(x) -> str:
    if isinstance(x, float):
        return repr(x)
    if isinstance(x, bool):
        return "1" if x else "0"
    return repr(float(x))


class CsvWriter:
    """Appends rows to a CSV as they come, in whole rows; flushes regularly.

    ``rows`` is the number of rows on disk: a write error cuts the file back to the last whole row
    (:class:`vrtcosim.files.StreamFile`), so the sidecar can state what a reader will find.
    """

    def __init__(self, path, columns: Sequence[str], flush_rows: int = 500, flush_s: float = 1.0):
        for col in columns:
            check_column(col)
        self.path = check_output(path)
        self._f = StreamFile(self.path, holder=lambda: _holder(self.path))
        self._f.write_rows([",".join(columns)], count=False)
        self.flush_rows = flush_rows
        self.flush_s = flush_s
        self._pending: List[str] = []
        self._last = time.monotonic()

    @property
    def rows(self) -> int:
        """Rows on disk."""
        return self._f.rows

    def add(self, rows) -> None:
        """Queue rows (sequences of numbers); written when enough are queued or enough time passed."""
        for r in rows:
            self._pending.append(",".join(map(_fmt, r)))
        if len(self._pending) >= self.flush_rows or time.monotonic() - self._last >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        if self._pending:
            lines, self._pending = self._pending, []
            try:
                self._f.write_rows(lines)
            except OutputError:
                self._pending = lines + self._pending  # not on disk: kept, the sidecar does not count them
                raise
        self._f.sync()
        self._last = time.monotonic()

    def close(self) -> None:
        """Flush and release the file (the lock goes with it), even when the flush fails."""
        if not self._f.closed:
            try:
                self.flush()
            finally:
                self._pending.clear()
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
    with open_input(path, what="results CSV") as raw:
        f = io.TextIOWrapper(raw.f, encoding="utf-8-sig")  # a BOM (a spreadsheet's "CSV UTF-8") tolerated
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
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, 0o644)
            except OSError as e:
                raise OutputError(f"cannot open sidecar {str(self.path)!r}: {e.strerror or e}") from None
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                os.close(fd)
                raise OutputError(f"sidecar {str(self.path)!r} is not a regular file; refusing to write it")
            os.set_blocking(fd, True)
            os.ftruncate(fd, 0)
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
    return json.loads(read_text(p, what="sidecar", max_bytes=64 << 20))
