"""The experiment contract (:class:`Experiment`, :class:`SingleTask`) and the experiments' registry.

The contract, field by field, and how to register an experiment from another package: docs/architecture.md,
section "An experiment".  The product's five are in :mod:`vrtcosim.experiments.paper`; others register
through the entry-point group ``vrtcosim.experiments`` or ``VRTCOSIM_EXPERIMENTS=pkg.module``.
"""
from __future__ import annotations

import dataclasses
import importlib
import os
import re
import shutil
import tempfile
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, ClassVar, Dict, List, Mapping, Optional, Sequence, Tuple

from vrtcosim.errors import VrtcosimError
from vrtcosim.experiments.common import jsonable
from vrtcosim.experiments.sweep import Task
from vrtcosim.files import write_bytes

ENTRY_POINT_GROUP = "vrtcosim.experiments"
ENV_VAR = "VRTCOSIM_EXPERIMENTS"
MODULE_ATTRIBUTE = "VRTCOSIM_EXPERIMENTS"
#: the module holding the product's experiments (imported on first use of the registry)
BUILTIN_MODULE = "vrtcosim.experiments.paper"
NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")
#: the task function of a :class:`SingleTask` experiment
SINGLE_TASK_FN = "vrtcosim.experiments.registry:single_task"


class ExperimentRegistryError(VrtcosimError, ValueError):
    """A bad experiment registration or an unknown experiment name."""


@dataclasses.dataclass(frozen=True)
class NoSettings:
    """The settings of an experiment that has none."""


class Experiment:
    """One experiment of ``vrtcosim reproduce`` (see the module's docstring for the contract)."""

    name: ClassVar[str] = ""
    title: ClassVar[str] = ""
    Settings: ClassVar[type] = NoSettings
    QUICK: ClassVar[Mapping[str, Any]] = {}
    FIGURES: ClassVar[Tuple[str, ...]] = ()
    REQUIRED: ClassVar[Tuple[str, ...]] = ()
    #: expected cost of its tasks [s of one core]: the scheduler runs the largest first
    COST_S: ClassVar[float] = 1.0

    def settings(self, quick: bool = False, **values) -> Any:
        """Its settings: the defaults, ``QUICK`` over them when ``quick``, then ``values`` (None: the
        default); unknown names are refused naming them and the known ones."""
        fields = {f.name for f in dataclasses.fields(self.Settings)}
        bad = sorted(set(values) - fields)
        if bad:
            raise ExperimentRegistryError(f"experiment {self.name!r}: unknown setting(s) {', '.join(bad)} "
                                          f"(known: {', '.join(sorted(fields)) or 'none'})")
        given = {**(dict(self.QUICK) if quick else {}), **{k: v for k, v in values.items() if v is not None}}
        s = self.Settings(**given)
        check = getattr(s, "validate", None)
        if not callable(check):
            return s
        checked = check()  # a validate() may return a normalised copy, or None after checking in place
        return s if checked is None else checked

    @classmethod
    def default(cls, setting: str) -> Any:
        """The default of one setting (the console script's help text reads it)."""
        for f in dataclasses.fields(cls.Settings):
            if f.name == setting:
                if f.default is not dataclasses.MISSING:
                    return f.default
                if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
                    return f.default_factory()  # type: ignore[misc]
        raise KeyError(f"experiment {cls.name!r} has no setting {setting!r}")

    def tasks(self, settings) -> Dict[str, List[Any]]:
        raise NotImplementedError

    def summarize(self, rows: Mapping[str, Sequence[Optional[Dict[str, Any]]]], settings, out: Path,
                  failures: Mapping[str, Sequence[Dict[str, Any]]]) -> Dict[str, Any]:
        raise NotImplementedError

    def run_settings(self, settings) -> Dict[str, Any]:
        return {}

    def headline(self, summary: Mapping[str, Any]) -> List[str]:
        return []


class SingleTask(Experiment):
    """An experiment that is one piece of work: ``run(out, settings, fmu_dir) -> summary``.

    ``summarize`` writes the files it made into ``<out>/<name>/`` and returns ``sections(summary,
    files)``; by default its whole summary, the file paths under ``files`` of each section."""

    def run(self, out: Path, settings, fmu_dir: Optional[Path]) -> Dict[str, Any]:
        raise NotImplementedError

    def tasks(self, settings) -> Dict[str, List[Any]]:
        return {self.name: [Task(SINGLE_TASK_FN, {"name": self.name, "settings": dataclasses.asdict(settings)},
                                 cost=self.COST_S, key=self.name)]}

    def sections(self, summary: Dict[str, Any], files: List[str]) -> Dict[str, Any]:
        return {self.name: {**summary, "files": files}}

    def summarize(self, rows, settings, out: Path, failures) -> Dict[str, Any]:
        r = rows[self.name][0]
        if r is None:
            return {}
        sub = Path(out) / self.name
        sub.mkdir(exist_ok=True)
        files = []
        for rel, data in r["files"].items():
            p = sub / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            write_bytes(p, data)
            files.append(str(p))
        return self.sections(r["summary"], files)


def single_task(params: Mapping[str, Any], fmu_dir) -> Dict[str, Any]:
    """The sweep task of a :class:`SingleTask` experiment: its ``run`` in a scratch folder.

    Returns ``{"summary": ..., "files": {name: bytes}}``; the summarizing side writes the files."""
    exp = get(str(params["name"]))
    settings = exp.settings(**dict(params.get("settings") or {}))
    tmp = Path(tempfile.mkdtemp(prefix=f"vrt_{exp.name}_"))
    try:
        summary = dict(exp.run(tmp, settings, Path(fmu_dir) if fmu_dir else None))
        files = {str(p.relative_to(tmp)): p.read_bytes() for p in sorted(tmp.rglob("*")) if p.is_file()}
        summary.pop("files", None)  # scratch paths; the files are re-listed where they are written
        return {"summary": jsonable(summary), "files": files}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def describe(exp: Experiment) -> str:
    """Its name, title and settings with their defaults (and what ``--quick`` changes), a few lines."""
    lines = [f"{exp.name}: {exp.title}"]
    default, quick = exp.settings(), exp.settings(quick=True)

    def walk(d, q, prefix):
        for f in dataclasses.fields(d):
            dv, qv = getattr(d, f.name), getattr(q, f.name)
            if dataclasses.is_dataclass(dv) and not isinstance(dv, type):
                walk(dv, qv, f"{prefix}{f.name}.")
                continue
            lines.append(f"  {prefix}{f.name} = {dv!r}" + (f" (--quick: {qv!r})" if qv != dv else ""))

    walk(default, quick, "")
    return "\n".join(lines)


# --------------------------------------------------------------------------- the registry

EXPERIMENTS: Dict[str, Experiment] = {}
_ORIGIN: Dict[str, str] = {}
_LOADED: set = set()  # the modules whose registrations are read


def register(cls=None, *, origin: Optional[str] = None):
    """Register an :class:`Experiment` subclass (a class decorator, or called with the class)."""
    def deco(c):
        if not (isinstance(c, type) and issubclass(c, Experiment)):
            raise ExperimentRegistryError(f"{origin or c!r}: {c!r} is not an Experiment subclass")
        name = getattr(c, "name", "")
        if not (isinstance(name, str) and NAME_RE.match(name)):
            raise ExperimentRegistryError(f"{origin or c.__module__}: experiment name {name!r} must be lower case "
                                          "letters, digits and '_', starting with a letter")
        if not dataclasses.is_dataclass(c.Settings):
            raise ExperimentRegistryError(f"{origin or c.__module__}: experiment {name!r}: Settings must be a "
                                          "dataclass")
        where = origin or c.__module__
        if name in EXPERIMENTS and type(EXPERIMENTS[name]) is not c:
            raise ExperimentRegistryError(f"{where}: experiment name {name!r} is already registered "
                                          f"(by {_ORIGIN[name]})")
        EXPERIMENTS[name] = c()
        _ORIGIN[name] = where
        return c

    return deco if cls is None else deco(cls)


def unregister(name: str) -> None:
    """Remove an experiment (tests that register one clean up with it)."""
    EXPERIMENTS.pop(name, None)
    _ORIGIN.pop(name, None)


def _load_module(module_name: str, origin: str) -> None:
    try:
        mod = importlib.import_module(module_name)
    except Exception as e:  # noqa: BLE001 - any failure of a user's module is one line naming it
        raise ExperimentRegistryError(f"{origin}: module {module_name!r} does not import: "
                                      f"{type(e).__name__}: {e}") from e
    listed = getattr(mod, MODULE_ATTRIBUTE, None)
    for c in ([listed] if isinstance(listed, type) else list(listed or [])):
        register(c, origin=origin)


def experiments() -> Dict[str, Experiment]:
    """name -> experiment: the product's, then the registered ones (entry points, ``VRTCOSIM_EXPERIMENTS``)."""
    if BUILTIN_MODULE not in _LOADED:
        importlib.import_module(BUILTIN_MODULE)
        _LOADED.add(BUILTIN_MODULE)
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            _load_module(ep.value.split(":", 1)[0], f"entry point {ENTRY_POINT_GROUP}:{ep.name}")
    for name in filter(None, (s.strip() for s in os.environ.get(ENV_VAR, "").split(","))):
        if name not in _LOADED:
            _load_module(name, f"{ENV_VAR}={name}")
            _LOADED.add(name)
    return EXPERIMENTS


def get(name: str) -> Experiment:
    """One experiment by name; an unknown name is refused listing the known ones."""
    exps = experiments()
    if name not in exps:
        raise ExperimentRegistryError(f"unknown experiment {name!r} (known: {', '.join(exps)})")
    return exps[name]


__all__ = ["Experiment", "SingleTask", "NoSettings", "ExperimentRegistryError", "EXPERIMENTS", "register",
           "unregister", "experiments", "get", "describe", "single_task", "ENTRY_POINT_GROUP", "ENV_VAR", "MODULE_ATTRIBUTE"]
