"""The system description: units, connections, parameters, bindings, experiment (plain data).

Everything else reads it: ``units`` instantiate its declarations, ``engine`` runs it, ``design``
fills it, ``ssp`` reads and writes it.
"""
from vrtcosim.system.model import (
    COMBINE,
    Binding,
    Connection,
    Experiment,
    System,
    SystemDefinitionError,
    SystemError_,
    UnitDecl,
    suggest,
)

__all__ = ["COMBINE", "Binding", "Connection", "Experiment", "System", "SystemDefinitionError", "SystemError_", "UnitDecl",
           "suggest"]
