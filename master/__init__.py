"""vrtcosim: co-simulation master, build, experiments and hardware-in-the-loop.

Importable as ``vrtcosim`` (the ``master/`` folder; see pyproject.toml).
"""
__version__ = "0.1.0"
