"""SSP 1.0 values: .ssv parameter sets (read/write), value parsing and text, unit definitions."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Dict, Iterable, Mapping, Optional, Tuple

from lxml import etree

from vrtcosim.files import InputError, read_input, strict_float, strict_int, write_bytes
from vrtcosim.ssp.xml import (  # noqa: F401
    PARAMETER_SET,
    XMLNS,
    SspError,
    checked_bytes,
    local_name,
    parse_xml,
    qname,
    schema_errors,
    to_xml_bytes,
    validate_xml,
)
from vrtcosim_fmus.common.units import UNIT_DEFINITIONS


# ============================================================================ values
def type_of_value(value: Any) -> str:
    if isinstance(value, bool):
        return "Boolean"
    if isinstance(value, int):
        return "Integer"
    if isinstance(value, float):
        return "Real"
    if isinstance(value, str):
        return "String"
    raise SspError(f"value {value!r} of type {type(value).__name__} cannot be written to SSP")


def value_text(value: Any, typ: str, where: str) -> str:
    if typ == "Real":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SspError(f"{where}: {value!r} is not a Real value")
        v = float(value)
        if not math.isfinite(v):
            raise SspError(f"{where}: {v!r} is not finite")
        return repr(v)
    if typ in ("Integer", "Enumeration"):
        if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, float) and value.is_integer())):
            raise SspError(f"{where}: {value!r} is not an Integer value")
        return str(int(value))
    if typ == "Boolean":
        if isinstance(value, bool) or value in (0, 1):
            return "true" if value else "false"
        raise SspError(f"{where}: {value!r} is not a Boolean value")
    if typ == "String":
        return str(value)
    raise SspError(f"{where}: type {typ} is not supported")


def parse_ssv_value(typ: str, text: Optional[str], where: str) -> Any:
    if text is None:
        raise SspError(f"{where}: missing value")
    s = text.strip()
    if typ == "String":
        return text
    if typ not in ("Real", "Integer", "Enumeration", "Boolean"):
        raise SspError(f"{where}: parameter type {typ} is not supported")
    try:
        if typ == "Real":  # xs:double's lexical space: ASCII digits ('1_2', full-width digits refused)
            value: Any = strict_float(s)
        elif typ == "Boolean":
            value = {"true": True, "1": True, "false": False, "0": False}[s]
        else:
            value = strict_int(s)
    except (ValueError, KeyError):
        raise SspError(f"{where}: value {text!r} is not a valid {typ}") from None
    if typ == "Real" and not math.isfinite(value):
        raise SspError(f"{where}: value {text!r} is not finite")
    return value


# ============================================================================ .ssv
#: the largest .ssv read (a parameter set of the project's systems is a few kB)
MAX_SSV_BYTES = 64 << 20


def write_ssv(path, values: Mapping[str, Any], name: str = PARAMETER_SET, description: Optional[str] = None,
              types: Optional[Mapping[str, str]] = None) -> Path:
    """Write an SSP 1.0 parameter set.  ``values``: name -> value or (value, unit)."""
    root = ssv_element(values, name=name, description=description, types=types, where=str(path))
    data = to_xml_bytes(root)
    errs = schema_errors(root, "ssv")
    if errs:  # pragma: no cover - a bug here, not the user's
        raise SspError(f"{path}: the written parameter set violates the SSV schema: {errs[0]}")
    path = Path(path)
    write_bytes(path, data, what="parameter set")
    return path


def ssv_element(values: Mapping[str, Any], name: str, description: Optional[str] = None,
                 types: Optional[Mapping[str, str]] = None, units_table: Optional[Mapping[str, Any]] = None,
                 where: str = "parameter set"):
    root = etree.Element(qname("ssv", "ParameterSet"), nsmap={"ssv": XMLNS["ssv"], "ssc": XMLNS["ssc"]})
    root.set("version", "1.0")
    root.set("name", name)
    if description:
        root.set("description", description)
    params = etree.SubElement(root, qname("ssv", "Parameters"))
    used_units = []
    for pname, val in values.items():
        unit = ""
        if isinstance(val, tuple):
            val, unit = val
        typ = (types or {}).get(pname) or type_of_value(val)
        p = etree.SubElement(params, qname("ssv", "Parameter"), name=pname)
        el = etree.SubElement(p, qname("ssv", typ))
        el.set("value", value_text(val, typ, f"{where}: parameter {pname!r}"))
        if typ == "Real" and unit:
            el.set("unit", unit)
            used_units.append(unit)
    if used_units:
        units_element(root, used_units, qname("ssv", "Units"), units_table)
    return root


def read_ssv(path, with_units: bool = False, validate: bool = True) -> Dict[str, Any]:
    """An .ssv parameter set as {name: value} (Real -> float, Integer -> int, Boolean -> bool).

    ``with_units``: {name: (value, unit)}.  Errors name the file and line.
    """
    path = Path(path)
    if not path.exists():
        raise SspError(f"{path}: no such parameter file")
    try:  # a regular file (a FIFO or a device: a message, not a hang), bounded before reading
        data = read_input(path, what="parameter set", max_bytes=MAX_SSV_BYTES)
    except InputError as e:
        raise SspError(str(e)) from None
    root = parse_xml(data, str(path))
    if validate:
        validate_xml(root, "ssv", str(path))
    if root.tag != qname("ssv", "ParameterSet"):
        raise SspError(f"{path} line {root.sourceline}: expected an ssv:ParameterSet, found {local_name(root)}")
    out = read_parameter_set(root, str(path))
    params = root.find(qname("ssv", "Parameters"))
    for k, (v, u, t) in list(out.items()):  # a unit the file defines its own way: into the project's unit
        theirs = unit_definition(params, u) if u else None
        if theirs is not None:
            try:
                out[k] = (convert_to_fmu_unit(v, t, u, theirs, None), u, t)
            except ValueError as e:
                raise SspError(f"{path}: parameter {k!r}: {e}") from None
    if with_units:
        return {k: (v, u) for k, (v, u, _t) in out.items()}
    return {k: v for k, (v, _u, _t) in out.items()}


def read_parameter_set(root, where: str) -> Dict[str, Tuple[Any, str, str]]:
    """name -> (value, unit, type) of an ssv:ParameterSet element."""
    out: Dict[str, Tuple[Any, str, str]] = {}
    params = root.find(qname("ssv", "Parameters"))
    if params is None:
        raise SspError(f"{where} line {root.sourceline}: ssv:ParameterSet has no ssv:Parameters")
    for p in params.findall(qname("ssv", "Parameter")):
        name = p.get("name")
        if not name:
            raise SspError(f"{where} line {p.sourceline}: ssv:Parameter without a name")
        typed = [c for c in p if isinstance(c.tag, str) and c.tag.startswith("{" + XMLNS["ssv"]) and
                 local_name(c) != "Annotations"]
        if not typed:
            raise SspError(f"{where} line {p.sourceline}: parameter {name!r} has no value element")
        el = typed[0]
        typ = local_name(el)
        if typ == "Binary":
            raise SspError(f"{where} line {el.sourceline}: parameter {name!r}: Binary values are not supported")
        value = parse_ssv_value(typ, el.get("value"), f"{where} line {el.sourceline}: parameter {name!r}")
        if name in out:
            raise SspError(f"{where} line {p.sourceline}: parameter {name!r} is given twice")
        out[name] = (value, el.get("unit") or "", typ)
    return out



BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def unit_definition(el, name: str) -> Optional[Dict[str, float]]:
    """The SSP's own definition of unit ``name`` as seen from ``el``: the nearest ssv:Units / ssd:Units above it.

    {kg, m, s, A, K, mol, cd, rad, factor, offset} of its ssc:BaseUnit, or None where the SSP defines none.
    """
    node = el
    while node is not None:
        for tag in (qname("ssv", "Units"), qname("ssd", "Units")):
            units = node.find(tag)
            if units is None:
                continue
            for u in units.findall(qname("ssc", "Unit")):
                if u.get("name") != name:
                    continue
                b = u.find(qname("ssc", "BaseUnit"))
                if b is None:
                    return None
                where = f"line {b.sourceline}: unit {name!r}"
                d = {}
                for k in BASE_UNITS:
                    d[k] = parse_ssv_value("Integer", b.get(k, "0"), where + f" exponent {k}")
                for k, default in (("factor", "1"), ("offset", "0")):
                    d[k] = parse_ssv_value("Real", b.get(k, default), where + f" {k}")
                if d["factor"] == 0:
                    raise SspError(f"{where}: factor 0")
                return d
        node = node.getparent()
    return None


def _describe(d: Mapping[str, float]) -> str:
    dims = " ".join(f"{k}^{int(d.get(k, 0))}" for k in BASE_UNITS if d.get(k, 0)) or "1"
    return f"{dims} (factor {d.get('factor', 1.0):g}, offset {d.get('offset', 0.0):g})"


def convert_to_fmu_unit(value, typ: str, name: str, theirs: Mapping[str, float],
                        fmu: Optional[Mapping[str, float]]) -> Any:
    """``value`` in the SSP's unit ``name`` as the FMU's unit of that name (BaseUnit factor/offset).

    ``fmu``: the FMU's definition (its modelDescription), else the project's (``vrtcosim_fmus.common.units``);
    the same dimensions with another factor or offset convert, other dimensions are refused.
    """
    ours = fmu if fmu is not None else ({**{"factor": 1.0, "offset": 0.0}, **UNIT_DEFINITIONS[name]} if name in UNIT_DEFINITIONS else None)
    if ours is None:
        return value  # nothing to compare with: the name is all there is
    if any(int(theirs.get(k, 0) or 0) != int(ours.get(k, 0) or 0) for k in BASE_UNITS):
        raise ValueError(f"the SSP defines unit {name!r} as {_describe(theirs)}, the FMU's {name!r} is "
                         f"{_describe(ours)}: other dimensions, no conversion")
    f_s, o_s = float(theirs.get("factor", 1.0)), float(theirs.get("offset", 0.0))
    f_f, o_f = float(ours.get("factor", 1.0) or 1.0), float(ours.get("offset", 0.0) or 0.0)
    if (f_s, o_s) == (f_f, o_f):
        return value
    if typ != "Real":
        raise ValueError(f"unit {name!r} is defined differently from the FMU's ({_describe(theirs)} vs "
                         f"{_describe(ours)}), and a {typ} cannot be converted")
    out = ((f_s * float(value) + o_s) - o_f) / f_f
    if not math.isfinite(out):
        raise ValueError(f"{value!r} {name} is not finite in the FMU's {name!r}")
    return out


def ssc_type(fmi_type: str) -> str:
    return {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String",
            "Enumeration": "Integer"}.get(fmi_type, fmi_type)


def units_element(parent, names: Iterable[str], tag: str, table: Optional[Mapping[str, Any]] = None):
    node = etree.SubElement(parent, tag)
    for name in sorted(set(names)):
        bu = etree.SubElement(etree.SubElement(node, qname("ssc", "Unit"), name=name), qname("ssc", "BaseUnit"))
        if table and name in table:
            exps = table[name]
        elif name in UNIT_DEFINITIONS:
            exps = dict(UNIT_DEFINITIONS[name])
        else:
            raise SspError(f"unit {name!r} has no definition (not in the FMUs' UnitDefinitions nor in "
                           f"vrtcosim_fmus.common.units)")
        for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
            if exps.get(k):
                bu.set(k, str(int(exps[k])))
        if exps.get("factor", 1.0) != 1.0:
            bu.set("factor", repr(float(exps["factor"])))
        if exps.get("offset", 0.0) != 0.0:
            bu.set("offset", repr(float(exps["offset"])))
    return node


