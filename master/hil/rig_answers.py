"""The rig emulator's answers to what it refuses: an ERROR with the reason to the frame's sender, the
refusal counted and logged (at most one line a second), and the session check of every frame.

A mixin of :class:`vrtcosim.hil.rig.RigServer` (the rules: docs/hil.md, "The rig emulator" and
"Sessions").
"""
from __future__ import annotations

import time
from typing import Optional

from vrtcosim.hil.protocol import COMMAND, ERROR, HELLO, SAFE, STOP, VERSION, encode, json_frame, seq_ahead
from vrtcosim.hil.transport import LinkError

_clock = time.perf_counter_ns
#: consecutive session COMMANDs beyond the window after which the rig takes up their sequence
RESYNC_FRAMES = 3
#: refused COMMANDs answered per second to senders other than the session's peer (beyond: counted, silent),
#: so that forged source addresses cannot turn the rig into a reflector
FOREIGN_ANSWERS_PER_S = 50


class RigAnswers:
    """ERROR answers, refusals and the session check of :class:`~vrtcosim.hil.rig.RigServer`."""

    def _error(self, msg: str, seq: int = 0, peer=None, version: int = VERSION, token: int = 0, log: bool = True):
        if log:
            self.log(f"error sent to {peer or 'the master'}: {msg}")
        data = encode(json_frame(ERROR, {"message": msg}, seq=seq, clock_ns=_clock(), token=token),
                      key=self.key if version == VERSION else None, version=version)
        self._send_to(data, peer)

    def _answer_failure(self, fr, e: BaseException) -> None:
        """A frame whose handling failed: ERROR to its sender, the frame's token echoed."""
        peer = getattr(self._link, "last_addr", None)
        token = int(getattr(fr, "token", 0) or 0)  # echoed: the sender, whoever it is, can tell it is its own
        what = {HELLO: "HELLO", COMMAND: "COMMAND", SAFE: "SAFE", STOP: "STOP"}.get(getattr(fr, "type", None), "frame")
        try:
            self._error(f"{what} refused: {type(e).__name__}: {str(e)[:200]}", getattr(fr, "seq", 0), peer,
                        token=token)
        except Exception as e2:  # noqa: BLE001 - the answer itself failed: logged, the loop goes on
            self.log(f"could not answer a failed {what}: {e2}")

    def _send_to(self, data: bytes, peer):
        """Send to ``peer`` (UDP) without making it the link's peer; the stream's other end otherwise."""
        if peer is not None and hasattr(self._link, "send_to"):
            try:
                self._link.send_to(data, peer)
                self.stats["sent"] += 1
            except LinkError as e:
                self.log(f"send to {peer} failed: {e}")
        else:
            self._send_now(data)

    def _reject(self, reason: str, fr, peer, detail: str = ""):
        """Count a refused frame; log it (at most one line per second, then how many were not logged)."""
        self.stats["rejected"][reason] += 1
        self.stats["rejected_in"] += 1
        now = _clock()
        if now - self._reject_log >= 1_000_000_000:
            more = f" ({self._reject_quiet} more refused since the last report)" if self._reject_quiet else ""
            self.log(f"refused {fr.type_name} seq {fr.seq} from {peer or 'the link'}: {reason}"
                     f"{': ' + detail if detail else ''}{more}", always=True)
            self._reject_log, self._reject_quiet = now, 0
        else:
            self._reject_quiet += 1

    def _authentic(self, s, fr, peer) -> Optional[str]:
        """Why a frame is not the session's (None if it is): peer, token, tag, sequence window."""
        if s.peer is not None and peer is not None and peer != s.peer:
            return "peer"
        if fr.token != s.token:
            return "token"
        if not fr.verify(self.key):
            return "tag"
        if fr.type == COMMAND:
            ahead = seq_ahead(fr.seq, s.last_seq)
            if not 0 < ahead <= self.window:
                # after an outage longer than the window: RESYNC_FRAMES consecutive COMMANDs of the session
                # (its peer, token and tag) further ahead open a fresh window; a single jump never does
                run = s.resync[1] + 1 if s.resync and seq_ahead(fr.seq, s.resync[0]) == 1 else 1
                s.resync = (fr.seq, run) if ahead > 0 else None
                if ahead > 0 and run >= RESYNC_FRAMES:
                    self.log(f"resynchronised the session at COMMAND seq {fr.seq} ({ahead} past the last one: "
                             f"a link outage)")
                    self.stats["resyncs"] = self.stats.get("resyncs", 0) + 1
                    s.resync = None
                    return None
                return "sequence"
            s.resync = None
        return None

    def _refuse_command(self, fr, peer, reason: str, why: str) -> None:
        """A COMMAND refused: counted and logged as every refusal, and answered with an ERROR saying ``why`` to
        its sender, with the COMMAND's own token echoed (a master that holds it takes the reason for its own;
        the answer goes to the sender only, so it tells a spoofer nothing it did not send).  Answers to
        anyone but the session's peer: at most FOREIGN_ANSWERS_PER_S a second."""
        self._reject(reason, fr, peer, why)
        s = self.session
        if s is None or peer is None or peer != s.peer:
            now = _clock()
            second, n = getattr(self, "_foreign_answers", (0, 0))
            if now - second >= 1_000_000_000:
                second, n = now, 0
            self._foreign_answers = (second, n + 1)
            if n >= FOREIGN_ANSWERS_PER_S:
                self.stats["unanswered"] = self.stats.get("unanswered", 0) + 1
                return
        self._error(f"COMMAND refused: {why}", fr.seq, peer, token=int(fr.token or 0), log=False)

    def _refuse_unauthentic(self, s, fr, peer, reason: str) -> None:
        """The answer to a COMMAND that is not the session's (a sequence refusal has none: see below)."""
        if fr.type != COMMAND or reason == "sequence":
            # a duplicate, a replay, or a frame beyond the window (the start of a resynchronisation after an
            # outage): an ERROR would end a session that the hold and the watchdog are there to keep
            self._reject(reason, fr, peer)
            return
        why = {"peer": f"this rig is in a session with another master ({s.peer}); send HELLO when it has ended",
               "token": "its session token is not this session's (a stale session: the rig was restarted or "
                        "another HELLO opened a new one); send HELLO",
               "tag": "no valid authentication tag (this rig needs the shared key)"}.get(reason, reason)
        self._refuse_command(fr, peer, reason, why)
