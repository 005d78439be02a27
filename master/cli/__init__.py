"""The ``vrtcosim`` console script.

Every subcommand reports bad input as one line ``vrtcosim <cmd>: error: ...``
and a non-zero exit status, never a bare traceback (``--debug`` shows it).
Subcommands register themselves through :data:`COMMANDS`: a function that
adds its arguments to a sub-parser and returns the function to call.
"""
from __future__ import annotations

import argparse
import sys
import traceback
from pathlib import Path
from typing import Callable, Dict

from vrtcosim import __version__
from vrtcosim.errors import VrtcosimError
from vrtcosim.units.models import MODELS, ModelRegistryError
from vrtcosim_fmus import MODELS as PRODUCT_MODELS


class UserError(VrtcosimError):
    """An error caused by the user's input: printed as one line, exit 2."""


def _number(text: str, ok, what: str) -> float:
    import math

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(v) and ok(v)):
        raise argparse.ArgumentTypeError(f"{text!r} must be {what}")
    return v


def positive(text: str) -> float:
    """argparse type: a finite number > 0."""
    return _number(text, lambda v: v > 0, "> 0")


def nonnegative(text: str) -> float:
    """argparse type: a finite number >= 0."""
    return _number(text, lambda v: v >= 0, ">= 0")


# name -> (help, setup(parser) -> handler(args) -> int)
COMMANDS: Dict[str, tuple] = {}


def command(name: str, help: str):
    def deco(setup: Callable):
        COMMANDS[name] = (help, setup)
        return setup

    return deco


@command("build", f"build the FMUs of the product's models ({', '.join(PRODUCT_MODELS.values())}) and validate "
                  f"them; --unit NAME builds one model, a registered one too")
def _setup_build(p: argparse.ArgumentParser):
    p.add_argument("--out", type=Path, default=Path("build/fmus"), help="output folder (default build/fmus)")
    p.add_argument("--unit", action="append", choices=list(MODELS),
                   help="build only this model (repeatable; the registry's models: the product's, then those "
                        "registered by the 'vrtcosim.models' entry points and VRTCOSIM_MODELS)")
    p.add_argument("--no-validate", action="store_true", help="skip fmpy validation")
    p.add_argument("--libpython", default="default", metavar="NAME",
                   help="shared libpython the FMUs load in C/C++ hosts (default libpython3.<this minor>.so.1.0)")

    def run(args) -> int:
        from vrtcosim.fmu_build.build import build_all

        build_all(args.out, args.unit, validate=not args.no_validate, libpython=args.libpython)
        return 0

    return run


SUBCOMMAND_MODULES = ("run", "ssp", "reproduce", "sweeps", "hil", "explore", "diagram")


def _register_subcommands():
    """Import the modules of :mod:`vrtcosim.cli` that add the further subcommands (run, reproduce, rig, ...)."""
    import importlib

    for mod in SUBCOMMAND_MODULES:
        importlib.import_module(f"vrtcosim.cli.{mod}")


def make_parser() -> argparse.ArgumentParser:
    _register_subcommands()
    parser = argparse.ArgumentParser(prog="vrtcosim", description="FMI 2.0 co-simulation of an underwater vehicle with vortex-ring thrusters (Krieg & Mohseni 2010): build the FMUs, run systems, reproduce the paper, hardware in the loop.")
    parser.add_argument("--version", action="version", version=f"vrtcosim {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    handlers = {}
    for name, (help_, setup) in COMMANDS.items():
        sp = sub.add_parser(name, help=help_, description=help_)
        handlers[name] = setup(sp)
    parser.set_defaults(_handlers=handlers)
    return parser


def main(argv=None) -> int:
    try:  # the parser lists the registered models: a bad registration is one line, not a traceback
        parser = make_parser()
    except ModelRegistryError as e:
        print(f"vrtcosim: error: {e}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return 2
    handler = args._handlers[args.command]
    try:
        return int(handler(args) or 0)
    except KeyboardInterrupt:
        print(f"vrtcosim {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - one line for the user, traceback on --debug
        if args.debug:
            traceback.print_exc()
        msg = str(e).strip() or type(e).__name__
        kind = "error" if isinstance(e, (UserError, ValueError, FileNotFoundError, KeyError)) else f"error ({type(e).__name__})"
        first, *rest = msg.splitlines()
        print(f"vrtcosim {args.command}: {kind}: {first}", file=sys.stderr)
        for line in rest:
            print(f"  {line}", file=sys.stderr)
        return 2 if isinstance(e, UserError) else 1


__all__ = ["UserError", "positive", "nonnegative", "COMMANDS", "command", "SUBCOMMAND_MODULES", "make_parser", "main"]
