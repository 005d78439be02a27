"""vrtcosim's four FMU units: pure-numpy physics plus thin pythonfmu slaves.

Importable as ``vrtcosim_fmus`` (see pyproject.toml).  Each FMU ships its own
copy of its unit package and of ``common`` under a unique top-level name
(``vrtcosim_<unit>_fmu_<source hash>``) so that the four FMUs can share one interpreter.

:data:`MODELS` is the product's model list, written once: model name -> FMU model identifier
(= the slave class in ``<name>/slave.py``).  Other models are registered, not added here
(``vrtcosim.units.models``: the ``vrtcosim.models`` entry-point group, ``VRTCOSIM_MODELS``).
"""
MODELS = {"thruster": "Thruster", "vehicle": "Vehicle", "controller": "Controller", "ocean": "Ocean"}
#: the product's model names (in the order of :data:`MODELS`)
UNITS = tuple(MODELS)
