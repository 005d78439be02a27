"""The models a system's units instantiate: the product's four and the registered ones, in one registry.

A model is a folder (``slave.py`` with a slave class named as its FMU model identifier and its
``SPEC``, its physics, a ``README.md``).  A unit *instantiates* a model (``thruster``,
``thruster2``, ... are the ``thruster`` model; design bindings are keyed by model, :func:`model_of`).
The product's models are ``vrtcosim_fmus.MODELS``; others are registered as a user's package
would: a module holding ``VRTCOSIM_MODELS`` (a list of :class:`Model`) named by an entry point of
the group ``vrtcosim.models`` or by ``VRTCOSIM_MODELS=pkg.module[,...]``.  The build, the design,
the CLI, SSP export/import and the docs generator read :func:`registry`; a bad registration is a
one-line :class:`ModelRegistryError` naming the module and the model.  Recipe: docs/architecture.md.
"""
from __future__ import annotations

import importlib
import importlib.machinery
import importlib.util
import keyword
import os
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Dict, Iterator, List, Optional, Tuple

import vrtcosim_fmus
from vrtcosim.errors import VrtcosimError
from vrtcosim.system import UnitDecl, suggest

#: the entry-point group and the environment variable that register models
ENTRY_POINT_GROUP = "vrtcosim.models"
ENV_VAR = "VRTCOSIM_MODELS"
#: the attribute of a registering module: a list of :class:`Model`
MODULE_ATTRIBUTE = "VRTCOSIM_MODELS"

#: a model name: lower case, digits and ``_`` inside, not ending in a digit (``thruster2`` is an instance)
NAME_RE = re.compile(r"^[a-z](?:[a-z0-9_]*[a-z_])?$")
#: an FMU model identifier: a C and Python identifier (the slave class and the binary's name)
IDENTIFIER_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_INSTANCE = re.compile(r"^(?P<model>[a-z](?:[a-z0-9_]*?[a-z_])?)(?P<n>[0-9]*)$")
#: the package a model folder outside ``vrtcosim_fmus`` is imported under (its slave's ``..common`` is ours)
MOUNT = "vrtcosim_fmus"


class ModelRegistryError(VrtcosimError, ValueError):
    """A model registration that cannot be used (one line: the module, the model, what is wrong)."""


@dataclass(frozen=True)
class Model:
    """One model: ``name`` (the unit name, ``depth_sensor``), ``identifier`` (the FMU model identifier
    and slave class, ``DepthSensor``), ``folder`` (its package: ``slave.py``, physics, ``README.md``)."""

    name: str
    identifier: str
    folder: Path
    origin: str = "vrtcosim_fmus"  # where it was registered (for messages)

    @property
    def fmu_file(self) -> str:
        return f"{self.identifier}.fmu"

    @property
    def module(self) -> str:
        """The import name of its package (``vrtcosim_fmus.<name>``)."""
        return f"{MOUNT}.{self.name}"


def check_entry(model, origin: str) -> Model:
    """A registered entry, checked: the name, the identifier, the folder (one-line errors)."""
    if not isinstance(model, Model):
        raise ModelRegistryError(f"{origin}: {MODULE_ATTRIBUTE} holds {model!r}, not a vrtcosim.units.models.Model")
    name, ident = model.name, model.identifier
    if not isinstance(name, str) or not NAME_RE.match(name) or keyword.iskeyword(name):
        raise ModelRegistryError(f"{origin}: model name {name!r} must be lower case letters, digits and '_', "
                                 f"starting with a letter and not ending in a digit (e.g. 'depth_sensor')")
    if name == "common":
        raise ModelRegistryError(f"{origin}: model name 'common' is the FMUs' shared package")
    if not isinstance(ident, str) or not IDENTIFIER_RE.match(ident) or keyword.iskeyword(ident):
        raise ModelRegistryError(f"{origin}: model {name!r}: identifier {ident!r} must be a C identifier "
                                 f"(letters, digits, '_'; e.g. 'DepthSensor')")
    folder = Path(model.folder)
    if not (folder / "slave.py").is_file():
        raise ModelRegistryError(f"{origin}: model {name!r}: folder {str(folder)!r} has no slave.py")
    return Model(name, ident, folder.resolve(), origin)


def _builtin() -> List[Model]:
    src = Path(vrtcosim_fmus.__file__).resolve().parent
    return [Model(n, i, src / n, "vrtcosim_fmus") for n, i in vrtcosim_fmus.MODELS.items()]


def _entries_of(module_name: str, origin: str) -> List[Model]:
    try:
        mod = importlib.import_module(module_name)
    except Exception as e:  # noqa: BLE001 - one line naming the module the user gave
        raise ModelRegistryError(f"{origin}: cannot import {module_name!r}: {type(e).__name__}: {e}") from None
    entries = getattr(mod, MODULE_ATTRIBUTE, None)
    if entries is None:
        raise ModelRegistryError(f"{origin}: module {module_name!r} has no {MODULE_ATTRIBUTE} list")
    if isinstance(entries, Model):
        entries = [entries]
    return [check_entry(m, origin) for m in entries]


def _registered() -> List[Model]:
    out: List[Model] = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        out += _entries_of(ep.value.split(":", 1)[0], f"entry point {ENTRY_POINT_GROUP}:{ep.name}")
    for name in filter(None, (s.strip() for s in os.environ.get(ENV_VAR, "").split(","))):
        out += _entries_of(name, f"{ENV_VAR}={name}")
    return out


_CACHE: Dict[Tuple[str, ...], Dict[str, Model]] = {}


def registry() -> Dict[str, Model]:
    """name -> :class:`Model`: the product's models, then the registered ones (read once per
    ``VRTCOSIM_MODELS`` value)."""
    key = (os.environ.get(ENV_VAR, ""),)
    if key not in _CACHE:
        models: Dict[str, Model] = {}
        ids: Dict[str, str] = {}
        for m in _builtin() + _registered():
            if m.name in models:
                raise ModelRegistryError(f"{m.origin}: model name {m.name!r} is already registered "
                                         f"(by {models[m.name].origin})")
            if m.identifier.lower() in ids:
                raise ModelRegistryError(f"{m.origin}: model {m.name!r}: identifier {m.identifier!r} is already "
                                         f"used by model {ids[m.identifier.lower()]!r} (FMU file names must differ)")
            models[m.name] = m
            ids[m.identifier.lower()] = m.name
        _CACHE.clear()
        _CACHE[key] = models
    return _CACHE[key]


def product_models() -> Tuple[str, ...]:
    """The product's four models (what ``vrtcosim build`` builds by default)."""
    return tuple(vrtcosim_fmus.MODELS)


class _Identifiers(Mapping):
    """model name -> FMU model identifier, read from the registry on each use."""

    def __getitem__(self, name: str) -> str:
        return registry()[name].identifier

    def __iter__(self) -> Iterator[str]:
        return iter(registry())

    def __len__(self) -> int:
        return len(registry())

    def __repr__(self) -> str:
        return repr(dict(self))


#: model name -> FMU model identifier (= slave class name): the product's, then the registered ones
MODELS: Mapping[str, str] = _Identifiers()


def get_model(model: str) -> Model:
    models = registry()
    if model not in models:
        raise ValueError(f"unknown unit model {model!r}{suggest(str(model), models)} "
                         f"(choose from {', '.join(models)})")
    return models[model]


def check_model(model: str) -> str:
    return get_model(model).name


def fmu_file(model: str) -> str:
    """``"thruster"`` -> ``"Thruster.fmu"``."""
    return get_model(model).fmu_file


def model_folder(model: str) -> Path:
    return get_model(model).folder


def import_model_package(model: str):
    """The model's package, imported as ``vrtcosim_fmus.<name>`` (a folder anywhere is mounted there,
    so its slave's ``from ..common.glue import ...`` is the product's glue, as inside its FMU)."""
    m = get_model(model)
    name = m.module
    if name in sys.modules:
        return sys.modules[name]
    if m.folder.parent == Path(vrtcosim_fmus.__file__).resolve().parent:  # the product's: a plain import
        return importlib.import_module(name)
    init = m.folder / "__init__.py"
    if init.is_file():
        spec = importlib.util.spec_from_file_location(name, init, submodule_search_locations=[str(m.folder)])
    else:  # a folder without __init__.py: a package of its modules (the build adds an empty one)
        spec = importlib.machinery.ModuleSpec(name, None, is_package=True)
        spec.submodule_search_locations = [str(m.folder)]
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    try:
        if spec.loader is not None:
            spec.loader.exec_module(mod)
    except BaseException:
        del sys.modules[name]
        raise
    setattr(vrtcosim_fmus, m.name, mod)
    return mod


def slave_class(model: str):
    """The pythonfmu slave class of a model (``<folder>/slave.py``, class ``<identifier>``)."""
    m = get_model(model)
    import_model_package(model)
    try:
        mod = importlib.import_module(f"{m.module}.slave")
    except Exception as e:  # noqa: BLE001 - one line naming the model and its folder
        raise ModelRegistryError(f"model {model!r} ({m.origin}): cannot import {m.folder / 'slave.py'}: "
                                 f"{type(e).__name__}: {e}") from None
    cls = getattr(mod, m.identifier, None)
    if cls is None or not hasattr(cls, "SPEC"):
        raise ModelRegistryError(f"model {model!r} ({m.origin}): {m.folder / 'slave.py'} has no slave class "
                                 f"{m.identifier!r} with a SPEC")
    return cls


def model_of(decl_or_name) -> Optional[str]:
    """The model a unit instantiates: ``decl.model``, else its FMU's file name, else its name
    without a trailing number (``thruster2`` -> ``thruster``); ``None`` if it is none of ours."""
    models = registry()
    if isinstance(decl_or_name, UnitDecl):
        decl = decl_or_name
        if decl.model:
            return decl.model
        if decl.kind == "fmu" and decl.source:
            by_id = {m.identifier.lower(): k for k, m in models.items()}
            stem = Path(str(decl.source)).stem.lower()
            if stem in by_id:
                return by_id[stem]
        name = decl.name
    else:
        name = str(decl_or_name)
    if name in models:
        return name
    m = _INSTANCE.match(name)
    if m and m.group("model") in models:
        return m.group("model")
    return None


def instance_name(model: str, k: int) -> str:
    """The k-th unit (1-based) of a model in a default system: ``thruster``, ``thruster2``, ..."""
    return model if k == 1 else f"{model}{k}"
