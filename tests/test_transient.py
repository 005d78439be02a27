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
