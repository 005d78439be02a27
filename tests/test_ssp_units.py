"""SSP unit definitions are read: a unit the SSP defines differently from the FMU's of the same name is
converted through the BaseUnit factor/offset, or refused where the dimensions differ."""
import re
import zipfile

import pytest

from vrtcosim.cli import main
from vrtcosim.ssp import load_ssp
from vrtcosim.ssp.values import convert_to_fmu_unit
from vrtcosim.ssp.xml import SspError


@pytest.fixture(scope="module")
def ssp(built_fmus, fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("ssp") / "s.ssp"
    assert main(["export-ssp", "--fmu-dir", str(fmu_dir), "--out", str(out)]) == 0
    return out


def _with_design(ssp, dst, edit):
    with zipfile.ZipFile(ssp) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for i in zin.infolist():
            data = zin.read(i)
            if i.filename == "resources/design.ssv":
                data = edit(data.decode()).encode()
            zout.writestr(i, data)
    return dst


def _mass(text):
    return float(re.search(r'name="mass">\s*<ssv:Real value="([^"]+)"', text).group(1))


def test_a_unit_defined_with_another_factor_is_converted(ssp, tmp_path):
    mass = {}

    def grams(text):  # 'kg' redefined as the gram: the value is given in grams
        mass["kg"] = _mass(text)
        text = text.replace(f'name="mass">\n      <ssv:Real value="{mass["kg"]!r}"',
                            f'name="mass">\n      <ssv:Real value="{mass["kg"] * 1000!r}"')
        return text.replace('<ssc:Unit name="kg">\n      <ssc:BaseUnit kg="1"/>',
                            '<ssc:Unit name="kg">\n      <ssc:BaseUnit kg="1" factor="0.001"/>')

    system = load_ssp(_with_design(ssp, tmp_path / "g.ssp", grams))
    assert system.units["vehicle"].parameters["mass"] == pytest.approx(mass["kg"], rel=1e-15)


def test_a_unit_defined_with_other_dimensions_is_refused(ssp, tmp_path, capsys):
    bad = _with_design(ssp, tmp_path / "m.ssp", lambda t: t.replace(
        '<ssc:Unit name="kg">\n      <ssc:BaseUnit kg="1"/>', '<ssc:Unit name="kg">\n      <ssc:BaseUnit m="1"/>'))
    with pytest.raises(SspError, match=r"design\.ssv line \d+: .*'mass'.*: the SSP defines unit 'kg' as m\^1 "
                                       r"\(factor 1, offset 0\), the FMU's 'kg' is kg\^1 .*other dimensions"):
        load_ssp(bad)
    csv = tmp_path / "r.csv"
    assert main(["run", str(bad), "--stop", "0.1", "--out", str(csv)]) != 0
    assert "other dimensions, no conversion" in capsys.readouterr().err and not csv.exists()


def test_conversion_arithmetic_factor_and_offset():
    degc = {"K": 1, "factor": 1.0, "offset": 273.15}
    kelvin = {"K": 1, "factor": 1.0, "offset": 0.0}
    assert convert_to_fmu_unit(20.0, "Real", "T", degc, kelvin) == pytest.approx(293.15)
    assert convert_to_fmu_unit(20.0, "Real", "T", kelvin, kelvin) == 20.0
    with pytest.raises(ValueError, match="a Integer cannot be converted"):
        convert_to_fmu_unit(3, "Integer", "T", degc, kelvin)


def test_params_file_units_are_read_too(built_fmus, fmu_dir, tmp_path, capsys):
    from vrtcosim.ssp import read_ssv

    ssv = tmp_path / "p.ssv"
    ssv.write_text('<?xml version="1.0" encoding="UTF-8"?>\n'
                   '<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
                   'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0" name="p">'
                   '<ssv:Parameters><ssv:Parameter name="vehicle.mass"><ssv:Real value="12000" unit="kg"/>'
                   '</ssv:Parameter></ssv:Parameters><ssv:Units><ssc:Unit name="kg">'
                   '<ssc:BaseUnit kg="1" factor="0.001"/></ssc:Unit></ssv:Units></ssv:ParameterSet>\n')
    assert read_ssv(ssv)["vehicle.mass"] == pytest.approx(12.0)
    ssv.write_text(ssv.read_text().replace('kg="1" factor="0.001"', 's="1"'))
    csv = tmp_path / "r.csv"
    rc = main(["run", "--params", str(ssv), "--fmu-dir", str(fmu_dir), "--stop", "0.1", "--out", str(csv)])
    err = capsys.readouterr().err
    assert rc != 0 and "p.ssv: parameter 'vehicle.mass': the SSP defines unit 'kg' as s^1" in err, err
    assert not csv.exists()
