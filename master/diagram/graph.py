"""The graph a block diagram draws: blocks with their ports, sum nodes, arrows, the algorithm's order."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import fmpy

from vrtcosim.engine.algorithms import ALGORITHMS, algorithm
from vrtcosim.errors import VrtcosimError
from vrtcosim.system import System
from vrtcosim.units.models import MODELS, model_of
from vrtcosim.units.python import spec_variables

FORMATS = ("png", "svg")


class DiagramError(VrtcosimError, ValueError):
    """A diagram that cannot be made (one line, names what the user gave)."""


@dataclass
class Block:
    name: str
    model: Optional[str]
    kind: str  # the unit's kind: fmu, python, hardware, ...
    inputs: List[str]
    outputs: List[str]
    order: int  # 1-based place in the algorithm's order (Jacobi: 1 for all)
    swapped: bool = False  # replaced by hardware in the loop
    source: Optional[str] = None  # hardware: the rig's URL


@dataclass
class SumNode:
    name: str  # "sum:<unit>.<input>"
    dst: Tuple[str, str]


@dataclass(frozen=True)
class Edge:
    src: Tuple[str, str]  # (block or sum node, port; "" for a sum node)
    dst: Tuple[str, str]


@dataclass
class Diagram:
    system: str
    algorithm: str
    order: List[str]
    blocks: Dict[str, Block] = field(default_factory=dict)
    sums: Dict[str, SumNode] = field(default_factory=dict)
    edges: List[Edge] = field(default_factory=list)

    def nodes(self) -> List[str]:
        return list(self.blocks) + list(self.sums)


def _ports(system: System, name: str) -> Tuple[List[str], List[str]]:
    """(inputs, outputs) of a unit: its model's variables, its FMU's, else the connected ones."""
    decl = system.units[name]
    model = model_of(decl)
    ins: List[str] = []
    outs: List[str] = []
    if model in MODELS:
        for v in spec_variables(model).values():
            if v.causality == "input":
                ins.append(v.name)
            elif v.causality == "output":
                outs.append(v.name)
    elif decl.kind == "fmu" and decl.source and Path(decl.source).is_file():
        try:
            md = fmpy.read_model_description(str(decl.source))
        except Exception as e:  # noqa: BLE001  any unreadable FMU: one line naming it
            raise DiagramError(f"unit '{name}': cannot read {decl.source!r}: {type(e).__name__}: {e}") from None
        ins = [v.name for v in md.modelVariables if v.causality == "input"]
        outs = [v.name for v in md.modelVariables if v.causality == "output"]
    for c in system.connections:  # whatever the declaration, the connected ports are drawn
        if c.dst_unit == name and c.dst_var not in ins:
            ins.append(c.dst_var)
        if c.src_unit == name and c.src_var not in outs:
            outs.append(c.src_var)
    return ins, outs


def build_diagram(system: System, algorithm_name: Optional[str] = None) -> Diagram:
    """The graph of ``system`` as drawn: blocks, sum nodes, edges, the algorithm's order."""
    name = algorithm_name or system.experiment.algorithm
    if name not in ALGORITHMS:
        raise DiagramError(f"unknown algorithm {name!r} (known: {', '.join(ALGORITHMS)})")
    names = list(system.units)
    for c in system.connections:
        for u in (c.src_unit, c.dst_unit):
            if u not in system.units:
                raise DiagramError(f"connection {c.src} -> {c.dst}: no unit '{u}' in the system")
    if system.experiment.order:
        order = list(system.experiment.order)
    else:
        order = algorithm(name).order(names, [(c.src_unit, c.dst_unit) for c in system.connections])
    ordered = name != "jacobi"
    d = Diagram(system=system.name, algorithm=name, order=order)
    for u in names:
        decl = system.units[u]
        ins, outs = _ports(system, u)
        d.blocks[u] = Block(u, model_of(decl), decl.kind, ins, outs, order.index(u) + 1 if ordered else 1,
                            swapped=decl.kind == "hardware", source=decl.source if decl.kind == "hardware" else None)
    for c in system.connections:
        if c.combine == "sum":
            key = f"sum:{c.dst}"
            if key not in d.sums:
                d.sums[key] = SumNode(key, (c.dst_unit, c.dst_var))
                d.edges.append(Edge((key, ""), (c.dst_unit, c.dst_var)))
            d.edges.append(Edge((c.src_unit, c.src_var), (key, "")))
        else:
            d.edges.append(Edge((c.src_unit, c.src_var), (c.dst_unit, c.dst_var)))
    return d


# ---------------------------------------------------------------------- layout and drawing


__all__ = ["FORMATS", "DiagramError", "Block", "SumNode", "Edge", "Diagram", "build_diagram"]
