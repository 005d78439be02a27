"""Run the exported vrtcosim system in ecos, from Python (ecospy) or from its command-line tool.

    vrtcosim export-ssp --out system.ssp
    pip install ecospy && apt-get install libtbb12    # or: pip install -e '.[interop]'
    python examples/run_in_ecos.py system.ssp --stop 10 --out ecos.csv
    python examples/run_in_ecos.py system.ssp --stop 10 --cli      # ecos's C++ command-line tool

ecos applies a parameter set only when it is named at initialization; every
component of an exported SSP carries its values in a set of one name
(``design``), which this script reads from the SSP and names. The step size is
always given by the caller. ``--cli`` runs the ``ecos`` binary the ecospy wheel
ships: a non-Python host, so the pythonfmu FMUs need this Python's libpython
preloaded and a PYTHONPATH holding numpy (set here; see docs/interop.md).
"""
from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ssp", help="the .ssp written by `vrtcosim export-ssp`")
    ap.add_argument("--stop", type=float, default=10.0, help="simulated seconds (default 10)")
    ap.add_argument("--step", type=float, default=None, help="step [s] (default: the SSP's)")
    ap.add_argument("--record", default="vehicle.position,vehicle.velocity,thruster.thrust_step_average,"
                                        "ocean.current_velocity")
    ap.add_argument("--out", default="ecos.csv")
    ap.add_argument("--cli", action="store_true", help="run the ecos command-line tool instead of ecospy")
    args = ap.parse_args(argv)
    from vrtcosim import peers

    ok, why = peers.available("ecos")
    if not ok:
        print(f"run_in_ecos: error: {why}", file=sys.stderr)
        return 2
    view = peers.read_ssp(args.ssp)
    step = args.step or view.osp_step or 1e-3
    n = int(round(args.stop / step))
    pset = view.parameter_set_name
    if args.cli:
        if n < 10:
            print("run_in_ecos: error: the ecos CLI needs at least 10 steps (it crashes with SIGFPE below)",
                  file=sys.stderr)
            return 2
        env = peers.c_host_env()
        cmd = [str(peers.ecos_cli()), "simulate", "--path", os.path.abspath(args.ssp), "--stepSize", repr(step),
               "--stopTime", repr(n * step), "--noParallel"] + (["--parameterSet", pset] if pset else [])
        print("LD_PRELOAD=" + env["LD_PRELOAD"], "PYTHONPATH=" + env["PYTHONPATH"], " ".join(cmd))
        return subprocess.call(cmd, env=env)  # writes <system name>.csv here
    from ecospy.EcosSimulation import EcosSimulation
    from ecospy.lib import EcosLib

    EcosLib.set_log_level("warn")
    ids = [v.strip() for v in args.record.split(",") if v.strip()]
    sim = EcosSimulation(ssp_path=args.ssp, step_size=step)
    sim.init(parameter_set=pset)  # without the name ecos leaves every FMU at its start values
    try:
        with open(args.out, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["time"] + ids)
            for k in range(n + 1):
                if k:
                    sim.step(1)
                # time as k * step: ecos's own clock accumulates floats
                w.writerow([repr(k * step)] + [repr(sim.get_real(i.replace(".", "::", 1))) for i in ids])
    except Exception as e:  # noqa: BLE001 - an unknown variable, an FMU error: one line
        print(f"run_in_ecos: error: {e}", file=sys.stderr)
        return 1
    finally:
        sim.terminate()
        sim.free()
    print(f"wrote {args.out}: {n + 1} rows, {n} steps of {step} s (parameter set {pset!r})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
