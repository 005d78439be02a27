"""Vortex-ring thruster (VRT) pair (Krieg & Mohseni 2010, Sec. II-IV) -- pure numpy/math.

f_cmd = K_MC min(|V|, V_max); Tss = C_v f^2, C_v = rho pi^3/16 L^2 D^2 (eq. 1); lag in normalized
time t* = t f, solved exactly for a held voltage (eqs. 2-3; a falling lag on its own pulsation
frequency, a Riccati closed form); pulsation with phase 2 pi * integral of f dt (eqs. 4-5; default
the slug waveform, non-negative, peak/mean eta); the step's exact impulse (closed form where the
lag allows it, else Gauss-Legendre on kink-aligned panels).  V > 0 drives the unit pushing +x,
V < 0 the one pushing -x; outputs are net values along +x.  Derivations: fmus/thruster/README.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Dict, Tuple

import numpy as np

from ..common.formulas import slug_cv

SLUG = 0
PAPER = 1
WAVEFORMS = {SLUG: "slug", PAPER: "paper eq. 5"}

_GL_X, _GL_W = np.polynomial.legendre.leggauss(10)
_TWO_PI = 2.0 * math.pi


# --------------------------------------------------------------------- basics


def command(voltage: float, K_MC: float, V_max: float) -> Tuple[float, int, bool]:
    """(f_cmd >= 0 [Hz], direction -1/0/+1, saturated) for a motor-controller voltage."""
    v = float(voltage)
    if not math.isfinite(v):
        raise ValueError(f"input 'voltage' is {voltage!r} (must be a finite number)")
    a = abs(v)
    sat = a >= V_max  # at the limit: a controller that clips its command to V_max is saturated there
    f = K_MC * min(a, V_max)
    return f, (1 if v > 0 else (-1 if v < 0 else 0)), sat


def slug_waveform(phase, eta: float):
    """Slug-model pulsation shape w(phi): mean 1, peak eta, >= 0.  ``phase`` in rad."""
    return _slug_w_cycles(np.asarray(phase, dtype=float) / _TWO_PI, eta)


def _slug_w_cycles(x, eta: float):
    """w as a function of the phase in cycles (x = phi/2pi)."""
    x = np.mod(x, 1.0)
    r = 2.0 / eta
    return np.where(x < r, eta * np.sin(np.pi * np.minimum(x, r) / r) ** 2, 0.0)


def waveform(phase, eta: float, kind: int = SLUG):
    """The pulsation term per unit thrust for ``kind``: slug -> w(phi) (T = Tbar w);
    paper -> eta sin(phi) (T = Tbar + Tss eta sin phi, eq. 5)."""
    if kind == SLUG:
        return slug_waveform(phase, eta)
    if kind == PAPER:
        return eta * np.sin(np.asarray(phase, dtype=float))
    raise ValueError(f"'waveform' = {kind!r} must be 0 (slug) or 1 (paper eq. 5)")


def instantaneous_thrust(mean, steady, phase, eta: float, kind: int = SLUG, pulsation: bool = True):
    """Thrust of ONE thruster (>= 0 for slug): mean Tbar, steady Tss = C_v f^2, phase [rad]."""
    mean = np.asarray(mean, dtype=float)
    if not pulsation:
        return mean + 0.0 * np.asarray(phase, dtype=float)
    if kind == SLUG:
        return mean * slug_waveform(phase, eta)
    return mean + np.asarray(steady, dtype=float) * waveform(phase, eta, PAPER)


def _thrust1(mean: float, steady: float, x: float, eta: float, kind: int, pulsation: bool) -> float:
    """:func:`instantaneous_thrust` for scalars, the phase ``x`` in cycles, with `math`."""
    if not pulsation:
        return mean
    if kind == SLUG:
        x = (_TWO_PI * x) / _TWO_PI % 1.0  # as slug_waveform(2 pi x): the same rounding
        r = 2.0 / eta
        if x < r:
            s = math.sin(math.pi * x / r)
            return mean * (eta * (s * s))
        return mean * 0.0
    return mean + steady * (eta * math.sin(_TWO_PI * x))


# --------------------------------------------- one thruster, constant command
def advance(T0: float, f: float, t, C_v: float, tau: float):
    """Exact state of ONE thruster after a time t (scalar or array) at constant f.

    Returns (Tbar(t), phase advance in cycles).  T0 >= 0 is the mean thrust at t = 0.
    """
    t = np.asarray(t, dtype=float)
    Tss = C_v * f * f
    if T0 <= Tss:  # rising or steady: linear lag at the command frequency
        if f <= 0.0:
            return np.zeros_like(t), np.zeros_like(t)
        return Tss + (T0 - Tss) * np.exp(-f * t / tau), f * t
    y0 = math.sqrt(T0 / C_v)
    if f > 0.0:  # falling towards Tss on the thruster's own pulsation frequency
        q0 = (y0 - f) / (y0 + f)
        e = np.exp(-f * t / tau)
        fac = (1.0 - q0) / (1.0 - q0 * e)
        return Tss + (T0 - Tss) * e * fac * fac, f * t
    a = y0 * t / (2.0 * tau)  # stopped: y = y0/(1 + a), phase clock = integral of y
    return T0 / ((1.0 + a) * (1.0 + a)), 2.0 * tau * np.log1p(a)


def mean_impulse(T0: float, f: float, h: float, C_v: float, tau: float) -> float:
    """Exact integral of Tbar over [0, h] (analytic)."""
    Tss = C_v * f * f
    if T0 <= Tss:
        if f <= 0.0:
            return 0.0
        return Tss * h + (T0 - Tss) * (tau / f) * (-math.expm1(-f * h / tau))
    y0 = math.sqrt(T0 / C_v)
    if f > 0.0:
        q0 = (y0 - f) / (y0 + f)
        e = math.exp(-f * h / tau)
        return Tss * h + (T0 - Tss) * (tau / f) * (-math.expm1(-f * h / tau)) * (1.0 - q0) / (1.0 - q0 * e)
    return T0 * h / (1.0 + y0 * h / (2.0 * tau))


def _lag_time(u, T0: float, f: float, C_v: float, tau: float):
    """Time at which the lag's normalized clock (integral of f_rate dt) reaches u."""
    u = np.asarray(u, dtype=float)
    Tss = C_v * f * f
    if T0 <= Tss:
        return u / f
    y0 = math.sqrt(T0 / C_v)
    if f <= 0.0:
        return (2.0 * tau / y0) * np.expm1(u / (2.0 * tau))
    if y0 <= f:  # T0 an ulp or two above Tss (a falling lag settles there): f_rate = f
        return u / f
    # t(u) = (2 tau/f) [asinh(b v) - asinh(b)], v = e^(u/2tau), b = f/sqrt(y0^2 - f^2),
    # written without cancellation for v -> 1
    b = f / math.sqrt((y0 - f) * (y0 + f))
    v = np.exp(u / (2.0 * tau))
    z = b * np.expm1(u / tau) / (v * math.sqrt(1.0 + b * b) + np.sqrt(1.0 + b * b * v * v))
    return (2.0 * tau / f) * np.arcsinh(z)


def _clock_time(c, T0: float, f: float, tau: float, C_v: float):
    """Time at which the phase clock has advanced by c cycles."""
    c = np.asarray(c, dtype=float)
    if f > 0.0:
        return c / f
    y0 = math.sqrt(T0 / C_v)
    return (2.0 * tau / y0) * np.expm1(c / (2.0 * tau))


def slug_impulse(T0: float, x0: float, f: float, h: float, C_v: float, tau: float, eta: float) -> float:
    """Integral over [0, h] of Tbar(t) w(x0 + clock(t)) for ONE thruster, slug waveform.

    x0: phase at t = 0 in cycles.  Composite Gauss-Legendre on kink-aligned panels
    (see module docstring), whole periodic cycles exactly.  A step that advances the
    phase by less than one cycle (the usual communication step) takes the scalar
    :func:`_slug_impulse_short`, a longer one the array code :func:`_slug_impulse_arrays`
    (the same panels and rule, so the two agree to round-off).
    """
    if h <= 0.0 or (T0 <= 0.0 and f <= 0.0):
        return 0.0
    out = _slug_impulse_closed(T0, x0, f, h, C_v, tau, eta)
    if out is not None:
        return out
    out = _slug_impulse_short(T0, x0, f, h, C_v, tau, eta)
    if out is None:
        with np.errstate(all="ignore"):  # (the model is NUMPY_FREE: it quiets numpy itself)
            out = _slug_impulse_arrays(T0, x0, f, h, C_v, tau, eta)
    return out


def _slug_impulse_arrays(T0: float, x0: float, f: float, h: float, C_v: float, tau: float, eta: float) -> float:
    """:func:`slug_impulse` with numpy arrays, for a step of any length."""
    Tss = C_v * f * f
    if h <= 0.0 or (T0 <= 0.0 and f <= 0.0):
        return 0.0
    _, c_h = advance(T0, f, h, C_v, tau)
    c_h = float(c_h)
    total = 0.0
    # --- periodic tail: once |Tbar - Tss| < e^-40 of its start (falling from far above: more)
    if f > 0.0:
        if T0 == Tss:
            u_cut = 0.0
        elif T0 < Tss:
            u_cut = 40.0 * tau
        else:
            u_cut = tau * (40.0 + math.log(max(1.0, math.sqrt(T0 / C_v) / f)))
        t_cut = float(_lag_time(u_cut, T0, f, C_v, tau))
        if t_cut < h:
            xa = math.ceil(x0 + f * t_cut)  # first cycle start after the transient
            n = math.floor(x0 + c_h - xa)
            if n >= 1:
                total += n * Tss / f
                # quadrature on [0, t(xa)] and [t(xa + n), h]
                ta = (xa - x0) / f
                tb = (xa + n - x0) / f
                total += _slug_quad(T0, x0, f, 0.0, min(ta, h), C_v, tau, eta)
                total += _slug_quad(T0, x0, f, min(tb, h), h, C_v, tau, eta)
                return total
    return total + _slug_quad(T0, x0, f, 0.0, h, C_v, tau, eta)


def _slug_quad(T0, x0, f, ta, tb, C_v, tau, eta) -> float:
    """Gauss-Legendre over [ta, tb] on panels aligned to kinks and the lag grid."""
    if tb <= ta:
        return 0.0
    r = 2.0 / eta
    m = max(2, math.ceil(4.0 * r))  # panels per expulsion (each <= 1/4 cycle, >= 2)
    _, ca = advance(T0, f, ta, C_v, tau)
    _, cb = advance(T0, f, tb, C_v, tau)
    xa, xb = x0 + float(ca), x0 + float(cb)
    # phase breakpoints (cycles): expulsion k .. k + r split into m panels, rest of cycle is w = 0
    k0, k1 = math.floor(xa), math.floor(xb)
    ks = np.arange(k0, k1 + 1, dtype=float)
    pts = (ks[:, None] + (r / m) * np.arange(m + 1)[None, :]).ravel()
    if r < 1.0:
        pts = np.concatenate([pts, ks + 1.0])
    pts = pts[(pts > xa) & (pts < xb)]
    tp = _clock_time(pts - x0, T0, f, tau, C_v)
    # lag breakpoints: every tau/2 of the lag's normalized time while the transient matters
    Tss = C_v * f * f
    if T0 != Tss:
        ua = _lag_u(T0, f, ta, C_v, tau)
        ub = _lag_u(T0, f, tb, C_v, tau)
        if f > 0.0:  # beyond this Tbar = Tss to round-off: no lag grid needed (and no overflow)
            ub = min(ub, tau * (60.0 + math.log(max(1.0, math.sqrt(max(T0, 0.0) / C_v) / f))))
        j = np.arange(math.floor(ua / (0.5 * tau)) + 1, math.floor(ub / (0.5 * tau)) + 1)
        if j.size:
            tl = _lag_time(j * (0.5 * tau), T0, f, C_v, tau)
            tp = np.concatenate([tp, tl])
    tp = tp[(tp > ta) & (tp < tb)]
    if tp.size:
        edges = np.unique(np.concatenate([[ta], tp, [tb]]))
        a, b = edges[:-1], edges[1:]
    else:
        a, b = np.array([ta]), np.array([tb])
    half = 0.5 * (b - a)
    nodes = (0.5 * (a + b))[:, None] + half[:, None] * _GL_X[None, :]
    Tb, c = advance(T0, f, nodes, C_v, tau)
    w = _slug_w_cycles(x0 + c, eta)
    return float(np.sum(half * ((Tb * w) @ _GL_W)))


def _lag_u(T0, f, t, C_v, tau) -> float:
    """The lag's normalized clock after time t (integral of f_rate dt)."""
    Tss = C_v * f * f
    if T0 <= Tss:
        return f * t
    y0 = math.sqrt(T0 / C_v)
    if f <= 0.0:
        return 2.0 * tau * math.log1p(y0 * t / (2.0 * tau))
    q0 = (y0 - f) / (y0 + f)
    q = q0 * math.exp(-f * t / tau)
    return f * t + 2.0 * tau * (math.log1p(-q) - math.log1p(-q0))


# ------------------------------------------- scalar fast path (short steps)
# A communication step usually covers a small part of one pulsation cycle (1 ms at
# 20 Hz: 1/50), so the panels of _slug_quad are one or two.  The functions below
# are the same algorithm -- the same panel edges (kinks, lag grid), the same
# 10-node Gauss-Legendre rule, the same closed forms -- written for scalars with
# `math` instead of numpy arrays (whose set-up costs dominate such a step).  They
# agree with the array path to round-off; slug_impulse uses them whenever the
# step advances the phase by less than one cycle (so the periodic-tail shortcut
# of slug_impulse cannot apply) and falls back to the array path otherwise.
_GL10 = tuple(zip(_GL_X.tolist(), _GL_W.tolist()))
_SHORT_CYCLES = 1.0  # the fast path takes steps whose phase advance is below this many cycles


def _advance1(T0: float, f: float, t: float, C_v: float, tau: float) -> Tuple[float, float]:
    """:func:`advance` for a scalar t, with `math` (same formulas)."""
    Tss = C_v * f * f
    if T0 <= Tss:
        if f <= 0.0:
            return 0.0, 0.0
        return Tss + (T0 - Tss) * math.exp(-f * t / tau), f * t
    y0 = math.sqrt(T0 / C_v)
    if f > 0.0:
        q0 = (y0 - f) / (y0 + f)
        e = math.exp(-f * t / tau)
        fac = (1.0 - q0) / (1.0 - q0 * e)
        return Tss + (T0 - Tss) * e * fac * fac, f * t
    a = y0 * t / (2.0 * tau)
    return T0 / ((1.0 + a) * (1.0 + a)), 2.0 * tau * math.log1p(a)


def _lag_time1(u: float, T0: float, f: float, C_v: float, tau: float) -> float:
    """:func:`_lag_time` for a scalar u."""
    Tss = C_v * f * f
    if T0 <= Tss:
        return u / f
    y0 = math.sqrt(T0 / C_v)
    if f <= 0.0:
        return (2.0 * tau / y0) * math.expm1(u / (2.0 * tau))
    if y0 <= f:
        return u / f
    b = f / math.sqrt((y0 - f) * (y0 + f))
    v = math.exp(u / (2.0 * tau))
    z = b * math.expm1(u / tau) / (v * math.sqrt(1.0 + b * b) + math.sqrt(1.0 + b * b * v * v))
    return (2.0 * tau / f) * math.asinh(z)


_CLOSED_CYCLES = 8.0  # the closed form below takes steps that advance the phase by fewer cycles


_GL_SHORT = {n: tuple(zip(*(a.tolist() for a in np.polynomial.legendre.leggauss(n)))) for n in (4, 5, 6)}


def _gl_rule(z: float):
    """Gauss-Legendre nodes for a panel on which the integrand (exponential type omega, |f^(m)|
    <= 2 (|c0| + |c1|) omega^m) has z = omega L: the n-point error <= (n!)^4/((2n+1)(2n)!^3)
    z^(2n) of that bound times L is < 1e-20 with n = 4 (z <= 0.05), 5 (<= 0.15), 6 (<= 0.3),
    and with 10 nodes up to z = pi (5e-21)."""
    if z <= 0.05:
        return _GL_SHORT[4]
    if z <= 0.15:
        return _GL_SHORT[5]
    if z <= 0.3:
        return _GL_SHORT[6]
    return _GL10


def _closed_form(c0, c1, k, x0, rate, S, r, eta):
    """Integral over [0, S] of (c0 + c1 e^(-k s)) w(x0 + rate s), slug waveform, in closed form.

    During expulsion j, w = eta sin^2(pi (x - j)/r) = eta (1 - cos th)/2 with th = b s + g_j,
    b = 2 pi rate/r: integrals of exponentials times cosines, summed over the expulsions in
    [0, S].  A short piece (z = (b + k) L <= 0.3) and a piece where those cancel (below 1/20 of
    the terms' sizes: near an expulsion's start or end, early in a rise from rest) take
    Gauss-Legendre instead (:func:`_gl_piece`).
    """
    b = _TWO_PI * rate / r
    kb2 = k * k + b * b
    rkb = 1.0 / math.sqrt(kb2)
    sin, cos, exp = math.sin, math.cos, math.exp
    total = 0.0
    for j in range(math.floor(x0), math.floor(x0 + rate * S) + 1):
        sa = (j - x0) / rate
        sb = (j + r - x0) / rate
        if sa < 0.0:
            sa = 0.0
        if sb > S:
            sb = S
        if not sb > sa:
            continue
        g = _TWO_PI * (x0 - j) / r
        L = sb - sa
        z = (b + k) * L
        if z <= 0.3:  # a short piece: 4-6 Gauss-Legendre nodes are exact to < 1e-20, and cheaper
            total += _gl_piece(c0, c1, k, b, g, sa, sb, z)
            continue
        tha = b * sa + g
        # sin/cos at both ends from the start and the half-width (no difference of nearby sines)
        s_a, c_a = sin(tha), cos(tha)
        sh, ch = sin(0.5 * b * L), cos(0.5 * b * L)
        sd, cd1 = 2.0 * sh * ch, -2.0 * sh * sh  # sin(th_b - th_a), cos(th_b - th_a) - 1
        dsin = s_a * cd1 + c_a * sd  # sin th_b - sin th_a
        # c0 * integral of (1 - cos th) = c0 (L - (sin thb - sin tha)/b)
        part = c0 * (L - dsin / b)
        mag = abs(c0) * L
        if c1 != 0.0:
            s_b, c_b = s_a + dsin, c_a + (c_a * cd1 - s_a * sd)
            ea = exp(-k * sa)
            em = math.expm1(-k * L)
            eb = ea * (1.0 + em)
            E = -ea * em / k
            C = (eb * (b * s_b - k * c_b) - ea * (b * s_a - k * c_a)) / kb2
            part += c1 * (E - C)
            mag += abs(c1) * (E + (ea + eb) * rkb)  # the size of the terms that may cancel
        if abs(part) < 0.05 * mag:  # cancellation: quadrature on this smooth piece instead
            part = _gl_piece(c0, c1, k, b, g, sa, sb, z)
        total += part
    return 0.5 * eta * total


def _gl_piece(c0, c1, k, b, g, sa, sb, z):
    """Integral over [sa, sb] of (c0 + c1 e^(-k s)) (1 - cos(b s + g)) by Gauss-Legendre, on
    ceil(z/pi) equal panels (z = (b + k)(sb - sa)), each with :func:`_gl_rule`'s nodes."""
    n = max(1, math.ceil(z / math.pi))
    rule = _gl_rule(z / n)
    sin, exp = math.sin, math.exp
    w = (sb - sa) / n
    total = 0.0
    for i in range(n):
        a = sa + i * w
        half, mid = 0.5 * w, a + 0.5 * w
        acc = 0.0
        for X, W in rule:
            t = mid + half * X
            sn = sin(0.5 * (b * t + g))
            acc += (c0 + c1 * exp(-k * t)) * (2.0 * (sn * sn)) * W
        total += half * acc
    return total


def _falling(T0, x0, f, h, C_v, tau, eta):
    """:func:`slug_impulse` for a falling lag at f > 0 on the expulsion panels of :func:`_slug_quad`
    (each expulsion in >= 2 panels; the ingestion, where w = 0, skipped), Gauss-Legendre with 6
    nodes where the panel is short against both the waveform (z <= 0.3, see :func:`_gl_rule`) and
    the Riccati factor's pole (L/d <= 0.05: (L/4d)^12 < 2e-23), else 10; None when the step needs
    the lag grid (more than tau/2 of the lag's normalized time)."""
    if not _lag_u(T0, f, h, C_v, tau) < 0.5 * tau:
        return None
    Tss = C_v * f * f
    D = T0 - Tss
    y0 = math.sqrt(T0 / C_v)
    q0 = (y0 - f) / (y0 + f)
    r = 2.0 / eta
    m = max(2, math.ceil(4.0 * r))
    dr = r / m
    pr = math.pi / r
    kk = f / tau
    sin, exp = math.sin, math.exp
    # nodes: the waveform and e^(-kt) are entire, the Riccati factor has its nearest pole at a
    # distance d = |ln q0|/k before t = 0; the n-point error then goes as (L/(4d))^(2n)
    b2 = _TWO_PI * f / r
    inv_d = kk / -math.log(q0) if 0.0 < q0 < 1.0 else math.inf
    total = 0.0
    for j in range(math.floor(x0), math.floor(x0 + f * h) + 1):
        for i in range(m):
            ta = (j + dr * i - x0) / f
            tb = (j + dr * (i + 1) - x0) / f
            if ta < 0.0:
                ta = 0.0
            if tb > h:
                tb = h
            if not tb > ta:
                continue
            half, mid = 0.5 * (tb - ta), 0.5 * (ta + tb)
            L = tb - ta
            rule = _GL_SHORT[6] if (b2 + kk) * L <= 0.3 and L * inv_d <= 0.05 else _GL10
            acc = 0.0
            for X, W in rule:
                t = mid + half * X
                e = exp(-kk * t)
                fac = (1.0 - q0) / (1.0 - q0 * e)
                sn = sin(pr * (x0 + f * t - j))
                acc += (Tss + D * e * fac * fac) * (sn * sn) * W
            total += half * acc
    return eta * total


def _slug_impulse_closed(T0, x0, f, h, C_v, tau, eta):
    """:func:`slug_impulse` in closed form where the lag allows it (a falling lag at f > 0: quadrature).

    Rising or steady (T0 <= Tss, f > 0): Tbar = Tss + (T0 - Tss) e^(-f t/tau), phase x0 + f t.
    Stopped (f = 0): with s = log(1 + y0 t/(2 tau)), Tbar dt = (2 tau T0/y0) e^(-s) ds and the
    phase is x0 + 2 tau s: the same form in s.
    """
    r = 2.0 / eta
    Tss = C_v * f * f
    if f > 0.0:
        if not f * h < _CLOSED_CYCLES:
            return None
        if T0 > Tss:
            return _falling(T0, x0, f, h, C_v, tau, eta)
        return _closed_form(Tss, T0 - Tss, f / tau, x0, f, h, r, eta)
    y0 = math.sqrt(T0 / C_v)
    S = math.log1p(y0 * h / (2.0 * tau))
    if not 2.0 * tau * S < _CLOSED_CYCLES:
        return None
    return _closed_form(0.0, 2.0 * tau * T0 / y0, 1.0, x0, 2.0 * tau, S, r, eta)


def _slug_impulse_short(T0, x0, f, h, C_v, tau, eta):
    """:func:`slug_impulse` over [0, h] for a step shorter than one cycle of the phase
    clock, scalar code; None when the step is longer (the caller takes the array path).
    Precondition: not (T0 <= 0 and f <= 0)."""
    Tss = C_v * f * f
    rising = T0 <= Tss
    y0 = 0.0 if rising else math.sqrt(T0 / C_v)
    if rising or f > 0.0:
        c_h = f * h
    else:
        c_h = 2.0 * tau * math.log1p(y0 * h / (2.0 * tau))
    if not c_h < _SHORT_CYCLES:
        return None
    r = 2.0 / eta
    m = max(2, math.ceil(4.0 * r))
    # ---- panel edges: as _slug_quad over [0, h] (phase clock 0 at t = 0)
    xb = x0 + c_h
    dr = r / m
    tp = []
    for k in range(math.floor(x0), math.floor(xb) + 1):
        for j in range(m + 1):
            pt = k + dr * j
            if x0 < pt < xb:
                tp.append(pt - x0)
        if r < 1.0:
            pt = k + 1.0
            if x0 < pt < xb:
                tp.append(pt - x0)
    if tp:
        if f > 0.0:
            tp = [c / f for c in tp]
        else:
            s = 2.0 * tau / y0
            tp = [s * math.expm1(c / (2.0 * tau)) for c in tp]
    if T0 != Tss:  # lag grid every tau/2 of the lag's normalized clock (0 at t = 0)
        ub = _lag_u(T0, f, h, C_v, tau)
        if f > 0.0:
            ub = min(ub, tau * (60.0 + math.log(max(1.0, math.sqrt(max(T0, 0.0) / C_v) / f))))
        for j in range(1, math.floor(ub / (0.5 * tau)) + 1):
            tp.append(_lag_time1(j * (0.5 * tau), T0, f, C_v, tau))
    tp = [t for t in tp if 0.0 < t < h]
    if tp:
        edges = sorted(set(tp))
        edges.insert(0, 0.0)
        edges.append(h)
    else:
        edges = (0.0, h)
    # ---- 10-node Gauss-Legendre on each panel; nodes in the ingestion (w = 0) skipped
    pi, sin, exp = math.pi, math.sin, math.exp
    total = 0.0
    ta = edges[0]
    if rising:  # Tbar = Tss + D exp(-f t/tau), phase x0 + f t
        D = T0 - Tss
        for tb in edges[1:]:
            half = 0.5 * (tb - ta)
            mid = 0.5 * (ta + tb)
            acc = 0.0
            for X, W in _GL10:
                t = mid + half * X
                x = (x0 + f * t) % 1.0
                if x < r:
                    sn = sin(pi * x / r)
                    acc += (Tss + D * exp(-f * t / tau)) * (eta * (sn * sn)) * W
            total += half * acc
            ta = tb
    elif f > 0.0:  # falling towards Tss (Riccati closed form), phase x0 + f t
        D = T0 - Tss
        q0 = (y0 - f) / (y0 + f)
        for tb in edges[1:]:
            half = 0.5 * (tb - ta)
            mid = 0.5 * (ta + tb)
            acc = 0.0
            for X, W in _GL10:
                t = mid + half * X
                x = (x0 + f * t) % 1.0
                if x < r:
                    e = exp(-f * t / tau)
                    fac = (1.0 - q0) / (1.0 - q0 * e)
                    sn = sin(pi * x / r)
                    acc += (Tss + D * e * fac * fac) * (eta * (sn * sn)) * W
            total += half * acc
            ta = tb
    else:  # stopped: Tbar = T0/(1 + a)^2, phase x0 + 2 tau log(1 + a), a = y0 t/(2 tau)
        tau2 = 2.0 * tau
        log1p = math.log1p
        for tb in edges[1:]:
            half = 0.5 * (tb - ta)
            mid = 0.5 * (ta + tb)
            acc = 0.0
            for X, W in _GL10:
                a = y0 * (mid + half * X) / tau2
                x = (x0 + tau2 * log1p(a)) % 1.0
                if x < r:
                    sn = sin(pi * x / r)
                    acc += (T0 / ((1.0 + a) * (1.0 + a))) * (eta * (sn * sn)) * W
            total += half * acc
            ta = tb
    return total


def impulse(T0, x0, f, h, C_v, tau, eta, kind=SLUG, pulsation=True) -> float:
    """Exact integral of ONE thruster's instantaneous thrust over a step [0, h]."""
    if not pulsation:
        return mean_impulse(T0, f, h, C_v, tau)
    if kind == SLUG:
        return slug_impulse(T0, x0, f, h, C_v, tau, eta)
    out = mean_impulse(T0, f, h, C_v, tau)
    if f > 0.0:  # the phase runs at f: integral of eta Tss sin(2 pi (x0 + f t))
        Tss = C_v * f * f
        out += eta * Tss / (_TWO_PI * f) * (math.cos(_TWO_PI * x0) - math.cos(_TWO_PI * (x0 + f * h)))
    return out


def _slug_unit_step(T0, x0, f, h, C_v, tau, eta):
    """(impulse, Tbar(h), phase advance) of ONE thruster with the slug waveform over a step:
    :func:`slug_impulse` and :func:`_advance1` in one pass (the same formulas, each computed once).
    Precondition: not (T0 <= 0 and f <= 0)."""
    Tss = C_v * f * f
    r = 2.0 / eta
    I = None
    if f > 0.0:
        c = f * h
        if T0 <= Tss:
            if c < _CLOSED_CYCLES:
                I = _closed_form(Tss, T0 - Tss, f / tau, x0, f, h, r, eta)
            Tb = Tss + (T0 - Tss) * math.exp(-f * h / tau)
        else:
            if c < _CLOSED_CYCLES:
                I = _falling(T0, x0, f, h, C_v, tau, eta)
            y0 = math.sqrt(T0 / C_v)
            q0 = (y0 - f) / (y0 + f)
            e = math.exp(-f * h / tau)
            fac = (1.0 - q0) / (1.0 - q0 * e)
            Tb = Tss + (T0 - Tss) * e * fac * fac
    else:  # stopped
        y0 = math.sqrt(T0 / C_v)
        a = y0 * h / (2.0 * tau)
        S = math.log1p(a)
        c = 2.0 * tau * S
        if c < _CLOSED_CYCLES:
            I = _closed_form(0.0, 2.0 * tau * T0 / y0, 1.0, x0, 2.0 * tau, S, r, eta)
        Tb = T0 / ((1.0 + a) * (1.0 + a))
    if I is None:
        I = slug_impulse(T0, x0, f, h, C_v, tau, eta)
    return I, Tb, c


# ------------------------------------------------------------ the unit's model
@dataclass
class ThrusterParams:
    rho: float = 1000.0  # kg/m3
    nozzle_diameter: float = 0.015  # m, D
    stroke_ratio: float = 5.0  # 1, L/D (paper: about 5, below pinch-off)
    tau_star: float = 0.38  # 1, normalized lag time constant (Fig. 8-9)
    eta: float = 4.0  # 1, peak/mean (slug) or amplitude/mean (eq. 5)
    K_MC: float = 4.0  # Hz/V, motor-controller gain
    V_max: float = 6.0  # V, saturation of |voltage|
    pulsation: bool = True
    waveform: int = SLUG
    start_steady: bool = False  # start at the steady state of the initial voltage

    @classmethod
    def from_dict(cls, d: Dict) -> "ThrusterParams":
        kw = {}
        for fld in fields(cls):
            if fld.name in d:
                val = d[fld.name]
                if fld.type in ("bool", bool):
                    val = bool(val)
                elif fld.type in ("int", int):
                    val = int(val)
                else:
                    val = float(val)
                kw[fld.name] = val
        return cls(**kw)


class ThrusterModel:
    """A bidirectional VRT pair: unit 0 pushes along +x (V > 0), unit 1 along -x (V < 0).

    State: mean thrust Tbar_k >= 0 [N] and phase x_k in [0, 1) cycles of each unit,
    the impulse delivered since the start [N s] and the last step's average thrust.
    """

    def __init__(self, params: ThrusterParams = None):
        self.p = params or ThrusterParams()
        self._c = None
        self.Tbar = [0.0, 0.0]
        self.phase = [0.0, 0.0]
        self.impulse = 0.0
        self.step_average = 0.0

    @classmethod
    def from_dict(cls, d: Dict) -> "ThrusterModel":
        return cls(ThrusterParams.from_dict(d))

    # ---------------------------------------------------------- parameters
    @property
    def stroke_length(self) -> float:
        return self.p.stroke_ratio * self.p.nozzle_diameter

    @property
    def C_v(self) -> float:
        return slug_cv(self.p.rho, self.p.nozzle_diameter, self.stroke_length)

    @property
    def max_thrust(self) -> float:
        return self.C_v * (self.p.K_MC * self.p.V_max) ** 2

    def validate(self):
        p = self.p
        for name in ("rho", "nozzle_diameter", "stroke_ratio", "tau_star", "K_MC", "V_max"):
            val = getattr(p, name)
            if not (math.isfinite(val) and val > 0.0):
                raise ValueError(f"'{name}' = {val!r} must be > 0")
        if p.waveform not in WAVEFORMS:
            raise ValueError(f"'waveform' = {p.waveform!r} must be 0 (slug) or 1 (paper eq. 5)")
        if not math.isfinite(p.eta):
            raise ValueError(f"'eta' = {p.eta!r} must be finite")
        if p.waveform == SLUG and p.eta < 2.0:
            raise ValueError(f"'eta' = {p.eta!r} must be >= 2 for the slug waveform "
                             "(the expulsion 2/eta cannot exceed the cycle)")
        if p.waveform == PAPER and p.eta < 0.0:
            raise ValueError(f"'eta' = {p.eta!r} must be >= 0")

    # --------------------------------------------------------------- helpers
    def unit_frequencies(self, voltage: float) -> Tuple[float, float, int, bool]:
        f, d, sat = command(voltage, self.p.K_MC, self.p.V_max)
        return (f if d > 0 else 0.0), (f if d < 0 else 0.0), d, sat

    # -------------------------------------------------------------- protocol
    def initialize(self, t0: float, inputs: Dict[str, float]):
        self.Tbar = [0.0, 0.0]
        self.phase = [0.0, 0.0]
        self.impulse = 0.0
        self.step_average = 0.0
        if self.p.start_steady:
            fp, fm, _, _ = self.unit_frequencies(inputs.get("voltage", 0.0))
            self.Tbar = [self.C_v * fp * fp, self.C_v * fm * fm]
            self.step_average = self.Tbar[0] - self.Tbar[1]

    def _prepare(self):
        """Constants of the hot path (from the parameters, once)."""
        p = self.p
        self._c = (self.C_v, p.tau_star, p.eta, p.waveform, p.pulsation, p.K_MC, p.V_max)

    def step(self, t: float, h: float, inputs: Dict[str, float]):
        if not (h > 0.0 and h - h == 0.0):
            raise ValueError(f"step size {h!r} must be > 0")
        if self._c is None:
            self._prepare()
        C_v, tau, eta, kind, puls, K_MC, V_max = self._c
        v = float(inputs["voltage"])
        if v - v != 0.0:
            command(v, K_MC, V_max)  # raises with the message
        a = abs(v)
        f = K_MC * min(a, V_max)  # as command()
        slug = puls and kind == SLUG
        Tbar, phase = self.Tbar, self.phase
        net = 0.0
        for k in (0, 1):
            fk = f if ((v > 0.0) if k == 0 else (v < 0.0)) else 0.0
            T0, x0 = Tbar[k], phase[k]
            if T0 <= 0.0 and fk <= 0.0:  # at rest and off: nothing moves
                Tbar[k] = 0.0
                phase[k] = x0 % 1.0
                continue
            if slug:
                I, Tb, c = _slug_unit_step(T0, x0, fk, h, C_v, tau, eta)
            else:
                I = impulse(T0, x0, fk, h, C_v, tau, eta, kind, puls)
                Tb, c = _advance1(T0, fk, h, C_v, tau)
            Tbar[k] = Tb if Tb > 0.0 else 0.0
            phase[k] = (x0 + c) % 1.0
            net += I if k == 0 else -I
        self.impulse += net
        self.step_average = net / h

    OUTPUTS = ("thrust", "mean_thrust", "steady_thrust", "frequency", "thrust_step_average", "impulse",
               "saturated", "direction")
    NUMPY_FREE = True  # steps shorter than _SHORT_CYCLES are `math` code; longer ones quiet numpy themselves

    def output_list(self, inputs: Dict[str, float]) -> list:
        """The outputs in OUTPUTS order (the runner's fast path)."""
        if self._c is None:
            self._prepare()
        C_v, tau, eta, kind, puls, K_MC, V_max = self._c
        v = float(inputs["voltage"])
        if v - v != 0.0:
            command(v, K_MC, V_max)  # raises with the message
        a = abs(v)
        sat = a >= V_max
        f = K_MC * min(a, V_max)
        d = 1 if v > 0 else (-1 if v < 0 else 0)
        Tss = C_v * f * f
        thrust = 0.0
        if d > 0:
            thrust = _thrust1(self.Tbar[0], Tss, self.phase[0], eta, kind, puls)
            thrust -= _thrust1(self.Tbar[1], 0.0, self.phase[1], eta, kind, puls)
        elif d < 0:
            thrust = _thrust1(self.Tbar[0], 0.0, self.phase[0], eta, kind, puls)
            thrust -= _thrust1(self.Tbar[1], Tss, self.phase[1], eta, kind, puls)
        else:
            thrust = _thrust1(self.Tbar[0], 0.0, self.phase[0], eta, kind, puls)
            thrust -= _thrust1(self.Tbar[1], 0.0, self.phase[1], eta, kind, puls)
        return [thrust, self.Tbar[0] - self.Tbar[1], d * Tss, f, self.step_average, self.impulse,
                1.0 if sat else 0.0, float(d)]

    def outputs(self, inputs: Dict[str, float]) -> Dict[str, float]:
        return dict(zip(self.OUTPUTS, self.output_list(inputs)))

    def derived(self) -> Dict[str, float]:
        return {"C_v": self.C_v, "stroke_length": self.stroke_length, "max_thrust": self.max_thrust}

    def get_state(self) -> Dict:
        return {"Tbar": list(self.Tbar), "phase": list(self.phase),
                "impulse": self.impulse, "step_average": self.step_average}

    def set_state(self, state: Dict):
        self.Tbar = [float(v) for v in state["Tbar"]]
        self.phase = [float(v) for v in state["phase"]]
        self.impulse = float(state["impulse"])
        self.step_average = float(state["step_average"])


# ------------------------------------------------------- vectorized evaluator
def thrust_series(params: ThrusterParams, t, voltage, state: Dict = None, step_average: bool = False):
    """Thrust of the pair at sample times t for a voltage held from t[i] to t[i+1].

    ``t``: increasing sample times [s]; ``voltage``: the voltage from t[i] on (zero-order
    hold, as a DAC or a digital controller).  Exact (closed form); vectorized over every
    run of equal voltage, so a 10 kHz record with few voltage changes is fast.
    ``state``: a :meth:`ThrusterModel.get_state` dict at t[0] (default: at rest).
    Returns a dict of arrays at t[i] (value just after t[i], i.e. with voltage[i]):
    thrust, mean_thrust, steady_thrust, frequency, and the model state at t[-1] ("state";
    its impulse/step_average entries are carried over unchanged unless ``step_average``).
    With ``step_average`` also "step_average": the exact mean thrust over [t[i], t[i+1]]
    (length len(t) - 1; a per-interval loop, slower).
    """
    p = params if isinstance(params, ThrusterParams) else ThrusterParams.from_dict(dict(params))
    model = ThrusterModel(p)
    model.validate()
    if state is not None:
        model.set_state(state)
    t = np.asarray(t, dtype=float)
    V = np.asarray(voltage, dtype=float)
    if t.ndim != 1 or V.shape != t.shape:
        raise ValueError("'t' and 'voltage' must be 1-D arrays of the same length")
    if t.size and not np.all(np.isfinite(V)):
        i = int(np.flatnonzero(~np.isfinite(V))[0])
        raise ValueError(f"input 'voltage' is {V[i]!r} at t={t[i]!r} (must be a finite number)")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("'t' must be strictly increasing")
    C_v, tau = model.C_v, p.tau_star
    n = t.size
    out = {k: np.zeros(n) for k in ("thrust", "mean_thrust", "steady_thrust", "frequency")}
    starts = np.concatenate([[0], np.flatnonzero(np.diff(V) != 0.0) + 1, [n]]).astype(int) if n else [0]
    for i0, i1 in zip(starts[:-1], starts[1:]):
        fp, fm, d, _ = model.unit_frequencies(V[i0])
        dt = t[i0:i1] - t[i0]
        thrust = np.zeros(dt.size)
        mean = np.zeros(dt.size)
        for k, f in ((0, fp), (1, fm)):
            Tb, c = advance(model.Tbar[k], f, dt, C_v, tau)
            Tk = instantaneous_thrust(Tb, C_v * f * f, _TWO_PI * (model.phase[k] + c), p.eta, p.waveform,
                                      p.pulsation)
            sgn = 1.0 if k == 0 else -1.0
            thrust += sgn * Tk
            mean += sgn * Tb
        f = max(fp, fm)
        out["thrust"][i0:i1] = thrust
        out["mean_thrust"][i0:i1] = mean
        out["steady_thrust"][i0:i1] = d * C_v * f * f
        out["frequency"][i0:i1] = f
        # advance the state to the next segment's start
        h_seg = (t[i1] if i1 < n else t[i1 - 1]) - t[i0]
        for k, fk in ((0, fp), (1, fm)):
            Tb, c = advance(model.Tbar[k], fk, h_seg, C_v, tau)
            model.Tbar[k] = max(0.0, float(Tb))
            model.phase[k] = float((model.phase[k] + float(c)) % 1.0)
    out["state"] = model.get_state()
    if step_average:
        m2 = ThrusterModel(p)
        if state is not None:
            m2.set_state(state)
        avg = np.zeros(max(n - 1, 0))
        for i in range(n - 1):
            m2.step(t[i], t[i + 1] - t[i], {"voltage": V[i]})
            avg[i] = m2.step_average
        out["step_average"] = avg
        out["state"] = m2.get_state()
    return out


__all__ = ["SLUG", "PAPER", "slug_cv", "command", "slug_waveform", "waveform", "instantaneous_thrust",
           "advance", "mean_impulse", "slug_impulse", "impulse", "ThrusterParams", "ThrusterModel",
           "thrust_series"]
