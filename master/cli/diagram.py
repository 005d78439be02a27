"""``vrtcosim diagram``: a block diagram of a system (the default, ``--thruster-pairs N``, or an SSP file)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vrtcosim.cli import UserError, command
from vrtcosim.cli.options import DEFAULT_FMU_DIR, thruster_pairs
from vrtcosim.cli.run import add_archive_options, archive_limits
from vrtcosim.engine.algorithms import ALGORITHMS


def diagram_system(args):
    """The system to draw: the SSP given or the default system (no FMU is built or read for it)."""
    from vrtcosim.design import DesignError, apply_values, configure, parse_set
    from vrtcosim.ssp import SspError, load_ssp
    from vrtcosim.system import SystemError_

    try:
        values = parse_set(args.set)
        if args.thruster_pairs is not None:
            if args.system:
                raise UserError(f"--thruster-pairs {args.thruster_pairs}: it builds the default system; the "
                                f"system file '{args.system}' declares its own units")
            values["thruster_pairs"] = args.thruster_pairs
        if args.system:
            path = Path(args.system)
            if not path.is_file():
                raise UserError(f"system file {str(path)!r} not found")
            system = load_ssp(path, limits=archive_limits(args))
            if values:
                apply_values(system, values, log=None)
        else:
            system = configure(values, fmu_dir=str(Path(args.fmu_dir or DEFAULT_FMU_DIR)))
        for item in args.swap or ():
            if "=" not in item:
                raise UserError(f"--swap {item!r}: expected UNIT=URL (e.g. thruster=udp://127.0.0.1:5555)")
            unit, url = item.split("=", 1)
            from vrtcosim.hil.unit import swap

            try:
                swap(system, unit.strip(), url.strip())
            except (KeyError, ValueError) as e:
                raise UserError(f"--swap {item!r}: {e}") from None
    except (DesignError, SspError, SystemError_) as e:
        raise UserError(str(e)) from None
    return system


@command("diagram", "draw a block diagram of a system (default system, --thruster-pairs N, or an SSP) to PNG/SVG")
def _setup_diagram(p: argparse.ArgumentParser):
    p.add_argument("system", nargs="?", help="SSP file (.ssp); default: the built-in default system")
    p.add_argument("--out", required=True, metavar="FILE.png|FILE.svg", help="the image to write")
    p.add_argument("--thruster-pairs", type=thruster_pairs, metavar="N", help="thruster pairs of the default system")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="a design quantity or unit variable")
    p.add_argument("--swap", action="append", metavar="UNIT=URL", help="mark UNIT as swapped for the rig at URL")
    p.add_argument("--algorithm", choices=list(ALGORITHMS),
                   help="whose order to number (default: the system's experiment)")
    p.add_argument("--caption", help="a caption under the diagram")
    p.add_argument("--fmu-dir", help=f"FMU folder named by the default system (default {DEFAULT_FMU_DIR}; "
                                     f"not read)")
    add_archive_options(p)

    def run(args) -> int:
        from vrtcosim.diagram import DiagramError, build_diagram, draw
        from vrtcosim.engine.recording import OutputError, check_output

        out = Path(args.out)
        if out.suffix.lower() not in (".png", ".svg"):
            raise UserError(f"--out {args.out!r}: give a .png or .svg file name")
        if not out.parent.is_dir():
            raise UserError(f"--out {args.out!r}: folder {str(out.parent)!r} does not exist")
        try:
            check_output(out, [args.system])
        except OutputError as e:
            raise UserError(str(e)) from None
        system = diagram_system(args)
        try:
            d = build_diagram(system, args.algorithm)
            drawn = draw(d, out, caption=args.caption)
        except DiagramError as e:
            raise UserError(str(e)) from None
        swapped = [b.name for b in d.blocks.values() if b.swapped]
        print(f"vrtcosim diagram: wrote {out} ({len(drawn['blocks'])} units, {len(drawn['sums'])} sum nodes, "
              f"{len(drawn['edges'])} arrows; {d.algorithm} order {', '.join(d.order)}"
              + (f"; swapped for hardware: {', '.join(swapped)}" if swapped else "") + ")", file=sys.stderr)
        return 0

    return run
