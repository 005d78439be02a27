"""A unit whose values come from real hardware over a link (hardware in the loop).

More: docs/internals.md, section ``vrtcosim.hil.unit``.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple
from urllib.parse import parse_qsl, urlencode, urlsplit

from vrtcosim.engine.pacing import Series
from vrtcosim.engine.provenance import jsonable
from vrtcosim.files import InputError, read_input
from vrtcosim.hil.handshake import HelloHandshake
from vrtcosim.hil.protocol import (
    COMMAND,
    FLAG_SAFE,
    MEASUREMENT,
    SAFE,
    STOP,
    Channel,
    ChannelMap,
    ValuesCodec,
    encode,
    json_frame,
    seq_next,
)
from vrtcosim.hil.reception import Reception, default_hold
from vrtcosim.hil.transport import LinkError, open_link
from vrtcosim.system import suggest
from vrtcosim.units.api import NS, Unit, UnitError, VarInfo
from vrtcosim.units.fmu import extracted, variables_of
from vrtcosim.units.models import slave_class
from vrtcosim.units.python import PythonUnit, spec_variables
from vrtcosim.units.registry import register_kind
from vrtcosim_fmus.thruster.physics import ThrusterModel, ThrusterParams

_clock = time.perf_counter_ns

#: options a rig URL may carry in its query (removed before the URL reaches the transport)
def _names(text: str) -> List[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


URL_OPTIONS = {"deadline": ("deadline_s", float), "hold": ("hold_steps", int),
               "hello_timeout": ("hello_timeout_s", float), "dtype": ("dtype", str),
               "outputs": ("outputs", _names), "inputs": ("inputs", _names), "key_file": ("key_file", str)}
#: schemes whose URL query belongs to the transport (pyserial options); elsewhere an unknown option is an error
_TRANSPORT_QUERY = ("serial", "socket", "rfc2217", "loop", "spy", "hwgrep", "alt", "cp2110")


def split_url_options(url: str) -> Tuple[str, Dict[str, Any]]:
    """``udp://h:p?deadline=0.0008&hold=5`` -> (``udp://h:p``, {"deadline_s": 0.0008, "hold_steps": 5})."""
    parts = urlsplit(url)
    keep, opts = [], {}
    for k, v in parse_qsl(parts.query, keep_blank_values=True):
        if k in URL_OPTIONS:
            key, conv = URL_OPTIONS[k]
            try:
                opts[key] = conv(v)
            except ValueError:
                what = "comma-separated names" if conv is _names else {int: "an integer", float: "a number"}.get(
                    conv, "text")
                raise ValueError(f"rig URL {url!r}: {k}={v!r} must be {what}") from None
        elif parts.scheme.lower() in _TRANSPORT_QUERY:
            keep.append((k, v))
        else:

            raise ValueError(f"rig URL {url!r}: unknown option {k!r}{suggest(k, URL_OPTIONS)} "
                             f"(known: {', '.join(URL_OPTIONS)})")
    base = url.split("?", 1)[0]  # (not urlunsplit: it turns serial:///dev/x into serial:/dev/x)
    return (base + "?" + urlencode(keep) if keep else base), opts


class HardwareUnit(HelloHandshake, Reception, Unit):
    """A rig behind ``url``, speaking the protocol of :mod:`vrtcosim.hil.protocol`.

    ``channels``: the :class:`ChannelMap` (or its dict).  ``variables``: the
    replaced unit's :class:`VarInfo` (for its parameters and the channels'
    units/start values; optional).  ``deadline_s``: how long after sending a
    COMMAND its MEASUREMENT may take (default: half the step).
    ``hold_steps``: how many steps old the measurement held may grow (steps
    without an answer on time bridged by the last value; an answer that comes
    late is used at the next step when it is newer than the value held);
    default: :func:`~vrtcosim.hil.reception.default_hold` of the step, 50 ms of
    wall time and at least 10 steps.  ``hello_timeout_s``: how long the rig has to
    answer the HELLO.  ``safe_ack_s``: how long :meth:`safe_state` waits for
    the rig to confirm (it re-sends SAFE up to three times).
    """

    real_time = True

    def __init__(self, name: str, url: str, channels, *, variables: Optional[Dict[str, VarInfo]] = None,
                 deadline_s: Optional[float] = None, hold_steps: Optional[int] = None, hello_timeout_s: float = 2.0,
                 safe_ack_s: float = 0.05, dtype: Optional[str] = None, rtf: float = 1.0,
                 key: Optional[bytes] = None, key_file: Optional[str] = None, check_margin: bool = True):
        self.name = name
        #: refuse, before the first COMMAND, a deadline no longer than the round trip measured at the HELLO
        self.check_margin = bool(check_margin)
        url, url_opts = split_url_options(url)
        key_file = url_opts.get("key_file", key_file)
        if key is None and key_file:
            try:
                key = read_input(key_file, what=f"unit '{name}': key_file", max_bytes=64 << 10).strip()
            except InputError as e:
                raise ValueError(str(e)) from None
            if not key:
                raise ValueError(f"unit '{name}': key_file {key_file!r} is empty")
        self.key = key or None
        self.key_file = key_file
        deadline_s = url_opts.get("deadline_s", deadline_s)
        hold_steps = url_opts.get("hold_steps", hold_steps)
        hello_timeout_s = url_opts.get("hello_timeout_s", hello_timeout_s)
        cm = ChannelMap.from_dict(channels) if not isinstance(channels, ChannelMap) else channels
        dtype = url_opts.get("dtype", dtype)
        if dtype is not None and dtype != cm.dtype:
            cm = ChannelMap(cm.model, cm.inputs, cm.outputs, dtype)
        self.url = url
        self.channels = cm
        if deadline_s is not None and not (0 < deadline_s < math.inf):
            raise ValueError(f"unit '{name}': deadline (deadline_s) = {deadline_s!r} must be a finite number > 0")
        if hold_steps is not None and (int(hold_steps) != hold_steps or hold_steps < 0):
            raise ValueError(f"unit '{name}': hold (hold_steps) = {hold_steps!r} must be an integer >= 0")
        if not (0 < hello_timeout_s < math.inf):
            raise ValueError(f"unit '{name}': hello_timeout (hello_timeout_s) = {hello_timeout_s!r} must be a "
                             f"finite number > 0")
        self.deadline_s = deadline_s
        self.hold_steps = None if hold_steps is None else int(hold_steps)
        self.hold: Optional[int] = None  # the hold in force (hold_steps, or the default at the first step)
        self.hello_timeout_s = float(hello_timeout_s)
        self.safe_ack_s = float(safe_ack_s)
        self.rtf = float(rtf)
        self._vars = self._make_vars(variables or {})
        self._codec = ValuesCodec(len(cm.inputs), cm.fmt)
        self._n_out = len(cm.outputs)
        self._in_vals: List[float] = [c.start if c.start is not None else
                                      _start_of(self._vars, c.name) for c in cm.inputs]
        self._out_vals: List[float] = [0.0] * self._n_out
        self._in_idx: List[int] = []
        self._out_idx: List[int] = []
        self._link = None
        self._seq = 0
        self._margin_checked = False
        self._hello_rtt: List[float] = []
        self._session = 0
        self._last_good_t: Optional[float] = None
        self._params: Dict[str, Any] = {}
        self._rig: Dict[str, Any] = {}
        self._dead = False
        self._freed = False
        self._stopped = False
        self._safe_pending = False  # a COMMAND went out since the last SAFE
        self.fatal = False
        self.stats = {"sent": 0, "received": 0, "missed": 0, "late": 0, "late_used": 0, "duplicate": 0, "corrupted": 0,
                      "malformed": 0, "unexpected": 0, "rejected": 0, "safe_sent": 0, "safe_acked": 0}
        self._token = 0
        self._init_reception()
        self._ranges = [c.range for c in cm.outputs]
        self._rtt = Series(65536)
        self.watchdog_tripped = False
        self._start_ns = 0

    # ----------------------------------------------------------- variables
    def _make_vars(self, variables: Dict[str, VarInfo]) -> Dict[str, VarInfo]:
        out: Dict[str, VarInfo] = {}
        for v in variables.values():
            if v.causality in ("parameter",):
                out[v.name] = v
        for c in self.channels.inputs:
            v = variables.get(c.name)
            out[c.name] = VarInfo(c.name, "Real", "input", c.unit or (v.unit if v else ""),
                                  (v.description if v else "") + " [hardware channel]",
                                  c.start if c.start is not None else (v.start if v else 0.0), None)
        for c in self.channels.outputs:
            v = variables.get(c.name)
            out[c.name] = VarInfo(c.name, "Real", "output", c.unit or (v.unit if v else ""),
                                  (v.description if v else "") + " [measured by the rig, one step late]",
                                  0.0, ())  # measured: changes only in step() (no direct feedthrough)
        return out

    def variables(self) -> Dict[str, VarInfo]:
        return self._vars

    # ------------------------------------------------------------ helpers
    def _err(self, call: str, t_ns: Optional[int], detail: str, fatal: bool = True) -> UnitError:
        if fatal:
            self.fatal = True
        return UnitError(self.name, call, None if t_ns is None else t_ns / NS, detail, fatal=fatal)

    def _send(self, data: bytes) -> None:
        self._link.send(data)

    # ---------------------------------------------------------- lifecycle
    def setup(self, params: Dict[str, Any], start_ns: int, stop_ns: Optional[int]) -> None:
        for k, v in (params or {}).items():
            var = self._vars.get(k)
            if var is None:
                continue  # parameters of the replaced unit that the map does not know: sent anyway
            if var.causality == "input":
                i = self.channels.input_names.index(k)
                try:
                    self._in_vals[i] = float(v)
                except (TypeError, ValueError):
                    raise ValueError(f"unit '{self.name}': input '{k}' start value {v!r} must be a number") from None
        self._params = jsonable(dict(params or {}))
        self._start_ns = int(start_ns)
        try:
            self._link = open_link(self.url, timeout_s=self.hello_timeout_s)
        except LinkError as e:
            raise self._err("setup (open link)", start_ns, str(e)) from None
        self._hello(start_ns, stop_ns)

    #: HELLO repeats after the HELLO_ACK whose round trips the first step compares with its deadline and hold
    #: (1 ms apart: about 0.15 s, enough for a p99 and to meet the stalls of a loaded machine now and then)
    RTT_PROBES = 100

    def bind(self, inputs: Sequence[str], outputs: Sequence[str]) -> None:
        ins, outs = self.channels.input_names, self.channels.output_names
        for n in inputs:
            if n not in ins:
                raise ValueError(f"unit '{self.name}': '{n}' is not an input channel of the rig "
                                 f"(channels: {', '.join(ins) or 'none'}); add it to the channel map")
        for n in outputs:
            if n not in outs:
                raise ValueError(f"unit '{self.name}': '{n}' is not an output channel of the rig "
                                 f"(channels: {', '.join(outs)}); add it to the channel map")
        self._in_idx = [ins.index(n) for n in inputs]
        self._out_idx = [outs.index(n) for n in outputs]

    def set_inputs(self, values: Sequence[float]) -> None:
        iv = self._in_vals
        for i, v in zip(self._in_idx, values):
            iv[i] = float(v)

    def get_outputs(self) -> Sequence[float]:
        ov = self._out_vals
        return [ov[i] for i in self._out_idx]

    def set_value(self, name: str, value: Any) -> None:
        if name in self.channels.input_names:
            self._in_vals[self.channels.input_names.index(name)] = float(value)
        else:
            raise NotImplementedError(f"unit '{self.name}': only input channels can be set by name, not '{name}'")

    def exit_initialization(self) -> None:
        pass

    # ------------------------------------------------------------- stepping
    def step(self, t_ns: int, h_ns: int) -> None:
        if self._dead:
            raise self._err("step", t_ns, "the link to the rig is down")
        link = self._link
        st = self.stats
        seq = self._seq
        self._seq = seq_next(seq)  # 32 bits on the wire: wraps after 2**32 steps
        try:
            # frames that arrived after their deadline (answers to earlier steps)
            while True:
                fr = link.recv(0.0)
                if fr is None:
                    break
                if fr.token != self._token or not fr.verify(self.key):
                    st["rejected"] += 1
                    continue
                self._other_frame(fr, seq, t_ns, _clock())
            dl = self.deadline_s if self.deadline_s is not None else 0.5 * h_ns / NS / self.rtf
            if self.hold is None:
                self.hold = self.hold_steps if self.hold_steps is not None else default_hold(h_ns / NS / self.rtf)
            if not self._margin_checked and self.check_margin:  # before the first COMMAND
                self._margin_checked = True
                self._check_margin(t_ns, dl, h_ns / NS / self.rtf, self.hold)
            sent = _clock()
            link.send(self._codec.encode(COMMAND, self._in_vals, seq, t_ns, h_ns, sent))
            st["sent"] += 1
            self._safe_pending = True
            deadline = sent + int(dl * NS)
            got = None
            while True:
                # past the deadline, what has arrived meanwhile is still read (a master descheduled while it
                # waited finds the answer there): the deadline bounds the wait, not the look
                rem = max(0, deadline - _clock())
                fr = link.recv(rem * 1e-9)
                if fr is None:
                    break
                if fr.token != self._token or not fr.verify(self.key):
                    st["rejected"] += 1  # not from this session (a spoofer, a stale session)
                    continue
                if fr.type == MEASUREMENT and fr.seq == seq:
                    got = fr
                    break
                self._other_frame(fr, seq, t_ns, _clock())
        except LinkError as e:
            self._dead = True
            self.safe_state()
            raise self._err("step", t_ns, f"lost the link to the rig: {e}") from None
        if got is None or not self._on_time(got, seq, t_ns, (_clock() - sent) * 1e-9):
            self._missed(seq, sent, t_ns, dl)

    def link_statistics(self) -> Dict[str, int]:
        """Frame counts (missed, late, corrupted, dropped = lost, rejected, duplicate) for the summary line."""
        st = dict(self.stats)
        st["corrupted"] += self._link_corrupted()
        st["dropped"] = max(0, st["missed"] - st["late"])
        return st

    def _link_corrupted(self) -> int:
        return int(getattr(self._link, "corrupted", 0) or 0)

    # ------------------------------------------------------------- safety
    def safe_state(self) -> None:
        """Send SAFE (every input at its safe value) and wait briefly for the rig's confirmation. Never raises."""
        link = self._link
        if link is None or self._freed:
            return
        try:
            data = self._codec.encode(SAFE, self.channels.safe_values, self._seq, 0, 0, _clock())
            for _ in range(3):
                link.send(data)
                self.stats["safe_sent"] += 1
                end = time.perf_counter() + self.safe_ack_s
                while True:
                    rem = end - time.perf_counter()
                    if rem <= 0:
                        break
                    fr = link.recv(rem)
                    if fr is None:
                        break
                    if (fr.type == MEASUREMENT and fr.flags & FLAG_SAFE and fr.token == self._token
                            and fr.verify(self.key)):  # with a key, an unauthenticated confirmation is not one
                        self.stats["safe_acked"] += 1
                        self._safe_pending = False
                        return
            self._safe_pending = False
        except Exception:  # noqa: BLE001 - a dead link cannot do more; never raise from here
            self._safe_pending = False

    def _stop(self, raise_errors: bool = False) -> None:
        """SAFE (if not sent yet) then STOP.  A failure is kept in ``stats["stop_error"]``; ``terminate``
        re-raises it so that the engine records it in the sidecar's ``cleanup_errors``."""
        if self._link is None or self._freed or self._stopped:
            return
        self._stopped = True
        try:
            if self._safe_pending or not self.stats["safe_sent"]:
                self.safe_state()
            self._link.send(encode(json_frame(STOP, {"reason": "end of run"}, seq=self._seq, clock_ns=_clock(),
                                              token=self._token), key=self.key))
        except Exception as e:  # noqa: BLE001 - recorded; the rig's watchdog makes it safe in any case
            self.stats["stop_error"] = f"{type(e).__name__}: {e}"
            if raise_errors:
                raise

    def terminate(self) -> None:
        self._stop(raise_errors=True)

    def free(self) -> None:
        if self._freed:
            return
        self._stop()
        self._freed = True
        if self._link is not None:
            try:
                self._link.close()
            except OSError:  # already closed
                pass

    def __del__(self):  # last resort: a unit dropped without free() still stops the rig
        try:
            self.free()
        except Exception as e:  # noqa: BLE001 - nothing to raise into; the rig's watchdog makes it safe
            sys.stderr.write(f"vrtcosim: hardware unit {self.name!r} not stopped cleanly: {e}\n")

    # ---------------------------------------------------------- provenance
    def provenance(self) -> Dict[str, Any]:
        st = self.link_statistics()
        st["lost"] = st.pop("dropped")
        rtt = self._rtt.stats()
        return {"kind": "HardwareUnit", "url": self.url, "channels": self.channels.to_dict(),
                "deadline_s": self.deadline_s, "hold_steps": self.hold, "rig": self._rig,
                "staleness_max_steps": self._staleness_max,
                "hello_rtt_s": list(self._hello_rtt),
                "frames": st, "rtt_s": rtt, "watchdog_tripped": self.watchdog_tripped,
                "transport_delay": "one step: the outputs after step k are the rig's measurement over step k-1",
                "authenticated": bool(self.key)}


def _start_of(variables: Dict[str, VarInfo], name: str) -> float:
    v = variables.get(name)
    try:
        return float(v.start) if v is not None and v.start is not None else 0.0
    except (TypeError, ValueError):
        return 0.0


# ----------------------------------------------------------------- swapping
#: safe input values per model (anything not listed: 0.0)
SAFE_INPUTS = {"thruster": {"voltage": 0.0}}
#: thruster outputs in newtons that a load cell measures (default range: see default_ranges)
_THRUST_OUTPUTS = ("thrust", "thrust_step_average", "mean_thrust", "steady_thrust")


def default_ranges(model: str, params: Optional[Dict[str, Any]] = None) -> Dict[str, Tuple[float, float]]:
    """Plausible ranges of a rig's outputs: the thruster's thrust within +-(2 eta T_max + 1 N).

    T_max = C_v (K_MC V_max)^2 (eq. 1 at saturation); the slug waveform peaks at eta T_max and
    eq. 5 as printed swings to -(eta - 1) T_ss, so 2 eta T_max + 1 N admits both plus sensor noise.
    """
    if model != "thruster":
        return {}

    known = {k: v for k, v in (params or {}).items() if k in ThrusterParams.__dataclass_fields__}
    try:
        p = ThrusterParams.from_dict(known)
        bound = 2.0 * max(p.eta, 1.0) * ThrusterModel(p).max_thrust + 1.0
    except (TypeError, ValueError):
        return {}
    if not math.isfinite(bound):
        return {}
    return {n: (-bound, bound) for n in _THRUST_OUTPUTS}


def unit_variables(decl) -> Tuple[str, Dict[str, VarInfo]]:
    """(model name, VarInfo per variable) of a declared unit: from its FMU, else from the physics' SPEC."""
    model = decl.options.get("model") if decl.options else None
    if decl.kind == "fmu" and decl.source and Path(decl.source).exists():

        _, md, _ = extracted(decl.source)
        return (model or md.modelName.lower()), variables_of(md)
    model = model or decl.name
    return model, spec_variables(model)



def infer_channels(system, unit_name: str, *, model: Optional[str] = None, inputs: Iterable[str] = (),
                   outputs: Iterable[str] = (), safe: Optional[Dict[str, float]] = None, dtype: str = "f8",
                   variables: Optional[Dict[str, VarInfo]] = None) -> ChannelMap:
    """The channel map for swapping ``unit_name``: its connected inputs and outputs (plus extra
    ``inputs``/``outputs``), in the unit's declaration order, with their units and safe values."""
    decl = system.unit(unit_name)
    if variables is None:
        m, variables = unit_variables(decl)
        model = model or m
    model = model or unit_name
    conn_in = {c.dst_var for c in system.connections if c.dst_unit == unit_name}
    conn_out = {c.src_var for c in system.connections if c.src_unit == unit_name}
    want_in = conn_in | set(inputs)
    want_out = conn_out | set(outputs)
    for n, causality in [(n, "input") for n in want_in] + [(n, "output") for n in want_out]:
        v = variables.get(n)
        if v is None:

            raise ValueError(f"unit '{unit_name}' has no variable '{n}'{suggest(n, variables)}")
        if v.causality != causality:
            art = lambda w: ("an " if w[:1] in "aeiou" else "a ") + w  # noqa: E731
            raise ValueError(f"unit '{unit_name}': '{n}' is {art(v.causality)}, not {art(causality)}")
        if v.type != "Real":
            raise ValueError(f"unit '{unit_name}': '{n}' is {v.type}; hardware channels carry Real values only")
    safe_vals = dict(SAFE_INPUTS.get(model, {}))
    safe_vals.update(safe or {})
    ranges = default_ranges(model, getattr(decl, "parameters", None))
    order = list(variables)
    ins = [Channel(n, variables[n].unit, float(safe_vals.get(n, 0.0))) for n in order if n in want_in]
    outs = [Channel(n, variables[n].unit, range=ranges.get(n)) for n in order if n in want_out]
    if not outs:
        raise ValueError(f"unit '{unit_name}': nothing to measure (no connected output; pass outputs=[...])")
    return ChannelMap(model, ins, outs, dtype)


class HardwareFactory:
    """Picklable factory stored in the swapped UnitDecl: ``factory()`` -> HardwareUnit."""

    def __init__(self, name: str, url: str, channels: Dict[str, Any], variables: Dict[str, VarInfo],
                 options: Dict[str, Any]):
        self.name, self.url, self.channels, self.variables, self.options = name, url, channels, variables, options

    def __call__(self, *args, **kwargs) -> HardwareUnit:
        name = kwargs.pop("name", None) or (args[0] if args and isinstance(args[0], str) else self.name)
        return HardwareUnit(name, self.url, self.channels, variables=self.variables, **self.options)

    def __repr__(self):
        return f"HardwareFactory({self.name!r}, {self.url!r})"


_UNIT_OPTIONS = ("deadline_s", "hold_steps", "hello_timeout_s", "safe_ack_s", "dtype", "rtf", "key", "key_file",
                 "check_margin")


def swap(system, unit_name: str, url: str, *, model: Optional[str] = None, inputs: Iterable[str] = (),
         outputs: Iterable[str] = (), safe: Optional[Dict[str, float]] = None, dtype: str = "f8", **options):
    """Replace ``unit_name`` in ``system`` by the rig at ``url``, keeping its name, connections and parameters.

    The channel map is inferred (:func:`infer_channels`); ``options`` go to
    :class:`HardwareUnit` (``deadline_s``, ``hold_steps``, ``hello_timeout_s``,
    ``safe_ack_s``, ``rtf``).  Options may also ride in the URL's query
    (``?deadline=0.0008&hold=5``).  Returns the new UnitDecl (``kind="hardware"``,
    ``source=url``, ``factory`` builds the unit; ``options["channels"]`` is the map).
    """
    bad = set(options) - set(_UNIT_OPTIONS)
    if bad:
        raise ValueError(f"swap: unknown option(s) {', '.join(sorted(bad))} (known: {', '.join(_UNIT_OPTIONS)})")
    base_url, url_opts = split_url_options(url)
    if "dtype" in url_opts:
        dtype = url_opts.pop("dtype")
    inputs = list(inputs) + url_opts.pop("inputs", [])
    outputs = list(outputs) + url_opts.pop("outputs", [])
    decl = system.unit(unit_name)
    m, variables = unit_variables(decl)
    cmap = infer_channels(system, unit_name, model=model or m, inputs=inputs, outputs=outputs, safe=safe,
                          dtype=dtype, variables=variables)
    opts = dict(options)
    opts.update(url_opts)
    # validate now (a clear error before anything runs)
    HardwareUnit(unit_name, base_url, cmap, variables=variables, **opts)._freed = True
    factory = HardwareFactory(unit_name, base_url, cmap.to_dict(), variables, opts)
    return system.replace_unit(unit_name, kind="hardware", source=base_url, factory=factory,
                               channels=cmap.to_dict(), model=cmap.model, **opts)


# ------------------------------------------------- the all-simulation reference
class _DelayModel:
    """y(after step k) = u(step k-1): a one-step transport delay (glue model protocol)."""

    def __init__(self, names):
        self.names = list(names)
        self.prev = {n: 0.0 for n in self.names}
        self.out = dict(self.prev)

    def validate(self):
        pass

    def initialize(self, t0, inputs):
        self.prev = {n: float(inputs[f"in_{n}"]) for n in self.names}
        self.out = dict(self.prev)

    def step(self, t, h, inputs):
        self.out = self.prev
        self.prev = {n: float(inputs[f"in_{n}"]) for n in self.names}

    def outputs(self, inputs):
        return {n: self.out[n] for n in self.names}

    def derived(self):
        return {}

    def get_state(self):
        return {"prev": dict(self.prev), "out": dict(self.out)}

    def set_state(self, st):
        self.prev, self.out = dict(st["prev"]), dict(st["out"])


class TransportDelayFactory:
    """Factory of the one-step delay unit used by :func:`with_transport_delay` (picklable)."""

    def __init__(self, channels: Sequence[Tuple[str, str]]):
        self.channels = list(channels)  # (name, unit)

    def __call__(self, name: str = "transport_delay"):
        names = [n for n, _ in self.channels]
        vs = [VarInfo(f"in_{n}", "Real", "input", u, f"{n} before the delay", 0.0) for n, u in self.channels]
        vs += [VarInfo(n, "Real", "output", u, f"{n} one step late", 0.0, ()) for n, u in self.channels]
        return PythonUnit(name, vs, lambda params: _DelayModel(names), description="one-step transport delay")


def with_transport_delay(system, unit_name: str, name: str = "transport_delay"):
    """A copy of ``system`` in which every connection leaving ``unit_name`` goes through a one-step delay.

    This is the all-simulation twin of swapping ``unit_name`` for hardware:
    the consumers see after step k what the unit output after step k-1
    (exactly the HardwareUnit's timing), so a hybrid run can be compared
    with it sample by sample.
    """
    s = system.copy()
    s.unit(unit_name)
    out_conns = [c for c in s.connections if c.src_unit == unit_name]
    if not out_conns:
        raise ValueError(f"unit '{unit_name}' has no outgoing connection to delay")
    _, variables = unit_variables(s.unit(unit_name))
    chans, seen = [], set()
    for c in out_conns:
        if c.src_var not in seen:
            seen.add(c.src_var)
            v = variables.get(c.src_var)
            chans.append((c.src_var, v.unit if v else ""))
    s.add_unit(name, factory=TransportDelayFactory(chans))
    s.connections = [c for c in s.connections if c.src_unit != unit_name]
    for n, _ in chans:
        s.connect(f"{unit_name}.{n}", f"{name}.in_{n}")
    for c in out_conns:
        s.connect(f"{name}.{c.src_var}", c.dst)
    return s


@register_kind("hardware")
def _hardware_kind(decl, fmu_dir=None, isolate=False, timeout=None) -> HardwareUnit:
    return unit_from_decl(decl)


def unit_from_decl(decl) -> HardwareUnit:
    """The engine's constructor for ``kind == "hardware"`` declarations."""
    if decl.factory is not None:
        return decl.factory()
    opts = dict(decl.options or {})
    channels = opts.pop("channels", None)
    opts.pop("model", None)
    if channels is None:
        raise ValueError(f"unit '{decl.name}': a hardware unit needs a channel map "
                         "(use vrtcosim.hil.unit.swap(system, name, url) or give channels=...)")
    if not decl.source:
        raise ValueError(f"unit '{decl.name}': a hardware unit needs the rig's URL as its source")
    return HardwareUnit(decl.name, decl.source, channels, **{k: v for k, v in opts.items() if k in _UNIT_OPTIONS})


__all__ = ["HardwareUnit", "HardwareFactory", "swap", "with_transport_delay", "infer_channels", "unit_from_decl", "unit_variables",
           "spec_variables", "slave_class", "split_url_options", "SAFE_INPUTS"]
