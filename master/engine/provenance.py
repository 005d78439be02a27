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
import os
import platform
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
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    return repr(x)


_platform_cache: Dict[str, Any] = {}


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux, else what platform reports), or "unknown"."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def blas_info() -> Dict[str, Any]:
    """numpy's BLAS: library, version and the kernel it chose for this CPU (threadpoolctl where installed).

    The kernel decides the last bits of matrix products, so two result files from different machines
    are comparable only knowing it (docs/fmus.md).
    """
    out: Dict[str, Any] = {"library": "unknown", "version": None, "kernel": "unknown"}
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        out["library"], out["version"] = blas.get("name", "unknown"), blas.get("version")
    except (TypeError, KeyError, AttributeError):  # numpy < 1.26 has no mode="dicts"
        pass
    try:
        import threadpoolctl
    except ImportError:
        return out
    for lib in threadpoolctl.threadpool_info():
        if lib.get("user_api") == "blas" and "numpy" in str(lib.get("filepath", "")):
            out.update(library=lib.get("internal_api", out["library"]), version=lib.get("version", out["version"]),
                       kernel=lib.get("architecture") or "unknown")
            break
    return out


def platform_info() -> Dict[str, Any]:
    """What decides a result's last bits besides the code: CPU, BLAS kernel, numpy, overrides in force."""
    if not _platform_cache:
        _platform_cache.update({
            "cpu": cpu_model(), "machine": platform.machine(), "numpy": np.__version__, "blas": blas_info(),
            "overrides": {k: os.environ[k] for k in ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES")
                          if k in os.environ}})
    return dict(_platform_cache)


def cleanup_error(unit: Optional[str], call: str, exc: BaseException) -> Dict[str, Any]:
    """One entry of a sidecar's ``cleanup_errors``."""
    return {"unit": unit, "call": call, "message": str(exc).strip() or type(exc).__name__}
