"""Cost per design and wall time of ``vrtcosim explore --quick`` with 1 and 2 Dask workers.

    python benchmarks/explore.py                  # 1 and 2 workers, one run each
    python benchmarks/explore.py --repeat 3       # medians of 3 runs each, alternating

Every run is a fresh ``vrtcosim explore --quick`` process (imports, the
per-step cost measurement, cluster start, FMU shipping, 12 designs x 3 regimes
x 2 loops x 6 frequencies = 432 co-simulations, tables, figures): what a user
waits for.  Runs alternate between the worker counts so a change in the
machine's load hits both alike; the 1-minute load average before and after
each run is printed beside it.  Printed per run: wall, the tasks' CPU seconds,
CPU seconds per design and per case, the CPU time explore estimated before it
started (from its measured per-step cost) against the tasks' measured CPU, and
the speedup 1 -> 2 workers (ratio of the medians).  Target: ``--quick`` under
5 minutes on 2 workers.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _load() -> float:
    try:
        return os.getloadavg()[0]
    except OSError:  # pragma: no cover
        return float("nan")


def run_once(workers: int, out: Path, fmu_dir: Path) -> dict:
    cmd = [sys.executable, "-m", "vrtcosim.cli", "explore", "--quick", "--out", str(out), "--fmu-dir", str(fmu_dir),
           "--workers", str(workers), "--no-progress"]
    load = _load()
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"explore with {workers} worker(s) failed (exit {p.returncode}):\n{p.stderr[-2000:]}")
    s = json.loads((out / "explore.json").read_text())
    tm = s["timing"]
    n = s["counts"]["completed"]
    return {"workers": workers, "wall_s": wall, "load_before": load, "load_after": _load(),
            "designs": n, "cases": tm["cosimulations"], "sweep_wall_s": tm["sweep_wall_s"],
            "task_cpu_s": tm["task_cpu_s"], "cpu_s_per_design": tm["task_cpu_s"] / max(1, n),
            "cpu_s_per_case": tm["task_cpu_s"] / max(1, tm["cosimulations"]),
            "estimated_cpu_s": tm.get("estimated_cpu_s"), "announce": p.stderr.strip().splitlines()[:1]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts (default 1,2)")
    ap.add_argument("--repeat", type=int, default=1, help="runs per worker count (default 1)")
    ap.add_argument("--fmu-dir", type=Path, default=Path("build/fmus"))
    ap.add_argument("--json", type=Path, default=None, help="write the record here")
    ap.add_argument("--keep", type=Path, default=None, help="keep the last run's output folder here (a copy)")
    a = ap.parse_args(argv)
    counts = [int(x) for x in a.workers.split(",") if x.strip()]
    subprocess.run([sys.executable, "-m", "vrtcosim.cli", "build", "--out", str(a.fmu_dir)], check=True,
                   capture_output=True)
    runs = []
    with tempfile.TemporaryDirectory(prefix="vrt_explore_bench_") as tmp:
        for k in range(a.repeat):
            for w in counts:
                r = run_once(w, Path(tmp) / f"w{w}_{k}", a.fmu_dir)
                runs.append(r)
                print(f"workers {w}: wall {r['wall_s']:.1f} s (sweep {r['sweep_wall_s']:.1f} s), tasks' CPU "
                      f"{r['task_cpu_s']:.1f} s = {r['cpu_s_per_design']:.2f} s/design, "
                      f"{1e3 * r['cpu_s_per_case']:.0f} ms/case; estimated before the run {r['estimated_cpu_s']:.1f} s; "
                      f"load {r['load_before']:.2f} -> {r['load_after']:.2f}", flush=True)
        if a.keep is not None:
            import shutil

            shutil.copytree(Path(tmp) / f"w{counts[-1]}_{a.repeat - 1}", a.keep, dirs_exist_ok=True)
    med = {w: statistics.median(r["wall_s"] for r in runs if r["workers"] == w) for w in counts}
    print(f"machine: {platform.node()} {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs")
    for w in counts:
        print(f"median wall, {w} worker(s): {med[w]:.1f} s" + ("  (target < 300 s)" if w == 2 else ""))
    if 1 in med and 2 in med:
        print(f"speedup 1 -> 2 workers: {med[1] / med[2]:.2f}")
    if a.json:
        a.json.write_text(json.dumps({"runs": runs, "median_wall_s": med}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
