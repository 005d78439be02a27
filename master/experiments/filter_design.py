"""Observer filter design (Krieg & Mohseni 2010, Sec. VII, Fig. 16, eqs. 19-21).

More: docs/internals.md, section ``vrtcosim.experiments.filter_design``.
"""
from __future__ import annotations

import math
from typing import Any, Callable, Dict, Optional

import numpy as np
from scipy.integrate import simpson
from scipy.optimize import brentq

from vrtcosim.experiments.common import PAPER, log_grid, out_dir, pyplot, save_figure, versions, write_json, write_table
from vrtcosim_fmus.ocean import physics as oc

PAPER_EQ20_TAU_FACTOR = 0.4125  # tau = 0.4125 / w_c (eq. 20 as printed)


def _ocean():
    return oc


def _spectrum(kind: str, U: float, depth: float) -> Callable[[np.ndarray], np.ndarray]:
    oc = _ocean()
    if kind == "elevation":
        return lambda w: oc.pm_spectrum(w, U)
    if kind == "velocity":
        return lambda w: oc.velocity_spectrum(w, U, depth)
    raise ValueError(f"spectrum {kind!r} must be 'elevation' or 'velocity'")


def _support(U: float, depth: float):
    """Frequencies outside which S and S_u carry below ~1e-12 of their energy."""
    oc = _ocean()
    _, B = oc.pm_constants(U)
    lo = (B / 700.0) ** 0.25
    hi = B ** 0.25 * 1e6
    return lo, hi


def _integral(f: Callable[[np.ndarray], np.ndarray], a: float, b: float, n: int = 20000) -> float:
    """Composite Simpson of f(w) dw over [a, b] on a log grid (the ocean unit's integrator)."""
    return _ocean()._simpson_log(f, a, b, n)


def sharp_fraction(omega_c, kind: str = "elevation", U: float = 5.0, depth: float = 0.0) -> np.ndarray:
    """Eq. 21: fraction of the spectrum's energy below a sharp cutoff w_c."""
    oc = _ocean()
    wc = np.atleast_1d(np.asarray(omega_c, dtype=float))
    if kind == "elevation":
        out = np.asarray(oc.pm_energy_fraction(wc, U), dtype=float)
    else:
        S = _spectrum(kind, U, depth)
        lo, hi = _support(U, depth)
        total = _integral(S, lo, hi)
        out = np.array([_integral(S, lo, min(max(w, lo), hi)) / total for w in wc])
    return out if np.ndim(omega_c) else float(out[0])


def first_order_fraction(omega_c, kind: str = "elevation", U: float = 5.0, depth: float = 0.0,
                         tau_factor: float = 1.0) -> np.ndarray:
    """integral |L|^2 S / integral S for L = 1/(1 + s tau), tau = tau_factor / w_c (1: -3 dB at w_c)."""
    S = _spectrum(kind, U, depth)
    lo, hi = _support(U, depth)
    total = _integral(S, lo, hi)
    wc = np.atleast_1d(np.asarray(omega_c, dtype=float))
    out = np.array([_integral(lambda w, t=tau_factor / c: S(w) / (1.0 + (w * t) ** 2), lo, hi) / total
                    for c in wc])
    return out if np.ndim(omega_c) else float(out[0])


def cutoff_for_fraction(fraction: float, method: str = "sharp", kind: str = "elevation", U: float = 5.0,
                        depth: float = 0.0, tau_factor: float = 1.0) -> float:
    """The cutoff w_c [rad/s] at which the filter keeps ``fraction`` of the energy."""
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"'fraction' = {fraction!r} must be in (0, 1)")
    oc = _ocean()
    if method == "sharp" and kind == "elevation":
        return float(oc.pm_cutoff(fraction, U))
    if method == "sharp":
        fn = lambda w: sharp_fraction(w, kind, U, depth)  # noqa: E731
    elif method == "first_order":
        fn = lambda w: first_order_fraction(w, kind, U, depth, tau_factor)  # noqa: E731
    else:
        raise ValueError(f"'method' = {method!r} must be 'sharp' or 'first_order'")
    lo, hi = _support(U, depth)
    return float(10.0 ** brentq(lambda lw: fn(10.0 ** lw) - fraction, math.log10(lo), math.log10(hi * 1e3),
                                xtol=1e-10))


def half_power_points(kind: str = "elevation", U: float = 5.0, depth: float = 0.0):
    """(lower, upper): the frequencies either side of the spectrum's peak where it falls to half its peak."""
    oc = _ocean()
    wp = oc.pm_peak(U) if kind == "elevation" else oc.velocity_peak(U, depth)
    S = _spectrum(kind, U, depth)
    half = 0.5 * float(S(np.array([wp]))[0])
    g = lambda lw: float(S(np.array([math.exp(lw)]))[0]) - half  # noqa: E731
    lo = math.exp(brentq(g, math.log(wp) - 5.0, math.log(wp), xtol=1e-13))
    hi = math.exp(brentq(g, math.log(wp), math.log(wp) + 10.0, xtol=1e-13))
    return lo, hi


#: the readings of "a unitary wind velocity" (docs/ocean.md): U = 1 m/s, or the dimensionless spectrum in
#: omega* = omega U / g (the dimensional spectrum's shape at U = g)
UNIT_WIND_READINGS = {"dimensional_U_1_m_s": 1.0, "dimensionless_omega_U_over_g": None}
#: the 95 % variants: (spectrum, filter, tau factor)
FRACTION_VARIANTS = {
    "elevation_sharp": ("elevation", "sharp", 1.0),
    "elevation_first_order": ("elevation", "first_order", 1.0),
    "elevation_first_order_eq20_tau": ("elevation", "first_order", PAPER_EQ20_TAU_FACTOR),
    "velocity_sharp": ("velocity", "sharp", 1.0),
    "velocity_first_order": ("velocity", "first_order", 1.0),
    "velocity_first_order_eq20_tau": ("velocity", "first_order", PAPER_EQ20_TAU_FACTOR),
}
PAPER_CORNER_RAD_S = 0.75
PAPER_CUTOFF_RAD_S = 8.0
PAPER_RATIO = 10.0
#: "approximately", "about ten times": within this relative error (the project's CUTOFF_REL_TOL)
APPROX_REL_TOL = 0.20


def unit_wind_variants(fraction: float = 0.95, readings=None) -> Dict[str, Any]:
    """Fig. 16 at the paper's unit wind, every reading (docs/ocean.md): per unit-wind reading the corners (peak,
    both half-power points) of the elevation and the surface-velocity spectra, the six 95 % cutoffs, their ratios
    to each corner of the elevation spectrum, and which (corner, cutoff) combinations agree with the paper's
    0.75 rad/s, 8 rad/s and ten times within APPROX_REL_TOL."""
    oc = _ocean()
    readings = UNIT_WIND_READINGS if readings is None else readings
    out: Dict[str, Any] = {"fraction": fraction, "tolerance": APPROX_REL_TOL,
                           "paper": {"corner_rad_s": PAPER_CORNER_RAD_S, "cutoff_rad_s": PAPER_CUTOFF_RAD_S,
                                     "ratio": PAPER_RATIO},
                           "readings": {}, "agreeing": [], "corner_agreeing": []}

    def near(x, ref):
        return abs(x / ref - 1.0) <= APPROX_REL_TOL

    for name, U in readings.items():
        Uc = oc.G if U is None else float(U)
        corners = {}
        for kind in ("elevation", "velocity"):
            lo, hi = half_power_points(kind, Uc, 0.0)
            corners[kind] = {"peak": oc.pm_peak(Uc) if kind == "elevation" else oc.velocity_peak(Uc, 0.0),
                             "lower_half_power": lo, "upper_half_power": hi}
        cut = {k: cutoff_for_fraction(fraction, m, kind, Uc, 0.0, tf) for k, (kind, m, tf) in FRACTION_VARIANTS.items()}
        ratios = {c: {k: v / corners["elevation"][c] for k, v in cut.items()} for c in ("peak", "lower_half_power")}
        out["readings"][name] = {"wind_speed_m_s": U, "computed_at_wind_speed_m_s": Uc,
                                 "units": "rad/s" if U is not None else "omega U/g (dimensionless)",
                                 "corners": corners, "cutoff_95": cut, "cutoff_over_corner": ratios,
                                 "eq21_cutoff_95": cut["elevation_sharp"],
                                 "sharp_elevation_ratio": cut["elevation_sharp"] / corners["elevation"]["peak"]}
        for c in ("peak", "lower_half_power"):
            wc = corners["elevation"][c]
            if near(wc, PAPER_CORNER_RAD_S):
                out["corner_agreeing"].append({"reading": name, "corner": c, "corner_rad_s": wc})
            for k, v in cut.items():
                if near(wc, PAPER_CORNER_RAD_S) and near(v, PAPER_CUTOFF_RAD_S) and near(v / wc, PAPER_RATIO):
                    out["agreeing"].append({"reading": name, "corner": c, "variant": k, "corner_rad_s": wc,
                                            "cutoff_rad_s": v, "ratio": v / wc})
    return out


def filter_design(out: Optional[Any] = None, wind_speed: Optional[float] = None, depth: Optional[float] = None,
                  fraction: float = 0.95, n_grid: int = 200, omega_c_range=(0.1, 100.0),
                  filter_cutoff: float = PAPER["filter_cutoff"]) -> Dict[str, Any]:
    """Fig. 16: captured wave-energy fraction vs low-pass cutoff.

    ``wind_speed`` / ``depth`` default to the Ocean unit's defaults (the sea the
    disturbance experiment uses).  Returns the summary dict (``pm.*`` keys
    inside ``'pm'``); with ``out`` writes filter_design.png, filter_design.csv
    and filter_design.json there.
    """
    oc = _ocean()
    defaults = oc.OceanParams()
    U = float(defaults.wind_speed if wind_speed is None else wind_speed)
    z = float(defaults.depth if depth is None else depth)
    oc.pm_constants(U)  # validates U
    if not (math.isfinite(z) and z >= 0):
        raise ValueError(f"'depth' = {z!r} must be >= 0 m")
    A, B = oc.pm_constants(U)
    wp = oc.pm_peak(U)
    wpu = oc.velocity_peak(U, z)
    grid = log_grid(omega_c_range[0], omega_c_range[1], n_grid)

    cut = {
        "elevation_sharp": cutoff_for_fraction(fraction, "sharp", "elevation", U, z),
        "velocity_sharp": cutoff_for_fraction(fraction, "sharp", "velocity", U, z),
        "elevation_first_order": cutoff_for_fraction(fraction, "first_order", "elevation", U, z),
        "velocity_first_order": cutoff_for_fraction(fraction, "first_order", "velocity", U, z),
        "elevation_first_order_eq20_tau": cutoff_for_fraction(fraction, "first_order", "elevation", U, z,
                                                              PAPER_EQ20_TAU_FACTOR),
        "velocity_first_order_eq20_tau": cutoff_for_fraction(fraction, "first_order", "velocity", U, z,
                                                             PAPER_EQ20_TAU_FACTOR),
    }
    cols = {
        "omega_c_rad_s": grid,
        "elevation_sharp": sharp_fraction(grid, "elevation", U, z),
        "velocity_sharp": sharp_fraction(grid, "velocity", U, z),
        "elevation_first_order": first_order_fraction(grid, "elevation", U, z),
        "velocity_first_order": first_order_fraction(grid, "velocity", U, z),
    }
    at_filter = {
        "omega_c_rad_s": filter_cutoff,
        "elevation_sharp": sharp_fraction(filter_cutoff, "elevation", U, z),
        "velocity_sharp": sharp_fraction(filter_cutoff, "velocity", U, z),
        "elevation_first_order": first_order_fraction(filter_cutoff, "elevation", U, z),
        "velocity_first_order": first_order_fraction(filter_cutoff, "velocity", U, z),
    }
    # the paper's own setting: "a unitary wind velocity", and the wind whose peak is its 0.75 rad/s "corner"
    U_paper_corner = oc.wind_speed_for_peak(0.75)
    paper_check = {
        "claim_corner_rad_s": 0.75,
        "claim_cutoff_95_rad_s": 8.0,
        "unit_wind": {"wind_speed_m_s": 1.0, "peak_rad_s": oc.pm_peak(1.0),
                      "cutoff_95_rad_s": oc.pm_cutoff(0.95, 1.0)},
        "wind_for_corner_0p75": {"wind_speed_m_s": U_paper_corner, "peak_rad_s": 0.75,
                                 "cutoff_95_rad_s": oc.pm_cutoff(0.95, U_paper_corner)},
        "cutoff_95_over_peak_sharp_elevation": oc.pm_cutoff(0.95, U) / wp,
        "claimed_ratio": 8.0 / 0.75,
    }
    variants = unit_wind_variants(fraction)
    summary = {
        "pm": {
            "wind_speed_m_s": U,
            "peak_rad_s": wp,
            "cutoff_95_rad_s": cut["elevation_sharp"] if fraction == 0.95 else oc.pm_cutoff(0.95, U),
            "A_m2_s4": A,
            "B_rad4_s4": B,
            "velocity_peak_rad_s": wpu,
        },
        "filter_design": {
            "fraction": fraction,
            "cutoff_rad_s": cut,
            "cutoff_over_peak": {k: v / (wp if k.startswith("elevation") else wpu) for k, v in cut.items()},
            "captured_at_filter_cutoff": at_filter,
            "paper_check": paper_check,
            "unit_wind_variants": variants,
        },
        "settings": {
            "experiment": "filter_design",
            "spectrum": "Pierson-Moskowitz (alpha=%g, beta=%g, g=%g)" % (oc.ALPHA, oc.BETA, oc.G),
            "wind_speed_m_s": U,
            "depth_m": z,
            "omega_c_grid_rad_s": [float(grid[0]), float(grid[-1]), int(n_grid)],
            "first_order_filter": "L(s) = 1/(1 + s/omega_c)",
            "eq20_tau_factor": PAPER_EQ20_TAU_FACTOR,
            "versions": versions(),
        },
    }
    if out is not None:
        d = out_dir(out)
        write_table(d / "filter_design.csv", cols)
        ucols = unit_wind_curves(n_grid)
        write_table(d / "filter_design_unit_wind.csv", ucols)
        _plot(d / "filter_design.png", cols, cut, wp, wpu, U, z, fraction, ucols, variants)
        write_json(d / "filter_design.json", summary)
        summary["files"] = [str(d / "filter_design.png"), str(d / "filter_design.csv"),
                            str(d / "filter_design_unit_wind.csv"), str(d / "filter_design.json")]
    return summary


def unit_wind_curves(n_grid: int = 200, omega_range=(0.05, 300.0)) -> Dict[str, np.ndarray]:
    """Fig. 16's curves at each unit-wind reading: the six captured fractions on one grid of omega_c (rad/s, or
    omega U/g for the dimensionless reading)."""
    oc = _ocean()
    grid = log_grid(omega_range[0], omega_range[1], n_grid)
    cols: Dict[str, np.ndarray] = {"omega_c": grid}
    for name, U in UNIT_WIND_READINGS.items():
        Uc = oc.G if U is None else float(U)
        for k, (kind, m, tf) in FRACTION_VARIANTS.items():
            cols[f"{name}.{k}"] = (sharp_fraction(grid, kind, Uc, 0.0) if m == "sharp"
                                   else _first_order_curve(grid, kind, Uc, tf))
    return cols


def _first_order_curve(omega_c: np.ndarray, kind: str, U: float, tau_factor: float, n: int = 8001) -> np.ndarray:
    """first_order_fraction on a whole grid at once (Simpson in log omega, all cutoffs in one array): for the
    curves only; the tabulated cutoffs use first_order_fraction itself."""
    S = _spectrum(kind, U, 0.0)
    lo, hi = _support(U, 0.0)
    lw = np.linspace(math.log(lo), math.log(hi), n)
    w = np.exp(lw)
    e = S(w) * w
    tau = tau_factor / np.asarray(omega_c, dtype=float)[:, None]
    return simpson(e / (1.0 + (w * tau) ** 2), x=lw, axis=1) / simpson(e, x=lw)


_STYLE = {"elevation_sharp": ("k", "-", "elevation, sharp (eq. 21)"),
          "elevation_first_order": ("k", "--", "elevation, first-order τ = 1/ω_c"),
          "elevation_first_order_eq20_tau": ("k", ":", "elevation, first-order τ = 0.4125/ω_c (eq. 20)"),
          "velocity_sharp": ("tab:blue", "-", "surface velocity ω²S, sharp"),
          "velocity_first_order": ("tab:blue", "--", "surface velocity ω²S, first-order τ = 1/ω_c"),
          "velocity_first_order_eq20_tau": ("tab:blue", ":", "surface velocity ω²S, first-order τ = 0.4125/ω_c")}


def _plot(path, cols, cut, wp, wpu, U, z, fraction, ucols=None, variants=None):
    """Fig. 16: a panel per unit-wind reading (the six captured fractions, the 95 % points as markers, the
    paper's 0.75 and 8 rad/s as lines) and the disturbance experiment's sea as its own panel; every label is in a
    legend below its panel, so none lies on a curve."""
    plt = pyplot()
    panels = list(UNIT_WIND_READINGS) if ucols is not None else []
    fig, axes = plt.subplots(1, len(panels) + 1, figsize=(5.0 * (len(panels) + 1), 5.6), squeeze=False)
    axes = axes[0]
    for ax, name in zip(axes, panels):
        w = ucols["omega_c"]
        rd = variants["readings"][name]
        for k, (c, ls, lab) in _STYLE.items():
            wc = rd["cutoff_95"][k]
            ax.semilogx(w, 100 * ucols[f"{name}.{k}"], color=c, ls=ls, lw=1.6,
                        label=f"{lab}: {100 * fraction:g} % at {wc:.3g}")
            ax.plot([wc], [100 * fraction], "o", color=c, ms=4)
        el = rd["corners"]["elevation"]
        ax.axvline(el["peak"], color="tab:green", lw=0.9, label=f"elevation peak {el['peak']:.3g}")
        ax.axvline(el["lower_half_power"], color="tab:green", lw=0.9, ls="--",
                   label=f"elevation lower half-power {el['lower_half_power']:.3g}")
        ax.axvline(PAPER_CORNER_RAD_S, color="tab:red", lw=0.9, ls="-.", label="paper's corner 0.75")
        ax.axvline(PAPER_CUTOFF_RAD_S, color="tab:red", lw=1.4, label="paper's cutoff 8")
        ax.axhline(100 * fraction, color="0.6", lw=0.6)
        unit = "rad/s" if rd["wind_speed_m_s"] is not None else "ωU/g"
        ax.set_xlabel(f"low-pass filter cutoff ω_c [{unit}]")
        ax.set_title("unit wind, U = 1 m/s" if rd["wind_speed_m_s"] is not None
                     else "unit wind, dimensionless spectrum (ω in g/U)", fontsize=9)
        ax.set_ylim(0, 102)
        ax.set_xlim(w[0], w[-1])
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), fontsize=6.5, ncol=1, frameon=False)
    ax = axes[-1]
    w = cols["omega_c_rad_s"]
    ax.semilogx(w, 100 * cols["elevation_sharp"], "k-", lw=2, label="elevation, sharp cutoff (eq. 21, paper)")
    ax.semilogx(w, 100 * cols["elevation_first_order"], "k--", label="elevation, first-order $L(s)$")
    ax.semilogx(w, 100 * cols["velocity_sharp"], "-", color="tab:blue", lw=2,
                label=f"orbital velocity at {z:g} m, sharp")
    ax.semilogx(w, 100 * cols["velocity_first_order"], "--", color="tab:blue",
                label=f"orbital velocity at {z:g} m, first-order")
    ax.axhline(100 * fraction, color="0.5", lw=0.8)
    ax.axvline(wp, color="tab:green", lw=0.8, label=f"elevation spectrum peak {wp:.2f} rad/s")
    ax.axvline(PAPER_CUTOFF_RAD_S, color="tab:red", lw=1.4, label="paper's cutoff 8 rad/s")
    c = cut["elevation_sharp"]
    ax.plot([c], [100 * fraction], "ko", label=f"{100 * fraction:g} % (sharp, elevation) at {c:.2f} rad/s")
    ax.set_xlabel(r"low-pass filter cutoff $\omega_c$ [rad/s]")
    ax.set_title(f"the disturbance experiment's sea: wind {U:g} m/s, depth {z:g} m", fontsize=9)
    ax.set_ylim(0, 102)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), fontsize=6.5, ncol=1, frameon=False)
    axes[0].set_ylabel("wave energy captured [%]")
    fig.suptitle(f"Pierson–Moskowitz sea: wave energy below the filter cutoff (Fig. 16), wind {U:g} m/s panel last")
    fig.tight_layout()
    save_figure(fig, path)


__all__ = ["sharp_fraction", "first_order_fraction", "cutoff_for_fraction", "filter_design",
           "PAPER_EQ20_TAU_FACTOR", "half_power_points", "unit_wind_variants", "unit_wind_curves",
           "UNIT_WIND_READINGS", "FRACTION_VARIANTS", "APPROX_REL_TOL"]
