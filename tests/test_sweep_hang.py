"""Sweeps that cannot hang: every wait on a cluster ends with a message naming what did not answer.

A port that accepts and then says nothing (the handshake, not only the TCP connect), a port that
answers something else, a scheduler without workers, every worker lost mid-sweep; a password in the
scheduler's address is never printed.
"""
from __future__ import annotations

import socket
import threading
import time

import pytest

from vrtcosim.experiments import sweep as sw

distributed = pytest.importorskip("distributed")


@pytest.fixture()
def server():
    """A TCP server on a free port: ``mode`` 'silent' (accepts, says nothing) or 'garbage' (an HTTP error)."""
    socks = []

    def start(mode):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        s.listen(8)
        socks.append(s)

        def serve():
            while True:
                try:
                    c, _ = s.accept()
                except OSError:
                    return
                socks.append(c)
                if mode == "garbage":
                    c.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" * 8)

        threading.Thread(target=serve, daemon=True).start()
        return f"tcp://127.0.0.1:{s.getsockname()[1]}"

    yield start
    for s in socks:
        s.close()


def _tasks():
    return [sw.Task("vrtcosim.experiments.sweep:worker_info", {"value": 1})]


def test_a_silent_port_times_out_in_the_handshake_naming_the_address(server):
    addr = server("silent")
    t0 = time.monotonic()
    with pytest.raises(sw.SweepError) as e:
        sw.run_sweep(_tasks(), None, scheduler=addr, progress=False, timeout_s=2.0)
    assert time.monotonic() - t0 < 30
    assert addr in str(e.value) and "did not answer within 2 s" in str(e.value) and "handshake" in str(e.value)


def test_a_port_that_is_not_a_scheduler_is_named_not_a_memory_error(server):
    addr = server("garbage")
    with pytest.raises(sw.SweepError) as e:
        sw.run_sweep(_tasks(), None, scheduler=addr, progress=False, timeout_s=5.0)
    assert addr in str(e.value) and "not as a Dask scheduler" in str(e.value)


def test_a_password_in_the_address_is_never_printed(server, capsys, tmp_path, built_fmus):
    addr = server("silent").replace("tcp://", "tcp://user:s3cret@")
    assert sw.redact(addr).startswith("tcp://user:***@127.0.0.1:")
    with pytest.raises(sw.SweepError) as e:
        sw.run_sweep(_tasks(), None, scheduler=addr, progress=False, timeout_s=1.0)
    assert "s3cret" not in str(e.value) and "user:***@" in str(e.value)
    from vrtcosim.cli import main

    rc = main(["freqresp", "--quick", "--regime", "docking", "--scheduler", "tcp://me:s3cret@127.0.0.1:1",
               "--out", str(tmp_path / "out"), "--fmu-dir", str(built_fmus["thruster"].parent)])
    err = capsys.readouterr().err
    assert rc != 0 and "s3cret" not in err and "Traceback" not in err and "127.0.0.1:1" in err


def test_no_workers_is_the_error_the_user_sees(monkeypatch):
    monkeypatch.setattr(sw, "WORKER_WAIT_S", 2.0)
    with sw.local_cluster(0) as cluster:
        with pytest.raises(sw.SweepError, match="has no workers \\(waited 2 s\\)"):
            sw.run_sweep(_tasks(), None, scheduler=cluster.scheduler_address, progress=False)


def test_losing_every_worker_mid_sweep_ends_with_what_finished_on_disk(monkeypatch, tmp_path):
    monkeypatch.setattr(sw, "WORKER_WAIT_S", 3.0)
    tasks = [sw.Task("vrtcosim.experiments.sweep:worker_info", {"value": v, "sleep": 0.5}, cost=1.0)
             for v in range(8)]
    store = sw.CaseStore(tmp_path / "cases.jsonl")
    with sw.local_cluster(1) as cluster:

        def leave(info):  # after the first result, the only worker goes away for good
            if info["done"] == 1:
                cluster.scale(0)

        sw.HOOKS.append(leave)
        try:
            with pytest.raises(sw.SweepError) as e:
                sw.run_sweep(tasks, None, scheduler=cluster.scheduler_address, progress=False, store=store,
                             batch_cost=1.0)
        finally:
            sw.HOOKS.remove(leave)
    msg = str(e.value)
    assert "every worker of the Dask scheduler" in msg and "left mid-sweep" in msg
    assert f"of 8 cases finished, on disk in '{store.path}'" in msg
    assert len(sw.CaseStore(store.path).done) >= 1
