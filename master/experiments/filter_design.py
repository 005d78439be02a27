"""Observer filter design (Krieg & Mohseni 2010, Sec. VII, Fig. 16, eqs. 19-21).

More: docs/internals.md, section ``vrtcosim.experiments.filter_design``.
"""
from __future__ import annotations

import math
from typing import Any, Callable, Dict, Optional

import numpy as np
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
        _plot(d / "filter_design.png", cols, cut, wp, wpu, U, z, fraction)
        write_json(d / "filter_design.json", summary)
        summary["files"] = [str(d / "filter_design.png"), str(d / "filter_design.csv"),
                            str(d / "filter_design.json")]
    return summary


def _plot(path, cols, cut, wp, wpu, U, z, fraction):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    w = cols["omega_c_rad_s"]
    ax.semilogx(w, 100 * cols["elevation_sharp"], "k-", lw=2, label="elevation, sharp cutoff (eq. 21, paper)")
    ax.semilogx(w, 100 * cols["elevation_first_order"], "k--", label="elevation, first-order $L(s)$")
    ax.semilogx(w, 100 * cols["velocity_sharp"], "-", color="tab:blue", lw=2,
                label=f"orbital velocity at {z:g} m, sharp")
    ax.semilogx(w, 100 * cols["velocity_first_order"], "--", color="tab:blue",
                label=f"orbital velocity at {z:g} m, first-order")
    ax.axhline(100 * fraction, color="0.5", lw=0.8)
    ax.axvline(wp, color="k", lw=0.8, ls=":", label=f"elevation spectrum peak {wp:.2f} rad/s")
    c = cut["elevation_sharp"]
    ax.plot([c], [100 * fraction], "ko")
    ax.annotate(f"{100 * fraction:g} % at {c:.2f} rad/s", (c, 100 * fraction), textcoords="offset points",
                xytext=(10, -16), fontsize=7)
    ax.set_xlabel(r"low-pass filter cutoff $\omega_c$ [rad/s]")
    ax.set_ylabel("wave energy captured [%]")
    ax.set_title(f"Pierson–Moskowitz sea, wind {U:g} m/s (Fig. 16)")
    ax.set_ylim(0, 102)
    ax.legend(loc="lower right", fontsize=7)
    save_figure(fig, path)


__all__ = ["sharp_fraction", "first_order_fraction", "cutoff_for_fraction", "filter_design",
           "PAPER_EQ20_TAU_FACTOR"]
