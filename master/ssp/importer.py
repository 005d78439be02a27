"""SSP 1.0 import and export of a :class:`~vrtcosim.system.System`.

More: docs/internals.md, section ``vrtcosim.ssp.importer``.
"""
from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

from fmpy import read_model_description
from lxml import etree

from vrtcosim.engine.algorithms import make_algorithm, parse_spec
from vrtcosim.ssp.archive import CLEANUP, SspSource, resolve_uri  # noqa: F401
from vrtcosim.ssp.values import (  # noqa: F401
    convert_to_fmu_unit,
    parse_ssv_value,
    read_parameter_set,
    ssc_type,
    type_of_value,
    unit_definition,
)
from vrtcosim.ssp.xml import (  # noqa: F401
    FMU_TYPE,
    OSP_ANNOTATION,
    SCHEMAS,
    SSM_TYPE,
    SSV_TYPE,
    VRT_ANNOTATION,
    XMLNS,
    SspError,
    local_name,
    parse_xml,
    qname,
    schema_for,
    short_names,
    validate_xml,
)
from vrtcosim.system import Binding, Experiment, System, SystemError_, suggest


def read_fmu(path: Path, unit: str) -> Tuple[Dict[str, Any], Dict[str, Dict[str, float]]]:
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




def load_ssp(path, *, validate: bool = True, check_fmus: bool = True, extract_dir=None,
             allow_outside: bool = False, limits=None) -> System:
    """Read an SSP 1.0 system: a ``.ssp`` archive, an unzipped folder, or a bare ``.ssd``.

    Applies, unlike fmpy's SSP runner, every ParameterBinding (component-level
    sets first, then system-level ones, which take precedence as SSP 1.0
    requires) and the DefaultExperiment (start, stop, and the step from the
    vrtcosim or OSP annotation).  FMUs of an archive are extracted to
    ``extract_dir`` (default: a temporary folder removed at exit).
    ``check_fmus``: check connectors and parameters against each FMU's
    modelDescription (names, causality, type, unit).  Archive members and resource URIs are
    checked (:mod:`vrtcosim.ssp.archive`, ``limits``); a folder SSP's files must stay inside
    the folder unless ``allow_outside``.
    """
    path = Path(path)
    src = SspSource(path, limits=limits, allow_outside=allow_outside)
    try:
        return _load(src, validate=validate, check_fmus=check_fmus, extract_dir=extract_dir)
    finally:
        src.close()


def _load(src: SspSource, *, validate: bool, check_fmus: bool, extract_dir) -> System:
    if not src.exists(src.ssd):
        found = sorted(src.names)[:5] if src.zip is not None else []
        hint = f" (found: {', '.join(found)}{' ...' if len(src.names) > 5 else ''})" if found else ""
        where = f"{src.path}" if src.zip is not None else f"{src.dir}"
        raise SspError(f"{where}: no {src.ssd}{' in the archive' if src.zip is not None else ''}{hint}")
    label = src.label(src.ssd)
    root = parse_xml(src.read(src.ssd), label)
    if root.tag != qname("ssd", "SystemStructureDescription"):
        raise SspError(f"{label} line {root.sourceline}: the root element is {root.tag}, not "
                       f"ssd:SystemStructureDescription (SSP 1.0)")
    if validate:
        validate_xml(root, "ssd", label)
    version = root.get("version", "")
    if not version.startswith("1."):
        raise SspError(f"{label} line {root.sourceline}: SSD version {version!r} is not SSP 1.x")

    def err(el, msg):
        return SspError(f"{label} line {el.sourceline}: {msg}")

    sysel = root.find(qname("ssd", "System"))
    if sysel is None:
        raise err(root, "no ssd:System")
    system = System(name=sysel.get("name") or root.get("name") or "system",
                    description=sysel.get("description") or root.get("description") or "")
    if extract_dir is None and src.zip is not None:
        extract_dir = Path(tempfile.mkdtemp(prefix="vrtcosim_ssp_"))
        CLEANUP.append(extract_dir)
    elif extract_dir is not None:
        extract_dir = Path(extract_dir)
        extract_dir.mkdir(parents=True, exist_ok=True)

    st = _LoadState(src, label, err, system, check_fmus, extract_dir)
    elements = sysel.find(qname("ssd", "Elements"))
    for el in (list(elements) if elements is not None else []):
        if isinstance(el.tag, str):
            _component(st, el)
    _connections(st, sysel)
    _system_parameters(st, sysel)
    _seeds(st, sysel)
    _experiment(st, root)
    return system


class _LoadState:
    """What the parts of one SSP import share (the components' connectors, variables, hints)."""

    def __init__(self, src, label, err, system, check_fmus, extract_dir):
        self.src, self.label, self.err, self.system = src, label, err, system
        self.check_fmus, self.extract_dir = check_fmus, extract_dir
        self.comp_connectors: Dict[str, Dict[str, Tuple[str, str, str, Any]]] = {}
        self.comp_vars: Dict[str, Dict[str, Any]] = {}
        self.comp_defs: Dict[str, Dict[str, Dict[str, float]]] = {}  # the FMUs' unit definitions
        self.comp_el: Dict[str, Any] = {}
        self.hints: Dict[str, Tuple[float, Any]] = {}


def _component(st: _LoadState, el) -> None:
    """One ssd:Component: its FMU (extracted safely), connectors, parameter bindings, annotations."""
    src, err, system, label, check_fmus = st.src, st.err, st.system, st.label, st.check_fmus
    comp_connectors, comp_vars, comp_el, extract_dir = st.comp_connectors, st.comp_vars, st.comp_el, st.extract_dir
    kind = local_name(el)
    if kind != "Component":
        raise err(el, f"ssd:{kind} {el.get('name')!r} is not supported (only FMU components, no nested "
                      f"systems or signal dictionaries)")
    name = el.get("name")
    if not name:
        raise err(el, "ssd:Component without a name")
    if name in comp_el:
        raise err(el, f"component {name!r} is declared twice")
    ctype = el.get("type", FMU_TYPE)
    if ctype != FMU_TYPE:
        raise err(el, f"component {name!r} has type {ctype!r}; only {FMU_TYPE} (an FMU) is supported")
    source = el.get("source")
    if not source:
        raise err(el, f"component {name!r} has no source")
    try:
        arc = resolve_uri(src.ssd, source, src.zip is None and src.allow_outside)
    except SspError as e:
        raise err(el, f"component {name!r}: source {source!r}: {e}") from None
    if not src.exists(arc):
        raise err(el, f"component {name!r}: FMU resource {source!r} is missing"
                      f"{' from the archive' if src.zip is not None else ''}")
    fmu_file = src.file(arc, extract_dir)
    try:
        decl = system.add_unit(name, fmu=str(fmu_file))
    except SystemError_ as e:
        raise err(el, str(e)) from None
    comp_el[name] = el
    if check_fmus:
        try:
            comp_vars[name], st.comp_defs[name] = read_fmu(fmu_file, name)
        except SspError as e:
            raise err(el, str(e)) from None
    cons = {}
    for c in el.findall(f"{qname('ssd', 'Connectors')}/{qname('ssd', 'Connector')}"):
        cname = c.get("name")
        typed = [t for t in c if isinstance(t.tag, str) and t.tag.startswith("{" + XMLNS["ssc"])]
        ctyp = local_name(typed[0]) if typed else ""
        unit = typed[0].get("unit", "") if typed else ""
        if cname in cons:
            raise err(c, f"component {name!r}: connector {cname!r} is declared twice")
        cons[cname] = (c.get("kind"), ctyp, unit, c)
        if check_fmus:
            _check_connector(err, c, name, cname, c.get("kind"), ctyp, unit, comp_vars[name])
    comp_connectors[name] = cons
    # parameter bindings of the component
    for pb in el.findall(f"{qname('ssd', 'ParameterBindings')}/{qname('ssd', 'ParameterBinding')}"):
        values = _binding_values(src, pb, label, err)
        for pname, (value, unit, typ, pel, pwhere) in values.items():
            if check_fmus:
                value = _check_parameter(_errf(pwhere), pel, name, pname, value, unit, typ, comp_vars[name],
                                         defs=st.comp_defs.get(name))
            decl.parameters[pname] = value
    _component_annotations(st, el, name, decl)


def _component_annotations(st: _LoadState, el, name: str, decl) -> None:
    """The OSP StepSizeHint and the vrtcosim Unit annotation of a component."""
    err, hints = st.err, st.hints
    for a in el.findall(f"{qname('ssd', 'Annotations')}/{qname('ssc', 'Annotation')}"):
        if a.get("type") == OSP_ANNOTATION:
            h = a.find(qname("osp", "StepSizeHint"))
            if h is not None:
                hints[name] = (_float_attr(err, h, "value"), h)
        elif a.get("type") == VRT_ANNOTATION:
            u = a.find(qname("vrt", "Unit"))
            if u is not None:
                if u.get("stepMultiple"):
                    try:
                        decl.step_multiple = int(u.get("stepMultiple"))
                        assert decl.step_multiple >= 1
                    except (ValueError, AssertionError):
                        raise err(u, f"component {name!r}: stepMultiple {u.get('stepMultiple')!r} must be a "
                                     f"positive integer") from None
                decl.isolated = u.get("isolated", "false") in ("true", "1")
                if u.get("options"):
                    try:
                        decl.options = dict(json.loads(u.get("options")))
                    except (ValueError, TypeError):
                        raise err(u, f"component {name!r}: options are not a JSON object") from None



def _connections(st: _LoadState, sysel) -> None:
    """ssd:Connections: output -> input, units and types checked."""
    err, system = st.err, st.system
    comp_connectors = st.comp_connectors
    conns = sysel.find(qname("ssd", "Connections"))
    for c in (conns.findall(qname("ssd", "Connection")) if conns is not None else []):
        se, sc, ee, ec = c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector")
        text = f"connection {se or '<system>'}.{sc} -> {ee or '<system>'}.{ec}"
        if not se or not ee:
            raise err(c, f"{text}: connections to the system's own connectors are not supported")
        for elname in (se, ee):
            if elname not in comp_connectors:
                raise err(c, f"{text}: no component {elname!r}{suggest(elname, comp_connectors)}")
        for elname, cname, want in ((se, sc, "output"), (ee, ec, "input")):
            cons = comp_connectors[elname]
            if cname not in cons:
                raise err(c, f"{text}: component {elname!r} has no connector {cname!r}{suggest(cname, cons)}")
            if cons[cname][0] != want:
                raise err(c, f"{text}: {elname}.{cname} is a connector of kind {cons[cname][0]}; only output -> "
                             f"input connections are supported")
        s_unit, e_unit = comp_connectors[se][sc][2], comp_connectors[ee][ec][2]
        if s_unit and e_unit and s_unit != e_unit and c.get("suppressUnitConversion") not in ("true", "1"):
            raise err(c, f"{text}: unit mismatch ({s_unit} -> {e_unit})")
        if comp_connectors[se][sc][1] != comp_connectors[ee][ec][1]:
            raise err(c, f"{text}: type mismatch ({comp_connectors[se][sc][1]} -> {comp_connectors[ee][ec][1]})")
        tr = [t for t in c if isinstance(t.tag, str) and local_name(t).endswith("Transformation")]
        if tr:
            raise err(tr[0], f"{text}: ssc:{local_name(tr[0])} is not supported")
        try:
            system.connect(f"{se}.{sc}", f"{ee}.{ec}")
        except SystemError_ as e:
            raise err(c, f"{text}: {e}") from None



def _system_parameters(st: _LoadState, sysel) -> None:
    """System-level bindings (they take precedence), pushed into the bound unit variables."""
    src, err, system, label, check_fmus = st.src, st.err, st.system, st.label, st.check_fmus
    comp_vars = st.comp_vars
    origin: Dict[str, Tuple[Any, str]] = {}
    for pb in sysel.findall(f"{qname('ssd', 'ParameterBindings')}/{qname('ssd', 'ParameterBinding')}"):
        origin.update(_system_binding(src, pb, label, err, system, comp_vars if check_fmus else None))
    for b in system.bindings:
        value = system.parameters[b.parameter][0]
        if check_fmus:
            pel, pwhere = origin[b.parameter]
            value = _check_parameter(_errf(pwhere), pel, b.unit, b.variable, value,
                                     system.parameters[b.parameter][1], type_of_value(value), comp_vars[b.unit],
                                     via=b.parameter, defs=st.comp_defs.get(b.unit))
        system.units[b.unit].parameters[b.variable] = value



def _seeds(st: _LoadState, sysel) -> None:
    """The vrtcosim Seeds annotation of the system."""
    err, system = st.err, st.system
    for a in sysel.findall(f"{qname('ssd', 'Annotations')}/{qname('ssc', 'Annotation')}"):
        if a.get("type") == VRT_ANNOTATION:
            for s in a.findall(f"{qname('vrt', 'Seeds')}/{qname('vrt', 'Seed')}"):
                try:
                    system.seeds[s.get("name")] = int(s.get("value"))
                except (TypeError, ValueError):
                    raise err(s, f"seed {s.get('name')!r}: value {s.get('value')!r} is not an integer") from None



def _experiment(st: _LoadState, root) -> None:
    """DefaultExperiment: start, stop, the step (vrtcosim or OSP annotation), algorithm, order, hints."""
    err, system = st.err, st.system
    hints = st.hints
    ex = Experiment()
    de = root.find(qname("ssd", "DefaultExperiment"))
    osp_step = vrt_step = None
    if de is not None:
        if de.get("startTime") is not None:
            ex.start = _float_attr(err, de, "startTime")
        if de.get("stopTime") is not None:
            ex.stop = _float_attr(err, de, "stopTime")
        for a in de.findall(f"{qname('ssd', 'Annotations')}/{qname('ssc', 'Annotation')}"):
            if a.get("type") == OSP_ANNOTATION:
                fs = a.find(f"{qname('osp', 'Algorithm')}/{qname('osp', 'FixedStepAlgorithm')}")
                if fs is not None:
                    osp_step = _float_attr(err, fs, "baseStepSize")
            elif a.get("type") == VRT_ANNOTATION:
                v = a.find(qname("vrt", "Experiment"))
                if v is None:
                    continue
                if v.get("stepSize") is not None:
                    vrt_step = _float_attr(err, v, "stepSize")
                alg = v.get("algorithm", ex.algorithm)
                try:
                    opts = parse_spec("x:" + v.get("algorithmOptions", ""))[1]
                    ex.algorithm = make_algorithm(alg, opts).spec()
                except SystemError_ as e:
                    raise err(v, f"algorithm: {e}") from None
                if v.get("algorithm") is not None:
                    ex.algorithm_source = "ssp"
                if v.get("order"):
                    ex.order = v.get("order").split()
                    for u in ex.order:
                        if u not in system.units:
                            raise err(v, f"order names unknown unit {u!r}{suggest(u, system.units)}")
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
            raise err(hel, f"component {name!r}: StepSizeHint {hint!r} s is not a positive integer multiple of "
                           f"the step {ex.step!r} s")
        if system.units[name].step_multiple not in (1, int(round(m))):
            raise err(hel, f"component {name!r}: StepSizeHint {hint!r} s disagrees with its stepMultiple")
        system.units[name].step_multiple = int(round(m))


def _float_attr(err, el, name: str) -> float:
    try:
        v = float(el.get(name))
    except (TypeError, ValueError):
        raise err(el, f"{local_name(el)}@{name} = {el.get(name)!r} is not a number") from None
    if not math.isfinite(v):
        raise err(el, f"{local_name(el)}@{name} = {el.get(name)!r} is not finite")
    return v


def _load_ref(src: SspSource, uri: str, label: str, el, err, kind: str):
    try:
        arc = resolve_uri(src.ssd, uri, src.zip is None and src.allow_outside)
    except SspError as e:
        raise err(el, f"source {uri}: {e}") from None
    if not src.exists(arc):
        raise err(el, f"{'parameter set' if kind == 'ssv' else 'parameter mapping'} {uri!r} is missing"
                      f"{' from the archive' if src.zip is not None else ''}")
    lab = src.label(arc)
    root = parse_xml(src.read(arc), lab)
    validate_xml(root, kind, lab)
    return root, lab


def _binding_raw(src: SspSource, pb, label: str, err):
    """The parameter set of one ParameterBinding (inline or by source, prefix applied) and its mapping."""
    ptype = pb.get("type", SSV_TYPE)
    if ptype != SSV_TYPE:
        raise err(pb, f"ParameterBinding of type {ptype!r} is not supported (only {SSV_TYPE})")
    if pb.get("sourceBase", "SSD") != "SSD":
        raise err(pb, "ParameterBinding sourceBase='component' is not supported")
    inline = pb.find(qname("ssd", "ParameterValues"))
    if pb.get("source"):
        ps, where = _load_ref(src, pb.get("source"), label, pb, err, "ssv")
    elif inline is not None:
        ps = inline.find(qname("ssv", "ParameterSet"))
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


def _binding_values(src: SspSource, pb, label: str, err) -> Dict[str, Tuple[Any, str, str, Any]]:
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
                    raise _at(mwhere, mel, f"a LinearTransformation needs a Real parameter, {name!r} is {typ}")
                v = value * factor + offset
            out[target] = (v, unit, typ, el, where)
    return out


def _read_parameter_set_el(ps, where: str) -> Dict[str, Tuple[Any, str, str, Any]]:
    vals = read_parameter_set(ps, where)
    els = {p.get("name"): p for p in ps.iter(qname("ssv", "Parameter"))}
    return {k: (v, u, t, els[k], where) for k, (v, u, t) in vals.items()}


def _at(where: str, el, msg: str) -> SspError:
    return SspError(f"{where} line {el.sourceline}: {msg}")


def _errf(where: str):
    return lambda el, msg: _at(where, el, msg)


def _validate_fragment(el, kind: str, label: str, err) -> None:
    """Validate an inline ssv/ssm element (SSP 1.0's XSD admits it only as lax xs:any)."""
    schema = schema_for(SCHEMAS[kind])
    copy = etree.fromstring(etree.tostring(el))
    if not schema.validate(copy):
        e = schema.error_log[0]
        raise err(el, f"inline {etree.QName(el).localname}: SSP 1.0 schema violation: {short_names(e.message)}")


def _mapping(src: SspSource, pb, label: str, err) -> Optional[Dict[str, List[Tuple[str, Tuple[float, float], Any, str]]]]:
    """source name -> [(target, (factor, offset), entry element, file label)] of a binding's mapping."""
    pm = pb.find(qname("ssd", "ParameterMapping"))
    if pm is None:
        return None
    mtype = pm.get("type", SSM_TYPE)
    if mtype != SSM_TYPE:
        raise err(pm, f"ParameterMapping of type {mtype!r} is not supported (only {SSM_TYPE})")
    if pm.get("source"):
        root, where = _load_ref(src, pm.get("source"), label, pm, err, "ssm")
    else:
        root = pm.find(qname("ssm", "ParameterMapping"))
        if root is None:
            raise err(pm, "ssd:ParameterMapping has neither a source nor an inline ssm:ParameterMapping")
        _validate_fragment(root, "ssm", label, err)
        where = label
    out: Dict[str, List[Tuple[str, Tuple[float, float], Any, str]]] = {}
    for me in root.findall(qname("ssm", "MappingEntry")):
        tr = (1.0, 0.0)
        lt = me.find(qname("ssc", "LinearTransformation"))
        if lt is not None:
            tr = (float(lt.get("factor", 1.0)), float(lt.get("offset", 0.0)))
        elif [t for t in me if isinstance(t.tag, str) and local_name(t).endswith("Transformation")]:
            raise _at(where, me, f"mapping of '{me.get('source')}': only ssc:LinearTransformation is supported")
        out.setdefault(me.get("source"), []).append((me.get("target"), tr, me, where))
    return out


def _system_binding(src: SspSource, pb, label: str, err, system: System, comp_vars) -> Dict[str, Tuple[Any, str]]:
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
                raise _at(targets[0][3], targets[0][2], f"mapping entry for {source!r}: the parameter set has no "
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
            raise _at(mwhere, mel, f"mapping of {name!r}: a LinearTransformation in a system-level mapping is not "
                                   f"supported")
        if not target or "." not in target:
            raise _at(mwhere, mel, f"mapping of {name!r}: target {target!r} must be 'component.variable'")
        unit, var = target.split(".", 1)
        if unit not in system.units:
            raise _at(mwhere, mel, f"mapping of {name!r}: no component '{unit}'{suggest(unit, system.units)}")
        if comp_vars is not None and var not in comp_vars[unit]:
            raise _at(mwhere, mel, f"mapping of {name!r}: component '{unit}' has no variable '{var}'"
                                   f"{suggest(var, comp_vars[unit])}")
        # a later binding of the same variable takes priority
        system.bindings = [b for b in system.bindings if not (b.unit == unit and b.variable == var)]
        system.bindings.append(Binding(name, unit, var))
    return origin


def _check_connector(err, el, comp: str, name: str, kind: str, typ: str, unit: str, variables) -> None:
    v = variables.get(name)
    if v is None:
        raise err(el, f"component {comp!r}: connector {name!r} is not a variable of its FMU"
                      f"{suggest(name, variables)}")
    if kind != v.causality and not (kind == "parameter" and v.causality == "input"):
        raise err(el, f"component {comp!r}: connector {name!r} has kind {kind}, but the FMU's variable has "
                      f"causality {v.causality}")
    if typ and ssc_type(v.type) != typ:
        raise err(el, f"component {comp!r}: connector {name!r} is {typ}, but the FMU's variable is {v.type}")
    if unit and v.unit and unit != v.unit:
        raise err(el, f"component {comp!r}: connector {name!r} has unit {unit}, but the FMU's variable has "
                      f"{v.unit}")


def _check_parameter(err, el, comp: str, name: str, value, unit: str, typ: str, variables, via: str = "",
                     defs=None) -> Any:
    src = f" (system parameter {via!r})" if via else ""
    v = variables.get(name)
    if v is None:
        raise err(el, f"component {comp!r}: parameter {name!r}{src} is not a variable of its FMU"
                      f"{suggest(name, variables)}")
    if v.causality not in ("parameter", "input"):
        raise err(el, f"component {comp!r}: {name!r}{src} has causality {v.causality} and cannot be set")
    if v.variability == "constant":
        raise err(el, f"component {comp!r}: {name!r}{src} is a constant and cannot be set")
    want = "Integer" if v.type == "Enumeration" else v.type
    if want == "Real" and typ == "Integer":
        value = float(value)
    elif want != typ:
        raise err(el, f"component {comp!r}: parameter {name!r}{src} is {typ} {value!r}, but the FMU's variable is "
                      f"{v.type}")
    if unit and v.unit and unit != v.unit:
        raise err(el, f"component {comp!r}: parameter {name!r}{src} has unit {unit}, but the FMU's variable has "
                      f"{v.unit}")
    if unit and el is not None:  # the SSP's own definition of the unit: converted, or refused if incompatible
        theirs = unit_definition(el, unit)
        if theirs is not None:
            try:
                value = convert_to_fmu_unit(value, typ, unit, theirs, (defs or {}).get(unit))
            except ValueError as e:
                raise err(el, f"component {comp!r}: parameter {name!r}{src}: {e}") from None
    return value
