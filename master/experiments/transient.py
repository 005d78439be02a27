"""Thrust transient (Krieg & Mohseni 2010, Sec. IV, Figs. 6-9), through the Thruster FMU.

More: docs/internals.md, section ``vrtcosim.experiments.transient``.
"""
from __future__ import annotations

import math
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from vrtcosim.experiments.common import PAPER, out_dir, pyplot, save_figure, versions, write_json, write_rows
from vrtcosim.experiments.fit import LoadCellRecord, fit_record, segment_model_thrust
from vrtcosim.experiments.settings import DEFAULT_LEVELS_N
from vrtcosim.files import check_input
from vrtcosim.fmu_build.build import ensure_fmus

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
              params: Optional[Dict[str, Any]] = None, fmu_dir=None, records: int = 1) -> Dict[str, Any]:
    """Figs. 6-9 through the Thruster FMU.  Returns the summary (``transient.*`` in ``'transient'``).

    ``fmu``: path of Thruster.fmu (default: built into ``fmu_dir`` or a temporary folder).
    ``levels_N``: steady thrust levels; each is reached with the voltage sqrt(T/C_v)/K_MC.
    Noise: white (``noise_std`` [N]), per-run offset (``offset_std`` [N]) and drift rate (``drift_std`` [N/s]).
    ``records``: independent noisy load-cell records per level (seeds ``seed`` .. ``seed + records - 1``; the
    FMU's thrust is deterministic, so it runs once per level and each record is its own noise draw, fitted
    on its own).  Record 0 is the single record of ``records=1``, bit for bit.
    """
    if not levels_N:
        raise ValueError("'levels_N' must hold at least one steady thrust level")
    if isinstance(records, bool) or not isinstance(records, (int, np.integer)) or records < 1:
        raise ValueError(f"'records' = {records!r} must be a whole number >= 1")
    if not (sample_rate > 0 and math.isfinite(sample_rate)):
        raise ValueError(f"'sample_rate' = {sample_rate!r} must be > 0 Hz")
    tmp = None
    if fmu is not None and Path(fmu).exists():  # a file the user named: a regular file and an FMU, else one line
        check_input(fmu, what="FMU")
        if not zipfile.is_zipfile(fmu):
            raise ValueError(f"FMU {str(fmu)!r} is not a readable FMU (not a zip archive)")
    if fmu is None:

        if fmu_dir is None:
            tmp = tempfile.mkdtemp(prefix="vrt_transient_")
            fmu_dir = tmp
        fmu = ensure_fmus(Path(fmu_dir), units=["thruster"], log=lambda *_: None)["thruster"]
    try:
        with ThrusterFMU(fmu, params) as th:
            return _transient(th, out, levels_N, sample_rate, pre_time, min_duration, n_periods, noise_std,
                              offset_std, drift_std, seed, int(records))
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)


def _transient(th: ThrusterFMU, out, levels_N, rate, pre_time, min_duration, n_periods, noise_std, offset_std,
               drift_std, seed, records: int = 1) -> Dict[str, Any]:
    K_MC = float(th.parameter("K_MC"))
    V_max = float(th.parameter("V_max"))
    tau_model = float(th.parameter("tau_star"))
    waveform_i = int(th.parameter("waveform")) if "waveform" in th.vars else 0
    pulsation = bool(th.parameter("pulsation")) if "pulsation" in th.vars else True
    waveform = WAVEFORM_NAMES.get(waveform_i, "slug") if pulsation else "none"
    h = 1.0 / rate
    seeds = [int(seed) + j for j in range(records)]
    rngs = [np.random.default_rng(sd) for sd in seeds]  # one stream per record, drawn level after level
    rows: List[Dict[str, Any]] = []
    recs: List[Dict[str, Any]] = []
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
        level_recs = []
        for j, rng in enumerate(rngs):
            noise, off, drift = _load_cell_noise(t.size, t, rng, noise_std, offset_std, drift_std)
            measured = sim["thrust"] + noise
            rec = LoadCellRecord(t, measured, voltage=cmd, meta={"K_MC": K_MC, "V_max": V_max},
                                 source=f"<Thruster.fmu, {level:g} N, seed {seeds[j]}>")
            rep = fit_record(rec, waveform=waveform, min_periods=min(4.0, 0.9 * dur * f))
            seg = max(rep["segments"], key=lambda s: s["f_Hz"])
            r = {"level_N": float(level), "record": j, "seed": seeds[j], "f_Hz": f,
                 "tau_star_fit": seg["tau_star"], "tau_star_fit_std": seg["tau_star_std"],
                 "T_ss_fit_N": seg["T_ss_N"], "eta_fit": seg["eta"], "rms_residual_N": seg["rms_residual_N"],
                 "noise_offset_N": off, "noise_drift_N_s": drift}
            level_recs.append(r)
            runs.append({"t": t, "measured": measured, "mean": sim["mean_thrust"], "t_step": n_pre * h,
                         "i_step": n_pre, "seg": seg, "record": j, "level": len(rows)})
        recs += level_recs
        taus = np.array([r["tau_star_fit"] for r in level_recs])
        tau = float(np.mean(taus))
        row = {
            "level_N": float(level),
            "voltage_V": V,
            "f_Hz": f,
            "T_ss_model_N": C_v * f * f,
            "T_ss_fit_N": float(np.mean([r["T_ss_fit_N"] for r in level_recs])),
            "tau_star_fit": tau,
            "tau_star_fit_std": float(np.mean([r["tau_star_fit_std"] for r in level_recs])),
            "tau_star_record_std": float(np.std(taus, ddof=1)) if records > 1 else float("nan"),
            "tau_star_model": tau_model,
            "tau_star_rel_error": tau / tau_model - 1.0,
            "eta_fit": float(np.mean([r["eta_fit"] for r in level_recs])),
            "settling_time_fit_s": 3.0 * tau / f,
            "settling_time_model_s": 3.0 * tau_model / f,
            "actuation_period_s": 1.0 / f,
            "duration_s": dur,
            "noise_offset_N": level_recs[0]["noise_offset_N"],
            "noise_drift_N_s": level_recs[0]["noise_drift_N_s"],
            "rms_residual_N": float(np.mean([r["rms_residual_N"] for r in level_recs])),
            "records": records,
        }
        for rr in runs[-records:]:
            rr["row"] = row
        rows.append(row)
    tau_level = np.array([r["tau_star_fit"] for r in rows])
    tau_all = np.array([r["tau_star_fit"] for r in recs])
    summary = {
        "transient": {
            # the average of all the data sets (every record of every level; one record per level: the levels)
            "tau_star_fit": float(np.mean(tau_all)),
            "tau_star_fit_std": float(np.std(tau_all, ddof=1)) if len(tau_all) > 1 else float("nan"),
            "tau_star_model": tau_model,
            "tau_star_rel_error": float(np.mean(tau_all)) / tau_model - 1.0,
            "max_abs_rel_error_per_level": float(np.max(np.abs(tau_level / tau_model - 1.0))),
            "max_abs_rel_error_per_record": float(np.max(np.abs(tau_all / tau_model - 1.0))),
            "records_per_level": records,
            "C_v_fit_N_Hz2": float(np.dot([r["T_ss_fit_N"] for r in rows], [r["f_Hz"] ** 2 for r in rows])
                                   / np.dot([r["f_Hz"] ** 2 for r in rows], [r["f_Hz"] ** 2 for r in rows])),
            "C_v_model_N_Hz2": C_v,
            "settling_over_period_model": 3.0 * tau_model,
            "settling_over_period_fit": float(np.mean([r["settling_time_fit_s"] / r["actuation_period_s"]
                                                       for r in rows])),
            "levels": rows,
            "records": recs,
        },
        "settings": {
            "experiment": "transient",
            "fmu": Path(th.path).name,  # the file, not where a worker unpacked it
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
            "records": records,
            "seeds": seeds,
            "steps": "one FMU communication step per load-cell sample (h = 1/sample_rate)",
            "fmu_parameters": {k: th.parameter(k) for k in ("rho", "nozzle_diameter", "stroke_ratio", "tau_star",
                                                             "eta", "K_MC", "V_max") if k in th.vars},
            "versions": versions(),
        },
    }
    if out is not None:
        d = out_dir(out)
        files = [write_rows(d / "transient.csv", rows), write_rows(d / "transient_records.csv", recs)]
        fig8 = fig8_data(runs)
        files.append(write_rows(d / "transient_fig8.csv", fig8))
        files += _plots(d, runs, rows, recs, tau_model, waveform)
        files.append(write_json(d / "transient.json", summary))
        summary["files"] = [str(f) for f in files]
    return summary


def causal_mean(x: np.ndarray, i_step: int, n: int) -> np.ndarray:
    """One-period causal mean of a record stepped at sample ``i_step``: the mean of the last ``n`` samples, the
    samples before the step counted as zero (the thruster is off there: they are no thrust).  Exactly zero
    before the step; nothing after a sample enters it."""
    n = max(int(n), 1)
    y = np.asarray(x, dtype=float).copy()
    y[:i_step] = 0.0
    c = np.concatenate([[0.0], np.cumsum(y)])
    i = np.arange(y.size)
    out = (c[i + 1] - c[np.maximum(i + 1 - n, 0)]) / n
    out[:i_step] = 0.0
    return out


def _corrected(run) -> np.ndarray:
    """The record less the load-cell offset and drift the fit found, normalized by the fitted T_ss."""
    seg = run["seg"]
    t = run["t"] - run["t_step"]
    drift = seg["drift_offset_N"] + seg["drift_slope_N_s"] * (t - 0.5 * seg["duration_s"])
    return (run["measured"] - drift) / seg["T_ss_N"]


def fig8_data(runs, t_star_step: float = 0.05, t_star_max: float = 4.0) -> List[Dict[str, Any]]:
    """Fig. 8 as a data set: every record's causal one-period mean, normalized, on t* = -0.5 .. t_star_max."""
    out = []
    grid = np.arange(-round(0.5 / t_star_step), round(t_star_max / t_star_step) + 1) * t_star_step  # 0 exactly
    for run in runs:
        f = run["row"]["f_Hz"]
        dt = run["t"][1] - run["t"][0]
        cm = causal_mean(_corrected(run), run["i_step"], round(1.0 / (f * dt)))
        ts = (run["t"] - run["t_step"]) * f
        idx = np.clip(np.searchsorted(ts, grid - 1e-12), 0, ts.size - 1)
        for g, i in zip(grid, idx):
            out.append({"level_N": run["row"]["level_N"], "record": run["record"], "t_star": float(g),
                        "t_star_sample": float(ts[i]), "causal_mean": float(cm[i])})
    return out


def _plots(d: Path, runs, rows, recs, tau_model: float, waveform: str) -> List[Path]:
    plt = pyplot()
    cmap = plt.get_cmap("viridis")
    files = []
    first = [run for run in runs if run["record"] == 0]
    # Fig. 6: transient thrust with the fitted first-order rise (the first record of each level)
    fig, ax = plt.subplots(figsize=(6.8, 4.2))
    t_show = 4.0 / min(r["f_Hz"] for r in rows)  # four periods of the slowest level
    for k, run in enumerate(first):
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
    # Fig. 8: normalized thrust vs normalized time: the raw scatter (first record of each level, thinned), every
    # record's causal one-period mean (nothing before t* = 0), the model 1 - exp(-t*/tau*) and the model through
    # the same causal mean (what the data's mean can be compared with)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    tau_mean = float(np.mean([r["tau_star_fit"] for r in recs]))
    n_lv = len(rows)
    for run in runs:
        k = run["level"]
        c = cmap(k / max(n_lv - 1, 1))
        f = run["row"]["f_Hz"]
        dt = run["t"][1] - run["t"][0]
        y = _corrected(run)
        ts = (run["t"] - run["t_step"]) * f
        m = (ts >= -0.5) & (ts <= 4.0)
        if run["record"] == 0:
            sel = np.flatnonzero(m)[:: max(1, int(m.sum() // 300))]
            ax.plot(ts[sel], y[sel], ".", color=c, ms=1.5, alpha=0.35,
                    label="raw samples (first record per level)" if k == 0 else None)
        cm = causal_mean(y, run["i_step"], round(1.0 / (f * dt)))
        ax.plot(ts[m], cm[m], "-", color=c, lw=0.7, alpha=0.6,
                label=f"causal one-period mean, every record ({len(recs)})" if k == 0 and run["record"] == 0 else None)
    tsg = np.linspace(-0.5, 4, 451)
    model = np.where(tsg >= 0, 1 - np.exp(-np.maximum(tsg, 0) / tau_mean), 0.0)
    ax.plot(tsg, model, "r-", lw=2, label=f"$1-e^{{-t^*/\\tau^*}}$, mean fit $\\tau^*$ = {tau_mean:.3f}")
    ax.plot(tsg, causal_mean(model, int(np.searchsorted(tsg, 0.0)), round(1.0 / (tsg[1] - tsg[0]))), "k--",
            lw=1.2, label="the same curve through the causal mean")
    ax.set_xlim(-0.5, 4.0)
    ax.set_ylim(-0.6, 4.6)
    ax.set_xlabel("normalized time $t^* = t f$")
    ax.set_ylabel(r"normalized thrust $T / \bar T_{ss}$")
    ax.set_title("Normalized thrust rise (Fig. 8)")
    ax.legend(fontsize=7, loc="upper left")
    files.append(save_figure(fig, d / "transient_fig8.png"))
    # Fig. 9: the fitted tau* of every record, per level, their mean per level and the mean of all
    fig, ax = plt.subplots(figsize=(5.8, 4.0))
    T_rec = np.array([r["T_ss_fit_N"] for r in recs])
    ax.plot(T_rec, [r["tau_star_fit"] for r in recs], "o", mfc="none", color="0.4", ms=4,
            label=f"fitted $\\tau^*$, {len(recs) // max(n_lv, 1)} record(s) per level")
    if len(recs) > n_lv:
        ax.errorbar(T, [r["tau_star_fit"] for r in rows], yerr=[r["tau_star_record_std"] for r in rows], fmt="ks",
                    capsize=3, ms=4, label="mean per level ± std across records")
    else:
        ax.errorbar(T, [r["tau_star_fit"] for r in rows], yerr=[r["tau_star_fit_std"] for r in rows], fmt="ks",
                    capsize=3, ms=4, label="± the fit's own std")
    ax.axhline(tau_mean, color="r", label=f"mean of all records {tau_mean:.4f}")
    ax.axhline(PAPER["tau_star"], color="k", ls="--", lw=0.8, label=f"paper's {PAPER['tau_star']:g} (FMU $\\tau^*$ = {tau_model:g})")
    ax.set_xlabel("steady-state thrust $T_{ss}$ [N]")
    ax.set_ylabel(r"$\tau^*$")
    ax.set_title("Normalized time constants, every data set (Fig. 9)")
    ax.legend(fontsize=7)
    files.append(save_figure(fig, d / "transient_fig9.png"))
    return files


__all__ = ["ThrusterFMU", "transient", "causal_mean", "fig8_data", "DEFAULT_LEVELS_N"]
