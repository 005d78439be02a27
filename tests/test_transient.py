"""Thrust transient through the Thruster FMU (Figs. 6-9): the fitted tau* against the FMU's own."""
from __future__ import annotations

import json

import pytest

from vrtcosim.experiments.transient import transient

# reduced set: two levels at a 2 kHz load cell (the paper's 10 kHz in the full experiment)
FAST = dict(levels_N=(0.4, 1.2), sample_rate=2000.0, min_duration=0.6, n_periods=8.0)


def test_fitted_tau_star_within_5_percent_of_the_fmu(thruster_fmu, tmp_path):
    s = transient(tmp_path, fmu=thruster_fmu, seed=2, **FAST)
    tr = s["transient"]
    # Tolerance 5 %.  With 0.01 N load-cell noise at 2 kHz the per-level fit has a std of
    # 0.4-0.7 % (reported as tau_star_fit_std), so 5 % is > 7 sigma: a failure means a model mismatch.
    assert tr["tau_star_fit"] == pytest.approx(tr["tau_star_model"], rel=0.05)
    for row in tr["levels"]:
        assert row["tau_star_fit"] == pytest.approx(row["tau_star_model"], rel=0.05)
        assert row["tau_star_fit_std"] < 0.02 * row["tau_star_model"]
        # Fig. 7: settling time 3 tau = 3 tau*/f, close to the actuation period 1/f (3 tau* = 1.14)
        assert row["settling_time_fit_s"] / row["actuation_period_s"] == pytest.approx(3 * row["tau_star_fit"])
        assert row["T_ss_fit_N"] == pytest.approx(row["level_N"], rel=0.01)
    assert tr["C_v_fit_N_Hz2"] == pytest.approx(tr["C_v_model_N_Hz2"], rel=0.01)
    assert tr["tau_star_model"] == 0.38  # the FMU's default, read back from its modelDescription
    for name in ("transient.csv", "transient.json", "transient_fig6.png", "transient_fig7.png",
                 "transient_fig8.png", "transient_fig9.png"):
        assert (tmp_path / name).stat().st_size > 0
    saved = json.loads((tmp_path / "transient.json").read_text())
    assert saved["settings"]["seed"] == 2 and saved["settings"]["sample_rate_Hz"] == 2000.0
    assert saved["transient"]["tau_star_fit"] == pytest.approx(tr["tau_star_fit"])


def test_noise_free_fit_recovers_a_changed_tau_star_exactly(thruster_fmu):
    """The fit's model is the FMU's model: without noise it returns the FMU's parameter to round-off."""
    s = transient(None, fmu=thruster_fmu, params={"tau_star": 0.55}, noise_std=0.0, offset_std=0.0,
                  drift_std=0.0, levels_N=(0.5,), sample_rate=1000.0, min_duration=0.5)
    assert s["transient"]["tau_star_model"] == 0.55
    assert s["transient"]["tau_star_fit"] == pytest.approx(0.55, rel=1e-6)


def test_bad_inputs(thruster_fmu):
    with pytest.raises(ValueError, match="needs .* V > V_max"):
        transient(None, fmu=thruster_fmu, levels_N=(5.0,), sample_rate=500.0)
    with pytest.raises(ValueError, match="'bogus' is not a parameter"):
        transient(None, fmu=thruster_fmu, params={"bogus": 1.0})
    with pytest.raises(FileNotFoundError, match="not found"):
        transient(None, fmu="no/such/Thruster.fmu")


def test_causal_mean_is_zero_before_the_step_and_sees_no_future_sample():
    import numpy as np

    from vrtcosim.experiments.transient import causal_mean

    rng = np.random.default_rng(3)
    x = 0.05 + 0.01 * rng.standard_normal(400)  # a load-cell offset and noise before the step ...
    x[100:] += 1.0  # ... and a unit step at sample 100
    m = causal_mean(x, 100, 40)
    assert np.all(m[:100] == 0.0)
    # after the step: the trailing 40 samples, the ones before the step counted as zero
    assert m[119] == pytest.approx(np.sum(x[100:120]) / 40, rel=1e-12)
    assert m[300] == pytest.approx(np.mean(x[261:301]), rel=1e-12)
    y = x.copy()
    y[250:] = -7.0  # changing the future changes nothing before it
    assert np.array_equal(causal_mean(y, 100, 40)[:250], m[:250])


def test_records_per_level_are_independent_draws_and_the_first_is_the_single_record(thruster_fmu, tmp_path):
    one = dict(levels_N=(0.6,), sample_rate=1000.0, min_duration=0.5, n_periods=6.0)
    s1 = transient(None, fmu=thruster_fmu, seed=4, **one)["transient"]
    s3 = transient(tmp_path, fmu=thruster_fmu, seed=4, records=3, **one)
    tr = s3["transient"]
    assert tr["records_per_level"] == 3 and s3["settings"]["seeds"] == [4, 5, 6]
    assert [r["seed"] for r in tr["records"]] == [4, 5, 6]
    assert tr["records"][0]["tau_star_fit"] == s1["levels"][0]["tau_star_fit"]  # bit for bit
    taus = [r["tau_star_fit"] for r in tr["records"]]
    assert len(set(taus)) == 3  # three noise draws, three fits
    assert tr["tau_star_fit"] == pytest.approx(sum(taus) / 3, rel=1e-12)
    assert tr["levels"][0]["tau_star_record_std"] > 0
    for t in taus:
        assert t == pytest.approx(0.38, rel=0.05)
    # Fig. 8's data set: every record's causal mean, exactly zero before t* = 0, near 1 at t* = 4
    import csv

    with open(tmp_path / "transient_fig8.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["record"] for r in rows} == {"0", "1", "2"}
    before = [float(r["causal_mean"]) for r in rows if float(r["t_star"]) < 0]
    assert before and all(v == 0.0 for v in before)
    late = [float(r["causal_mean"]) for r in rows if float(r["t_star"]) >= 3.9]
    assert all(abs(v - 1.0) < 0.1 for v in late)
    with open(tmp_path / "transient_records.csv") as f:
        assert len(list(csv.DictReader(f))) == 3
    with pytest.raises(ValueError, match="'records' = 0"):
        transient(None, fmu=thruster_fmu, records=0, **one)


def test_records_option_is_checked_on_the_command_line(tmp_path, capsys):
    from vrtcosim.cli import main

    with pytest.raises(SystemExit) as e:
        main(["transient", "--out", str(tmp_path / "t"), "--records", "0"])
    assert e.value.code != 0
    assert "--records" in capsys.readouterr().err and not (tmp_path / "t").exists()
