"""Import paths of the flat layout of version 0.1, kept working until 0.3 with a DeprecationWarning.

``vrtcosim.execution`` is the module ``vrtcosim.engine.execution`` (the same module object, so
attributes set on one are seen on the other); importing it by the old name warns once, naming the
new path.  One table, no shim files; docs/architecture.md lists it too.
"""
from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

#: the version that removes the old paths
REMOVED_IN = "0.3"

ALIASES = {
    "vrtcosim.execution": "vrtcosim.engine.execution",
    "vrtcosim.engine.system": "vrtcosim.system.model",  # where the system model sat for a few commits
    "vrtcosim.recording": "vrtcosim.engine.recording",
    "vrtcosim.realtime": "vrtcosim.engine.pacing",
    "vrtcosim.unit_api": "vrtcosim.units.api",
    "vrtcosim.fmu_unit": "vrtcosim.units.fmu",
    "vrtcosim.python_unit": "vrtcosim.units.python",
    "vrtcosim.isolation": "vrtcosim.units.isolated",
    "vrtcosim.build": "vrtcosim.fmu_build.build",
    "vrtcosim.pythonfmu_patch": "vrtcosim.fmu_build.pythonfmu_patch",
    "vrtcosim.docs_gen": "vrtcosim.fmu_build.docs_gen",
    "vrtcosim.hil_protocol": "vrtcosim.hil.protocol",
    "vrtcosim.hil_transport": "vrtcosim.hil.transport",
    "vrtcosim.hil_unit": "vrtcosim.hil.unit",
    "vrtcosim.hil_rig": "vrtcosim.hil.rig",
    "vrtcosim.peers": "vrtcosim.interop.peers",
    "vrtcosim.plotting": "vrtcosim.experiments.plotting",
}


class _AliasLoader(importlib.abc.Loader):
    def __init__(self, target: str):
        self.target = target

    def create_module(self, spec):
        warnings.warn(f"{spec.name} is deprecated and goes in vrtcosim {REMOVED_IN}: import {self.target}",
                      DeprecationWarning, stacklevel=_caller_level())
        return importlib.import_module(self.target)

    def exec_module(self, module):  # already executed under its real name
        pass


def _caller_level() -> int:
    """The stack level of the first frame outside the import machinery (the user's import statement)."""
    f, level = sys._getframe(1), 1
    while f is not None and (f.f_code.co_filename.startswith("<frozen") or f.f_code.co_filename == __file__):
        f, level = f.f_back, level + 1
    return level


class _AliasFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        real = ALIASES.get(fullname)
        if real is None:
            return None
        return importlib.util.spec_from_loader(fullname, _AliasLoader(real))


def install() -> None:
    if not any(isinstance(f, _AliasFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _AliasFinder())
