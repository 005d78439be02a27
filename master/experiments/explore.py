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
import itertools
import json
import math
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence

import numpy as np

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
from vrtcosim.experiments.sweep import Task, run_sweep
from vrtcosim.files import transactional
from vrtcosim.fmu_build.build import ensure_fmus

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


def plan(designs: Sequence[Mapping[str, float]], settings, base_grid: Sequence[float]) -> Plan:
    """Every case of every design (a design the model rejects is listed in ``failed``, the rest planned)."""
    sd = asdict(settings)
    tasks, owner, grids, failed = [], [], {}, {}
    for i, values in enumerate(designs):
        try:
            design = fr.as_design(dict(values))
            regs = trim_regimes(design)
            g = design_grid(design, base_grid)
            mine = []
            for loop, _ in LOOPS:
                for r in REGIME_ORDER:
                    for w in g:
                        w = float(w)
                        params = {"loop": loop, "regime": regs[r], "omega": w, "settings": sd,
                                  "prepared": fr.prepare_case(loop, regs[r], w, settings, design)}
                        dv = fr.design_values(design)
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


def run_map(designs: Sequence[Mapping[str, float]], settings, base_grid, fmu_dir=None, *, workers: int = 2,
            scheduler: Optional[str] = None, client=None, progress: bool = True,
            log: Optional[Callable[[str], None]] = None, step_cost: Optional[Mapping[str, float]] = None
            ) -> Dict[str, Any]:
    """Plan, (announce,) sweep and reduce: ``{"designs": [...], "failures": [...], ...}`` (no files)."""
    say = log or (lambda m: None)
    t0 = time.perf_counter()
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
    p = plan(designs, settings, base_grid)
    info["designs_planned"] = len(p.grids)
    info["plan_s"] = time.perf_counter() - t0
    failed_designs = [{"index": i, "design": p.designs[i], "error": e} for i, e in sorted(p.failed.items())]
    for f in failed_designs:
        say(f"explore: design {f['index']} ({_fmt_design(f['design'])}) not run: {f['error']}")
    res = run_sweep(p.tasks, fmu_dir, workers=workers, scheduler=scheduler, client=client, progress=progress,
                    desc="explore")
    by_design: Dict[int, List[Optional[Dict[str, Any]]]] = {i: [] for i in p.grids}
    fails: Dict[int, List[Dict[str, Any]]] = {i: [] for i in p.grids}
    for k, row in enumerate(res.rows):
        by_design[p.task_design[k]].append(row)
    case_failures = []
    for f in res.failures:
        i = p.task_design[f["index"]]
        fails[i].append(f)
        prm = f["params"]
        line = (f"explore: design {i} ({_fmt_design(p.designs[i])}): case {prm['loop']} "
                f"{get_regime(prm['regime']).name} w={prm['omega']:.6g} failed: {f['error']}")
        say(line)
        case_failures.append({"design_index": i, "design": p.designs[i], "loop": prm["loop"],
                              "regime": get_regime(prm["regime"]).name, "omega_rad_s": prm["omega"],
                              "error": f["error"]})
    results = []
    for i in sorted(p.grids):
        if all(r is None for r in by_design[i]):
            failed_designs.append({"index": i, "design": p.designs[i], "error": "every case failed"})
            continue
        results.append(design_result(i, p.designs[i], by_design[i], p, fails[i]))
    failed_designs.sort(key=lambda f: f["index"])
    info.update(mode=res.mode, workers=res.workers, sweep_wall_s=res.wall_s,
                task_cpu_s=float(sum(c for c in res.task_cpu_s if c is not None)),
                wall_s=time.perf_counter() - t0)
    cases = []
    for k, row in enumerate(res.rows):
        if row is not None:
            cases.append(dict(design_index=p.task_design[k], **row))
    return {"designs": results, "failed_designs": failed_designs, "case_failures": case_failures,
            "cases": cases, "run": info, "plan": p}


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


@transactional("out")  # incomplete until its manifest; no stale file of an earlier run
def explore(out, quick: bool = False, designs: Optional[Sequence[Mapping[str, float]]] = None, workers: int = 2,
            scheduler: Optional[str] = None, client=None, fmu_dir=None, progress: bool = True,
            log: Optional[Callable[[str], None]] = None, grid=None, engine: str = "fmu",
            measure: bool = True) -> Dict[str, Any]:
    """The map: designs (default grid, :func:`quick_designs`, or given) -> explore.{csv,json} and PNGs in ``out``."""
    say = log or (lambda m: print(m, file=sys.stderr))
    d = out_dir(out)
    fmu_dir = Path(fmu_dir) if fmu_dir is not None else Path("build/fmus")
    if engine == "fmu":
        ensure_fmus(fmu_dir, log=lambda *a: say(" ".join(str(x) for x in a)))
    s = settings_for(quick, engine)
    if designs is None:
        designs = quick_designs() if quick else default_designs()
    base_grid = np.asarray(grid if grid is not None else _grid(QUICK_GRID if quick else FULL_GRID), dtype=float)
    cost = measure_step_cost(s, fmu_dir) if measure else None
    m = run_map(designs, s, base_grid, fmu_dir, workers=workers, scheduler=scheduler, client=client,
                progress=progress, log=say, step_cost=cost)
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
    summary = {
        "question": "which of the paper's frequency-response conclusions hold across thruster and vehicle designs",
        "settings": {"quick": bool(quick), "factors": {k: list(v) for k, v in FACTORS.items()}, "units": UNITS,
                     "trim": {r: f"f0 = {TRIM_RATIOS[r]}/{TRIM_DENOMINATOR} f_max" for r in REGIME_ORDER},
                     "base_grid_rad_s": [float(x) for x in base_grid],
                     "grid": "base grid x w0(design)/w0(prototype), w0 = sqrt(T_max/(M d0))",
                     "run": asdict(s), "open_loop": "law 'trim' (V = V_trim x_d/A)",
                     "closed_loop": "PD K = 4 per unit normalised error, T_D = 0.75 s (pd_scaling 'unit')",
                     "spread_ratio": SPREAD_RATIO, "saturation_fraction": SATURATION_FRACTION},
        "counts": {"designs": len(designs), "completed": len(results), "failed": len(m["failed_designs"]),
                   "open_cutoffs_within_30pct": sum(within), "decided_within_30pct": len(within),
                   "cruising_saturates_at_cutoff": sum(sat), "decided_saturation": len(sat)},
        "claims": fr_,
        "designs": results,
        "failed_designs": m["failed_designs"],
        "case_failures": m["case_failures"],
        "timing": m["run"],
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
           "DesignFileError"]
