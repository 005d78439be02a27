"""Plain-Python units: a model object behind the :class:`~vrtcosim.units.api.Unit` interface.

:class:`PythonUnit` wraps any object that follows the FMU glue's model
protocol (``vrtcosim_fmus.common.glue.ModelProtocol``: ``initialize(t0,
inputs)``, ``step(t, h, inputs)``, ``outputs(inputs)``, and optionally
``validate()``, ``derived()``, ``get_state()``, ``set_state()``), described by
a list of variables (the glue's ``Var`` or :class:`~vrtcosim.units.api.VarInfo`).

:class:`PhysicsUnit` is the same for one of the project's units, taking the
slave's ``SPEC`` and ``make_model``: it runs *the same physics code* as the
FMU, with the same call sequence as the glue (parameters checked and the
model built at exit-initialization, lazy re-evaluation of direct-feedthrough
outputs after inputs change, inputs/outputs checked for NaN), but without
FMI.  It is the fast reference for tests and fine-step convergence studies,
and gives bit-identical results to the FMU.
"""
from __future__ import annotations

import copy
import importlib
import math
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence

from vrtcosim.units.fmu import check_settable, convert
from vrtcosim.system import suggest
from vrtcosim.units.api import NS, Unit, UnitError, VarInfo
from vrtcosim.units.models import model_of, slave_class


def _finite(x) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def as_varinfo(v) -> VarInfo:
    """A glue ``Var`` (or VarInfo) -> VarInfo."""
    if isinstance(v, VarInfo):
        return v
    depends = getattr(v, "depends", None)
    if v.causality == "output":
        depends = tuple(depends or ())
    else:
        depends = None
    return VarInfo(name=v.name, type=v.type, causality=v.causality, unit=getattr(v, "unit", "") or "",
                   description=getattr(v, "description", "") or "", start=getattr(v, "start", None), depends=depends)


class PythonUnit(Unit):
    """A model object with the glue's protocol as a unit (in-process, no FMI).

    ``variables``: the unit's variables (glue ``Var`` or ``VarInfo``); an
    output's ``depends`` lists the inputs it depends on directly (``None`` =
    all inputs).  ``make_model(params) -> model`` is called at
    :meth:`exit_initialization` with every parameter's value.
    """

    def __init__(self, name: str, variables: Iterable, make_model: Callable[[Dict[str, Any]], Any], *,
                 description: str = "", kind: str = "python"):
        self.name = name
        self._vars: Dict[str, VarInfo] = {}
        for v in variables:
            vi = as_varinfo(v)
            self._vars[vi.name] = vi
        self._make_model = make_model
        self.description = description
        self._kind = kind
        self._inputs_spec = [v for v in self._vars.values() if v.causality == "input"]
        self._outputs_spec = [v for v in self._vars.values() if v.causality == "output"]
        self._param_spec = [v for v in self._vars.values() if v.causality == "parameter"]
        self._feedthrough = any(v.depends is None or v.depends for v in self._outputs_spec)
        self._model = None
        self._values: Dict[str, Any] = {}
        self._inputs: Dict[str, Any] = {}
        self._in_names: List[str] = []
        self._out_names: List[str] = []
        self._dirty = False
        self._t0 = 0.0
        self._params: Dict[str, Any] = {}

    def variables(self) -> Dict[str, VarInfo]:
        return self._vars

    def provenance(self) -> Dict[str, Any]:
        return {"kind": self._kind, "description": self.description, "model": _qualname(self._make_model)}

    # -------------------------------------------------------------- lifecycle
    def setup(self, params: Dict[str, Any], start_ns: int, stop_ns: Optional[int]) -> None:
        conv = {}
        for k, v in (params or {}).items():
            var = check_settable(self.name, self._vars, k)
            conv[k] = convert(self.name, var, v)
        self._params = conv
        self._t0 = start_ns / NS
        self._init_values()

    def _init_values(self):
        self._values = {n: v.start for n, v in self._vars.items()}
        for v in self._outputs_spec:
            if self._values[v.name] is None:
                self._values[v.name] = 0.0
        self._values.update(self._params)
        self._inputs = {v.name: self._values[v.name] for v in self._inputs_spec}
        self._model = None
        self._dirty = False

    def bind(self, inputs: Sequence[str], outputs: Sequence[str]) -> None:
        for n in list(inputs) + list(outputs):
            if n not in self._vars:
                raise ValueError(f"unit '{self.name}' has no variable '{n}'{suggest(n, self._vars)}")
        self._in_names, self._out_names = list(inputs), list(outputs)
        self._in_types = [self._vars[n].type for n in inputs]

    def set_value(self, name: str, value) -> None:
        var = check_settable(self.name, self._vars, name)
        value = convert(self.name, var, value)
        self._values[name] = value
        if var.causality == "input":
            self._inputs[name] = value
            self._dirty = True
        elif self._model is None:
            self._params[name] = value

    def set_inputs(self, values: Sequence[float]) -> None:
        inp = self._inputs
        for n, t, v in zip(self._in_names, self._in_types, values):
            inp[n] = v if t == "Real" else (bool(v) if t == "Boolean" else int(v))
        self._dirty = True

    def _publish(self, call: str, t: Optional[float]):
        vals = self._model.outputs(self._inputs)
        for v in self._outputs_spec:
            try:
                x = vals[v.name]
            except KeyError:
                raise UnitError(self.name, call, t, f"the model returned no value for output '{v.name}'") from None
            if v.type == "Real" and not _finite(x):
                raise UnitError(self.name, call, t, f"output '{v.name}' became {x}")
            self._values[v.name] = x
        self._dirty = False

    def get_outputs(self) -> Sequence[float]:
        if self._dirty and self._feedthrough and self._model is not None:
            if self._bad_input() is None:
                self._publish("get_outputs", None)
        vals = self._values
        return [vals[n] for n in self._out_names]

    def _bad_input(self) -> Optional[str]:
        for v in self._inputs_spec:
            x = self._inputs[v.name]
            if v.type == "Real" and not _finite(x):
                return f"input '{v.name}' is {x!r} (must be a finite number)"
        return None

    def exit_initialization(self) -> None:
        t0 = self._t0
        params = {v.name: self._values[v.name] for v in self._param_spec}
        for v in self._param_spec:
            if v.type == "Real" and not _finite(params[v.name]):
                raise UnitError(self.name, "exit_initialization", t0,
                                f"bad parameter: parameter '{v.name}' is {params[v.name]!r} (must be a finite number)")
        try:
            model = self._make_model(params)
            if hasattr(model, "validate"):
                model.validate()
        except ValueError as e:
            raise UnitError(self.name, "exit_initialization", t0, f"bad parameter: {e}") from None
        except Exception as e:  # noqa: BLE001
            raise UnitError(self.name, "exit_initialization", t0,
                            f"initialization failed: {type(e).__name__}: {e}") from None
        bad = self._bad_input()
        if bad:
            raise UnitError(self.name, "exit_initialization", t0, f"bad input: {bad}")
        try:
            model.initialize(t0, self._inputs)
            self._model = model
            if hasattr(model, "derived"):
                self._values.update(model.derived())
        except Exception as e:  # noqa: BLE001
            self._model = None
            raise UnitError(self.name, "exit_initialization", t0,
                            f"initialization failed: {type(e).__name__}: {e}") from None
        self._publish("exit_initialization", t0)

    def step(self, t_ns: int, h_ns: int) -> None:
        t = t_ns / NS
        h = h_ns / NS
        if self._model is None:
            raise UnitError(self.name, "step", t, "step called before initialization")
        bad = self._bad_input()
        if bad:
            raise UnitError(self.name, "step", t, bad)
        try:
            self._model.step(t, h, self._inputs)
        except UnitError:
            raise
        except Exception as e:  # noqa: BLE001
            raise UnitError(self.name, "step", t, f"{type(e).__name__}: {e}") from None
        self._publish("step", t)

    def get_value(self, name: str):
        if name not in self._vars:
            raise ValueError(f"unit '{self.name}' has no variable '{name}'{suggest(name, self._vars)}")
        if self._dirty and self._model is not None and self._feedthrough:
            self._publish("get_value", None)
        return self._values[name]

    # ---------------------------------------------------------------- state
    def get_state(self) -> Any:
        if self._model is not None and not hasattr(self._model, "get_state"):
            raise NotImplementedError(f"unit '{self.name}': its model has no get_state()")
        return {"model": None if self._model is None else copy.deepcopy(self._model.get_state()),
                "values": copy.deepcopy(self._values), "inputs": dict(self._inputs), "dirty": self._dirty}

    def set_state(self, state: Any) -> None:
        if state["model"] is not None:
            if self._model is None:
                params = {v.name: self._values[v.name] for v in self._param_spec}
                self._model = self._make_model(params)
            self._model.set_state(copy.deepcopy(state["model"]))
        else:
            self._model = None
        self._values = copy.deepcopy(state["values"])
        self._inputs = dict(state["inputs"])
        self._dirty = state["dirty"]

    def reset(self) -> None:
        self._init_values()


def _qualname(f) -> str:
    mod = getattr(f, "__module__", None) or ""
    name = getattr(f, "__qualname__", None) or type(f).__name__
    return f"{mod}.{name}" if mod else name


class PhysicsUnit(PythonUnit):
    """One of the project's units run from its pure physics (``fmus/<unit>/physics.py``), no FMI.

    ``PhysicsUnit("vehicle")`` or ``PhysicsUnit("veh", slave=VehicleSlaveClass)``.
    """

    def __init__(self, name: str, unit: Optional[str] = None, *, slave=None):
        if slave is None:
            slave = slave_class(unit or name)
        self.slave = slave
        super().__init__(name, slave.SPEC, slave.make_model, description=getattr(slave, "DESCRIPTION", ""),
                         kind="physics")

    def provenance(self) -> Dict[str, Any]:
        d = super().provenance()
        d["slave"] = _qualname(self.slave)
        d["version"] = getattr(self.slave, "version", None)
        return d


def physics_unit_of(decl) -> Optional[str]:
    """Which of the project's models an FMU declaration is (see :func:`vrtcosim.units.registry.model_of`)."""
    return model_of(decl)


def physics_system(system, units: Optional[Iterable[str]] = None):
    """A copy of ``system`` with its FMU units (or only ``units``) replaced by their PhysicsUnit.

    Same names, connections, parameters and experiment; the physics runs in
    process without FMI (bit-identical to the FMUs, much faster: the fast
    reference for fine-step studies).
    """
    import functools

    sysm = system.copy()
    for name, decl in list(sysm.units.items()):
        if units is not None and name not in units:
            continue
        if decl.kind != "fmu":
            continue
        which = physics_unit_of(decl)
        if which is None:
            raise ValueError(f"unit '{name}': no physics model for FMU '{decl.source}'")
        new = sysm.replace_unit(name, kind="python", factory=functools.partial(PhysicsUnit, unit=which))
        new.isolated = decl.isolated
    return sysm


def spec_variables(model: str) -> Dict[str, VarInfo]:
    """VarInfo of one of the project's models from its slave's SPEC (no FMU needed)."""
    cls = slave_class(model)
    return {v.name: as_varinfo(v) for v in cls.SPEC}
