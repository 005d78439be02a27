"""Frequency responses (Figs. 11-14): the co-simulation is right, and every speed-up is harmless.

Tolerances: the issue's 0.5 dB for the co-simulation against a direct solve_ivp
integration of the same nonlinear equations.  Each shortcut against the brute-force
way is held to SHORTCUT_DB = 0.15 dB: the measured differences are <= 0.07 dB (see
docs/reproduction.md), so a shortcut that regressed by 2x would still pass but
one that ate a third of the 0.5 dB budget would not.  The linear model's error is
printed, not asserted.
Reduced grids and shortened settle/fit windows keep this module at ~20 s.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from vrtcosim.experiments import freqresp as fr
from vrtcosim.experiments import freqresp_reference as frref
from vrtcosim.experiments import unstated
from vrtcosim.experiments.common import get_regime

SHORT = {"settle_s": 6.0, "fit_s": 6.0}
SHORTCUT_DB = 0.15


@pytest.fixture(scope="module")
def fmu_folder(built_fmus):
    return str(built_fmus["thruster"].parent)


def _gain(loop, regime, w, fmu_folder=None, **settings):
    s = dict(SHORT)
    s.update(settings)
    return fr.run_case({"loop": loop, "regime": regime, "omega": w, "settings": s}, fmu_folder)


# --------------------------------------------------------------------------- the measurement itself


def test_fit_sinusoid_recovers_fundamental_beside_harmonics_and_drift():
    w = 0.7
    t = np.arange(400) * (2 * math.pi / w / 200)  # two whole periods
    y = 0.3 + 0.01 * t + 1.7 * np.sin(w * t - 0.4) + 0.2 * np.sin(3 * w * t + 1.0) + 0.05 * np.cos(2 * w * t)
    f = fr.fit_sinusoid(t, y, w)
    assert f["amplitude"] == pytest.approx(1.7, rel=1e-10)
    assert f["phase"] == pytest.approx(-0.4, abs=1e-10)
    assert f["drift"] == pytest.approx(0.01, rel=1e-8)
    with pytest.raises(ValueError, match="samples"):
        fr.fit_sinusoid(t[:5], y[:5], w)


def test_schedule_whole_steps_per_period_and_bounded_step():
    s = fr.FreqSettings()
    for loop in fr.LOOPS:
        for w in fr.frequency_grid():
            h_ns, N, K = s.schedule(loop, float(w))
            T_ns = 2 * math.pi / w * 1e9
            assert abs(N * h_ns - T_ns) <= N  # N whole steps make one period (to the ns)
            assert h_ns <= (s.h_max_open if loop == "open" else s.h_max_closed) * 1e9 + 1
            assert N >= s.steps_per_period


def test_grid_is_shared_and_spans_every_cutoff():
    g = fr.frequency_grid()
    assert g.size >= 12 and g[0] <= 0.05 + 1e-12
    for loop in fr.LOOPS:
        for reg in ("cruising", "transition", "docking"):
            m = fr.linear_model(reg)
            from vrtcosim.experiments.linear import cutoff

            c = cutoff(m.open_loop() if loop == "open" else m.closed_loop(), -3.0, 1e-3, 20.0)
            assert g[0] < c < g[-1], (loop, reg, c)


# --------------------------------------------------------------------------- co-simulation vs solve_ivp

CASES = [("open", "cruising", 1.5), ("open", "docking", 0.8), ("closed", "transition", 1.0),
         ("closed", "docking", 0.5)]


@pytest.mark.parametrize("loop,regime,w", CASES)
def test_cosim_matches_solve_ivp(fmu_folder, loop, regime, w):
    """The FMUs through the master (coarse steps, ZOH) against scipy on the same equations in continuous time."""
    r = _gain(loop, regime, w, fmu_folder)
    q = frref.reference_response({"loop": loop, "regime": regime, "omega": w, "settings": SHORT})
    lin = float(fr._db(fr.linear_response(loop, regime, w))[0])
    print(f"{loop} {regime} w={w}: co-sim {r['gain_db']:.3f} dB, solve_ivp {q['gain_db']:.3f} dB, "
          f"linear model {lin:.3f} dB (its error {lin - r['gain_db']:+.2f} dB, reported only)")
    assert abs(r["gain_db"] - q["gain_db"]) < 0.5
    assert abs(r["phase_deg"] - q["phase_deg"]) < 5.0  # the co-sim's ZOH delay is h/2: < 1 deg here


# --------------------------------------------------------------------------- each shortcut


@pytest.mark.parametrize("loop,regime,w", [("open", "cruising", 3.0), ("closed", "transition", 1.0)])
def test_coarse_step_matches_fine_step(loop, regime, w):
    """Shortcut 1: the step set by the control bandwidth (21/20 ms here) against 1 ms steps."""
    coarse = _gain(loop, regime, w, engine="physics")
    fine = _gain(loop, regime, w, engine="physics", h=0.001)
    assert coarse["h_s"] > 0.015 and fine["steps"] > 10 * coarse["steps"]
    print(f"{loop} {regime} w={w}: h={coarse['h_s']:.4f} s {coarse['gain_db']:.3f} dB, 1 ms {fine['gain_db']:.3f} dB")
    assert abs(coarse["gain_db"] - fine["gain_db"]) < SHORTCUT_DB


def test_calm_water_without_ocean_unit_is_exact(fmu_folder):
    """Shortcut 2: dropping the Ocean unit (calm water) changes nothing at all."""
    a = _gain("closed", "docking", 2.0, fmu_folder)
    b = _gain("closed", "docking", 2.0, fmu_folder, ocean=True)
    assert a["gain_db"] == b["gain_db"] and a["phase_deg"] == b["phase_deg"]


@pytest.mark.parametrize("loop,regime,w", [("open", "docking", 0.5), ("open", "cruising", 3.0),
                                           ("closed", "docking", 3.0)])
def test_steady_state_start_matches_long_run_from_rest(loop, regime, w):
    """Shortcut 3: start in the harmonic-balance/linear steady state and settle 15 s, vs from rest for 90 s
    and a fit over 4x as many periods."""
    fast = fr.run_case({"loop": loop, "regime": regime, "omega": w, "settings": {"engine": "physics"}})
    slow = fr.run_case({"loop": loop, "regime": regime, "omega": w,
                        "settings": {"engine": "physics", "start": "rest", "settle_s": 90.0, "fit_s": 80.0,
                                     "max_fit_periods": 64}})
    print(f"{loop} {regime} w={w}: {fast['gain_db']:.3f} dB ({fast['steps']} steps) vs {slow['gain_db']:.3f} dB "
          f"({slow['steps']} steps)")
    assert slow["steps"] > 3 * fast["steps"]
    assert abs(fast["gain_db"] - slow["gain_db"]) < SHORTCUT_DB


def test_all_shortcuts_together_match_brute_force():
    """Everything at once against brute force: 1 ms, from rest, Ocean unit in, long settle, long fit."""
    fast = fr.run_case({"loop": "open", "regime": "cruising", "omega": 2.0, "settings": {"engine": "physics"}})
    brute = fr.run_case({"loop": "open", "regime": "cruising", "omega": 2.0,
                         "settings": {"engine": "physics", "h": 0.001, "start": "rest", "ocean": True,
                                      "settle_s": 20.0, "fit_s": 20.0}})
    print(f"open cruising w=2: fast {fast['gain_db']:.3f} dB in {fast['steps']} steps, brute force "
          f"{brute['gain_db']:.3f} dB in {brute['steps']} steps")
    assert brute["steps"] > 30 * fast["steps"]
    assert abs(fast["gain_db"] - brute["gain_db"]) < SHORTCUT_DB


def test_fmu_and_physics_engines_agree(fmu_folder):
    a = _gain("open", "transition", 2.0, fmu_folder)
    b = _gain("open", "transition", 2.0, engine="physics")
    assert a["gain_db"] == pytest.approx(b["gain_db"], abs=1e-9)


# --------------------------------------------------------------------------- inputs


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="regime"):
        fr.run_case({"loop": "open", "regime": "hovering", "omega": 1.0, "settings": {"engine": "physics"}})
    with pytest.raises(ValueError, match="omega"):
        fr.run_case({"loop": "open", "regime": "docking", "omega": -1.0, "settings": {"engine": "physics"}})
    with pytest.raises(ValueError, match="loop"):
        fr.run_case({"loop": "sideways", "regime": "docking", "omega": 1.0, "settings": {"engine": "physics"}})
    with pytest.raises(ValueError, match="start"):
        fr.FreqSettings(start="later").validate()
    with pytest.raises(ValueError, match="fmu_dir"):
        fr.run_case({"loop": "open", "regime": "docking", "omega": 1.0})


# --------------------------------------------------------------------------- the paper's open loop (trim drive)

REGIME_NAMES = ("cruising", "transition", "docking")


def _reduced_grid(regime):
    """Three grid points from 0.05 rad/s to 0.8 x the regime's linear cutoff (where the 0.5 dB claim applies)."""
    wc = fr.linear_cutoff("open", regime)
    return [0.05, 0.3 * wc, fr.BELOW_CUTOFF_FRACTION * wc]


@pytest.mark.parametrize("regime", REGIME_NAMES)
def test_paper_open_loop_within_half_db_of_G_below_cutoff(fmu_folder, regime):
    """V = V_trim x_d/A through the FMUs and the master vs |G(jw)| V_trim/A, at every point w <= 0.8 x the cutoff."""
    for w in _reduced_grid(regime):
        r = _gain("open", regime, w, fmu_folder)
        assert r["command_law"] == "trim" and r["saturated_fraction"] == 0.0
        lin = float(fr._db(fr.linear_response("open", regime, w, law="trim"))[0])
        print(f"{regime} w={w:.3f}: co-sim {r['gain_db']:.3f} dB, |G| V_trim/A {lin:.3f} dB")
        assert abs(r["gain_db"] - lin) < 0.5


@pytest.mark.parametrize("regime", REGIME_NAMES)
def test_open_loop_start_and_drift_change_gains_by_at_most_005_db(regime):
    """The integrating plant: a start on the periodic (harmonic-balance) orbit vs a start from rest, whose offset
    and decaying drift the fit's offset and drift terms absorb after 60 s of settling."""
    for w in _reduced_grid(regime)[1:]:
        periodic = fr.run_case({"loop": "open", "regime": regime, "omega": w, "settings": {"engine": "physics"}})
        rest = fr.run_case({"loop": "open", "regime": regime, "omega": w,
                            "settings": {"engine": "physics", "start": "rest", "settle_s": 60.0}})
        print(f"{regime} w={w:.3f}: periodic start {periodic['gain_db']:.4f} dB, from rest {rest['gain_db']:.4f} dB")
        assert abs(periodic["gain_db"] - rest["gain_db"]) <= 0.05


def test_below_cutoff_uses_the_linear_cutoff():
    w = np.array([0.1, 0.2, 0.29, 0.3, 0.5])
    assert list(fr.below_linear_cutoff(w, 0.37, 10.0)) == [True, True, True, False, False]  # 0.8 x 0.37 = 0.296
    assert list(fr.below_linear_cutoff(w, math.nan, 1.0)) == [True] * 5
    assert list(fr.below_linear_cutoff(w, math.nan, -5.0)) == [False] * 5


def _rows(loop, regimes, grid, **settings):
    s = dict(SHORT, engine="physics", **settings)
    return [fr.run_case({"loop": loop, "regime": r, "omega": float(w), "settings": s}) for r in regimes for w in grid]


def test_open_loop_figure_shows_regimes_points_linear_curves_and_minus_3_db(tmp_path):
    """The plotted data (not the pixels): per regime the linear |G| V_trim/A curve and the co-simulated points,
    and the -3 dB line; the feed-forward law goes to a figure of its own."""
    grid = [0.1, 0.4, 1.5]
    s = fr.FreqSettings(**SHORT, engine="physics")
    rows = _rows("open", REGIME_NAMES, grid)
    summ = fr.summarize("open", rows, grid, s, out=tmp_path)
    assert {"open_loop.png", "open_loop_cruising.png", "open_loop.csv"} <= {p.name for p in tmp_path.iterdir()}
    fig = fr.loop_figure("open", fr.curves_from_rows("open", rows, REGIME_NAMES, s), grid, REGIME_NAMES, s)
    lines = fig.axes[0].get_lines()
    for reg in REGIME_NAMES:
        lab = get_regime(reg).label
        lin = [ln for ln in lines if ln.get_label() == f"{lab}: linear model, $f_0$ = {get_regime(reg).f0:g} Hz"]
        pts = [ln for ln in lines if ln.get_label() == f"{lab}: co-simulation (FMUs)"]
        assert len(lin) == 1 and len(pts) == 1, reg
        x, y = lin[0].get_data()
        np.testing.assert_allclose(y, fr._db(fr.linear_response("open", reg, x, law="trim")), atol=1e-9)
        px, py = pts[0].get_data()
        np.testing.assert_allclose(px, grid)
        np.testing.assert_allclose(py, [r["gain_db"] for r in rows if r["regime"] == reg])
        assert py[0] > py[-1] + 20  # the integrator: high at low frequency, falling through -3 dB
        assert math.isfinite(summ["cutoff_rad_s"][reg])
    m3 = [ln for ln in lines if ln.get_label() == "-3 dB"]
    assert len(m3) == 1 and set(m3[0].get_ydata()) == {-3.0}
    # the feed-forward experiment: its own files, never over the paper's
    ff = tmp_path / "ff"
    sff = fr.FreqSettings(**SHORT, engine="physics", law="thrust")
    fr.summarize("open", _rows("open", ["docking"], grid, law="thrust"), grid, sff, out=ff, regimes=["docking"])
    assert {p.name for p in ff.iterdir()} == {"open_loop_feedforward_thrust.png", "open_loop_feedforward_thrust.csv"}


def test_closed_loop_pd_scalings_report_saturation_at_every_frequency():
    grid = [0.3, 1.2]
    out = {}
    for ps in ("unit", "trim"):
        s = fr.FreqSettings(**SHORT, engine="physics", pd_scaling=ps)
        rows = _rows("closed", ["cruising"], grid, pd_scaling=ps)
        out[ps] = fr.summarize("closed", rows, grid, s, regimes=["cruising"])
        sat = out[ps]["saturated_fraction_by_omega"]["cruising"]
        assert [p[0] for p in sat] == pytest.approx(grid) and all(0.0 <= p[1] <= 1.0 for p in sat)
    assert out["trim"]["settings"]["controller"]["K_V_m"]["cruising"] == pytest.approx(
        5.0 * out["unit"]["settings"]["controller"]["K_V_m"]["cruising"])
    # V_trim K = 20 V per unit error saturates cruising at 1.2 rad/s far more than K = 4 does
    assert out["trim"]["saturated_fraction_by_omega"]["cruising"][1][1] > \
        out["unit"]["saturated_fraction_by_omega"]["cruising"][1][1] + 0.3


def test_frequency_response_of_another_design_follows_its_own_linear_model():
    """The per-design entry point: a heavier vehicle (15 kg) moves both the co-simulation and its linear model."""
    grid = [0.1, 0.2]
    s = fr.FreqSettings(engine="physics")
    base = fr.frequency_response("open", "transition", grid, settings=s)
    heavy = fr.frequency_response("open", "transition", grid, design={"mass": 15.0}, settings=s)
    assert heavy["settings"]["design"] == {"mass": 15.0} and base["settings"]["design"] is None
    assert heavy["linear_cutoff_rad_s"]["transition"] < base["linear_cutoff_rad_s"]["transition"] - 0.02
    assert heavy["gain_db_by_omega"]["transition"][1][1] < base["gain_db_by_omega"]["transition"][1][1] - 0.5
    assert heavy["max_abs_db_error_below_cutoff"]["transition"] < 0.5
    tasks = fr.sweep_tasks("open", grid, s, ["docking"], design={"mass": 15.0})
    assert all(t.params["design"] == {"mass": 15.0} for t in tasks)


@pytest.mark.parametrize("regime,w", [("transition", 1.0), ("docking", 0.5)])
def test_force_command_convention_matches_solve_ivp_and_reports_the_command(regime, w):
    """(C): the Controller's observer-law path with zero_current_estimate, K_F = (K/A) K_MC C_v f0, against the
    solve_ivp reference with the force demand through the inverse steady map; the row reports the command."""
    s = dict(SHORT, engine="physics", pd_scaling="force")
    case = {"loop": "closed", "regime": regime, "omega": w, "settings": s}
    r = fr.run_case(case)
    q = frref.reference_response(case)
    assert abs(r["gain_db"] - q["gain_db"]) < 0.5
    m = fr.linear_model(regime, space="physical", pd_scaling="force")
    assert r["K_force_N_m"] == pytest.approx(m.force_gain, rel=1e-12)
    assert r["K_V_m"] == pytest.approx(m.physical_pd_gain, rel=1e-12)  # the controller's PD K is unused by law 1
    assert 0.0 < r["command_amplitude_V"] and 0.0 < r["command_peak_V"] <= 6.0 + 1e-12
    assert 0.0 <= r["near_f_max_fraction"] <= 1.0
    # the same case under (A) drives the thruster differently: the conventions are not the same experiment
    a = fr.run_case({"loop": "closed", "regime": regime, "omega": w, "settings": dict(SHORT, engine="physics")})
    assert abs(a["gain_db"] - r["gain_db"]) > 0.01 or abs(a["command_peak_V"] - r["command_peak_V"]) > 0.01


def test_command_at_the_cutoff_is_interpolated_in_log_omega():
    pairs = [[0.1, 1.0], [1.0, 3.0]]
    assert fr._at_omega(pairs, math.sqrt(0.1)) == pytest.approx(2.0)
    assert math.isnan(fr._at_omega(pairs, 2.0)) and math.isnan(fr._at_omega(pairs, float("nan")))


def test_unstated_numbers_plan_lists_infeasible_combinations_and_does_not_run_them():
    tasks, combos = unstated.unstated_plan([0.3, 1.0], fr.FreqSettings(**SHORT, engine="physics"))
    assert [(c["V_max_V"], c["K_MC0_Hz_V"]) for c in combos] == [(v, k) for k in unstated.UNSTATED_K_MC
                                                                 for v in unstated.UNSTATED_V_MAX]
    low = combos[0]  # 6 V x 2.5 Hz/V: f_max = 15 Hz below the cruising trim of 20 Hz
    assert low["f_max_Hz"] == 15.0 and low["infeasible"] == ["cruising"] and len(low["tasks"]) == 2 * 2
    assert sum(len(c["tasks"]) for c in combos) == len(tasks) == (5 * 3 + 2) * 2
    for c in combos:
        for t in (tasks[i] for i in c["tasks"]):
            d = fr.as_design(t.params.get("design"))
            assert (d.V_max, d.K_MC) == (c["V_max_V"], c["K_MC0_Hz_V"])
    data = {"combinations": [dict(low, cutoff_rad_s={"transition": 0.9, "docking": 1.5},
                                  linear_cutoff_rad_s={"transition": 0.6, "docking": 0.7},
                                  verdicts={"22": "infeasible", "23": "infeasible", "24": "infeasible",
                                            "25": "infeasible", "26": "not reproduced", "32": "infeasible"})]}
    md = unstated.unstated_markdown(data)
    assert "| 6 | 2.5 | 15 | infeasible · 0.9 / 0.6 · 1.5 / 0.7 | infeasible |" in md and "| no |" in md


def test_the_unstated_numbers_table_in_the_docs_is_generated_from_its_committed_data():
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    data = json.loads((root / "docs" / "data" / "unstated_numbers.json").read_text(encoding="utf-8"))
    text = (root / "docs" / "reproduction.md").read_text(encoding="utf-8")
    assert unstated.render_unstated_docs(text, data) == text
    assert [(c["V_max_V"], c["K_MC0_Hz_V"]) for c in data["combinations"]] == [
        (v, k) for k in unstated.UNSTATED_K_MC for v in unstated.UNSTATED_V_MAX]
    assert not data["failures"]
    # the default design's row is reproduce's (A): the same cutoffs as the committed full summary
    s = json.loads((root / "docs" / "data" / "summary.json").read_text(encoding="utf-8"))
    row = next(c for c in data["combinations"] if (c["V_max_V"], c["K_MC0_Hz_V"]) == (6.0, 4.0))
    for r, wc in row["cutoff_rad_s"].items():
        assert wc == pytest.approx(s["closed_loop"]["cutoff_rad_s"][r], rel=1e-9)
