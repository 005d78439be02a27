"""The master algorithm: step the units of a :class:`~vrtcosim.system.System` together.

More: docs/internals.md, section ``vrtcosim.engine.execution``.
"""
from __future__ import annotations

import gc
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from vrtcosim import __version__
from vrtcosim.engine.algorithms import ALGORITHMS, DEFAULT_ALGORITHM
from vrtcosim.engine.algorithms import algorithm as make_algorithm
from vrtcosim.engine.graph import find_cycle, tarjan, topological_order
from vrtcosim.engine.pacing import Pacer
from vrtcosim.engine.plan import Rate, StepPlan, UnitStep, make_recorder
from vrtcosim.engine.provenance import cleanup_error
from vrtcosim.engine.recording import CsvWriter, Sidecar, check_run_output, git_revision, sidecar_path, to_structured
from vrtcosim.system import Connection, Experiment, System, SystemError_, suggest
from vrtcosim.units.api import NS, Unit, UnitError, VarInfo, to_ns
from vrtcosim.units.fmu import check_settable, convert
from vrtcosim.units.registry import make_unit

#: default record interval [s] (rounded to a multiple of the step; at least one step)
DEFAULT_INTERVAL = 0.01


class Interrupted(KeyboardInterrupt):
    """Ctrl-C stopped the run at the end of a step; ``.result`` holds the rows so far."""

    def __init__(self, message: str, result=None):
        super().__init__(message)
        self.result = result


class Terminated(Interrupted):
    """SIGTERM or SIGHUP stopped the run (handled like Ctrl-C); ``.signum`` is the signal."""

    def __init__(self, message: str, result=None, signum: int = signal.SIGTERM):
        super().__init__(message, result)
        self.signum = signum


#: signals handled like Ctrl-C: flag -> (signal, outcome)
_SIGNALS = {1: ("SIGINT", "interrupted"), 3: ("SIGTERM", "terminated"), 4: ("SIGHUP", "terminated")}
_FLAG_OF = {signal.SIGINT: 1, signal.SIGTERM: 3, signal.SIGHUP: 4}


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


# ================================================================= execution
@dataclass
class _UnitPlan:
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


class Execution:
    """One run of a system: validate, set up, initialize, step, record, free.

    Construction validates everything (unknown names with suggestions, types,
    causalities, units, algebraic loops, the time grid) and creates the unit
    objects (child processes for isolated units, nothing instantiated yet).
    :meth:`initialize` instantiates and initializes; :meth:`run` steps to the
    stop time; :meth:`close` frees.  ``with Execution(...) as ex: ex.run()``.

    ``units``: ready Unit objects by name, used instead of building them from
    the declarations (reuse of instances across runs: pass them and call
    ``Execution.reset`` or restore states).
    """

    def __init__(self, system: System, *, fmu_dir=None, stop: Optional[float] = None, step: Optional[float] = None,
                 start: Optional[float] = None, algorithm: Optional[str] = None,
                 order: Optional[Sequence[str]] = None, record: Optional[Sequence[str]] = None,
                 interval: Optional[float] = None, output=None, callbacks: Sequence[Callable] = (),
                 observers: Sequence[Any] = (), manipulators: Sequence[Manipulator] = (),
                 real_time: bool = False, rtf: float = 1.0, pacer=None, isolate: bool = False,
                 progress: bool = False, units: Optional[Dict[str, Unit]] = None,
                 handle_sigint: bool = True, timeout: Optional[float] = None, log: Optional[Callable] = None,
                 extra_provenance: Optional[Dict[str, Any]] = None, keep_units: bool = False,
                 inputs: Sequence[Any] = (), phase_hook: Optional[Callable[[str], None]] = None):
        self.system = system
        ex = system.experiment or Experiment()
        self.start = float(ex.start if start is None else start)
        self.stop = float(ex.stop if stop is None else stop)
        self.step_size = float(ex.step if step is None else step)
        self.algorithm = (algorithm or ex.algorithm or DEFAULT_ALGORITHM).lower().replace("_", "-")
        self._order_override = list(order) if order is not None else (list(ex.order) if ex.order else None)
        self.fmu_dir = fmu_dir
        self.output = None if output is None else Path(output)
        self.callbacks = list(callbacks)
        self.observers = list(observers)
        self.manipulators = list(manipulators)
        self.real_time = bool(real_time)
        self.rtf = float(rtf)
        self.pacer = pacer
        self.progress = progress
        self.handle_sigint = handle_sigint
        self.log = log
        self.extra_provenance = dict(extra_provenance or {})
        self.keep_units = bool(keep_units)
        #: files the run reads (system file, parameter file): never its output
        self.inputs = [Path(i) for i in inputs if i is not None]
        #: called with the name of each phase of :meth:`run` ('open-output', 'initialize', 'loop', 'finish')
        self.phase_hook = phase_hook
        self.cleanup_errors: List[Dict[str, Any]] = []
        self._sidecar: Optional[Sidecar] = None
        self._in_loop = False
        self._reset_pending = False
        self._overrides: Dict[Tuple[str, str], Any] = {}
        self.outcome = "created"
        self.message: Optional[str] = None
        self.result: Optional[np.ndarray] = None
        self.wall_time: Optional[float] = None
        self.realtime_summary: Optional[Dict[str, Any]] = None
        self.k = 0
        self._rows: List[tuple] = []
        self._initialized = False
        self._closed = False
        self._plans: Dict[str, _UnitPlan] = {}
        self._flag = [0]
        self._echoed: Dict[str, int] = {}
        self._check_experiment()
        try:
            self._build_units(units or {}, isolate, timeout)
            self._validate(record, interval)
            for p in self._plans.values():  # FMI 2.0 Integer is 32-bit: never wrap a value silently
                for k, v in p.params.items():
                    vi = p.vars.get(k)
                    if (vi is not None and vi.type in ("Integer", "Enumeration") and isinstance(v, int)
                            and not isinstance(v, bool) and not -2**31 <= v <= 2**31 - 1):
                        raise SystemError_(f"'{p.name}.{k}' = {v!r} is outside the FMI 2.0 Integer range "
                                           f"[-2147483648, 2147483647]")
        except BaseException:
            self._free_units()
            raise

    # ----------------------------------------------------------- validation
    def _check_experiment(self):
        if self.algorithm not in ALGORITHMS:
            raise SystemError_(f"unknown algorithm '{self.algorithm}'{suggest(self.algorithm, ALGORITHMS)} "
                               f"(choose from {', '.join(ALGORITHMS)})")
        self._algorithm = make_algorithm(self.algorithm)
        for nm, v in (("start", self.start), ("stop", self.stop), ("step", self.step_size)):
            if not math.isfinite(v):
                raise SystemError_(f"experiment {nm} time {v!r} must be finite")
        self.start_ns = to_ns(self.start)
        self.stop_ns = to_ns(self.stop)
        self.h_ns = to_ns(self.step_size)
        if self.h_ns <= 0:
            raise SystemError_(f"step {self.step_size!r} s must be > 0 (and at least 1 ns)")
        if self.stop_ns <= self.start_ns:
            raise SystemError_(f"stop time {self.stop!r} s must be after the start time {self.start!r} s")
        span = self.stop_ns - self.start_ns
        self.K, rem = divmod(span, self.h_ns)
        if rem:
            lo = (self.start_ns + self.K * self.h_ns) / NS
            hi = (self.start_ns + (self.K + 1) * self.h_ns) / NS
            raise SystemError_(f"stop time {self.stop!r} s is not on the step grid start + k*{self.step_size!r} s "
                               f"(use {lo!r} or {hi!r})")
        if not (self.rtf > 0 and math.isfinite(self.rtf)):
            raise SystemError_(f"real-time factor {self.rtf!r} must be > 0")

    def _build_units(self, given: Dict[str, Unit], isolate: bool, timeout):
        sysm = self.system
        if not sysm.units:
            raise SystemError_(f"system '{sysm.name}' has no units")
        for name in given:
            if name not in sysm.units:
                raise SystemError_(f"unit '{name}' given but not in system '{sysm.name}'{suggest(name, sysm.units)}")
        # isolated units first: their child processes fork before anything is loaded here
        decls = list(sysm.units.values())
        first = [d for d in decls if (isolate or d.isolated) and d.name not in given]
        rest = [d for d in decls if d not in first]
        for d in first + rest:
            if d.step_multiple < 1 or int(d.step_multiple) != d.step_multiple:
                raise SystemError_(f"unit '{d.name}': step_multiple must be a positive integer")
            u = given.get(d.name) or make_unit(d, self.fmu_dir, isolate, timeout)
            if self.log is not None and hasattr(u, "_echo") and getattr(u, "_echo", None) is None:
                u._echo = self._echo  # the FMU's warnings and errors reach the user as they happen
            self._plans[d.name] = _UnitPlan(d.name, u, d, dict(u.variables()), {}, m=int(d.step_multiple))
        self._plans = {d.name: self._plans[d.name] for d in decls}  # declaration order

    MAX_ECHO = 10  # per unit

    def _echo(self, unit: str, status: int, text: str):
        """Show an FMU's warnings through ``log`` as they come (the first MAX_ECHO per unit; all are counted).

        Errors are not echoed: they end the run, and the UnitError carries their text.
        """
        if status != 1:
            return
        n = self._echoed.get(unit, 0) + 1
        self._echoed[unit] = n
        label = ("OK", "warning", "discard", "error", "fatal", "pending")[status] if 0 <= status < 6 else status
        if n <= self.MAX_ECHO:
            self.log(f"{unit}: FMU {label}: {' '.join(text.split())}")
        elif n == self.MAX_ECHO + 1:
            self.log(f"{unit}: further FMU messages not shown (counted in the sidecar JSON)")

    def _var(self, path: str, what: str) -> Tuple[str, str, VarInfo]:
        if not isinstance(path, str) or "." not in path:
            raise SystemError_(f"{what} {path!r} must be 'unit.variable'")
        u, v = path.split(".", 1)
        p = self._plans.get(u)
        if p is None:
            raise SystemError_(f"{what} '{path}': unknown unit '{u}'{suggest(u, self._plans)}")
        var = p.vars.get(v)
        if var is None:
            raise SystemError_(f"{what} '{path}': unit '{u}' has no variable '{v}'{suggest(v, p.vars)}")
        return u, v, var

    def _validate(self, record, interval):
        sysm = self.system
        # ---- parameters: bindings of system-level parameters, then the units' own values
        self._bound: Dict[Tuple[str, str], str] = {}
        for b in sysm.bindings:
            if b.parameter not in sysm.parameters:
                raise SystemError_(f"binding of '{b.unit}.{b.variable}': unknown system parameter "
                                   f"'{b.parameter}'{suggest(b.parameter, sysm.parameters)}")
            u, v, var = self._var(f"{b.unit}.{b.variable}", "parameter binding")
            value, unit = sysm.parameters[b.parameter]
            if not _same_unit(unit or "", var.unit or ""):
                raise SystemError_(f"unit mismatch: system parameter '{b.parameter}' is in '{unit}' but "
                                   f"'{u}.{v}' is in '{var.unit}'")
            self._plans[u].params[v] = value
            self._bound[(u, v)] = b.parameter
        for name, p in self._plans.items():
            bound = list(p.params.items())
            p.params.clear()
            for k, val in bound + list(p.decl.parameters.items()):
                try:
                    var = check_settable(name, p.vars, k)
                    val = convert(name, var, val)
                except ValueError as e:
                    raise SystemError_(str(e)) from None
                q = self._bound.get((name, k))
                if k in p.params and q is not None and p.params[k] != val:
                    # one quantity, two values: refuse rather than silently pick one
                    raise SystemError_(f"'{name}.{k}' = {val!r} conflicts with the system parameter '{q}' = "
                                       f"{p.params[k]!r} bound to it (set '{q}' instead, or remove the binding)")
                p.params[k] = val
        # ---- connections
        seen: Dict[Tuple[str, str], Connection] = {}
        self.connections: List[Connection] = []
        for c in sysm.connections:
            su, sv, svar = self._var(c.src, "connection source")
            du, dv, dvar = self._var(c.dst, "connection destination")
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
            p = self._plans[du]
            if dv in p.decl.parameters or ((du, dv) in self._bound and dv in p.params):
                via = f" (through the system parameter '{self._bound[(du, dv)]}')" if (du, dv) in self._bound else ""
                raise SystemError_(f"cannot set '{du}.{dv}'{via}: it is an input driven by the connection from "
                                   f"'{c.src}' (remove the connection, or set a parameter instead)")
        # ---- manipulators
        for m in self.manipulators:
            u, v, var = self._var(m.target, "manipulator target")
            if var.causality not in ("input", "output") or var.type == "String":
                raise SystemError_(f"manipulator target '{m.target}' must be a numeric input or output "
                                   f"(it is {_a(var.causality)})")
            if not callable(m.fn):
                raise SystemError_(f"manipulator of '{m.target}': fn is not callable")
        # ---- recording
        if record is None:
            record = [f"{n}.{v.name}" for n, p in self._plans.items() for v in p.vars.values()
                      if v.causality == "output" and v.type != "String"]
        else:
            record = [r.strip() for r in record if r and r.strip()]
        self.record: List[str] = []
        for r in record:
            u, v, var = self._var(r, "recorded variable")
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
            _add(self._plans[c.src_unit].outputs, c.src_var)
            _add(self._plans[c.dst_unit].inputs, c.dst_var)
        for m in self.manipulators:
            u, v, var = self._var(m.target, "manipulator target")
            _add(self._plans[u].inputs if var.causality == "input" else self._plans[u].outputs, v)
        for r in self.record:
            u, v, var = self._var(r, "recorded variable")
            _add(self._plans[u].inputs if var.causality == "input" else self._plans[u].outputs, v)
        # ---- algebraic loops, then the order
        self._check_loops()
        names = list(self._plans)
        if self._order_override is not None:
            order = list(self._order_override)
            for n in order:
                if n not in self._plans:
                    raise SystemError_(f"experiment order: unknown unit '{n}'{suggest(n, self._plans)}")
            missing = [n for n in names if n not in order]
            dup = {n for n in order if order.count(n) > 1}
            if missing or dup:
                raise SystemError_("experiment order must list every unit once"
                                   + (f"; missing: {', '.join(missing)}" if missing else "")
                                   + (f"; repeated: {', '.join(sorted(dup))}" if dup else ""))
            self.order = order
        else:
            self.order = self._algorithm.order(names, [(c.src_unit, c.dst_unit) for c in self.connections])
        if any(getattr(p.unit, "real_time", False) for p in self._plans.values()):
            self.real_time = True

    def _feedthrough(self, p: _UnitPlan, out: str) -> Sequence[str]:
        d = p.vars[out].depends
        ins = [v.name for v in p.vars.values() if v.causality == "input"]
        return ins if d is None else [x for x in d if x in p.vars]

    def _var_graph(self):
        """Variable-level direct-feedthrough graph over bound variables: node (unit, var)."""
        succ: Dict[Tuple[str, str], List[Tuple[str, str]]] = {}
        nodes: List[Tuple[str, str]] = []
        for n, p in self._plans.items():
            for v in p.inputs:
                nodes.append((n, v))
            for v in p.outputs:
                nodes.append((n, v))
        for n in nodes:
            succ[n] = []
        for c in self.connections:
            succ[(c.src_unit, c.src_var)].append((c.dst_unit, c.dst_var))
        for n, p in self._plans.items():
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
            decl = list(self._plans)
            outs = [n for n in comp if self._plans[n[0]].vars[n[1]].causality == "output"]
            start = min(outs or comp, key=lambda n: (decl.index(n[0]), n[1]))
            cyc = find_cycle(comp, succ, start)
            named = [f"{u}.{v}" for u, v in cyc if self._plans[u].vars[v].causality == "output"] or \
                    [f"{u}.{v}" for u, v in cyc]
            loops.append(" -> ".join(named + [named[0]]))
        if loops:
            raise SystemError_("algebraic loop: " + loops[0]
                               + (f" (and {len(loops) - 1} more: " + "; ".join(loops[1:]) + ")" if len(loops) > 1
                                  else "")
                               + " (direct feedthrough all the way round; break it with a unit whose output "
                                 "depends on its state only)")
        self._init_nodes, self._init_succ = nodes, succ

    # -------------------------------------------------------------- access
    @property
    def units(self) -> Dict[str, Unit]:
        return {n: p.unit for n, p in self._plans.items()}

    def time(self) -> float:
        """Simulation time reached [s]."""
        return (self.start_ns + self.k * self.h_ns) / NS

    def reader(self, path: str) -> Callable[[], float]:
        """A fast zero-argument function returning the current value of a bound variable."""
        u, v, var = self._var(path, "variable")
        p = self._plans[u]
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

    def value(self, path: str) -> float:
        return self.reader(path)()

    # ------------------------------------------------------------ lifecycle
    def initialize(self) -> None:
        """Set up every unit, propagate initial values, exit initialization."""
        if self._initialized:
            return
        self._wall0 = time.perf_counter()
        self.outcome = "initializing"
        try:
            if not self._reset_pending:
                for n, p in self._plans.items():
                    p.unit.setup(dict(p.params), self.start_ns, self.stop_ns)
            for n, p in self._plans.items():
                if not self._reset_pending:
                    p.unit.bind(list(p.inputs), list(p.outputs))
                    p.capi = p.unit.c_api()
                    if p.capi is not None:
                        p.ibuf, p.obuf = p.capi.in_buf, p.capi.out_buf
                    else:
                        p.ibuf, p.obuf = [0.0] * len(p.inputs), [0.0] * len(p.outputs)
                for j, v in enumerate(p.inputs):
                    var = p.vars[v]
                    x = p.params.get(v, var.start)
                    try:
                        p.ibuf[j] = float(x if x is not None else 0.0)
                    except (TypeError, ValueError):
                        p.ibuf[j] = 0.0
            if hasattr(self, "_base_inputs"):
                del self._base_inputs
            self._propagate()
            for n, p in self._plans.items():
                p.unit.exit_initialization()
            self._propagate()
        except BaseException as e:
            self._fail_cleanup(e)
            raise
        self._reset_pending = False
        self._initialized = True
        self.outcome = "initialized"

    def _propagate(self):
        """Initial values in direct-feedthrough dependency order (variable level)."""
        order = self._topo_vars()
        t0 = self.start / 1.0
        man_in, man_out = self._manip_maps()
        src_of: Dict[Tuple[str, str], List[Tuple[str, str]]] = {}
        for c in self.connections:
            src_of.setdefault((c.dst_unit, c.dst_var), []).append((c.src_unit, c.src_var))
        if not hasattr(self, "_base_inputs"):
            self._base_inputs = {(n, j): p.ibuf[j] for n, p in self._plans.items() for j in range(len(p.inputs))}
        for (u, v) in order:
            p = self._plans[u]
            if v in p.inputs and p.vars[v].causality == "input":
                j = p.inputs.index(v)
                srcs = src_of.get((u, v))
                if srcs:
                    vals = [self._plans[su].obuf[self._plans[su].outputs.index(sv)] for su, sv in srcs]
                    p.ibuf[j] = vals[0] if len(vals) == 1 else sum(vals)
                elif man_in.get((u, j)):
                    p.ibuf[j] = self._base_inputs[(u, j)]
                for fn in man_in.get((u, j), ()):
                    p.ibuf[j] = fn(t0, p.ibuf[j])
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
        for p in self._plans.values():  # every unit's outputs, also those no one reads yet
            if p.outputs:
                vals = p.unit.get_outputs()
                if vals is not p.obuf:
                    p.obuf[:] = list(vals)
                for j in range(len(p.outputs)):
                    for fn in man_out.get((p.name, j), ()):
                        p.obuf[j] = fn(t0, p.obuf[j])

    def _topo_vars(self):
        return topological_order(self._init_nodes, self._init_succ)

    def _manip_maps(self):
        man_in: Dict[Tuple[str, int], List[Callable]] = {}
        man_out: Dict[Tuple[str, int], List[Callable]] = {}
        for m in self.manipulators:
            u, v, var = self._var(m.target, "manipulator target")
            p = self._plans[u]
            if var.causality == "input":
                man_in.setdefault((u, p.inputs.index(v)), []).append(m.fn)
            else:
                man_out.setdefault((u, p.outputs.index(v)), []).append(m.fn)
        return man_in, man_out

    # ------------------------------------------------------------- the loop
    def _plan(self) -> StepPlan:
        """The step plan of this run: units in order, their copies, rates and hooks."""
        man_in, man_out = self._manip_maps()
        steps = []
        for n in self.order:
            p = self._plans[n]
            split = self._algorithm.name == "jacobi" and p.capi is None and hasattr(p.unit, "step_begin")
            u = UnitStep(n, p.unit, p.ibuf, p.obuf, Rate(p.m, self.h_ns, self.K), capi=p.capi, split=split)
            src_of: Dict[str, List[Connection]] = {}
            for c in self.connections:
                if c.dst_unit == n:
                    src_of.setdefault(c.dst_var, []).append(c)
            for j, v in enumerate(p.inputs):
                cs, fns = src_of.get(v, ()), man_in.get((n, j), ())
                if len(cs) > 1:  # a summing connection: the loops add the terms in declaration order
                    terms = tuple((self._plans[c.src_unit].obuf, self._plans[c.src_unit].outputs.index(c.src_var))
                                  for c in cs)
                    u.sums.append((j, terms))
                    if fns:
                        u.man_in.append((j, p.ibuf, j, list(fns)))
                    continue
                if cs:
                    sp = self._plans[cs[0].src_unit]
                    src, si = sp.obuf, sp.outputs.index(cs[0].src_var)
                elif fns:
                    src, si = None, self._base_inputs[(n, j)]
                else:
                    continue
                if fns:
                    u.man_in.append((j, src, si, list(fns)))
                else:
                    u.copies.append((j, src, si))
            u.man_out = [(j, list(fns)) for (un, j), fns in sorted(man_out.items()) if un == n]
            steps.append(u)
        pace = self._pacer.wait if self._pacer is not None else None
        return StepPlan(steps, self.start_ns, self.h_ns, self.K, self._flag, tuple(self.callbacks), self, pace)

    def _recorder(self):
        cols = []
        for r in self.record:
            u, v, var = self._var(r, "recorded variable")
            p = self._plans[u]
            cols.append((p.ibuf, p.inputs.index(v)) if var.causality == "input" else (p.obuf, p.outputs.index(v)))
        return make_recorder(self._rows, cols)

    def _make_loop(self):
        """``(run_steps(k0, k1) -> k, record(t_ns))`` for this run, from the algorithm."""
        return self._algorithm.loop(self._plan()), self._recorder()

    # ---------------------------------------------------------------- reuse
    def reset(self, parameters: Optional[Dict[str, Any]] = None, *, stop: Optional[float] = None,
              output=None) -> None:
        """Run again with the same unit instances (``keep_units=True``): reset every unit, apply changes.

        ``parameters``: ``{"unit.variable": value}`` (parameters or input start values), kept for later
        resets too.  ``stop``: a new stop time.  ``output``: a new CSV (None: no CSV).  Resetting an
        instance (fmi2Reset) is ~10x cheaper than creating it again (measured 0.3-4 ms vs 4-14 ms for
        the project's FMUs).
        """
        if not self.keep_units:
            raise RuntimeError("Execution.reset needs Execution(..., keep_units=True)")
        if self._closed:
            raise RuntimeError("this Execution is closed (its units were freed); make a new one")
        changes = {}
        for path, value in (parameters or {}).items():
            u, v, var = self._var(path, "parameter")
            try:
                changes[(u, v)] = convert(u, check_settable(u, self._plans[u].vars, v), value)
            except ValueError as e:
                raise SystemError_(str(e)) from None
            q = self._bound.get((u, v))
            if q is not None:  # a deliberate change of one bound variable: it no longer follows the design
                self._bound.pop((u, v))
        if stop is not None:
            old = self.stop
            self.stop = float(stop)
            try:
                self._check_experiment()
            except SystemError_:
                self.stop = old
                self._check_experiment()
                raise
        self._overrides.update(changes)
        for p in self._plans.values():
            p.unit.reset()
        for (u, v), val in self._overrides.items():
            self._plans[u].params[v] = val
            self._plans[u].unit.set_value(v, val)
        self.output = None if output is None else Path(output)
        self._rows = []
        self.k = 0
        self._flag[0] = 0
        self._cleaned = False
        self._initialized = False
        self._reset_pending = True
        self.result = None
        self.outcome, self.message = "reset", None

    # ------------------------------------------------------------------ run
    def _make_pacer(self):
        if not self.real_time:
            return None
        if self.pacer is not None:
            return self.pacer
        return Pacer(rtf=self.rtf)

    def run(self) -> np.ndarray:
        """Initialize if needed, step to the stop time, free every unit; return the results."""
        if self._closed:
            raise RuntimeError("this Execution is closed; make a new one")
        self._pacer = None
        writer = None
        self._t_start_wall = time.perf_counter()
        old_handlers = {}
        try:
            if self.handle_sigint and threading.current_thread() is threading.main_thread():
                for sig in _FLAG_OF:
                    old_handlers[sig] = signal.signal(sig, self._on_sigint)
            self._phase("open-output")
            if self.output is not None:
                sources = [d.source for d in self.system.units.values() if getattr(d, "source", None)]
                check_run_output(self.output, self.inputs + [Path(x) for x in sources])
                writer = CsvWriter(self.output, ["time"] + self.record)
                self._writer = writer
                if self._sidecar is not None:  # a run after a reset: the previous run's file is done
                    self._sidecar.close()
                self._sidecar = Sidecar(sidecar_path(self.output))
                self._write_sidecar("running")
            self._phase("initialize")
            self.initialize()
            self._pacer = self._make_pacer()
            if self._pacer is not None and hasattr(self._pacer, "should_stop"):  # a signal ends a pacing sleep
                self._pacer.should_stop = lambda: bool(self._flag[0])
            run_steps, record = self._make_loop()
            for ob in self.observers:
                if hasattr(ob, "on_start"):
                    ob.on_start(self)
            bar = None
            if self.progress:
                try:
                    from tqdm import tqdm

                    bar = tqdm(total=self.K, unit="step", unit_scale=True, delay=1.0, mininterval=0.5, leave=False,
                               desc=self.system.name, file=sys.stderr)
                except ImportError:  # pragma: no cover
                    bar = None
            K = self.K
            k = self.k
            self._loop = (run_steps, record, writer, bar, max(1, K // 200) if bar is not None else K)
            self._emitted = len(self._rows)
            record(self.start_ns + k * self.h_ns)
            self._phase("loop")
            self._in_loop = True
            gc_was = gc.isenabled()
            if self._pacer is not None:
                self._pacer.start(self.start_ns + k * self.h_ns)
            else:
                gc.disable()
            c0, w0 = time.process_time(), time.perf_counter()
            try:
                k = self._advance(K)
                if self._pacer is not None and not self._flag[0]:
                    self._pacer.wait(self.start_ns + k * self.h_ns)
            finally:
                self._in_loop = False
                #: wall and CPU time of the stepping loop alone (recording included, setup/teardown not)
                self.loop_wall, self.loop_cpu = time.perf_counter() - w0, time.process_time() - c0
                if self._pacer is not None:
                    self._pacer.stop()
                    self.realtime_summary = self._pacer.summary()
                elif gc_was:
                    gc.enable()
                if bar is not None:
                    bar.close()
            if self._flag[0] in _SIGNALS:
                sig, self.outcome = _SIGNALS[self._flag[0]]
                self.message = f"{self.outcome} by {sig} at t={self.time():.9g} s"
            elif self._flag[0] == 2:
                self.outcome, self.message = "stopped", f"stopped by a callback at t={self.time():.9g} s"
            else:
                self.outcome, self.message = "completed", None
            self._phase("finish")
            self._finish(writer)
        except BaseException as e:
            self._fail_cleanup(e, writer)
            raise
        finally:
            for sig, old in old_handlers.items():
                signal.signal(sig, old)
        if self.outcome == "interrupted":
            raise Interrupted(self.message, self.result)
        if self.outcome == "terminated":
            raise Terminated(self.message, self.result, getattr(signal, _SIGNALS[self._flag[0]][0]))
        return self.result

    def _phase(self, name: str) -> None:
        """Enter a named phase of :meth:`run` (tests drive start-up interrupts from ``phase_hook``)."""
        self.phase = name
        if self.phase_hook is not None:
            self.phase_hook(name)

    def _advance(self, k_end: int) -> int:
        """Step from ``self.k`` to ``k_end`` (or until stopped), recording at the record points."""
        run_steps, record, writer, bar, chunk = self._loop
        K, n_rec, k = self.K, self.n_rec, self.k
        while k < k_end:
            next_rec = (k // n_rec + 1) * n_rec
            k1 = min(next_rec, k_end, k + chunk)
            k = run_steps(k, k1)
            self.k = k
            if k == next_rec or k == K or self._flag[0]:
                record(self.start_ns + k * self.h_ns)
                new = self._rows[self._emitted:]
                self._emitted = len(self._rows)
                if writer is not None:
                    writer.add(new)
                for ob in self.observers:
                    if hasattr(ob, "on_rows"):
                        ob.on_rows(self, new)
            if bar is not None:
                bar.n = k
                bar.refresh() if (k == K) else bar.update(0)
            if self._flag[0]:
                break
        return k

    def _on_sigint(self, signum, frame):
        """SIGINT/SIGTERM/SIGHUP: stop at the end of the step (at once before the loop or the 2nd time)."""
        flag = _FLAG_OF.get(signum, 1)
        if self._flag[0] or not self._in_loop:
            self._flag[0] = self._flag[0] or flag
            sig, outcome = _SIGNALS[flag]
            msg = f"{outcome} by {sig} during {getattr(self, 'phase', 'set-up')}"
            raise Interrupted(msg) if flag == 1 else Terminated(msg, signum=signum)
        self._flag[0] = flag

    def _finish(self, writer):
        """Normal end (completed / interrupted / terminated / stopped): safe state, terminate, free, write."""
        errors = self._cleanup_calls(("safe_state", "terminate"))
        self._params_read = self._read_parameters()
        if not self.keep_units:
            self._free_units()
        self.result = to_structured(["time"] + self.record, self._rows)
        self.wall_time = time.perf_counter() - self._t_start_wall
        if writer is not None:
            writer.close()
        if self.output is not None:
            self._write_sidecar(self.outcome, self.message)
        for ob in self.observers:
            if hasattr(ob, "on_end"):
                ob.on_end(self)
        if errors and self.outcome == "completed":
            e = errors[0]
            self.outcome, self.message = "failed", str(e)
            if self.output is not None:
                self._write_sidecar(self.outcome, self.message)
            raise e

    def _cleanup_calls(self, calls, skip=None) -> List[BaseException]:
        """Call ``safe_state``/``terminate``/``free`` on every unit; each error recorded, none raised."""
        errors: List[BaseException] = []
        for call in calls:
            for p in self._plans.values():
                fatal = getattr(p.unit, "fatal", False)
                if (call == "safe_state" and fatal) or (call == "terminate" and (fatal or p.name == skip)):
                    continue  # FMI 2.0: after Error only free; after Fatal nothing
                try:
                    getattr(p.unit, call)()
                except Exception as e:  # noqa: BLE001 - recorded in the sidecar's cleanup_errors
                    errors.append(e)
                    self.cleanup_errors.append(cleanup_error(p.name, call, e))
        return errors

    def _fail_cleanup(self, exc: BaseException, writer=None):
        """Failure: every recorded row written, every unit freed (not fatal ones), sidecar says why."""
        if isinstance(exc, Terminated):
            self.outcome, self.message = "terminated", f"{exc} (t={self.time():.9g} s)"
        elif isinstance(exc, KeyboardInterrupt):
            self.outcome, self.message = "interrupted", f"interrupted at t={self.time():.9g} s"
        else:
            self.outcome = "failed"
            self.message = str(exc).strip() or type(exc).__name__
        failed = exc.unit if isinstance(exc, UnitError) else None
        if getattr(self, "_cleaned", False):
            return
        self._cleaned = True
        if not self._closed:  # a write error at the very end comes after the units were freed: never call them
            self._cleanup_calls(("safe_state", "terminate"), skip=failed)
            try:
                self._params_read = self._read_parameters(skip=failed)
            except Exception as e:  # noqa: BLE001
                self._params_read = None
                self.cleanup_errors.append(cleanup_error(None, "read parameters", e))
            self._free_units()
        self.result = to_structured(["time"] + self.record, self._rows) if hasattr(self, "record") else None
        self.wall_time = time.perf_counter() - getattr(self, "_t_start_wall", time.perf_counter())
        if writer is not None:
            try:
                writer.add(self._rows[getattr(self, "_emitted", 0):])  # rows recorded, not yet emitted (t=0)
                self._emitted = len(self._rows)
                writer.close()
            except Exception as e:  # noqa: BLE001 - the write error itself is the run's message
                self.cleanup_errors.append(cleanup_error(None, f"write {writer.path}", e))
                try:
                    writer.close()  # releases the file (its flush failed above)
                except OSError as e2:
                    self.cleanup_errors.append(cleanup_error(None, f"close {writer.path}", e2))
        if self.output is not None and self._sidecar is not None:
            try:
                self._write_sidecar(self.outcome, self.message)
            except Exception as e:  # noqa: BLE001 - the sidecar itself cannot be written
                self.cleanup_errors.append(cleanup_error(None, "write sidecar", e))
        try:
            exc.result = self.result  # type: ignore[attr-defined]
        except AttributeError:
            pass
        for ob in self.observers:
            if hasattr(ob, "on_end"):
                try:
                    ob.on_end(self)
                except Exception as e:  # noqa: BLE001
                    self.cleanup_errors.append(cleanup_error(None, f"observer {type(ob).__name__}.on_end", e))

    def _free_units(self):
        self._cleanup_calls(("free",))
        self._closed = True

    def close(self):
        if not self._closed:
            self._cleanup_calls(("safe_state",))
            self._free_units()
        if self._sidecar is not None:
            self._sidecar.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # ------------------------------------------------------------ provenance
    def _read_parameters(self, skip=None) -> Dict[str, Dict[str, Any]]:
        out: Dict[str, Dict[str, Any]] = {}
        for n, p in self._plans.items():
            vals: Dict[str, Any] = {}
            readable = n != skip and not getattr(p.unit, "fatal", False) and hasattr(p.unit, "get_value")
            for v in p.vars.values():
                if v.causality not in ("parameter", "calculatedParameter"):
                    continue
                val = p.params.get(v.name, v.start)
                if readable and self._initialized:
                    try:
                        val = p.unit.get_value(v.name)
                    except (UnitError, ValueError, TypeError):  # the declared value stands in the provenance
                        pass
                vals[v.name] = val
            out[n] = vals
        return out

    def provenance(self) -> Dict[str, Any]:
        sysm = self.system
        seeds = dict(sysm.seeds)
        params = getattr(self, "_params_read", None) or self._read_parameters()
        for n, vals in params.items():
            for k, v in vals.items():
                if "seed" in k.lower():
                    seeds[f"{n}.{k}"] = v  # the value applied (read back), not what an annotation claims
        units = {}
        for n, p in self._plans.items():
            try:
                prov = dict(p.unit.provenance())
            except Exception as e:  # noqa: BLE001
                prov = {"error": str(e)}
            prov["step_multiple"] = p.m
            units[n] = prov
        d = {
            "vrtcosim_version": __version__,
            "git_revision": git_revision(),
            "python": sys.version.split()[0],
            "system": sysm.name,
            "description": sysm.description,
            "algorithm": self.algorithm,
            "order": self.order,
            "start": self.start, "stop": self.stop, "step": self.step_size,
            "start_ns": self.start_ns, "stop_ns": self.stop_ns, "step_ns": self.h_ns,
            "record_interval": self.interval,
            "steps_done": self.k, "steps_total": self.K,
            "time_reached": self.time(),
            "real_time": self.real_time, "rtf": self.rtf if self.real_time else None,
            "units": units,
            "parameters": params,
            "system_parameters": {k: {"value": v, "unit": u} for k, (v, u) in sysm.parameters.items()},
            "connections": [f"{c.src} -> {c.dst}" for c in self.connections],
            "seeds": seeds,
            "columns": ["time"] + self.record,
            "column_units": {r: self._var(r, "recorded variable")[2].unit for r in self.record},
        }
        d["column_units"]["time"] = "s"
        if self.realtime_summary is not None:
            d["realtime"] = self.realtime_summary
        d.update(self.extra_provenance)
        return d

    def _write_sidecar(self, outcome: str, message: Optional[str] = None):
        """The sidecar, rewritten in place (its space was reserved before the first step)."""
        d = self.provenance()
        wall = time.perf_counter() - getattr(self, "_t_start_wall", time.perf_counter())
        d["outcome"] = outcome
        d["message"] = message
        d["cleanup_errors"] = list(self.cleanup_errors)
        d["pid"] = os.getpid()
        d["wall_time_s"] = wall
        writer = getattr(self, "_writer", None)
        d["rows"] = writer.rows if writer is not None else len(self._rows)  # the rows on disk
        d["csv"] = Path(self.output).name
        if self._sidecar is None:
            self._sidecar = Sidecar(sidecar_path(self.output))
        self._sidecar.write(d)


def _a(word: str) -> str:
    return ("an " if word[:1] in "aeiou" else "a ") + word


def _add(lst: List[str], v: str):
    if v not in lst:
        lst.append(v)


def simulate(system: System, stop: Optional[float] = None, step: Optional[float] = None, algorithm: Optional[str] = None,
             record: Optional[Sequence[str]] = None, interval: Optional[float] = None, output=None, **kwargs
             ) -> np.ndarray:
    """Run ``system`` and return the results (structured array, ``time`` first, then ``unit.variable``).

    Keyword arguments go to :class:`Execution` (``fmu_dir``, ``start``,
    ``order``, ``callbacks``, ``observers``, ``manipulators``, ``real_time``,
    ``rtf``, ``pacer``, ``isolate``, ``progress``, ``units``, ``timeout``).
    """
    ex = Execution(system, stop=stop, step=step, algorithm=algorithm, record=record, interval=interval,
                   output=output, **kwargs)
    try:
        return ex.run()
    finally:
        ex.close()
