"""``vrtcosim`` subcommands for the sweeps: ``reproduce``, ``freqresp``, ``disturbance``.

Every sweep runs on Dask: ``--workers N`` local single-threaded worker
processes (default 2), ``--workers 0`` serially without Dask, or
``--scheduler tcp://HOST:PORT`` on an existing cluster.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from vrtcosim.cli import UserError, command
from vrtcosim.cli import positive as _positive
from vrtcosim.cli.options import add_dask, say
from vrtcosim.cli.run import locked_out
from vrtcosim.experiments.claims_rows import CONVENTIONS
from vrtcosim.experiments.regimes import REGIME_ORDER
from vrtcosim.experiments.settings import (
    DEFAULT_GRID,
    DEFAULT_VARIANTS,
    OPEN_LOOP_LAWS,
    PAPER_EXPERIMENTS,
    PD_SCALINGS,
    QUICK_GRID,
    VARIANTS,
    DisturbanceSettings,
)

# --------------------------------------------------------------------------- reproduce


def _conventions(text: str):
    """--conventions A,B,C -> ('A', 'B', 'C'); anything else is a one-line usage error naming what was given."""
    conv = tuple(dict.fromkeys(c.strip().upper() for c in str(text).split(",") if c.strip()))
    bad = [c for c in conv if c not in CONVENTIONS]
    if bad or not conv:
        raise argparse.ArgumentTypeError(f"{text!r}: give closed-loop conventions A, B and/or C, comma-separated")
    return conv


def _names(text: str):
    """--only a,b -> ('a', 'b'); checked against the registry when the command runs."""
    names = tuple(dict.fromkeys(n.strip() for n in str(text).split(",") if n.strip()))
    if not names:
        raise argparse.ArgumentTypeError(f"{text!r}: give experiment names, comma-separated")
    return names


@command("reproduce", "reproduce the paper: transient, filter design, open/closed-loop frequency responses, "
                      "disturbance rejection -> figures, tables, summary.json (the main job)")
def _setup_reproduce(p: argparse.ArgumentParser):
    p.add_argument("--out", type=Path, default=Path("results"), help="output folder (default results)")
    p.add_argument("--quick", action="store_true",
                   help="reduced grid (5 frequencies), shorter runs: a smoke test of the whole pipeline")
    p.add_argument("--conventions", type=_conventions, default=("A", "B", "C"),
                   help="closed-loop conventions to run, comma-separated (default A,B,C; (A) always): A = K per unit "
                        "normalised error, B = trim-scaled, C = force command through the inverse of eq. 1")
    p.add_argument("--only", type=_names, default=None, metavar="NAME[,NAME...]",
                   help="run only these registered experiments, comma-separated (the paper's: "
                        + ", ".join(PAPER_EXPERIMENTS) + "), their summary and the scoreboard (claims needing "
                        "another experiment: 'not run')")
    p.add_argument("--list", action="store_true",
                   help="list the registered experiments, their settings and defaults, and exit")
    add_dask(p)

    def run(args) -> int:
        from vrtcosim.experiments.registry import ExperimentRegistryError
        from vrtcosim.experiments.reproduce import headline, reproduce, select

        try:
            select(args.only)  # an unknown name: one line, before any folder is made
        except ExperimentRegistryError as e:
            raise UserError(f"--only {','.join(args.only)}: {e}") from None
        s = reproduce(args.out, workers=args.workers, scheduler=args.scheduler, quick=args.quick,
                      fmu_dir=args.fmu_dir, progress=not args.no_progress, log=say, conventions=args.conventions,
                      only=args.only)
        print(f"wrote {args.out}/summary.json, claims.json, claims.md and the figures and tables beside them")
        for line in headline(s):
            print(line)
        if s["failures"]:
            print(f"{len(s['failures'])} task(s) failed (listed above and in summary.json 'failures')",
                  file=sys.stderr)
            return 1
        return 0

    def listing_or_run(args) -> int:
        if args.list:  # no output folder is touched
            from vrtcosim.experiments.registry import describe, experiments

            for exp in experiments().values():
                print(describe(exp))
            return 0
        return locked_out(run)(args)

    return listing_or_run


# --------------------------------------------------------------------------- freqresp


@command("freqresp", "open- or closed-loop frequency response of the three regimes through the FMUs, beside "
                     "the linear model (Figs. 11-12, 14)")
def _setup_freqresp(p: argparse.ArgumentParser):
    p.add_argument("--loop", choices=["open", "closed"], default="open", help="open (default) or closed loop")
    p.add_argument("--out", type=Path, default=Path("results/freqresp"), help="output folder")
    p.add_argument("--regime", action="append", choices=list(REGIME_ORDER),
                   help="regime (repeatable; default all three)")
    p.add_argument("--omega-min", type=_positive, default=None,
                   help=f"lowest frequency [rad/s] (default {DEFAULT_GRID[0]:g})")
    p.add_argument("--omega-max", type=_positive, default=None,
                   help=f"highest frequency [rad/s] (default {DEFAULT_GRID[1]:g})")
    p.add_argument("--points", type=int, default=None, help=f"grid points, log-spaced (default {DEFAULT_GRID[2]})")
    p.add_argument("--law", choices=list(OPEN_LOOP_LAWS), default="trim",
                   help="open-loop command: trim (default, the paper's open loop as we read Sec. VI-A: "
                        "V = V_trim x_d/A, V_trim = f0/K_MC) or one of our feed-forward laws, thrust or velocity "
                        "(not the paper's experiment)")
    p.add_argument("--pd-scaling", choices=list(PD_SCALINGS), default="unit",
                   help="closed-loop PD convention: unit ((A), default, V = K (e + T_D e')/A, K = 4 per unit of "
                        "normalised error), trim ((B), V = V_trim K (e + T_D e')/A) or force ((C), the thrust demand "
                        "K_F (e + T_D e') through the inverse of eq. 1, K_F = (K/A) K_MC C_v f0)")
    p.add_argument("--quick", action="store_true",
                   help=f"reduced grid ({QUICK_GRID[2]} points) and shorter runs")
    p.add_argument("--unstated", action="store_true",
                   help="with --loop closed: the table of the numbers the paper does not give, the closed loop (A) "
                        "for V_max in 6, 8, 10 V x K_MC0 in 2.5, 4 Hz/V with the trims fixed at 20/9/5 Hz "
                        "(unstated_numbers.json, .md)")
    add_dask(p)

    def run(args) -> int:
        from vrtcosim.experiments import freqresp as fr
        from vrtcosim.experiments import unstated
        from vrtcosim.experiments.common import out_dir, write_json
        from vrtcosim.experiments.paper import frequencies
        from vrtcosim.experiments.registry import get
        from vrtcosim.experiments.reproduce import run_experiment
        from vrtcosim.fmu_build.build import ensure_fmus

        if args.loop == "open" and args.pd_scaling != "unit":
            raise UserError("--pd-scaling applies to the closed loop only (--loop closed)")
        if args.loop == "closed" and args.law != "trim":
            raise UserError("--law applies to the open loop only (--loop open)")
        if args.unstated and (args.loop != "closed" or args.pd_scaling != "unit" or args.regime):
            raise UserError("--unstated runs the closed loop (A) of every regime: give --loop closed, no "
                            "--pd-scaling and no --regime")
        exp = get("open_loop" if args.loop == "open" else "closed_loop")
        label = next(c for c, (_k, scaling, _d) in CONVENTIONS.items() if scaling == args.pd_scaling)
        fs = replace(exp.settings(args.quick).freq, law=args.law, pd_scaling=args.pd_scaling)
        try:
            st = exp.settings(args.quick, omega_min=args.omega_min, omega_max=args.omega_max, points=args.points,
                              regimes=tuple(args.regime) if args.regime else None, freq=fs, conventions=(label,))
        except ValueError as e:  # the grid's bounds: named by their options
            raise UserError(str(e).replace("omega_min", "--omega-min").replace("omega_max", "--omega-max")
                            .replace("points", "--points")) from None
        grid = frequencies(st)
        d = out_dir(args.out)  # before the sweep: an unwritable folder must not cost the whole run
        ensure_fmus(args.fmu_dir, log=say)
        sweep = dict(fmu_dir=args.fmu_dir, workers=args.workers, scheduler=args.scheduler,
                     progress=not args.no_progress, log=say)
        if args.unstated:
            data = unstated.run_unstated(d, grid, fs, **sweep)
            print(unstated.unstated_markdown(data), end="")
            tm = data["timing"]
            print(f"wrote {d}/unstated_numbers.json, .md ({tm['wall_s']:.1f} s, {tm['tasks']} co-simulations)")
            return 1 if data["failures"] else 0
        sections, res = run_experiment(exp.name, d, st, desc=f"{args.loop} loop", **sweep)
        summ = sections[exp.name if args.loop == "open" else CONVENTIONS[label][0]]
        summ["failures"] = [{"task": f["key"], "params": f["params"], "error": f["error"]} for f in res.failures]
        summ["timing"] = {"wall_s": res.wall_s, "mode": res.mode, "workers": res.workers}
        name = fr.case_name(args.loop, fs)
        write_json(d / f"{name}.json", summ)
        for r in st.regimes:
            sat = max((p[1] for p in summ["saturated_fraction_by_omega"][r]), default=float("nan"))
            print(f"{r}: cutoff {summ['cutoff_rad_s'][r]:.3g} rad/s (linear {summ['linear_cutoff_rad_s'][r]:.3g}), "
                  f"gain {summ['gain_db_low_omega'][r]:.2f} dB at {grid[0]:.3g} rad/s, "
                  f"{summ['gain_db_high_omega'][r]:.2f} dB at {grid[-1]:.3g} rad/s, max |co-sim - linear| "
                  f"{summ['max_abs_db_error_below_cutoff'][r]:.2f} dB for w <= 0.8 x linear cutoff, "
                  f"at V_max up to {100 * sat:.0f} % of the time")
        if args.loop == "open" and args.law != "trim":
            print(f"note: '--law {args.law}' is our feed-forward experiment, not the paper's open loop (--law trim)")
        print(f"wrote {d}/{name}.csv, .png, .json ({res.wall_s:.1f} s, {res.mode})")
        return 1 if res.failures else 0

    return locked_out(run)


# --------------------------------------------------------------------------- disturbance

_D = DisturbanceSettings()  # the defaults, written once


@command("disturbance", "holding station in a Pierson-Moskowitz current: PD alone vs the observer law (Sec. VII)")
def _setup_disturbance(p: argparse.ArgumentParser):
    p.add_argument("--out", type=Path, default=Path("results/disturbance"), help="output folder")
    p.add_argument("--duration", type=_positive, default=_D.duration_s,
                   help=f"simulated time [s] (default {_D.duration_s:g})")
    p.add_argument("--discard", type=float, default=_D.discard_s,
                   help=f"settling time left out of the RMS [s] (default {_D.discard_s:g})")
    p.add_argument("--step", type=_positive, default=_D.step_s, help=f"communication step [s] (default {_D.step_s:g})")
    p.add_argument("--wind-speed", type=_positive, default=None, help="wind speed [m/s] (default: the design's, 5)")
    p.add_argument("--depth", type=float, default=None, help="depth [m] (default: the design's, 5)")
    p.add_argument("--seed", type=int, default=None, help="wave seed (default: the design's, 1)")
    p.add_argument("--variants", choices=("all", "laws"), default="all",
                   help="all: both baselines (PD on voltage, force-command PD without the observer) and the observer "
                        "law in our form and the paper's printed forms (eqs. 17, 20); laws: PD and observer law only")
    add_dask(p)

    def run(args) -> int:
        from vrtcosim.experiments.common import out_dir, write_json
        from vrtcosim.experiments.registry import get
        from vrtcosim.experiments.reproduce import run_experiment
        from vrtcosim.fmu_build.build import ensure_fmus

        if args.depth is not None and not args.depth >= 0:
            raise UserError(f"--depth {args.depth} must be >= 0")
        sim = DisturbanceSettings(duration_s=args.duration, discard_s=args.discard, step_s=args.step,
                                  wind_speed=args.wind_speed, depth=args.depth, seed=args.seed).validate()
        exp = get("disturbance")
        st = exp.settings(sim=sim, variants=tuple(VARIANTS) if args.variants == "all" else DEFAULT_VARIANTS)
        d = out_dir(args.out)  # before the sweep
        ensure_fmus(args.fmu_dir, log=say)
        sections, res = run_experiment(exp.name, d, st, fmu_dir=args.fmu_dir, workers=args.workers,
                                       scheduler=args.scheduler, progress=not args.no_progress, log=say)
        if res.failures:
            return 1
        summ = sections["disturbance"]
        write_json(d / "disturbance.json", summ)
        print(f"RMS position error: PD {1e3 * summ['rms_error_pd_m']:.3f} mm, observer law "
              f"{1e3 * summ['rms_error_observer_m']:.3f} mm (ratio {summ['rms_ratio_pd_over_observer']:.2f})")
        for v, row in summ.get("variants", {}).items():
            print(f"  {v}: RMS {1e3 * row['rms_error_m']:.3f} mm ({row['label']})")
        print(f"wrote {d}/disturbance.png, disturbance_timeseries.csv, disturbance.json")
        return 0

    return locked_out(run)
