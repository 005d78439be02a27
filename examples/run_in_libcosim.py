"""Run the exported vrtcosim system in libcosim (Open Simulation Platform), with libcosim's own API.

    vrtcosim export-ssp --out system.ssp          # the default system, 1 ms step, 60 s
    pip install libcosimpy                        # or: pip install -e '.[interop]'
    python examples/run_in_libcosim.py system.ssp --stop 10 --out libcosim.csv

libcosim takes the step from the SSP's OSP annotation (``osp:FixedStepAlgorithm
baseStepSize``, which ``export-ssp`` writes; without it, and without a step passed
to ``from_ssp_file``, libcosim crashes), applies each component's first parameter
binding, and steps all FMUs in parallel (Jacobi). Times are integer nanoseconds.
See docs/interop.md.
"""
from __future__ import annotations

import argparse
import csv
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ssp", help="the .ssp written by `vrtcosim export-ssp`")
    ap.add_argument("--stop", type=float, default=10.0, help="simulated seconds (default 10)")
    ap.add_argument("--record", default="vehicle.position,vehicle.velocity,thruster.thrust_step_average,"
                                        "controller.voltage,ocean.current_velocity")
    ap.add_argument("--out", default="libcosim.csv")
    args = ap.parse_args(argv)
    try:
        from libcosimpy.CosimEnums import CosimVariableType
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
    except ImportError as e:
        print(f"run_in_libcosim: error: libcosimpy is not installed ({e}); pip install libcosimpy", file=sys.stderr)
        return 2
    from vrtcosim.interop.peers import read_ssp  # only to check the SSP before libcosim sees it

    view = read_ssp(args.ssp)
    if view.osp_step is None:
        print(f"run_in_libcosim: error: {args.ssp} has no OSP step annotation (libcosim would crash); "
              f"export it with `vrtcosim export-ssp`", file=sys.stderr)
        return 2
    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_ssp_file(args.ssp)
    slaves = {s.name.decode(): s.index for s in ex.slave_infos()}
    obs = CosimObserver.create_time_series()
    ex.add_observer(obs)
    refs = []
    for var in [v.strip() for v in args.record.split(",") if v.strip()]:
        unit, _, name = var.partition(".")
        if unit not in slaves:
            print(f"run_in_libcosim: error: no unit {unit!r} in {args.ssp} (has {', '.join(slaves)})", file=sys.stderr)
            return 2
        vrs = {v.name.decode(): v.reference for v in ex.slave_variables(slaves[unit])}
        if name not in vrs:
            print(f"run_in_libcosim: error: unit {unit!r} has no variable {name!r}", file=sys.stderr)
            return 2
        obs.start_time_series(slaves[unit], vrs[name], CosimVariableType.REAL)
        refs.append((var, slaves[unit], vrs[name]))
    h_ns = round(view.osp_step * 1e9)
    n = round(args.stop * 1e9) // h_ns
    if not ex.simulate_until(n * h_ns):
        print(f"run_in_libcosim: error: simulation failed: {ex.status()}", file=sys.stderr)
        return 1
    columns = {}
    times = None
    for var, idx, vr in refs:
        t_all, v_all, frm = [], [], 0
        while frm <= n:  # the observer hands out its buffer in chunks
            t, steps, v = obs.time_series_real_samples(idx, vr, frm, n + 1 - frm)
            if not steps:
                break
            t_all += t
            v_all += v
            frm = steps[-1] + 1
        columns[var] = v_all
        times = times or t_all
    with open(args.out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time"] + [r[0] for r in refs])
        for i, t in enumerate(times):
            w.writerow([t / 1e9] + [repr(columns[r[0]][i]) for r in refs])
    print(f"wrote {args.out}: {len(times)} rows, {n} steps of {view.osp_step} s; "
          f"final vehicle.position = {columns.get('vehicle.position', [float('nan')])[-1]:.6g} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
