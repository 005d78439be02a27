"""The design's errors and warnings (the one place both are defined)."""
from __future__ import annotations

from dataclasses import dataclass

from vrtcosim.errors import VrtcosimError


class DesignError(VrtcosimError, ValueError):
    """A design value that is invalid or unknown (one line, names the quantity)."""


@dataclass(frozen=True)
class DesignWarning:
    level: str  # "error" (the run is pointless), "warning", "note"
    topic: str
    message: str

    def __str__(self) -> str:
        return f"{self.level}: {self.topic}: {self.message}"
