"""Ocean unit physics (no FMI): PM spectra and their closed forms, the random-phase synthesis and its statistics."""
import json
import math

import numpy as np
import pytest
from scipy import integrate, stats
from scipy.signal import get_window, welch

from vrtcosim_fmus.ocean import physics as P

G = 9.81
U, Z = 5.0, 5.0  # the unit's defaults


def model(**kw):
    m = P.OceanModel(P.OceanParams(**kw))
    m.validate()
    m.initialize(0.0, {})
    return m


# ------------------------------------------------------------------ spectra and closed forms
def test_pm_constants_are_the_standard_ones():
    A, B = P.pm_constants(U)
    assert A == pytest.approx(8.1e-3 * G ** 2, rel=1e-15)
    assert B == pytest.approx(0.74 * (G / U) ** 4, rel=1e-15)
    # textbook PM: w_p = 0.877 g/U and H_s = 0.21 U^2/g (to the 3 digits usually quoted)
    assert P.pm_peak(U) == pytest.approx(0.877 * G / U, rel=5e-4)
    assert P.significant_wave_height(U) == pytest.approx(0.21 * U ** 2 / G, rel=5e-3)
    assert P.wind_speed_for_peak(P.pm_peak(7.3)) == pytest.approx(7.3, rel=1e-14)


def test_peaks_are_the_maxima():
    w = np.linspace(0.05, 20.0, 400_001)  # spacing 5e-5 rad/s
    for Uw in (1.0, 5.0, 11.0):
        assert w[np.argmax(P.pm_spectrum(w, Uw))] == pytest.approx(P.pm_peak(Uw), abs=5e-5)
        for z in (0.0, 2.0, 5.0, 20.0):
            assert w[np.argmax(P.velocity_spectrum(w, Uw, z))] == pytest.approx(P.velocity_peak(Uw, z), abs=5e-5)


def test_elevation_energy_fraction_closed_form_vs_numeric():
    A, B = P.pm_constants(U)
    total = integrate.quad(lambda w: P.pm_spectrum(w, U), 0, np.inf, limit=200)[0]
    assert total == pytest.approx(P.pm_elevation_variance(U), rel=1e-8)
    for wc in (1.0, 1.5, 2.0, 3.0, 8.0):
        num = integrate.quad(lambda w: P.pm_spectrum(w, U), 0, wc, limit=200)[0] / total
        assert P.pm_energy_fraction(wc, U) == pytest.approx(num, rel=1e-8, abs=1e-12)
    for f in (0.05, 0.5, 0.95, 0.999):
        assert P.pm_energy_fraction(P.pm_cutoff(f, U), U) == pytest.approx(f, rel=1e-12)


def test_velocity_spectrum_integrals_vs_closed_forms_and_quad():
    # z = 0: closed forms (variance A sqrt(pi)/(4 sqrt(B)), fraction erfc(sqrt(B)/w_c^2))
    assert P.velocity_variance(U, 0.0) == pytest.approx(P.velocity_variance_surface(U), rel=1e-9)
    for wc in (1.0, 2.0, 5.0, 50.0):
        assert P.velocity_energy_fraction(wc, U, 0.0) == pytest.approx(
            P.velocity_energy_fraction_surface(wc, U), rel=1e-8)
    # z > 0: against an independent adaptive quadrature
    for z in (1.0, 5.0, 30.0):
        ref = integrate.quad(lambda w: P.velocity_spectrum(w, U, z), 0.0, 50.0, limit=400, epsabs=0)[0]
        assert P.velocity_variance(U, z) == pytest.approx(ref, rel=1e-8)
        for f in (0.01, 0.5, 0.95):
            wc = P.velocity_cutoff(f, U, z)
            assert P.velocity_energy_fraction(wc, U, z) == pytest.approx(f, rel=1e-9)
    grid = np.array([1.0, 1.5, 2.5])
    np.testing.assert_array_equal(P.velocity_energy_fraction(grid, U, Z),
                                  [P.velocity_energy_fraction(w, U, Z) for w in grid])
    lo, hi = P.band_for_fraction(0.999, U, Z)
    assert P.velocity_variance(U, Z, lo, hi) / P.velocity_variance(U, Z) == pytest.approx(0.999, abs=1e-9)


def test_default_current_allows_station_keeping():
    """Defaults are chosen for the default system: 3 sigma of the current below the drag-balance speed
    sqrt(T_max/C_d) = sqrt(1.41 N / 54 kg/m) = 0.16 m/s, and a band holding > 99.9 % of the energy."""
    d = model().derived()
    assert d["current_std"] == pytest.approx(math.sqrt(P.velocity_variance(U, Z)), rel=1e-12)
    assert 3 * d["current_std"] < 0.9 * math.sqrt(1.41 / 54.0)
    assert d["band_energy_fraction"] > 0.999
    assert d["peak_omega"] == pytest.approx(P.pm_peak(U))
    assert d["significant_wave_height"] == pytest.approx(0.21 * U ** 2 / G, rel=5e-3)


# ------------------------------------------------------------------ synthesis
def test_draws_follow_the_documented_order():
    n, seed = 50, 7
    m = model(n_components=n, seed=seed)
    r = np.random.Generator(np.random.PCG64(seed)).random(2 * n)
    edges = np.linspace(0.5, 6.0, n + 1)
    np.testing.assert_array_equal(m.omega, edges[:-1] + r[:n] * np.diff(edges))
    np.testing.assert_array_equal(m.phase, 2 * np.pi * r[n:])
    assert np.all((m.omega >= edges[:-1]) & (m.omega < edges[1:]))  # one frequency inside each bin


@pytest.mark.parametrize("seed", [0, 1, 12345])
def test_long_record_variance_is_the_band_integral(seed):
    """sum a_i^2/2 (the variance of the synthesized series over an infinite record) equals the
    integral of S_u over the band for every seed; the tolerance is the Simpson quadrature error."""
    m = model(seed=seed)
    band = P.velocity_variance(U, Z, 0.5, 6.0)
    assert m.synthesized_variance() == pytest.approx(band, rel=1e-9)
    full = P.velocity_variance(U, Z)
    assert m.synthesized_variance() == pytest.approx(full * m.derived()["band_energy_fraction"], rel=1e-9)
    ee = model(seed=seed).amp_eta
    assert 0.5 * ee @ ee == pytest.approx(
        P.pm_elevation_variance(U) * (P.pm_energy_fraction(6.0, U) - P.pm_energy_fraction(0.5, U)), rel=1e-8)


def _dirichlet2(Om, n, dt):
    """|(1/n) sum_k exp(i Om k dt)|^2, the spectral window of an n-sample mean."""
    x = 0.5 * np.asarray(Om) * dt
    s = np.sin(x)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(np.abs(s) < 1e-12, 1.0, (np.sin(n * x) / (n * s)) ** 2)


def _mean_square_sd(a, w, n, dt):
    """Exact std over the random phases of X = (1/n) sum_k (u_k - mean)^2 for u = sum a_i cos(w_i t + phi_i).
    u^2 = sum a_i^2/2 + sum (a_i^2/2) cos 2th_i + sum_{i<j} a_i a_j [cos(th_i - th_j) + cos(th_i + th_j)];
    the oscillating terms are uncorrelated with zero mean, and the record mean of cos(W t + psi) has
    mean square D(W)/2 over psi, D = _dirichlet2."""
    p = a * a
    var = np.sum((p / 2) ** 2 * 0.5 * _dirichlet2(2 * w, n, dt))
    i, j = np.triu_indices(len(a), 1)
    var += np.sum(p[i] * p[j] * 0.5 * (_dirichlet2(w[i] - w[j], n, dt) + _dirichlet2(w[i] + w[j], n, dt)))
    return math.sqrt(var)


def test_finite_record_variance_within_its_statistical_tolerance():
    """Sample variance over a finite record (1 h at 4 Hz) vs sum a_i^2/2 (= integral of S_u) with the
    tolerance derived for this very record: the exact std over random phases of the record's mean
    square (_mean_square_sd, ~0.6 % here); 10 seeds each within 4 sd, their mean within 4 sd/sqrt(10),
    and the spread of the z-scores consistent with 1 (chi-square, 9 dof, 99.9 %)."""
    dt, n = 0.25, 14_400
    t = np.arange(n) * dt
    zs = []
    for seed in range(10):
        m = model(seed=seed, mean_current=0.03)
        u = m.evaluate(t)["current_velocity"]
        mu = m.synthesized_variance()
        sd = _mean_square_sd(m.amp_u, m.omega, n, dt)
        # the sample mean's own fluctuation: E[(mean(u) - 0.03)^2] = sum a_i^2/2 D(w_i), a bias of np.var
        bias = float(np.sum(m.amp_u ** 2 / 2 * _dirichlet2(m.omega, n, dt)))
        assert sd < 0.02 * mu and bias < 1e-3 * sd
        z = (np.var(u) + bias - mu) / sd
        assert abs(z) < 4.0, (seed, z)
        zs.append(z)
    assert abs(np.mean(zs)) < 4.0 / math.sqrt(len(zs))
    lo, hi = stats.chi2.ppf([5e-4, 1 - 5e-4], len(zs) - 1) / (len(zs) - 1)
    assert lo < np.var(zs, ddof=1) < hi
    # and against the spectrum itself (the band holds all but ~1e-9 of it)
    assert np.var(u) == pytest.approx(P.velocity_variance(U, Z), rel=4 * sd / mu + 1e-6)


def test_welch_spectrum_matches_velocity_spectrum():
    """Welch PSD (Hann, 128 s segments, 50 % overlap, 1 h record -> 55 segments) vs S_u over the
    energetic band (S_u > 10 % of its peak).  The estimate of a Gaussian process at each frequency is
    ~ S chi2_nu/nu with nu = 2K/(1 + 2 rho^2), rho = 0.167 the overlap correlation of Hann at 50 %;
    a random-phase sum with fixed amplitudes fluctuates less, so these bounds are conservative.  Bounds at
    a 1e-3 family-wise level (Bonferroni over the band's bins), widened by the window's smoothing bias
    of the spectrum, computed here and itself required to stay under 6 %.  1000 components (spacing
    0.0055 rad/s) put ~13 lines in the window's 0.074 rad/s noise bandwidth, so the line spectrum reads
    as continuous at this resolution."""
    fs, nper, T = 4.0, 512, 3600.0
    m = model(seed=3, n_components=1000)
    u = m.evaluate(np.arange(int(T * fs)) / fs)["current_velocity"]
    f, pxx = welch(u, fs=fs, window="hann", nperseg=nper, noverlap=nper // 2, detrend=False)
    w = 2 * np.pi * f
    su = P.velocity_spectrum(w, U, Z)
    est = pxx / (2 * np.pi)  # per Hz -> per rad/s
    band = su > 0.1 * su.max()
    assert band.sum() >= 15
    # smoothing bias: S_u seen through the window's spectral kernel |W|^2 / (fs sum w^2)
    win = get_window("hann", nper)
    df = np.linspace(-4.0, 4.0, 801) / (nper / fs)  # +-4 bins, the main lobe and first side lobes
    ker = np.abs(np.exp(-2j * np.pi * np.outer(df, np.arange(nper)) / fs) @ win) ** 2 / (fs * win @ win)
    ker /= np.trapezoid(ker, df)
    smooth = np.array([np.trapezoid(P.velocity_spectrum(2 * np.pi * (fx + df), U, Z) * ker, df) for fx in f[band]])
    bias = np.abs(smooth / su[band] - 1)
    assert bias.max() < 0.06
    K = (len(u) - nper) // (nper // 2) + 1
    nu = 2 * K / (1 + 2 * 0.167 ** 2)
    alpha = 1e-3 / band.sum()
    lo, hi = stats.chi2.ppf([alpha / 2, 1 - alpha / 2], nu) / nu
    ratio = est[band] / su[band]
    assert np.all(ratio > lo * (1 - bias)), ratio
    assert np.all(ratio < hi * (1 + bias)), ratio
    # the energy outside the band is what the spectrum says it is (no leakage to wrong frequencies)
    out = (w > 0.3) & (w < 7.0) & ~band
    assert np.trapezoid(np.where(out, est, 0), w) == pytest.approx(
        np.trapezoid(np.where(out, su, 0), w), rel=0.25)


def test_acceleration_is_the_exact_derivative():
    """Central difference with step h: truncation <= h^2/6 max|u'''| <= h^2/6 sum a_i w_i^3; round-off
    <= eps max|u| / h.  The output must match within that bound (and a wrong sign or factor would not)."""
    m = model()
    t = np.linspace(0.0, 600.0, 2001)
    h = 1e-3
    a = m.evaluate(t)["current_acceleration"]
    fd = (m.evaluate(t + h)["current_velocity"] - m.evaluate(t - h)["current_velocity"]) / (2 * h)
    tol = h ** 2 / 6 * np.sum(m.amp_u * m.omega ** 3) + 4 * np.finfo(float).eps * np.sum(m.amp_u) / h
    assert np.max(np.abs(a - fd)) < tol
    assert tol < 1e-3 * np.std(a)
    assert np.std(a) == pytest.approx(m.derived()["current_acceleration_std"], rel=0.05)


def test_deterministic_and_independent_of_the_step():
    def run(h, n):
        m = model(seed=11)
        out = {}
        for k in range(n):
            t = k * h
            m.step(t, h, {})
            out[round((k + 1) * h * 1000)] = m.outputs({})
        return out

    fine, coarse = run(0.001, 7000), run(0.007, 1000)
    common = sorted(set(fine) & set(coarse))
    assert len(common) == 1000
    for ms in common:
        for name in ("current_velocity", "current_acceleration", "surface_elevation"):
            assert fine[ms][name] == pytest.approx(coarse[ms][name], abs=1e-12)
    a, b = model(seed=11), model(seed=11)
    t = np.linspace(0, 100, 1001)
    np.testing.assert_array_equal(a.evaluate(t)["current_velocity"], b.evaluate(t)["current_velocity"])
    assert not np.allclose(a.evaluate(t)["current_velocity"], model(seed=12).evaluate(t)["current_velocity"])
    # the series is a function of absolute time: starting at t0 = 250 s gives the same values
    c = P.OceanModel(P.OceanParams(seed=11))
    c.initialize(250.0, {})
    assert c.outputs({})["current_velocity"] == pytest.approx(a.evaluate(250.0)["current_velocity"], abs=1e-15)


def test_velocity_and_elevation_are_one_wave_field():
    """Per component u = w eta e^(-w^2 z/g), in phase (waves along +x).  The amplitudes are bin
    integrals, so the ratio matches at the jittered frequency to within the variation of
    w e^(-w^2 z/g) across one bin."""
    m = model()
    dw = 5.5 / 200
    ratio = m.amp_u / m.amp_eta
    expect = m.omega * np.exp(-m.omega ** 2 * Z / G)
    slope = dw * (1 / m.omega + 2 * m.omega * Z / G)  # |d ln(w e^(-w^2 z/g))| over a bin
    assert np.all(np.abs(np.log(ratio / expect)) < slope)
    t = np.arange(0, 600, 0.1)
    e = m.evaluate(t)
    assert np.corrcoef(e["current_velocity"], e["surface_elevation"])[0, 1] > 0.8


def test_mean_current_is_added():
    t = np.linspace(0, 50, 501)
    a, b = model(mean_current=0.0), model(mean_current=-0.04)
    np.testing.assert_allclose(b.evaluate(t)["current_velocity"] - a.evaluate(t)["current_velocity"], -0.04,
                               atol=1e-15)
    np.testing.assert_array_equal(b.evaluate(t)["current_acceleration"], a.evaluate(t)["current_acceleration"])


def test_constant_and_sine_modes():
    t = np.linspace(0, 20, 201)
    c = model(mode=P.MODE_CONSTANT, mean_current=0.07, wind_speed=0.0)
    e = c.evaluate(t)
    assert np.all(e["current_velocity"] == 0.07) and np.all(e["current_acceleration"] == 0.0)
    assert c.derived()["current_std"] == 0.0
    s = model(mode=P.MODE_SINE, mean_current=0.01, sine_amplitude=0.05, sine_omega=0.8)
    e = s.evaluate(t)
    np.testing.assert_allclose(e["current_velocity"], 0.01 + 0.05 * np.sin(0.8 * t), atol=1e-16)
    np.testing.assert_allclose(e["current_acceleration"], 0.05 * 0.8 * np.cos(0.8 * t), atol=1e-16)
    d = s.derived()
    assert d["current_std"] == pytest.approx(0.05 / math.sqrt(2)) and d["peak_omega"] == 0.8
    assert s.synthesized_variance() == pytest.approx(0.05 ** 2 / 2)


@pytest.mark.parametrize("kw,msg", [
    ({"wind_speed": 0.0}, "'wind_speed' = 0.0 must be > 0 in Pierson-Moskowitz mode"),
    ({"wind_speed": -3.0, "mode": 1}, "'wind_speed' = -3.0 must be >= 0"),
    ({"omega_min": 0.0}, "'omega_min' = 0.0 must be > 0"),
    ({"omega_min": 3.0, "omega_max": 2.0}, "'omega_max' = 2.0 must be > omega_min"),
    ({"n_components": 0}, "'n_components' = 0 must be between 1 and"),
    ({"depth": -1.0}, "'depth' = -1.0 must be >= 0"),
    ({"seed": -5}, "'seed' = -5 must be >= 0"),
    ({"mode": 3}, "'mode' = 3 must be 0 (Pierson-Moskowitz), 1 (constant) or 2 (single sine)"),
    ({"sine_omega": -1.0, "mode": 2}, "'sine_omega' = -1.0 must be >= 0"),
    ({"depth": float("nan")}, "'depth' = nan must be a finite number"),
])
def test_bad_parameters_are_named(kw, msg):
    with pytest.raises(ValueError) as e:
        P.OceanModel(P.OceanParams(**kw)).validate()
    assert msg in str(e.value)


def test_constant_mode_accepts_zero_wind():
    model(mode=P.MODE_CONSTANT, wind_speed=0.0)
    model(mode=P.MODE_SINE, wind_speed=0.0)


def test_state_round_trips_bit_identically():
    m = model(seed=5)
    for k in range(100):
        m.step(k * 0.1, 0.1, {})
    saved = json.loads(json.dumps(m.get_state()))  # what pythonfmu serializes
    after = []
    for k in range(100, 150):
        m.step(k * 0.1, 0.1, {})
        after.append(m.outputs({}))
    fresh = P.OceanModel(P.OceanParams(seed=5))  # never initialized: the state alone suffices
    fresh.set_state(saved)
    m.set_state(saved)
    for k in range(100, 150):
        m.step(k * 0.1, 0.1, {})
        fresh.step(k * 0.1, 0.1, {})
        assert m.outputs({}) == after[k - 100] == fresh.outputs({})
    with pytest.raises(ValueError, match="unequal length"):
        fresh.set_state({**saved, "phase": saved["phase"][:-1]})


def test_step_cost_is_small():
    """A communication step is one vectorised cos/sin over the components (~20 us for 200)."""
    import time

    m = model()
    t0 = time.perf_counter()
    for k in range(2000):
        m.step(k * 0.01, 0.01, {})
        m.outputs({})
    assert (time.perf_counter() - t0) / 2000 < 1e-3
