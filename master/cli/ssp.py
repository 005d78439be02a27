"""``vrtcosim export-ssp`` and ``vrtcosim design``: the physical design and its SSP 1.0 form."""
from __future__ import annotations

import argparse
from pathlib import Path

from vrtcosim.cli import UserError, command
from vrtcosim.cli.options import say
from vrtcosim.cli.run import positive_opt, time_opt
from vrtcosim.engine.algorithms import ALGORITHMS


def _add_design_args(p: argparse.ArgumentParser):
    p.add_argument("--params", type=Path, metavar="FILE",
                   help="an .ssv parameter set of design quantities (e.g. K_MC, mass) and/or unit.variable values: "
                        "your own rig")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a design quantity (K_MC=5) or a unit variable (thruster.start_steady=true); "
                        "repeatable, applied after --params")
    p.add_argument("--decouple", action="store_true",
                   help="a --set unit.variable that is bound to a design quantity changes only that variable "
                        "(a deliberate model mismatch) instead of the quantity for every unit")


def _values(args) -> dict:
    from vrtcosim.design import load_params, parse_set

    values = {}
    if args.params is not None:
        values.update(load_params(args.params))
    values.update(parse_set(args.set))
    return values


def _ensure_fmus(fmu_dir: Path, log=print) -> None:
    """Build the FMUs that are missing from ``fmu_dir`` or older than the source."""
    from vrtcosim.fmu_build.build import ensure_fmus

    ensure_fmus(fmu_dir, log=log)


_note = say  # the console script's printer


def _user_errors(fn):
    """Bad input (a design value, a malformed SSP, an unknown unit) -> UserError: one line, exit 2."""
    def run(args):
        from vrtcosim.design import DesignError
        from vrtcosim.ssp import SspError
        from vrtcosim.system import SystemError_

        try:
            return fn(args)
        except (DesignError, SspError, SystemError_) as e:
            raise UserError(str(e)) from None

    return run


@command("export-ssp", "write the default system (with --params/--set applied) as an SSP 1.0 archive")
def _setup_export(p: argparse.ArgumentParser):
    p.add_argument("--out", type=Path, default=Path("system.ssp"), help="the .ssp to write (default system.ssp)")
    _add_design_args(p)
    p.add_argument("--fmu-dir", type=Path, default=Path("build/fmus"),
                   help="folder of the FMUs (built there if missing; default build/fmus)")
    p.add_argument("--stop", type=time_opt("--stop"), help="default experiment stop time [s] (default 60)")
    p.add_argument("--step", type=positive_opt("--step"), help="communication step [s] (default 0.001)")
    p.add_argument("--algorithm", choices=list(ALGORITHMS), help="default algorithm recorded in the SSP")
    p.add_argument("--no-parameter-connectors", action="store_true",
                   help="omit the parameter connectors (fmpy's SSP runner records every connector)")
    p.add_argument("--output", action="append", default=[], metavar="UNIT.VARIABLE",
                   help="add an output connector (fmpy's runner records connectors only); repeatable")

    def run(args) -> int:
        from vrtcosim.design import check_system, configure
        from vrtcosim.engine.execution import Execution
        from vrtcosim.engine.recording import check_output
        from vrtcosim.ssp import export_ssp

        check_output(args.out, [args.params])
        values = _values(args)
        _ensure_fmus(args.fmu_dir, log=_note)
        kw = {}
        if args.stop is not None:
            kw["stop"] = args.stop
        if args.step is not None:
            kw["step"] = args.step
        system = configure(values, args.fmu_dir, decouple=args.decouple, log=_note, **kw)
        if args.algorithm:
            system.experiment.algorithm = args.algorithm
        check_output(args.out, [args.params] + [d.source for d in system.units.values()])
        errors = 0
        for w in check_system(system):
            _note(f"vrtcosim export-ssp: {w}")
            errors += getattr(w, "level", "") == "error"
        if errors:
            raise UserError(f"{errors} error-level finding(s) above: nothing written to {str(args.out)!r}")
        Execution(system).close()  # the experiment checks of 'run' (time grid, names, loops)
        out = export_ssp(system, args.out, parameter_connectors=not args.no_parameter_connectors,
                         extra_outputs=args.output)
        print(f"wrote {out} ({len(system.units)} components, {len(system.connections)} connections, "
              f"{len(system.parameters)} design parameters, {len(system.bindings)} bindings; "
              f"stop {system.experiment.stop:g} s, step {system.experiment.step:g} s)")
        return 0

    return _user_errors(run)


@command("design", "print the physical design, its derived values and (--check) consistency warnings")
def _setup_design(p: argparse.ArgumentParser):
    _add_design_args(p)
    p.add_argument("--system", type=Path, metavar="SSP", help="show the design held by an SSP instead")
    p.add_argument("--check", action="store_true", help="run the consistency checks; exit 1 on an error-level one")
    p.add_argument("--step", type=float, default=None, help="communication step for the checks [s] (default 0.001)")
    p.add_argument("--out", type=Path, metavar="FILE.ssv", help="also write the design as an .ssv parameter set")

    def run(args) -> int:
        from vrtcosim.design import DEFAULT_STEP, Design, apply_values, format_design
        from vrtcosim.files import check_output

        if args.out is not None:  # before the work: never the --params or --system it reads, never a link
            check_output(args.out, [args.params, args.system])
        values = _values(args)
        step = args.step
        if args.system is not None:
            from vrtcosim.ssp import load_ssp

            system = load_ssp(args.system)
            if values:
                apply_values(system, values, decouple=args.decouple, log=_note)
            design = Design.from_system(system)
            step = step if step is not None else system.experiment.step
        else:
            unit_keys = [k for k in values if "." in k]
            from vrtcosim.design import BINDINGS

            bound = {(u, v) for t in BINDINGS.values() for (u, v) in t}
            loose = [k for k in unit_keys if tuple(k.split(".", 1)) not in bound or args.decouple]
            if loose:
                raise UserError(f"'{loose[0]}' is a unit's own parameter, not part of the design "
                                f"(it takes effect in 'vrtcosim run' / 'export-ssp')")
            design = apply_values(Design(), values, log=_note)
        step = step if step is not None else DEFAULT_STEP
        warnings = design.check(step=step) if args.check else None
        print(format_design(design, warnings))
        if args.out is not None:
            design.to_ssv(args.out)
            print(f"wrote {args.out}")
        if warnings and any(w.level == "error" for w in warnings):
            return 1
        return 0

    return _user_errors(run)
