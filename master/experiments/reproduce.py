"""``vrtcosim reproduce``: the registered experiments (the paper's five and any other), one Dask sweep, one summary.json.

More: docs/internals.md, section ``vrtcosim.experiments.reproduce``.
"""
from __future__ import annotations

import datetime as _dt
import os
import platform
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence

import numpy as np

from vrtcosim.engine.provenance import platform_info
from vrtcosim.experiments import freqresp as fr
from vrtcosim.experiments.claims import CONVENTIONS, counts, scoreboard_line, write_claims
from vrtcosim.experiments.common import REGIME_ORDER, jsonable, out_dir, versions, write_json
from vrtcosim.experiments.registry import Experiment, ExperimentRegistryError, experiments, get
from vrtcosim.experiments.scaling import natural_maneuver_frequency, scaled_system
from vrtcosim.experiments.sweep import Task, local_cluster, run_sweep
from vrtcosim.experiments.system_diagram import write_default_diagram
from vrtcosim.files import transactional
from vrtcosim.fmu_build.build import ensure_fmus


def select(only: Optional[Sequence[str]] = None) -> List[Experiment]:
    """The experiments a reproduction runs: every registered one in registry order, or those named in ``only``."""
    exps = experiments()
    if only is None:
        return list(exps.values())
    names = list(dict.fromkeys(only))
    if not names:
        raise ExperimentRegistryError("give at least one experiment to run (known: " + ", ".join(exps) + ")")
    return [get(n) for n in names]


def plan(quick: bool = False, grid=None, conventions=("A", "B", "C"), only: Optional[Sequence[str]] = None,
         settings: Optional[Mapping[str, Mapping[str, Any]]] = None):
    """(tasks, parts, cfg): every task of the reproduction, per part (a summary section) its task indices, and
    ``cfg``: ``experiments`` (name -> (experiment, its settings)) and ``part_of`` (part -> experiment name).

    ``settings``: experiment name -> its settings' values (over the defaults and ``quick``'s); ``grid`` (the
    frequency grid of both loops) and ``conventions`` (the closed loop's; (A) always) are shorthands for them."""
    chosen = select(only)
    given: Dict[str, Dict[str, Any]] = {}
    for name, values in (settings or {}).items():
        get(name)
        given[name] = dict(values)
    for name in ("open_loop", "closed_loop"):
        if grid is not None:
            given.setdefault(name, {})["grid"] = tuple(float(w) for w in grid)
    given.setdefault("closed_loop", {})["conventions"] = ("A",) + tuple(c for c in conventions if c != "A")
    tasks: List[Task] = []
    parts: Dict[str, List[int]] = {}
    cfg: Dict[str, Any] = {"experiments": {}, "part_of": {}}
    for exp in chosen:
        s = exp.settings(quick, **given.get(exp.name, {}))
        cfg["experiments"][exp.name] = (exp, s)
        for part, items in exp.tasks(s).items():
            if part in parts:
                raise ExperimentRegistryError(f"experiment {exp.name!r}: part {part!r} is already planned by "
                                              f"experiment {cfg['part_of'][part]!r}")
            parts[part] = list(range(len(tasks), len(tasks) + len(items)))
            cfg["part_of"][part] = exp.name
            tasks.extend(items)
    return tasks, parts, cfg


def summarize_all(res, parts: Mapping[str, List[int]], cfg: Mapping[str, Any], out: Path) -> Dict[str, Any]:
    """Every planned experiment's sections, in plan order, from one sweep's result."""
    summary: Dict[str, Any] = {}
    failures: Dict[str, List[Dict[str, Any]]] = {p: [] for p in parts}
    for f in res.failures:
        for part, idx in parts.items():
            if f["index"] in idx:
                failures[part].append(f)
    for name, (exp, s) in cfg["experiments"].items():
        mine = [p for p, n in cfg["part_of"].items() if n == name]
        rows = {p: [res.rows[i] for i in parts[p]] for p in mine}
        summary.update(exp.summarize(rows, s, out, {p: failures[p] for p in mine}))
    return summary


def run_experiment(name: str, out: Path, settings, *, fmu_dir=None, workers: int = 2,
                   scheduler: Optional[str] = None, progress: bool = True, desc: Optional[str] = None,
                   log: Optional[Callable[[str], None]] = None):
    """One registered experiment on its own (``vrtcosim freqresp``, ``disturbance``): its tasks as one sweep,
    its sections (tables and figures written under ``out``).  Returns (sections, the sweep's result)."""
    exp = get(name)
    parts = exp.tasks(settings)
    tasks: List[Task] = []
    idx: Dict[str, List[int]] = {}
    for part, items in parts.items():
        idx[part] = list(range(len(tasks), len(tasks) + len(items)))
        tasks.extend(items)
    res = run_sweep(tasks, fmu_dir, workers=workers, scheduler=scheduler, progress=progress, desc=desc or name,
                    log=log)
    cfg = {"experiments": {name: (exp, settings)}, "part_of": {p: name for p in parts}}
    return summarize_all(res, idx, cfg, Path(out)), res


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
              grid=None, conventions=("A", "B", "C"), only: Optional[Sequence[str]] = None,
              settings: Optional[Mapping[str, Mapping[str, Any]]] = None) -> Dict[str, Any]:
    """Run the registered experiments (all, or those in ``only``) as one sweep and write their figures and
    tables, ``summary.json`` and the scoreboard into ``out``; the closed loop under each of ``conventions``
    ((A) always; (B), (C) in summary.json's ``closed_loop_trim``, ``closed_loop_force`` and the second
    closed-loop figure).  ``settings``: experiment name -> its settings' values (see :func:`plan`)."""
    bad = [c for c in conventions if c not in CONVENTIONS]
    if bad:
        raise ValueError(f"unknown closed-loop convention(s) {', '.join(map(repr, bad))} (known: A, B, C)")
    select(only)  # an unknown name is refused before anything is written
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
            planned = pool.submit(plan, quick, grid, tuple(conventions), only, settings)
            if local:
                from distributed import Client

                t_c = time.perf_counter()
                cluster = local_cluster(int(workers))
                client = own = Client(cluster)
                t_cluster = time.perf_counter() - t_c
            tasks, parts, cfg = planned.result()
        say(f"reproduce: {len(tasks)} co-simulations and experiments ({', '.join(cfg['experiments'])}), "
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
    summary = summarize_all(res, parts, cfg, d)
    wall = time.perf_counter() - t0
    summary["failures"] = [{"task": f["key"], "params": f["params"], "error": f["error"]} for f in res.failures]
    run_settings: Dict[str, Any] = {
        "quick": bool(quick),
        "mode": res.mode, "workers": res.workers, "scheduler": scheduler,
        "tasks": len(tasks),
        "fmu_dir": str(fmu_dir),
        "regimes": list(REGIME_ORDER),
    }
    for exp, s in cfg["experiments"].values():
        run_settings.update(exp.run_settings(s))
    if only is not None:
        run_settings["only"] = list(cfg["experiments"])
    summary["settings"] = run_settings
    summary["timing"] = {"wall_s": wall, "sweep_wall_s": res.wall_s,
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


def required_keys(names: Optional[Sequence[str]] = None) -> List[str]:
    """The dotted summary.json keys a reproduction of ``names`` (default: every registered experiment) must have."""
    return [k for exp in select(names) for k in exp.REQUIRED] + ["versions", "date", "machine"]


#: the summary.json keys a full reproduction must have (tests check them)
REQUIRED_KEYS = required_keys()


def missing_keys(summary: Dict[str, Any]) -> List[str]:
    """The required keys absent from a summary (dotted paths): of the experiments it ran (``settings.only``)."""
    out = []
    for k in required_keys((summary.get("settings") or {}).get("only")):
        node: Any = summary
        for part in k.split("."):
            if not isinstance(node, dict) or part not in node:
                out.append(k)
                break
            node = node[part]
    return out


def headline(summary: Dict[str, Any]) -> List[str]:
    """A few lines for the terminal: each experiment's, then the run's, then the scoreboard."""
    lines = [line for exp in experiments().values() for line in exp.headline(summary)]
    tm = summary.get("timing", {})
    st = summary.get("settings", {})
    wall = tm.get("wall_s")
    lines.append(f"{st.get('tasks')} tasks, {st.get('mode')} with {st.get('workers')} worker(s): "
                 + ("n/a" if wall is None else f"{wall:.1f}") + " s wall")
    if summary.get("claims"):
        lines.append(summary["claims"]["scoreboard"])  # last: the line a user reads
    return lines


__all__ = ["reproduce", "plan", "select", "summarize_all", "run_experiment", "required_keys", "REQUIRED_KEYS", "missing_keys", "headline", "machine",
           "model_numbers", "portable_summary"]
