"""``vrtcosim run`` and ``vrtcosim plot`` end to end (in process, through cli.main)."""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from vrtcosim.cli import main
from vrtcosim.engine.recording import read_csv, read_sidecar


def _run(capsys, *args):
    rc = main(["run", *map(str, args)])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_run_default_system_with_set_record_interval(built_fmus, fmu_dir, tmp_path, capsys):
    csv = tmp_path / "r.csv"
    rc, out, err = _run(capsys, "--fmu-dir", fmu_dir, "--stop", "0.2", "--out", csv, "--set", "K_MC=5",
                        "--record", "vehicle.position,thruster.thrust", "--record", "controller.voltage",
                        "--interval", "0.05")
    assert rc == 0, err
    assert "200 steps" in out and str(csv) in out
    data = read_csv(csv)
    assert data.dtype.names == ("time", "vehicle.position", "thruster.thrust", "controller.voltage")
    assert np.array_equal(data["time"], [0.0, 0.05, 0.1, 0.15, 0.2])
    side = read_sidecar(csv)
    assert side["outcome"] == "completed" and side["order"] == ["ocean", "thruster", "vehicle", "controller"]
    # the design quantity reaches every unit bound to it
    assert side["parameters"]["thruster"]["K_MC"] == 5.0 and side["parameters"]["controller"]["K_MC"] == 5.0
    assert side["command_line"][:2] == ["vrtcosim", "run"]


def test_run_jacobi_default_records_every_output(built_fmus, fmu_dir, tmp_path, capsys):
    csv = tmp_path / "j.csv"
    rc, out, err = _run(capsys, "--fmu-dir", fmu_dir, "--stop", "0.05", "--algorithm", "jacobi", "--out", csv,
                        "--quiet")
    assert rc == 0, err
    assert out == ""
    cols = read_csv(csv).dtype.names
    assert "vehicle.position" in cols and "thruster.thrust_step_average" in cols and "ocean.current_velocity" in cols
    assert read_sidecar(csv)["algorithm"] == "jacobi"


def test_run_builds_missing_fmus_saying_so(built_fmus, tmp_path, capsys):
    d = tmp_path / "fmus"
    d.mkdir()
    for unit, p in built_fmus.items():
        if unit != "ocean":
            shutil.copy(p, d / p.name)
    rc, out, err = _run(capsys, "--fmu-dir", d, "--stop", "0.01", "--out", tmp_path / "r.csv", "--quiet")
    assert rc == 0, err
    assert f"vrtcosim run: building {d / 'Ocean.fmu'} (missing)" in err
    assert (d / "Ocean.fmu").exists()


def test_run_an_exported_ssp(built_fmus, fmu_dir, tmp_path, capsys):
    ssp = tmp_path / "system.ssp"
    assert main(["export-ssp", "--fmu-dir", str(fmu_dir), "--out", str(ssp), "--stop", "0.1"]) == 0
    capsys.readouterr()
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    rc, out, err = _run(capsys, ssp, "--out", a, "--quiet", "--record", "vehicle.position,controller.voltage")
    assert rc == 0, err
    rc, out, err = _run(capsys, "--fmu-dir", fmu_dir, "--stop", "0.1", "--out", b, "--quiet",
                        "--record", "vehicle.position,controller.voltage")
    assert rc == 0, err
    ra, rb = read_csv(a), read_csv(b)
    for n in ra.dtype.names:
        assert np.array_equal(ra[n], rb[n]), n  # the SSP runs exactly the default system


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # an overrun on a loaded machine is counted, not failed
def test_run_real_time(built_fmus, fmu_dir, tmp_path, capsys):
    csv = tmp_path / "rt.csv"
    rc, out, err = _run(capsys, "--fmu-dir", fmu_dir, "--stop", "0.2", "--real-time", "--rtf", "2", "--out", csv,
                        "--record", "vehicle.position")
    assert rc == 0, err
    side = read_sidecar(csv)
    rt = side["realtime"]
    assert side["real_time"] is True and rt["steps"] >= 200 and rt["rtf"] == 2.0
    assert rt["wall_s"] >= 0.2 / 2 * 0.95  # paced: 0.2 s simulated at twice real time
    assert "real time: lateness p50" in out


def test_swap_to_a_rig_that_never_answers_is_a_clear_error(built_fmus, fmu_dir, tmp_path, capsys):
    csv = tmp_path / "hw.csv"
    rc, out, err = _run(capsys, "--fmu-dir", fmu_dir, "--stop", "0.1", "--out", csv, "--quiet",
                        "--swap", "thruster=udp://127.0.0.1:9?hello_timeout=0.3")
    assert rc == 1
    line = [ln for ln in err.splitlines() if "error" in ln][0]
    assert "thruster" in line
    assert read_sidecar(csv)["outcome"] == "failed"
    rc, out, err = _run(capsys, "--fmu-dir", fmu_dir, "--stop", "0.1", "--out", csv, "--swap", "thruster")
    assert rc == 2 and "expected UNIT=URL" in err


def test_plot(built_fmus, fmu_dir, tmp_path, capsys):
    csv = tmp_path / "r.csv"
    rc, _, err = _run(capsys, "--fmu-dir", fmu_dir, "--stop", "0.1", "--out", csv, "--quiet")
    assert rc == 0, err
    assert main(["plot", str(csv)]) == 0
    png = tmp_path / "r.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = tmp_path / "v.png"
    assert main(["plot", str(csv), "--out", str(out), "--vars", "vehicle,thruster.thrust", "--per", "variable"]) == 0
    assert out.stat().st_size > 1000
    capsys.readouterr()
    assert main(["plot", str(csv), "--vars", "vehicle.positon"]) != 0
    assert "error: no column or unit 'vehicle.positon' in the results (did you mean: vehicle.position," in \
        capsys.readouterr().err
