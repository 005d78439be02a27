"""The paper's three maneuver regimes (Sec. V-A), once: their names, order, scale factors, trims, colours.

Light on purpose (no numpy): the console script's choices and the claims table read it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Mapping


@dataclass(frozen=True)
class Regime:
    """A maneuver regime: scale factor A* = A/d (Sec. V-A) and the linear model's trim frequency f0 [Hz]."""

    name: str
    A_star: float
    f0: float
    label: str

    def amplitude(self, d0: float) -> float:
        """Physical maneuver amplitude A = A* d0 [m] (the paper's rig 'adjusted the amplitude')."""
        return self.A_star * d0


REGIMES: Dict[str, Regime] = {
    "cruising": Regime("cruising", 3.0, 20.0, "Cruising ($A^*=3$)"),
    "transition": Regime("transition", 1.0, 9.0, "Transition ($A^*=1$)"),
    "docking": Regime("docking", 0.5, 5.0, "Docking ($A^*=0.5$)"),
}
REGIME_ORDER = tuple(REGIMES)  # the order of every table and figure
REGIME_COLORS = {"cruising": "tab:red", "transition": "tab:green", "docking": "tab:blue"}


def get_regime(name) -> Regime:
    """A regime by name, a :class:`Regime` itself, or a mapping ``{"name": ..., "f0": ...}``: the named
    regime with its fields overridden (a design's own trim frequency; what a sweep task carries)."""
    if isinstance(name, Regime):
        return name
    if isinstance(name, Mapping):
        base = get_regime(str(name.get("name")))
        kw = {k: name[k] for k in ("A_star", "f0", "label") if name.get(k) is not None}
        for k in ("A_star", "f0"):
            v = kw.get(k, getattr(base, k))
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"regime {base.name!r}: '{k}' = {v!r} must be a finite number > 0")
        return Regime(base.name, float(kw.get("A_star", base.A_star)), float(kw.get("f0", base.f0)),
                      str(kw.get("label", base.label)))
    try:
        return REGIMES[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown regime {name!r}: choose one of {', '.join(REGIME_ORDER)}") from None


def regime_name(regime) -> str:
    """The name of a regime given as :func:`get_regime` takes it."""
    return get_regime(regime).name


__all__ = ["Regime", "REGIMES", "REGIME_ORDER", "REGIME_COLORS", "get_regime", "regime_name"]
