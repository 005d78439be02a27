"""The design as text (``vrtcosim design``): quantities, where each is bound, derived values, warnings."""
from __future__ import annotations

from dataclasses import fields
from typing import Optional, Sequence

from vrtcosim.design.bindings import BINDINGS
from vrtcosim.design.errors import DesignWarning
from vrtcosim.design.quantities import Design


def format_design(design: Design, warnings: Optional[Sequence[DesignWarning]] = None) -> str:
    """The design, its derived values and warnings as text (``vrtcosim design``)."""
    r = design.resolved()
    lines = []
    group = None
    for f in fields(Design):
        g = f.metadata["group"]
        if g != group:
            lines.append(f"[{g}]")
            group = g
        val = getattr(r, f.name)
        auto = " (default rule)" if getattr(design, f.name) is None else ""
        unit = f.metadata["unit"]
        targets = ", ".join(f"{u}.{v}" for u, v in BINDINGS.get(f.name, ())) or "design only"
        lines.append(f"  {f.name:<26} = {_fmt(val):>12} {unit:<6}{auto}  -> {targets}")
    lines.append("[derived]")
    for name, (val, unit, desc) in design.derived().items():
        lines.append(f"  {name:<26} = {_fmt(val):>12} {unit:<6}  {desc}")
    if warnings is not None:
        lines.append("[check]")
        if not warnings:
            lines.append("  ok: no warnings")
        for w in warnings:
            lines.append(f"  {w}")
    return "\n".join(lines)


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)
