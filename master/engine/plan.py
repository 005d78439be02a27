"""The step plan: what the stepping loops read, prepared once per run.

A :class:`UnitStep` holds one unit's buffers, its C functions (FMU units; ``None`` for the
others), the index copies that feed its inputs, its manipulators and its :class:`Rate`.  A
:class:`StepPlan` is the units in stepping order plus the run's time grid and hooks.  The
loops (:mod:`vrtcosim.engine.loops`) only iterate over these; nothing is looked up by name
while stepping.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

from vrtcosim.units.api import NS  # the one definition (loops and fixedpoint take it from here)


@dataclass(frozen=True)
class Rate:
    """Multi-rate schedule of one unit: it steps every ``m``-th base step (``h_u = m h``).

    Its inputs are sampled at its own communication points (:meth:`due`), its outputs become
    visible at the end of its step (:meth:`ends`).  When the run's length ``K h`` is not a
    multiple of ``m h`` the last step (starting at ``k_last``) is shortened to end at the stop.
    """

    m: int
    h_ns: int  # base step
    K: int  # base steps in the run

    @property
    def k_last(self) -> int:
        return ((self.K - 1) // self.m) * self.m

    @property
    def truncated(self) -> bool:
        return self.m > 1 and (self.K - self.k_last) != self.m

    def due(self, k: int) -> bool:
        return k % self.m == 0

    def ends(self, k: int) -> bool:
        return (k + 1) % self.m == 0 or (self.truncated and k + 1 == self.K)

    def step_ns(self, k: int) -> int:
        if self.truncated and k == self.k_last:
            return (self.K - self.k_last) * self.h_ns
        return self.m * self.h_ns


@dataclass
class UnitStep:
    """One unit as the loops see it."""

    name: str
    unit: Any
    ibuf: Any
    obuf: Any
    rate: Rate
    #: (input index, source buffer, source index): plain connections
    copies: List[Tuple[int, Any, int]] = field(default_factory=list)
    #: (input index, ((source buffer, source index), ...)): summing connections (before the manipulators)
    sums: List[Tuple[int, Tuple[Tuple[Any, int], ...]]] = field(default_factory=list)
    #: (input index, source buffer or None, source index or base value, [fn(t_s, v)]): manipulated inputs
    man_in: List[Tuple[int, Any, Any, List[Callable]]] = field(default_factory=list)
    #: (output index, [fn(t_s, v)]): manipulated outputs
    man_out: List[Tuple[int, List[Callable]]] = field(default_factory=list)
    capi: Any = None
    #: the bound input names, in buffer order (for messages: a loop that does not converge names them)
    inputs: Tuple[str, ...] = ()
    split: bool = False  # has step_begin/step_end (an isolated unit: Jacobi overlaps it with the others)

    @property
    def ni(self) -> int:
        return len(self.ibuf)

    @property
    def no(self) -> int:
        return len(self.obuf)

    def fast_tuple(self):
        """The fields the single-rate loops unpack per unit and step (C functions or ``None``)."""
        a = self.capi
        h = self.rate.m * self.rate.h_ns
        if a is None:
            return (self.copies, self.sums, self.ibuf, self.obuf, self.ni, self.no, None, None, None, None, None,
                    None, None, self.unit, h / NS, h)
        return (self.copies, self.sums, self.ibuf, self.obuf, self.ni, self.no, a.component, a.set_real,
                a.do_step, a.get_real, a.in_vr, a.out_vr, a.error, self.unit, h / NS, h)

    def general_tuple(self):
        """The fields the general loops unpack: the fast ones plus manipulators and the rate's schedule."""
        r, a = self.rate, self.capi
        h = r.m * r.h_ns
        hl = r.step_ns(r.k_last) if r.truncated else h
        c = (None,) * 7 if a is None else (a.component, a.set_real, a.do_step, a.get_real, a.in_vr, a.out_vr,
                                           a.error)
        return (self.copies, self.sums, self.man_in, self.man_out, self.ibuf, self.obuf, self.ni, self.no, *c,
                self.unit, r.m, r.truncated, r.k_last, h / NS, h, hl / NS, hl)


@dataclass
class StepPlan:
    """The units in stepping order, the time grid, the run's hooks and its recorder columns."""

    steps: List[UnitStep]
    start_ns: int
    h_ns: int
    K: int
    flag: List[int]  # [0]: go on; 1: interrupted; 2: stopped by a callback
    callbacks: Sequence[Callable] = ()
    execution: Any = None  # passed to callbacks: cb(execution, t_end_ns) -> stop?
    pace: Optional[Callable[[int], None]] = None
    #: what the loop counts, shared with the run (fixed-point: steps, iterations, max_iterations)
    stats: Dict[str, Any] = field(default_factory=dict)

    @property
    def single_rate(self) -> bool:
        return all(s.rate.m == 1 for s in self.steps)

    @property
    def hooked(self) -> bool:
        return bool(self.callbacks) or self.pace is not None or any(s.man_in or s.man_out for s in self.steps)

    @property
    def simple(self) -> bool:
        """Single rate and no hooks: the fast loops apply."""
        return self.single_rate and not self.hooked


def make_recorder(rows: list, columns: Sequence[Tuple[Any, int]]) -> Callable[[int], None]:
    """``record(t_ns)`` appends ``(t_s, *values)`` read from (buffer, index) columns to ``rows``."""
    cols = tuple(columns)
    append = rows.append

    def record(t_ns: int) -> None:
        append((t_ns / NS, *[b[i] for b, i in cols]))

    return record
