"""Our master against the peers on the same work: the four-FMU closed loop, same FMUs, same SSP.

    python benchmarks/peers.py [--duration 60] [--step 0.001] [--runs 3] [--fmu-dir build/fmus]
                               [--tools vrtcosim,vrtcosim-gs,libcosim,ecos,fmpy-ssp,fmpy-loop]
                               [--modes pinned,unpinned] [--json results.json]

The default system (``vrtcosim.design.default_system``) is exported once with
``vrtcosim.ssp.export_ssp``; every tool then runs that SSP (fmpy-loop: the same
FMUs) for ``--duration`` simulated seconds at ``--step``, each run in a FRESH
PROCESS, ``--runs`` rounds (each round runs every tool once, in an order
rotated from round to round, so all tools meet the same load); the table shows the median steps/s and our ratio
(vrtcosim / peer: > 1 means we are faster), per wall-clock second and per
CPU-second of the process (all its threads): on a shared machine the CPU
figure is the steadier one, while the wall figure also shows what a threaded
master gains (unpinned) or loses (pinned) from its threads.

What is timed: the stepping only, after loading, instantiation and
initialization (libcosim initializes in its first step, so that step is not
timed; fmpy's ``simulate_ssp`` is timed from the end of its last FMU
instantiation to its first ``free_fmu``, by wrapping those two functions).  Recording: our
master records one variable at the first and last step, libcosim and ecos
record nothing, fmpy's SSP runner always records every connector.

``pinned``: the child process is bound to one CPU (``os.sched_setaffinity``)
before anything is loaded, threads included -- the comparison that counts on a
shared machine, since threaded masters (libcosim's pool, ecos's parallel
stepping) otherwise vary several-fold with the load.  ``unpinned``: as the OS
schedules it; libcosim and ecos then run their default parallel stepping.

Tools: ``vrtcosim`` (our master, Jacobi like the peers), ``vrtcosim-gs`` (our
default Gauss-Seidel), ``libcosim`` (libcosimpy, fixed-step = Jacobi, step from
the SSP's OSP annotation), ``ecos`` (ecospy, Jacobi, its default parallel stepping),
``fmpy-ssp`` (fmpy.ssp.simulate_ssp, Jacobi), ``fmpy-loop`` (a plain Jacobi
loop of fmpy FMU2Slave calls, for reference).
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

ROOT = Path(__file__).resolve().parent.parent
ALL_TOOLS = ("vrtcosim", "vrtcosim-gs", "libcosim", "ecos", "fmpy-ssp", "fmpy-loop")
PEER_OF = {"libcosim": "libcosim", "ecos": "ecos", "fmpy-ssp": "fmpy-ssp"}


# ---------------------------------------------------------------------- workers (one per fresh process)
def _steps(duration: float, step: float) -> int:
    return int(round(duration / step))


def work_vrtcosim(ssp: str, duration: float, step: float, algorithm: str) -> dict:
    from vrtcosim.engine.execution import Execution
    from vrtcosim.ssp import load_ssp

    system = load_ssp(ssp)
    n = _steps(duration, step)
    ex = Execution(system, stop=n * step, step=step, algorithm=algorithm, record=["vehicle.position"],
                   interval=n * step, handle_sigint=False)
    try:
        ex.initialize()
        t0, c0 = time.perf_counter(), time.process_time()
        res = ex.run()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        ex.close()
    return {"steps": n, "wall": wall, "cpu": cpu, "final_position": float(res["vehicle.position"][-1])}


def work_libcosim(ssp: str, duration: float, step: float) -> dict:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(ssp)  # step from the OSP annotation; no observer (it would read every
    n = _steps(duration, step)                # variable of every FMU each step)
    h_ns = int(round(step * 1e9))
    ex.step(1)  # libcosim initializes the slaves in its first step: keep it out of the timing
    t0, c0 = time.perf_counter(), time.process_time()
    ok = ex.simulate_until(n * h_ns)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if not ok or ex.status().current_time != n * h_ns:
        raise RuntimeError(f"libcosim stopped early: {ex.status()}")
    return {"steps": n - 1, "wall": wall, "cpu": cpu}


def work_ecos(ssp: str, duration: float, step: float) -> dict:
    from ecospy.EcosSimulation import EcosSimulation
    from ecospy.lib import EcosLib

    from vrtcosim.interop.peers import read_ssp

    EcosLib.set_log_level("err")
    pset = read_ssp(ssp).parameter_set_name
    sim = EcosSimulation(ssp_path=ssp, step_size=step)
    n = _steps(duration, step)
    sim.init(parameter_set=pset)
    t0, c0 = time.perf_counter(), time.process_time()
    sim.step(n)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    pos = sim.get_real("vehicle::position")
    sim.terminate()
    sim.free()
    return {"steps": n, "wall": wall, "cpu": cpu, "final_position": pos}


def work_fmpy_ssp(ssp: str, duration: float, step: float) -> dict:
    import fmpy.ssp.simulation as fs
    from fmpy.ssp.ssd import Parameter, ParameterSet

    from vrtcosim.interop.peers import read_ssp

    view = read_ssp(ssp)
    pset = ParameterSet(name="bindings")
    for comp, vals in view.bindings.items():
        for var, val in vals.items():
            pset.parameters.append(Parameter(name=f"{comp}.{var}", value=val))
    n = _steps(duration, step)
    # simulate_ssp cannot be split: time from the end of the last instantiation to the first free
    marks = {}
    inst, free = fs.instantiate_fmu, fs.free_fmu

    def instantiate(*a, **kw):
        r = inst(*a, **kw)
        marks["t0"], marks["c0"] = time.perf_counter(), time.process_time()
        return r

    def free_first(*a, **kw):
        marks.setdefault("t1", time.perf_counter())
        marks.setdefault("c1", time.process_time())
        return free(*a, **kw)

    fs.instantiate_fmu, fs.free_fmu = instantiate, free_first
    try:
        res = fs.simulate_ssp(ssp, stop_time=n * step, step_size=step, parameter_set=pset)
    finally:
        fs.instantiate_fmu, fs.free_fmu = inst, free
    return {"steps": len(res), "wall": marks["t1"] - marks["t0"], "cpu": marks["c1"] - marks["c0"],
            "final_position": float(res["vehicle.position"][-1])}


def work_fmpy_loop(ssp: str, duration: float, step: float) -> dict:
    """A plain Jacobi loop of fmpy FMU2Slave calls (batched get/set per unit)."""
    import shutil
    import zipfile

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from vrtcosim.interop.peers import read_ssp

    view = read_ssp(ssp)
    tmp = tempfile.mkdtemp(prefix="vrtcosim_bench_")
    fmus = {}
    with zipfile.ZipFile(ssp) as z:
        for comp, src in view.components.items():
            path = z.extract(src, tmp)
            md = read_model_description(path)
            vr = {v.name: v.valueReference for v in md.modelVariables}
            var = {v.name: v for v in md.modelVariables}
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                            instanceName=comp)
            fmus[comp] = (fmu, vr, var)
    for comp, (fmu, vr, var) in fmus.items():
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        for name, val in view.bindings.get(comp, {}).items():
            t = var[name].type
            if t == "Real":
                fmu.setReal([vr[name]], [float(val)])
            elif t == "Boolean":
                fmu.setBoolean([vr[name]], [bool(val)])
            else:
                fmu.setInteger([vr[name]], [int(val)])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
    comps = list(fmus)
    outs = {c: sorted({sc for su, sc, _, _ in view.connections if su == c}) for c in comps}
    ins = {c: [(dc, su, sc) for su, sc, du, dc in view.connections if du == c] for c in comps}
    out_vr = {c: [fmus[c][1][o] for o in outs[c]] for c in comps}
    in_vr = {c: [fmus[c][1][i[0]] for i in ins[c]] for c in comps}
    vals = {c: dict(zip(outs[c], fmus[c][0].getReal(out_vr[c]))) if out_vr[c] else {} for c in comps}
    n = _steps(duration, step)
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(n):
        t = k * step
        for c in comps:
            fmu = fmus[c][0]
            if in_vr[c]:
                fmu.setReal(in_vr[c], [vals[su][sc] for _, su, sc in ins[c]])
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=step)
        for c in comps:
            if out_vr[c]:
                vals[c] = dict(zip(outs[c], fmus[c][0].getReal(out_vr[c])))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    pos = vals["vehicle"]["position"]
    for fmu, _, _ in fmus.values():
        fmu.terminate()
        fmu.freeInstance()
    shutil.rmtree(tmp, ignore_errors=True)
    return {"steps": n, "wall": wall, "cpu": cpu, "final_position": pos}


def worker(args) -> int:
    if args.pin is not None:
        os.sched_setaffinity(0, {args.pin})
    tool = args.worker
    if tool == "vrtcosim":
        r = work_vrtcosim(args.ssp, args.duration, args.step, "jacobi")
    elif tool == "vrtcosim-gs":
        r = work_vrtcosim(args.ssp, args.duration, args.step, "gauss-seidel")
    elif tool == "libcosim":
        r = work_libcosim(args.ssp, args.duration, args.step)
    elif tool == "ecos":
        r = work_ecos(args.ssp, args.duration, args.step)
    elif tool == "fmpy-ssp":
        r = work_fmpy_ssp(args.ssp, args.duration, args.step)
    elif tool == "fmpy-loop":
        r = work_fmpy_loop(args.ssp, args.duration, args.step)
    else:
        raise SystemExit(f"peers.py: unknown tool {tool!r}")
    r["cpus"] = sorted(os.sched_getaffinity(0))
    print("RESULT " + json.dumps(r), flush=True)
    return 0


# ---------------------------------------------------------------------- parent
def run_child(tool: str, ssp: Path, duration: float, step: float, pin, timeout: float) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", tool, "--ssp", str(ssp),
           "--duration", repr(duration), "--step", repr(step)]
    if pin is not None:
        cmd += ["--pin", str(pin)]
    env = dict(os.environ)
    env.setdefault("PYTHONHASHSEED", "0")
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:.0f} s"}
    for line in p.stdout.splitlines():
        if line.startswith("RESULT "):
            r = json.loads(line[7:])
            r["rc"] = p.returncode
            return r
    tail = (p.stderr.strip().splitlines() or [""])[-1]
    return {"error": f"exit {p.returncode}: {tail[:200]}"}


def available_tools(tools):
    from vrtcosim import peers

    out, why = [], {}
    for t in tools:
        peer = PEER_OF.get(t)
        if peer:
            ok, reason = peers.available(peer)
            if not ok:
                why[t] = reason
                continue
        out.append(t)
    return out, why


def prepare_ssp(fmu_dir: Path, out: Path, duration: float, step: float) -> Path:
    from vrtcosim.design import default_system
    from vrtcosim.fmu_build.build import build_unit
    from vrtcosim.ssp import export_ssp
    from vrtcosim_fmus import MODELS

    for unit, model in MODELS.items():  # the product's four
        if not (fmu_dir / f"{model}.fmu").is_file():
            print(f"building {model}.fmu ...", file=sys.stderr)
            build_unit(unit, fmu_dir)
    system = default_system(fmu_dir, stop=duration, step=step)
    system.experiment.algorithm = "jacobi"
    return export_ssp(system, out)


def machine() -> str:
    cpu = platform.processor() or ""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} CPUs, {platform.system()} {platform.release()}, Python {platform.python_version()}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds (default 60)")
    ap.add_argument("--step", type=float, default=1e-3, help="communication step [s] (default 0.001)")
    ap.add_argument("--runs", type=int, default=3, help="fresh-process runs per tool and mode (median)")
    ap.add_argument("--fmu-dir", type=Path, default=ROOT / "build" / "fmus")
    ap.add_argument("--tools", default=",".join(ALL_TOOLS))
    ap.add_argument("--modes", default="pinned,unpinned")
    ap.add_argument("--cpu", type=int, default=None, help="CPU to pin to (default: the first allowed)")
    ap.add_argument("--timeout", type=float, default=1800.0, help="per run [s]")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--ssp", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--pin", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return worker(args)
    tools = [t.strip() for t in args.tools.split(",") if t.strip()]
    bad = [t for t in tools if t not in ALL_TOOLS]
    if bad:
        ap.error(f"unknown tool(s) {', '.join(bad)}; known: {', '.join(ALL_TOOLS)}")
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    if any(m not in ("pinned", "unpinned") for m in modes):
        ap.error("--modes takes pinned and/or unpinned")
    if args.duration <= 0 or args.step <= 0 or args.runs < 1:
        ap.error("--duration, --step and --runs must be positive")
    cpu = args.cpu if args.cpu is not None else min(os.sched_getaffinity(0))
    tools, missing = available_tools(tools)
    for t, why in missing.items():
        print(f"skipping {t}: {why}")
    from vrtcosim import peers

    with tempfile.TemporaryDirectory() as td:
        ssp = prepare_ssp(args.fmu_dir, Path(td) / "system.ssp", args.duration, args.step)
        n = _steps(args.duration, args.step)
        print(f"four-FMU closed loop, {args.duration:g} s at {args.step:g} s = {n} steps, {args.runs} fresh-process "
              f"runs each; {machine()}; {time.strftime('%Y-%m-%d')}")
        results = {}
        for mode in modes:
            pin = cpu if mode == "pinned" else None
            raw = {t: {"rates": [], "cpu_rates": [], "errors": [], "finals": []} for t in tools}
            # runs interleaved, the tools' order rotated each round: every tool meets the same load phases
            for r_i in range(args.runs):
                for tool in tools[r_i % len(tools):] + tools[:r_i % len(tools)]:
                    r = run_child(tool, ssp, args.duration, args.step, pin, args.timeout)
                    d = raw[tool]
                    if "error" in r:
                        d["errors"].append(r["error"])
                        continue
                    d["rates"].append(r["steps"] / r["wall"])
                    d["cpu_rates"].append(r["steps"] / r["cpu"])
                    if "final_position" in r:
                        d["finals"].append(r["final_position"])
            for tool in tools:
                d = raw[tool]
                rates, cpu_rates, errors = d["rates"], d["cpu_rates"], d["errors"]
                results[(mode, tool)] = {**d, "median": statistics.median(rates) if rates else None,
                                         "cpu_median": statistics.median(cpu_rates) if cpu_rates else None}
                med = results[(mode, tool)]["median"]
                print(f"  {mode:8s} {tool:12s} " + (f"{med:10.0f} steps/s wall (runs: "
                      + ", ".join(f"{x:.0f}" for x in rates) + f"), {statistics.median(cpu_rates):.0f} per CPU-s"
                      if med else "failed") + (f"  errors: {errors[0]}" if errors else ""), flush=True)
        print()
        print(f"{'mode':8s} {'tool':12s} {'steps/s':>10s} {'vrtcosim/tool':>14s} {'steps/CPU-s':>12s} "
              f"{'vrtcosim/tool':>14s}")
        for mode in modes:
            ours = results.get((mode, "vrtcosim"), {}).get("median")
            ours_c = results.get((mode, "vrtcosim"), {}).get("cpu_median")
            for tool in tools:
                med, medc = results[(mode, tool)]["median"], results[(mode, tool)]["cpu_median"]
                ratio = f"{ours / med:14.2f}" if (ours and med) else f"{'-':>14s}"
                ratio_c = f"{ours_c / medc:14.2f}" if (ours_c and medc) else f"{'-':>14s}"
                print(f"{mode:8s} {tool:12s} " + (f"{med:10.0f}" if med else f"{'failed':>10s}") + " " + ratio
                      + " " + (f"{medc:12.0f}" if medc else f"{'-':>12s}") + " " + ratio_c)
        if args.json:
            args.json.write_text(json.dumps({
                "date": time.strftime("%Y-%m-%d"), "machine": machine(), "duration": args.duration,
                "step": args.step, "runs": args.runs, "versions": peers.versions(),
                "results": [{"mode": m, "tool": t, **v} for (m, t), v in results.items()]}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
