"""The unit kinds behind the master's one interface: FMU (fmpy's C functions), Python/physics, isolated."""
from __future__ import annotations

import functools

import pytest

from vrtcosim.units.api import NS, UnitError, VarInfo
from vrtcosim.units.fmu import FmuUnit, convert, extracted, file_hash
from vrtcosim.units.isolated import IsolatedUnit
from vrtcosim.units.python import PhysicsUnit, PythonUnit

MS = 1_000_000  # ns


def _run(unit, n=50, h=10 * MS, thrust=1.5, current=0.1, params=None):
    unit.setup(params or {}, 0, n * h)
    unit.bind(["thrust", "current_velocity"], ["position", "velocity", "acceleration"])
    unit.set_inputs([thrust, current])
    unit.exit_initialization()
    rows = [tuple(unit.get_outputs())]
    for k in range(n):
        unit.set_inputs([thrust, current])
        unit.step(k * h, h)
        rows.append(tuple(unit.get_outputs()))
    return rows


def test_fmu_unit_reads_description_once_and_caches_extraction(vehicle_fmu):
    d1, md1, h1 = extracted(vehicle_fmu)
    d2, md2, h2 = extracted(vehicle_fmu)
    assert d1 == d2 and md1 is md2 and h1 == h2 == file_hash(vehicle_fmu)
    u = FmuUnit("vehicle", vehicle_fmu)
    v = u.variables()
    assert v["thrust"].causality == "input" and v["thrust"].unit == "N"
    assert v["position"].depends == ()  # state only
    assert {"thrust", "current_velocity"} <= set(v["acceleration"].depends)  # direct feedthrough
    prov = u.provenance()
    assert prov["sha256"] == h1 and prov["guid"] == md1.guid


def test_fmu_unit_matches_physics_unit_bit_for_bit(vehicle_fmu):
    """The FMU through the raw C calls and its physics in process give identical doubles."""
    fmu = FmuUnit("vehicle", vehicle_fmu)
    try:
        a = _run(fmu)
    finally:
        fmu.terminate()
        fmu.free()
    b = _run(PhysicsUnit("vehicle"))
    assert a == b
    assert a[-1][0] > 0  # it moved (thrust 1.5 N along +x, current 0.1 m/s)


def test_fmu_unit_parameter_errors_name_the_variable(vehicle_fmu):
    u = FmuUnit("veh", vehicle_fmu)
    with pytest.raises(ValueError, match=r"unit 'veh' has no variable 'mas' \(did you mean: mass\?\)"):
        u.setup({"mas": 1.0}, 0, None)
    with pytest.raises(ValueError, match=r"cannot set 'veh.position': it is an output"):
        u.setup({"position": 1.0}, 0, None)
    with pytest.raises(ValueError, match=r"'veh.mass' is Real; cannot set it to 'heavy'"):
        u.setup({"mass": "heavy"}, 0, None)
    u.free()


def test_type_conversion():
    b = VarInfo("p", "Boolean", "parameter")
    i = VarInfo("n", "Integer", "parameter")
    assert convert("u", b, "true") is True and convert("u", b, 0) is False
    assert convert("u", i, "3") == 3 and convert("u", i, 4.0) == 4
    with pytest.raises(ValueError, match="'u.n' is Integer; cannot set it to 2.5"):
        convert("u", i, 2.5)
    with pytest.raises(ValueError, match="'u.p' is Boolean"):
        convert("u", b, "maybe")


def test_bad_parameter_fails_at_initialization_with_the_fmus_message(vehicle_fmu):
    """The glue can only log a bad parameter (pythonfmu's exit_initialization returns OK): logged Error = failure."""
    u = FmuUnit("veh", vehicle_fmu)
    u.setup({"mass": -1.0}, 0, None)
    u.bind([], [])
    with pytest.raises(UnitError) as ei:
        u.exit_initialization()
    msg = str(ei.value)
    assert "unit 'veh'" in msg and "fmi2ExitInitializationMode" in msg and "'mass' = -1.0 must be > 0" in msg
    assert "\n" not in msg and not ei.value.fatal
    u.free()


def test_fmu_state_save_restore_and_reset(vehicle_fmu):
    u = FmuUnit("vehicle", vehicle_fmu)
    h = 10 * MS
    u.setup({}, 0, None)
    u.bind(["thrust", "current_velocity"], ["position", "velocity"])
    u.set_inputs([1.0, 0.0])
    u.exit_initialization()
    for k in range(20):
        u.step(k * h, h)
    saved = u.get_state()
    at20 = list(u.get_outputs())
    for k in range(20, 40):
        u.step(k * h, h)
    at40 = list(u.get_outputs())
    u.set_state(saved)
    assert list(u.get_outputs()) == at20
    for k in range(20, 40):
        u.step(k * h, h)
    assert list(u.get_outputs()) == at40  # the rollback repeats the future exactly
    data = saved.to_bytes()
    u.free_state(saved)
    u.set_state(data)  # serialized form
    assert list(u.get_outputs()) == at20
    u.reset()
    u.set_inputs([1.0, 0.0])
    u.exit_initialization()
    assert list(u.get_outputs()) == [0.0, 0.0]
    for k in range(20):
        u.step(k * h, h)
    assert list(u.get_outputs()) == at20  # reset + the same steps = the same state
    u.terminate()
    u.free()
    u.free()  # idempotent


def test_python_unit_protocol_and_errors():
    from vrtcosim_fmus.common.glue import real_input, real_output, real_param

    class Gain:
        def __init__(self, p):
            self.k = p["k"]

        def validate(self):
            if self.k < 0:
                raise ValueError(f"'k' = {self.k!r} must be >= 0")

        def initialize(self, t0, inputs):
            self.s = 0.0

        def step(self, t, h, inputs):
            self.s += h * inputs["u"]

        def outputs(self, inputs):
            return {"y": self.k * inputs["u"], "s": self.s}

    spec = [real_param("k", 2.0, "1", "gain"), real_input("u", 0.0, "1", "in"),
            real_output("y", "1", "k u", depends=("u",)), real_output("s", "1", "integral")]
    u = PythonUnit("g", spec, Gain)
    u.setup({"k": 3.0}, 0, None)
    u.bind(["u"], ["y", "s"])
    u.set_inputs([2.0])
    assert u.get_outputs() == [0.0, 0.0]  # before exit_initialization: start values (as the glue)
    u.exit_initialization()
    assert u.get_outputs() == [6.0, 0.0]
    u.set_inputs([1.0])
    assert u.get_outputs() == [3.0, 0.0]  # direct feedthrough refreshed lazily
    u.step(0, NS // 2)
    assert u.get_outputs() == [3.0, 0.5]
    u.set_inputs([float("nan")])
    with pytest.raises(UnitError, match=r"unit 'g': step failed at t=0.5 s: input 'u' is nan"):
        u.step(NS // 2, NS // 2)
    bad = PythonUnit("g2", spec, Gain)
    bad.setup({"k": -1.0}, 0, None)
    bad.bind([], [])
    with pytest.raises(UnitError, match=r"unit 'g2': exit_initialization failed at t=0 s: bad parameter: 'k' = -1.0"):
        bad.exit_initialization()


def test_isolated_unit_is_bit_identical_and_states_cross_the_pipe(vehicle_fmu):
    iso = IsolatedUnit("vehicle", functools.partial(FmuUnit, "vehicle", str(vehicle_fmu)), timeout=30)
    try:
        assert iso.variables()["thrust"].unit == "N"
        a = _run(iso)
        st = iso.get_state()
        assert isinstance(st, bytes)  # the FMU state, serialized in the child
        iso.step(50 * 10 * MS, 10 * MS)
        iso.set_state(st)
        assert tuple(iso.get_outputs()) == a[-1]
    finally:
        iso.free()
    assert not iso._proc.is_alive()
    b = _run(PhysicsUnit("vehicle"))
    assert a == b


def test_isolated_unit_reports_factory_errors():
    def broken():
        raise ValueError("no such model 'xyz'")

    with pytest.raises(ValueError, match="no such model 'xyz'"):
        IsolatedUnit("broken", broken, timeout=10)
