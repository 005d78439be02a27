"""The sliding models (Sec. VI-B): the fixed-trim model when their gains are pinned, their harmonic balance
solved, their first-harmonic gains against quadrature, and their place in the loop summaries and figures."""
from __future__ import annotations

import math

import numpy as np
import pytest

from vrtcosim.experiments import freqresp as fr
from vrtcosim.experiments.regimes import REGIME_ORDER as REGIMES
from vrtcosim.experiments.sliding import MODELS, drag_gain, sliding_response, sliding_summary, thrust_gain

GRID = fr.frequency_grid(0.05, 5.0, 9)  # a reduced grid


def _first_harmonic(y_of_theta, n=20000):
    th = (np.arange(n) + 0.5) * (2 * math.pi / n)
    return 2.0 * np.mean(y_of_theta(th) * np.sin(th))


@pytest.mark.parametrize("loop", ["open", "closed"])
@pytest.mark.parametrize("regime", REGIMES)
@pytest.mark.parametrize("model", MODELS)
def test_pinned_gains_give_the_fixed_trim_model_of_eqs_8_and_10(loop, regime, model):
    lm = fr.linear_model(regime, space="physical")
    r = sliding_response(loop, lm, GRID, model, pin=True)
    # the curves of Figs. 12 and 14 (python-control, eqs. 8 and 10; the closed loop built in the scaled space)
    lin = fr.linear_response(loop, regime, GRID)
    np.testing.assert_allclose(r["H"], lin, rtol=1e-12, atol=0)
    assert np.all(r["drag_gain_kg_s"] == lm.C) and np.all(r["thrust_gain_ratio"] == 1.0)
    # unpinned, the model differs from it somewhere on the grid (the test would pass on a stub otherwise)
    free = sliding_response(loop, lm, GRID, model)
    assert np.max(np.abs(free["gain_db"] - 20 * np.log10(np.abs(lin)))) > 0.3


@pytest.mark.parametrize("loop", ["open", "closed"])
@pytest.mark.parametrize("model", MODELS)
def test_the_operating_amplitudes_are_self_consistent(loop, model):
    lm = fr.linear_model("cruising", space="physical")
    r = sliding_response(loop, lm, GRID, model)
    assert r["converged"].all()
    A = lm.amplitude
    # the velocity amplitude the drag gain is evaluated at is the response's own
    np.testing.assert_allclose(r["velocity_amplitude_m_s"], GRID * A * np.abs(r["H"]), rtol=1e-8)
    np.testing.assert_allclose(r["drag_gain_kg_s"], 8 / (3 * math.pi) * lm.system.physical.C_d
                               * r["velocity_amplitude_m_s"], rtol=1e-12)
    if loop == "closed":  # the command amplitude is what the PD asks for at the response's error
        D = fr.freqresp(lm.D(), GRID)
        np.testing.assert_allclose(r["command_amplitude_Hz"], lm.K_MC * np.abs(D) * A * np.abs(1 - r["H"]), rtol=1e-8)
    else:
        np.testing.assert_allclose(r["command_amplitude_Hz"], lm.K_MC * lm.V_trim, rtol=1e-12)
    if model == "paper":
        assert np.all(r["thrust_gain_ratio"] == 1.0)


def test_first_harmonic_gains_against_quadrature():
    C_d, C_v, f_max = 54.0, 0.00245, 24.0
    for a in (0.01, 0.2, 1.3):
        assert drag_gain(a, C_d) == pytest.approx(_first_harmonic(lambda t: C_d * a * np.sin(t) * np.abs(a * np.sin(t))) / a,
                                                  rel=1e-6)
    for F in (3.0, 20.0, 24.0, 30.0, 100.0):
        def y(t, F=F):
            f = np.clip(F * np.sin(t), -f_max, f_max)
            return C_v * f * np.abs(f)
        assert float(thrust_gain(F, C_v, f_max)) == pytest.approx(_first_harmonic(y) / F, rel=1e-6), F
    # vectorised as scalar, continuous at the clip
    Fs = np.array([10.0, 23.999, 24.001, 50.0])
    np.testing.assert_allclose(thrust_gain(Fs, C_v, f_max), [float(thrust_gain(x, C_v, f_max)) for x in Fs])
    assert float(thrust_gain(24.0 * (1 + 1e-9), C_v, f_max)) == pytest.approx(float(thrust_gain(24.0, C_v, f_max)),
                                                                              rel=1e-6)


def test_loop_summaries_carry_the_sliding_cutoffs_and_the_figures_their_curves(tmp_path):
    s = fr.FreqSettings()
    for loop in ("open", "closed"):
        res = fr.summarize(loop, [], GRID, s, out=tmp_path)
        sl = res["sliding"]
        for model in MODELS:
            for reg in REGIMES:
                assert math.isfinite(sl[model]["cutoff_rad_s"][reg])
                assert sl[model]["converged_fraction"][reg] == 1.0
                dg = sl[model]["drag_gain_kg_s"][reg]
                assert dg["trim"] == fr.linear_model(reg, space="physical").C
                if loop == "closed":  # row #42: at high frequency the drag's gain falls below the trim's
                    assert dg["high_omega"] < dg["trim"]
                # the ends are the curve's values at the grid's ends
                assert "curve" not in sl[model]  # the curves go to the figures, not into summary.json
                full = sliding_summary(loop, GRID, s, {r: fr.linear_model(r, space="physical") for r in REGIMES},
                                       curves=True)
                curve = np.asarray(full[model]["curve"][reg])
                i = int(np.argmin(np.abs(curve[:, 0] - GRID[-1])))
                assert sl[model]["gain_db_high_omega"][reg] == curve[i, 1]
        fig = fr.loop_figure(loop, fr.curves_from_rows(loop, [], REGIMES, s), GRID, REGIMES, s)
        labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
        assert any(lab.startswith("sliding (paper's") for lab in labels)
        assert any(lab.startswith("sliding (ours") for lab in labels)
    # not the paper's convention: no sliding models
    trim = fr.FreqSettings(pd_scaling="trim")
    assert sliding_summary("closed", GRID, trim, {r: fr.linear_model(r, space="physical") for r in REGIMES}) == {}


def test_bad_inputs():
    lm = fr.linear_model("docking", space="physical")
    with pytest.raises(ValueError, match="'loop'"):
        sliding_response("half", lm, GRID)
    with pytest.raises(ValueError, match="sliding 'model'"):
        sliding_response("open", lm, GRID, "theirs")
    with pytest.raises(ValueError, match="physical"):
        sliding_response("open", fr.linear_model("docking"), GRID)
    with pytest.raises(ValueError, match="'omega'"):
        sliding_response("open", lm, [0.1, -1.0])


def test_docking_trim_readings_and_their_models():
    from vrtcosim.experiments.scaling import natural_maneuver_frequency
    from vrtcosim.experiments.sliding import trim_models, trim_velocity_readings

    lm = fr.linear_model("docking", space="physical")
    w0 = natural_maneuver_frequency(None)
    rd = trim_velocity_readings(lm, w0)
    assert rd["velocity_drag"]["v_m_s"] == lm.system.v_trim
    a_max = lm.system.physical.T_max / lm.m
    assert rd["peak_velocity_at_max_acceleration"]["v_m_s"] ** 2 / lm.amplitude == pytest.approx(a_max, rel=1e-12)
    assert rd["unit_scale_peak_velocity_at_omega0"]["v_m_s"] == pytest.approx(
        lm.system.physical.diameter * w0, rel=1e-12)
    # the project's own reading gives the project's models exactly; every other one a larger drag
    ol, cl = trim_models(lm, rd["velocity_drag"]["v_m_s"])
    np.testing.assert_allclose(fr.freqresp(ol, GRID), fr.freqresp(lm.open_loop_trim(), GRID), rtol=1e-12)
    np.testing.assert_allclose(fr.freqresp(cl, GRID), fr.linear_response("closed", "docking", GRID), rtol=1e-10)
    for k, r in rd.items():
        if k != "velocity_drag":
            assert r["v_m_s"] > rd["velocity_drag"]["v_m_s"], k
