"""Everything wrong with a system is a clear one-line error before anything runs."""
from __future__ import annotations

import pytest

from vrtcosim.engine.execution import Execution, Manipulator
from vrtcosim.system import Binding, System, SystemError_
from vrtcosim.units.api import VarInfo
from vrtcosim.units.python import PythonUnit
from vrtcosim_fmus.common.glue import Var


class Feed:
    def __init__(self, p):
        self.p = p

    def initialize(self, t0, inputs):
        pass

    def step(self, t, h, inputs):
        pass

    def outputs(self, inputs):
        return {"y": 2.0 * inputs.get("u", 0.0), "s": 0.0, "n": 1}


def feed(name, depends=("u",)):
    """y depends directly on u (feedthrough); s is state-only."""
    state_only = None if depends is None else ()  # None: no dependencies declared = all inputs
    return PythonUnit(name, [VarInfo("u", "Real", "input", "m", "in", 0.0),
                             VarInfo("y", "Real", "output", "m", "2u", depends=depends),
                             VarInfo("s", "Real", "output", "m", "state", depends=state_only),
                             VarInfo("n", "Integer", "output", "", "count", depends=())], Feed)


def _sys(*names, depends=("u",)):
    s = System("v")
    for n in names:
        s.add_unit(n, factory=lambda name, d=depends: feed(name, d))
    return s


def _err(system, **kw) -> str:
    with pytest.raises(SystemError_) as ei:
        Execution(system, stop=0.01, step=0.001, **kw).close()
    msg = str(ei.value)
    assert "\n" not in msg
    return msg


def test_algebraic_loop_is_reported_by_name():
    s = _sys("a", "b")
    s.connect("a.y", "b.u")
    s.connect("b.y", "a.u")
    assert _err(s).startswith("algebraic loop: a.y -> b.y -> a.y")
    # three units, the loop through a state-only output is no loop
    s = _sys("a", "b", "c")
    s.connect("a.y", "b.u")
    s.connect("b.y", "c.u")
    s.connect("c.y", "a.u")
    assert _err(s).startswith("algebraic loop: a.y -> b.y -> c.y -> a.y")
    s = _sys("a", "b")
    s.connect("a.y", "b.u")
    s.connect("b.s", "a.u")
    Execution(s, stop=0.01, step=0.001).close()


def test_undeclared_dependencies_mean_all_inputs():
    s = _sys("a", "b", depends=None)
    s.connect("a.y", "b.u")
    s.connect("b.s", "a.u")  # s: no dependencies declared for it either -> all inputs -> a loop
    assert "algebraic loop" in _err(s)


def test_default_system_has_no_algebraic_loop_but_thrust_to_controller_would(built_fmus, fmu_dir):
    from vrtcosim.design import default_system

    s = default_system(fmu_dir, stop=0.01)
    Execution(s).close()
    # the controller's voltage depends directly on the position; vehicle.acceleration directly on the thrust:
    # feeding the acceleration back as a position closes a direct-feedthrough loop (units permitting: m vs m/s2)
    s2 = System("loop")
    s2.add_unit("thruster", fmu=str(built_fmus["thruster"]))
    s2.add_unit("controller", fmu=str(built_fmus["controller"]))
    s2.connect("controller.voltage", "thruster.voltage")
    s2.connect("thruster.thrust", "controller.thrust")
    Execution(s2, stop=0.01, step=0.001).close()  # voltage does not depend on thrust: fine
    s2.connect("controller.position_error", "controller.position")
    assert _err(s2).startswith("algebraic loop: controller.position_error -> controller.position_error")


def test_unknown_names_suggest_near_ones():
    s = _sys("vehicle", "b")
    s.connect("vehicle.y", "b.u")
    s.connections[0] = type(s.connections[0])("vehicle", "yy", "b", "u")
    assert _err(s) == "connection source 'vehicle.yy': unit 'vehicle' has no variable 'yy' (did you mean: y?)"
    from vrtcosim.system import Connection

    s = _sys("vehicle", "b")
    s.connections.append(Connection("vehicel", "y", "b", "u"))
    assert _err(s) == "connection source 'vehicel.y': unknown unit 'vehicel' (did you mean: vehicle?)"
    s = _sys("vehicle")
    assert _err(s, record=["vehicle.s", "vehicle.z"]) == \
        "recorded variable 'vehicle.z': unit 'vehicle' has no variable 'z'"
    s.units["vehicle"].parameters["uu"] = 1.0
    assert _err(s) == "unit 'vehicle' has no variable 'uu' (did you mean: u?)"


def test_unknown_variable_of_an_fmu(built_fmus):
    s = System("f")
    s.add_unit("vehicle", fmu=str(built_fmus["vehicle"]))
    s.add_unit("b", factory=feed)
    s.connect("vehicle.positon", "b.u")
    assert _err(s) == ("connection source 'vehicle.positon': unit 'vehicle' has no variable 'positon' "
                       "(did you mean: position?)")


def test_unit_type_and_causality_mismatch(built_fmus):
    s = System("m")
    s.add_unit("ocean", fmu=str(built_fmus["ocean"]))
    s.add_unit("vehicle", fmu=str(built_fmus["vehicle"]))
    s.connect("ocean.current_velocity", "vehicle.thrust")
    assert _err(s) == "unit mismatch: connection ocean.current_velocity [m/s] -> vehicle.thrust [N]"
    s = _sys("a")
    s.add_unit("vehicle", fmu=str(built_fmus["vehicle"]))
    s.connect("a.n", "vehicle.thrust")
    assert _err(s) == "type mismatch: connection a.n (Integer) -> vehicle.thrust (Real)"
    s = _sys("a")
    s.add_unit("vehicle", fmu=str(built_fmus["vehicle"]))
    s.connect("vehicle.thrust", "a.u")
    assert _err(s) == ("connection vehicle.thrust -> a.u: the source 'vehicle.thrust' is an input, "
                       "not an output")
    s = _sys("a")
    s.add_unit("vehicle", fmu=str(built_fmus["vehicle"]))
    s.connect("a.y", "vehicle.mass")
    assert _err(s) == "connection a.y -> vehicle.mass: the destination 'vehicle.mass' is a parameter, not an input"
    # a side without a unit ("") is compatible with anything; "1" is a unit (dimensionless) and is not "m"
    for unit, ok in (("", True), ("1", False), ("m", True)):
        s = System("u")
        s.add_unit("a", factory=lambda name, u=unit: PythonUnit(name, [Var("u", "Real", "input", u, "", 0.0)], Feed))
        s.add_unit("vehicle", fmu=str(built_fmus["vehicle"]))
        s.connect("vehicle.position", "a.u")
        if ok:
            Execution(s, stop=0.01, step=0.001).close()
        else:
            assert _err(s) == "unit mismatch: connection vehicle.position [m] -> a.u [1]"


def test_parameters_bindings_and_experiment():
    s = _sys("a")
    s.parameters["gain"] = (2.0, "m")
    s.bindings.append(Binding("gian", "a", "u"))
    assert _err(s) == "binding of 'a.u': unknown system parameter 'gian' (did you mean: gain?)"
    s.bindings[0] = Binding("gain", "a", "u")
    Execution(s, stop=0.01, step=0.001).close()
    s.units["a"].parameters["u"] = 3.0  # one quantity, two values
    assert _err(s).startswith("'a.u' = 3.0 conflicts with the system parameter 'gain' = 2.0")
    s.parameters["gain"] = (2.0, "s")
    assert _err(s) == "unit mismatch: system parameter 'gain' is in 's' but 'a.u' is in 'm'"
    s = _sys("a")
    assert _err(s, algorithm="jacoby") == ("unknown algorithm 'jacoby' (did you mean: jacobi?) "
                                           "(choose from gauss-seidel, jacobi, fixed-point)")
    with pytest.raises(SystemError_, match=r"stop time 0.0105 s is not on the step grid .* \(use 0.01 or 0.011\)"):
        Execution(s, stop=0.0105, step=0.001)
    with pytest.raises(SystemError_, match="record interval 0.0015 s must be a positive multiple of the step"):
        Execution(s, stop=0.01, step=0.001, interval=0.0015)
    with pytest.raises(SystemError_, match="must be after the start time"):
        Execution(s, stop=0.0, step=0.001)
    with pytest.raises(SystemError_, match="experiment order must list every unit once; missing: a"):
        Execution(_sys("a", "b"), stop=0.01, step=0.001, order=["b"])
    with pytest.raises(SystemError_, match="manipulator target 'a.q': unit 'a' has no variable 'q'"):
        Execution(s, stop=0.01, step=0.001, manipulators=[Manipulator("a.q", lambda t, v: v)])


def test_cli_reports_validation_errors_in_one_line(built_fmus, fmu_dir, tmp_path, capsys):
    from vrtcosim.cli import main

    rc = main(["run", "--fmu-dir", str(fmu_dir), "--stop", "0.1", "--record", "vehicle.positon",
               "--out", str(tmp_path / "r.csv"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc != 0
    assert err[-1] == ("vrtcosim run: error: recorded variable 'vehicle.positon': unit 'vehicle' has no "
                       "variable 'positon' (did you mean: position?)")
    assert not (tmp_path / "r.csv").exists()  # nothing ran
