"""Timing bounds of the HIL and real-time tests, sized from a round trip measured at the test session's start.

A loaded CI machine (one busy process per core beside the tests) deschedules an ordinary process for
milliseconds to tens of milliseconds; a test whose watchdog, hold or wall-time bound is fixed for an
idle machine then fails for the machine, not for the code.  So the bounds that are about *time* (not
what a test checks) derive from what this session measures first: the round trip of a datagram to a
child process echoing it on loopback UDP, ``PROBES`` times ``GAP_S`` apart -- the path a rig's answer
takes, scheduling of both processes included.  Each bound has a floor: the value the test was written
with, which an idle machine keeps.

    from hil_timing import T   # measured at the session's start, again every REFRESH_S (hil_timing fixture)
    T.watchdog(0.2)        # a rig watchdog that the machine's stalls do not trip: max(0.2, 10 x stall)
    T.hold(20, step_s)     # steps of hold that ride out a stall: max(20, 3 x stall / step)
    T.wall(0.07)           # an allowance for wall time: max(0.07, 0.07 + 2 x stall)
"""
from __future__ import annotations

import math
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import List

#: probes and their spacing: 200 datagrams over ~0.25 s, long enough to meet a scheduling stall
PROBES = 200
GAP_S = 0.001
#: a probe unanswered within this counts as this long
PROBE_TIMEOUT_S = 1.0
#: the most any bound is scaled by a stall (a machine slower than this fails the tests, as it should)
STALL_CAP_S = 0.5
#: a measurement older than this is taken again [s] (about 0.25 s each)
REFRESH_S = 30.0

_ECHO = (
    "import socket, sys\n"
    "s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)\n"
    "s.bind(('127.0.0.1', 0))\n"
    "print(s.getsockname()[1], flush=True)\n"
    "while True:\n"
    "    d, a = s.recvfrom(2048)\n"
    "    if d == b'end':\n"
    "        break\n"
    "    s.sendto(d, a)\n"
)


def measure_round_trips(probes: int = PROBES, gap_s: float = GAP_S) -> List[float]:
    """Round trips [s] of ``probes`` datagrams to a child process that echoes them (loopback UDP)."""
    child = subprocess.Popen([sys.executable, "-c", _ECHO], stdout=subprocess.PIPE, text=True)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        port = int(child.stdout.readline())
        addr = ("127.0.0.1", port)
        s.settimeout(PROBE_TIMEOUT_S)
        rtts = []
        for i in range(probes):
            payload = i.to_bytes(4, "little")
            t0 = time.perf_counter()
            s.sendto(payload, addr)
            while True:
                try:
                    d = s.recv(64)
                except socket.timeout:
                    rtts.append(PROBE_TIMEOUT_S)
                    break
                if d == payload:  # (a late echo of an earlier probe is not this one's)
                    rtts.append(time.perf_counter() - t0)
                    break
            time.sleep(gap_s)
        s.sendto(b"end", addr)
        return rtts
    finally:
        s.close()
        try:
            child.wait(5)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait(5)


@dataclass(frozen=True)
class Timing:
    """The session's measured round trips and the bounds derived from them (each with its floor)."""

    p50: float
    p99: float
    max: float

    @property
    def stall(self) -> float:
        """The longest round trip seen [s] (capped at STALL_CAP_S): how long this machine keeps a process waiting."""
        return min(self.max, STALL_CAP_S)

    def watchdog(self, floor_s: float) -> float:
        """A rig watchdog [s] that the machine's stalls do not trip: ten stalls, at least ``floor_s``."""
        return max(floor_s, 10.0 * self.stall)

    def hold(self, floor_steps: int, step_wall_s: float) -> int:
        """Steps of hold that ride out three stalls at a step of ``step_wall_s``, at least ``floor_steps``."""
        return max(int(floor_steps), math.ceil(3.0 * self.stall / step_wall_s))

    def wall(self, allowance_s: float) -> float:
        """An allowance for wall time [s] beyond the ideal: ``allowance_s`` plus two stalls."""
        return allowance_s + 2.0 * self.stall

    def __str__(self) -> str:
        return (f"loopback round trip to another process: p50 {self.p50 * 1e3:.3g} ms, p99 {self.p99 * 1e3:.3g} "
                f"ms, max {self.max * 1e3:.3g} ms ({PROBES} probes)")


_last: List = []  # [(Timing, when measured [time.monotonic()])]


def timing() -> Timing:
    """Measured at the session's start (the ``hil_timing`` fixture, or first use), again when the last
    measurement is older than REFRESH_S: a machine whose load rises mid-session is measured anew."""
    if not _last or time.monotonic() - _last[0][1] > REFRESH_S:
        r = sorted(measure_round_trips())
        t = Timing(p50=r[len(r) // 2], p99=r[min(len(r) - 1, math.ceil(0.99 * len(r)) - 1)], max=r[-1])
        _last[:] = [(t, time.monotonic())]
    return _last[0][0]


class _Live:
    """``T.watchdog(0.2)`` etc. on the session's current measurement (see :func:`timing`)."""

    def __getattr__(self, name):
        return getattr(timing(), name)

    def __str__(self) -> str:
        return str(timing())


#: the bounds on the current measurement: ``from hil_timing import T``
T = _Live()
