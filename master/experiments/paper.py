"""The paper's five reproduction experiments as registered :class:`~vrtcosim.experiments.registry.Experiment` types.

Registry order is the order ``vrtcosim reproduce`` plans, summarizes and prints them: the thrust
transient (Figs. 6-9), the filter design (Fig. 16), the open and closed loops' frequency responses
(Figs. 11-12, 14; the closed loop under each convention (A), (B), (C)) and the disturbance rejection
(Sec. VII).  Each holds its settings with their defaults (``Settings``) and what ``--quick``
changes (``QUICK``); the console script's options take their defaults from them.
"""
from __future__ import annotations

import math
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

from vrtcosim.experiments import disturbance as dist
from vrtcosim.experiments import freqresp as fr
from vrtcosim.experiments.claims_rows import CONVENTIONS
from vrtcosim.experiments.filter_design import filter_design
from vrtcosim.experiments.regimes import REGIME_ORDER
from vrtcosim.experiments.registry import Experiment, SingleTask, register
from vrtcosim.experiments.settings import (
    QUICK_LOOP,
    DisturbanceRun,
    FilterDesignSettings,
    LoopSettings,
    TransientSettings,
)
from vrtcosim.experiments.sweep import Task
from vrtcosim.experiments.transient import DEFAULT_LEVELS_N, transient
from vrtcosim_fmus import MODELS


def _num(x, fmt="{:.3g}") -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt.format(x)


# --------------------------------------------------------------------------- transient (Figs. 6-9)


@register
class Transient(SingleTask):
    name = "transient"
    title = "thrust transient through the Thruster FMU, tau* fitted to noisy load-cell data (Figs. 6-9)"
    Settings = TransientSettings
    QUICK = {"levels": (0.2, 0.9), "rate": 5000.0}
    FIGURES = tuple(f"transient/transient_fig{i}.png" for i in (6, 7, 8, 9))
    REQUIRED = ("transient.tau_star_fit", "transient.tau_star_model")
    COST_S = 14.0  # the default settings' [s of one core]

    def tasks(self, settings) -> Dict[str, List[Task]]:
        parts = super().tasks(settings)
        scale = len(settings.levels) / len(DEFAULT_LEVELS_N) * settings.records * settings.rate / 10_000.0
        parts[self.name][0].cost = self.COST_S * scale
        return parts

    def run(self, out: Path, settings, fmu_dir: Optional[Path]) -> Dict[str, Any]:
        f = Path(fmu_dir) / f"{MODELS['thruster']}.fmu" if fmu_dir is not None else None
        return transient(out, fmu=f if f is not None and f.is_file() else None, levels_N=settings.levels,
                         sample_rate=settings.rate, seed=settings.seed, noise_std=settings.noise,
                         records=settings.records)

    def sections(self, summary, files) -> Dict[str, Any]:
        return {"transient": {**summary["transient"], "settings": summary.get("settings"), "files": files}}

    def headline(self, summary) -> List[str]:
        t = summary.get("transient")
        return [f"transient: tau* fitted {_num(t.get('tau_star_fit'), '{:.4f}')} vs FMU "
                f"{_num(t.get('tau_star_model'))}"] if t else []


# --------------------------------------------------------------------------- filter design (Fig. 16)


@register
class FilterDesign(SingleTask):
    name = "filter_design"
    title = "wave energy captured vs observer low-pass cutoff, elevation and velocity spectra (Fig. 16)"
    Settings = FilterDesignSettings
    FIGURES = ("filter_design/filter_design.png",)
    REQUIRED = ("pm.wind_speed_m_s", "pm.peak_rad_s", "pm.cutoff_95_rad_s")
    COST_S = 3.0

    def run(self, out: Path, settings, fmu_dir: Optional[Path]) -> Dict[str, Any]:
        return filter_design(out, wind_speed=settings.wind_speed, depth=settings.depth, fraction=settings.fraction)

    def sections(self, summary, files) -> Dict[str, Any]:
        return {"pm": {**summary["pm"], "settings": summary.get("settings")},
                "filter_design": {**summary["filter_design"], "files": files}}

    def headline(self, summary) -> List[str]:
        pm = summary.get("pm")
        return [f"PM sea, wind {_num(pm.get('wind_speed_m_s'))} m/s: peak {_num(pm.get('peak_rad_s'))} rad/s, 95 % "
                f"of the elevation energy below {_num(pm.get('cutoff_95_rad_s'))} rad/s"] if pm else []


# --------------------------------------------------------------------------- frequency responses (Figs. 11-12, 14)


def frequencies(settings: LoopSettings) -> List[float]:
    """The loop's frequency grid [rad/s]: the explicit one, else ``points`` log-spaced in [omega_min, omega_max]."""
    g = settings.grid if settings.grid is not None else fr.frequency_grid(settings.omega_min, settings.omega_max,
                                                                          settings.points)
    return [float(w) for w in g]


def _loop_headline(summary, part: str, name: str) -> List[str]:
    s = summary.get(part)
    if not s:
        return []
    cut = ", ".join(f"{r} {_num(s['cutoff_rad_s'].get(r))} (linear {_num(s['linear_cutoff_rad_s'].get(r))})"
                    for r in s["cutoff_rad_s"])
    return [f"{name} -3 dB cutoff [rad/s]: {cut}"]


def _required_loop(loop: str) -> Tuple[str, ...]:
    return tuple(f"{loop}.{k}.{r}" for k in ("cutoff_rad_s", "gain_db_low_omega", "gain_db_high_omega",
                                             "max_abs_db_error_below_cutoff") for r in REGIME_ORDER)


@register
class OpenLoop(Experiment):
    name = "open_loop"
    title = "open-loop frequency response of the three regimes through the FMUs, beside the linear model (Figs. 11-12)"
    Settings = LoopSettings
    QUICK = QUICK_LOOP
    FIGURES = ("open_loop.png", "open_loop_cruising.png")
    REQUIRED = _required_loop("open_loop")

    def tasks(self, settings) -> Dict[str, List[Task]]:
        return {self.name: fr.sweep_tasks("open", frequencies(settings), settings.freq, settings.regimes)}

    def summarize(self, rows, settings, out: Path, failures) -> Dict[str, Any]:
        s = fr.summarize("open", rows[self.name], frequencies(settings), settings.freq, out=out,
                         regimes=settings.regimes)
        s["failed_cases"] = list(failures.get(self.name, []))
        return {self.name: s}

    def run_settings(self, settings) -> Dict[str, Any]:
        return {"frequency_grid_rad_s": frequencies(settings)}

    def headline(self, summary) -> List[str]:
        return _loop_headline(summary, self.name, "open loop")


@register
class ClosedLoop(Experiment):
    name = "closed_loop"
    title = ("closed-loop frequency response under the PD conventions (A), (B), (C), beside the linear model "
             "(Fig. 14)")
    Settings = LoopSettings
    QUICK = QUICK_LOOP
    FIGURES = ("closed_loop.png",)
    REQUIRED = _required_loop("closed_loop")

    @staticmethod
    def parts(settings) -> Dict[str, fr.FreqSettings]:
        """summary section -> the case settings of each convention run."""
        return {CONVENTIONS[c][0]: replace(settings.freq, pd_scaling=CONVENTIONS[c][1]) for c in settings.conventions}

    def tasks(self, settings) -> Dict[str, List[Task]]:
        return {part: fr.sweep_tasks("closed", frequencies(settings), fs, settings.regimes)
                for part, fs in self.parts(settings).items()}

    def summarize(self, rows, settings, out: Path, failures) -> Dict[str, Any]:
        grid = frequencies(settings)
        out_s: Dict[str, Any] = {}
        for part, fs in self.parts(settings).items():
            out_s[part] = fr.summarize("closed", rows[part], grid, fs, out=out, regimes=settings.regimes)
            out_s[part]["failed_cases"] = list(failures.get(part, []))
        labels = {CONVENTIONS[c][0]: c for c in settings.conventions}
        others = {labels[p]: s for p, s in out_s.items() if labels[p] != "A"}
        if others and "A" in settings.conventions:
            out_s["closed_loop_conventions_figure"] = str(fr.conventions_figure(out, others, grid,
                                                                                regimes=settings.regimes))
        return out_s

    def run_settings(self, settings) -> Dict[str, Any]:
        return {"frequency_grid_rad_s": frequencies(settings),
                "closed_loop_conventions": {c: {"summary": CONVENTIONS[c][0], "pd_scaling": CONVENTIONS[c][1],
                                                "convention": CONVENTIONS[c][2]} for c in settings.conventions}}

    def headline(self, summary) -> List[str]:
        return [line for c, (part, _s, _d) in CONVENTIONS.items()
                for line in _loop_headline(summary, part, f"closed loop ({c})")]


# --------------------------------------------------------------------------- disturbance rejection (Sec. VII)


@register
class Disturbance(Experiment):
    name = "disturbance"
    title = "holding station in a Pierson-Moskowitz current: PD alone vs the observer law (Sec. VII)"
    Settings = DisturbanceRun
    QUICK = {"sim": dist.DisturbanceSettings(duration_s=20.0, discard_s=5.0)}
    FIGURES = ("disturbance.png",)
    REQUIRED = ("disturbance.rms_error_pd_m", "disturbance.rms_error_observer_m")
    COST_S = 3.8e-4  # per step

    def tasks(self, settings) -> Dict[str, List[Task]]:
        sd = asdict(settings.sim)
        return {self.name: [Task("vrtcosim.experiments.disturbance:run_law", {"variant": v, "settings": sd},
                                 cost=dist.expected_steps(settings.sim) * self.COST_S, key=f"disturbance-{v}")
                            for v in settings.variants]}

    def summarize(self, rows, settings, out: Path, failures) -> Dict[str, Any]:
        r = list(rows[self.name])
        if not r or any(x is None for x in r):
            return {}
        return {self.name: dist.summarize(r, settings.sim, out=out)}

    def headline(self, summary) -> List[str]:
        ds = summary.get(self.name)
        if not ds:
            return []
        return [f"station keeping: RMS error PD {1e3 * ds['rms_error_pd_m']:.2f} mm, observer law "
                f"{1e3 * ds['rms_error_observer_m']:.2f} mm (ratio {ds['rms_ratio_pd_over_observer']:.2f})"]


__all__ = ["Transient", "TransientSettings", "FilterDesign", "FilterDesignSettings", "OpenLoop", "ClosedLoop",
           "LoopSettings", "Disturbance", "DisturbanceRun", "frequencies"]
