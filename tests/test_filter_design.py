"""Observer filter design (Fig. 16, eq. 21) against closed forms."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from vrtcosim.cli import main
from vrtcosim.experiments.filter_design import (
    _integral,
    cutoff_for_fraction,
    filter_design,
    first_order_fraction,
    half_power_points,
    sharp_fraction,
    unit_wind_variants,
)
from vrtcosim_fmus.ocean import physics as oc


@pytest.mark.parametrize("U", [1.0, 5.0, 12.0])
def test_sharp_elevation_fraction_is_eq21_in_closed_form(U):
    A, B = oc.pm_constants(U)
    wc = np.array([0.5, 1.0, 2.0, 5.0]) * oc.pm_peak(U)
    S = lambda w: A * w ** -5 * np.exp(-B / w ** 4)  # noqa: E731 - eq. 19
    lo = (B / 700) ** 0.25
    numeric = [_integral(S, lo, w) / _integral(S, lo, 1e6 * B ** 0.25) for w in wc]
    np.testing.assert_allclose(sharp_fraction(wc, "elevation", U), numeric, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(sharp_fraction(wc, "elevation", U), np.exp(-B / wc ** 4), rtol=1e-12)
    # the 95 % cutoff: (B / ln(1/0.95))^(1/4), always 2.22 times the peak (4B/5)^(1/4) -- whatever U
    c95 = cutoff_for_fraction(0.95, "sharp", "elevation", U)
    assert c95 == pytest.approx((B / math.log(1 / 0.95)) ** 0.25, rel=1e-12)
    assert c95 / oc.pm_peak(U) == pytest.approx((1 / (0.8 * math.log(1 / 0.95))) ** 0.25, rel=1e-12)


def test_sharp_velocity_fraction_at_the_surface_is_erfc():
    U = 5.0
    _, B = oc.pm_constants(U)
    wc = np.array([1.0, 1.5, 2.0, 4.0])
    np.testing.assert_allclose(sharp_fraction(wc, "velocity", U, 0.0),
                               [math.erfc(math.sqrt(B) / w ** 2) for w in wc], rtol=1e-6)
    # at depth: the same as the Ocean unit's own (independent) quadrature
    for w in wc:
        assert sharp_fraction(w, "velocity", U, 5.0) == pytest.approx(oc.velocity_energy_fraction(w, U, 5.0),
                                                                      rel=1e-6, abs=1e-12)


def test_first_order_fraction_limits():
    U = 5.0
    _, B = oc.pm_constants(U)
    # large w_c: 1 - m2/(m0 w_c^2) with m2/m0 = sqrt(pi B) for the PM elevation spectrum
    wc = 200.0
    deficit = 1 - first_order_fraction(wc, "elevation", U)
    assert deficit == pytest.approx(math.sqrt(math.pi * B) / wc ** 2, rel=2e-3)
    f = first_order_fraction(np.array([0.5, 1, 2, 4, 8, 16]), "velocity", U, 5.0)
    assert np.all(np.diff(f) > 0) and f[-1] < 1
    # a first-order filter needs a higher cutoff than a sharp one for the same fraction
    assert cutoff_for_fraction(0.95, "first_order", "elevation", U) > cutoff_for_fraction(0.95, "sharp", "elevation", U)
    # eq. 20's tau = 0.4125/w_c puts the -3 dB point at w_c/0.4125: the same curve, w_c scaled
    a = first_order_fraction(3.0, "elevation", U, tau_factor=0.4125)
    b = first_order_fraction(3.0 / 0.4125, "elevation", U)
    assert a == pytest.approx(b, rel=1e-9)


def test_experiment_writes_figure_table_and_summary(tmp_path):
    s = filter_design(tmp_path, n_grid=40)
    pm = s["pm"]
    d = oc.OceanParams()
    assert pm["wind_speed_m_s"] == d.wind_speed and s["settings"]["depth_m"] == d.depth
    assert pm["peak_rad_s"] == pytest.approx(oc.pm_peak(d.wind_speed))
    assert pm["cutoff_95_rad_s"] == pytest.approx(oc.pm_cutoff(0.95, d.wind_speed))
    chk = s["filter_design"]["paper_check"]
    assert chk["unit_wind"]["peak_rad_s"] == pytest.approx(0.877 * 9.81, rel=1e-3)  # U = 1 m/s: 8.6 rad/s
    for name in ("filter_design.png", "filter_design.csv", "filter_design_unit_wind.csv", "filter_design.json"):
        assert (tmp_path / name).stat().st_size > 0
    assert json.loads((tmp_path / "filter_design.json").read_text())["pm"]["peak_rad_s"] == pytest.approx(pm["peak_rad_s"])
    rows = (tmp_path / "filter_design.csv").read_text().splitlines()
    assert rows[0].startswith("omega_c_rad_s,elevation_sharp") and len(rows) == 41


def test_cli_and_bad_input(tmp_path, capsys):
    assert main(["filter-design", "--out", str(tmp_path), "--wind-speed", "8"]) == 0
    assert "wind 8 m/s" in capsys.readouterr().out
    assert main(["filter-design", "--out", str(tmp_path), "--fraction", "1.5"]) != 0
    assert "--fraction" in capsys.readouterr().err
    with pytest.raises(ValueError, match="'depth'"):
        filter_design(None, depth=-1.0)


def test_variant_table_sharp_elevation_ratio_is_2p22_for_any_wind():
    v = unit_wind_variants(readings={"a": 0.5, "b": 1.0, "c": 7.3, "d": 20.0, "dimensionless": None})
    exact = (1 / (0.8 * math.log(1 / 0.95))) ** 0.25
    for name, rd in v["readings"].items():
        assert rd["sharp_elevation_ratio"] == pytest.approx(exact, rel=1e-9), name
        assert round(rd["sharp_elevation_ratio"], 2) == 2.22
        assert rd["eq21_cutoff_95"] == rd["cutoff_95"]["elevation_sharp"]
        # at the surface every fraction depends on omega_c U / g only: the same ratios at every wind
        for c, ratios in rd["cutoff_over_corner"].items():
            for k, x in ratios.items():
                assert x == pytest.approx(v["readings"]["b"]["cutoff_over_corner"][c][k], rel=1e-6), (name, c, k)
    # the dimensionless reading is the dimensional spectrum at U = g, frequencies in g/U
    d = v["readings"]["dimensionless"]
    assert d["corners"]["elevation"]["peak"] == pytest.approx((0.8 * oc.BETA) ** 0.25, rel=1e-12)
    assert d["cutoff_95"]["velocity_first_order"] == pytest.approx(
        v["readings"]["b"]["cutoff_95"]["velocity_first_order"] / oc.G, rel=1e-6)


@pytest.mark.parametrize("kind", ["elevation", "velocity"])
def test_half_power_points_halve_the_peak(kind):
    U = 3.0
    lo, hi = half_power_points(kind, U)
    S = oc.pm_spectrum if kind == "elevation" else oc.velocity_spectrum
    wp = oc.pm_peak(U) if kind == "elevation" else oc.velocity_peak(U, 0.0)
    peak = float(S(np.array([wp]), U)[0])
    assert lo < wp < hi
    for w in (lo, hi):
        assert float(S(np.array([w]), U)[0]) == pytest.approx(peak / 2, rel=1e-9)


def test_which_unit_wind_combinations_agree_with_the_paper():
    """The rule of docs/ocean.md, applied: the corner within 20 % of 0.75, the cutoff of 8, the ratio of 10."""
    v = unit_wind_variants()
    assert {(a["reading"], a["corner"]) for a in v["corner_agreeing"]} == {
        ("dimensionless_omega_U_over_g", "peak"), ("dimensionless_omega_U_over_g", "lower_half_power")}
    assert [(a["reading"], a["corner"], a["variant"]) for a in v["agreeing"]] == [
        ("dimensionless_omega_U_over_g", "peak", "velocity_first_order")]
    a = v["agreeing"][0]
    assert a["corner_rad_s"] == pytest.approx(0.877, abs=1e-3) and a["cutoff_rad_s"] == pytest.approx(9.14, abs=0.01)
    # every other combination misses at least one of the three by more than 20 %
    for name, rd in v["readings"].items():
        for c in ("peak", "lower_half_power"):
            wc = rd["corners"]["elevation"][c]
            for k, x in rd["cutoff_95"].items():
                ok = all(abs(y / ref - 1) <= 0.2 for y, ref in ((wc, 0.75), (x, 8.0), (x / wc, 10.0)))
                assert ok == ((name, c, k) == ("dimensionless_omega_U_over_g", "peak", "velocity_first_order"))
