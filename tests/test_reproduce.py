"""``vrtcosim reproduce --quick``: every experiment, figures, tables with the grid, summary.json with the keys.

Runs on a LocalCluster started for this module, reached by address (the
``--scheduler`` path: the FMUs travel to the workers with the plugin).
"""
from __future__ import annotations

import csv
import json
import math

import pytest

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def cluster():
    from vrtcosim.experiments.sweep import local_cluster

    c = local_cluster(2)
    yield c
    c.close()


@pytest.fixture(scope="module")
def quick_run(cluster, built_fmus, tmp_path_factory):
    from vrtcosim.cli import main

    out = tmp_path_factory.mktemp("reproduce")
    rc = main(["reproduce", "--quick", "--out", str(out), "--fmu-dir", str(built_fmus["thruster"].parent),
               "--scheduler", cluster.scheduler_address, "--no-progress"])
    return rc, out


def _get(d, dotted):
    for part in dotted.split("."):
        d = d[part]
    return d


def test_quick_reproduction_writes_summary_with_every_key(quick_run):
    from vrtcosim.experiments.freqresp import QUICK_GRID, frequency_grid
    from vrtcosim.experiments.reproduce import REQUIRED_KEYS, missing_keys

    rc, out = quick_run
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert missing_keys(s) == []
    assert not s["failures"]
    for k in REQUIRED_KEYS:
        v = _get(s, k)
        if k.startswith(("transient.", "disturbance.", "pm.")) or "gain_db" in k:
            assert isinstance(v, (int, float)) and math.isfinite(v), k
    assert s["transient"]["tau_star_fit"] == pytest.approx(s["transient"]["tau_star_model"], rel=0.05)
    assert s["settings"]["frequency_grid_rad_s"] == pytest.approx(list(frequency_grid(*QUICK_GRID)))
    assert s["open_loop"]["settings"]["grid_rad_s"] == s["settings"]["frequency_grid_rad_s"]
    assert s["disturbance"]["settings"]["wind_speed_m_s"] == s["pm"]["wind_speed_m_s"]
    for key in ("vrtcosim", "numpy", "fmpy", "python"):
        assert key in s["versions"]
    assert s["machine"]["cpu_count"] and s["date"]


def test_figures_and_tables_exist_with_the_grid(quick_run):
    from vrtcosim.experiments.freqresp import QUICK_GRID, frequency_grid

    rc, out = quick_run
    for name in ("open_loop.png", "open_loop_cruising.png", "closed_loop.png", "disturbance.png",
                 "transient/transient_fig6.png", "filter_design/filter_design.png"):
        assert (out / name).stat().st_size > 10_000, name
    grid = list(frequency_grid(*QUICK_GRID))
    for name in ("open_loop.csv", "closed_loop.csv"):
        rows = list(csv.DictReader((out / name).open()))
        for reg in ("cruising", "transition", "docking"):
            w = [float(r["omega_rad_s"]) for r in rows if r["regime"] == reg]
            assert w == pytest.approx(grid), (name, reg)
        assert {"gain_db", "gain_db_linear", "error_db", "phase_deg", "saturated_fraction", "h_s"} <= set(rows[0])


def test_experiments_do_not_import_the_cli():
    """The experiments package has its own registry; the CLI uses it, never the other way round."""
    import subprocess
    import sys

    code = ("import sys, vrtcosim.experiments.reproduce, vrtcosim.experiments.registry as r; "
            "assert set(r.EXPERIMENTS) == {'transient', 'filter_design'}, r.EXPERIMENTS; "
            "bad = [m for m in sys.modules if m.startswith('vrtcosim.cli')]; assert not bad, bad")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
