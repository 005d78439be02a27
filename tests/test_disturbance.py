"""Disturbance rejection (Sec. VII): station keeping in a PM current, PD alone vs the observer law."""
from __future__ import annotations

import pytest

from vrtcosim.experiments import disturbance as dist


@pytest.fixture(scope="module")
def fmu_folder(built_fmus):
    return str(built_fmus["thruster"].parent)


@pytest.fixture(scope="module")
def short_runs(fmu_folder):
    s = dist.DisturbanceSettings(duration_s=30.0, discard_s=8.0)
    rows = [dist.run_law({"law": law, "settings": s.__dict__}, fmu_folder) for law in (0, 1)]
    return s, rows


def test_observer_law_follows_the_current_and_reduces_the_error(short_runs, tmp_path):
    s, rows = short_runs
    summ = dist.summarize(rows, s, out=tmp_path)
    # The current's band (0.5-6 rad/s, peak ~1.5 rad/s at 5 m) lies below the observer's 8 rad/s low-pass, and
    # the compensation cancels the drag difference the current causes: the estimate must follow the current
    # closely and the error must drop clearly (we measured a ratio of ~2.9 over 120 s; 1.5 leaves room for the
    # shorter window and other seeds, and a compensation that did nothing or had the wrong sign would fail).
    assert summ["observer_estimate_correlation"] > 0.9
    assert summ["rms_ratio_pd_over_observer"] > 1.5
    assert summ["rms_error_pd_m"] > 0 and summ["rms_error_observer_m"] > 0
    st = summ["settings"]
    for k in ("wind_speed_m_s", "spectrum", "depth_m", "seed", "duration_s", "step_s", "steps", "rms_window_s",
              "n_components", "band_rad_s"):
        assert st[k] is not None, k
    assert st["steps"] == round(s.duration_s / s.step_s)
    assert (tmp_path / "disturbance.png").stat().st_size > 10_000
    lines = (tmp_path / "disturbance_timeseries.csv").read_text().splitlines()
    assert lines[0].startswith("time_s,current_m_s,position_pd_m,position_observer_m")
    assert len(lines) > 100


def test_current_in_the_rms_window_is_the_ocean_units(short_runs):
    s, rows = short_runs
    pd, ob = rows
    assert pd["rms_current_m_s"] == ob["rms_current_m_s"]  # the same sea for both laws
    # the Ocean unit's synthesised current: its std over 22 s is near the spectrum's (0.041 m/s) -- within 30 %
    # (a 22 s window of a narrow-band process with ~6 s periods)
    assert pd["std_current_m_s"] == pytest.approx(pd["ocean_parameters"]["current_std"], rel=0.3)


def test_coarse_step_matches_fine_step():
    """The 5 ms step against 1 ms (same physics without FMI), both laws: RMS within 5 %."""
    for law in (0, 1):
        rms = {}
        for h in (0.005, 0.001):
            s = dist.DisturbanceSettings(duration_s=15.0, discard_s=5.0, step_s=h, engine="physics")
            rms[h] = dist.run_law({"law": law, "settings": s.__dict__})["rms_error_m"]
        print(f"law {law}: RMS {1e3 * rms[0.005]:.3f} mm at 5 ms, {1e3 * rms[0.001]:.3f} mm at 1 ms")
        assert rms[0.005] == pytest.approx(rms[0.001], rel=0.05)


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match="discard_s"):
        dist.DisturbanceSettings(duration_s=10.0, discard_s=20.0).validate()
    with pytest.raises(ValueError, match="law"):
        dist.run_law({"law": 3, "settings": {"engine": "physics"}})
    with pytest.raises(ValueError, match="whole number"):
        dist.run_law({"law": 0, "settings": {"engine": "physics", "duration_s": 1.0025, "discard_s": 0.0}})
    with pytest.raises(RuntimeError, match="law"):
        dist.summarize([None, None], dist.DisturbanceSettings())


def test_variants_baseline_without_the_observer_and_the_printed_forms(short_runs, fmu_folder, tmp_path):
    s, rows = short_runs
    extra = [dist.run_law({"variant": v, "settings": s.__dict__}, fmu_folder)
             for v in ("pd_force", "observer_eq17", "observer_eq20", "observer_eq17_eq20")]
    held = extra[0]
    # the force-command baseline is the observer law with the estimate held at zero
    assert held["law"] == 1 and held["variant"] == "pd_force"
    assert max(abs(x) for x in held["series"]["current_estimate"]) == 0.0
    summ = dist.summarize(rows + extra, s, out=tmp_path)
    v = summ["variants"]
    assert list(v) == list(dist.VARIANTS)  # every variant, in the table's order
    # the default runs are the summary's own numbers, unchanged by the extra variants
    assert v["pd_voltage"]["rms_error_m"] == summ["rms_error_pd_m"]
    assert v["observer"]["rms_error_m"] == summ["rms_error_observer_m"]
    for name, row in v.items():
        assert row["ratio_pd_force_over_this"] == v["pd_force"]["rms_error_m"] / row["rms_error_m"]
        if name.startswith("observer"):
            # each observer form follows the current and beats the same law with the observer off; the
            # printed forms differ from ours (a variant that changed nothing would give our number)
            assert row["estimate_correlation"] > 0.9, name
            assert row["ratio_pd_force_over_this"] > 1.3, name
            if name != "observer":
                assert row["rms_error_m"] != v["observer"]["rms_error_m"], name
    with pytest.raises(ValueError, match="variant 'bogus'"):
        dist.run_law({"variant": "bogus", "settings": s.__dict__}, fmu_folder)
    # the two default runs alone: no variants table
    assert "variants" not in dist.summarize(rows, s)


def test_variants_option_is_checked_on_the_command_line(tmp_path, capsys):
    from vrtcosim.cli import main

    with pytest.raises(SystemExit) as e:
        main(["disturbance", "--out", str(tmp_path / "d"), "--variants", "bogus"])
    assert e.value.code != 0
    assert "--variants" in capsys.readouterr().err and not (tmp_path / "d").exists()
