"""Every setting of the reproduction experiments with its default, written once.

The experiments (:mod:`vrtcosim.experiments.paper`) and the console script's options read them
from here; the module is light (no numpy), so ``vrtcosim --help`` states the defaults without
loading the experiments.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Dict, Optional, Tuple

from vrtcosim.experiments.claims_rows import CONVENTIONS
from vrtcosim.experiments.paper_numbers import PAPER
from vrtcosim.experiments.regimes import REGIME_ORDER, get_regime
from vrtcosim.units.api import NS

#: the paper's five experiments, in registry order (:mod:`vrtcosim.experiments.paper` registers them; the
#: console script's help names them from here without loading them)
PAPER_EXPERIMENTS = ("transient", "filter_design", "open_loop", "closed_loop", "disturbance")

# --------------------------------------------------------------------------- frequency responses

#: open-loop command laws: the paper's trim drive (default) and our two feed-forward laws
OPEN_LOOP_LAWS = ("trim", "thrust", "velocity")
#: closed-loop PD conventions (docs/reproduction.md): (A) 'unit', K per unit normalised error (default);
#: (B) 'trim', V_trim K; (C) 'force', a thrust demand K_F (e + T_D e') through the inverse of eq. 1 with
#: K_F = (K/A) K_MC C_v f0, whose linear loop is (A)'s
PD_SCALINGS = ("unit", "trim", "force")
LOOPS = ("open", "closed")
#: initial states: the linear model's steady state; harmonic balance (open loop; the closed loop then uses the
#: linear one); at rest
STARTS = ("harmonic", "linear", "rest")

#: the shared frequency grid (lo, hi [rad/s], points): spans every regime's cutoff, open and closed loop
DEFAULT_GRID = (0.05, 5.0, 16)
QUICK_GRID = (0.15, 2.5, 5)


@dataclass(frozen=True)
class FreqSettings:
    """How each frequency-response case is run (all of it goes into the results beside the numbers).

    Schedule: settle for max(``settle_s``, ``settle_periods`` T), then fit the
    fundamental over ``n_fit`` whole periods, n_fit = ceil(``fit_s``/T) in
    [1, ``max_fit_periods``] (T = 2 pi/w).  The window is long enough to
    average the beat between the maneuver and the thruster's discrete pulses
    (one pulse more or less per half period is 1/(f T/2) of the impulse: 4 %
    at w = 3 rad/s and f = 24 Hz, i.e. +-0.3 dB period to period).
    """

    steps_per_period: int = 100  # h = T/n with n = max(steps_per_period, ceil(T/h_max)): whole steps per period
    h_max_open: float = 0.25  # s
    h_max_closed: float = 0.02  # s
    settle_s: float = 15.0  # s
    settle_periods: float = 0.25
    fit_s: float = 20.0  # s
    max_fit_periods: int = 16
    start: str = "harmonic"  # see STARTS
    law: str = "trim"  # open-loop command law of .linear.open_loop_voltage (OPEN_LOOP_LAWS)
    pd_scaling: str = "unit"  # closed-loop PD convention (PD_SCALINGS): K/A or V_trim K/A volts per metre
    h: Optional[float] = None  # fixed step [s] instead of the rule above (brute force)
    engine: str = "fmu"  # "fmu" (the FMUs through the master) or "physics" (same code, no FMI; tests)
    ocean: bool = False  # keep an Ocean unit (mode 1, zero current) in the system: shortcut check only

    def validate(self) -> "FreqSettings":
        if int(self.steps_per_period) != self.steps_per_period or self.steps_per_period < 16:
            raise ValueError(f"'steps_per_period' = {self.steps_per_period!r} must be an integer >= 16")
        if int(self.max_fit_periods) != self.max_fit_periods or self.max_fit_periods < 1:
            raise ValueError(f"'max_fit_periods' = {self.max_fit_periods!r} must be an integer >= 1")
        for n in ("h_max_open", "h_max_closed", "fit_s"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"'{n}' = {v!r} must be > 0")
        for n in ("settle_s", "settle_periods"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"'{n}' = {v!r} must be >= 0")
        if self.start not in STARTS:
            raise ValueError(f"'start' = {self.start!r} must be one of {', '.join(STARTS)}")
        if self.law not in OPEN_LOOP_LAWS:
            raise ValueError(f"'law' = {self.law!r} must be one of {', '.join(OPEN_LOOP_LAWS)}")
        if self.pd_scaling not in PD_SCALINGS:
            raise ValueError(f"'pd_scaling' = {self.pd_scaling!r} must be one of {', '.join(PD_SCALINGS)}")
        if self.engine not in ("fmu", "physics"):
            raise ValueError(f"'engine' = {self.engine!r} must be 'fmu' or 'physics'")
        if self.h is not None and not (math.isfinite(self.h) and self.h > 0):
            raise ValueError(f"'h' = {self.h!r} must be > 0 s")
        return self

    def schedule(self, loop: str, omega: float) -> Tuple[int, int, int]:
        """(h_ns, steps per period N, total steps K); the fit uses the last n_fit N steps."""
        T = 2.0 * math.pi / omega
        if self.h is not None:
            h_ns = int(round(self.h * NS))
        else:
            h_max = self.h_max_open if loop == "open" else self.h_max_closed
            n = max(int(self.steps_per_period), int(math.ceil(T / h_max - 1e-9)))
            h_ns = max(1, int(round(T * NS / n)))
        N = max(1, int(round(T * NS / h_ns)))
        settle = max(self.settle_s, self.settle_periods * T)
        K = int(math.ceil(settle * NS / h_ns)) + self.fit_periods(omega) * N
        return h_ns, N, K

    def fit_periods(self, omega: float) -> int:
        T = 2.0 * math.pi / omega
        return int(min(self.max_fit_periods, max(1, math.ceil(self.fit_s / T - 1e-9))))


@dataclass(frozen=True)
class LoopSettings:
    omega_min: float = DEFAULT_GRID[0]  # lowest frequency [rad/s]
    omega_max: float = DEFAULT_GRID[1]  # highest frequency [rad/s]
    points: int = DEFAULT_GRID[2]  # grid points, log-spaced
    grid: Optional[Tuple[float, ...]] = None  # an explicit grid [rad/s] instead of the three above
    regimes: Tuple[str, ...] = REGIME_ORDER
    freq: FreqSettings = field(default_factory=FreqSettings)  # how each case runs
    conventions: Tuple[str, ...] = tuple(CONVENTIONS)  # closed loop only: the PD conventions run

    def validate(self) -> "LoopSettings":
        if self.grid is None:
            lo, hi, n = self.omega_min, self.omega_max, self.points
            if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in (lo, hi)) or not lo > 0:
                raise ValueError(f"omega_min {lo} and omega_max {hi} must be finite and > 0")
            if not hi > lo:
                raise ValueError(f"omega_max {hi} must exceed omega_min {lo}")
            if int(n) != n or n < 2:
                raise ValueError(f"points {n} must be a whole number >= 2")
        for r in self.regimes:
            get_regime(r)
        bad = [c for c in self.conventions if c not in CONVENTIONS]
        if bad or not self.conventions:
            raise ValueError(f"closed-loop conventions {self.conventions!r}: give A, B and/or C")
        self.freq.validate()
        return replace(self, regimes=tuple(self.regimes), conventions=tuple(dict.fromkeys(self.conventions)),
                       grid=None if self.grid is None else tuple(float(w) for w in self.grid))


QUICK_LOOP = {"omega_min": QUICK_GRID[0], "omega_max": QUICK_GRID[1], "points": QUICK_GRID[2],
               "freq": FreqSettings(settle_s=8.0, fit_s=10.0)}


# --------------------------------------------------------------------------- disturbance rejection

LAWS = {0: "PD (eq. 16)", 1: "observer law (eq. 18)"}
#: station-keeping variants: name -> (controller law, Design values, controller.zero_current_estimate, label).
#: The first two are the baselines, "observer" the project's default observer law, the last three the paper's
#: printed forms (eq. 17's linear C2 inverse, eq. 20's tau = 0.4125/w_c, both).  Every observer variant and the
#: force-command baseline share the observer law's force gain K_F: the baseline is the observer law with the
#: observer held off (u^ = 0), so observer/pd_force is the observer's own improvement.
VARIANTS = {
    "pd_voltage": (0, {}, False, "PD on voltage (eq. 16), the baseline"),
    "pd_force": (1, {}, True, "force-command PD, the observer held off (u^ = 0)"),
    "observer": (1, {}, False, "observer law, ours: quadratic-drag inverse, tau = 1/w_c"),
    "observer_eq17": (1, {"observer_form": 1}, False, "observer law, eq. 17's linear C2 inverse, tau = 1/w_c"),
    "observer_eq20": (1, {"paper_time_constant": True}, False,
                      "observer law, quadratic-drag inverse, eq. 20's tau = 0.4125/w_c"),
    "observer_eq17_eq20": (1, {"observer_form": 1, "paper_time_constant": True}, False,
                           "observer law as printed: eq. 17's inverse and eq. 20's tau"),
}
DEFAULT_VARIANTS = ("pd_voltage", "observer")  # what reproduce runs (law 0, law 1)


@dataclass(frozen=True)
class DisturbanceSettings:
    duration_s: float = 120.0
    discard_s: float = 20.0  # settling of the filters/observer before the RMS window
    step_s: float = 0.005
    record_every_s: float = 0.05  # decimation of the stored time series (the RMS uses every step)
    regime: str = "docking"  # A* of the PD gain K = 4/(A* d)
    wind_speed: Optional[float] = None  # m/s (None: the design's)
    depth: Optional[float] = None  # m
    seed: Optional[int] = None
    n_components: Optional[int] = None
    omega_min: Optional[float] = None
    omega_max: Optional[float] = None
    filter_cutoff: Optional[float] = None  # rad/s, observer low-pass
    engine: str = "fmu"  # or "physics" (same code without FMI; tests)

    def validate(self) -> "DisturbanceSettings":
        for n in ("duration_s", "step_s", "record_every_s"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"disturbance '{n}' = {v!r} must be > 0")
        if not (0 <= self.discard_s < self.duration_s):
            raise ValueError(f"disturbance 'discard_s' = {self.discard_s!r} must be in [0, duration_s)")
        if self.engine not in ("fmu", "physics"):
            raise ValueError(f"'engine' = {self.engine!r} must be 'fmu' or 'physics'")
        return self

    def design_values(self) -> Dict[str, Any]:
        out: Dict[str, Any] = {"maneuver_scale": get_regime(self.regime).A_star, "mode": 0,
                               "position_setpoint": 0.0, "use_reference": False}
        for n in ("wind_speed", "depth", "seed", "n_components", "omega_min", "omega_max", "filter_cutoff"):
            v = getattr(self, n)
            if v is not None:
                out[n] = v
        return out


@dataclass(frozen=True)
class DisturbanceRun:
    sim: DisturbanceSettings = field(default_factory=DisturbanceSettings)  # each run's settings
    variants: Tuple[str, ...] = tuple(VARIANTS)  # the laws and baselines run

    def validate(self) -> "DisturbanceRun":
        self.sim.validate()
        bad = [v for v in self.variants if v not in VARIANTS]
        if bad or not self.variants:
            raise ValueError(f"disturbance variants {self.variants!r}: give some of {', '.join(VARIANTS)}")
        missing = [v for v in DEFAULT_VARIANTS if v not in self.variants]
        if missing:
            raise ValueError(f"disturbance variants {self.variants!r}: {', '.join(missing)} must be among them "
                             "(the summary compares them)")
        return replace(self, variants=tuple(self.variants))


# --------------------------------------------------------------------------- transient, filter design

DEFAULT_LEVELS_N = (0.1, 0.2, 0.4, 0.6, 0.9, 1.2)  # steady thrust levels [N] (the default design: up to 1.41 N)


@dataclass(frozen=True)
class TransientSettings:
    levels: Tuple[float, ...] = DEFAULT_LEVELS_N  # steady thrust levels [N]
    rate: float = PAPER["load_cell_rate"]  # load-cell sample rate [Hz] (the paper's, Sec. III)
    noise: float = 0.01  # white load-cell noise std [N]
    seed: int = 1  # noise seed
    records: int = 1  # independent noisy records per level (the paper's data sets: 10)

    def validate(self) -> "TransientSettings":
        if not self.levels or any(not (math.isfinite(v) and v > 0) for v in self.levels):
            raise ValueError(f"transient 'levels' = {self.levels!r}: give one or more thrust levels > 0 N")
        return replace(self, levels=tuple(float(v) for v in self.levels))


@dataclass(frozen=True)
class FilterDesignSettings:
    wind_speed: Optional[float] = None  # m/s (None: the Ocean unit's default)
    depth: Optional[float] = None  # m (None: the Ocean unit's default)
    fraction: float = 0.95  # energy fraction for the cutoff

    def validate(self) -> "FilterDesignSettings":
        if not (isinstance(self.fraction, (int, float)) and 0 < self.fraction < 1):
            raise ValueError(f"filter design 'fraction' = {self.fraction!r} must be between 0 and 1")
        return self


__all__ = ["PAPER_EXPERIMENTS", "OPEN_LOOP_LAWS", "PD_SCALINGS", "LOOPS", "STARTS", "DEFAULT_GRID", "QUICK_GRID", "FreqSettings",
           "LoopSettings", "QUICK_LOOP", "LAWS", "VARIANTS", "DEFAULT_VARIANTS", "DisturbanceSettings",
           "DisturbanceRun", "DEFAULT_LEVELS_N", "TransientSettings", "FilterDesignSettings"]
