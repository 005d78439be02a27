"""The system data model: units, connections, parameters, experiment.

A :class:`System` is plain data.  It is built from Python in a few lines,
read from / written to SSP 1.0 (``vrtcosim.ssp``), filled from the physical
design (``vrtcosim.design``) and executed by ``vrtcosim.engine.execution``.  Nothing
here runs anything.

    sys = System("demo")
    sys.add_unit("thruster", fmu="build/fmus/Thruster.fmu", parameters={"K_MC": 4.0})
    sys.add_unit("vehicle", fmu="build/fmus/Vehicle.fmu")
    sys.connect("thruster.thrust_step_average", "vehicle.thrust")
    sys.experiment = Experiment(stop=10.0, step=1e-3)
"""
from __future__ import annotations

import copy
import difflib
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Tuple

from vrtcosim.errors import VrtcosimError


class SystemDefinitionError(VrtcosimError, ValueError):
    """A system that cannot run as described (raised before anything runs)."""


#: the name this error had in 0.1 (kept: it is what ``except`` clauses and the code base name)
SystemError_ = SystemDefinitionError


def suggest(name: str, candidates) -> str:
    """' (did you mean: a, b?)' or ''."""
    close = difflib.get_close_matches(name, list(candidates), n=3, cutoff=0.5)
    return f" (did you mean: {', '.join(close)}?)" if close else ""


@dataclass
class UnitDecl:
    """One unit of a system.

    ``kind``: "fmu" (``source`` = path of the .fmu), "python" (``factory`` = a
    callable returning a ``vrtcosim.units.api.Unit``), "hardware" (``source``
    = a URL such as ``udp://127.0.0.1:5555``).  ``step_multiple``: this unit
    steps every ``step_multiple`` base steps (multi-rate).  ``isolated``: run
    the unit in a child process.  ``model``: which of the project's models the
    unit instantiates (``thruster2`` is a ``thruster``), for design bindings;
    ``None``: inferred from the FMU's file name or the unit's name.
    """

    name: str
    kind: str = "fmu"
    source: Optional[str] = None
    factory: Optional[Callable[..., Any]] = None
    parameters: Dict[str, Any] = field(default_factory=dict)
    step_multiple: int = 1
    isolated: bool = False
    options: Dict[str, Any] = field(default_factory=dict)
    model: Optional[str] = None


#: how several connections into one input combine (libcosim's connection functions)
COMBINE = ("sum",)


@dataclass(frozen=True)
class Connection:
    """``src`` -> ``dst``.  ``combine="sum"``: the input is the sum of every such connection into it."""

    src_unit: str
    src_var: str
    dst_unit: str
    dst_var: str
    combine: Optional[str] = None

    @property
    def src(self) -> str:
        return f"{self.src_unit}.{self.src_var}"

    @property
    def dst(self) -> str:
        return f"{self.dst_unit}.{self.dst_var}"


@dataclass
class Experiment:
    """Start, stop and base step [s], the master algorithm and an explicit stepping order.

    ``algorithm``: a name (``"jacobi"``), a name with options (``"fixed-point:rtol=1e-10"``) or an
    algorithm object (``vrtcosim.engine.algorithms.FixedPoint(rtol=1e-10)``); the engine checks it.
    ``algorithm_source``: where it came from when not set in Python (the SSP importer: ``"ssp"``).
    """

    start: float = 0.0
    stop: float = 60.0
    step: float = 1e-3  # base communication step [s]
    algorithm: Any = "gauss-seidel"
    order: Optional[List[str]] = None  # explicit Gauss-Seidel order; None = dependency order
    algorithm_source: Optional[str] = field(default=None, compare=False)  # provenance, not the experiment


@dataclass
class Binding:
    """A system-level parameter bound to a unit variable (SSP ParameterBinding)."""

    parameter: str
    unit: str
    variable: str


@dataclass
class System:
    name: str = "system"
    units: Dict[str, UnitDecl] = field(default_factory=dict)  # declaration order matters (GS tie-break)
    connections: List[Connection] = field(default_factory=list)
    parameters: Dict[str, Tuple[float, str]] = field(default_factory=dict)  # name -> (value, unit)
    bindings: List[Binding] = field(default_factory=list)
    experiment: Experiment = field(default_factory=Experiment)
    description: str = ""
    seeds: Dict[str, int] = field(default_factory=dict)

    # ----------------------------------------------------------- building
    def add_unit(self, name: str, fmu: Optional[str] = None, *, kind: Optional[str] = None,
                 factory: Optional[Callable] = None, source: Optional[str] = None,
                 parameters: Optional[Dict[str, Any]] = None, step_multiple: int = 1,
                 isolated: bool = False, model: Optional[str] = None, **options) -> UnitDecl:
        if not name or "." in name:
            raise SystemError_(f"unit name {name!r} must be non-empty and contain no '.'")
        if name in self.units:
            raise SystemError_(f"unit '{name}' is already in system '{self.name}'")
        if kind is None:
            kind = "python" if factory is not None else ("fmu" if fmu is not None else "hardware")
        if int(step_multiple) != step_multiple or step_multiple < 1:
            raise SystemError_(f"unit '{name}': step_multiple must be a positive integer, got {step_multiple!r}")
        decl = UnitDecl(name=name, kind=kind, source=str(fmu) if fmu is not None else source, factory=factory,
                        parameters=dict(parameters or {}), step_multiple=int(step_multiple), isolated=isolated,
                        options=options, model=model)
        self.units[name] = decl
        return decl

    def unit(self, name: str) -> UnitDecl:
        try:
            return self.units[name]
        except KeyError:
            raise SystemError_(f"unknown unit '{name}' in system '{self.name}'{suggest(name, self.units)}") from None

    def connect(self, src: str, dst: str, *, combine: Optional[str] = None) -> Connection:
        """Connect an output to an input; ``combine="sum"`` lets several outputs add into one input."""
        su, sv = _split(src)
        du, dv = _split(dst)
        self.unit(su)
        self.unit(du)
        if combine is not None and combine not in COMBINE:
            raise SystemError_(f"connection {src} -> {dst}: unknown combine {combine!r} (choose from "
                               f"{', '.join(COMBINE)})")
        for c in self.connections:
            if c.dst_unit == du and c.dst_var == dv:
                if combine is None or c.combine != combine:
                    raise SystemError_(f"input '{dst}' is already connected (from '{c.src}')"
                                       + ("" if combine else "; use connect(..., combine='sum') or connect_sum() "
                                          "to add several outputs"))
                if (c.src_unit, c.src_var) == (su, sv):
                    raise SystemError_(f"connection {src} -> {dst} is already there")
        c = Connection(su, sv, du, dv, combine)
        self.connections.append(c)
        return c

    def connect_sum(self, sources, dst: str) -> List[Connection]:
        """``dst`` = the sum of every output in ``sources`` (libcosim's ``vector_sum``)."""
        return [self.connect(s, dst, combine="sum") for s in sources]

    def set(self, target: str, value: Any):
        """Set a unit parameter (or input start value): ``set("vehicle.mass", 12.0)``."""
        u, v = _split(target)
        self.unit(u).parameters[v] = value

    def replace_unit(self, name: str, **kwargs) -> UnitDecl:
        """Swap a unit (e.g. for hardware) keeping its name, connections and parameters."""
        old = self.unit(name)
        new = UnitDecl(name=name, kind=kwargs.pop("kind", old.kind), source=kwargs.pop("source", old.source),
                       factory=kwargs.pop("factory", None), parameters=dict(old.parameters),
                       step_multiple=kwargs.pop("step_multiple", old.step_multiple),
                       isolated=kwargs.pop("isolated", False), model=kwargs.pop("model", old.model),
                       options=kwargs)
        self.units[name] = new
        return new

    def copy(self) -> "System":
        return copy.deepcopy(self)


def _split(path: str) -> Tuple[str, str]:
    if not isinstance(path, str) or "." not in path:
        raise SystemError_(f"{path!r} must be 'unit.variable'")
    u, v = path.split(".", 1)
    if not u or not v:
        raise SystemError_(f"{path!r} must be 'unit.variable'")
    return u, v
