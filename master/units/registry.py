"""The kinds of unit the engine can instantiate (the project's models: :mod:`vrtcosim.units.models`).

**Kinds** say how a declaration becomes a :class:`~vrtcosim.units.api.Unit`: ``fmu``,
``python``, ``physics`` here; ``hardware`` is registered by :mod:`vrtcosim.hil.unit` and
resolved on first use through :data:`KIND_PROVIDERS` (a new kind is one ``register_kind``).
"""
from __future__ import annotations

import functools
import importlib
import inspect
from pathlib import Path
from typing import Any, Callable, Dict, Optional

from vrtcosim.system import SystemError_, UnitDecl, suggest
from vrtcosim.units.api import Unit
from vrtcosim.units.fmu import FmuUnit, extracted
from vrtcosim.units.isolated import IsolatedUnit
from vrtcosim.units.models import model_of
from vrtcosim.units.python import PhysicsUnit

# ----------------------------------------------------------------------------- kinds
#: kind -> maker(decl, fmu_dir, isolate, timeout) -> Unit
UNIT_KINDS: Dict[str, Callable[..., Unit]] = {}
#: kinds registered by another package when first needed: kind -> module that registers it
KIND_PROVIDERS: Dict[str, str] = {"hardware": "vrtcosim.hil.unit"}


def register_kind(kind: str):
    def deco(maker):
        UNIT_KINDS[kind] = maker
        return maker

    return deco


def make_unit(decl: UnitDecl, fmu_dir=None, isolate: bool = False, timeout: Optional[float] = None) -> Unit:
    """The Unit object for one declaration (not set up yet)."""
    maker = UNIT_KINDS.get(decl.kind)
    if maker is None and decl.kind in KIND_PROVIDERS:
        importlib.import_module(KIND_PROVIDERS[decl.kind])  # registers the kind
        maker = UNIT_KINDS.get(decl.kind)
    if maker is None:
        kinds = sorted(set(UNIT_KINDS) | set(KIND_PROVIDERS))
        raise SystemError_(f"unit '{decl.name}': unknown kind '{decl.kind}'{suggest(decl.kind, kinds)} "
                           f"(choose from {', '.join(kinds)})")
    unit = maker(decl, fmu_dir, isolate, timeout)
    unit.name = decl.name
    return unit


def resolve_fmu(decl: UnitDecl, fmu_dir=None) -> Path:
    if not decl.source:
        raise SystemError_(f"unit '{decl.name}': no FMU given (source is empty)")
    p = Path(decl.source)
    if p.exists():
        return p
    if fmu_dir is not None:
        for cand in (Path(fmu_dir) / p, Path(fmu_dir) / p.name):
            if cand.exists():
                return cand
    raise FileNotFoundError(f"unit '{decl.name}': FMU '{decl.source}' not found"
                            + (f" (also looked in '{fmu_dir}')" if fmu_dir is not None else ""))


def _isolated(name: str, factory, timeout):
    kw = {} if timeout is None else {"timeout": timeout}
    return IsolatedUnit(name, factory, **kw)


@register_kind("fmu")
def _fmu(decl, fmu_dir, isolate, timeout):
    path = str(resolve_fmu(decl, fmu_dir))
    if isolate or decl.isolated:
        extracted(path)  # a broken archive is reported here, in the parent
        return _isolated(decl.name, functools.partial(FmuUnit, decl.name, path), timeout)
    return FmuUnit(decl.name, path)


def call_factory(factory, name: str, options: Dict[str, Any]):
    """``factory(**options)`` (passing ``name`` if it takes one), checked to return a Unit."""
    kwargs = dict(options or {})
    try:
        params = inspect.signature(factory).parameters
        var_kw = any(p.kind == p.VAR_KEYWORD for p in params.values())
        takes_name = "name" in params or var_kw
        if not var_kw:
            kwargs = {k: v for k, v in kwargs.items() if k in params}
    except (TypeError, ValueError):
        takes_name = False
    if takes_name and "name" not in kwargs:
        kwargs["name"] = name
    unit = factory(**kwargs)
    if not isinstance(unit, Unit):
        raise SystemError_(f"unit '{name}': its factory returned {type(unit).__name__}, not a vrtcosim Unit")
    unit.name = name
    return unit


@register_kind("python")
@register_kind("physics")
def _python(decl, fmu_dir, isolate, timeout):
    factory = decl.factory
    if factory is None and decl.kind == "physics":
        factory = functools.partial(PhysicsUnit, unit=decl.source or model_of(decl) or decl.name)
    if factory is None:
        raise SystemError_(f"unit '{decl.name}': a python unit needs a factory")
    if isolate or decl.isolated:
        return _isolated(decl.name, functools.partial(call_factory, factory, decl.name, decl.options), timeout)
    return call_factory(factory, decl.name, decl.options)
