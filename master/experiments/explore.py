"""``vrtcosim explore``: the paper's frequency-response conclusions mapped over thruster and vehicle designs.

Per design (:data:`FACTORS`), the paper's open loop (``law='trim'``) and PD closed loop in the three
regimes, co-simulated through the FMUs on one Dask sweep (:mod:`.sweep`); each regime keeps f0 =
r f_max (:data:`TRIM_RATIOS`), the grid is reproduce's times w0(design)/w0(prototype), w0 =
sqrt(T_max/(M d0)), so the prototype runs exactly reproduce's cases.  Reduced per design to the
cutoffs, the open-loop spread (within 30 %?), cruising's time at V_max at its closed-loop cutoff and
the verdicts of the frequency-response claims of :mod:`.claims`.  Grid and findings: docs/explore.md.
"""
from __future__ import annotations

import csv
import dataclasses
import hashlib
import inspect
import itertools
import json
import math
import signal
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence

import numpy as np

from vrtcosim import __version__
from vrtcosim.design import Design
from vrtcosim.errors import VrtcosimError
from vrtcosim.experiments import claims as cl
from vrtcosim.experiments import freqresp as fr
from vrtcosim.experiments.common import (
    REGIME_COLORS,
    REGIME_ORDER,
    get_regime,
    out_dir,
    pyplot,
    save_figure,
    versions,
    write_json,
    write_rows,
)
from vrtcosim.experiments.scaling import natural_maneuver_frequency
from vrtcosim.experiments.sweep import CaseStore, SweepInterrupted, Task, case_hash, redact, run_sweep
from vrtcosim.files import transactional
from vrtcosim.fmu_build.build import ensure_fmus, source_hash
from vrtcosim_fmus import UNITS as FMU_UNITS

#: the design space: factor -> default grid's levels (each holds the prototype's value; docs/explore.md says why)
FACTORS: Dict[str, tuple] = {
    "nozzle_diameter": (0.010, 0.015, 0.025),  # m
    "stroke_ratio": (3.0, 4.0, 5.0),  # L/D
    "diameter": (0.10, 0.15, 0.25),  # m, vehicle d0
    "aspect_ratio": (2.0, 4.0, 8.0),  # sigma
    "drag_coefficient": (0.8, 1.0, 1.2),  # C_D
    "V_max": (4.0, 6.0, 9.0),  # V (f_max = K_MC V_max = 16, 24, 36 Hz)
}
UNITS = {"nozzle_diameter": "m", "stroke_ratio": "1", "diameter": "m", "aspect_ratio": "1",
         "drag_coefficient": "1", "V_max": "V", "K_MC": "Hz/V"}
#: what a design file may set (besides the factors: the motor-controller gain)
DESIGN_KEYS = tuple(FACTORS) + ("K_MC",)
#: --quick: 2 x 2 x 3 designs, the prototype among them, no two geometrically similar (nozzle and hull
#: diameter together would be: only D/d enters, docs/explore.md); one factor per dimensionless group
QUICK_FACTORS = {"nozzle_diameter": (0.015, 0.025), "aspect_ratio": (4.0, 8.0), "V_max": (4.0, 6.0, 9.0)}
#: f0 = r f_max: the paper's 20 / 9 / 5 Hz on the prototype's 24 Hz thruster, as numerator over 24
TRIM_RATIOS = {"cruising": 20, "transition": 9, "docking": 5}
TRIM_DENOMINATOR = 24
#: frequency grids (lo, hi [rad/s at the default design's w0], points): the full one is reproduce's
FULL_GRID = (0.05, 5.0, 16)
QUICK_GRID = (0.1, 3.0, 6)
#: the claims of .claims that the frequency responses score
FREQ_CLAIM_IDS = (17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 31, 32)
#: "within 30 % of each other": largest / smallest open-loop cutoff at most this
SPREAD_RATIO = 1.30
#: cruising "saturates": at V_max more than this fraction of the time at its closed-loop cutoff
SATURATION_FRACTION = 0.10
LOOPS = (("open", "open_loop"), ("closed", "closed_loop"))


class DesignFileError(VrtcosimError, ValueError):
    """A design file that cannot be read (named with the file, the row and the column)."""


# --------------------------------------------------------------------------- designs


def default_designs() -> List[Dict[str, float]]:
    """The full grid: every combination of :data:`FACTORS`' levels (729 designs)."""
    names = list(FACTORS)
    return [dict(zip(names, combo)) for combo in itertools.product(*(FACTORS[n] for n in names))]


def quick_designs() -> List[Dict[str, float]]:
    """12 designs: :data:`QUICK_FACTORS`' combinations, the other factors at the prototype's values."""
    base = prototype()
    names = list(QUICK_FACTORS)
    out = []
    for combo in itertools.product(*(QUICK_FACTORS[n] for n in names)):
        d = dict(base)
        d.update(zip(names, combo))
        out.append(d)
    return out


def prototype() -> Dict[str, float]:
    """The paper's prototype (the project's default design) in the factors."""
    d = Design()
    return {n: float(getattr(d, n)) for n in FACTORS}


def _number(text, where: str) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise DesignFileError(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise DesignFileError(f"{where}: {text!r} is not a finite number")
    return v


def load_designs(path) -> List[Dict[str, float]]:
    """Designs from a CSV (a header of :data:`DESIGN_KEYS`, one design a row) or a JSON list of objects
    (or ``{"designs": [...]}``); a key left out takes the prototype's value."""
    p = Path(path)
    if not p.is_file():
        raise DesignFileError(f"design file '{p}' not found")
    if p.stat().st_size > 16 * 1024 * 1024:
        raise DesignFileError(f"design file '{p}' is larger than 16 MiB")
    text = p.read_text(encoding="utf-8", errors="replace")
    if p.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise DesignFileError(f"design file '{p}': not valid JSON ({e.msg}, line {e.lineno})") from None
        if isinstance(data, Mapping):
            data = data.get("designs")
        if not isinstance(data, list) or not all(isinstance(x, Mapping) for x in data):
            raise DesignFileError(f"design file '{p}': expected a list of objects (or {{\"designs\": [...]}})")
        raw = [(f"design file '{p}', design {i + 1}", dict(x)) for i, x in enumerate(data)]
    elif p.suffix.lower() == ".csv":
        rows = list(csv.reader(text.splitlines()))
        rows = [r for r in rows if any(c.strip() for c in r)]
        if not rows:
            raise DesignFileError(f"design file '{p}' is empty")
        head = [h.strip() for h in rows[0]]
        dup = sorted({h for h in head if head.count(h) > 1})
        if dup:
            raise DesignFileError(f"design file '{p}', line 1: column {dup[0]!r} appears more than once")
        raw = []
        for i, r in enumerate(rows[1:], start=2):
            if len(r) != len(head):
                raise DesignFileError(f"design file '{p}', line {i}: {len(r)} fields, the header has {len(head)}")
            raw.append((f"design file '{p}', line {i}", dict(zip(head, (c.strip() for c in r)))))
    else:
        raise DesignFileError(f"design file '{p}': give a .csv or .json file")
    if not raw:
        raise DesignFileError(f"design file '{p}' holds no design")
    base = prototype()
    out = []
    for where, values in raw:
        d = dict(base)
        for k, v in values.items():
            if k not in DESIGN_KEYS:
                raise DesignFileError(f"{where}: unknown quantity {k!r} (known: {', '.join(DESIGN_KEYS)})")
            d[k] = _number(v, f"{where}, {k}")
        out.append(d)
    return out


def trim_regimes(design) -> Dict[str, Dict[str, Any]]:
    """Per regime, the mapping :func:`.common.get_regime` takes: the paper's A*, f0 = r f_max."""
    f_max = float(fr.as_design(design).f_max)
    return {r: {"name": r, "f0": f_max * TRIM_RATIOS[r] / TRIM_DENOMINATOR} for r in REGIME_ORDER}


def design_grid(design, base_grid: Sequence[float]) -> np.ndarray:
    """The base grid scaled by this design's w0 over the prototype's (the prototype's: the base grid itself)."""
    k = natural_maneuver_frequency(fr.as_design(design)) / natural_maneuver_frequency(fr.as_design(None))
    g = np.asarray(base_grid, dtype=float)
    return g if k == 1.0 else g * k


def _fmt_design(values: Mapping[str, float]) -> str:
    return ", ".join(f"{k}={v:.6g}" for k, v in values.items())


# --------------------------------------------------------------------------- planning


@dataclasses.dataclass
class Plan:
    designs: List[Dict[str, float]]
    settings: Any  # FreqSettings
    base_grid: np.ndarray
    tasks: List[Any]  # sweep Tasks
    task_design: List[int]  # per task, its design's index
    grids: Dict[int, np.ndarray]  # per planned design
    failed: Dict[int, str]  # design index -> why it could not be planned


def plan(designs: Sequence[Mapping[str, float]], settings, base_grid: Sequence[float], prepare: bool = True
         ) -> Plan:
    """Every case of every design (a design the model rejects is listed in ``failed``, the rest planned).

    The linear models that give each case its start state are built once per design, regime and loop
    (:func:`.freqresp.prepare_cases`); ``prepare=False`` leaves them out (a case's identity, its
    :func:`.sweep.case_hash`, does not include them: what ``--summarize`` needs)."""
    sd = asdict(settings)
    tasks, owner, grids, failed = [], [], {}, {}
    for i, values in enumerate(designs):
        try:
            design = fr.as_design(dict(values))
            regs = trim_regimes(design)
            g = design_grid(design, base_grid)
            dv = fr.design_values(design)
            mine = []
            for loop, _ in LOOPS:
                for r in REGIME_ORDER:
                    preps = (fr.prepare_cases(loop, regs[r], g, settings, design) if prepare
                             else [None] * len(g))
                    for w, prep in zip(g, preps):
                        w = float(w)
                        params = {"loop": loop, "regime": regs[r], "omega": w, "settings": sd}
                        if prep is not None:
                            params["prepared"] = prep
                        if dv:
                            params["design"] = dv
                        mine.append(Task(fn="vrtcosim.experiments.freqresp:run_case", params=params,
                                         cost=fr.expected_steps(loop, w, settings) * fr.STEP_COST_S[loop],
                                         key=f"design{i}-{loop}-{r}-w{w:.4g}"))
        except Exception as e:  # noqa: BLE001 - the design is reported with its values, the others go on
            failed[i] = f"{type(e).__name__}: {' '.join(str(e).split())}"
            continue
        grids[i] = g
        tasks += mine
        owner += [i] * len(mine)
    return Plan([dict(d) for d in designs], settings, np.asarray(base_grid, dtype=float), tasks, owner, grids,
                failed)


#: the most co-simulations a map plans unless told otherwise (the default grid has 69,984)
MAX_CASES = 100_000
#: the planner's memory per case (a task with its parameters, its hash, its place in a batch: about 700 bytes
#: at the peak, tracemalloc on 27 designs of the default grid; benchmarks/explore.py --planning), rounded up
PLAN_BYTES_PER_CASE = 1000


class MapTooLarge(VrtcosimError, ValueError):
    """More co-simulations than the bound: refused before anything is planned."""


def check_size(designs: Sequence[Mapping[str, float]], base_grid: Sequence[float], max_cases: int = MAX_CASES
               ) -> int:
    """The number of co-simulations of the map (designs x 2 loops x 3 regimes x grid), refused above the bound."""
    n = len(designs) * len(LOOPS) * len(REGIME_ORDER) * len(base_grid)
    if max_cases is not None and n > int(max_cases):
        gib = n * PLAN_BYTES_PER_CASE / 2 ** 30
        raise MapTooLarge(f"{len(designs):,} designs x {len(LOOPS) * len(REGIME_ORDER) * len(base_grid)} "
                          f"co-simulations = {n:,}, more than the bound of {int(max_cases):,} (planning them "
                          f"would take about {gib:,.1f} GiB of memory); split the design file, or raise the "
                          f"bound with --max-cases {n}")
    return n


def measure_step_cost(settings, fmu_dir, omega: Optional[float] = None) -> Dict[str, float]:
    """CPU seconds per communication step of one open and one closed case of the prototype (this process,
    after a warm-up pass)."""
    sd = asdict(settings)
    w = float(omega if omega is not None else 1.0)
    out = {}
    for rep in range(2):  # the first pass loads the FMUs and warms up; the second is measured
        for loop, _ in LOOPS:
            case = {"loop": loop, "regime": "transition", "omega": w, "settings": sd,
                    "prepared": fr.prepare_case(loop, "transition", w, settings)}
            c0 = time.process_time()
            row = fr.run_case(case, fmu_dir)
            out[loop] = (time.process_time() - c0) / max(1, row["steps"])
    return out


def count_steps(designs: Sequence[Mapping[str, float]], settings, base_grid) -> Dict[str, int]:
    """Co-simulations (``cases``) and communication steps per loop of the designs the model accepts
    (no linear models: what :func:`run_map` announces before planning)."""
    out = {"cases": 0, **{loop: 0 for loop, _ in LOOPS}}
    for values in designs:
        try:
            g = design_grid(fr.as_design(dict(values)), base_grid)
        except Exception:  # noqa: BLE001 - planning reports it with the design's values
            continue
        for loop, _ in LOOPS:
            out["cases"] += len(REGIME_ORDER) * len(g)
            out[loop] += len(REGIME_ORDER) * sum(fr.expected_steps(loop, float(w), settings) for w in g)
    return out


# --------------------------------------------------------------------------- per design


def _interp_log(pairs: Sequence[Sequence[float]], omega: float) -> float:
    """Linear interpolation in log w of [[w, value], ...] at ``omega`` (nan outside or without a cutoff)."""
    if not pairs or not math.isfinite(omega):
        return math.nan
    w = np.log([p[0] for p in pairs])
    v = np.array([p[1] for p in pairs], dtype=float)
    x = math.log(omega)
    if x < w[0] - 1e-12 or x > w[-1] + 1e-12:
        return math.nan
    return float(np.interp(x, w, v))


def design_result(index: int, values: Mapping[str, float], rows: Sequence[Optional[Dict[str, Any]]], p: Plan,
                  failures: Sequence[Mapping[str, Any]] = ()) -> Dict[str, Any]:
    """One design's numbers: both loops' summaries reduced to the map's questions, and the claims' verdicts."""
    design = fr.as_design(dict(values))
    regs = trim_regimes(design)
    regimes = [get_regime(regs[r]) for r in REGIME_ORDER]
    w0 = natural_maneuver_frequency(design)
    out: Dict[str, Any] = {"index": index, "design": dict(values), "f_max_Hz": float(design.f_max),
                           "T_max_N": float(design.T_max), "mass_kg": float(design.M), "omega0_rad_s": w0,
                           "f0_Hz": {r: regs[r]["f0"] for r in REGIME_ORDER},
                           "f0_over_f_max": {r: TRIM_RATIOS[r] / TRIM_DENOMINATOR for r in REGIME_ORDER},
                           "failed_cases": len(failures),
                           "failures": [f["error"] for f in failures]}
    summary = {}
    for loop, key in LOOPS:
        lr = [r for r in rows if r is not None and r["loop"] == loop]
        s = fr.summarize(loop, lr, p.grids[index], p.settings, regimes=regimes, design=design)
        summary[key] = s
        out[key] = {
            "cutoff_rad_s": s["cutoff_rad_s"], "linear_cutoff_rad_s": s["linear_cutoff_rad_s"],
            "cutoff_over_omega0": {r: s["cutoff_rad_s"][r] / w0 for r in REGIME_ORDER},
            "linear_cutoff_over_omega0": {r: s["linear_cutoff_rad_s"][r] / w0 for r in REGIME_ORDER},
            "max_abs_db_error_below_cutoff": s["max_abs_db_error_below_cutoff"],
            "gain_db_by_omega": s["gain_db_by_omega"],
            "saturated_fraction_by_omega": s["saturated_fraction_by_omega"],
            "cases_completed": s["cases_completed"]}
    oc = [summary["open_loop"]["cutoff_rad_s"][r] for r in REGIME_ORDER]
    spread = max(oc) / min(oc) if all(math.isfinite(c) and c > 0 for c in oc) else math.nan
    out["open_cutoff_spread"] = spread
    out["open_cutoffs_within_30pct"] = bool(spread <= SPREAD_RATIO) if math.isfinite(spread) else None
    cl_s = summary["closed_loop"]
    sat = {r: _interp_log(cl_s["saturated_fraction_by_omega"][r], cl_s["cutoff_rad_s"][r]) for r in REGIME_ORDER}
    out["closed_loop"]["saturated_fraction_at_cutoff"] = sat
    out["cruising_saturates_at_cutoff"] = (bool(sat["cruising"] > SATURATION_FRACTION)
                                           if math.isfinite(sat["cruising"]) else None)
    verdicts = cl.evaluate(summary, [c for c in cl.CLAIMS if c.id in FREQ_CLAIM_IDS])
    out["claims"] = {str(v["id"]): ("holds" if v["verdict"] == "reproduced" else
                                    "undecided" if v["missing"] else "fails") for v in verdicts}
    out["claims_hold"] = [v["id"] for v in verdicts if v["verdict"] == "reproduced"]
    out["status"] = "ok" if not failures else f"{len(failures)} case(s) failed"
    out["_summary"] = summary
    return out


# --------------------------------------------------------------------------- the whole map


def settings_for(quick: bool, engine: str = "fmu"):
    """The FreqSettings of a map: reproduce's (quick: reproduce --quick's)."""
    return (fr.FreqSettings(settle_s=8.0, fit_s=10.0, engine=engine) if quick
            else fr.FreqSettings(engine=engine)).validate()


def _announce(designs, settings, base_grid, step_cost, workers, scheduler, client, say) -> Dict[str, Any]:
    steps = count_steps(designs, settings, base_grid)  # cheap: announced before the (slower) planning
    info: Dict[str, Any] = {"designs": len(designs), "cosimulations": steps.pop("cases"), "steps": steps}
    if step_cost is not None:
        cpu = sum(steps[loop] * step_cost[loop] for loop in steps)
        info.update(step_cost_cpu_s=dict(step_cost), estimated_cpu_s=cpu)
        n = 1 if (workers == 0 and not scheduler and client is None) else (workers if not scheduler else None)
        say(f"explore: {len(designs)} designs, {info['cosimulations']} co-simulations ({sum(steps.values()):,} "
            f"steps); measured {1e6 * step_cost['open']:.0f} / {1e6 * step_cost['closed']:.0f} us CPU per "
            f"open/closed-loop step -> estimated {cpu:,.0f} s of CPU ({cpu / 3600:.2f} h)"
            + (f", ~{cpu / n:,.0f} s wall on {n} worker(s)" if n else "")
            + ("" if cpu < 3600 else "; for the full grid consider --scheduler tcp://HOST:PORT"))
    return info


def run_map(designs: Sequence[Mapping[str, float]], settings, base_grid, fmu_dir=None, *, workers: int = 2,
            scheduler: Optional[str] = None, client=None, progress: bool = True,
            log: Optional[Callable[[str], None]] = None, step_cost: Optional[Mapping[str, float]] = None,
            store: Optional[CaseStore] = None, max_cases: Optional[int] = MAX_CASES,
            on_planned: Optional[Callable[[Dict[str, Any]], None]] = None,
            on_submitted: Optional[Callable[[], None]] = None) -> Dict[str, Any]:
    """Plan, (announce,) sweep and reduce: ``{"designs": [...], "failures": [...], ...}`` (no files).

    ``store``: a :class:`.sweep.CaseStore`; the cases in it are not run again, the others are appended
    as they complete, and the reduction reads the rows from it (not kept in memory during the sweep).
    ``on_planned(info)``: called after planning, before the first case is submitted.
    """
    say = log or (lambda m: None)
    check_size(designs, base_grid, max_cases)
    t0, c0 = time.perf_counter(), time.process_time()
    info = _announce(designs, settings, base_grid, step_cost, workers, scheduler, client, say)
    # the start states (linear models, ~5 ms a case) are computed by each case where it runs: the
    # planning here stays ~0.04 ms a case and the first case is submitted within seconds of the start
    p = plan(designs, settings, base_grid, prepare=False)
    info["designs_planned"] = len(p.grids)
    info["plan_s"] = time.perf_counter() - t0
    info["plan_cpu_s"] = time.process_time() - c0
    for i, e in sorted(p.failed.items()):
        say(f"explore: design {i} ({_fmt_design(p.designs[i])}) not run: {e}")
    if store is not None and step_cost is not None:  # the estimate of what this run will do (a resume: less)
        info["estimated_cpu_s_this_run"] = float(sum(
            fr.expected_steps(t.params["loop"], t.params["omega"], settings) * step_cost[t.params["loop"]]
            for t in p.tasks if case_hash(t.fn, t.params) not in store.done))
    if on_planned is not None:
        on_planned(info)
    res = run_sweep(p.tasks, fmu_dir, workers=workers, scheduler=scheduler, client=client, progress=progress,
                    desc="explore", store=store, keep_rows=store is None, on_submitted=on_submitted)
    info.update(mode=res.mode, workers=res.workers, sweep_wall_s=res.wall_s,
                task_cpu_s=float(sum(c for c in res.task_cpu_s if c is not None)),
                cases_run=res.stats["run"], cases_on_disk_before=res.stats["skipped"],
                duplicates=res.stats["duplicates"], batches=res.stats["batches"],
                batches_split=res.stats["split"], wall_s=time.perf_counter() - t0)
    if store is None:
        rows, failures = res.rows, res.failures
    else:
        rows, failures = _from_store(p, store)
    out = reduce_map(p, rows, failures, log=say)
    out["run"] = info
    return out


def _from_store(p: Plan, store: CaseStore):
    """Rows and failures of a plan's tasks from what is on disk (by case hash)."""
    hashes = [case_hash(t.fn, t.params) for t in p.tasks]
    want = set(hashes)
    got: Dict[str, Dict[str, Any]] = {}
    failed: Dict[str, str] = {}
    for rec in store.records():
        h = rec["hash"]
        if h not in want:
            continue
        if rec.get("ok"):
            got[h] = rec["row"]
            failed.pop(h, None)
        elif h not in got:
            failed[h] = str(rec.get("error"))
    rows = [got.get(h) for h in hashes]
    failures = [{"index": k, "key": t.label(k), "params": t.params, "error": failed[h]}
                for k, (t, h) in enumerate(zip(p.tasks, hashes)) if h in failed]
    return rows, failures


def reduce_map(p: Plan, rows: Sequence[Optional[Dict[str, Any]]], failures: Sequence[Mapping[str, Any]],
               log: Optional[Callable[[str], None]] = None) -> Dict[str, Any]:
    """Per design, the map's numbers from the rows there are (a task without a row nor a failure: not run yet)."""
    say = log or (lambda m: None)
    failed_designs = [{"index": i, "design": p.designs[i], "error": e} for i, e in sorted(p.failed.items())]
    by_design: Dict[int, List[Optional[Dict[str, Any]]]] = {i: [] for i in p.grids}
    fails: Dict[int, List[Mapping[str, Any]]] = {i: [] for i in p.grids}
    for k, row in enumerate(rows):
        by_design[p.task_design[k]].append(row)
    case_failures = []
    for f in failures:
        i = p.task_design[f["index"]]
        fails[i].append(f)
        prm = f["params"]
        say(f"explore: design {i} ({_fmt_design(p.designs[i])}): case {prm['loop']} "
            f"{get_regime(prm['regime']).name} w={prm['omega']:.6g} failed: {f['error']}")
        case_failures.append({"design_index": i, "design": p.designs[i], "loop": prm["loop"],
                              "regime": get_regime(prm["regime"]).name, "omega_rad_s": prm["omega"],
                              "error": f["error"]})
    results, pending = [], []
    for i in sorted(p.grids):
        if all(r is None for r in by_design[i]):
            if fails[i]:
                failed_designs.append({"index": i, "design": p.designs[i], "error": "every case failed"})
            else:
                pending.append(i)
            continue
        r = design_result(i, p.designs[i], by_design[i], p, fails[i])
        missing = sum(x is None for x in by_design[i]) - len(fails[i])
        if missing:
            r["cases_not_run"] = missing
            r["status"] = f"{missing} case(s) not run yet" + (f", {len(fails[i])} failed" if fails[i] else "")
        results.append(r)
    failed_designs.sort(key=lambda f: f["index"])
    cases = []
    for k, row in enumerate(rows):
        if row is not None:
            cases.append(dict(design_index=p.task_design[k], **row))
    return {"designs": results, "failed_designs": failed_designs, "case_failures": case_failures,
            "designs_not_run": pending, "cases": cases, "plan": p}


def claim_fractions(results: Sequence[Mapping[str, Any]]) -> Dict[str, Dict[str, Any]]:
    """Per claim: how many designs it holds for, fails for, cannot be decided for, and the fraction that holds."""
    text = {c.id: c.claim for c in cl.CLAIMS}
    out = {}
    for cid in FREQ_CLAIM_IDS:
        v = [r["claims"][str(cid)] for r in results]
        n = sum(x != "undecided" for x in v)
        out[str(cid)] = {"claim": text[cid], "holds": v.count("holds"), "fails": v.count("fails"),
                         "undecided": v.count("undecided"),
                         "fraction_holds": (v.count("holds") / n) if n else math.nan}
    return out


def table_rows(results: Sequence[Mapping[str, Any]]) -> List[Dict[str, Any]]:
    """explore.csv: one row per design."""
    rows = []
    for r in results:
        row: Dict[str, Any] = {"design": r["index"]}
        row.update(r["design"])
        row.update(f_max_Hz=r["f_max_Hz"], T_max_N=r["T_max_N"], mass_kg=r["mass_kg"], omega0_rad_s=r["omega0_rad_s"])
        for reg in REGIME_ORDER:
            row[f"f0_{reg}_Hz"] = r["f0_Hz"][reg]
        for _, key in LOOPS:
            tag = key.split("_")[0]
            for reg in REGIME_ORDER:
                row[f"{tag}_cutoff_{reg}_rad_s"] = r[key]["cutoff_rad_s"][reg]
                row[f"{tag}_linear_cutoff_{reg}_rad_s"] = r[key]["linear_cutoff_rad_s"][reg]
                row[f"{tag}_cutoff_over_omega0_{reg}"] = r[key]["cutoff_over_omega0"][reg]
        row["open_cutoff_spread"] = r["open_cutoff_spread"]
        row["open_cutoffs_within_30pct"] = r["open_cutoffs_within_30pct"]
        for reg in REGIME_ORDER:
            row[f"closed_saturated_at_cutoff_{reg}"] = r["closed_loop"]["saturated_fraction_at_cutoff"][reg]
        row["cruising_saturates_at_cutoff"] = r["cruising_saturates_at_cutoff"]
        for cid in FREQ_CLAIM_IDS:
            row[f"claim_{cid}"] = r["claims"][str(cid)]
        row["claims_held"] = len(r["claims_hold"])
        row["status"] = r["status"]
        rows.append(row)
    return rows


#: the sidecar of a results folder: the settings the cases were run with, every attempt, the outcome
SIDECAR = "sweep.json"


class ResumeError(VrtcosimError, ValueError):
    """A results folder that cannot be resumed or summarised (named, with the first difference)."""


def claims_criteria_version() -> str:
    """A hash of the frequency-response claims' criteria (their wording and the code that scores them)."""
    h = hashlib.sha256()
    for c in cl.CLAIMS:
        if c.id in FREQ_CLAIM_IDS:
            h.update(f"{c.id}|{c.claim}|{c.criterion}|".encode())
            try:
                h.update(inspect.getsource(c.holds).encode() if c.holds else b"-")
            except (OSError, TypeError):
                h.update(repr(c.holds).encode())
    h.update(f"{SPREAD_RATIO}|{SATURATION_FRACTION}".encode())
    return h.hexdigest()[:16]


def run_settings(quick: bool, designs: Sequence[Mapping[str, float]], base_grid, settings) -> Dict[str, Any]:
    """What a results folder's cases depend on, in the order a resume compares them."""
    canon = json.dumps([dict(d) for d in designs], sort_keys=True, separators=(",", ":"))
    return {"vrtcosim_version": __version__, "quick": bool(quick),
            "grid_rad_s": [float(x) for x in base_grid], "run": asdict(settings),
            "design_count": len(designs), "designs_sha256": hashlib.sha256(canon.encode()).hexdigest()[:16],
            "fmu_sources": {u: source_hash(u)[:16] for u in FMU_UNITS},
            "claims_criteria": claims_criteria_version()}


def _short(v) -> str:
    t = json.dumps(v, sort_keys=True, default=str)
    return t if len(t) <= 80 else t[:77] + "..."


def first_difference(old: Mapping[str, Any], new: Mapping[str, Any]) -> Optional[str]:
    """``"key: old (on disk) vs new (now)"`` for the first setting that differs, None if none does."""
    for k in list(new) + [k for k in old if k not in new]:
        a, b = old.get(k), new.get(k)
        if a != b:
            if isinstance(a, Mapping) and isinstance(b, Mapping):
                for kk in list(b) + [x for x in a if x not in b]:
                    if a.get(kk) != b.get(kk):
                        return f"{k}.{kk}: {_short(a.get(kk))} (on disk) vs {_short(b.get(kk))} (now)"
            return f"{k}: {_short(a)} (on disk) vs {_short(b)} (now)"
    return None


def read_sidecar(d: Path) -> Dict[str, Any]:
    f = d / SIDECAR
    if not f.is_file():
        raise ResumeError(f"'{d}' holds no explore run ({SIDECAR} not found)")
    try:
        side = json.loads(f.read_text(encoding="utf-8"))
        side["settings"], side["designs"]  # noqa: B018 - present
    except (ValueError, KeyError, TypeError):
        raise ResumeError(f"'{f}' is not an explore sidecar (unreadable or without settings and designs)") from None
    return side


@transactional("out")  # incomplete until its manifest; no stale file of an earlier run
def explore(out, quick: bool = False, designs: Optional[Sequence[Mapping[str, float]]] = None, workers: int = 2,
            scheduler: Optional[str] = None, client=None, fmu_dir=None, progress: bool = True,
            log: Optional[Callable[[str], None]] = None, grid=None, engine: str = "fmu",
            measure: bool = True, resume: bool = False, max_cases: Optional[int] = MAX_CASES) -> Dict[str, Any]:
    """The map: designs (default grid, :func:`quick_designs`, or given) -> explore.{csv,json} and PNGs in ``out``.

    The cases are appended to ``out/cases.jsonl`` as they complete and ``out/sweep.json`` (the sidecar)
    records the settings, each attempt with its estimated and used CPU, and the outcome (``running``,
    ``completed``, ``interrupted``, ``failed``).  ``resume=True`` runs only the cases not on disk and
    refuses a folder written with other settings; without it a folder holding a run is refused.
    """
    say = log or (lambda m: print(m, file=sys.stderr))
    t_start = time.perf_counter()
    s = settings_for(quick, engine)
    if designs is None:
        designs = quick_designs() if quick else default_designs()
    designs = [dict(x) for x in designs]
    base_grid = np.asarray(grid if grid is not None else _grid(QUICK_GRID if quick else FULL_GRID), dtype=float)
    check_size(designs, base_grid, max_cases)  # before anything is planned or written
    d = Path(out)
    settings = run_settings(quick, designs, base_grid, s)
    attempts: List[Dict[str, Any]] = []
    if resume:
        side = read_sidecar(d)
        diff = first_difference(side["settings"], settings)
        if diff:
            raise ResumeError(f"'{d}' was written with other settings, first difference {diff}; resume it with "
                              "the options it was started with, or start a new run with another --out")
        attempts = list(side.get("attempts") or [])
    elif (d / SIDECAR).exists() or (d / CaseStore.NAME).exists():
        raise ResumeError(f"'{d}' holds an explore run already: --resume {d} completes it, --summarize {d} "
                          "rebuilds its tables; or give another --out")
    d = out_dir(d)
    fmu_dir = Path(fmu_dir) if fmu_dir is not None else Path("build/fmus")
    if engine == "fmu":
        ensure_fmus(fmu_dir, log=lambda *a: say(" ".join(str(x) for x in a)))
    cost = measure_step_cost(s, fmu_dir) if measure else None
    attempt: Dict[str, Any] = {"started": _now(), "outcome": "running", "mode": _mode(workers, scheduler, client),
                               "scheduler": redact(scheduler) or None, "resume": bool(resume)}
    attempts.append(attempt)
    side = {"kind": "vrtcosim explore", "settings": settings, "designs": designs, "outcome": "running",
            "attempts": attempts}
    write_json(d / SIDECAR, side)
    store = CaseStore(d / CaseStore.NAME)
    before, cpu_before = len(store.done), store.cpu_s

    def planned(info):
        attempt.update(planned_s=info["plan_s"], plan_cpu_s=info["plan_cpu_s"],
                       estimated_cpu_s=info.get("estimated_cpu_s_this_run", info.get("estimated_cpu_s")))
        write_json(d / SIDECAR, side)

    def submitted():
        attempt["first_submission_s"] = time.perf_counter() - t_start
        write_json(d / SIDECAR, side)

    def close(outcome: str, error: Optional[str] = None, m=None):
        attempt.update(outcome=outcome, ended=_now(), cases_written=len(store.done) - before,
                       used_cpu_s=store.cpu_s - cpu_before)
        if attempt.get("estimated_cpu_s"):
            attempt["used_over_estimated"] = attempt["used_cpu_s"] / attempt["estimated_cpu_s"]
        if error:
            attempt["error"] = error
        if m is not None:
            attempt.update({k: m["run"][k] for k in ("mode", "workers", "sweep_wall_s", "wall_s", "cases_run",
                                                     "cases_on_disk_before", "duplicates", "batches",
                                                     "batches_split") if k in m["run"]})
        side["outcome"] = outcome
        side["cases_on_disk"] = len(store.done)
        side["estimated_cpu_s"] = sum(a.get("estimated_cpu_s") or 0.0 for a in attempts)
        side["used_cpu_s"] = store.cpu_s
        write_json(d / SIDECAR, side)

    try:
        m = run_map(designs, s, base_grid, fmu_dir, workers=workers, scheduler=scheduler, client=client,
                    progress=progress, log=say, step_cost=cost, store=store, max_cases=max_cases,
                    on_planned=planned, on_submitted=submitted)
    except SweepInterrupted as e:
        close("interrupted", signal_name(e.signum))
        raise
    except BaseException as e:
        close("failed", f"{type(e).__name__}: {' '.join(str(e).split())}")
        raise
    close("completed" if not (m["case_failures"] or m["failed_designs"]) else "completed with failures", m=m)
    return write_outputs(d, m, side, quick=quick, base_grid=base_grid, settings=s)


def signal_name(signum: int) -> str:
    return signal.Signals(signum).name


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _mode(workers, scheduler, client) -> str:
    return "dask" if (scheduler or client is not None) else ("serial" if workers == 0 else "dask-local")


def summarize_dir(out, log: Optional[Callable[[str], None]] = None) -> Dict[str, Any]:
    """``explore --summarize DIR``: explore.{csv,json} and the figures from the cases on disk (a run
    interrupted, still running, or finished), without running anything."""
    d = Path(out)
    side = read_sidecar(d)
    st = side["settings"]
    s = fr.FreqSettings(**st["run"]).validate()
    designs = side["designs"]
    p = plan(designs, s, st["grid_rad_s"], prepare=False)
    store = CaseStore(d / CaseStore.NAME)
    rows, failures = _from_store(p, store)
    m = reduce_map(p, rows, failures, log=log)
    last = (side.get("attempts") or [{}])[-1]
    m["run"] = {"designs": len(designs), "cosimulations": len(p.tasks), "summarized_from_disk": True,
                **{k: v for k, v in last.items() if k not in ("started", "ended")}}
    return write_outputs(d, m, side, quick=bool(st["quick"]), base_grid=np.asarray(st["grid_rad_s"]), settings=s)


def write_outputs(d: Path, m: Mapping[str, Any], side: Mapping[str, Any], *, quick: bool, base_grid, settings
                  ) -> Dict[str, Any]:
    """explore.csv, explore_cases.csv, explore.json and the figures from a reduced map."""
    results = m["designs"]
    fr_ = claim_fractions(results)
    sums = [r.pop("_summary") for r in results]
    files = []
    if results:
        files.append(write_rows(d / "explore.csv", table_rows(results)))
    if m["cases"]:
        files.append(write_rows(d / "explore_cases.csv", [_flat_case(c) for c in m["cases"]]))
    within = [r["open_cutoffs_within_30pct"] for r in results if r["open_cutoffs_within_30pct"] is not None]
    sat = [r["cruising_saturates_at_cutoff"] for r in results if r["cruising_saturates_at_cutoff"] is not None]
    n_cases = len(m["plan"].tasks)
    summary = {
        "question": "which of the paper's frequency-response conclusions hold across thruster and vehicle designs",
        "settings": {"quick": bool(quick), "factors": {k: list(v) for k, v in FACTORS.items()}, "units": UNITS,
                     "trim": {r: f"f0 = {TRIM_RATIOS[r]}/{TRIM_DENOMINATOR} f_max" for r in REGIME_ORDER},
                     "base_grid_rad_s": [float(x) for x in base_grid],
                     "grid": "base grid x w0(design)/w0(prototype), w0 = sqrt(T_max/(M d0))",
                     "run": asdict(settings), "open_loop": "law 'trim' (V = V_trim x_d/A)",
                     "closed_loop": "PD K = 4 per unit normalised error, T_D = 0.75 s (pd_scaling 'unit')",
                     "spread_ratio": SPREAD_RATIO, "saturation_fraction": SATURATION_FRACTION},
        "counts": {"designs": len(m["plan"].designs), "completed": len(results), "failed": len(m["failed_designs"]),
                   "not_run_yet": len(m["designs_not_run"]),
                   "cases_planned": n_cases, "cases_on_disk": len(m["cases"]),
                   "open_cutoffs_within_30pct": sum(within), "decided_within_30pct": len(within),
                   "cruising_saturates_at_cutoff": sum(sat), "decided_saturation": len(sat)},
        "complete": len(m["cases"]) + len(m["case_failures"]) == n_cases,
        "outcome": side.get("outcome"),
        "claims": fr_,
        "designs": results,
        "failed_designs": m["failed_designs"],
        "designs_not_run": m["designs_not_run"],
        "case_failures": m["case_failures"],
        "timing": m["run"],
        "cpu": {"estimated_s": side.get("estimated_cpu_s"), "used_s": side.get("used_cpu_s")},
        "versions": versions(),
    }
    if results:
        files += plot_map(d, results)
    summary["files"] = [str(f) for f in files] + [str(d / "explore.json")]
    write_json(d / "explore.json", summary)
    summary["_summaries"] = sums
    return summary


def _grid(spec) -> np.ndarray:
    return fr.frequency_grid(*spec)


def _flat_case(c: Mapping[str, Any]) -> Dict[str, Any]:
    keys = ("design_index", "loop", "regime", "A_star", "omega_rad_s", "gain_db", "phase_deg", "saturated_fraction",
            "h_s", "steps", "fit_periods", "V_trim", "K_V_m", "wall_s")
    return {k: c.get(k, "") for k in keys}


# --------------------------------------------------------------------------- figures


def plot_map(d: Path, results: Sequence[Mapping[str, Any]]) -> List[Path]:
    """explore_open_cutoffs.png, explore_closed_cutoffs.png, explore_spread_saturation.png, explore_claims.png."""
    plt = pyplot()
    files = []
    for key, title in (("open_loop", "Open loop (V = $V_{trim} x_d/A$)"), ("closed_loop", "Closed loop (PD, K = 4)")):
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        for reg in REGIME_ORDER:
            x = TRIM_RATIOS[reg] / TRIM_DENOMINATOR
            c = np.array([r[key]["cutoff_over_omega0"][reg] for r in results], dtype=float)
            lc = np.array([r[key]["linear_cutoff_over_omega0"][reg] for r in results], dtype=float)
            jit = np.linspace(-0.012, 0.012, len(results)) if len(results) > 1 else np.zeros(1)
            ax.plot(x - 0.02 + jit, c, "o", color=REGIME_COLORS[reg], mfc="white", ms=4,
                    label=f"{reg}: co-simulated")
            ax.plot(x + 0.02 + jit, lc, "x", color=REGIME_COLORS[reg], ms=4, label=f"{reg}: linear -3 dB")
        ax.set_xlabel("$f_0/f_{max}$ (cruising 20/24, transition 9/24, docking 5/24)")
        ax.set_ylabel("cutoff $\\omega_c/\\omega_0$")
        ax.set_yscale("log")
        ax.set_title(f"{title}: {len(results)} designs", fontsize=10)
        ax.legend(fontsize=7)
        files.append(save_figure(fig, d / f"explore_{key.split('_')[0]}_cutoffs.png"))
    fig, axs = plt.subplots(1, 2, figsize=(9.0, 3.8))
    w0 = np.array([r["omega0_rad_s"] for r in results])
    sp = np.array([r["open_cutoff_spread"] for r in results], dtype=float)
    axs[0].semilogx(w0, sp, "o", mfc="white", color="0.2", ms=4)
    axs[0].axhline(SPREAD_RATIO, color="tab:red", ls="--", lw=0.8, label="within 30 %")
    axs[0].axhline(1.25, color="0.5", ls=":", lw=0.8, label="claim 19: 'nearly identical' (1.25)")
    axs[0].set_xlabel("$\\omega_0$ [rad/s]")
    axs[0].set_ylabel("open-loop cutoffs: largest / smallest")
    axs[0].legend(fontsize=7)
    sat = np.array([r["closed_loop"]["saturated_fraction_at_cutoff"]["cruising"] for r in results], dtype=float)
    axs[1].semilogx(w0, 100 * sat, "s", mfc="white", color="tab:red", ms=4)
    axs[1].axhline(100 * SATURATION_FRACTION, color="0.4", ls="--", lw=0.8, label="10 %")
    axs[1].set_xlabel("$\\omega_0$ [rad/s]")
    axs[1].set_ylabel("cruising, closed loop: at $V_{max}$ at its cutoff [%]")
    axs[1].legend(fontsize=7)
    files.append(save_figure(fig, d / "explore_spread_saturation.png"))
    fr_ = claim_fractions(results)
    fig, ax = plt.subplots(figsize=(7.0, 3.6))
    ids = list(fr_)
    vals = [fr_[i]["fraction_holds"] for i in ids]
    ax.bar(range(len(ids)), [100 * (v if math.isfinite(v) else 0) for v in vals], color="tab:blue")
    ax.set_xticks(range(len(ids)))
    ax.set_xticklabels([f"#{i}" for i in ids])
    ax.set_ylabel("designs for which it holds [%]")
    ax.set_ylim(0, 105)
    ax.set_title(f"The paper's frequency-response claims over {len(results)} designs", fontsize=10)
    files.append(save_figure(fig, d / "explore_claims.png"))
    return files


def headline(summary: Mapping[str, Any]) -> List[str]:
    """A few lines for the terminal."""
    c = summary["counts"]
    lines = [f"explore: {c['completed']} of {c['designs']} designs mapped ({c['failed']} failed); open-loop cutoffs "
             f"within 30 %: {c['open_cutoffs_within_30pct']} of {c['decided_within_30pct']}; cruising at V_max "
             f"> 10 % at its closed-loop cutoff: {c['cruising_saturates_at_cutoff']} of {c['decided_saturation']}"]
    parts = [f"#{k} {100 * v['fraction_holds']:.0f} %" for k, v in summary["claims"].items()
             if math.isfinite(v["fraction_holds"])]
    lines.append("claims holding (share of designs): " + ", ".join(parts))
    return lines


__all__ = ["FACTORS", "QUICK_FACTORS", "TRIM_RATIOS", "FREQ_CLAIM_IDS", "default_designs", "quick_designs",
           "prototype", "load_designs", "trim_regimes", "design_grid", "plan", "run_map", "design_result",
           "claim_fractions", "table_rows", "explore", "measure_step_cost", "count_steps", "headline",
           "DesignFileError", "MapTooLarge", "ResumeError", "check_size", "MAX_CASES", "summarize_dir",
           "reduce_map", "run_settings", "first_difference", "SIDECAR"]
