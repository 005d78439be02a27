"""A rig that cannot be crashed: hostile HELLO/COMMAND fields answered with ERROR, random and structured
garbage thrown at a live rig for a bounded time, and a good session served afterwards."""
from __future__ import annotations

import json
import socket
import time

import numpy as np
import pytest

from hil_timing import T
from vrtcosim.hil.protocol import (
    COMMAND,
    ERROR,
    HELLO,
    SAFE,
    STOP,
    VERSION,
    Channel,
    ChannelMap,
    Frame,
    ValuesCodec,
    decode,
    encode,
    json_frame,
)
from vrtcosim.hil.rig import RigProcess, RigServer

MS5 = 5_000_000
FUZZ_S = 3.0  # the bounded time of the fuzz


def _hello(**over):
    cmap = ChannelMap("thruster", [Channel("voltage", "V", 0.0)], [Channel("mean_thrust", "N")])
    d = {"protocol": VERSION, "channels": cmap.to_dict(), "start_ns": 0, "rtf": 1.0, "master": "fuzz"}
    d.update(over)
    return d


def _udp(url):
    host, port = url.split("//")[1].rsplit(":", 1)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(2.0)
    return s, (host, int(port))


def _ask(s, addr, data: bytes) -> Frame:
    s.sendto(data, addr)
    return decode(s.recvfrom(70000)[0])


def _answer(s, addr, data: bytes, seq: int) -> Frame:
    """Send ``data`` and return the answer carrying ``seq``, skipping what the fuzz left in flight."""
    s.setblocking(False)
    try:
        while True:
            s.recvfrom(70000)
    except BlockingIOError:
        pass
    s.settimeout(T.watchdog(2.0))
    s.sendto(data, addr)
    end = time.monotonic() + T.watchdog(2.0)
    while True:
        s.settimeout(max(0.001, end - time.monotonic()))
        try:
            fr = decode(s.recvfrom(70000)[0])
        except ValueError:
            continue
        if fr.seq == seq:
            return fr


@pytest.fixture
def rig():
    with RigProcess("--unit", "thruster", "--watchdog", "0.5") as r:
        yield r


@pytest.fixture(scope="module")
def shared_rig():
    """One rig for the field cases (each ends its session with STOP): the rig must outlive them all."""
    with RigProcess("--unit", "thruster", "--watchdog", "0.5") as r:
        yield r
        assert r.alive()
        log = r.stop()
        assert "Traceback" not in log, log


@pytest.mark.parametrize("field, value, msg", [
    ("start_ns", "Infinity", "start_ns inf must be an integer number of nanoseconds"),
    ("start_ns", 1e300, "start_ns 1e+300 must be an integer"),
    ("start_ns", 2**70, "must be an integer number of nanoseconds within +-2**62"),
    ("start_ns", True, "start_ns True must be an integer"),
    ("rtf", -1, "rtf -1 must be a number in [1e-06, 1e+06]"),
    ("rtf", "NaN", "rtf nan must be a number"),
    ("rtf", "fast", "rtf 'fast' must be a number"),
    ("parameters", [1, 2], "parameters must be a JSON object"),
    ("parameters", {"K_MC": "Infinity"}, "parameter 'K_MC' = inf is not a valid Real"),
    ("parameters", {"K_MC": "12"}, "parameter 'K_MC' = '12' is not a valid Real"),
    ("parameters", {"K_MC": 1e308 * 10}, "is not a valid Real"),
    ("channels", "x", "HELLO rejected"),
    ("channels", {"inputs": 3}, "HELLO rejected"),
])
def test_hostile_hello_fields_are_answered_with_error_and_the_rig_serves_on(shared_rig, field, value, msg):
    rig = shared_rig
    s, addr = _udp(rig.url)
    try:
        text = json.dumps(_hello(**{field: value}))
        if value in ("Infinity", "NaN") or (isinstance(value, dict) and "Infinity" in value.values()):
            text = text.replace('"Infinity"', "Infinity").replace('"NaN"', "NaN")  # JSON's non-standard numbers
        fr = _ask(s, addr, encode(Frame(HELLO, payload=text.encode())))
        assert fr.type == ERROR and msg in fr.json()["message"], fr.json()
        ack = _ask(s, addr, encode(json_frame(HELLO, _hello())))  # still serving: a good HELLO opens a session
        assert ack.type != ERROR and ack.json()["protocol"] == VERSION
        s.sendto(encode(json_frame(STOP, {}, token=ack.token)), addr)
    finally:
        s.close()
    assert rig.alive()


def test_a_command_far_ahead_is_refused_with_a_reason_not_an_allocation(rig):
    s, addr = _udp(rig.url)
    try:
        ack = _ask(s, addr, encode(json_frame(HELLO, _hello())))
        codec = ValuesCodec(1, token=ack.token)
        fr = _ask(s, addr, codec.encode(COMMAND, [1.0], 1, 10**18, MS5, 0))  # 31 years of 10 kHz samples
        assert fr.type == ERROR and "more than 60 s past the rig's time" in fr.json()["message"], fr
        m = _ask(s, addr, codec.encode(COMMAND, [1.0], 2, MS5, MS5, 0))  # the session goes on
        assert m.type != ERROR and np.all(np.isfinite(m.values()))
    finally:
        s.close()
    assert rig.alive()


def test_rig_options_that_imply_what_the_loop_cannot_serve_are_refused():
    with pytest.raises(ValueError, match=r"--sample-rate 2000000000.0 must be in \(0, 1e\+06\] Hz"):
        RigServer("thruster", "udp://127.0.0.1:0", sample_rate=2e9)  # its sample period rounds to 0 ns
    with pytest.raises(ValueError, match="--latency 1e\\+300 s is longer than a minute"):
        RigServer("thruster", "udp://127.0.0.1:0", latency=1e300)


def _garbage(rng, token):
    """One datagram: random bytes, a truncated or bit-flipped good frame, or a frame with hostile fields."""
    codec = ValuesCodec(1, token=token)
    good = [encode(json_frame(HELLO, _hello())), codec.encode(COMMAND, [1.0], int(rng.integers(0, 2**31)), 0, MS5, 0),
            encode(json_frame(SAFE, {}, token=token)), encode(json_frame(HELLO, _hello(start_ns=int(2**63 - 1))))]
    kind = int(rng.integers(0, 6))
    if kind == 0:
        return rng.bytes(int(rng.integers(0, 2000)))
    b = bytearray(good[int(rng.integers(0, len(good)))])
    if kind == 1:
        return bytes(b[: int(rng.integers(0, len(b)))])
    if kind == 2:
        for _ in range(int(rng.integers(1, 4))):
            b[int(rng.integers(0, len(b)))] ^= 1 << int(rng.integers(0, 8))
        return bytes(b)
    if kind == 3:  # hostile JSON values in a well-formed HELLO
        v = rng.choice(["Infinity", "-Infinity", "NaN", "1e999", "[[[[[[[[[[]]]]]]]]]]", '"x"', "null", "-1",
                        "18446744073709551616", "{}"])
        key = rng.choice(["start_ns", "rtf", "parameters", "channels", "protocol"])
        text = json.dumps(_hello()).replace(f'"{key}": ', f'"{key}": {v}, "_was": ', 1)
        return encode(Frame(HELLO, payload=text.encode()))
    if kind == 4:  # a COMMAND with extreme times or values (structured: the CRC is right)
        t = int(rng.choice([0, -1, 2**62, -(2**62), 10**18]))
        val = float(rng.choice([0.0, 1e308, -1e308, 5.0]))
        return codec.encode(COMMAND, [val], int(rng.integers(0, 2**32)), t, int(rng.choice([0, MS5, 2**62])), 0)
    return encode(json_frame(int(rng.integers(0, 256)), {"x": 1}, token=token))


def test_fuzz_a_live_rig_then_serve_a_good_session(rig):
    rng = np.random.default_rng(2024)
    s, addr = _udp(rig.url)
    s.settimeout(0.0)
    n, end = 0, time.monotonic() + FUZZ_S
    try:
        token = 0
        while time.monotonic() < end:
            s.sendto(_garbage(rng, token), addr)
            n += 1
            try:
                while True:
                    fr = decode(s.recvfrom(70000)[0])
                    token = fr.token or token
            except (BlockingIOError, ValueError):
                pass
            if n % 50 == 0:
                time.sleep(0.001)  # a bounded rate: the kernel's receive buffer is not what is tested
        assert rig.alive(), "the rig died under the fuzz"
        s.settimeout(T.watchdog(2.0))
        time.sleep(0.5 + T.wall(0.1))  # the watchdog (0.5 s) ends a fuzz-opened session that was armed
        # one that never had a valid COMMAND is dropped after max(5 s, 10 watchdogs): retry the HELLO until then
        until = time.monotonic() + 5.0 + T.wall(1.0)
        while True:
            s.sendto(encode(json_frame(STOP, {}, token=token)), addr)
            ack = _answer(s, addr, encode(json_frame(HELLO, _hello(), seq=4242)), 4242)
            if ack.type != ERROR or time.monotonic() > until:
                break
            time.sleep(0.5)
        assert ack.type != ERROR, ack.json()
        codec = ValuesCodec(1, token=ack.token)
        m = None
        for k in range(1, 21):  # a good session: 20 COMMANDs, each answered with a MEASUREMENT
            m = _answer(s, addr, codec.encode(COMMAND, [1.0], k, k * MS5, MS5, 0), k)
            assert m.type != ERROR, m.json()
        s.sendto(encode(json_frame(STOP, {}, token=ack.token)), addr)
    finally:
        s.close()
    log = rig.stop()
    assert n > 500 and "Traceback" not in log, log[-2000:]


def test_after_an_outage_longer_than_the_window_the_session_resynchronises():
    rig = RigProcess("--unit", "thruster", "--watchdog", "5")  # an outage the watchdog rides out
    s, addr = _udp(rig.url)
    try:
        ack = _ask(s, addr, encode(json_frame(HELLO, _hello())))
        codec = ValuesCodec(1, token=ack.token)
        for k in range(1, 6):
            assert _ask(s, addr, codec.encode(COMMAND, [1.0], k, k * MS5, MS5, 0)).seq == k
        s.settimeout(T.watchdog(0.3))  # how long "no answer" is waited for
        s.sendto(codec.encode(COMMAND, [1.0], 1005, 1005 * MS5, MS5, 0), addr)  # one jump: refused, as before
        with pytest.raises(socket.timeout):
            s.recvfrom(70000)
        answers = []
        for k in range(300, 304):  # 300 steps lost (an outage), then the master's COMMANDs go on in order
            s.sendto(codec.encode(COMMAND, [1.0], k, k * MS5, MS5, 0), addr)
            try:
                answers.append(decode(s.recvfrom(70000)[0]).seq)
            except socket.timeout:
                pass
        assert answers == [302, 303], answers  # the third consecutive frame opens a fresh window
    finally:
        s.close()
        log = rig.stop()
    assert "resynchronised the session at COMMAND seq 302" in log, log


def test_sequence_numbers_wrap_modulo_2_32_on_the_rig():
    from types import SimpleNamespace

    from vrtcosim.hil.protocol import seq_ahead, seq_next

    assert seq_next(2**32 - 1) == 0 and seq_ahead(0, 2**32 - 1) == 1 and seq_ahead(2**32 - 1, 0) == -1
    r = RigServer("thruster", "udp://127.0.0.1:0", quiet=True)
    try:
        s = SimpleNamespace(peer=None, token=7, last_seq=2**32 - 2, resync=None)
        fr = SimpleNamespace(type=COMMAND, token=7, seq=1, verify=lambda key: True)
        assert r._authentic(s, fr, None) is None  # 3 ahead across the wrap: in the window
        fr.seq = 2**32 - 3  # behind: a replay, refused
        assert r._authentic(s, fr, None) == "sequence"
    finally:
        r.close()
