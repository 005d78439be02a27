"""explore's results on disk: streamed as cases complete, interrupted and resumed to the same numbers,
summarised from what is there, other settings refused; the case store; the size bound; the CPU estimate.

The in-process runs use the physics engine (the FMUs' code without FMI) on a tiny grid, serially.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from vrtcosim.experiments import explore as ex
from vrtcosim.experiments import sweep as sw

TINY_GRID = [0.3, 1.2]
TESTS = Path(__file__).resolve().parent
DESIGNS = [ex.prototype(), dict(ex.prototype(), V_max=9.0, diameter=0.25)]


def _run(out, **kw):
    kw.setdefault("designs", DESIGNS)
    kw.setdefault("grid", TINY_GRID)
    return ex.explore(out, quick=True, workers=0, engine="physics", progress=False, log=lambda m: None, **kw)


def _records(d: Path):
    return [json.loads(x) for x in (d / "cases.jsonl").read_text().splitlines()]


def _same(a, b):
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _rows_by_hash(d: Path):
    return {r["hash"]: {k: v for k, v in r["row"].items() if k != "wall_s"} for r in _records(d) if r["ok"]}


@pytest.fixture()
def interrupt_after():
    """Send this process SIGINT once the sweep has written N cases (a hook, not a timer)."""
    def arm(n, sig=signal.SIGINT):
        def hook(info):
            if info["done"] >= n and not fired:
                fired.append(1)
                os.kill(os.getpid(), sig)
        fired = []
        sw.HOOKS.append(hook)
        return hook
    added = []
    yield lambda n, sig=signal.SIGINT: added.append(arm(n, sig)) or added[-1]
    for h in added:
        if h in sw.HOOKS:
            sw.HOOKS.remove(h)


def test_interrupted_run_resumes_to_the_uninterrupted_results(tmp_path, interrupt_after):
    full = _run(tmp_path / "full")
    hook = interrupt_after(5)
    with pytest.raises(sw.SweepInterrupted):
        _run(tmp_path / "cut")
    sw.HOOKS.remove(hook)  # the resume below runs to the end
    side = json.loads((tmp_path / "cut" / ex.SIDECAR).read_text())
    assert side["outcome"] == "interrupted" and side["attempts"][-1]["error"] == "SIGINT"
    assert side["cases_on_disk"] == 5 and len(_records(tmp_path / "cut")) == 5
    # what is there can be summarised at any moment: a consistent, partial explore.json
    part = ex.summarize_dir(tmp_path / "cut")
    assert part["complete"] is False and part["counts"]["cases_on_disk"] == 5 and part["outcome"] == "interrupted"
    assert part["counts"]["completed"] + part["counts"]["not_run_yet"] == 2
    res = _run(tmp_path / "cut", resume=True)
    side = json.loads((tmp_path / "cut" / ex.SIDECAR).read_text())
    assert side["outcome"] == "completed" and [a["outcome"] for a in side["attempts"]] == ["interrupted",
                                                                                          "completed"]
    assert side["attempts"][1]["cases_on_disk_before"] == 5 and side["attempts"][1]["cases_run"] == 19
    recs = _records(tmp_path / "cut")
    assert len(recs) == 24 and len({r["hash"] for r in recs}) == 24  # nothing lost, nothing twice
    assert _rows_by_hash(tmp_path / "cut") == _rows_by_hash(tmp_path / "full")  # bit for bit
    a, b = ex.table_rows(full["designs"]), ex.table_rows(res["designs"])
    assert [list(r) for r in a] == [list(r) for r in b]
    assert all(_same(ra[k], rb[k]) for ra, rb in zip(a, b) for k in ra)
    assert (tmp_path / "cut" / "explore.csv").read_text() == (tmp_path / "full" / "explore.csv").read_text()
    # and --summarize of the finished folder writes the same table again
    ex.summarize_dir(tmp_path / "cut")
    assert (tmp_path / "cut" / "explore.csv").read_text() == (tmp_path / "full" / "explore.csv").read_text()


def test_records_are_self_describing(tmp_path):
    _run(tmp_path, designs=DESIGNS[:1])
    r = _records(tmp_path)[0]
    assert r["hash"] == sw.case_hash(r["fn"], r["params"]) and r["ok"]
    assert {"loop", "regime", "omega", "settings"} <= set(r["params"])
    assert r["worker"]["cpu"] and "numpy" in r["worker"] and "blas" in r["worker"]
    assert r["cpu_s"] > 0 and r["row"]["gain_db"] == r["row"]["gain_db"]


def test_a_folder_with_other_settings_is_refused_naming_the_first_difference(tmp_path):
    _run(tmp_path, designs=DESIGNS[:1])
    with pytest.raises(ex.ResumeError, match=r"design_count: 1 \(on disk\) vs 2 \(now\)"):
        _run(tmp_path, resume=True)
    with pytest.raises(ex.ResumeError, match=r"grid_rad_s"):
        _run(tmp_path, designs=DESIGNS[:1], resume=True, grid=[0.3, 1.3])
    with pytest.raises(ex.ResumeError, match=r"quick: true \(on disk\) vs false \(now\)"):
        ex.explore(tmp_path, quick=False, designs=DESIGNS[:1], workers=0, engine="physics", grid=TINY_GRID,
                   progress=False, log=lambda m: None, resume=True)
    # a fresh run into a folder holding one is refused, not overwritten
    with pytest.raises(ex.ResumeError, match="holds an explore run already.*--resume"):
        _run(tmp_path, designs=DESIGNS[:1])
    with pytest.raises(ex.ResumeError, match="holds no explore run"):
        _run(tmp_path / "empty", resume=True)
    side = json.loads((tmp_path / ex.SIDECAR).read_text())
    side["settings"]["fmu_sources"]["thruster"] = "0" * 16
    (tmp_path / ex.SIDECAR).write_text(json.dumps(side))
    with pytest.raises(ex.ResumeError, match=r"fmu_sources.thruster: \"0000"):
        _run(tmp_path, designs=DESIGNS[:1], resume=True)


def test_case_store_drops_duplicates_and_a_cut_last_line(tmp_path):
    st = sw.CaseStore(tmp_path / "c.jsonl")
    rec = {"hash": "a" * 64, "ok": True, "row": {"x": 1.0}, "cpu_s": 0.5}
    assert st.append([rec, rec]) == 1 and st.append([rec]) == 0
    assert st.append([{"hash": "b" * 64, "ok": False, "error": "E"}]) == 1
    with open(tmp_path / "c.jsonl", "a") as f:
        f.write('{"hash": "c')  # a process killed mid-write
    st2 = sw.CaseStore(tmp_path / "c.jsonl")
    assert st2.done == {"a" * 64} and st2.failed == {"b" * 64: "E"} and st2.cpu_s == 0.5
    assert (tmp_path / "c.jsonl").read_text().count("\n") == 2 and (tmp_path / "c.jsonl").read_text().endswith("\n")
    (tmp_path / "bad.jsonl").write_text('{"hash": "a"}\nnot json\n')
    with pytest.raises(sw.StoreError, match=r"bad.jsonl', line 2"):
        sw.CaseStore(tmp_path / "bad.jsonl")


def test_duplicate_cases_run_once_and_fill_every_row():
    tasks = [sw.Task("vrtcosim.experiments.sweep:worker_info", {"value": v}) for v in (1, 2, 1)]
    before = sw.STATS["tasks"]
    res = sw.run_sweep(tasks, None, workers=0, progress=False)
    assert sw.STATS["tasks"] == before + 2 and res.stats["duplicates"] == 1
    assert res.rows[0]["value"] == res.rows[2]["value"] == 1 and res.rows[1]["value"] == 2


def test_batches_group_similar_costs_longest_first():
    costs = [1.0, 9.0, 5.0, 5.0, 1.0, 9.0]
    order = sorted(range(6), key=lambda i: (-costs[i], i))
    assert sw.make_batches(order, costs, 10.0) == [[1], [5], [2, 3], [0, 4]]
    assert sw.make_batches(order, costs, 100.0, max_cases=4) == [[1, 5, 2, 3], [0, 4]]
    assert sw.batch_target(1e6, 10) == sw.BATCH_COST_S and sw.batch_target(16.0, 2) == 1.0


def test_the_size_bound_refuses_before_planning(tmp_path):
    many = [ex.prototype()] * 1_000_000
    with pytest.raises(ex.MapTooLarge) as e:
        ex.check_size(many, [1.0] * 16)
    msg = str(e.value)
    assert "96,000,000" in msg and "100,000" in msg and "--max-cases" in msg and "GiB" in msg
    assert ex.check_size(ex.default_designs(), [1.0] * 16) == 69_984
    from vrtcosim.cli import main

    f = tmp_path / "d.csv"
    f.write_text("V_max\n" + "6\n" * 20)
    out = tmp_path / "out"
    assert main(["explore", "--out", str(out), "--designs", str(f), "--quick", "--workers", "0",
                 "--max-cases", "100"]) == 2
    assert not out.exists() or not any(p.name != ".vrtcosim.lock" for p in out.iterdir())


def test_estimated_and_used_cpu_in_the_sidecar_agree_within_a_factor_of_two(tmp_path):
    _run(tmp_path)
    a = json.loads((tmp_path / ex.SIDECAR).read_text())["attempts"][-1]
    assert a["estimated_cpu_s"] > 0 and a["used_cpu_s"] > 0 and a["first_submission_s"] > 0
    assert 0.5 <= a["used_over_estimated"] <= 2.0, a


def test_cli_sigterm_leaves_an_interrupted_run_that_resume_completes(tmp_path, built_fmus):
    """A real signal to a real ``vrtcosim explore`` process (through the FMUs), then --resume, --summarize."""
    f = tmp_path / "d.csv"
    f.write_text("V_max\n6\n")
    out = tmp_path / "out"
    env = dict(os.environ, VRTCOSIM_SWEEP_HOOK="sweep_hooks:interrupt_after", VRT_HOOK_AFTER="4",
               VRT_HOOK_SIGNAL="TERM", PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    cmd = [sys.executable, "-m", "vrtcosim.cli", "explore", "--designs", str(f), "--quick", "--workers", "0",
           "--fmu-dir", str(built_fmus["thruster"].parent), "--no-progress"]
    p = subprocess.run(cmd + ["--out", str(out)], env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 128 + signal.SIGTERM, p.stderr
    assert "interrupted (SIGTERM)" in p.stderr and f"--resume {out}" in p.stderr and "Traceback" not in p.stderr
    side = json.loads((out / ex.SIDECAR).read_text())
    assert side["outcome"] == "interrupted" and side["cases_on_disk"] == 4
    env.pop("VRTCOSIM_SWEEP_HOOK")
    p = subprocess.run(cmd + ["--resume", str(out)], env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert json.loads((out / ex.SIDECAR).read_text())["outcome"] == "completed"
    assert len(_records(out)) == 36 and len({r["hash"] for r in _records(out)}) == 36
    p = subprocess.run([sys.executable, "-m", "vrtcosim.cli", "explore", "--summarize", str(out)], env=env,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and "36 of 36 cases on disk (complete" in p.stdout, p.stdout + p.stderr
