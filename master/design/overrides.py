"""Overrides: ``--params`` / ``--set`` values applied to a design or a system (a bound name sets its quantity)."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import fields
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Tuple, Union

from vrtcosim.design.bindings import BINDINGS, fmu_variables, resolve_bindings
from vrtcosim.design.errors import DesignError
from vrtcosim.design.parsing import coerce, parse_value
from vrtcosim.design.quantities import Design
from vrtcosim.design.systems import UNIT_ORDER, default_system, thruster_units
from vrtcosim.system import System, SystemError_, suggest
from vrtcosim.units.models import model_of


def apply_values(target: Union[Design, System], values: Mapping[str, Any], *, decouple: bool = False,
                 log=None) -> Union[Design, System]:
    """Apply ``--params`` / ``--set`` values to a design or a system.

    Names are design quantities (``K_MC``) or ``unit.variable``
    (``vehicle.mass``).  A ``unit.variable`` bound to a design quantity sets
    that quantity, so every unit bound to it follows (the design is defined
    once); with ``decouple`` the one variable is unbound and set alone (a
    deliberate model mismatch, e.g. a controller that believes a wrong mass).

    For a :class:`Design` a new design is returned; ``unit.variable`` values
    that no quantity is bound to cannot live in a design and raise -- use
    :func:`configure` to get a system.  A :class:`System` is changed in place
    and returned; optional quantities still at their default rule's value are
    recomputed (changing ``diameter`` changes the default ``mass``).
    """
    if isinstance(target, Design):
        design_vals, unit_vals = _split_values(values, decouple=decouple)
        if unit_vals:
            k = ".".join(next(iter(unit_vals)))
            raise DesignError(f"'{k}' is not bound to a design quantity; it can only be set on a system")
        return target.update(design_vals)
    if not isinstance(target, System):
        raise TypeError("apply_values: target must be a Design or a System")
    system = target
    design_vals, unit_vals = _split_values(values, decouple=decouple, system=system, log=log)
    if design_vals:
        _apply_design_to_system(system, design_vals)
    _set_unit_values(system, unit_vals, decouple=decouple, log=log)
    return system


def configure(values: Mapping[str, Any], fmu_dir="build/fmus", design: Optional[Design] = None, *,
              decouple: bool = False, log=None, **kwargs) -> System:
    """The default system with ``values`` applied (design quantities first, so derived defaults follow)."""
    design_vals, unit_vals = _split_values(values, decouple=decouple, log=log)
    design = (design or Design()).update(design_vals)
    system = default_system(fmu_dir, design, **kwargs)
    for key in values:  # a unit.variable names a unit of the system built (thruster2 needs two pairs)
        if "." in key:
            system.unit(key.split(".", 1)[0])
    _set_unit_values(system, unit_vals, decouple=decouple, log=log)
    return system


def _set_unit_values(system: System, unit_vals: Mapping[Tuple[str, str], Any], *, decouple: bool, log) -> None:
    for (unit, var), value in unit_vals.items():
        decl = system.unit(unit)
        if decouple:
            before = len(system.bindings)
            system.bindings = [b for b in system.bindings if not (b.unit == unit and b.variable == var)]
            if len(system.bindings) != before and log:
                log(f"note: {unit}.{var} decoupled from the design")
        decl.parameters[var] = _coerce_unit_value(system, unit, var, value)


def _split_values(values: Mapping[str, Any], *, decouple: bool, system: Optional[System] = None,
                  log=None) -> Tuple[Dict[str, Any], Dict[Tuple[str, str], Any]]:
    """Split into design-quantity values and (unit, variable) values."""
    names = Design.names()
    if system is not None:
        names = list(dict.fromkeys(list(system.parameters) + names))
        bindings = [(b.parameter, b.unit, b.variable) for b in system.bindings]
    else:  # a design: a unit.variable names a model's variable (thruster2.K_MC is the thruster's K_MC)
        bindings = [(q, m, v) for q, t in BINDINGS.items() for (m, v) in t]
    design_vals: Dict[str, Any] = {}
    unit_vals: Dict[Tuple[str, str], Any] = {}
    for key, value in values.items():
        if "." not in key:
            if key not in names:
                raise DesignError(f"'{key}' is not a design quantity{suggest(key, names)} "
                                  f"(use unit.variable for a unit's own parameter)")
            design_vals[key] = value
            continue
        unit, var = key.split(".", 1)
        if system is not None:
            system.unit(unit)  # unknown unit -> SystemError_ with suggestions
        elif model_of(unit) is None:
            raise DesignError(f"unknown unit '{unit}'{suggest(unit, UNIT_ORDER)}")
        elif model_of(unit) != unit:
            unit = model_of(unit)
        q = [p for (p, u, v) in bindings if u == unit and v == var]
        if q and not decouple:
            if q[0] in design_vals and design_vals[q[0]] != value:
                raise DesignError(f"'{key}' and '{q[0]}' set the same design quantity to different values")
            design_vals[q[0]] = value
            others = [f"{u}.{v}" for (p, u, v) in bindings if p == q[0] and (u, v) != (unit, var)]
            if others and log:
                log(f"note: {key} is design quantity '{q[0]}'; also sets {', '.join(others)}")
        else:
            unit_vals[(unit, var)] = value
    return design_vals, unit_vals


def _apply_design_to_system(system: System, values: Mapping[str, Any]) -> None:
    if "thruster_pairs" in values:
        have = len(thruster_units(system))
        want = coerce("thruster_pairs", values["thruster_pairs"], int)
        if want != have:
            raise DesignError(f"'thruster_pairs' = {values['thruster_pairs']!r}: the system has {have} thruster "
                              f"unit(s); the number of pairs is fixed when the system is built "
                              f"(default_system(..., thruster_pairs=N), vrtcosim run --thruster-pairs N)")
    known = {n for n in Design.names()}
    design_vals = {k: v for k, v in values.items() if k in known}
    other = {k: v for k, v in values.items() if k not in known}
    if design_vals:
        current = Design.from_system(system)
        # optional quantities still at their default rule's value are treated as defaults
        auto = {}
        base = current
        for f in fields(Design):
            if f.default is None and getattr(current, f.name) is not None and f.name not in design_vals:
                probe = dataclasses.replace(base, **{f.name: None}).resolved()
                if _same(getattr(probe, f.name), getattr(current, f.name)):
                    auto[f.name] = None
        new = current.update({**auto, **design_vals})
        params = new.parameters()
        for n, (v, u) in params.items():
            if n in system.parameters or n in design_vals or n in auto:
                system.parameters[n] = (v, u)
        if "seed" in params:
            system.seeds["ocean.seed"] = int(params["seed"][0])
        if new.inertia_coefficient and {"ocean", "vehicle"} <= set(system.units) and not any(
                c.dst == "vehicle.current_acceleration" for c in system.connections):
            system.connect("ocean.current_acceleration", "vehicle.current_acceleration")
    for k, v in other.items():
        old_v, unit = system.parameters[k]
        system.parameters[k] = (_like(v, old_v, k), unit)
    resolve_bindings(system)


def _same(a, b) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=0.0)
    return a == b


def _like(value, old, name):
    kind = bool if isinstance(old, bool) else int if isinstance(old, int) else float
    return coerce(name, value, kind)


def _coerce_unit_value(system: System, unit: str, var: str, value: Any) -> Any:
    decl = system.unit(unit)
    kind = None
    if decl.kind == "fmu" and decl.source and Path(decl.source).is_file():
        variables = fmu_variables(decl.source)
        v = variables.get(var)
        if v is None:
            raise SystemError_(f"unit '{unit}' has no variable '{var}'{suggest(var, variables)}")
        if v.causality not in ("parameter", "input"):
            raise SystemError_(f"unit '{unit}': variable '{var}' has causality {v.causality}; only parameters "
                               f"and inputs can be set")
        kind = {"Real": float, "Integer": int, "Enumeration": int, "Boolean": bool}.get(v.type)
        if v.type == "String":
            return str(value)
    elif var in decl.parameters and decl.parameters[var] is not None:
        old = decl.parameters[var]
        kind = bool if isinstance(old, bool) else int if isinstance(old, int) else float
    if kind is None:
        return parse_value(value) if isinstance(value, str) else value
    return coerce(f"{unit}.{var}", value, kind)
