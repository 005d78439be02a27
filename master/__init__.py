"""vrtcosim: FMI 2.0 co-simulation of a vortex-ring-thruster vehicle, with hardware in the loop.

What a script needs is a name of this package (``vrtcosim.__all__``); each loads its module on
first use (PEP 562), so ``import vrtcosim`` itself imports nothing heavy::

    import vrtcosim as vc
    res = vc.simulate(vc.default_system("build/fmus"), stop=10.0)

The packages behind the names are the architecture (docs/architecture.md).
"""
__version__ = "0.2.0"

import importlib

from vrtcosim import _compat
from vrtcosim.errors import VrtcosimError

#: public name -> the module that defines it
_PUBLIC = {
    "simulate": "vrtcosim.engine.execution",
    "Result": "vrtcosim.engine.result",
    "System": "vrtcosim.system",
    "Experiment": "vrtcosim.system",
    "SystemDefinitionError": "vrtcosim.system",
    "Design": "vrtcosim.design",
    "DesignError": "vrtcosim.design",
    "default_system": "vrtcosim.design",
    "apply_values": "vrtcosim.design",
    "swap": "vrtcosim.hil.unit",
    "load_ssp": "vrtcosim.ssp",
    "export_ssp": "vrtcosim.ssp",
    "SspError": "vrtcosim.ssp",
    "build_fmus": "vrtcosim.fmu_build.build",
    "ensure_fmus": "vrtcosim.fmu_build.build",
    "UnitError": "vrtcosim.units.api",
}
_RENAMED = {"build_fmus": "build_all"}

__all__ = ["__version__", "VrtcosimError", "simulate", "Result", "System", "Experiment", "SystemDefinitionError",
           "Design", "DesignError", "default_system", "apply_values", "swap", "load_ssp", "export_ssp", "SspError",
           "build_fmus", "ensure_fmus", "UnitError"]


def __getattr__(name):
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'vrtcosim' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), _RENAMED.get(name, name))
    globals()[name] = value  # once loaded, an ordinary attribute
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))


_compat.install()
