"""The experiments ``vrtcosim reproduce`` runs besides the sweeps, and their settings.

``EXPERIMENTS``: name -> runner(out_dir: Path, args) -> summary dict; ``args``
is any object with the experiment's settings as attributes (an argparse
namespace or a ``SimpleNamespace``; a missing attribute takes the default).
The CLI (:mod:`vrtcosim.cli.reproduce`) and the sweep task
(:func:`vrtcosim.experiments.reproduce.experiment_task`) both read it; this
module imports nothing from the CLI.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Dict

from vrtcosim.experiments.filter_design import filter_design
from vrtcosim.experiments.transient import DEFAULT_LEVELS_N, transient

#: experiments that ``vrtcosim reproduce`` runs as single tasks: name -> runner(out_dir, args) -> summary dict
EXPERIMENTS: Dict[str, Callable[[Path, Any], Dict[str, Any]]] = {}


def experiment(name: str):
    """Register ``fn(out_dir, args) -> summary`` under ``name``."""
    def deco(fn):
        EXPERIMENTS[name] = fn
        return fn

    return deco


def _fmu_or_none(fmu_dir, name: str):
    f = Path(fmu_dir) / name
    return f if f.is_file() else None


@experiment("transient")
def run_transient(out: Path, args) -> Dict[str, Any]:
    """Figs. 6-9 through the Thruster FMU (settings: fmu_dir, levels, rate, seed, noise, records)."""
    fmu = _fmu_or_none(getattr(args, "fmu_dir", Path("build/fmus")), "Thruster.fmu")
    return transient(out, fmu=fmu, levels_N=getattr(args, "levels", None) or DEFAULT_LEVELS_N,
                     sample_rate=getattr(args, "rate", 10_000.0), seed=getattr(args, "seed", 1),
                     noise_std=getattr(args, "noise", 0.01), records=getattr(args, "records", 1))


@experiment("filter_design")
def run_filter_design(out: Path, args) -> Dict[str, Any]:
    """Fig. 16 (settings: wind_speed, depth, fraction)."""
    return filter_design(out, wind_speed=getattr(args, "wind_speed", None), depth=getattr(args, "depth", None),
                         fraction=getattr(args, "fraction", 0.95))


__all__ = ["EXPERIMENTS", "experiment", "run_transient", "run_filter_design"]
