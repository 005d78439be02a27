"""Instantiation and initial values: every bound input from its sources at the start time.

:func:`propagate` runs twice per initialization (in Initialization Mode and after it).  On an
acyclic direct-feedthrough graph one pass in topological order suffices; with algebraic loops
(an algorithm that ``handles_loops``) the passes are repeated, in dependency order with the loops
cut at their first declared variable, until the algorithm's ``solve_initial`` finds the looped
inputs consistent to its tolerance.
"""
from __future__ import annotations

from typing import Any, Dict, List, Tuple

from vrtcosim.engine.bind import BoundSystem
from vrtcosim.engine.graph import dependency_order


def instantiate(b: BoundSystem, again: bool = False) -> None:
    """Every unit set up (instantiated, parameters set, Initialization Mode) and bound to its buffers;
    the inputs at their start values.  ``again``: after a reset (the instances and buffers stay)."""
    if not again:
        for p in b.units.values():
            p.unit.setup(dict(p.params), b.start_ns, b.stop_ns)
    for p in b.units.values():
        if not again:
            p.unit.bind(list(p.inputs), list(p.outputs))
            p.capi = p.unit.c_api()
            if p.capi is not None:
                p.ibuf, p.obuf = p.capi.in_buf, p.capi.out_buf
            else:
                p.ibuf, p.obuf = [0.0] * len(p.inputs), [0.0] * len(p.outputs)
        for j, v in enumerate(p.inputs):
            x = p.params.get(v, p.vars[v].start)
            try:
                p.ibuf[j] = float(x if x is not None else 0.0)
            except (TypeError, ValueError):
                p.ibuf[j] = 0.0


def base_inputs(b: BoundSystem) -> Dict[Tuple[str, int], Any]:
    """The inputs' values before any connection sets them (what an unconnected manipulated input starts from)."""
    return {(n, j): p.ibuf[j] for n, p in b.units.items() for j in range(len(p.inputs))}


def propagate(b: BoundSystem, base: Dict[Tuple[str, int], Any], statistics: Dict[str, Any]) -> None:
    """Initial values through the connections (variable level); loops solved by the algorithm."""
    t0 = b.start / 1.0
    man_in, man_out = b.manipulator_maps()
    src_of: Dict[Tuple[str, str], List[Tuple[str, str]]] = {}
    for c in b.connections:
        src_of.setdefault((c.dst_unit, c.dst_var), []).append((c.src_unit, c.src_var))
    if not b.loops:
        sweep(b, b.variable_order(), t0, man_in, man_out, src_of, base, 1.0)
    else:
        nodes, succ = b.graph_nodes, b.graph_succ
        order = dependency_order(nodes, [(x, y) for x in nodes for y in succ[x]])
        n = b.algorithm.solve_initial(lambda w: sweep(b, order, t0, man_in, man_out, src_of, base, w), t0)
        statistics["initial_iterations"] = max(n, statistics.get("initial_iterations", 0))
    for p in b.units.values():  # every unit's outputs, also those no one reads yet
        if p.outputs:
            vals = p.unit.get_outputs()
            if vals is not p.obuf:
                p.obuf[:] = list(vals)
            for j in range(len(p.outputs)):
                for fn in man_out.get((p.name, j), ()):
                    p.obuf[j] = fn(t0, p.obuf[j])


def sweep(b: BoundSystem, order, t0, man_in, man_out, src_of, base, relaxation) -> List[Tuple[str, float, float]]:
    """One pass over ``order``: inputs from their sources, outputs read; ``(input, value, change)`` of looped inputs."""
    changes = []
    units = b.units
    for (u, v) in order:
        p = units[u]
        if v in p.inputs and p.vars[v].causality == "input":
            j = p.inputs.index(v)
            old = p.ibuf[j]
            srcs = src_of.get((u, v))
            if srcs:
                vals = [units[su].obuf[units[su].outputs.index(sv)] for su, sv in srcs]
                p.ibuf[j] = vals[0] if len(vals) == 1 else sum(vals)
            elif man_in.get((u, j)):
                p.ibuf[j] = base[(u, j)]
            for fn in man_in.get((u, j), ()):
                p.ibuf[j] = fn(t0, p.ibuf[j])
            if (u, v) in b.looped:
                new = p.ibuf[j]
                if relaxation != 1.0:
                    p.ibuf[j] = new = old + relaxation * (new - old)
                changes.append((f"{u}.{v}", new, new - old))
            if p.inputs:
                p.unit.set_inputs(p.ibuf)
        else:
            if p.outputs:
                vals = p.unit.get_outputs()
                if vals is not p.obuf:
                    p.obuf[:] = list(vals)
                for j in range(len(p.outputs)):
                    for fn in man_out.get((u, j), ()):
                        p.obuf[j] = fn(t0, p.obuf[j])
    return changes
