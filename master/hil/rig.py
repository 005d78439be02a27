"""Rig emulator: serves a unit's physics over the HIL protocol, as a stand-in for a test stand.

More: docs/internals.md, section ``vrtcosim.hil.rig``.
"""
from __future__ import annotations

import copy
import heapq
import ipaddress
import math
import re
import secrets
import select as _select
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple
from urllib.parse import urlsplit

import numpy as np

from vrtcosim import __version__
from vrtcosim.engine.pacing import set_fifo_priority
from vrtcosim.hil.protocol import (
    COMMAND,
    FLAG_SAFE,
    FLAG_SATURATED,
    FLAG_WATCHDOG,
    HELLO,
    HELLO_ACK,
    MEASUREMENT,
    SAFE,
    STOP,
    VERSION,
    Channel,
    ChannelMap,
    ProtocolError,
    ValuesCodec,
    encode,
    json_frame,
)
from vrtcosim.hil.rig_answers import RigAnswers
from vrtcosim.hil.rig_loop import RigLoop
from vrtcosim.hil.transport import LinkError, TcpServer, listen_link
from vrtcosim.hil.unit import slave_class, spec_variables
from vrtcosim.system import suggest
from vrtcosim.units.models import MODELS
from vrtcosim_fmus.thruster.physics import ThrusterModel, ThrusterParams, command, thrust_series

_clock = time.perf_counter_ns
TIMEBASES = ("sim", "wall")


@dataclass
class Sensor:
    """Load-cell-like measurement error: white noise [unit rms per sample], linear drift [unit/s],
    random walk [unit/sqrt(s)]."""

    noise: float = 0.0
    drift: float = 0.0
    walk: float = 0.0

    def validate(self):
        for k in ("noise", "drift", "walk"):
            v = getattr(self, k)
            if not math.isfinite(v) or (k != "drift" and v < 0):
                raise ValueError(f"sensor {k} = {v!r} must be a finite number" + (" >= 0" if k != "drift" else ""))


def _typed(var, value):
    """A HELLO parameter as its variable's type: a JSON number (or bool) only, finite, Integers in 32 bits."""
    if var.type == "Boolean":
        if isinstance(value, bool) or (isinstance(value, int) and value in (0, 1)):
            return bool(value)
        raise ValueError("not a Boolean")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError("not a number")
    if var.type == "Integer":
        if isinstance(value, float) and not value.is_integer():
            raise ValueError("not an integer")
        if not -2**31 <= value <= 2**31 - 1:
            raise ValueError("outside the 32-bit Integer range")
        return int(value)
    value = float(value)
    if not math.isfinite(value):
        raise ValueError("not finite")
    return value


#: a HELLO's start time [ns] must lie within this (about 146 years either way: an int64 with room to add)
MAX_START_NS = 2**62
#: the real-time factors a HELLO may ask for
HELLO_RTF = (1e-6, 1e6)
#: the most a single COMMAND may advance the rig's time [ns] (its samples are computed at once)
MAX_ADVANCE_NS = 60 * 10**9
#: the fastest load-cell sample rate the emulator serves [Hz] (its sample period must not round to 0 ns)
MAX_SAMPLE_RATE = 1e6


def hello_fields(d) -> Tuple[int, float, Dict[str, Any]]:
    """(start_ns, rtf, parameters) of a HELLO payload, each checked (finite, in range, the right type)."""
    if not isinstance(d, dict):
        raise ValueError("HELLO payload must be a JSON object")
    start_ns = d.get("start_ns", 0)
    if isinstance(start_ns, bool) or not isinstance(start_ns, int) or not -MAX_START_NS <= start_ns <= MAX_START_NS:
        raise ValueError(f"start_ns {start_ns!r} must be an integer number of nanoseconds within +-2**62")
    rtf = d.get("rtf", 1.0)
    rtf = 1.0 if rtf is None or rtf == 0 else rtf  # 0/None: as fast as possible = the master's clock
    if isinstance(rtf, bool) or not isinstance(rtf, (int, float)) or not HELLO_RTF[0] <= rtf <= HELLO_RTF[1]:
        raise ValueError(f"rtf {rtf!r} must be a number in [{HELLO_RTF[0]:g}, {HELLO_RTF[1]:g}]")
    params = d.get("parameters") or {}
    if not isinstance(params, dict) or not all(isinstance(k, str) for k in params):
        raise ValueError("parameters must be a JSON object of name: number")
    return start_ns, float(rtf), params


def _split_params(spec, params: Dict[str, Any]):
    """(parameter values, fixed input values, applied names, ignored names) from a HELLO's parameters."""
    pv = {v.name: v.start for v in spec if v.causality == "parameter"}
    iv = {v.name: v.start for v in spec if v.causality == "input"}
    byname = {v.name: v for v in spec}
    applied, ignored = [], []
    for k, val in (params or {}).items():
        v = byname.get(k)
        if v is None or v.causality not in ("parameter", "input"):
            ignored.append(k)
            continue
        try:
            (pv if v.causality == "parameter" else iv)[k] = _typed(v, val)
        except (TypeError, ValueError):
            raise ValueError(f"parameter '{k}' = {val!r} is not a valid {v.type}") from None
        applied.append(k)
    return pv, iv, applied, ignored


class ModelRig:
    """A unit's physics (the FMU's own model object) measured at the end of each interval."""

    measured: Optional[Tuple[str, ...]] = None  # outputs that get sensor error (None = all)

    def __init__(self, model: str, cmap: ChannelMap, params: Dict[str, Any], sensor: Sensor,
                 rng: np.random.Generator, t0_ns: int, sample_rate: float):
        cls = slave_class(model)
        self.spec = cls.SPEC
        pv, iv, self.applied, self.ignored = _split_params(self.spec, params)
        self.params = pv
        self.fixed_inputs = iv
        self.cmap = cmap
        self.sensor = sensor
        self.rng = rng
        self.t0_ns = self.t_ns = int(t0_ns)
        self.sample_rate = sample_rate
        self._walk = 0.0
        self._make(cls, pv)

    def _make(self, cls, pv):
        self.model = cls.make_model(dict(pv))
        self.model.validate()
        self.model.initialize(self.t0_ns / 1e9, dict(self.fixed_inputs))

    def _inputs(self, values) -> Dict[str, float]:
        d = dict(self.fixed_inputs)
        for c, v in zip(self.cmap.inputs, values):
            d[c.name] = float(v)
        return d

    def _error(self, n: int, t_ns: np.ndarray) -> np.ndarray:
        """Sensor error of n readings at times t_ns (advances the random walk)."""
        s = self.sensor
        e = np.zeros(n)
        if s.noise:
            e += s.noise * self.rng.standard_normal(n)
        if s.drift:
            e += s.drift * (t_ns - self.t0_ns) * 1e-9
        if s.walk:
            dt = 1.0 / self.sample_rate
            w = self._walk + np.cumsum(s.walk * math.sqrt(dt) * self.rng.standard_normal(n))
            self._walk = float(w[-1])
            e += w
        return e

    def initial(self, inputs) -> List[float]:
        out = self.model.outputs(self._inputs(inputs))
        return self._read(out, np.array([self.t_ns]))

    def _read(self, out: Dict[str, float], t_ns) -> List[float]:
        vals = []
        for c in self.cmap.outputs:
            v = float(out[c.name])
            if self.measured is None or c.name in self.measured:
                v += float(self._error(1, np.asarray(t_ns)[-1:])[0])
            vals.append(v)
        return vals

    # ---- speculation: the next interval is known (inputs held, end = this command's t + h)
    # except for its end; compute it right after answering, commit it if the next COMMAND
    # confirms the end time and nothing changed, else roll back.  Keeps the physics off the
    # round trip's critical path.
    _spec = None

    def _snapshot(self):
        return (copy.deepcopy(self.model.get_state()), self.t_ns, self._walk, self.rng.bit_generator.state)

    def _restore(self, snap):
        state, self.t_ns, self._walk, rs = snap
        self.model.set_state(copy.deepcopy(state))
        self.rng.bit_generator.state = rs

    def speculate(self, t_end_ns: int, inputs) -> None:
        before = self._snapshot()
        key = (self.t_ns, int(t_end_ns), tuple(inputs))
        res = self._advance(t_end_ns, inputs)
        after = self._snapshot()
        self._restore(before)
        self._spec = (key, res, after)

    def advance(self, t_end_ns: int, inputs) -> Tuple[List[float], int, int, int]:
        """Measure [t, t_end) with ``inputs`` held; returns (values, interval start, length [ns], flags)."""
        spec, self._spec = self._spec, None
        if spec is not None and spec[0] == (self.t_ns, int(t_end_ns), tuple(inputs)):
            self._restore(spec[2])
            return spec[1]
        return self._advance(t_end_ns, inputs)

    def _advance(self, t_end_ns: int, inputs) -> Tuple[List[float], int, int, int]:
        a = self.t_ns
        h = max(0, int(t_end_ns) - a)
        d = self._inputs(inputs)
        if h:
            self.model.step(a / 1e9, h / 1e9, d)  # as the engine: t_ns / NS
            self.t_ns = a + h
        return self._read(self.model.outputs(d), np.array([self.t_ns])), a, h, 0


class ThrusterRig(ModelRig):
    """The thruster on a load cell sampled at ``sample_rate`` (default 10 kHz)."""

    measured = ("thrust", "thrust_step_average")

    def _make(self, cls, pv):
        self._series, self._command = thrust_series, command
        self.p = ThrusterParams.from_dict(pv)
        m = ThrusterModel(self.p)
        m.validate()
        m.initialize(self.t0_ns / 1e9, {"voltage": float(self.fixed_inputs.get("voltage", 0.0))})
        self.state = m.get_state()
        self._C_v = m.C_v
        self.dt_ns = int(round(1e9 / self.sample_rate))
        self._reading = None
        self.impulse = 0.0
        self._cls = ThrusterModel

    def _voltage(self, inputs) -> float:
        return float(self._inputs(inputs).get("voltage", 0.0))

    def _values(self, V: float, thrust_last: float, avg: float, mean: float) -> Tuple[List[float], int]:
        f, d, sat = self._command(V, self.p.K_MC, self.p.V_max)
        C_v = self._C_v
        model_vals = {"thrust": thrust_last, "thrust_step_average": avg, "mean_thrust": mean,
                      "steady_thrust": d * C_v * f * f, "frequency": f, "impulse": self.impulse,
                      "saturated": 1.0 if sat else 0.0, "direction": float(d)}
        out = []
        for c in self.cmap.outputs:
            if c.name not in model_vals:
                raise ValueError(f"the thruster rig does not measure '{c.name}'")
            out.append(float(model_vals[c.name]))
        return out, (FLAG_SATURATED if sat else 0)

    def initial(self, inputs) -> List[float]:
        r = float(self.state["Tbar"][0] - self.state["Tbar"][1]) + float(self._error(1, np.array([self.t_ns]))[0])
        self._reading = r
        mean = float(self.state["Tbar"][0] - self.state["Tbar"][1])
        return self._values(self._voltage(inputs), r, r, mean)[0]

    def _snapshot(self):
        return (self.state, self.t_ns, self._walk, self._reading, self.impulse, self.rng.bit_generator.state)

    def _restore(self, snap):
        self.state, self.t_ns, self._walk, self._reading, self.impulse, rs = snap
        self.rng.bit_generator.state = rs

    def _advance(self, t_end_ns: int, inputs) -> Tuple[List[float], int, int, int]:
        a = self.t_ns
        b = max(a, int(t_end_ns))
        h = b - a
        V = self._voltage(inputs)
        if h == 0:
            mean = float(self.state["Tbar"][0] - self.state["Tbar"][1])
            vals, flags = self._values(V, self._reading, self._reading, mean)
            return vals, a, 0, flags
        dt, t0 = self.dt_ns, self.t0_ns
        n0 = -((t0 - a) // dt)  # ceil((a - t0)/dt)
        n1 = -((t0 - b) // dt)  # first sample at or after b: not in [a, b)
        ts = t0 + dt * np.arange(n0, n1, dtype=np.int64)  # sample instants in [a, b)
        rel = (ts - a) * 1e-9
        grid = rel if (rel.size and rel[0] == 0.0) else np.concatenate([[0.0], rel])
        grid = np.concatenate([grid, [h * 1e-9]])
        res = self._series(self.p, grid, np.full(grid.size, V), self.state)
        self.state = res["state"]
        k0 = grid.size - 1 - rel.size  # index of the first sample in grid
        samples = res["thrust"][k0:k0 + rel.size]
        if samples.size:
            readings = samples + self._error(samples.size, ts)
            avg = float(readings.mean())
            self._reading = float(readings[-1])
        else:  # interval shorter than one sample period: the last reading holds
            avg = self._reading
        self.impulse += avg * h * 1e-9
        vals, flags = self._values(V, self._reading, avg, float(res["mean_thrust"][-1]))
        self.t_ns = b
        return vals, a, h, flags


def make_rig_model(model: str, cmap: ChannelMap, params, sensor, rng, t0_ns, sample_rate) -> ModelRig:
    cls = ThrusterRig if model == "thruster" else ModelRig
    return cls(model, cmap, params, sensor, rng, t0_ns, sample_rate)


def check_map(model: str, cmap: ChannelMap) -> ChannelMap:
    """The rig's view of the master's map (its own units), or ValueError naming the bad channel."""
    if cmap.model != model:
        raise ValueError(f"this rig serves '{model}', the master asked for '{cmap.model}'")
    spec = spec_variables(model)
    ins, outs = [], []
    for kind, chans, dst in (("input", cmap.inputs, ins), ("output", cmap.outputs, outs)):
        for c in chans:
            v = spec.get(c.name)
            if v is None or v.causality != kind:
                cands = [n for n, x in spec.items() if x.causality == kind]
                raise ValueError(f"'{model}' has no {kind} '{c.name}'{suggest(c.name, cands)}")
            if c.unit and v.unit and c.unit != v.unit:
                raise ValueError(f"{kind} channel '{c.name}': the master says unit '{c.unit}', the rig measures "
                                 f"'{v.unit}'")
            dst.append(Channel(c.name, v.unit, c.safe, c.start))
    return ChannelMap(model, ins, outs, cmap.dtype)


#: how far ahead of the last COMMAND's sequence number the next may be (lost frames)
SEQ_WINDOW = 64
REJECT_REASONS = ("version", "peer", "token", "tag", "sequence", "busy", "no_session", "malformed")


def is_loopback(listen: str) -> bool:
    """True if a listen URL binds only the loopback interface (pty:// is local too)."""
    parts = urlsplit(listen)
    if parts.scheme.lower() == "pty":
        return True
    host = (parts.hostname or "").strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _Session:
    def __init__(self, seq, cmap, rig, start_ns, rtf, now, peer=None, key=None):
        self.token = secrets.randbits(64) | 1
        self.peer = peer
        self.key = key
        self.seq = seq
        self.cmap = cmap
        self.rig = rig
        self.start_ns = start_ns
        self.rtf = rtf
        self.codec = ValuesCodec(len(cmap.outputs), cmap.fmt, token=self.token, key=key)
        self.n_in = len(cmap.inputs)
        self.applied = list(cmap.safe_values)
        self.armed = False
        self.tripped = False
        self.safe = False
        self.hello_wall = now
        self.last_cmd_wall = now
        self.last_cmd_t = start_ns
        self.first_cmd_wall = now
        self.last_seq = -1
        self.resync = None  # (seq, run length) of consecutive COMMANDs beyond the window
        self.last_rx = now
        self.commands = 0
        self.ack: bytes = b""


class RigServer(RigAnswers, RigLoop):
    """Serve ``model`` on ``listen`` (``udp://``, ``tcp://``, ``pty://``) until STOP (``once``), idle or stop()."""

    def __init__(self, model: str, listen: str = "udp://127.0.0.1:5555", *, noise: float = 0.0,
                 drift: float = 0.0, walk: float = 0.0, latency: float = 0.0, jitter: float = 0.0,
                 drop: float = 0.0, corrupt: float = 0.0, watchdog: float = 0.1, seed: int = 0,
                 sample_rate: float = 10_000.0, timebase: str = "sim", once: bool = False,
                 idle_exit: float = 0.0, quiet: bool = False, log=None, priority: Optional[int] = None,
                 key: Optional[bytes] = None, window: int = SEQ_WINDOW):
        if model not in MODELS:  # the model registry: the product's models and the registered ones
            raise ValueError(f"--unit {model!r}: no such model{suggest(str(model), list(MODELS))} "
                             f"(the registered models: {', '.join(MODELS)})")
        for k, v in (("latency", latency), ("jitter", jitter), ("idle_exit", idle_exit)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"--{k.replace('_', '-')} {v!r} must be >= 0 (seconds)")
        for k, v in (("drop", drop), ("corrupt", corrupt)):
            if not (0.0 <= v <= 1.0):
                raise ValueError(f"--{k} {v!r} must be a probability in [0, 1]")
        if not (math.isfinite(watchdog) and watchdog > 0):
            raise ValueError(f"--watchdog {watchdog!r} must be > 0 (seconds)")
        if not (math.isfinite(sample_rate) and 0 < sample_rate <= MAX_SAMPLE_RATE):
            raise ValueError(f"--sample-rate {sample_rate!r} must be in (0, {MAX_SAMPLE_RATE:g}] Hz (a faster "
                             f"load cell is more samples per step than the emulator's loop serves)")
        for k, v in (("latency", latency), ("jitter", jitter)):
            if v > 60.0:
                raise ValueError(f"--{k} {v!r} s is longer than a minute: no session survives it")
        if timebase not in TIMEBASES:
            raise ValueError(f"--timebase {timebase!r} must be one of {', '.join(TIMEBASES)}")
        if priority is not None:

            try:
                set_fifo_priority(int(priority))
            except (PermissionError, OSError, ValueError) as e:
                raise ValueError(f"--priority {priority}: {e}") from None
        self.sensor = Sensor(noise, drift, walk)
        self.sensor.validate()
        self.model = model
        self.latency_ns, self.jitter_ns = int(latency * 1e9), int(jitter * 1e9)
        self.drop, self.corrupt = float(drop), float(corrupt)
        self.watchdog_ns = int(watchdog * 1e9)
        self.watchdog_s = float(watchdog)
        self.seed = int(seed)
        self.sample_rate = float(sample_rate)
        self.timebase = timebase
        self.once = once
        self.idle_exit_ns = int(idle_exit * 1e9)
        self.quiet = quiet
        self._log = log or (lambda msg: print(f"vrtcosim rig: {msg}", file=sys.stderr, flush=True))
        self._fault_rng = np.random.default_rng([self.seed, 1])
        self._pending: List[Tuple[int, int, bytes]] = []
        self._n = 0
        self.session: Optional[_Session] = None
        self.stats = {"received": 0, "sent": 0, "dropped": 0, "corrupted_out": 0, "delayed": 0,
                      "rejected_in": 0, "sessions": 0, "watchdog_trips": 0, "garbage": 0,
                      "rejected": {r: 0 for r in REJECT_REASONS}}
        self.key = key or None
        self.window = int(window)
        self._reject_log = 0
        self._reject_quiet = 0

        self._running = True
        self._server = None
        self._link = None
        obj = listen_link(listen)
        if not is_loopback(listen):
            if not self.key:
                obj.close()
                raise ValueError(f"--listen {listen!r} is not a loopback address: a shared key is required "
                                 f"(--key-file) so that only the master holding it can drive the rig")
            self._log(f"warning: listening on the non-loopback address {listen!r}: any host that can reach it "
                      f"can try to connect (frames without the shared key's tag are refused)")
        if isinstance(obj, TcpServer):
            self._server = obj
            self.url = obj.client_url
        else:
            self._link = obj
            self.url = obj.url

    def log(self, msg: str, always: bool = False):
        if always or not self.quiet:
            self._log(msg)

    # ----------------------------------------------------------- sending
    def _send_now(self, data: bytes):
        if self._link is None:
            return
        try:
            self._link.send(data)
            self.stats["sent"] += 1
        except LinkError as e:
            self.log(f"send failed: {e}")

    def _send_measurement(self, data: bytes, now: int):
        """Per-step answers go through the fault injector."""
        r = self._fault_rng
        if self.drop and r.random() < self.drop:
            self.stats["dropped"] += 1
            return
        if self.corrupt and r.random() < self.corrupt:
            b = bytearray(data)
            i = int(r.integers(2, len(b)))  # keep the magic: the CRC must catch it
            b[i] ^= 1 << int(r.integers(0, 8))
            data = bytes(b)
            self.stats["corrupted_out"] += 1
        delay = self.latency_ns + (int(r.integers(0, self.jitter_ns + 1)) if self.jitter_ns else 0)
        if delay <= 0:
            self._send_now(data)
        else:
            self.stats["delayed"] += 1
            self._n += 1
            heapq.heappush(self._pending, (now + delay, self._n, data))

    def _flush(self, now: int):
        while self._pending and self._pending[0][0] <= now:
            _, _, data = heapq.heappop(self._pending)
            self._send_now(data)

    # --------------------------------------------------------- handling
    def _rig_time(self, s: _Session, now: int) -> int:
        """The rig's estimate of the master's simulation time now."""
        if not s.commands:
            return s.rig.t_ns
        if self.timebase == "wall":
            return s.start_ns + int((now - s.first_cmd_wall) * s.rtf)
        return s.last_cmd_t + int((now - s.last_cmd_wall) * s.rtf)

    def _hello(self, fr, now: int, peer=None):
        s = self.session
        idle_safe = s is not None and s.safe and now - s.last_rx > self.watchdog_ns
        if s is not None and not s.tripped and not idle_safe:
            if peer == s.peer and s.seq == fr.seq and s.ack and not s.commands:
                self._send_to(s.ack, peer)  # a resent HELLO: answer again, keep the state
                return
            if not (peer == s.peer and fr.token == s.token and fr.verify(self.key)):
                self._reject("busy", fr, peer, f"a session with {s.peer or 'the link'} is in progress")
                self._error(f"HELLO refused: this rig is in a session with another master ({s.peer}); it ends "
                            f"on STOP, on the watchdog or on a HELLO carrying its token", fr.seq, peer)
                return
            self.log(f"session {self.stats['sessions']} ended by a HELLO carrying its token")
        if not fr.verify(self.key):
            self._reject("tag", fr, peer)
            self._error("HELLO refused: no valid authentication tag (this rig needs the shared key)", fr.seq, peer)
            return
        try:
            d = fr.json()
            if not isinstance(d, dict):
                raise ValueError("HELLO payload must be a JSON object")
            if d.get("protocol") != VERSION:
                raise ValueError(f"protocol {d.get('protocol')!r}: this rig speaks version {VERSION}")
            start_ns, rtf, params = hello_fields(d)
            cmap = check_map(self.model, ChannelMap.from_dict(d.get("channels")))
            rng = np.random.default_rng([self.seed, 0])
            rig = make_rig_model(self.model, cmap, params, self.sensor, rng, start_ns, self.sample_rate)
            initial = rig.initial(cmap.safe_values)
            if not all(math.isfinite(v) for v in initial):
                raise ValueError("the model's initial outputs are not finite with these parameters")
        except (ProtocolError, ValueError, TypeError, KeyError, AttributeError, ArithmeticError) as e:
            self._error(f"HELLO rejected: {e}", fr.seq, peer)
            return
        if hasattr(self._link, "last_addr"):
            self._link.peer = peer  # UDP: answer this master from now on
        s = _Session(fr.seq, cmap, rig, start_ns, rtf, now, peer=peer, key=self.key)
        ack = {"protocol": VERSION, "rig": f"vrtcosim rig emulator {__version__}", "model": self.model,
               "channels": cmap.to_dict(), "initial": initial, "watchdog_s": self.watchdog_s,
               "sample_rate_hz": self.sample_rate if self.model == "thruster" else None,
               "timebase": self.timebase, "applied_parameters": rig.applied, "ignored_parameters": rig.ignored,
               "sensor": {"noise": self.sensor.noise, "drift": self.sensor.drift, "walk": self.sensor.walk},
               "seed": self.seed}
        s.ack = encode(json_frame(HELLO_ACK, ack, seq=fr.seq, clock_ns=_clock(), token=s.token), key=self.key)
        self.session = s
        self.stats["sessions"] += 1
        self._send_now(s.ack)
        self.log(f"session {self.stats['sessions']}: {d.get('master', 'a master')} drives '{self.model}' "
                 f"(inputs {cmap.input_names}, outputs {cmap.output_names})")

    def _measure(self, s: _Session, t_end: int):
        vals, a, h, flags = s.rig.advance(t_end, s.applied)
        if s.tripped:
            flags |= FLAG_WATCHDOG | FLAG_SAFE
        elif s.safe:
            flags |= FLAG_SAFE
        return vals, a, h, flags

    def _command(self, fr, now: int):
        s = self.session
        if s is None:
            self._refuse_command(fr, None, "no_session", "no session (it ended, or the rig was restarted): send "
                                 "HELLO first")
            return
        try:
            vals = fr.values()
        except ProtocolError as e:
            self._refuse_command(fr, s.peer, "malformed", f"its payload is not input values ({e})")
            return
        if len(vals) != s.n_in:
            self._refuse_command(fr, s.peer, "malformed", f"it carries {len(vals)} input values, the session's "
                                 f"channel map has {s.n_in} ({', '.join(s.cmap.input_names) or 'none'})")
            return
        bad = [c.name for c, v in zip(s.cmap.inputs, vals) if not np.isfinite(v)]
        if bad:
            self._refuse_command(fr, s.peer, "malformed", f"input channel '{bad[0]}' is "
                                 f"{float(vals[s.cmap.input_names.index(bad[0])])!r}, not a finite number")
            return
        t_end = fr.t_ns if self.timebase == "sim" else self._rig_time(s, now)
        if t_end - s.rig.t_ns > MAX_ADVANCE_NS or fr.h_ns < 0 or fr.h_ns > MAX_ADVANCE_NS:
            self._refuse_command(fr, s.peer, "malformed", f"t_ns {fr.t_ns} is more than {MAX_ADVANCE_NS * 1e-9:g} s "
                                 f"past the rig's time {s.rig.t_ns} (or h_ns {fr.h_ns} is out of range)")
            return
        if not s.commands:
            s.first_cmd_wall = now
        out, a, h, flags = self._measure(s, t_end)
        if not (s.tripped or s.safe):
            s.applied = vals.tolist()
            s.armed = True
        s.commands += 1
        s.last_cmd_wall = now
        s.last_cmd_t = fr.t_ns if self.timebase == "sim" else t_end
        s.last_seq = fr.seq
        data = s.codec.encode(MEASUREMENT, out, fr.seq, a, h, _clock(), flags)
        self._send_measurement(data, now)
        if self.timebase == "sim" and fr.h_ns > 0 and not (s.tripped or s.safe):
            s.rig.speculate(fr.t_ns + fr.h_ns, s.applied)

    def _go_safe(self, s: _Session, now: int, why: str, flag: int):
        t = max(s.rig.t_ns, self._rig_time(s, now))
        out, a, h, flags = self._measure(s, t)  # up to now with the old inputs
        s.applied = list(s.cmap.safe_values)
        if flag == FLAG_WATCHDOG:
            s.tripped = True
        s.safe = True
        flags |= FLAG_SAFE | flag
        self._send_now(s.codec.encode(MEASUREMENT, out, max(s.last_seq, 0), a, h, _clock(), flags))
        self.log(why, always=flag == FLAG_WATCHDOG)

    def _handle(self, fr, now: int):
        self.stats["received"] += 1
        peer = getattr(self._link, "last_addr", None)
        if fr.version != VERSION:
            self._reject("version", fr, peer, f"protocol version {fr.version}")
            if fr.type == HELLO:
                self._error(f"HELLO refused: the master speaks protocol version {fr.version}, this rig version "
                            f"{VERSION} (update the master: docs/hil.md)", fr.seq, peer, version=fr.version)
            return
        if fr.type == HELLO:
            self._hello(fr, now, peer)
            return
        s = self.session
        if s is None:
            if fr.type == COMMAND:
                self._refuse_command(fr, peer, "no_session", "no session (it ended, or the rig was restarted): "
                                     "send HELLO first")
            else:
                self._reject("no_session", fr, peer)
            return
        why = self._authentic(s, fr, peer)
        if why is not None:
            self._refuse_unauthentic(s, fr, peer, why)
            return
        s.last_rx = now
        if fr.type == COMMAND:
            self._command(fr, now)
        elif fr.type == SAFE:
            s = self.session
            if s is not None:
                self._go_safe(s, now, "SAFE received: safe state "
                              f"({', '.join(f'{c.name} = {c.safe:g}' for c in s.cmap.inputs)})", FLAG_SAFE)
        elif fr.type == STOP:
            s.applied = list(s.cmap.safe_values)
            self.log(f"STOP received after {s.commands} commands: session ended")
            self.session = None
            if self.once:
                self._running = False
        else:
            self._reject("malformed", fr, peer, "not a frame a master sends")

    def _check_watchdog(self, now: int):
        s = self.session
        if s is not None and not s.armed and now - s.last_rx > max(5.0, 10 * self.watchdog_s) * 1e9:
            self.log("session dropped: no COMMAND since its HELLO")  # a master that died during set-up
            self.session = None
            return
        if s is None or not s.armed or s.tripped or s.safe:
            return
        if now - s.last_cmd_wall > self.watchdog_ns:
            self.stats["watchdog_trips"] += 1
            self._go_safe(s, now, f"watchdog: no valid COMMAND for {self.watchdog_s:g} s -> safe state "
                          f"({', '.join(f'{c.name} = {c.safe:g}' for c in s.cmap.inputs)}) "
                          f"[last valid COMMAND {(now - s.last_cmd_wall) * 1e-9:.3f} s ago]", FLAG_WATCHDOG)

    # ------------------------------------------------------------- loop
    def stop(self):
        """Ask the loop to end (from a signal handler or another thread): within 0.2 s."""
        self._running = False

    def close(self):
        for obj in (self._link, self._server):
            if obj is not None:
                try:
                    obj.close()
                except OSError:  # already closed
                    pass
        self._link = self._server = None


class RigProcess:
    """``vrtcosim rig ...`` in a child process (tests, benchmarks, examples).

    ``RigProcess("--unit", "thruster", "--noise", "0.01")`` starts it listening
    on a free loopback UDP port (unless ``--listen`` is given), waits up to
    ``timeout`` s for its ready line and exposes :attr:`url`.  :meth:`stop`
    terminates it (then kills it) and returns its log (stderr).  A context manager.
    """

    def __init__(self, *args: str, timeout: float = 20.0):
        argv = [str(a) for a in args]
        if "--listen" not in argv:
            argv += ["--listen", "udp://127.0.0.1:0"]
        self._err = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen(
            [sys.executable, "-c", "import sys; from vrtcosim.cli import main; sys.exit(main())", "rig", *argv],
            stdout=subprocess.PIPE, stderr=self._err, text=True, bufsize=1)
        self.url = None
        deadline = time.monotonic() + timeout
        line = ""
        while time.monotonic() < deadline:
            r, _, _ = _select.select([self.proc.stdout], [], [], max(0.0, deadline - time.monotonic()))
            if not r:
                break
            line = self.proc.stdout.readline()
            if not line:
                break
            m = re.search(r" on (\S+) \(", line)
            if m:
                self.url = m.group(1)
                break
        if self.url is None:
            log = self.stop()
            raise RuntimeError(f"the rig emulator did not start within {timeout:g} s: {line.strip()} {log.strip()}")
        self.pid = self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def kill(self) -> None:
        """SIGKILL: the rig vanishes without a word (a crashed rig / pulled cable)."""
        if self.alive():
            self.proc.kill()
            self.proc.wait(5)

    def stop(self, timeout: float = 5.0) -> str:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout)
        if self.proc.stdout:
            self.proc.stdout.close()
        self._err.seek(0)
        log = self._err.read()
        self._err.close()
        self.log = log
        return log

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if not getattr(self._err, "closed", True):
            self.stop()
        return False


__all__ = ["RigServer", "RigProcess", "Sensor", "ModelRig", "ThrusterRig", "make_rig_model", "check_map", "TIMEBASES"]
