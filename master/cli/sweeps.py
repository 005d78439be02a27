"""``vrtcosim`` subcommands for the sweeps: ``reproduce``, ``freqresp``, ``disturbance``.

Every sweep runs on Dask: ``--workers N`` local single-threaded worker
processes (default 2), ``--workers 0`` serially without Dask, or
``--scheduler tcp://HOST:PORT`` on an existing cluster.
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import asdict
from pathlib import Path

from vrtcosim.cli import UserError, command
from vrtcosim.cli import positive as _positive
from vrtcosim.cli.run import locked_out


def _workers(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0 (0 = serial, no Dask)")
    return n




def _scheduler(text: str) -> str:
    if "://" not in text:
        raise argparse.ArgumentTypeError(f"{text!r}: give the scheduler's address as tcp://HOST:PORT")
    return text


def _add_dask(p):
    p.add_argument("--workers", type=_workers, default=2,
                   help="local Dask worker processes, one thread each (default 2; 0 = serial, no Dask)")
    p.add_argument("--scheduler", type=_scheduler, default=None, metavar="tcp://HOST:PORT",
                   help="run on an existing Dask cluster instead of a local one")
    p.add_argument("--fmu-dir", type=Path, default=Path("build/fmus"),
                   help="folder with the built FMUs (default build/fmus; missing or stale ones are built)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _say(msg: str):
    print(msg, file=sys.stderr)


# --------------------------------------------------------------------------- reproduce


def _conventions(text: str):
    """--conventions A,B,C -> ('A', 'B', 'C'); anything else is a one-line usage error naming what was given."""
    conv = tuple(dict.fromkeys(c.strip().upper() for c in str(text).split(",") if c.strip()))
    bad = [c for c in conv if c not in ("A", "B", "C")]
    if bad or not conv:
        raise argparse.ArgumentTypeError(f"{text!r}: give closed-loop conventions A, B and/or C, comma-separated")
    return conv


@command("reproduce", "reproduce the paper: transient, filter design, open/closed-loop frequency responses, "
                      "disturbance rejection -> figures, tables, summary.json (the main job)")
def _setup_reproduce(p: argparse.ArgumentParser):
    p.add_argument("--out", type=Path, default=Path("results"), help="output folder (default results)")
    p.add_argument("--quick", action="store_true",
                   help="reduced grid (5 frequencies), shorter runs: a smoke test of the whole pipeline")
    p.add_argument("--conventions", type=_conventions, default=("A", "B", "C"),
                   help="closed-loop conventions to run, comma-separated (default A,B,C; (A) always): A = K per unit "
                        "normalised error, B = trim-scaled, C = force command through the inverse of eq. 1")
    _add_dask(p)

    def run(args) -> int:
        from vrtcosim.experiments.reproduce import headline, reproduce

        conv = args.conventions
        s = reproduce(args.out, workers=args.workers, scheduler=args.scheduler, quick=args.quick,
                      fmu_dir=args.fmu_dir, progress=not args.no_progress, log=_say, conventions=conv)
        print(f"wrote {args.out}/summary.json, claims.json, claims.md and the figures and tables beside them")
        for line in headline(s):
            print(line)
        if s["failures"]:
            print(f"{len(s['failures'])} task(s) failed (listed above and in summary.json 'failures')",
                  file=sys.stderr)
            return 1
        return 0

    return locked_out(run)


# --------------------------------------------------------------------------- freqresp


@command("freqresp", "open- or closed-loop frequency response of the three regimes through the FMUs, beside "
                     "the linear model (Figs. 11-12, 14)")
def _setup_freqresp(p: argparse.ArgumentParser):
    p.add_argument("--loop", choices=["open", "closed"], default="open", help="open (default) or closed loop")
    p.add_argument("--out", type=Path, default=Path("results/freqresp"), help="output folder")
    p.add_argument("--regime", action="append", choices=["cruising", "transition", "docking"],
                   help="regime (repeatable; default all three)")
    p.add_argument("--omega-min", type=_positive, default=None, help="lowest frequency [rad/s] (default 0.05)")
    p.add_argument("--omega-max", type=_positive, default=None, help="highest frequency [rad/s] (default 5)")
    p.add_argument("--points", type=int, default=None, help="grid points, log-spaced (default 16)")
    p.add_argument("--law", choices=["trim", "thrust", "velocity"], default="trim",
                   help="open-loop command: trim (default, the paper's open loop as we read Sec. VI-A: "
                        "V = V_trim x_d/A, V_trim = f0/K_MC) or one of our feed-forward laws, thrust or velocity "
                        "(not the paper's experiment)")
    p.add_argument("--pd-scaling", choices=["unit", "trim", "force"], default="unit",
                   help="closed-loop PD convention: unit ((A), default, V = K (e + T_D e')/A, K = 4 per unit of "
                        "normalised error), trim ((B), V = V_trim K (e + T_D e')/A) or force ((C), the thrust demand "
                        "K_F (e + T_D e') through the inverse of eq. 1, K_F = (K/A) K_MC C_v f0)")
    p.add_argument("--quick", action="store_true", help="reduced grid (5 points) and shorter runs")
    p.add_argument("--unstated", action="store_true",
                   help="with --loop closed: the table of the numbers the paper does not give, the closed loop (A) "
                        "for V_max in 6, 8, 10 V x K_MC0 in 2.5, 4 Hz/V with the trims fixed at 20/9/5 Hz "
                        "(unstated_numbers.json, .md)")
    _add_dask(p)

    def run(args) -> int:
        from vrtcosim.experiments import freqresp as fr
        from vrtcosim.experiments import unstated
        from vrtcosim.experiments.common import REGIME_ORDER, out_dir, write_json
        from vrtcosim.experiments.sweep import run_sweep
        from vrtcosim.files import write_text
        from vrtcosim.fmu_build.build import ensure_fmus

        lo, hi, n = fr.QUICK_GRID if args.quick else fr.DEFAULT_GRID
        lo = args.omega_min if args.omega_min is not None else lo
        hi = args.omega_max if args.omega_max is not None else hi
        n = args.points if args.points is not None else n
        if not (lo > 0 and math.isfinite(lo) and math.isfinite(hi)):
            raise UserError(f"--omega-min {lo} and --omega-max {hi} must be finite and > 0")
        if not hi > lo:
            raise UserError(f"--omega-max {hi} must exceed --omega-min {lo}")
        if n < 2:
            raise UserError(f"--points {n} must be >= 2")
        grid = fr.frequency_grid(lo, hi, n)
        regimes = args.regime or list(REGIME_ORDER)
        if args.loop == "open" and args.pd_scaling != "unit":
            raise UserError("--pd-scaling applies to the closed loop only (--loop closed)")
        if args.loop == "closed" and args.law != "trim":
            raise UserError("--law applies to the open loop only (--loop open)")
        if args.unstated and (args.loop != "closed" or args.pd_scaling != "unit" or args.regime):
            raise UserError("--unstated runs the closed loop (A) of every regime: give --loop closed, no "
                            "--pd-scaling and no --regime")
        s = fr.FreqSettings(law=args.law, pd_scaling=args.pd_scaling,
                            **({"settle_s": 8.0, "fit_s": 10.0} if args.quick else {}))
        d = out_dir(args.out)  # before the sweep: an unwritable folder must not cost the whole run
        ensure_fmus(args.fmu_dir, log=_say)
        if args.unstated:
            tasks, combos = unstated.unstated_plan(grid, s)
            res = run_sweep(tasks, args.fmu_dir, workers=args.workers, scheduler=args.scheduler,
                            progress=not args.no_progress, desc="V_max x K_MC0", log=_say)
            data = unstated.unstated_summarize(combos, res.rows, grid, s)
            data["failures"] = [{"task": f["key"], "params": f["params"], "error": f["error"]} for f in res.failures]
            data["timing"] = {"wall_s": res.wall_s, "mode": res.mode, "workers": res.workers,
                              "task_cpu_s": float(sum(x or 0.0 for x in res.task_cpu_s)), "tasks": len(tasks)}
            write_json(d / "unstated_numbers.json", data)
            write_text(d / "unstated_numbers.md", unstated.unstated_markdown(data), what="table")
            print(unstated.unstated_markdown(data), end="")
            print(f"wrote {d}/unstated_numbers.json, .md ({res.wall_s:.1f} s, {len(tasks)} co-simulations)")
            return 1 if res.failures else 0
        tasks = fr.sweep_tasks(args.loop, grid, s, regimes)
        res = run_sweep(tasks, args.fmu_dir, workers=args.workers, scheduler=args.scheduler,
                        progress=not args.no_progress, desc=f"{args.loop} loop", log=_say)
        summ = fr.summarize(args.loop, res.rows, grid, s, out=d, regimes=regimes)
        summ["failures"] = [{"task": f["key"], "params": f["params"], "error": f["error"]} for f in res.failures]
        summ["timing"] = {"wall_s": res.wall_s, "mode": res.mode, "workers": res.workers}
        name = fr.case_name(args.loop, s)
        write_json(d / f"{name}.json", summ)
        for r in regimes:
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


@command("disturbance", "holding station in a Pierson-Moskowitz current: PD alone vs the observer law (Sec. VII)")
def _setup_disturbance(p: argparse.ArgumentParser):
    p.add_argument("--out", type=Path, default=Path("results/disturbance"), help="output folder")
    p.add_argument("--duration", type=_positive, default=120.0, help="simulated time [s] (default 120)")
    p.add_argument("--discard", type=float, default=20.0, help="settling time left out of the RMS [s] (default 20)")
    p.add_argument("--step", type=_positive, default=0.005, help="communication step [s] (default 0.005)")
    p.add_argument("--wind-speed", type=_positive, default=None, help="wind speed [m/s] (default: the design's, 5)")
    p.add_argument("--depth", type=float, default=None, help="depth [m] (default: the design's, 5)")
    p.add_argument("--seed", type=int, default=None, help="wave seed (default: the design's, 1)")
    p.add_argument("--variants", choices=("all", "laws"), default="all",
                   help="all: both baselines (PD on voltage, force-command PD without the observer) and the observer "
                        "law in our form and the paper's printed forms (eqs. 17, 20); laws: PD and observer law only")
    _add_dask(p)

    def run(args) -> int:
        from vrtcosim.experiments import disturbance as dist
        from vrtcosim.experiments.common import out_dir, write_json
        from vrtcosim.experiments.sweep import Task, run_sweep
        from vrtcosim.fmu_build.build import ensure_fmus

        if args.depth is not None and not args.depth >= 0:
            raise UserError(f"--depth {args.depth} must be >= 0")
        s = dist.DisturbanceSettings(duration_s=args.duration, discard_s=args.discard, step_s=args.step,
                                     wind_speed=args.wind_speed, depth=args.depth, seed=args.seed).validate()
        d = out_dir(args.out)  # before the sweep
        ensure_fmus(args.fmu_dir, log=_say)
        names = list(dist.VARIANTS) if args.variants == "all" else list(dist.DEFAULT_VARIANTS)
        tasks = [Task("vrtcosim.experiments.disturbance:run_law", {"variant": v, "settings": asdict(s)},
                      cost=dist.expected_steps(s), key=v) for v in names]
        res = run_sweep(tasks, args.fmu_dir, workers=args.workers, scheduler=args.scheduler,
                        progress=not args.no_progress, desc="disturbance", log=_say)
        if res.failures:
            return 1
        summ = dist.summarize(res.rows, s, out=d)
        write_json(d / "disturbance.json", summ)
        print(f"RMS position error: PD {1e3 * summ['rms_error_pd_m']:.3f} mm, observer law "
              f"{1e3 * summ['rms_error_observer_m']:.3f} mm (ratio {summ['rms_ratio_pd_over_observer']:.2f})")
        for v, row in summ.get("variants", {}).items():
            print(f"  {v}: RMS {1e3 * row['rms_error_m']:.3f} mm ({row['label']})")
        print(f"wrote {d}/disturbance.png, disturbance_timeseries.csv, disturbance.json")
        return 0

    return locked_out(run)
