"""Results: a numpy structured array, a CSV written as the run goes, a provenance sidecar.

CSV format: a header ``time,unit.variable,...`` and one row per record
interval, every value written with Python's shortest round-trip ``repr``
(reading the CSV back gives the same doubles).  Rows are written in batches
and flushed at least every ``flush_s`` seconds of wall time (and every
``flush_rows`` rows), so a crash or Ctrl-C leaves the rows so far on disk.

The sidecar ``<csv>.json`` holds the provenance (package and FMU versions,
GUIDs and file hashes, git revision, every parameter of every unit, seeds,
algorithm, step, start/stop, wall time) and the outcome: ``running`` while
the run goes, then ``completed``, ``failed`` (with the message) or
``interrupted``.  It is rewritten atomically.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np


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
        self.path = Path(path)
        if self.path.parent and not self.path.parent.exists():
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "w", newline="\n", encoding="utf-8")
        self._f.write(",".join(columns) + "\n")
        self._f.flush()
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

    def flush(self) -> None:
        if self._pending:
            self._f.write("\n".join(self._pending) + "\n")
            self.rows += len(self._pending)
            self._pending.clear()
        self._f.flush()
        try:
            os.fsync(self._f.fileno())
        except OSError:
            pass
        self._last = time.monotonic()

    def close(self) -> None:
        if self._f is not None and not self._f.closed:
            self.flush()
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


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return repr(x)
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    if isinstance(x, Path):
        return str(x)
    return repr(x)


def write_json_atomic(path, data: Dict[str, Any]) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(_jsonable(data), f, indent=2, sort_keys=False)
        f.write("\n")
    os.replace(tmp, path)


_git_cache: Dict[str, Optional[str]] = {}


def git_revision(where=None) -> Optional[str]:
    """``git describe --always --dirty`` of the source tree the package runs from, or None."""
    where = str(where or Path(__file__).resolve().parent)
    if where in _git_cache:
        return _git_cache[where]
    rev = None
    try:
        r = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, timeout=5)
        if r.returncode == 0:
            rev = r.stdout.strip()
            d = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=where,
                               capture_output=True, text=True, timeout=5)
            if d.returncode == 0 and d.stdout.strip():
                rev += "-dirty"
    except (OSError, subprocess.SubprocessError):
        rev = None
    _git_cache[where] = rev
    return rev


def read_sidecar(csv_path) -> Optional[Dict[str, Any]]:
    p = sidecar_path(csv_path)
    if not p.exists():
        return None
    with open(p, encoding="utf-8") as f:
        return json.load(f)
