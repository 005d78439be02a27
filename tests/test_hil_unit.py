"""HardwareUnit against the rig emulator in a separate process, over real loopback links.

Each test drives the unit with a small loop of its own (the engine-level
hybrid run is in test_hil_hybrid.py).  Every wait in the code under test has
a timeout; pytest-timeout guards the tests themselves.
"""
from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hil_timing import T
from vrtcosim.engine.pacing import Pacer
from vrtcosim.hil.protocol import (
    COMMAND,
    ERROR,
    FLAG_SAFE,
    FLAG_WATCHDOG,
    HELLO,
    HELLO_ACK,
    MEASUREMENT,
    STOP,
    Channel,
    ChannelMap,
    ValuesCodec,
    encode,
    json_frame,
)
from vrtcosim.hil.rig import RigProcess, RigServer
from vrtcosim.hil.transport import open_link
from vrtcosim.hil.unit import HardwareUnit, spec_variables
from vrtcosim.units.api import UnitError
from vrtcosim_fmus.thruster.physics import ThrusterModel, ThrusterParams, thrust_series

pytestmark = [pytest.mark.timeout(60), pytest.mark.filterwarnings("ignore:real-time overrun:RuntimeWarning")]

MS = 1_000_000


def wd() -> float:
    """The rig's watchdog where it is not what a test is about (the emulator's default, 0.1 s, on an idle
    machine; more where this session measured stalls: tests/hil_timing.py)."""
    return T.watchdog(0.1)
OUTS = ("thrust_step_average", "thrust", "mean_thrust")
TMAP = ChannelMap("thruster", [Channel("voltage", "V")], [Channel(n, "N") for n in OUTS])


def thruster_unit(url, **kw) -> HardwareUnit:
    kw.setdefault("hello_timeout_s", 5.0)
    u = HardwareUnit("thruster", url, TMAP, variables=spec_variables("thruster"), **kw)
    return u


def start(u: HardwareUnit, params=None):
    u.setup(params or {}, 0, None)
    u.bind(["voltage"], list(OUTS))
    u.set_inputs([0.0])
    u.exit_initialization()


def drive(u: HardwareUnit, steps: int, voltage=5.0, pace: bool = False, k0: int = 0, h_ns: int = MS, hook=None):
    """Step the unit; returns the outputs after each step (rows)."""
    rows = []
    pacer = None
    if pace:
        pacer = Pacer(gc_off=False)
        pacer.start(k0 * h_ns)
    try:
        for k in range(k0, k0 + steps):
            if pacer:
                pacer.wait(k * h_ns)
            if hook:
                hook(k)
            u.set_inputs([voltage(k) if callable(voltage) else voltage])
            u.step(k * h_ns, h_ns)
            rows.append(list(u.get_outputs()))
    finally:
        if pacer:
            pacer.stop()
    return np.array(rows)


def samples_10khz(V: float, steps: int) -> np.ndarray:
    """The load cell's samples of the thruster from rest at a constant voltage: [steps, 10]."""
    t = np.arange(steps * 10) * 1e-4
    return thrust_series(ThrusterParams(), t, np.full(t.size, V))["thrust"].reshape(steps, 10)


# ---------------------------------------------------------------- the happy path
def test_measurements_are_the_10khz_load_cell_one_step_late():
    watchdog = wd()
    with RigProcess("--unit", "thruster", "--watchdog", str(watchdog)) as rig:
        u = thruster_unit(rig.url, deadline_s=0.5)  # not paced: a generous deadline keeps it deterministic
        start(u)
        rows = drive(u, 120, voltage=5.0)
        prov = u.provenance()
        u.free()
        log = rig.stop()
    # after step 0: the reading at rest; after step k >= 1: the mean of the 10 samples in [t_{k-1}, t_k)
    s = samples_10khz(5.0, 119)
    assert rows[0, 0] == 0.0
    np.testing.assert_allclose(rows[1:, 0], s.mean(axis=1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(rows[1:, 1], s[:, -1], rtol=0, atol=1e-12)  # 'thrust': the last reading
    # and the 10 kHz average is the exact step impulse of the FMU's physics within the rectangle rule's
    # error: |mean of 10 left samples - exact mean| <= dt/2 * max|dT/dt| with dt = 0.1 ms
    m = ThrusterModel()
    m.initialize(0.0, {"voltage": 5.0})
    exact = []
    for k in range(119):
        m.step(k * 1e-3, 1e-3, {"voltage": 5.0})
        exact.append(m.step_average)
    fine = thrust_series(ThrusterParams(), np.arange(119_000) * 1e-6, np.full(119_000, 5.0))["thrust"]
    dTdt = np.max(np.abs(np.diff(fine))) / 1e-6
    assert np.max(np.abs(rows[1:, 0] - exact)) <= 0.5e-4 * dTdt
    assert prov["frames"]["sent"] == 120 and prov["frames"]["received"] == 120
    assert prov["frames"]["lost"] == 0 and prov["rtt_s"]["p50"] > 0
    assert prov["rig"]["sample_rate_hz"] == 10000 and prov["rig"]["watchdog_s"] == watchdog
    assert "SAFE received" in log and "STOP received after 120 commands" in log


def test_parameters_reach_the_rig():
    with RigProcess("--unit", "thruster", "--watchdog", str(wd())) as rig:
        u = thruster_unit(rig.url, deadline_s=0.5)
        start(u, {"K_MC": 2.0, "pulsation": False})
        rows = drive(u, 30, voltage=5.0)
        ignored = u.provenance()["rig"]["ignored_parameters"]
        u.free()
    # f = K_MC V = 10 Hz: the dc model from rest, Tbar = Tss (1 - exp(-f t / tau*)), sampled at 10 kHz
    p = ThrusterParams(K_MC=2.0, pulsation=False)
    t = np.arange(29 * 10) * 1e-4
    s = thrust_series(p, t, np.full(t.size, 5.0))["thrust"].reshape(29, 10).mean(axis=1)
    np.testing.assert_allclose(rows[1:, 0], s, atol=1e-12)
    assert ignored == []


def test_other_units_can_be_served_vehicle():
    from vrtcosim_fmus.vehicle.physics import VehicleModel, VehicleParams

    cmap = ChannelMap("vehicle", [Channel("thrust", "N"), Channel("current_velocity", "m/s")],
                      [Channel("position", "m"), Channel("velocity", "m/s")])
    with RigProcess("--unit", "vehicle", "--watchdog", str(wd())) as rig:
        u = HardwareUnit("vehicle", rig.url, cmap, variables=spec_variables("vehicle"), deadline_s=0.5)
        u.setup({"mass": 5.0}, 0, None)
        u.bind(["thrust", "current_velocity"], ["position", "velocity"])
        rows = []
        for k in range(50):
            u.set_inputs([0.5, 0.1])
            u.step(k * MS, MS)
            rows.append(list(u.get_outputs()))
        u.free()
    m = VehicleModel(VehicleParams(mass=5.0))
    m.initialize(0.0, {})
    ref = [[0.0, 0.0]]
    for k in range(49):
        m.step(k * 1e-3, 1e-3, {"thrust": 0.5, "current_velocity": 0.1})
        ref.append([m.x, m.v])
    np.testing.assert_allclose(np.array(rows), np.array(ref), rtol=0, atol=1e-15)


@pytest.mark.parametrize("listen", ["pty://", "tcp://127.0.0.1:0"])
def test_serial_and_tcp_links(listen):
    with RigProcess("--unit", "thruster", "--listen", listen, "--watchdog", str(wd())) as rig:
        assert rig.url.startswith("serial://" if listen == "pty://" else "socket://")
        u = thruster_unit(rig.url, deadline_s=0.5)
        start(u)
        rows = drive(u, 40, voltage=5.0)
        u.free()
        log = rig.stop()
    np.testing.assert_allclose(rows[1:, 0], samples_10khz(5.0, 39).mean(axis=1), atol=1e-12)
    assert "SAFE received" in log


# ------------------------------------------------------------------- handshake
def test_rig_absent_is_a_clear_error_not_a_hang():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens: the kernel answers "port unreachable"
    u = thruster_unit(f"udp://127.0.0.1:{port}", hello_timeout_s=1.0)
    t = time.monotonic()
    with pytest.raises(UnitError, match="unit 'thruster': setup \\(HELLO\\) failed at t=0 s: .*refused"):
        start(u)
    assert time.monotonic() - t < 1.5
    u.free()


def test_silent_rig_times_out_at_hello():
    black_hole = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # receives, never answers
    black_hole.bind(("127.0.0.1", 0))
    try:
        u = thruster_unit(f"udp://127.0.0.1:{black_hole.getsockname()[1]}", hello_timeout_s=0.4)
        t = time.monotonic()
        with pytest.raises(UnitError, match=r"no answer from the rig at udp://127\.0\.0\.1:\d+ within 0\.4 s"):
            start(u)
        assert 0.35 < time.monotonic() - t < 1.5
        assert u.fatal
        u.free()
    finally:
        black_hole.close()


class _StallingRig(RigServer):
    """Answers the HELLO and its repeats, but stalls 60 ms once among the repeats (a descheduled rig)."""

    def _hello(self, fr, now, peer=None):
        self._n_hello = getattr(self, "_n_hello", 0) + 1
        if self._n_hello == 20:
            time.sleep(0.06)
        super()._hello(fr, now, peer)


def test_a_stall_longer_than_the_hold_at_the_hello_is_refused_before_the_first_step():
    rig = _StallingRig("thruster", "udp://127.0.0.1:0", quiet=True, watchdog=5.0)
    th = threading.Thread(target=rig.serve, kwargs={"max_s": 30.0}, daemon=True)
    th.start()
    try:
        u = thruster_unit(rig.url, hold_steps=10)
        start(u)
        with pytest.raises(UnitError, match=r"at t=0 s: the rig's round trip reached [\d.]+ ms among 100 probes at the "
                                            r"HELLO .*longer than the hold bridges \(10 steps of 1 ms\).* Use a "
                                            r"longer --step, a longer hold \(\?hold= in the rig URL\), --priority, "
                                            r"or a quieter machine; nothing was sent to the rig"):
            u.step(0, MS)
        assert u.stats["sent"] == 0 and max(u.provenance()["hello_rtt_s"]) >= 0.06
        u.free()
        # the same stall is bridged by a hold of 100 steps (100 ms): the run starts
        u = thruster_unit(rig.url, hold_steps=100, deadline_s=0.05)
        start(u)
        rig._n_hello = -1000
        drive(u, 5)
        assert u.stats["received"] == 5
        u.free()
    finally:
        rig.stop()
        th.join(5)


@pytest.mark.parametrize("cmap, params, msg", [
    (ChannelMap("thruster", ["voltage"], ["thrust_avg"]), {},
     r"'thruster' has no output 'thrust_avg' \(did you mean: .*thrust_step_average"),
    (ChannelMap("thruster", [Channel("voltage", "mV")], ["thrust"]), {},
     "input channel 'voltage': the master says unit 'mV', the rig measures 'V'"),
    (ChannelMap("vehicle", ["thrust"], ["position"]), {}, "this rig serves 'thruster', the master asked for 'vehicle'"),
    (TMAP, {"K_MC": -1.0}, "'K_MC' = -1.0 must be > 0"),
])
def test_hello_rejections_are_explained(cmap, params, msg):
    with RigProcess("--unit", "thruster") as rig:
        u = HardwareUnit("thruster", rig.url, cmap, hello_timeout_s=5.0)
        with pytest.raises(UnitError, match="the rig refused the session: HELLO rejected: " + msg):
            u.setup(params, 0, None)
        u.free()


# ---------------------------------------------------------------------- faults
def test_lost_frames_hold_then_safe_state_and_error():
    with RigProcess("--unit", "thruster", "--drop", "1", "--watchdog", str(wd())) as rig:
        u = thruster_unit(rig.url, deadline_s=0.01, hold_steps=3)
        start(u)
        with pytest.raises(UnitError, match=r"at t=0\.003 s: no valid measurement from the rig for 4 consecutive "
                                            r"steps \(deadline 10 ms, hold_steps=3; no valid measurement since "
                                            r"the start; 0 corrupted frames so far\); safe-state command sent"):
            drive(u, 10)
        assert u.fatal
        st = u.provenance()["frames"]
        assert st["missed"] == 4 and st["safe_acked"] == 1
        assert list(u.get_outputs()) == [0.0, 0.0, 0.0]  # the held initial reading
        u.free()
        log = rig.stop()
    assert "SAFE received" in log and "dropped 4" in log


def test_held_value_bridges_short_gaps():
    # drop 30 % of the answers: with a large hold_steps the run goes on and every received value is exact
    with RigProcess("--unit", "thruster", "--drop", "0.3", "--seed", "3", "--watchdog", str(wd())) as rig:
        u = thruster_unit(rig.url, deadline_s=0.02, hold_steps=100)
        start(u)
        rows = drive(u, 100)
        st = u.provenance()["frames"]
        u.free()
        log = rig.stop()
    n_drop = int(log.split("dropped ")[1].split(",")[0])
    assert 10 < n_drop < 60 and st["missed"] >= n_drop and st["received"] == 100 - st["missed"]
    exact = np.concatenate([[0.0], samples_10khz(5.0, 99).mean(axis=1)])
    fresh = np.isclose(rows[:, 0], exact, rtol=0, atol=1e-12)
    held = ~fresh
    # a held step repeats the previous step's output
    assert np.all(rows[1:, 0][held[1:]] == rows[:-1, 0][held[1:]])
    assert fresh.sum() >= st["received"] - 1


def test_corrupted_frames_are_rejected_and_counted():
    # the watchdog is not what this test is about: 2 s (or more, T) rides out a loaded machine's stalls (0.1 s did not
    # at load 8 on 2 cores: a stall between two COMMANDs tripped it)
    with RigProcess("--unit", "thruster", "--corrupt", "0.25", "--seed", "1", "--watchdog", str(T.watchdog(2.0))) as rig:
        u = thruster_unit(rig.url, deadline_s=0.02, hold_steps=100)
        start(u)
        rows = drive(u, 200)
        st = u.provenance()["frames"]
        u.free()
        log = rig.stop()
    n_bad = int(log.split("corrupted_out ")[1].split(",")[0])
    assert 20 < n_bad < 100
    assert st["corrupted"] == n_bad  # every corrupted frame detected
    assert st["missed"] >= n_bad and st["received"] == 200 - st["missed"]
    exact = np.concatenate([[0.0], samples_10khz(5.0, 199).mean(axis=1)])
    ok = np.isclose(rows[:, 0], exact, rtol=0, atol=1e-12)
    assert np.all(ok | np.r_[False, rows[1:, 0] == rows[:-1, 0]])  # never a garbled value


def test_late_frames_are_used_at_the_next_step_within_the_hold():
    # 5 ms steps: the rig's physics takes a fraction of a core that a loaded machine still gives it, so
    # its answers are late by its latency (15 ms: 3 steps), not by a CPU it lacks (1 kHz: 0.3 of a core)
    hold = T.hold(20, 5e-3)  # 3 steps of latency plus what this machine's stalls add: not what is tested
    with RigProcess("--unit", "thruster", "--latency", "0.015", "--watchdog", str(wd())) as rig:
        # the deadline is below the rig's latency on purpose: no margin check, the late frames are the test
        u = thruster_unit(rig.url, deadline_s=2.5e-3, hold_steps=hold, check_margin=False)
        start(u)
        rows = drive(u, 100, pace=True, h_ns=5 * MS)
        prov = u.provenance()
        u.free()
    st = prov["frames"]
    # the answers are late (15 ms against a 2.5 ms deadline; only a master descheduled past 15 ms finds
    # one in time), each late one is used once a step has passed, and what the unit outputs is always a true
    # measurement of an earlier step, never older than the hold.  All late answers arrive but those still in
    # flight when the loop ends (at most as many as the steps the value held aged); on loopback they come in
    # order, so none is overtaken by a newer one and every late one is used
    assert st["received"] + st["missed"] == 100 and st["missed"] >= 50
    assert 3 <= prov["staleness_max_steps"] <= hold and prov["hold_steps"] == hold
    assert st["late"] >= st["missed"] - prov["staleness_max_steps"] and st["late_used"] == st["late"]
    t = np.arange(99 * 50) * 1e-4  # the load cell's samples, 50 per 5 ms step
    exact = np.concatenate([[0.0], thrust_series(ThrusterParams(), t, np.full(t.size, 5.0))["thrust"].reshape(
        99, 50).mean(axis=1)])
    for k, r in enumerate(rows[:, 0]):  # the measurement of a step j <= k, at most hold + 1 steps before
        js = np.flatnonzero(np.isclose(exact[:k + 1], r, rtol=0, atol=1e-12))
        assert js.size and k - js.max() <= hold + 1, (k, r)


def test_late_frames_past_the_hold_end_in_safe_state():
    with RigProcess("--unit", "thruster", "--latency", "0.015", "--watchdog", str(wd())) as rig:
        u = thruster_unit(rig.url, deadline_s=2.5e-3, hold_steps=2, check_margin=False)
        start(u)
        # (the message says which way the hold ran out: nothing came, or a late answer came in between)
        with pytest.raises(UnitError, match=r"(3 consecutive steps|newest measurement is 3 steps old \(.*\)) "
                                            r"\(deadline 2\.5 ms, hold_steps=2"):
            drive(u, 100, pace=True, h_ns=5 * MS)
        st = u.provenance()["frames"]
        u.free()
    # (3 steps without an answer, or more when a late one came in between and reset the age)
    assert st["missed"] >= 3 and st["safe_acked"] == 1


class _HalfSpeedRig(RigServer):
    """Answers every COMMAND, but one answer per two COMMANDs: it falls behind the master for good."""

    def _send_measurement(self, data, now):
        self._held = getattr(self, "_held", []) + [data]
        if len(self._held) % 2 == 0:
            self._send_now(self._held[len(self._held) // 2 - 1])


def test_a_rig_falling_behind_ends_the_run_when_its_newest_measurement_is_older_than_the_hold():
    rig = _HalfSpeedRig("thruster", "udp://127.0.0.1:0", quiet=True, watchdog=5.0)
    th = threading.Thread(target=rig.serve, kwargs={"max_s": 30.0}, daemon=True)
    th.start()
    try:
        u = thruster_unit(rig.url, deadline_s=0.02, hold_steps=4, check_margin=False)
        start(u)
        with pytest.raises(UnitError, match=r"at t=0\.008 s: the rig's newest measurement is 5 steps old \(4 late "
                                            r"answers used since the last one on time: the rig answers, but later "
                                            r"than the steps go; .*: a longer --step, --priority, or a quieter "
                                            r"machine\) \(deadline 20 ms, hold_steps=4; .*safe-state command sent"):
            drive(u, 100)
        st = u.provenance()["frames"]
        u.free()
    finally:
        rig.stop()
        th.join(5)
    assert st["late_used"] == 4 and st["received"] == 0 and st["missed"] == 9


def test_rig_killed_mid_run_is_a_clear_error():
    with RigProcess("--unit", "thruster", "--watchdog", str(wd())) as rig:
        u = thruster_unit(rig.url, hold_steps=5, deadline_s=0.05)
        start(u)
        t = time.monotonic()
        with pytest.raises(UnitError, match="lost the link to the rig|no valid measurement from the rig"):
            drive(u, 2000, pace=True, hook=lambda k: rig.kill() if k == 100 else None)
        assert time.monotonic() - t < T.wall(1.0)  # killed at 0.1 s; detected within a few steps
        assert u.fatal
        t = time.monotonic()
        u.safe_state()  # on a dead link: returns, does not raise, does not hang
        u.free()
        assert time.monotonic() - t < T.wall(1.0)


def test_watchdog_fires_when_the_master_stops_sending():
    wd = T.watchdog(0.2)
    with RigProcess("--unit", "thruster", "--watchdog", str(wd)) as rig:
        u = thruster_unit(rig.url, hold_steps=T.hold(20, 1e-3), deadline_s=0.05)
        start(u)
        drive(u, 100, pace=True)  # 0.1 s at 5 V
        time.sleep(2.5 * wd)  # the master goes silent
        with pytest.raises(UnitError, match=r"the rig's watchdog tripped \(no valid COMMAND reached it within "
                                            + re.escape(f"{wd:g} s") + r"\); the rig is in its safe state"):
            u.step(100 * MS, MS)
        assert u.watchdog_tripped
        u.free()
        log = rig.stop()
    assert f"watchdog: no valid COMMAND for {wd:g} s -> safe state (voltage = 0)" in log


def test_watchdog_latches_and_the_thrust_decays():
    wd = T.watchdog(0.2)
    with RigProcess("--unit", "thruster", "--watchdog", str(wd), "--timebase", "wall") as rig:
        link = open_link(rig.url)
        try:
            hello = {"protocol": 2, "channels": ChannelMap("thruster", ["voltage"], ["mean_thrust"]).to_dict(),
                     "start_ns": 0}
            link.send(encode(json_frame(HELLO, hello, seq=42)))
            ack = link.recv(5.0)
            assert ack.type == HELLO_ACK and ack.seq == 42
            codec = ValuesCodec(1, token=ack.token)  # protocol 2: every frame carries the session token
            pacer = Pacer(gc_off=False)
            pacer.start(0)
            before = None
            for k in range(150):  # 0.15 s at 5 V: the mean thrust settles near Tss = 0.98 N
                pacer.wait(k * MS)
                link.send(codec.encode(COMMAND, [5.0], k, k * MS, MS, 0))
                f = link.recv(0.5)
                assert f.type == MEASUREMENT and not f.flags & FLAG_WATCHDOG
                before = f.values()[0]
            pacer.stop()
            assert 0.9 < before < 1.0
            report = link.recv(5 * wd)  # unsolicited: the rig says it went safe
            assert report is not None and report.flags & FLAG_WATCHDOG and report.flags & FLAG_SAFE
            time.sleep(0.1)
            after = []
            for k in range(150, 153):  # commands again at 5 V: ignored, the flags stay, the thrust decays
                link.send(codec.encode(COMMAND, [5.0], k, k * MS, MS, 0))
                f = link.recv(0.5)
                assert f.flags & FLAG_WATCHDOG and f.flags & FLAG_SAFE
                after.append(f.values()[0])
                time.sleep(0.05)
        finally:
            link.close()
    # with the voltage at zero, Tbar decays as T0/(1 + y0 t/(2 tau*))^2 (y0 = 20 Hz): ~0.08 T0 0.1 s after the trip
    assert after[0] < 0.6 * before and after[2] < after[1] < after[0]


def test_safe_state_on_free_and_terminate():
    with RigProcess("--unit", "thruster", "--watchdog", str(wd())) as rig:
        u = thruster_unit(rig.url, deadline_s=0.5)
        start(u)
        drive(u, 5)
        u.terminate()
        u.free()
        u.free()  # twice is fine
        log = rig.stop()
    assert log.count("SAFE received") == 1 and "STOP received" in log


def test_rig_ping_and_rig_cli_errors():
    cli = [sys.executable, "-c", "import sys; from vrtcosim.cli import main; sys.exit(main())"]
    with RigProcess("--unit", "thruster") as rig:
        r = subprocess.run(cli + ["rig-ping", rig.url, "--count", "20", "--outputs", "thrust",
                                  "--deadline", "0.5"],
                           capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    assert "round trip: p50" in r.stdout and "received 20" in r.stdout
    for args, msg in ((["--drop", "2"], "--drop 2.0 must be a probability"),
                      (["--watchdog", "0"], "--watchdog 0.0 must be > 0"),
                      (["--listen", "http://x:1"], "not supported")):
        r = subprocess.run(cli + ["rig", *args], capture_output=True, text=True, timeout=30)
        assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1


FIXTURE_MODELS = Path(__file__).resolve().parent / "models"


def test_the_rig_serves_the_models_of_the_registry_a_registered_one_included(monkeypatch):
    """`vrtcosim rig --unit` knows what the model registry knows: the test's fifth model, registered from
    outside the product, is served over a live session; an unknown name is one clear line."""
    from vrtcosim.units import models as M

    # registered as a user's package would be (the variable and the path), for this process and the rig's
    monkeypatch.setenv("VRTCOSIM_MODELS", "sensor_models")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(FIXTURE_MODELS), os.environ.get("PYTHONPATH", "")]))
    monkeypatch.syspath_prepend(str(FIXTURE_MODELS))
    try:
        cmap = ChannelMap("sensor", [Channel("position", "m")], [Channel("noise", "m")])
        with RigProcess("--unit", "sensor", "--watchdog", "5") as rig:
            u = HardwareUnit("sensor", rig.url, cmap, variables=spec_variables("sensor"), hello_timeout_s=5.0,
                             deadline_s=0.5, check_margin=False)
            u.setup({"noise_level": 0.0}, 0, None)
            u.bind(["position"], ["noise"])
            for k in range(5):
                u.set_inputs([0.1 * k])
                u.step(k * 1_000_000, 1_000_000)
            assert u.stats["received"] == 5 and list(u.get_outputs()) == [0.0]  # noise_level 0: no noise
            u.free()
            log = rig.stop()
        assert "drives 'sensor'" in log and "STOP received after 5 commands" in log
        with pytest.raises(ValueError, match=r"--unit 'snesor': no such model \(did you mean: sensor\?\) \(the "
                                             r"registered models: thruster, vehicle, controller, ocean, sensor\)"):
            RigServer("snesor", "udp://127.0.0.1:0")
    finally:
        monkeypatch.undo()
        M.registry()
    r = subprocess.run([sys.executable, "-m", "vrtcosim", "rig", "--unit", "sensor"], capture_output=True, text=True,
                       timeout=60)  # without the registration: not a model of this installation
    assert r.returncode == 2 and "invalid choice: 'sensor'" in r.stderr and "thruster" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


# ------------------------------------------------- a refused COMMAND is a reason, not silence
def _stop_session(u):  # the session ends under the master (as after a rig restart)
    u._link.send(encode(json_frame(STOP, {}, token=u._token)))


def _new_session(u):  # a HELLO carrying the token ends the session and opens another: the master's token is stale
    hello = {"protocol": 2, "channels": TMAP.to_dict(), "start_ns": 0}
    u._link.send(encode(json_frame(HELLO, hello, seq=77, token=u._token)))


def _nan_input(u):
    u.set_inputs([float("nan")])


def _two_values(u):
    u._codec = ValuesCodec(2, TMAP.fmt, token=u._token)
    u._in_vals = [1.0, 2.0]


def _untagged(u):  # with a key: a COMMAND of the session without its tag
    u._link.send(ValuesCodec(1, token=u._token).encode(COMMAND, [1.0], u._seq, 3 * MS, MS, 0))


@pytest.mark.parametrize("spoil, t_ns, reason, keyed", [
    (_stop_session, 3 * MS, r"COMMAND refused: no session \(it ended, or the rig was restarted\): send HELLO first",
     False),
    (_new_session, 3 * MS, r"COMMAND refused: its session token is not this session's \(a stale session: the rig was "
                           r"restarted or another HELLO opened a new one\); send HELLO", False),
    (_nan_input, 3 * MS, r"COMMAND refused: input channel 'voltage' is nan, not a finite number", False),
    (_two_values, 3 * MS, r"COMMAND refused: it carries 2 input values, the session's channel map has 1 \(voltage\)",
     False),
    (None, 10**12, r"COMMAND refused: t_ns 1000000000000 is more than 60 s past the rig's time 2000000", False),
    (_untagged, 3 * MS, r"COMMAND refused: no valid authentication tag \(this rig needs the shared key\)", True),
], ids=["no_session", "stale_token", "non_finite_value", "wrong_value_count", "too_far_ahead", "no_tag"])
def test_a_refused_command_reaches_the_master_as_its_reason(tmp_path, spoil, t_ns, reason, keyed):
    key = b"k" * 32
    args = ["--unit", "thruster", "--watchdog", "5"]
    if keyed:
        (tmp_path / "key").write_bytes(key)
        args += ["--key-file", str(tmp_path / "key")]
    with RigProcess(*args) as rig:
        dl = T.watchdog(0.5)  # long enough that an answer, not the deadline, ends the step
        u = thruster_unit(rig.url, deadline_s=dl, check_margin=False, key=key if keyed else None)
        start(u)
        drive(u, 3)
        if spoil is not None:
            spoil(u)
        t = time.monotonic()
        with pytest.raises(UnitError, match=rf"step failed at t={t_ns * 1e-9:g} s: the rig reported an error: "
                                            + reason):
            u.step(t_ns, MS)
        assert time.monotonic() - t < 0.9 * dl  # the answer, not the deadline running out
        assert u.fatal
        u.free()
        log = rig.stop()
    assert "Traceback" not in log


def test_a_command_from_another_peer_is_answered_to_it_and_the_session_goes_on():
    with RigProcess("--unit", "thruster", "--watchdog", "5") as rig:
        u = thruster_unit(rig.url, deadline_s=0.5, check_margin=False)
        start(u)
        drive(u, 3)
        other = open_link(rig.url)  # another local process that learnt the token
        try:
            other.send(ValuesCodec(1, token=u._token).encode(COMMAND, [9.0], 3, 3 * MS, MS, 0))
            fr = other.recv(2.0)
        finally:
            other.close()
        assert fr is not None and fr.type == ERROR and fr.token == u._token
        assert "COMMAND refused: this rig is in a session with another master" in fr.json()["message"]
        rows = drive(u, 3, k0=3)  # the session's own master is not disturbed
        assert u.stats["received"] == 6 and rows.shape == (3, 3)
        u.free()
