"""Provenance shared by every writer: one git revision, one JSON conversion, one sidecar schema.

* :func:`git_revision`: the full commit hash of the source tree, ``<sha>-dirty`` when tracked files
  are modified (git describe's convention), or None outside a checkout.
* :func:`jsonable`: numpy scalars/arrays -> Python, Paths -> str, NaN -> None, +-inf -> "inf"/"-inf"
  (strict JSON), anything else unknown -> repr.
* Sidecar ``outcome`` is one of :data:`OUTCOMES`; ``cleanup_errors`` lists ``{unit, call, message}``
  of what failed while cleaning up.
"""
from __future__ import annotations

import math
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Dict, Optional

import numpy as np

#: every outcome a run's sidecar can carry (``running`` while it goes)
OUTCOMES = ("completed", "failed", "interrupted", "terminated", "stopped")

_git_cache: Dict[str, Optional[str]] = {}


def git_revision(where=None) -> Optional[str]:
    """``<sha>`` or ``<sha>-dirty`` of the source tree the package runs from, or None."""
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


def jsonable(x: Any) -> Any:
    """``x`` with everything strict JSON cannot hold converted (see the module docstring)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    if isinstance(x, Path):
        return str(x)
    try:

        if isinstance(x, Mapping):
            return {str(k): jsonable(v) for k, v in x.items()}
    except ImportError:  # pragma: no cover
        pass
    return repr(x)


def cleanup_error(unit: Optional[str], call: str, exc: BaseException) -> Dict[str, Any]:
    """One entry of a sidecar's ``cleanup_errors``."""
    return {"unit": unit, "call": call, "message": str(exc).strip() or type(exc).__name__}
