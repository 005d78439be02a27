"""An FMI 2.0 co-simulation FMU as a :class:`~vrtcosim.units.api.Unit`.

More: docs/internals.md, section ``vrtcosim.units.fmu``.
"""
from __future__ import annotations

import atexit
import ctypes
import hashlib
import itertools
import os
import shutil
import sys
import tempfile
import threading
import weakref
from collections import deque
from ctypes import byref, c_double, c_int, c_size_t, c_uint, create_string_buffer
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import fmpy
from fmpy.fmi1 import calloc, free
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2FMUstate,
)
from fmpy.logging import addLoggerProxy

from vrtcosim.archive import SafeArchive, check_elf, safe_extract
from vrtcosim.files import check_input, open_input
from vrtcosim.system import suggest
from vrtcosim.units.api import NS, CApi, Unit, UnitError, VarInfo

STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
OK, WARNING, DISCARD, ERROR, FATAL, PENDING = range(6)

# ------------------------------------------------------------------ caches
_lock = threading.Lock()
_hash_cache: Dict[Tuple[str, int, int], str] = {}  # (path, size, mtime_ns) -> sha256
_extract_cache: Dict[str, str] = {}  # sha256 -> unzip dir
_md_cache: Dict[str, Any] = {}  # sha256 -> fmpy ModelDescription
_extract_root: Optional[str] = None


# ------------------------------------------------------- one logger for all FMUs
# fmpy's logger proxy (which formats printf-style messages in C) keeps ONE global
# Python callback: whatever was registered last receives every FMU's messages.  So
# there is one process-wide logger, and each instance's callbacks carry a unique
# componentEnvironment (passed through unchanged) that says which unit a message
# belongs to.
_units_by_env: "weakref.WeakValueDictionary[int, FmuUnit]" = weakref.WeakValueDictionary()
_env_counter = itertools.count(1)
_logger_c = None


def _dispatch(env, instance, status, category, message):
    try:
        unit = _units_by_env.get(int(env or 0))
        text = message.decode("utf-8", "replace") if message else ""
        if unit is None:  # an instance we do not know (should not happen): keep it visible
            sys.stderr.write(f"[{STATUS[status] if 0 <= status < 6 else status}] "
                             f"{(instance or b'').decode('utf-8', 'replace')}: {text}\n")
            return
        unit.messages.append((int(status), text))
        unit.n_messages += 1
        if 0 <= status < len(unit.message_counts):
            unit.message_counts[status] += 1
        if unit.message_sink is not None:
            unit.message_sink(unit.name, int(status), text)
    except Exception as e:  # noqa: BLE001 - never raise into C; say so instead
        sys.stderr.write(f"vrtcosim: an FMU log message could not be handled: {type(e).__name__}: {e}\n")


def _callbacks_for(unit):
    global _logger_c

    with _lock:
        if _logger_c is None:
            _logger_c = fmi2CallbackLoggerTYPE(_dispatch)
        env = next(_env_counter)
        _units_by_env[env] = unit
    cb = fmi2CallbackFunctions()
    cb.logger = _logger_c
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    cb.componentEnvironment = env
    try:  # formats printf-style messages in C (fmpy's variadic proxy)

        addLoggerProxy(byref(cb))
    except (AttributeError, OSError, TypeError):  # an fmpy without the proxy: messages unformatted
        pass
    return cb, env


def file_hash(path) -> str:
    """SHA-256 of a file (cached by path, size and modification time)."""
    path = os.path.abspath(str(path))
    st = os.stat(path)
    key = (path, st.st_size, st.st_mtime_ns)
    with _lock:
        h = _hash_cache.get(key)
    if h is None:
        d = hashlib.sha256()
        with open_input(path, what="FMU") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                d.update(chunk)
        h = d.hexdigest()
        with _lock:
            _hash_cache[key] = h
    return h


def _cleanup():
    if _extract_root and os.getpid() == _owner_pid:
        shutil.rmtree(_extract_root, ignore_errors=True)


_owner_pid = os.getpid()


def extracted(path) -> Tuple[str, Any, str]:
    """(unzip dir, model description, sha256) of an FMU: extracted once per process."""
    global _extract_root, _owner_pid

    path = str(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"FMU '{path}' not found")
    check_input(path, what="FMU")  # a regular file (a FIFO, a device, a folder: one clear error)
    h = file_hash(path)
    with _lock:
        if h in _extract_cache and os.path.isdir(_extract_cache[h]):
            return _extract_cache[h], _md_cache[h], h
        if _extract_root is None or not os.path.isdir(_extract_root) or _owner_pid != os.getpid():
            _extract_root = tempfile.mkdtemp(prefix="vrtcosim_fmus_")
            _owner_pid = os.getpid()
            atexit.register(_cleanup)

        SafeArchive(path).close()  # member names and declared sizes checked before fmpy reads it
        try:
            md = fmpy.read_model_description(path, validate=False)
        except Exception as e:  # noqa: BLE001 - a broken archive is a user error
            raise ValueError(f"FMU '{path}' has no readable modelDescription.xml: {e}") from None
        if md.fmiVersion != "2.0":
            raise ValueError(f"FMU '{path}' is FMI {md.fmiVersion}; vrtcosim runs FMI 2.0 co-simulation FMUs")
        if md.coSimulation is None:
            raise ValueError(f"FMU '{path}' does not support co-simulation")
        d = os.path.join(_extract_root, h[:16])
        safe_extract(path, d)
        _extract_cache[h] = d
        _md_cache[h] = md
        return d, md, h


def variables_of(md) -> Dict[str, VarInfo]:
    """VarInfo per variable, with the outputs' direct-feedthrough dependencies."""
    deps: Dict[str, Optional[Tuple[str, ...]]] = {}
    for o in md.outputs:
        if o.dependencies is None:
            deps[o.variable.name] = None  # FMI: no attribute = depends on all inputs
        else:
            deps[o.variable.name] = tuple(d.name for d in o.dependencies if d.causality == "input")
    out = {}
    for v in md.modelVariables:
        unit = v.unit
        if not unit and v.declaredType is not None:
            unit = getattr(v.declaredType, "unit", None)
        out[v.name] = VarInfo(name=v.name, type=v.type, causality=v.causality, unit=unit or "",
                              description=v.description or "", start=v.start,
                              depends=deps.get(v.name, None) if v.causality == "output" else None)
    return out


def convert(unit: str, var: VarInfo, value: Any):
    """Convert a user value (number or string) to the variable's FMI type, or raise ValueError."""
    where = f"'{unit}.{var.name}'"
    t = var.type
    try:
        if t == "Real":
            if isinstance(value, bool):
                return 1.0 if value else 0.0
            return float(value)
        if t in ("Integer", "Enumeration"):
            if isinstance(value, bool):
                return int(value)
            if isinstance(value, str):
                value = value.strip()
                f = float(value)
            else:
                f = float(value)
            if f != int(f):
                raise ValueError
            return int(f)
        if t == "Boolean":
            if isinstance(value, str):
                s = value.strip().lower()
                if s in ("true", "1", "yes", "on"):
                    return True
                if s in ("false", "0", "no", "off"):
                    return False
                raise ValueError
            if isinstance(value, (bool, int)) or (isinstance(value, float) and value in (0.0, 1.0)):
                return bool(value)
            raise ValueError
        if t == "String":
            return str(value)
    except (TypeError, ValueError):
        pass
    raise ValueError(f"{where} is {t}; cannot set it to {value!r}")


SETTABLE = ("parameter", "input")


def check_settable(unit: str, variables: Dict[str, VarInfo], name: str) -> VarInfo:
    v = variables.get(name)
    if v is None:
        raise ValueError(f"unit '{unit}' has no variable '{name}'{suggest(name, variables)}")
    if v.causality not in SETTABLE:
        art = "an" if v.causality[0] in "aeiou" else "a"
        raise ValueError(f"cannot set '{unit}.{name}': it is {art} {v.causality}, not a parameter or input")
    return v


class FmuUnit(Unit):
    """One instance of an FMI 2.0 co-simulation FMU."""

    def __init__(self, name: str, path, *, keep_messages: int = 50, echo=None):
        self.name = name
        self.path = str(path)
        self.unzip_dir, self.md, self.sha256 = extracted(self.path)
        self._vars = variables_of(self.md)
        self._vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages: deque = deque(maxlen=keep_messages)  # the last (status, text) logged
        self.n_messages = 0  # messages logged so far (the deque keeps only the last ones)
        self.message_counts = [0] * len(STATUS)  # per status
        self.message_sink = echo  # optional callable(unit, status, message) for live display
        self._fmu = None
        self._c = None
        self._fatal = False
        self._freed = False
        self._params: Dict[str, Any] = {}
        self._start_ns = 0
        self._stop_ns: Optional[int] = None
        self._in_names: List[str] = []
        self._out_names: List[str] = []
        self._capi: Optional[CApi] = None
        self._t = None  # simulation time of the last call, for messages

    # ------------------------------------------------------------ description
    def variables(self) -> Dict[str, VarInfo]:
        return self._vars

    @property
    def fatal(self) -> bool:
        return self._fatal

    @property
    def slave(self):
        """fmpy's ``FMU2Slave`` wrapper of this instance (``None`` before :meth:`setup`): for tools, benchmarks."""
        return self._fmu

    def value_reference(self, name: str) -> int:
        """The FMI value reference of variable ``name``."""
        return self._vr[name]

    def provenance(self) -> Dict[str, Any]:
        md = self.md
        return {"kind": "fmu", "path": self.path, "sha256": self.sha256, "model_name": md.modelName,
                "guid": md.guid, "version": md.version, "generation_tool": md.generationTool,
                "fmi_version": md.fmiVersion,
                "messages_logged": {STATUS[i]: n for i, n in enumerate(self.message_counts) if n},
                "last_warnings": [f"[{STATUS[st]}] {' '.join(m.split())}" for st, m in self.messages
                                  if st >= WARNING][-5:]}

    # ---------------------------------------------------------------- logging
    def _make_callbacks(self):
        cb, env = _callbacks_for(self)
        self._env = env
        return cb

    def _since(self, mark: int):
        """Messages logged after ``mark`` (a value of ``n_messages``), as far as the deque still holds them."""
        new = self.n_messages - mark
        if new <= 0:
            return []
        return list(self.messages)[-new:]

    def logged_text(self, since: int = 0, min_status: int = WARNING) -> str:
        msgs = self._since(since)
        sel = [m for s, m in msgs if s >= min_status] or [m for s, m in msgs]
        return " | ".join(" ".join(m.split()) for m in sel[-3:] if m.strip())

    def _error(self, call: str, status: int, t_ns: Optional[int] = None, since: int = 0) -> UnitError:
        fatal = status == FATAL or status not in (OK, WARNING, DISCARD, ERROR)
        if fatal:
            self._fatal = True
        label = STATUS[status] if 0 <= status < len(STATUS) else f"status {status}"
        text = self.logged_text(since)
        detail = f"returned fmi2{label}" + (f": {text}" if text else " (the FMU logged no message)")
        t = None if t_ns is None else t_ns / NS
        return UnitError(self.name, call, t, detail, fatal=fatal)

    def _check(self, call: str, status, t_ns=None, mark=None, strict=True):
        """Raise on a bad status; in setup also on a logged Error/Fatal message."""
        if status is None:
            status = OK
        status = int(status)
        if status > WARNING:
            raise self._error(call, status, t_ns, 0 if mark is None else mark)
        if strict and mark is not None:
            worst = max((s for s, _ in self._since(mark)), default=OK)
            if worst >= ERROR:
                raise self._error(call, worst, t_ns, mark)

    def _fn(self, name):
        """The FMU's C function with fmpy's argtypes/restype (fmpy keeps them in ``_functions``)."""
        try:
            return self._fmu._functions[name]
        except (AttributeError, KeyError):

            raise UnitError(self.name, "load", None,
                            f"fmpy {getattr(fmpy, '__version__', '?')} does not expose the FMU's C function "
                            f"'{name}' as fmpy 0.3 does (FMU2Slave._functions); install fmpy>=0.3.20,<0.4") from None

    def _call(self, name: str, *args, t_ns=None, strict=True):
        if self._fatal:
            raise UnitError(self.name, name, None if t_ns is None else t_ns / NS,
                            "the FMU returned fmi2Fatal earlier; FMI 2.0 allows no further call", fatal=True)
        mark = self.n_messages
        status = self._fn(name)(self._c, *args)
        self._check(name, status, t_ns, mark, strict)
        return status

    # -------------------------------------------------------------- lifecycle
    def setup(self, params: Dict[str, Any], start_ns: int, stop_ns: Optional[int]) -> None:

        # validate names and values before anything is instantiated
        conv = {}
        for k, v in (params or {}).items():
            var = check_settable(self.name, self._vars, k)
            conv[k] = convert(self.name, var, v)
        self._params = dict(conv)
        self._start_ns, self._stop_ns = int(start_ns), None if stop_ns is None else int(stop_ns)
        md = self.md
        lib = Path(self.unzip_dir, "binaries", fmpy.platform, md.coSimulation.modelIdentifier + fmpy.sharedLibraryExtension)
        if lib.exists():  # before dlopen: a truncated or foreign binary is a message, not SIGBUS
            check_elf(lib, what=f"{Path(self.path).name}: {lib.relative_to(self.unzip_dir).as_posix()}", error=lambda m: UnitError(self.name, "load", None, m))
        try:
            self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.unzip_dir,
                                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=self.name)
        except Exception as e:  # noqa: BLE001
            raise UnitError(self.name, "load", None, f"cannot load the FMU's shared library: {e}") from None
        self._callbacks = self._make_callbacks()
        self._fmu.callbacks = self._callbacks
        inst = self._fn("fmi2Instantiate")
        resources = Path(self.unzip_dir, "resources").as_uri()
        self._c = inst(self.name.encode(), 1, md.guid.encode(), resources.encode(), byref(self._callbacks),
                       0, 1)
        if not self._c:
            raise UnitError(self.name, "fmi2Instantiate", None,
                            "returned NULL" + (f": {self.logged_text()}" if self.messages else ""))
        self._fmu.component = self._c
        self._apply_setup()

    def _apply_setup(self):
        t0 = self._start_ns / NS
        stop_def = 0 if self._stop_ns is None else 1
        stop = 0.0 if self._stop_ns is None else self._stop_ns / NS
        self._call("fmi2SetupExperiment", 0, 0.0, t0, stop_def, stop, t_ns=self._start_ns)
        for k, v in self._params.items():
            self._set_one(k, v, strict=True)
        self._call("fmi2EnterInitializationMode", t_ns=self._start_ns)

    def set_value(self, name: str, value) -> None:
        """Set one parameter or input by name (any time the FMU allows it)."""
        var = check_settable(self.name, self._vars, name)
        self._set_one(name, convert(self.name, var, value), strict=True)

    def _set_one(self, name, value, strict=True):
        var = self._vars[name]
        vr = (c_uint * 1)(self._vr[name])
        if var.type == "Real":
            self._call("fmi2SetReal", vr, 1, (c_double * 1)(value), t_ns=self._start_ns, strict=strict)
        elif var.type in ("Integer", "Enumeration"):
            self._call("fmi2SetInteger", vr, 1, (c_int * 1)(value), t_ns=self._start_ns, strict=strict)
        elif var.type == "Boolean":
            self._call("fmi2SetBoolean", vr, 1, (c_int * 1)(1 if value else 0), t_ns=self._start_ns, strict=strict)
        else:
            s = (ctypes.c_char_p * 1)(str(value).encode())
            self._call("fmi2SetString", vr, 1, s, t_ns=self._start_ns, strict=strict)

    def get_value(self, name: str):
        """Read one variable by name (any causality)."""
        var = self._vars.get(name)
        if var is None:
            raise ValueError(f"unit '{self.name}' has no variable '{name}'{suggest(name, self._vars)}")
        vr = (c_uint * 1)(self._vr[name])
        if var.type == "Real":
            out = (c_double * 1)()
            self._call("fmi2GetReal", vr, 1, out, strict=False)
            return out[0]
        if var.type in ("Integer", "Enumeration", "Boolean"):
            out = (c_int * 1)()
            self._call("fmi2GetInteger" if var.type != "Boolean" else "fmi2GetBoolean", vr, 1, out, strict=False)
            return bool(out[0]) if var.type == "Boolean" else out[0]
        out = (ctypes.c_char_p * 1)()
        self._call("fmi2GetString", vr, 1, out, strict=False)
        return (out[0] or b"").decode()

    def bind(self, inputs: Sequence[str], outputs: Sequence[str]) -> None:
        for n in inputs:
            v = self._vars.get(n)
            if v is None:
                raise ValueError(f"unit '{self.name}' has no variable '{n}'{suggest(n, self._vars)}")
        for n in outputs:
            if n not in self._vars:
                raise ValueError(f"unit '{self.name}' has no variable '{n}'{suggest(n, self._vars)}")
        self._in_names, self._out_names = list(inputs), list(outputs)
        ni, no = len(inputs), len(outputs)
        self._in_types = [self._vars[n].type for n in inputs]
        self._out_types = [self._vars[n].type for n in outputs]
        self._all_real = all(t == "Real" for t in self._in_types + self._out_types)
        if self._all_real:
            self._in_vr = (c_uint * ni)(*[self._vr[n] for n in inputs])
            self._in_buf = (c_double * ni)()
            self._out_vr = (c_uint * no)(*[self._vr[n] for n in outputs])
            self._out_buf = (c_double * no)()
            for i, n in enumerate(inputs):
                s = self._vars[n].start
                try:
                    self._in_buf[i] = float(self._params.get(n, s if s is not None else 0.0))
                except (TypeError, ValueError):
                    pass
        else:
            self._groups_in = self._groups(inputs)
            self._groups_out = self._groups(outputs)
            self._in_buf = [0.0] * ni
            self._out_buf = [0.0] * no
        self._capi = None

    def _groups(self, names):
        """Per FMI type: (setter, getter, vr array, value array, positions)."""
        by: Dict[str, List[int]] = {}
        for i, n in enumerate(names):
            t = self._vars[n].type
            t = "Integer" if t == "Enumeration" else t
            by.setdefault(t, []).append(i)
        groups = []
        for t, pos in by.items():
            ctype = {"Real": c_double, "Integer": c_int, "Boolean": c_int}.get(t)
            if ctype is None:
                raise ValueError(f"unit '{self.name}': String variables cannot be connected ({names[pos[0]]})")
            vr = (c_uint * len(pos))(*[self._vr[names[i]] for i in pos])
            groups.append((t, vr, (ctype * len(pos))(), pos))
        return groups

    # ----------------------------------------------------------- value I/O
    def set_inputs(self, values: Sequence[float]) -> None:
        if self._all_real:
            buf = self._in_buf
            if values is not buf:
                buf[:] = values
            if len(buf):
                self._call("fmi2SetReal", self._in_vr, len(buf), buf, t_ns=self._t, strict=False)
            return
        for t, vr, arr, pos in self._groups_in:
            for j, i in enumerate(pos):
                arr[j] = int(values[i]) if t != "Real" else values[i]
            self._call(f"fmi2Set{t}", vr, len(pos), arr, t_ns=self._t, strict=False)

    def get_outputs(self) -> Sequence[float]:
        if self._all_real:
            buf = self._out_buf
            if len(buf):
                self._call("fmi2GetReal", self._out_vr, len(buf), buf, t_ns=self._t, strict=False)
            return buf
        out = self._out_buf
        for t, vr, arr, pos in self._groups_out:
            self._call(f"fmi2Get{t}", vr, len(pos), arr, t_ns=self._t, strict=False)
            for j, i in enumerate(pos):
                out[i] = float(arr[j])
        return out

    def exit_initialization(self) -> None:
        self._call("fmi2ExitInitializationMode", t_ns=self._start_ns)

    def step(self, t_ns: int, h_ns: int) -> None:
        self._t = t_ns
        self._call("fmi2DoStep", t_ns / NS, h_ns / NS, 0, t_ns=t_ns, strict=False)

    def c_api(self) -> Optional[CApi]:
        """The raw C entry points and preallocated buffers of the bound variables (all Real)."""
        if not getattr(self, "_all_real", False) or self._fatal or self._c is None:
            return None
        if self._capi is None:
            self._capi = CApi(component=self._c, set_real=self._fn("fmi2SetReal"), do_step=self._fn("fmi2DoStep"),
                              get_real=self._fn("fmi2GetReal"), in_vr=self._in_vr, in_buf=self._in_buf,
                              out_vr=self._out_vr, out_buf=self._out_buf, error=self._error)
        return self._capi

    # -------------------------------------------------------------- shutdown
    def terminate(self) -> None:
        if self._c is None or self._fatal or self._freed:
            return
        self._call("fmi2Terminate", t_ns=self._t, strict=False)

    def free(self) -> None:
        """Free the instance (never after fmi2Fatal); safe to call more than once."""
        if self._freed or self._c is None:
            return
        self._freed = True
        if self._fatal:
            return  # FMI 2.0: no call at all after fmi2Fatal
        try:
            self._fn("fmi2FreeInstance")(self._c)
        finally:
            self._c = None
            self._capi = None
            try:
                self._fmu.freeLibrary()
            except OSError:  # the library is being unloaded anyway
                pass

    # ----------------------------------------------------------- FMU state
    def get_state(self) -> "FmuState":
        if not self.md.coSimulation.canGetAndSetFMUstate:
            raise NotImplementedError(f"unit '{self.name}': the FMU cannot get/set its state")

        st = fmi2FMUstate()
        self._call("fmi2GetFMUstate", byref(st), t_ns=self._t, strict=False)
        return FmuState(self, st, self._t)

    @property
    def can_save_state(self) -> bool:
        return bool(self.md.coSimulation.canGetAndSetFMUstate)

    def set_state(self, state) -> None:
        if isinstance(state, (bytes, bytearray)):  # a serialized state (from a child process): set, then free it
            st = self.deserialize_state(bytes(state))
            try:
                self.set_state(st)
            finally:
                self.free_state(st)
            return
        if not isinstance(state, FmuState) or state.unit is not self:
            raise ValueError(f"unit '{self.name}': not a state of this instance")
        self._call("fmi2SetFMUstate", state.handle, t_ns=state.t_ns, strict=False)
        self._t = state.t_ns

    def serialize_state(self, state: "FmuState") -> bytes:
        size = c_size_t()
        self._call("fmi2SerializedFMUstateSize", state.handle, byref(size), strict=False)
        buf = create_string_buffer(size.value)
        self._call("fmi2SerializeFMUstate", state.handle, buf, size, strict=False)
        return buf.raw

    def deserialize_state(self, data: bytes) -> "FmuState":
        st = fmi2FMUstate()
        buf = create_string_buffer(data, size=len(data))
        self._call("fmi2DeSerializeFMUstate", buf, len(buf), byref(st), strict=False)
        return FmuState(self, st, self._t)

    def free_state(self, state: "FmuState") -> None:
        if not isinstance(state, FmuState):
            return
        if state.handle and not self._fatal and self._c is not None:
            self._call("fmi2FreeFMUstate", byref(state.handle), strict=False)
        state.handle = None

    def reset(self) -> None:
        """fmi2Reset, then setup again (same parameters): back to initialization mode at the start time."""
        self._call("fmi2Reset", strict=False)
        self._t = None
        self.messages.clear()
        self._apply_setup()
        if getattr(self, "_all_real", False):  # inputs back to their start values
            for i, n in enumerate(self._in_names):
                s = self._vars[n].start
                try:
                    self._in_buf[i] = float(self._params.get(n, s if s is not None else 0.0))
                except (TypeError, ValueError):
                    self._in_buf[i] = 0.0


class FmuState:
    """An fmi2FMUstate of one FmuUnit instance (free it with ``unit.free_state``)."""

    __slots__ = ("unit", "handle", "t_ns")

    def __init__(self, unit: FmuUnit, handle, t_ns):
        self.unit, self.handle, self.t_ns = unit, handle, t_ns

    def to_bytes(self) -> bytes:
        return self.unit.serialize_state(self)
