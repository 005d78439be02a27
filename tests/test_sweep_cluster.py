"""A real multi-process Dask cluster: ``dask scheduler`` and two ``dask worker`` processes, started here.

The scheduler writes its address to a ``--scheduler-file`` and listens on port 0 (a free port: parallel
suites on one machine do not collide).  The workers run without a nanny (``--no-nanny``): the process
killed is the worker itself, and nothing restarts it, so its batches must be rerun on the other worker.
The kill comes from the sweep's hook after K results (``tests/sweep_hooks.py``), not from a timer.
Each run is compared with a serial run of the same command, case by case.
"""
from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")

TESTS = Path(__file__).resolve().parent


def _dask(what):
    """``dask scheduler`` / ``dask worker`` run by this interpreter (the same environment as the client)."""
    return [sys.executable, "-m", f"distributed.cli.dask_{what}"]


@pytest.fixture()
def cluster(tmp_path):
    """(scheduler address, [worker Popen]) of a scheduler and two single-threaded worker processes."""
    sf = tmp_path / "scheduler.json"
    logs = tmp_path / "logs"
    logs.mkdir()
    procs = [subprocess.Popen([*_dask("scheduler"), "--scheduler-file", str(sf), "--port", "0", "--no-dashboard",
                               "--host", "127.0.0.1"], stdout=open(logs / "scheduler.log", "w"),
                              stderr=subprocess.STDOUT)]
    try:
        for _ in range(600):
            if sf.exists() and sf.stat().st_size:
                break
            time.sleep(0.1)
        else:
            pytest.fail("dask scheduler wrote no scheduler file in 60 s")
        addr = json.loads(sf.read_text())["address"]
        for k in range(2):
            procs.append(subprocess.Popen(
                [*_dask("worker"), "--scheduler-file", str(sf), "--nthreads", "1", "--no-nanny", "--no-dashboard",
                 "--local-directory", str(tmp_path / f"w{k}"), "--host", "127.0.0.1"],
                stdout=open(logs / f"worker{k}.log", "w"), stderr=subprocess.STDOUT))
        from distributed import Client

        with Client(addr, timeout=30) as c:
            c.wait_for_workers(2, timeout=120)
            pids = sorted(c.run(os.getpid).values())
        assert pids == sorted(p.pid for p in procs[1:])  # the worker processes are the ones started
        yield addr, procs[1:]
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


def _env(**kw):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    env.update(kw)
    return env


def _vrtcosim(args, env=None, timeout=300):
    p = subprocess.run([sys.executable, "-m", "vrtcosim.cli", *args], env=env or _env(), capture_output=True,
                       text=True, timeout=timeout)
    assert p.returncode == 0, p.stderr[-3000:]
    return p


def _records(d: Path):
    return [json.loads(x) for x in (d / "cases.jsonl").read_text().splitlines()]


def test_explore_on_a_real_cluster_survives_a_killed_worker_and_equals_serial(cluster, tmp_path, built_fmus):
    addr, workers = cluster
    pids = [w.pid for w in workers]
    fmus = str(built_fmus["thruster"].parent)
    f = tmp_path / "d.csv"
    f.write_text("V_max\n6\n")
    common = ["explore", "--designs", str(f), "--quick", "--fmu-dir", fmus, "--no-progress"]
    t0 = time.monotonic()
    _vrtcosim(common + ["--out", str(tmp_path / "cl"), "--scheduler", addr],
              env=_env(VRTCOSIM_SWEEP_HOOK="sweep_hooks:kill_worker_after", VRT_HOOK_AFTER="6",
                       VRT_HOOK_PID=str(pids[0])))
    cluster_s = time.monotonic() - t0
    _vrtcosim(common + ["--out", str(tmp_path / "se"), "--workers", "0"])
    cl, se = _records(tmp_path / "cl"), _records(tmp_path / "se")
    assert len(se) == 36 and all(r["ok"] for r in se)
    assert len(cl) == 36 and len({r["hash"] for r in cl}) == 36  # no case lost, none twice
    by = {r["hash"]: r for r in cl}
    for r in se:
        a = {k: v for k, v in r["row"].items() if k != "wall_s"}
        b = {k: v for k, v in by[r["hash"]]["row"].items() if k != "wall_s"}
        assert a == b, r["key"]  # bit for bit: same CPU, same libraries
    seen = {r["pid"] for r in cl}
    assert pids[0] in seen and pids[1] in seen  # both worked; the killed one stopped after the hook
    assert workers[0].wait(timeout=30) == -signal.SIGKILL and workers[1].poll() is None  # killed: one of two
    assert (tmp_path / "cl" / "explore.csv").read_text() == (tmp_path / "se" / "explore.csv").read_text()
    side = json.loads((tmp_path / "cl" / "sweep.json").read_text())
    assert side["outcome"] == "completed" and side["attempts"][-1]["mode"] == "dask"
    assert cluster_s < 240


def test_freqresp_on_a_real_cluster_survives_a_killed_worker_and_equals_serial(cluster, tmp_path, built_fmus):
    addr, workers = cluster
    pids = [w.pid for w in workers]
    fmus = str(built_fmus["thruster"].parent)
    common = ["freqresp", "--quick", "--regime", "docking", "--regime", "transition", "--fmu-dir", fmus,
              "--no-progress"]
    _vrtcosim(common + ["--out", str(tmp_path / "cl"), "--scheduler", addr],
              env=_env(VRTCOSIM_SWEEP_HOOK="sweep_hooks:kill_worker_after", VRT_HOOK_AFTER="3",
                       VRT_HOOK_PID=str(pids[1])))
    _vrtcosim(common + ["--out", str(tmp_path / "se"), "--workers", "0"])
    assert workers[1].wait(timeout=30) == -signal.SIGKILL and workers[0].poll() is None

    def table(d):
        with open(d / "open_loop.csv") as fh:
            return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]

    a, b = table(tmp_path / "se"), table(tmp_path / "cl")
    assert len(a) == 10 and a == b
