"""``vrtcosim reproduce``: all five experiments of the paper, one Dask sweep, one summary.json.

More: docs/internals.md, section ``vrtcosim.experiments.reproduce``.
"""
from __future__ import annotations

import datetime as _dt
import math
import os
import platform
import shutil
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Callable, Dict, List, Optional

import numpy as np

from vrtcosim.engine.provenance import platform_info
from vrtcosim.experiments import disturbance as dist
from vrtcosim.experiments import freqresp as fr
from vrtcosim.experiments.claims import CONVENTIONS, counts, scoreboard_line, write_claims
from vrtcosim.experiments.common import REGIME_ORDER, jsonable, out_dir, versions, write_json
from vrtcosim.experiments.registry import EXPERIMENTS
from vrtcosim.experiments.scaling import natural_maneuver_frequency, scaled_system
from vrtcosim.experiments.sweep import Task, local_cluster, run_sweep
from vrtcosim.experiments.system_diagram import write_default_diagram
from vrtcosim.files import transactional, write_bytes
from vrtcosim.fmu_build.build import ensure_fmus

#: expected cost of the two non-sweep experiments [s of one core] (the scheduler's priorities only)
EXPERIMENT_COST_S = {"transient": 14.0, "filter_design": 3.0}
QUICK_TRANSIENT = {"levels": [0.2, 0.9], "rate": 5000.0}


def experiment_task(params: Dict[str, Any], fmu_dir) -> Dict[str, Any]:
    """A sweep task running one of the registered experiments (transient, filter_design) in a scratch folder.

    Returns ``{"summary": ..., "files": {name: bytes}}``; the caller writes the files.
    """
    name = str(params["name"])
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r} (known: {', '.join(sorted(EXPERIMENTS))})")
    args = SimpleNamespace(fmu_dir=Path(fmu_dir) if fmu_dir else Path("build/fmus"), **dict(params.get("args") or {}))
    tmp = Path(tempfile.mkdtemp(prefix=f"vrt_{name}_"))
    try:
        summary = EXPERIMENTS[name](tmp, args)
        files = {}
        for p in sorted(tmp.rglob("*")):
            if p.is_file():
                files[str(p.relative_to(tmp))] = p.read_bytes()
        summary = dict(summary)
        summary.pop("files", None)  # scratch paths; the files are re-listed where the caller writes them
        return {"summary": jsonable(summary), "files": files}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


#: the closed-loop conventions reproduce runs (docs/reproduction.md): label -> (summary section, pd_scaling)
CONVENTION_PARTS = {label: (key, scaling) for label, (key, scaling, _d) in CONVENTIONS.items()}


def plan(quick: bool = False, grid=None, conventions=("A", "B", "C")):
    """(tasks, parts): every task of the reproduction and, per part, the task indices; the closed loop once per
    convention in ``conventions`` ((A) always)."""
    g = fr.frequency_grid(*(fr.QUICK_GRID if quick else fr.DEFAULT_GRID)) if grid is None else grid
    fs = fr.FreqSettings(settle_s=8.0, fit_s=10.0) if quick else fr.FreqSettings()
    ds = dist.DisturbanceSettings(duration_s=20.0, discard_s=5.0) if quick else dist.DisturbanceSettings()
    tasks: List[Task] = []
    parts: Dict[str, List[int]] = {}

    def add(part, items):
        parts[part] = list(range(len(tasks), len(tasks) + len(items)))
        tasks.extend(items)

    targs = dict(QUICK_TRANSIENT) if quick else {}
    add("transient", [Task("vrtcosim.experiments.reproduce:experiment_task", {"name": "transient", "args": targs},
                           cost=EXPERIMENT_COST_S["transient"] * (0.2 if quick else 1.0), key="transient")])
    add("filter_design", [Task("vrtcosim.experiments.reproduce:experiment_task", {"name": "filter_design"},
                               cost=EXPERIMENT_COST_S["filter_design"], key="filter_design")])
    add("open_loop", fr.sweep_tasks("open", g, fs))
    for label in ("A",) + tuple(c for c in ("B", "C") if c in conventions):
        key, scaling = CONVENTION_PARTS[label]
        add(key, fr.sweep_tasks("closed", g, replace(fs, pd_scaling=scaling)))
    add("disturbance", [Task("vrtcosim.experiments.disturbance:run_law", {"variant": v, "settings": asdict(ds)},
                             cost=dist.expected_steps(ds) * 3.8e-4, key=f"disturbance-{v}")
                        for v in dist.VARIANTS])
    return tasks, parts, {"grid": g, "freq": fs, "disturbance": ds}


def _write_files(d: Path, files: Dict[str, bytes]) -> List[str]:
    out = []
    for rel, data in files.items():
        p = d / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        write_bytes(p, data)
        out.append(str(p))
    return out


def machine() -> Dict[str, Any]:
    return {"node": platform.node(), "system": platform.system(), "release": platform.release(),
            "machine": platform.machine(), "processor": platform.processor() or None,
            "cpu_count": os.cpu_count(), "python": platform.python_version(), **platform_info()}


def model_numbers(design=None) -> Dict[str, Any]:
    """The model-side numbers the claims table quotes (Sec. V scaling, the linear closed loop's poles)."""
    out: Dict[str, Any] = {"omega0_rad_s": natural_maneuver_frequency(design)}
    keys = ("K_MC_eq13_Hz_V", "C_over_M_rad_s", "C_s_over_M_s_rad_s", "scaled_diameter_m",
            "closed_loop_max_pole_real", "open_loop_trim_linear_cutoff_rad_s")
    for k in keys:
        out[k] = {}
    for r in REGIME_ORDER:
        ss = scaled_system(design, regime=r)
        out["K_MC_eq13_Hz_V"][r] = ss.K_MC_s
        out["C_over_M_rad_s"][r] = ss.C / ss.physical.M
        out["C_s_over_M_s_rad_s"][r] = ss.C_s / ss.M_s
        out["scaled_diameter_m"][r] = ss.d_s
        out["closed_loop_max_pole_real"][r] = float(np.max(np.real(fr.linear_model(r).closed_loop_poles())))
        out["open_loop_trim_linear_cutoff_rad_s"][r] = fr.linear_cutoff("open", r, law="trim")
    return out


@transactional("out")  # incomplete until its manifest; no stale file of an earlier run
def reproduce(out, workers: int = 2, scheduler: Optional[str] = None, quick: bool = False, fmu_dir=None,
              progress: bool = True, client=None, log: Optional[Callable[[str], None]] = None,
              grid=None, conventions=("A", "B", "C")) -> Dict[str, Any]:
    """Run the five experiments and write figures, tables and ``summary.json`` into ``out``; the closed loop
    under each of ``conventions`` ((A) always; (B), (C) in summary.json's ``closed_loop_trim``,
    ``closed_loop_force`` and the second closed-loop figure)."""
    bad = [c for c in conventions if c not in CONVENTIONS]
    if bad:
        raise ValueError(f"unknown closed-loop convention(s) {', '.join(map(repr, bad))} (known: A, B, C)")
    say = log or (lambda m: print(m, file=sys.stderr))
    t0 = time.perf_counter()
    d = out_dir(out)
    fmu_dir = Path(fmu_dir) if fmu_dir is not None else Path("build/fmus")
    ensure_fmus(fmu_dir, log=lambda *a: say(" ".join(str(x) for x in a)))
    local = client is None and scheduler is None and int(workers) > 0
    cluster = own = None
    try:  # the local cluster is closed whatever fails (planning, the client, the sweep)
        with ThreadPoolExecutor(1) as pool:
            # plan (the linear models, python-control's import) while the local workers start
            planned = pool.submit(plan, quick, grid, tuple(conventions))
            if local:
                from distributed import Client


                t_c = time.perf_counter()
                cluster = local_cluster(int(workers))
                client = own = Client(cluster)
                t_cluster = time.perf_counter() - t_c
            tasks, parts, cfg = planned.result()
        say(f"reproduce: {len(tasks)} co-simulations and experiments, "
            + ("serial" if (workers == 0 and not scheduler and client is None) else
               f"on {scheduler or (str(workers) + ' local worker processes')}"))
        res = run_sweep(tasks, fmu_dir, workers=workers, scheduler=scheduler, client=client, progress=progress,
                        desc="reproduce", log=say)
    finally:
        if own is not None:
            own.close()
        if cluster is not None:
            cluster.close()
    if local:
        res.mode = "dask-local"
    t_sweep = res.wall_s
    summary: Dict[str, Any] = {}
    failed_parts = set()
    for f in res.failures:
        for part, idx in parts.items():
            if f["index"] in idx:
                failed_parts.add(part)
    # ---- transient, filter design: their own summaries and files
    for part in ("transient", "filter_design"):
        r = res.rows[parts[part][0]]
        if r is None:
            continue
        sub = d / part
        sub.mkdir(exist_ok=True)
        files = _write_files(sub, r["files"])
        s = r["summary"]
        if part == "transient":
            summary["transient"] = dict(s["transient"])
            summary["transient"]["settings"] = s.get("settings")
            summary["transient"]["files"] = files
        else:
            summary["pm"] = dict(s["pm"])
            summary["pm"]["settings"] = s.get("settings")
            summary["filter_design"] = dict(s["filter_design"])
            summary["filter_design"]["files"] = files
    # ---- frequency responses
    loops = [("open_loop", "open", cfg["freq"])] + [
        (key, "closed", replace(cfg["freq"], pd_scaling=scaling)) for key, scaling in CONVENTION_PARTS.values()
        if key in parts]
    for part, loop, fs in loops:
        rows = [res.rows[i] for i in parts[part]]
        summary[part] = fr.summarize(loop, rows, cfg["grid"], fs, out=d)
        summary[part]["failed_cases"] = [f for f in res.failures if f["index"] in parts[part]]
    others = {label: summary[key] for label, (key, _s) in CONVENTION_PARTS.items() if label != "A" and key in summary}
    if others:
        fig = fr.conventions_figure(d, others, cfg["grid"])
        summary["closed_loop_conventions_figure"] = str(fig)
    # ---- disturbance
    drows = [res.rows[i] for i in parts["disturbance"]]
    if all(r is not None for r in drows):
        summary["disturbance"] = dist.summarize(drows, cfg["disturbance"], out=d)
    wall = time.perf_counter() - t0
    summary["failures"] = [{"task": f["key"], "params": f["params"], "error": f["error"]} for f in res.failures]
    summary["settings"] = {
        "quick": bool(quick),
        "mode": res.mode, "workers": res.workers, "scheduler": scheduler,
        "tasks": len(tasks),
        "fmu_dir": str(fmu_dir),
        "regimes": list(REGIME_ORDER),
        "frequency_grid_rad_s": [float(x) for x in cfg["grid"]],
        "closed_loop_conventions": {label: {"summary": key, "pd_scaling": scaling, "convention": CONVENTIONS[label][2]}
                                    for label, (key, scaling) in CONVENTION_PARTS.items() if key in parts},
    }
    summary["timing"] = {"wall_s": wall, "sweep_wall_s": t_sweep,
                         "cluster_start_s": t_cluster if local else None,
                         "task_seconds": {part: float(sum(res.task_wall_s[i] or 0.0 for i in idx))
                                          for part, idx in parts.items()},
                         "task_cpu_seconds": {part: float(sum(res.task_cpu_s[i] or 0.0 for i in idx))
                                              for part, idx in parts.items()},
                         "processes": len({p for p in res.task_pid if p is not None}),
                         "schedule": [{"task": res.tasks[i].label(i), "cost": res.tasks[i].cost,
                                       "wall_s": res.task_wall_s[i], "cpu_s": res.task_cpu_s[i],
                                       "pid": res.task_pid[i]} for i in range(len(res.tasks))]}
    summary["model"] = model_numbers()
    summary["system_diagram"] = write_default_diagram(d, fmu_dir)
    summary["versions"] = versions()
    summary["date"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    summary["machine"] = machine()
    write_json(d / "summary.json", summary)

    rows = write_claims(d, jsonable(summary))
    summary["claims"] = {"scoreboard": scoreboard_line(rows), "counts": counts(rows),
                         "files": [str(d / "claims.json"), str(d / "claims.md")]}
    for line in res.failure_lines():
        say(line)
    return summary


def portable_summary(summary: Dict[str, Any], out) -> Dict[str, Any]:
    """A copy of a summary with this machine's paths removed (for committing it): files under ``out`` become
    ``results/...``, other absolute paths (a worker's scratch copy of an FMU) their file name."""
    root = str(Path(out).resolve())

    def fix(v):
        if isinstance(v, dict):
            return {k: fix(x) for k, x in v.items()}
        if isinstance(v, list):
            return [fix(x) for x in v]
        if isinstance(v, str) and v.startswith("/"):
            r = str(Path(v).resolve())
            return "results/" + str(Path(r).relative_to(root)) if r.startswith(root + "/") else Path(v).name
        return v

    return fix(jsonable(summary))


#: the summary.json keys the summary must have (tests check them)
REQUIRED_KEYS = (
    [f"{loop}.{k}.{r}" for loop in ("open_loop", "closed_loop")
     for k in ("cutoff_rad_s", "gain_db_low_omega", "gain_db_high_omega", "max_abs_db_error_below_cutoff")
     for r in REGIME_ORDER]
    + ["transient.tau_star_fit", "transient.tau_star_model", "disturbance.rms_error_pd_m",
       "disturbance.rms_error_observer_m", "pm.wind_speed_m_s", "pm.peak_rad_s", "pm.cutoff_95_rad_s",
       "versions", "date", "machine"])


def missing_keys(summary: Dict[str, Any]) -> List[str]:
    """The REQUIRED_KEYS absent from a summary (dotted paths)."""
    out = []
    for k in REQUIRED_KEYS:
        node: Any = summary
        for part in k.split("."):
            if not isinstance(node, dict) or part not in node:
                out.append(k)
                break
            node = node[part]
    return out


def headline(summary: Dict[str, Any]) -> List[str]:
    """A few lines for the terminal."""
    lines = []

    def f(x, fmt="{:.3g}"):
        return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt.format(x)

    for part, name in (("open_loop", "open loop"), ("closed_loop", "closed loop (A)"),
                       ("closed_loop_trim", "closed loop (B)"), ("closed_loop_force", "closed loop (C)")):
        s = summary.get(part)
        if not s:
            continue
        cut = ", ".join(f"{r} {f(s['cutoff_rad_s'].get(r))} (linear {f(s['linear_cutoff_rad_s'].get(r))})"
                        for r in REGIME_ORDER)
        lines.append(f"{name} -3 dB cutoff [rad/s]: {cut}")
    t = summary.get("transient")
    if t:
        lines.append(f"transient: tau* fitted {f(t.get('tau_star_fit'), '{:.4f}')} vs FMU {f(t.get('tau_star_model'))}")
    pm = summary.get("pm")
    if pm:
        lines.append(f"PM sea, wind {f(pm.get('wind_speed_m_s'))} m/s: peak {f(pm.get('peak_rad_s'))} rad/s, 95 % of "
                     f"the elevation energy below {f(pm.get('cutoff_95_rad_s'))} rad/s")
    ds = summary.get("disturbance")
    if ds:
        lines.append(f"station keeping: RMS error PD {1e3 * ds['rms_error_pd_m']:.2f} mm, observer law "
                     f"{1e3 * ds['rms_error_observer_m']:.2f} mm (ratio {ds['rms_ratio_pd_over_observer']:.2f})")
    tm = summary.get("timing", {})
    st = summary.get("settings", {})
    lines.append(f"{st.get('tasks')} tasks, {st.get('mode')} with {st.get('workers')} worker(s): "
                 f"{f(tm.get('wall_s'), '{:.1f}')} s wall")
    if summary.get("claims"):
        lines.append(summary["claims"]["scoreboard"])  # last: the line a user reads
    return lines


__all__ = ["reproduce", "plan", "experiment_task", "REQUIRED_KEYS", "missing_keys", "headline", "machine",
           "model_numbers", "portable_summary"]
