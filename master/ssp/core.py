"""SSP 1.0 import and export of a :class:`~vrtcosim.system.System`.

Layout of an exported ``.ssp`` (a zip archive)::

    SystemStructure.ssd        the system: components, connectors, connections,
                               units, default experiment
    resources/Thruster.fmu ... the FMUs
    resources/design.ssv       the physical design: each quantity once
    resources/design.ssm       ... mapped to every unit variable that needs it
    resources/<unit>.ssv       each component's resolved parameter values

Why both a system-level design and per-component parameter sets: the SSP
standard's way to define a value once and bind it to several components is a
system-level ParameterBinding whose ParameterMapping maps one source name to
several hierarchical targets ("rho" -> "thruster.rho", "vehicle.rho",
"controller.rho"); bindings at the system level take precedence over those of
the components.  The peers read only component-level bindings: libcosim
(ssp_parser.cpp) reads a component's ParameterBindings with the set inline or
by ``source`` and applies the first set by default; ecos groups every
component's sets by the ParameterSet ``name`` and applies one only when named at
initialisation (all sets here are named :data:`PARAMETER_SET`); fmpy's SSP
runner parses (and schema-validates) every binding but applies none.  So the
design lives once at the system level (what :func:`load_ssp` applies last), and
its resolved values are repeated per component (what the peers apply); both are
written from the same System, so they agree.

The step size, which SSP 1.0 has no attribute for, is written twice: as the OSP
annotation libcosim reads (``osp:Algorithm/osp:FixedStepAlgorithm
baseStepSize``; without it libcosim has no algorithm and crashes unless one is
passed) and in a ``vrtcosim`` annotation together with the algorithm,
Gauss-Seidel order, multi-rate factors and seeds.  A unit's ``step_multiple``
also becomes the OSP ``StepSizeHint`` of its component.

Only connected inputs get an input connector: fmpy's SSP runner fails on an
input connector without a connection.  Unconnected inputs' start values go into
the component's parameter set (SSP allows start values of inputs there;
libcosim and ecos apply them).

Every problem of a malformed SSP -- not a zip, no SystemStructure.ssd, an XML
syntax error, a schema violation, an unknown component or connector, a missing
FMU, a bad value -- raises :class:`SspError` with one line naming the file, the
element and its line, before anything runs.
"""
from __future__ import annotations

import atexit
import json
import math
import posixpath
import shutil
import tempfile
import zipfile
from functools import lru_cache
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple
from urllib.parse import unquote, urlparse

from lxml import etree

from vrtcosim.engine.algorithms import ALGORITHMS
from vrtcosim.system import Binding, Connection, Experiment, System, SystemError_, UnitDecl, suggest

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "ssb": "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "vrt": "urn:vrtcosim:ssp-annotations:1",
}
OSP_ANNOTATION = "com.opensimulationplatform"
VRT_ANNOTATION = "org.vrtcosim"
FMU_TYPE = "application/x-fmu-sharedlibrary"
SSV_TYPE = "application/x-ssp-parameter-set"
SSM_TYPE = "application/x-ssp-parameter-mapping"
SSD_NAME = "SystemStructure.ssd"
#: name of every parameter set written (ecos applies a set only when named at init)
PARAMETER_SET = "design"
DESIGN_SSV = "resources/design.ssv"
DESIGN_SSM = "resources/design.ssm"


class SspError(ValueError):
    """A malformed or unsupported SSP (one line naming the file, element and line)."""


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


# ============================================================================ schemas
def schema_dir() -> Path:
    import fmpy.ssp

    return Path(fmpy.ssp.__file__).resolve().parent / "schema"


@lru_cache(maxsize=None)
def _schema(name: str) -> etree.XMLSchema:
    return etree.XMLSchema(etree.parse(str(schema_dir() / name)))


_SCHEMAS = {"ssd": "SystemStructureDescription.xsd", "ssv": "SystemStructureParameterValues.xsd",
            "ssm": "SystemStructureParameterMapping.xsd"}


def schema_errors(root, kind: str = "ssd") -> List[str]:
    """Schema violations of an SSD/SSV/SSM element tree ('line N: message'), [] if valid."""
    if isinstance(root, (str, Path)):
        root = etree.parse(str(root)).getroot()
    elif isinstance(root, bytes):
        root = etree.fromstring(root)
    schema = _schema(_SCHEMAS[kind])
    if schema.validate(root):
        return []
    return [f"line {e.line}: {e.message}" for e in schema.error_log]


# ============================================================================ values
def _type_of_value(value: Any) -> str:
    if isinstance(value, bool):
        return "Boolean"
    if isinstance(value, int):
        return "Integer"
    if isinstance(value, float):
        return "Real"
    if isinstance(value, str):
        return "String"
    raise SspError(f"value {value!r} of type {type(value).__name__} cannot be written to SSP")


def _text(value: Any, typ: str, where: str) -> str:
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


def _parse_value(typ: str, text: Optional[str], where: str) -> Any:
    if text is None:
        raise SspError(f"{where}: missing value")
    s = text.strip()
    if typ == "String":
        return text
    if typ not in ("Real", "Integer", "Enumeration", "Boolean"):
        raise SspError(f"{where}: parameter type {typ} is not supported")
    try:
        if typ == "Real":
            value: Any = float(s)
        elif typ == "Boolean":
            value = {"true": True, "1": True, "false": False, "0": False}[s]
        else:
            value = int(s)
    except (ValueError, KeyError):
        raise SspError(f"{where}: value {text!r} is not a valid {typ}") from None
    if typ == "Real" and not math.isfinite(value):
        raise SspError(f"{where}: value {text!r} is not finite")
    return value


# ============================================================================ .ssv
def write_ssv(path, values: Mapping[str, Any], name: str = PARAMETER_SET, description: Optional[str] = None,
              types: Optional[Mapping[str, str]] = None) -> Path:
    """Write an SSP 1.0 parameter set.  ``values``: name -> value or (value, unit)."""
    root = _ssv_element(values, name=name, description=description, types=types, where=str(path))
    data = _xml_bytes(root)
    errs = schema_errors(root, "ssv")
    if errs:  # pragma: no cover - a bug here, not the user's
        raise SspError(f"{path}: the written parameter set violates the SSV schema: {errs[0]}")
    path = Path(path)
    path.write_bytes(data)
    return path


def _ssv_element(values: Mapping[str, Any], name: str, description: Optional[str] = None,
                 types: Optional[Mapping[str, str]] = None, units_table: Optional[Mapping[str, Any]] = None,
                 where: str = "parameter set"):
    root = etree.Element(_q("ssv", "ParameterSet"), nsmap={"ssv": NS["ssv"], "ssc": NS["ssc"]})
    root.set("version", "1.0")
    root.set("name", name)
    if description:
        root.set("description", description)
    params = etree.SubElement(root, _q("ssv", "Parameters"))
    used_units = []
    for pname, val in values.items():
        unit = ""
        if isinstance(val, tuple):
            val, unit = val
        typ = (types or {}).get(pname) or _type_of_value(val)
        p = etree.SubElement(params, _q("ssv", "Parameter"), name=pname)
        el = etree.SubElement(p, _q("ssv", typ))
        el.set("value", _text(val, typ, f"{where}: parameter '{pname}'"))
        if typ == "Real" and unit:
            el.set("unit", unit)
            used_units.append(unit)
    if used_units:
        _units_element(root, used_units, _q("ssv", "Units"), units_table)
    return root


def read_ssv(path, with_units: bool = False, validate: bool = True) -> Dict[str, Any]:
    """An .ssv parameter set as {name: value} (Real -> float, Integer -> int, Boolean -> bool).

    ``with_units``: {name: (value, unit)}.  Errors name the file and line.
    """
    path = Path(path)
    if not path.is_file():
        raise SspError(f"{path}: no such parameter file")
    root = _parse_xml(path.read_bytes(), str(path))
    if validate:
        _validate(root, "ssv", str(path))
    if root.tag != _q("ssv", "ParameterSet"):
        raise SspError(f"{path} line {root.sourceline}: expected an ssv:ParameterSet, found {_local(root)}")
    out = _read_parameter_set(root, str(path))
    if with_units:
        return {k: (v, u) for k, (v, u, _t) in out.items()}
    return {k: v for k, (v, _u, _t) in out.items()}


def _read_parameter_set(root, where: str) -> Dict[str, Tuple[Any, str, str]]:
    """name -> (value, unit, type) of an ssv:ParameterSet element."""
    out: Dict[str, Tuple[Any, str, str]] = {}
    params = root.find(_q("ssv", "Parameters"))
    if params is None:
        raise SspError(f"{where} line {root.sourceline}: ssv:ParameterSet has no ssv:Parameters")
    for p in params.findall(_q("ssv", "Parameter")):
        name = p.get("name")
        if not name:
            raise SspError(f"{where} line {p.sourceline}: ssv:Parameter without a name")
        typed = [c for c in p if isinstance(c.tag, str) and c.tag.startswith("{" + NS["ssv"]) and
                 _local(c) != "Annotations"]
        if not typed:
            raise SspError(f"{where} line {p.sourceline}: parameter '{name}' has no value element")
        el = typed[0]
        typ = _local(el)
        if typ == "Binary":
            raise SspError(f"{where} line {el.sourceline}: parameter '{name}': Binary values are not supported")
        value = _parse_value(typ, el.get("value"), f"{where} line {el.sourceline}: parameter '{name}'")
        out[name] = (value, el.get("unit") or "", typ)
    return out


# ============================================================================ export
def export_ssp(system: System, path, fmu_paths: Optional[Mapping[str, Any]] = None, *,
               parameter_connectors: bool = True, extra_outputs: Sequence[str] = ()) -> Path:
    """Write ``system`` as an SSP 1.0 archive at ``path`` (see the module docstring for the layout).

    ``fmu_paths``: unit -> .fmu file (default: each unit's ``source``).
    ``extra_outputs``: further ``unit.output`` connectors (fmpy's runner
    records connectors only).  Deterministic: the same system gives the same
    bytes.
    """
    from vrtcosim import __version__

    path = Path(path)
    fmu_paths = dict(fmu_paths or {})
    units = list(system.units.values())
    if not units:
        raise SspError(f"system '{system.name}' has no units to export")
    # ---------------------------------------------------------------- FMUs
    md_vars: Dict[str, Dict[str, Any]] = {}
    md_units: Dict[str, Any] = {}
    resources: Dict[str, Path] = {}  # archive name -> file
    comp_source: Dict[str, str] = {}
    for decl in units:
        if decl.kind != "fmu":
            raise SspError(f"unit '{decl.name}' is a {decl.kind} unit; only FMU units can be exported to SSP")
        src = fmu_paths.get(decl.name, decl.source)
        if not src:
            raise SspError(f"unit '{decl.name}' has no FMU file")
        src = Path(src)
        if not src.is_file():
            raise SspError(f"unit '{decl.name}': FMU {src} does not exist (build it with 'vrtcosim build')")
        md_vars[decl.name], defs = _read_fmu(src, decl.name)
        md_units.update(defs)
        arc = f"resources/{src.name}"
        if arc in resources and resources[arc].resolve() != src.resolve():
            arc = f"resources/{decl.name}_{src.name}"
        resources[arc] = src
        comp_source[decl.name] = arc
    unknown = [n for n in fmu_paths if n not in system.units]
    if unknown:
        raise SspError(f"fmu_paths names unknown unit '{unknown[0]}'{suggest(unknown[0], system.units)}")

    def var(unit: str, name: str, what: str):
        v = md_vars[unit].get(name)
        if v is None:
            raise SspError(f"{what}: unit '{unit}' ({Path(resources[comp_source[unit]]).name}) has no variable "
                           f"'{name}'{suggest(name, md_vars[unit])}")
        return v

    # ---------------------------------------------------------------- connectors
    connectors: Dict[str, Dict[str, Any]] = {d.name: {} for d in units}
    for c in system.connections:
        for unit, name, kind in ((c.src_unit, c.src_var, "output"), (c.dst_unit, c.dst_var, "input")):
            if unit not in system.units:
                raise SspError(f"connection {c.src} -> {c.dst}: unknown unit '{unit}'{suggest(unit, system.units)}")
            v = var(unit, name, f"connection {c.src} -> {c.dst}")
            if v.causality != kind:
                raise SspError(f"connection {c.src} -> {c.dst}: {unit}.{name} is an {v.causality}, not an {kind}")
            connectors[unit][name] = v
    for item in extra_outputs:
        if "." not in item:
            raise SspError(f"extra output {item!r} must be 'unit.variable'")
        unit, name = item.split(".", 1)
        if unit not in system.units:
            raise SspError(f"extra output {item!r}: unknown unit '{unit}'{suggest(unit, system.units)}")
        v = var(unit, name, f"extra output {item!r}")
        if v.causality != "output":
            raise SspError(f"extra output {item!r} is an {v.causality}, not an output")
        connectors[unit][name] = v
    for decl in units:
        for name in decl.parameters:
            v = var(decl.name, name, f"unit '{decl.name}' parameter")
            if v.causality not in ("parameter", "input"):
                raise SspError(f"unit '{decl.name}': '{name}' has causality {v.causality} and cannot be set")
            if parameter_connectors and v.causality == "parameter":
                connectors[decl.name].setdefault(name, v)

    # ---------------------------------------------------------------- SSD
    nsmap = {k: NS[k] for k in ("ssd", "ssc", "ssv", "osp", "vrt")}
    root = etree.Element(_q("ssd", "SystemStructureDescription"), nsmap=nsmap)
    root.set("version", "1.0")
    root.set("name", system.name)
    root.set("generationTool", f"vrtcosim {__version__}")
    if system.description:
        root.set("description", system.description)
    sysel = etree.SubElement(root, _q("ssd", "System"), name=system.name)
    if system.description:
        sysel.set("description", system.description)
    files: Dict[str, bytes] = {}
    if system.parameters:
        for b in system.bindings:
            if b.parameter not in system.parameters:
                raise SspError(f"binding {b.unit}.{b.variable}: no system parameter '{b.parameter}'"
                               f"{suggest(b.parameter, system.parameters)}")
            if b.unit not in system.units:
                raise SspError(f"binding of '{b.parameter}': unknown unit '{b.unit}'{suggest(b.unit, system.units)}")
            var(b.unit, b.variable, f"binding of '{b.parameter}'")
        types = {}
        for n, (v, _u) in system.parameters.items():
            try:
                types[n] = _type_of_value(v)
            except SspError as e:
                raise SspError(f"system parameter '{n}': {e}") from None
        pvals = {n: (v, u if types[n] == "Real" else "") for n, (v, u) in system.parameters.items()}
        ssv = _ssv_element(pvals, name=PARAMETER_SET, description=f"system-level parameters of {system.name}: "
                           "each physical quantity once (vrtcosim.design)", types=types, units_table=md_units,
                           where=DESIGN_SSV)
        files[DESIGN_SSV] = _checked(ssv, "ssv", DESIGN_SSV)
        pbs = etree.SubElement(sysel, _q("ssd", "ParameterBindings"))
        pb = etree.SubElement(pbs, _q("ssd", "ParameterBinding"), source=DESIGN_SSV)
        if system.bindings:
            ssm = etree.Element(_q("ssm", "ParameterMapping"), nsmap={"ssm": NS["ssm"], "ssc": NS["ssc"]})
            ssm.set("version", "1.0")
            for b in system.bindings:
                etree.SubElement(ssm, _q("ssm", "MappingEntry"), source=b.parameter, target=f"{b.unit}.{b.variable}")
            files[DESIGN_SSM] = _checked(ssm, "ssm", DESIGN_SSM)
            etree.SubElement(pb, _q("ssd", "ParameterMapping"), source=DESIGN_SSM)
    elements = etree.SubElement(sysel, _q("ssd", "Elements"))
    used_units: List[str] = []
    for decl in units:
        comp = etree.SubElement(elements, _q("ssd", "Component"), name=decl.name, type=FMU_TYPE,
                                source=comp_source[decl.name], implementation="CoSimulation")
        if connectors[decl.name]:
            cons = etree.SubElement(comp, _q("ssd", "Connectors"))
            for name, v in connectors[decl.name].items():
                con = etree.SubElement(cons, _q("ssd", "Connector"), name=name, kind=v.causality)
                t = etree.SubElement(con, _q("ssc", _ssc_type(v.type)))
                if v.type == "Real" and v.unit:
                    t.set("unit", v.unit)
                    used_units.append(v.unit)
        if decl.parameters:
            vals, types = {}, {}
            for name, value in decl.parameters.items():
                v = md_vars[decl.name][name]
                types[name] = "Integer" if v.type == "Enumeration" else v.type
                vals[name] = (value, v.unit or "") if v.type == "Real" else value
            arc = f"resources/{decl.name}.ssv"
            if arc in files or arc in resources:
                raise SspError(f"unit '{decl.name}': resource name {arc} collides")
            ssv = _ssv_element(vals, name=PARAMETER_SET, description=f"parameters of component {decl.name}",
                               types=types, units_table=md_units, where=arc)
            files[arc] = _checked(ssv, "ssv", arc)
            pbs = etree.SubElement(comp, _q("ssd", "ParameterBindings"))
            etree.SubElement(pbs, _q("ssd", "ParameterBinding"), source=arc)
        ann = []
        if decl.step_multiple != 1:
            a = etree.Element(_q("ssc", "Annotation"), type=OSP_ANNOTATION)
            etree.SubElement(a, _q("osp", "StepSizeHint"), value=repr(system.experiment.step * decl.step_multiple))
            ann.append(a)
        extra = {}
        if decl.step_multiple != 1:
            extra["stepMultiple"] = str(decl.step_multiple)
        if decl.isolated:
            extra["isolated"] = "true"
        if decl.options:
            try:
                extra["options"] = json.dumps(decl.options, sort_keys=True)
            except TypeError:
                raise SspError(f"unit '{decl.name}': options {decl.options!r} cannot be written to SSP") from None
        if extra:
            a = etree.Element(_q("ssc", "Annotation"), type=VRT_ANNOTATION)
            etree.SubElement(a, _q("vrt", "Unit"), **extra)
            ann.append(a)
        if ann:
            anns = etree.SubElement(comp, _q("ssd", "Annotations"))
            for a in ann:
                anns.append(a)
    if system.connections:
        conns = etree.SubElement(sysel, _q("ssd", "Connections"))
        for c in system.connections:
            etree.SubElement(conns, _q("ssd", "Connection"), startElement=c.src_unit, startConnector=c.src_var,
                             endElement=c.dst_unit, endConnector=c.dst_var)
    if system.seeds:
        anns = etree.SubElement(sysel, _q("ssd", "Annotations"))
        a = etree.SubElement(anns, _q("ssc", "Annotation"), type=VRT_ANNOTATION)
        s = etree.SubElement(a, _q("vrt", "Seeds"))
        for k, v in system.seeds.items():
            etree.SubElement(s, _q("vrt", "Seed"), name=str(k), value=str(int(v)))
    if used_units:
        _units_element(root, used_units, _q("ssd", "Units"), md_units)
    ex = system.experiment
    if ex.algorithm not in ALGORITHMS:
        raise SspError(f"experiment algorithm {ex.algorithm!r} must be one of {', '.join(ALGORITHMS)}")
    de = etree.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=repr(float(ex.start)),
                          stopTime=repr(float(ex.stop)))
    anns = etree.SubElement(de, _q("ssd", "Annotations"))
    a = etree.SubElement(anns, _q("ssc", "Annotation"), type=OSP_ANNOTATION)
    alg = etree.SubElement(a, _q("osp", "Algorithm"))
    etree.SubElement(alg, _q("osp", "FixedStepAlgorithm"), baseStepSize=repr(float(ex.step)))
    a = etree.SubElement(anns, _q("ssc", "Annotation"), type=VRT_ANNOTATION)
    vex = etree.SubElement(a, _q("vrt", "Experiment"), stepSize=repr(float(ex.step)), algorithm=ex.algorithm)
    if ex.order:
        vex.set("order", " ".join(ex.order))
    ssd_bytes = _checked(root, "ssd", SSD_NAME)

    # ---------------------------------------------------------------- zip
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        _zwrite(z, SSD_NAME, ssd_bytes)
        for name in sorted(set(files) | set(resources)):
            _zwrite(z, name, files[name] if name in files else resources[name].read_bytes())
    tmp.replace(path)
    return path


def _zwrite(z: zipfile.ZipFile, name: str, data: bytes) -> None:
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o644 << 16
    z.writestr(info, data)


def _ssc_type(fmi_type: str) -> str:
    return {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String",
            "Enumeration": "Integer"}.get(fmi_type, fmi_type)


def _units_element(parent, names: Iterable[str], tag: str, table: Optional[Mapping[str, Any]] = None):
    from vrtcosim_fmus.common.units import UNITS

    node = etree.SubElement(parent, tag)
    for name in sorted(set(names)):
        bu = etree.SubElement(etree.SubElement(node, _q("ssc", "Unit"), name=name), _q("ssc", "BaseUnit"))
        if table and name in table:
            exps = table[name]
        elif name in UNITS:
            exps = dict(UNITS[name])
        else:
            raise SspError(f"unit '{name}' has no definition (not in the FMUs' UnitDefinitions nor in "
                           f"vrtcosim_fmus.common.units)")
        for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
            if exps.get(k):
                bu.set(k, str(int(exps[k])))
        if exps.get("factor", 1.0) != 1.0:
            bu.set("factor", repr(float(exps["factor"])))
        if exps.get("offset", 0.0) != 0.0:
            bu.set("offset", repr(float(exps["offset"])))
    return node


def _read_fmu(path: Path, unit: str) -> Tuple[Dict[str, Any], Dict[str, Dict[str, float]]]:
    from fmpy import read_model_description

    try:
        md = read_model_description(str(path), validate=False)
    except Exception as e:  # noqa: BLE001
        raise SspError(f"unit '{unit}': cannot read the modelDescription of {path}: {e}") from None
    defs = {}
    for u in md.unitDefinitions or ():
        b = u.baseUnit
        if b is None:
            continue
        defs[u.name] = {k: getattr(b, k) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor",
                                                  "offset")}
    return {v.name: v for v in md.modelVariables}, defs


def _xml_bytes(root) -> bytes:
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def _checked(root, kind: str, name: str) -> bytes:
    errs = schema_errors(root, kind)
    if errs:  # pragma: no cover - a bug here, not the user's
        raise SspError(f"{name}: the written document violates the SSP 1.0 schema: {errs[0]}")
    return _xml_bytes(root)


# ============================================================================ import
class _Source:
    """The files of an SSP: a zip archive, an unzipped folder, or the folder of a bare .ssd."""

    def __init__(self, path: Path):
        self.path = path
        self.zip: Optional[zipfile.ZipFile] = None
        self.dir: Optional[Path] = None
        self.ssd = SSD_NAME
        if path.is_dir():
            self.dir = path
        elif path.is_file() and path.suffix.lower() == ".ssd":
            self.dir = path.parent
            self.ssd = path.name
        elif path.is_file():
            if not zipfile.is_zipfile(path):
                raise SspError(f"{path}: not an SSP archive (not a zip file; an .ssp is a zip holding "
                               f"{SSD_NAME})")
            try:
                self.zip = zipfile.ZipFile(path)
                self.names = set(self.zip.namelist())
            except (zipfile.BadZipFile, OSError) as e:
                raise SspError(f"{path}: not a readable zip archive: {e}") from None
        else:
            raise SspError(f"{path}: no such SSP file or folder")

    def label(self, name: str) -> str:
        if self.zip is not None:
            return f"{self.path}: {name}"
        return str(self.dir / name) if self.dir is not None else name

    def exists(self, name: str) -> bool:
        if self.zip is not None:
            return name in self.names
        return (self.dir / name).is_file()

    def read(self, name: str) -> bytes:
        if self.zip is not None:
            try:
                return self.zip.read(name)
            except KeyError:
                raise SspError(f"{self.label(name)}: not in the archive") from None
            except (zipfile.BadZipFile, OSError) as e:
                raise SspError(f"{self.label(name)}: cannot be read: {e}") from None
        p = self.dir / name
        if not p.is_file():
            raise SspError(f"{p}: no such file")
        return p.read_bytes()

    def file(self, name: str, extract_dir: Optional[Path]) -> Path:
        """A filesystem path of the resource (extracted from a zip archive)."""
        if self.zip is None:
            return (self.dir / name).resolve()
        assert extract_dir is not None
        dest = extract_dir / name
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_bytes(self.read(name))
        return dest

    def close(self):
        if self.zip is not None:
            self.zip.close()


def _parse_xml(data: bytes, label: str):
    parser = etree.XMLParser(remove_comments=True, resolve_entities=False, no_network=True)
    try:
        return etree.fromstring(data, parser)
    except etree.XMLSyntaxError as e:
        line = getattr(e, "lineno", None) or (e.position[0] if getattr(e, "position", None) else "?")
        msg = getattr(e, "msg", None) or str(e)
        raise SspError(f"{label} line {line}: XML syntax error: {msg}") from None


def _validate(root, kind: str, label: str) -> None:
    schema = _schema(_SCHEMAS[kind])
    if not schema.validate(root):
        e = schema.error_log[0] if len(schema.error_log) else None
        if e is None:  # pragma: no cover
            raise SspError(f"{label}: violates the SSP 1.0 schema")
        more = f" (and {len(schema.error_log) - 1} more)" if len(schema.error_log) > 1 else ""
        raise SspError(f"{label} line {e.line}: SSP 1.0 schema violation: {_short(e.message)}{more}")


def _short(message: str) -> str:
    """'{http://ssp-standard.org/SSP1/SystemStructureDescription}Connector' -> 'ssd:Connector'."""
    for prefix, uri in NS.items():
        message = message.replace("{" + uri + "}", prefix + ":")
    return message


def _local(el) -> str:
    return etree.QName(el).localname


def _resolve_uri(base: str, uri: str) -> str:
    """An SSP resource URI relative to the SSD's folder -> a normalised archive name."""
    p = urlparse(uri)
    if p.scheme == "file":
        return unquote(p.path)
    if p.scheme and len(p.scheme) > 1:
        raise SspError(f"URI scheme '{p.scheme}:' is not supported")
    name = posixpath.normpath(posixpath.join(posixpath.dirname(base), unquote(uri)))
    if name.startswith("../") or name == "..":
        raise SspError(f"'{uri}' points outside the SSP")
    return name


_CLEANUP: List[Path] = []


def _cleanup():  # pragma: no cover - at interpreter exit
    for d in _CLEANUP:
        shutil.rmtree(d, ignore_errors=True)


atexit.register(_cleanup)


def load_ssp(path, *, validate: bool = True, check_fmus: bool = True, extract_dir=None) -> System:
    """Read an SSP 1.0 system: a ``.ssp`` archive, an unzipped folder, or a bare ``.ssd``.

    Applies, unlike fmpy's SSP runner, every ParameterBinding (component-level
    sets first, then system-level ones, which take precedence as SSP 1.0
    requires) and the DefaultExperiment (start, stop, and the step from the
    vrtcosim or OSP annotation).  FMUs of an archive are extracted to
    ``extract_dir`` (default: a temporary folder removed at exit).
    ``check_fmus``: check connectors and parameters against each FMU's
    modelDescription (names, causality, type, unit).
    """
    path = Path(path)
    src = _Source(path)
    try:
        return _load(src, validate=validate, check_fmus=check_fmus, extract_dir=extract_dir)
    finally:
        src.close()


def _load(src: _Source, *, validate: bool, check_fmus: bool, extract_dir) -> System:
    if not src.exists(src.ssd):
        found = sorted(src.names)[:5] if src.zip is not None else []
        hint = f" (found: {', '.join(found)}{' ...' if len(src.names) > 5 else ''})" if found else ""
        where = f"{src.path}" if src.zip is not None else f"{src.dir}"
        raise SspError(f"{where}: no {src.ssd}{' in the archive' if src.zip is not None else ''}{hint}")
    label = src.label(src.ssd)
    root = _parse_xml(src.read(src.ssd), label)
    if root.tag != _q("ssd", "SystemStructureDescription"):
        raise SspError(f"{label} line {root.sourceline}: the root element is {root.tag}, not "
                       f"ssd:SystemStructureDescription (SSP 1.0)")
    if validate:
        _validate(root, "ssd", label)
    version = root.get("version", "")
    if not version.startswith("1."):
        raise SspError(f"{label} line {root.sourceline}: SSD version {version!r} is not SSP 1.x")

    def err(el, msg):
        return SspError(f"{label} line {el.sourceline}: {msg}")

    sysel = root.find(_q("ssd", "System"))
    if sysel is None:
        raise err(root, "no ssd:System")
    system = System(name=sysel.get("name") or root.get("name") or "system",
                    description=sysel.get("description") or root.get("description") or "")
    if extract_dir is None and src.zip is not None:
        extract_dir = Path(tempfile.mkdtemp(prefix="vrtcosim_ssp_"))
        _CLEANUP.append(extract_dir)
    elif extract_dir is not None:
        extract_dir = Path(extract_dir)
        extract_dir.mkdir(parents=True, exist_ok=True)

    # ---------------------------------------------------------------- components
    comp_connectors: Dict[str, Dict[str, Tuple[str, str, str, Any]]] = {}
    comp_vars: Dict[str, Dict[str, Any]] = {}
    comp_el: Dict[str, Any] = {}
    hints: Dict[str, Tuple[float, Any]] = {}
    elements = sysel.find(_q("ssd", "Elements"))
    for el in (list(elements) if elements is not None else []):
        if not isinstance(el.tag, str):
            continue
        kind = _local(el)
        if kind != "Component":
            raise err(el, f"ssd:{kind} '{el.get('name')}' is not supported (only FMU components, no nested "
                          f"systems or signal dictionaries)")
        name = el.get("name")
        if not name:
            raise err(el, "ssd:Component without a name")
        if name in comp_el:
            raise err(el, f"component '{name}' is declared twice")
        ctype = el.get("type", FMU_TYPE)
        if ctype != FMU_TYPE:
            raise err(el, f"component '{name}' has type {ctype!r}; only {FMU_TYPE} (an FMU) is supported")
        source = el.get("source")
        if not source:
            raise err(el, f"component '{name}' has no source")
        try:
            arc = _resolve_uri(src.ssd, source)
        except SspError as e:
            raise err(el, f"component '{name}': source {source}: {e}") from None
        if not src.exists(arc):
            raise err(el, f"component '{name}': FMU resource '{source}' is missing"
                          f"{' from the archive' if src.zip is not None else ''}")
        fmu_file = src.file(arc, extract_dir)
        try:
            decl = system.add_unit(name, fmu=str(fmu_file))
        except SystemError_ as e:
            raise err(el, str(e)) from None
        comp_el[name] = el
        if check_fmus:
            try:
                comp_vars[name], _defs = _read_fmu(fmu_file, name)
            except SspError as e:
                raise err(el, str(e)) from None
        cons = {}
        for c in el.findall(f"{_q('ssd', 'Connectors')}/{_q('ssd', 'Connector')}"):
            cname = c.get("name")
            typed = [t for t in c if isinstance(t.tag, str) and t.tag.startswith("{" + NS["ssc"])]
            ctyp = _local(typed[0]) if typed else ""
            unit = typed[0].get("unit", "") if typed else ""
            if cname in cons:
                raise err(c, f"component '{name}': connector '{cname}' is declared twice")
            cons[cname] = (c.get("kind"), ctyp, unit, c)
            if check_fmus:
                _check_connector(err, c, name, cname, c.get("kind"), ctyp, unit, comp_vars[name])
        comp_connectors[name] = cons
        # parameter bindings of the component
        for pb in el.findall(f"{_q('ssd', 'ParameterBindings')}/{_q('ssd', 'ParameterBinding')}"):
            values = _binding_values(src, pb, label, err)
            for pname, (value, unit, typ, pel, pwhere) in values.items():
                if check_fmus:
                    value = _check_parameter(_errf(pwhere), pel, name, pname, value, unit, typ, comp_vars[name])
                decl.parameters[pname] = value
        # annotations
        for a in el.findall(f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}"):
            if a.get("type") == OSP_ANNOTATION:
                h = a.find(_q("osp", "StepSizeHint"))
                if h is not None:
                    hints[name] = (_float_attr(err, h, "value"), h)
            elif a.get("type") == VRT_ANNOTATION:
                u = a.find(_q("vrt", "Unit"))
                if u is not None:
                    if u.get("stepMultiple"):
                        try:
                            decl.step_multiple = int(u.get("stepMultiple"))
                            assert decl.step_multiple >= 1
                        except (ValueError, AssertionError):
                            raise err(u, f"component '{name}': stepMultiple {u.get('stepMultiple')!r} must be a "
                                         f"positive integer") from None
                    decl.isolated = u.get("isolated", "false") in ("true", "1")
                    if u.get("options"):
                        try:
                            decl.options = dict(json.loads(u.get("options")))
                        except (ValueError, TypeError):
                            raise err(u, f"component '{name}': options are not a JSON object") from None

    # ---------------------------------------------------------------- connections
    conns = sysel.find(_q("ssd", "Connections"))
    for c in (conns.findall(_q("ssd", "Connection")) if conns is not None else []):
        se, sc, ee, ec = c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector")
        text = f"connection {se or '<system>'}.{sc} -> {ee or '<system>'}.{ec}"
        if not se or not ee:
            raise err(c, f"{text}: connections to the system's own connectors are not supported")
        for elname in (se, ee):
            if elname not in comp_connectors:
                raise err(c, f"{text}: no component '{elname}'{suggest(elname, comp_connectors)}")
        for elname, cname, want in ((se, sc, "output"), (ee, ec, "input")):
            cons = comp_connectors[elname]
            if cname not in cons:
                raise err(c, f"{text}: component '{elname}' has no connector '{cname}'{suggest(cname, cons)}")
            if cons[cname][0] != want:
                raise err(c, f"{text}: {elname}.{cname} is a connector of kind {cons[cname][0]}; only output -> "
                             f"input connections are supported")
        s_unit, e_unit = comp_connectors[se][sc][2], comp_connectors[ee][ec][2]
        if s_unit and e_unit and s_unit != e_unit and c.get("suppressUnitConversion") not in ("true", "1"):
            raise err(c, f"{text}: unit mismatch ({s_unit} -> {e_unit})")
        if comp_connectors[se][sc][1] != comp_connectors[ee][ec][1]:
            raise err(c, f"{text}: type mismatch ({comp_connectors[se][sc][1]} -> {comp_connectors[ee][ec][1]})")
        tr = [t for t in c if isinstance(t.tag, str) and _local(t).endswith("Transformation")]
        if tr:
            raise err(tr[0], f"{text}: ssc:{_local(tr[0])} is not supported")
        try:
            system.connect(f"{se}.{sc}", f"{ee}.{ec}")
        except SystemError_ as e:
            raise err(c, f"{text}: {e}") from None

    # ---------------------------------------------------------------- system-level parameters
    origin: Dict[str, Tuple[Any, str]] = {}
    for pb in sysel.findall(f"{_q('ssd', 'ParameterBindings')}/{_q('ssd', 'ParameterBinding')}"):
        origin.update(_system_binding(src, pb, label, err, system, comp_vars if check_fmus else None))
    for b in system.bindings:
        value = system.parameters[b.parameter][0]
        if check_fmus:
            pel, pwhere = origin[b.parameter]
            value = _check_parameter(_errf(pwhere), pel, b.unit, b.variable, value,
                                     system.parameters[b.parameter][1], _type_of_value(value), comp_vars[b.unit],
                                     via=b.parameter)
        system.units[b.unit].parameters[b.variable] = value

    # ---------------------------------------------------------------- system annotations
    for a in sysel.findall(f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}"):
        if a.get("type") == VRT_ANNOTATION:
            for s in a.findall(f"{_q('vrt', 'Seeds')}/{_q('vrt', 'Seed')}"):
                try:
                    system.seeds[s.get("name")] = int(s.get("value"))
                except (TypeError, ValueError):
                    raise err(s, f"seed {s.get('name')!r}: value {s.get('value')!r} is not an integer") from None

    # ---------------------------------------------------------------- experiment
    ex = Experiment()
    de = root.find(_q("ssd", "DefaultExperiment"))
    osp_step = vrt_step = None
    if de is not None:
        if de.get("startTime") is not None:
            ex.start = _float_attr(err, de, "startTime")
        if de.get("stopTime") is not None:
            ex.stop = _float_attr(err, de, "stopTime")
        for a in de.findall(f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}"):
            if a.get("type") == OSP_ANNOTATION:
                fs = a.find(f"{_q('osp', 'Algorithm')}/{_q('osp', 'FixedStepAlgorithm')}")
                if fs is not None:
                    osp_step = _float_attr(err, fs, "baseStepSize")
            elif a.get("type") == VRT_ANNOTATION:
                v = a.find(_q("vrt", "Experiment"))
                if v is None:
                    continue
                if v.get("stepSize") is not None:
                    vrt_step = _float_attr(err, v, "stepSize")
                alg = v.get("algorithm", ex.algorithm)
                if alg not in ALGORITHMS:
                    raise err(v, f"algorithm {alg!r} must be one of {', '.join(ALGORITHMS)}")
                ex.algorithm = alg
                if v.get("order"):
                    ex.order = v.get("order").split()
                    for u in ex.order:
                        if u not in system.units:
                            raise err(v, f"order names unknown unit '{u}'{suggest(u, system.units)}")
    if vrt_step is not None:
        ex.step = vrt_step
    elif osp_step is not None:
        ex.step = osp_step
    if not (ex.step > 0 and math.isfinite(ex.step)):
        raise err(de if de is not None else root, f"step size {ex.step!r} must be > 0")
    if not (math.isfinite(ex.start) and math.isfinite(ex.stop)) or ex.stop < ex.start:
        raise err(de if de is not None else root, f"stopTime {ex.stop!r} must be >= startTime {ex.start!r}")
    system.experiment = ex
    for name, (hint, hel) in hints.items():
        m = hint / ex.step
        if not (m >= 1 and abs(m - round(m)) <= 1e-9 * m):
            raise err(hel, f"component '{name}': StepSizeHint {hint!r} s is not a positive integer multiple of "
                           f"the step {ex.step!r} s")
        if system.units[name].step_multiple not in (1, int(round(m))):
            raise err(hel, f"component '{name}': StepSizeHint {hint!r} s disagrees with its stepMultiple")
        system.units[name].step_multiple = int(round(m))
    return system


def _float_attr(err, el, name: str) -> float:
    try:
        v = float(el.get(name))
    except (TypeError, ValueError):
        raise err(el, f"{_local(el)}@{name} = {el.get(name)!r} is not a number") from None
    if not math.isfinite(v):
        raise err(el, f"{_local(el)}@{name} = {el.get(name)!r} is not finite")
    return v


def _load_ref(src: _Source, uri: str, label: str, el, err, kind: str):
    try:
        arc = _resolve_uri(src.ssd, uri)
    except SspError as e:
        raise err(el, f"source {uri}: {e}") from None
    if not src.exists(arc):
        raise err(el, f"{'parameter set' if kind == 'ssv' else 'parameter mapping'} '{uri}' is missing"
                      f"{' from the archive' if src.zip is not None else ''}")
    lab = src.label(arc)
    root = _parse_xml(src.read(arc), lab)
    _validate(root, kind, lab)
    return root, lab


def _binding_raw(src: _Source, pb, label: str, err):
    """The parameter set of one ParameterBinding (inline or by source, prefix applied) and its mapping."""
    ptype = pb.get("type", SSV_TYPE)
    if ptype != SSV_TYPE:
        raise err(pb, f"ParameterBinding of type {ptype!r} is not supported (only {SSV_TYPE})")
    if pb.get("sourceBase", "SSD") != "SSD":
        raise err(pb, "ParameterBinding sourceBase='component' is not supported")
    inline = pb.find(_q("ssd", "ParameterValues"))
    if pb.get("source"):
        ps, where = _load_ref(src, pb.get("source"), label, pb, err, "ssv")
    elif inline is not None:
        ps = inline.find(_q("ssv", "ParameterSet"))
        if ps is None:
            raise err(inline, "ssd:ParameterValues holds no ssv:ParameterSet")
        _validate_fragment(ps, "ssv", label, err)
        where = label
    else:
        raise err(pb, "ParameterBinding has neither a source nor inline ssd:ParameterValues")
    raw = _read_parameter_set_el(ps, where)
    prefix = pb.get("prefix", "")
    if prefix:
        raw = {k[len(prefix):]: v for k, v in raw.items() if k.startswith(prefix)}
    return raw, _mapping(src, pb, label, err)


def _binding_values(src: _Source, pb, label: str, err) -> Dict[str, Tuple[Any, str, str, Any]]:
    """name -> (value, unit, type, element) of one ParameterBinding (mapping and prefix applied)."""
    raw, mapping = _binding_raw(src, pb, label, err)
    if mapping is None:
        return raw
    out = {}
    for name, (value, unit, typ, el, where) in raw.items():
        targets = mapping.get(name)
        if not targets:
            out[name] = (value, unit, typ, el, where)
            continue
        for target, (factor, offset), mel, mwhere in targets:
            v = value
            if factor != 1.0 or offset != 0.0:
                if typ != "Real":
                    raise _at(mwhere, mel, f"a LinearTransformation needs a Real parameter, '{name}' is {typ}")
                v = value * factor + offset
            out[target] = (v, unit, typ, el, where)
    return out


def _read_parameter_set_el(ps, where: str) -> Dict[str, Tuple[Any, str, str, Any]]:
    vals = _read_parameter_set(ps, where)
    els = {p.get("name"): p for p in ps.iter(_q("ssv", "Parameter"))}
    return {k: (v, u, t, els[k], where) for k, (v, u, t) in vals.items()}


def _at(where: str, el, msg: str) -> SspError:
    return SspError(f"{where} line {el.sourceline}: {msg}")


def _errf(where: str):
    return lambda el, msg: _at(where, el, msg)


def _validate_fragment(el, kind: str, label: str, err) -> None:
    """Validate an inline ssv/ssm element (SSP 1.0's XSD admits it only as lax xs:any)."""
    schema = _schema(_SCHEMAS[kind])
    copy = etree.fromstring(etree.tostring(el))
    if not schema.validate(copy):
        e = schema.error_log[0]
        raise err(el, f"inline {etree.QName(el).localname}: SSP 1.0 schema violation: {_short(e.message)}")


def _mapping(src: _Source, pb, label: str, err) -> Optional[Dict[str, List[Tuple[str, Tuple[float, float], Any, str]]]]:
    """source name -> [(target, (factor, offset), entry element, file label)] of a binding's mapping."""
    pm = pb.find(_q("ssd", "ParameterMapping"))
    if pm is None:
        return None
    mtype = pm.get("type", SSM_TYPE)
    if mtype != SSM_TYPE:
        raise err(pm, f"ParameterMapping of type {mtype!r} is not supported (only {SSM_TYPE})")
    if pm.get("source"):
        root, where = _load_ref(src, pm.get("source"), label, pm, err, "ssm")
    else:
        root = pm.find(_q("ssm", "ParameterMapping"))
        if root is None:
            raise err(pm, "ssd:ParameterMapping has neither a source nor an inline ssm:ParameterMapping")
        _validate_fragment(root, "ssm", label, err)
        where = label
    out: Dict[str, List[Tuple[str, Tuple[float, float], Any, str]]] = {}
    for me in root.findall(_q("ssm", "MappingEntry")):
        tr = (1.0, 0.0)
        lt = me.find(_q("ssc", "LinearTransformation"))
        if lt is not None:
            tr = (float(lt.get("factor", 1.0)), float(lt.get("offset", 0.0)))
        elif [t for t in me if isinstance(t.tag, str) and _local(t).endswith("Transformation")]:
            raise _at(where, me, f"mapping of '{me.get('source')}': only ssc:LinearTransformation is supported")
        out.setdefault(me.get("source"), []).append((me.get("target"), tr, me, where))
    return out


def _system_binding(src: _Source, pb, label: str, err, system: System, comp_vars) -> Dict[str, Tuple[Any, str]]:
    """A system-level binding: its values become system parameters bound to unit variables.

    Returns name -> (element, file label) of each parameter, for later messages.
    """
    raw, mapping = _binding_raw(src, pb, label, err)
    origin = {}
    for name, (value, unit, typ, pel, pwhere) in raw.items():
        system.parameters[name] = (value, unit)
        origin[name] = (pel, pwhere)
    entries: List[Tuple[str, str, Tuple[float, float], Any, str]] = []
    if mapping is not None:
        for source, targets in mapping.items():
            if source not in raw:
                raise _at(targets[0][3], targets[0][2], f"mapping entry for '{source}': the parameter set has no "
                                                        f"such parameter{suggest(source, raw)}")
        # in the mapping's document order
        entries = sorted(((s, t, tr, mel, mw) for s, ts in mapping.items() for (t, tr, mel, mw) in ts),
                         key=lambda e: e[3].sourceline or 0)
    for name, (value, unit, typ, pel, pwhere) in raw.items():
        # unmapped: a hierarchical name 'unit.variable' binds as is; others address system connectors
        if (mapping is None or name not in mapping) and "." in name and name.split(".", 1)[0] in system.units:
            entries.append((name, name, (1.0, 0.0), pel, pwhere))
    for name, target, (factor, offset), mel, mwhere in entries:
        if (factor, offset) != (1.0, 0.0):
            raise _at(mwhere, mel, f"mapping of '{name}': a LinearTransformation in a system-level mapping is not "
                                   f"supported")
        if not target or "." not in target:
            raise _at(mwhere, mel, f"mapping of '{name}': target {target!r} must be 'component.variable'")
        unit, var = target.split(".", 1)
        if unit not in system.units:
            raise _at(mwhere, mel, f"mapping of '{name}': no component '{unit}'{suggest(unit, system.units)}")
        if comp_vars is not None and var not in comp_vars[unit]:
            raise _at(mwhere, mel, f"mapping of '{name}': component '{unit}' has no variable '{var}'"
                                   f"{suggest(var, comp_vars[unit])}")
        # a later binding of the same variable takes priority
        system.bindings = [b for b in system.bindings if not (b.unit == unit and b.variable == var)]
        system.bindings.append(Binding(name, unit, var))
    return origin


def _check_connector(err, el, comp: str, name: str, kind: str, typ: str, unit: str, variables) -> None:
    v = variables.get(name)
    if v is None:
        raise err(el, f"component '{comp}': connector '{name}' is not a variable of its FMU"
                      f"{suggest(name, variables)}")
    if kind != v.causality and not (kind == "parameter" and v.causality == "input"):
        raise err(el, f"component '{comp}': connector '{name}' has kind {kind}, but the FMU's variable has "
                      f"causality {v.causality}")
    if typ and _ssc_type(v.type) != typ:
        raise err(el, f"component '{comp}': connector '{name}' is {typ}, but the FMU's variable is {v.type}")
    if unit and v.unit and unit != v.unit:
        raise err(el, f"component '{comp}': connector '{name}' has unit {unit}, but the FMU's variable has "
                      f"{v.unit}")


def _check_parameter(err, el, comp: str, name: str, value, unit: str, typ: str, variables, via: str = "") -> Any:
    src = f" (system parameter '{via}')" if via else ""
    v = variables.get(name)
    if v is None:
        raise err(el, f"component '{comp}': parameter '{name}'{src} is not a variable of its FMU"
                      f"{suggest(name, variables)}")
    if v.causality not in ("parameter", "input"):
        raise err(el, f"component '{comp}': '{name}'{src} has causality {v.causality} and cannot be set")
    if v.variability == "constant":
        raise err(el, f"component '{comp}': '{name}'{src} is a constant and cannot be set")
    want = "Integer" if v.type == "Enumeration" else v.type
    if want == "Real" and typ == "Integer":
        value = float(value)
    elif want != typ:
        raise err(el, f"component '{comp}': parameter '{name}'{src} is {typ} {value!r}, but the FMU's variable is "
                      f"{v.type}")
    if unit and v.unit and unit != v.unit:
        raise err(el, f"component '{comp}': parameter '{name}'{src} has unit {unit}, but the FMU's variable has "
                      f"{v.unit}")
    return value


__all__ = ["SspError", "export_ssp", "load_ssp", "read_ssv", "write_ssv", "schema_errors", "schema_dir",
           "PARAMETER_SET", "NS"]
