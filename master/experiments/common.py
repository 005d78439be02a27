"""Helpers shared by the experiments: regimes, defaults, figure style, tables, provenance.

More: docs/internals.md, section ``vrtcosim.experiments.common``.
"""
from __future__ import annotations

import csv
import json
import math
import platform
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Sequence

import numpy as np

from vrtcosim import __version__
from vrtcosim.design import Design
from vrtcosim.engine.provenance import git_revision, jsonable  # noqa: F401 - jsonable: the one conversion
from vrtcosim.experiments.paper_numbers import PAPER  # noqa: F401 - re-exported
from vrtcosim.experiments.regimes import (  # noqa: F401 - re-exported: the experiments' one import
    REGIME_COLORS,
    REGIME_ORDER,
    REGIMES,
    Regime,
    get_regime,
    regime_name,
)
from vrtcosim.files import make_folder, replace_at_end

# --------------------------------------------------------------------------- physical design


def nozzle_diameter_for(C_v: float, rho: float, stroke_ratio: float) -> float:
    """Inverse of :func:`~vrtcosim_fmus.common.formulas.steady_thrust_coefficient` (C_v of eq. 1; the
    units' formula, ``slug_cv`` with L = (L/D) D): the nozzle diameter D giving C_v at this rho and L/D [m]."""
    if not (math.isfinite(C_v) and C_v > 0):
        raise ValueError(f"'C_v' = {C_v!r} must be > 0 N/Hz2")
    return (16.0 * C_v / (rho * math.pi ** 3 * stroke_ratio ** 2)) ** 0.25


#: the experiments' name for the project's one design type (M, C_d, C_v, f_max, T_max are its properties)
PhysicalDesign = Design


def as_physical_design(design: Any = None) -> Design:
    """The design an experiment starts from: None (the default), a :class:`Design`, or a mapping of its quantities."""
    if design is None:
        return Design()
    if isinstance(design, Design):
        return design
    if isinstance(design, Mapping):
        return Design().update(dict(design))
    raise TypeError(f"a design must be a vrtcosim.design.Design or a mapping of its quantities, not "
                    f"{type(design).__name__}")


# --------------------------------------------------------------------------- output folder, tables


def out_dir(path) -> Path:
    """Create (if needed) and return the output folder; a clear error if it is not a folder, or if it is a
    symlink inside a command's output folder (:func:`vrtcosim.files.make_folder`)."""
    return make_folder(path, "output folder")


def write_table(path, columns: Mapping[str, Sequence], fmt: str = "%.10g") -> Path:
    """Write equal-length columns as a CSV with a header row; returns the path."""
    names = list(columns)
    cols = [list(columns[n]) for n in names]
    n = {len(c) for c in cols}
    if len(n) > 1:
        raise ValueError(f"table {path}: columns of unequal length {sorted(n)}")
    path = Path(path)
    with replace_at_end(path, "w", what="table", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        for row in zip(*cols):
            w.writerow([fmt % v if isinstance(v, (float, np.floating)) else v for v in row])
    return path


def write_rows(path, rows: Sequence[Mapping[str, Any]], fmt: str = "%.10g") -> Path:
    """Write a list of dicts (same keys) as a CSV table."""
    if not rows:
        raise ValueError(f"table {path}: no rows")
    names = list(rows[0])
    return write_table(path, {k: [r[k] for r in rows] for k in names}, fmt)




def write_json(path, data) -> Path:
    path = Path(path)
    with replace_at_end(path, "w", what="output") as f:
        json.dump(jsonable(data), f, indent=2, sort_keys=False)
        f.write("\n")
    return path


# --------------------------------------------------------------------------- provenance


def _git_revision() -> Optional[str]:
    return git_revision()


def versions() -> Dict[str, Optional[str]]:
    """Versions of the packages an experiment's numbers depend on, and the git revision."""
    out: Dict[str, Optional[str]] = {"python": platform.python_version()}
    out["vrtcosim"] = __version__
    for mod in ("numpy", "scipy", "control", "fmpy", "pythonfmu", "matplotlib"):
        try:
            m = __import__(mod)
            out[mod] = getattr(m, "__version__", None)
        except ImportError:
            out[mod] = None
    out["git"] = _git_revision()
    return out


# --------------------------------------------------------------------------- figures


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed), with the experiments' style."""
    import matplotlib

    if matplotlib.get_backend().lower() != "agg":
        matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    plt.rcParams.update({
        "figure.dpi": 110,
        "savefig.dpi": 130,
        "axes.grid": True,
        "grid.alpha": 0.35,
        "axes.spines.top": False,
        "axes.spines.right": False,
        "legend.frameon": False,
        "font.size": 9,
    })
    return plt


def save_figure(fig, path) -> Path:
    path = Path(path)
    fig.tight_layout()
    with replace_at_end(path, "wb", what="figure") as f:
        fig.savefig(f, format=path.suffix.lstrip(".").lower() or "png")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def log_grid(lo: float, hi: float, n: int) -> np.ndarray:
    """n points log-spaced on [lo, hi] (a clear error on a bad range)."""
    if not (lo > 0 and hi > lo and n >= 2):
        raise ValueError(f"frequency grid [{lo}, {hi}] with {n} points: need 0 < lo < hi and n >= 2")
    return np.logspace(math.log10(lo), math.log10(hi), int(n))


__all__ = [
    "Regime", "REGIMES", "REGIME_ORDER", "REGIME_COLORS", "PAPER", "get_regime", "regime_name", "nozzle_diameter_for", "PhysicalDesign",
    "as_physical_design", "out_dir", "write_table", "write_rows", "write_json", "jsonable", "versions", "pyplot",
    "save_figure", "log_grid",
]
