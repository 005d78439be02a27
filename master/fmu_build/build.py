"""``vrtcosim build``: package the product's four models (or any registered model) as validated FMI 2.0 CS FMUs.

More: docs/internals.md, section ``vrtcosim.fmu_build.build``.
"""
from __future__ import annotations

import hashlib
import json
import shutil
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Dict, Iterable, List, Optional

from fmpy.validation import validate_fmu as _validate
from pythonfmu import FmuBuilder

import vrtcosim_fmus
from vrtcosim import __version__
from vrtcosim.errors import VrtcosimError
from vrtcosim.files import check_output, make_folder, replace_at_end
from vrtcosim.fmu_build import fmu_docs, reference
from vrtcosim.fmu_build.pythonfmu_patch import check_libpython_name, default_libpython, patch_members, requirements
from vrtcosim.units.models import MODELS, model_folder, product_models, slave_class
from vrtcosim_fmus.common.units import UNIT_DEFINITIONS

# The FMU's entry module.  pythonfmu 0.7.0's C loader (findClass) imports this
# module, then Py_DECREFs the module's __dict__, which PyModule_GetDict
# returned as a *borrowed* reference: every instantiation drops one reference
# too many.  The module dict is then freed while still in use: the second
# instance in a process fails ("module has no attribute ...") and the host
# crashes later, typically at exit.  The guard list below holds two spare
# references from import time, and every slave instance adds one more
# (VrtSlave.__init__ -> glue.pin_entry_module), so the count never reaches 0.
#
# Before that, in a C host, the prelude makes libpython global (numpy's C extensions need its
# symbols), and a failed import becomes one line naming the module, the interpreter and the fix,
# logged (pythonfmu's C++ layer prefixes its own line) and written to stderr.
ENTRY_TEMPLATE = '''"""pythonfmu entry point of the vrtcosim {model_id} FMU."""
from {pkg} import _prelude

try:
    _prelude.make_libpython_global()
except Exception as _e:  # noqa: BLE001  never fatal: recorded, and a failed import below names it
    _prelude.note_libpython_failure(_e)
try:
    import numpy  # noqa: F401
    _prelude.check_numpy(numpy)
except ImportError as _e:
    raise ImportError(_prelude.report_import_failure(_e, "{model_id}", "numpy")) from None
try:
    from {pkg}.{unit}.slave import {model_id}  # noqa: F401
except ImportError as _e:
    raise ImportError(_prelude.report_import_failure(_e, "{model_id}")) from None

_VRT_DICT_GUARD = [globals(), globals()]  # see vrtcosim.fmu_build.build.ENTRY_TEMPLATE
'''

# the entry as it was before the C-host step (``build_unit(..., libpython=None)``: the reference
# that Python hosts must reproduce bit for bit)
PLAIN_ENTRY_TEMPLATE = '''"""pythonfmu entry point of the vrtcosim {model_id} FMU."""
from {pkg}.{unit}.slave import {model_id}  # noqa: F401

_VRT_DICT_GUARD = [globals(), globals()]  # see vrtcosim.fmu_build.build.ENTRY_TEMPLATE
'''

DEFAULT = "default"  # build_unit(libpython=DEFAULT): libpython3.<this minor>.so.1.0


class BuildError(VrtcosimError, RuntimeError):
    pass


# outputs that take only the values 0/1 or -1/0/+1: declared discrete (they change only with an input)
DISCRETE_OUTPUTS = {"Thruster": ("saturated", "direction")}


def _fmus_source() -> Path:
    """The fmus/ source folder (works for an editable or a regular install)."""
    return Path(vrtcosim_fmus.__file__).resolve().parent


BUILD_INFO = "resources/vrtcosim_build.json"


def source_hash(unit: str) -> str:
    """SHA-256 of everything that determines a unit's FMU: its code, the common glue, the build step."""
    src = _fmus_source()
    folder = model_folder(unit)  # the registry's folder: under fmus/ or anywhere
    here = Path(__file__).resolve().parent
    files = sorted((src / "common").glob("*.py")) + sorted(folder.glob("*.py"))
    files += [f for f in [folder / "README.md"] if f.is_file()]  # in documentation/index.html
    files += [here / "build.py", here / "pythonfmu_patch.py", here / "fmu_prelude.py", here / "fmu_docs.py",
              here / "reference.py"]
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def build_info(fmu: Path) -> Optional[dict]:
    """The build record inside an FMU (None for FMUs not built by vrtcosim)."""
    try:
        with zipfile.ZipFile(fmu) as z:
            return json.loads(z.read(BUILD_INFO))
    except (KeyError, OSError, ValueError, zipfile.BadZipFile):
        return None


def is_current(fmu: Path, unit: str) -> bool:
    info = build_info(Path(fmu))
    return bool(info) and info.get("source_sha256") == source_hash(unit)


def ensure_fmus(fmu_dir: Path, units: Optional[Iterable[str]] = None, log=print) -> Dict[str, Path]:
    """Build the FMUs that are missing from ``fmu_dir`` or older than the source; return their paths."""
    fmu_dir = Path(fmu_dir)
    out = {}
    for unit in units or product_models():
        path = fmu_dir / f"{MODELS[unit]}.fmu"
        if not path.exists():
            log(f"building {path} (missing)")
            build_unit(unit, fmu_dir)
        elif not zipfile.is_zipfile(path):
            log(f"rebuilding {str(path)!r}: it is not a readable FMU (not a zip archive)")
            build_unit(unit, fmu_dir)
        elif not is_current(path, unit):
            log(f"rebuilding {path} (its source changed since it was built)")
            build_unit(unit, fmu_dir)
        out[unit] = path
    return out


def _copy_py(src: Path, dst: Path):
    dst.mkdir(parents=True, exist_ok=True)
    for f in sorted(src.glob("*.py")):
        shutil.copy2(f, dst / f.name)
    init = dst / "__init__.py"
    if not init.exists():
        init.write_text("")


def _unit_definitions(used: Iterable[str]) -> ET.Element:
    node = ET.Element("UnitDefinitions")
    for name in sorted(set(used)):
        if name not in UNIT_DEFINITIONS:
            raise BuildError(f"unit '{name}' is not in fmus/common/units.py")
        u = ET.SubElement(node, "Unit", name=name)
        ET.SubElement(u, "BaseUnit", {k: str(v) for k, v in UNIT_DEFINITIONS[name].items()})
    return node


def complete_model_description(xml_bytes: bytes, cls, version: str) -> bytes:
    """Rewrite pythonfmu's modelDescription.xml with units, initial, structure."""
    root = ET.fromstring(xml_bytes)
    spec = {v.name: v for v in cls.SPEC}
    root.set("version", version)
    root.set("generationTool", f"vrtcosim {version} with {root.get('generationTool') or 'PythonFMU'}")
    root.set("description", cls.DESCRIPTION)
    mv = root.find("ModelVariables")
    svs = list(mv)
    names = [sv.get("name") for sv in svs]
    missing = set(spec) - set(names)
    if missing:
        raise BuildError(f"{cls.__name__}: variables {sorted(missing)} not registered")
    index = {n: i + 1 for i, n in enumerate(names)}
    used_units = []
    for sv in svs:
        v = spec.get(sv.get("name"))
        if v is None:
            continue
        if v.description:
            sv.set("description", v.description)
        sv.set("variability", v.resolved_variability)
        if v.causality == "output" and v.name in DISCRETE_OUTPUTS.get(cls.__name__, ()):
            sv.set("variability", "discrete")
        type_node = sv[0]
        if v.causality in ("output", "calculatedParameter"):
            sv.set("initial", "calculated")
            type_node.attrib.pop("start", None)
        elif v.causality in ("parameter",):
            sv.set("initial", "exact")
        elif v.causality == "input":
            sv.attrib.pop("initial", None)
        if v.type == "Real":
            if "start" in type_node.attrib:  # pythonfmu writes '%.16g', one digit short of a round trip
                type_node.set("start", repr(float(v.start)))
            unit = v.unit or "1"
            type_node.set("unit", unit)
            used_units.append(unit)
        if v.type == "Boolean" and "start" in type_node.attrib:
            type_node.set("start", "true" if type_node.get("start") in ("True", "true", "1") else "false")

    # element order required by the FMI 2.0 schema
    cosim = root.find("CoSimulation")
    pos = list(root).index(cosim) + 1
    old = root.find("UnitDefinitions")
    if old is not None:
        root.remove(old)
    root.insert(pos, _unit_definitions(used_units))

    de = root.find("DefaultExperiment")
    if de is None:
        de = ET.Element("DefaultExperiment")
        root.insert(list(root).index(root.find("ModelVariables")), de)
    start, stop, step = cls.DEFAULT_EXPERIMENT
    de.attrib.clear()
    de.set("startTime", repr(float(start)))
    de.set("stopTime", repr(float(stop)))
    de.set("stepSize", repr(float(step)))

    ms = root.find("ModelStructure")
    for child in list(ms):
        ms.remove(child)
    outputs = [v for v in cls.SPEC if v.causality == "output"]
    if outputs:
        onode = ET.SubElement(ms, "Outputs")
        for v in sorted(outputs, key=lambda v: index[v.name]):
            for d in v.depends:
                if d not in spec or spec[d].causality != "input":
                    raise BuildError(f"{cls.__name__}.{v.name} depends on '{d}', which is not an input")
            deps = " ".join(str(index[d]) for d in sorted(v.depends, key=lambda d: index[d]))
            ET.SubElement(onode, "Unknown", index=str(index[v.name]), dependencies=deps)
    initial = [v for v in cls.SPEC if v.causality in ("output", "calculatedParameter")]
    if initial:
        inode = ET.SubElement(ms, "InitialUnknowns")
        for v in sorted(initial, key=lambda v: index[v.name]):
            ET.SubElement(inode, "Unknown", index=str(index[v.name]))
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def _rewrite_zip(fmu: Path, replace: Dict[str, bytes], libpython: Optional[str] = None,
                 add: Optional[Dict[str, bytes]] = None):
    """Replace members, patch the Linux binary (exit crash; DT_AUXILIARY), drop binaries/win64, add members."""
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if item.filename.startswith("binaries/win64/"):
                continue  # nothing here builds or tests it (the patches are Linux-only)
            if item.filename in replace:
                zout.writestr(item.filename, replace[item.filename])
            else:  # every member deflated (pythonfmu stores most uncompressed); its date kept
                info = zipfile.ZipInfo(item.filename, item.date_time)
                info.external_attr = item.external_attr
                info.compress_type = zipfile.ZIP_DEFLATED
                zout.writestr(info, patch_members(item.filename, zin.read(item.filename), libpython))
        for name, data in (add or {}).items():
            zout.writestr(name, data)
    tmp.replace(fmu)


def resolve_libpython(libpython: Optional[str]) -> Optional[str]:
    """The libpython name to record: DEFAULT -> libpython3.<minor>.so.1.0; None -> none; else checked."""
    if libpython is None:
        return None
    if libpython == DEFAULT:
        return default_libpython()
    try:
        return check_libpython_name(libpython)
    except ValueError as e:
        raise BuildError(str(e)) from None


def build_unit(unit: str, out_dir: Path, validate: bool = True, libpython: Optional[str] = DEFAULT) -> Path:
    """Build, complete and validate one unit's FMU.

    ``libpython``: the shared libpython recorded as DT_AUXILIARY (DEFAULT: this interpreter's minor;
    None: the FMU as before the C-host step, without the record or the entry's prelude).
    """
    if unit not in MODELS:
        raise BuildError(f"unknown unit '{unit}' (choose from {', '.join(MODELS)})")
    src = _fmus_source()
    folder = model_folder(unit)
    cls = slave_class(unit)
    model_id = MODELS[unit]
    libpython = resolve_libpython(libpython)
    # unique per unit *and* per source version: two builds of one unit loaded in one process
    # (comparing versions) must not share a module
    pkg = f"vrtcosim_{unit}_fmu_{source_hash(unit)[:10]}"
    out_dir = Path(out_dir)
    make_folder(out_dir, "FMU folder")
    dest = check_output(out_dir / f"{model_id}.fmu", what="FMU")  # never through a link, never into a FIFO
    with tempfile.TemporaryDirectory(prefix=f"vrtcosim_build_{unit}_") as td:
        td = Path(td)
        root = td / pkg
        root.mkdir()
        (root / "__init__.py").write_text(f'"""vrtcosim {unit} FMU code (v{__version__})."""\n')
        _copy_py(src / "common", root / "common")
        _copy_py(folder, root / unit)
        entry = td / f"{pkg}_entry.py"
        template = PLAIN_ENTRY_TEMPLATE if libpython is None else ENTRY_TEMPLATE
        if libpython is not None:
            shutil.copy2(Path(__file__).resolve().parent / "fmu_prelude.py", root / "_prelude.py")
        entry.write_text(template.format(model_id=model_id, pkg=pkg, unit=unit))
        built = td / "out" / f"{model_id}.fmu"  # built, completed and validated here; then put in place whole
        built.parent.mkdir()
        sys.path.insert(0, str(td))
        try:
            FmuBuilder.build_FMU(
                entry,
                dest=built,
                project_files=[root],
                canGetAndSetFMUstate=True,
                canSerializeFMUstate=True,
                canHandleVariableCommunicationStepSize=True,
            )
        finally:
            sys.path.remove(str(td))
            for m in [m for m in sys.modules if m == pkg or m.startswith(pkg + ".") or m == f"{pkg}_entry"]:
                del sys.modules[m]
        with zipfile.ZipFile(built) as z:
            md = z.read("modelDescription.xml")
            so = z.read(f"binaries/linux64/{model_id}.so")

        info = {"unit": unit, "vrtcosim_version": __version__, "source_sha256": source_hash(unit),
                "libpython": libpython, "build_python": sys.version.split()[0]}
        docs = fmu_docs.documentation(unit, cls, libpython, requirements(so), info) if libpython else {}
        docs[BUILD_INFO] = json.dumps(info, indent=1).encode()
        _rewrite_zip(built, {"modelDescription.xml": complete_model_description(md, cls, __version__)}, libpython,
                     docs)
        if libpython:  # the default experiment's output, by running the FMU just built (FMI-LS-REF layout)
            out_csv = reference.reference_output(built)
            with zipfile.ZipFile(built, "a", zipfile.ZIP_DEFLATED) as z:
                z.writestr(reference.MANIFEST, reference.manifest(model_id))
                z.writestr(reference.result_name(model_id), out_csv)
        if validate:
            problems = validate_fmu(built)
            if problems:
                raise BuildError(f"{dest.name} does not validate:\n  " + "\n  ".join(problems))
        with replace_at_end(dest, "wb", what="FMU") as f, open(built, "rb") as src_f:
            shutil.copyfileobj(src_f, f)
    return dest


def validate_fmu(path: Path) -> List[str]:
    return list(_validate(str(path)))


def build_all(out_dir: Path = Path("build/fmus"), units: Optional[Iterable[str]] = None,
              validate: bool = True, log=print, libpython: Optional[str] = DEFAULT) -> Dict[str, Path]:
    name = resolve_libpython(libpython)
    log(f"recording libpython {name} (DT_AUXILIARY: loaded when present) for C/C++ hosts" if name
        else "recording no libpython (Python hosts only)")
    result = {}
    for unit in units or product_models():
        path = build_unit(unit, Path(out_dir), validate=validate, libpython=libpython)
        log(f"built {path} ({'validated' if validate else 'not validated'})")
        result[unit] = path
    return result
