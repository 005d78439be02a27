"""Characterise a thruster from a load-cell record, as the paper did for its rig (Figs. 6-9).

Without arguments this makes a synthetic record first (the Thruster unit's physics with a
different tau* and eta than the defaults, 10 kHz load-cell noise and drift), writes it as
the CSV format ``vrtcosim fit-thruster`` reads, fits it, and checks the fit against the
truth.  With a CSV path it fits your own record:

    python examples/fit_thruster.py                      # synthetic demo, writes into out/fit_thruster
    python examples/fit_thruster.py MY_LOADCELL.csv --K-MC 4.2
    vrtcosim fit-thruster MY_LOADCELL.csv --out my_thruster.ssv   # the same from the command line

The .ssv it writes is a parameter set for the Thruster FMU (and for ``vrtcosim run --params``).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from vrtcosim.experiments.fit import fit_thruster_file, synthetic_record, write_loadcell_csv
from vrtcosim_fmus.thruster.physics import ThrusterModel, ThrusterParams


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("csv", nargs="?", type=Path, help="your load-cell CSV (default: a synthetic record)")
    ap.add_argument("--K-MC", dest="K_MC", type=float, default=None)
    ap.add_argument("--out", type=Path, default=Path("out/fit_thruster"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    truth = None
    csv = args.csv
    if csv is None:
        truth = ThrusterParams(tau_star=0.45, eta=3.5, nozzle_diameter=0.016)
        steps = [(0.2, 0.0), (1.5, 1.5), (1.0, 3.0), (1.0, 4.5), (0.8, 6.0), (3.0, 0.0), (1.5, 2.5)]
        rec = synthetic_record(steps, rate=10_000.0, params=truth, noise_std=0.02, drift_rate=0.01,
                               drift_amplitude=0.005, offset=0.01, seed=7)
        csv = write_loadcell_csv(args.out / "loadcell.csv", rec,
                                 comment="synthetic load-cell record (vrtcosim examples/fit_thruster.py)")
        print(f"wrote a synthetic record: {csv} ({rec.time.size} samples at 10 kHz)")
    rep = fit_thruster_file(csv, args.out / "thruster_fit.ssv", args.out / "thruster_fit.json", K_MC=args.K_MC,
                            plot=args.out / "thruster_fit.png")
    print(f"{'segment':>8} {'f [Hz]':>8} {'T_ss [N]':>9} {'tau*':>7} {'+-':>6} {'eta':>6}")
    for k, s in enumerate(rep["segments"]):
        print(f"{k:8d} {s['f_Hz']:8.2f} {s['T_ss_N']:9.4f} {s['tau_star']:7.4f} {s['tau_star_std']:6.4f} "
              f"{s['eta']:6.3f}")
    print(f"C_v = {rep['C_v_N_Hz2']:.5g} N/Hz2, tau* = {rep['tau_star']:.4f}, eta = {rep['eta']:.3f}")
    if truth is not None:
        m = ThrusterModel(truth)
        print(f"truth: C_v = {m.C_v:.5g} N/Hz2, tau* = {truth.tau_star}, eta = {truth.eta}")
        print(f"errors: C_v {100 * (rep['C_v_N_Hz2'] / m.C_v - 1):+.2f} %, "
              f"tau* {100 * (rep['tau_star'] / truth.tau_star - 1):+.2f} %, "
              f"eta {100 * (rep['eta'] / truth.eta - 1):+.2f} %")
    print(f"wrote {rep['ssv']}, {rep['report']}, {rep['plot']}")


if __name__ == "__main__":
    main()
