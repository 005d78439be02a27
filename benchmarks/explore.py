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

    python benchmarks/explore.py --planning       # planning of the full default grid, old way vs new

``--planning`` times, in this process, what explore does before its first
case is submitted for the 729-design grid (the size check, the step count, the
plan with every case's start state: wall and CPU, and the planner's memory per
case on a slice with tracemalloc), and the old per-case planning (one
``prepare_case`` per case, every linear model rebuilt) on the first
``--old-designs`` designs, extrapolated to the grid: the ratio is of CPU per
case, measured side by side.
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
            "estimated_cpu_s": tm.get("estimated_cpu_s"), "announce": p.stderr.strip().splitlines()[:1],
            "batches": tm.get("batches"), "first_submission_s": tm.get("first_submission_s"),
            "not_in_cases": 1.0 - tm["task_cpu_s"] / (max(1, workers) * tm["sweep_wall_s"])}


def planning(old_designs: int) -> int:
    import tracemalloc
    from dataclasses import asdict

    from vrtcosim.experiments import explore as ex
    from vrtcosim.experiments import freqresp as fr

    s = ex.settings_for(False)
    g = ex._grid(ex.FULL_GRID)
    designs = ex.default_designs()
    print(f"load (1-min) before: {_load():.2f}")
    from vrtcosim.experiments.sweep import batch_target, case_hash, make_batches

    def client_side(ds):
        ex.check_size(ds, g)
        steps = ex.count_steps(ds, s, g)
        p = ex.plan(ds, s, g, prepare=False)  # what run_map plans: start states are computed by the cases
        hashes = [case_hash(t.fn, t.params) for t in p.tasks]
        order = sorted(range(len(p.tasks)), key=lambda i: (-p.tasks[i].cost, i))
        costs = [t.cost for t in p.tasks]
        batches = make_batches(order, costs, batch_target(sum(costs), 2))
        return steps, p, hashes, batches

    t0, c0 = time.perf_counter(), time.process_time()
    steps, p, hashes, batches = client_side(designs)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    n = len(p.tasks)
    print(f"new, client side: {len(designs)} designs, {n} cases ({steps['cases']} counted, {len(set(hashes))} "
          f"distinct hashes, {len(batches)} batches for 2 workers) in {wall:.1f} s wall, {cpu:.1f} s CPU = "
          f"{1e3 * cpu / n:.3f} ms CPU per case")
    del p, hashes, batches
    t0, c0 = time.perf_counter(), time.process_time()
    q = ex.plan(designs[:27], s, g)
    cached = (time.process_time() - c0) / len(q.tasks)
    print(f"start states with the models cached per design (plan(prepare=True), 27 designs): "
          f"{1e3 * cached:.3f} ms CPU per case -> {cached * n:.0f} s CPU for the grid")
    del q
    tracemalloc.start()
    client_side(designs[:27])
    cur, _peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(f"planner memory: {_peak / (27 * 96):.0f} bytes per case at its peak (27 designs, tracemalloc)")
    sd = asdict(s)
    c0 = time.process_time()
    k = 0
    for values in designs[:old_designs]:
        design = fr.as_design(dict(values))
        regs = ex.trim_regimes(design)
        for loop, _ in ex.LOOPS:
            for r in ex.REGIME_ORDER:
                for w in ex.design_grid(design, g):
                    {"loop": loop, "regime": regs[r], "omega": float(w), "settings": sd,
                     "prepared": fr.prepare_case(loop, regs[r], float(w), s, design)}
                    k += 1
    old = (time.process_time() - c0) / k
    print(f"old: {k} cases ({old_designs} designs) at {1e3 * old:.3f} ms CPU per case -> {old * n:.0f} s CPU "
          f"({old * n / 60:.1f} min) for the {n} cases, extrapolated, in the client before the first submission "
          "(now: the same per case, inside each case on the workers)")
    print(f"ratio old/new CPU per case: {old / (cpu / n):.1f}; load (1-min) after: {_load():.2f}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts (default 1,2)")
    ap.add_argument("--repeat", type=int, default=1, help="runs per worker count (default 1)")
    ap.add_argument("--fmu-dir", type=Path, default=Path("build/fmus"))
    ap.add_argument("--json", type=Path, default=None, help="write the record here")
    ap.add_argument("--keep", type=Path, default=None, help="keep the last run's output folder here (a copy)")
    ap.add_argument("--planning", action="store_true", help="time the planning of the full grid (no run)")
    ap.add_argument("--old-designs", type=int, default=6, help="designs planned the old way (default 6)")
    a = ap.parse_args(argv)
    if a.planning:
        return planning(a.old_designs)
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
                      f"load {r['load_before']:.2f} -> {r['load_after']:.2f}; {r['batches']} Dask tasks, "
                      f"{100 * r['not_in_cases']:.0f} % of workers x sweep wall not spent in cases (scheduling, "
                      "start-up, the tail, other engineers' load)", flush=True)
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
