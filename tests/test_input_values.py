"""Values that mean what they say: number text as typed (ASCII decimal only), bounded options named,
invisible characters kept out of CSV headers."""
import pytest

from cli_util import rc_of
from vrtcosim.engine.recording import check_column
from vrtcosim.files import strict_float, strict_int


@pytest.mark.parametrize("text", ["1_2", "１２", "١٢", "0x10", "1e", ".", "", "1 2", "+-1"])
def test_number_text_is_ascii_decimal_only(text):
    with pytest.raises(ValueError, match="is not a decimal"):
        strict_float(text)
    assert strict_float(" 1.5e3 ") == 1500.0 and strict_int("-12") == -12
    with pytest.raises(ValueError):
        strict_int("1.0")


@pytest.mark.parametrize("args, msg", [
    (["--step", "1e300"], "--step '1e300' must be a finite number > 0 and <= 1e+09"),
    (["--interval", "1e300"], "--interval '1e300' must be a finite number > 0 and <= 1e+09"),
    (["--timeout", "1e300", "--isolate"], "--timeout '1e300' must be a finite number > 0 and <= 1e+09"),
    (["--stop", "1_0"], "--stop '1_0' is not a number"),
    (["--set", "K_MC=１２"], "'K_MC' = '１２' must be a number"),
    (["--set", "vehicle.mass=1_2"], "'mass' = '1_2' must be a number"),
])
def test_extreme_or_odd_option_values_are_named(built_fmus, fmu_dir, tmp_path, capsys, args, msg):
    csv = tmp_path / "r.csv"
    rc, err = rc_of(capsys, "run", "--fmu-dir", fmu_dir, "--stop", "0.1", "--out", csv, *args)
    assert rc in (1, 2) and msg in err and "Error" not in err.split(":")[1], err  # no raw OverflowError
    assert not csv.exists()


def test_ssv_values_with_odd_digits_are_refused(built_fmus, fmu_dir, tmp_path, capsys):
    ssv = tmp_path / "p.ssv"
    ssv.write_text('<?xml version="1.0" encoding="UTF-8"?>\n<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/'
                   'SSP1/SystemStructureParameterValues" version="1.0" name="p"><ssv:Parameters>'
                   '<ssv:Parameter name="K_MC"><ssv:Real value="4_0"/></ssv:Parameter></ssv:Parameters>'
                   '</ssv:ParameterSet>\n')
    csv = tmp_path / "r.csv"
    rc, err = rc_of(capsys, "run", "--params", ssv, "--fmu-dir", fmu_dir, "--stop", "0.1", "--out", csv)
    assert rc != 0 and "p.ssv" in err and "'4_0' is not a valid value of the atomic type 'xs:double'" in err, err
    assert not csv.exists()
    from vrtcosim.ssp import read_ssv
    from vrtcosim.ssp.xml import SspError

    ssv.write_text(ssv.read_text().replace("4_0", "４"))  # without the schema, the parser itself refuses it
    with pytest.raises(SspError, match=r"parameter 'K_MC': value '４' is not a valid Real"):
        read_ssv(ssv, validate=False)


@pytest.mark.parametrize("name", ["thruster\u202e.thrust", "vehicle.po\u00a0sition", "a\u200b.b", "x\u2028.y"])
def test_invisible_characters_never_reach_a_csv_header(name):
    with pytest.raises(ValueError, match="invisible formatting characters"):
        check_column(name)
    assert check_column("vehicle.position") == "vehicle.position"
