"""``vrtcosim`` subcommands that reproduce the paper.

Each experiment is a function in :mod:`vrtcosim.experiments` returning a
summary dict (numbers beside their settings) and writing PNG/CSV/JSON into an
output folder; each subcommand here is a thin wrapper around one of them.

Every subcommand is registered with :func:`vrtcosim.cli.command`; the
experiments are the registry's (:mod:`vrtcosim.experiments.registry`), their
settings' defaults those of :mod:`vrtcosim.experiments.settings`: a subcommand
here parses its options into an experiment's settings and calls it.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from vrtcosim.cli import UserError, command
from vrtcosim.cli import nonnegative as _nonneg
from vrtcosim.cli import positive as _positive
from vrtcosim.cli.options import add_fmu_dir, positive_int, positive_list
from vrtcosim.cli.run import locked_out
from vrtcosim.experiments.settings import FilterDesignSettings, TransientSettings

# --------------------------------------------------------------------------- fit-thruster


@command("fit-thruster", "fit C_v, tau* and eta (eqs. 1, 3, 5) to a load-cell record; write a Thruster .ssv")
def _setup_fit(p: argparse.ArgumentParser):
    p.add_argument("csv", type=Path, metavar="LOADCELL.csv",
                   help="CSV with columns time [s], thrust [N] and voltage [V] and/or frequency [Hz] "
                        "(optional '# K_MC = ...' lines; see docs/reproduction.md)")
    p.add_argument("--out", type=Path, default=None,
                   help="parameter file to write (.ssv; default <LOADCELL>_params.ssv in the current folder)")
    p.add_argument("--report", type=Path, default=None, help="JSON report (default: --out with .json)")
    p.add_argument("--plot", type=Path, default=None, help="PNG of the fits (default: --out with .png)")
    p.add_argument("--no-plot", action="store_true", help="do not draw the PNG")
    p.add_argument("--K-MC", dest="K_MC", type=_positive, default=None,
                   help="motor-controller gain [Hz/V] (needed when the command is a voltage)")
    p.add_argument("--V-max", dest="V_max", type=_positive, default=None, help="voltage saturation [V]")
    p.add_argument("--rho", type=_positive, default=None, help="water density [kg/m3] (default 1000)")
    p.add_argument("--stroke-ratio", dest="stroke_ratio", type=_positive, default=None,
                   help="stroke ratio L/D used to express C_v as a nozzle diameter (default 5)")
    p.add_argument("--waveform", choices=["slug", "paper", "none"], default="slug",
                   help="pulsation model fitted: the FMU's slug waveform (default), eq. 5 as printed, or none")
    p.add_argument("--drift", choices=["linear", "offset", "none"], default="linear",
                   help="load-cell drift model per segment (default linear)")
    p.add_argument("--min-periods", type=_positive, default=4.0,
                   help="shortest step segment fitted, in pulsation periods (default 4)")

    def run(args) -> int:
        from vrtcosim.experiments.fit import fit_thruster_file

        out = args.out or Path(f"{args.csv.stem}_params.ssv")
        report = args.report or out.with_suffix(".json")
        plot = None if args.no_plot else (args.plot or out.with_suffix(".png"))
        rep = fit_thruster_file(args.csv, out, report, waveform=args.waveform, drift=args.drift, K_MC=args.K_MC,
                                V_max=args.V_max, rho=args.rho, stroke_ratio=args.stroke_ratio, plot=plot,
                                min_periods=args.min_periods)
        print(f"C_v  = {rep['C_v_N_Hz2']:.6g} N/Hz2 (+- {rep['C_v_std_N_Hz2']:.2g})")
        print(f"tau* = {rep['tau_star']:.4f} (std over {rep['n_segments']} segments {rep['tau_star_std']:.2g})")
        if args.waveform != "none":
            print(f"eta  = {rep['eta']:.4f} ({args.waveform} waveform; fundamental/mean "
                  f"{rep['fundamental_ratio']:.4f})")
        if rep.get("K_MC_Hz_V"):
            print(f"K_MC = {rep['K_MC_Hz_V']:.6g} Hz/V")
        print(f"wrote {out}, {report}" + (f", {plot}" if plot else ""))
        return 0

    return run


# --------------------------------------------------------------------------- transient

_T = TransientSettings()  # the defaults, written once


@command("transient", "thrust transient through the Thruster FMU, tau* fitted to noisy load-cell data (Figs. 6-9)")
def _setup_transient(p: argparse.ArgumentParser):
    p.add_argument("--out", type=Path, default=Path("results/transient"), help="output folder")
    add_fmu_dir(p, what="built into a temporary folder if absent")
    p.add_argument("--levels", type=positive_list, default=None,
                   help="steady thrust levels [N], comma-separated (default "
                        + ",".join(f"{v:g}" for v in _T.levels) + ")")
    p.add_argument("--rate", type=_positive, default=None, help=f"load-cell sample rate [Hz] (default {_T.rate:g})")
    p.add_argument("--noise", type=_nonneg, default=None, help=f"white load-cell noise std [N] (default {_T.noise:g})")
    p.add_argument("--seed", type=int, default=None, help=f"noise seed (default {_T.seed})")
    p.add_argument("--records", type=positive_int, default=None,
                   help=f"independent noisy load-cell records per level, seeds SEED..SEED+N-1 (default {_T.records}; "
                        "the paper's data sets: 10, about 0.8 s of CPU per record)")

    def run(args) -> int:
        from vrtcosim.experiments.registry import get

        exp = get("transient")
        st = exp.settings(levels=args.levels, rate=args.rate, noise=args.noise, seed=args.seed, records=args.records)
        s = exp.run(args.out, st, args.fmu_dir)["transient"]
        print(f"tau* fitted {s['tau_star_fit']:.4f} (std {s['tau_star_fit_std']:.2g}) vs the FMU's "
              f"{s['tau_star_model']:g}: {100 * s['tau_star_rel_error']:+.2f} %")
        print(f"settling time / actuation period: {s['settling_over_period_fit']:.3f} (model 3 tau* = "
              f"{s['settling_over_period_model']:.3f})")
        print(f"wrote {args.out}/transient.csv, transient_records.csv, transient_fig8.csv, transient.json, "
              "transient_fig6..9.png")
        return 0

    return locked_out(run)


# --------------------------------------------------------------------------- filter design


@command("filter-design", "wave energy captured vs observer low-pass cutoff, elevation and velocity spectra (Fig. 16)")
def _setup_filter(p: argparse.ArgumentParser):
    p.add_argument("--out", type=Path, default=Path("results/filter_design"), help="output folder")
    p.add_argument("--wind-speed", type=_positive, default=None,
                   help="wind speed [m/s] (default: the Ocean unit's default)")
    p.add_argument("--depth", type=_nonneg, default=None, help="depth [m] (default: the Ocean unit's default)")
    p.add_argument("--fraction", type=float, default=None,
                   help=f"energy fraction for the cutoff (default {FilterDesignSettings().fraction:g})")

    def run(args) -> int:
        if args.fraction is not None and not 0 < args.fraction < 1:
            raise UserError(f"--fraction {args.fraction} must be between 0 and 1")
        from vrtcosim.experiments.registry import get

        exp = get("filter_design")
        s = exp.run(args.out, exp.settings(wind_speed=args.wind_speed, depth=args.depth, fraction=args.fraction),
                    None)
        pm, fd = s["pm"], s["filter_design"]
        print(f"PM sea, wind {pm['wind_speed_m_s']:g} m/s: elevation peak {pm['peak_rad_s']:.3f} rad/s, "
              f"{100 * fd['fraction']:g} % of the elevation energy below {fd['cutoff_rad_s']['elevation_sharp']:.3f} "
              "rad/s (sharp, eq. 21)")
        c = fd["cutoff_rad_s"]
        print(f"velocity at {s['settings']['depth_m']:g} m: sharp {c['velocity_sharp']:.3f} rad/s, first-order "
              f"{c['velocity_first_order']:.3f} rad/s; elevation first-order {c['elevation_first_order']:.3f} rad/s")
        print(f"wrote {args.out}/filter_design.png, .csv, .json")
        return 0

    return locked_out(run)
