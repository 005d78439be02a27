"""vrtcosim: co-simulation master, FMU build, experiments and hardware in the loop.

Importable as ``vrtcosim`` (the ``master/`` folder; see pyproject.toml).  The packages are the
architecture (docs/architecture.md): ``engine``, ``units``, ``design``, ``ssp``, ``hil``,
``experiments``, ``interop``, ``fmu_build``, ``cli``.
"""
__version__ = "0.1.0"

from vrtcosim import _compat

_compat.install()
