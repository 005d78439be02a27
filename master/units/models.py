"""The project's models: the four FMU units of ``vrtcosim_fmus.UNITS``, defined once.

A model name (``"thruster"``) gives its FMU model identifier (``"Thruster"``), its slave class
and its file name.  A system's unit *instantiates* a model (``thruster``, ``thruster2``, ...
are all the ``thruster`` model): design bindings are keyed by model (:func:`model_of`).
"""
from __future__ import annotations

import importlib
import re
from pathlib import Path
from typing import Dict, Optional

import vrtcosim_fmus
from vrtcosim.system import UnitDecl, suggest

#: model name -> FMU model identifier (= slave class name), in the default system's order
MODELS: Dict[str, str] = {u: u.capitalize() for u in vrtcosim_fmus.UNITS}


def check_model(model: str) -> str:
    if model not in MODELS:
        raise ValueError(f"unknown unit model {model!r}{suggest(str(model), MODELS)} (choose from {', '.join(MODELS)})")
    return model


def fmu_file(model: str) -> str:
    """``"thruster"`` -> ``"Thruster.fmu"``."""
    return f"{MODELS[check_model(model)]}.fmu"


def slave_class(model: str):
    """The pythonfmu slave class of one of the project's models."""
    mod = importlib.import_module(f"vrtcosim_fmus.{check_model(model)}.slave")
    return getattr(mod, MODELS[model])


_INSTANCE = re.compile(r"^(?P<model>[a-z]+?)(?P<n>[0-9]*)$")


def model_of(decl_or_name) -> Optional[str]:
    """The model a unit instantiates: ``decl.model``, else its FMU's file name, else its name
    without a trailing number (``thruster2`` -> ``thruster``); ``None`` if it is none of ours."""
    if isinstance(decl_or_name, UnitDecl):
        decl = decl_or_name
        if decl.model:
            return decl.model
        if decl.kind == "fmu" and decl.source:
            by_id = {v.lower(): k for k, v in MODELS.items()}
            stem = Path(str(decl.source)).stem.lower()
            if stem in by_id:
                return by_id[stem]
        name = decl.name
    else:
        name = str(decl_or_name)
    m = _INSTANCE.match(name)
    if m and m.group("model") in MODELS:
        return m.group("model")
    return None


def instance_name(model: str, k: int) -> str:
    """The k-th unit (1-based) of a model in a default system: ``thruster``, ``thruster2``, ..."""
    return model if k == 1 else f"{model}{k}"
