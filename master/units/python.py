"""Plain-Python units: a model object behind the :class:`~vrtcosim.units.api.Unit` interface.

More: docs/internals.md, section ``vrtcosim.units.python``.
"""
from __future__ import annotations

import copy
import functools
import math
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence

from vrtcosim.system import suggest
from vrtcosim.units.api import NS, Unit, UnitError, VarInfo
from vrtcosim.units.fmu import check_settable, convert
from vrtcosim.units.models import model_of, slave_class
from vrtcosim_fmus.common.runner import ModelRunner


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
    :meth:`exit_initialization` with every parameter's value.  The model runs
    in the FMU glue's own runner (``vrtcosim_fmus.common.runner.ModelRunner``).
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
        self._out_index = {v.name: i for i, v in enumerate(self._outputs_spec)}
        self._values: Dict[str, Any] = {}
        self._in_names: List[str] = []
        self._out_names: List[str] = []
        self._out_idx: List[int] = []
        self._in_types: List[str] = []
        self._all_real_in = False
        self._t0 = 0.0
        self._params: Dict[str, Any] = {}
        self._run = self._new_runner({})

    def _new_runner(self, values) -> ModelRunner:
        return ModelRunner([(v.name, v.type, values.get(v.name, v.start)) for v in self._inputs_spec],
                           [(v.name, v.type) for v in self._outputs_spec], self._feedthrough)

    @property
    def model(self):
        """The model object (made at :meth:`exit_initialization`; ``None`` before): for tests and tools."""
        return self._run.model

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
        self._values = {n: v.start for n, v in self._vars.items() if v.causality != "output"}
        self._values.update(self._params)
        self._run = self._new_runner(self._values)
        self._bind_outputs()

    def bind(self, inputs: Sequence[str], outputs: Sequence[str]) -> None:
        for n in list(inputs) + list(outputs):
            if n not in self._vars:
                raise ValueError(f"unit '{self.name}' has no variable '{n}'{suggest(n, self._vars)}")
        self._in_names, self._out_names = list(inputs), list(outputs)
        self._in_types = [self._vars[n].type for n in inputs]
        self._all_real_in = all(t == "Real" for t in self._in_types) and all(
            self._vars[n].causality == "input" for n in inputs)
        self._bind_outputs()

    def _bind_outputs(self):
        idx = self._out_index
        self._out_idx = [idx.get(n) for n in self._out_names]

    def set_value(self, name: str, value) -> None:
        var = check_settable(self.name, self._vars, name)
        value = convert(self.name, var, value)
        if var.causality == "input":
            self._run.set_input(name, value)
        else:
            self._values[name] = value
            if self._run.model is None:
                self._params[name] = value

    def set_inputs(self, values: Sequence[float]) -> None:
        run = self._run
        if self._all_real_in:
            run.set_reals(self._in_names, values)
            return
        inp = run.inputs
        for n, t, v in zip(self._in_names, self._in_types, values):
            inp[n] = v if t == "Real" else (bool(v) if t == "Boolean" else int(v))
        run.dirty = True
        run.bad = run.find_bad()

    def _publish(self, call: str, t: Optional[float]):
        try:
            self._run.publish()
        except KeyError as e:
            raise UnitError(self.name, call, t, f"the model returned no value for output '{e.args[0]}'") from None
        except FloatingPointError as e:
            raise UnitError(self.name, call, t, str(e)) from None

    def get_outputs(self) -> Sequence[float]:
        run = self._run
        if run.dirty:
            self._refresh("get_outputs")
        vals = run.values
        try:
            return [vals[i] for i in self._out_idx]
        except TypeError:  # a bound name that is not an output
            return [self._get(n) for n in self._out_names]

    def _refresh(self, call: str):
        run = self._run
        if run.dirty and run.feedthrough and run.model is not None and run.bad is None:
            self._publish(call, None)

    def _get(self, name: str):
        i = self._out_index.get(name)
        if i is not None:
            return self._run.values[i]
        if self._vars[name].causality == "input":
            return self._run.inputs[name]
        return self._values[name]

    def exit_initialization(self) -> None:
        t0 = self._t0
        run = self._run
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
        bad = run.find_bad()
        if bad:
            raise UnitError(self.name, "exit_initialization", t0, f"bad input: {bad}")
        try:
            run.attach(model)
            run.initialize(t0)
            if hasattr(model, "derived"):
                self._values.update(model.derived())
        except Exception as e:  # noqa: BLE001
            run.model = None
            raise UnitError(self.name, "exit_initialization", t0,
                            f"initialization failed: {type(e).__name__}: {e}") from None
        self._publish("exit_initialization", t0)

    def step(self, t_ns: int, h_ns: int) -> None:
        t = t_ns / NS
        h = h_ns / NS
        run = self._run
        if run.model is None:
            raise UnitError(self.name, "step", t, "step called before initialization")
        if run.bad is not None:
            raise UnitError(self.name, "step", t, run.bad)
        try:
            run.advance(t, h)
        except UnitError:
            raise
        except Exception as e:  # noqa: BLE001
            raise UnitError(self.name, "step", t, f"{type(e).__name__}: {e}") from None
        self._publish("step", t)

    def get_value(self, name: str):
        if name not in self._vars:
            raise ValueError(f"unit '{self.name}' has no variable '{name}'{suggest(name, self._vars)}")
        run = self._run
        if run.dirty and run.model is not None and run.feedthrough:
            self._publish("get_value", None)
        return self._get(name)

    # ---------------------------------------------------------------- state
    @property
    def can_save_state(self) -> bool:
        """True unless the model (made at exit_initialization) turns out to have no get_state/set_state."""
        m = self._run.model
        return m is None or (callable(getattr(m, "get_state", None)) and callable(getattr(m, "set_state", None)))

    def get_state(self) -> Any:
        run = self._run
        if run.model is not None and not hasattr(run.model, "get_state"):
            raise NotImplementedError(f"unit '{self.name}': its model has no get_state()")
        return {"model": None if run.model is None else copy.deepcopy(run.model.get_state()),
                "values": copy.deepcopy(self._values), "outputs": list(run.values), "inputs": dict(run.inputs),
                "dirty": run.dirty}

    def set_state(self, state: Any) -> None:
        run = self._run
        if state["model"] is not None:
            if run.model is None:
                params = {v.name: self._values[v.name] for v in self._param_spec}
                run.attach(self._make_model(params))
            run.model.set_state(copy.deepcopy(state["model"]))
        else:
            run.model = None
        self._values = copy.deepcopy(state["values"])
        run.values = list(state["outputs"])
        run.inputs.clear()
        run.inputs.update(state["inputs"])
        run.bad = run.find_bad()
        run.dirty = state["dirty"]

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
