"""The HELLO handshake of a hardware unit: the session's opening, its round trip and the deadline margin.

A mixin of :class:`vrtcosim.hil.unit.HardwareUnit` (the wire format: docs/hil.md, "The wire protocol").
"""
from __future__ import annotations

import math
import secrets
import time
import warnings
from typing import List, Optional

from vrtcosim import __version__
from vrtcosim.hil.protocol import (
    ERROR,
    HELLO,
    HELLO_ACK,
    VERSION,
    ChannelMap,
    ProtocolError,
    ValuesCodec,
    encode,
    json_frame,
)
from vrtcosim.hil.transport import LinkError

_clock = time.perf_counter_ns
#: the round-trip probes after the HELLO_ACK: their spacing [s] and how long one may wait [s]
PROBE_GAP_S = 0.001
PROBE_TIMEOUT_S = 0.2


def error_text(fr) -> str:
    """An ERROR frame's message (the rig's text: control characters escaped, at most 500 characters)."""
    try:
        d = fr.json()
    except ProtocolError:
        return "(unreadable ERROR frame)"
    text = str(d.get("message", d) if isinstance(d, dict) else d)[:500]
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class HelloHandshake:
    """HELLO, HELLO_ACK, the round-trip measurement and the margin check of a :class:`HardwareUnit`."""

    def _hello(self, start_ns: int, stop_ns: Optional[int]) -> None:
        self._session = secrets.randbelow((1 << 31) - 1) + 1
        hello = {"protocol": VERSION, "master": f"vrtcosim {__version__}", "unit": self.name,
                 "channels": self.channels.to_dict(), "parameters": self._params,
                 "start_ns": int(start_ns), "stop_ns": None if stop_ns is None else int(stop_ns), "rtf": self.rtf}
        try:
            data = encode(json_frame(HELLO, hello, seq=self._session, clock_ns=_clock(), token=self._token),
                          key=self.key)
        except (ValueError, ProtocolError) as e:
            raise self._err("setup (HELLO)", start_ns, f"cannot encode the HELLO: {e}") from None
        t_end = time.perf_counter() + self.hello_timeout_s
        resend = min(0.25, self.hello_timeout_s / 4)
        unauthenticated = None
        try:
            while True:
                now = time.perf_counter()
                if now >= t_end:
                    seen = (f" (an ERROR without a valid tag said: {unauthenticated})" if unauthenticated else "")
                    raise self._err("setup (HELLO)", start_ns,
                                    f"no answer from the rig at {self.url} within {self.hello_timeout_s:g} s{seen} "
                                    "(is the rig, or `vrtcosim rig`, running and listening there? A rig that "
                                    f"speaks another protocol version than {VERSION} drops our frames unanswered)")
                self._send(data)
                wait_end = min(t_end, now + resend)
                while True:
                    rem = wait_end - time.perf_counter()
                    if rem <= 0:
                        break
                    fr = self._link.recv(rem)
                    if fr is None:
                        break
                    if fr.version != VERSION:
                        raise self._err("setup (HELLO)", start_ns,
                                        f"the rig at {self.url} speaks protocol version {fr.version}; this master "
                                        f"speaks version {VERSION} (update the rig's firmware: docs/hil.md)")
                    if fr.type == ERROR:
                        if not fr.verify(self.key):  # with a key, an unauthenticated ERROR ends nothing
                            self.stats["rejected"] += 1
                            unauthenticated = error_text(fr)
                            continue
                        raise self._err("setup (HELLO)", start_ns, f"the rig refused the session: {error_text(fr)}")
                    if fr.type != HELLO_ACK or fr.seq != self._session:
                        continue  # a stale frame of an earlier session
                    if not fr.verify(self.key):
                        self.stats["rejected"] += 1
                        continue
                    self._accept_ack(fr, start_ns)
                    self._hello_rtt = self._measure_rtt(data)
                    return
        except LinkError as e:
            raise self._err("setup (HELLO)", start_ns, str(e)) from None

    def _measure_rtt(self, hello: bytes) -> List[float]:
        """Round trips [s] of the HELLO sent again RTT_PROBES times, PROBE_GAP_S apart (a rig answers a repeat
        with the same HELLO_ACK, state kept): long enough to see the machine's scheduling stalls, not only
        its best case.  A probe unanswered within PROBE_TIMEOUT_S counts as that long."""
        rtts: List[float] = []
        link = self._link
        for i in range(self.RTT_PROBES):
            if i:
                time.sleep(PROBE_GAP_S)
            t0 = time.perf_counter()
            link.send(hello)
            end = t0 + PROBE_TIMEOUT_S
            while True:
                rem = end - time.perf_counter()
                fr = link.recv(rem) if rem > 0 else None
                if fr is None:
                    if not rtts:
                        return rtts  # a rig that does not answer repeats: nothing measured, nothing refused
                    rtts.append(PROBE_TIMEOUT_S)
                    break
                if (fr.type == HELLO_ACK and fr.seq == self._session and fr.token == self._token
                        and fr.verify(self.key)):
                    rtts.append(time.perf_counter() - t0)
                    break
        return rtts

    def _check_margin(self, t_ns: int, dl: float, step_wall_s: float, hold: int) -> None:
        """Before the first COMMAND, from the round trips probed at the HELLO: a deadline shorter than every one
        of them cannot be met, and a stall longer than the hold's wall time would end the run (both refused,
        saying what to change); a p99 leaving less than half the deadline as margin is warned."""
        rtts = sorted(getattr(self, "_hello_rtt", None) or [])
        if not rtts:
            return
        best, worst = rtts[0], rtts[-1]
        p99 = rtts[min(len(rtts) - 1, math.ceil(0.99 * len(rtts)) - 1)]
        n = len(rtts)
        if best >= dl:  # even the fastest of the probes: not a passing stall
            raise self._err("step", t_ns, f"the rig's round trip is {best * 1e3:.3g} ms (the fastest of {n} "
                                          f"at the HELLO), no shorter than the deadline {dl * 1e3:.3g} ms: every "
                                          f"step would miss it. Use a longer --step, a longer deadline "
                                          f"(?deadline= in the rig URL) or --priority; nothing was sent to the rig")
        # the wall time after which a silent rig ends the run: hold + 1 steps, each missed one lasting its
        # wall time or, if longer, the deadline waited out
        per_miss = max(step_wall_s, dl)
        if worst > (hold + 1) * per_miss:
            raise self._err("step", t_ns, f"the rig's round trip reached {worst * 1e3:.3g} ms among {n} probes at "
                                          f"the HELLO (median {rtts[n // 2] * 1e3:.3g} ms): this machine stalls "
                                          f"longer than the hold bridges ({hold} steps of {per_miss * 1e3:.3g} ms"
                                          f"), and such a stall mid-run would end it. Use a longer --step, a "
                                          f"longer hold (?hold= in the rig URL), --priority, or a quieter machine; "
                                          f"nothing was sent to the rig")
        if p99 > 0.5 * dl:
            warnings.warn(f"unit '{self.name}': the rig's round trip ({p99 * 1e3:.3g} ms, p99 of {n} at the HELLO) "
                          f"leaves less than half the deadline ({dl * 1e3:.3g} ms) as margin: expect late answers "
                          f"(used one step later, within the hold) under load (a longer --step, ?deadline= or "
                          f"--priority helps)", RuntimeWarning, stacklevel=2)

    def _accept_ack(self, fr, start_ns) -> None:
        try:
            ack = fr.json()
            if not isinstance(ack, dict):
                raise ProtocolError("its payload is not a JSON object")
            if ack.get("protocol") != VERSION:
                raise ProtocolError(f"it claims protocol version {ack.get('protocol')!r}; this master speaks "
                                    f"version {VERSION}")
            if not fr.token:
                raise ProtocolError("it carries no session token")
            theirs = ChannelMap.from_dict(ack.get("channels"))
            self.channels.check_against(theirs)
            initial = ack.get("initial")
            if initial is not None:
                if len(initial) != self._n_out:
                    raise ProtocolError(f"HELLO_ACK has {len(initial)} initial values for {self._n_out} outputs")
                vals = [float(x) for x in initial]
                for c, r, v in zip(self.channels.outputs, self._ranges, vals):  # as every MEASUREMENT is
                    if not math.isfinite(v) or (r is not None and not r[0] <= v <= r[1]):
                        where = f"outside its range [{r[0]:g}, {r[1]:g}]" if r is not None else "not finite"
                        raise ProtocolError(f"its initial value of hardware channel '{c.name}' is {v!r}"
                                            f"{' ' + c.unit if c.unit else ''}, {where}: a sensor or rig fault")
                self._out_vals = vals
        except (ProtocolError, TypeError, ValueError, AttributeError) as e:
            raise self._err("setup (HELLO)", start_ns, f"the rig's HELLO_ACK does not match: {e}") from None
        self._rig = {k: v for k, v in ack.items() if k not in ("channels", "initial")}
        self._token = fr.token
        self._codec = ValuesCodec(len(self.channels.inputs), self.channels.fmt, token=self._token, key=self.key)
