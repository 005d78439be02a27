"""The experiment contract: the paper's five experiments are registered types, ``reproduce`` iterates the
registry, ``reproduce --only NAME`` runs one, and a sixth experiment registered from outside the product
(``tests/experiments/toy_experiment.py``, by ``VRTCOSIM_EXPERIMENTS``) runs as they do."""
from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from vrtcosim.experiments import registry as R

HERE = Path(__file__).resolve().parent
FIXTURE = HERE / "experiments"
PAPER = ("transient", "filter_design", "open_loop", "closed_loop", "disturbance")  # the docs' order


def _env(experiments="toy_experiment") -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(FIXTURE), env.get("PYTHONPATH", "")])
    env["VRTCOSIM_EXPERIMENTS"] = experiments
    return env


def _cli(args, env=None, cwd=None):
    return subprocess.run([sys.executable, "-m", "vrtcosim", *args], env=env or dict(os.environ), cwd=cwd,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture
def toy(monkeypatch):
    """This process sees the toy experiment too (the same mechanism: the variable and the path)."""
    monkeypatch.syspath_prepend(str(FIXTURE))
    monkeypatch.setenv("VRTCOSIM_EXPERIMENTS", "toy_experiment")
    yield R.get("toy")
    R.unregister("toy")


def test_the_papers_five_are_registered_in_order_each_with_its_settings():
    from vrtcosim.experiments.settings import PAPER_EXPERIMENTS

    exps = R.experiments()
    assert tuple(exps)[:5] == PAPER == PAPER_EXPERIMENTS
    for name in PAPER:
        e = exps[name]
        assert isinstance(e, R.Experiment) and e.name == name and e.title
        assert dataclasses.is_dataclass(e.Settings)
        default, quick = e.settings(), e.settings(quick=True)
        assert isinstance(default, e.Settings)
        if e.QUICK:  # what --quick changes is a difference of the settings, nothing else
            assert default != quick
        assert e.REQUIRED and all(k.split(".")[0] for k in e.REQUIRED)
        assert e.tasks(quick), name  # every experiment has work


def test_settings_are_checked_naming_the_setting():
    with pytest.raises(R.ExperimentRegistryError, match=r"unknown setting\(s\) lvls .*known: .*levels"):
        R.get("transient").settings(lvls=(1.0,))
    with pytest.raises(ValueError, match="fraction"):
        R.get("filter_design").settings(fraction=1.5)
    with pytest.raises(ValueError, match="omega_max 0.1 must exceed omega_min 1"):
        R.get("open_loop").settings(omega_min=1.0, omega_max=0.1)
    with pytest.raises(R.ExperimentRegistryError, match="unknown experiment 'nope' .*known: transient"):
        R.get("nope")


def test_plan_iterates_the_registry_and_only_selects():
    from vrtcosim.experiments.reproduce import plan

    tasks, parts, cfg = plan(quick=True)
    assert tuple(cfg["experiments"]) == PAPER
    assert list(parts) == ["transient", "filter_design", "open_loop", "closed_loop", "closed_loop_trim",
                           "closed_loop_force", "disturbance"]
    assert sum(len(v) for v in parts.values()) == len(tasks)
    tasks, parts, cfg = plan(quick=True, only=["filter_design"])
    assert list(parts) == ["filter_design"] and len(tasks) == 1


def test_the_console_scripts_defaults_are_the_settings():
    from vrtcosim.experiments.settings import DisturbanceSettings, TransientSettings

    r = _cli(["transient", "--help"])
    assert r.returncode == 0
    text = " ".join(r.stdout.split())
    t = TransientSettings()
    assert f"(default {t.rate:g})" in text and "(default " + ",".join(f"{v:g}" for v in t.levels) + ")" in text
    r = _cli(["disturbance", "--help"])
    assert f"(default {DisturbanceSettings().duration_s:g})" in " ".join(r.stdout.split())


def test_the_toy_experiment_registers_plans_and_summarizes(toy, tmp_path):
    from vrtcosim.experiments.reproduce import plan, required_keys

    assert "toy" in R.experiments() and list(R.experiments())[:5] == list(PAPER)
    tasks, parts, cfg = plan(only=["toy"])
    assert list(parts) == ["toy"] and len(tasks) == 4
    assert plan(quick=True, only=["toy"])[0].__len__() == 3  # its QUICK
    assert required_keys(["toy"]) == ["toy.sum", "versions", "date", "machine"]


def test_reproduce_only_toy_runs_it_in_a_worker_and_writes_summary_and_scoreboard(built_fmus, tmp_path):
    out = tmp_path / "toy"
    r = _cli(["reproduce", "--only", "toy", "--out", str(out), "--workers", "1", "--no-progress",
              "--fmu-dir", str(built_fmus["thruster"].parent)], env=_env())
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["toy"]["values"] == [0.5 * x * x for x in (1, 2, 3, 4)] and s["toy"]["sum"] == 15.0
    assert s["toy"]["pids"] and os.getpid() not in s["toy"]["pids"]  # ran in the worker, which imported it
    assert s["settings"]["only"] == ["toy"] and s["settings"]["workers"] == 1
    assert not s["failures"]
    assert (out / "toy.csv").read_text().splitlines() == ["x,value", "1.0,0.5", "2.0,2.0", "3.0,4.5", "4.0,8.0"]
    assert (out / "toy.png").stat().st_size > 1000
    assert not any(p in s for p in ("transient", "open_loop", "disturbance"))  # nothing else ran
    claims = json.loads((out / "claims.json").read_text())
    assert claims["counts"]["not run"] > 0 and "not run (partial reproduction)" in claims["scoreboard"]
    lines = r.stdout.strip().splitlines()
    assert "toy: sum of 4 scaled squares = 15" in lines and lines[-1] == claims["scoreboard"]
    assert (out / "vrtcosim-manifest.json").exists()  # the folder is complete


def test_reproduce_only_a_paper_experiment_scores_its_claims(built_fmus, tmp_path):
    from vrtcosim.experiments.reproduce import missing_keys

    out = tmp_path / "fd"
    r = _cli(["reproduce", "--only", "filter_design", "--out", str(out), "--workers", "0", "--no-progress",
              "--fmu-dir", str(built_fmus["thruster"].parent)])
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert missing_keys(s) == [] and "pm" in s and "open_loop" not in s
    assert (out / "filter_design" / "filter_design.png").exists()
    rows = json.loads((out / "claims.json").read_text())["claims"]
    pm_rows = [c for c in rows if c["missing"] is None and c["kind"] in ("scored", "method check")]
    assert pm_rows and all(c["verdict"] != "not run" for c in pm_rows)
    assert {c["verdict"] for c in rows if c["missing"]} <= {"not run", "paper inconsistent", "interpretation"}


def test_reproduce_only_an_unknown_name_is_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "o"
    r = _cli(["reproduce", "--only", "transient,nope", "--out", str(out), "--workers", "0"])
    assert r.returncode == 2
    last = r.stderr.strip().splitlines()[-1]
    assert "--only transient,nope" in last and "'nope'" in last and "known: transient" in last
    assert not out.exists()


def test_a_bad_registration_is_one_line_naming_the_module(tmp_path):
    (tmp_path / "broken_exp.py").write_text("raise RuntimeError('boom')\n")
    env = _env("broken_exp")
    env["PYTHONPATH"] = str(tmp_path)
    r = _cli(["reproduce", "--only", "transient", "--out", str(tmp_path / "o"), "--workers", "0"], env=env)
    assert r.returncode == 1
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "VRTCOSIM_EXPERIMENTS=broken_exp" in err[0] and "boom" in err[0]


def test_a_registration_clash_is_refused():
    class Again(R.Experiment):
        name = "transient"

    with pytest.raises(R.ExperimentRegistryError, match="'transient' is already registered"):
        R.register(Again)

    class BadName(R.Experiment):
        name = "Bad-Name"

    with pytest.raises(R.ExperimentRegistryError, match="lower case"):
        R.register(BadName)


def test_reproduce_list_names_every_registered_experiment_and_touches_no_folder(tmp_path):
    from vrtcosim.experiments.settings import TransientSettings

    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "mine.txt").write_text("kept")
    r = _cli(["reproduce", "--list"], env=_env(), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    heads = [ln.split(":")[0] for ln in r.stdout.splitlines() if not ln.startswith(" ")]
    assert heads == [*PAPER, "toy"]
    assert f"  rate = {TransientSettings().rate!r} (--quick: 5000.0)" in r.stdout
    assert "  freq.settle_s = 15.0 (--quick: 8.0)" in r.stdout and "  n = 4 (--quick: 3)" in r.stdout
    assert [p.name for p in (tmp_path / "results").iterdir()] == ["mine.txt"]
