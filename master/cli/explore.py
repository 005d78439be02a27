"""``vrtcosim explore``: the paper's frequency-response conclusions mapped over thruster and vehicle designs.

Like ``reproduce`` it runs on Dask: ``--workers N`` local single-threaded
worker processes (default 2), ``--workers 0`` serially, or ``--scheduler
tcp://HOST:PORT``.  Before the sweep it prints the number of co-simulations
and the CPU time estimated from a measured per-step cost.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vrtcosim.cli import UserError, command
from vrtcosim.cli.run import locked_out
from vrtcosim.cli.sweeps import _scheduler, _workers


def _say(msg: str):
    print(msg, file=sys.stderr)


@command("explore", "beyond the paper: open/closed-loop frequency responses of many thruster and vehicle designs "
                    "-> which of the paper's conclusions hold where (explore.csv, explore.json, figures)")
def _setup_explore(p: argparse.ArgumentParser):
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--quick", action="store_true",
                   help="12 designs x 6 frequencies per regime and loop, shorter runs (default: the 729-design grid)")
    p.add_argument("--designs", type=Path, default=None, metavar="FILE",
                   help="your own designs: CSV (header of quantities) or JSON list of objects; "
                        "quantities: nozzle_diameter, stroke_ratio, diameter, aspect_ratio, drag_coefficient, "
                        "V_max, K_MC (SI units; left out = the prototype's)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=_workers, default=2,
                   help="local Dask worker processes, one thread each (default 2; 0 = serial, no Dask)")
    g.add_argument("--scheduler", type=_scheduler, default=None, metavar="tcp://HOST:PORT",
                   help="run on an existing Dask cluster instead of a local one")
    p.add_argument("--fmu-dir", type=Path, default=Path("build/fmus"),
                   help="folder with the built FMUs (default build/fmus; missing or stale ones are built)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    def run(args) -> int:
        from vrtcosim.experiments.explore import DesignFileError, explore, headline, load_designs

        designs = None
        if args.designs is not None:
            try:
                designs = load_designs(args.designs)
            except DesignFileError as e:
                raise UserError(str(e)) from None
        s = explore(args.out, quick=args.quick, designs=designs, workers=args.workers, scheduler=args.scheduler,
                    fmu_dir=args.fmu_dir, progress=not args.no_progress, log=_say)
        print(f"wrote {', '.join(Path(f).name for f in s.get('files', []))} in {args.out}")  # what was written
        for line in headline(s):
            print(line)
        bad = len(s["failed_designs"]) + len(s["case_failures"])
        if bad:
            print(f"{len(s['failed_designs'])} design(s) and {len(s['case_failures'])} case(s) failed "
                  "(listed above and in explore.json)", file=sys.stderr)
            return 1
        return 0

    return locked_out(run)
