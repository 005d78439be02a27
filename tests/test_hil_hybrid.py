"""The paper's hybrid simulation (Sec. VI, Fig. 10) through the execution engine:
the emulated thruster (separate process, real loopback UDP, 10 kHz load cell)
drives the virtual vehicle/controller/ocean FMUs in real time.
"""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from vrtcosim.design import default_system
from vrtcosim.engine.execution import Execution, simulate
from vrtcosim.hil.rig import RigProcess
from vrtcosim.hil.unit import HardwareUnit, infer_channels, split_url_options, swap, with_transport_delay
from vrtcosim.units.api import UnitError

pytestmark = [pytest.mark.timeout(120), pytest.mark.filterwarnings("ignore:real-time overrun:RuntimeWarning")]

REC = ["vehicle.position", "vehicle.velocity", "vehicle.thrust", "controller.voltage", "ocean.current_velocity"]


@pytest.fixture(scope="module")
def system(built_fmus):
    return default_system(str(built_fmus["thruster"].parent), stop=2.0, step=1e-3)


def test_swap_infers_the_channel_map_from_the_connections(system):
    cm = infer_channels(system, "thruster")
    assert cm.model == "thruster"
    assert [(c.name, c.unit, c.safe) for c in cm.inputs] == [("voltage", "V", 0.0)]
    assert [(c.name, c.unit) for c in cm.outputs] == [("thrust_step_average", "N")]
    cm = infer_channels(system, "controller")
    assert cm.input_names == ["position", "thrust"] and cm.output_names == ["voltage"]
    cm = infer_channels(system, "vehicle", outputs=["velocity"])
    assert cm.input_names == ["thrust", "current_velocity"] and cm.output_names == ["position", "velocity"]
    s = system.copy()
    decl = swap(s, "thruster", "udp://127.0.0.1:5555?hold=3&deadline=0.0008&outputs=thrust,mean_thrust")
    assert decl.kind == "hardware" and decl.source == "udp://127.0.0.1:5555"
    outs = decl.options["channels"]["outputs"]
    assert [{k: c[k] for k in ("name", "unit")} for c in outs] == [{"name": n, "unit": "N"}
                                                                  for n in ("thrust", "mean_thrust", "thrust_step_average")]
    # protocol 2: each thrust channel declares its plausible range, admitting the slug peaks eta*T_max
    assert all(c["range"][0] == -c["range"][1] and c["range"][1] > 4 * 0.98 for c in outs)
    u = decl.factory()
    assert isinstance(u, HardwareUnit) and u.hold_steps == 3 and u.deadline_s == 0.0008 and u.real_time
    assert "K_MC" in u.variables()  # the replaced unit's parameters stay settable (bindings)
    assert [c.src + "->" + c.dst for c in s.connections] == [c.src + "->" + c.dst for c in system.connections]
    with pytest.raises(ValueError, match="unit 'thruster' has no variable 'thrust_avg'"):
        swap(system.copy(), "thruster", "udp://127.0.0.1:5555", outputs=["thrust_avg"])
    with pytest.raises(ValueError, match="'voltage' is an input, not an output"):
        swap(system.copy(), "thruster", "udp://127.0.0.1:5555", outputs=["voltage"])
    with pytest.raises(ValueError, match="hold=.x. must be an integer"):
        split_url_options("udp://h:1?hold=x")
    with pytest.raises(ValueError, match="unknown option"):
        swap(system.copy(), "thruster", "udp://127.0.0.1:5555", holdsteps=3)


def test_hybrid_run_tracks_the_all_fmu_run_with_the_same_transport_delay(system, tmp_path):
    ref = simulate(with_transport_delay(system, "thruster"), record=REC, interval=1e-3)
    ref_no_delay = simulate(system.copy(), record=REC, interval=1e-3)
    # noise and drift off.  This test is about the step semantics, not the timing: a deadline and a
    # watchdog far above any stall keep it exact on a machine whose cores other jobs saturate
    with RigProcess("--unit", "thruster", "--watchdog", "5") as rig:
        hy = system.copy()
        swap(hy, "thruster", rig.url, deadline_s=0.5)
        ex = Execution(hy, record=REC, interval=1e-3, output=tmp_path / "hybrid.csv")
        res = ex.run()
        ex.close()
    K = 2000
    assert res.shape == (K + 1,) and np.array_equal(res["time"], ref["time"])  # no row lost
    assert sum(1 for _ in open(tmp_path / "hybrid.csv")) == K + 2  # header + every row on disk
    side = json.loads((tmp_path / "hybrid.csv.json").read_text())
    assert side["outcome"] == "completed" and side["real_time"] is True
    assert side["realtime"]["steps"] == K + 1 and side["realtime"]["loadavg"] is not None
    fr = side["units"]["thruster"]["frames"]
    assert fr["sent"] == K and fr["received"] + fr["missed"] == K and fr["safe_acked"] >= 1
    assert fr["missed"] == 0
    # Tolerance.  The rig's thrust_step_average is the mean of 10 load-cell samples per 1 ms frame,
    # the FMU's the exact impulse: per frame they differ by at most the rectangle rule's dt/2 max|dT/dt|
    # (dt = 0.1 ms), i.e. 1/20 of a 1 ms step's thrust change, and the error alternates in sign over
    # each pulsation cycle, so it hardly moves the vehicle.  The one-step transport delay, by
    # contrast, shifts the thrust by a whole step's change every step.  So the hybrid must be within
    # a small fraction of the delay's own effect: 20 % of it for the thrust (4x the rectangle-rule
    # bound), 10 % for the position (measured: < 1 %).  A hybrid whose step semantics were off by a
    # step would be off by the whole effect and fail.
    D_x = np.max(np.abs(ref_no_delay["vehicle.position"] - ref["vehicle.position"]))
    D_T = np.max(np.abs(ref_no_delay["vehicle.thrust"] - ref["vehicle.thrust"]))
    dx = np.max(np.abs(res["vehicle.position"] - ref["vehicle.position"]))
    dT = np.max(np.abs(res["vehicle.thrust"] - ref["vehicle.thrust"]))
    assert D_x > 0 and D_T > 0
    assert dx < 0.1 * D_x, (dx, D_x)
    assert dT < 0.2 * D_T, (dT, D_T)
    dx0 = np.max(np.abs(res["vehicle.position"] - ref_no_delay["vehicle.position"]))
    assert dx0 > 0.5 * D_x  # and it is the delayed run the hybrid reproduces, not the undelayed one
    assert np.max(np.abs(np.diff(res["vehicle.position"]))) > 0  # the vehicle does move
    np.testing.assert_array_equal(res["ocean.current_velocity"], ref["ocean.current_velocity"])


def test_lost_frames_stop_the_run_in_safe_state_with_rows_written(system, tmp_path):
    with RigProcess("--unit", "thruster", "--drop", "0.5", "--seed", "2", "--watchdog", "5") as rig:
        hy = system.copy()
        swap(hy, "thruster", rig.url, hold_steps=2, check_margin=False)  # the losses are the test, not a stall
        out = tmp_path / "lost.csv"
        ex = Execution(hy, record=REC, interval=1e-3, output=out)
        # 3 steps without a fresh measurement: none came ("consecutive"), or only late ones (a loaded machine)
        with pytest.raises(UnitError, match=r"unit 'thruster': step failed at t=.* (no valid measurement from the "
                                            r"rig for 3 consecutive steps|the rig's newest measurement is 3 steps "
                                            r"old) .* safe-state command sent") as ei:
            ex.run()
        ex.close()
        log = rig.stop()
    assert ei.value.fatal
    rows = sum(1 for _ in open(out)) - 1
    assert rows == ex.k + 1 and rows == len(ex.rows) and 2 < rows < 2000  # the rows so far, all on disk
    side = json.loads(out.with_name("lost.csv.json").read_text())
    assert side["outcome"] == "failed" and ("3 consecutive steps" in side["message"]
                                            or "3 steps old" in side["message"])
    assert side["units"]["thruster"]["frames"]["safe_acked"] >= 1
    assert "SAFE received" in log


def test_rig_killed_mid_run_stops_the_engine_cleanly(system, tmp_path):
    with RigProcess("--unit", "thruster", "--watchdog", "5") as rig:
        hy = system.copy()
        swap(hy, "thruster", rig.url, deadline_s=0.05, hold_steps=10)  # the bound below: within a few steps
        kill = lambda ex, t_end_ns: rig.kill() if t_end_ns == 300_000_000 else None  # noqa: E731
        ex = Execution(hy, record=REC, interval=1e-3, output=tmp_path / "killed.csv", callbacks=[kill])
        with pytest.raises(UnitError, match="unit 'thruster'.*(lost the link to the rig|no valid measurement)"):
            ex.run()
        ex.close()
    assert 0.3 <= ex.time() < 0.35
    assert sum(1 for _ in open(tmp_path / "killed.csv")) - 1 == ex.k + 1


def test_ctrl_c_sends_the_safe_state_first(system, tmp_path):
    import os
    import signal

    from vrtcosim.engine.execution import Interrupted

    with RigProcess("--unit", "thruster", "--watchdog", "5") as rig:
        hy = system.copy()
        swap(hy, "thruster", rig.url, deadline_s=0.05)
        ctrl_c = lambda ex, t_end_ns: os.kill(os.getpid(), signal.SIGINT) if t_end_ns == 200_000_000 else None  # noqa
        out = tmp_path / "interrupted.csv"
        ex = Execution(hy, record=REC, interval=1e-3, output=out, callbacks=[ctrl_c])
        with pytest.raises(Interrupted):
            ex.run()
        ex.close()
        log = rig.stop()
    assert "SAFE received" in log and "STOP received" in log
    assert log.index("SAFE received") < log.index("STOP received")
    side = json.loads(out.with_name("interrupted.csv.json").read_text())
    assert side["outcome"] == "interrupted"
    assert sum(1 for _ in open(out)) - 1 == ex.k + 1 and 0.2 <= ex.time() < 0.21


def test_cli_run_with_swap(system, tmp_path, built_fmus):
    cli = [sys.executable, "-c", "import sys; from vrtcosim.cli import main; sys.exit(main())"]
    out = tmp_path / "cli.csv"
    with RigProcess("--unit", "thruster", "--watchdog", "5") as rig:
        r = subprocess.run(cli + ["run", "--real-time", "--swap", f"thruster={rig.url}?deadline=0.05&hold=100",
                                  "--stop", "0.5",
                                  "--fmu-dir", str(built_fmus["thruster"].parent), "--out", str(out),
                                  "--interval", "0.01"],
                           capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "real time: lateness p50" in r.stdout
    side = json.loads(out.with_name("cli.csv.json").read_text())
    assert side["outcome"] == "completed" and side["units"]["thruster"]["kind"] == "HardwareUnit"
    assert sum(1 for _ in open(out)) == 52
