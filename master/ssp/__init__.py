"""SSP 1.0: read and write system structure (.ssd), parameter values (.ssv), import and export.

Modules by role: ``xml`` (namespaces, schemas, parsing), ``values`` (.ssv, value parsing, units),
``archive`` (the files of an SSP, safe extraction), ``importer`` (load_ssp), ``exporter`` (export_ssp).
"""
from vrtcosim.ssp.exporter import export_ssp
from vrtcosim.ssp.importer import load_ssp
from vrtcosim.ssp.values import read_ssv, write_ssv
from vrtcosim.ssp.xml import (
    DESIGN_SSM,
    DESIGN_SSV,
    FMU_TYPE,
    OSP_ANNOTATION,
    PARAMETER_SET,
    SSD_NAME,
    SSM_TYPE,
    SSV_TYPE,
    VRT_ANNOTATION,
    XMLNS,
    SspError,
    schema_dir,
    schema_errors,
)

__all__ = ["export_ssp", "load_ssp", "read_ssv", "write_ssv", "DESIGN_SSM", "DESIGN_SSV", "FMU_TYPE", "OSP_ANNOTATION",
           "PARAMETER_SET", "SSD_NAME", "SSM_TYPE", "SSV_TYPE", "VRT_ANNOTATION", "XMLNS", "SspError", "schema_dir",
           "schema_errors"]
