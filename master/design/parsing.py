"""Parsing one value: text to bool/int/float/string, and a value to a quantity's type (one-line errors)."""
from __future__ import annotations

import math
from typing import Any, Dict, Iterable, Optional

from vrtcosim.design.errors import DesignError
from vrtcosim.files import is_integer_text, is_number_text


def parse_value(text: str) -> Any:
    """'true'/'false' -> bool, an integer literal -> int, a number -> float, else the string."""
    s = text.strip()
    low = s.lower()
    if low in ("true", "false"):
        return low == "true"
    if is_integer_text(s):  # ASCII decimal only: '1_2' and full-width digits stay text (and are refused)
        return int(s)
    if is_number_text(s):
        return float(s)
    return s


def parse_set(items: Optional[Iterable[str]]) -> Dict[str, Any]:
    """['vehicle.mass=12', 'K_MC=5'] -> {'vehicle.mass': 12, 'K_MC': 5} (one-line errors)."""
    out: Dict[str, Any] = {}
    for item in items or ():
        if "=" not in item:
            raise DesignError(f"--set {item!r}: expected NAME=VALUE (a design quantity or unit.variable)")
        name, value = item.split("=", 1)
        name = name.strip()
        if not name or not value.strip():
            raise DesignError(f"--set {item!r}: expected NAME=VALUE (a design quantity or unit.variable)")
        out[name] = parse_value(value)
    return out


def coerce(name: str, value: Any, kind: type, optional: bool = False) -> Any:
    """Convert ``value`` to float/int/bool for the quantity ``name`` (one-line errors)."""
    if value is None:
        if optional:
            return None
        raise DesignError(f"'{name}' needs a value")
    if isinstance(value, str):
        value = parse_value(value)
        if isinstance(value, str) and optional and value.lower() in ("none", "auto", "default"):
            return None
    if kind is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, (int, float)) and value in (0, 1):
            return bool(value)
        raise DesignError(f"'{name}' = {value!r} must be true or false")
    if kind is int:
        if isinstance(value, bool):
            return int(value)
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise DesignError(f"'{name}' = {value!r} must be an integer")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DesignError(f"'{name}' = {value!r} must be a number")
    value = float(value)
    if not math.isfinite(value):
        raise DesignError(f"'{name}' = {value!r} must be finite")
    return value
