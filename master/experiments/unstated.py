"""The numbers the paper does not give: closed-loop cutoffs and verdicts over V_max x K_MC0.

``vrtcosim freqresp --loop closed --unstated`` runs :func:`unstated_plan`'s cases; the table in
docs/reproduction.md is :func:`unstated_markdown` of docs/data/unstated_numbers.json.
"""
from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional

from vrtcosim.experiments import claims as cl
from vrtcosim.experiments.common import REGIME_ORDER, get_regime, write_json
from vrtcosim.experiments.freqresp import FreqSettings, as_design, summarize, sweep_tasks
from vrtcosim.experiments.sweep import run_sweep
from vrtcosim.files import write_text

#: V_max [V] x K_MC0 [Hz/V] of the unstated-numbers table (docs/reproduction.md says why these values)
UNSTATED_V_MAX = (6.0, 8.0, 10.0)
UNSTATED_K_MC = (2.5, 4.0)
#: the closed-loop rows the table scores under (A), and the regimes each needs
UNSTATED_CLAIMS = {22: ("cruising",), 23: REGIME_ORDER, 24: ("cruising",), 25: REGIME_ORDER,
                   26: ("transition", "docking"), 32: ("cruising",)}


def unstated_plan(grid, settings: Optional[FreqSettings] = None, V_max=UNSTATED_V_MAX, K_MC=UNSTATED_K_MC):
    """(tasks, combos): the closed loop under (A) for every V_max x K_MC0 with the trims fixed at the paper's
    f0 (20 / 9 / 5 Hz); a regime whose f0 exceeds f_max = K_MC0 V_max is infeasible and not run."""
    s = (settings or FreqSettings()).validate()
    tasks: List[Any] = []
    combos = []
    for k in K_MC:
        for v in V_max:
            f_max = float(k) * float(v)
            feasible = [r for r in REGIME_ORDER if get_regime(r).f0 <= f_max]
            design = {"V_max": float(v), "K_MC": float(k)}
            idx = list(range(len(tasks), len(tasks) + len(feasible) * len(grid)))
            if feasible:
                tasks.extend(sweep_tasks("closed", grid, s, feasible, design=design))
            combos.append({"V_max_V": float(v), "K_MC0_Hz_V": float(k), "f_max_Hz": f_max, "feasible": feasible,
                           "infeasible": [r for r in REGIME_ORDER if r not in feasible], "tasks": idx})
    return tasks, combos


def unstated_summarize(combos, rows, grid, settings: Optional[FreqSettings] = None) -> Dict[str, Any]:
    """Per combination: the co-simulated and linear closed-loop cutoffs and the verdicts of UNSTATED_CLAIMS
    ('infeasible' where a regime the row needs is)."""
    s = (settings or FreqSettings()).validate()
    out = []
    for c in combos:
        entry = {k: c[k] for k in ("V_max_V", "K_MC0_Hz_V", "f_max_Hz", "feasible", "infeasible")}
        design = as_design({"V_max": c["V_max_V"], "K_MC": c["K_MC0_Hz_V"]})
        cr = [rows[i] for i in c["tasks"]]
        summ = (summarize("closed", cr, grid, s, regimes=c["feasible"], design=design) if c["feasible"] else
                {"cutoff_rad_s": {}, "linear_cutoff_rad_s": {}})
        entry["cutoff_rad_s"] = {r: summ["cutoff_rad_s"].get(r) for r in c["feasible"]}
        entry["linear_cutoff_rad_s"] = {r: summ["linear_cutoff_rad_s"].get(r) for r in c["feasible"]}
        entry["failed_cases"] = sum(1 for r in cr if r is None)
        rows_cl = {r["id"]: r for r in cl.evaluate({"closed_loop": summ},
                                                 [x for x in cl.CLAIMS if x.id in UNSTATED_CLAIMS])}
        entry["verdicts"] = {str(i): ("infeasible" if set(need) & set(c["infeasible"]) else rows_cl[i]["verdict"])
                             for i, need in UNSTATED_CLAIMS.items()}
        entry["margins"] = {str(i): (None if entry["verdicts"][str(i)] == "infeasible" else rows_cl[i]["margin"])
                            for i in UNSTATED_CLAIMS}
        out.append(entry)
    return {"combinations": out, "grid_rad_s": [float(x) for x in grid], "settings": asdict(s),
            "trims_Hz": {r: get_regime(r).f0 for r in REGIME_ORDER}, "convention": "A"}


def unstated_markdown(data: Mapping[str, Any]) -> str:
    """The V_max x K_MC0 table (markdown) of :func:`unstated_summarize`'s result."""
    ids = list(UNSTATED_CLAIMS)
    lines = ["| V_max [V] | K_MC0 [Hz/V] | f_max [Hz] | cutoffs co-sim / linear [rad/s], cruising · transition · "
             "docking | " + " | ".join(f"#{i}" for i in ids) + " |", "|---|---|---|---|" + "---|" * len(ids)]
    for c in data["combinations"]:
        cut = " · ".join((f"{c['cutoff_rad_s'][r]:.3g} / {c['linear_cutoff_rad_s'][r]:.3g}"
                          if c["cutoff_rad_s"].get(r) is not None and c["linear_cutoff_rad_s"].get(r) is not None
                          else "— / —") if r in c["feasible"] else "infeasible" for r in REGIME_ORDER)
        vs = []
        for i in ids:
            v = c["verdicts"][str(i)]
            vs.append({"reproduced": "yes", "not reproduced": "no"}.get(v, v))
        lines.append(f"| {c['V_max_V']:g} | {c['K_MC0_Hz_V']:g} | {c['f_max_Hz']:g} | {cut} | " + " | ".join(vs) + " |")
    return "\n".join(lines) + "\n"


UNSTATED_BEGIN = ("<!-- V_max x K_MC0 table: generated by `vrtcosim freqresp --loop closed --unstated` "
                  "(docs/data/unstated_numbers.json); do not edit -->")
UNSTATED_END = "<!-- end of the V_max x K_MC0 table -->"


def render_unstated_docs(doc_text: str, data: Mapping[str, Any]) -> str:
    """``doc_text`` with the part between the V_max x K_MC0 markers replaced by :func:`unstated_markdown`."""
    if UNSTATED_BEGIN not in doc_text or UNSTATED_END not in doc_text:
        raise ValueError("the document has no V_max x K_MC0 table (markers missing)")
    head, rest = doc_text.split(UNSTATED_BEGIN, 1)
    _, tail = rest.split(UNSTATED_END, 1)
    return head + UNSTATED_BEGIN + "\n\n" + unstated_markdown(data) + "\n" + UNSTATED_END + tail


def run_unstated(out, grid, settings: Optional[FreqSettings] = None, **sweep) -> Dict[str, Any]:
    """Run :func:`unstated_plan`'s cases as one sweep (``sweep``: :func:`run_sweep`'s options) and write
    ``unstated_numbers.json`` and ``.md`` into the folder ``out``; returns the data (its ``failures`` listed)."""
    tasks, combos = unstated_plan(grid, settings)
    res = run_sweep(tasks, sweep.pop("fmu_dir", None), desc="V_max x K_MC0", **sweep)
    data = unstated_summarize(combos, res.rows, grid, settings)
    data["failures"] = [{"task": f["key"], "params": f["params"], "error": f["error"]} for f in res.failures]
    data["timing"] = {"wall_s": res.wall_s, "mode": res.mode, "workers": res.workers,
                      "task_cpu_s": float(sum(x or 0.0 for x in res.task_cpu_s)), "tasks": len(tasks)}
    write_json(Path(out) / "unstated_numbers.json", data)
    write_text(Path(out) / "unstated_numbers.md", unstated_markdown(data))
    return data
