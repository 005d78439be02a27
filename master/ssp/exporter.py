"""SSP 1.0 export of a System (layout: see vrtcosim.ssp.importer's docstring)."""
from __future__ import annotations

import json
import re
import zipfile
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence

from lxml import etree

from vrtcosim import __version__
from vrtcosim.engine.algorithms import make_algorithm
from vrtcosim.engine.recording import replace_at_end
from vrtcosim.ssp.importer import read_fmu  # noqa: F401
from vrtcosim.ssp.values import ssc_type, ssv_element, type_of_value, units_element, value_text  # noqa: F401
from vrtcosim.ssp.xml import (  # noqa: F401
    DESIGN_SSM,
    DESIGN_SSV,
    FMU_TYPE,
    OSP_ANNOTATION,
    PARAMETER_SET,
    SSD_NAME,
    VRT_ANNOTATION,
    XMLNS,
    SspError,
    checked_bytes,
    local_name,
    qname,
    to_xml_bytes,
)
from vrtcosim.system import System, SystemError_, suggest


def export_ssp(system: System, path, fmu_paths: Optional[Mapping[str, Any]] = None, *,
               parameter_connectors: bool = True, extra_outputs: Sequence[str] = ()) -> Path:
    """Write ``system`` as an SSP 1.0 archive at ``path`` (see the module docstring for the layout).

    ``fmu_paths``: unit -> .fmu file (default: each unit's ``source``).
    ``extra_outputs``: further ``unit.output`` connectors (fmpy's runner
    records connectors only).  Deterministic: the same system gives the same
    bytes.  The archive replaces ``path`` only when complete (mkstemp + rename).
    """
    path = Path(path)
    x = _Export(system, dict(fmu_paths or {}))
    x.collect_fmus()
    x.collect_connectors(extra_outputs, parameter_connectors)
    ssd_bytes = x.ssd()
    path.parent.mkdir(parents=True, exist_ok=True)
    with replace_at_end(path) as f, zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED) as z:
        _zwrite(z, SSD_NAME, ssd_bytes)
        for name in sorted(set(x.files) | set(x.resources)):
            _zwrite(z, name, x.files[name] if name in x.files else x.resources[name].read_bytes())
    return path


class _Export:
    """The state of one export: the FMUs' variables and units, connectors, archive members."""

    def __init__(self, system: System, fmu_paths: Dict[str, Any]):
        self.system = system
        self.fmu_paths = fmu_paths
        self.units = list(system.units.values())
        if not self.units:
            raise SspError(f"system {system.name!r} has no units to export")
        summed = sorted({c.dst for c in system.connections if c.combine})
        if summed:
            raise SspError(f"input {summed[0]!r} sums several connections; SSP 1.0 has no connection functions "
                           f"(export a system with one thruster pair)")
        self.md_vars: Dict[str, Dict[str, Any]] = {}
        self.md_units: Dict[str, Any] = {}
        self.resources: Dict[str, Path] = {}  # archive name -> file
        self.comp_source: Dict[str, str] = {}
        self.connectors: Dict[str, Dict[str, Any]] = {d.name: {} for d in self.units}
        self.files: Dict[str, bytes] = {}
        self.used_units: List[str] = []

    def collect_fmus(self) -> None:
        system = self.system
        for decl in self.units:
            _check_component_name(decl.name)
            if decl.kind != "fmu":
                raise SspError(f"unit {decl.name!r} is a {decl.kind} unit; only FMU units can be exported to SSP")
            src = self.fmu_paths.get(decl.name, decl.source)
            if not src:
                raise SspError(f"unit {decl.name!r} has no FMU file")
            src = Path(src)
            if not src.is_file():
                raise SspError(f"unit {decl.name!r}: FMU {src} does not exist (build it with 'vrtcosim build')")
            self.md_vars[decl.name], defs = read_fmu(src, decl.name)
            self.md_units.update(defs)
            arc = f"resources/{src.name}"
            if arc in self.resources and self.resources[arc].resolve() != src.resolve():
                arc = f"resources/{decl.name}_{src.name}"
            self.resources[arc] = src
            self.comp_source[decl.name] = arc
        unknown = [n for n in self.fmu_paths if n not in system.units]
        if unknown:
            raise SspError(f"fmu_paths names unknown unit {unknown[0]!r}{suggest(unknown[0], system.units)}")

    def var(self, unit: str, name: str, what: str):
        v = self.md_vars[unit].get(name)
        if v is None:
            raise SspError(f"{what}: unit {unit!r} ({Path(self.resources[self.comp_source[unit]]).name}) has no "
                           f"variable {name!r}{suggest(name, self.md_vars[unit])}")
        return v

    def collect_connectors(self, extra_outputs: Sequence[str], parameter_connectors: bool) -> None:
        system, connectors = self.system, self.connectors
        for c in system.connections:
            for unit, name, kind in ((c.src_unit, c.src_var, "output"), (c.dst_unit, c.dst_var, "input")):
                if unit not in system.units:
                    raise SspError(f"connection {c.src} -> {c.dst}: unknown unit {unit!r}{suggest(unit, system.units)}")
                v = self.var(unit, name, f"connection {c.src} -> {c.dst}")
                if v.causality != kind:
                    raise SspError(f"connection {c.src} -> {c.dst}: {unit}.{name} is an {v.causality}, not an {kind}")
                connectors[unit][name] = v
        for item in extra_outputs:
            if "." not in item:
                raise SspError(f"extra output {item!r} must be 'unit.variable'")
            unit, name = item.split(".", 1)
            if unit not in system.units:
                raise SspError(f"extra output {item!r}: unknown unit {unit!r}{suggest(unit, system.units)}")
            v = self.var(unit, name, f"extra output {item!r}")
            if v.causality != "output":
                raise SspError(f"extra output {item!r} is an {v.causality}, not an output")
            connectors[unit][name] = v
        for decl in self.units:
            for name in decl.parameters:
                v = self.var(decl.name, name, f"unit {decl.name!r} parameter")
                if v.causality not in ("parameter", "input"):
                    raise SspError(f"unit {decl.name!r}: {name!r} has causality {v.causality} and cannot be set")
                if parameter_connectors and v.causality == "parameter":
                    connectors[decl.name].setdefault(name, v)

    def ssd(self) -> bytes:
        """The SystemStructure.ssd (and, into ``files``, the parameter sets and mapping)."""
        system = self.system
        nsmap = {k: XMLNS[k] for k in ("ssd", "ssc", "ssv", "osp", "vrt")}
        root = etree.Element(qname("ssd", "SystemStructureDescription"), nsmap=nsmap)
        root.set("version", "1.0")
        root.set("name", system.name)
        root.set("generationTool", f"vrtcosim {__version__}")
        if system.description:
            root.set("description", system.description)
        sysel = etree.SubElement(root, qname("ssd", "System"), name=system.name)
        if system.description:
            sysel.set("description", system.description)
        if system.parameters:
            self.system_parameters(sysel)
        elements = etree.SubElement(sysel, qname("ssd", "Elements"))
        for decl in self.units:
            self.component(elements, decl)
        if system.connections:
            conns = etree.SubElement(sysel, qname("ssd", "Connections"))
            for c in system.connections:
                etree.SubElement(conns, qname("ssd", "Connection"), startElement=c.src_unit, startConnector=c.src_var,
                                 endElement=c.dst_unit, endConnector=c.dst_var)
        if system.seeds:
            anns = etree.SubElement(sysel, qname("ssd", "Annotations"))
            a = etree.SubElement(anns, qname("ssc", "Annotation"), type=VRT_ANNOTATION)
            s = etree.SubElement(a, qname("vrt", "Seeds"))
            for k, v in system.seeds.items():
                etree.SubElement(s, qname("vrt", "Seed"), name=str(k), value=str(int(v)))
        if self.used_units:
            units_element(root, self.used_units, qname("ssd", "Units"), self.md_units)
        self.experiment(root)
        return checked_bytes(root, "ssd", SSD_NAME)

    def system_parameters(self, sysel) -> None:
        """The design once, as a system-level parameter set plus its mapping to the unit variables."""
        system = self.system
        for b in system.bindings:
            if b.parameter not in system.parameters:
                raise SspError(f"binding {b.unit}.{b.variable}: no system parameter {b.parameter!r}"
                               f"{suggest(b.parameter, system.parameters)}")
            if b.unit not in system.units:
                raise SspError(f"binding of {b.parameter!r}: unknown unit {b.unit!r}{suggest(b.unit, system.units)}")
            self.var(b.unit, b.variable, f"binding of {b.parameter!r}")
        types = {}
        for n, (v, _u) in system.parameters.items():
            try:
                types[n] = type_of_value(v)
            except SspError as e:
                raise SspError(f"system parameter {n!r}: {e}") from None
        pvals = {n: (v, u if types[n] == "Real" else "") for n, (v, u) in system.parameters.items()}
        ssv = ssv_element(pvals, name=PARAMETER_SET, description=f"system-level parameters of {system.name}: "
                           "each physical quantity once (vrtcosim.design)", types=types, units_table=self.md_units,
                           where=DESIGN_SSV)
        self.files[DESIGN_SSV] = checked_bytes(ssv, "ssv", DESIGN_SSV)
        pbs = etree.SubElement(sysel, qname("ssd", "ParameterBindings"))
        pb = etree.SubElement(pbs, qname("ssd", "ParameterBinding"), source=DESIGN_SSV)
        if system.bindings:
            ssm = etree.Element(qname("ssm", "ParameterMapping"), nsmap={"ssm": XMLNS["ssm"], "ssc": XMLNS["ssc"]})
            ssm.set("version", "1.0")
            for b in system.bindings:
                etree.SubElement(ssm, qname("ssm", "MappingEntry"), source=b.parameter, target=f"{b.unit}.{b.variable}")
            self.files[DESIGN_SSM] = checked_bytes(ssm, "ssm", DESIGN_SSM)
            etree.SubElement(pb, qname("ssd", "ParameterMapping"), source=DESIGN_SSM)

    def component(self, elements, decl) -> None:
        """One ssd:Component: connectors, its own parameter set, annotations."""
        comp = etree.SubElement(elements, qname("ssd", "Component"), name=decl.name, type=FMU_TYPE,
                                source=self.comp_source[decl.name], implementation="CoSimulation")
        if self.connectors[decl.name]:
            cons = etree.SubElement(comp, qname("ssd", "Connectors"))
            for name, v in self.connectors[decl.name].items():
                con = etree.SubElement(cons, qname("ssd", "Connector"), name=name, kind=v.causality)
                t = etree.SubElement(con, qname("ssc", ssc_type(v.type)))
                if v.type == "Real" and v.unit:
                    t.set("unit", v.unit)
                    self.used_units.append(v.unit)
        if decl.parameters:
            vals, types = {}, {}
            for name, value in decl.parameters.items():
                v = self.md_vars[decl.name][name]
                types[name] = "Integer" if v.type == "Enumeration" else v.type
                vals[name] = (value, v.unit or "") if v.type == "Real" else value
            arc = f"resources/{decl.name}.ssv"
            if arc in self.files or arc in self.resources:
                raise SspError(f"unit {decl.name!r}: resource name {arc} collides")
            ssv = ssv_element(vals, name=PARAMETER_SET, description=f"parameters of component {decl.name}",
                               types=types, units_table=self.md_units, where=arc)
            self.files[arc] = checked_bytes(ssv, "ssv", arc)
            pbs = etree.SubElement(comp, qname("ssd", "ParameterBindings"))
            etree.SubElement(pbs, qname("ssd", "ParameterBinding"), source=arc)
        ann = self.annotations(decl)
        if ann:
            anns = etree.SubElement(comp, qname("ssd", "Annotations"))
            for a in ann:
                anns.append(a)

    def annotations(self, decl) -> list:
        """OSP StepSizeHint and the vrtcosim Unit annotation (step multiple, isolation, options)."""
        ann = []
        if decl.step_multiple != 1:
            a = etree.Element(qname("ssc", "Annotation"), type=OSP_ANNOTATION)
            etree.SubElement(a, qname("osp", "StepSizeHint"),
                             value=repr(self.system.experiment.step * decl.step_multiple))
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
                raise SspError(f"unit {decl.name!r}: options {decl.options!r} cannot be written to SSP") from None
        if extra:
            a = etree.Element(qname("ssc", "Annotation"), type=VRT_ANNOTATION)
            etree.SubElement(a, qname("vrt", "Unit"), **extra)
            ann.append(a)
        return ann

    def experiment(self, root) -> None:
        """DefaultExperiment with the step in both the OSP and the vrtcosim annotation."""
        ex = self.system.experiment
        try:
            algorithm = make_algorithm(ex.algorithm)
        except SystemError_ as e:
            raise SspError(f"experiment algorithm: {e}") from None
        de = etree.SubElement(root, qname("ssd", "DefaultExperiment"), startTime=repr(float(ex.start)),
                              stopTime=repr(float(ex.stop)))
        anns = etree.SubElement(de, qname("ssd", "Annotations"))
        a = etree.SubElement(anns, qname("ssc", "Annotation"), type=OSP_ANNOTATION)
        alg = etree.SubElement(a, qname("osp", "Algorithm"))
        etree.SubElement(alg, qname("osp", "FixedStepAlgorithm"), baseStepSize=repr(float(ex.step)))
        a = etree.SubElement(anns, qname("ssc", "Annotation"), type=VRT_ANNOTATION)
        vex = etree.SubElement(a, qname("vrt", "Experiment"), stepSize=repr(float(ex.step)), algorithm=algorithm.name)
        options = algorithm.changed_options()  # those at their defaults are not written (read back the same)
        if options:
            vex.set("algorithmOptions", ",".join(f"{k}={v!r}" for k, v in options.items()))
        if ex.order:
            vex.set("order", " ".join(ex.order))


def _check_component_name(name: str) -> None:
    """Refuse a unit name that would make a hostile archive member (``resources/<name>.ssv``)."""
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.-]*", name or "") or ".." in name:
        raise SspError(f"component name {name!r} cannot be exported: use letters, digits, '_', '-', '.' "
                       f"(starting with a letter or '_', no '..')")


def _zwrite(z: zipfile.ZipFile, name: str, data: bytes) -> None:
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o644 << 16
    z.writestr(info, data)


