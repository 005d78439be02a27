"""Bind a system: every check that needs no running unit, and the data a run steps over.

:func:`bind` takes a :class:`~vrtcosim.system.System`, the unit objects (:func:`make_units`: FMU
descriptions read, isolated children started, no FMI instance yet) and the run's options, and
returns a :class:`BoundSystem`: the time grid, the algorithm, each unit's bound inputs and
outputs (:class:`UnitBinding`), the connections, the record selection, the variable-level
direct-feedthrough graph and its algebraic loops.  Everything wrong is refused here, before
anything runs: unknown names (with suggestions), types, causalities, units, bindings, integer
ranges, loops the algorithm cannot run, capabilities it needs.  The run
(:class:`~vrtcosim.engine.execution.Execution`) owns the lifecycle.
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

from vrtcosim.engine.algorithms import DEFAULT_ALGORITHM, Algorithm, make_algorithm
from vrtcosim.engine.graph import find_cycle, tarjan, topological_order
from vrtcosim.engine.plan import Rate, StepPlan, UnitStep, make_recorder
from vrtcosim.system import Connection, Experiment, System, SystemError_, suggest
from vrtcosim.units.api import NS, Unit, VarInfo, to_ns
from vrtcosim.units.fmu import check_settable, convert
from vrtcosim.units.registry import make_unit

#: default record interval [s] (rounded to a multiple of the step; at least one step)
DEFAULT_INTERVAL = 0.01


@dataclass
class Manipulator:
    """Override a value before it is used (fault injection, libcosim style).

    ``target`` is ``"unit.variable"``: an input (``fn`` is applied to the value
    the master is about to set, just before the unit steps) or an output
    (applied right after the master reads it, so every consumer and the
    recorder see the override).  ``fn(t_s, value) -> value``; ``t_s`` is the
    start of the step being computed (for outputs read after a step: its end).
    """

    target: str
    fn: Callable[[float, float], float]


@dataclass
class UnitBinding:
    """One unit as bound: its variables, parameter values, bound inputs/outputs, rate and buffers.

    ``ibuf``/``obuf``/``capi`` are filled when the run instantiates the unit (``None`` before).
    """

    name: str
    unit: Unit
    decl: Any
    vars: Dict[str, VarInfo]
    params: Dict[str, Any]
    inputs: List[str] = field(default_factory=list)  # bound, in order
    outputs: List[str] = field(default_factory=list)
    m: int = 1
    ibuf: Any = None
    obuf: Any = None
    capi: Any = None


def _same_unit(a: str, b: str) -> bool:
    return (not a) or (not b) or a == b


def make_units(system: System, given: Optional[Dict[str, Unit]] = None, fmu_dir=None, isolate: bool = False,
               timeout: Optional[float] = None,
               sink: Optional[Callable[[str, int, str], None]] = None) -> Dict[str, Unit]:
    """The unit objects of ``system`` in declaration order (``given`` ones reused); no FMI instance yet.

    Isolated units first: their child processes fork before anything is loaded here.  ``sink``
    becomes the message sink of every unit that has none.  On an error the units made are freed.
    """
    given = dict(given or {})
    if not system.units:
        raise SystemError_(f"system '{system.name}' has no units")
    for name in given:
        if name not in system.units:
            raise SystemError_(f"unit '{name}' given but not in system '{system.name}'{suggest(name, system.units)}")
    decls = list(system.units.values())
    first = [d for d in decls if (isolate or d.isolated) and d.name not in given]
    rest = [d for d in decls if d not in first]
    made: Dict[str, Unit] = {}
    try:
        for d in first + rest:
            if d.step_multiple < 1 or int(d.step_multiple) != d.step_multiple:
                raise SystemError_(f"unit '{d.name}': step_multiple must be a positive integer")
            u = given.get(d.name) or make_unit(d, fmu_dir, isolate, timeout)
            made[d.name] = u
            if sink is not None and u.message_sink is None:
                u.set_message_sink(sink)  # the FMU's warnings and errors reach the user as they happen
    except BaseException:
        for name, u in made.items():
            try:
                u.free()
            except Exception as e:  # noqa: BLE001 - the first error is the one raised; this one is said
                print(f"vrtcosim: while giving up, unit '{name}' could not be freed: {e}", file=sys.stderr)
        raise
    return {d.name: made[d.name] for d in decls}


def time_grid(start: float, stop: float, step: float) -> Tuple[int, int, int, int]:
    """(start_ns, stop_ns, h_ns, K) of an experiment, refused unless finite, positive and on the grid."""
    for nm, v in (("start", start), ("stop", stop), ("step", step)):
        if not math.isfinite(v):
            raise SystemError_(f"experiment {nm} time {v!r} must be finite")
    start_ns = to_ns(start)
    stop_ns = to_ns(stop)
    h_ns = to_ns(step)
    if h_ns <= 0:
        raise SystemError_(f"step {step!r} s must be > 0 (and at least 1 ns)")
    if stop_ns <= start_ns:
        raise SystemError_(f"stop time {stop!r} s must be after the start time {start!r} s")
    span = stop_ns - start_ns
    K, rem = divmod(span, h_ns)
    if rem:
        lo = (start_ns + K * h_ns) / NS
        hi = (start_ns + (K + 1) * h_ns) / NS
        raise SystemError_(f"stop time {stop!r} s is not on the step grid start + k*{step!r} s "
                           f"(use {lo!r} or {hi!r})")
    return start_ns, stop_ns, h_ns, K


def algorithm_of(experiment: Experiment, algorithm=None) -> Tuple[Algorithm, str]:
    """The algorithm a run uses and where it came from: "option" (given), the experiment's
    ``algorithm_source`` (an SSP annotation: "ssp"), "experiment" (set on the system), "default"."""
    alg = make_algorithm(algorithm if algorithm is not None else experiment.algorithm)
    if algorithm is not None:
        return alg, "option"
    if experiment.algorithm_source:
        return alg, experiment.algorithm_source
    return alg, "default" if alg == make_algorithm(DEFAULT_ALGORITHM) else "experiment"


class BoundSystem:
    """A system checked and bound for one run (see the module's docstring); no unit runs here.

    Public: ``system``, ``algorithm`` (an :class:`Algorithm`), ``algorithm_source``, the grid
    (``start``/``stop``/``step_size`` [s], ``start_ns``/``stop_ns``/``h_ns``, ``K`` steps),
    ``units`` (name -> :class:`UnitBinding`, declaration order), ``connections``,
    ``manipulators``, ``record``, ``n_rec``/``interval``, ``order``, ``loops`` (named),
    ``real_time`` (a unit needs it), ``parameter_sources`` ((unit, var) -> system parameter).
    """

    def __init__(self, system: System, units: Dict[str, Unit], *, algorithm: Algorithm, algorithm_source: str,
                 start: float, stop: float, step: float, order: Optional[Sequence[str]] = None,
                 record: Optional[Sequence[str]] = None, interval: Optional[float] = None,
                 manipulators: Sequence[Manipulator] = (), real_time: bool = False):
        self.system = system
        self.algorithm, self.algorithm_source = algorithm, algorithm_source
        self.start, self.stop, self.step_size = float(start), float(stop), float(step)
        self._check_experiment()
        self._order_override = list(order) if order is not None else None
        self.manipulators = list(manipulators)
        self.real_time = bool(real_time)
        self.loops: List[str] = []
        self.looped: set = set()
        self.units: Dict[str, UnitBinding] = {
            n: UnitBinding(n, u, system.units[n], dict(u.variables()), {}, m=int(system.units[n].step_multiple))
            for n, u in units.items()}
        self._validate(record, interval)
        for p in self.units.values():  # FMI 2.0 Integer is 32-bit: never wrap a value silently
            for k, v in p.params.items():
                vi = p.vars.get(k)
                if (vi is not None and vi.type in ("Integer", "Enumeration") and isinstance(v, int)
                        and not isinstance(v, bool) and not -2**31 <= v <= 2**31 - 1):
                    raise SystemError_(f"'{p.name}.{k}' = {v!r} is outside the FMI 2.0 Integer range "
                                       f"[-2147483648, 2147483647]")

    def reader(self, path: str) -> Callable[[], float]:
        """A zero-argument function returning the current value of a bound variable (after instantiation)."""
        u, v, var = self.var(path, "variable")
        p = self.units[u]
        if v in p.outputs and var.causality != "input":
            buf, i = p.obuf, p.outputs.index(v)
        elif v in p.inputs:
            buf, i = p.ibuf, p.inputs.index(v)
        else:
            unit = p.unit
            return lambda: unit.get_value(v)
        if buf is None:
            raise RuntimeError("Execution.reader: call initialize() first")
        return lambda: buf[i]

    def parameter_changes(self, parameters: Dict[str, Any]) -> Dict[Tuple[str, str], Any]:
        """``{"unit.variable": value}`` checked and converted; a bound one stops following its system parameter."""
        changes = {}
        for path, value in parameters.items():
            u, v, var = self.var(path, "parameter")
            try:
                changes[(u, v)] = convert(u, check_settable(u, self.units[u].vars, v), value)
            except ValueError as e:
                raise SystemError_(str(e)) from None
            self.parameter_sources.pop((u, v), None)
        return changes

    def set_stop(self, stop: float) -> None:
        """A new stop time on the same grid (refused, nothing changed, if it is not on it)."""
        old = (self.stop, self.stop_ns, self.K)
        self.stop = float(stop)
        try:
            self._check_experiment()
        except SystemError_:
            self.stop, self.stop_ns, self.K = old
            raise

    def _check_experiment(self):
        self.start_ns, self.stop_ns, self.h_ns, self.K = time_grid(self.start, self.stop, self.step_size)

    def var(self, path: str, what: str) -> Tuple[str, str, VarInfo]:
        """``"unit.variable"`` -> (unit, variable, VarInfo); refused naming ``what`` and the near names."""
        if not isinstance(path, str) or "." not in path:
            raise SystemError_(f"{what} {path!r} must be 'unit.variable'")
        u, v = path.split(".", 1)
        p = self.units.get(u)
        if p is None:
            raise SystemError_(f"{what} '{path}': unknown unit '{u}'{suggest(u, self.units)}")
        var = p.vars.get(v)
        if var is None:
            raise SystemError_(f"{what} '{path}': unit '{u}' has no variable '{v}'{suggest(v, p.vars)}")
        return u, v, var

    def _validate(self, record, interval):
        sysm = self.system
        # ---- parameters: bindings of system-level parameters, then the units' own values
        self.parameter_sources: Dict[Tuple[str, str], str] = {}
        for b in sysm.bindings:
            if b.parameter not in sysm.parameters:
                raise SystemError_(f"binding of '{b.unit}.{b.variable}': unknown system parameter "
                                   f"'{b.parameter}'{suggest(b.parameter, sysm.parameters)}")
            u, v, var = self.var(f"{b.unit}.{b.variable}", "parameter binding")
            value, unit = sysm.parameters[b.parameter]
            if not _same_unit(unit or "", var.unit or ""):
                raise SystemError_(f"unit mismatch: system parameter '{b.parameter}' is in '{unit}' but "
                                   f"'{u}.{v}' is in '{var.unit}'")
            self.units[u].params[v] = value
            self.parameter_sources[(u, v)] = b.parameter
        for name, p in self.units.items():
            bound = list(p.params.items())
            p.params.clear()
            for k, val in bound + list(p.decl.parameters.items()):
                try:
                    var = check_settable(name, p.vars, k)
                    val = convert(name, var, val)
                except ValueError as e:
                    raise SystemError_(str(e)) from None
                q = self.parameter_sources.get((name, k))
                if k in p.params and q is not None and p.params[k] != val:
                    # one quantity, two values: refuse rather than silently pick one
                    raise SystemError_(f"'{name}.{k}' = {val!r} conflicts with the system parameter '{q}' = "
                                       f"{p.params[k]!r} bound to it (set '{q}' instead, or remove the binding)")
                p.params[k] = val
        # ---- connections
        seen: Dict[Tuple[str, str], Connection] = {}
        self.connections: List[Connection] = []
        for c in sysm.connections:
            su, sv, svar = self.var(c.src, "connection source")
            du, dv, dvar = self.var(c.dst, "connection destination")
            if svar.causality != "output":
                raise SystemError_(f"connection {c.src} -> {c.dst}: the source '{c.src}' is {_a(svar.causality)}, "
                                   f"not an output")
            if dvar.causality != "input":
                raise SystemError_(f"connection {c.src} -> {c.dst}: the destination '{c.dst}' is "
                                   f"{_a(dvar.causality)}, not an input")
            if svar.type != dvar.type:
                raise SystemError_(f"type mismatch: connection {c.src} ({svar.type}) -> {c.dst} ({dvar.type})")
            if svar.type == "String":
                raise SystemError_(f"connection {c.src} -> {c.dst}: String variables cannot be connected")
            if not _same_unit(svar.unit, dvar.unit):
                raise SystemError_(f"unit mismatch: connection {c.src} [{svar.unit}] -> {c.dst} [{dvar.unit}]")
            if (du, dv) in seen and not (c.combine == "sum" and seen[(du, dv)].combine == "sum"):
                raise SystemError_(f"input '{c.dst}' is connected twice (from '{seen[(du, dv)].src}' and '{c.src}')")
            seen.setdefault((du, dv), c)
            self.connections.append(c)
        for (du, dv), c in seen.items():  # a value set on a connected input would be overwritten silently
            p = self.units[du]
            if dv in p.decl.parameters or ((du, dv) in self.parameter_sources and dv in p.params):
                via = f" (through the system parameter '{self.parameter_sources[(du, dv)]}')" if (du, dv) in self.parameter_sources else ""
                raise SystemError_(f"cannot set '{du}.{dv}'{via}: it is an input driven by the connection from "
                                   f"'{c.src}' (remove the connection, or set a parameter instead)")
        # ---- manipulators
        for m in self.manipulators:
            u, v, var = self.var(m.target, "manipulator target")
            if var.causality not in ("input", "output") or var.type == "String":
                raise SystemError_(f"manipulator target '{m.target}' must be a numeric input or output "
                                   f"(it is {_a(var.causality)})")
            if not callable(m.fn):
                raise SystemError_(f"manipulator of '{m.target}': fn is not callable")
        # ---- recording
        if record is None:
            record = [f"{n}.{v.name}" for n, p in self.units.items() for v in p.vars.values()
                      if v.causality == "output" and v.type != "String"]
        else:
            record = [r.strip() for r in record if r and r.strip()]
        self.record: List[str] = []
        for r in record:
            u, v, var = self.var(r, "recorded variable")
            if var.type == "String":
                raise SystemError_(f"recorded variable '{r}' is a String; only numbers can be recorded")
            if r not in self.record:
                self.record.append(r)
        iv = DEFAULT_INTERVAL if interval is None else float(interval)
        if not (math.isfinite(iv) and iv > 0):
            raise SystemError_(f"record interval {interval!r} s must be > 0")
        iv_ns = to_ns(iv)
        if interval is None:
            self.n_rec = max(1, int(round(iv_ns / self.h_ns)))
        else:
            n, rem = divmod(iv_ns, self.h_ns)
            if n < 1 or rem:
                raise SystemError_(f"record interval {iv!r} s must be a positive multiple of the step "
                                   f"{self.step_size!r} s")
            self.n_rec = n
        self.interval = self.n_rec * self.h_ns / NS
        # ---- binding lists (what crosses the hot path)
        for c in self.connections:
            _add(self.units[c.src_unit].outputs, c.src_var)
            _add(self.units[c.dst_unit].inputs, c.dst_var)
        for m in self.manipulators:
            u, v, var = self.var(m.target, "manipulator target")
            _add(self.units[u].inputs if var.causality == "input" else self.units[u].outputs, v)
        for r in self.record:
            u, v, var = self.var(r, "recorded variable")
            _add(self.units[u].inputs if var.causality == "input" else self.units[u].outputs, v)
        # ---- algebraic loops, then the order
        self._check_loops()
        names = list(self.units)
        if self._order_override is not None:
            order = list(self._order_override)
            for n in order:
                if n not in self.units:
                    raise SystemError_(f"experiment order: unknown unit '{n}'{suggest(n, self.units)}")
            missing = [n for n in names if n not in order]
            dup = {n for n in order if order.count(n) > 1}
            if missing or dup:
                raise SystemError_("experiment order must list every unit once"
                                   + (f"; missing: {', '.join(missing)}" if missing else "")
                                   + (f"; repeated: {', '.join(sorted(dup))}" if dup else ""))
            self.order = order
        else:
            self.order = self.algorithm.order(names, [(c.src_unit, c.dst_unit) for c in self.connections])
        if any(getattr(p.unit, "real_time", False) for p in self.units.values()):
            self.real_time = True
        self._check_capabilities()

    def _check_capabilities(self):
        """What the algorithm declares it cannot do, refused before anything runs, naming the cause."""
        alg = self.algorithm
        if alg.needs_state:  # first: hardware is refused for what it cannot do at all, not for its pacing
            self.check_state_units()
        if self.real_time and not alg.real_time:
            hw = [n for n, p in self.units.items() if getattr(p.unit, "real_time", False)]
            why = f" (unit '{hw[0]}' needs real time)" if hw else ""
            raise SystemError_(f"algorithm '{alg.name}' cannot run paced in real time{why}: its iterations per "
                               f"step are not bounded in time (use gauss-seidel or jacobi)")
        if not alg.multi_rate:
            multi = [f"{n} (step_multiple {p.m})" for n, p in self.units.items() if p.m != 1]
            if multi:
                raise SystemError_(f"algorithm '{alg.name}' runs single-rate systems only: {', '.join(multi)}")

    def check_state_units(self):
        """Every unit can save and restore its state (asked again after initialization)."""
        alg = self.algorithm
        for n, p in self.units.items():
            if not p.unit.can_save_state:
                kind = "hardware" if getattr(p.unit, "real_time", False) else type(p.unit).__name__
                raise SystemError_(f"algorithm '{alg.name}' rolls units back to a saved state, but unit '{n}' "
                                   f"({kind}) cannot save and restore its state")

    def _feedthrough(self, p: UnitBinding, out: str) -> Sequence[str]:
        d = p.vars[out].depends
        ins = [v.name for v in p.vars.values() if v.causality == "input"]
        return ins if d is None else [x for x in d if x in p.vars]

    def _var_graph(self):
        """Variable-level direct-feedthrough graph over bound variables: node (unit, var)."""
        succ: Dict[Tuple[str, str], List[Tuple[str, str]]] = {}
        nodes: List[Tuple[str, str]] = []
        for n, p in self.units.items():
            for v in p.inputs:
                nodes.append((n, v))
            for v in p.outputs:
                nodes.append((n, v))
        for n in nodes:
            succ[n] = []
        for c in self.connections:
            succ[(c.src_unit, c.src_var)].append((c.dst_unit, c.dst_var))
        for n, p in self.units.items():
            for o in p.outputs:
                if p.vars[o].causality != "output":
                    continue
                for i in self._feedthrough(p, o):
                    if (n, i) in succ:
                        succ[(n, i)].append((n, o))
        return nodes, succ

    def _check_loops(self):
        nodes, succ = self._var_graph()
        loops = []
        for comp in tarjan(nodes, succ):
            if len(comp) == 1 and comp[0] not in succ.get(comp[0], ()):
                continue
            decl = list(self.units)
            outs = [n for n in comp if self.units[n[0]].vars[n[1]].causality == "output"]
            start = min(outs or comp, key=lambda n: (decl.index(n[0]), n[1]))
            cyc = find_cycle(comp, succ, start)
            named = [f"{u}.{v}" for u, v in cyc if self.units[u].vars[v].causality == "output"] or \
                    [f"{u}.{v}" for u, v in cyc]
            loops.append(" -> ".join(named + [named[0]]))
        self.loops = loops
        if loops and not self.algorithm.handles_loops:
            raise SystemError_("algebraic loop: " + loops[0]
                               + (f" (and {len(loops) - 1} more: " + "; ".join(loops[1:]) + ")" if len(loops) > 1
                                  else "")
                               + " (direct feedthrough all the way round; break it with a unit whose output "
                                 "depends on its state only, or run it with --algorithm fixed-point)")
        self.graph_nodes, self.graph_succ = nodes, succ
        self.looped = {n for comp in tarjan(nodes, succ) for n in comp
                        if len(comp) > 1 or n in succ.get(n, ())}

    # ------------------------------------------------------------ for the run
    def variable_order(self):
        """The bound variables in direct-feedthrough order (acyclic graphs)."""
        return topological_order(self.graph_nodes, self.graph_succ)

    def manipulator_maps(self):
        """((unit, input index) -> [fn], (unit, output index) -> [fn])."""
        man_in: Dict[Tuple[str, int], List[Callable]] = {}
        man_out: Dict[Tuple[str, int], List[Callable]] = {}
        for m in self.manipulators:
            u, v, var = self.var(m.target, "manipulator target")
            p = self.units[u]
            if var.causality == "input":
                man_in.setdefault((u, p.inputs.index(v)), []).append(m.fn)
            else:
                man_out.setdefault((u, p.outputs.index(v)), []).append(m.fn)
        return man_in, man_out

    def step_plan(self, flag: List[int], base_inputs: Dict[Tuple[str, int], Any], callbacks: Sequence[Callable] = (),
                  execution: Any = None, pace: Optional[Callable[[int], None]] = None,
                  stats: Optional[Dict[str, Any]] = None) -> StepPlan:
        """The step plan of a run: units in the algorithm's order, their copies, rates and hooks."""
        man_in, man_out = self.manipulator_maps()
        steps = []
        for n in self.order:
            p = self.units[n]
            split = self.algorithm.overlaps_isolated and p.capi is None and hasattr(p.unit, "step_begin")
            u = UnitStep(n, p.unit, p.ibuf, p.obuf, Rate(p.m, self.h_ns, self.K), capi=p.capi, split=split,
                         inputs=tuple(p.inputs))
            src_of: Dict[str, List[Connection]] = {}
            for c in self.connections:
                if c.dst_unit == n:
                    src_of.setdefault(c.dst_var, []).append(c)
            for j, v in enumerate(p.inputs):
                cs, fns = src_of.get(v, ()), man_in.get((n, j), ())
                if len(cs) > 1:  # a summing connection: the loops add the terms in declaration order
                    terms = tuple((self.units[c.src_unit].obuf, self.units[c.src_unit].outputs.index(c.src_var))
                                  for c in cs)
                    u.sums.append((j, terms))
                    if fns:
                        u.man_in.append((j, p.ibuf, j, list(fns)))
                    continue
                if cs:
                    sp = self.units[cs[0].src_unit]
                    src, si = sp.obuf, sp.outputs.index(cs[0].src_var)
                elif fns:
                    src, si = None, base_inputs[(n, j)]
                else:
                    continue
                if fns:
                    u.man_in.append((j, src, si, list(fns)))
                else:
                    u.copies.append((j, src, si))
            u.man_out = [(j, list(fns)) for (un, j), fns in sorted(man_out.items()) if un == n]
            steps.append(u)
        return StepPlan(steps, self.start_ns, self.h_ns, self.K, flag, tuple(callbacks), execution, pace,
                        stats=stats if stats is not None else {})

    def recorder(self, rows: list) -> Callable[[int], None]:
        """``record(t_ns)`` appending the record selection's values to ``rows``."""
        cols = []
        for r in self.record:
            u, v, var = self.var(r, "recorded variable")
            p = self.units[u]
            cols.append((p.ibuf, p.inputs.index(v)) if var.causality == "input" else (p.obuf, p.outputs.index(v)))
        return make_recorder(rows, cols)


def _a(word: str) -> str:
    return ("an " if word[:1] in "aeiou" else "a ") + word


def _add(lst: List[str], v: str):
    if v not in lst:
        lst.append(v)


def bind(system: System, units: Dict[str, Unit], *, start: Optional[float] = None, stop: Optional[float] = None,
         step: Optional[float] = None, algorithm=None, order: Optional[Sequence[str]] = None,
         record: Optional[Sequence[str]] = None, interval: Optional[float] = None,
         manipulators: Sequence[Manipulator] = (), real_time: bool = False) -> BoundSystem:
    """``system`` with ``units`` (:func:`make_units`) checked for one run; the options override its experiment."""
    ex = system.experiment or Experiment()
    alg, source = algorithm_of(ex, algorithm)
    if order is None and ex.order:
        order = list(ex.order)
    return BoundSystem(system, units, algorithm=alg, algorithm_source=source,
                       start=ex.start if start is None else start, stop=ex.stop if stop is None else stop,
                       step=ex.step if step is None else step, order=order, record=record, interval=interval,
                       manipulators=manipulators, real_time=real_time)
