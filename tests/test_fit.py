"""fit-thruster: recovery of known C_v, tau*, eta from synthetic noisy records; file format and errors."""
from __future__ import annotations

import math

import numpy as np
import pytest

from vrtcosim.cli import main
from vrtcosim.experiments.fit import (
    LoadCellRecord,
    RecordError,
    fit_record,
    read_loadcell_csv,
    slug_fundamental_ratio,
    synthetic_record,
    write_loadcell_csv,
)
from vrtcosim_fmus.thruster.physics import ThrusterModel, ThrusterParams

# rest, a staircase of rising steps, a long rest, a rise from (near) rest: 2 kHz keeps the test fast
STEPS = [(0.2, 0.0), (1.5, 2.0), (1.0, 4.0), (0.8, 6.0), (3.0, 0.0), (1.0, 3.0)]


def _truth(p: ThrusterParams):
    return ThrusterModel(p).C_v, p.tau_star, p.eta


@pytest.mark.parametrize("tau_star,eta", [(0.38, 4.0), (0.6, 3.0)])
def test_recovers_known_parameters_from_a_noisy_drifting_record(tau_star, eta):
    p = ThrusterParams(tau_star=tau_star, eta=eta)
    rec = synthetic_record(STEPS, rate=2000.0, params=p, noise_std=0.02, drift_rate=0.02, drift_amplitude=0.01,
                           offset=0.015, seed=3)
    rep = fit_record(rec)
    C_v, tau, et = _truth(p)
    assert rep["n_segments"] == 4
    # Tolerances: noise 0.02 N on 0.16-1.4 N levels gives per-segment tau* std ~1-4 % (reported by the fit);
    # the mean of 4 segments is within 5 %; C_v is set by the steady levels (thousands of samples): 1 %;
    # eta by the pulsation shape over every cycle: 2 %.
    assert rep["tau_star"] == pytest.approx(tau, rel=0.05)
    assert rep["C_v_N_Hz2"] == pytest.approx(C_v, rel=0.01)
    assert rep["eta"] == pytest.approx(et, rel=0.02)
    assert rep["fundamental_ratio"] == pytest.approx(slug_fundamental_ratio(et), rel=0.02)
    # each segment's reported uncertainty is honest: within 4 sigma of the truth
    for s in rep["segments"]:
        assert abs(s["tau_star"] - tau) < 4 * s["tau_star_std"] + 1e-9


def test_exact_on_a_clean_record_and_for_the_paper_waveform():
    p = ThrusterParams(waveform=1)  # eq. 5 as printed
    rec = synthetic_record(STEPS, rate=2000.0, params=p, noise_std=0.0, offset=0.02, seed=0)
    rep = fit_record(rec, waveform="paper")
    C_v, tau, eta = _truth(p)
    assert rep["tau_star"] == pytest.approx(tau, rel=1e-6)
    assert rep["C_v_N_Hz2"] == pytest.approx(C_v, rel=1e-6)
    assert rep["eta"] == pytest.approx(eta, rel=1e-6)
    assert rep["load_cell_offset_N"] == pytest.approx(0.02, rel=1e-9)  # from the initial rest


def test_slug_fundamental_ratio():
    assert slug_fundamental_ratio(2.0) == pytest.approx(1.0, rel=1e-6)  # w = 1 - cos(2 pi x)
    # eta = 4: w = 2 (1 - cos 4 pi x) on half the cycle; |c1| = 16/(3 pi) by direct integration
    assert slug_fundamental_ratio(4.0) == pytest.approx(16 / (3 * math.pi), rel=1e-6)
    assert slug_fundamental_ratio(4.0) < 4.0  # the ambiguity: the fundamental is not eta T


def test_csv_round_trip_and_cli_writes_a_parameter_file(tmp_path, capsys):
    p = ThrusterParams()
    rec = synthetic_record(STEPS[:4], rate=2000.0, params=p, noise_std=0.01, drift_rate=0.01, seed=5)
    csv = write_loadcell_csv(tmp_path / "loadcell.csv", rec, comment="synthetic")
    back = read_loadcell_csv(csv)
    np.testing.assert_array_equal(back.thrust, rec.thrust)
    assert back.meta["K_MC"] == p.K_MC
    out = tmp_path / "params.ssv"
    assert main(["fit-thruster", str(csv), "--out", str(out)]) == 0
    assert "tau* =" in capsys.readouterr().out
    for f in (out, out.with_suffix(".json"), out.with_suffix(".png")):
        assert f.is_file() and f.stat().st_size > 0
    from vrtcosim.ssp import read_ssv

    vals = read_ssv(out)
    # the file parametrises a thruster whose C_v is the fitted one
    fitted = ThrusterModel(ThrusterParams.from_dict(vals))
    assert fitted.C_v == pytest.approx(ThrusterModel(p).C_v, rel=0.01)
    assert vals["tau_star"] == pytest.approx(p.tau_star, rel=0.05)
    assert vals["waveform"] == 0 and vals["pulsation"] is True


def test_K_MC_is_fitted_when_both_command_columns_exist():
    rec = synthetic_record(STEPS[:3], rate=1000.0, noise_std=0.01, seed=1)
    both = LoadCellRecord(rec.time, rec.thrust, voltage=rec.voltage, frequency=4.0 * np.abs(rec.voltage))
    rep = fit_record(both)
    assert rep["K_MC_fitted_Hz_V"] == pytest.approx(4.0, rel=1e-12)
    assert rep["tau_star"] == pytest.approx(0.38, rel=0.05)


def _write(tmp_path, text, name="bad.csv"):
    f = tmp_path / name
    f.write_text(text)
    return f


def _rows(n, fn=lambda i: f"{i * 1e-3},{0.1},{2.0}"):
    return "\n".join(fn(i) for i in range(n)) + "\n"


@pytest.mark.parametrize("text,message", [
    ("time,voltage\n" + _rows(50, lambda i: f"{i},1"), "missing column 'thrust'"),
    ("thrust,voltage\n" + _rows(50, lambda i: "0.1,1"), "missing column 'time'"),
    ("time,thrust\n" + _rows(50, lambda i: f"{i},0.1"), "missing command column"),
    ("time,thrust,voltage\n" + _rows(5), "only 5 data rows"),
    ("time,thrust,voltage\n" + _rows(50, lambda i: f"{i},{'nan' if i == 7 else 0.1},2"),
     "'thrust' is not a finite number at sample 7"),
    ("time,thrust,voltage\n" + _rows(50, lambda i: f"{i},{'abc' if i == 3 else 0.1},2"),
     "'thrust' = 'abc' is not a number"),
    ("time,thrust,voltage\n" + _rows(50, lambda i: f"{i % 20},0.1,2"), "'time' is not strictly increasing"),
    ("time,thrust,voltage\n" + _rows(50, lambda i: f"{i},0.1"), "2 fields, the header has 3"),
    ("", "empty file"),
])
def test_malformed_csv_gives_one_line_errors(tmp_path, capsys, text, message):
    f = _write(tmp_path, "# K_MC = 4\n" + text)
    with pytest.raises(RecordError, match=message):
        read_loadcell_csv(f)
    assert main(["fit-thruster", str(f), "--out", str(tmp_path / "p.ssv")]) != 0
    err = capsys.readouterr().err.strip()
    assert message.split("'")[0] in err
    assert len(err.splitlines()) == 1 and "Traceback" not in err


def test_voltage_without_K_MC_and_no_rising_step(tmp_path, capsys):
    f = _write(tmp_path, "time,thrust,voltage\n" + _rows(100))
    assert main(["fit-thruster", str(f)]) != 0
    assert "give the motor-controller gain K_MC" in capsys.readouterr().err
    # a constant command from the first sample (8 periods long): the step is not in the record
    g = _write(tmp_path, "time,thrust,voltage\n" + _rows(1000), "const.csv")
    with pytest.raises(RecordError, match="no rising step segment.*starts with the thruster on"):
        fit_record(read_loadcell_csv(g, K_MC=4.0))
    assert main(["fit-thruster", str(tmp_path / "missing.csv")]) != 0
    assert "no such file" in capsys.readouterr().err
