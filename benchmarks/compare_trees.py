"""The master's loops in two source trees, side by side: fresh processes of each, interleaved.

For a change to the engine: ``--old`` is another checkout of the project (for example the main
branch, exported to a folder with its own virtual environment), ``--new`` this one.  Each
measurement is a fresh process of that tree's Python running ``benchmarks/master_overhead.py``'s
workload (the default system's four FMUs, Gauss-Seidel, 1 ms, vehicle.position every 10 ms) with
its ``Master`` class: the fast loop and the general loop forced.  Old and new alternate, the one
going first alternating from pair to pair; the CPU time of the stepping alone (``advance``, setup
outside) is compared by medians, with the spread of the per-pair ratios and the load printed.
``--instructions``: instead, valgrind's callgrind counts the instructions of each tree's process
for ``--stop`` and for one step; the difference is the stepping's (load does not change it).

    python benchmarks/compare_trees.py --old DIR[:PYTHON] [--new DIR[:PYTHON]] [--pairs 10] [--stop 5]
    python benchmarks/compare_trees.py --old DIR --instructions --stop 2
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, sys, time, gc
sys.path.insert(0, sys.argv[1] + "/benchmarks")
import master_overhead as mo
from vrtcosim.design import default_system
stop, loop, fmu_dir = float(sys.argv[2]), sys.argv[3], sys.argv[4]
system = default_system(fmu_dir, stop=stop, step=1e-3)
m = mo.Master(system, stop, 1e-3, loop=loop)
n = int(round(stop / 1e-3))
gc.collect(); gc.disable()
c0 = time.process_time()
m.advance(n)
cpu = time.process_time() - c0
gc.enable()
final = m.final()
m.close()
print(json.dumps({"cpu": cpu, "final": final}))
"""


def tree(spec: str):
    d, _, py = spec.partition(":")
    d = Path(d).resolve()
    py = py or str(d / ".venv" / "bin" / "python")
    if not (d / "benchmarks" / "master_overhead.py").is_file():
        raise SystemExit(f"'{d}' has no benchmarks/master_overhead.py (not a checkout of this project?)")
    if not Path(py).is_file():
        raise SystemExit(f"no Python at '{py}' (give DIR:PYTHON)")
    return d, py


def measure(d: Path, py: str, stop: float, loop: str, fmu_dir: str):
    r = subprocess.run([py, "-c", CHILD, str(d), repr(stop), loop, fmu_dir], cwd=d, capture_output=True,
                       text=True, timeout=600)
    if r.returncode != 0:
        raise SystemExit(f"the run in '{d}' failed: {r.stderr.strip()[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def instructions(d: Path, py: str, stop: float, loop: str, fmu_dir: str, out: Path) -> int:
    """Instructions callgrind counts for the whole child process (its ``totals:`` line)."""
    out.unlink(missing_ok=True)
    r = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", py, "-c", CHILD, str(d),
                        repr(stop), loop, fmu_dir], cwd=d, capture_output=True, text=True, timeout=3600)
    if r.returncode != 0:
        raise SystemExit(f"callgrind of the run in '{d}' failed: {r.stderr.strip()[-2000:]}")
    for line in out.read_text().splitlines():
        if line.startswith(("totals:", "summary:")):
            return int(line.split()[1])
    raise SystemExit(f"no totals in {out}")


def count(old, new, args) -> int:
    import tempfile

    n = int(round(args.stop / 1e-3))
    with tempfile.TemporaryDirectory() as tmp:
        for loop in ("fast", "general"):
            per = {}
            for name, (d, py) in (("old", old), ("new", new)):
                full = instructions(d, py, args.stop, loop, args.fmu_dir, Path(tmp) / f"{name}.out")
                one = instructions(d, py, 1e-3, loop, args.fmu_dir, Path(tmp) / f"{name}1.out")
                per[name] = (full - one) / (n - 1)
            print(f"{loop:>7}: instructions per step old {per['old']:,.0f}, new {per['new']:,.0f}; "
                  f"new/old {per['new'] / per['old']:.4f}", flush=True)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, help="the other checkout, DIR[:PYTHON] (default PYTHON: DIR/.venv)")
    ap.add_argument("--new", default=str(ROOT), help="this checkout (default), DIR[:PYTHON]")
    ap.add_argument("--pairs", type=int, default=10, help="fresh-process pairs per loop (default 10)")
    ap.add_argument("--stop", type=float, default=5.0, help="simulated time [s] (default 5)")
    ap.add_argument("--fmu-dir", default=str(ROOT / "build" / "fmus"), help="the FMUs both run (built once)")
    ap.add_argument("--instructions", action="store_true", help="count instructions with callgrind instead")
    args = ap.parse_args(argv)
    old, new = tree(args.old), tree(args.new)
    if args.instructions:
        return count(old, new, args)
    la = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"old {old[0]}, new {new[0]}; {args.pairs} pairs per loop, {args.stop:g} s simulated at 1 ms; "
          f"{os.cpu_count()} CPUs, load average {la}", flush=True)
    ok = True
    for loop, target in (("fast", 1.02), ("general", 1.05)):
        cpu = {"old": [], "new": []}
        ratios = []
        for i in range(args.pairs):
            order = (("old", old), ("new", new)) if i % 2 == 0 else (("new", new), ("old", old))
            got = {name: measure(d, py, args.stop, loop, args.fmu_dir) for name, (d, py) in order}
            if got["old"]["final"] != got["new"]["final"]:
                raise SystemExit(f"{loop}: the trees disagree on the final vehicle.position: {got}")
            for name in cpu:
                cpu[name].append(got[name]["cpu"])
            ratios.append(got["new"]["cpu"] / got["old"]["cpu"])
        mo, mn = statistics.median(cpu["old"]), statistics.median(cpu["new"])
        q = statistics.quantiles(ratios, n=4) if len(ratios) >= 2 else [ratios[0]] * 3
        ratio = mn / mo
        ok = ok and ratio <= target
        print(f"{loop:>7}: cpu median old {mo:.4f} s, new {mn:.4f} s; new/old {ratio:.4f} (target <= {target}); "
              f"per-pair ratios min {min(ratios):.4f}, quartiles {q[0]:.4f} {q[1]:.4f} {q[2]:.4f}, "
              f"max {max(ratios):.4f}", flush=True)
    print(f"load average now {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
