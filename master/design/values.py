"""Values from files: a ``--params FILE`` (.ssv) of design quantities and ``unit.variable`` names."""
from __future__ import annotations

from typing import Any, Dict, Optional

from vrtcosim.design.errors import DesignError
from vrtcosim.design.quantities import Design
from vrtcosim.ssp import read_ssv
from vrtcosim.units.python import spec_variables


def load_params(path) -> Dict[str, Any]:
    """Values of a ``--params FILE`` (.ssv): design quantities and/or ``unit.variable`` names.

    A value's ``unit`` must be the quantity's (or the unit variable's) unit, as SSP import requires:
    no silent reinterpretation (12000 g is not 12000 kg).
    """
    out = {}
    for name, (value, unit) in read_ssv(path, with_units=True).items():
        want = _expected_unit(name)
        if unit and want is not None and unit != want:
            raise DesignError(f"{path}: parameter {name!r} = {value!r} has unit {unit!r}, but {name!r} is in "
                              f"{want!r} (give the value in {want!r}; no unit conversion is done)")
        if unit and want is None:
            raise DesignError(f"{path}: parameter {name!r} has unit {unit!r}, which cannot be checked: "
                              f"{name!r} is neither a design quantity nor a variable of a known unit")
        out[name] = value
    return out


def _expected_unit(name: str) -> Optional[str]:
    """The unit of a design quantity or of a project unit's variable ('' if unitless), None if unknown."""
    if name in Design.names():
        return Design.unit_of(name)
    unit, _, var = name.partition(".")
    try:

        v = spec_variables(unit).get(var)
    except (ValueError, ImportError):
        return None
    return None if v is None else (v.unit or "")
