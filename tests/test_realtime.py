"""The wall-clock pacer (vrtcosim.engine.pacing.Pacer).

Timing tests on a shared 2-core machine: every bound below is loose enough for
a loaded machine (a preemption of a few ms is normal there) yet fails for the
mistakes that matter: sleeping "the rest of the step" (drift grows with the
work per step), ignoring rtf, not resynchronising under "skip".
"""
from __future__ import annotations

import gc
import os
import time
import warnings

import numpy as np
import pytest

from hil_timing import T
from vrtcosim.engine.pacing import Pacer, RealTimeOverrun

MS = 1_000_000


def upto(ideal: float, allowance: float, mistake: float) -> float:
    """The upper bound of a wall time: the ideal plus the allowance scaled by the machine, below ``mistake``."""
    return min(ideal + T.wall(allowance), mistake - 0.005)


def _run(p: Pacer, steps: int, h_ns: int = MS, work_s: float = 0.0, t0: int = 0, hook=None):
    p.start(t0)
    w0 = time.perf_counter()
    for k in range(steps):
        p.wait(t0 + k * h_ns)
        if hook:
            hook(k)
        if work_s:
            end = time.perf_counter() + work_s
            while time.perf_counter() < end:  # simulated step work (short)
                pass
    p.wait(t0 + steps * h_ns)
    wall = time.perf_counter() - w0
    p.stop()
    return wall


def test_targets_are_computed_from_the_start_no_drift():
    # 300 steps of 1 ms with 0.3 ms of work each: "sleep h after the work" would take
    # 300 * 1.3 ms = 0.39 s; pacing from the start takes 0.300 s (+ the final step's lateness)
    p = Pacer(gc_off=False)
    wall = _run(p, 300, work_s=3e-4, t0=5 * MS)
    assert 0.300 <= wall < upto(0.300, 0.070, mistake=0.390), wall
    s = p.summary()
    assert s["steps"] == 301
    assert s["loadavg"] is not None and len(s["loadavg"]) == 3


def test_lateness_record_matches_the_steps():
    p = Pacer(gc_off=False)
    _run(p, 50)
    assert p.lateness.shape == (51,)
    assert np.all(p.lateness >= 0.0)
    # on time (a target off by a step would make every step >= 1 ms late; a stall makes only some late)
    assert np.percentile(p.lateness, 10) < 1e-3


def test_rtf_scales_wall_time():
    p = Pacer(rtf=4.0, gc_off=False)
    wall = _run(p, 200, h_ns=MS)  # 0.2 s of simulation at 4x -> 0.05 s (rtf ignored: 0.2 s)
    assert 0.050 <= wall < upto(0.050, 0.070, mistake=0.200), wall
    p = Pacer(rtf=0.5, gc_off=False)
    wall = _run(p, 50, h_ns=MS)  # 0.05 s at 0.5x -> 0.1 s (rtf ignored: 0.05 s)
    assert 0.100 <= wall < 0.100 + T.wall(0.080), wall  # (rtf ignored: 0.05 s, below the bound)


def test_warn_policy_keeps_the_schedule_and_warns_once():
    p = Pacer(overrun_s=2e-3, overrun_policy="warn", gc_off=False)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        wall = _run(p, 100, hook=lambda k: time.sleep(0.030) if k in (20, 60) else None)
    msgs = [x for x in w if issubclass(x.category, RuntimeWarning) and "overrun" in str(x.message)]
    assert len(msgs) == 1
    assert p.overruns >= 2
    # the schedule is kept: 100 ms in total, the stalls are caught up afterwards (not kept: 160 ms)
    assert 0.100 <= wall < upto(0.100, 0.045, mistake=0.160), wall
    assert p.summary()["slip_s"] == 0.0


def test_skip_policy_resynchronises():
    p = Pacer(overrun_s=2e-3, overrun_policy="skip", gc_off=False)
    wall = _run(p, 100, hook=lambda k: time.sleep(0.015) if k == 30 else None)
    s = p.summary()
    assert s["overruns"] >= 1
    assert 0.013 <= s["slip_s"] < 0.015 + T.wall(0.045)  # the stall, plus what the machine adds
    # after the resync the next steps are on time again: a catch-up burst would make each of steps 31-40
    # 5-14 ms late; a stall of the machine makes only some of them late
    lat = p.lateness
    assert np.min(lat[31:41]) < 5e-4 and np.percentile(lat[35:], 10) < 5e-4
    assert wall >= 0.100 + 0.013  # the slip is not made up


def test_abort_policy_raises_a_clear_error():
    p = Pacer(overrun_s=2e-3, overrun_policy="abort", gc_off=False)
    with pytest.raises(RealTimeOverrun, match=r"started .* ms late \(limit 2\.000 ms, policy 'abort'\)"):
        try:
            _run(p, 50, hook=lambda k: time.sleep(0.01) if k == 10 else None)
        finally:
            p.stop()


def test_gc_is_off_in_the_loop_and_restored():
    assert gc.isenabled()
    p = Pacer(gc_off=True)
    seen = []
    _run(p, 5, hook=lambda k: seen.append(gc.isenabled()))
    assert seen and not any(seen)
    assert gc.isenabled()
    p.stop()  # idempotent
    assert gc.isenabled()


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="Linux only")
def test_cpu_pinning_and_restore():
    before = os.sched_getaffinity(0)
    cpu = min(before)
    p = Pacer(cpu=cpu, gc_off=False)
    seen = []
    _run(p, 3, hook=lambda k: seen.append(os.sched_getaffinity(0)))
    assert seen[0] == {cpu}
    assert os.sched_getaffinity(0) == before
    with pytest.raises(ValueError, match="cpu = 4096"):
        Pacer(cpu=4096)


@pytest.mark.parametrize("kw, msg", [
    (dict(rtf=0), "rtf"), (dict(rtf="x"), "rtf"), (dict(overrun_policy="later"), "overrun_policy"),
    (dict(spin_s=-1), "spin_s"), (dict(overrun_s=0), "overrun_s"), (dict(priority=1000), "priority"),
])
def test_bad_arguments(kw, msg):
    with pytest.raises(ValueError, match=msg):
        Pacer(**kw)


def test_misuse_is_reported():
    p = Pacer(gc_off=False)
    with pytest.raises(RuntimeError, match="before Pacer.start"):
        p.wait(0)
    p.start(0)
    with pytest.raises(RuntimeError, match="twice"):
        p.start(0)
    p.stop()
    assert "no steps" in Pacer().format_summary()


def test_format_summary_names_the_figures():
    p = Pacer(gc_off=False)
    _run(p, 10)
    line = p.format_summary()
    for word in ("lateness p50", "p99", "max", "overruns", "load average"):
        assert word in line


def test_one_stall_is_one_overrun_event():
    p = Pacer(overrun_s=2e-3, gc_off=False)
    _run(p, 60, hook=lambda k: time.sleep(0.008) if k in (10, 40) else None)
    s = p.summary()
    # each 8 ms stall makes ~6 consecutive late steps (catching up 1 ms per step) but one event
    assert 2 <= s["overrun_events"] and s["overruns"] >= 3 * s["overrun_events"] - 6
    assert s["overruns"] >= 10
    assert f"in {s['overrun_events']} stalls" in p.format_summary()
