"""Wall-clock pacing for real-time (hardware-in-the-loop) runs.

More: docs/internals.md, section ``vrtcosim.engine.pacing``.
"""
from __future__ import annotations

import ctypes
import gc
import os
import time
import warnings
from typing import Any, Dict, Iterable, Optional, Union

import numpy as np

from vrtcosim.errors import VrtcosimError

POLICIES = ("warn", "skip", "abort")
#: a pacing sleep is cut into slices of at most this long; between two, ``Pacer.should_stop`` is asked,
#: so SIGINT/SIGTERM/SIGHUP act within one slice whatever the step and the real-time factor [s]
SLICE_S = 0.02
#: the real-time factors a run accepts, and the longest wall time one paced step may take [s]
RTF_RANGE = (1e-6, 1e6)
MAX_STEP_WALL_S = 3600.0


def check_pacing(rtf: float, step_s: Optional[float] = None, rtf_option: str = "--rtf",
                 step_option: str = "--step") -> None:
    """Refuse a real-time factor, or a step at that factor, that no paced run can mean (the option named)."""
    lo, hi = RTF_RANGE
    if not (isinstance(rtf, (int, float)) and lo <= rtf <= hi):
        raise ValueError(f"{rtf_option} {rtf!r} is outside [{lo:g}, {hi:g}] (a factor beyond that paces nothing "
                         f"or waits for ever)")
    if step_s is not None and step_s / rtf > MAX_STEP_WALL_S:
        raise ValueError(f"{step_option} {step_s:g} s at {rtf_option} {rtf:g} makes one paced step last "
                         f"{step_s / rtf:.3g} s of wall time, more than {MAX_STEP_WALL_S:g} s; "
                         f"use a shorter {step_option} or a larger {rtf_option}")
_clock = time.perf_counter_ns  # CLOCK_MONOTONIC on Linux, ns resolution


class RealTimeOverrun(VrtcosimError, RuntimeError):
    """A step started later than the overrun threshold under the "abort" policy."""


class Series:
    """A growable float64 record (amortised O(1) append, no per-step allocation)."""

    __slots__ = ("_a", "n")

    def __init__(self, capacity: int = 4096):
        self._a = np.empty(max(16, int(capacity)), dtype=np.float64)
        self.n = 0

    def append(self, x: float) -> None:
        if self.n == self._a.shape[0]:
            self._a = np.concatenate([self._a, np.empty_like(self._a)])
        self._a[self.n] = x
        self.n += 1

    def array(self) -> np.ndarray:
        return self._a[: self.n]

    def stats(self, scale: float = 1.0) -> Dict[str, Optional[float]]:
        a = self.array()
        if a.size == 0:
            return {"p50": None, "p99": None, "max": None, "mean": None}
        p50, p99 = np.percentile(a, [50.0, 99.0])
        return {"p50": float(p50) * scale, "p99": float(p99) * scale, "max": float(a.max()) * scale,
                "mean": float(a.mean()) * scale}


def _set_timer_slack(ns: int) -> Optional[int]:
    """Set this thread's timer slack; returns the previous value (None where unsupported)."""
    try:

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_TIMERSLACK, PR_GET_TIMERSLACK = 29, 30
        old = libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)
        if libc.prctl(PR_SET_TIMERSLACK, int(ns), 0, 0, 0) != 0:
            return None
        return int(old)
    except Exception:  # noqa: BLE001 - not Linux / no libc: plain sleep precision
        return None


def set_fifo_priority(priority: int):
    """Switch this process to SCHED_FIFO at ``priority``; returns (old policy, old priority).

    Needs CAP_SYS_NICE (root, or ``ulimit -r``); raises PermissionError with a clear message otherwise.
    Linux's RT throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % by default) keeps a runaway
    real-time process from locking up the machine.
    """
    old = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except PermissionError:
        raise PermissionError(f"real-time priority {priority} (SCHED_FIFO) not permitted: run as root, grant "
                              "CAP_SYS_NICE, or raise 'ulimit -r'; or run without a priority") from None
    return old


class Pacer:
    """Paces a fixed-step loop to the wall clock (see the module docstring)."""

    def __init__(self, rtf: float = 1.0, spin_s: float = 2e-4, overrun_policy: str = "warn",
                 overrun_s: float = 2e-3, gc_off: bool = True, cpu: Union[None, int, Iterable[int]] = None,
                 capacity: int = 65536, timer_slack_ns: Optional[int] = 1000, priority: Optional[int] = None):
        try:
            rtf = float(rtf)
        except (TypeError, ValueError):
            raise ValueError(f"real-time factor rtf = {rtf!r} must be a number > 0") from None
        if not (np.isfinite(rtf) and rtf > 0):
            raise ValueError(f"real-time factor rtf = {rtf!r} must be a finite number > 0")
        check_pacing(rtf, rtf_option="real-time factor rtf =")
        if not (np.isfinite(spin_s) and spin_s >= 0):
            raise ValueError(f"spin_s = {spin_s!r} must be >= 0")
        if overrun_policy not in POLICIES:
            raise ValueError(f"overrun_policy = {overrun_policy!r} must be one of {', '.join(POLICIES)}")
        if not (np.isfinite(overrun_s) and overrun_s > 0):
            raise ValueError(f"overrun_s = {overrun_s!r} must be > 0")
        if cpu is not None:
            cpus = {int(cpu)} if isinstance(cpu, (int, np.integer)) else {int(c) for c in cpu}
            if not hasattr(os, "sched_setaffinity"):
                raise ValueError("cpu pinning (cpu=...) needs os.sched_setaffinity (Linux)")
            avail = os.sched_getaffinity(0)
            bad = cpus - avail
            if bad or not cpus:
                raise ValueError(f"cpu = {cpu!r}: not among the CPUs this process may use {sorted(avail)}")
            self.cpus = cpus
        else:
            self.cpus = None
        if priority is not None:
            if not hasattr(os, "sched_setscheduler"):
                raise ValueError("priority=... (SCHED_FIFO) needs os.sched_setscheduler (Linux)")
            lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
            if not (lo <= int(priority) <= hi):
                raise ValueError(f"priority = {priority!r} must be a SCHED_FIFO priority in [{lo}, {hi}]")
        self.priority = None if priority is None else int(priority)
        self._old_sched = None
        self.rtf = rtf
        self.spin_ns = int(round(spin_s * 1e9))
        self.policy = overrun_policy
        self.overrun_s = float(overrun_s)
        self._overrun_ns = int(round(overrun_s * 1e9))
        self.gc_off = bool(gc_off)
        self.timer_slack_ns = timer_slack_ns
        self._lateness = Series(capacity)
        self.overruns = 0
        self.overrun_events = 0  # distinct stalls: runs of consecutive overrun steps
        self._prev_overrun = False
        self.slip_ns = 0
        self._origin = None  # wall ns of t0
        self._t0 = 0
        self._started = False
        self._gc_was_enabled = None
        self._old_affinity = None
        self._old_slack = None
        self._warned = False
        self._wall_start = None
        self._wall_stop = None
        self._loadavg = None
        #: asked between sleep slices; True ends the wait at once (the run's signal flag)
        self.should_stop = lambda: False
        self.woken = 0  # waits ended early by should_stop

    # ------------------------------------------------------------ lifecycle
    def start(self, t0_ns: int = 0) -> None:
        """Record the wall-clock origin for simulation time ``t0_ns`` (call right before the first step)."""
        if self._started:
            raise RuntimeError("Pacer.start() called twice (make a new Pacer per run)")
        self._started = True
        if self.cpus is not None:
            self._old_affinity = os.sched_getaffinity(0)
            os.sched_setaffinity(0, self.cpus)
        if self.timer_slack_ns is not None:
            self._old_slack = _set_timer_slack(self.timer_slack_ns)
        if self.priority is not None:
            self._old_sched = set_fifo_priority(self.priority)
        if self.gc_off:
            self._gc_was_enabled = gc.isenabled()
            gc.collect()
            gc.freeze()
            gc.disable()
        self._t0 = int(t0_ns)
        self._origin = _clock()
        self._wall_start = self._origin

    def stop(self) -> None:
        """Undo what start() changed (GC, affinity, timer slack).  Safe to call more than once."""
        if not self._started or self._wall_stop is not None:
            return
        self._wall_stop = _clock()
        if self.gc_off and self._gc_was_enabled is not None:
            gc.unfreeze()
            if self._gc_was_enabled:
                gc.enable()
        if self._old_affinity is not None:
            try:
                os.sched_setaffinity(0, self._old_affinity)
            except OSError:
                pass
        if self._old_slack is not None:
            _set_timer_slack(self._old_slack)
        if self._old_sched is not None:
            try:
                os.sched_setscheduler(0, self._old_sched[0], os.sched_param(self._old_sched[1]))
            except OSError:
                pass
        try:
            self._loadavg = os.getloadavg()
        except OSError:
            self._loadavg = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        return False

    # ------------------------------------------------------------- pacing
    def target_ns(self, t_sim_ns: int) -> int:
        """Wall-clock time [perf_counter ns] at which simulation time ``t_sim_ns`` is due."""
        d = int(t_sim_ns) - self._t0
        if self.rtf == 1.0:
            return self._origin + d
        return self._origin + int(round(d / self.rtf))

    def wait(self, t_sim_ns: int) -> float:
        """Block until simulation time ``t_sim_ns`` is due; return its lateness [s] (see module doc)."""
        if self._origin is None:
            raise RuntimeError("Pacer.wait() before Pacer.start()")
        target = self.target_ns(t_sim_ns)
        now = _clock()
        rem = target - now
        if rem > 0:
            slice_ns = int(SLICE_S * 1e9)
            while target - now - self.spin_ns > 0:  # sliced: a signal's flag is seen within one slice
                if self.should_stop():
                    self.woken += 1
                    return 0.0
                time.sleep(min(target - now - self.spin_ns, slice_ns) * 1e-9)
                now = _clock()
            while now < target:
                now = _clock()
        late = now - target
        self._lateness.append(late * 1e-9)
        if late > self._overrun_ns:
            if not self._prev_overrun:
                self.overrun_events += 1
            self._prev_overrun = True
            self._overrun(t_sim_ns, late)
        else:
            self._prev_overrun = False
        return late * 1e-9

    def _overrun(self, t_sim_ns: int, late_ns: int) -> None:
        self.overruns += 1
        if self.policy == "abort":
            raise RealTimeOverrun(
                f"real-time overrun: step {self._lateness.n - 1} (t={(t_sim_ns) * 1e-9:.6f} s) started "
                f"{late_ns * 1e-6:.3f} ms late (limit {self.overrun_s * 1e3:.3f} ms, policy 'abort')")
        if self.policy == "skip":
            self._origin += late_ns  # resync: restart the schedule from now
            self.slip_ns += late_ns
        elif not self._warned:
            self._warned = True
            warnings.warn(f"real-time overrun: t={t_sim_ns * 1e-9:.6f} s started {late_ns * 1e-6:.3f} ms late "
                          f"(limit {self.overrun_s * 1e3:.3f} ms); further overruns are counted in the summary",
                          RuntimeWarning, stacklevel=3)

    # ------------------------------------------------------------ results
    @property
    def lateness(self) -> np.ndarray:
        """Per-step lateness [s], in step order."""
        return self._lateness.array()

    @property
    def steps(self) -> int:
        return self._lateness.n

    def summary(self) -> Dict[str, Any]:
        """p50/p99/max lateness [s], overruns, steps, slip, wall time and os.getloadavg() at the end."""
        st = self._lateness.stats()
        if self._loadavg is None:
            try:
                load = os.getloadavg()
            except OSError:
                load = None
        else:
            load = self._loadavg
        end = self._wall_stop if self._wall_stop is not None else _clock()
        return {
            "steps": self.steps,
            "rtf": self.rtf,
            "lateness_p50_s": st["p50"],
            "lateness_p99_s": st["p99"],
            "lateness_max_s": st["max"],
            "lateness_mean_s": st["mean"],
            "overruns": self.overruns,
            "overrun_events": self.overrun_events,
            "overrun_threshold_s": self.overrun_s,
            "overrun_policy": self.policy,
            "slip_s": self.slip_ns * 1e-9,
            "spin_s": self.spin_ns * 1e-9,
            "gc_off": self.gc_off,
            "cpu": sorted(self.cpus) if self.cpus is not None else None,
            "priority": self.priority,
            "wall_s": (end - self._wall_start) * 1e-9 if self._wall_start is not None else 0.0,
            "loadavg": list(load) if load is not None else None,
        }

    def format_summary(self) -> str:
        """One line for the user."""
        s = self.summary()
        if not s["steps"]:
            return "real time: no steps"
        la = s["loadavg"]
        load = f", load average {la[0]:.2f} {la[1]:.2f} {la[2]:.2f}" if la else ""
        slip = f", slip {s['slip_s'] * 1e3:.1f} ms" if s["slip_s"] else ""
        return (f"real time (rtf {s['rtf']:g}): {s['steps']} steps, lateness p50 {s['lateness_p50_s'] * 1e3:.3f} ms, "
                f"p99 {s['lateness_p99_s'] * 1e3:.3f} ms, max {s['lateness_max_s'] * 1e3:.3f} ms, "
                f"{s['overruns']} overruns > {s['overrun_threshold_s'] * 1e3:g} ms in {s['overrun_events']} stalls "
                f"({s['overrun_policy']}){slip}{load}")


__all__ = ["Pacer", "RealTimeOverrun", "Series", "POLICIES"]
