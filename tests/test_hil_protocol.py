"""The HIL wire protocol: framing, CRC, stream resynchronisation, channel maps, transports."""
from __future__ import annotations

import os
import struct
import zlib

import pytest

from vrtcosim.hil import protocol as P
from vrtcosim.hil.transport import LinkError, listen_link, open_link


def _cmd(seq=7, vals=(1.5, -2.25)):
    return P.encode(P.values_frame(P.COMMAND, vals, seq=seq, t_ns=123_000_000, h_ns=1_000_000, clock_ns=99))


def test_round_trip_and_documented_layout():
    data = _cmd()
    assert data[:2] == b"\xa5\x5a" and data[2] == 2 and data[3] == P.COMMAND and data[4] == P.FMT_F64
    assert len(data) == P.HEADER_SIZE + 16 + 4 == 64
    (length,) = struct.unpack_from("<H", data, 6)
    assert length == 16
    seq, t, h, clk, token = struct.unpack_from("<IqqqQ", data, 8)
    assert (seq, t, h, clk, token) == (7, 123_000_000, 1_000_000, 99, 0)
    assert struct.unpack_from("<2d", data, 44) == (1.5, -2.25)
    assert struct.unpack_from("<I", data, 60)[0] == zlib.crc32(data[:60])
    f = P.decode(data)
    assert f.type == P.COMMAND and f.seq == 7 and list(f.values()) == [1.5, -2.25]


def test_fast_codec_equals_the_reference_encoder():
    c = P.ValuesCodec(2)
    assert c.encode(P.COMMAND, [1.5, -2.25], 7, 123_000_000, 1_000_000, 99) == _cmd()
    c4 = P.ValuesCodec(3, P.FMT_F32)
    f = P.decode(c4.encode(P.MEASUREMENT, [0.5, 1.0, 2.0], 1, 0, 0, 0, flags=P.FLAG_SAFE))
    assert f.fmt == P.FMT_F32 and list(f.values()) == [0.5, 1.0, 2.0] and f.flags == P.FLAG_SAFE


def test_crc_detects_every_single_bit_flip():
    data = bytearray(_cmd())
    for i in range(2, len(data)):  # a flipped magic byte is a sync loss, tested below
        for b in range(8):
            bad = bytearray(data)
            bad[i] ^= 1 << b
            with pytest.raises(P.ProtocolError):
                P.decode(bytes(bad))


@pytest.mark.parametrize("mutate, msg", [
    (lambda d: d[:10], "shorter"),
    (lambda d: b"XX" + d[2:], "bad magic"),
    (lambda d: d + b"\0", "does not match"),
])
def test_decode_errors_say_what_is_wrong(mutate, msg):
    with pytest.raises(P.ProtocolError, match=msg):
        P.decode(mutate(_cmd()))


def test_other_protocol_version_is_named():
    f = bytearray(_cmd())
    f[2] = 9
    body = bytes(f[:-4])
    with pytest.raises(P.ProtocolError, match="version 9"):
        P.decode(body + struct.pack("<I", zlib.crc32(body)))


def test_stream_decoder_resynchronises():
    good = [_cmd(seq=i, vals=(float(i), 0.0)) for i in range(6)]
    corrupted = bytearray(good[2])
    corrupted[40] ^= 0xFF
    stream = (b"\x00\xa5garbage\xa5" + good[0] + good[1] + b"\xa5\x5a\x01" + bytes(corrupted) + good[3]
              + good[4][:5])
    dec = P.FrameDecoder()
    got = []
    for i in range(0, len(stream), 3):  # arbitrary fragmentation
        got += dec.feed(stream[i:i + 3])
    got += dec.feed(good[4][5:] + good[5])
    assert [f.seq for f in got] == [0, 1, 3, 4, 5]
    assert dec.corrupted >= 1 and dec.skipped_bytes > 0


def test_channel_map_validation_and_mismatch_messages():
    cm = P.ChannelMap("thruster", [{"name": "voltage", "unit": "V"}], ["thrust_step_average"])
    assert cm.to_dict()["inputs"] == [{"name": "voltage", "unit": "V"}]
    assert P.ChannelMap.from_dict(cm.to_dict()) == cm
    with pytest.raises(P.ProtocolError, match="at least one output"):
        P.ChannelMap("thruster", ["voltage"], [])
    with pytest.raises(P.ProtocolError, match="listed twice"):
        P.ChannelMap("thruster", ["voltage", "voltage"], ["thrust"])
    with pytest.raises(P.ProtocolError, match="dtype"):
        P.ChannelMap("thruster", [], ["thrust"], dtype="i2")
    with pytest.raises(P.ProtocolError, match="unknown key"):
        P.ChannelMap.from_dict({"model": "thruster", "outputs": ["thrust"], "extra": 1})
    other = P.ChannelMap("thruster", [{"name": "voltage", "unit": "mV"}], ["thrust_step_average"])
    with pytest.raises(P.ProtocolError, match="input channel 'voltage': master unit 'V', rig unit 'mV'"):
        cm.check_against(other)
    with pytest.raises(P.ProtocolError, match="output channels differ"):
        cm.check_against(P.ChannelMap("thruster", [{"name": "voltage", "unit": "V"}], ["thrust"]))
    with pytest.raises(P.ProtocolError, match="serves model 'vehicle'"):
        cm.check_against(P.ChannelMap("vehicle", [], ["position"]))


def test_loop_transport_through_pyserial():
    link = open_link("loop://", timeout_s=0.5)
    try:
        for i in range(3):
            link.send(_cmd(seq=i))
        got = [link.recv(0.5) for _ in range(3)]
        assert [f.seq for f in got] == [0, 1, 2]
        assert link.recv(0.05) is None  # timeout, not a hang
    finally:
        link.close()


def test_pty_serial_transport():
    rig = listen_link("pty://")
    try:
        assert rig.url.startswith("serial:///dev/")
        master = open_link(rig.url, timeout_s=0.5)
        try:
            master.send(_cmd(seq=11))
            f = rig.recv(1.0)
            assert f is not None and f.seq == 11
            rig.send(_cmd(seq=12))
            f = master.recv(1.0)
            assert f is not None and f.seq == 12
            assert master.recv(0.02) is None
        finally:
            master.close()
    finally:
        rig.close()
        os.close(rig.slave_fd)


def test_tcp_transport_via_pyserial_socket_url():
    srv = listen_link("tcp://127.0.0.1:0")
    try:
        cli = open_link(srv.client_url, timeout_s=1.0)
        conn = srv.accept(2.0)
        assert conn is not None
        cli.send(_cmd(seq=3) + b"noise" + _cmd(seq=4))
        assert [conn.recv(1.0).seq, conn.recv(1.0).seq] == [3, 4]
        cli.close()
        with pytest.raises(LinkError, match="closed"):
            for _ in range(5):
                conn.recv(0.5)
        conn.close()
    finally:
        srv.close()


def test_udp_refused_is_a_link_error_and_bad_urls_are_named():
    s = listen_link("udp://127.0.0.1:0")
    url = s.url
    s.close()  # nothing listens there any more
    link = open_link(url)
    try:
        link.send(_cmd())
        with pytest.raises(LinkError, match="refused"):
            for _ in range(20):
                link.recv(0.05)
                link.send(_cmd())
    finally:
        link.close()
    with pytest.raises(ValueError, match="must look like"):
        open_link("127.0.0.1:5555")
    with pytest.raises(ValueError, match="HOST:PORT"):
        open_link("udp://127.0.0.1")
    with pytest.raises(ValueError, match="unknown serial option 'speed'"):
        open_link("serial:///dev/null?speed=9600")
    with pytest.raises(ValueError, match="not supported"):
        listen_link("http://x:1")


def test_corrupted_length_does_not_stall_the_stream():
    good = [_cmd(seq=i) for i in range(4)]
    bad = bytearray(good[1])
    bad[6:8] = struct.pack("<H", 4000)  # a length that would swallow the next frames
    dec = P.FrameDecoder()
    got = dec.feed(good[0] + bytes(bad) + good[2] + good[3])
    assert [f.seq for f in got] == [0, 2, 3]
    assert dec.corrupted >= 1
