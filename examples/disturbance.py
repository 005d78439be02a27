"""Holding station in a Pierson-Moskowitz current: PD alone vs the observer law (Sec. VII).

The project's default system (Ocean, Thruster, Vehicle, Controller FMUs) run
twice through the master, controller ``law`` 0 and 1, as two tasks of a Dask
sweep; prints the RMS position errors and writes the time-series figure.

    vrtcosim build                                        # once: build/fmus/*.fmu
    python examples/disturbance.py [--duration 120] [--wind-speed 5] [--workers 2]
    vrtcosim disturbance --out out/disturbance            # the same from the command line
"""
from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=120.0, help="simulated time [s]")
    ap.add_argument("--wind-speed", type=float, default=None, help="wind speed [m/s] (default: the design's)")
    ap.add_argument("--seed", type=int, default=None, help="wave seed (default: the design's)")
    ap.add_argument("--workers", type=int, default=2, help="Dask worker processes (0 = serial)")
    ap.add_argument("--fmu-dir", type=Path, default=Path("build/fmus"))
    ap.add_argument("--out", type=Path, default=Path("out/disturbance"))
    args = ap.parse_args()

    from vrtcosim.experiments import disturbance as dist
    from vrtcosim.experiments.sweep import Task, run_sweep
    from vrtcosim.fmu_build.build import ensure_fmus

    ensure_fmus(args.fmu_dir)
    s = dist.DisturbanceSettings(duration_s=args.duration, wind_speed=args.wind_speed, seed=args.seed).validate()
    tasks = [Task("vrtcosim.experiments.disturbance:run_law", {"law": law, "settings": asdict(s)},
                  cost=dist.expected_steps(s), key=dist.LAWS[law]) for law in (0, 1)]
    res = run_sweep(tasks, args.fmu_dir, workers=args.workers, desc="station keeping")
    for line in res.failure_lines():
        print(line)
    summ = dist.summarize(res.rows, s, out=args.out)
    st = summ["settings"]
    print(f"sea: {st['spectrum']}, wind {st['wind_speed_m_s']} m/s, depth {st['depth_m']} m, seed {st['seed']}; "
          f"current RMS {summ['rms_current_m_s']:.4f} m/s")
    print(f"RMS position error over {st['rms_window_s'][0]:g}-{st['rms_window_s'][1]:g} s "
          f"({st['steps']} steps of {st['step_s']} s):")
    print(f"  PD alone        {1e3 * summ['rms_error_pd_m']:.3f} mm")
    print(f"  observer law    {1e3 * summ['rms_error_observer_m']:.3f} mm   "
          f"(ratio {summ['rms_ratio_pd_over_observer']:.2f}; the observer's estimate follows the current with "
          f"correlation {summ['observer_estimate_correlation']:.3f})")
    print("wrote", ", ".join(Path(f).name for f in summ["files"]), "in", args.out)


if __name__ == "__main__":  # needed: the Dask workers are spawned processes
    main()
