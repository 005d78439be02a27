"""Co-simulation algorithms: objects that carry their options and declare what they can do.

An :class:`Algorithm` has :meth:`Algorithm.order` (the stepping order, from the connection graph)
and :meth:`Algorithm.loop` (a ``run_steps(k0, k1)`` over a prepared step plan), as libcosim's and
ecos's algorithms.  Its options (:attr:`Algorithm.OPTIONS`, each with a default and a rule) are
given at construction, ``FixedPoint(rtol=1e-10)``, or as text, ``"fixed-point:rtol=1e-10"``
(:func:`make_algorithm`).  Its capabilities are class attributes the engine reads instead of its
name: ``handles_loops`` (runs algebraic loops), ``needs_state`` (rolls units back: each must save
and restore its state), ``overlaps_isolated`` (an isolated unit computes while the others step),
``real_time`` (may be paced), ``multi_rate``, ``order_matters``.

A new algorithm is one class with ``@register`` (the recipe: docs/architecture.md); the CLI, the
SSP import and export and :func:`make_algorithm` read :data:`ALGORITHMS`.  The options and the
order table of each: docs/master.md.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Type, Union

from vrtcosim.engine import fixedpoint, loops
from vrtcosim.engine.graph import dependency_order
from vrtcosim.engine.plan import StepPlan
from vrtcosim.system import SystemError_, suggest

#: name -> algorithm class, in registration order (the first is the default)
ALGORITHMS: Dict[str, Type["Algorithm"]] = {}


def register(cls: Type["Algorithm"]) -> Type["Algorithm"]:
    """Class decorator: make ``cls`` available by its ``name`` (CLI, SSP, :func:`make_algorithm`)."""
    if not cls.name or cls.name != canonical(cls.name) or ":" in cls.name or "," in cls.name:
        raise ValueError(f"algorithm name {cls.name!r} must be non-empty, lower case, with '-' (no ':' or ',')")
    ALGORITHMS[cls.name] = cls
    return cls


def canonical(name: str) -> str:
    """``Gauss_Seidel`` -> ``gauss-seidel`` (how names are compared)."""
    return name.strip().lower().replace("_", "-")


@dataclass(frozen=True)
class Option:
    """One option of an algorithm: its type, default, the rule a value must meet and what it means."""

    name: str
    type: type  # float or int
    default: Any
    rule: str  # shown in errors, e.g. "> 0"
    check: Callable[[Any], bool]
    doc: str = ""

    def convert(self, algorithm: str, value: Any) -> Any:
        what = f"algorithm '{algorithm}': option {self.name}={value!r}"
        try:
            if self.type is int:
                if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                    raise ValueError
                v = int(value) if not isinstance(value, str) else int(value.strip())
            else:
                if isinstance(value, bool):
                    raise ValueError
                v = float(value)
        except (TypeError, ValueError):
            raise SystemError_(f"{what} is not {'an integer' if self.type is int else 'a number'}") from None
        if not (math.isfinite(v) and self.check(v)):
            raise SystemError_(f"{what} must be {self.rule}")
        return v


class Algorithm(ABC):
    """How a fixed-step master steps its units (an instance carries its option values)."""

    name: str = ""
    #: the options this algorithm takes (name, type, default, rule)
    OPTIONS: Tuple[Option, ...] = ()
    # ---- capabilities (the engine reads these, never the name)
    order_matters: bool = True
    handles_loops: bool = False
    needs_state: bool = False
    overlaps_isolated: bool = False
    real_time: bool = True
    multi_rate: bool = True

    def __init__(self, **options: Any):
        known = {o.name: o for o in self.OPTIONS}
        values: Dict[str, Any] = {o.name: o.default for o in self.OPTIONS}
        for k, v in options.items():
            o = known.get(k)
            if o is None:
                choice = f" (its options: {', '.join(known)})" if known else " (it takes no options)"
                raise SystemError_(f"algorithm '{self.name}': unknown option '{k}'{suggest(k, known)}{choice}")
            values[k] = o.convert(self.name, v)
        self._options = values

    @property
    def options(self) -> Dict[str, Any]:
        """Every option's value (defaults included)."""
        return dict(self._options)

    def changed_options(self) -> Dict[str, Any]:
        """The options that differ from their defaults (what a spec or an SSP annotation writes)."""
        return {o.name: self._options[o.name] for o in self.OPTIONS if self._options[o.name] != o.default}

    def spec(self) -> str:
        """``name`` or ``name:key=value,...`` (the options that differ from their defaults); parses back."""
        ch = self.changed_options()
        return self.name + (":" + ",".join(f"{k}={v!r}" for k, v in ch.items()) if ch else "")

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in self.changed_options().items())})"

    def __eq__(self, other) -> bool:
        return type(other) is type(self) and other._options == self._options

    def __hash__(self) -> int:
        return hash((type(self), tuple(sorted(self._options.items()))))

    @abstractmethod
    def order(self, names: Sequence[str], edges: Iterable[Tuple[str, str]]) -> List[str]:
        """The stepping order of the units ``names`` (declaration order) given unit-level ``edges``."""

    @abstractmethod
    def loop(self, plan: StepPlan) -> loops.RunSteps:
        """The stepping loop over ``plan`` (``plan.steps`` already in :meth:`order`)."""

    def solve_initial(self, sweep: Callable[[float], List[Tuple[str, float, float]]], t0: float = 0.0) -> int:
        """Make the initial values of an algebraic loop consistent (only called when ``handles_loops``).

        ``sweep(relaxation)`` propagates once through the loop and returns ``(variable, value,
        change)`` for every looped input; returns the number of sweeps done.
        """
        raise NotImplementedError(f"algorithm '{self.name}' does not solve algebraic loops")


@register
class GaussSeidel(Algorithm):
    """Sequential: each unit samples its inputs just before it steps, in dependency order."""

    name = "gauss-seidel"

    def order(self, names, edges):
        return dependency_order(list(names), list(edges))

    def loop(self, plan):
        return loops.gauss_seidel_fast(plan) if plan.simple else loops.gauss_seidel_general(plan)


@register
class Jacobi(Algorithm):
    """Parallel: all inputs sampled at ``t``, then every unit steps; results independent of the order."""

    name = "jacobi"
    order_matters = False
    overlaps_isolated = True

    def order(self, names, edges):
        return sorted(names)  # any order gives the same results; sorted = independent of addition

    def loop(self, plan):
        return loops.jacobi_fast(plan) if plan.simple else loops.jacobi_general(plan)


DEFAULT_ALGORITHM = next(iter(ALGORITHMS))

AlgorithmLike = Union[str, Algorithm, None]


def parse_spec(text: str) -> Tuple[str, Dict[str, str]]:
    """``"fixed-point:rtol=1e-10,max_iter=50"`` -> ``("fixed-point", {"rtol": "1e-10", "max_iter": "50"})``."""
    if not isinstance(text, str):
        raise SystemError_(f"algorithm {text!r} must be a name (with options: 'name:key=value,...') or an Algorithm")
    name, _, rest = text.partition(":")
    opts: Dict[str, str] = {}
    for item in (x.strip() for x in rest.split(",")) if rest.strip() else ():
        k, eq, v = item.partition("=")
        if not eq or not k.strip() or not v.strip():
            raise SystemError_(f"algorithm '{text}': option {item!r} must be key=value")
        k = k.strip().replace("-", "_")
        if k in opts:
            raise SystemError_(f"algorithm '{text}': option '{k}' given twice")
        opts[k] = v.strip()
    return canonical(name), opts


def make_algorithm(spec: AlgorithmLike = None, options: Optional[Mapping[str, Any]] = None) -> Algorithm:
    """An :class:`Algorithm` from an instance, a name, or ``"name:key=value,..."`` (None: the default).

    ``options`` are added to those in the text.  Unknown names and options are refused with the
    near names.
    """
    if isinstance(spec, Algorithm):
        if options:
            return type(spec)(**{**spec.options, **dict(options)})
        return spec
    name, opts = parse_spec(DEFAULT_ALGORITHM if spec is None else spec)
    cls = ALGORITHMS.get(name)
    if cls is None:
        raise SystemError_(f"unknown algorithm '{name}'{suggest(name, ALGORITHMS)} "
                           f"(choose from {', '.join(ALGORITHMS)})")
    return cls(**{**opts, **dict(options or {})})


def algorithm(name: str) -> Algorithm:
    """The algorithm registered as ``name`` with its default options (``KeyError`` if there is none)."""
    return ALGORITHMS[name]()


def describe() -> str:
    """One line per algorithm with its options and defaults (the CLI's help)."""
    out = []
    for n, cls in ALGORITHMS.items():
        opts = ", ".join(f"{o.name}={o.default!r}" for o in cls.OPTIONS)
        out.append(n + (f" ({opts})" if opts else ""))
    return "; ".join(out)


@register
class FixedPoint(Algorithm):
    """Jacobi with the direct-feedthrough loop at every t_k iterated to consistency, with rollback.

    Each step: every unit's state saved at t_k; the inputs set from the outputs at t_k, the outputs
    read back (direct feedthrough), repeated -- each repetition from the saved states -- until every
    input is within ``atol + rtol*|value|`` of what the connections make of the outputs; then all
    units step.  Runs systems with algebraic loops; needs every unit to save and restore its state;
    no real-time pacing (an iteration count is not bounded in time), single rate only.
    """

    name = "fixed-point"
    OPTIONS = (
        Option("atol", float, 1e-10, ">= 0", lambda v: v >= 0, "absolute tolerance of every exchanged value"),
        Option("rtol", float, 1e-8, ">= 0", lambda v: v >= 0, "relative tolerance of every exchanged value"),
        Option("max_iter", int, 50, ">= 1", lambda v: v >= 1, "iterations per communication point at most"),
        Option("relaxation", float, 1.0, "in (0, 1]", lambda v: 0 < v <= 1,
               "u <- u + relaxation * (C(y) - u); below 1 damps an oscillating iteration"),
    )
    order_matters = False
    handles_loops = True
    needs_state = True
    real_time = False
    multi_rate = False

    def order(self, names, edges):
        return sorted(names)  # every input sampled at t_k, as Jacobi: the order does not matter

    def loop(self, plan):
        o = self._options
        return fixedpoint.fixed_point_loop(plan, o["atol"], o["rtol"], o["max_iter"], o["relaxation"])

    def solve_initial(self, sweep, t0: float = 0.0) -> int:
        o = self._options
        return fixedpoint.solve_initial(sweep, t0, o["atol"], o["rtol"], o["max_iter"], o["relaxation"])
