"""Wall time of the full reproduction (``vrtcosim reproduce``) with 1 and 2 Dask workers, and the speedup.

    python benchmarks/reproduce.py                    # 1 and 2 workers, one run each
    python benchmarks/reproduce.py --repeat 3         # median of 3 runs each
    python benchmarks/reproduce.py --workers 0,1,2 --quick
    python benchmarks/reproduce.py --workers 2 --conventions A/A,B,C   # (A) alone vs all three, alternating

Every run is a fresh ``vrtcosim reproduce`` process (cluster start, imports,
FMU shipping and extraction, all experiments, figures and summary.json
included: what a user waits for).  Runs alternate between the worker counts
so a change in the machine's load hits both alike; the 1-minute load average
before each run is printed beside it (on a shared machine it explains much of
the spread).  Target: under 3 minutes on a 2-core machine, speedup >= 1.7
with 2 workers.  Workload (printed): 200 tasks -- the transient, the filter
design, 48 open-loop cases (the paper's trim drive), 48 closed-loop cases for
each of the conventions (A), (B), (C), 6 disturbance runs (the variants) -- plus the claims
scoreboard (104 tasks with ``--conventions A``).  Writes a JSON record with
``--json``.
"""
from __future__ import annotations

import argparse
import itertools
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


def run_once(workers: int, out: Path, fmu_dir: Path, quick: bool, conventions: str = None) -> dict:
    cmd = [sys.executable, "-m", "vrtcosim.cli", "reproduce", "--out", str(out), "--fmu-dir", str(fmu_dir),
           "--workers", str(workers), "--no-progress"] + (["--quick"] if quick else []) + (
        ["--conventions", conventions] if conventions else [])
    load = _load()
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"reproduce with {workers} worker(s) failed (exit {p.returncode}):\n{p.stderr[-2000:]}")
    s = json.loads((out / "summary.json").read_text())
    tm = s["timing"]
    return {"workers": workers, "conventions": conventions or "A,B,C", "wall_s": wall, "load_before": load, "load_after": _load(),
            "inner_wall_s": tm["wall_s"], "sweep_wall_s": tm["sweep_wall_s"],
            "tasks": s["settings"]["tasks"], "open_loop_law": s["open_loop"]["settings"]["run"]["law"],
            "scoreboard": (p.stdout.strip().splitlines() or [""])[-1],
            "task_seconds": sum(tm["task_seconds"].values()),
            "task_cpu_seconds": sum(tm.get("task_cpu_seconds", {}).values()),
            "schedule": tm.get("schedule", [])}


def predicted_wall(run1: dict, workers: int) -> float:
    """The wall time the 1-worker run's tasks would take on ``workers`` free cores (a model, not a run).

    Tasks last their measured CPU time (CPU-bound co-simulations) and are handed out longest-expected-
    cost first to the first free worker (what the scheduler does); everything outside the tasks (process
    and cluster start, shipping the FMUs, figures, summary) is taken as measured in the 1-worker run.
    """
    sched = sorted(run1["schedule"], key=lambda r: -float(r["cost"]))
    busy = [0.0] * workers
    for r in sched:
        k = busy.index(min(busy))
        busy[k] += float(r["cpu_s"] or 0.0)
    outside = run1["wall_s"] - sum(float(r["wall_s"] or 0.0) for r in run1["schedule"])
    return outside + max(busy)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts (0 = serial); default 1,2")
    ap.add_argument("--repeat", type=int, default=1, help="runs per worker count (median reported); default 1")
    ap.add_argument("--quick", action="store_true", help="benchmark the --quick reproduction instead")
    ap.add_argument("--fmu-dir", type=Path, default=Path("build/fmus"), help="FMU folder (built if missing)")
    ap.add_argument("--json", type=Path, default=None, help="write the measurements here")
    ap.add_argument("--conventions", default=None,
                    help="closed-loop convention sets to run, '/'-separated, alternating (e.g. A/A,B,C: (A) alone "
                         "vs all three); default: reproduce's default (A,B,C)")
    args = ap.parse_args(argv)
    sets = [c for c in (args.conventions or "").split("/") if c.strip()] or [None]
    counts = [int(x) for x in args.workers.split(",") if x.strip()]
    if not counts or any(c < 0 for c in counts) or args.repeat < 1:
        ap.error("--workers must list counts >= 0 and --repeat must be >= 1")
    from vrtcosim.fmu_build.build import ensure_fmus

    ensure_fmus(args.fmu_dir, log=lambda m: print(m, file=sys.stderr))  # not part of the timed runs
    runs = []
    with tempfile.TemporaryDirectory(prefix="vrt_bench_") as tmp:
        for r in range(args.repeat):
            for w, (ci, conv) in itertools.product(counts, enumerate(sets)):
                out = Path(tmp) / f"w{w}_r{r}_c{ci}"
                m = run_once(w, out, args.fmu_dir, args.quick, conv)
                runs.append(m)
                print(f"run {r + 1}/{args.repeat}, {w} worker(s), conventions {m['conventions']} "
                      f"({m['tasks']} tasks): {m['wall_s']:6.1f} s wall "
                      f"(sweep {m['sweep_wall_s']:.1f} s; tasks {m['task_seconds']:.1f} s wall, "
                      f"{m['task_cpu_seconds']:.1f} s CPU; 1-min load {m['load_before']:.2f} before, "
                      f"{m['load_after']:.2f} after)", flush=True)
    med = {w: statistics.median(m["wall_s"] for m in runs if m["workers"] == w) for w in counts}
    print()
    print(f"workload: {runs[0]['tasks']} tasks, open loop law '{runs[0]['open_loop_law']}', then the scoreboard: "
          f"{runs[0]['scoreboard']}")
    print(f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} CPUs, python "
          f"{platform.python_version()}; {'quick' if args.quick else 'full'} reproduction, "
          f"median of {args.repeat}")
    for w in counts:
        print(f"  {w} worker(s): {med[w]:6.1f} s")
    if len(sets) > 1:
        for w in counts:
            for conv in sets:
                sel = [m for m in runs if m["workers"] == w and m["conventions"] == (conv or "A,B,C")]
                print(f"  {w} worker(s), conventions {conv}: {statistics.median(m['wall_s'] for m in sel):6.1f} s "
                      f"wall, {statistics.median(m['task_cpu_seconds'] for m in sel):6.1f} s task CPU")
    speedup = predicted = None
    if 1 in med and 2 in med:
        speedup = med[1] / med[2]
        print(f"  speedup 2 vs 1 worker: {speedup:.2f}  (target >= 1.7; full run target < 180 s)")
        eff = [m["task_cpu_seconds"] / m["task_seconds"] for m in runs if m["workers"] == 2 and m["task_seconds"]]
        if eff:
            print(f"  with 2 workers the tasks got {100 * statistics.median(eff):.0f} % of a core each "
                  "(CPU time / wall time inside the tasks; < 100 % = the cores were shared with other work)")
    if 1 in med:
        one = min((m for m in runs if m["workers"] == 1), key=lambda m: abs(m["wall_s"] - med[1]))
        if one["schedule"]:
            predicted = predicted_wall(one, 2)
            print(f"  model, 2 free cores: {predicted:.1f} s, speedup {one['wall_s'] / predicted:.2f} (the 1-worker "
                  "run's tasks, by their CPU time, scheduled longest first on 2 workers)")
    if args.json:
        args.json.write_text(json.dumps({"runs": runs, "median_wall_s": med, "speedup_2_vs_1": speedup,
                                         "predicted_wall_2_free_cores_s": predicted,
                                         "quick": args.quick, "cpu_count": os.cpu_count(),
                                         "node": platform.node()}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
