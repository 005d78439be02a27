"""Sliding models of the thruster-vehicle system (Krieg & Mohseni 2010, Sec. VI-B), beside :mod:`.linear`.

Two models, solved by harmonic balance (first harmonic) at each frequency, in the physical space:

* ``'paper'`` -- the paper's: eqs. 8 and 10 with the drag's gain C the first-harmonic gain of C_d v|v| at the
  operating velocity amplitude a, C(a) = 8/(3 pi) C_d a; the thruster linearised at f0 (eq. 8).
* ``'ours'`` -- an extension: the same, and the thruster's gain C_v f0 replaced by the first-harmonic gain of
  C_v f|f| at its command amplitude, with the V_max clip.

With the amplitude-dependent gains pinned at their trim values both are eqs. 8 and 10 (``pin=True``).  Also the
trim velocities docking's "maximum-acceleration relation" admits (:func:`trim_velocity_readings`).

More: docs/internals.md, section ``vrtcosim.experiments.sliding``; the numbers: docs/reproduction.md.
"""
from __future__ import annotations

import math
from typing import Any, Dict, Mapping, Optional, Sequence

import numpy as np
from scipy.optimize import brentq, root

from vrtcosim.experiments.common import regime_name
from vrtcosim.experiments.linear import control_module, cutoff_from_samples, freqresp, g_sub

#: the two sliding models: the paper's (drag only) and ours (drag and thruster)
MODELS = ("paper", "ours")
DF = 8.0 / (3.0 * math.pi)  # first-harmonic gain of x|x| per unit amplitude


def drag_gain(a, C_d: float):
    """First-harmonic gain of C_d v|v| for v = a sin(w t): 8/(3 pi) C_d a [kg/s]."""
    return DF * C_d * np.abs(a)


def thrust_gain(F, C_v: float, f_max: float):
    """First-harmonic gain [N/Hz] of C_v f|f| for f = clip(F sin(w t), +-f_max): T1/F, T1 the fundamental's
    amplitude (8/(3 pi)) C_v F below the clip)."""
    F = np.asarray(F, dtype=float)
    out = DF * C_v * F
    big = F > f_max
    if np.any(big):
        Fb = F[big] if F.ndim else F
        c = np.sqrt(1.0 - (f_max / Fb) ** 2)  # cos(theta_c), sin(theta_c) = f_max / F
        T1 = (4.0 / math.pi) * C_v * (Fb ** 2 * (2.0 / 3.0 - c + c ** 3 / 3.0) + f_max ** 2 * c)
        if F.ndim:
            out = out.copy()
            out[big] = T1 / Fb
        else:
            out = T1 / Fb
    return out


class _Loop:
    """One regime's loop at one w: the fixed parts (G_VRT(iw), D(iw)) and H(a, F) = X/X_d."""

    def __init__(self, model, loop: str, omega: float, G: complex, D: complex):
        self.m, self.loop, self.w = model, loop, float(omega)
        sysm = model.system
        self.M, self.C_trim, self.C_v, self.K_MC, self.f0 = model.m, model.C, model.C_v, model.K_MC, model.f0
        self.C_d = float(sysm.physical.C_d)
        self.f_max = self.K_MC * float(sysm.physical.V_max)
        self.A = model.amplitude
        self.G = G  # G_VRT(iw), eq. 8
        self.D = D if loop == "closed" else None  # D(iw), eq. 16
        self.V_trim = model.V_trim

    def H(self, a: float, F: float, pin_drag: bool, pin_thrust: bool) -> complex:
        s = 1j * self.w
        C = self.C_trim if pin_drag else float(drag_gain(a, self.C_d))
        r = 1.0 if pin_thrust else float(thrust_gain(F, self.C_v, self.f_max)) / (self.C_v * self.f0)
        P = self.K_MC * self.G * r / (s * (self.M * s + C))  # voltage -> position
        if self.loop == "open":
            return (self.V_trim / self.A) * P
        L = self.D * P
        return L / (1.0 + L)

    def F_of(self, H: complex) -> float:
        """The thruster's command amplitude [Hz] (before the clip) the response H needs."""
        if self.loop == "open":
            return self.K_MC * self.V_trim
        return self.K_MC * abs(self.D) * self.A * abs(1.0 - H)


def _solve(lp: _Loop, model: str, pin: bool, guess: Optional[tuple]) -> Dict[str, Any]:
    pin_drag, pin_thrust = pin, pin or model == "paper"
    w, A = lp.w, lp.A
    F_open = lp.K_MC * lp.V_trim
    if pin_drag and pin_thrust:
        H = lp.H(0.0, F_open, True, True)
        return {"H": H, "a": w * A * abs(H), "F": lp.F_of(H), "converged": True}
    two = lp.loop == "closed" and not pin_thrust  # ours, closed loop: a and F unknown

    def resid1(la):
        a = math.exp(la)
        F = F_open if lp.loop == "open" else None
        if F is None:  # paper, closed loop: F does not act back (the thruster gain is eq. 8's)
            F = 1.0
        return math.log(w * A * abs(lp.H(a, F, pin_drag, pin_thrust))) - la

    if not two:
        if guess is not None:  # continuation: a root within a factor e^0.5 of the last frequency's
            la0 = math.log(guess[0])
            lo, hi = la0 - 0.5, la0 + 0.5
            if resid1(lo) > 0 > resid1(hi):
                la = brentq(resid1, lo, hi, xtol=1e-14)
                a = math.exp(la)
                H = lp.H(a, F_open if lp.loop == "open" else 1.0, pin_drag, pin_thrust)
                return {"H": H, "a": a, "F": lp.F_of(H), "converged": True, "solutions": 1}
        la_grid = np.linspace(math.log(1e-9), math.log(50.0), 48)
        h = np.array([resid1(x) for x in la_grid])
        idx = np.flatnonzero(np.sign(h[:-1]) != np.sign(h[1:]))
        if idx.size == 0:
            return {"H": complex("nan"), "a": math.nan, "F": math.nan, "converged": False, "solutions": 0}
        roots = [brentq(resid1, la_grid[i], la_grid[i + 1], xtol=1e-14) for i in idx]
        la = roots[0] if guess is None else min(roots, key=lambda r: abs(r - math.log(guess[0])))
        a = math.exp(la)
        H = lp.H(a, F_open if lp.loop == "open" else 1.0, pin_drag, pin_thrust)
        return {"H": H, "a": a, "F": lp.F_of(H), "converged": True, "solutions": len(roots)}

    def resid2(z):
        a, F = math.exp(min(max(z[0], -60.0), 20.0)), math.exp(min(max(z[1], -60.0), 20.0))
        H = lp.H(a, F, pin_drag, pin_thrust)
        if not math.isfinite(abs(H)):
            return [1e3, 1e3]
        return [math.log(max(w * A * abs(H), 1e-300)) - z[0], math.log(max(lp.F_of(H), 1e-300)) - z[1]]

    starts = []
    if guess is not None:
        starts.append(guess)
    H0 = lp.H(0.0, 0.0, True, True)  # the fixed-trim model's operating point
    starts.append((w * A * abs(H0), lp.F_of(H0)))
    for a0, F0 in starts:
        sol = root(resid2, [math.log(max(a0, 1e-12)), math.log(max(F0, 1e-12))], method="hybr", tol=1e-13)
        if sol.success and max(abs(x) for x in resid2(sol.x)) < 1e-9:
            a, F = math.exp(sol.x[0]), math.exp(sol.x[1])
            return {"H": lp.H(a, F, pin_drag, pin_thrust), "a": a, "F": F, "converged": True}
    return {"H": complex("nan"), "a": math.nan, "F": math.nan, "converged": False}


def sliding_response(loop: str, lm, omega: Sequence[float], model: str = "paper",
                     pin: bool = False) -> Dict[str, np.ndarray]:
    """X/X_d of a sliding model on ``omega`` [rad/s] (continued from the lowest frequency up), with the
    operating velocity amplitude ``a`` [m/s], thruster command amplitude ``F`` [Hz] and the gains they give.

    ``lm``: the regime's linear model in the physical space (``freqresp.linear_model(regime, design,
    space='physical')``); ``pin=True``: the amplitude-dependent gains held at their trim values (the fixed-trim
    model, eqs. 8, 10)."""
    if loop not in ("open", "closed"):
        raise ValueError(f"'loop' = {loop!r} must be 'open' or 'closed'")
    if model not in MODELS:
        raise ValueError(f"sliding 'model' = {model!r} must be one of {', '.join(MODELS)}")
    if lm.space != "physical":
        raise ValueError("the sliding models act on physical velocities: give the physical-space linear model")
    w = np.atleast_1d(np.asarray(omega, dtype=float))
    if w.ndim != 1 or not np.all(np.isfinite(w) & (w > 0)):
        raise ValueError("'omega' must be a list of frequencies > 0 rad/s")
    order = np.argsort(w)
    H = np.full(w.size, complex("nan"))
    a = np.full(w.size, math.nan)
    F = np.full(w.size, math.nan)
    ok = np.zeros(w.size, bool)
    G, D = freqresp(lm.G_VRT(), w), freqresp(lm.D(), w)
    guess = None
    for i in order:
        r = _solve(_Loop(lm, loop, w[i], complex(G[i]), complex(D[i])), model, pin, guess)
        H[i], a[i], F[i], ok[i] = r["H"], r["a"], r["F"], r["converged"]
        if r["converged"]:
            guess = (r["a"], r["F"])
    C_d = float(lm.system.physical.C_d)
    f_max = lm.K_MC * float(lm.system.physical.V_max)
    with np.errstate(divide="ignore", invalid="ignore"):
        return {"omega": w, "H": H, "gain_db": 20.0 * np.log10(np.abs(H)), "velocity_amplitude_m_s": a,
                "command_amplitude_Hz": F, "converged": ok,
                "drag_gain_kg_s": np.full(w.size, lm.C) if pin else drag_gain(a, C_d),
                "drag_gain_trim_kg_s": lm.C,
                "thrust_gain_ratio": (np.ones(w.size) if pin or model == "paper"
                                      else thrust_gain(F, lm.C_v, f_max) / (lm.C_v * lm.f0))}


def dense_grid(grid: Sequence[float], n: int = 160) -> np.ndarray:
    return np.logspace(math.log10(float(grid[0])), math.log10(float(grid[-1])), n)


def applies(loop: str, settings) -> bool:
    """The sliding models are built for the paper's open loop (trim drive) and convention (A)."""
    return (loop == "open" and settings.law == "trim") or (loop == "closed" and settings.pd_scaling == "unit")


def sliding_summary(loop: str, grid: Sequence[float], settings, models: Mapping[str, Any],
                    n: int = 100, curves: bool = False) -> Dict[str, Any]:
    """Per sliding model and regime: the -3 dB cutoff and the gains at the grid's ends (``curves=True``: and the
    curves on a dense grid, for the figures).

    ``models``: regime -> its physical-space linear model; {} where the models do not apply (see :func:`applies`).
    """
    if not applies(loop, settings):
        return {}
    key = (loop, tuple(float(x) for x in grid), n, tuple((str(r), repr(lm)) for r, lm in models.items()))
    if key not in _MEMO:  # the summary and the figure ask for the same curves
        if len(_MEMO) >= 8:
            _MEMO.pop(next(iter(_MEMO)))
        _MEMO[key] = _sliding_summary(loop, grid, models, n)
    full = _MEMO[key]
    if curves:
        return full
    return {k: ({kk: vv for kk, vv in v.items() if kk != "curve"} if k in MODELS else v)
            for k, v in full.items() if k != "curve_columns"}


_MEMO: Dict[tuple, Dict[str, Any]] = {}


def _sliding_summary(loop: str, grid, models: Mapping[str, Any], n: int) -> Dict[str, Any]:
    grid = np.asarray(grid, dtype=float)
    dense = np.union1d(dense_grid([grid[0] / 10.0, grid[-1]], n), grid)  # the grid's ends on the same branch
    i_lo, i_hi = int(np.searchsorted(dense, grid[0])), int(np.searchsorted(dense, grid[-1]))
    out: Dict[str, Any] = {"models": {"paper": "the paper's: the drag's first-harmonic gain 8/(3 pi) C_d a at the "
                                               "operating velocity amplitude a, the thruster at f0 (eq. 8)",
                                      "ours": "ours, an extension: the paper's, and the thruster's first-harmonic "
                                              "gain of C_v f|f| with the V_max clip at its operating amplitude"}}
    for model in MODELS:
        res: Dict[str, Dict[str, Any]] = {k: {} for k in ("cutoff_rad_s", "gain_db_low_omega", "gain_db_high_omega",
                                                          "curve", "converged_fraction", "drag_gain_kg_s",
                                                          "thrust_gain_ratio")}
        for reg, lm in models.items():
            name = regime_name(reg)
            r = sliding_response(loop, lm, dense, model)
            g = r["gain_db"]
            ok = np.isfinite(g)
            res["cutoff_rad_s"][name] = cutoff_from_samples(dense[ok], g[ok]) if ok.sum() >= 2 else math.nan
            res["gain_db_low_omega"][name] = float(g[i_lo])
            res["gain_db_high_omega"][name] = float(g[i_hi])
            res["converged_fraction"][name] = float(np.mean(r["converged"]))
            # the amplitude-dependent gains at the grid's ends, beside the trim's (what the sentences speak of)
            res["drag_gain_kg_s"][name] = {"low_omega": float(r["drag_gain_kg_s"][i_lo]),
                                           "high_omega": float(r["drag_gain_kg_s"][i_hi]),
                                           "trim": float(r["drag_gain_trim_kg_s"])}
            res["thrust_gain_ratio"][name] = {"low_omega": float(r["thrust_gain_ratio"][i_lo]),
                                              "high_omega": float(r["thrust_gain_ratio"][i_hi])}
            res["curve"][name] = [[float(x), float(y), float(v), float(f)] for x, y, v, f in
                                  zip(dense, g, r["velocity_amplitude_m_s"], r["command_amplitude_Hz"])]
        out[model] = res
    out["curve_columns"] = ["omega_rad_s", "gain_db", "velocity_amplitude_m_s", "command_amplitude_Hz"]
    out["grid_rad_s"] = [float(grid[0]), float(grid[-1])]  # the curves start a decade lower (the cutoff search)
    return out


_STYLE = {"paper": ((0, (7, 2, 1, 2, 1, 2)), "sliding (paper's: drag at the operating amplitude)"),
          "ours": ("-.", "sliding (ours: drag and thruster at their amplitudes)")}


def draw_sliding(ax, sliding: Dict[str, Any], regimes, colors) -> None:
    """The sliding curves of :func:`sliding_summary` on a gain axis (dash-dot-dot: the paper's, dash-dot: ours)."""
    if not sliding:
        return
    for model in MODELS:
        for reg in regimes:
            name = regime_name(reg)
            cur = sliding[model]["curve"].get(name)
            if not cur:
                continue
            c = np.asarray(cur)
            c = c[(c[:, 0] >= sliding["grid_rad_s"][0] * (1 - 1e-9)) & (c[:, 0] <= sliding["grid_rad_s"][1] * (1 + 1e-9))]
            ax.semilogx(c[:, 0], c[:, 1], ls=_STYLE[model][0], color=colors.get(name, "0.3"), lw=1.0, alpha=0.9)
        ax.plot([], [], ls=_STYLE[model][0], color="0.3", lw=1.0, label=_STYLE[model][1])


# --------------------------------------------------------------------------- docking's trim relation


def trim_velocity_readings(lm, omega0: float) -> Dict[str, Dict[str, Any]]:
    """The trim velocities the sentence "selecting the trim velocity according to a maximum-acceleration relation
    yields very good results" (Sec. VI-B, docking) admits, beside the velocity-drag relation the project uses in
    every regime (docs/reproduction.md, *Docking's trim relation*).  ``lm``: the regime's physical-space linear
    model; ``omega0``: the natural maneuver frequency (eq. 12 in its consistent form)."""
    sysm = lm.system
    P = sysm.physical
    A, d0 = lm.amplitude, float(P.diameter)
    a_max = float(P.T_max) / lm.m  # Sec. V-A: the thruster's maximum acceleration of the vehicle at rest
    return {
        "velocity_drag": {"v_m_s": sysm.v_trim, "relation": "velocity-drag: the terminal velocity at the trim "
                          "thrust C_v f0^2 (the project's, every regime)"},
        "peak_velocity_at_max_acceleration": {"v_m_s": math.sqrt(a_max * A), "relation": "the peak velocity of "
                                              "the regime's maneuver whose peak acceleration A w^2 is a_max"},
        "peak_velocity_at_omega0": {"v_m_s": A * omega0, "relation": "the peak velocity A w0 of the regime's "
                                    "maneuver at the natural maneuver frequency (Sec. V-A's criterion)"},
        "unit_scale_peak_velocity_at_omega0": {"v_m_s": d0 * omega0, "relation": "the peak velocity d0 w0 of the "
                                               "A* = 1 maneuver whose peak acceleration defines w0"},
        "drag_deceleration_at_max_acceleration": {"v_m_s": math.sqrt(float(P.T_max) / float(P.C_d)),
                                                  "relation": "the velocity at which the drag decelerates the "
                                                  "vehicle at a_max, sqrt(T_max/C_d)"},
    }


def trim_models(lm, v_trim: float):
    """(open loop under the trim drive, closed loop (A)) of eqs. 8, 10, 16 with the drag linearised at
    ``v_trim`` (C = C_d v_trim) and everything else as ``lm`` (f0, the drive V_trim, the PD)."""
    ct = control_module()
    plant = lm.K_MC * lm.G_VRT() * g_sub(lm.m, float(lm.system.physical.C_d) * float(v_trim))
    return (lm.V_trim / lm.amplitude) * plant, ct.feedback(lm.D() * plant, 1)


__all__ = ["MODELS", "drag_gain", "thrust_gain", "sliding_response", "sliding_summary", "draw_sliding", "applies",
           "trim_velocity_readings", "trim_models"]
