"""Bindings: which unit variables carry each design quantity, derived from the models' declared variables.

A design model's settable variable (parameter or input of its slave's SPEC) whose name is a design
quantity is bound to it; :data:`BINDING_EXCEPTIONS` holds the cases where a name differs.  A
registered model is not a design model: its variables are its own (``sensor.seed``).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

from fmpy import read_model_description

from vrtcosim.design.quantities import Design
from vrtcosim.system import Binding, System, SystemError_, suggest
from vrtcosim.units.models import model_of
from vrtcosim.units.python import spec_variables

#: the models the design describes (its quantities are their variables); a registered model's
#: variables are its own (``sensor.seed``), never bound to a same-named quantity
DESIGN_MODELS = ("thruster", "vehicle", "controller", "ocean")
#: the exceptions to "a quantity binds every settable variable of the same name": (model, variable)
#: -> quantity where the names differ, and None where a same-named variable is not the quantity
#: (none today; each would be written here with its reason)
BINDING_EXCEPTIONS: Dict[Tuple[str, str], Optional[str]] = {}


def _binding_table() -> Dict[str, Tuple[Tuple[str, str], ...]]:
    """Each design model's settable variables (its SPEC: parameters and inputs) that are design quantities."""
    order = Design.names()
    t: Dict[str, List[Tuple[str, str]]] = {}
    for model in DESIGN_MODELS:
        for var, info in spec_variables(model).items():
            if info.causality not in ("parameter", "input"):
                continue
            q = BINDING_EXCEPTIONS.get((model, var), var)
            if q in order:
                t.setdefault(q, []).append((model, var))
    return {q: tuple(t[q]) for q in sorted(t, key=order.index)}


#: design quantity -> ((model, variable), ...), keyed by model: every unit of that model in a
#: system is bound (:func:`bindings_for`).  ``position_setpoint`` is the controller's input start
#: value (unconnected in the default system).
BINDINGS: Dict[str, Tuple[Tuple[str, str], ...]] = _binding_table()


def bindings_for(system: System) -> List[Binding]:
    """The design's bindings for the units of ``system``: each (model, variable) to every unit of that model."""
    by_model: Dict[str, List[str]] = {}
    for name, decl in system.units.items():
        m = model_of(decl)
        if m is not None:
            by_model.setdefault(m, []).append(name)
    return [Binding(q, unit, var) for q, targets in BINDINGS.items() for (model, var) in targets
            for unit in by_model.get(model, ())]

#: quantities used only by the design's own derived values and checks
DESIGN_ONLY = tuple(n for n in Design.names() if n not in BINDINGS)


def unit_parameters(design: Design) -> Dict[str, Dict[str, Any]]:
    """model -> {variable: value} as the bindings give them (resolved; every unit of a model gets them)."""
    r = design.resolved()
    out: Dict[str, Dict[str, Any]] = {u: {} for u in DESIGN_MODELS}
    for name, targets in BINDINGS.items():
        for unit, var in targets:
            out.setdefault(unit, {})[var] = getattr(r, name)
    return out


def fmu_variables(path) -> Dict[str, Any]:
    """name -> fmpy ScalarVariable of an FMU's modelDescription."""
    md = read_model_description(str(path), validate=False)
    return {v.name: v for v in md.modelVariables}


def verify_bindings(system: System) -> None:
    """Every bound or set unit variable exists in its FMU and may be set (before anything runs)."""
    for name, decl in system.units.items():
        if decl.kind != "fmu" or not decl.source or not Path(decl.source).is_file():
            continue
        try:
            variables = fmu_variables(decl.source)
        except Exception as e:  # noqa: BLE001 - one line naming the file
            raise SystemError_(f"unit '{name}': cannot read {decl.source}: {e}") from None
        for var in decl.parameters:
            v = variables.get(var)
            if v is None:
                bound = [b.parameter for b in system.bindings if b.unit == name and b.variable == var]
                via = f" (bound to design quantity '{bound[0]}')" if bound else ""
                raise SystemError_(f"unit '{name}' ({Path(decl.source).name}) has no variable '{var}'{via}"
                                   f"{suggest(var, variables)}")
            if v.causality not in ("parameter", "input"):
                raise SystemError_(f"unit '{name}': variable '{var}' has causality {v.causality}; only parameters "
                                   f"and inputs can be set")


def resolve_bindings(system: System) -> System:
    """Push the system-level parameters into every bound unit variable (SSP: system level wins)."""
    for b in system.bindings:
        if b.parameter not in system.parameters:
            raise SystemError_(f"binding {b.unit}.{b.variable}: no system parameter '{b.parameter}'"
                               f"{suggest(b.parameter, system.parameters)}")
        system.unit(b.unit).parameters[b.variable] = system.parameters[b.parameter][0]
    return system
