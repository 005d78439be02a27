"""The vrtcosim hardware-in-the-loop wire protocol (version 2).

More: docs/internals.md, section ``vrtcosim.hil.protocol``.
"""
from __future__ import annotations

import hashlib
import hmac
import json
import struct
import zlib
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from vrtcosim.errors import VrtcosimError

MAGIC = b"\xa5\x5a"
VERSION = 2
#: versions whose frames can be read (to answer an old peer with a message naming both versions)
READABLE_VERSIONS = (1, 2)

HELLO, HELLO_ACK, COMMAND, MEASUREMENT, SAFE, STOP, ERROR = 1, 2, 3, 4, 5, 6, 7
TYPE_NAMES = {HELLO: "HELLO", HELLO_ACK: "HELLO_ACK", COMMAND: "COMMAND", MEASUREMENT: "MEASUREMENT",
              SAFE: "SAFE", STOP: "STOP", ERROR: "ERROR"}

FMT_JSON, FMT_F32, FMT_F64 = 0, 4, 8
_DTYPES = {FMT_F32: np.dtype("<f4"), FMT_F64: np.dtype("<f8")}
DTYPE_FMT = {"f4": FMT_F32, "float32": FMT_F32, "f8": FMT_F64, "float64": FMT_F64}

FLAG_WATCHDOG, FLAG_SAFE, FLAG_SATURATED, FLAG_TAG = 1, 2, 4, 0x80

_HEADER_V1 = struct.Struct("<2sBBBBHIqqq")
_HEADER = struct.Struct("<2sBBBBHIqqqQ")
HEADER_SIZES = {1: _HEADER_V1.size, 2: _HEADER.size}  # 36, 44
HEADER_SIZE = _HEADER.size
CRC_SIZE = 4
TAG_SIZE = 16
MAX_PAYLOAD = 0xFFFF
MAX_FRAME = HEADER_SIZE + MAX_PAYLOAD + TAG_SIZE + CRC_SIZE
#: sequence numbers are 32-bit and wrap (49.7 days at 1 kHz): compare them with seq_ahead, never with <
SEQ_MOD = 1 << 32


def seq_next(seq: int) -> int:
    return (seq + 1) % SEQ_MOD


def seq_ahead(a: int, b: int) -> int:
    """How far ``a`` is ahead of ``b`` modulo 2**32, in (-2**31, 2**31] (negative: behind)."""
    d = (a - b) % SEQ_MOD
    return d - SEQ_MOD if d > SEQ_MOD // 2 else d


#: bounds on a HELLO / HELLO_ACK: payload bytes and JSON nesting depth
MAX_HELLO = 16384
MAX_JSON_DEPTH = 8


def mac(key: bytes, body: bytes) -> bytes:
    """The frame tag: HMAC-SHA256 of ``body`` under ``key``, truncated to 16 bytes."""
    return hmac.new(key, body, hashlib.sha256).digest()[:TAG_SIZE]


def _depth(x, limit: int, d: int = 0) -> int:
    if d > limit:
        return d
    if isinstance(x, dict):
        return max([_depth(v, limit, d + 1) for v in x.values()] or [d + 1])
    if isinstance(x, list):
        return max([_depth(v, limit, d + 1) for v in x] or [d + 1])
    return d


class ProtocolError(VrtcosimError, ValueError):
    """A frame or channel map that does not follow the protocol."""


@dataclass
class Frame:
    type: int
    seq: int = 0
    t_ns: int = 0
    h_ns: int = 0
    clock_ns: int = 0
    flags: int = 0
    fmt: int = FMT_JSON
    payload: bytes = b""
    token: int = 0
    version: int = VERSION
    tag: Optional[bytes] = None
    body: bytes = b""  # the bytes the tag covers (set by decode)

    def verify(self, key: Optional[bytes]) -> bool:
        """True if the frame carries the right tag for ``key`` (or no key is in use)."""
        if not key:
            return True
        return self.tag is not None and hmac.compare_digest(self.tag, mac(key, self.body))

    @property
    def type_name(self) -> str:
        return TYPE_NAMES.get(self.type, f"type {self.type}")

    def values(self) -> np.ndarray:
        """The payload as float64 values (COMMAND / MEASUREMENT / SAFE)."""
        dt = _DTYPES.get(self.fmt)
        if dt is None:
            raise ProtocolError(f"{self.type_name} frame has payload format {self.fmt}, not float values")
        if len(self.payload) % dt.itemsize:
            raise ProtocolError(f"{self.type_name} payload of {len(self.payload)} bytes is not a whole number "
                                f"of {dt.itemsize}-byte values")
        return np.frombuffer(self.payload, dtype=dt).astype(np.float64)

    def json(self) -> Any:
        """The JSON payload (at most MAX_HELLO bytes, nested at most MAX_JSON_DEPTH deep)."""
        if self.fmt != FMT_JSON:
            raise ProtocolError(f"{self.type_name} frame has payload format {self.fmt}, not JSON")
        if len(self.payload) > MAX_HELLO:
            raise ProtocolError(f"{self.type_name} JSON payload of {len(self.payload)} bytes exceeds {MAX_HELLO}")
        try:
            obj = json.loads(self.payload.decode("utf-8")) if self.payload else {}
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
            raise ProtocolError(f"{self.type_name} frame has malformed JSON payload: {e}") from None
        if _depth(obj, MAX_JSON_DEPTH) > MAX_JSON_DEPTH:
            raise ProtocolError(f"{self.type_name} JSON payload is nested deeper than {MAX_JSON_DEPTH}")
        return obj


def encode(frame: Frame, key: Optional[bytes] = None, version: int = VERSION) -> bytes:
    """Frame -> bytes (header, payload, tag if ``key``, CRC-32); ``version=1`` only to answer old peers."""
    n = len(frame.payload)
    if n > MAX_PAYLOAD:
        raise ProtocolError(f"payload of {n} bytes exceeds the protocol's {MAX_PAYLOAD}")
    flags = (frame.flags | (FLAG_TAG if key else 0)) & 0xFF
    fields = (MAGIC, version, frame.type, frame.fmt, flags, n, frame.seq & 0xFFFFFFFF,
              int(frame.t_ns), int(frame.h_ns), int(frame.clock_ns))
    head = _HEADER_V1.pack(*fields) if version == 1 else _HEADER.pack(*fields, int(frame.token) & (2**64 - 1))
    body = head + bytes(frame.payload)
    if key and version != 1:
        body += mac(key, body)
    return body + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)


def frame_size(ver: int, flags: int, n: int) -> int:
    return HEADER_SIZES[ver] + n + (TAG_SIZE if (ver != 1 and flags & FLAG_TAG) else 0) + CRC_SIZE


def decode(data: bytes) -> Frame:
    """Bytes of exactly one frame (a datagram) -> Frame; ProtocolError says what is wrong.

    Frames of every version in READABLE_VERSIONS decode (``.version`` says which): the receiver
    refuses an old peer by name instead of dropping its frames as garbage.
    """
    if len(data) < HEADER_SIZES[1] + CRC_SIZE:
        raise ProtocolError(f"frame of {len(data)} bytes is shorter than the {HEADER_SIZES[1] + CRC_SIZE}-byte minimum")
    if data[:2] != MAGIC:
        raise ProtocolError(f"bad magic {bytes(data[:2]).hex()} (expected {MAGIC.hex()})")
    ver = data[2]
    if ver not in READABLE_VERSIONS:
        raise ProtocolError(f"protocol version {ver} (this side speaks version {VERSION})")
    hs = HEADER_SIZES[ver]
    if len(data) < hs + CRC_SIZE:
        raise ProtocolError(f"frame of {len(data)} bytes is shorter than the {hs + CRC_SIZE}-byte minimum")
    if ver == 1:
        magic, ver, typ, fmt, flags, n, seq, t_ns, h_ns, clk = _HEADER_V1.unpack_from(data, 0)
        token = 0
    else:
        magic, ver, typ, fmt, flags, n, seq, t_ns, h_ns, clk, token = _HEADER.unpack_from(data, 0)
    total = frame_size(ver, flags, n)
    if len(data) != total:
        raise ProtocolError(f"frame length {len(data)} does not match its declared payload of {n} bytes")
    (crc,) = struct.unpack_from("<I", data, total - CRC_SIZE)
    if crc != (zlib.crc32(data[: total - CRC_SIZE]) & 0xFFFFFFFF):
        raise ProtocolError("CRC-32 mismatch (corrupted frame)")
    tag = bytes(data[hs + n: hs + n + TAG_SIZE]) if total - CRC_SIZE > hs + n else None
    return Frame(type=typ, seq=seq, t_ns=t_ns, h_ns=h_ns, clock_ns=clk, flags=flags, fmt=fmt,
                 payload=bytes(data[hs: hs + n]), token=token, version=ver, tag=tag, body=bytes(data[: hs + n]))


class FrameDecoder:
    """Finds frames in a byte stream (serial/TCP), resynchronising after corruption.

    ``feed(data)`` returns the complete, valid frames found so far.  A
    candidate is dropped (advance one byte past its magic, scan again) when its
    header is implausible (version, type, format, ``length > max_payload``) or
    its CRC fails; and while a candidate is still incomplete, a complete valid
    frame found further on proves it junk (a corrupted length field must not
    stall the stream).  ``corrupted`` counts dropped candidates,
    ``skipped_bytes`` the bytes thrown away.
    """

    def __init__(self, max_payload: int = 8192):
        self._buf = bytearray()
        self.max_payload = int(max_payload)
        self.corrupted = 0
        self.skipped_bytes = 0

    def _plausible(self, buf, i: int) -> Optional[int]:
        """Total length of the candidate at i if its header is plausible (header must be complete)."""
        ver = buf[i + 2]
        if ver not in READABLE_VERSIONS or buf[i + 3] not in TYPE_NAMES or buf[i + 4] not in (FMT_JSON, FMT_F32,
                                                                                             FMT_F64):
            return None
        n = buf[i + 6] | (buf[i + 7] << 8)
        if n > self.max_payload:
            return None
        return frame_size(ver, buf[i + 5], n)

    def _valid_at(self, buf, j: int) -> bool:
        if len(buf) - j < 8:
            return False
        total = self._plausible(buf, j)
        if total is None or len(buf) - j < total:
            return False
        try:
            decode(bytes(buf[j:j + total]))
            return True
        except ProtocolError:
            return False

    def feed(self, data: bytes) -> List[Frame]:
        buf = self._buf
        buf += data
        out: List[Frame] = []
        while True:
            i = buf.find(MAGIC)
            if i < 0:
                keep = 1 if buf[-1:] == MAGIC[:1] else 0
                self.skipped_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                return out
            if i:
                self.skipped_bytes += i
                del buf[:i]
            if len(buf) < 8:  # the fields _plausible reads
                return out
            total = self._plausible(buf, 0)
            if total is None:
                self._drop()
                continue
            if len(buf) < total:
                j = buf.find(MAGIC, 1)
                while j >= 0 and not self._valid_at(buf, j):
                    j = buf.find(MAGIC, j + 1)
                if j < 0:
                    return out
                self.corrupted += 1
                self.skipped_bytes += j
                del buf[:j]
                continue
            try:
                out.append(decode(bytes(buf[:total])))
                del buf[:total]
            except ProtocolError:
                self._drop()

    def _drop(self):
        self.corrupted += 1
        self.skipped_bytes += 1
        del self._buf[:1]

    def pending(self) -> int:
        return len(self._buf)


# ------------------------------------------------------------------ builders
def json_frame(typ: int, obj: Any, seq: int = 0, flags: int = 0, clock_ns: int = 0, t_ns: int = 0,
               token: int = 0) -> Frame:
    data = json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("utf-8")
    return Frame(type=typ, seq=seq, flags=flags, clock_ns=clock_ns, t_ns=t_ns, fmt=FMT_JSON, payload=data,
                 token=token)


def values_frame(typ: int, values: Sequence[float], seq: int, t_ns: int, h_ns: int, clock_ns: int,
                 flags: int = 0, fmt: int = FMT_F64, token: int = 0) -> Frame:
    return Frame(type=typ, seq=seq, t_ns=t_ns, h_ns=h_ns, clock_ns=clock_ns, flags=flags, fmt=fmt,
                 payload=np.asarray(values, dtype=_DTYPES[fmt]).tobytes(), token=token)


class ValuesCodec:
    """Fast encoder for the per-step COMMAND/MEASUREMENT frames (preallocated struct)."""

    def __init__(self, n_values: int, fmt: int = FMT_F64, token: int = 0, key: Optional[bytes] = None):
        if fmt not in _DTYPES:
            raise ProtocolError(f"payload format {fmt} is not a float format (4 or 8)")
        self.n = int(n_values)
        self.fmt = fmt
        self.token = int(token) & (2**64 - 1)
        self.key = key or None
        code = "f" if fmt == FMT_F32 else "d"
        self._s = struct.Struct(f"<2sBBBBHIqqqQ{self.n}{code}")
        self._plen = self.n * _DTYPES[fmt].itemsize

    def encode(self, typ: int, values: Sequence[float], seq: int, t_ns: int, h_ns: int, clock_ns: int,
               flags: int = 0) -> bytes:
        if self.key:
            flags |= FLAG_TAG
        body = self._s.pack(MAGIC, VERSION, typ, self.fmt, flags, self._plen, seq & 0xFFFFFFFF, t_ns, h_ns,
                            clock_ns, self.token, *values)
        if self.key:
            body += mac(self.key, body)
        return body + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)


# -------------------------------------------------------------- channel map
@dataclass(frozen=True)
class Channel:
    """One value of a frame: a unit variable, its unit, and (inputs) its safe value."""

    name: str
    unit: str = ""
    safe: float = 0.0
    start: Optional[float] = None
    #: (outputs) the plausible measurement range [lo, hi]; a reading outside it is a fault
    range: Optional[tuple] = None

    def to_dict(self) -> Dict[str, Any]:
        d: Dict[str, Any] = {"name": self.name, "unit": self.unit}
        if self.safe != 0.0:
            d["safe"] = self.safe
        if self.start is not None:
            d["start"] = self.start
        if self.range is not None:
            d["range"] = [float(self.range[0]), float(self.range[1])]
        return d

    @classmethod
    def from_any(cls, x) -> "Channel":
        if isinstance(x, Channel):
            return x
        if isinstance(x, str):
            return cls(x)
        if isinstance(x, dict) and isinstance(x.get("name"), str) and x["name"]:
            unknown = set(x) - {"name", "unit", "safe", "start", "range"}
            if unknown:
                raise ProtocolError(f"channel {x['name']!r}: unknown key(s) {', '.join(sorted(unknown))}")
            try:
                safe = float(x.get("safe", 0.0))
                start = None if x.get("start") is None else float(x["start"])
                rng = None if x.get("range") is None else (float(x["range"][0]), float(x["range"][1]))
            except (TypeError, ValueError, IndexError, KeyError):
                raise ProtocolError(f"channel {x['name']!r}: 'safe'/'start'/'range' must be numbers") from None
            if rng is not None and not (rng[0] <= rng[1]):
                raise ProtocolError(f"channel {x['name']!r}: range {list(rng)} is empty")
            return cls(x["name"], str(x.get("unit", "")), safe, start, rng)
        raise ProtocolError(f"channel {x!r} must be a name or {{'name': ..., 'unit': ..., 'safe': ...}}")


@dataclass
class ChannelMap:
    """Which variables a frame carries, in which order.

    ``model``: what the rig is (``"thruster"``, ``"vehicle"``, ...; the
    emulator serves that unit's physics).  ``inputs``: the COMMAND payload
    (master -> rig), with the safe value the rig applies on SAFE or when its
    watchdog trips.  ``outputs``: the MEASUREMENT payload (rig -> master).
    ``dtype``: ``"f8"`` (float64, default) or ``"f4"`` (float32, for slow serial links).
    """

    model: str
    inputs: List[Channel] = field(default_factory=list)
    outputs: List[Channel] = field(default_factory=list)
    dtype: str = "f8"

    def __post_init__(self):
        self.inputs = [Channel.from_any(c) for c in self.inputs]
        self.outputs = [Channel.from_any(c) for c in self.outputs]
        if self.dtype not in DTYPE_FMT:
            raise ProtocolError(f"channel map dtype {self.dtype!r} must be 'f8' or 'f4'")
        for kind, chans in (("input", self.inputs), ("output", self.outputs)):
            names = [c.name for c in chans]
            dup = {n for n in names if names.count(n) > 1}
            if dup:
                raise ProtocolError(f"channel map: {kind} channel(s) {', '.join(sorted(dup))} listed twice")
        if not self.outputs:
            raise ProtocolError("channel map: at least one output channel (measured by the rig) is needed")
        size = max(len(self.inputs), len(self.outputs)) * _DTYPES[self.fmt].itemsize
        if size > MAX_PAYLOAD:
            raise ProtocolError("channel map: too many channels for one frame")

    @property
    def fmt(self) -> int:
        return DTYPE_FMT[self.dtype]

    @property
    def input_names(self) -> List[str]:
        return [c.name for c in self.inputs]

    @property
    def output_names(self) -> List[str]:
        return [c.name for c in self.outputs]

    @property
    def safe_values(self) -> List[float]:
        return [c.safe for c in self.inputs]

    def to_dict(self) -> Dict[str, Any]:
        return {"model": self.model, "dtype": self.dtype, "inputs": [c.to_dict() for c in self.inputs],
                "outputs": [c.to_dict() for c in self.outputs]}

    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "ChannelMap":
        if isinstance(d, ChannelMap):
            return d
        if not isinstance(d, dict) or not isinstance(d.get("model"), str):
            raise ProtocolError("channel map must be a dict with 'model', 'inputs', 'outputs'")
        unknown = set(d) - {"model", "inputs", "outputs", "dtype"}
        if unknown:
            raise ProtocolError(f"channel map: unknown key(s) {', '.join(sorted(unknown))}")
        return cls(d["model"], list(d.get("inputs", [])), list(d.get("outputs", [])), d.get("dtype", "f8"))

    def check_against(self, other: "ChannelMap") -> None:
        """Raise ProtocolError naming the first channel on which the two maps disagree (names, order, units)."""
        if other.model != self.model:
            raise ProtocolError(f"the rig serves model {other.model!r}, the master expects {self.model!r}")
        if other.dtype != self.dtype:
            raise ProtocolError(f"the rig uses dtype {other.dtype!r}, the master {self.dtype!r}")
        for kind, mine, theirs in (("input", self.inputs, other.inputs), ("output", self.outputs, other.outputs)):
            if [c.name for c in mine] != [c.name for c in theirs]:
                raise ProtocolError(f"{kind} channels differ: master {[c.name for c in mine]}, "
                                    f"rig {[c.name for c in theirs]}")
            for a, b in zip(mine, theirs):
                if a.unit and b.unit and a.unit != b.unit:
                    raise ProtocolError(f"{kind} channel '{a.name}': master unit {a.unit!r}, rig unit {b.unit!r}")


__all__ = [n for n in dir() if not n.startswith("_")]
