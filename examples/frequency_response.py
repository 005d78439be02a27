"""Frequency response through the FMUs beside the linear model (Sec. VI, Figs. 11-12 and 14).

First one maneuver by hand -- the system, the master, the sinusoid fit -- then
the whole sweep of one regime on Dask.

    vrtcosim build                                                # once: build/fmus/*.fmu
    python examples/frequency_response.py [--loop closed] [--regime docking] [--workers 2]
    vrtcosim freqresp --loop open --out out/freqresp              # all three regimes from the command line
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def one_maneuver(fmu_dir: Path, loop: str, regime: str, omega: float):
    """x_d = A sin(w t) on the physical vehicle (A = A* d0) through the master, read like run_case does."""
    from vrtcosim.engine.execution import Execution
    from vrtcosim.experiments import freqresp as fr

    s = fr.FreqSettings()
    sysm, manipulators, h_ns, info = fr.build_case(loop, regime, omega, s, fmu_dir)
    print(f"system '{sysm.name}': units {', '.join(sysm.units)}; step {h_ns / 1e9:.4g} s, "
          f"{info['K']} steps, start x0 = {1e3 * info['x0_m']:.2f} mm, v0 = {1e3 * info['v0_m_s']:.2f} mm/s")
    res = Execution(sysm, record=["vehicle.position", "thruster.voltage"], interval=h_ns / 1e9,
                    manipulators=manipulators).run()
    n = s.fit_periods(omega) * info["N"]  # the fit window: whole periods at the end of the run
    fit = fr.fit_sinusoid(res["time"][-n:], res["vehicle.position"][-n:], omega)
    gain = 20 * np.log10(fit["amplitude"] / info["amplitude_m"])
    lin = fr._db(fr.linear_response(loop, regime, omega))[0]
    print(f"{loop} loop, {regime}, w = {omega} rad/s: |x|/|x_d| = {gain:.2f} dB (linear model {lin:.2f} dB), "
          f"phase {np.degrees(fit['phase']):.1f} deg")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loop", choices=["open", "closed"], default="open")
    ap.add_argument("--regime", choices=["cruising", "transition", "docking"], default="cruising")
    ap.add_argument("--workers", type=int, default=2, help="Dask worker processes (0 = serial)")
    ap.add_argument("--fmu-dir", type=Path, default=Path("build/fmus"))
    ap.add_argument("--out", type=Path, default=Path("out/frequency_response"))
    args = ap.parse_args()

    from vrtcosim.experiments import freqresp as fr
    from vrtcosim.experiments.sweep import run_sweep
    from vrtcosim.fmu_build.build import ensure_fmus

    ensure_fmus(args.fmu_dir)
    one_maneuver(args.fmu_dir, args.loop, args.regime, 0.5)

    grid = fr.frequency_grid()  # the grid shared by all regimes
    settings = fr.FreqSettings()
    tasks = fr.sweep_tasks(args.loop, grid, settings, regimes=[args.regime])
    res = run_sweep(tasks, args.fmu_dir, workers=args.workers, desc=f"{args.regime} {args.loop} loop")
    summ = fr.summarize(args.loop, res.rows, grid, settings, out=args.out, regimes=[args.regime])
    print(f"{'w [rad/s]':>10} {'co-sim [dB]':>12} {'linear [dB]':>12} {'at V_max':>9}")
    for r in res.ok:
        lin = fr._db(fr.linear_response(args.loop, args.regime, r["omega_rad_s"]))[0]
        print(f"{r['omega_rad_s']:10.3f} {r['gain_db']:12.2f} {lin:12.2f} {100 * r['saturated_fraction']:8.0f}%")
    print(f"-3 dB cutoff: {summ['cutoff_rad_s'][args.regime]:.3f} rad/s co-simulated, "
          f"{summ['linear_cutoff_rad_s'][args.regime]:.3f} rad/s linear; {res.wall_s:.1f} s on {res.mode}")
    print("wrote", ", ".join(Path(f).name for f in summ["files"]), "in", args.out)


if __name__ == "__main__":  # needed: the Dask workers are spawned processes
    main()
