"""Frequency responses of the thruster-vehicle system (Krieg & Mohseni 2010, Sec. VI, Figs. 11, 12, 14).

More: docs/internals.md, section ``vrtcosim.experiments.freqresp``.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from vrtcosim.design import Design, default_system
from vrtcosim.engine.execution import Execution, Manipulator
from vrtcosim.experiments.claims import NEAR_F_MAX
from vrtcosim.experiments.common import (
    REGIME_COLORS,
    REGIME_ORDER,
    get_regime,
    jsonable,
    log_grid,
    out_dir,
    pyplot,
    regime_name,
    save_figure,
    write_rows,
)
from vrtcosim.experiments.linear import (
    DESCRIBING_FUNCTION_DB,
    cutoff,
    cutoff_from_samples,
    freqresp,
    open_loop_voltage,
    regime_model,
)
from vrtcosim.experiments.settings import (  # noqa: F401 - re-exported
    DEFAULT_GRID,
    LOOPS,
    QUICK_GRID,
    STARTS,
    FreqSettings,
)
from vrtcosim.experiments.sliding import draw_sliding, sliding_summary
from vrtcosim.experiments.sweep import Task
from vrtcosim.units.api import NS
from vrtcosim.units.python import physics_system
from vrtcosim_fmus.common.formulas import drag_constant


def frequency_grid(lo: float = DEFAULT_GRID[0], hi: float = DEFAULT_GRID[1], n: int = DEFAULT_GRID[2]) -> np.ndarray:
    """The grid shared by all regimes and both loops [rad/s], log-spaced."""
    if int(n) < 2:
        raise ValueError(f"frequency grid needs at least 2 points, got {n!r}")
    return log_grid(float(lo), float(hi), int(n))


# --------------------------------------------------------------------------- linear side


def as_design(design=None):
    """A ``vrtcosim.design.Design``: given, the default (None), or built from a dict of its values
    (what travels with a sweep task)."""
    if design is None:
        return Design()
    if isinstance(design, Mapping):
        return Design().replace(**dict(design))
    return design


def design_values(design=None) -> Optional[Dict[str, Any]]:
    """The values of a design that differ from the default's (None for the default): a task's ``design``."""
    if design is None:
        return None
    d, base = as_design(design), as_design(None)
    out = {f.name: getattr(d, f.name) for f in dataclasses.fields(d) if getattr(d, f.name) != getattr(base, f.name)}
    return out or None


def design_for(regime: str, design=None, **values):
    """The project's physical Design for a regime (A* = the regime's, every other value the design's)."""
    r = get_regime(regime)
    return as_design(design).replace(maneuver_scale=r.A_star, **values)


def linear_model(regime: str, design=None, space: str = "scaled", pd_scaling: str = "unit"):
    """The regime's linear model (:func:`.linear.regime_model`) for the physical design."""
    d = design_for(regime, design).resolved()
    return regime_model(regime, d, space=space, K=d.K_paper, T_D=d.T_D, pd_scaling=pd_scaling)


def linear_system(loop: str, regime: str, design=None, law: str = "trim", pd_scaling: str = "unit"):
    """The linear X/X_d transfer function of a case: open loop under ``law``, closed loop under ``pd_scaling``.

    The paper's open loop (``law='trim'``) is built in the physical space
    (A = A* d0, the same space as G); the others in the scaled space (the
    normalised responses of the two spaces are identical).
    """
    if loop == "open":
        m = linear_model(regime, design, space="physical" if law == "trim" else "scaled")
        return m.open_loop_law(law)
    return linear_model(regime, design, pd_scaling=pd_scaling).closed_loop()


def linear_response(loop: str, regime: str, omega, design=None, law: str = "trim",
                    pd_scaling: str = "unit") -> np.ndarray:
    """Complex X/X_d of the linear open (under ``law``) or closed loop at ``omega`` [rad/s]."""
    return freqresp(linear_system(loop, regime, design, law, pd_scaling), omega)


def linear_cutoff(loop: str, regime: str, design=None, law: str = "trim", pd_scaling: str = "unit",
                  omega_lo: float = 1e-3) -> float:
    """The linear model's first downward -3 dB crossing [rad/s] (below the pulsation resonance)."""
    m = linear_model(regime, design)
    return cutoff(linear_system(loop, regime, design, law, pd_scaling), -3.0, omega_lo, 0.5 * 2 * math.pi * m.f0)


def _db(x):
    with np.errstate(divide="ignore"):
        return 20.0 * np.log10(np.abs(x))


def describing_function_start(regime: str, omega: float, design=None, law: str = "trim",
                              n: int = 512) -> Tuple[complex, complex]:
    """Open-loop steady state by harmonic balance: complex phasors (X, X') of x(t) = Re(X e^(i w t)).

    The first harmonic T1 of the steady thrust C_v (K_MC V)|K_MC V| of the
    open-loop command (clipped at V_max, lag and pulsation ignored) balances
    M i w V1 + C_eq(|V1|) V1 with the quadratic drag's describing function
    C_eq = 8/(3 pi) C_d |V1|.  A far better start than the linear model where
    that model is poor (cruising: the secant drag at the trim is wrong by
    10 dB at high w); it only sets the initial state -- the run then settles
    on the full nonlinear dynamics.
    """
    return _HarmonicBalance(regime, design, law)(omega, n)


class _HarmonicBalance:
    """:func:`describing_function_start` for one regime and design: the model's numbers once, then per w."""

    def __init__(self, regime, design=None, law: str = "trim"):
        m = linear_model(regime, design, space="physical")
        d = design_for(regime, design).resolved()
        self.C_d = float(drag_constant(d.rho, d.diameter, d.aspect_ratio, d.drag_coefficient))
        self.M = float(d.mass)
        self.law = law
        self.A, self.k_ff, self.V_max = m.amplitude, m.feedforward_gain, m.system.physical.V_max
        self.C, self.C_v, self.K_MC, self.V_trim = m.C, m.C_v, m.K_MC, m.V_trim

    def __call__(self, omega: float, n: int = 512) -> Tuple[complex, complex]:
        C_d, M = self.C_d, self.M
        T = 2.0 * math.pi / omega
        tt = np.arange(n) * (T / n)
        V = open_loop_voltage(tt, self.A, omega, self.k_ff, self.V_max, self.law, C=self.C, C_v=self.C_v,
                              K_MC=self.K_MC, V_trim=self.V_trim)
        f = self.K_MC * V
        thrust = self.C_v * f * np.abs(f)
        T1 = 2.0 * np.mean(thrust * np.exp(-1j * omega * tt))  # thrust(t) ~ Re(T1 e^(i w t))
        v = abs(T1) / math.hypot(M * omega, self.C)  # start from the linear drag
        for _ in range(200):
            c_eq = 8.0 / (3.0 * math.pi) * C_d * v
            v_new = abs(T1) / math.hypot(M * omega, c_eq)
            if abs(v_new - v) <= 1e-12 * max(v, 1e-300):
                v = v_new
                break
            v = 0.5 * (v + v_new)
        c_eq = 8.0 / (3.0 * math.pi) * C_d * v
        V1 = T1 / (1j * omega * M + c_eq)
        return V1 / (1j * omega), V1


# --------------------------------------------------------------------------- sinusoid fit


def fit_sinusoid(t, y, omega: float, drift: bool = True, harmonics: int = 5) -> Dict[str, float]:
    """Least squares y ~ c0 + c1 (t - tm) + sum_k a_k sin(k w t) + b_k cos(k w t), k = 1..harmonics.

    Returns the fundamental's amplitude R = sqrt(a_1^2 + b_1^2) and phase phi
    (y's fundamental is R sin(w t + phi)) [rad], the offset c0, the drift c1,
    the rms of the higher harmonics and the rms residual.  Fit whole periods:
    the harmonics keep a non-sinusoidal periodic response from leaking into
    the drift term (and so into the fundamental).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    nh = max(1, int(harmonics))
    if t.size < 2 * nh + 3 or t.shape != y.shape:
        raise ValueError(f"fit_sinusoid needs at least {2 * nh + 3} samples of equal-length t and y")
    tm = 0.5 * (t[0] + t[-1])
    cols = [np.ones_like(t)]
    for k in range(1, nh + 1):
        cols += [np.sin(k * omega * t), np.cos(k * omega * t)]
    if drift:
        cols.append(t - tm)
    X = np.column_stack(cols)
    # normal equations with einsum (no threaded BLAS: bit-identical in any process; the columns are
    # near-orthogonal over whole periods, so the conditioning is benign)
    coef = np.linalg.solve(np.einsum("ki,kj->ij", X, X), np.einsum("ki,k->i", X, y))
    res = y - np.einsum("ki,i->k", X, coef)
    a, b = float(coef[1]), float(coef[2])
    higher = float(np.sqrt(0.5 * np.sum(coef[3:1 + 2 * nh] ** 2)))
    return {"amplitude": math.hypot(a, b), "phase": math.atan2(b, a), "offset": float(coef[0]),
            "drift": float(coef[-1]) if drift else 0.0, "harmonics_rms": higher,
            "rms_residual": float(np.sqrt(np.mean(res * res)))}


# --------------------------------------------------------------------------- one co-simulated case


def expected_steps(loop: str, omega: float, settings: FreqSettings) -> int:
    """Communication steps of a case (its cost, for scheduling)."""
    return settings.schedule(loop, omega)[2]


def _drop_unit(sysm, name: str):
    del sysm.units[name]
    sysm.connections = [c for c in sysm.connections if name not in (c.src_unit, c.dst_unit)]
    sysm.bindings = [b for b in sysm.bindings if b.unit != name]


def prepare_case(loop: str, regime: str, omega: float, settings: FreqSettings, design=None) -> Dict[str, Any]:
    """The model numbers a case needs before it runs: its initial state and, open loop, the command's
    constants.  reproduce and freqresp compute them where the sweep is planned and pass them with the
    task, so their workers never import python-control (whose import costs ~2 s per process); explore's
    tasks leave them out and :func:`run_case` computes them where the case runs (~5 ms of its CPU)."""
    return prepare_cases(loop, regime, [omega], settings, design)[0]


def prepare_cases(loop: str, regime: str, omegas: Sequence[float], settings: FreqSettings, design=None
                  ) -> List[Dict[str, Any]]:
    """:func:`prepare_case` for every w of ``omegas``: the linear models are built once for the regime and
    design, and only what depends on w is evaluated per case (the same numbers, bit for bit)."""
    if loop not in LOOPS:
        raise ValueError(f"loop {loop!r} must be 'open' or 'closed'")
    omegas = [float(w) for w in omegas]
    for omega in omegas:
        if not (math.isfinite(omega) and omega > 0):
            raise ValueError(f"maneuver frequency omega = {omega!r} must be > 0 rad/s")
    reg = get_regime(regime)
    base = design_for(regime, design)
    A = reg.A_star * base.diameter
    linear = settings.start == "linear" or (settings.start == "harmonic" and loop == "closed")
    if linear:
        lsys = linear_system(loop, regime, base, settings.law, settings.pd_scaling)
    elif settings.start == "harmonic":
        hb = _HarmonicBalance(regime, base, settings.law)
    const: Dict[str, Any] = {}
    if loop == "open":
        m = linear_model(regime, base, space="physical")
        const["command"] = {"amplitude": float(m.amplitude), "k_ff": float(m.feedforward_gain),
                            "V_max": float(m.system.physical.V_max), "C": float(m.C), "C_v": float(m.C_v),
                            "K_MC": float(m.K_MC), "V_trim": float(m.V_trim)}
    else:
        m = linear_model(regime, base, space="physical", pd_scaling=settings.pd_scaling)
        const["K_V_m"] = float(m.physical_pd_gain)
        if settings.pd_scaling == "force":
            const["K_force_N_m"] = float(m.force_gain)
    out = []
    for omega in omegas:
        if linear:
            G = complex(freqresp(lsys, omega)[0])
            R, phi = abs(G), math.atan2(G.imag, G.real)
            x0, v0 = A * R * math.sin(phi), A * omega * R * math.cos(phi)
        elif settings.start == "harmonic":
            X, Xd = hb(omega)
            x0, v0 = X.real, Xd.real
        else:
            x0 = v0 = 0.0
        p: Dict[str, Any] = {"x0_m": float(x0), "v0_m_s": float(v0), "amplitude_m": float(A)}
        p.update((k, dict(v) if isinstance(v, dict) else v) for k, v in const.items())
        out.append(p)
    return out


def build_case(loop: str, regime: str, omega: float, settings: FreqSettings, fmu_dir, design=None,
               prepared: Optional[Mapping[str, Any]] = None):
    """(system, manipulators, h_ns, info) of one case, ready for :class:`vrtcosim.engine.execution.Execution`.

    ``prepared``: :func:`prepare_case`'s numbers (computed here when not given).
    """
    if loop not in LOOPS:
        raise ValueError(f"loop {loop!r} must be 'open' or 'closed'")
    if not (math.isfinite(omega) and omega > 0):
        raise ValueError(f"maneuver frequency omega = {omega!r} must be > 0 rad/s")
    get_regime(regime)
    prep = dict(prepared) if prepared else prepare_case(loop, regime, omega, settings, design)
    base = design_for(regime, design)
    A, x0, v0 = float(prep["amplitude_m"]), float(prep["x0_m"]), float(prep["v0_m_s"])
    d = base.replace(x0=x0, v0=v0, law=0, use_reference=(loop == "closed"), ref_omega=float(omega),
                     ref_amplitude=A, mode=1, mean_current=0.0)
    if loop == "closed" and settings.pd_scaling == "trim":
        d = d.replace(K=float(prep["K_V_m"]))
    force = loop == "closed" and settings.pd_scaling == "force"
    if force:  # convention (C): the observer law's path with the observer off, K_F = (K/A) K_MC C_v f0
        d = d.replace(law=1, K_force=float(prep["K_force_N_m"]))
    h_ns, N, K = settings.schedule(loop, omega)
    sysm = default_system(fmu_dir, d, stop=K * h_ns / NS, step=h_ns / NS, verify=False)
    if force:
        sysm.set("controller.zero_current_estimate", True)
    sysm.name = f"{loop}_loop_{regime_name(regime)}_w{omega:.6g}"
    if not settings.ocean:
        _drop_unit(sysm, "ocean")  # calm water (the ocean in mode 1 with zero current gives exactly 0)
    man = []
    info: Dict[str, Any] = {"amplitude_m": A, "x0_m": x0, "v0_m_s": v0, "h_ns": h_ns, "N": N, "K": K}
    if loop == "open":
        _drop_unit(sysm, "controller")
        sysm.set("thruster.start_steady", settings.start != "rest")
        c = prep["command"]
        # .linear's command law, sampled at each step's midpoint and held over the step: the staircase is
        # centred on the command (no half-step delay); the step's voltage is looked up by its index
        tk = (np.arange(K + 1) + 0.5) * (h_ns / NS)
        Vk = [float(v) for v in open_loop_voltage(tk, c["amplitude"], omega, c["k_ff"], c["V_max"], settings.law,
                                                  C=c["C"], C_v=c["C_v"], K_MC=c["K_MC"], V_trim=c.get("V_trim"))]

        def command(t, _v, Vk=Vk, h=h_ns):
            return Vk[int(round(t * NS / h))]

        man.insert(0, Manipulator("thruster.voltage", command))
        info.update(command_law=settings.law, feedforward_C_kg_s=c["C"], V_trim=c.get("V_trim"),
                    V_max=float(d.V_max))
    else:
        r = d.resolved()
        info.update(K_V_m=float(r.K), T_D_s=float(r.T_D), derivative_filter_s=float(r.derivative_filter),
                    V_max=float(r.V_max), pd_scaling=settings.pd_scaling)
        if force:
            info.update(K_force_N_m=float(r.K_force))
    return sysm, man, h_ns, info


def run_case(case: Mapping[str, Any], fmu_dir=None) -> Dict[str, Any]:
    """Co-simulate one frequency-response case through the master; one result row.

    ``case``: ``loop`` ('open'/'closed'), ``regime``, ``omega`` [rad/s] and
    optionally ``settings`` (a dict of :class:`FreqSettings` fields) and
    ``prepared`` (:func:`prepare_case`'s numbers; computed here if absent).
    """
    loop, regime, omega = str(case["loop"]), case_regime(case["regime"]), float(case["omega"])
    s = FreqSettings(**dict(case.get("settings") or {})).validate()
    if fmu_dir is None and s.engine == "fmu":
        raise ValueError("run_case: give fmu_dir (the folder with the built FMUs)")
    wall0 = time.perf_counter()
    sysm, man, h_ns, info = build_case(loop, regime, omega, s, fmu_dir or ".", case.get("design"),
                                       prepared=case.get("prepared"))
    if s.engine == "physics":

        sysm = physics_system(sysm)
    record = ["vehicle.position", "thruster.voltage", "thruster.saturated"]
    ex = Execution(sysm, record=record, interval=h_ns / NS, manipulators=man, handle_sigint=False)
    try:
        res = ex.run()
    finally:
        ex.close()
    return _row(loop, regime, omega, s, info, res, time.perf_counter() - wall0)


def case_regime(regime):
    """A task's regime: its name (the paper's f0), or a mapping / Regime with its own f0 (``get_regime``)."""
    return regime if isinstance(regime, str) else get_regime(regime)


def _row(loop, regime, omega, s: FreqSettings, info, res, wall) -> Dict[str, Any]:
    t = np.asarray(res["time"], dtype=float)
    x = np.asarray(res["vehicle.position"], dtype=float)
    V = np.asarray(res["thruster.voltage"], dtype=float)
    sat = np.asarray(res["thruster.saturated"], dtype=float)
    N, K = info["N"], info["K"]
    n_fit = s.fit_periods(omega)
    M = n_fit * N
    if t.size != K + 1:
        raise RuntimeError(f"case {loop} {regime_name(regime)} w={omega}: {t.size} samples, expected {K + 1}")
    fit = fit_sinusoid(t[K - M + 1:], x[K - M + 1:], omega)
    # diagnostic: the same fit over the window half a period earlier (a periodic response gives the same)
    sh = N // 2
    fit_sh = (fit_sinusoid(t[K - M + 1 - sh:K + 1 - sh], x[K - M + 1 - sh:K + 1 - sh], omega)
              if K - M + 1 - sh >= 0 else {"amplitude": math.nan})
    A = info["amplitude_m"]
    gain = fit["amplitude"] / A
    V_max = info["V_max"]
    # the voltage recorded at t_k is the one held over [t_k, t_k+1]
    held = V[K - M:K]
    saturated = float(np.mean((np.abs(held) >= V_max * (1 - 1e-12)) | (sat[K - M:K] > 0.5)))
    # where the thruster runs: the command's fundamental, its peak, the time near f_max (f = K_MC |V|)
    vfit = fit_sinusoid(t[K - M:K], held, omega) if held.size >= 13 else {"amplitude": math.nan}
    row = {
        "loop": loop, "regime": regime_name(regime), "A_star": get_regime(regime).A_star, "omega_rad_s": omega,
        "gain_db": 20.0 * math.log10(gain) if gain > 0 else -math.inf,
        "phase_deg": math.degrees(fit["phase"]),  # (-180, 180]; negative = x lags x_d
        "amplitude_m": A, "response_amplitude_m": fit["amplitude"],
        "half_peak_to_peak_m": 0.5 * float(np.ptp(x[K - M + 1:])),
        "saturated_fraction": saturated,
        "command_amplitude_V": float(vfit["amplitude"]),
        "command_peak_V": float(np.max(np.abs(held))) if held.size else math.nan,
        "near_f_max_fraction": float(np.mean(np.abs(held) >= NEAR_F_MAX * V_max)) if held.size else math.nan,
        "h_s": info["h_ns"] / NS, "steps": int(K), "steps_per_period": int(N), "fit_periods": int(n_fit),
        "simulated_s": K * info["h_ns"] / NS,
        "shift_check_db": (20.0 * math.log10(fit["amplitude"] / fit_sh["amplitude"])
                           if fit_sh["amplitude"] > 0 else math.nan),
        "harmonics_rel": fit["harmonics_rms"] / max(fit["amplitude"], 1e-300),
        "start": s.start, "engine": s.engine,
        "wall_s": wall,
    }
    for k in ("x0_m", "v0_m_s", "command_law", "V_trim", "feedforward_C_kg_s", "K_V_m", "T_D_s", "pd_scaling",
              "K_force_N_m"):
        if k in info:
            row[k] = info[k]
    return row


# --------------------------------------------------------------------------- the sweep and its summary

#: rough cost per communication step [s] through the FMUs on one core (for the scheduler's priorities only)
STEP_COST_S = {"open": 2.0e-4, "closed": 2.6e-4}


def sweep_tasks(loop: str, grid: Sequence[float], settings: Optional[FreqSettings] = None,
                regimes: Sequence[str] = REGIME_ORDER, design=None):
    """The sweep's tasks (one co-simulation each), with their expected cost [s]; ``design``: a Design or a
    dict of its values (the default's when None)."""
    s = (settings or FreqSettings()).validate()
    sd = asdict(s)
    out = []
    for reg in regimes:
        get_regime(reg)
        for w in grid:
            w = float(w)
            params = {"loop": loop, "regime": reg if isinstance(reg, str) else asdict(get_regime(reg)),
                      "omega": w, "settings": sd,
                      "prepared": prepare_case(loop, reg, w, s, design)}
            if design_values(design):
                params["design"] = design_values(design)
            out.append(Task(fn="vrtcosim.experiments.freqresp:run_case", params=params,
                            cost=expected_steps(loop, w, s) * STEP_COST_S[loop],
                            key=f"{loop}-{regime_name(reg)}-w{w:.4g}"))
    return out


def _linear_columns(loop: str, regime: str, omega, law: str = "trim", pd_scaling: str = "unit", design=None
                    ) -> Tuple[np.ndarray, np.ndarray]:
    h = linear_response(loop, regime, omega, design, law=law, pd_scaling=pd_scaling)
    return _db(h), np.degrees(np.unwrap(np.angle(h)))


def case_name(loop: str, settings: Optional[FreqSettings] = None) -> str:
    """The files' stem: ``open_loop`` / ``closed_loop`` for the defaults, else the law or scaling appended."""
    s = settings or FreqSettings()
    if loop == "open":
        return "open_loop" if s.law == "trim" else f"open_loop_feedforward_{s.law}"
    return "closed_loop" if s.pd_scaling == "unit" else f"closed_loop_pd_{s.pd_scaling}"


#: grid points compared with the linear model: w <= BELOW_CUTOFF_FRACTION x the linear cutoff
BELOW_CUTOFF_FRACTION = 0.8


def below_linear_cutoff(w, lin_cut: float, lin_gain_lo: float) -> np.ndarray:
    """Mask of the grid points with w <= 0.8 x the linear cutoff (all if it never crosses, none if it starts low)."""
    w = np.asarray(w, dtype=float)
    if math.isfinite(lin_cut):
        return w <= BELOW_CUTOFF_FRACTION * lin_cut * (1 + 1e-12)
    return np.full(w.shape, lin_gain_lo >= -3.0)


def _regime_rows(loop: str, rows, regime: str) -> List[Dict[str, Any]]:
    name = regime_name(regime)
    return sorted((r for r in rows if r is not None and r["regime"] == name and r["loop"] == loop),
                  key=lambda r: r["omega_rad_s"])


def curves_from_rows(loop: str, rows: Sequence[Optional[Dict[str, Any]]], regimes: Sequence[str] = REGIME_ORDER,
                     settings: Optional[FreqSettings] = None, design=None) -> Dict[str, Tuple]:
    """Per regime (w, gain dB, saturated fraction, harmonic-balance dB or None, phase deg) of the co-simulated rows."""
    s = settings or FreqSettings()
    curves = {}
    for reg in regimes:
        rr = _regime_rows(loop, rows, reg)
        w = np.array([r["omega_rad_s"] for r in rr])
        hb = None
        if loop == "open" and w.size:
            A = get_regime(reg).amplitude(design_for(reg, design).diameter)
            hb = np.array([_db(abs(describing_function_start(reg, wi, design, law=s.law)[0]) / A) for wi in w])
        curves[reg] = (w, np.array([r["gain_db"] for r in rr]), np.array([r["saturated_fraction"] for r in rr]), hb,
                       np.array([r["phase_deg"] for r in rr]))
    return curves


def _at_omega(pairs, omega: float) -> float:
    """[[w, value], ...] interpolated linearly in log w at ``omega``; nan outside the grid or on a nan."""
    if not pairs or not (isinstance(omega, float) and math.isfinite(omega) and omega > 0):
        return math.nan
    w = np.array([p[0] for p in pairs], dtype=float)
    v = np.array([p[1] for p in pairs], dtype=float)
    if omega < w[0] or omega > w[-1]:
        return math.nan
    return float(np.interp(math.log(omega), np.log(w), v))


def summarize(loop: str, rows: Sequence[Optional[Dict[str, Any]]], grid: Sequence[float],
              settings: Optional[FreqSettings] = None, out=None, regimes: Sequence[str] = REGIME_ORDER,
              design=None) -> Dict[str, Any]:
    """The loop's summary (cutoffs, gains at the grid's ends, error vs the linear model) and its files.

    ``rows``: :func:`run_case` rows (None for a failed case: reported, the rest still used).
    Error below the cutoff: the largest |co-sim - linear| over w <= 0.8 x the linear cutoff; above
    it the differences are listed beside the describing-function factor 20 log10(8/(3 pi)).
    """
    s = (settings or FreqSettings()).validate()
    grid = np.asarray(grid, dtype=float)
    table: List[Dict[str, Any]] = []
    res: Dict[str, Dict[str, Any]] = {k: {} for k in (
        "cutoff_rad_s", "gain_db_low_omega", "gain_db_high_omega", "max_abs_db_error_below_cutoff",
        "db_error_above_cutoff", "linear_cutoff_rad_s", "linear_gain_db_low_omega", "linear_gain_db_high_omega",
        "max_saturated_fraction", "saturated_fraction_by_omega", "gain_db_by_omega", "cases_completed")}
    if loop == "open":
        res["harmonic_balance_max_abs_db_error"] = {}
    else:
        for k in ("command_amplitude_V_by_omega", "command_peak_V_by_omega", "near_f_max_fraction_by_omega",
                  "command_at_cutoff"):
            res[k] = {}
    curves = curves_from_rows(loop, rows, regimes, s, design)
    for reg_ in regimes:
        reg = regime_name(reg_)
        rr = _regime_rows(loop, rows, reg)
        w, g, _sat, hb, _ph = curves[reg_]
        lin_g, lin_p = (_linear_columns(loop, reg_, w, s.law, s.pd_scaling, design) if w.size
                        else (np.array([]), np.array([])))
        for i, r in enumerate(rr):
            row = {"regime": reg, "A_star": r["A_star"], "omega_rad_s": r["omega_rad_s"],
                   "gain_db": r["gain_db"], "gain_db_linear": float(lin_g[i]),
                   "error_db": r["gain_db"] - float(lin_g[i]),
                   "phase_deg": r["phase_deg"], "phase_deg_linear": float(lin_p[i])}
            if hb is not None:
                row["gain_db_harmonic_balance"] = float(hb[i])
            row.update({"saturated_fraction": r["saturated_fraction"], "h_s": r["h_s"], "steps": r["steps"],
                        "fit_periods": r["fit_periods"], "shift_check_db": r["shift_check_db"],
                        "x0_m": r.get("x0_m"), "v0_m_s": r.get("v0_m_s")})
            table.append(row)
        cut = cutoff_from_samples(w, g) if w.size >= 2 else math.nan
        lin_cut = linear_cutoff(loop, reg_, design, law=s.law, pd_scaling=s.pd_scaling, omega_lo=float(grid[0]) / 10.0)
        lin_lo = float(_db(linear_response(loop, reg_, grid[0], design, law=s.law, pd_scaling=s.pd_scaling))[0])
        below = below_linear_cutoff(w, lin_cut, lin_lo)
        res["cutoff_rad_s"][reg] = cut
        res["linear_cutoff_rad_s"][reg] = lin_cut
        res["gain_db_low_omega"][reg] = float(g[0]) if w.size and math.isclose(w[0], grid[0]) else math.nan
        res["gain_db_high_omega"][reg] = float(g[-1]) if w.size and math.isclose(w[-1], grid[-1]) else math.nan
        res["linear_gain_db_low_omega"][reg] = lin_lo
        res["linear_gain_db_high_omega"][reg] = float(_db(linear_response(loop, reg_, grid[-1], design, law=s.law,
                                                                          pd_scaling=s.pd_scaling))[0])
        res["max_abs_db_error_below_cutoff"][reg] = (float(np.max(np.abs(g[below] - lin_g[below])))
                                                     if np.any(below) else math.nan)
        res["db_error_above_cutoff"][reg] = [[float(wi), float(e)] for wi, e in zip(w[~below], (g - lin_g)[~below])]
        res["saturated_fraction_by_omega"][reg] = [[r["omega_rad_s"], r["saturated_fraction"]] for r in rr]
        res["gain_db_by_omega"][reg] = [[r["omega_rad_s"], r["gain_db"]] for r in rr]
        res["max_saturated_fraction"][reg] = float(max((r["saturated_fraction"] for r in rr), default=math.nan))
        res["cases_completed"][reg] = len(rr)
        if loop == "open":
            res["harmonic_balance_max_abs_db_error"][reg] = (float(np.max(np.abs(g - hb))) if hb is not None
                                                             else math.nan)
        else:
            cols = {"amplitude_V": "command_amplitude_V", "peak_V": "command_peak_V",
                    "near_f_max_fraction": "near_f_max_fraction"}
            at = {}
            for short, col in cols.items():
                pairs = [[r["omega_rad_s"], r.get(col, math.nan)] for r in rr]
                res[f"{col}_by_omega"][reg] = pairs
                at[short] = _at_omega(pairs, cut)
            res["command_at_cutoff"][reg] = at if all(math.isfinite(v) for v in at.values()) else None
    res["describing_function_factor_db"] = DESCRIBING_FUNCTION_DB
    res["settings"] = {
        "loop": loop,
        "grid_rad_s": [float(x) for x in grid],
        "grid": {"lo_rad_s": float(grid[0]), "hi_rad_s": float(grid[-1]), "points": int(grid.size),
                 "spacing": "logarithmic"},
        "regimes": {regime_name(r): {"A_star": get_regime(r).A_star, "f0_Hz": get_regime(r).f0,
                                     "amplitude_m": get_regime(r).amplitude(design_for(r, design).diameter)}
                    for r in regimes},
        "design": jsonable(design_values(design)),
        "run": asdict(s),
        "gain": "20 log10 of the fundamental's amplitude |x|/A (least squares over whole periods with offset and drift)",
        "cutoff": "first downward crossing of -3 dB of the co-simulated gains, linear in log w",
        "below_cutoff": (f"grid points with w <= {BELOW_CUTOFF_FRACTION} x the linear model's cutoff (all if the linear "
                         "gain never crosses -3 dB, none if it starts below); above them 'db_error_above_cutoff' "
                         "lists co-sim - linear beside 'describing_function_factor_db' = 20 log10(8/(3 pi))"),
        "saturated": "fraction of the fit window with |voltage| >= V_max (or the thruster's flag set), per frequency",
        "steps_total": int(sum(r["steps"] for r in rows if r is not None and r["loop"] == loop)),
        "h_range_s": [float(min((r["h_s"] for r in rows if r is not None), default=math.nan)),
                      float(max((r["h_s"] for r in rows if r is not None), default=math.nan))],
    }
    if loop == "open":
        m0 = linear_model(regimes[0], design, space="physical")
        res["settings"]["linear_model"] = (
            "(V_trim/A) K_MC G_VRT(s) G_sub(s), eqs. 8 (with the pulsation term) and 10, physical space "
            "(A = A* d0), secant gains at the regime's f0" if s.law == "trim" else
            "drag feed-forward [G_VRT(s)/G_VRT(0)] C/(m s + C) (ours, not the paper's), scaled space")
        res["settings"]["command"] = {
            "trim": "the paper's open loop (our reading of Sec. VI-A): V = V_trim x_d/A, V_trim = f0/K_MC0 "
                    "(the simulated thruster's K_MC), clipped at +-V_max, sampled at each step's midpoint and "
                    "held over the step",
            "thrust": "ours, feed-forward: V = sign(x'_d) sqrt(C |x'_d| / C_v) / K_MC, clipped at +-V_max (C = the "
                      "secant linear drag C_d v_trim(f0) of the regime)",
            "velocity": f"ours, feed-forward: V = k_ff x'_d (k_ff = {m0.feedforward_gain:.6g} V s/m), clipped at "
                        "+-V_max"}[s.law]
        res["settings"]["V_trim_V"] = {regime_name(r): linear_model(r, design).V_trim for r in regimes}
    else:
        d = design_for(regimes[0], design).resolved()
        res["settings"]["linear_model"] = "D(s) K_MC G_VRT G_sub in feedback, ideal PD, scaled space"
        res["settings"]["controller"] = {
            "law": ("PD (controller law 0) with filtered derivative K (1 + T_D s/(1 + T_f s))" if s.pd_scaling != "force"
                    else "force-command PD: controller law 1 with zero_current_estimate (no current compensation), "
                         "F = K_F (1 + T_D s/(1 + T_f s)) e through the inverse steady map"),
            "pd_scaling": s.pd_scaling,
            "convention": {"unit": "(A) V = K (e + T_D e')/A: K per unit of normalised error (Sec. V-B)",
                           "trim": "(B) V = V_trim K (e + T_D e')/A: the open loop's trim drive per unit error",
                           "force": "(C) F = K_F (e + T_D e'), V = sign(F) sqrt(|F|/C_v)/K_MC, K_F = (K/A) K_MC C_v f0: "
                                    "the linear loop of (A)"}[s.pd_scaling],
            "K_paper": d.K_paper,
            "K_V_m": {regime_name(r): linear_model(r, design, space="physical",
                                                   pd_scaling=s.pd_scaling).physical_pd_gain
                      for r in regimes},
            "K_force_N_m": ({regime_name(r): linear_model(r, design, space="physical", pd_scaling="force").force_gain
                             for r in regimes} if s.pd_scaling == "force" else None),
            "near_f_max": f"fraction of the fit window with |V| >= {NEAR_F_MAX:g} V_max, i.e. f >= {NEAR_F_MAX:g} f_max",
            "T_D_s": d.T_D, "derivative_filter_s": d.derivative_filter, "V_max_V": d.V_max,
            "reference": "controller's built-in x_d = A sin(w t)"}
    if out is not None:  # with the files only: a design map's summaries (explore) need no sliding models
        res["sliding"] = sliding_summary(loop, grid, s, {r: linear_model(r, design, space="physical") for r in regimes})
        d = out_dir(out)
        name = case_name(loop, s)
        files = []
        if table:
            files.append(write_rows(d / f"{name}.csv", table))
        files += _plot_loop(d, loop, curves, grid, regimes, s, design)
        res["files"] = [str(f) for f in files]
    return res


def figure_data(loop: str, curves, grid, regimes, settings: Optional[FreqSettings] = None, n_dense: int = 300,
                design=None) -> Dict[str, Dict[str, Any]]:
    """What the frequency-response figure draws, per regime: the linear curve, the co-simulated points,
    the harmonic-balance points (open loop) and the -3 dB line (plotted as is; tests check it)."""
    s = settings or FreqSettings()
    dense = np.logspace(math.log10(grid[0]), math.log10(grid[-1]), n_dense)
    out: Dict[str, Dict[str, Any]] = {}
    for reg in regimes:
        w, g, sat, hb, ph = curves[reg]
        lg, lp = _linear_columns(loop, reg, dense, s.law, s.pd_scaling, design)
        lp = lp - 360.0 * np.round(lp[0] / 360.0)
        pu = np.degrees(np.unwrap(np.radians(ph))) if len(w) else np.array([])
        if len(w):
            pu = pu - 360.0 * np.round(pu[0] / 360.0)
        out[reg] = {"linear_omega": dense, "linear_gain_db": lg, "linear_phase_deg": lp,
                    "cosim_omega": np.asarray(w), "cosim_gain_db": np.asarray(g), "cosim_phase_deg": pu,
                    "harmonic_balance_db": hb, "saturated_fraction": np.asarray(sat)}
    return out


def loop_figure(loop: str, curves, grid, regimes, settings: Optional[FreqSettings] = None, title: str = "",
                design=None):
    """The matplotlib figure of one loop (gain, phase and, closed loop, the time at V_max)."""
    s = settings or FreqSettings()
    plt = pyplot()
    data = figure_data(loop, curves, grid, regimes, s, design=design)
    nrow = 3 if loop == "closed" else 2
    fig, axs = plt.subplots(nrow, 1, figsize=(7.0, 2.6 + 1.9 * nrow), sharex=True,
                            gridspec_kw={"height_ratios": [3, 2, 1.3][:nrow]})
    for reg in regimes:
        c = REGIME_COLORS.get(regime_name(reg), "0.3")
        lab = get_regime(reg).label
        dd = data[reg]
        axs[0].semilogx(dd["linear_omega"], dd["linear_gain_db"], "-", color=c, lw=1.2,
                        label=f"{lab}: linear model, $f_0$ = {get_regime(reg).f0:.3g} Hz")
        axs[1].semilogx(dd["linear_omega"], dd["linear_phase_deg"], "-", color=c, lw=1.0)
        if dd["cosim_omega"].size:
            axs[0].semilogx(dd["cosim_omega"], dd["cosim_gain_db"], "o", color=c, ms=4.5, mfc="white", mew=1.3,
                            label=f"{lab}: co-simulation (FMUs)")
            if dd["harmonic_balance_db"] is not None:
                axs[0].semilogx(dd["cosim_omega"], dd["harmonic_balance_db"], ":", color=c, lw=1.0)
            axs[1].semilogx(dd["cosim_omega"], dd["cosim_phase_deg"], "o", color=c, ms=4.0, mfc="white", mew=1.2)
            if loop == "closed":
                axs[2].semilogx(dd["cosim_omega"], 100 * dd["saturated_fraction"], "s-", color=c, ms=3.5, lw=1.0)
    draw_sliding(axs[0], sliding_summary(loop, grid, s, {r: linear_model(r, design, space="physical") for r in regimes},
                                         curves=True), regimes, REGIME_COLORS)
    axs[0].axhline(-3.0, color="0.4", lw=0.8, ls="--", label="-3 dB")
    axs[0].set_ylabel("gain $|x|/A$ [dB]")
    axs[0].set_title(title, fontsize=10)
    if loop == "open":
        axs[0].plot([], [], ":", color="0.3", label="harmonic balance (describing function of the drag)")
    axs[0].legend(fontsize=7, loc="lower left")
    axs[1].set_ylabel("phase of $x$ vs $x_d$ [deg]")
    if loop == "closed":
        axs[2].set_ylabel("at $V_{max}$ [% of time]")
        axs[2].set_ylim(-5, 105)
    axs[-1].set_xlabel("maneuver frequency $\\omega$ [rad/s]")
    return fig


def _plot_loop(d: Path, loop: str, curves, grid, regimes, settings: Optional[FreqSettings] = None,
               design=None) -> List[Path]:
    """Figs. 12/14 (all regimes in one plot) and, for the paper's open loop, Fig. 11 (cruising alone);
    a feed-forward law or the trim PD scaling in figures of their own."""
    s = settings or FreqSettings()
    name = case_name(loop, s)
    if loop == "open":
        title = ("Open loop, V = $V_{trim}\\,x_d/A$ (cf. Figs. 11-12)" if s.law == "trim" else
                 f"Open loop, our feed-forward law '{s.law}' (not the paper's experiment)")
    else:
        title = {"unit": "Closed loop, PD K = 4 per unit error, $T_D$ = 0.75 s (cf. Fig. 14)",
                 "trim": "Closed loop (B), PD $V_{trim}$ K per unit error, $T_D$ = 0.75 s",
                 "force": "Closed loop (C), force command $K_F$ through the inverse of eq. 1, $T_D$ = 0.75 s"
                 }[s.pd_scaling]
    files = []
    sets = [(f"{name}.png", list(regimes), title)]
    cruising = [r for r in regimes if regime_name(r) == "cruising"]
    if loop == "open" and s.law == "trim" and cruising:
        sets.append(("open_loop_cruising.png", cruising,
                     "Open loop, cruising regime $A^*$ = 3, V = $V_{trim}\\,x_d/A$ (cf. Fig. 11)"))
    for fname, regs, ttl in sets:
        fig = loop_figure(loop, curves, grid, regs, s, ttl, design)
        files.append(save_figure(fig, d / fname))
    return files


def conventions_figure(d, sections: Mapping[str, Mapping[str, Any]], grid, regimes: Sequence[str] = REGIME_ORDER,
                       design=None, n_dense: int = 300) -> Path:
    """``closed_loop_conventions.png``: the closed loop under conventions (B) and (C) (one gain panel each, the
    co-simulated points beside their linear curves) and the time at V_max; Fig. 14 itself stays (A)."""
    plt = pyplot()
    labels = list(sections)
    dense = np.logspace(math.log10(grid[0]), math.log10(grid[-1]), n_dense)
    fig, axs = plt.subplots(len(labels) + 1, 1, figsize=(7.0, 2.6 + 2.4 * len(labels)), sharex=True,
                            gridspec_kw={"height_ratios": [3] * len(labels) + [1.4]})
    marks = ["s", "^", "o"]
    for i, label in enumerate(labels):
        sec = sections[label]
        scaling = sec["settings"]["run"]["pd_scaling"]
        ax = axs[i]
        for reg in regimes:
            name = regime_name(reg)
            c = REGIME_COLORS.get(name, "0.3")
            lg, _lp = _linear_columns("closed", reg, dense, "trim", scaling, design)
            ax.semilogx(dense, lg, "-", color=c, lw=1.2, label=f"{get_regime(reg).label}: linear model")
            pts = sec["gain_db_by_omega"].get(name) or []
            if pts:
                ax.semilogx([p[0] for p in pts], [p[1] for p in pts], "o", color=c, ms=4.5, mfc="white", mew=1.3,
                            label=f"{get_regime(reg).label}: co-simulation (FMUs)")
            sat = sec["saturated_fraction_by_omega"].get(name) or []
            if sat:
                axs[-1].semilogx([p[0] for p in sat], [100 * p[1] for p in sat], marks[i % 3] + "-", color=c,
                                 ms=3.5, lw=1.0, label=f"({label}) {name}")
        ax.axhline(-3.0, color="0.4", lw=0.8, ls="--")
        ax.set_ylabel("gain $|x|/A$ [dB]")
        ax.set_title({"trim": "(B) PD $V_{trim}$ K per unit error",
                      "force": "(C) force command $K_F$ through the inverse of eq. 1 (linear loop = (A)'s)",
                      "unit": "(A) PD K per unit error"}[scaling], fontsize=9)
        ax.legend(fontsize=6.5, loc="lower left")
    axs[-1].set_ylabel("at $V_{max}$ [% of time]")
    axs[-1].set_ylim(-5, 105)
    axs[-1].legend(fontsize=6, ncol=2, loc="upper left")
    axs[-1].set_xlabel("maneuver frequency $\\omega$ [rad/s]")
    fig.suptitle("Closed loop under conventions " + ", ".join(f"({k})" for k in labels) + " (Fig. 14 is (A))",
                 fontsize=10)
    return save_figure(fig, Path(d) / "closed_loop_conventions.png")


def frequency_response(loop: str, regime: str, grid: Sequence[float], design=None,
                       settings: Optional[FreqSettings] = None, fmu_dir=None) -> Dict[str, Any]:
    """One design and regime, serially: the cases of ``grid`` -> their rows -> :func:`summarize` (no files).

    ``design``: a ``vrtcosim.design.Design`` or a dict of its values; ``settings.engine='physics'`` needs no
    FMUs.  The summary has the same keys as a ``summary.json`` loop section, for
    :func:`vrtcosim.experiments.claims.evaluate` (``{"open_loop": ..., "closed_loop": ...}``).
    """
    s = (settings or FreqSettings()).validate()
    sd = asdict(s)
    rows = [run_case({"loop": loop, "regime": regime, "omega": float(w), "settings": sd,
                      "design": design_values(design)}, fmu_dir) for w in grid]
    return summarize(loop, rows, grid, s, regimes=[regime], design=design)
