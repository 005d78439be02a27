"""Real-time benchmark: the hybrid system (emulated thruster + virtual ocean/vehicle/controller FMUs).

The thruster is the rig emulator in its own process (``vrtcosim rig``, 10 kHz
load cell, loopback UDP); the master paces the default system to the wall
clock at 1 kHz and at 500 Hz.  Printed per rate: lateness p50/p99/max of the
step starts, the overruns (steps starting > 2 ms late) and how many steps
started > 0.5 ms late, the round trip to the rig (p50/p99/max), frames
missed (deadline = half the step) and the load average before and after.

Target: p99 lateness < 0.5 ms and no overrun > 2 ms at 1 kHz.

    python benchmarks/realtime.py [--duration 60] [--rates 1000,500] [--priority 50] [--cpu 1]
                                  [--fmu-dir build/fmus] [--json out.json] [--load N --runs R]

``--load N`` starts N CPU-bound processes beside the run (contention, as on a shared CI machine) and
``--runs R`` repeats each rate R times; each run then bridges missed frames as ``vrtcosim run`` does
(the unit's default ``hold``: 50 ms of wall time, at least 10 steps; or ``--hold``), so a run that
aborts on them is counted: the abort rate is printed per rate.  Without ``--load`` misses are only
counted (``--hold`` 1000000).  Printed per run besides: the answers used late (``late_used``) and the
oldest the measurement held grew (``staleness_max_steps``).

``--priority N`` runs both the master's loop and the rig under SCHED_FIFO
(needs root or CAP_SYS_NICE); ``--cpu C`` pins the master to CPU C (the rig
to the other one, when there are two or more).  Without them the figures
show what an ordinary user process gets on a shared machine.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _fmus(fmu_dir):
    from vrtcosim.fmu_build.build import build_unit
    from vrtcosim_fmus import MODELS  # the product's four: name -> model identifier

    d = Path(fmu_dir) if fmu_dir else ROOT / "build" / "fmus"
    missing = [u for u in MODELS if not (d / f"{MODELS[u]}.fmu").exists()]
    if missing:
        if fmu_dir is None:
            d = Path(tempfile.mkdtemp(prefix="vrtcosim_fmus_"))
            missing = list(MODELS)
        print(f"building {', '.join(missing)} into {d}", file=sys.stderr)
        for u in missing:
            build_unit(u, d)
    return d


BUSY = "while True: pass"


def start_load(n: int):
    """N CPU-bound processes (ended by stop_load); they run at the default priority, like any other job."""
    return [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(n)]


def stop_load(procs) -> None:
    for p in procs:
        p.kill()
    for p in procs:
        p.wait()


def run_rate(fmu_dir, rate: float, duration: float, priority, cpu, rig_args, hold=1_000_000):
    from vrtcosim.design import default_system
    from vrtcosim.engine.execution import Execution
    from vrtcosim.engine.pacing import Pacer
    from vrtcosim.hil.rig import RigProcess
    from vrtcosim.hil.unit import swap

    h = 1.0 / rate
    extra = list(rig_args)
    if priority is not None:
        extra += ["--priority", str(priority)]
    with RigProcess("--unit", "thruster", "--quiet", *extra) as rig:
        if cpu is not None and hasattr(os, "sched_setaffinity"):
            others = sorted(os.sched_getaffinity(0) - {cpu})
            if others:
                os.sched_setaffinity(rig.pid, {others[0]})
        system = default_system(str(fmu_dir), stop=duration, step=h)
        swap(system, "thruster", rig.url, hold_steps=hold)  # None: the unit's default, as vrtcosim run
        pacer = Pacer(priority=priority, cpu=cpu)
        load0 = os.getloadavg()
        ex = Execution(system, record=["vehicle.position", "thruster.thrust_step_average"], interval=0.01,
                       pacer=pacer, handle_sigint=True)
        t0 = time.perf_counter()
        aborted = None
        try:
            ex.run()
        except Exception as e:  # noqa: BLE001 - under --load an abort is a result, counted
            aborted = str(e)
            pacer.stop()
        wall = time.perf_counter() - t0
        prov = ex.provenance()
        ex.close()
    s = pacer.summary()
    lat = pacer.lateness
    if aborted is not None:
        return {"rate_hz": rate, "step_s": h, "aborted": aborted, "wall_s": wall, "steps": s["steps"],
                "loadavg_before": list(load0), "loadavg_after": s["loadavg"]}
    hw = prov["units"]["thruster"]
    return {
        "rate_hz": rate, "step_s": h, "duration_s": duration, "wall_s": wall, "steps": s["steps"],
        "lateness_p50_ms": s["lateness_p50_s"] * 1e3, "lateness_p99_ms": s["lateness_p99_s"] * 1e3,
        "lateness_max_ms": s["lateness_max_s"] * 1e3, "overruns_gt_2ms": s["overruns"],
        "overrun_events": s["overrun_events"],
        "late_gt_0.5ms": int(np.sum(lat > 5e-4)),
        "rtt_p50_ms": hw["rtt_s"]["p50"] * 1e3 if hw["rtt_s"]["p50"] is not None else None,
        "rtt_p99_ms": hw["rtt_s"]["p99"] * 1e3 if hw["rtt_s"]["p99"] is not None else None,
        "rtt_max_ms": hw["rtt_s"]["max"] * 1e3 if hw["rtt_s"]["max"] is not None else None,
        "frames": hw["frames"], "deadline_ms": 0.5 * h * 1e3, "hold_steps": hw["hold_steps"],
        "staleness_max_steps": hw.get("staleness_max_steps"),
        "loadavg_before": list(load0), "loadavg_after": s["loadavg"],
        "priority": priority, "cpu": cpu, "aborted": None,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="simulated (= wall) seconds per rate (default 60)")
    ap.add_argument("--rates", default="1000,500", help="comma-separated step rates [Hz] (default 1000,500)")
    ap.add_argument("--priority", type=int, default=None, help="SCHED_FIFO priority for the master and the rig")
    ap.add_argument("--cpu", type=int, default=None, help="pin the master's loop to this CPU")
    ap.add_argument("--fmu-dir", default=None, help="folder of the FMUs (built there if missing)")
    ap.add_argument("--noise", type=float, default=0.0, help="rig load-cell noise [N rms per sample]")
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    ap.add_argument("--load", type=int, default=0, metavar="N", help="N CPU-bound processes beside the run")
    ap.add_argument("--runs", type=int, default=1, metavar="R", help="runs per rate (default 1)")
    ap.add_argument("--hold", type=int, default=None, metavar="STEPS",
                    help="steps the measurement held may age before a run aborts (default with --load: the unit's "
                         "default, as vrtcosim run; else 1000000, only counted)")
    args = ap.parse_args(argv)
    if args.load < 0 or args.runs < 1 or (args.hold is not None and args.hold < 0):
        ap.error("--load must be >= 0, --runs >= 1, --hold >= 0")
    hold = args.hold if args.hold is not None else (None if args.load else 1_000_000)
    try:
        rates = [float(r) for r in args.rates.split(",") if r.strip()]
    except ValueError:
        ap.error(f"--rates {args.rates!r} must be numbers")
    if args.duration <= 0 or any(r <= 0 for r in rates):
        ap.error("--duration and --rates must be > 0")
    fmu_dir = _fmus(args.fmu_dir)
    rig_args = ["--noise", str(args.noise)] if args.noise else []
    results = []
    print(f"hybrid system (emulated thruster over loopback UDP + ocean/vehicle/controller FMUs), "
          f"{args.duration:g} s per rate, {os.cpu_count()} CPUs, priority {args.priority}, cpu {args.cpu}, "
          f"{args.load} busy processes beside it, {args.runs} run(s) per rate, "
          f"hold {'the default' if hold is None else hold} steps")
    load = start_load(args.load)
    try:
        for rate in rates:
            runs = [run_rate(fmu_dir, rate, args.duration, args.priority, args.cpu, rig_args, hold)
                    for _ in range(args.runs)]
            results.extend(runs)
            _report(rate, runs)
    finally:
        stop_load(load)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


def _report(rate, runs):
    ended = [r for r in runs if r["aborted"] is not None]
    refused = [r for r in ended if "nothing was sent to the rig" in r["aborted"]]  # before the first step
    aborted = [r for r in ended if r not in refused]
    if len(runs) > 1 or ended:
        n = len(runs)
        print(f"{rate:6g} Hz: {n - len(ended)} of {n} runs completed, {len(refused)} refused before the first step, "
              f"aborted mid-run {len(aborted)} of {n} ({100 * len(aborted) / n:.0f} %)"
              + "".join(f"\n    refused: {r['aborted'][:240]}" for r in refused)
              + "".join(f"\n    abort after {r['steps']} steps: {r['aborted'][:240]}" for r in aborted), flush=True)
    for r in runs:
        if r["aborted"] is not None:
            continue
        f = r["frames"]
        print(f"{rate:6g} Hz: {r['steps']} steps in {r['wall_s']:.2f} s wall | lateness p50 {r['lateness_p50_ms']:.3f} "
              f"p99 {r['lateness_p99_ms']:.3f} max {r['lateness_max_ms']:.3f} ms | overruns >2 ms: "
              f"{r['overruns_gt_2ms']} (in {r['overrun_events']} stalls), steps >0.5 ms late: {r['late_gt_0.5ms']} | rig round trip p50 "
              f"{r['rtt_p50_ms']:.3f} p99 {r['rtt_p99_ms']:.3f} max {r['rtt_max_ms']:.3f} ms, "
              f"missed {f['missed']}/{f['sent']} (deadline {r['deadline_ms']:g} ms), {f.get('late_used', 0)} "
              f"used late, held at most {r['staleness_max_steps']} steps old (hold {r['hold_steps']}) | load average "
              f"{' '.join(f'{x:.2f}' for x in r['loadavg_before'])} -> "
              f"{' '.join(f'{x:.2f}' for x in r['loadavg_after'])}", flush=True)
        if rate == 1000.0:
            ok = r["lateness_p99_ms"] < 0.5 and r["lateness_max_ms"] <= 2.0
            print(f"target at 1 kHz (p99 < 0.5 ms, no overrun > 2 ms): {'met' if ok else 'NOT met'} "
                  f"(p99 {r['lateness_p99_ms']:.3f} ms, max {r['lateness_max_ms']:.3f} ms)")


if __name__ == "__main__":
    sys.exit(main())
