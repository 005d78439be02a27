"""``vrtcosim explore``: the paper's frequency-response conclusions mapped over thruster and vehicle designs.

Like ``reproduce`` it runs on Dask: ``--workers N`` local single-threaded
worker processes (default 2), ``--workers 0`` serially, or ``--scheduler
tcp://HOST:PORT``.  Before the sweep it prints the number of co-simulations
and the CPU time estimated from a measured per-step cost.  Cases are written to
``OUT/cases.jsonl`` as they complete; ``--resume OUT`` completes an interrupted
run, ``--summarize OUT`` rebuilds the tables and figures from what is there.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vrtcosim.cli import UserError, command
from vrtcosim.cli.options import add_dask, say, workers
from vrtcosim.cli.run import locked_out


@command("explore", "beyond the paper: open/closed-loop frequency responses of many thruster and vehicle designs "
                    "-> which of the paper's conclusions hold where (explore.csv, explore.json, figures)")
def _setup_explore(p: argparse.ArgumentParser):
    w = p.add_mutually_exclusive_group(required=True)
    w.add_argument("--out", type=Path, help="output folder (a new one, or one without an explore run)")
    w.add_argument("--resume", type=Path, metavar="DIR",
                   help="complete the run in DIR: only the cases not on disk are run (give the options it was "
                        "started with; other settings are refused, naming the first difference)")
    w.add_argument("--summarize", type=Path, metavar="DIR",
                   help="rebuild explore.json, the tables and the figures from the cases on disk in DIR "
                        "(nothing is run)")
    p.add_argument("--quick", action="store_true",
                   help="12 designs x 6 frequencies per regime and loop, shorter runs (default: the 729-design grid)")
    p.add_argument("--designs", type=Path, default=None, metavar="FILE",
                   help="your own designs: CSV (header of quantities) or JSON list of objects; "
                        "quantities: nozzle_diameter, stroke_ratio, diameter, aspect_ratio, drag_coefficient, "
                        "V_max, K_MC (SI units; left out = the prototype's)")
    add_dask(p)
    p.add_argument("--max-cases", type=workers, default=None, metavar="N",
                   help="refuse maps of more than N co-simulations before planning them (default 100000; the "
                        "default grid has 69984)")

    def run(args) -> int:
        from vrtcosim.experiments import explore as ex
        from vrtcosim.experiments.sweep import StoreError, SweepError, SweepInterrupted

        if args.summarize is not None:
            try:
                s = ex.summarize_dir(args.out, log=say)
            except (ex.ResumeError, StoreError) as e:
                raise UserError(str(e)) from None
            c = s["counts"]
            print(f"summarized {args.out}: {c['cases_on_disk']} of {c['cases_planned']} cases on disk "
                  f"({'complete' if s['complete'] else 'incomplete'}, outcome {s['outcome']})")
            for line in ex.headline(s):
                print(line)
            return 0
        designs = None
        if args.designs is not None:
            try:
                designs = ex.load_designs(args.designs)
            except ex.DesignFileError as e:
                raise UserError(str(e)) from None
        try:
            s = ex.explore(args.out, quick=args.quick, designs=designs, workers=args.workers,
                           scheduler=args.scheduler, fmu_dir=args.fmu_dir, progress=not args.no_progress, log=say,
                           resume=args.resume is not None,
                           max_cases=args.max_cases if args.max_cases is not None else ex.MAX_CASES)
        except (ex.ResumeError, ex.MapTooLarge, SweepError, StoreError) as e:
            raise UserError(str(e)) from None
        except SweepInterrupted as e:
            side = ex.read_sidecar(args.out)
            print(f"vrtcosim explore: interrupted ({ex.signal_name(e.signum)}); {side.get('cases_on_disk', 0)} "
                  f"cases are on disk in {args.out}: vrtcosim explore --resume {args.out} (with the same options) "
                  "completes the run", file=sys.stderr)
            return 128 + e.signum
        print(f"wrote {', '.join(Path(f).name for f in s.get('files', []))} in {args.out}")  # what was written
        for line in ex.headline(s):
            print(line)
        bad = len(s["failed_designs"]) + len(s["case_failures"])
        if bad:
            print(f"{len(s['failed_designs'])} design(s) and {len(s['case_failures'])} case(s) failed "
                  "(listed above and in explore.json)", file=sys.stderr)
            return 1
        return 0

    def run_in_folder(args) -> int:
        args.out = args.out or args.resume or args.summarize
        return locked_out(run)(args)

    return run_in_folder
