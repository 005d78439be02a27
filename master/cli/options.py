"""What the subcommands share: the one stderr printer, argparse value types, and the option groups
(the FMU folder, the Dask options, the progress bar) written once.

Light on purpose: ``vrtcosim --help`` imports it.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Callable, List, Optional

DEFAULT_FMU_DIR = Path("build/fmus")


# --------------------------------------------------------------------------- the printer


def say(msg: str) -> None:
    """The console script's one printer for progress and notes: a line on stderr, flushed."""
    print(msg, file=sys.stderr, flush=True)


def say_as(command: str) -> Callable[[str], None]:
    """:func:`say` with ``vrtcosim COMMAND: `` before each line."""
    return lambda msg: say(f"vrtcosim {command}: {msg}")


# --------------------------------------------------------------------------- value types


def _whole(text: str, minimum: int, note: str = "") -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v < minimum:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= {minimum}{note}")
    return v


def positive_int(text: str) -> int:
    """argparse type: a whole number >= 1."""
    return _whole(text, 1)


def workers(text: str) -> int:
    """argparse type of --workers: a whole number >= 0 (0: serial, no Dask)."""
    return _whole(text, 0, " (0 = serial, no Dask)")


def scheduler(text: str) -> str:
    """argparse type of --scheduler: an address with a scheme (tcp://HOST:PORT)."""
    if "://" not in text:
        raise argparse.ArgumentTypeError(f"{text!r}: give the scheduler's address as tcp://HOST:PORT")
    return text


def positive_list(text: str) -> List[float]:
    """argparse type: a comma-separated list of finite numbers > 0."""
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers") from None
    if not vals or any(not (math.isfinite(v) and v > 0) for v in vals):
        raise argparse.ArgumentTypeError(f"{text!r}: every value must be > 0")
    return vals


def thruster_pairs(text: str) -> int:
    """argparse type of --thruster-pairs: an integer in [1, MAX_THRUSTER_PAIRS]."""
    from vrtcosim.design import MAX_THRUSTER_PAIRS

    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 1 <= n <= MAX_THRUSTER_PAIRS:
        raise argparse.ArgumentTypeError(f"{text!r} must be in [1, {MAX_THRUSTER_PAIRS}]")
    return n


# --------------------------------------------------------------------------- option groups


def add_fmu_dir(p: argparse.ArgumentParser, default: Optional[Path] = DEFAULT_FMU_DIR,
                what: str = "missing or stale ones are built") -> None:
    """``--fmu-dir``: the folder with the built FMUs."""
    p.add_argument("--fmu-dir", type=Path, default=default,
                   help=f"folder with the built FMUs (default {DEFAULT_FMU_DIR}; {what})")


def add_progress(p: argparse.ArgumentParser) -> None:
    """``--no-progress``."""
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_dask(p: argparse.ArgumentParser, default_workers: int = 2) -> None:
    """``--workers N`` | ``--scheduler tcp://HOST:PORT`` (one or the other), ``--fmu-dir``, ``--no-progress``."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=workers, default=default_workers,
                   help=f"local Dask worker processes, one thread each (default {default_workers}; 0 = serial, "
                        "no Dask)")
    g.add_argument("--scheduler", type=scheduler, default=None, metavar="tcp://HOST:PORT",
                   help="run on an existing Dask cluster instead of a local one")
    add_fmu_dir(p)
    add_progress(p)


__all__ = ["DEFAULT_FMU_DIR", "say", "say_as", "positive_int", "workers", "scheduler", "positive_list", "thruster_pairs",
           "add_fmu_dir", "add_progress", "add_dask"]
