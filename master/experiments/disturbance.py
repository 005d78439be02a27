"""Disturbance rejection (Krieg & Mohseni 2010, Sec. VII): holding station in a Pierson-Moskowitz current.

More: docs/internals.md, section ``vrtcosim.experiments.disturbance``.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict
from typing import Any, Dict, List, Mapping

import numpy as np

from vrtcosim.design import Design, default_system
from vrtcosim.engine.execution import Execution
from vrtcosim.experiments.common import out_dir, pyplot, save_figure, write_table
from vrtcosim.experiments.settings import (  # noqa: F401 - re-exported
    DEFAULT_VARIANTS,
    LAWS,
    VARIANTS,
    DisturbanceSettings,
)
from vrtcosim.units.python import physics_system


def expected_steps(settings: DisturbanceSettings) -> int:
    return int(round(settings.duration_s / settings.step_s))


def run_law(params: Mapping[str, Any], fmu_dir=None) -> Dict[str, Any]:
    """One station-keeping run (a sweep task): ``params`` = {"law": 0|1, "settings": {...}} or
    {"variant": name, "settings": {...}} (a name of VARIANTS; "law" alone means pd_voltage or observer)."""
    variant = params.get("variant")
    if variant is None:
        law = int(params["law"])
        if law not in LAWS:
            raise ValueError(f"controller law {law!r} must be 0 (PD) or 1 (observer law)")
        variant = DEFAULT_VARIANTS[law]
    if variant not in VARIANTS:
        raise ValueError(f"disturbance variant {variant!r} must be one of {', '.join(VARIANTS)}")
    law, values, hold, _label = VARIANTS[variant]
    s = DisturbanceSettings(**dict(params.get("settings") or {})).validate()
    n = int(round(s.duration_s / s.step_s))
    if abs(n * s.step_s - s.duration_s) > 1e-9 * s.duration_s:
        raise ValueError(f"disturbance duration {s.duration_s} s is not a whole number of {s.step_s} s steps")
    design = Design().replace(law=law, **values, **s.design_values())
    if fmu_dir is None and s.engine == "fmu":
        raise ValueError("disturbance: give fmu_dir (the folder with the built FMUs)")
    sysm = default_system(fmu_dir or ".", design, stop=n * s.step_s, step=s.step_s, verify=False)
    sysm.name = f"station_keeping_{variant}"
    if hold:
        sysm.set("controller.zero_current_estimate", True)
    if s.engine == "physics":

        sysm = physics_system(sysm)
    record = ["vehicle.position", "vehicle.velocity", "ocean.current_velocity", "controller.current_estimate",
              "controller.voltage", "thruster.saturated", "thruster.thrust_step_average"]
    wall0 = time.perf_counter()
    ex = Execution(sysm, record=record, interval=s.step_s, handle_sigint=False)
    try:
        res = ex.run()
        prov = ex.provenance()
    finally:
        ex.close()
    wall = time.perf_counter() - wall0
    t = np.asarray(res["time"])
    x = np.asarray(res["vehicle.position"])
    u = np.asarray(res["ocean.current_velocity"])
    uh = np.asarray(res["controller.current_estimate"])
    V = np.asarray(res["controller.voltage"])
    sat = np.asarray(res["thruster.saturated"])
    r = design.resolved()
    m = t >= s.discard_s - 1e-12
    err = x[m] - r.position_setpoint
    held = np.abs(V[m][:-1]) >= r.V_max * (1 - 1e-12)
    du = uh[m] - u[m]
    corr = float(np.corrcoef(u[m], uh[m])[0, 1]) if np.std(uh[m]) > 0 and np.std(u[m]) > 0 else math.nan
    every = max(1, int(round(s.record_every_s / s.step_s)))
    ocean = prov.get("parameters", {}).get("ocean", {})
    row = {
        "law": law, "law_name": LAWS[law], "variant": variant, "variant_name": VARIANTS[variant][3],
        "rms_error_m": float(np.sqrt(np.mean(err * err))),
        "max_abs_error_m": float(np.max(np.abs(err))),
        "saturated_fraction": float(np.mean(held | (sat[m][:-1] > 0.5))),
        "rms_current_m_s": float(np.sqrt(np.mean(u[m] ** 2))),
        "std_current_m_s": float(np.std(u[m])),
        "rms_estimate_error_m_s": float(np.sqrt(np.mean(du * du))),
        "estimate_correlation": corr,
        "steps": int(n), "wall_s": wall,
        "K_V_m": float(r.K), "K_force_N_m": float(r.K_force), "T_D_s": float(r.T_D),
        "filter_cutoff_rad_s": float(r.filter_cutoff),
        "ocean_parameters": {k: ocean.get(k) for k in ("wind_speed", "depth", "seed", "n_components",
                                                      "omega_min", "omega_max", "mean_current", "mode",
                                                      "current_std", "peak_omega", "velocity_peak_omega")},
        "series": {"time": t[::every].tolist(), "position": x[::every].tolist(), "current": u[::every].tolist(),
                   "current_estimate": uh[::every].tolist(), "voltage": V[::every].tolist()},
        "settings": asdict(s),
    }
    return row


def summarize(rows: List[Dict[str, Any]], settings: DisturbanceSettings, out=None) -> Dict[str, Any]:
    """Merge the runs into the summary (pd_voltage and observer at least, the other VARIANTS where run); with
    ``out`` write CSV and PNG."""
    runs = {r.get("variant", DEFAULT_VARIANTS[int(r["law"])]): r for r in rows if r is not None}
    if not set(DEFAULT_VARIANTS) <= set(runs):
        missing = sorted({0, 1} - {int(runs[v]["law"]) for v in DEFAULT_VARIANTS if v in runs})
        raise RuntimeError(f"disturbance: the run(s) for law {missing} did not complete")
    pd, ob = runs["pd_voltage"], runs["observer"]
    oc = pd["ocean_parameters"]
    summary = {
        "rms_error_pd_m": pd["rms_error_m"],
        "rms_error_observer_m": ob["rms_error_m"],
        "rms_ratio_pd_over_observer": pd["rms_error_m"] / ob["rms_error_m"] if ob["rms_error_m"] > 0 else math.inf,
        "max_abs_error_pd_m": pd["max_abs_error_m"],
        "max_abs_error_observer_m": ob["max_abs_error_m"],
        "saturated_fraction_pd": pd["saturated_fraction"],
        "saturated_fraction_observer": ob["saturated_fraction"],
        "rms_current_m_s": pd["rms_current_m_s"],
        "observer_estimate_rms_error_m_s": ob["rms_estimate_error_m_s"],
        "observer_estimate_correlation": ob["estimate_correlation"],
        "settings": {
            "spectrum": "Pierson-Moskowitz (eq. 19), orbital velocity at depth (Ocean unit mode 0)",
            "wind_speed_m_s": oc.get("wind_speed"), "depth_m": oc.get("depth"), "seed": oc.get("seed"),
            "n_components": oc.get("n_components"), "band_rad_s": [oc.get("omega_min"), oc.get("omega_max")],
            "mean_current_m_s": oc.get("mean_current"), "current_std_m_s": oc.get("current_std"),
            "regime": settings.regime, "setpoint_m": 0.0,
            "duration_s": settings.duration_s, "rms_window_s": [settings.discard_s, settings.duration_s],
            "step_s": settings.step_s, "steps": pd["steps"],
            "K_V_m": pd["K_V_m"], "K_force_N_m": ob["K_force_N_m"], "T_D_s": pd["T_D_s"],
            "filter_cutoff_rad_s": ob["filter_cutoff_rad_s"],
            "engine": settings.engine,
        },
    }
    if len(runs) > len(DEFAULT_VARIANTS):
        summary["variants"] = variant_table(runs)
    if out is not None:
        d = out_dir(out)
        sp, so = pd["series"], ob["series"]
        n = min(len(sp["time"]), len(so["time"]))
        write_table(d / "disturbance_timeseries.csv", {
            "time_s": sp["time"][:n], "current_m_s": sp["current"][:n],
            "position_pd_m": sp["position"][:n], "position_observer_m": so["position"][:n],
            "current_estimate_observer_m_s": so["current_estimate"][:n],
            "current_estimate_pd_m_s": sp["current_estimate"][:n],
            "voltage_pd_V": sp["voltage"][:n], "voltage_observer_V": so["voltage"][:n]})
        _plot(d / "disturbance.png", sp, so, summary)
        summary["files"] = [str(d / "disturbance.png"), str(d / "disturbance_timeseries.csv")]
    return summary


def variant_table(runs: Mapping[str, Mapping[str, Any]]) -> Dict[str, Dict[str, Any]]:
    """Per variant run: its RMS and largest error, time at V_max, the estimate's quality (observer variants),
    and the ratios of each baseline's RMS error to its own (the observer's own improvement: pd_force / it)."""
    out = {}
    for name in VARIANTS:
        r = runs.get(name)
        if r is None:
            continue
        row = {"label": VARIANTS[name][3], "rms_error_m": r["rms_error_m"], "max_abs_error_m": r["max_abs_error_m"],
               "saturated_fraction": r["saturated_fraction"]}
        if name.startswith("observer"):
            row.update(estimate_correlation=r["estimate_correlation"],
                       estimate_rms_error_m_s=r["rms_estimate_error_m_s"])
        for base in ("pd_voltage", "pd_force"):
            if base in runs and r["rms_error_m"] > 0:
                row[f"ratio_{base}_over_this"] = runs[base]["rms_error_m"] / r["rms_error_m"]
        out[name] = row
    return out


def _plot(path, sp, so, summary):
    plt = pyplot()
    fig, ax = plt.subplots(3, 1, figsize=(7.5, 7.0), sharex=True)
    t = np.asarray(sp["time"])
    st = summary["settings"]
    ax[0].plot(t, sp["current"], color="0.3", lw=1.0, label="current $u_c$ (Ocean FMU)")
    ax[0].plot(so["time"], so["current_estimate"], color="tab:orange", lw=1.0,
               label=r"observer estimate $\hat u$ (law 1)")
    ax[0].set_ylabel("water velocity [m/s]")
    ax[0].legend(loc="lower right", ncol=2, fontsize=8)
    ax[0].set_title(f"Holding station in a Pierson-Moskowitz sea: wind {st['wind_speed_m_s']:g} m/s, depth "
                    f"{st['depth_m']:g} m, seed {st['seed']}", fontsize=9)
    ax[1].plot(t, 1e3 * np.asarray(sp["position"]), color="tab:blue", lw=1.0,
               label=f"PD alone: RMS {1e3 * summary['rms_error_pd_m']:.2f} mm")
    ax[1].plot(so["time"], 1e3 * np.asarray(so["position"]), color="tab:red", lw=1.0,
               label=f"observer law: RMS {1e3 * summary['rms_error_observer_m']:.2f} mm")
    ax[1].axvspan(0, st["rms_window_s"][0], color="0.9", lw=0)
    ax[1].set_ylabel("position error $x - x_d$ [mm]")
    ax[1].legend(loc="upper right")
    ax[2].plot(t, sp["voltage"], color="tab:blue", lw=0.8, label="PD alone")
    ax[2].plot(so["time"], so["voltage"], color="tab:red", lw=0.8, label="observer law")
    ax[2].set_ylabel("voltage [V]")
    ax[2].set_xlabel("time [s]")
    ax[2].legend(loc="upper right")
    save_figure(fig, path)


__all__ = ["DisturbanceSettings", "LAWS", "VARIANTS", "DEFAULT_VARIANTS", "run_law", "summarize", "variant_table", "expected_steps"]
