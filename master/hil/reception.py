"""What a hardware unit does with the frames the rig sends during a run: measurements on time, late
ones used at the next step, the hold budget, the rig's ERRORs and watchdog reports.

A mixin of :class:`vrtcosim.hil.unit.HardwareUnit` (the behaviour: docs/hil.md, "Faults and what the
master does" and "Under contention").
"""
from __future__ import annotations

import math
from typing import Optional

from vrtcosim.hil.handshake import error_text
from vrtcosim.hil.protocol import ERROR, FLAG_WATCHDOG, MEASUREMENT, ProtocolError, seq_ahead
from vrtcosim.units.api import NS

#: the wall time the default ``hold`` bridges [s]: an ordinary (not real-time) process on a loaded
#: machine is descheduled for tens of milliseconds now and then; 50 ms rides that out and stays under
#: the rig emulator's default 0.1 s watchdog, so a dead rig is still reported within 50 ms of wall time
HOLD_WALL_S = 0.05
#: the default ``hold`` never bridges fewer steps than this
HOLD_MIN_STEPS = 10
#: how many missed COMMANDs a late answer is still matched with (older ones are counted, not used)
LATE_MEMORY = 4096


def default_hold(step_wall_s: float) -> int:
    """Steps bridged by default at a step of ``step_wall_s`` of wall time: HOLD_WALL_S, at least HOLD_MIN_STEPS."""
    if not (step_wall_s > 0 and math.isfinite(step_wall_s)):
        return HOLD_MIN_STEPS
    return max(HOLD_MIN_STEPS, math.ceil(HOLD_WALL_S / step_wall_s - 1e-9))


class Reception:
    """Measurements in: the one on time, the late ones (used when newer than what is held), the hold budget."""

    def _init_reception(self) -> None:
        self._misses = 0  # steps since the step whose measurement is held (0: this step's arrived on time)
        self._late_in_gap = 0  # late answers used since the last one on time
        self._newest: Optional[int] = None  # seq of the newest measurement applied
        self._missed_at: dict = {}  # seq of a COMMAND not answered by its deadline -> its send time [ns]
        self._staleness_max = 0

    def _values_of(self, fr, t_ns: int):
        """The frame's values, range-checked (a bad reading raises), or None if malformed."""
        try:
            vals = fr.values()
        except ProtocolError:
            vals = None
        if vals is None or len(vals) != self._n_out:
            self.stats["malformed"] += 1
            return None
        self._check_range(vals, t_ns)
        return vals

    def _apply(self, fr, vals, t_ns: int) -> None:
        self._out_vals = vals.tolist()
        self._newest = fr.seq
        self._last_good_t = t_ns / NS
        if fr.flags & FLAG_WATCHDOG:
            self._watchdog(t_ns)

    def _on_time(self, fr, seq: int, t_ns: int, rtt_s: float) -> bool:
        vals = self._values_of(fr, t_ns)
        if vals is None:
            return False
        self.stats["received"] += 1
        self._rtt.append(rtt_s)
        self._apply(fr, vals, t_ns)
        self._misses = 0
        self._late_in_gap = 0
        return True

    def _late(self, fr, seq: int, t_ns: int, now_ns: int) -> None:
        """An answer to an earlier COMMAND, after its deadline: counted; used if newer than the value held."""
        sent = self._missed_at.pop(fr.seq)
        self.stats["late"] += 1
        self._rtt.append((now_ns - sent) * 1e-9)
        if self._newest is not None and seq_ahead(fr.seq, self._newest) <= 0:  # overtaken by a newer one
            if fr.flags & FLAG_WATCHDOG:
                self._watchdog(t_ns)
            return
        vals = self._values_of(fr, t_ns)
        if vals is None:
            return
        self.stats["late_used"] += 1
        self._late_in_gap += 1
        self._apply(fr, vals, t_ns)

    def _missed(self, seq: int, sent_ns: int, t_ns: int, dl: float) -> None:
        """This step's answer did not come by the deadline: hold, or end the run once the hold is spent."""
        st = self.stats
        st["missed"] += 1
        self._missed_at[seq] = sent_ns
        if len(self._missed_at) > LATE_MEMORY:
            self._missed_at = {q: s for q, s in self._missed_at.items() if seq_ahead(q, seq) > -LATE_MEMORY // 4}
        # the steps since the step whose measurement is held (a late one used resets it to its age)
        self._misses = seq_ahead(seq, self._newest) if self._late_in_gap else self._misses + 1
        self._staleness_max = max(self._staleness_max, self._misses)
        if self._misses <= self.hold:
            return
        self.safe_state()
        last = (f"last valid measurement at t={self._last_good_t:.6g} s" if self._last_good_t is not None
                else "no valid measurement since the start")
        what = (f"no valid measurement from the rig for {self._misses} consecutive steps" if not self._late_in_gap
                else f"the rig's newest measurement is {self._misses} steps old ({self._late_in_gap} late answers "
                     f"used since the last one on time: the rig answers, but later than the steps go; this machine "
                     f"does not give the master and the rig the CPU this step rate needs: a longer --step, "
                     f"--priority, or a quieter machine)")
        raise self._err("step", t_ns,
                        f"{what} (deadline {dl * 1e3:.3g} ms, hold_steps={self.hold}; {last}; "
                        f"{st['corrupted'] + self._link_corrupted()} corrupted frames so far); "
                        "safe-state command sent")

    def _check_range(self, vals, t_ns: int) -> None:
        """A non-finite or out-of-range reading: safe state, UnitError naming the hardware channel."""
        for c, r, v in zip(self.channels.outputs, self._ranges, vals):
            bad = not math.isfinite(v) or (r is not None and not (r[0] <= v <= r[1]))
            if bad:
                self.safe_state()
                where = f"outside its range [{r[0]:g}, {r[1]:g}]" if r is not None else "not finite"
                unit = f" {c.unit}" if c.unit else ""
                raise self._err("step", t_ns, f"hardware channel '{c.name}' measured {float(v)!r}{unit}, {where}: "
                                              f"a sensor or rig fault; safe-state command sent")

    def _other_frame(self, fr, seq: int, t_ns: int, now_ns: int) -> None:
        if fr.type == MEASUREMENT:
            if fr.seq in self._missed_at:
                self._late(fr, seq, t_ns, now_ns)
                return
            if seq_ahead(fr.seq, seq) < 0:
                self.stats["duplicate"] += 1  # answered already (or a repeat): not a late one
            else:
                self.stats["unexpected"] += 1
            if fr.flags & FLAG_WATCHDOG:
                self._watchdog(t_ns)
        elif fr.type == ERROR:
            self.safe_state()
            raise self._err("step", t_ns, f"the rig reported an error: {error_text(fr)}")
        else:
            self.stats["unexpected"] += 1

    def _watchdog(self, t_ns: int) -> None:
        self.watchdog_tripped = True
        wd = self._rig.get("watchdog_s")
        within = f" within {wd:g} s" if isinstance(wd, (int, float)) else ""
        self.safe_state()
        raise self._err("step", t_ns, f"the rig's watchdog tripped (no valid COMMAND reached it{within}); "
                                      "the rig is in its safe state")
