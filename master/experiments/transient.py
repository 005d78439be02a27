"""Thrust transient (Krieg & Mohseni 2010, Sec. IV, Figs. 6-9), through the Thruster FMU.

More: docs/internals.md, section ``vrtcosim.experiments.transient``.
"""
from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from vrtcosim.experiments.common import out_dir, pyplot, save_figure, versions, write_json, write_rows
from vrtcosim.experiments.fit import LoadCellRecord, fit_record, segment_model_thrust
from vrtcosim.fmu_build.build import ensure_fmus

DEFAULT_LEVELS_N = (0.1, 0.2, 0.4, 0.6, 0.9, 1.2)  # steady thrust levels [N] (the default design: up to 1.41 N)
WAVEFORM_NAMES = {0: "slug", 1: "paper"}


class ThrusterFMU:
    """The Thruster FMU through fmpy's FMU2Slave: extracted once, one fresh instance per run."""

    def __init__(self, path, params: Optional[Dict[str, Any]] = None):
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"Thruster FMU '{self.path}' not found (build it: vrtcosim build --unit thruster)")
        self.md = read_model_description(str(self.path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        for need in ("voltage", "thrust", "mean_thrust", "tau_star", "K_MC"):
            if need not in self.vars:
                raise ValueError(f"{self.path}: not a Thruster FMU (no variable '{need}')")
        self.params = dict(params or {})
        for k in self.params:
            if k not in self.vars or self.vars[k].causality != "parameter":
                raise ValueError(f"'{k}' is not a parameter of {self.path.name}")
        self.unzipdir = extract(str(self.path))

    def close(self):
        if self.unzipdir:
            shutil.rmtree(self.unzipdir, ignore_errors=True)
            self.unzipdir = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def parameter(self, name: str):
        v = self.vars[name]
        if name in self.params:
            return self.params[name]
        return {"Real": float, "Integer": int, "Boolean": lambda s: str(s).lower() in ("true", "1")}[v.type](v.start)

    def _set_params(self, fmu):
        for k, val in self.params.items():
            v = self.vars[k]
            if v.type == "Real":
                fmu.setReal([v.valueReference], [float(val)])
            elif v.type == "Integer":
                fmu.setInteger([v.valueReference], [int(val)])
            elif v.type == "Boolean":
                fmu.setBoolean([v.valueReference], [bool(val)])

    def run(self, voltage: np.ndarray, h: float, outputs: Sequence[str] = ("thrust", "mean_thrust"),
            calculated: Sequence[str] = ("C_v",)) -> Dict[str, Any]:
        """Sample the outputs at t_i = i h (i = 0..n), with voltage[i] held over [t_i, t_i + h]."""
        vr_in = [self.vars["voltage"].valueReference]
        vr_out = [self.vars[o].valueReference for o in outputs]
        n = len(voltage)
        res = np.zeros((n + 1, len(outputs)))
        fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                        modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="thruster")
        fmu.instantiate(loggingOn=False)
        try:
            self._set_params(fmu)
            fmu.setupExperiment(startTime=0.0)
            fmu.setReal(vr_in, [float(voltage[0]) if n else 0.0])
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            calc = {c: fmu.getReal([self.vars[c].valueReference])[0] for c in calculated if c in self.vars}
            fmu.setReal(vr_in, [0.0])
            res[0] = fmu.getReal(vr_out)
            for i in range(n):
                fmu.setReal(vr_in, [float(voltage[i])])
                fmu.doStep(currentCommunicationPoint=i * h, communicationStepSize=h)
                res[i + 1] = fmu.getReal(vr_out)
            fmu.terminate()
        finally:
            fmu.freeInstance()
        out = {o: res[:, j] for j, o in enumerate(outputs)}
        out["time"] = np.arange(n + 1) * h
        out["calculated"] = calc
        return out


def _load_cell_noise(n: int, t: np.ndarray, rng, noise_std: float, offset_std: float, drift_std: float):
    """White noise + a random offset + a slow linear drift (one draw per run)."""
    offset = offset_std * rng.standard_normal()
    rate = drift_std * rng.standard_normal()
    return noise_std * rng.standard_normal(n) + offset + rate * t, offset, rate


def transient(out=None, fmu=None, levels_N: Sequence[float] = DEFAULT_LEVELS_N, sample_rate: float = 10_000.0,
              pre_time: float = 0.05, min_duration: float = 1.0, n_periods: float = 10.0,
              noise_std: float = 0.01, offset_std: float = 0.01, drift_std: float = 0.005, seed: int = 1,
              params: Optional[Dict[str, Any]] = None, fmu_dir=None) -> Dict[str, Any]:
    """Figs. 6-9 through the Thruster FMU.  Returns the summary (``transient.*`` in ``'transient'``).

    ``fmu``: path of Thruster.fmu (default: built into ``fmu_dir`` or a temporary folder).
    ``levels_N``: steady thrust levels; each is reached with the voltage sqrt(T/C_v)/K_MC.
    Noise: white (``noise_std`` [N]), per-run offset (``offset_std`` [N]) and drift rate (``drift_std`` [N/s]).
    """
    if not levels_N:
        raise ValueError("'levels_N' must hold at least one steady thrust level")
    if not (sample_rate > 0 and math.isfinite(sample_rate)):
        raise ValueError(f"'sample_rate' = {sample_rate!r} must be > 0 Hz")
    tmp = None
    if fmu is None:

        if fmu_dir is None:
            tmp = tempfile.mkdtemp(prefix="vrt_transient_")
            fmu_dir = tmp
        fmu = ensure_fmus(Path(fmu_dir), units=["thruster"], log=lambda *_: None)["thruster"]
    try:
        with ThrusterFMU(fmu, params) as th:
            return _transient(th, out, levels_N, sample_rate, pre_time, min_duration, n_periods, noise_std,
                              offset_std, drift_std, seed)
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)


def _transient(th: ThrusterFMU, out, levels_N, rate, pre_time, min_duration, n_periods, noise_std, offset_std,
               drift_std, seed) -> Dict[str, Any]:
    K_MC = float(th.parameter("K_MC"))
    V_max = float(th.parameter("V_max"))
    tau_model = float(th.parameter("tau_star"))
    waveform_i = int(th.parameter("waveform")) if "waveform" in th.vars else 0
    pulsation = bool(th.parameter("pulsation")) if "pulsation" in th.vars else True
    waveform = WAVEFORM_NAMES.get(waveform_i, "slug") if pulsation else "none"
    h = 1.0 / rate
    rng = np.random.default_rng(seed)
    rows: List[Dict[str, Any]] = []
    runs = []
    C_v = None
    for level in levels_N:
        if C_v is None:  # C_v as the FMU computes it (calculatedParameter)
            C_v = th.run(np.zeros(1), h)["calculated"]["C_v"]
        if not (level > 0 and math.isfinite(level)):
            raise ValueError(f"steady thrust level {level!r} must be > 0 N")
        V = math.sqrt(level / C_v) / K_MC
        if V > V_max * (1 + 1e-9):
            raise ValueError(f"steady thrust level {level} N needs {V:.3g} V > V_max = {V_max} V "
                             f"(largest level {C_v * (K_MC * V_max) ** 2:.3g} N)")
        f = K_MC * V
        dur = max(min_duration, n_periods / f)
        n_pre = int(round(pre_time * rate))
        n = n_pre + int(round(dur * rate))
        volts = np.zeros(n)
        volts[n_pre:] = V
        sim = th.run(volts, h)
        t = sim["time"]
        cmd = np.concatenate([volts, [V]])  # the command at each sample (held from t_i on)
        noise, off, drift = _load_cell_noise(t.size, t, rng, noise_std, offset_std, drift_std)
        measured = sim["thrust"] + noise
        rec = LoadCellRecord(t, measured, voltage=cmd, meta={"K_MC": K_MC, "V_max": V_max},
                             source=f"<Thruster.fmu, {level:g} N>")
        rep = fit_record(rec, waveform=waveform, min_periods=min(4.0, 0.9 * dur * f))
        seg = max(rep["segments"], key=lambda s: s["f_Hz"])
        row = {
            "level_N": float(level),
            "voltage_V": V,
            "f_Hz": f,
            "T_ss_model_N": C_v * f * f,
            "T_ss_fit_N": seg["T_ss_N"],
            "tau_star_fit": seg["tau_star"],
            "tau_star_fit_std": seg["tau_star_std"],
            "tau_star_model": tau_model,
            "tau_star_rel_error": seg["tau_star"] / tau_model - 1.0,
            "eta_fit": seg["eta"],
            "settling_time_fit_s": seg["settling_time_s"],
            "settling_time_model_s": 3.0 * tau_model / f,
            "actuation_period_s": 1.0 / f,
            "duration_s": dur,
            "noise_offset_N": off,
            "noise_drift_N_s": drift,
            "rms_residual_N": seg["rms_residual_N"],
        }
        rows.append(row)
        runs.append({"t": t, "measured": measured, "mean": sim["mean_thrust"], "t_step": n_pre * h, "seg": seg,
                     "row": row})
    tau_fit = np.array([r["tau_star_fit"] for r in rows])
    summary = {
        "transient": {
            "tau_star_fit": float(np.mean(tau_fit)),
            "tau_star_fit_std": float(np.std(tau_fit, ddof=1)) if len(tau_fit) > 1 else float("nan"),
            "tau_star_model": tau_model,
            "tau_star_rel_error": float(np.mean(tau_fit)) / tau_model - 1.0,
            "max_abs_rel_error_per_level": float(np.max(np.abs(tau_fit / tau_model - 1.0))),
            "C_v_fit_N_Hz2": float(np.dot([r["T_ss_fit_N"] for r in rows], [r["f_Hz"] ** 2 for r in rows])
                                   / np.dot([r["f_Hz"] ** 2 for r in rows], [r["f_Hz"] ** 2 for r in rows])),
            "C_v_model_N_Hz2": C_v,
            "settling_over_period_model": 3.0 * tau_model,
            "settling_over_period_fit": float(np.mean([r["settling_time_fit_s"] / r["actuation_period_s"]
                                                       for r in rows])),
            "levels": rows,
        },
        "settings": {
            "experiment": "transient",
            "fmu": str(th.path),
            "waveform": waveform,
            "levels_N": [float(x) for x in levels_N],
            "sample_rate_Hz": rate,
            "pre_time_s": pre_time,
            "min_duration_s": min_duration,
            "n_periods": n_periods,
            "noise_std_N": noise_std,
            "offset_std_N": offset_std,
            "drift_std_N_s": drift_std,
            "seed": seed,
            "steps": "one FMU communication step per load-cell sample (h = 1/sample_rate)",
            "fmu_parameters": {k: th.parameter(k) for k in ("rho", "nozzle_diameter", "stroke_ratio", "tau_star",
                                                             "eta", "K_MC", "V_max") if k in th.vars},
            "versions": versions(),
        },
    }
    if out is not None:
        d = out_dir(out)
        files = [write_rows(d / "transient.csv", rows)]
        files += _plots(d, runs, rows, tau_model, waveform)
        files.append(write_json(d / "transient.json", summary))
        summary["files"] = [str(f) for f in files]
    return summary


def _moving_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Centered mean over n samples (one pulsation period), nan where the window is incomplete."""
    n = max(int(n), 1)
    c = np.concatenate([[0.0], np.cumsum(x)])
    out = np.full(x.size, np.nan)
    half = n // 2
    lo = np.arange(x.size) - half
    hi = lo + n
    ok = (lo >= 0) & (hi <= x.size)
    out[ok] = (c[hi[ok]] - c[lo[ok]]) / n
    return out


def _plots(d: Path, runs, rows, tau_model: float, waveform: str) -> List[Path]:
    plt = pyplot()
    cmap = plt.get_cmap("viridis")
    files = []
    # Fig. 6: transient thrust with the fitted first-order rise
    fig, ax = plt.subplots(figsize=(6.8, 4.2))
    t_show = 4.0 / min(r["f_Hz"] for r in rows)  # four periods of the slowest level
    for k, run in enumerate(runs):
        c = cmap(k / max(len(runs) - 1, 1))
        t = run["t"] - run["t_step"]
        m = t <= min(t_show, t[-1])
        ax.plot(t[m], run["measured"][m], color=c, lw=0.4, alpha=0.35)
        seg = run["seg"]
        tt = t[m & (t >= 0)]
        mod = segment_model_thrust(tt, seg, waveform)
        ax.plot(tt, mod["mean_thrust"] + seg["drift_offset_N"], color=c, lw=1.8,
                label=f"$T_{{ss}}$ = {run['row']['T_ss_model_N']:.2f} N, $\\tau^*$ = {seg['tau_star']:.3f}")
    ax.set_xlabel("time since the step [s]")
    ax.set_ylabel("thrust [N]")
    ax.set_title("Thrust transient (Thruster FMU + load-cell noise), fitted rise (Fig. 6)")
    ax.legend(fontsize=7, loc="upper right")
    files.append(save_figure(fig, d / "transient_fig6.png"))
    # Fig. 7: settling time vs steady thrust, with the actuation period
    fig, ax = plt.subplots(figsize=(5.6, 4.0))
    T = np.array([r["T_ss_model_N"] for r in rows])
    ax.plot(T, [r["settling_time_fit_s"] for r in rows], "ko", label="settling time 3$\\tau$ (fit)")
    Tg = np.linspace(0.8 * T.min(), 1.1 * T.max(), 100)
    C_v = rows[0]["T_ss_model_N"] / rows[0]["f_Hz"] ** 2
    fg = np.sqrt(Tg / C_v)
    ax.plot(Tg, 1.0 / fg, "r-", label="actuation period 1/f")
    ax.plot(Tg, 3.0 * tau_model / fg, "k--", lw=0.8, label=f"3$\\tau^*$/f, model $\\tau^*$ = {tau_model:g}")
    ax.set_xlabel("steady-state thrust $T_{ss}$ [N]")
    ax.set_ylabel("time [s]")
    ax.set_title("Settling time vs steady thrust (Fig. 7)")
    ax.legend(fontsize=7)
    files.append(save_figure(fig, d / "transient_fig7.png"))
    # Fig. 8: normalized thrust vs normalized time
    fig, ax = plt.subplots(figsize=(5.6, 4.0))
    tau_mean = float(np.mean([r["tau_star_fit"] for r in rows]))
    for k, run in enumerate(runs):
        f = run["row"]["f_Hz"]
        dt = run["t"][1] - run["t"][0]
        mm = _moving_mean(run["measured"], round(1.0 / (f * dt))) - run["seg"]["drift_offset_N"]
        ts = (run["t"] - run["t_step"]) * f
        m = (ts >= -0.5) & (ts <= 4.0)
        ax.plot(ts[m], mm[m] / run["seg"]["T_ss_N"], ":", color=cmap(k / max(len(runs) - 1, 1)), lw=1.2,
                label="data, one-period centred mean" if k == 0 else None)
    tsg = np.linspace(0, 4, 200)
    ax.plot(tsg, 1 - np.exp(-tsg / tau_mean), "r-", lw=2, label=f"$1-e^{{-t^*/\\tau^*}}$, mean fit $\\tau^*$ = "
                                                            f"{tau_mean:.3f}")
    ax.set_xlabel("normalized time $t^* = t f$")
    ax.set_ylabel(r"normalized thrust $\bar T^* = \bar T / \bar T_{ss}$")
    ax.set_title("Normalized thrust rise (Fig. 8)")
    ax.legend(fontsize=7, loc="lower right")
    files.append(save_figure(fig, d / "transient_fig8.png"))
    # Fig. 9: fitted tau* per level
    fig, ax = plt.subplots(figsize=(5.6, 4.0))
    ax.errorbar(T, [r["tau_star_fit"] for r in rows], yerr=[r["tau_star_fit_std"] for r in rows], fmt="ko",
                capsize=3, label="fitted $\\tau^*$ per level")
    ax.axhline(tau_mean, color="r", label=f"mean {tau_mean:.3f}")
    ax.axhline(tau_model, color="k", ls="--", lw=0.8, label=f"FMU $\\tau^*$ = {tau_model:g}")
    ax.set_xlabel("steady-state thrust $T_{ss}$ [N]")
    ax.set_ylabel(r"$\tau^*$")
    ax.set_title("Normalized time constants (Fig. 9)")
    ax.legend(fontsize=7)
    files.append(save_figure(fig, d / "transient_fig9.png"))
    return files


__all__ = ["ThrusterFMU", "transient", "DEFAULT_LEVELS_N"]
