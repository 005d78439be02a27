"""Processes that die together and hear signals: --isolate children and a master's long pacing sleep.

Real processes: a SIGKILLed ``run --isolate`` master and its children's exit; a SIGTERM during a
paced step of 10 s of wall time; extreme --rtf/--step refused naming the option.
"""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cli_util import rc_of

VRT = [sys.executable, "-m", "vrtcosim"]


def _children(pid: int):
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            out += [int(x) for x in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def _wait(cond, timeout, what):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if cond():
            return time.monotonic() - t0
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs /proc (Linux)")
def test_isolated_children_exit_when_their_master_is_killed(built_fmus, fmu_dir, tmp_path):
    csv = tmp_path / "r.csv"
    p = subprocess.Popen(VRT + ["run", "--isolate", "--fmu-dir", str(fmu_dir), "--stop", "100000", "--out", str(csv),
                                "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        _wait(lambda: len(_children(p.pid)) >= 4 and csv.exists() and csv.stat().st_size > 200, 60,
              "four unit processes and rows on disk")
        kids = _children(p.pid)
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=10)
        took = _wait(lambda: not any(_alive(k) for k in kids), 10, f"the unit processes {kids} to exit")
        # the caller's pipes close with them (before: each child held its siblings' pipe ends for ever)
        assert p.stdout.read() == b"" and took < 10
    finally:
        if p.poll() is None:
            p.kill()
        for k in _children(p.pid) if p.poll() is None else []:
            os.kill(k, signal.SIGKILL)


def test_a_signal_during_a_long_pacing_sleep_acts_within_a_slice(built_fmus, fmu_dir, tmp_path):
    from vrtcosim.engine.recording import read_sidecar

    csv = tmp_path / "r.csv"  # --step 0.2 at --rtf 0.02: every paced step waits 10 s of wall time
    p = subprocess.Popen(VRT + ["run", "--real-time", "--rtf", "0.02", "--step", "0.2", "--stop", "2",
                                "--fmu-dir", str(fmu_dir), "--out", str(csv), "--quiet"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait(lambda: (read_sidecar(csv) or {}).get("outcome") == "running", 60, "the run to start")
        time.sleep(2.0)  # inside the first step's sleep
        t0 = time.monotonic()
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=30)
        took = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 143 and "terminated by SIGTERM" in err, err
    assert took < 3.0, f"SIGTERM acted on after {took:.1f} s (the step's sleep is 10 s)"
    side = read_sidecar(csv)
    assert side["outcome"] == "terminated" and side["rows"] >= 1


@pytest.mark.parametrize("args, msg", [
    (["--rtf", "1e-9"], "--rtf 1e-09 is outside [1e-06, 1e+06]"),
    (["--rtf", "1e8"], "--rtf 100000000.0 is outside [1e-06, 1e+06]"),
    (["--rtf", "1e300"], "--rtf '1e300' must be a finite number > 0 and <= 1e+09"),
    (["--rtf", "1e-6", "--step", "0.2"], "--step 0.2 s at --rtf 1e-06 makes one paced step last 2e+05 s"),
])
def test_extreme_rtf_and_step_refused_naming_the_option(built_fmus, fmu_dir, tmp_path, capsys, args, msg):
    csv = tmp_path / "r.csv"
    rc, err = rc_of(capsys, "run", "--real-time", *args, "--fmu-dir", fmu_dir, "--stop", "1", "--out", csv)
    assert rc == 2 and msg in err, err
    assert not csv.exists() and not Path(str(csv) + ".json").exists()


@pytest.mark.parametrize("opt", [["--cpu", "0"], ["--priority", "10"], ["--rtf", "2"]])
def test_real_time_options_without_real_time_refused(built_fmus, fmu_dir, tmp_path, capsys, opt):
    csv = tmp_path / "r.csv"
    rc, err = rc_of(capsys, "run", *opt, "--fmu-dir", fmu_dir, "--stop", "0.1", "--out", csv)
    assert rc == 2 and f"{opt[0]} applies to --real-time runs only" in err, err
    assert not csv.exists()
