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


def test_every_closed_loop_convention_is_run_and_scored(quick_run):
    from vrtcosim.experiments.claims import CLAIMS

    _rc, out = quick_run
    s = json.loads((out / "summary.json").read_text())
    for key, scaling in (("closed_loop", "unit"), ("closed_loop_trim", "trim"), ("closed_loop_force", "force")):
        assert s[key]["settings"]["run"]["pd_scaling"] == scaling
        for r in ("cruising", "transition", "docking"):
            c = s[key]["command_at_cutoff"][r]
            assert c is None or (c["peak_V"] <= 6.0 + 1e-9 and 0.0 <= c["near_f_max_fraction"] <= 1.0)
    assert (out / "closed_loop_conventions.png").stat().st_size > 10_000
    j = json.loads((out / "claims.json").read_text())
    closed = {c.id for c in CLAIMS if c.closed_loop}
    for row in j["claims"]:
        assert (set(row.get("conventions", {})) == {"A", "B", "C"}) == (row["id"] in closed)
    assert "(B) " in j["scoreboard"] and "(C) " in j["scoreboard"]


def test_figures_and_tables_exist_with_the_grid(quick_run):
    from vrtcosim.experiments.freqresp import QUICK_GRID, frequency_grid

    rc, out = quick_run
    for name in ("open_loop.png", "open_loop_cruising.png", "closed_loop.png", "disturbance.png",
                 "transient/transient_fig6.png", "filter_design/filter_design.png", "system_diagram.png"):
        assert (out / name).stat().st_size > 10_000, name
    assert not list(out.glob("open_loop_feedforward*"))  # the feed-forward experiment is not the main job's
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
            "assert list(r.experiments()) == ['transient', 'filter_design', 'open_loop', 'closed_loop', 'disturbance'], "
            "r.EXPERIMENTS; "
            "bad = [m for m in sys.modules if m.startswith('vrtcosim.cli')]; assert not bad, bad")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr


#: a quick run against the committed quick summary (tests/data/quick_summary.json).  On one machine the runs
#: are bit-identical (serial or Dask).  Across CPUs: ``python tests/quick_summary_spread.py`` ran it under every
#: variant this CPU executes (AMD EPYC, AVX2: OpenBLAS Prescott/Nehalem/Sandybridge/Haswell, numpy without its
#: AVX2 loops) and measured, as the largest spread between variants (= the deviation from the committed file):
#:   cutoffs 3.0e-16 relative, gains 7.1e-15 dB, RMS errors 2.4e-14 relative, saturated fractions 0,
#:   tau* 2.1e-9 relative.
#: Each tolerance is 10x that, never below 1e-12 of the quantity (gains: 1e-12 of a 50 dB range), except tau*:
#: its fit (fit.py: least squares, ftol 1e-12 on a flat minimum) resolves tau* only to about sqrt(ftol) = 1e-6
#: relative, so another CPU's rounding may stop it anywhere in that band; its bound is that resolution.
QUICK_TOL = {"gain_db": 5e-11, "cutoff_rel": 1e-12, "saturated": 1e-12, "tau_rel": 1e-6, "rms_rel": 1e-12}


def test_quick_run_matches_the_committed_quick_summary(quick_run):
    from pathlib import Path

    _rc, out = quick_run
    s = json.loads((out / "summary.json").read_text())
    ref = json.loads((Path(__file__).parent / "data" / "quick_summary.json").read_text())
    for loop in ("open_loop", "closed_loop"):
        for r in ("cruising", "transition", "docking"):
            for k in ("cutoff_rad_s", "linear_cutoff_rad_s"):
                assert s[loop][k][r] == pytest.approx(ref[loop][k][r], rel=QUICK_TOL["cutoff_rel"]), (loop, k, r)
            got, exp = s[loop]["gain_db_by_omega"][r], ref[loop]["gain_db_by_omega"][r]
            assert [p[0] for p in got] == pytest.approx([p[0] for p in exp])
            assert [p[1] for p in got] == pytest.approx([p[1] for p in exp], abs=QUICK_TOL["gain_db"]), (loop, r)
            assert s[loop]["max_abs_db_error_below_cutoff"][r] == pytest.approx(
                ref[loop]["max_abs_db_error_below_cutoff"][r], abs=QUICK_TOL["gain_db"], nan_ok=True)
            assert [p[1] for p in s[loop]["saturated_fraction_by_omega"][r]] == pytest.approx(
                [p[1] for p in ref[loop]["saturated_fraction_by_omega"][r]], abs=QUICK_TOL["saturated"])
    assert s["transient"]["tau_star_fit"] == pytest.approx(ref["transient"]["tau_star_fit"], rel=QUICK_TOL["tau_rel"])
    for k in ("rms_error_pd_m", "rms_error_observer_m"):
        assert s["disturbance"][k] == pytest.approx(ref["disturbance"][k], rel=QUICK_TOL["rms_rel"]), k
    from vrtcosim.experiments.claims import evaluate

    def verdicts(summary):
        return [(r["verdict"], {k: v["verdict"] for k, v in r.get("conventions", {}).items()})
                for r in evaluate(summary)]

    assert verdicts(s) == verdicts(ref)
    for loop in ("closed_loop_trim", "closed_loop_force"):
        for r in ("cruising", "transition", "docking"):
            assert s[loop]["cutoff_rad_s"][r] == pytest.approx(ref[loop]["cutoff_rad_s"][r],
                                                               rel=QUICK_TOL["cutoff_rel"]), (loop, r)
            assert [p[1] for p in s[loop]["gain_db_by_omega"][r]] == pytest.approx(
                [p[1] for p in ref[loop]["gain_db_by_omega"][r]], abs=QUICK_TOL["gain_db"]), (loop, r)


def test_reproduce_writes_the_scoreboard_and_ends_with_it(quick_run):
    from vrtcosim.experiments.claims import CLAIMS
    from vrtcosim.experiments.reproduce import headline

    _rc, out = quick_run
    j = json.loads((out / "claims.json").read_text())
    assert len(j["claims"]) == len(CLAIMS)
    assert j["scoreboard"].startswith("paper claims reproduced: ")
    assert j["scoreboard"] in (out / "claims.md").read_text()
    s = json.loads((out / "summary.json").read_text())
    s["claims"] = {"scoreboard": j["scoreboard"]}
    assert headline(s)[-1] == j["scoreboard"]


def test_reproduce_rejects_an_unknown_convention_before_writing(tmp_path, capsys):
    from vrtcosim.cli import main

    out = tmp_path / "o"
    with pytest.raises(SystemExit) as e:
        main(["reproduce", "--out", str(out), "--conventions", "A,D", "--workers", "0"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--conventions" in err and "'A,D'" in err and len(err.strip().splitlines()[-1]) < 200
    assert not out.exists()
    from vrtcosim.experiments.reproduce import plan

    _tasks, parts, _cfg = plan(quick=True, grid=[0.3, 1.0], conventions=("A",))
    assert "closed_loop" in parts and "closed_loop_trim" not in parts and "closed_loop_force" not in parts


#: the variants the quick summary is re-checked under: one kernel of each arithmetic class other than this
#: machine's (Sandybridge: AVX without FMA; SkylakeX: AVX-512) and numpy without its AVX2 or AVX-512 loops.
#: (Every OpenBLAS kernel the CPU runs is re-checked by tests/test_fmu_reference.py; a quick reproduction
#: costs about a minute, so not all of them here.)
QUICK_VARIANTS = ("openblas-Sandybridge", "openblas-SkylakeX", "numpy-no-avx2", "numpy-no-avx512")


@pytest.mark.slow
@pytest.mark.parametrize("variant", QUICK_VARIANTS)
def test_the_quick_summary_holds_under_another_kernel(variant, built_fmus):
    import os
    import subprocess
    import sys
    from pathlib import Path

    from cpu_variants import cpu_model, variants

    env, why = next((e, w) for n, e, w in variants() if n == variant)
    if why:
        pytest.skip(f"{variant} cannot run on this CPU ({cpu_model()}): {why}")
    here = Path(__file__).resolve().parent
    env = {**os.environ, **env, "VRTCOSIM_FMU_DIR": str(built_fmus["thruster"].parent)}
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(here / "test_reproduce.py"),
                        "-k", "committed_quick_summary"], env=env, capture_output=True, text=True, cwd=here.parent,
                       timeout=900)
    tail = r.stdout.strip().splitlines()[-1:]
    assert r.returncode == 0, f"{variant}: {r.stdout[-3000:]}{r.stderr[-2000:]}"
    assert tail and "1 passed" in tail[0], tail
