"""Thruster characterisation from a load-cell record (Krieg & Mohseni 2010, Sec. III-IV, eqs. 1, 3, 5; Figs. 6-9).

More: docs/internals.md, section ``vrtcosim.experiments.fit``.
"""
from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from scipy.optimize import brentq, least_squares

from vrtcosim.errors import VrtcosimError
from vrtcosim.experiments.common import nozzle_diameter_for, pyplot, save_figure, versions, write_json
from vrtcosim.files import InputError, check_output, read_text, replace_at_end, strict_float
from vrtcosim.ssp import write_ssv as _write_ssv
from vrtcosim_fmus.thruster.physics import ThrusterParams, slug_waveform, thrust_series

TWO_PI = 2.0 * math.pi
WAVEFORMS = {"slug": 0, "paper": 1, "none": None}
_ALIASES = {
    "time": ("time", "t", "time_s"),
    "thrust": ("thrust", "force", "thrust_n", "load"),
    "voltage": ("voltage", "v", "voltage_v", "command_voltage"),
    "frequency": ("frequency", "f", "frequency_hz", "command_frequency"),
}
META_KEYS = ("K_MC", "V_max", "rho", "stroke_ratio")
MIN_ROWS = 20
#: the largest load-cell record read (a 2 kHz record of a day is about 1 GB: far beyond a test stand's)
MAX_RECORD_BYTES = 512 << 20


class RecordError(VrtcosimError, ValueError):
    """A malformed load-cell record (one line, names the file and the problem)."""


# --------------------------------------------------------------------------- the record


@dataclass
class LoadCellRecord:
    time: np.ndarray
    thrust: np.ndarray
    voltage: Optional[np.ndarray] = None
    frequency: Optional[np.ndarray] = None
    meta: Dict[str, float] = field(default_factory=dict)
    source: str = "<array>"

    def __post_init__(self):
        check_record(self)

    @property
    def sample_rate(self) -> float:
        return float((len(self.time) - 1) / (self.time[-1] - self.time[0]))


def _norm(name: str) -> str:
    n = re.sub(r"\s*[\[(].*?[\])]\s*$", "", name.strip()).strip().lower().replace(" ", "_")
    for canon, al in _ALIASES.items():
        if n in al:
            return canon
    return n


def check_record(r: LoadCellRecord) -> None:
    src = r.source
    t = r.time
    if t.ndim != 1 or len(t) < MIN_ROWS:
        raise RecordError(f"{src}: only {len(t)} samples; need at least {MIN_ROWS}")
    for name in ("time", "thrust", "voltage", "frequency"):
        a = getattr(r, name)
        if a is None:
            continue
        if a.shape != t.shape:
            raise RecordError(f"{src}: column '{name}' has {a.size} values, 'time' has {t.size}")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise RecordError(f"{src}: '{name}' is not a finite number at sample {int(bad[0])} "
                              f"(time {t[bad[0]] if np.isfinite(t[bad[0]]) else '?'})")
    if r.voltage is None and r.frequency is None:
        raise RecordError(f"{src}: no command column: need 'voltage' [V] or 'frequency' [Hz]")
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.flatnonzero(dt <= 0)[0])
        raise RecordError(f"{src}: 'time' is not strictly increasing at sample {i + 1} ({t[i]} -> {t[i + 1]})")
    for k, v in r.meta.items():
        if not (math.isfinite(v) and v > 0):
            raise RecordError(f"{src}: '{k}' = {v!r} must be a number > 0")


def read_loadcell_csv(path, **meta) -> LoadCellRecord:
    """Read a load-cell CSV (format in the module docstring); ``meta`` overrides the file's ``# key = value``."""
    path = Path(path)
    src = str(path)
    if not path.exists():
        raise FileNotFoundError(f"{src}: no such file")
    try:  # a regular file, bounded, a UTF-8 BOM (a spreadsheet's "CSV UTF-8") tolerated
        text = read_text(path, what="load-cell record", max_bytes=MAX_RECORD_BYTES)
    except InputError as e:
        raise RecordError(str(e)) from None
    file_meta: Dict[str, float] = {}
    rows: List[List[str]] = []
    header: Optional[List[str]] = None
    for lineno, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            m = re.match(r"#\s*([A-Za-z_][\w]*)\s*[=:]\s*([^\s#,]+)", s)
            if m:
                key = {k.lower(): k for k in META_KEYS}.get(m.group(1).lower())
                if key:
                    try:
                        file_meta[key] = strict_float(m.group(2))
                    except ValueError:
                        raise RecordError(f"{src}, line {lineno}: '{key}' = {m.group(2)!r} is not a number") \
                            from None
            continue
        cells = next(csv.reader([s]))
        if header is None:
            header = [_norm(c) for c in cells]
            for j, name in enumerate(header):
                if name in _ALIASES and header.index(name) != j:
                    raise RecordError(f"{src}, line {lineno}: columns {cells[header.index(name)].strip()!r} and "
                                      f"{cells[j].strip()!r} both mean '{name}'; keep one")
            continue
        if len(cells) != len(header):
            raise RecordError(f"{src}, line {lineno}: {len(cells)} fields, the header has {len(header)}")
        rows.append(cells)
    if header is None:
        raise RecordError(f"{src}: empty file (no header row)")
    for need in ("time", "thrust"):
        if need not in header:
            raise RecordError(f"{src}: missing column '{need}' (found: {', '.join(header)})")
    if "voltage" not in header and "frequency" not in header:
        raise RecordError(f"{src}: missing command column 'voltage' or 'frequency' (found: {', '.join(header)})")
    if len(rows) < MIN_ROWS:
        raise RecordError(f"{src}: only {len(rows)} data rows; need at least {MIN_ROWS}")
    data = {}
    for j, name in enumerate(header):
        if name not in _ALIASES:
            continue
        col = np.empty(len(rows))
        for i, row in enumerate(rows):
            try:
                col[i] = strict_float(row[j])
            except ValueError:
                raise RecordError(f"{src}: '{name}' = {row[j]!r} is not a number (data row {i + 1})") from None
        data[name] = col
    merged = dict(file_meta)
    merged.update({k: float(v) for k, v in meta.items() if v is not None})
    return LoadCellRecord(data["time"], data["thrust"], data.get("voltage"), data.get("frequency"),
                          merged, src)


def write_loadcell_csv(path, record: LoadCellRecord, comment: str = "") -> Path:
    """Write a record in the format :func:`read_loadcell_csv` reads."""
    path = Path(path)
    cols = [("time", record.time), ("thrust", record.thrust)]
    if record.voltage is not None:
        cols.append(("voltage", record.voltage))
    if record.frequency is not None:
        cols.append(("frequency", record.frequency))
    with replace_at_end(path, "w", what="load-cell record", newline="") as f:
        for line in comment.splitlines():
            f.write(f"# {line}\n")
        for k, v in record.meta.items():
            f.write(f"# {k} = {v!r}\n")
        w = csv.writer(f)
        w.writerow([c for c, _ in cols])
        for row in zip(*[v for _, v in cols]):
            w.writerow([repr(float(x)) for x in row])
    return path


# --------------------------------------------------------------------------- the command


def command_frequency(record: LoadCellRecord) -> Tuple[np.ndarray, np.ndarray, Dict[str, Any]]:
    """(f >= 0 [Hz], direction -1/0/+1, info) from the record's command."""
    info: Dict[str, Any] = {}
    V_max = record.meta.get("V_max")
    if record.frequency is not None:
        f = np.abs(record.frequency)
        src = record.frequency if record.voltage is None else record.voltage
        d = np.sign(src).astype(int)
        info["command"] = "frequency"
        if record.voltage is not None and "K_MC" not in record.meta:
            on = np.abs(record.voltage) > 0
            if np.any(on):
                Va = np.abs(record.voltage[on])
                if V_max is not None:
                    Va = np.minimum(Va, V_max)
                info["K_MC_fitted"] = float(np.dot(Va, f[on]) / np.dot(Va, Va))
        return f, d, info
    K = record.meta.get("K_MC")
    if K is None:
        raise RecordError(f"{record.source}: the command is a voltage: give the motor-controller gain K_MC "
                          "(--K-MC or '# K_MC = ...' in the file)")
    Va = np.abs(record.voltage)
    if V_max is not None:
        Va = np.minimum(Va, V_max)
    info["command"] = "voltage"
    return K * Va, np.sign(record.voltage).astype(int), info


@dataclass
class Segment:
    i0: int
    i1: int  # exclusive
    f: float
    direction: int
    f_prev: float
    direction_prev: int


def find_segments(t: np.ndarray, f: np.ndarray, direction: np.ndarray, rel_tol: float = 0.02) -> List[Segment]:
    """Cut the record where the commanded frequency (or direction) steps by more than rel_tol of its range."""
    scale = float(np.max(f)) if np.max(f) > 0 else 1.0
    jump = (np.abs(np.diff(f)) > rel_tol * scale) | (np.diff(direction) != 0)
    edges = np.concatenate([[0], np.flatnonzero(jump) + 1, [len(t)]])
    segs: List[Segment] = []
    fp, dp = 0.0, 0
    for a, b in zip(edges[:-1], edges[1:]):
        fm = float(np.median(f[a:b]))
        dm = int(np.sign(np.median(direction[a:b]))) if fm > 0 else 0
        segs.append(Segment(int(a), int(b), fm, dm, fp, dp))
        fp, dp = fm, dm
    return segs


# --------------------------------------------------------------------------- one segment


def _slug_w(phase, eta):
    return slug_waveform(phase, eta)


def slug_fundamental_ratio(eta: float, n: int = 4096) -> float:
    """|first Fourier coefficient| / mean of the slug waveform with peak-to-mean eta (1 at eta=2 -> 2 as eta->inf)."""
    x = (np.arange(n) + 0.5) / n
    w = _slug_w(TWO_PI * x, eta)
    return float(abs(2.0 * np.mean(w * np.exp(-2j * np.pi * x))))


def _invert_slug_ratio(ratio: float) -> float:
    if ratio <= 1.0:
        return 2.0
    if ratio >= 1.995:
        return 40.0

    return float(brentq(lambda e: slug_fundamental_ratio(e, 1024) - ratio, 2.0, 60.0, xtol=1e-6))


class _SegmentModel:
    def __init__(self, tt, T, f, waveform, drift):
        self.tt, self.T, self.f, self.waveform, self.drift = tt, T, f, waveform, drift
        self.theta = TWO_PI * f * tt
        # Only the slug waveform separates a load-cell offset from Tss (its pulsation scales with
        # Tbar, an offset does not pulse); for 'paper' and 'none' (Tss + c0, eta Tss) is degenerate,
        # so the offset is taken from the record's initial rest instead (see fit_record).
        self.dcols = []
        if drift in ("linear", "offset") and waveform == "slug":
            self.dcols.append(np.ones_like(tt))
        if drift == "linear":
            self.dcols.append(tt - tt.mean())

    def design(self, p):
        log_tau, eta, phi0 = p
        tau = math.exp(log_tau)
        e = np.exp(-self.f * self.tt / tau)
        if self.waveform == "slug":
            w = _slug_w(phi0 + self.theta, eta)
            cols = [(1.0 - e) * w, e * w]
        elif self.waveform == "paper":
            cols = [(1.0 - e) + eta * np.sin(phi0 + self.theta), e]
        else:
            cols = [1.0 - e, e]
        return np.column_stack(cols + self.dcols)

    def solve(self, p):
        X = self.design(p)
        coef, *_ = np.linalg.lstsq(X, self.T, rcond=None)
        return coef, self.T - X @ coef

    def residual(self, p):
        return self.solve(p)[1]


def fit_segment(tt: np.ndarray, T: np.ndarray, f: float, waveform: str = "slug", drift: str = "linear",
                tau_grid: Sequence[float] = tuple(np.geomspace(0.02, 5.0, 28))) -> Dict[str, Any]:
    """Fit one rising segment (time from the step ``tt`` [s], thrust ``T`` [N] sign-corrected, frequency f [Hz])."""
    if waveform not in WAVEFORMS:
        raise ValueError(f"'waveform' = {waveform!r} must be one of {', '.join(WAVEFORMS)}")
    if drift not in ("linear", "offset", "none"):
        raise ValueError(f"'drift' = {drift!r} must be 'linear', 'offset' or 'none'")
    model = _SegmentModel(tt, T, f, waveform, drift)
    # start: phase and eta from the fundamental of the later half (close to steady)
    late = tt >= 0.5 * tt[-1]
    th = model.theta[late]
    X = np.column_stack([np.ones(th.size), np.cos(th), np.sin(th), tt[late]])
    (m, a, b, _), *_ = np.linalg.lstsq(X, T[late], rcond=None)
    ratio = float(math.hypot(a, b) / m) if m > 0 else float("nan")
    psi = math.atan2(b, a)
    if waveform == "slug":
        eta0 = _invert_slug_ratio(ratio if math.isfinite(ratio) else 1.7)
        phi0 = math.pi * 2.0 / eta0 - psi
    elif waveform == "paper":
        eta0 = ratio if math.isfinite(ratio) else 1.0
        phi0 = 0.5 * math.pi - psi
    else:
        eta0, phi0 = 0.0, 0.0
    best = None
    for tau in tau_grid:
        p = (math.log(tau), eta0, phi0)
        r = model.residual(p)
        c = float(r @ r)
        if best is None or c < best[0]:
            best = (c, p)
    p0 = np.array(best[1], dtype=float)
    if waveform == "slug":
        lo, hi, free = [math.log(1e-3), 2.0, -np.inf], [math.log(100.0), 200.0, np.inf], [0, 1, 2]
        p0[1] = min(max(p0[1], 2.0 + 1e-6), 199.0)
    elif waveform == "paper":
        lo, hi, free = [math.log(1e-3), 0.0, -np.inf], [math.log(100.0), 200.0, np.inf], [0, 1, 2]
    else:
        lo, hi, free = [math.log(1e-3)], [math.log(100.0)], [0]

    def res(q):
        p = p0.copy()
        p[free] = q
        return model.residual(p)

    sol = least_squares(res, p0[free], bounds=(lo, hi), x_scale=1.0, method="trf", xtol=1e-10, ftol=1e-12,
                        gtol=1e-12, max_nfev=400)
    p = p0.copy()
    p[free] = sol.x
    coef, r = model.solve(p)
    n, k = len(T), len(coef) + len(free)
    s2 = float(r @ r) / max(n - k, 1)
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * s2
        log_tau_std = float(math.sqrt(max(cov[0, 0], 0.0)))
        eta_std = float(math.sqrt(max(cov[1, 1], 0.0))) if len(free) > 1 else 0.0
    except np.linalg.LinAlgError:
        log_tau_std, eta_std = float("nan"), float("nan")
    tau_star = math.exp(p[0])
    Tss, T0 = float(coef[0]), float(coef[1])
    drift_coef = list(coef[2:])
    out = {
        "f_Hz": f,
        "n_samples": n,
        "duration_s": float(tt[-1]),
        "T_ss_N": Tss,
        "T0_N": T0,
        "tau_star": tau_star,
        "tau_star_std": tau_star * log_tau_std,
        "tau_s": tau_star / f,
        "settling_time_s": 3.0 * tau_star / f,
        "period_s": 1.0 / f,
        "eta": float(p[1]) if waveform != "none" else float("nan"),
        "eta_std": eta_std if waveform != "none" else float("nan"),
        "phase0_rad": float(p[2] % TWO_PI) if waveform != "none" else float("nan"),
        "fundamental_ratio": (slug_fundamental_ratio(float(p[1])) if waveform == "slug"
                              else float(p[1]) if waveform == "paper" else 0.0),
        "fundamental_ratio_raw": ratio,
        "drift_offset_N": float(drift_coef[0]) if drift_coef and waveform == "slug" else 0.0,
        "drift_slope_N_s": float(drift_coef[-1]) if drift == "linear" and drift_coef else 0.0,
        "rms_residual_N": float(math.sqrt(float(r @ r) / n)),
        "C_v_segment_N_Hz2": Tss / f ** 2,
        "converged": bool(sol.success),
    }
    return out


def segment_model_thrust(tt: np.ndarray, seg: Dict[str, Any], waveform: str = "slug",
                         include_drift: bool = False) -> Dict[str, np.ndarray]:
    """The fitted model of a segment: instantaneous thrust and its mean Tbar (for plots)."""
    f, tau = seg["f_Hz"], seg["tau_star"]
    e = np.exp(-f * tt / tau)
    Tbar = seg["T_ss_N"] + (seg["T0_N"] - seg["T_ss_N"]) * e
    ph = seg["phase0_rad"] + TWO_PI * f * tt
    if waveform == "slug":
        T = Tbar * _slug_w(ph, seg["eta"])
    elif waveform == "paper":
        T = Tbar + seg["eta"] * seg["T_ss_N"] * np.sin(ph)
    else:
        T = Tbar.copy()
    if include_drift:
        T = T + seg["drift_offset_N"] + seg["drift_slope_N_s"] * (tt - tt.mean())
    return {"thrust": T, "mean_thrust": Tbar}


# --------------------------------------------------------------------------- the whole record


def fit_record(record: LoadCellRecord, waveform: str = "slug", drift: str = "linear", min_periods: float = 4.0,
               rel_tol: float = 0.02, min_samples_per_period: float = 8.0) -> Dict[str, Any]:
    """Fit C_v, tau*, eta to a record (see module docstring).  Returns the report dict."""
    if waveform not in WAVEFORMS:
        raise ValueError(f"'waveform' = {waveform!r} must be one of {', '.join(WAVEFORMS)}")
    f, d, info = command_frequency(record)
    t, T = record.time, record.thrust
    segs = find_segments(t, f, d, rel_tol)
    # load-cell offset from the initial rest (thruster off from the record's start)
    offset, offset_from = 0.0, "none"
    if segs and segs[0].f <= 0 and segs[0].i1 - segs[0].i0 >= 5:
        offset, offset_from = float(np.median(T[segs[0].i0:segs[0].i1])), "initial rest"
    if waveform != "slug":
        T = T - offset
    fits, skipped = [], []
    for s in segs:
        dur = float(t[s.i1 - 1] - t[s.i0]) if s.i1 - s.i0 > 1 else 0.0
        why = None
        if s.f <= 0:
            why = "thruster off"
        elif s.i0 == 0:
            why = "the record starts with the thruster on (the step is not in the record)"
        elif s.direction_prev not in (0, s.direction) and s.f_prev > 0:
            why = "direction reversal"
        elif s.f <= s.f_prev * (1 + rel_tol):
            why = "not a rise (the fit covers rising steps)"
        elif dur * s.f < min_periods:
            why = f"shorter than {min_periods:g} pulsation periods"
        elif (s.i1 - s.i0) / max(dur * s.f, 1e-300) < min_samples_per_period:
            why = f"fewer than {min_samples_per_period:g} samples per pulsation period"
        if why:
            skipped.append({"t_start_s": float(t[s.i0]), "f_Hz": s.f, "reason": why})
            continue
        tt = t[s.i0:s.i1] - t[s.i0]
        r = fit_segment(tt, s.direction * T[s.i0:s.i1], s.f, waveform, drift)
        r.update(t_start_s=float(t[s.i0]), direction=s.direction, f_prev_Hz=s.f_prev)
        fits.append(r)
    if not fits:
        raise RecordError(f"{record.source}: no rising step segment of at least {min_periods:g} pulsation periods "
                          f"to fit ({len(segs)} segments: " + "; ".join(
                              f"t={k['t_start_s']:.3g} s {k['reason']}" for k in skipped[:4]) + ")")
    fq = np.array([r["f_Hz"] for r in fits])
    Tss = np.array([r["T_ss_N"] for r in fits])
    C_v = float(np.dot(Tss, fq ** 2) / np.dot(fq ** 2, fq ** 2))
    resid = Tss - C_v * fq ** 2
    C_v_std = float(math.sqrt(np.dot(resid, resid) / max(len(fq) - 1, 1) / np.dot(fq ** 2, fq ** 2))) \
        if len(fq) > 1 else float("nan")
    taus = np.array([r["tau_star"] for r in fits])
    etas = np.array([r["eta"] for r in fits])
    ratios = np.array([r["fundamental_ratio"] for r in fits])
    report = {
        "C_v_N_Hz2": C_v,
        "C_v_std_N_Hz2": C_v_std,
        "tau_star": float(np.mean(taus)),
        "tau_star_std": float(np.std(taus, ddof=1)) if len(taus) > 1 else float("nan"),
        "tau_star_median": float(np.median(taus)),
        "eta": float(np.mean(etas)) if waveform != "none" else float("nan"),
        "eta_std": float(np.std(etas, ddof=1)) if len(etas) > 1 and waveform != "none" else float("nan"),
        "fundamental_ratio": float(np.mean(ratios)),
        "waveform": waveform,
        "n_segments": len(fits),
        "segments": fits,
        "skipped": skipped,
        "command": info.get("command"),
        "K_MC_Hz_V": record.meta.get("K_MC", info.get("K_MC_fitted")),
        "K_MC_fitted_Hz_V": info.get("K_MC_fitted"),
        "V_max_V": record.meta.get("V_max"),
        "load_cell_offset_N": offset,
        "load_cell_offset_from": offset_from,
        "offset_subtracted": waveform != "slug",
        "settings": {
            "source": record.source,
            "n_samples": int(len(t)),
            "sample_rate_Hz": record.sample_rate,
            "duration_s": float(t[-1] - t[0]),
            "drift": drift,
            "min_periods": min_periods,
            "step_rel_tol": rel_tol,
            "versions": versions(),
        },
    }
    return report


def thruster_parameters(report: Dict[str, Any], rho: float = 1000.0, stroke_ratio: float = 5.0) -> Dict[str, Tuple]:
    """The Thruster FMU / design parameters implied by a fit: {name: (value, unit)}."""
    vals: Dict[str, Tuple] = {
        "rho": (float(rho), "kg/m3"),
        "stroke_ratio": (float(stroke_ratio), "1"),
        "nozzle_diameter": (nozzle_diameter_for(report["C_v_N_Hz2"], rho, stroke_ratio), "m"),
        "tau_star": (report["tau_star"], "1"),
    }
    if report["waveform"] == "none":
        vals["pulsation"] = (False, "")
    else:
        vals["eta"] = (report["eta"], "1")
        vals["waveform"] = (int(WAVEFORMS[report["waveform"]]), "")
        vals["pulsation"] = (True, "")
    if report.get("K_MC_Hz_V"):
        vals["K_MC"] = (float(report["K_MC_Hz_V"]), "Hz/V")
    if report.get("V_max_V"):
        vals["V_max"] = (float(report["V_max_V"]), "V")
    return vals


def write_ssv(path, values: Dict[str, Tuple], name: str = "thruster_fit", description: str = "") -> Path:
    """Write an SSP 1.0 parameter set (.ssv) of {name: (value, unit)} with the project's SSP writer."""
    return Path(_write_ssv(path, values, name=name, description=description) or path)


def fit_thruster_file(csv_path, out_ssv=None, report_path=None, waveform: str = "slug", drift: str = "linear",
                      K_MC: Optional[float] = None, V_max: Optional[float] = None, rho: Optional[float] = None,
                      stroke_ratio: Optional[float] = None, plot: Optional[str] = None,
                      min_periods: float = 4.0) -> Dict[str, Any]:
    """Read, fit, write the .ssv and the JSON report (the ``fit-thruster`` command)."""
    outs = [(out_ssv, "--out"), (report_path, "--report"), (plot, "--plot")]
    for i, (p, what) in enumerate(outs):  # before anything is read or written
        if p is not None:
            check_output(p, [csv_path], what, outputs=[o for j, o in enumerate(outs) if j != i and o[0] is not None])
    rec = read_loadcell_csv(csv_path, K_MC=K_MC, V_max=V_max, rho=rho, stroke_ratio=stroke_ratio)
    rep = fit_record(rec, waveform=waveform, drift=drift, min_periods=min_periods)
    rho_ = rec.meta.get("rho", 1000.0)
    sr = rec.meta.get("stroke_ratio", 5.0)
    params = thruster_parameters(rep, rho_, sr)
    rep["parameters"] = {k: {"value": v, "unit": u} for k, (v, u) in params.items()}
    if out_ssv is not None:
        write_ssv(out_ssv, params, name="thruster_fit",
                  description=f"vrtcosim fit-thruster {Path(csv_path).name}: C_v = {rep['C_v_N_Hz2']:.6g} N/Hz2")
        rep["ssv"] = str(out_ssv)
    if plot is not None:
        plot_fit(plot, rec, rep)
        rep["plot"] = str(plot)
    if report_path is not None:
        write_json(report_path, rep)
        rep["report"] = str(report_path)
    return rep


def plot_fit(path, record: LoadCellRecord, report: Dict[str, Any]) -> Path:
    """Measured thrust with the fitted model of every fitted segment (like the paper's Fig. 6)."""
    plt = pyplot()
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(7.0, 5.5))
    ax.plot(record.time, record.thrust, color="0.6", lw=0.5, label="measured thrust")
    for k, seg in enumerate(report["segments"]):
        t0 = seg["t_start_s"]
        m = (record.time >= t0) & (record.time <= t0 + seg["duration_s"])
        tt = record.time[m] - t0
        mod = segment_model_thrust(tt, seg, report["waveform"], include_drift=True)
        ax.plot(record.time[m], seg["direction"] * mod["thrust"], "r-", lw=0.7,
                label="fitted model" if k == 0 else None)
        ax.plot(record.time[m], seg["direction"] * (mod["mean_thrust"] + seg["drift_offset_N"]), "k--", lw=1,
                label=r"fitted $\bar T(t)$" if k == 0 else None)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("thrust [N]")
    ax.legend(loc="upper left", fontsize=7)
    f = np.array([s["f_Hz"] for s in report["segments"]])
    Tss = np.array([s["T_ss_N"] for s in report["segments"]])
    ff = np.linspace(0, f.max() * 1.1, 100)
    ax2.plot(f, Tss, "ko", label="segments' $T_{ss}$")
    ax2.plot(ff, report["C_v_N_Hz2"] * ff ** 2, "r-", label=f"$C_v f^2$, $C_v$ = {report['C_v_N_Hz2']:.4g} N/Hz$^2$")
    ax2.set_xlabel("pulsation frequency f [Hz]")
    ax2.set_ylabel("steady thrust [N]")
    ax2.legend(loc="upper left", fontsize=7)
    return save_figure(fig, path)


# --------------------------------------------------------------------------- synthetic records (tests, examples)


def synthetic_record(voltage_steps: Sequence[Tuple[float, float]], rate: float = 2000.0, params: Any = None,
                     noise_std: float = 0.01, drift_rate: float = 0.0, drift_amplitude: float = 0.0,
                     drift_period: float = 20.0, offset: float = 0.0, seed: int = 0) -> LoadCellRecord:
    """A load-cell-like record from the thruster physics: ``voltage_steps`` = [(duration [s], voltage [V]), ...].

    Thrust = the unit's instantaneous thrust + white noise (std ``noise_std`` [N]) + slow drift
    (offset + drift_rate t + drift_amplitude sin(2 pi t / drift_period)).
    """
    p = params if params is not None else ThrusterParams()
    if isinstance(p, dict):
        p = ThrusterParams.from_dict(p)
    total = sum(d for d, _ in voltage_steps)
    n = int(round(total * rate)) + 1
    t = np.arange(n) / rate
    V = np.zeros(n)
    edge = 0.0
    for dur, v in voltage_steps:
        V[(t >= edge - 0.5 / rate)] = v
        edge += dur
    res = thrust_series(p, t, V)
    rng = np.random.default_rng(seed)
    drift = offset + drift_rate * t + drift_amplitude * np.sin(TWO_PI * t / drift_period)
    T = res["thrust"] + drift + noise_std * rng.standard_normal(n)
    return LoadCellRecord(t, T, voltage=V, meta={"K_MC": p.K_MC, "V_max": p.V_max}, source="<synthetic>")


__all__ = [
    "RecordError", "LoadCellRecord", "read_loadcell_csv", "write_loadcell_csv", "command_frequency",
    "find_segments", "fit_segment", "fit_record", "segment_model_thrust", "slug_fundamental_ratio",
    "thruster_parameters", "write_ssv", "fit_thruster_file", "plot_fit", "synthetic_record",
]
