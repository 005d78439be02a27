"""The physical design: one set of quantities, the bindings that carry them to units, default systems.

By role: :mod:`~vrtcosim.design.quantities` (``Design``: every quantity once, derived values,
checks), :mod:`~vrtcosim.design.bindings` (derived from each design model's declared variables),
:mod:`~vrtcosim.design.parsing` and :mod:`~vrtcosim.design.values` (values from text and files),
:mod:`~vrtcosim.design.systems` (the default system), :mod:`~vrtcosim.design.overrides`
(``--set``/``--params`` on a design or a system), :mod:`~vrtcosim.design.text` (``vrtcosim design``).
"""
from vrtcosim.design.bindings import (
    BINDING_EXCEPTIONS,
    BINDINGS,
    DESIGN_MODELS,
    DESIGN_ONLY,
    bindings_for,
    resolve_bindings,
    unit_parameters,
    verify_bindings,
)
from vrtcosim.design.errors import DesignError, DesignWarning
from vrtcosim.design.overrides import apply_values, configure
from vrtcosim.design.parsing import coerce, parse_set, parse_value
from vrtcosim.design.quantities import MAX_THRUSTER_PAIRS, Design, current_std
from vrtcosim.design.systems import DEFAULT_STEP, DEFAULT_STOP, UNIT_ORDER, check_system, default_system, thruster_units
from vrtcosim.design.text import format_design
from vrtcosim.design.values import load_params
from vrtcosim_fmus.common.formulas import drag_constant, steady_thrust_coefficient

__all__ = [
    "Design",
    "DesignError",
    "DesignWarning",
    "BINDINGS",
    "BINDING_EXCEPTIONS",
    "DESIGN_MODELS",
    "DESIGN_ONLY",
    "UNIT_ORDER",
    "default_system",
    "configure",
    "apply_values",
    "resolve_bindings",
    "check_system",
    "verify_bindings",
    "unit_parameters",
    "parse_set",
    "parse_value",
    "coerce",
    "load_params",
    "format_design",
    "steady_thrust_coefficient",
    "drag_constant",
    "current_std",
    "DEFAULT_STEP",
    "DEFAULT_STOP",
    "bindings_for",
    "thruster_units",
    "MAX_THRUSTER_PAIRS",
]
