"""vrtcosim's four FMU units: pure-numpy physics plus thin pythonfmu slaves.

Importable as ``vrtcosim_fmus`` (see pyproject.toml).  Each FMU ships its own
copy of its unit package and of ``common`` under a unique top-level name
(``vrtcosim_<unit>_fmu_<source hash>``) so that the four FMUs can share one interpreter.
"""
UNITS = ("thruster", "vehicle", "controller", "ocean")
