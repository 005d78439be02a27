"""``vrtcosim explore`` on tiny grids: trim ratios, reproduce's numbers for the prototype, serial = Dask, failures."""
from __future__ import annotations

import json
import math

import pytest

from vrtcosim.experiments import explore as ex
from vrtcosim.experiments import freqresp as fr
from vrtcosim.experiments.sweep import run_sweep

TINY_GRID = [0.3, 1.2]


@pytest.fixture(scope="module")
def fmu_folder(built_fmus):
    return str(built_fmus["thruster"].parent)


def _same(a, b):
    """Equal, NaN equal to NaN (tables with cutoffs outside a tiny grid)."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def test_trim_frequencies_keep_the_papers_ratios_to_the_thrusters_capacity():
    proto = ex.trim_regimes(None)
    assert {r: v["f0"] for r, v in proto.items()} == {"cruising": 20.0, "transition": 9.0, "docking": 5.0}
    big = ex.trim_regimes({"V_max": 9.0})  # f_max = 36 Hz
    assert {r: v["f0"] for r, v in big.items()} == {"cruising": 30.0, "transition": 13.5, "docking": 7.5}
    m = fr.linear_model(big["cruising"], {"V_max": 9.0}, space="physical")
    assert m.f0 == 30.0 and m.V_trim == pytest.approx(7.5)
    # the linear model follows its f0: a higher trim frequency moves the open-loop cutoff
    assert fr.linear_cutoff("open", big["docking"], {"V_max": 9.0}) != fr.linear_cutoff("open", "docking",
                                                                                       {"V_max": 9.0})


def test_design_grid_scales_with_omega0_and_is_reproduces_for_the_prototype():
    g = fr.frequency_grid(*fr.DEFAULT_GRID)
    assert ex.design_grid(None, g) is g or list(ex.design_grid(None, g)) == list(g)
    from vrtcosim.experiments.scaling import natural_maneuver_frequency

    d = {"diameter": 0.25}
    k = natural_maneuver_frequency(fr.as_design(d)) / natural_maneuver_frequency(fr.as_design(None))
    assert k < 1 and list(ex.design_grid(d, g)) == pytest.approx(list(g * k), rel=1e-15)


def test_grids_sizes():
    assert len(ex.quick_designs()) == 12 and ex.prototype() in ex.quick_designs()
    full = ex.default_designs()
    assert len(full) >= 300 and ex.prototype() in full
    assert len({tuple(sorted(d.items())) for d in full}) == len(full)


def test_the_prototypes_explore_numbers_equal_reproduces(fmu_folder):
    """The same cases through the FMUs: explore (f0 = r f_max as regime mappings) and reproduce's plan (names)."""
    from vrtcosim.experiments.reproduce import plan

    tasks, parts, cfg = plan(quick=True, grid=TINY_GRID)
    res = run_sweep([tasks[i] for i in parts["open_loop"] + parts["closed_loop"]], fmu_folder, workers=0,
                    progress=False)
    assert not res.failures
    s = ex.settings_for(quick=True)
    assert s == cfg["experiments"]["open_loop"][1].freq == cfg["experiments"]["closed_loop"][1].freq
    m = ex.run_map([ex.prototype()], s, TINY_GRID, fmu_folder, workers=0, progress=False)
    assert not m["failed_designs"] and not m["case_failures"]
    mine = m["designs"][0]["_summary"]
    for loop, key in ex.LOOPS:
        rep = fr.summarize(loop, [r for r in res.rows if r["loop"] == loop], TINY_GRID, s)
        for k in ("gain_db_by_omega", "saturated_fraction_by_omega", "linear_cutoff_rad_s",
                  "gain_db_low_omega", "gain_db_high_omega", "linear_gain_db_low_omega"):
            assert mine[key][k] == rep[k], (loop, k)
        for r in ("cruising", "transition", "docking"):
            assert _same(mine[key]["cutoff_rad_s"][r], rep["cutoff_rad_s"][r])


def test_regime_hook_leaves_reproduces_committed_numbers_unchanged(fmu_folder):
    """Two cases of the committed full reproduction (docs/data/summary.json), rerun by name: the same gains."""
    from pathlib import Path

    committed = json.loads((Path(__file__).resolve().parent.parent / "docs/data/summary.json").read_text())
    sd = fr.FreqSettings().__dict__
    for loop, regime, k in (("open", "cruising", 2), ("closed", "docking", 5)):
        w, g = committed[f"{loop}_loop"]["gain_db_by_omega"][regime][k]
        row = fr.run_case({"loop": loop, "regime": regime, "omega": w, "settings": sd}, fmu_folder)
        assert row["gain_db"] == pytest.approx(g, abs=1e-9)
        # the same case with the regime given as a mapping carrying the paper's f0
        row2 = fr.run_case({"loop": loop, "regime": ex.trim_regimes(None)[regime], "omega": w, "settings": sd},
                           fmu_folder)
        assert row2["gain_db"] == row["gain_db"] and row2["regime"] == regime


def _physics_map(designs, **kw):
    s = ex.settings_for(quick=True, engine="physics")
    return ex.run_map(designs, s, TINY_GRID, None, progress=False, **kw)


def test_serial_and_dask_give_identical_tables():
    pytest.importorskip("distributed")
    from distributed import Client

    from vrtcosim.experiments.sweep import local_cluster

    designs = [ex.prototype(), dict(ex.prototype(), V_max=9.0, diameter=0.25)]
    serial = _physics_map(designs, workers=0)
    with local_cluster(2) as cluster, Client(cluster) as client:
        dask = _physics_map(designs, client=client)
    assert dask["run"]["mode"] == "dask" and serial["run"]["mode"] == "serial"
    a, b = ex.table_rows(serial["designs"]), ex.table_rows(dask["designs"])
    assert len(a) == 2 and [list(r) for r in a] == [list(r) for r in b]
    for ra, rb in zip(a, b):
        assert all(_same(ra[k], rb[k]) for k in ra), ra
    assert len(serial["cases"]) == len(dask["cases"]) == 24
    for ca, cb in zip(serial["cases"], dask["cases"]):
        assert list(ca) == list(cb) and all(_same(ca[k], cb[k]) for k in ca if k != "wall_s"), ca


def test_a_failing_design_is_reported_with_its_parameters_while_the_rest_complete(monkeypatch):
    bad_plan = dict(ex.prototype(), V_max=-1.0)  # the model rejects it: not planned
    bad_run = dict(ex.prototype(), diameter=0.25)  # its cases fail while running
    real = fr.run_case

    def flaky(case, fmu_dir=None):
        if (case.get("design") or {}).get("diameter") == 0.25 and case["loop"] == "closed":
            raise RuntimeError("injected failure")
        return real(case, fmu_dir)

    monkeypatch.setattr(fr, "run_case", flaky)
    lines = []
    m = _physics_map([ex.prototype(), bad_plan, bad_run], workers=0, log=lines.append)
    assert [f["index"] for f in m["failed_designs"]] == [1]
    assert m["run"]["cosimulations"] == len(m["plan"].tasks) == 24 and m["run"]["designs_planned"] == 2
    assert m["failed_designs"][0]["design"]["V_max"] == -1.0 and "V_max" in m["failed_designs"][0]["error"]
    assert len(m["case_failures"]) == 6 and {f["design_index"] for f in m["case_failures"]} == {2}
    assert any("design 1 (" in ln and "V_max=-1" in ln for ln in lines)
    assert any("design 2 (" in ln and "diameter=0.25" in ln and "injected failure" in ln for ln in lines)
    done = {r["index"]: r for r in m["designs"]}
    assert sorted(done) == [0, 2]
    assert done[0]["status"] == "ok" and done[2]["failed_cases"] == 6
    assert done[2]["open_loop"]["cases_completed"] == {"cruising": 2, "transition": 2, "docking": 2}
    assert done[2]["closed_loop"]["cases_completed"] == {"cruising": 0, "transition": 0, "docking": 0}


def test_design_files(tmp_path):
    p = tmp_path / "d.csv"
    p.write_text("V_max,diameter\n9,0.2\n6,0.15\n")
    d = ex.load_designs(p)
    assert d[0]["V_max"] == 9.0 and d[0]["diameter"] == 0.2 and d[0]["nozzle_diameter"] == 0.015
    assert d[1] == ex.prototype()
    j = tmp_path / "d.json"
    j.write_text(json.dumps({"designs": [{"nozzle_diameter": 0.02}]}))
    assert ex.load_designs(j)[0]["nozzle_diameter"] == 0.02
    for name, text, what in (("u.csv", "V_maxx\n9\n", "unknown quantity 'V_maxx'"),
                             ("n.csv", "V_max\nnan\n", "not a finite number"),
                             ("t.csv", "V_max\nnine\n", "line 2, V_max: 'nine' is not a number"),
                             ("e.json", "[", "not valid JSON"), ("x.txt", "V_max\n9\n", ".csv or .json"),
                             ("d.csv", "V_max,V_max\n9,6\n", "'V_max' appears more than once"),
                             ("r.csv", "V_max,diameter\n9\n", "line 2: 1 fields")):
        f = tmp_path / name
        f.write_text(text)
        with pytest.raises(ex.DesignFileError, match=None) as e:
            ex.load_designs(f)
        assert what in str(e.value) and str(f) in str(e.value)


def test_cli_bad_design_file_is_one_line_and_writes_nothing(tmp_path, capsys):
    from vrtcosim.cli import main

    f = tmp_path / "bad.csv"
    f.write_text("thrust\n1\n")
    out = tmp_path / "out"
    assert main(["explore", "--out", str(out), "--designs", str(f), "--workers", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown quantity 'thrust'" in err[0] and str(f) in err[0]
    assert not out.exists() or not any(out.iterdir())


def test_explore_writes_table_json_and_figures(tmp_path):
    ex.explore(tmp_path, quick=True, designs=[ex.prototype(), dict(ex.prototype(), V_max=4.0)], workers=0,
               engine="physics", grid=TINY_GRID, progress=False, log=lambda m: None)
    names = {p.name for p in tmp_path.iterdir()}
    assert {"explore.csv", "explore.json", "explore_cases.csv", "explore_open_cutoffs.png",
            "explore_closed_cutoffs.png", "explore_spread_saturation.png", "explore_claims.png"} <= names
    j = json.loads((tmp_path / "explore.json").read_text())
    assert j["counts"]["completed"] == 2 and j["timing"]["cosimulations"] == 24
    assert j["timing"]["estimated_cpu_s"] > 0 and set(j["claims"]) == {str(i) for i in ex.FREQ_CLAIM_IDS}
    for v in j["claims"].values():
        assert v["holds"] + v["fails"] + v["undecided"] == 2
    assert (tmp_path / "explore.csv").read_text().count("\n") == 3
