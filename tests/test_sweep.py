"""Sweeps on Dask: identical to serial, failures reported with their parameters, FMUs once per worker.

One LocalCluster of two single-threaded worker processes for the whole module
(starting one costs seconds).
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from vrtcosim.experiments import freqresp as fr
from vrtcosim.experiments.sweep import STATS, Task, run_sweep

distributed = pytest.importorskip("distributed")

TINY = {"settle_s": 3.0, "fit_s": 3.0}


@pytest.fixture(scope="module")
def client():
    from vrtcosim.experiments.sweep import local_cluster

    cluster = local_cluster(2)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def fmu_folder(built_fmus):
    return str(built_fmus["thruster"].parent)


def _tiny_tasks():
    grid = [1.2, 2.5]
    tasks = fr.sweep_tasks("open", grid, fr.FreqSettings(**TINY), regimes=["docking"])
    tasks += fr.sweep_tasks("closed", [2.0], fr.FreqSettings(**TINY), regimes=["transition"])
    return tasks


def test_serial_and_dask_runs_give_identical_tables(client, fmu_folder, tmp_path):
    tasks = _tiny_tasks()
    serial = run_sweep(tasks, fmu_folder, workers=0, progress=False)
    dask = run_sweep(tasks, fmu_folder, client=client, progress=False)
    assert serial.mode == "serial" and dask.mode == "dask" and dask.workers == 2
    assert not serial.failures and not dask.failures
    for a, b in zip(serial.rows, dask.rows):
        a = {k: v for k, v in a.items() if k != "wall_s"}
        b = {k: v for k, v in b.items() if k != "wall_s"}
        assert a == b  # bit-identical numbers, same order
    for loop, part in (("open", slice(0, 2)), ("closed", slice(2, 3))):
        grid = [t.params["omega"] for t in tasks[part]]
        fr.summarize(loop, serial.rows[part], grid, fr.FreqSettings(**TINY), out=tmp_path / "serial",
                     regimes=[tasks[part][0].params["regime"]])
        fr.summarize(loop, dask.rows[part], grid, fr.FreqSettings(**TINY), out=tmp_path / "dask",
                     regimes=[tasks[part][0].params["regime"]])
        name = f"{loop}_loop.csv"
        assert (tmp_path / "serial" / name).read_text() == (tmp_path / "dask" / name).read_text()


def test_failing_case_is_reported_with_its_parameters_and_the_rest_completes(client, fmu_folder, tmp_path):
    good = fr.sweep_tasks("open", [1.5, 2.5], fr.FreqSettings(**TINY), regimes=["docking"])
    bad = Task(fn="vrtcosim.experiments.freqresp:run_case",
               params={"loop": "open", "regime": "docking", "omega": -1.0, "settings": TINY}, key="bad-case")
    tasks = [good[0], bad, good[1]]
    for kw in ({"workers": 0}, {"client": client}):
        res = run_sweep(tasks, fmu_folder, progress=False, **kw)
        assert [r is not None for r in res.rows] == [True, False, True]
        (f,) = res.failures
        assert f["key"] == "bad-case" and f["params"]["omega"] == -1.0 and "omega" in f["error"]
        line = res.failure_lines()[0]
        assert "bad-case" in line and "omega=-1" in line and "regime=docking" in line
        s = fr.summarize("open", res.rows, [1.5, 2.5], fr.FreqSettings(**TINY), out=tmp_path, regimes=["docking"])
        assert s["cases_completed"]["docking"] == 2
        assert len((tmp_path / "open_loop.csv").read_text().splitlines()) == 3  # header + the two good cases


def test_a_raising_task_and_a_dying_worker_are_reported_not_fatal(client):
    # the crashing task is scheduled last (lowest cost), so no other task shares its dying worker
    tasks = [Task("vrtcosim.experiments.sweep:failing_task", {"value": v, "fail": v == 2, "crash": v == 4},
                  cost=0.0 if v == 4 else 1.0) for v in range(6)]
    res = run_sweep(tasks, None, client=client, progress=False)
    assert [r["square"] if r else None for r in res.rows] == [0.0, 1.0, None, 9.0, None, 25.0]
    f_raise, f_crash = res.failures
    assert f_raise["params"]["value"] == 2 and "deliberate failure" in f_raise["error"]
    # Dask retries a task whose worker died (allowed-failures, default 3) -- tasks that merely shared the
    # dying worker complete on the restarted one -- then gives up with KilledWorker: reported, not fatal
    assert f_crash["params"]["value"] == 4 and "KilledWorker" in f_crash["error"]
    client.wait_for_workers(2, timeout=60)  # the nannies restarted the dead workers


def test_fmus_are_extracted_once_per_worker_not_per_task(client, fmu_folder):
    n_fmus = len(list(Path(fmu_folder).glob("*.fmu")))
    tasks = [Task("vrtcosim.experiments.sweep:worker_info", {"value": i, "sleep": 0.1}) for i in range(8)]
    res = run_sweep(tasks, fmu_folder, client=client, progress=False)
    res2 = run_sweep(tasks, fmu_folder, client=client, progress=False)  # registered again: nothing re-extracted
    by_pid = {}
    for r in res.rows + res2.rows:
        by_pid.setdefault(r["pid"], set()).add((r["fmu_dir"], r["stats"]["fmus_extracted"],
                                                r["stats"]["plugin_setups"]))
    assert 1 <= len(by_pid) <= 2 and os.getpid() not in by_pid
    for pid, seen in by_pid.items():
        assert seen == {next(iter(seen))}, seen  # one folder, one extraction round, per worker process
        folder, extracted, setups = next(iter(seen))
        assert extracted == n_fmus and setups == 1
        assert Path(folder) != Path(fmu_folder)  # the worker's own copy


def test_serial_mode_runs_longest_first():
    before = STATS["tasks"]
    tasks = [Task("vrtcosim.experiments.sweep:worker_info", {"value": i}, cost=c) for i, c in
             enumerate([1.0, 5.0, 3.0])]
    res = run_sweep(tasks, None, workers=0, progress=False)
    order = sorted(range(3), key=lambda i: res.rows[i]["stats"]["tasks"])
    assert order == [1, 2, 0] and STATS["tasks"] == before + 3


def test_existing_cluster_by_address(client, fmu_folder):
    addr = client.scheduler.address
    tasks = fr.sweep_tasks("open", [2.0], fr.FreqSettings(**TINY), regimes=["transition"])
    res = run_sweep(tasks, fmu_folder, scheduler=addr, progress=False)
    assert res.mode == "dask" and not res.failures and res.rows[0]["gain_db"] < 0


def test_bad_arguments_are_one_line_errors(capsys):
    from vrtcosim.cli import main

    for argv, text in ((["freqresp", "--workers", "-1"], "must be >= 0"),
                       (["reproduce", "--scheduler", "localhost:8786"], "tcp://HOST:PORT")):
        with pytest.raises(SystemExit) as e:  # argparse: usage line + one error line, exit 2
            main(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert text in err and "Traceback" not in err
    with pytest.raises(ValueError, match="module:function"):
        run_sweep([Task("no_colon_here")], None, workers=0)
