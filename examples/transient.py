"""The paper's thrust-transient experiment (Sec. IV, Figs. 6-9) through the Thruster FMU.

Steps the Thruster FMU from rest to several steady thrust levels, samples its instantaneous
thrust like the paper's 10 kHz load cell, adds load-cell-like noise, fits tau* to each run
and compares it with the FMU's tau*; writes Figs. 6-9 and a table.

    vrtcosim build                                  # once: build/fmus/*.fmu
    python examples/transient.py [--out out/transient] [--rate 10000]
    vrtcosim transient --out out/transient          # the same from the command line
"""
from __future__ import annotations

import argparse
from pathlib import Path

from vrtcosim.experiments.transient import DEFAULT_LEVELS_N, transient


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/transient"))
    ap.add_argument("--fmu", type=Path, default=Path("build/fmus/Thruster.fmu"),
                    help="the Thruster FMU (built into a temporary folder if missing)")
    ap.add_argument("--rate", type=float, default=10_000.0, help="load-cell sample rate [Hz]")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    s = transient(args.out, fmu=args.fmu if args.fmu.is_file() else None, levels_N=DEFAULT_LEVELS_N,
                  sample_rate=args.rate, seed=args.seed)
    tr = s["transient"]
    print(f"{'T_ss [N]':>9} {'f [Hz]':>7} {'tau* fit':>9} {'+-':>7} {'3tau [s]':>9} {'1/f [s]':>8}")
    for r in tr["levels"]:
        print(f"{r['level_N']:9.2f} {r['f_Hz']:7.2f} {r['tau_star_fit']:9.4f} {r['tau_star_fit_std']:7.4f} "
              f"{r['settling_time_fit_s']:9.4f} {r['actuation_period_s']:8.4f}")
    print(f"tau*: fit {tr['tau_star_fit']:.4f} vs FMU {tr['tau_star_model']:g} "
          f"({100 * tr['tau_star_rel_error']:+.2f} %); settling / period = {tr['settling_over_period_fit']:.3f}")
    print("wrote", ", ".join(Path(f).name for f in s["files"]), "in", args.out)


if __name__ == "__main__":
    main()
