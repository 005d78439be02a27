"""Small helpers for tests that drive an FMU through fmpy."""
from __future__ import annotations

from typing import List, Tuple

import fmpy


def simulate_logged(fmu, **kwargs) -> Tuple[object, List[Tuple[str, str]]]:
    """fmpy.simulate_fmu with FMU logging on; returns (result, [(status, message), ...])."""
    messages: List[Tuple[str, str]] = []
    labels = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]

    def logger(component, instance, status, category, message):
        messages.append((labels[status], message.decode("utf-8", "replace")))

    result = fmpy.simulate_fmu(str(fmu), debug_logging=True, logger=logger, **kwargs)
    return result, messages


def errors(messages) -> str:
    return "\n".join(m for s, m in messages if s in ("ERROR", "DISCARD", "FATAL"))
