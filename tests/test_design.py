"""The physical design: derived values, bindings, checks, overrides, the default system."""
from __future__ import annotations

import dataclasses
import math

import pytest

from vrtcosim.cli import main
from vrtcosim.design import (
    BINDINGS,
    DESIGN_ONLY,
    UNIT_ORDER,
    Design,
    DesignError,
    apply_values,
    check_system,
    configure,
    default_system,
    parse_set,
    resolve_bindings,
)
from vrtcosim.system import SystemError_

# The paper gives no prototype dimensions; the default design is justified in docs/design.md.
D, LD, RHO = 0.015, 5.0, 1000.0
d, SIGMA, CD = 0.15, 4.0, 1.2


def test_derived_values_by_hand():
    dv = Design().derived()
    # eq. 1: C_v = rho pi^3/16 L^2 D^2, L = 5 D: 1000 * 31.00628/16 * 0.075^2 * 0.015^2
    assert dv["C_v"][0] == pytest.approx(RHO * math.pi ** 3 / 16 * (LD * D) ** 2 * D ** 2, rel=1e-14)
    assert dv["C_v"][0] == pytest.approx(2.452e-3, rel=1e-3)  # the brief's 4-digit figure
    # C_d = 1/2 rho sigma d^2 C_D = 0.5 * 1000 * 4 * 0.0225 * 1.2 = 54 kg/m exactly
    assert dv["C_d"][0] == pytest.approx(54.0, rel=1e-15)
    # M = rho pi d^3 (Sec. V-B), which is the displaced mass of a sigma = 4 cylinder
    assert dv["mass"][0] == pytest.approx(RHO * math.pi * d ** 3, rel=1e-15)
    assert dv["displaced_mass"][0] == pytest.approx(dv["mass"][0], rel=1e-15)
    # T_max = C_v (K_MC V_max)^2 = C_v 24^2, ~1.41 N; terminal velocity sqrt(T_max/C_d)
    assert dv["f_max"][0] == 24.0
    assert dv["T_max"][0] == pytest.approx(dv["C_v"][0] * 576.0, rel=1e-15)
    assert dv["T_max"][0] == pytest.approx(1.4127, rel=1e-4)
    assert dv["v_terminal"][0] == pytest.approx(math.sqrt(dv["T_max"][0] / 54.0), rel=1e-15)
    # ~1 N mean thrust at 20 Hz (the ~12 W prototype scale of Sec. II)
    assert dv["C_v"][0] * 20 ** 2 == pytest.approx(0.981, rel=1e-3)


def test_trim_point_and_eq15():
    dv = Design().derived()
    # V_trim = V_max/2, f_trim = K_MC V_trim, v_trim from T_trim = C_d v_trim^2
    assert dv["V_trim"][0] == 3.0 and dv["f_trim"][0] == 12.0
    assert dv["T_trim"][0] == pytest.approx(54.0 * dv["v_trim"][0] ** 2, rel=1e-14)
    # C2 = C_d v_trim (eq. 10) equals eq. 15 written in physical space: two independent expressions
    assert dv["C2"][0] == pytest.approx(dv["C2_eq15"][0], rel=1e-13)
    assert dv["C2"][0] == pytest.approx(4.367, rel=1e-3)
    # the scaled space (d = 1/A*, M = rho pi/A*^3, K_MC(A*) by eq. 14, C by eq. 15) keeps the pole C/M
    assert dv["scaled_drag_pole"][0] == pytest.approx(dv["drag_pole"][0], rel=1e-13)
    assert dv["scaled_mass"][0] == pytest.approx(RHO * math.pi / 0.5 ** 3, rel=1e-15)
    assert dv["scaled_K_MC"][0] == pytest.approx(4.0 * (1 / d / 0.5) ** 2, rel=1e-14)
    # w0^2 A = T_max/M at A* = 1: sqrt(C_v/(rho pi)) K_MC V_max / d^2
    w0 = math.sqrt(dv["C_v"][0] / (RHO * math.pi)) * 24.0 / d ** 2
    assert dv["natural_maneuver_frequency"][0] == pytest.approx(w0, rel=1e-13)
    # the PD gain is the paper's 4 divided by the docking amplitude A = 0.5 d
    assert dv["K"][0] == pytest.approx(4.0 / (0.5 * d), rel=1e-15)
    # K_force: small-signal equivalent K dT/dV at the trim, dT/dV = 2 C_v K_MC^2 V_trim
    assert dv["K_force"][0] == pytest.approx(dv["K"][0] * 2 * dv["C_v"][0] * 16.0 * 3.0, rel=1e-12)


def test_optional_quantities_follow_their_rules():
    r = Design(diameter=0.2).resolved()
    assert r.mass == pytest.approx(RHO * math.pi * 0.2 ** 3, rel=1e-15)
    # added mass: C_a times the displaced mass rho pi d^2/4 sigma d
    r = Design(added_mass_coefficient=1.0).resolved()
    assert r.mass == pytest.approx(2 * RHO * math.pi * d ** 3, rel=1e-15)
    assert Design(mass=12.0).resolved().mass == 12.0
    assert Design(K=10.0).resolved().K == 10.0
    assert Design(trim_voltage=2.0).derived()["f_trim"][0] == 8.0


def test_validation_messages():
    with pytest.raises(DesignError, match="'diameter' = -1.0 must be > 0"):
        Design(diameter=-1.0)
    with pytest.raises(DesignError, match="unknown design quantity 'nozle_diameter'.*nozzle_diameter"):
        Design().update({"nozle_diameter": 0.02})
    with pytest.raises(DesignError, match="'seed' = 1.5 must be an integer"):
        Design().update({"seed": 1.5})
    with pytest.raises(DesignError, match="'omega_min'.*must be < 'omega_max'"):
        Design(omega_min=7.0)
    with pytest.raises(DesignError, match="'trim_voltage'"):
        Design(trim_voltage=7.0)
    # strings from the command line are parsed and coerced
    assert Design().update({"K_MC": "5", "pulsation": "false"}).K_MC == 5.0


def test_default_design_has_no_warnings():
    assert Design().check(step=1e-3) == []


def test_capacity_warning_for_a_strong_current():
    # wind 8 m/s at 2 m depth: sigma_u ~ 0.29 m/s, C_d (3 sigma)^2 ~ 42 N >> T_max = 1.41 N
    w = Design(wind_speed=8.0, depth=2.0, omega_min=0.3, omega_max=8.0).check()
    cap = [x for x in w if x.topic == "capacity"]
    assert cap and cap[0].level == "warning"
    assert "T_max = 1.41 N" in cap[0].message and "3-sigma" in cap[0].message
    # a mean current faster than the terminal velocity at full thrust cannot be held at all
    w = Design(mode=1, mean_current=0.2).check()
    assert any(x.level == "error" and x.topic == "capacity" for x in w)
    # a weaker thruster in the default sea: 3-sigma drag 0.82 N > T_max(V_max = 4 V) = 0.63 N
    assert any(x.topic == "capacity" for x in Design(V_max=4.0).check())


def test_other_checks():
    assert any(x.topic == "step" and "pulsation" in x.message for x in Design().check(step=0.01))
    assert not any(x.topic == "step" for x in Design(pulsation=False).check(step=0.01))
    assert any(x.topic == "saturation" for x in Design(K=200.0).check())
    assert any(x.topic == "ocean" for x in Design(omega_min=1.5).check())
    assert any(x.topic == "observer" for x in Design(law=1, filter_cutoff=1.0).check())
    assert any(x.topic == "thruster" for x in Design(stroke_ratio=8.0).check())


def _unit_params():
    from vrtcosim_fmus.controller.physics import ControllerParams
    from vrtcosim_fmus.ocean.physics import OceanParams
    from vrtcosim_fmus.thruster.physics import ThrusterParams
    from vrtcosim_fmus.vehicle.physics import VehicleParams

    return {"thruster": ThrusterParams(), "vehicle": VehicleParams(), "controller": ControllerParams(),
            "ocean": OceanParams()}


# unit parameters that are not physical design quantities (the unit's own options)
UNIT_ONLY = {
    ("thruster", "start_steady"),
    ("controller", "initial_current_estimate"),
    ("controller", "zero_current_estimate"),  # the observer switched off: closed-loop convention (C)'s switch
    ("controller", "ref_offset"),
    ("controller", "zero_current_estimate"),  # an experiment's switch (the force-command PD), not a quantity
}
# design values that deliberately differ from a unit's stand-alone default
DESIGN_OVERRIDES = {"K", "K_force", "trim_velocity", "ref_amplitude"}


def test_bindings_cover_every_unit_parameter_the_design_defines():
    bound = {(u, v): q for q, targets in BINDINGS.items() for (u, v) in targets}
    design = Design().resolved()
    for unit, params in _unit_params().items():
        for f in dataclasses.fields(params):
            key = (unit, f.name)
            if key in UNIT_ONLY:
                assert key not in bound
                continue
            assert key in bound, f"{unit}.{f.name} is not bound to a design quantity"
            q = bound[key]
            if q not in DESIGN_OVERRIDES:  # the units' defaults match the one design
                assert getattr(design, q) == pytest.approx(getattr(params, f.name), rel=1e-12), f"{unit}.{f.name}"
    # every binding target is a parameter of its unit (position_setpoint: the controller's input)
    fields_of = {u: {f.name for f in dataclasses.fields(p)} for u, p in _unit_params().items()}
    for (unit, var), q in bound.items():
        assert var in fields_of[unit] or (unit, var) == ("controller", "position_setpoint"), (unit, var)
    assert set(DESIGN_ONLY) == {"kinematic_viscosity", "added_mass_coefficient", "maneuver_scale", "K_paper",
                                "trim_voltage"}


def test_bindings_against_the_built_fmus(built_fmus, fmu_dir):
    from fmpy import read_model_description

    system = default_system(fmu_dir)  # verify=True checks every bound variable against the FMUs
    bound = {(b.unit, b.variable) for b in system.bindings}
    for unit, path in built_fmus.items():
        md = read_model_description(str(path), validate=False)
        for v in md.modelVariables:
            if v.causality == "parameter" and (unit, v.name) not in UNIT_ONLY:
                assert (unit, v.name) in bound, f"{unit}.{v.name} is not bound"


def test_default_system_structure(tmp_path):
    s = default_system(tmp_path)  # no FMUs there: plain data
    assert list(s.units) == list(UNIT_ORDER) == ["ocean", "thruster", "vehicle", "controller"]
    assert [(c.src, c.dst) for c in s.connections] == [
        ("ocean.current_velocity", "vehicle.current_velocity"),
        ("controller.voltage", "thruster.voltage"),
        ("thruster.thrust_step_average", "vehicle.thrust"),
        ("thruster.thrust_step_average", "controller.thrust"),
        ("vehicle.position", "controller.position"),
    ]
    assert (s.experiment.start, s.experiment.stop, s.experiment.step) == (0.0, 60.0, 1e-3)
    assert s.seeds == {"ocean.seed": 1}
    assert s.units["controller"].parameters["position_setpoint"] == 0.0
    # the unit values are exactly the system-level parameters pushed through the bindings
    before = {n: dict(u.parameters) for n, u in s.units.items()}
    resolve_bindings(s)
    assert before == {n: dict(u.parameters) for n, u in s.units.items()}
    assert s.parameters["mass"] == (pytest.approx(10.6029, rel=1e-5), "kg")
    assert check_system(s) == []


def test_apply_values_to_a_system(tmp_path):
    s = default_system(tmp_path)
    notes = []
    apply_values(s, {"vehicle.mass": 12.0}, log=notes.append)
    # one quantity: the vehicle and the controller follow
    assert s.units["vehicle"].parameters["mass"] == 12.0 == s.units["controller"].parameters["mass"]
    assert s.parameters["mass"][0] == 12.0
    assert "controller.mass" in notes[0]
    # changing the diameter recomputes quantities still at their default rule (not the explicit mass)
    s2 = default_system(tmp_path)
    apply_values(s2, {"diameter": 0.2})
    assert s2.units["vehicle"].parameters["mass"] == pytest.approx(RHO * math.pi * 0.2 ** 3)
    assert s2.units["controller"].parameters["K"] == pytest.approx(4.0 / (0.5 * 0.2))
    apply_values(s, {"diameter": 0.2})
    assert s.units["vehicle"].parameters["mass"] == 12.0
    # decouple: a deliberate mismatch, only that variable
    s3 = default_system(tmp_path)
    apply_values(s3, {"controller.mass": 20.0}, decouple=True)
    assert s3.units["controller"].parameters["mass"] == 20.0
    assert s3.units["vehicle"].parameters["mass"] == pytest.approx(10.6029, rel=1e-5)
    assert not any(b.unit == "controller" and b.variable == "mass" for b in s3.bindings)
    # a unit's own parameter
    apply_values(s3, {"thruster.start_steady": True})
    assert s3.units["thruster"].parameters["start_steady"] is True
    with pytest.raises(SystemError_, match="unknown unit 'thruser'.*thruster"):
        apply_values(s3, {"thruser.K_MC": 5})
    with pytest.raises(DesignError, match="'K_CM' is not a design quantity.*K_MC"):
        apply_values(s3, {"K_CM": 5})


def test_configure_and_unknown_variables(built_fmus, fmu_dir):
    s = configure({"K_MC": 5, "thruster.start_steady": "true", "seed": 7}, fmu_dir)
    assert s.units["thruster"].parameters["K_MC"] == 5.0 == s.units["controller"].parameters["K_MC"]
    assert s.units["thruster"].parameters["start_steady"] is True
    assert s.seeds == {"ocean.seed": 7} and s.units["ocean"].parameters["seed"] == 7
    with pytest.raises(SystemError_, match="unit 'thruster' has no variable 'start_stedy'.*start_steady"):
        configure({"thruster.start_stedy": True}, fmu_dir)


def test_parse_set():
    assert parse_set(["a=1", "b=2.5", "c=true", "vehicle.mass=1e1", "x=abc"]) == {
        "a": 1, "b": 2.5, "c": True, "vehicle.mass": 10.0, "x": "abc"}
    with pytest.raises(DesignError, match="expected NAME=VALUE"):
        parse_set(["K_MC"])


def test_ssv_round_trip(tmp_path):
    dsg = Design(K_MC=5.0, pulsation=False, seed=3, mass=11.0)
    p = dsg.to_ssv(tmp_path / "rig.ssv")
    assert Design.from_ssv(p) == dsg
    (tmp_path / "bad.ssv").write_text(p.read_text().replace('"K_MC"', '"K_CM"'))
    with pytest.raises(DesignError, match="'K_CM' is not a design quantity.*K_MC"):
        Design.from_ssv(tmp_path / "bad.ssv")


def test_cli_design(capsys, tmp_path):
    assert main(["design", "--check"]) == 0
    out = capsys.readouterr().out
    assert "C_v" in out and "0.00245264" in out and "ok: no warnings" in out
    assert main(["design", "--check", "--set", "mode=1", "--set", "mean_current=0.3"]) == 1
    assert "error: capacity" in capsys.readouterr().out
    assert main(["design", "--set", "K_CM=3"]) == 2
    assert "K_MC" in capsys.readouterr().err
    assert main(["design", "--set", "wind_speed=8", "--check", "--out", str(tmp_path / "d.ssv")]) == 0
    assert "warning: capacity" in capsys.readouterr().out
    assert Design.from_ssv(tmp_path / "d.ssv").wind_speed == 8.0


def test_default_system_checks_the_fmus_variables(tmp_path, vehicle_fmu, fmu_dir, built_fmus):
    import shutil

    for name in ("Ocean", "Vehicle", "Controller"):
        shutil.copy(fmu_dir / f"{name}.fmu", tmp_path)
    shutil.copy(vehicle_fmu, tmp_path / "Thruster.fmu")  # the wrong FMU under the thruster's name
    with pytest.raises(SystemError_, match=r"unit 'thruster' \(Thruster\.fmu\) has no variable 'nozzle_diameter' "
                                           r"\(bound to design quantity 'nozzle_diameter'\)"):
        default_system(tmp_path)


def test_inertia_force_needs_the_current_acceleration(tmp_path):
    assert not any(c.dst == "vehicle.current_acceleration" for c in default_system(tmp_path).connections)
    s = default_system(tmp_path, Design(inertia_coefficient=2.0))
    assert s.connections[-1].src == "ocean.current_acceleration" and s.units["vehicle"].parameters[
        "inertia_coefficient"] == 2.0
    s = default_system(tmp_path)
    apply_values(s, {"inertia_coefficient": 1.0})
    assert any(c.dst == "vehicle.current_acceleration" for c in s.connections) and check_system(s) == []
    s.connections = [c for c in s.connections if c.dst != "vehicle.current_acceleration"]
    assert [w.topic for w in check_system(s)] == ["vehicle"]


def test_check_system_step_override(tmp_path):
    s = default_system(tmp_path)
    assert check_system(s) == []
    assert [w.topic for w in check_system(s, step=0.01)] == ["step"]


def test_a_default_rule_out_of_range_names_what_the_user_gave():
    """K_MC = 1e200 overflows the default K_force: the error names K_MC first, then the rule."""
    with pytest.raises(DesignError, match=r"K_MC = 1e\+200: the default rule for 'K_force' gives inf"):
        Design(K_MC=1e200).resolved()
    assert Design(K_MC=1e200, K_force=10.0, trim_velocity=0.1).resolved().K_force == 10.0
