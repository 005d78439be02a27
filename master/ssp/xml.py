"""SSP 1.0 XML: namespaces, names, schemas, parsing and validation."""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import List

import fmpy.ssp
from lxml import etree

from vrtcosim.errors import VrtcosimError

XMLNS = {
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


class SspError(VrtcosimError, ValueError):
    """A malformed or unsupported SSP (one line naming the file, element and line)."""


def qname(prefix: str, tag: str) -> str:
    return f"{{{XMLNS[prefix]}}}{tag}"


# ============================================================================ schemas
def schema_dir() -> Path:
    return Path(fmpy.ssp.__file__).resolve().parent / "schema"


@lru_cache(maxsize=None)
def schema_for(name: str) -> etree.XMLSchema:
    return etree.XMLSchema(etree.parse(str(schema_dir() / name)))


SCHEMAS = {"ssd": "SystemStructureDescription.xsd", "ssv": "SystemStructureParameterValues.xsd",
            "ssm": "SystemStructureParameterMapping.xsd"}


def schema_errors(root, kind: str = "ssd") -> List[str]:
    """Schema violations of an SSD/SSV/SSM element tree ('line N: message'), [] if valid."""
    if isinstance(root, (str, Path)):
        root = etree.parse(str(root)).getroot()
    elif isinstance(root, bytes):
        root = etree.fromstring(root)
    schema = schema_for(SCHEMAS[kind])
    if schema.validate(root):
        return []
    return [f"line {e.line}: {e.message}" for e in schema.error_log]




def to_xml_bytes(root) -> bytes:
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def checked_bytes(root, kind: str, name: str) -> bytes:
    errs = schema_errors(root, kind)
    if errs:  # pragma: no cover - a bug here, not the user's
        raise SspError(f"{name}: the written document violates the SSP 1.0 schema: {errs[0]}")
    return to_xml_bytes(root)



def parse_xml(data: bytes, label: str):
    parser = etree.XMLParser(remove_comments=True, resolve_entities=False, no_network=True)
    try:
        return etree.fromstring(data, parser)
    except etree.XMLSyntaxError as e:
        line = getattr(e, "lineno", None) or (e.position[0] if getattr(e, "position", None) else "?")
        msg = getattr(e, "msg", None) or str(e)
        raise SspError(f"{label} line {line}: XML syntax error: {msg}") from None


def validate_xml(root, kind: str, label: str) -> None:
    schema = schema_for(SCHEMAS[kind])
    if not schema.validate(root):
        e = schema.error_log[0] if len(schema.error_log) else None
        if e is None:  # pragma: no cover
            raise SspError(f"{label}: violates the SSP 1.0 schema")
        more = f" (and {len(schema.error_log) - 1} more)" if len(schema.error_log) > 1 else ""
        raise SspError(f"{label} line {e.line}: SSP 1.0 schema violation: {short_names(e.message)}{more}")


def short_names(message: str) -> str:
    """'{http://ssp-standard.org/SSP1/SystemStructureDescription}Connector' -> 'ssd:Connector'."""
    for prefix, uri in XMLNS.items():
        message = message.replace("{" + uri + "}", prefix + ":")
    return message


def local_name(el) -> str:
    return etree.QName(el).localname


