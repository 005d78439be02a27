"""Provenance shared by every writer: one git revision, one JSON conversion, one sidecar schema.

* :func:`git_revision`: the full commit hash of the source tree, ``<sha>-dirty`` when tracked files
  are modified (git describe's convention), or None outside a checkout.
* :func:`jsonable`: numpy scalars/arrays -> Python, Paths -> str, NaN -> None, +-inf -> "inf"/"-inf"
  (strict JSON), anything else unknown -> repr.
* Sidecar ``outcome`` is one of :data:`OUTCOMES`; ``cleanup_errors`` lists ``{unit, call, message}``
  of what failed while cleaning up.
* :func:`run_provenance`: what a run's sidecar records (system, algorithm and where it came from,
  grid, units, parameters read back by :func:`read_parameters`, seeds, columns).
"""
from __future__ import annotations

import math
import os
import platform
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Dict, Optional

import numpy as np

from vrtcosim import __version__
from vrtcosim.units.api import UnitError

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


def read_parameters(bound, initialized: bool, skip: Optional[str] = None) -> Dict[str, Dict[str, Any]]:
    """Every unit's parameters: read back from the unit once initialized, else the values set."""
    out: Dict[str, Dict[str, Any]] = {}
    for n, p in bound.units.items():
        vals: Dict[str, Any] = {}
        readable = n != skip and not p.unit.fatal and callable(getattr(p.unit, "get_value", None))
        for v in p.vars.values():
            if v.causality not in ("parameter", "calculatedParameter"):
                continue
            val = p.params.get(v.name, v.start)
            if readable and initialized:
                try:
                    val = p.unit.get_value(v.name)
                except (UnitError, ValueError, TypeError):  # the declared value stands in the provenance
                    pass
            vals[v.name] = val
        out[n] = vals
    return out


def run_provenance(ex, parameters: Dict[str, Dict[str, Any]]) -> Dict[str, Any]:
    """What a run's sidecar records about the run ``ex`` (an Execution) besides its outcome."""
    b = ex.bound
    sysm = b.system
    seeds = dict(sysm.seeds)
    for n, vals in parameters.items():
        for k, v in vals.items():
            if "seed" in k.lower():
                seeds[f"{n}.{k}"] = v  # the value applied (read back), not what an annotation claims
    units = {}
    for n, p in b.units.items():
        try:
            prov = dict(p.unit.provenance())
        except Exception as e:  # noqa: BLE001
            prov = {"error": str(e)}
        prov["step_multiple"] = p.m
        units[n] = prov
    d = {
        "vrtcosim_version": __version__,
        "git_revision": git_revision(),
        "python": sys.version.split()[0],
        "platform": platform_info(),
        "system": sysm.name,
        "description": sysm.description,
        "algorithm": b.algorithm.name,
        "algorithm_options": b.algorithm.options,
        "algorithm_source": b.algorithm_source,
        "algorithm_statistics": dict(ex.statistics),
        "order": b.order,
        "start": b.start, "stop": b.stop, "step": b.step_size,
        "start_ns": b.start_ns, "stop_ns": b.stop_ns, "step_ns": b.h_ns,
        "record_interval": b.interval,
        "steps_done": ex.k, "steps_total": b.K,
        "time_reached": ex.time(),
        "real_time": ex.real_time, "rtf": ex.rtf if ex.real_time else None,
        "units": units,
        "parameters": parameters,
        "system_parameters": {k: {"value": v, "unit": u} for k, (v, u) in sysm.parameters.items()},
        "connections": [f"{c.src} -> {c.dst}" for c in b.connections],
        "seeds": seeds,
        "columns": ["time"] + b.record,
        "column_units": {r: b.var(r, "recorded variable")[2].unit for r in b.record},
    }
    d["column_units"]["time"] = "s"
    if ex.realtime_summary is not None:
        d["realtime"] = ex.realtime_summary
    d.update(ex.extra_provenance)
    return d
