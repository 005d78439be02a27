"""A unit failing mid-run: clean stop, rows so far on disk, units freed, one-line message; Ctrl-C."""
from __future__ import annotations

import ctypes
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from vrtcosim.engine.execution import Execution, Manipulator, simulate
from vrtcosim.engine.recording import read_csv, read_sidecar
from vrtcosim.system import System
from vrtcosim.units.api import UnitError
from vrtcosim.units.python import PythonUnit
from vrtcosim_fmus.common.glue import real_output


class Ramp:
    """y = t (the time at the end of the last step); fails in the way asked for at t >= fail_at."""

    def __init__(self, p, how="raise", fail_at=0.5):
        self.how, self.fail_at = how, fail_at

    def initialize(self, t0, inputs):
        self.t = t0

    def step(self, t, h, inputs):
        if t >= self.fail_at - 1e-12:
            if self.how == "raise":
                raise RuntimeError("boom")
            if self.how == "exit":
                os._exit(3)
            if self.how == "segfault":
                import faulthandler

                faulthandler.disable()  # a deliberate crash: keep pytest's traceback dump out of the log
                ctypes.string_at(0)  # SIGSEGV
            if self.how == "hang":
                time.sleep(60)
        self.t = t + h

    def outputs(self, inputs):
        return {"y": self.t}


class Tracked(PythonUnit):
    freed = []

    def free(self):
        Tracked.freed.append(self.name)


def ramp(name, how="raise", fail_at=0.5):
    return Tracked(name, [real_output("y", "N", "ramp")], lambda p: Ramp(p, how, fail_at))


def _system(vehicle_fmu, how="raise", fail_at=0.5, isolated=False):
    s = System("fails")
    s.add_unit("ramp", factory=ramp, how=how, fail_at=fail_at, isolated=isolated)
    s.add_unit("vehicle", fmu=str(vehicle_fmu))
    s.connect("ramp.y", "vehicle.thrust")
    return s


def _check_rows_on_disk(csv, last_t, min_rows):
    data = read_csv(csv)
    assert len(data) >= min_rows
    assert data["time"][-1] <= last_t + 1e-12
    assert data["time"][-1] >= last_t - 0.0200001  # flushed up to the last record before the failure
    side = read_sidecar(csv)
    assert side["outcome"] == "failed" and side["rows"] == len(data)
    return data, side


def test_python_unit_failing_mid_run(vehicle_fmu, tmp_path):
    Tracked.freed.clear()
    csv = tmp_path / "r.csv"
    ex = Execution(_system(vehicle_fmu), stop=2.0, step=0.01, interval=0.01, output=csv)
    with pytest.raises(UnitError) as ei:
        ex.run()
    assert str(ei.value) == "unit 'ramp': step failed at t=0.5 s: RuntimeError: boom"
    data, side = _check_rows_on_disk(csv, 0.5, 51)
    assert side["message"] == str(ei.value)
    assert np.array_equal(ei.value.result["vehicle.position"], data["vehicle.position"])
    assert Tracked.freed == ["ramp"] and ex.units["vehicle"]._freed and ex.units["vehicle"]._c is None


def test_fmu_discard_mid_run_carries_the_fmus_message(vehicle_fmu, tmp_path):
    """Fault injection: NaN thrust from t = 0.3 s; the vehicle FMU discards the step and says why."""
    csv = tmp_path / "r.csv"
    nan_late = Manipulator("vehicle.thrust", lambda t, v: float("nan") if t >= 0.3 - 1e-12 else v)
    ex = Execution(_system(vehicle_fmu, fail_at=99.0), stop=2.0, step=0.01, output=csv, manipulators=[nan_late])
    with pytest.raises(UnitError) as ei:
        ex.run()
    msg = str(ei.value)
    assert msg == ("unit 'vehicle': fmi2DoStep failed at t=0.3 s: returned fmi2Discard: vehicle: input 'thrust' "
                   "is nan (must be a finite number) at t=0.3 s")
    assert not ei.value.fatal
    _check_rows_on_disk(csv, 0.3, 31)
    assert ex.units["vehicle"]._freed and ex.units["vehicle"]._c is None  # freed (no fmi2Terminate after it)


def test_bad_parameter_fails_before_the_first_step(vehicle_fmu, tmp_path):
    csv = tmp_path / "r.csv"
    s = _system(vehicle_fmu)
    s.units["vehicle"].parameters["mass"] = -2.0
    with pytest.raises(UnitError) as ei:
        simulate(s, stop=1.0, step=0.01, output=csv)
    assert "unit 'vehicle': fmi2ExitInitializationMode failed at t=0 s" in str(ei.value)
    assert "'mass' = -2.0 must be > 0" in str(ei.value)
    assert csv.read_text().splitlines() == ["time,ramp.y,vehicle.position,vehicle.velocity,vehicle.acceleration,"
                                            "vehicle.relative_velocity,vehicle.drag_force"]
    assert read_sidecar(csv)["outcome"] == "failed"


FATAL_FMU = '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

_GUARD = [globals(), globals()]  # pythonfmu 0.7.0 loader refcount (see vrtcosim.fmu_build.build.ENTRY_TEMPLATE)


class Fataler(Fmi2Slave):
    description = "test FMU: raises inside do_step at t >= fail_at, which pythonfmu turns into fmi2Fatal"

    def __init__(self, **kw):
        super().__init__(**kw)
        self.u = 0.0
        self.y = 0.0
        self.fail_at = 0.5
        self.register_variable(Real("u", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous))
        self.register_variable(Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous))
        self.register_variable(Real("fail_at", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))

    def do_step(self, t, h):
        if t >= self.fail_at - 1e-12:
            raise RuntimeError("deliberate failure inside the FMU")
        if abs(t - 0.1) < 1e-9:
            self.log(f"deliberate warning at t={t:.3f} s", Fmi2Status.warning)
        self.y = t + h
        return True
'''


@pytest.fixture(scope="session")
def fatal_fmu(tmp_path_factory):
    from pythonfmu import FmuBuilder

    d = tmp_path_factory.mktemp("fatal_fmu")
    (d / "fataler.py").write_text(FATAL_FMU)
    return FmuBuilder.build_FMU(d / "fataler.py", dest=d)


def test_fmi2fatal_stops_and_never_calls_the_fmu_again(fatal_fmu, vehicle_fmu, tmp_path):
    """Run in a fresh interpreter: the run must end with the message and the process must exit cleanly."""
    csv = tmp_path / "r.csv"
    script = textwrap.dedent(f"""
        import json
        from vrtcosim.system import System
        from vrtcosim.engine.execution import Execution
        from vrtcosim.units.api import UnitError
        s = System("fatal")
        s.add_unit("fataler", fmu={str(fatal_fmu)!r}, parameters={{"fail_at": 0.25}})
        s.add_unit("vehicle", fmu={str(vehicle_fmu)!r})
        s.connect("fataler.y", "vehicle.thrust")
        ex = Execution(s, stop=1.0, step=0.01, output={str(csv)!r})
        calls = []  # every way the unit reaches the FMU outside the hot path, and the hot path's error
        f = ex.units["fataler"]
        fn, call, error = f._fn, f._call, f._error
        f._fn = lambda name: (calls.append(name), fn(name))[1]
        f._call = lambda name, *a, **k: (calls.append(name), call(name, *a, **k))[1]
        f._error = lambda *a, **k: (calls.append("<error>"), error(*a, **k))[1]
        try:
            ex.run()
        except UnitError as e:
            print(json.dumps({{"msg": str(e), "fatal": e.fatal, "after": calls[calls.index("<error>") + 1:],
                              "vehicle_freed": ex.units["vehicle"]._freed}}))
    """)
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["fatal"] is True
    assert out["msg"].startswith("unit 'fataler': fmi2DoStep failed at t=0.25 s: returned fmi2Fatal: ")
    assert "deliberate failure inside the FMU" in out["msg"]
    assert out["after"] == []  # nothing after the fatal fmi2DoStep (the hot path's calls go straight to C)
    assert out["vehicle_freed"] is True
    _check_rows_on_disk(csv, 0.25, 26)


def test_fmu_warnings_reach_the_user_and_the_sidecar(fatal_fmu, vehicle_fmu, tmp_path):
    s = System("warns")
    s.add_unit("fataler", fmu=str(fatal_fmu), parameters={"fail_at": 99.0})
    s.add_unit("vehicle", fmu=str(vehicle_fmu))
    s.connect("fataler.y", "vehicle.thrust")
    lines = []
    simulate(s, stop=0.3, step=0.01, output=tmp_path / "w.csv", log=lines.append)
    assert lines == ["fataler: FMU warning: deliberate warning at t=0.100 s"]
    prov = read_sidecar(tmp_path / "w.csv")["units"]["fataler"]
    assert prov["messages_logged"] == {"Warning": 1}
    assert prov["last_warnings"] == ["[Warning] deliberate warning at t=0.100 s"]


@pytest.mark.parametrize("how,why", [("segfault", "killed by signal 11 (SIGSEGV)"), ("exit", "exited with status 3")])
def test_crashing_isolated_unit_does_not_take_the_master_down(vehicle_fmu, tmp_path, how, why):
    csv = tmp_path / "r.csv"
    ex = Execution(_system(vehicle_fmu, how=how, fail_at=0.2, isolated=True), stop=2.0, step=0.01, output=csv)
    with pytest.raises(UnitError) as ei:
        ex.run()
    e = ei.value
    assert e.fatal and e.unit == "ramp" and e.call == "step"
    assert str(e) == f"unit 'ramp': step failed at t=0.2 s: the child process died; child process {why}"
    _check_rows_on_disk(csv, 0.2, 21)
    assert ex.units["vehicle"]._freed


def test_hung_isolated_unit_times_out(vehicle_fmu, tmp_path):
    csv = tmp_path / "r.csv"
    ex = Execution(_system(vehicle_fmu, how="hang", fail_at=0.1, isolated=True), stop=1.0, step=0.01, output=csv,
                   timeout=1.0)
    t0 = time.monotonic()
    with pytest.raises(UnitError) as ei:
        ex.run()
    assert time.monotonic() - t0 < 20
    assert str(ei.value) == ("unit 'ramp': step failed at t=0.1 s: no answer from the child process within 1 s "
                             "(killed it)")
    assert not ex.units["ramp"]._proc.is_alive()
    _check_rows_on_disk(csv, 0.1, 11)


def test_ctrl_c_stops_at_the_end_of_a_step_and_writes_everything(built_fmus, fmu_dir, tmp_path):
    csv = tmp_path / "r.csv"
    cmd = [sys.executable, "-c", "import sys; from vrtcosim.cli import main; sys.exit(main())", "run", "--fmu-dir", str(fmu_dir), "--stop", "10000",
           "--interval", "0.01", "--out", str(csv), "--quiet"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # wait for rows on disk (the CSV is flushed every second)
            if csv.exists() and len(csv.read_text().splitlines()) > 5:
                break
            if p.poll() is not None:
                break
            time.sleep(0.2)
        assert p.poll() is None, p.stderr.read()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    assert "interrupted at t=" in err
    data = read_csv(csv)
    side = read_sidecar(csv)
    assert side["outcome"] == "interrupted" and side["rows"] == len(data) > 5
    t_end = side["time_reached"]
    assert data["time"][-1] == t_end  # the last row is the end of the last complete step
    assert 0 < t_end < 10000
    assert np.all(np.diff(data["time"]) > 0)
