"""The rig emulator's serving loop: frames in, measurements out on time, the watchdog, the drain at the end.

A mixin of :class:`vrtcosim.hil.rig.RigServer` (the rig's behaviour: docs/hil.md, "The rig emulator").
"""
from __future__ import annotations

import time
from typing import Dict, Optional

from vrtcosim.hil.transport import LinkError

_clock = time.perf_counter_ns


class RigLoop:
    """:meth:`serve` until stopped, and :meth:`_drain` what is due when it ends."""

    def serve(self, max_s: Optional[float] = None) -> Dict[str, int]:
        t_end = None if max_s is None else _clock() + int(max_s * 1e9)
        last_rx = _clock()
        try:
            while self._running:
                now = _clock()
                timeout = 200_000_000
                if self._pending:
                    timeout = min(timeout, self._pending[0][0] - now)
                s = self.session
                if s is not None and s.armed and not (s.tripped or s.safe):
                    timeout = min(timeout, s.last_cmd_wall + self.watchdog_ns - now + 1000)
                if t_end is not None:
                    if now >= t_end:
                        break
                    timeout = min(timeout, t_end - now)
                timeout = max(0, timeout) * 1e-9
                if self._link is None:  # TCP: wait for a client
                    self._link = self._server.accept(timeout)
                    if self._link is not None:
                        self.log(f"client connected on {self._server.url}")
                    continue
                try:
                    fr = self._link.recv(timeout)
                except LinkError as e:
                    self.log(f"link closed ({e})")
                    if self.session is not None:
                        self.session.applied = list(self.session.cmap.safe_values)
                        self.session = None
                    if self._server is not None:
                        self._link.close()
                        self._link = None
                        continue
                    break
                now = _clock()
                self._flush(now)
                if fr is not None:
                    last_rx = now
                    try:
                        self._handle(fr, now)
                    except Exception as e:  # noqa: BLE001 - one peer's frame never ends the rig: ERROR, keep serving
                        self.stats["errors"] = self.stats.get("errors", 0) + 1
                        self._answer_failure(fr, e)
                self.stats["garbage"] = int(getattr(self._link, "corrupted", 0) or 0)
                self._check_watchdog(_clock())
                if self.idle_exit_ns and _clock() - last_rx > self.idle_exit_ns:
                    self.log(f"no frame for {self.idle_exit_ns * 1e-9:g} s: exiting")
                    break
            self._drain()
        finally:
            self.close()
        return self.stats

    def _drain(self):
        """On stop: answer the frames that have already arrived (a SAFE/STOP in flight is not lost)."""
        if self._link is None:
            return
        try:
            for _ in range(1000):
                fr = self._link.recv(0.0)
                if fr is None:
                    break
                self._handle(fr, _clock())
            self._flush(1 << 62)
        except LinkError:
            pass
