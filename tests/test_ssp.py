"""SSP 1.0 export/import: schema validity, round trip, what the peers need, malformed SSPs."""
from __future__ import annotations

import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from vrtcosim.cli import main
from vrtcosim.design import default_system
from vrtcosim.ssp import PARAMETER_SET, XMLNS, SspError, export_ssp, load_ssp, read_ssv, schema_errors, write_ssv


@pytest.fixture(scope="module")
def system(built_fmus, fmu_dir):
    return default_system(fmu_dir)


@pytest.fixture(scope="module")
def ssp(system, tmp_path_factory):
    return export_ssp(system, tmp_path_factory.mktemp("ssp") / "system.ssp")


def _same_structure(a, b):
    assert a.name == b.name and a.description == b.description
    assert list(a.units) == list(b.units)
    for n in a.units:
        ua, ub = a.units[n], b.units[n]
        assert (ua.kind, Path(ua.source).name, ua.step_multiple, ua.isolated, ua.options) == \
               (ub.kind, Path(ub.source).name, ub.step_multiple, ub.isolated, ub.options)
        assert Path(ua.source).read_bytes() == Path(ub.source).read_bytes()
        assert ua.parameters == ub.parameters
        # types survive too (Boolean stays bool, Integer stays int)
        assert {k: type(v) for k, v in ua.parameters.items()} == {k: type(v) for k, v in ub.parameters.items()}
    assert a.connections == b.connections
    assert a.parameters == b.parameters
    assert a.bindings == b.bindings
    assert a.experiment == b.experiment
    assert a.seeds == b.seeds


def _ssd(path) -> bytes:
    with zipfile.ZipFile(path) as z:
        return z.read("SystemStructure.ssd")


def test_ssd_ssv_ssm_validate_against_the_ssp10_schemas(ssp):
    with zipfile.ZipFile(ssp) as z:
        names = z.namelist()
        assert names[0] == "SystemStructure.ssd"
        assert schema_errors(z.read("SystemStructure.ssd"), "ssd") == []
        for n in names:
            if n.endswith(".ssv"):
                assert schema_errors(z.read(n), "ssv") == [], n
            if n.endswith(".ssm"):
                assert schema_errors(z.read(n), "ssm") == [], n
    assert {"resources/Thruster.fmu", "resources/Vehicle.fmu", "resources/Controller.fmu", "resources/Ocean.fmu",
            "resources/design.ssv", "resources/design.ssm", "resources/thruster.ssv"} <= set(names)


def test_fmpy_reads_it(ssp):
    from fmpy.ssp.ssd import read_ssd  # validates against the XSD itself and reads every .ssv/.ssm

    ssd = read_ssd(str(ssp))
    assert [c.name for c in ssd.system.elements] == ["ocean", "thruster", "vehicle", "controller"]
    assert len(ssd.system.connections) == 5


def test_what_the_peers_need(ssp, system):
    root = etree.fromstring(_ssd(ssp))
    # exact prefixes (libcosim/ecos match prefixed names literally), version 1.0
    assert root.prefix == "ssd" and root.get("version") == "1.0"
    assert {k: root.nsmap[k] for k in ("ssd", "ssc", "ssv", "osp")} == {k: XMLNS[k] for k in ("ssd", "ssc", "ssv", "osp")}
    # the OSP step-size annotation libcosim reads
    fs = root.findall("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation[@type='com.opensimulationplatform']"
                      "/osp:Algorithm/osp:FixedStepAlgorithm", namespaces=XMLNS)
    assert len(fs) == 1 and float(fs[0].get("baseStepSize")) == system.experiment.step
    de = root.find("ssd:DefaultExperiment", namespaces=XMLNS)
    assert float(de.get("startTime")) == 0.0 and float(de.get("stopTime")) == 60.0
    connected_inputs = {(c.dst_unit, c.dst_var) for c in system.connections}
    with zipfile.ZipFile(ssp) as z:
        for comp in root.iterfind(".//ssd:Component", namespaces=XMLNS):
            name = comp.get("name")
            # every input connector is connected (fmpy's resolver breaks on an unconnected one)
            for con in comp.iterfind("ssd:Connectors/ssd:Connector", namespaces=XMLNS):
                assert len(con) == 1  # a type child
                if con.get("kind") == "input":
                    assert (name, con.get("name")) in connected_inputs
            # one binding, by source, whose set has the same name everywhere (ecos applies it by name)
            pbs = comp.findall("ssd:ParameterBindings/ssd:ParameterBinding", namespaces=XMLNS)
            assert len(pbs) == 1 and pbs[0].find("ssd:ParameterMapping", namespaces=XMLNS) is None
            ps = etree.fromstring(z.read(pbs[0].get("source")))
            assert ps.get("name") == PARAMETER_SET
            names = [p.get("name") for p in ps.iterfind("ssv:Parameters/ssv:Parameter", namespaces=XMLNS)]
            assert names == list(system.units[name].parameters)


def test_round_trip_identical_system(ssp, system, tmp_path):
    loaded = load_ssp(ssp, extract_dir=tmp_path / "x")
    _same_structure(system, loaded)
    # and again: the same bytes (deterministic archive, no time stamps)
    again = export_ssp(loaded, tmp_path / "again.ssp")
    assert again.read_bytes() == ssp.read_bytes()


def test_round_trip_folder_and_bare_ssd(ssp, system, tmp_path):
    folder = tmp_path / "unzipped"
    with zipfile.ZipFile(ssp) as z:
        z.extractall(folder)
    _same_structure(system, load_ssp(folder))
    _same_structure(system, load_ssp(folder / "SystemStructure.ssd"))


def test_round_trip_of_a_modified_system(system, tmp_path):
    s = system.copy()
    s.units["vehicle"].step_multiple = 2
    s.units["controller"].isolated = True
    s.units["thruster"].parameters["start_steady"] = True
    s.experiment.algorithm = "jacobi"
    s.experiment.order = ["ocean", "controller", "thruster", "vehicle"]
    s.experiment.stop, s.experiment.step = 2.5, 5e-4
    p = export_ssp(s, tmp_path / "mod.ssp")
    root = etree.fromstring(_ssd(p))
    hint = root.find(".//ssd:Component[@name='vehicle']/ssd:Annotations/ssc:Annotation/osp:StepSizeHint",
                     namespaces=XMLNS)
    assert float(hint.get("value")) == 1e-3  # libcosim's per-component step
    _same_structure(s, load_ssp(p))


def test_round_trip_identical_results(ssp, system):
    from vrtcosim.engine.execution import simulate

    rec = ["vehicle.position", "vehicle.velocity", "controller.voltage", "thruster.thrust_step_average",
           "ocean.current_velocity"]
    a = simulate(system, stop=0.2, record=rec, interval=1e-3)
    b = simulate(load_ssp(ssp), stop=0.2, record=rec, interval=1e-3)
    assert a.dtype == b.dtype and len(a) == len(b) > 100
    for n in a.dtype.names:
        assert np.array_equal(a[n], b[n]), n  # bit-identical
    assert np.any(b["ocean.current_velocity"] != 0.0) and np.any(b["controller.voltage"] != 0.0)


def test_system_level_design_takes_precedence(ssp, tmp_path):
    """SSP 1.0: bindings at the system level win over the components'; one edit reaches every unit."""
    bad = tmp_path / "edited.ssp"
    _rewrite(ssp, bad, {"resources/design.ssv": lambda t: t.replace(
        b'name="K_MC">\n      <ssv:Real value="4.0"', b'name="K_MC">\n      <ssv:Real value="5.0"')})
    s = load_ssp(bad)
    assert s.parameters["K_MC"][0] == 5.0
    assert s.units["thruster"].parameters["K_MC"] == 5.0 == s.units["controller"].parameters["K_MC"]


def test_cli_export_ssp(tmp_path, fmu_dir, capsys, built_fmus):
    out = tmp_path / "cli.ssp"
    params = tmp_path / "rig.ssv"
    write_ssv(params, {"K_MC": (5.0, "Hz/V"), "thruster.start_steady": True})
    rc = main(["export-ssp", "--out", str(out), "--fmu-dir", str(fmu_dir), "--params", str(params),
               "--set", "mass=12", "--stop", "10"])
    assert rc == 0, capsys.readouterr().err
    assert "wrote" in capsys.readouterr().out
    s = load_ssp(out)
    assert s.units["controller"].parameters["K_MC"] == 5.0 == s.units["thruster"].parameters["K_MC"]
    assert s.units["thruster"].parameters["start_steady"] is True
    assert s.units["vehicle"].parameters["mass"] == 12.0 and s.experiment.stop == 10.0
    # builds missing FMUs into --fmu-dir
    empty = tmp_path / "fmus"
    assert main(["export-ssp", "--out", str(tmp_path / "b.ssp"), "--fmu-dir", str(empty)]) == 0
    assert (empty / "Thruster.fmu").is_file()
    capsys.readouterr()
    assert main(["export-ssp", "--out", str(tmp_path / "c.ssp"), "--fmu-dir", str(fmu_dir),
                 "--set", "vehicle.mas=3"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "mas" in err and "did you mean: mass" in err


# ---------------------------------------------------------------------- .ssv
def test_ssv_read_write(tmp_path):
    p = write_ssv(tmp_path / "p.ssv", {"a": (1.5, "m"), "b": 3, "c": True, "d": "text", "e": 1e-300})
    assert schema_errors(p, "ssv") == []
    assert read_ssv(p) == {"a": 1.5, "b": 3, "c": True, "d": "text", "e": 1e-300}
    assert read_ssv(p, with_units=True)["a"] == (1.5, "m")
    assert type(read_ssv(p)["b"]) is int and read_ssv(p)["c"] is True
    with pytest.raises(SspError, match="no such parameter file"):
        read_ssv(tmp_path / "missing.ssv")
    (tmp_path / "x.ssv").write_text(p.read_text().replace('value="1.5"', 'value="abc"'))
    with pytest.raises(SspError, match=r"x\.ssv line \d+: SSP 1.0 schema violation: .*'abc'"):
        read_ssv(tmp_path / "x.ssv")
    (tmp_path / "n.ssv").write_text(p.read_text().replace('value="1.5"', 'value="NaN"'))
    with pytest.raises(SspError, match=r"n\.ssv line \d+: parameter 'a': value 'NaN' is not finite"):
        read_ssv(tmp_path / "n.ssv")
    (tmp_path / "s.ssv").write_text(p.read_text()[:-40])
    with pytest.raises(SspError, match=r"s\.ssv line \d+: XML syntax error"):
        read_ssv(tmp_path / "s.ssv")
    with pytest.raises(SspError, match="not finite"):
        write_ssv(tmp_path / "inf.ssv", {"a": float("inf")})


# ---------------------------------------------------------------------- malformed SSPs
def _rewrite(src: Path, dst: Path, edits=None, drop=()):
    """Copy an archive, editing members (name -> bytes -> bytes) and dropping some."""
    edits = edits or {}
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            if item.filename in drop:
                continue
            data = zin.read(item.filename)
            if item.filename in edits:
                data = edits[item.filename](data)
            zout.writestr(item.filename, data)
    return dst


def _ssd_edit(old: bytes, new: bytes):
    def f(data):
        assert old in data, old
        return data.replace(old, new, 1)

    return {"SystemStructure.ssd": f}


@pytest.mark.parametrize("case, make, message", [
    ("not a zip", lambda src, p: p.write_text("hello"), r"bad\.ssp: not an SSP archive \(not a zip file"),
    ("no ssd", lambda src, p: _rewrite(src, p, drop=("SystemStructure.ssd",)),
     r"bad\.ssp: no SystemStructure\.ssd in the archive \(found: resources/"),
    ("xml syntax", lambda src, p: _rewrite(src, p, {"SystemStructure.ssd": lambda d: d[:-30]}),
     r"bad\.ssp: SystemStructure\.ssd line \d+: XML syntax error"),
    ("schema", lambda src, p: _rewrite(src, p, _ssd_edit(b'kind="output"', b'kind="sideways"')),
     r"SystemStructure\.ssd line \d+: SSP 1\.0 schema violation: .*sideways"),
    ("unknown component", lambda src, p: _rewrite(src, p, _ssd_edit(b'endElement="vehicle"', b'endElement="vehicel"')),
     r"line \d+: connection ocean\.current_velocity -> vehicel\.current_velocity: no component 'vehicel' "
     r"\(did you mean: vehicle\?\)"),
    ("unknown connector", lambda src, p: _rewrite(src, p, _ssd_edit(b'endConnector="thrust"', b'endConnector="thrus"')),
     r"line \d+: connection thruster\.thrust_step_average -> vehicle\.thrus: component 'vehicle' has no connector "
     r"'thrus' \(did you mean: thrust\?\)"),
    ("wrong connector", lambda src, p: _rewrite(src, p, _ssd_edit(b'<ssd:Connector name="voltage" kind="input">',
                                                                  b'<ssd:Connector name="voltag" kind="input">')),
     r"line \d+: component 'thruster': connector 'voltag' is not a variable of its FMU \(did you mean: voltage\?\)"),
    ("missing fmu", lambda src, p: _rewrite(src, p, drop=("resources/Vehicle.fmu",)),
     r"line \d+: component 'vehicle': FMU resource 'resources/Vehicle\.fmu' is missing from the archive"),
    ("missing ssv", lambda src, p: _rewrite(src, p, drop=("resources/ocean.ssv",)),
     r"line \d+: parameter set 'resources/ocean\.ssv' is missing from the archive"),
    ("bad value", lambda src, p: _rewrite(src, p, {"resources/vehicle.ssv": lambda d: d.replace(
        b'<ssv:Real value="0.15"', b'<ssv:Real value="0.l5"', 1)}),
     r"bad\.ssp: resources/vehicle\.ssv line \d+: SSP 1\.0 schema violation: .*'0\.l5'"),
    ("non-finite value", lambda src, p: _rewrite(src, p, {"resources/vehicle.ssv": lambda d: d.replace(
        b'<ssv:Real value="0.15"', b'<ssv:Real value="INF"', 1)}),
     r"resources/vehicle\.ssv line \d+: parameter 'diameter': value 'INF' is not finite"),
    ("type mismatch", lambda src, p: _rewrite(src, p, {"resources/ocean.ssv": lambda d: d.replace(
        b'<ssv:Integer value="200"/>', b'<ssv:Real value="200.0"/>', 1)}),
     r"resources/ocean\.ssv line \d+: component 'ocean': parameter 'n_components' is Real 200\.0, but the FMU's "
     r"variable is Integer"),
    ("unknown parameter", lambda src, p: _rewrite(src, p, {"resources/vehicle.ssv": lambda d: d.replace(
        b'name="diameter"', b'name="diametr"', 1)}),
     r"component 'vehicle': parameter 'diametr' is not a variable of its FMU \(did you mean: diameter\?\)"),
    ("mapping target", lambda src, p: _rewrite(src, p, {"resources/design.ssm": lambda d: d.replace(
        b'target="vehicle.rho"', b'target="vehicle.roh"', 1)}),
     r"resources/design\.ssm line \d+: mapping of 'rho': component 'vehicle' has no variable 'roh' \(did you mean: rho\?\)"),
    ("step hint", lambda src, p: _rewrite(src, p, _ssd_edit(b'baseStepSize="0.001"', b'baseStepSize="-1"')),
     None),  # the vrtcosim annotation's step wins: still loads
])
def test_malformed_ssp_one_clear_line(ssp, tmp_path, case, make, message):
    bad = tmp_path / "bad.ssp"
    make(ssp, bad)
    if message is None:
        load_ssp(bad)
        return
    with pytest.raises(SspError, match=message) as e:
        load_ssp(bad)
    assert "\n" not in str(e.value)


def test_malformed_ssp_on_the_command_line(ssp, tmp_path, capsys):
    bad = tmp_path / "bad.ssp"
    _rewrite(ssp, bad, _ssd_edit(b'endElement="vehicle"', b'endElement="vehicel"'))
    assert main(["design", "--system", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vrtcosim design: error: ") and err.count("\n") == 1 and "vehicel" in err


def test_load_errors_without_fmus(tmp_path):
    with pytest.raises(SspError, match="no such SSP file or folder"):
        load_ssp(tmp_path / "nothing.ssp")
    (tmp_path / "empty").mkdir()
    with pytest.raises(SspError, match=r"empty: no SystemStructure\.ssd"):
        load_ssp(tmp_path / "empty")


def test_export_errors(system, tmp_path):
    s = system.copy()
    s.units["vehicle"].parameters["diametr"] = 0.1
    with pytest.raises(SspError, match="unit 'vehicle'.*has no variable 'diametr'.*diameter"):
        export_ssp(s, tmp_path / "e.ssp")
    s = system.copy()
    s.units["vehicle"].source = str(tmp_path / "nope.fmu")
    with pytest.raises(SspError, match="unit 'vehicle': FMU .*nope.fmu does not exist"):
        export_ssp(s, tmp_path / "e.ssp")
    s = system.copy()
    s.add_unit("py", factory=lambda: None)
    with pytest.raises(SspError, match="unit 'py' is a python unit"):
        export_ssp(s, tmp_path / "e.ssp")
    assert not (tmp_path / "e.ssp").exists()


FOREIGN_SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="1.0" name="foreign"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
    xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping"
    xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations">
  <!-- as another tool might write it: inline values and mapping, hierarchical names, only the OSP step -->
  <ssd:System name="pair">
    <ssd:ParameterBindings>
      <ssd:ParameterBinding>
        <ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="sys">
            <ssv:Parameters>
              <ssv:Parameter name="vehicle.mass"><ssv:Real value="20.0" unit="kg"/></ssv:Parameter>
            </ssv:Parameters>
          </ssv:ParameterSet>
        </ssd:ParameterValues>
      </ssd:ParameterBinding>
    </ssd:ParameterBindings>
    <ssd:Elements>
      <ssd:Component name="ocean" source="fmus/Ocean.fmu">
        <ssd:Connectors>
          <ssd:Connector name="current_velocity" kind="output"><ssc:Real unit="m/s"/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="default">
                <ssv:Parameters>
                  <ssv:Parameter name="mode"><ssv:Integer value="1"/></ssv:Parameter>
                  <ssv:Parameter name="current_cm_per_s"><ssv:Real value="5.0"/></ssv:Parameter>
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
            <ssd:ParameterMapping>
              <ssm:ParameterMapping version="1.0">
                <ssm:MappingEntry source="current_cm_per_s" target="mean_current">
                  <ssc:LinearTransformation factor="0.01"/>
                </ssm:MappingEntry>
              </ssm:ParameterMapping>
            </ssd:ParameterMapping>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>
      </ssd:Component>
      <ssd:Component name="vehicle" source="./fmus/Vehicle.fmu">
        <ssd:Connectors>
          <ssd:Connector name="current_velocity" kind="input"><ssc:Real unit="m/s"/></ssd:Connector>
          <ssd:Connector name="mass" kind="parameter"><ssc:Real unit="kg"/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="default">
                <ssv:Parameters>
                  <ssv:Parameter name="mass"><ssv:Real value="11.0"/></ssv:Parameter>
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="ocean" startConnector="current_velocity" endElement="vehicle"
                      endConnector="current_velocity"/>
    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="1.0" stopTime="3.0">
    <ssd:Annotations>
      <ssc:Annotation type="com.opensimulationplatform">
        <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="0.004"/></osp:Algorithm>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""


def test_foreign_ssd_inline_values_and_hierarchical_names(tmp_path, vehicle_fmu, ocean_fmu):
    (tmp_path / "fmus").mkdir()
    shutil.copy(vehicle_fmu, tmp_path / "fmus")
    shutil.copy(ocean_fmu, tmp_path / "fmus")
    ssd = tmp_path / "pair.ssd"
    ssd.write_text(FOREIGN_SSD)
    s = load_ssp(ssd)
    assert list(s.units) == ["ocean", "vehicle"]
    assert s.units["ocean"].parameters == {"mode": 1, "mean_current": pytest.approx(0.05, rel=1e-15)}
    # the system-level value wins over the component's (SSP 1.0), and becomes a bound system parameter
    assert s.units["vehicle"].parameters["mass"] == 20.0
    assert s.parameters == {"vehicle.mass": (20.0, "kg")} and [(b.unit, b.variable) for b in s.bindings] == [
        ("vehicle", "mass")]
    assert (s.experiment.start, s.experiment.stop, s.experiment.step) == (1.0, 3.0, 0.004)
    # inline values are schema-checked too
    ssd.write_text(FOREIGN_SSD.replace('<ssv:Integer value="1"/>', '<ssv:Integer value="one"/>'))
    with pytest.raises(SspError, match=r"pair\.ssd line \d+: inline ParameterSet: SSP 1\.0 schema violation"):
        load_ssp(ssd)
