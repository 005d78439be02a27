"""``vrtcosim run`` (co-simulate a system) and ``vrtcosim plot`` (draw a results CSV)."""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Dict, List, Optional

from vrtcosim.cli import UserError, command
from vrtcosim.cli.options import (
    DEFAULT_FMU_DIR,  # noqa: F401 - re-exported
    say_as,
    thruster_pairs,
)
from vrtcosim.engine.algorithms import DEFAULT_ALGORITHM, describe
from vrtcosim.files import strict_float

_err = say_as("run")  # the console script's printer, "vrtcosim run: " before each line


def _records(items: Optional[List[str]], option: str = "--record") -> Optional[List[str]]:
    if not items:
        return None
    out: List[str] = []
    for it in items:
        out.extend(x.strip() for x in it.split(",") if x.strip())
    if not out:
        raise UserError(f"{option} {','.join(map(repr, items))} selects nothing (give unit.variable names)")
    return out


def ensure_fmus(fmu_dir: Path) -> None:
    """Build the product's FMUs into ``fmu_dir`` if any is missing or older than its source (saying so)."""
    from vrtcosim.files import check_input
    from vrtcosim.fmu_build.build import ensure_fmus as _ensure
    from vrtcosim.units.models import MODELS, fmu_file

    for m in MODELS:  # a FIFO or a device named like an FMU: one message, not a hang
        p = Path(fmu_dir) / fmu_file(m)
        if p.exists():
            check_input(p, what="FMU")
    _ensure(Path(fmu_dir), log=_err)


def load_system(args) -> "System":  # noqa: F821
    """The system to run: the SSP given, or the default system; --params/--set/--swap applied."""
    limits = archive_limits(args)  # the options checked even when no archive is read
    values: Dict[str, object] = {}
    if args.params:
        from vrtcosim.design import load_params

        if not Path(args.params).exists():
            raise UserError(f"--params: file '{args.params}' not found")
        from vrtcosim.files import InputError, check_input

        try:  # a FIFO, a device or a folder: named as what it is
            check_input(args.params, what="--params", max_bytes=64 << 20)
        except InputError as e:
            raise UserError(str(e)) from None
        values.update(load_params(args.params))
    if args.set:
        from vrtcosim.design import parse_set

        values.update(parse_set(args.set))
    if args.thruster_pairs is not None:
        if args.system:
            raise UserError(f"--thruster-pairs {args.thruster_pairs}: it builds the default system; "
                            f"the system file '{args.system}' declares its own units")
        values["thruster_pairs"] = args.thruster_pairs
    fmu_dir = Path(args.fmu_dir) if args.fmu_dir else None
    if args.system:
        path = Path(args.system)
        if not path.exists():
            raise UserError(f"system file {str(path)!r} not found")
        from vrtcosim.ssp import load_ssp

        system = load_ssp(path, allow_outside=getattr(args, "allow_outside_ssp", False),
                          limits=limits)
        if values:
            from vrtcosim.design import apply_values

            apply_values(system, values, log=None if args.quiet else _err)
    else:
        from vrtcosim.design import configure

        fmu_dir = fmu_dir or DEFAULT_FMU_DIR
        ensure_fmus(fmu_dir)
        system = configure(values, fmu_dir=str(fmu_dir), log=None if args.quiet else _err)
    for item in args.swap or ():
        if "=" not in item:
            raise UserError(f"--swap {item!r}: expected UNIT=URL (e.g. thruster=udp://127.0.0.1:5555)")
        unit, url = item.split("=", 1)
        from vrtcosim.hil.unit import swap

        swap(system, unit.strip(), url.strip())
    return system, fmu_dir


@command("run", "co-simulate a system (the default station-keeping system, or an SSP file)")
def _setup_run(p: argparse.ArgumentParser):
    p.add_argument("system", nargs="?", help="SSP file (.ssp) of the system; default: the built-in default system "
                                             "(docking-regime vehicle holding station in a PM current, PD control)")
    p.add_argument("--stop", type=time_opt("--stop"), help="stop time [s] (default: the system's experiment)")
    p.add_argument("--step", type=positive_opt("--step"), help="base communication step [s] (default: the system's experiment)")
    p.add_argument("--start", type=time_opt("--start"), help="start time [s] (default: the system's experiment)")
    p.add_argument("--algorithm", metavar="NAME[:KEY=VALUE,...]",
                   help=f"master algorithm and its options, e.g. fixed-point:rtol=1e-10 (default: the system's, "
                        f"else {DEFAULT_ALGORITHM}); {describe()}")
    p.add_argument("--params", metavar="FILE.ssv", help="parameter set: design quantities and/or unit.variable")
    p.add_argument("--thruster-pairs", type=thruster_pairs, metavar="N",
                   help="identical thruster pairs on the default system's vehicle (units thruster, thruster2, ...; "
                        "default 1): all take the controller's voltage, the vehicle gets the sum of their thrust")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="set a design quantity (K_MC=5) or a unit variable (vehicle.mass=12); repeatable")
    p.add_argument("--record", action="append", metavar="unit.var,...",
                   help="variables to record (comma-separated, repeatable; default: every output)")
    p.add_argument("--interval", type=positive_opt("--interval"),
                   help="record interval [s], a multiple of the step (default 0.01 s)")
    p.add_argument("--out", default="results.csv", help="results CSV (default results.csv; sidecar <out>.json)")
    p.add_argument("--isolate", action="store_true", help="run every unit in its own child process")
    p.add_argument("--real-time", action="store_true", help="pace the run to the wall clock")
    p.add_argument("--rtf", type=positive_opt("--rtf"), default=1.0, help="real-time factor for --real-time (default 1.0)")
    p.add_argument("--overrun-policy", choices=["warn", "skip", "abort"], default="warn",
                   help="--real-time: on a step later than --overrun-limit: warn and catch up (default), "
                        "skip (resynchronise), abort")
    p.add_argument("--overrun-limit", type=positive_opt("--overrun-limit"), default=2e-3, metavar="S",
                   help="--real-time: lateness counted as an overrun [s] (default 0.002)")
    p.add_argument("--cpu", type=int, action="append", metavar="N",
                   help="--real-time: pin the master to this CPU (repeatable)")
    p.add_argument("--priority", type=int, metavar="P",
                   help="--real-time: run the loop at SCHED_FIFO priority P (needs the privilege; see docs/hil.md)")
    p.add_argument("--swap", action="append", metavar="UNIT=URL",
                   help="replace a unit by hardware, e.g. thruster=udp://127.0.0.1:5555 (repeatable)")
    p.add_argument("--fmu-dir", help="folder of the FMUs (default build/fmus; built there if missing)")
    p.add_argument("--timeout", type=positive_opt("--timeout"), help="per-call timeout of isolated units [s] (default 60)")
    add_archive_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary")

    def run(args) -> int:
        from vrtcosim.engine.algorithms import make_algorithm
        from vrtcosim.engine.execution import Execution, Interrupted, Terminated
        from vrtcosim.engine.fixedpoint import NotConverged
        from vrtcosim.system import SystemError_
        from vrtcosim.units.api import UnitError

        if args.rtf <= 0:
            raise UserError(f"--rtf {args.rtf} must be > 0")
        if not args.real_time:
            for opt, given in (("--cpu", args.cpu), ("--priority", args.priority),
                               ("--rtf", args.rtf != 1.0 or None)):
                if given is not None:
                    raise UserError(f"{opt} applies to --real-time runs only; add --real-time or drop {opt}")
        algorithm = None
        if args.algorithm is not None:
            try:
                algorithm = make_algorithm(args.algorithm)
            except SystemError_ as e:
                raise UserError(f"--algorithm {args.algorithm!r}: {e}") from None
            if args.real_time and not algorithm.real_time:
                raise UserError(f"--algorithm {args.algorithm!r} cannot run with --real-time: its iterations per "
                                f"step are not bounded in time (use gauss-seidel or jacobi)")
        system, fmu_dir = load_system(args)
        if args.real_time:
            from vrtcosim.engine.pacing import check_pacing

            try:
                check_pacing(args.rtf, args.step or system.experiment.step)
            except ValueError as e:
                raise UserError(str(e)) from None
        if not args.quiet:
            from vrtcosim.design import check_system

            for w in check_system(system, step=args.step, stop=args.stop):
                w = str(w)
                w = w if w.startswith(("warning", "note")) else f"warning: {w}"
                print(f"vrtcosim run: {w}", file=sys.stderr)
        pacer = None
        if args.real_time and (args.overrun_policy != "warn" or args.cpu or args.priority is not None
                               or args.overrun_limit != 2e-3):
            from vrtcosim.engine.pacing import Pacer

            try:
                pacer = Pacer(rtf=args.rtf, overrun_policy=args.overrun_policy, overrun_s=args.overrun_limit,
                              cpu=args.cpu, priority=args.priority)
            except ValueError as e:
                raise UserError(str(e)) from None
        ex = Execution(system, fmu_dir=fmu_dir, stop=args.stop, step=args.step, start=args.start, pacer=pacer,
                       algorithm=algorithm, record=_records(args.record), interval=args.interval,
                       output=args.out, real_time=args.real_time, rtf=args.rtf, isolate=args.isolate,
                       progress=not args.quiet and sys.stderr.isatty(), timeout=args.timeout,
                       log=None if args.quiet else _err,
                       extra_provenance={"command_line": ["vrtcosim", "run"] + sys.argv[2:]},
                       inputs=[args.system, args.params])
        try:
            ex.run()
        except Terminated as e:
            _err(f"{ex.message}; {len(ex.rows)} rows written to {args.out}, every unit in its safe state")
            return 128 + int(e.signum)
        except Interrupted:
            _err(f"interrupted at t={ex.time():.6g} s; {len(ex.rows)} rows written to {args.out}")
            return 130
        except (UnitError, NotConverged) as e:
            _err(f"error: {e}")
            _err(f"{len(ex.rows)} rows so far written to {args.out} (outcome in {args.out}.json)")
            return 1
        finally:
            ex.close()
        if not args.quiet:
            wall = ex.wall_time or float("nan")
            loop = getattr(ex, "loop_wall", None) or wall
            print(f"vrtcosim run: {ex.K} steps ({ex.stop - ex.start:g} s, step {ex.step_size:g} s, "
                  f"{_algorithm_text(ex)}) in {wall:.2f} s ({ex.K / loop:,.0f} steps/s while stepping); "
                  f"{len(ex.rows)} rows -> {args.out} (+ {args.out}.json)")
            degraded = link_summary(ex)
            if degraded:
                print(f"vrtcosim run: degraded link: {degraded}")
            if ex.realtime_summary:
                s = ex.realtime_summary
                print(f"vrtcosim run: real time: lateness p50 {_ms(s.get('lateness_p50_s'))}, "
                      f"p99 {_ms(s.get('lateness_p99_s'))}, max {_ms(s.get('lateness_max_s'))}, "
                      f"overruns {s.get('overruns')}")
        return 0

    return run


#: how the summary line names where the algorithm came from (the sidecar's ``algorithm_source``)
SOURCE_TEXT = {"option": "from --algorithm", "ssp": "from the SSP's annotation",
               "experiment": "from the system's experiment", "default": "the default"}


def _algorithm_text(ex) -> str:
    """'fixed-point:rtol=1e-10 from --algorithm, 2.0 iterations per step' and the like."""
    text = f"{ex.master_algorithm.spec()} {SOURCE_TEXT.get(ex.algorithm_source, ex.algorithm_source)}"
    st = ex.statistics
    if st.get("steps"):
        text += f", {st['iterations'] / st['steps']:.2f} iterations per step (at most {st['max_iterations']})"
    return text


def link_summary(ex) -> str:
    """'thruster: 12 missed, 3 corrupted' for hardware units whose link lost frames; '' if none did."""
    parts = []
    for name, unit in ex.units.items():
        stats = getattr(unit, "stats", None)
        if not callable(getattr(unit, "link_statistics", None)) and not isinstance(stats, dict):
            continue
        st = unit.link_statistics() if callable(getattr(unit, "link_statistics", None)) else stats
        bad = [f"{st[k]} {k}" for k in ("missed", "late", "corrupted", "dropped", "rejected") if st.get(k)]
        if bad:
            parts.append(f"{name}: {', '.join(bad)}")
    return "; ".join(parts)


#: the largest time an integer-nanosecond clock holds (int64 ns is about 292 years)
MAX_TIME_S = 9.2e9


def time_opt(option: str):
    """argparse type: a finite time [s] that integer nanoseconds can hold, the error naming ``option``."""
    def conv(text: str) -> float:
        import math

        try:
            v = strict_float(text)  # '1_2' and full-width digits are not numbers here
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} {text!r} is not a number") from None
        if not (math.isfinite(v) and abs(v) <= MAX_TIME_S):
            raise argparse.ArgumentTypeError(f"{option} {text!r} must be a finite time within +-{MAX_TIME_S:g} s")
        return v

    return conv


def number_opt(option: str, lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False):
    """argparse type: a finite number in [lo, hi] (``(lo, hi]`` with ``lo_open``), the error naming ``option``."""
    def conv(text: str) -> float:
        try:
            v = strict_float(text)  # '1_2' and full-width digits are not numbers here
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} {text!r} is not a number") from None
        ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi
        if not ok:
            lo_s = "" if lo == -math.inf else f"{'>' if lo_open else '>='} {lo:g}"
            hi_s = "" if hi == math.inf else f"<= {hi:g}"
            raise argparse.ArgumentTypeError(f"{option} {text!r} must be a finite number "
                                             + " and ".join(x for x in (lo_s, hi_s) if x))
        return v

    return conv


#: the largest value a positive option takes (a time, a factor, a timeout: beyond it an integer-nanosecond
#: clock or a timer overflows, and no run means it)
MAX_POSITIVE = 1e9


def positive_opt(option: str, hi: float = MAX_POSITIVE):
    """argparse type: a finite number in (0, ``hi``], the error naming ``option``."""
    return number_opt(option, 0.0, hi, lo_open=True)


def locked_out(fn):
    """Wrap a subcommand writing into the folder ``args.out``: one writer at a time (``... is being written by pid N``),
    marked incomplete until its manifest is written, no stale file of an earlier run left (vrtcosim.files)."""
    def run(args):
        from vrtcosim.files import output_folder

        class Unfinished(Exception):
            pass

        try:
            inputs = [getattr(args, k, None) for k in ("designs", "params", "system", "csv", "summary")]
            with output_folder(args.out, inputs=[i for i in inputs if isinstance(i, (str, Path))]):
                rc = fn(args)
                if rc:
                    raise Unfinished  # the folder stays marked incomplete: no manifest for a failed command
                return rc
        except Unfinished:
            return rc

    return run


def add_archive_options(p: argparse.ArgumentParser) -> None:
    """--archive-max-* (default: the VRTCOSIM_ARCHIVE_* environment variables, else Limits' defaults)."""
    p.add_argument("--archive-max-entries", type=int, metavar="N", help="most entries of an SSP/FMU archive "
                   "(env VRTCOSIM_ARCHIVE_MAX_ENTRIES, default 10000)")
    p.add_argument("--archive-max-member", type=int, metavar="BYTES", help="largest uncompressed archive member "
                   "(env VRTCOSIM_ARCHIVE_MAX_MEMBER, default 1 GiB)")
    p.add_argument("--archive-max-total", type=int, metavar="BYTES", help="largest uncompressed archive total "
                   "(env VRTCOSIM_ARCHIVE_MAX_TOTAL, default 4 GiB)")
    p.add_argument("--archive-max-ratio", type=float, metavar="R", help="largest compression ratio of a member "
                   "over 1 MiB (env VRTCOSIM_ARCHIVE_MAX_RATIO, default 200)")
    p.add_argument("--allow-outside-ssp", action="store_true",
                   help="let a folder SSP's components point outside its folder")


def archive_limits(args):
    """The archive limits of the environment with the --archive-* options applied."""
    import math

    from vrtcosim.ssp.archive import Limits

    lim = Limits.from_env()
    for name in ("max_entries", "max_member", "max_total", "max_ratio"):
        v = getattr(args, f"archive_{name}", None)
        if v is not None:
            if not (math.isfinite(v) and v > 0):
                raise UserError(f"--archive-{name.replace('_', '-')} {v!r} must be > 0")
            setattr(lim, name, v)
    return lim


def _ms(x) -> str:
    return "n/a" if x is None else f"{x * 1e3:.3f} ms"


@command("plot", "draw the signals of a results CSV to a PNG")
def _setup_plot(p: argparse.ArgumentParser):
    p.add_argument("csv", help="results CSV written by 'vrtcosim run'")
    p.add_argument("--out", help="PNG file (default: the CSV's name with .png)")
    p.add_argument("--vars", action="append", metavar="NAME,...",
                   help="columns (unit.variable) or whole units to draw (comma-separated, repeatable; default all)")
    p.add_argument("--per", choices=["unit", "variable"], default="unit",
                   help="one subplot per unit (default) or per variable")
    p.add_argument("--title", help="figure title")

    def run(args) -> int:
        from vrtcosim.experiments.plotting import plot_csv

        if not Path(args.csv).is_file():
            raise UserError(f"results file '{args.csv}' not found")
        out = plot_csv(args.csv, out=args.out, variables=_records(args.vars), per=args.per, title=args.title)
        print(f"vrtcosim plot: wrote {out}")
        return 0

    return run
