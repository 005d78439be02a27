"""How far the numbers the quick-summary test compares move between floating-point variants of this CPU.

``python tests/quick_summary_spread.py`` runs ``vrtcosim reproduce --quick`` (serial) under the
default and every variant tests/cpu_variants.py finds runnable, and prints, per kind of number the
test compares, the largest spread between variants and the largest deviation from the committed
tests/data/quick_summary.json.  tests/test_reproduce.py's QUICK_TOL is 10x those.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
from vrtcosim.experiments.regimes import REGIME_ORDER as REGIMES


def compared(s):
    """{name: (kind, value)} of every number test_quick_run_matches_the_committed_quick_summary compares."""
    out = {}
    for loop in ("open_loop", "closed_loop"):
        for r in REGIMES:
            for k in ("cutoff_rad_s", "linear_cutoff_rad_s"):
                out[f"{loop}.{k}.{r}"] = ("cutoff_rel", s[loop][k][r])
            for i, p in enumerate(s[loop]["gain_db_by_omega"][r]):
                out[f"{loop}.gain.{r}.{i}"] = ("gain_db", p[1])
            out[f"{loop}.max_err.{r}"] = ("gain_db", s[loop]["max_abs_db_error_below_cutoff"][r])
            for i, p in enumerate(s[loop]["saturated_fraction_by_omega"][r]):
                out[f"{loop}.sat.{r}.{i}"] = ("saturated", p[1])
    for loop in ("closed_loop_trim", "closed_loop_force"):
        for r in REGIMES:
            if loop in s:
                out[f"{loop}.cutoff.{r}"] = ("cutoff_rel", s[loop]["cutoff_rad_s"][r])
    out["tau"] = ("tau_rel", s["transient"]["tau_star_fit"])
    for k in ("rms_error_pd_m", "rms_error_observer_m"):
        out[k] = ("rms_rel", s["disturbance"][k])
    return out


def _finite(v):
    return isinstance(v, (int, float)) and math.isfinite(v)


def spread(runs, ref):
    """{kind: (spread between runs, deviation from ref)}, relative for the *_rel kinds."""
    R = compared(ref)
    table = {}
    for key, (kind, rv) in R.items():
        vals = [compared(s)[key][1] for s in runs.values()]
        if not all(_finite(v) for v in vals + [rv]):
            continue
        sp, dv = max(vals) - min(vals), max(abs(v - rv) for v in vals)
        if kind.endswith("_rel"):
            sc = abs(rv) or 1.0
            sp, dv = sp / sc, dv / sc
        old = table.get(kind, (0.0, 0.0))
        table[kind] = (max(old[0], sp), max(old[1], dv))
    return table


def main(fmu_dir: str):
    sys.path.insert(0, str(HERE))
    from cpu_variants import cpu_model, runnable

    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, env in [("default", {})] + runnable():
            out = Path(tmp) / name
            subprocess.run(["vrtcosim", "reproduce", "--quick", "--workers", "0", "--no-progress", "--fmu-dir",
                            fmu_dir, "--out", str(out)], env={**os.environ, **env}, check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            runs[name] = json.loads((out / "summary.json").read_text())
    ref = json.loads((HERE / "data" / "quick_summary.json").read_text())
    print(f"{cpu_model()}; variants: {', '.join(runs)}")
    for kind, (sp, dv) in sorted(spread(runs, ref).items()):
        print(f"{kind:12s} spread between variants {sp:.2e}   deviation from the committed file {dv:.2e}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "build/fmus")
